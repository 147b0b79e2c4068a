/* test_traj.c - the leader's reference trajectory (firmware/core/src/mehas_traj.c) against its
 * double-precision definition (mehas/mehas_traj.h):
 *   - sin_q30 over 2^20 + 4 phases (every quadrant edge) against libm: |error| <= 1e-8;
 *   - the sine at ticks up to 2^32 - 1 against A w^k sin/cos of the realized phase, each output
 *     within (|A w^k| 1.1e-8 + 1.5) LSB of its format;
 *   - the trapezoid against its definition (the rounded segment counts, v' = |D| / (Nm h),
 *     a' = v' / (Na h)), position and velocity within 2 LSB (Q24), acceleration exact; the
 *     profile is continuous (no step larger than one half period's travel + 2 LSB), periodic, and
 *     reaches D and 0;
 *   - configure refuses what it cannot realize (f T > 1/4, |D| < v^2/a, negative amplitude).
 */
#include "mehas/mehas.h"
#include "mehas/mehas_traj.h"
#include "mtest.h"

#include <math.h>

#define TWO_PI 6.283185307179586

static void test_sin(void)
{
    double worst = 0.0;
    uint32_t i;
    static const uint32_t edges[4] = {0u, 0x40000000u, 0x80000000u, 0xC0000000u};
    for (i = 0; i < (1u << 20) + 4u; i++) {
        uint32_t ph = (i < 4u) ? edges[i] : (uint32_t)(i * 4093u) * 1048573u;
        double ref = sin(TWO_PI * (double)ph / 4294967296.0);
        double got = (double)mehas_traj_sin_q30(ph) / 1073741824.0;
        double e = fabs(got - ref);
        if (e > worst) worst = e;
    }
    printf("test_traj: sin_q30 worst |error| %.3g over 2^20 phases\n", worst);
    CHECK(worst <= 1e-8);
}

static void test_sine(double amp, double f, double off, uint32_t period_us)
{
    mehas_traj_t t;
    uint32_t p[4] = {mtest_f32(amp), mtest_f32(f), mtest_f32(off), 0u};
    static const int q[4] = {MEHAS_Q_X1, MEHAS_Q_X2, MEHAS_Q_Z3, MEHAS_Q_S};
    const double a = (double)(float)amp, w = TWO_PI * (double)(float)f, o = (double)(float)off;
    double worst[4] = {0, 0, 0, 0};
    uint32_t k, half;
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_SINE, p, period_us) == MEHAS_OK);
    for (k = 0; k < 20000u; k++) {
        uint32_t tick = (k < 10000u) ? k : (uint32_t)(k * 2654435761u); /* start, then anywhere */
        for (half = 0; half < 2u; half++) {
            mehas_ref_t r;
            const uint32_t ph = (2u * tick + half) * t.step_q32;
            const double th = TWO_PI * (double)ph / 4294967296.0;
            const double ref[4] = {o + a * sin(th), a * w * cos(th), -a * w * w * sin(th), -a * w * w * w * cos(th)};
            const double got[4] = {0, 0, 0, 0};
            int32_t raw[4];
            int j;
            (void)got;
            mehas_traj_eval(&t, tick, half, &r);
            raw[0] = r.r_m_q24;
            raw[1] = r.rd_m_s_q24;
            raw[2] = r.rdd_m_s2_q16;
            raw[3] = r.rddd_m_s3_q8;
            for (j = 0; j < 4; j++) {
                const double lsb = ldexp(1.0, -q[j]);
                const double amp_k = fabs(a) * pow(w, j);
                const double err = fabs((double)raw[j] * lsb - ref[j]) / lsb;
                const double bound = amp_k * 1.1e-8 / lsb + 1.5;
                if (err / bound > worst[j]) worst[j] = err / bound;
            }
        }
    }
    /* the realized frequency, step / (h 2^32), within 0.5 / step of f */
    CHECK(fabs((double)t.step_q32 / (0.5e-6 * period_us * 4294967296.0) - (double)(float)f) <=
          0.5 / t.step_q32 * (double)(float)f + 1e-12);
    printf("test_traj: sine A=%g f=%g off=%g T=%u us: worst error / bound %.3f %.3f %.3f %.3f\n", amp, f, off,
           period_us, worst[0], worst[1], worst[2], worst[3]);
    CHECK(worst[0] <= 1.0 && worst[1] <= 1.0 && worst[2] <= 1.0 && worst[3] <= 1.0);
}

