/* mehas_params.c - the one parameter path into the core.
 *
 * Values are IEEE-754 binary32 bit patterns, validated here with integer operations only
 * (finite, integer where required, inside [min, max]), so both numeric builds accept and reject
 * exactly the same values and the fixed build carries no floating-point code.
 */
#include "mehas/mehas.h"
#include "mehas_params_internal.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

/* Bounds are binary32 bit patterns; the comment gives the value (checked by tests/c/test_core.c). */
static const mehas_param_info_t param_table[MEHAS_PARAM_COUNT] = {
    [MEHAS_PARAM_NODE_ID] = {"node_id", "", 1, 1, 0x00000000u, 0x42FE0000u, 0x3F800000u}, /* [0, 127], default 1 */
    [MEHAS_PARAM_PERIOD_US] = {"period_us", "us", 1, 1, 0x41200000u, 0x47C35000u, 0x42C80000u}, /* [10, 100000], default 100 */
    [MEHAS_PARAM_CONSENSUS_DIVIDER] = {"consensus_divider", "", 1, 1, 0x3F800000u, 0x447A0000u, 0x3F800000u}, /* [1, 1000], default 1 */
    [MEHAS_PARAM_LINEARIZATION] = {"linearization", "", 1, 1, 0x00000000u, 0x3F800000u, 0x00000000u}, /* [0, 1], default 0 */
    [MEHAS_PARAM_OBSERVER] = {"observer", "", 1, 1, 0x00000000u, 0x40000000u, 0x3F800000u}, /* [0, 2], default 1 */
    [MEHAS_PARAM_THETA1] = {"theta1", "1/s^2", 1, 0, 0x00000000u, 0x4B189680u, 0x43FA0000u}, /* [0, 1e+07], default 500 */
    [MEHAS_PARAM_THETA2] = {"theta2", "1/s", 1, 0, 0x00000000u, 0x47C35000u, 0x42480000u}, /* [0, 100000], default 50 */
    [MEHAS_PARAM_THETA3] = {"theta3", "1/kg", 1, 0, 0x358637BDu, 0x447A0000u, 0x3F000000u}, /* [1e-06, 1000], default 0.5 */
    [MEHAS_PARAM_THETA4] = {"theta4", "N/m", 1, 0, 0x00000000u, 0x4E6E6B28u, 0x49097380u}, /* [0, 1e+09], default 563000 */
    [MEHAS_PARAM_THETA5] = {"theta5", "1/s", 1, 0, 0x00000000u, 0x47C35000u, 0x43AE0000u}, /* [0, 100000], default 348 */
    [MEHAS_PARAM_THETA6] = {"theta6", "N/(s*sqrt(Pa)*V)", 1, 0, 0x3A83126Fu, 0x4B189680u, 0x448D4000u}, /* [0.001, 1e+07], default 1130 */
    [MEHAS_PARAM_SUPPLY_PRESSURE_PA] = {"supply_pressure_Pa", "Pa", 1, 0, 0x461C4000u, 0x4EEE6B28u, 0x4A742400u}, /* [10000, 2e+09], default 4000000 */
    [MEHAS_PARAM_PISTON_AREA_M2] = {"piston_area_m2", "m^2", 1, 0, 0x33D6BF95u, 0x3F800000u, 0x3A00B674u}, /* [1e-07, 1], default 0.000491 */
    [MEHAS_PARAM_KP0] = {"kp0", "1/s^3", 1, 0, 0xCCBEBC20u, 0x00000000u, 0xC4160000u}, /* [-1e+08, 0], default -600 */
    [MEHAS_PARAM_KP1] = {"kp1", "1/s^2", 1, 0, 0xCB189680u, 0x00000000u, 0xC37A0000u}, /* [-1e+07, 0], default -250 */
    [MEHAS_PARAM_KP2] = {"kp2", "1/s", 1, 0, 0xC7C35000u, 0x00000000u, 0xC1E80000u}, /* [-100000, 0], default -29 */
    [MEHAS_PARAM_KV0] = {"kv0", "1/s^3", 1, 0, 0xCB189680u, 0x4B189680u, 0xC0C4B44Bu}, /* [-1e+07, 1e+07], default -6.147008547 */
    [MEHAS_PARAM_KV1] = {"kv1", "1/s^2", 1, 0, 0xCB189680u, 0x4B189680u, 0xC01D89D9u}, /* [-1e+07, 1e+07], default -2.461538462 */
    [MEHAS_PARAM_KV2] = {"kv2", "1/s", 1, 0, 0xCB189680u, 0x4B189680u, 0xBEB08B09u}, /* [-1e+07, 1e+07], default -0.3448107448 */
    [MEHAS_PARAM_C] = {"c", "", 1, 0, 0x00000000u, 0x461C4000u, 0x3F000000u}, /* [0, 10000], default 0.5 */
    [MEHAS_PARAM_QD] = {"qd", "", 1, 0, 0x00000000u, 0x461C4000u, 0x41200000u}, /* [0, 10000], default 10 */
    [MEHAS_PARAM_MD] = {"md", "1/s", 1, 0, 0x00000000u, 0x461C4000u, 0x40800000u}, /* [0, 10000], default 4 */
    [MEHAS_PARAM_LOCAL_GAIN_PER_S] = {"local_gain_per_s", "1/s", 1, 0, 0x3C23D70Au, 0x461C4000u, 0x42480000u}, /* [0.01, 10000], default 50 */
    [MEHAS_PARAM_VALVE_LIMIT_V] = {"valve_limit_V", "V", 1, 0, 0x3C23D70Au, 0x42C80000u, 0x41200000u}, /* [0.01, 100], default 10 */
    [MEHAS_PARAM_SQRT_MARGIN_PA] = {"sqrt_margin_Pa", "Pa", 1, 0, 0x3F800000u, 0x4E6E6B28u, 0x461C4000u}, /* [1, 1e+09], default 10000 */
    [MEHAS_PARAM_NBR_TIMEOUT_US] = {"nbr_timeout_us", "us", 1, 1, 0x00000000u, 0x4B189680u, 0x47435000u}, /* [0, 1e+07], default 50000 */
    [MEHAS_PARAM_NBR_ID] = {"nbr_id", "", MEHAS_MAX_NEIGHBOURS, 1, 0x00000000u, 0x437F0000u, 0x437F0000u}, /* [0, 255], default 255 */
    [MEHAS_PARAM_NBR_WEIGHT] = {"nbr_weight", "", MEHAS_MAX_NEIGHBOURS, 0, 0x00000000u, 0x461C4000u, 0x00000000u}, /* [0, 10000], default 0 */
    [MEHAS_PARAM_VEL_EST_BW_RAD_S] = {"vel_est_bw_rad_s", "rad/s", 1, 1, 0x00000000u, 0x47C35000u, 0x00000000u}, /* [0, 100000], default 0 (measured) */
    [MEHAS_PARAM_VEL_EST_ZETA] = {"vel_est_zeta", "", 1, 0, 0x3DCCCCCDu, 0x40800000u, 0x3F800000u}, /* [0.1, 4], default 1 */
};

