/* test_fixed_prims.c - the fixed-point primitives of mehas_num.h and the gain arithmetic of
 * mehas_gain.c against double-precision references, under UBSan. Each primitive's stated Q
 * behaviour: rounding to nearest (error <= 1/2 LSB + the gain's 2^-29 relative error) and
 * saturation at the int32 rails. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mehas_num.h"
#include "mtest.h"

static uint64_t rs = 0x1234567887654321ull;
static uint64_t rnd(void)
{
    rs ^= rs >> 12;
    rs ^= rs << 25;
    rs ^= rs >> 27;
    return rs * 0x2545F4914F6CDD1Dull;
}
static int32_t rnd32(void) { return (int32_t)(uint32_t)(rnd() >> 32); }
static double urand(void) { return (double)(rnd() >> 11) * (1.0 / 9007199254740992.0); }

static double gval(mehas_gain_t g) { return ldexp((double)g.m, -g.e); }
static double sat(double v) { return v > 2147483647.0 ? 2147483647.0 : (v < -2147483648.0 ? -2147483648.0 : v); }

static void test_gains(void)
{
    int i;
    double worst = 0;
    for (i = 0; i < 20000; i++) {
        /* log-uniform magnitudes 1e-8 .. 1e8, random sign */
        double a = pow(10.0, -8 + 16 * urand()) * (urand() < 0.5 ? -1 : 1);
        double b = pow(10.0, -8 + 16 * urand()) * (urand() < 0.5 ? -1 : 1);
        mehas_gain_t ga, gb, r;
        double fa = (double)(float)a, fb = (double)(float)b, e;
        CHECK(mh_gain_from_f32(mtest_f32(a), &ga) == MEHAS_OK);
        CHECK(mh_gain_from_f32(mtest_f32(b), &gb) == MEHAS_OK);
        CHECK(gval(ga) == fa); /* decoding a binary32 value is exact */
        CHECK(ga.m == 0 || (labs((long)ga.m) >= (1L << 29) && labs((long)ga.m) < (1L << 30)));
        r = mh_gain_mul(ga, gb);
        e = fabs(gval(r) - fa * fb) / fabs(fa * fb);
        if (e > worst) worst = e;
        CHECK(e <= 4e-9);
        r = mh_gain_add(ga, gb);
        CHECK(fabs(gval(r) - (fa + fb)) <= 4e-9 * (fabs(fa) + fabs(fb)));
        r = mh_gain_inv(ga);
        CHECK(fabs(gval(r) * fa - 1.0) <= 4e-9);
        CHECK(mh_gain_sign(ga) == (fa > 0 ? 1 : -1));
    }
    {
        mehas_gain_t g;
        CHECK(mh_gain_from_f32(0x7F800000u, &g) == MEHAS_ERR_NOT_FINITE);
        CHECK(mh_gain_from_f32(0x7FC00001u, &g) == MEHAS_ERR_NOT_FINITE);
        CHECK(mh_gain_from_f32(0u, &g) == MEHAS_OK && g.m == 0);
        CHECK(mh_gain_sign(mh_gain_add(mh_gain_from_int(5), mh_gain_from_int(-5))) == 0);
        CHECK(gval(mh_gain_from_int(1000000)) == 1e6);
        CHECK(mh_gain_to_sig(mh_gain_from_int(4000000), 0) == 4000000);
        CHECK(mh_gain_to_sig(mh_gain_from_int(4000000), 20) == INT32_MAX); /* saturates */
    }
    printf("test_fixed_prims: gain multiply worst relative error %.3g (bound 4e-9)\n", worst);
}

