/* mehas_traj.c - see mehas/mehas_traj.h. Integer only: compiled into both numeric builds unchanged. */
#include "mehas/mehas.h"
#include "mehas/mehas_traj.h"

#define TRAJ_MAX_SEGMENT (1u << 28) /* half periods per segment */
#define TRAJ_MAX_SHIFT 62          /* right shift of the evaluation's products */

/* ---- an unsigned pseudo-float for configure time: value = m 2^e, m in [2^31, 2^32) or 0 ------ */
typedef struct {
    uint32_t m;
    int32_t e;
} pf_t;

/* Normalizes v 2^e, rounding to nearest (ties up). Bounded: at most 64 shifts. */
static pf_t pf_norm(uint64_t v, int32_t e)
{
    pf_t r;
    uint32_t s = 0u;
    if (v == 0u) {
        r.m = 0u;
        r.e = 0;
        return r;
    }
    while ((v >> s) >= ((uint64_t)1u << 32)) {
        s++;
    }
    if (s > 0u) {
        v = (v + ((uint64_t)1u << (s - 1u))) >> s;
        e += (int32_t)s;
        if (v >= ((uint64_t)1u << 32)) {
            v >>= 1;
            e++;
        }
    }
    while (v < ((uint64_t)1u << 31)) {
        v <<= 1;
        e--;
    }
    r.m = (uint32_t)v;
    r.e = e;
    return r;
}

static pf_t pf_u64(uint64_t v)
{
    return pf_norm(v, 0);
}

/* |value| of a binary32 pattern (zero and subnormals give 0). */
static pf_t pf_f32(uint32_t bits)
{
    const uint32_t ex = (bits >> 23) & 0xFFu;
    if (ex == 0u) {
        return pf_u64(0u);
    }
    return pf_norm((uint64_t)((bits & 0x7FFFFFu) | 0x800000u), (int32_t)ex - 150);
}

static pf_t pf_mul(pf_t a, pf_t b)
{
    if (a.m == 0u || b.m == 0u) {
        return pf_u64(0u);
    }
    return pf_norm((uint64_t)a.m * b.m, a.e + b.e);
}

/* a / b, b != 0, rounded to nearest. */
static pf_t pf_div(pf_t a, pf_t b)
{
    uint64_t num, q, rem;
    if (a.m == 0u || b.m == 0u) {
        return pf_u64(0u);
    }
    num = (uint64_t)a.m << 31;
    q = num / b.m;
    rem = num - q * b.m;
    if (2u * rem >= b.m) {
        q++;
    }
    return pf_norm(q, a.e - 31 - b.e);
}

static pf_t pf_shift(pf_t a, int32_t s)
{
    if (a.m != 0u) {
        a.e += s;
    }
    return a;
}

/* round(value 2^s) into *out; -1 when it exceeds max. */
static int pf_to_u64(pf_t a, int32_t s, uint64_t max, uint64_t *out)
{
    const int32_t sh = a.e + s;
    uint64_t v;
    if (a.m == 0u || sh < -33) {
        *out = 0u;
        return 0;
    }
    if (sh >= 31) {
        return -1; /* >= 2^62 */
    }
    if (sh >= 0) {
        v = (uint64_t)a.m << (uint32_t)sh;
    } else {
        v = ((uint64_t)a.m + ((uint64_t)1u << (uint32_t)(-sh - 1))) >> (uint32_t)(-sh);
    }
    if (v > max) {
        return -1;
    }
    *out = v;
    return 0;
}

static int pf_to_i32(pf_t a, int32_t s, int32_t *out)
{
    uint64_t v;
    if (pf_to_u64(a, s, 0x7FFFFFFFu, &v) != 0) {
        return -1;
    }
    *out = (int32_t)v;
    return 0;
}

/* ---- the quarter-wave sine, Q30 --------------------------------------------------------------- */

/* round(x / 2^s) for signed x, half away from zero (no right shift of a negative value). */
static int64_t rshift_round(int64_t x, uint32_t s)
{
    const int64_t half = (int64_t)1 << (s - 1u);
    return (x >= 0) ? ((x + half) >> s) : -((-x + half) >> s);
}

