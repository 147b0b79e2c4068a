/* test_plant.c - unit tests for the EHA plant (sim/plant/eha_plant.c).
 * Every check compares against an expectation computed here, independently of the plant code. */
#include "eha_plant.h"
#include "mtest.h"

#include <math.h>
#include <string.h>

/* Paper parameters (Qi et al., simulation section), SI. */
static eha_plant_params_t paper_params(void)
{
    eha_plant_params_t p;
    memset(&p, 0, sizeof p);
    p.theta[0] = 500.0;
    p.theta[1] = 50.0;
    p.theta[2] = 0.5;
    p.theta[3] = 5.63e5;
    p.theta[4] = 348.0;
    p.theta[5] = 1130.0;
    p.supply_pressure_Pa = 4e6;
    p.return_pressure_Pa = 2e5;
    p.piston_area_m2 = 4.91e-4;
    p.valve_limit_V = 10.0;
    p.has_end_stops = 0;
    return p;
}

static eha_load_t no_load(void)
{
    eha_load_t l;
    memset(&l, 0, sizeof l);
    l.kind = EHA_LOAD_NONE;
    return l;
}

/* Deterministic LCG so the "random" states are reproducible. */
static unsigned long rng_state = 12345u;
static double urand(double lo, double hi)
{
    rng_state = (rng_state * 1103515245u + 12345u) & 0x7fffffffu;
    return lo + (hi - lo) * ((double)rng_state / 2147483647.0);
}

/* Independent recomputation of eq. 1 (valid strictly inside the bounds, no end stops). */
static void expected_deriv(const double th[6], double ps, double Ap, double vlim, const double x[3],
                           double u, double FL, double dx[3])
{
    double ue = u;
    double s;
    if (ue > vlim) ue = vlim;
    if (ue < -vlim) ue = -vlim;
    s = (ue > 0.0) ? 1.0 : ((ue < 0.0) ? -1.0 : 0.0);
    dx[0] = x[1];
    dx[1] = (x[2] - (th[0] / th[2]) * x[0] - (th[1] / th[2]) * x[1] - FL) * th[2]; /* (x3-Kx1-bx2-FL)/m */
    dx[2] = -th[3] * x[1] - th[4] * x[2] + th[5] * sqrt(ps - s * x[2] / Ap) * ue;
}

static void test_deriv(void)
{
    eha_plant_params_t p = paper_params();
    const double bound = p.piston_area_m2 * (p.supply_pressure_Pa - p.return_pressure_Pa);
    int n;
    for (n = 0; n < 50; ++n) {
        double x[3], dx[3], ex[3];
        double u = urand(-14.0, 14.0); /* includes inputs beyond the valve range */
        double FL = urand(-500.0, 500.0);
        int k;
        x[0] = urand(-0.1, 0.1);
        x[1] = urand(-0.5, 0.5);
        x[2] = urand(-0.95 * bound, 0.95 * bound);
        eha_plant_deriv(&p, x, u, FL, dx);
        expected_deriv(p.theta, p.supply_pressure_Pa, p.piston_area_m2, p.valve_limit_V, x, u, FL, ex);
        for (k = 0; k < 3; ++k) {
            CHECK_NEAR(dx[k], ex[k], 1e-12 * (fabs(ex[k]) + 1.0));
        }
    }
    /* u = 0: no flow term at all (sgn(0) = 0). */
    {
        double x[3] = {0.01, -0.2, 700.0}, dx[3];
        eha_plant_deriv(&p, x, 0.0, 0.0, dx);
        CHECK_NEAR(dx[2], -5.63e5 * -0.2 - 348.0 * 700.0, 1e-9);
    }
    /* Sign of the square-root argument follows sgn(u): hand-computed values. */
    {
        double x[3] = {0.0, 0.0, 491.0}, dx[3]; /* x3/Ap = 1e6 Pa */
        eha_plant_deriv(&p, x, 2.0, 0.0, dx);
        CHECK_NEAR(dx[2], -348.0 * 491.0 + 1130.0 * sqrt(3e6) * 2.0, 1e-6);
        eha_plant_deriv(&p, x, -2.0, 0.0, dx);
        CHECK_NEAR(dx[2], -348.0 * 491.0 - 1130.0 * sqrt(5e6) * 2.0, 1e-6);
    }
}