static void test_signal_ops(void)
{
    int i;
    for (i = 0; i < 200000; i++) {
        int32_t a = rnd32() >> (rnd() % 31), b = rnd32() >> (rnd() % 31);
        int32_t qa = (int32_t)(rnd() % 32), qb = (int32_t)(rnd() % 32), qr = (int32_t)(rnd() % 32);
        double ref, got;
        CHECK((double)mh_add(a, b) == sat((double)a + (double)b));
        CHECK((double)mh_sub(a, b) == sat((double)a - (double)b));
        /* smul: exact product rescaled, rounded (<= 1/2 LSB), saturated */
        ref = sat(ldexp((double)a * (double)b, qr - qa - qb));
        got = (double)mh_smul(a, qa, b, qb, qr);
        CHECK_MSG(fabs(got - ref) <= 0.5 + 1e-9 * fabs(ref), "smul %d %d q %d %d %d: %.17g vs %.17g", a, b, qa, qb, qr, got, ref);
        ref = sat(ldexp((double)a, qr - qa));
        got = (double)mh_conv(a, qa, qr);
        CHECK(fabs(got - ref) <= 0.5);
    }
    CHECK(mh_neg(INT32_MIN) == INT32_MAX);
    CHECK(mh_add(INT32_MAX, 1) == INT32_MAX);
    CHECK(mh_sub(INT32_MIN, 1) == INT32_MIN);
    CHECK(mh_smul(INT32_MAX, 0, INT32_MAX, 0, 0) == INT32_MAX);
    CHECK(mh_smul(INT32_MIN, 0, INT32_MAX, 0, 0) == INT32_MIN);
    CHECK(mh_conv(INT32_MIN, 0, 31) == INT32_MIN);
    CHECK(mh_half(-3) == -1); /* round half up: -1.5 -> -1 */
    {
        /* a / 2 rounded half up, against the int64 rounding shift: the rails and random values */
        const int32_t hv[] = {INT32_MAX, INT32_MIN, INT32_MAX - 1, INT32_MIN + 1, 0, 1, -1, 2, -2, 3};
        int j, bad = 0;
        uint32_t h = 0x2545F491u; /* its own generator: the shared one's sequence stays as it was */
        for (j = 0; j < 10; j++) bad += mh_half(hv[j]) != (int32_t)mh_shift64((int64_t)hv[j], 1);
        for (j = 0; j < 1000000; j++) {
            const int32_t a = (int32_t)(h = h * 1664525u + 1013904223u);
            bad += mh_half(a) != (int32_t)mh_shift64((int64_t)a, 1);
        }
        CHECK_MSG(bad == 0, "mh_half differs from the rounding shift in %d cases", bad);
    }
}

/* The earlier 64-bit implementations of the square root and the division, kept here as
 * references: the 32-bit-word versions in mehas_num.h must return exactly the same values. */
static int32_t sqrt_ref64(int32_t p_pa)
{
    uint64_t x, r = 0, bit = (uint64_t)1 << 62;
    int i;
    if (p_pa <= 0) return 0;
    x = (uint64_t)(uint32_t)p_pa << (2 * Q_PHI);
    for (i = 0; i < 32; i++) {
        if (x >= r + bit) {
            x -= r + bit;
            r = (r >> 1) + bit;
        } else {
            r >>= 1;
        }
        bit >>= 2;
    }
    if (x > r) r++;
    return mh_sat32((int64_t)r);
}

static int32_t div_ref64(int32_t num, int32_t qn, mehas_gain_t g, int32_t d, int32_t qd, int32_t qr)
{
    int64_t den = (int64_t)g.m * (int64_t)d, an, q;
    int32_t qden = g.e + qd;
    int neg;
    if (den <= 0) return (num >= 0) ? INT32_MAX : INT32_MIN;
    while (den >= ((int64_t)1 << 31)) {
        den >>= 1;
        qden--;
    }
    neg = num < 0;
    an = neg ? -(int64_t)num : (int64_t)num;
    if (an == 0) return 0;
    while (an < ((int64_t)1 << 30)) {
        an <<= 1;
        qn++;
    }
    q = (an * ((int64_t)1 << 31)) / den;
    q = mh_shift64(q, qn + 31 - qden - qr);
    return mh_sat32(neg ? -q : q);
}