/* the profile's definition in double, from the same rounded counts */
typedef struct {
    double na, nc, nd, h, vp, ap, d;
} trap_ref_t;

static void trap_ref_eval(const trap_ref_t *t, double n, double out[3])
{
    const double cyc = 2.0 * (2.0 * t->na + t->nc + t->nd), hc = cyc / 2.0, dd = fabs(t->d);
    double k = fmod(n, cyc), r, rd, rdd, sg = t->d < 0 ? -1.0 : 1.0;
    int back = 0;
    if (k >= hc) {
        k -= hc;
        back = 1;
    }
    if (k < t->na) {
        r = 0.5 * t->ap * (k * t->h) * (k * t->h);
        rd = t->ap * k * t->h;
        rdd = t->ap;
    } else if (k < t->na + t->nc) {
        r = 0.5 * t->ap * (t->na * t->h) * (t->na * t->h) + t->vp * (k - t->na) * t->h;
        rd = t->vp;
        rdd = 0.0;
    } else if (k < 2.0 * t->na + t->nc) {
        double j = 2.0 * t->na + t->nc - k;
        r = dd - 0.5 * t->ap * (j * t->h) * (j * t->h);
        rd = t->ap * j * t->h;
        rdd = -t->ap;
    } else {
        r = dd;
        rd = 0.0;
        rdd = 0.0;
    }
    if (back) {
        r = dd - r;
        rd = -rd;
        rdd = -rdd;
    }
    out[0] = sg * r;
    out[1] = sg * rd;
    out[2] = sg * rdd;
}

static void test_trapezoid(double d, double v, double a, double dwell, uint32_t period_us)
{
    mehas_traj_t t;
    uint32_t p[4] = {mtest_f32(d), mtest_f32(v), mtest_f32(a), mtest_f32(dwell)};
    trap_ref_t ref;
    const double fd = (double)(float)d, fv = (double)(float)v, fa = (double)(float)a, fw = (double)(float)dwell;
    double worst_r = 0.0, worst_rd = 0.0, worst_step = 0.0, prev = 0.0, rmax = -1e9, rmin = 1e9;
    uint32_t k, half, cycle;
    int acc_exact = 1;
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_TRAPEZOID, p, period_us) == MEHAS_OK);
    ref.h = 0.5e-6 * period_us;
    ref.na = floor(fv / (fa * ref.h) + 0.5);
    ref.nc = floor(fabs(fd) / (fv * ref.h) + 0.5) - ref.na;
    ref.nd = floor(fw / ref.h + 0.5);
    ref.d = fd;
    ref.vp = fabs(fd) / ((ref.na + ref.nc) * ref.h);
    ref.ap = ref.vp / (ref.na * ref.h);
    CHECK(t.na == (uint32_t)ref.na && t.nc == (uint32_t)ref.nc && t.nd == (uint32_t)ref.nd);
    cycle = t.n_cycle / 2u; /* ticks per cycle when n_cycle is even */
    for (k = 0; k < cycle + 10u; k++) {
        for (half = 0; half < 2u; half++) {
            mehas_ref_t r;
            double e[3], x;
            mehas_traj_eval(&t, k, half, &r);
            trap_ref_eval(&ref, 2.0 * k + half, e);
            x = ldexp((double)r.r_m_q24, -24);
            if (fabs(x - e[0]) * 16777216.0 > worst_r) worst_r = fabs(x - e[0]) * 16777216.0;
            if (fabs(ldexp((double)r.rd_m_s_q24, -24) - e[1]) * 16777216.0 > worst_rd)
                worst_rd = fabs(ldexp((double)r.rd_m_s_q24, -24) - e[1]) * 16777216.0;
            if (fabs(ldexp((double)r.rdd_m_s2_q16, -16) - e[2]) * 65536.0 > 0.5000001) acc_exact = 0;
            if (k + half > 0u && fabs(x - prev) > worst_step) worst_step = fabs(x - prev);
            prev = x;
            if (x > rmax) rmax = x;
            if (x < rmin) rmin = x;
            CHECK(r.rddd_m_s3_q8 == 0);
        }
    }
    printf("test_traj: trapezoid D=%g v=%g a=%g dwell=%g T=%u us: Na %u Nc %u Nd %u, worst |r| err %.2f LSB, "
           "|r'| err %.2f LSB, largest half-period step %.3g m (v' h = %.3g m)\n",
           d, v, a, dwell, period_us, t.na, t.nc, t.nd, worst_r, worst_rd, worst_step, ref.vp * ref.h);
    CHECK(worst_r <= 2.0 && worst_rd <= 2.0 && acc_exact);
    CHECK(worst_step <= ref.vp * ref.h + 2.0 / 16777216.0);
    CHECK(fabs((fd > 0 ? rmax : rmin) - fd) <= 1.0 / 16777216.0 && fabs(fd > 0 ? rmin : rmax) <= 1.0 / 16777216.0);
    { /* periodic: tick k and k + cycle agree */
        mehas_ref_t r1, r2;
        mehas_traj_eval(&t, 12345u, 1u, &r1);
        mehas_traj_eval(&t, 12345u + 7u * cycle, 1u, &r2);
        CHECK(r1.r_m_q24 == r2.r_m_q24 && r1.rd_m_s_q24 == r2.rd_m_s_q24);
    }
}

