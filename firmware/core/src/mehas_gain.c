/* mehas_gain.c - gain (parameter) arithmetic, run at configure time only.
 *
 * Fixed build: block floating point, value = m * 2^-e, |m| in [2^29, 2^30) or m = 0 (then e = 0).
 * Decoding an IEEE-754 binary32 pattern is exact (24-bit mantissa). Products, sums and inverses
 * keep 30 significant bits (relative error <= 2^-29). Integer-only: no floating-point code.
 * Float build: plain float32.
 */
#include "mehas_num.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

#ifdef MEHAS_NUMERIC_FIXED

#define GAIN_HI ((int64_t)1 << 30)
#define GAIN_LO ((int64_t)1 << 29)

/* Normalizes an int64 mantissa with exponent e into a gain. Bounded: at most 63 passes. */
static mehas_gain_t gain_norm(int64_t m, int32_t e)
{
    mehas_gain_t g;
    int neg = m < 0;
    int64_t a = neg ? -m : m;
    int i;
    if (a == 0) {
        g.m = 0;
        g.e = 0;
        return g;
    }
    for (i = 0; i < 63 && a >= GAIN_HI; i++) {
        /* round on the last shift only would be better; a 1-ulp bias at 2^-30 is negligible */
        a = (a + 1) >> 1;
        e--;
    }
    for (i = 0; i < 63 && a < GAIN_LO; i++) {
        a <<= 1;
        e++;
    }
    if (a >= GAIN_HI) { /* rounding carried into a new bit */
        a >>= 1;
        e--;
    }
    g.m = (int32_t)(neg ? -a : a);
    g.e = e;
    return g;
}

int mh_gain_from_f32(uint32_t bits, mehas_gain_t *g)
{
    uint32_t expo = (bits >> 23) & 0xFFu;
    uint32_t frac = bits & 0x7FFFFFu;
    int64_t m;
    if (expo == 0xFFu) {
        return MEHAS_ERR_NOT_FINITE;
    }
    if (expo == 0u) {
        /* zero or subnormal (< 1.2e-38): treated as zero */
        g->m = 0;
        g->e = 0;
        return MEHAS_OK;
    }
    m = (int64_t)(frac | 0x800000u); /* value = m * 2^(expo - 150) */
    if ((bits & 0x80000000u) != 0u) {
        m = -m;
    }
    *g = gain_norm(m, (int32_t)150 - (int32_t)expo);
    return MEHAS_OK;
}

mehas_gain_t mh_gain_mul(mehas_gain_t a, mehas_gain_t b)
{
    return gain_norm((int64_t)a.m * (int64_t)b.m, a.e + b.e);
}

mehas_gain_t mh_gain_add(mehas_gain_t a, mehas_gain_t b)
{
    int32_t d;
    int64_t am, bm;
    if (a.m == 0) {
        return b;
    }
    if (b.m == 0) {
        return a;
    }
    /* The smaller e is the larger magnitude; align the other one down to it. */
    if (a.e > b.e) {
        mehas_gain_t t = a;
        a = b;
        b = t;
    }
    d = b.e - a.e;
    am = (int64_t)a.m * 4; /* two guard bits */
    bm = (d > 40) ? 0 : ((int64_t)b.m * 4) >> d;
    return gain_norm(am + bm, a.e + 2);
}

mehas_gain_t mh_gain_neg(mehas_gain_t a)
{
    a.m = -a.m;
    return a;
}

mehas_gain_t mh_gain_inv(mehas_gain_t a)
{
    /* 1 / (m 2^-e) = (2^61 / m) * 2^(e - 61) */
    int64_t q;
    if (a.m == 0) {
        mehas_gain_t z = {0, 0};
        return z;
    }
    q = ((int64_t)1 << 61) / (int64_t)a.m;
    return gain_norm(q, 61 - a.e);
}

mehas_gain_t mh_gain_from_int(int32_t n)
{
    return gain_norm((int64_t)n, 0);
}

int mh_gain_sign(mehas_gain_t a)
{
    return (a.m > 0) ? 1 : ((a.m < 0) ? -1 : 0);
}

mehas_num_t mh_gain_to_sig(mehas_gain_t g, int32_t q)
{
    return mh_sat32(mh_shift64((int64_t)g.m, g.e - q));
}

#else /* float32 build */

int mh_gain_from_f32(uint32_t bits, mehas_gain_t *g)
{
    union { uint32_t u; float f; } pun; /* C99 TC3: reading another member reinterprets */
    if (((bits >> 23) & 0xFFu) == 0xFFu) {
        return MEHAS_ERR_NOT_FINITE;
    }
    pun.u = bits;
    *g = pun.f;
    return MEHAS_OK;
}

mehas_gain_t mh_gain_mul(mehas_gain_t a, mehas_gain_t b) { return a * b; }
mehas_gain_t mh_gain_add(mehas_gain_t a, mehas_gain_t b) { return a + b; }
mehas_gain_t mh_gain_neg(mehas_gain_t a) { return -a; }
mehas_gain_t mh_gain_inv(mehas_gain_t a) { return (a != 0.0f) ? 1.0f / a : 0.0f; }
mehas_gain_t mh_gain_from_int(int32_t n) { return (float)n; }
int mh_gain_sign(mehas_gain_t a) { return (a > 0.0f) ? 1 : ((a < 0.0f) ? -1 : 0); }
mehas_num_t mh_gain_to_sig(mehas_gain_t g, int32_t q) { (void)q; return g; }

#endif