const mehas_param_info_t *mehas_param_info(mehas_param_id_t id)
{
    if ((uint32_t)id >= (uint32_t)MEHAS_PARAM_COUNT) {
        return 0;
    }
    return &param_table[id];
}

/* Maps binary32 patterns to uint32 keys that order like the values (for finite values). */
static uint32_t f32_order_key(uint32_t bits)
{
    return ((bits & 0x80000000u) != 0u) ? ~bits : (bits | 0x80000000u);
}

int mehas_f32_is_finite(uint32_t bits)
{
    return ((bits >> 23) & 0xFFu) != 0xFFu;
}

int mehas_f32_is_integer(uint32_t bits)
{
    int32_t e = (int32_t)((bits >> 23) & 0xFFu) - 127;
    uint32_t frac = bits & 0x7FFFFFu;
    if ((bits & 0x7FFFFFFFu) == 0u) {
        return 1; /* +-0 */
    }
    if (e < 0) {
        return 0; /* 0 < |v| < 1 */
    }
    if (e >= 23) {
        return 1;
    }
    return (frac & ((1u << (23 - e)) - 1u)) == 0u;
}

int32_t mehas_f32_to_int(uint32_t bits)
{
    int32_t e = (int32_t)((bits >> 23) & 0xFFu) - 127;
    uint32_t m = (bits & 0x7FFFFFu) | 0x800000u;
    int32_t v;
    if (e < 0) {
        return 0;
    }
    if (e > 30) {
        e = 30; /* out of every integer parameter's range; callers validate first */
    }
    v = (e >= 23) ? (int32_t)(m << (e - 23)) : (int32_t)(m >> (23 - e));
    return ((bits & 0x80000000u) != 0u) ? -v : v;
}

