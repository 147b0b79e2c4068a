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

/* Seed of the inverse square root (mh_rsqrt_gain): 1/sqrt(t) in Q15 for t in
 * [(i + 64) / 256, (i + 65) / 256), i = 0..191, the value with the least relative error over
 * the interval (2 r_lo r_hi / (r_lo + r_hi)): at most 2^-8.01 (t = 1/4). */
const uint16_t mh_rsqrt_seed[192] = {
    65282u, 64782u, 64293u, 63815u, 63347u, 62890u, 62442u, 62004u, 61575u, 61155u, 60743u, 60339u,
    59943u, 59555u, 59175u, 58802u, 58435u, 58076u, 57722u, 57376u, 57035u, 56701u, 56372u, 56049u,
    55731u, 55419u, 55112u, 54810u, 54513u, 54221u, 53933u, 53650u, 53371u, 53097u, 52827u, 52561u,
    52298u, 52040u, 51786u, 51535u, 51288u, 51044u, 50804u, 50567u, 50333u, 50103u, 49876u, 49652u,
    49430u, 49212u, 48997u, 48784u, 48574u, 48367u, 48163u, 47961u, 47761u, 47564u, 47370u, 47178u,
    46988u, 46800u, 46615u, 46432u, 46251u, 46072u, 45895u, 45720u, 45547u, 45376u, 45207u, 45040u,
    44875u, 44712u, 44550u, 44390u, 44232u, 44075u, 43920u, 43767u, 43615u, 43465u, 43316u, 43169u,
    43024u, 42880u, 42737u, 42596u, 42456u, 42317u, 42180u, 42044u, 41910u, 41776u, 41644u, 41514u,
    41384u, 41256u, 41129u, 41003u, 40878u, 40754u, 40632u, 40510u, 40390u, 40270u, 40152u, 40035u,
    39919u, 39803u, 39689u, 39576u, 39464u, 39352u, 39242u, 39133u, 39024u, 38916u, 38810u, 38704u,
    38599u, 38494u, 38391u, 38289u, 38187u, 38086u, 37986u, 37887u, 37788u, 37690u, 37593u, 37497u,
    37401u, 37307u, 37213u, 37119u, 37027u, 36935u, 36843u, 36753u, 36663u, 36573u, 36485u, 36397u,
    36309u, 36222u, 36136u, 36051u, 35966u, 35882u, 35798u, 35715u, 35632u, 35550u, 35469u, 35388u,
    35307u, 35228u, 35148u, 35070u, 34991u, 34914u, 34837u, 34760u, 34684u, 34608u, 34533u, 34458u,
    34384u, 34310u, 34237u, 34164u, 34092u, 34020u, 33949u, 33878u, 33807u, 33737u, 33668u, 33599u,
    33530u, 33461u, 33393u, 33326u, 33259u, 33192u, 33126u, 33060u, 32994u, 32929u, 32864u, 32800u,
};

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
