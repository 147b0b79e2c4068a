/* sil_run.c - see sil_run.h. Links the real plant (sim/plant) and the real core (via its table);
 * each node's parameter set comes from the scenario through config/node_params.c. */
#include "sil_run.h"
#include "mehas_proto.h"
#include "eha_sensors.h"
#include "bus_scn.h"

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

typedef struct {
    mehas_state_msg_t msg;
    int valid;
} pending_t;

/* ---- the [bus] delivery (sim/bus/bus_net.h) ------------------------------------------------ */
typedef char sil_state_msg_fits_the_bus[sizeof(mehas_state_msg_t) <= BUSNET_PAYLOAD_MAX ? 1 : -1];

typedef struct {
    const mehas_core_vt_t *core;
    unsigned char *ctl;
} bus_deliver_ctx_t;

static void bus_deliver(void *user, size_t receiver, size_t sender, const void *payload)
{
    const bus_deliver_ctx_t *d = (const bus_deliver_ctx_t *)user;
    mehas_state_msg_t msg;
    (void)sender;
    memcpy(&msg, payload, sizeof msg);
    (void)d->core->nbr_update(d->ctl + receiver * d->core->ctl_size, &msg);
}

int sil_run(const scenario_t *scn, const mehas_core_vt_t *core, uint64_t n_periods, sil_row_fn row_fn, void *user,
            char *err, size_t err_len)
{
    return sil_run_bus(scn, core, n_periods, row_fn, user, NULL, err, err_len);
}

int sil_run_bus(const scenario_t *scn, const mehas_core_vt_t *core, uint64_t n_periods, sil_row_fn row_fn,
                void *user, busnet_report_t *bus_report, char *err, size_t err_len)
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
    busnet_t *bus = NULL;
    bus_deliver_ctx_t bus_ctx;
    int bus_oom = 0;

    if (n_periods == 0) {
        n_periods = (uint64_t)llround(scn->duration_s * scn->rate_hz);
    }
    plant = calloc(1, sizeof *plant);
    ctl = calloc(n, core->ctl_size);
    pend = calloc(ring * n, sizeof *pend);
    bus = busnet_from_scenario(scn, &bus_oom);
    bus_ctx.core = core;
    bus_ctx.ctl = ctl;
    if (bus_report != NULL) memset(bus_report, 0, sizeof *bus_report);
    if (plant == NULL || ctl == NULL || pend == NULL || bus_oom) {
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
        int rc = scenario_node_params(scn, i, &p, err, err_len);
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
        /* deliver what was broadcast `delay` periods ago, or what the bus delivers now */
        if (bus != NULL) {
            busnet_period(bus, k, bus_deliver, &bus_ctx);
        } else if (k >= delay) {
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
            if (bus != NULL && out.broadcast_due != 0u) {
                /* queued when the node has its output: compute_latency_us into the period */
                busnet_send(bus, i, k, (double)k * T + lat_s[i], &msg, sizeof msg);
            }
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
    if (bus != NULL && bus_report != NULL) busnet_report(bus, bus_report);
    busnet_free(bus);
    free(plant);
    free(ctl);
    free(pend);
    return result;
}