static void test_load_and_time(void)
{
    eha_plant_params_t p = paper_params();
    eha_load_t l = no_load();
    eha_plant_t pl;
    double x0[2][3] = {{0, 0, 0}, {0, 0, 0}};
    const double pi = 3.14159265358979323846;

    l.kind = EHA_LOAD_SINE;
    l.amplitude_N[0] = 0.5;
    l.amplitude_N[1] = 0.3;
    l.omega_rad_s = 0.5 * pi;
    CHECK(eha_plant_init(&pl, 2, &p, &l, (const double(*)[3])x0) == 0);
    CHECK_NEAR(eha_plant_load_N(&pl, 0, 1.0), 0.5, 1e-15);       /* sin(pi/2) = 1 */
    CHECK_NEAR(eha_plant_load_N(&pl, 1, 3.0), -0.3, 1e-15);      /* sin(3pi/2) = -1 */
    CHECK_NEAR(eha_plant_load_N(&pl, 1, 0.25), 0.3 * sin(pi / 8.0), 1e-15);
    CHECK(eha_plant_load_N(&pl, 2, 1.0) == 0.0);                  /* beyond n_nodes */

    l.kind = EHA_LOAD_CONSTANT;
    CHECK(eha_plant_init(&pl, 2, &p, &l, (const double(*)[3])x0) == 0);
    CHECK(eha_plant_load_N(&pl, 0, 0.7) == 0.5);
    CHECK(eha_plant_load_N(&pl, 1, 123.0) == 0.3);

    l.kind = EHA_LOAD_NONE;
    CHECK(eha_plant_init(&pl, 2, &p, &l, (const double(*)[3])x0) == 0);
    CHECK(eha_plant_load_N(&pl, 0, 1.0) == 0.0);

    CHECK(pl.t_s == 0.0);
    eha_plant_advance(&pl, 0.01, 3);
    CHECK_NEAR(pl.t_s, 0.01, 1e-15);
    eha_plant_advance(&pl, 0.002, 1);
    CHECK_NEAR(pl.t_s, 0.012, 1e-15);
}

/* Final state of one node after T_s, advancing in 1 ms ZOH periods with `sub` RK4 sub-steps each. */
static void run_conv(unsigned sub, double out[3])
{
    eha_plant_params_t p = paper_params();
    eha_load_t l = no_load();
    eha_plant_t pl;
    const double x0[1][3] = {{0.03, 0.01, 100.0}};
    int k;
    l.kind = EHA_LOAD_SINE;
    l.amplitude_N[0] = 300.0; /* large and fast enough that a wrong stage time would show */
    l.omega_rad_s = 40.0;
    CHECK(eha_plant_init(&pl, 1, &p, &l, x0) == 0);
    for (k = 0; k < 50; ++k) {
        /* u changes between periods (ZOH) but is constant within each: smooth inside a period. */
        eha_plant_set_u(&pl, 0, 0.2 + 0.05 * (double)(k % 3));
        eha_plant_advance(&pl, 1e-3, sub);
    }
    CHECK(pl.pressure_limit_hits[0] == 0u); /* the order test needs the smooth region */
    out[0] = pl.x[0][0];
    out[1] = pl.x[0][1];
    out[2] = pl.x[0][2];
}

static double scaled_err(const double a[3], const double ref[3])
{
    double e = 0.0;
    int k;
    for (k = 0; k < 3; ++k) {
        double ek = fabs(a[k] - ref[k]) / (fabs(ref[k]) + 1e-12);
        if (ek > e) e = ek;
    }
    return e;
}

static void test_rk4_order(void)
{
    double ref[3], a[3], b[3], c[3];
    double ea, eb, ec;
    run_conv(1000u, ref); /* h = 1 us */
    run_conv(10u, a);     /* h = 100 us */
    run_conv(20u, b);     /* h = 50 us */
    run_conv(40u, c);     /* h = 25 us */
    ea = scaled_err(a, ref);
    eb = scaled_err(b, ref);
    ec = scaled_err(c, ref);
    CHECK_MSG(ea > 1e-10, "error at 100 us too small to measure: %g", ea);
    CHECK_MSG(ea / eb > 13.0 && ea / eb < 19.0, "ratio 100/50 us = %g (errs %g %g)", ea / eb, ea, eb);
    CHECK_MSG(eb / ec > 13.0 && eb / ec < 19.0, "ratio 50/25 us = %g (errs %g %g)", eb / ec, eb, ec);
}