static void test_sqrt_div_exact(void)
{
    int i;
    for (i = 0; i < 300000; i++) {
        int32_t p = (int32_t)(rnd() % 2147483648u) >> (rnd() % 31);
        double gv = pow(10.0, -3 + 8 * urand());
        mehas_gain_t g;
        int32_t num = rnd32() >> (rnd() % 31);
        int32_t d = (int32_t)(1u + (uint32_t)(rnd() % 2147483646u)) >> (rnd() % 16);
        int32_t qr = (int32_t)(rnd() % 32);
        CHECK_MSG(mh_sqrt_pa(p) == sqrt_ref64(p), "sqrt(%d)", p);
        CHECK(mh_gain_from_f32(mtest_f32(gv), &g) == MEHAS_OK);
        if (num == INT32_MIN || d < 32768) continue; /* normalized differently (within 1 LSB, tested below) */
        CHECK_MSG(mh_div_gs(num, Q_V, g, d, Q_PHI, qr) == div_ref64(num, Q_V, g, d, Q_PHI, qr), "div %d / (%.9g*%d) q%d",
                  num, gval(g), d, qr);
    }
}

/* The word-level helpers the Cortex-M0 build uses (mh_mul64_parts, mh_rshr64) equal the plain
 * 64-bit expressions, including the rails. */
__extension__ typedef __int128 i128_t;
static int64_t acc_sum_ref(int64_t a, int64_t b)
{
    const i128_t s = (i128_t)a + (i128_t)b, lim = (i128_t)1 << 62;
    return (int64_t)((s > lim) ? lim : ((s < -lim) ? -lim : s));
}

