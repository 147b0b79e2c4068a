/* sil_run.c - see sil_run.h. Links the real plant (sim/plant) and the real core (via its table). */
#include "sil_run.h"
#include "mehas_proto.h"
#include "eha_sensors.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int32_t sil_q(double v, int q)
{
    double s = ldexp(v, q);
    if (!(s == s)) {
        return 0;
    }
    if (s >= 2147483647.0) {
        return INT32_MAX;
    }
    if (s <= -2147483648.0) {
        return INT32_MIN;
    }
    return (int32_t)lround(s);
}

double sil_unq(int32_t raw, int q) { return ldexp((double)raw, -q); }

static uint32_t f32_bits(double v)
{
    float f = (float)v;
    uint32_t b;
    memcpy(&b, &f, sizeof b);
    return b;
}

typedef struct {
    mehas_param_id_t id;
    uint32_t index;
    double value;
    const char *key;
} param_item_t;

int sil_node_params(const scenario_t *scn, size_t i, mehas_params_t *p, char *err, size_t err_len)
{
    param_item_t items[32 + 2 * MEHAS_MAX_NEIGHBOURS];
    size_t n = 0, k, j, nb = 0;
    double period_us = 1e6 / scn->rate_hz;
    int obs = scn->observer == SCN_OBSERVER_PAPER ? 0 : (scn->observer == SCN_OBSERVER_LOCAL ? 1 : 2);
    int rc;
#define ITEM(ID, IDX, VAL, KEY)                                                                    \
    do {                                                                                           \
        items[n].id = (ID);                                                                        \
        items[n].index = (IDX);                                                                    \
        items[n].value = (VAL);                                                                    \
        items[n].key = (KEY);                                                                      \
        n++;                                                                                       \
    } while (0)
    if (fabs(period_us - floor(period_us + 0.5)) > 1e-6) {
        snprintf(err, err_len, "control.rate_hz: the period 1e6/rate_hz = %.6g us must be a whole number of microseconds",
                 period_us);
        return MEHAS_ERR_RANGE;
    }
    mehas_params_default(p);
    ITEM(MEHAS_PARAM_NODE_ID, 0, (double)(i + 1), "topology.adjacency (node id)");
    ITEM(MEHAS_PARAM_PERIOD_US, 0, floor(period_us + 0.5), "control.rate_hz");
    ITEM(MEHAS_PARAM_CONSENSUS_DIVIDER, 0, (double)scn->consensus_divider, "control.consensus_rate_hz");
    ITEM(MEHAS_PARAM_LINEARIZATION, 0, scn->linearization == SCN_LIN_NAIVE ? 1.0 : 0.0, "control.linearization");
    ITEM(MEHAS_PARAM_OBSERVER, 0, (double)obs, "control.observer");
    for (k = 0; k < 6; k++) {
        static const char *const names[6] = {"plant.theta[0]", "plant.theta[1]", "plant.theta[2]",
                                              "plant.theta[3]", "plant.theta[4]", "plant.theta[5]"};
        static const char *const nom_names[6] = {"control.theta_nominal (theta1)", "control.theta_nominal (theta2)",
                                                  "control.theta_nominal (theta3)", "control.theta_nominal (theta4)",
                                                  "control.theta_nominal (theta5)", "control.theta_nominal (theta6)"};
        /* the controller's model: control.theta_nominal, which defaults to the plant's theta */
        ITEM((mehas_param_id_t)(MEHAS_PARAM_THETA1 + k), 0, scn->theta_nominal[i][k],
             scn->theta_nominal_given ? nom_names[k] : names[k]);
    }
    ITEM(MEHAS_PARAM_SUPPLY_PRESSURE_PA, 0, scn->plant.supply_pressure_Pa, "plant.supply_pressure_Pa");
    ITEM(MEHAS_PARAM_PISTON_AREA_M2, 0, scn->plant.piston_area_m2, "plant.piston_area_m2");
    for (k = 0; k < 3; k++) {
        ITEM((mehas_param_id_t)(MEHAS_PARAM_KP0 + k), 0, scn->Kp[k], scn->Kp_from_poles ? "control.poles" : "control.Kp");
        ITEM((mehas_param_id_t)(MEHAS_PARAM_KV0 + k), 0, scn->Kv[k], "control.P");
    }
    ITEM(MEHAS_PARAM_C, 0, scn->c, "control.c");
    ITEM(MEHAS_PARAM_QD, 0, scn->Qd[i], "control.Qd");
    ITEM(MEHAS_PARAM_MD, 0, scn->Md[i], "control.Md");
    ITEM(MEHAS_PARAM_LOCAL_GAIN_PER_S, 0, scn->local_observer_gain_per_s, "control.local_observer_gain_per_s");
    ITEM(MEHAS_PARAM_VALVE_LIMIT_V, 0, scn->valve_limit_V, "control.valve_limit_V");
    ITEM(MEHAS_PARAM_SQRT_MARGIN_PA, 0, scn->sqrt_margin_Pa, "control.sqrt_margin_Pa");
    ITEM(MEHAS_PARAM_NBR_TIMEOUT_US, 0, floor(scn->neighbour_timeout_s * 1e6 + 0.5), "control.neighbour_timeout_s");
    ITEM(MEHAS_PARAM_VEL_EST_BW_RAD_S, 0, scn->velocity_estimated ? scn->velocity_bandwidth_rad_s : 0.0,
         "sensors.velocity_bandwidth_rad_s");
    ITEM(MEHAS_PARAM_VEL_EST_ZETA, 0, scn->velocity_zeta, "sensors.velocity_zeta");
    for (j = 0; j < scn->n_nodes; j++) {
        if (j == i || scn->adjacency[i][j] <= 0.0) {
            continue;
        }
        if (nb >= MEHAS_MAX_NEIGHBOURS) {
            snprintf(err, err_len, "topology.adjacency: node %zu has more than %u neighbours (the core's table)",
                     i + 1, (unsigned)MEHAS_MAX_NEIGHBOURS);
            return MEHAS_ERR_RANGE;
        }
        ITEM(MEHAS_PARAM_NBR_ID, (uint32_t)nb, (double)(j + 1), "topology.adjacency");
        ITEM(MEHAS_PARAM_NBR_WEIGHT, (uint32_t)nb, scn->adjacency[i][j], "topology.adjacency");
        nb++;
    }
#undef ITEM
    for (k = 0; k < n; k++) {
        rc = mehas_params_set(p, items[k].id, items[k].index, f32_bits(items[k].value));
        if (rc != MEHAS_OK) {
            const mehas_param_info_t *info = mehas_param_info(items[k].id);
            snprintf(err, err_len, "%s: %.9g rejected by the controller core (parameter %s): %s", items[k].key,
                     items[k].value, info ? info->name : "?", mehas_err_str(rc));
            return rc;
        }
    }
    return MEHAS_OK;
}