/* Exact solution of x' = A x over h by the Taylor series of exp(hA) applied to x, many terms. */
static void lin_step_exact(const double A[3][3], double h, double x[3])
{
    double term[3], sum[3], nt[3];
    int i, j, k;
    for (i = 0; i < 3; ++i) {
        term[i] = x[i];
        sum[i] = x[i];
    }
    for (k = 1; k <= 30; ++k) {
        for (i = 0; i < 3; ++i) {
            nt[i] = 0.0;
            for (j = 0; j < 3; ++j) nt[i] += A[i][j] * term[j];
            nt[i] *= h / (double)k;
        }
        for (i = 0; i < 3; ++i) {
            term[i] = nt[i];
            sum[i] += term[i];
        }
    }
    for (i = 0; i < 3; ++i) x[i] = sum[i];
}

static void test_linear_exact(void)
{
    eha_plant_params_t p = paper_params();
    eha_load_t l = no_load();
    eha_plant_t pl;
    const double x0[1][3] = {{0.03, 0.01, 100.0}};
    const double *th = p.theta;
    const double A[3][3] = {{0.0, 1.0, 0.0}, {-th[0], -th[1], th[2]}, {0.0, -th[3], -th[4]}};
    double xe[3] = {0.03, 0.01, 100.0};
    double scale[3] = {0.03, 0.01, 100.0};
    double maxerr[3] = {0.0, 0.0, 0.0};
    int n, m, k;

    CHECK(eha_plant_init(&pl, 1, &p, &l, x0) == 0);
    /* 100 ms, compared every 1 ms; plant h = 5 us, exact series in 10 us pieces. */
    for (n = 0; n < 100; ++n) {
        eha_plant_advance(&pl, 1e-3, 200u);
        for (m = 0; m < 100; ++m) lin_step_exact(A, 1e-5, xe);
        for (k = 0; k < 3; ++k) {
            double e = fabs(pl.x[0][k] - xe[k]);
            if (fabs(xe[k]) > scale[k]) scale[k] = fabs(xe[k]);
            if (e > maxerr[k]) maxerr[k] = e;
        }
    }
    for (k = 0; k < 3; ++k) {
        CHECK_MSG(maxerr[k] <= 1e-9 * scale[k], "component %d: err %g, scale %g", k, maxerr[k],
                  scale[k]);
    }
    /* The trajectory must actually move (else the comparison proves nothing). */
    CHECK(fabs(xe[0] - 0.03) > 1e-3);
    CHECK(pl.pressure_limit_hits[0] == 0u);
}

static void test_valve_clamp(void)
{
    eha_plant_params_t p = paper_params();
    eha_load_t l = no_load();
    eha_plant_t pl;
    double x[3], dx[3], ex[3];
    CHECK(eha_plant_init(&pl, 1, &p, &l, NULL) == 0);
    eha_plant_set_u(&pl, 0, 20.0);
    CHECK(pl.u_V[0] == 10.0);
    eha_plant_set_u(&pl, 0, -20.0);
    CHECK(pl.u_V[0] == -10.0);
    eha_plant_set_u(&pl, 0, 3.5);
    CHECK(pl.u_V[0] == 3.5);
    eha_plant_set_u(&pl, 1, 5.0); /* i >= n_nodes: ignored */
    CHECK(pl.u_V[1] == 0.0);
    /* deriv applies the clamp too: u = 50 behaves exactly like u = 10 */
    x[0] = 0.0;
    x[1] = 0.0;
    x[2] = 200.0;
    eha_plant_deriv(&p, x, 50.0, 0.0, dx);
    ex[2] = -348.0 * 200.0 + 1130.0 * sqrt(4e6 - 200.0 / 4.91e-4) * 10.0;
    CHECK_NEAR(dx[2], ex[2], 1e-6 * fabs(ex[2]));
}

