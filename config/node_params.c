/* node_params.c - see node_params.h. */
#include "node_params.h"
#include "mehas_core_vt.h" /* mehas_err_str */
#include "mehas_f32.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

typedef struct {
    mehas_param_id_t id;
    uint32_t index;
    double value;
    const char *key;
} param_item_t;

int scenario_node_params(const scenario_t *scn, size_t i, mehas_params_t *p, char *err, size_t err_len)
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
        rc = mehas_params_set(p, items[k].id, items[k].index, mehas_f32_bits(items[k].value));
        if (rc != MEHAS_OK) {
            const mehas_param_info_t *info = mehas_param_info(items[k].id);
            snprintf(err, err_len, "%s: %.9g rejected by the controller core (parameter %s): %s", items[k].key,
                     items[k].value, info ? info->name : "?", mehas_err_str(rc));
            return rc;
        }
    }
    return MEHAS_OK;
}

int node_params_entry(const mehas_params_t *p, size_t j, char *name, size_t name_len, double *value)
{
    uint32_t id;
    for (id = 0; id < (uint32_t)MEHAS_PARAM_COUNT; id++) {
        const mehas_param_info_t *info = mehas_param_info((mehas_param_id_t)id);
        uint32_t bits;
        if (j >= info->count) {
            j -= info->count;
            continue;
        }
        (void)mehas_params_get(p, (mehas_param_id_t)id, (uint32_t)j, &bits);
        if (info->count > 1)
            (void)snprintf(name, name_len, "%s[%u]", info->name, (unsigned)j);
        else
            (void)snprintf(name, name_len, "%s", info->name);
        *value = mehas_f32_value(bits);
        return 0;
    }
    return -1;
}