/* (pi/2)^(2k+1) / (2k+1)! (-1)^k in Q30, k = 0..7: the Taylor series of sin(pi u / 2); the first
 * term left out is below 7e-12 on u in [0, 1]. */
static const int64_t k_sin_q30[8] = {1686629713, -693598668, 85569306, -5026995, 172272, -3864, 61, -1};

int32_t mehas_traj_sin_q30(uint32_t phase_q32)
{
    const uint32_t quadrant = phase_q32 >> 30;
    uint32_t x = phase_q32 & 0x3FFFFFFFu; /* Q30 fraction of the quarter turn */
    int64_t u, u2, acc;
    uint32_t k;
    if ((quadrant & 1u) != 0u) {
        x = 0x40000000u - x; /* sin(pi/2 (1 - u)): in (0, 2^30] */
    }
    u = (int64_t)x;
    u2 = rshift_round(u * u, 30);
    acc = k_sin_q30[7];
    for (k = 7u; k > 0u; k--) { /* Horner, Q30; bounded */
        acc = k_sin_q30[k - 1u] + rshift_round(acc * u2, 30);
    }
    acc = rshift_round(acc * u, 30);
    if (acc > 0x40000000) {
        acc = 0x40000000;
    }
    return (int32_t)((quadrant >= 2u) ? -acc : acc);
}

/* a * s_q30, rounded, saturated to int32. */
static int32_t mul_q30(int32_t a, int32_t s_q30)
{
    int64_t v = rshift_round((int64_t)a * s_q30, 30);
    if (v > 0x7FFFFFFF) {
        v = 0x7FFFFFFF;
    } else if (v < -0x7FFFFFFF) {
        v = -0x7FFFFFFF;
    }
    return (int32_t)v;
}

/* ---- configure ------------------------------------------------------------------------------- */

static int traj_sine(mehas_traj_t *t, const uint32_t p[4], uint32_t period_us)
{
    /* 2 pi = 3373259426 2^-29 */
    pf_t two_pi, amp, f, w, ak, off;
    uint64_t step;
    int32_t off_q24;
    uint32_t k;
    static const int32_t q[4] = {MEHAS_Q_X1, MEHAS_Q_X2, MEHAS_Q_Z3, MEHAS_Q_S};
    two_pi.m = 3373259426u;
    two_pi.e = -29;
    amp = pf_f32(p[0]);
    f = pf_f32(p[1]);
    off = pf_f32(p[2]);
    if (f.m == 0u || (p[0] & 0x80000000u) != 0u) {
        return MEHAS_ERR_CONFIG;
    }
    /* step = f h 2^32 = f period_us 2^31 / 1e6 turns Q32 per half period; f T <= 1/4 */
    if (pf_to_u64(pf_div(pf_shift(pf_mul(f, pf_u64(period_us)), 31), pf_u64(1000000u)), 0, 1u << 29, &step) != 0 ||
        step == 0u) {
        return MEHAS_ERR_CONFIG;
    }
    w = pf_mul(f, two_pi);
    ak = amp;
    for (k = 0; k < 4u; k++) {
        if (pf_to_i32(ak, q[k], &t->amp[k]) != 0) {
            return MEHAS_ERR_CONFIG;
        }
        ak = pf_mul(ak, w);
    }
    if (pf_to_i32(off, MEHAS_Q_X1, &off_q24) != 0 || (int64_t)off_q24 + t->amp[0] > 0x7FFFFFFF) {
        return MEHAS_ERR_CONFIG;
    }
    t->off_m_q24 = ((p[2] & 0x80000000u) != 0u) ? -off_q24 : off_q24;
    t->step_q32 = (uint32_t)step;
    return MEHAS_OK;
}

/* value (a pseudo-float) as a mantissa and the exponent that makes value * n_max <= 2^62, for the
 * products value * n (n <= n_max) in the evaluation */
static int scaled(pf_t value, pf_t bound, uint64_t *m_out, int32_t *e_out)
{
    /* bound < 2^(bound.e + 32); value 2^s with s = 30 - bound.e keeps value * n below 2^62 */
    const int32_t s = 30 - bound.e;
    uint64_t v;
    if (s - 24 > TRAJ_MAX_SHIFT || s < 24 || pf_to_u64(value, s, (uint64_t)1u << 62, &v) != 0) {
        return -1;
    }
    *m_out = v;
    *e_out = s;
    return 0;
}