static void test_word_helpers(void)
{
    static const int32_t edge[] = {INT32_MIN, INT32_MIN + 1, -65536, -65535, -1, 0, 1, 65535, 65536, INT32_MAX};
    size_t i, j;
    int k;
    for (i = 0; i < sizeof edge / sizeof edge[0]; i++) {
        for (j = 0; j < sizeof edge / sizeof edge[0]; j++) {
            CHECK(mh_mul64_parts(edge[i], edge[j]) == (int64_t)edge[i] * (int64_t)edge[j]);
        }
    }
    for (k = 0; k < 300000; k++) {
        int32_t a = rnd32() >> (rnd() % 31), b = rnd32() >> (rnd() % 31);
        int64_t v = (int64_t)(rnd() >> 2) * ((rnd() & 1u) ? 1 : -1); /* |v| < 2^62 */
        int32_t sh = 1 + (int32_t)(rnd() % 62);
        CHECK(mh_mul64_parts(a, b) == (int64_t)a * (int64_t)b);
        CHECK_MSG(mh_rshr64(v, sh) == ((v + ((int64_t)1 << (sh - 1))) >> sh), "rshr64 %lld %d", (long long)v, sh);
    }
    /* accumulator + accumulator: the exact sum clamped to +-2^62, rails included (the reference
     * sums in 128 bits, a host-compiler extension of GCC and Clang) */
    {
        static const int64_t ae[] = {-((int64_t)1 << 62), -((int64_t)1 << 62) + 1, -1, 0, 1,
                                     ((int64_t)1 << 62) - 1, (int64_t)1 << 62};
        for (i = 0; i < sizeof ae / sizeof ae[0]; i++) {
            for (j = 0; j < sizeof ae / sizeof ae[0]; j++) {
                const int64_t a = ae[i], b = ae[j];
                const int64_t ref = acc_sum_ref(a, b);
                CHECK_MSG(mh_acc_sum(a, b) == ref, "acc_sum %lld %lld", (long long)a, (long long)b);
            }
        }
        for (k = 0; k < 100000; k++) {
            const int64_t a = (int64_t)(rnd() >> (2 + rnd() % 40)) * ((rnd() & 1u) ? 1 : -1);
            const int64_t b = (int64_t)(rnd() >> (2 + rnd() % 40)) * ((rnd() & 1u) ? 1 : -1);
            CHECK(mh_acc_sum(a, b) == acc_sum_ref(a, b));
        }
    }
    /* the division's edges: |num| = 2^31, and a divisor below 2^30 after normalization */
    {
        static const double gs[] = {1e-3, 0.7, 565.0, 1e5};
        static const int32_t ds[] = {1, 3, 32768, 65536, 1 << 20, INT32_MAX};
        size_t gi, di;
        for (gi = 0; gi < sizeof gs / sizeof gs[0]; gi++) {
            for (di = 0; di < sizeof ds / sizeof ds[0]; di++) {
                mehas_gain_t g;
                int32_t nums[2] = {INT32_MIN, INT32_MAX};
                int n;
                CHECK(mh_gain_from_f32(mtest_f32(gs[gi]), &g) == MEHAS_OK);
                for (n = 0; n < 2; n++) {
                    double ref = sat(ldexp((double)nums[n], Q_U - Q_V) / (gval(g) * ldexp((double)ds[di], -Q_PHI)));
                    double got = (double)mh_div_gs(nums[n], Q_V, g, ds[di], Q_PHI, Q_U);
                    CHECK_MSG(fabs(got - ref) <= 1.0 + 2e-9 * fabs(ref), "div edge %d / (%.9g*%d): %.17g vs %.17g",
                              nums[n], gval(g), ds[di], got, ref);
                }
            }
        }
    }
    CHECK(mh_rshr64((int64_t)1 << 62, 1) == (int64_t)1 << 61);
    CHECK(mh_rshr64(-((int64_t)1 << 62), 62) == -1);
    /* the word-level product-and-shift the Cortex-M0 build uses for gain and signal products
     * equals the 64-bit expression it replaces, for every shift (fast path 0 < sh < 32) */
    for (k = 0; k < 300000; k++) {
        int32_t a = rnd32() >> (rnd() % 31), b = rnd32() >> (rnd() % 31);
        int32_t sh = -4 + (int32_t)(rnd() % 70);
        int64_t acc = (int64_t)(rnd() >> 2) * ((rnd() & 1u) ? 1 : -1) >> (rnd() % 40); /* |acc| < 2^62 */
        if (k < 4000) { /* the rails */
            a = edge[(size_t)k % (sizeof edge / sizeof edge[0])];
            b = edge[(size_t)(k / 10) % (sizeof edge / sizeof edge[0])];
            acc = (k & 1) ? ((int64_t)1 << 62) : -((int64_t)1 << 62);
        }
        CHECK_MSG(mh_add(a, b) == mh_sat32((int64_t)a + (int64_t)b), "add %d %d", a, b);
        CHECK_MSG(mh_sub(a, b) == mh_sat32((int64_t)a - (int64_t)b), "sub %d %d", a, b);
        CHECK_MSG(mh_neg(a) == mh_sat32(-(int64_t)a), "neg %d", a);
        {
            const int32_t qx = (int32_t)(rnd() % 40), qr = (int32_t)(rnd() % 32);
            CHECK_MSG(mh_acc_add(acc, a, qx, qr) == mh_clamp62(acc + mh_shift64((int64_t)a, qx - (qr + Q_ACC_GUARD))),
                      "acc_add %lld %d %d %d", (long long)acc, a, qx, qr);
        }
        CHECK_MSG(mh_gmul_words(a, b, sh) == mh_sat32(mh_shift64((int64_t)a * (int64_t)b, sh)),
                  "gmul_words %d %d %d", a, b, sh);
        a /= 2; /* a gain mantissa: |m| < 2^30 */
        CHECK_MSG(mh_acc_prod_words(acc, a, b, sh) == mh_clamp62(acc + mh_shift64((int64_t)a * (int64_t)b, sh)),
                  "acc_prod_words %lld %d %d %d", (long long)acc, a, b, sh);
        /* an accumulator's first term (no add, no clamp) and its second (no clamp): |acc| <= 2^61 */
        CHECK_MSG(mh_acc_prod_first(a, b, sh) == mh_clamp62(mh_shift64((int64_t)a * (int64_t)b, sh)),
                  "acc_prod_first %d %d %d", a, b, sh);
        {
            const int64_t acc1 = (k < 4000) ? acc / 2 : mh_acc_prod_first(b / 2, a, sh); /* |acc1| <= 2^61 */
            CHECK_MSG(mh_acc_prod_second(acc1, a, b, sh) == mh_clamp62(acc1 + mh_shift64((int64_t)a * (int64_t)b, sh)),
                      "acc_prod_second %lld %d %d %d", (long long)acc1, a, b, sh);
        }
    }
}