static void test_pressure_bound(void)
{
    eha_plant_params_t p = paper_params();
    eha_load_t l = no_load();
    eha_plant_t pl;
    const double bound = 4.91e-4 * (4e6 - 2e5); /* 1865.8 N */
    int n, ok_bound = 1, ok_sqrt = 1;
    CHECK(eha_plant_init(&pl, 2, &p, &l, NULL) == 0);
    eha_plant_set_u(&pl, 0, 10.0);
    eha_plant_set_u(&pl, 1, -10.0);
    for (n = 0; n < 1000; ++n) { /* 1 s: the slow mechanical mode (-13.8 1/s) settles */
        size_t i;
        eha_plant_advance(&pl, 1e-3, 10u);
        for (i = 0; i < 2u; ++i) {
            double s = (i == 0u) ? 1.0 : -1.0;
            if (fabs(pl.x[i][2]) > bound) ok_bound = 0;
            if (4e6 - s * pl.x[i][2] / 4.91e-4 < 2e5 * (1.0 - 1e-12)) ok_sqrt = 0;
        }
    }
    CHECK(ok_bound);
    CHECK(ok_sqrt);
    /* Without the bound x3 would rise past it (the flow at the bound is still ~5e6 N/s), so it must sit there. */
    CHECK_NEAR(pl.x[0][2], bound, 1e-9 * bound);
    CHECK_NEAR(pl.x[1][2], -bound, 1e-9 * bound);
    CHECK(pl.pressure_limit_hits[0] > 100u);
    CHECK(pl.pressure_limit_hits[1] > 100u);
    /* Steady state at the bound: spring holds x1 = th3*x3/th1. */
    CHECK_NEAR(pl.x[0][0], 0.5 * bound / 500.0, 1e-3 * 0.5 * bound / 500.0);

    /* deriv at the bound: outward blocked, inward passes. */
    {
        double x[3] = {0.0, 0.0, bound}, dx[3];
        eha_plant_deriv(&p, x, 10.0, 0.0, dx);
        CHECK(dx[2] == 0.0);
        eha_plant_deriv(&p, x, -10.0, 0.0, dx);
        CHECK_NEAR(dx[2], -348.0 * bound - 1130.0 * sqrt(4e6 + bound / 4.91e-4) * 10.0, 1e-3);
        x[2] = -bound;
        eha_plant_deriv(&p, x, -10.0, 0.0, dx);
        CHECK(dx[2] == 0.0);
        eha_plant_deriv(&p, x, 10.0, 0.0, dx);
        CHECK(dx[2] > 0.0);
    }
    /* Releasing the valve lets x3 come off the bound (it decays through -th5*x3). */
    eha_plant_set_u(&pl, 0, 0.0);
    eha_plant_advance(&pl, 1e-3, 10u);
    CHECK(pl.x[0][2] < 0.9 * bound);
}

/* The relief valve: each chamber, p1,2 = (ps + pr +- x3/Ap)/2, is capped at pv, so |x3| <= Ap (2 pv - ps - pr);
 * relief 0 is the plain model bit for bit; an out-of-range setting is refused. */
static void test_relief_valve(void)
{
    eha_plant_params_t p = paper_params();
    eha_load_t l = no_load();
    eha_plant_t pl, ref;
    const double pv = 3.0e6, bound = 4.91e-4 * (2.0 * pv - 4e6 - 2e5); /* 883.8 N */
    double p_high = 0.0;
    int n;
    p.relief_pressure_Pa = pv;
    CHECK(eha_plant_init(&pl, 2, &p, &l, NULL) == 0);
    eha_plant_set_u(&pl, 0, 10.0);
    eha_plant_set_u(&pl, 1, -10.0);
    for (n = 0; n < 1000; ++n) {
        size_t i;
        eha_plant_advance(&pl, 1e-3, 10u);
        for (i = 0; i < 2u; ++i) {
            const double ph = 0.5 * (4e6 + 2e5 + fabs(pl.x[i][2]) / 4.91e-4);
            if (ph > p_high) p_high = ph;
        }
    }
    CHECK_MSG(p_high <= pv * (1.0 + 1e-12), "highest chamber pressure %.6g Pa > relief %.6g Pa", p_high, pv);
    CHECK_NEAR(pl.x[0][2], bound, 1e-9 * bound); /* held open against the spring: the relief sets the force */
    CHECK_NEAR(pl.x[1][2], -bound, 1e-9 * bound);
    CHECK(pl.pressure_limit_hits[0] > 100u);
    /* relief at the supply pressure is the plain bound; relief 0 is the plain model exactly */
    p = paper_params();
    CHECK(eha_plant_init(&ref, 1, &p, &l, NULL) == 0);
    p.relief_pressure_Pa = 0.0;
    CHECK(eha_plant_init(&pl, 1, &p, &l, NULL) == 0);
    eha_plant_set_u(&ref, 0, 7.0);
    eha_plant_set_u(&pl, 0, 7.0);
    eha_plant_advance(&ref, 0.5, 500u);
    eha_plant_advance(&pl, 0.5, 500u);
    CHECK(memcmp(ref.x, pl.x, sizeof ref.x) == 0);
    p.relief_pressure_Pa = 2.0e6; /* below the chambers' mean (ps + pr)/2 = 2.1e6 */
    CHECK(eha_plant_init(&pl, 1, &p, &l, NULL) != 0);
    p.relief_pressure_Pa = 4.5e6; /* above supply */
    CHECK(eha_plant_init(&pl, 1, &p, &l, NULL) != 0);
}