typedef struct {
    mehas_state_msg_t msg;
    int valid;
} pending_t;

int sil_run(const scenario_t *scn, const mehas_core_vt_t *core, uint64_t n_periods, sil_row_fn row_fn, void *user,
            char *err, size_t err_len)
{
    const size_t n = scn->n_nodes;
    const unsigned delay = scn->neighbour_delay_periods;
    const size_t ring = (size_t)delay + 1u;
    const double T = 1.0 / scn->rate_hz;
    eha_plant_t *plant = NULL;
    eha_sensors_t sens;
    int sens_ideal;
    unsigned char *ctl = NULL;
    pending_t *pend = NULL; /* [ring][n] */
    double u[EHA_MAX_NODES], dh[EHA_MAX_NODES], lat_s[EHA_MAX_NODES];
    uint32_t flags[EHA_MAX_NODES];
    size_t i, j;
    uint64_t k;
    int result = -1;

    if (n_periods == 0) {
        n_periods = (uint64_t)llround(scn->duration_s * scn->rate_hz);
    }
    plant = calloc(1, sizeof *plant);
    ctl = calloc(n, core->ctl_size);
    pend = calloc(ring * n, sizeof *pend);
    if (plant == NULL || ctl == NULL || pend == NULL) {
        snprintf(err, err_len, "out of memory");
        goto done;
    }
    if (eha_plant_init(plant, n, &scn->plant, &scn->load, (const double(*)[3])scn->x0) != 0) {
        snprintf(err, err_len, "initial.x: a state is outside the plant's physical bounds");
        goto done;
    }
    eha_sensors_init(&sens, scn->sensor_quantum, scn->sensor_noise, scn->sensor_seed, scn->sensor_force_from_pressures,
                     scn->sensor_pressure_quantum_Pa, scn->sensor_pressure_noise_Pa, &scn->plant);
    sens.velocity_absent = scn->velocity_estimated; /* the node estimates it: the bench sends none */
    sens_ideal = eha_sensors_ideal(&sens);
    for (i = 0; i < n; i++) {
        lat_s[i] = scn->compute_latency_us * 1e-6;
    }
    for (i = 0; i < n; i++) {
        mehas_params_t p;
        void *c = ctl + i * core->ctl_size;
        int rc = sil_node_params(scn, i, &p, err, err_len);
        if (rc != MEHAS_OK) {
            goto done;
        }
        rc = core->init(c);
        if (rc == MEHAS_OK) {
            rc = core->configure(c, &p);
        }
        if (rc == MEHAS_OK) {
            rc = core->reset(c);
        }
        if (rc != MEHAS_OK) {
            snprintf(err, err_len, "control: node %zu: parameter set rejected by the controller core: %s%s", i + 1,
                     mehas_err_str(rc),
                     rc == MEHAS_ERR_CONFIG ? " (Kp not Hurwitz, observer gain * period too large, velocity estimator 2 zeta w T or w T > 0.5, sqrt margin >= ps,"
                                              " or a repeated neighbour)"
                                            : "");
            goto done;
        }
    }

    for (k = 0; k < n_periods; k++) {
        const uint32_t tick = (uint32_t)k;
        sil_row_t row;
        /* deliver what was broadcast `delay` periods ago */
        if (k >= delay) {
            pending_t *slot = &pend[(size_t)((k - delay) % ring) * n];
            for (j = 0; j < n; j++) {
                if (!slot[j].valid) {
                    continue;
                }
                for (i = 0; i < n; i++) {
                    if (i != j && scn->adjacency[i][j] > 0.0) {
                        (void)core->nbr_update(ctl + i * core->ctl_size, &slot[j].msg);
                    }
                }
                slot[j].valid = 0;
            }
        }
        for (i = 0; i < n; i++) {
            mehas_sensors_t s;
            mehas_output_t out;
            mehas_state_msg_t msg;
            pending_t *slot = &pend[(size_t)(k % ring) * n + i];
            {
                /* the bench's sensors, the same model and noise sequence as the emulator's */
                double meas[3];
                const double *xs = plant->x[i];
                if (!sens_ideal) {
                    eha_sensors_measure(&sens, plant->x[i], meas);
                    xs = meas;
                }
                s.x1_m_q24 = sil_q(xs[0], MEHAS_Q_X1);
                s.x2_m_s_q24 = sil_q(xs[1], MEHAS_Q_X2);
                s.x3_N_q11 = sil_q(xs[2], MEHAS_Q_X3);
            }
            mehas_sensors_quantize(&s); /* exactly what the I/O bus carries in HIL */
            if (core->step(ctl + i * core->ctl_size, tick, &s, &out, &msg) != MEHAS_OK) {
                snprintf(err, err_len, "node %zu: controller step failed at period %llu", i + 1, (unsigned long long)k);
                goto done;
            }
            mehas_state_msg_quantize(&msg); /* exactly what the field bus carries */
            slot->msg = msg;
            slot->valid = out.broadcast_due != 0u;
            {
                mehas_valve_wire_t vw;
                vw.u_V_q24 = out.u_V_q24;
                vw.dhat_m_s2_q16 = out.dhat_m_s2_q16;
                vw.limit_flags = 0u;
                mehas_valve_quantize(&vw); /* and the I/O bus's valve command */
                u[i] = sil_unq(vw.u_V_q24, MEHAS_Q_U);
                dh[i] = sil_unq(vw.dhat_m_s2_q16, MEHAS_Q_Z3);
            }
            flags[i] = out.limit_flags;
        }
        row.t_s = (double)k * T;
        row.n_nodes = n;
        row.x = (const double(*)[3])plant->x;
        row.u_V = u;
        row.dhat_m_s2 = dh;
        row.limit_flags = flags;
        if (row_fn != NULL && row_fn(user, &row) != 0) {
            break;
        }
        /* the commands take effect control.compute_latency_us into the period (0: at its start) */
        eha_plant_advance_latency(plant, T, scn->plant_substeps, lat_s, u);
    }
    result = 0;
done:
    free(plant);
    free(ctl);
    free(pend);
    return result;
}
