/* test_vel_est.c - the velocity estimator (firmware/core/src/mehas_vel_est.c) against a double-
 * precision model of the same recursion and against exact velocities. Built under UBSan. */
#include "mehas/mehas_vel_est.h"
#include "mtest.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define LSB (1.0 / 16777216.0) /* Q24 */

/* The recursion of mehas_vel_est.h in double precision, with the estimator's own (integer) gains. */
typedef struct {
    double xh, vh, k1, k2, T;
    int primed;
} ref_t;

static void ref_init(ref_t *r, const mehas_vel_est_t *e)
{
    r->k1 = (double)e->k1_q31 / 2147483648.0;
    r->k2 = (double)e->k2_q16 / 65536.0;
    r->T = (double)e->t_q32 / 4294967296.0;
    r->xh = r->vh = 0.0;
    r->primed = 0;
}

static double ref_step(ref_t *r, double x)
{
    double e;
    if (!r->primed) {
        r->xh = x;
        r->vh = 0.0;
        r->primed = 1;
        return 0.0;
    }
    e = x - r->xh;
    r->xh += r->T * r->vh + r->k1 * e;
    r->vh += r->k2 * e;
    return r->vh;
}

static int32_t q24(double v) { return (int32_t)floor(v / LSB + 0.5); }

static void test_configure(void)
{
    mehas_vel_est_t e, keep;
    const int32_t zeta1 = 65536;
    CHECK(mehas_vel_est_configure(NULL, 300u, 65536u, 100u) == MEHAS_ERR_ARG);
    CHECK(mehas_vel_est_configure(&e, 0u, 65536u, 100u) == MEHAS_ERR_ARG);
    CHECK(mehas_vel_est_configure(&e, 300u, 0u, 100u) == MEHAS_ERR_ARG);
    CHECK(mehas_vel_est_configure(&e, 300u, 65536u, 0u) == MEHAS_ERR_ARG);
    CHECK(mehas_vel_est_configure(&e, 300u, 65536u, 500001u) == MEHAS_ERR_ARG);
    CHECK(mehas_vel_est_configure(&e, 300u, 65536u, 100u) == MEHAS_OK);
    keep = e;
    /* k1 = 2 zeta w T = 2 * 1 * 3000 * 1e-4 = 0.6 > 0.5 */
    CHECK(mehas_vel_est_configure(&e, 3000u, 65536u, 100u) == MEHAS_ERR_CONFIG);
    CHECK(memcmp(&e, &keep, sizeof e) == 0);
    CHECK(mehas_vel_est_configure(&e, 2500u, 65536u, 100u) == MEHAS_OK); /* k1 = 0.5 exactly */
    /* the gains: k1 = 2 zeta w T, k2 = w^2 T, T = 100 us */
    CHECK(mehas_vel_est_configure(&e, 300u, (uint32_t)zeta1, 100u) == MEHAS_OK);
    CHECK_NEAR((double)e.k1_q31 / 2147483648.0, 2.0 * 300.0 * 1e-4, 1e-5);
    CHECK_NEAR((double)e.k2_q16 / 65536.0, 300.0 * 300.0 * 1e-4, 1e-2);
    CHECK_NEAR((double)e.t_q32 / 4294967296.0, 1e-4, 1.2e-10); /* half an LSB of Q32 */
}

/* Against the double recursion on a rich signal (two sines, a ramp, quantized to a 1 um sensor):
 * the fixed estimator's only error is rounding xh to Q24 for e, i.e. position noise of at most
 * 0.5 LSB per sample, which the loop passes to vh with a gain of order 2 w. Bound asserted:
 * 2 w LSB(x) + 2 LSB(v), i.e. 600 LSB at w = 300 rad/s (3.6e-5 m/s). */
static void test_against_double(unsigned w, uint32_t zeta_q16)
{
    mehas_vel_est_t e;
    ref_t r;
    double worst = 0.0;
    const double bound = 2.0 * (double)w + 2.0;
    unsigned long k;
    CHECK(mehas_vel_est_configure(&e, w, zeta_q16, 100u) == MEHAS_OK);
    ref_init(&r, &e);
    for (k = 0; k < 200000ul; ++k) {
        const double t = (double)k * 1e-4;
        double x = 0.03 * sin(2.0 * 3.14159265 * 1.3 * t) + 0.004 * sin(2.0 * 3.14159265 * 17.0 * t) + 0.002 * t;
        int32_t xq, vf;
        double vr;
        x = 1e-6 * floor(x / 1e-6 + 0.5);
        xq = q24(x);
        vf = mehas_vel_est_step(&e, xq);
        vr = ref_step(&r, (double)xq * LSB);
        if (fabs((double)vf - vr / LSB) > worst) worst = fabs((double)vf - vr / LSB);
    }
    CHECK_MSG(worst <= bound, "w = %u: fixed vs double %.1f LSB, bound %.1f", w, worst, bound);
    CHECK(e.saturated == 0);
    printf("test_vel_est: w = %u rad/s, zeta %.2f: fixed vs double <= %.1f LSB (%.2g m/s), bound %.0f LSB\n", w,
           (double)zeta_q16 / 65536.0, worst, worst * LSB, bound);
}