static int traj_trapezoid(mehas_traj_t *t, const uint32_t p[4], uint32_t period_us)
{
    const pf_t d = pf_f32(p[0]), v = pf_f32(p[1]), a = pf_f32(p[2]), dwell = pf_f32(p[3]);
    const pf_t two_e6 = pf_u64(2000000u), per = pf_u64(period_us);
    uint64_t na, nm, nd, vel_q24;
    int32_t acc_q16;
    pf_t vh, k2, k1, vel, acc, da;
    if (d.m == 0u || v.m == 0u || a.m == 0u || (p[1] & 0x80000000u) != 0u || (p[2] & 0x80000000u) != 0u ||
        (p[3] & 0x80000000u) != 0u) {
        return MEHAS_ERR_CONFIG;
    }
    /* Na = round(v / (a h)), Nm = round(|D| / (v h)), Nd = round(dwell / h), h = period_us / 2e6 */
    if (pf_to_u64(pf_div(pf_mul(v, two_e6), pf_mul(a, per)), 0, TRAJ_MAX_SEGMENT, &na) != 0 ||
        pf_to_u64(pf_div(pf_mul(d, two_e6), pf_mul(v, per)), 0, TRAJ_MAX_SEGMENT, &nm) != 0 ||
        pf_to_u64(pf_div(pf_mul(dwell, two_e6), per), 0, TRAJ_MAX_SEGMENT, &nd) != 0 || na == 0u || nm < na) {
        return MEHAS_ERR_CONFIG;
    }
    vh = pf_div(d, pf_u64(nm));                               /* v' h = |D| / Nm  [m per half period] */
    k2 = pf_div(vh, pf_u64(2u * na));                         /* a' h^2 / 2 = v' h / (2 Na)           */
    k1 = pf_div(pf_mul(vh, two_e6), pf_mul(per, pf_u64(na))); /* a' h = v' / Na  [m/s per half period] */
    vel = pf_mul(k1, pf_u64(na));                             /* v'                                   */
    acc = pf_div(pf_mul(k1, two_e6), per);                    /* a' = (a' h) / h                      */
    da = pf_mul(k2, pf_u64(na * na));                         /* a' h^2 Na^2 / 2: the ramp's distance  */
    if (pf_to_i32(d, MEHAS_Q_X1, &t->d_m_q24) != 0 || pf_to_i32(da, MEHAS_Q_X1, &t->da_m_q24) != 0 ||
        pf_to_u64(vel, MEHAS_Q_X2, 0x7FFFFFFFu, &vel_q24) != 0 || pf_to_i32(acc, MEHAS_Q_Z3, &acc_q16) != 0 ||
        scaled(k2, da, &t->k2_m, &t->k2_e) != 0 || scaled(k1, vel, &t->k1_m, &t->k1_e) != 0 ||
        scaled(vh, d, &t->vh_m, &t->vh_e) != 0) {
        return MEHAS_ERR_CONFIG;
    }
    t->acc_m = (uint32_t)acc_q16;
    t->acc_e = MEHAS_Q_Z3;
    t->na = (uint32_t)na;
    t->nc = (uint32_t)(nm - na);
    t->nd = (uint32_t)nd;
    t->n_cycle = 2u * (2u * t->na + t->nc + t->nd);
    t->sign = (int8_t)(((p[0] & 0x80000000u) != 0u) ? -1 : 1);
    return MEHAS_OK;
}

int mehas_traj_configure(mehas_traj_t *t, uint32_t kind, const uint32_t p_f32[4], uint32_t period_us)
{
    mehas_traj_t n;
    uint32_t i;
    int rc = MEHAS_OK;
    if (t == 0 || p_f32 == 0 || kind > (uint32_t)MEHAS_TRAJ_TRAPEZOID || period_us == 0u || period_us > 1000000u) {
        return MEHAS_ERR_ARG;
    }
    {
        unsigned char *b = (unsigned char *)&n;
        for (i = 0; i < (uint32_t)sizeof n; i++) {
            b[i] = 0u;
        }
    }
    n.kind = (uint8_t)kind;
    n.sign = 1;
    if (kind == (uint32_t)MEHAS_TRAJ_SINE) {
        rc = traj_sine(&n, p_f32, period_us);
    } else if (kind == (uint32_t)MEHAS_TRAJ_TRAPEZOID) {
        rc = traj_trapezoid(&n, p_f32, period_us);
    }
    if (rc == MEHAS_OK) {
        *t = n;
    }
    return rc;
}