static void test_refusals(void)
{
    mehas_traj_t t;
    uint32_t p[4];
    p[0] = mtest_f32(0.01);
    p[1] = mtest_f32(2600.0); /* f T = 0.26 at 100 us */
    p[2] = 0u;
    p[3] = 0u;
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_SINE, p, 100u) == MEHAS_ERR_CONFIG);
    p[1] = mtest_f32(2400.0); /* f T = 0.24: realizable, but A w^3 = 3.4e10 m/s^3 leaves Q8 */
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_SINE, p, 100u) == MEHAS_ERR_CONFIG);
    p[0] = mtest_f32(1e-6); /* A w^3 = 3.4e6 m/s^3 fits */
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_SINE, p, 100u) == MEHAS_OK);
    p[0] = mtest_f32(-0.01);
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_SINE, p, 100u) == MEHAS_ERR_CONFIG);
    p[0] = mtest_f32(0.01); /* |D| = 0.01 < v^2/a = 0.04 */
    p[1] = mtest_f32(0.2);
    p[2] = mtest_f32(1.0);
    p[3] = 0u;
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_TRAPEZOID, p, 100u) == MEHAS_ERR_CONFIG);
    p[0] = mtest_f32(0.05);
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_TRAPEZOID, p, 100u) == MEHAS_OK);
    CHECK(mehas_traj_configure(&t, 3u, p, 100u) == MEHAS_ERR_ARG);
    CHECK(mehas_traj_configure(&t, MEHAS_TRAJ_NONE, p, 100u) == MEHAS_OK);
}

int main(void)
{
    test_sin();
    test_sine(0.02, 0.5, 0.0, 100u);
    test_sine(0.05, 2.0, -0.01, 100u);
    test_sine(0.001, 37.0, 0.003, 1000u);
    test_sine(1.5, 0.01, 10.0, 50u);
    test_trapezoid(0.04, 0.05, 0.5, 0.5, 100u);
    test_trapezoid(-0.03, 0.1, 2.0, 0.0, 100u);
    test_trapezoid(0.5, 0.2, 0.3, 1.0, 1000u);
    test_refusals();
    return MTEST_SUMMARY("test_traj");
}