/* eha_plant_advance_latency: latency 0 is set_u + advance bit for bit; latency L is the old
 * command over [0, L) and the new over [L, T), per node; L >= T sets it at the end. */
static void test_advance_latency(void)
{
    eha_plant_params_t p = paper_params();
    eha_load_t l = no_load();
    eha_plant_t a, b;
    const double u0[2] = {1.0, -2.0}, u1[2] = {-3.0, 4.0}, zero[2] = {0.0, 0.0};
    const double lat[2] = {3e-5, 7e-5}, late[2] = {1e-4, 2e-4};
    size_t i;
    p.spool_time_constant_s = 0.002;
    CHECK(eha_plant_init(&a, 2, &p, &l, NULL) == 0);
    b = a;
    for (i = 0; i < 2u; ++i) eha_plant_set_u(&a, i, u0[i]);
    eha_plant_advance(&a, 1e-4, 4u);
    eha_plant_advance_latency(&b, 1e-4, 4u, zero, u0);
    CHECK(memcmp(&a, &b, sizeof a) == 0);
    eha_plant_advance_latency(&b, 1e-4, 4u, NULL, u0);
    for (i = 0; i < 2u; ++i) eha_plant_set_u(&a, i, u0[i]);
    eha_plant_advance(&a, 1e-4, 4u);
    CHECK(memcmp(&a, &b, sizeof a) == 0);
    /* per-node switching instants: node 0 at 30 us, node 1 at 70 us */
    eha_plant_advance_latency(&b, 1e-4, 4u, lat, u1);
    eha_plant_advance(&a, lat[0], 4u);
    eha_plant_set_u(&a, 0, u1[0]);
    eha_plant_advance(&a, lat[1] - lat[0], 4u);
    eha_plant_set_u(&a, 1, u1[1]);
    eha_plant_advance(&a, 1e-4 - lat[1], 4u);
    CHECK(memcmp(a.x, b.x, sizeof a.x) == 0 && memcmp(a.u_V, b.u_V, sizeof a.u_V) == 0);
    CHECK(a.u_V[0] == -3.0 && a.u_V[1] == 4.0);
    /* a latency of a period or more: the whole period on the old command, the new one set at its end */
    eha_plant_advance_latency(&b, 1e-4, 4u, late, u0);
    eha_plant_advance(&a, 1e-4, 4u);
    for (i = 0; i < 2u; ++i) eha_plant_set_u(&a, i, u0[i]);
    CHECK(memcmp(a.x, b.x, sizeof a.x) == 0 && memcmp(a.u_V, b.u_V, sizeof a.u_V) == 0);
}