static void test_gmul_acc(void)
{
    int i;
    for (i = 0; i < 100000; i++) {
        double gv = pow(10.0, -6 + 12 * urand()) * (urand() < 0.5 ? -1 : 1);
        mehas_gain_t g;
        int32_t x = rnd32() >> (rnd() % 31);
        int32_t qx = (int32_t)(rnd() % 28), qr = (int32_t)(rnd() % 28);
        double ref, got;
        mh_acc_t acc;
        CHECK(mh_gain_from_f32(mtest_f32(gv), &g) == MEHAS_OK);
        ref = sat(gval(g) * ldexp((double)x, qr - qx));
        got = (double)mh_gmul(g, x, qx, qr);
        CHECK_MSG(fabs(got - ref) <= 0.5 + 1e-9 * fabs(ref), "gmul %.9g * %d: %.17g vs %.17g", gval(g), x, got, ref);
        acc = mh_acc_zero();
        acc = mh_acc_gmac(acc, g, x, qx, qr);
        acc = mh_acc_add(acc, x >> 4, qx, qr);
        ref = sat(gval(g) * ldexp((double)x, qr - qx) + ldexp((double)(x >> 4), qr - qx));
        got = (double)mh_acc_out(acc, qr);
        CHECK_MSG(fabs(got - ref) <= 0.51 + 1e-9 * fabs(ref), "acc: %.17g vs %.17g (g %.9g m %d e %d, x %d, qx %d, qr %d)", got, ref, gval(g), g.m, g.e, x, qx, qr);
    }
}

static void test_sqrt_div(void)
{
    int i;
    double worst_div = 0;
    for (i = 0; i < 200000; i++) {
        int32_t p = (int32_t)(rnd() % 2147483647u);
        double ref = ldexp(sqrt((double)p), Q_PHI);
        double got = (double)mh_sqrt_pa(p);
        CHECK_MSG(fabs(got - ref) <= 0.5 + 1e-9, "sqrt(%d): %.17g vs %.17g", p, got, ref);
    }
    for (i = 1; i < (1 << 17) + 64; i++) { /* every small p, and p around 2^24 (where the root skips leading zero pairs) */
        const int32_t p = (i < (1 << 17)) ? i : (1 << 24) - 32 + (i - (1 << 17));
        double ref = ldexp(sqrt((double)p), Q_PHI);
        CHECK_MSG(fabs((double)mh_sqrt_pa(p) - ref) <= 0.5 + 1e-9, "sqrt(%d)", p);
    }
    CHECK(mh_sqrt_pa(0) == 0 && mh_sqrt_pa(-5) == 0);
    CHECK(mh_sqrt_pa(INT32_MAX) == (int32_t)lround(ldexp(sqrt(2147483647.0), Q_PHI)));
    for (i = 0; i < 200000; i++) {
        double gv = pow(10.0, -3 + 8 * urand());
        mehas_gain_t g;
        int32_t num = rnd32() >> (rnd() % 31);
        int32_t d = (int32_t)(1u + (uint32_t)(rnd() % 2147483646u));
        double ref, got;
        CHECK(mh_gain_from_f32(mtest_f32(gv), &g) == MEHAS_OK);
        ref = sat(ldexp((double)num, Q_U - Q_V) / (gval(g) * ldexp((double)d, -Q_PHI)));
        got = (double)mh_div_gs(num, Q_V, g, d, Q_PHI, Q_U);
        if (fabs(ref) < 2e9 && fabs(got - ref) > worst_div) worst_div = fabs(got - ref) / (1.0 + 1e-9 * fabs(ref));
        CHECK_MSG(fabs(got - ref) <= 1.0 + 2e-9 * fabs(ref), "div %d / (%.9g*%d): %.17g vs %.17g", num, gval(g), d, got, ref);
    }
    printf("test_fixed_prims: division worst error %.3g LSB (bound 1 LSB + 2e-9 relative)\n", worst_div);
}