/* ---- evaluate -------------------------------------------------------------------------------- */

/* round(m n / 2^(e - 24)): a Q24 value from a scaled constant (m n <= 2^62 by construction, and
 * the result fits int32 since it is at most the segment's end value, checked at configure) */
static int32_t scaled_q24(uint64_t m, int32_t e, uint64_t n)
{
    const uint32_t s = (uint32_t)(e - 24);
    const uint64_t v = m * n;
    return (int32_t)((s == 0u) ? v : ((v + ((uint64_t)1u << (s - 1u))) >> s));
}

static void eval_trapezoid(const mehas_traj_t *t, uint32_t tick, uint32_t half, mehas_ref_t *out)
{
    const uint32_t half_cycle = t->n_cycle / 2u;
    uint32_t k = 2u * (tick % t->n_cycle) + half; /* < 2 n_cycle <= 2^32 */
    int back = 0;
    int32_t r, rd, rdd;
    if (k >= t->n_cycle) {
        k -= t->n_cycle;
    }
    if (k >= half_cycle) {
        k -= half_cycle;
        back = 1;
    }
    if (k < t->na) { /* ramp up */
        r = scaled_q24(t->k2_m, t->k2_e, (uint64_t)k * k);
        rd = scaled_q24(t->k1_m, t->k1_e, k);
        rdd = (int32_t)t->acc_m;
    } else if (k < t->na + t->nc) { /* cruise */
        r = t->da_m_q24 + scaled_q24(t->vh_m, t->vh_e, k - t->na);
        rd = scaled_q24(t->k1_m, t->k1_e, t->na);
        rdd = 0;
    } else if (k < 2u * t->na + t->nc) { /* ramp down: j half periods to go */
        const uint32_t j = 2u * t->na + t->nc - k;
        r = t->d_m_q24 - scaled_q24(t->k2_m, t->k2_e, (uint64_t)j * j);
        rd = scaled_q24(t->k1_m, t->k1_e, j);
        rdd = -(int32_t)t->acc_m;
    } else { /* dwell */
        r = t->d_m_q24;
        rd = 0;
        rdd = 0;
    }
    if (back) {
        r = t->d_m_q24 - r;
        rd = -rd;
        rdd = -rdd;
    }
    out->r_m_q24 = t->sign * r;
    out->rd_m_s_q24 = t->sign * rd;
    out->rdd_m_s2_q16 = t->sign * rdd;
    out->rddd_m_s3_q8 = 0;
}

void mehas_traj_eval(const mehas_traj_t *t, uint32_t tick, uint32_t half, mehas_ref_t *out)
{
    if (t->kind == (uint8_t)MEHAS_TRAJ_SINE) {
        const uint32_t phase = (2u * tick + half) * t->step_q32; /* modulo 2^32: whole turns drop out */
        const int32_t s = mehas_traj_sin_q30(phase), c = mehas_traj_sin_q30(phase + 0x40000000u);
        int64_t r = (int64_t)t->off_m_q24 + mul_q30(t->amp[0], s);
        out->r_m_q24 = (int32_t)r; /* |offset| + A fits (configure) */
        out->rd_m_s_q24 = mul_q30(t->amp[1], c);
        out->rdd_m_s2_q16 = -mul_q30(t->amp[2], s);
        out->rddd_m_s3_q8 = -mul_q30(t->amp[3], c);
    } else if (t->kind == (uint8_t)MEHAS_TRAJ_TRAPEZOID) {
        eval_trapezoid(t, tick, half, out);
    } else {
        out->r_m_q24 = 0;
        out->rd_m_s_q24 = 0;
        out->rdd_m_s2_q16 = 0;
        out->rddd_m_s3_q8 = 0;
    }
}