int mehas_param_check(mehas_param_id_t id, uint32_t bits)
{
    const mehas_param_info_t *info = mehas_param_info(id);
    uint32_t key;
    if (info == 0) {
        return MEHAS_ERR_PARAM_ID;
    }
    if (!mehas_f32_is_finite(bits)) {
        return MEHAS_ERR_NOT_FINITE;
    }
    if (bits == 0x80000000u) {
        bits = 0u; /* -0 is 0 */
    }
    if (info->is_integer != 0u && !mehas_f32_is_integer(bits)) {
        return MEHAS_ERR_NOT_INTEGER;
    }
    key = f32_order_key(bits);
    if (key < f32_order_key(info->min_f32) || key > f32_order_key(info->max_f32)) {
        return MEHAS_ERR_RANGE;
    }
    if (id == MEHAS_PARAM_NBR_ID) {
        int32_t v = mehas_f32_to_int(bits);
        if (v > 127 && v != (int32_t)MEHAS_NBR_UNUSED) {
            return MEHAS_ERR_RANGE;
        }
    }
    return MEHAS_OK;
}

void mehas_params_default(mehas_params_t *p)
{
    uint32_t i;
    if (p == 0) {
        return;
    }
    for (i = 0; i < (uint32_t)MEHAS_PARAM_NBR_ID; i++) {
        p->scalar_f32[i] = param_table[i].default_f32;
    }
    for (i = 0; i < MEHAS_MAX_NEIGHBOURS; i++) {
        p->nbr_id_f32[i] = param_table[MEHAS_PARAM_NBR_ID].default_f32;
        p->nbr_weight_f32[i] = param_table[MEHAS_PARAM_NBR_WEIGHT].default_f32;
    }
    for (i = (uint32_t)MEHAS_PARAM_EXT_FIRST; i < (uint32_t)MEHAS_PARAM_COUNT; i++) {
        p->ext_f32[i - (uint32_t)MEHAS_PARAM_EXT_FIRST] = param_table[i].default_f32;
    }
}

static uint32_t *param_slot(mehas_params_t *p, mehas_param_id_t id, uint32_t index)
{
    if ((uint32_t)id >= (uint32_t)MEHAS_PARAM_COUNT) {
        return 0;
    }
    if (id == MEHAS_PARAM_NBR_ID || id == MEHAS_PARAM_NBR_WEIGHT) {
        if (index >= MEHAS_MAX_NEIGHBOURS) {
            return 0;
        }
        return (id == MEHAS_PARAM_NBR_ID) ? &p->nbr_id_f32[index] : &p->nbr_weight_f32[index];
    }
    if ((uint32_t)id >= (uint32_t)MEHAS_PARAM_EXT_FIRST) {
        return (index == 0u) ? &p->ext_f32[(uint32_t)id - (uint32_t)MEHAS_PARAM_EXT_FIRST] : 0;
    }
    return (index == 0u) ? &p->scalar_f32[id] : 0;
}

int mehas_params_set(mehas_params_t *p, mehas_param_id_t id, uint32_t index, uint32_t value_f32)
{
    uint32_t *slot;
    int rc;
    if (p == 0) {
        return MEHAS_ERR_ARG;
    }
    slot = param_slot(p, id, index);
    if (slot == 0) {
        return MEHAS_ERR_PARAM_ID;
    }
    rc = mehas_param_check(id, value_f32);
    if (rc != MEHAS_OK) {
        return rc;
    }
    *slot = (value_f32 == 0x80000000u) ? 0u : value_f32;
    return MEHAS_OK;
}

int mehas_params_get(const mehas_params_t *p, mehas_param_id_t id, uint32_t index,
                     uint32_t *value_f32)
{
    uint32_t *slot;
    if (p == 0 || value_f32 == 0) {
        return MEHAS_ERR_ARG;
    }
    slot = param_slot((mehas_params_t *)p, id, index); /* read only */
    if (slot == 0) {
        return MEHAS_ERR_PARAM_ID;
    }
    *value_f32 = *slot;
    return MEHAS_OK;
}