/* The inverse square root and the products the valve command is formed from
 * (mh_rsqrt_gain, mh_umulhi, mh_gain_mul_rt, mh_valve_u, mh_umax_phi), against double:
 * - mh_umulhi exact (the 64-bit product's high word), edges and random;
 * - 1/sqrt(p) relative error < 2^-27 for every p < 2^20, every 61st p up to 2^31 - 1 and
 *   every power of two +-2, and the gain stays normalized;
 * - a run-time gain product within 2^-29 relative;
 * - u = num / (g sqrt(dp)) within 1 LSB + 2^-25 relative (the same bound as the division it
 *   replaced plus the inverse root's error), umax sqrt(dp) within 1 LSB + 2^-25 relative
 *   (umax over the valve limit's range). */
static void test_rsqrt_valve(void)
{
    uint32_t i;
    double worst_r = 0, worst_u = 0, worst_f = 0;
    int bad_norm = 0;
    const uint32_t ue[] = {0u, 1u, 0xFFFFu, 0x10000u, 0x7FFFFFFFu, 0x80000000u, 0xFFFFFFFFu};
    for (i = 0; i < 49u; i++) {
        const uint32_t a = ue[i / 7u], b = ue[i % 7u];
        CHECK(mh_umulhi(a, b) == (uint32_t)(((uint64_t)a * b) >> 32));
    }
    for (i = 0; i < 200000u; i++) {
        const uint32_t a = (uint32_t)(rnd() >> 32), b = (uint32_t)rnd();
        if (mh_umulhi(a, b) != (uint32_t)(((uint64_t)a * b) >> 32)) {
            CHECK_MSG(0, "umulhi(%u, %u)", a, b);
            break;
        }
    }
    for (i = 1u; i != 0u && i <= 0x7FFFFFFFu; i = (i < (1u << 20)) ? i + 1u : i + 61u) {
        const mehas_gain_t g = mh_rsqrt_gain((int32_t)i);
        const double err = fabs(gval(g) * sqrt((double)i) - 1.0);
        if (err > worst_r) worst_r = err;
        if (g.m < (1 << 29) || g.m >= (1 << 30)) bad_norm++;
        if (i > 0x7FFFFFFFu - 61u) break;
    }
    for (i = 0; i < 31u; i++) { /* every power of two and its neighbours: the seed table's ends */
        int32_t d;
        for (d = -2; d <= 2; d++) {
            const int64_t pv = ((int64_t)1 << i) + d;
            mehas_gain_t g;
            double err;
            if (pv < 1 || pv > INT32_MAX) continue;
            g = mh_rsqrt_gain((int32_t)pv);
            err = fabs(gval(g) * sqrt((double)pv) - 1.0);
            if (err > worst_r) worst_r = err;
            if (g.m < (1 << 29) || g.m >= (1 << 30)) bad_norm++;
        }
    }
    {
        const mehas_gain_t g = mh_rsqrt_gain(INT32_MAX);
        const double err = fabs(gval(g) * sqrt(2147483647.0) - 1.0);
        if (err > worst_r) worst_r = err;
    }
    CHECK_MSG(worst_r < ldexp(1.0, -27), "1/sqrt relative error %.3g", worst_r);
    CHECK(bad_norm == 0);
    for (i = 0; i < 200000u; i++) {
        mehas_gain_t a, b, p;
        double ref;
        CHECK(mh_gain_from_f32(mtest_f32((rnd() & 1 ? -1 : 1) * pow(10.0, -6 + 12 * urand())), &a) == MEHAS_OK);
        CHECK(mh_gain_from_f32(mtest_f32(pow(10.0, -6 + 12 * urand())), &b) == MEHAS_OK);
        p = mh_gain_mul_rt(a, b);
        ref = gval(a) * gval(b);
        if (!(fabs(gval(p) - ref) <= ldexp(fabs(ref), -29)) || (p.m > -(1 << 29) && p.m < (1 << 29))) {
            CHECK_MSG(0, "gain product %.17g * %.17g = %.17g", gval(a), gval(b), gval(p));
            break;
        }
    }
    for (i = 0; i < 300000u; i++) {
        double gv = pow(10.0, -3 + 8 * urand()), ref, got, tol;
        mehas_gain_t g, gi;
        int32_t num = rnd32() >> (rnd() % 31);
        int32_t dp = (int32_t)(1u + (uint32_t)(rnd() % 2147483646u)) >> (rnd() % 31);
        mehas_gain_t ug;
        const double uv = pow(10.0, -2 + 4 * urand()); /* the valve limit's range, 0.01..100 V */
        CHECK(mh_gain_from_f32(mtest_f32(gv), &g) == MEHAS_OK);
        gi = mh_gain_inv(g);
        if (dp < 1) dp = 1;
        ref = sat(ldexp((double)num, Q_U - Q_V) / (gval(g) * sqrt((double)dp)));
        got = (double)mh_valve_u(num, Q_V, g, gi, dp, Q_U);
        tol = 1.0 + ldexp(fabs(ref), -25);
        if (fabs(ref) < 2e9 && fabs(got - ref) / tol > worst_u) worst_u = fabs(got - ref) / tol;
        CHECK_MSG(fabs(got - ref) <= tol, "u %d / (%.9g sqrt(%d)): %.17g vs %.17g", num, gval(g), dp, got, ref);
        CHECK(mh_gain_from_f32(mtest_f32(uv), &ug) == MEHAS_OK);
        ref = sat(ldexp(gval(ug), Q_FLOW) * sqrt((double)dp));
        got = (double)mh_umax_phi(mh_gain_to_sig(ug, Q_U), ug, Q_U, dp, Q_FLOW);
        tol = 1.0 + ldexp(fabs(ref), -25);
        if (fabs(ref) < 2e9 && fabs(got - ref) / tol > worst_f) worst_f = fabs(got - ref) / tol;
        CHECK_MSG(fabs(got - ref) <= tol, "umax %.9g sqrt(%d): %.17g vs %.17g", gval(ug), dp, got, ref);
    }
    CHECK((mh_valve_u(5, Q_V, mh_gain_from_int(0), mh_gain_from_int(1), 100, Q_U) == INT32_MAX));
    CHECK((mh_valve_u(-5, Q_V, mh_gain_neg(mh_gain_from_int(1)), mh_gain_from_int(1), 100, Q_U) == INT32_MIN));
    printf("test_fixed_prims: 1/sqrt worst relative error %.3g (bound 2^-27 = %.3g); valve u worst %.3g, "
           "umax sqrt %.3g of the bound (1 LSB + 2^-25 relative)\n", worst_r, ldexp(1.0, -27), worst_u, worst_f);
}