/* Exact velocities: a ramp is tracked without error (type-2 loop); a constant acceleration a with
 * the lag 2 zeta a / w - 3 a T / 2 of the discrete recursion (steady e = a / w^2; derived in
 * docs/arm.md). */
static void test_ramp_and_acceleration(void)
{
    mehas_vel_est_t e;
    const double v0 = 0.0123, a = 0.8, T = 1e-4, w = 300.0;
    double worst_ramp = 0.0, worst_acc = 0.0, lag = 0.0;
    unsigned long k;
    CHECK(mehas_vel_est_configure(&e, 300u, 65536u, 100u) == MEHAS_OK);
    for (k = 0; k < 20000ul; ++k) {
        const double t = (double)k * T;
        const double v = (double)mehas_vel_est_step(&e, q24(-0.01 + v0 * t)) * LSB;
        if (t > 0.1 && fabs(v - v0) > worst_ramp) worst_ramp = fabs(v - v0);
    }
    CHECK_MSG(worst_ramp <= 2.0 * w * LSB + 2.0 * LSB, "ramp: error %.3g m/s", worst_ramp);
    mehas_vel_est_reset(&e);
    for (k = 0; k < 20000ul; ++k) {
        const double t = (double)k * T;
        const double v = (double)mehas_vel_est_step(&e, q24(0.5 * a * t * t)) * LSB;
        /* the estimate after sample k lags the velocity at t_k by the steady lag */
        const double want = a * t - (2.0 * a / w - 1.5 * a * T);
        if (t > 0.1 && fabs(v - want) > worst_acc) worst_acc = fabs(v - want);
        lag = a * t - v;
    }
    CHECK_MSG(worst_acc <= 0.001 * 2.0 * a / w + 2.0 * w * LSB, "acceleration: error %.3g m/s off the predicted lag", worst_acc);
    printf("test_vel_est: ramp tracked to %.2g m/s; constant acceleration %.1f m/s^2 lags by %.4g m/s (predicted %.4g)\n",
           worst_ramp, a, lag, 2.0 * a / w - 1.5 * a * T);
}

/* A jump beyond the Q24 range of e saturates (sticky flag), never wraps; the estimate recovers. */
static void test_saturation(void)
{
    mehas_vel_est_t e;
    int32_t v = 0;
    unsigned long k;
    CHECK(mehas_vel_est_configure(&e, 300u, 65536u, 100u) == MEHAS_OK);
    (void)mehas_vel_est_step(&e, INT32_MIN + 1);
    v = mehas_vel_est_step(&e, INT32_MAX);
    CHECK(e.saturated == 1);
    CHECK(v > 0);
    for (k = 0; k < 200000ul; ++k) v = mehas_vel_est_step(&e, INT32_MAX);
    CHECK_MSG(abs(v) <= 8, "after settling at rest the estimate is %ld LSB", (long)v);
    mehas_vel_est_reset(&e);
    CHECK(e.saturated == 0);
    CHECK(mehas_vel_est_step(&e, 12345) == 0); /* the first sample primes */
    CHECK(mehas_vel_est_step(&e, 12345) == 0);
}

/* A 1 um position sensor at rest: how much velocity noise the estimate shows (for docs/arm.md). */
static void test_sensor_resolution(void)
{
    mehas_vel_est_t e;
    double sum2 = 0.0, peak = 0.0;
    unsigned long k, n = 0;
    CHECK(mehas_vel_est_configure(&e, 300u, 65536u, 100u) == MEHAS_OK);
    for (k = 0; k < 100000ul; ++k) {
        /* a slow 3.7 mm/s motion read through a 1 um quantizer (0.37 um per sample: a staircase) */
        const double x = 1e-6 * floor(0.0037 * (double)k * 1e-4 / 1e-6 + 0.5);
        const double v = (double)mehas_vel_est_step(&e, q24(x)) * LSB;
        if (k > 2000u) {
            sum2 += (v - 0.0037) * (v - 0.0037);
            if (fabs(v - 0.0037) > peak) peak = fabs(v - 0.0037);
            n++;
        }
    }
    /* quantization of 1 um at 10 kHz: a staircase the 300 rad/s loop smooths to well under 1 mm/s */
    CHECK_MSG(peak < 1e-3, "velocity ripple %.3g m/s from a 1 um sensor", peak);
    printf("test_vel_est: 1 um sensor, 3.7 mm/s: velocity error rms %.3g m/s, peak %.3g m/s (w = 300 rad/s)\n",
           sqrt(sum2 / (double)n), peak);
}

int main(void)
{
    test_configure();
    test_against_double(300u, 65536u);
    test_against_double(1000u, 46341u); /* zeta = 0.707 */
    test_against_double(2500u, 65536u); /* k1 = 0.5, the stability limit the configuration allows */
    test_ramp_and_acceleration();
    test_saturation();
    test_sensor_resolution();
    return MTEST_SUMMARY("test_vel_est");
}
