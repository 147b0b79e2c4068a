/* mehas_vel_est.c - velocity from position, integer only (see mehas_vel_est.h). */
#include "mehas/mehas_vel_est.h"

/* Arithmetic right shift of negative values is implementation-defined in C99; needed here. */
typedef char mehas_vel_asr_check_[((-8 >> 1) == -4) ? 1 : -1];

#define VEL_GUARD 16                        /* Q40 = Q24 + 16 guard bits */
#define Q40_MAX ((int64_t)INT32_MAX * 65536) /* the int32 range of a Q24 value, held in Q40 */
#define Q40_MIN ((int64_t)INT32_MIN * 65536)
/* xh may run past the input's range (an overshoot after a jump) so that e keeps its sign and the
 * loop recovers; 2^61 in Q40 (about 2e6 m) leaves room for every addition below. */
#define XH_MAX ((int64_t)1 << 61)

static int32_t sat32(int64_t v, int *flag)
{
    if (v > INT32_MAX) {
        *flag = 1;
        return INT32_MAX;
    }
    if (v < INT32_MIN) {
        *flag = 1;
        return INT32_MIN;
    }
    return (int32_t)v;
}

static int64_t sat_q40(int64_t v, int *flag)
{
    if (v > Q40_MAX) {
        *flag = 1;
        return Q40_MAX;
    }
    if (v < Q40_MIN) {
        *flag = 1;
        return Q40_MIN;
    }
    return v;
}

/* Q40 -> Q24, round to nearest (ties up); the argument is within the Q40 bounds, so it fits. */
static int32_t q40_to_q24(int64_t v)
{
    return (int32_t)((v + ((int64_t)1 << (VEL_GUARD - 1))) >> VEL_GUARD);
}

/* Adds two values that are each inside the Q40 bounds (|a|, |b| < 2^47): no int64 overflow. */
static int64_t add_q40(int64_t a, int64_t b, int *flag)
{
    return sat_q40(a + b, flag);
}

/* xh + dx with |xh| <= 2^61 and |dx| < 2^48, kept within +-2^61. */
static int64_t add_xh(int64_t xh, int64_t dx, int *flag)
{
    const int64_t v = xh + dx;
    if (v > XH_MAX) {
        *flag = 1;
        return XH_MAX;
    }
    if (v < -XH_MAX) {
        *flag = 1;
        return -XH_MAX;
    }
    return v;
}

int mehas_vel_est_configure(mehas_vel_est_t *est, uint32_t bandwidth_rad_s, uint32_t zeta_q16,
                            uint32_t period_us)
{
    uint64_t k1_num;
    uint64_t k2_num;
    uint64_t wt_q16;
    if (est == 0 || bandwidth_rad_s < 1u || bandwidth_rad_s > 100000u || zeta_q16 < 1u ||
        zeta_q16 > 262144u || period_us < 1u || period_us > 500000u) {
        return MEHAS_ERR_ARG;
    }
    /* w T in Q16: w * period_us * 2^16 / 1e6 (< 2^33 * 2^16 / 1e6: fits) */
    wt_q16 = ((uint64_t)bandwidth_rad_s * period_us * 65536u + 500000u) / 1000000u;
    /* k1 = 2 zeta w T in Q31 = 2 * zeta_q16 * (w T)_q16 * 2^31 / 2^32 = zeta_q16 * wt_q16 (exactly,
     * up to the rounding of wt_q16); checked <= 0.5 before narrowing */
    k1_num = (uint64_t)zeta_q16 * wt_q16;
    /* k2 = w^2 T in Q16: w * (w T)_q16 */
    k2_num = (uint64_t)bandwidth_rad_s * wt_q16;
    if (wt_q16 > 32768u || k1_num > ((uint64_t)1 << 30) || k1_num == 0u || k2_num > (uint64_t)INT32_MAX ||
        k2_num == 0u) {
        return MEHAS_ERR_CONFIG;
    }
    est->k1_q31 = (int32_t)k1_num;
    est->k2_q16 = (int32_t)k2_num;
    est->t_q32 = (int64_t)((((uint64_t)period_us << 32) + 500000u) / 1000000u);
    mehas_vel_est_reset(est);
    return MEHAS_OK;
}

void mehas_vel_est_reset(mehas_vel_est_t *est)
{
    if (est == 0) {
        return;
    }
    est->xh_q40 = 0;
    est->vh_q40 = 0;
    est->primed = 0;
    est->saturated = 0;
}

int32_t mehas_vel_est_step(mehas_vel_est_t *est, int32_t x_m_q24)
{
    int32_t e_q24;
    int32_t vh_q24;
    int64_t dx_q40;
    int sat = 0;
    if (est == 0) {
        return 0;
    }
    if (!est->primed) {
        est->xh_q40 = (int64_t)x_m_q24 * 65536;
        est->vh_q40 = 0;
        est->primed = 1;
        return 0;
    }
    /* e = x - xh, formed in Q40 (|x| < 2^47, |xh| <= 2^61: no overflow), rounded to Q24 (ties up)
     * and saturated to int32 */
    e_q24 = sat32((((int64_t)x_m_q24 * 65536 - est->xh_q40) + ((int64_t)1 << 15)) >> 16, &sat);
    /* T vh: vh rounded to Q24 (int32) times T in Q32 (< 2^31 for T <= 0.5 s) is Q56 (< 2^62);
     * shifted by 16 to Q40, rounding to nearest */
    vh_q24 = q40_to_q24(est->vh_q40);
    dx_q40 = ((int64_t)vh_q24 * est->t_q32 + ((int64_t)1 << 15)) >> 16;
    /* k1 e: Q24 * Q31 = Q55 (< 2^62), shifted by 15 to Q40 */
    dx_q40 += ((int64_t)e_q24 * est->k1_q31 + ((int64_t)1 << 14)) >> 15;
    est->xh_q40 = add_xh(est->xh_q40, sat_q40(dx_q40, &sat), &sat);
    /* k2 e: Q24 * Q16 = Q40 directly (< 2^62) */
    est->vh_q40 = add_q40(est->vh_q40, sat_q40((int64_t)e_q24 * est->k2_q16, &sat), &sat);
    if (sat) {
        est->saturated = 1;
    }
    return q40_to_q24(est->vh_q40);
}