/* The accumulator's word-level output and clamp test (mh_acc_out, mh_in_clamp) against the
 * int64 expressions they replace: the clamp rails, the int32 rails after rounding, the rounding
 * ties, and random accumulators of every magnitude. */
static void test_acc_out_words(void)
{
    const int64_t lim = (int64_t)1 << 62;
    const int64_t e[] = {0, 1, -1, 127, 128, -128, -129, lim, -lim, lim - 1, -lim + 1,
                         ((int64_t)INT32_MAX << 8), ((int64_t)INT32_MAX << 8) + 127, ((int64_t)INT32_MAX << 8) + 128,
                         (int64_t)INT32_MIN * 256, (int64_t)INT32_MIN * 256 - 128, (int64_t)INT32_MIN * 256 - 129,
                         (int64_t)1 << 32, -((int64_t)1 << 32), ((int64_t)1 << 40) + 128};
    uint32_t i, bad = 0u;
    int32_t d;
    for (i = 0; i < sizeof e / sizeof e[0]; i++) {
        for (d = -2; d <= 2; d++) {
            const int64_t a = e[i] + d;
            if (a > lim || a < -lim) continue;
            bad += (mh_acc_out(a, 0) != mh_sat32(mh_shift64(a, Q_ACC_GUARD))) ? 1u : 0u;
        }
    }
    for (i = 0; i < 1000000u; i++) {
        const int64_t a = mh_clamp62((int64_t)rnd() >> (rnd() % 63));
        bad += (mh_acc_out(a, 0) != mh_sat32(mh_shift64(a, Q_ACC_GUARD))) ? 1u : 0u;
    }
    CHECK_MSG(bad == 0u, "mh_acc_out differs from the int64 expression in %u cases", bad);
    bad = 0u;
    for (i = 0; i < 4096u; i++) { /* around every boundary: 0, +-2^30, +-2^31 */
        const int32_t c[] = {0, 0x40000000, -0x40000000, INT32_MAX, INT32_MIN};
        uint32_t j;
        for (j = 0; j < 5u; j++) {
            const int32_t h = (int32_t)((uint32_t)c[j] + i - 2048u);
            bad += (mh_in_clamp(h) != ((uint32_t)h + 0x40000000u < 0x80000000u)) ? 1u : 0u;
        }
    }
    for (i = 0; i < 1000000u; i++) {
        const int32_t h = rnd32();
        bad += (mh_in_clamp(h) != ((uint32_t)h + 0x40000000u < 0x80000000u)) ? 1u : 0u;
    }
    CHECK_MSG(bad == 0u, "mh_in_clamp differs in %u cases", bad);
}