static void test_end_stops(void)
{
    eha_plant_params_t p = paper_params();
    eha_load_t l = no_load();
    eha_plant_t pl;
    const double xmin = -0.05, xmax = 0.05;
    int n, inside = 1, vel_ok = 1, left = 0;
    p.has_end_stops = 1;
    p.stroke_min_m = xmin;
    p.stroke_max_m = xmax;
    CHECK(eha_plant_init(&pl, 1, &p, &l, NULL) == 0);
    /* With u = 1 V the spring equilibrium (x1 = th3*x3/th1, ~1.9 m at the pressure bound) is far
     * beyond the stop, so the piston must hit it. */
    eha_plant_set_u(&pl, 0, 1.0);
    for (n = 0; n < 300; ++n) {
        eha_plant_advance(&pl, 1e-3, 10u);
        if (pl.x[0][0] < xmin || pl.x[0][0] > xmax) inside = 0;
        if (pl.x[0][0] >= xmax && pl.x[0][1] > 0.0) vel_ok = 0;
    }
    CHECK(inside);
    CHECK(vel_ok);
    CHECK(pl.x[0][0] == xmax);
    CHECK(pl.x[0][1] == 0.0);
    CHECK(pl.end_stop_hits[0] > 100u);

    /* Drive the other way: leaves the upper stop, ends on the lower one. */
    eha_plant_set_u(&pl, 0, -1.0);
    for (n = 0; n < 300; ++n) {
        eha_plant_advance(&pl, 1e-3, 10u);
        if (pl.x[0][0] < xmin || pl.x[0][0] > xmax) inside = 0;
        if (pl.x[0][0] < xmax - 1e-3) left = 1;
        if (pl.x[0][0] <= xmin && pl.x[0][1] < 0.0) vel_ok = 0;
    }
    CHECK(inside);
    CHECK(vel_ok);
    CHECK(left);
    CHECK(pl.x[0][0] == xmin);
    CHECK(pl.x[0][1] == 0.0);

    /* deriv at a stop: outward acceleration blocked; inward velocity or acceleration passes. */
    {
        double x[3] = {xmax, 0.0, 1000.0}, dx[3];
        eha_plant_deriv(&p, x, 0.0, 0.0, dx); /* accel = -500*0.05 + 0.5*1000 > 0 */
        CHECK(dx[0] == 0.0 && dx[1] == 0.0);
        x[1] = 0.1; /* moving outward (only in RK4 stage states): blocked as well */
        eha_plant_deriv(&p, x, 0.0, 0.0, dx);
        CHECK(dx[0] == 0.0 && dx[1] == 0.0);
        x[1] = -0.1; /* moving inward: free */
        eha_plant_deriv(&p, x, 0.0, 0.0, dx);
        CHECK(dx[0] == -0.1);
        CHECK_NEAR(dx[1], -500.0 * xmax + 50.0 * 0.1 + 0.5 * 1000.0, 1e-9);
        x[1] = 0.0;
        x[2] = -1000.0; /* accel inward: free */
        eha_plant_deriv(&p, x, 0.0, 0.0, dx);
        CHECK_NEAR(dx[1], -500.0 * xmax - 0.5 * 1000.0, 1e-9);
        x[0] = xmin; /* now outward at the lower stop */
        eha_plant_deriv(&p, x, 0.0, 0.0, dx);
        CHECK(dx[0] == 0.0 && dx[1] == 0.0);
        x[1] = 0.1; /* leaving the lower stop against the force: free */
        eha_plant_deriv(&p, x, 0.0, 0.0, dx);
        CHECK(dx[0] == 0.1);
        CHECK_NEAR(dx[1], -500.0 * xmin - 50.0 * 0.1 - 0.5 * 1000.0, 1e-9);
    }
}