/* The short-factor product (the extrapolation horizon's) equals mh_smul, the int64 product
 * rounded and saturated: every short a (|a| < 2^15), each with random b and the rails of b, at
 * the shifts the consensus uses and a few others. */
static void test_smul16(void)
{
    const int32_t q[][3] = {{Q_TAU, Q_X2, Q_X1}, {Q_TAU, Q_Z3, Q_X1}, {Q_TAU, Q_Z3, Q_X2}, {0, 0, 0}, {31, 31, 31}, {5, 0, 1}};
    const int32_t be[] = {INT32_MAX, INT32_MIN, 0, 1, -1, 65535, -65536};
    int32_t a;
    uint32_t j, bad = 0u, n = 0u;
    for (a = -32767; a <= 32767; a++) {
        CHECK(mh_fits16(a));
        for (j = 0; j < 6u; j++) {
            const int32_t b = (j == 0u) ? be[(uint32_t)(a + 32767) % 7u] : rnd32() >> (rnd() % 24);
            bad += (mh_smul16(a, q[j][0], b, q[j][1], q[j][2]) != mh_smul(a, q[j][0], b, q[j][1], q[j][2])) ? 1u : 0u;
            n++;
        }
    }
    CHECK(!mh_fits16(32768) && !mh_fits16(-32768) && !mh_fits16(INT32_MIN));
    CHECK_MSG(bad == 0u, "mh_smul16 differs from mh_smul in %u of %u cases", bad, n);
}

int main(void)
{
    test_gains();
    test_signal_ops();
    test_gmul_acc();
    test_sqrt_div();
    test_word_helpers();
    test_sqrt_div_exact();
    test_rsqrt_valve();
    test_acc_out_words();
    test_smul16();
    return MTEST_SUMMARY("test_fixed_prims");
}