static void test_init_rejects(void)
{
    eha_plant_params_t p = paper_params();
    eha_plant_params_t q;
    eha_load_t l = no_load();
    eha_plant_t pl;
    const double bound = 4.91e-4 * (4e6 - 2e5);
    double x0[2][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};

    CHECK(eha_plant_init(&pl, 2, &p, &l, (const double(*)[3])x0) == 0);
    CHECK(eha_plant_init(&pl, 0, &p, &l, NULL) == -1);
    CHECK(eha_plant_init(&pl, EHA_MAX_NODES, &p, &l, NULL) == 0);
    CHECK(eha_plant_init(&pl, EHA_MAX_NODES + 1u, &p, &l, NULL) == -1);
    CHECK(eha_plant_init(NULL, 1, &p, &l, NULL) == -1);
    CHECK(eha_plant_init(&pl, 1, NULL, &l, NULL) == -1);

    q = p; q.piston_area_m2 = 0.0;
    CHECK(eha_plant_init(&pl, 1, &q, &l, NULL) == -1);
    q = p; q.piston_area_m2 = -1e-4;
    CHECK(eha_plant_init(&pl, 1, &q, &l, NULL) == -1);
    q = p; q.piston_area_m2 = NAN;
    CHECK(eha_plant_init(&pl, 1, &q, &l, NULL) == -1);
    q = p; q.supply_pressure_Pa = q.return_pressure_Pa;
    CHECK(eha_plant_init(&pl, 1, &q, &l, NULL) == -1);
    q = p; q.supply_pressure_Pa = 1e5;
    CHECK(eha_plant_init(&pl, 1, &q, &l, NULL) == -1);
    q = p; q.return_pressure_Pa = -1.0;
    CHECK(eha_plant_init(&pl, 1, &q, &l, NULL) == -1);
    q = p; q.valve_limit_V = 0.0;
    CHECK(eha_plant_init(&pl, 1, &q, &l, NULL) == -1);
    q = p; q.has_end_stops = 1; q.stroke_min_m = 0.1; q.stroke_max_m = 0.1;
    CHECK(eha_plant_init(&pl, 1, &q, &l, NULL) == -1);

    /* x0 beyond the pressure bound (on either side, any node) */
    x0[1][2] = bound * 1.001;
    CHECK(eha_plant_init(&pl, 2, &p, &l, (const double(*)[3])x0) == -1);
    x0[1][2] = -bound * 1.001;
    CHECK(eha_plant_init(&pl, 2, &p, &l, (const double(*)[3])x0) == -1);
    x0[1][2] = bound; /* exactly at the bound is physical */
    CHECK(eha_plant_init(&pl, 2, &p, &l, (const double(*)[3])x0) == 0);
    x0[1][2] = 0.0;
    /* x0 outside the end stops */
    q = p; q.has_end_stops = 1; q.stroke_min_m = -0.08; q.stroke_max_m = 0.08;
    x0[0][0] = 0.09;
    CHECK(eha_plant_init(&pl, 2, &q, &l, (const double(*)[3])x0) == -1);
    x0[0][0] = -0.081;
    CHECK(eha_plant_init(&pl, 2, &q, &l, (const double(*)[3])x0) == -1);
    CHECK(eha_plant_init(&pl, 2, &p, &l, (const double(*)[3])x0) == 0); /* fine without stops */
    x0[0][0] = 0.08;
    CHECK(eha_plant_init(&pl, 2, &q, &l, (const double(*)[3])x0) == 0);

    /* a successful init copies the state and resets the rest */
    CHECK(pl.n_nodes == 2u);
    CHECK(pl.x[0][0] == 0.08);
    CHECK(pl.t_s == 0.0 && pl.u_V[0] == 0.0 && pl.end_stop_hits[0] == 0u);
}

/* Nodes are independent: node 1 of a 2-node plant equals a 1-node plant with the same inputs. */
static void test_nodes_independent(void)
{
    eha_plant_params_t p = paper_params();
    eha_load_t l2 = no_load(), l1 = no_load();
    eha_plant_t a, b;
    const double x2[2][3] = {{0.03, 0.01, 100.0}, {-0.02, -0.01, -100.0}};
    const double x1[1][3] = {{-0.02, -0.01, -100.0}};
    int n;
    l2.kind = EHA_LOAD_SINE; l2.omega_rad_s = 0.5 * 3.14159265358979323846;
    l2.amplitude_N[0] = 0.5; l2.amplitude_N[1] = 0.3;
    l1 = l2; l1.amplitude_N[0] = 0.3;
    CHECK(eha_plant_init(&a, 2, &p, &l2, x2) == 0);
    CHECK(eha_plant_init(&b, 1, &p, &l1, x1) == 0);
    for (n = 0; n < 20; ++n) {
        eha_plant_set_u(&a, 0, 1.0);
        eha_plant_set_u(&a, 1, -0.3 + 0.01 * n);
        eha_plant_set_u(&b, 0, -0.3 + 0.01 * n);
        eha_plant_advance(&a, 1e-3, 4u);
        eha_plant_advance(&b, 1e-3, 4u);
    }
    CHECK(a.x[1][0] == b.x[0][0] && a.x[1][1] == b.x[0][1] && a.x[1][2] == b.x[0][2]);
}

int main(void)
{
    test_deriv();
    test_load_and_time();
    test_rk4_order();
    test_linear_exact();
    test_valve_clamp();
    test_pressure_bound();
    test_relief_valve();
    test_advance_latency();
    test_end_stops();
    test_init_rejects();
    test_nodes_independent();
    return MTEST_SUMMARY("test_plant");
}
