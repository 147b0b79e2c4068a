/* test_core.c - the controller core, both real numeric builds, under UBSan.
 *
 *  1. Parameter path: bounds table, set/get, rejection of NaN/inf/out of range/non-integer,
 *     identical behaviour of both builds.
 *  2. configure: rejection of inconsistent sets.
 *  3. One step against an independent double-precision reference of the control law
 *     (eq. 4-6, 13, predictive and naive), for random states, neighbours and gains across the
 *     operating envelope, in both builds. Prints the worst errors and checks the stated bounds.
 *  4. Multi-step: the observers (paper, local) of both builds track each other over a sequence.
 *  5. Extreme inputs (int32 rails) saturate: u stays within the valve limit, no UB.
 */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mehas_core_vt.h"
#include "mtest.h"

/* Stated bounds (docs/core.md): one step, |u_build - u_ref| <= U_ABS + U_REL |u_ref|. */
#define U_ABS_FLOAT 2e-6
#define U_REL_FLOAT 1e-4
#define U_ABS_FIXED 2e-6
#define U_REL_FIXED 1e-4
#define U_ABS_FF 4e-6   /* fixed vs float */
#define U_REL_FF 2e-4
#define S_ABS 0.05      /* s_j [m/s^3], both builds, plus S_REL */
#define S_REL 1e-4

static double unq(int32_t raw, int q) { return ldexp((double)raw, -q); }
static int32_t toq(double v, int q)
{
    double s = ldexp(v, q);
    if (s >= 2147483647.0) return INT32_MAX;
    if (s <= -2147483648.0) return INT32_MIN;
    return (int32_t)lround(s);
}

/* A smooth synthetic trajectory at t = k * 1e-4 s and a neighbour (id 2) one tick behind,
 * including a d-like mismatch: the inputs of the long fixed-vs-float runs. */
static void synth_inputs(int k, double t, mehas_sensors_t *s, mehas_state_msg_t *m)
{
    m->tick = (uint32_t)(k > 0 ? k - 1 : 0);
    m->node_id = 2;
    m->z1_m_q24 = toq(0.01 * cos(3 * t), MEHAS_Q_X1);
    m->z2_m_s_q24 = toq(-0.03 * sin(3 * t), MEHAS_Q_X2);
    m->z3_m_s2_q16 = toq(-0.09 * cos(3 * t), MEHAS_Q_Z3);
    m->s_m_s3_q8 = toq(5 * sin(2 * t), MEHAS_Q_S);
    s->x1_m_q24 = toq(0.02 * sin(2 * t), MEHAS_Q_X1);
    s->x2_m_s_q24 = toq(0.04 * cos(2 * t) + 0.001 * t, MEHAS_Q_X2);
    s->x3_N_q11 = toq(100 * sin(5 * t), MEHAS_Q_X3);
}

/* xorshift64* */
static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static double urand(void)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (double)((rng_state * 0x2545F4914F6CDD1Dull) >> 11) * (1.0 / 9007199254740992.0);
}
static double uni(double a, double b) { return a + (b - a) * urand(); }

/* ---- 1. parameter path ---------------------------------------------------------------------- */
static void test_param_table(void)
{
    /* The table's bounds are bit patterns; check each against the value the header documents. */
    static const struct { mehas_param_id_t id; double lo, hi, def; } expect[] = {
        {MEHAS_PARAM_NODE_ID, 0, 127, 1},          {MEHAS_PARAM_PERIOD_US, 10, 100000, 100},
        {MEHAS_PARAM_CONSENSUS_DIVIDER, 1, 1000, 1}, {MEHAS_PARAM_LINEARIZATION, 0, 1, 0},
        {MEHAS_PARAM_OBSERVER, 0, 2, 1},            {MEHAS_PARAM_THETA1, 0, 1e7, 500},
        {MEHAS_PARAM_THETA2, 0, 1e5, 50},           {MEHAS_PARAM_THETA3, 1e-6, 1e3, 0.5},
        {MEHAS_PARAM_THETA4, 0, 1e9, 5.63e5},       {MEHAS_PARAM_THETA5, 0, 1e5, 348},
        {MEHAS_PARAM_THETA6, 1e-3, 1e7, 1130},      {MEHAS_PARAM_SUPPLY_PRESSURE_PA, 1e4, 2e9, 4e6},
        {MEHAS_PARAM_PISTON_AREA_M2, 1e-7, 1, 4.91e-4}, {MEHAS_PARAM_KP0, -1e8, 0, -600},
        {MEHAS_PARAM_KP1, -1e7, 0, -250},           {MEHAS_PARAM_KP2, -1e5, 0, -29},
        {MEHAS_PARAM_KV0, -1e7, 1e7, -6.147008547}, {MEHAS_PARAM_KV1, -1e7, 1e7, -2.461538462},
        {MEHAS_PARAM_KV2, -1e7, 1e7, -0.3448107448}, {MEHAS_PARAM_C, 0, 1e4, 0.5},
        {MEHAS_PARAM_QD, 0, 1e4, 10},               {MEHAS_PARAM_MD, 0, 1e4, 4},
        {MEHAS_PARAM_LOCAL_GAIN_PER_S, 1e-2, 1e4, 50}, {MEHAS_PARAM_VALVE_LIMIT_V, 1e-2, 100, 10},
        {MEHAS_PARAM_SQRT_MARGIN_PA, 1, 1e9, 1e4},  {MEHAS_PARAM_NBR_TIMEOUT_US, 0, 1e7, 50000},
        {MEHAS_PARAM_NBR_ID, 0, 255, 255},          {MEHAS_PARAM_NBR_WEIGHT, 0, 1e4, 0},
        {MEHAS_PARAM_VEL_EST_BW_RAD_S, 0, 1e5, 0},  {MEHAS_PARAM_VEL_EST_ZETA, 0.1, 4, 1},
        {MEHAS_PARAM_ROLE, 0, 2, 0},                {MEHAS_PARAM_REF_KIND, 0, 2, 0},
        {MEHAS_PARAM_REF_P0, -100, 100, 0},         {MEHAS_PARAM_REF_P1, 0, 1e5, 0},
        {MEHAS_PARAM_REF_P2, -100, 100, 0},         {MEHAS_PARAM_REF_P3, 0, 1e5, 0},
    };
    size_t i;
    CHECK(sizeof expect / sizeof expect[0] == (size_t)MEHAS_PARAM_COUNT);
    for (i = 0; i < sizeof expect / sizeof expect[0]; i++) {
        const mehas_param_info_t *info = mehas_param_info(expect[i].id);
        CHECK(info != NULL);
        if (info == NULL) continue;
        CHECK_MSG(info->min_f32 == mtest_f32(expect[i].lo), "%s min", info->name);
        CHECK_MSG(info->max_f32 == mtest_f32(expect[i].hi), "%s max", info->name);
        CHECK_MSG(info->default_f32 == mtest_f32(expect[i].def), "%s default", info->name);
    }
    CHECK(mehas_param_info(MEHAS_PARAM_COUNT) == NULL);
}

static void test_param_set(void)
{
    mehas_params_t p, before;
    uint32_t v;
    const uint32_t nan_bits = 0x7FC00000u, inf_bits = 0x7F800000u, ninf_bits = 0xFF800000u;
    mehas_params_default(&p);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_THETA1, 0, mtest_f32(750.0)) == MEHAS_OK);
    CHECK(mehas_params_get(&p, MEHAS_PARAM_THETA1, 0, &v) == MEHAS_OK && v == mtest_f32(750.0));
    before = p;
    CHECK(mehas_params_set(&p, MEHAS_PARAM_THETA1, 0, nan_bits) == MEHAS_ERR_NOT_FINITE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_THETA1, 0, inf_bits) == MEHAS_ERR_NOT_FINITE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_KP0, 0, ninf_bits) == MEHAS_ERR_NOT_FINITE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_THETA1, 0, mtest_f32(-1.0)) == MEHAS_ERR_RANGE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_THETA1, 0, mtest_f32(1.5e7)) == MEHAS_ERR_RANGE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_KP0, 0, mtest_f32(1.0)) == MEHAS_ERR_RANGE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_PERIOD_US, 0, mtest_f32(100.5)) == MEHAS_ERR_NOT_INTEGER);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_PERIOD_US, 0, mtest_f32(5.0)) == MEHAS_ERR_RANGE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 0, mtest_f32(200.0)) == MEHAS_ERR_RANGE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, MEHAS_MAX_NEIGHBOURS, mtest_f32(2.0)) == MEHAS_ERR_PARAM_ID);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_THETA1, 1, mtest_f32(2.0)) == MEHAS_ERR_PARAM_ID);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_COUNT, 0, mtest_f32(2.0)) == MEHAS_ERR_PARAM_ID);
    CHECK(mehas_params_set(NULL, MEHAS_PARAM_THETA1, 0, mtest_f32(2.0)) == MEHAS_ERR_ARG);
    CHECK(memcmp(&p, &before, sizeof p) == 0); /* rejected values leave the set unchanged */
    CHECK(mehas_params_set(&p, MEHAS_PARAM_KP0, 0, 0x80000000u) == MEHAS_OK); /* -0 is 0 */
    CHECK(mehas_params_get(&p, MEHAS_PARAM_KP0, 0, &v) == MEHAS_OK && v == 0u);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 3, mtest_f32(127.0)) == MEHAS_OK);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 3, mtest_f32(255.0)) == MEHAS_OK);
    /* the velocity estimator's parameters, appended after the indexed ones */
    CHECK(mehas_params_set(&p, MEHAS_PARAM_VEL_EST_BW_RAD_S, 0, mtest_f32(300.5)) == MEHAS_ERR_NOT_INTEGER);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_VEL_EST_BW_RAD_S, 1, mtest_f32(300.0)) == MEHAS_ERR_PARAM_ID);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_VEL_EST_ZETA, 0, mtest_f32(0.05)) == MEHAS_ERR_RANGE);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_VEL_EST_BW_RAD_S, 0, mtest_f32(300.0)) == MEHAS_OK);
    CHECK(mehas_params_get(&p, MEHAS_PARAM_VEL_EST_BW_RAD_S, 0, &v) == MEHAS_OK && v == mtest_f32(300.0));
    CHECK(mehas_params_set(&p, MEHAS_PARAM_VEL_EST_ZETA, 0, mtest_f32(0.7)) == MEHAS_OK);
    CHECK(mehas_params_get(&p, MEHAS_PARAM_VEL_EST_ZETA, 0, &v) == MEHAS_OK && v == mtest_f32(0.7));
    CHECK(mehas_params_get(&p, MEHAS_PARAM_NBR_WEIGHT, 0, &v) == MEHAS_OK && v == 0u); /* untouched */
}

/* ---- helpers to build a configured node ------------------------------------------------------ */
typedef struct {
    double theta[6], ps, area, kp[3], kv[3], c, qd, md, l, umax, margin;
    unsigned period_us, divider, lin, obs, timeout_us;
    unsigned vel_bw;   /* velocity estimator bandwidth [rad/s], 0 = velocity measured */
    double vel_zeta;
    unsigned n_nbrs;
    unsigned nbr_id[MEHAS_MAX_NEIGHBOURS];
    double nbr_w[MEHAS_MAX_NEIGHBOURS];
} cfg_t;

static void cfg_paper(cfg_t *c)
{
    static const double th[6] = {500, 50, 0.5, 5.63e5, 348, 1130};
    memset(c, 0, sizeof *c);
    memcpy(c->theta, th, sizeof th);
    c->ps = 4e6;
    c->area = 4.91e-4;
    c->kp[0] = -600; c->kp[1] = -250; c->kp[2] = -29;
    c->kv[0] = -6.147008547; c->kv[1] = -2.461538462; c->kv[2] = -0.3448107448;
    c->c = 0.5; c->qd = 10; c->md = 4; c->l = 50; c->umax = 10; c->margin = 1e4;
    c->period_us = 100; c->divider = 1; c->lin = 0; c->obs = 1; c->timeout_us = 50000;
    c->n_nbrs = 1; c->nbr_id[0] = 2; c->nbr_w[0] = 1.0;
    c->vel_bw = 0; c->vel_zeta = 1.0;
}

static int cfg_params(const cfg_t *c, mehas_params_t *p)
{
    int rc = 0;
    unsigned k;
    mehas_params_default(p);
    rc |= mehas_params_set(p, MEHAS_PARAM_NODE_ID, 0, mtest_f32(1));
    rc |= mehas_params_set(p, MEHAS_PARAM_PERIOD_US, 0, mtest_f32(c->period_us));
    rc |= mehas_params_set(p, MEHAS_PARAM_CONSENSUS_DIVIDER, 0, mtest_f32(c->divider));
    rc |= mehas_params_set(p, MEHAS_PARAM_LINEARIZATION, 0, mtest_f32(c->lin));
    rc |= mehas_params_set(p, MEHAS_PARAM_OBSERVER, 0, mtest_f32(c->obs));
    for (k = 0; k < 6; k++) rc |= mehas_params_set(p, (mehas_param_id_t)(MEHAS_PARAM_THETA1 + k), 0, mtest_f32(c->theta[k]));
    rc |= mehas_params_set(p, MEHAS_PARAM_SUPPLY_PRESSURE_PA, 0, mtest_f32(c->ps));
    rc |= mehas_params_set(p, MEHAS_PARAM_PISTON_AREA_M2, 0, mtest_f32(c->area));
    for (k = 0; k < 3; k++) {
        rc |= mehas_params_set(p, (mehas_param_id_t)(MEHAS_PARAM_KP0 + k), 0, mtest_f32(c->kp[k]));
        rc |= mehas_params_set(p, (mehas_param_id_t)(MEHAS_PARAM_KV0 + k), 0, mtest_f32(c->kv[k]));
    }
    rc |= mehas_params_set(p, MEHAS_PARAM_C, 0, mtest_f32(c->c));
    rc |= mehas_params_set(p, MEHAS_PARAM_QD, 0, mtest_f32(c->qd));
    rc |= mehas_params_set(p, MEHAS_PARAM_MD, 0, mtest_f32(c->md));
    rc |= mehas_params_set(p, MEHAS_PARAM_LOCAL_GAIN_PER_S, 0, mtest_f32(c->l));
    rc |= mehas_params_set(p, MEHAS_PARAM_VALVE_LIMIT_V, 0, mtest_f32(c->umax));
    rc |= mehas_params_set(p, MEHAS_PARAM_SQRT_MARGIN_PA, 0, mtest_f32(c->margin));
    rc |= mehas_params_set(p, MEHAS_PARAM_NBR_TIMEOUT_US, 0, mtest_f32(c->timeout_us));
    rc |= mehas_params_set(p, MEHAS_PARAM_VEL_EST_BW_RAD_S, 0, mtest_f32(c->vel_bw));
    rc |= mehas_params_set(p, MEHAS_PARAM_VEL_EST_ZETA, 0, mtest_f32(c->vel_zeta));
    for (k = 0; k < c->n_nbrs; k++) {
        rc |= mehas_params_set(p, MEHAS_PARAM_NBR_ID, k, mtest_f32(c->nbr_id[k]));
        rc |= mehas_params_set(p, MEHAS_PARAM_NBR_WEIGHT, k, mtest_f32(c->nbr_w[k]));
    }
    return rc;
}

/* The float32-rounded value each build actually receives. */
static double fr(double v) { return (double)(float)v; }

static unsigned char ctl_mem[2][8192];

static int make_node(const mehas_core_vt_t *vt, int which, const cfg_t *c)
{
    mehas_params_t p;
    void *ctl = ctl_mem[which];
    if (vt->ctl_size > sizeof ctl_mem[0]) return -100;
    if (cfg_params(c, &p) != 0) return -101;
    if (vt->init(ctl) != MEHAS_OK) return -102;
    {
        int rc = vt->configure(ctl, &p);
        if (rc != MEHAS_OK) return rc;
    }
    return vt->reset(ctl);
}

/* ---- 2. configure ------------------------------------------------------------------------------ */
static void test_configure(void)
{
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    int b;
    for (b = 0; b < 2; b++) {
        cfg_t c;
        mehas_sensors_t s = {0, 0, 0};
        mehas_output_t o;
        mehas_state_msg_t m;
        cfg_paper(&c);
        CHECK(make_node(vts[b], b, &c) == MEHAS_OK);
        /* s^3 + 29 s^2 + 250 s + 8000: a2 a1 = 7250 < a0 -> not Hurwitz */
        cfg_paper(&c); c.kp[0] = -8000; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG);
        cfg_paper(&c); c.kp[0] = 0; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG);
        cfg_paper(&c); c.kp[2] = 0; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG);
        cfg_paper(&c); c.margin = 4e6; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG);
        cfg_paper(&c); c.l = 6000; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG); /* l T = 0.6 */
        cfg_paper(&c); c.md = 1e4; c.period_us = 200; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG);
        cfg_paper(&c); c.n_nbrs = 2; c.nbr_id[1] = 2; c.nbr_w[1] = 1; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG);
        cfg_paper(&c); c.nbr_id[0] = 1; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG); /* self */
        /* velocity estimator: k1 = 2 zeta w T = 0.6 > 0.5 is refused, 0.5 accepted */
        cfg_paper(&c); c.vel_bw = 3000; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG);
        cfg_paper(&c); c.vel_bw = 2500; CHECK(make_node(vts[b], b, &c) == MEHAS_OK);
        cfg_paper(&c); c.vel_bw = 1000; c.vel_zeta = 4.0; CHECK(make_node(vts[b], b, &c) == MEHAS_ERR_CONFIG);
        /* step before configure */
        CHECK(vts[b]->init(ctl_mem[b]) == MEHAS_OK);
        {
            /* an error writes neither output (the node steps into the output it keeps) */
            mehas_output_t o0;
            mehas_state_msg_t m0;
            memset(&o, 0xA5, sizeof o);
            memset(&m, 0xA5, sizeof m);
            o0 = o;
            m0 = m;
            CHECK(vts[b]->step(ctl_mem[b], 0, &s, &o, &m) == MEHAS_ERR_STATE);
            CHECK(memcmp(&o, &o0, sizeof o) == 0 && memcmp(&m, &m0, sizeof m) == 0);
            CHECK(vts[b]->step(ctl_mem[b], 0, NULL, &o, &m) == MEHAS_ERR_ARG);
            CHECK(vts[b]->step(ctl_mem[b], 0, &s, &o, NULL) == MEHAS_ERR_ARG);
            CHECK(memcmp(&o, &o0, sizeof o) == 0 && memcmp(&m, &m0, sizeof m) == 0);
        }
        CHECK(vts[b]->reset(ctl_mem[b]) == MEHAS_ERR_STATE);
        /* unknown neighbour */
        cfg_paper(&c);
        CHECK(make_node(vts[b], b, &c) == MEHAS_OK);
        memset(&m, 0, sizeof m);
        m.node_id = 9;
        CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_ERR_UNKNOWN_NODE);
        m.node_id = 2;
        CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
    }
}

/* ---- 3. one step against a double reference ---------------------------------------------------- */
typedef struct {
    double x[3];
    unsigned n;
    double z[MEHAS_MAX_NEIGHBOURS][3], s[MEHAS_MAX_NEIGHBOURS];
    unsigned age[MEHAS_MAX_NEIGHBOURS];
} step_in_t;

/* u from eq. 5-6: sgn(u) = sgn(v - Lf^3h); returns u (clamped) and phi. */
static double ref_lin(const cfg_t *c, const double x[3], double v, double *phi)
{
    const double *t = c->theta;
    double lf3 = fr(t[0]) * fr(t[1]) * x[0] - (fr(t[0]) - fr(t[1]) * fr(t[1]) + fr(t[2]) * fr(t[3])) * x[1] -
                 (fr(t[1]) * fr(t[2]) + fr(t[2]) * fr(t[4])) * x[2];
    double num = v - lf3;
    double sg = num > 0 ? 1.0 : (num < 0 ? -1.0 : 0.0);
    double dp = fr(c->ps) - sg * x[2] / fr(c->area);
    double u;
    if (dp < fr(c->margin)) dp = fr(c->margin);
    *phi = sqrt(dp);
    u = num / (fr(t[2]) * fr(t[5]) * *phi);
    if (u > fr(c->umax)) u = fr(c->umax);
    if (u < -fr(c->umax)) u = -fr(c->umax);
    return u;
}

/* First step after reset (observer states zero) at tick `tick`, all neighbours in the sum. */
static double ref_step(const cfg_t *c, const step_in_t *in, double *s_out)
{
    const double *t = c->theta;
    const double T = c->period_us * 1e-6;
    double x[3], z3, e[3] = {0, 0, 0}, v, u, phi;
    unsigned k, pass;
    memcpy(x, in->x, sizeof x);
    for (pass = 0; pass < (c->lin == 0 ? 2u : 1u); pass++) {
        double off = pass == 0 ? 0.0 : 0.5;
        z3 = -fr(t[0]) * x[0] - fr(t[1]) * x[1] + fr(t[2]) * x[2];
        e[0] = e[1] = e[2] = 0;
        for (k = 0; k < in->n; k++) {
            double tau = (in->age[k] + off) * T, zj[3];
            zj[0] = in->z[k][0];
            zj[1] = in->z[k][1];
            zj[2] = in->z[k][2];
            if (c->lin == 0) { /* predictive extrapolates along the chain of integrators */
                zj[0] += tau * in->z[k][1] + 0.5 * tau * tau * in->z[k][2];
                zj[1] += tau * in->z[k][2];
            }
            e[0] += fr(c->nbr_w[k]) * (x[0] - zj[0]);
            e[1] += fr(c->nbr_w[k]) * (x[1] - zj[1]);
            e[2] += fr(c->nbr_w[k]) * (z3 - zj[2]);
        }
        if (pass == 0) {
            *s_out = -(fr(c->kv[0]) * e[0] + fr(c->kv[1]) * e[1] + fr(c->kv[2]) * e[2]);
        }
        v = fr(c->kp[0]) * x[0] + fr(c->kp[1]) * x[1] + fr(c->kp[2]) * z3 +
            fr(c->c) * (fr(c->kv[0]) * e[0] + fr(c->kv[1]) * e[1] + fr(c->kv[2]) * e[2]);
        u = ref_lin(c, x, v, &phi);
        if (pass == 0 && c->lin == 0) {
            /* Euler step of eq. 1 over T/2 with u (dhat = 0 on the first step) */
            double h = 0.5 * T, xm[3];
            xm[0] = x[0] + h * x[1];
            xm[1] = x[1] + h * z3;
            xm[2] = x[2] + h * (-fr(t[3]) * x[1] - fr(t[4]) * x[2] + fr(t[5]) * phi * u);
            memcpy(x, xm, sizeof x);
        }
    }
    return u;
}

static void run_build_step(const mehas_core_vt_t *vt, int which, const cfg_t *c, const step_in_t *in, uint32_t tick,
                           double *u, double *s, uint32_t *flags)
{
    mehas_sensors_t sn;
    mehas_output_t o;
    mehas_state_msg_t st;
    unsigned k;
    sn.x1_m_q24 = toq(in->x[0], MEHAS_Q_X1);
    sn.x2_m_s_q24 = toq(in->x[1], MEHAS_Q_X2);
    sn.x3_N_q11 = toq(in->x[2], MEHAS_Q_X3);
    for (k = 0; k < in->n; k++) {
        mehas_state_msg_t m;
        m.tick = tick - in->age[k];
        m.node_id = (uint8_t)c->nbr_id[k];
        m.z1_m_q24 = toq(in->z[k][0], MEHAS_Q_X1);
        m.z2_m_s_q24 = toq(in->z[k][1], MEHAS_Q_X2);
        m.z3_m_s2_q16 = toq(in->z[k][2], MEHAS_Q_Z3);
        m.s_m_s3_q8 = toq(in->s[k], MEHAS_Q_S);
        CHECK(vt->nbr_update(ctl_mem[which], &m) == MEHAS_OK);
    }
    CHECK(vt->step(ctl_mem[which], tick, &sn, &o, &st) == MEHAS_OK);
    *u = unq(o.u_V_q24, MEHAS_Q_U);
    *s = unq(st.s_m_s3_q8, MEHAS_Q_S);
    *flags = o.limit_flags;
}

static void test_step_vs_reference(void)
{
    static const double kps[5][3] = {{-600, -250, -29}, {-2400, -580, -43}, {-5250, -1025, -60},
                                     {-1200, -395, -36}, {-6000, -1150, -65}};
    static const double kvs[2][3] = {{-6.147008547, -2.461538462, -0.3448107448},
                                     {-0.6011473411, -0.1168614297, -0.008959036371}};
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    double worst_u[2] = {0, 0}, worst_urel[2] = {0, 0}, worst_s[2] = {0, 0}, worst_ff = 0;
    int trial, b, fails_before = mtest_failed_;
    for (trial = 0; trial < 4000; trial++) {
        cfg_t c;
        step_in_t in;
        double u_ref, s_ref;
        unsigned k;
        const double f_max = 4.91e-4 * (4e6 - 2e5);
        uint32_t tick = (uint32_t)(1000 + (unsigned)(urand() * 1e6));
        cfg_paper(&c);
        memcpy(c.kp, kps[trial % 5], sizeof c.kp);
        memcpy(c.kv, kvs[(trial / 5) % 2], sizeof c.kv);
        c.lin = (unsigned)(trial % 3 == 0); /* two thirds predictive */
        c.obs = (unsigned)(trial % 3);      /* first step: dhat = 0 in every mode */
        c.c = uni(0.1, 2.0);
        c.n_nbrs = 1u + (unsigned)(urand() * 8.0);
        in.x[0] = uni(-0.1, 0.1);
        in.x[1] = uni(-1.0, 1.0);
        in.x[2] = uni(-f_max, f_max);
        in.n = c.n_nbrs;
        for (k = 0; k < in.n; k++) {
            c.nbr_id[k] = 2u + k;
            c.nbr_w[k] = uni(0.05, 3.0);
            in.z[k][0] = uni(-0.1, 0.1);
            in.z[k][1] = uni(-1.0, 1.0);
            in.z[k][2] = uni(-500.0, 500.0);
            in.s[k] = uni(-1e3, 1e3);
            in.age[k] = (unsigned)(urand() * 20.0);
        }
        /* the reference sees the quantized inputs the builds see */
        in.x[0] = unq(toq(in.x[0], MEHAS_Q_X1), MEHAS_Q_X1);
        in.x[1] = unq(toq(in.x[1], MEHAS_Q_X2), MEHAS_Q_X2);
        in.x[2] = unq(toq(in.x[2], MEHAS_Q_X3), MEHAS_Q_X3);
        for (k = 0; k < in.n; k++) {
            in.z[k][0] = unq(toq(in.z[k][0], MEHAS_Q_X1), MEHAS_Q_X1);
            in.z[k][1] = unq(toq(in.z[k][1], MEHAS_Q_X2), MEHAS_Q_X2);
            in.z[k][2] = unq(toq(in.z[k][2], MEHAS_Q_Z3), MEHAS_Q_Z3);
        }
        u_ref = ref_step(&c, &in, &s_ref);
        double u_build[2] = {0, 0};
        for (b = 0; b < 2; b++) {
            double u, s, du, ds;
            uint32_t fl;
            int rc = make_node(vts[b], b, &c);
            CHECK(rc == MEHAS_OK);
            if (rc != MEHAS_OK) continue;
            run_build_step(vts[b], b, &c, &in, tick, &u, &s, &fl);
            du = fabs(u - u_ref);
            ds = fabs(s - s_ref);
            u_build[b] = u;
            if (du > worst_u[b]) worst_u[b] = du;
            if (fabs(u_ref) > 1e-3 && du / fabs(u_ref) > worst_urel[b]) worst_urel[b] = du / fabs(u_ref);
            if (ds > worst_s[b]) worst_s[b] = ds;
            CHECK_MSG(du <= (b ? U_ABS_FIXED : U_ABS_FLOAT) + (b ? U_REL_FIXED : U_REL_FLOAT) * fabs(u_ref),
                      "%s trial %d: u %.9g ref %.9g", vts[b]->name, trial, u, u_ref);
            CHECK_MSG(ds <= S_ABS + S_REL * fabs(s_ref), "%s trial %d: s %.9g ref %.9g", vts[b]->name, trial, s, s_ref);
            CHECK((fl & MEHAS_LIMIT_NUMERIC) == 0u);
        }
        {
            double dff = fabs(u_build[1] - u_build[0]);
            if (dff > worst_ff) worst_ff = dff;
            CHECK_MSG(dff <= U_ABS_FF + U_REL_FF * fabs(u_ref), "trial %d: u fixed %.9g float %.9g", trial,
                      u_build[1], u_build[0]);
        }
        if (mtest_failed_ > fails_before + 20) break; /* enough evidence */
    }
    printf("test_core: one step vs double reference, 4000 random cases: worst |du| float %.3g V, fixed %.3g V; "
           "worst |du|/|u| float %.3g, fixed %.3g; worst |ds| float %.3g, fixed %.3g m/s^3; worst |u_fixed - u_float| %.3g V\n",
           worst_u[0], worst_u[1], worst_urel[0], worst_urel[1], worst_s[0], worst_s[1], worst_ff);
}

/* ---- 4. multi-step: observers of both builds agree -------------------------------------------- */
static void test_multistep(void)
{
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    unsigned run;
    for (run = 0; run < 6; run++) {
        /* runs 3..5: the same with the velocity estimated from position (300 rad/s); the sensor's
         * x2 is then ignored, and both builds must see the same estimate (integer-only unit) */
        const unsigned obs = run % 3u, vel_bw = run >= 3u ? 300u : 0u;
        cfg_t c;
        int k, b;
        double worst_du = 0, worst_dd = 0;
        long z2_diff = 0;
        cfg_paper(&c);
        c.obs = obs;
        c.vel_bw = vel_bw;
        for (b = 0; b < 2; b++) CHECK(make_node(vts[b], b, &c) == MEHAS_OK);
        for (k = 0; k < 20000; k++) {
            /* a smooth synthetic trajectory and neighbour, including a d-like mismatch */
            double t = k * 1e-4;
            mehas_sensors_t s;
            mehas_state_msg_t m;
            double u[2], d[2];
            int32_t z2[2];
            synth_inputs(k, t, &s, &m);
            for (b = 0; b < 2; b++) {
                mehas_output_t o;
                mehas_state_msg_t st;
                if (k > 0) CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
                CHECK(vts[b]->step(ctl_mem[b], (uint32_t)k, &s, &o, &st) == MEHAS_OK);
                u[b] = unq(o.u_V_q24, MEHAS_Q_U);
                d[b] = unq(o.dhat_m_s2_q16, MEHAS_Q_Z3);
                z2[b] = st.z2_m_s_q24;
            }
            if (fabs(u[0] - u[1]) > worst_du) worst_du = fabs(u[0] - u[1]);
            if (fabs(d[0] - d[1]) > worst_dd) worst_dd = fabs(d[0] - d[1]);
            if (z2[0] != z2[1]) z2_diff++;
            if (vel_bw == 0u) CHECK(z2[0] == s.x2_m_s_q24); /* measured: the sample as it came in */
        }
        printf("test_core: 20000 steps, observer %u, velocity %s: worst |u_fixed - u_float| %.3g V, "
               "|dhat_fixed - dhat_float| %.3g m/s^2\n",
               obs, vel_bw ? "estimated (300 rad/s)" : "measured", worst_du, worst_dd);
        CHECK_MSG(z2_diff == 0, "velocity %s: the builds' x2 differ in %ld steps", vel_bw ? "estimated" : "measured", z2_diff);
        CHECK(worst_du <= 1e-5);
        CHECK(worst_dd <= 2e-3);
    }
}

/* ---- 4b. velocity estimated in the loop: error bound on a known trajectory ----------------------
 * x1 = A sin(W t) through the core with vel_est_bw_rad_s = w (zeta 1), the sensor's x2 set to a
 * wrong constant (it must be ignored). The estimate is the core's z2 (its state message). The
 * estimator's V^/V = w^2 / (s^2 + 2 zeta w s + w^2) (docs/arm.md), so once settled the error is at
 * most |1 - H(jW)| A W (the lag), plus the Euler recursion's offset 1.5 T A W^2 (the estimate is
 * the one after the sample) and the fixed-point bound 2 w + 2 LSB (test_vel_est): asserted. */
static void test_vel_est_in_loop(void)
{
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    const double A = 0.02, W = 6.0, w = 300.0, T = 1e-4;
    double lag, bound;
    int b;
    {
        /* |1 - H(jW)| = |(jW)^2 + 2 zeta w jW| / |w^2 - W^2 + 2 zeta w jW|, zeta = 1 */
        const double re_n = -W * W, im_n = 2.0 * w * W, re_d = w * w - W * W, im_d = 2.0 * w * W;
        lag = sqrt(re_n * re_n + im_n * im_n) / sqrt(re_d * re_d + im_d * im_d);
    }
    bound = lag * A * W + 1.5 * T * A * W * W + (2.0 * w + 2.0) / 16777216.0;
    for (b = 0; b < 2; b++) {
        cfg_t c;
        int k;
        double worst = 0.0;
        cfg_paper(&c);
        c.vel_bw = 300u;
        CHECK(make_node(vts[b], b, &c) == MEHAS_OK);
        for (k = 0; k < 20000; k++) {
            const double t = k * T;
            mehas_sensors_t s;
            mehas_output_t o;
            mehas_state_msg_t st;
            double v_est;
            s.x1_m_q24 = toq(A * sin(W * t), MEHAS_Q_X1);
            s.x2_m_s_q24 = toq(1.0, MEHAS_Q_X2); /* wrong on purpose */
            s.x3_N_q11 = toq(100 * sin(5 * t), MEHAS_Q_X3);
            CHECK(vts[b]->step(ctl_mem[b], (uint32_t)k, &s, &o, &st) == MEHAS_OK);
            v_est = unq(st.z2_m_s_q24, MEHAS_Q_X2);
            if (t > 0.1) {
                const double err = fabs(v_est - A * W * cos(W * t));
                if (err > worst) worst = err;
            }
            CHECK((o.limit_flags & MEHAS_LIMIT_NUMERIC) == 0u);
        }
        CHECK_MSG(worst <= bound, "%s: estimate error %.3g m/s > bound %.3g m/s", vts[b]->name, worst, bound);
        /* and it is the lag, not something smaller by luck: at least half the predicted lag shows */
        CHECK_MSG(worst >= 0.5 * lag * A * W, "%s: estimate error %.3g m/s, expected about %.3g m/s", vts[b]->name, worst,
                  lag * A * W);
        printf("test_core: velocity estimated in the step (%s, w = 300 rad/s): x1 = %.0f mm sin(%.0f t): "
               "error <= %.3g m/s, bound %.3g m/s (lag %.3g)\n",
               vts[b]->name, A * 1e3, W, worst, bound, lag * A * W);
    }
}

/* ---- 5. extreme inputs -------------------------------------------------------------------------- */
static void test_extremes(void)
{
    static const int32_t vals[] = {INT32_MIN, INT32_MIN + 1, -1, 0, 1, INT32_MAX - 1, INT32_MAX};
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    const size_t nv = sizeof vals / sizeof vals[0];
    size_t a, bb, cc, dd;
    int b;
    unsigned lin, obs;
    for (b = 0; b < 2; b++) {
        for (lin = 0; lin < 2; lin++) {
            for (obs = 0; obs < 3; obs++) {
                cfg_t c;
                uint32_t tick = 0;
                cfg_paper(&c);
                c.lin = lin;
                c.obs = obs;
                CHECK(make_node(vts[b], b, &c) == MEHAS_OK);
                for (a = 0; a < nv; a++) for (bb = 0; bb < nv; bb++) for (cc = 0; cc < nv; cc++) for (dd = 0; dd < nv; dd += 3) {
                    mehas_sensors_t s;
                    mehas_output_t o;
                    mehas_state_msg_t m, st;
                    double u;
                    s.x1_m_q24 = vals[a];
                    s.x2_m_s_q24 = vals[bb];
                    s.x3_N_q11 = vals[cc];
                    m.tick = tick;
                    m.node_id = 2;
                    m.z1_m_q24 = vals[dd];
                    m.z2_m_s_q24 = vals[(dd + 1) % nv];
                    m.z3_m_s2_q16 = vals[(dd + 2) % nv];
                    m.s_m_s3_q8 = vals[(dd + 3) % nv];
                    CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
                    CHECK(vts[b]->step(ctl_mem[b], ++tick, &s, &o, &st) == MEHAS_OK);
                    u = unq(o.u_V_q24, MEHAS_Q_U);
                    CHECK_MSG(fabs(u) <= 10.0 + 1e-6, "%s u %.9g", vts[b]->name, u);
                }
            }
        }
    }
}

/* Neighbour timeout: stale data leaves the sum and is reported. */
static void test_stale(void)
{
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    int b;
    for (b = 0; b < 2; b++) {
        cfg_t c;
        mehas_sensors_t s = {toq(0.01, 24), 0, 0};
        mehas_output_t o;
        mehas_state_msg_t m, st;
        cfg_paper(&c);
        c.timeout_us = 1000; /* 10 periods */
        CHECK(make_node(vts[b], b, &c) == MEHAS_OK);
        CHECK(vts[b]->step(ctl_mem[b], 0, &s, &o, &st) == MEHAS_OK);
        CHECK(o.stale_mask == 1u && o.n_active_nbrs == 0 && (o.limit_flags & MEHAS_LIMIT_NBR_STALE));
        memset(&m, 0, sizeof m);
        m.node_id = 2;
        m.tick = 0;
        CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
        CHECK(vts[b]->step(ctl_mem[b], 10, &s, &o, &st) == MEHAS_OK);
        CHECK(o.stale_mask == 0u && o.n_active_nbrs == 1);
        CHECK(vts[b]->step(ctl_mem[b], 11, &s, &o, &st) == MEHAS_OK);
        CHECK(o.stale_mask == 1u && o.n_active_nbrs == 0);
        /* an older message does not replace a newer one */
        m.tick = 11;
        CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
        m.tick = 5;
        CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
        CHECK(vts[b]->step(ctl_mem[b], 21, &s, &o, &st) == MEHAS_OK);
        CHECK(o.n_active_nbrs == 1);
        CHECK(o.broadcast_due == 1);
    }
}

/* nbr_update_slot: the slot's id is stored without a search; an unconfigured core, NULL and an
 * unknown id are refused like in nbr_update; a wrong or out-of-range slot falls back to the
 * search (the message lands in its id's slot); the wrap-safe "newer than" rule; and random
 * sequences through both calls give the same return codes and bit-identical steps. */
static void test_nbr_update_slot(void)
{
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    int b;
    for (b = 0; b < 2; b++) {
        const mehas_core_vt_t *vt = vts[b];
        cfg_t c;
        mehas_sensors_t s = {toq(0.01, 24), toq(0.002, 24), toq(50, 11)};
        mehas_output_t o, o2;
        mehas_state_msg_t m, st, st2;
        uint32_t k;
        /* unconfigured, NULL */
        CHECK(vt->init(ctl_mem[0]) == MEHAS_OK);
        memset(&m, 0, sizeof m);
        m.node_id = 2;
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0, &m) == MEHAS_ERR_STATE);
        CHECK(vt->nbr_update_slot(NULL, 0, &m) == MEHAS_ERR_ARG);
        /* three neighbours 2, 3, 4 in slots 0, 1, 2; a timeout of 10 periods */
        cfg_paper(&c);
        c.timeout_us = 1000;
        c.n_nbrs = 3; c.nbr_id[1] = 3; c.nbr_w[1] = 0.5; c.nbr_id[2] = 4; c.nbr_w[2] = 2.0;
        CHECK(make_node(vt, 0, &c) == MEHAS_OK);
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0, NULL) == MEHAS_ERR_ARG);
        m.node_id = 9; /* not a neighbour: in a slot's range and out of it */
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0, &m) == MEHAS_ERR_UNKNOWN_NODE);
        CHECK(vt->nbr_update_slot(ctl_mem[0], 3, &m) == MEHAS_ERR_UNKNOWN_NODE);
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0xFFFFFFFFu, &m) == MEHAS_ERR_UNKNOWN_NODE);
        CHECK(vt->step(ctl_mem[0], 0, &s, &o, &st) == MEHAS_OK);
        CHECK(o.stale_mask == 7u && o.n_active_nbrs == 0);
        /* the right slot, then a wrong one (id 4 given slot 0) and one out of range (id 2 at 7) */
        m.tick = 0; m.node_id = 3;
        CHECK(vt->nbr_update_slot(ctl_mem[0], 1, &m) == MEHAS_OK);
        CHECK(vt->step(ctl_mem[0], 1, &s, &o, &st) == MEHAS_OK);
        CHECK(o.stale_mask == 5u && o.n_active_nbrs == 1);
        m.node_id = 4;
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0, &m) == MEHAS_OK);
        CHECK(vt->step(ctl_mem[0], 2, &s, &o, &st) == MEHAS_OK);
        CHECK(o.stale_mask == 1u && o.n_active_nbrs == 2);
        m.node_id = 2;
        CHECK(vt->nbr_update_slot(ctl_mem[0], 7, &m) == MEHAS_OK);
        CHECK(vt->step(ctl_mem[0], 3, &s, &o, &st) == MEHAS_OK);
        CHECK(o.stale_mask == 0u && o.n_active_nbrs == 3);
        /* newer than: tick 20 is kept over a later tick 5; at 31 it is 11 periods old: stale */
        m.tick = 20;
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0, &m) == MEHAS_OK);
        m.tick = 5;
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0, &m) == MEHAS_OK);
        CHECK(vt->step(ctl_mem[0], 30, &s, &o, &st) == MEHAS_OK);
        CHECK((o.stale_mask & 1u) == 0u);
        CHECK(vt->step(ctl_mem[0], 31, &s, &o, &st) == MEHAS_OK);
        CHECK((o.stale_mask & 1u) == 1u);
        /* across the wrap: 0xFFFFFFF8 then 3 (newer modulo 2^32) replaces it; at 6 it is fresh */
        CHECK(make_node(vt, 0, &c) == MEHAS_OK);
        m.tick = 0xFFFFFFF8u;
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0, &m) == MEHAS_OK);
        m.tick = 3u;
        CHECK(vt->nbr_update_slot(ctl_mem[0], 0, &m) == MEHAS_OK);
        CHECK(vt->step(ctl_mem[0], 6, &s, &o, &st) == MEHAS_OK);
        CHECK((o.stale_mask & 1u) == 0u);
        /* random messages, ids and slots: nbr_update on instance 0, nbr_update_slot on 1 */
        CHECK(make_node(vt, 0, &c) == MEHAS_OK);
        CHECK(make_node(vt, 1, &c) == MEHAS_OK);
        for (k = 0; k < 3000u; k++) {
            uint32_t j, n_msgs = (uint32_t)(urand() * 4.0);
            for (j = 0; j < n_msgs; j++) {
                static const uint8_t ids[5] = {2, 3, 4, 9, 200};
                uint32_t slot = (uint32_t)(urand() * 5.0);
                m.node_id = ids[(uint32_t)(urand() * 5.0)];
                m.tick = k - (uint32_t)(urand() * 12.0); /* up to 11 periods old, or a wrap at the start */
                m.z1_m_q24 = toq(uni(-0.05, 0.05), MEHAS_Q_X1);
                m.z2_m_s_q24 = toq(uni(-0.1, 0.1), MEHAS_Q_X2);
                m.z3_m_s2_q16 = toq(uni(-1, 1), MEHAS_Q_Z3);
                m.s_m_s3_q8 = toq(uni(-20, 20), MEHAS_Q_S);
                CHECK(vt->nbr_update_slot(ctl_mem[1], slot, &m) == vt->nbr_update(ctl_mem[0], &m));
            }
            CHECK(vt->step(ctl_mem[0], k, &s, &o, &st) == MEHAS_OK);
            CHECK(vt->step(ctl_mem[1], k, &s, &o2, &st2) == MEHAS_OK);
            /* field by field: the structs' padding is not part of the result */
            CHECK(o.u_V_q24 == o2.u_V_q24 && o.dhat_m_s2_q16 == o2.dhat_m_s2_q16 && o.v_m_s3_q8 == o2.v_m_s3_q8 &&
                  o.limit_flags == o2.limit_flags && o.stale_mask == o2.stale_mask &&
                  o.n_active_nbrs == o2.n_active_nbrs && o.broadcast_due == o2.broadcast_due);
            CHECK(st.tick == st2.tick && st.z1_m_q24 == st2.z1_m_q24 && st.z2_m_s_q24 == st2.z2_m_s_q24 &&
                  st.z3_m_s2_q16 == st2.z3_m_s2_q16 && st.s_m_s3_q8 == st2.s_m_s3_q8);
        }
    }
}

/* ---- leader and followers (docs/core.md "Leader and followers") ------------------------------ */
static int set_role(unsigned which, const mehas_core_vt_t *vt, const cfg_t *c, unsigned role, unsigned kind,
                    const double rp[4])
{
    mehas_params_t p;
    unsigned k;
    int rc = cfg_params(c, &p);
    rc |= mehas_params_set(&p, MEHAS_PARAM_ROLE, 0, mtest_f32(role));
    rc |= mehas_params_set(&p, MEHAS_PARAM_REF_KIND, 0, mtest_f32(kind));
    for (k = 0; k < 4; k++) rc |= mehas_params_set(&p, (mehas_param_id_t)(MEHAS_PARAM_REF_P0 + k), 0, mtest_f32(rp[k]));
    if (rc != 0) return -101;
    if (vt->init(ctl_mem[which]) != MEHAS_OK) return -102;
    rc = vt->configure(ctl_mem[which], &p);
    return rc != MEHAS_OK ? rc : vt->reset(ctl_mem[which]);
}

/* Configure's rules; the role term against its definition in double (naive linearization, so v is
 * formed at t_k with unextrapolated neighbours: v_role - v_consensus = -Kp zref + r''' for the
 * leader, -Kp zbar for a follower); the fixed build against the float build over 20000 steps of
 * both roles (the same 1e-5 V bound as test_multistep). */
static void test_roles(void)
{
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    static const double sine[4] = {0.02, 0.5, 0.003, 0.0}, none[4] = {0, 0, 0, 0};
    const double A = 0.02, w = 3.14159265358979, off = 0.003;
    cfg_t c, lone;
    int b, k;
    unsigned role;
    cfg_paper(&c);
    lone = c;
    lone.n_nbrs = 0;
    for (b = 0; b < 2; b++) {
        CHECK(set_role(0, vts[b], &c, 1u, 1u, sine) == MEHAS_ERR_CONFIG);    /* a leader with a neighbour */
        CHECK(set_role(0, vts[b], &lone, 2u, 0u, none) == MEHAS_ERR_CONFIG); /* a follower without */
        CHECK(set_role(0, vts[b], &c, 2u, 1u, sine) == MEHAS_ERR_CONFIG);    /* a reference on a follower */
        CHECK(set_role(0, vts[b], &lone, 1u, 1u, none) == MEHAS_ERR_CONFIG); /* f = 0: not realizable */
        CHECK(set_role(0, vts[b], &lone, 1u, 1u, sine) == MEHAS_OK);
        CHECK(set_role(0, vts[b], &c, 2u, 0u, none) == MEHAS_OK);
    }
    for (role = 1; role <= 2; role++) {
        cfg_t cc = role == 1 ? lone : c;
        double worst_def[2] = {0, 0}, worst_du = 0;
        cc.lin = 1; /* naive for the definition check */
        for (b = 0; b < 2; b++) {
            for (k = 0; k < 2000; k++) {
                const double t = k * 1e-4;
                mehas_sensors_t s;
                mehas_state_msg_t m, st;
                mehas_output_t o1, o0;
                double expect, zr[3];
                m.tick = (uint32_t)k;
                m.node_id = 2;
                m.z1_m_q24 = toq(0.01 * cos(3 * t), MEHAS_Q_X1);
                m.z2_m_s_q24 = toq(-0.03 * sin(3 * t), MEHAS_Q_X2);
                m.z3_m_s2_q16 = toq(-0.09 * cos(3 * t), MEHAS_Q_Z3);
                m.s_m_s3_q8 = 0;
                s.x1_m_q24 = toq(0.02 * sin(2 * t), MEHAS_Q_X1);
                s.x2_m_s_q24 = toq(0.04 * cos(2 * t), MEHAS_Q_X2);
                s.x3_N_q11 = toq(100 * sin(5 * t), MEHAS_Q_X3);
                /* the role node in ctl_mem[0], the same node in role 0 in ctl_mem[1] */
                if (k == 0) {
                    CHECK(set_role(0, vts[b], &cc, role, role == 1 ? 1u : 0u, role == 1 ? sine : none) == MEHAS_OK);
                    CHECK(set_role(1, vts[b], &cc, 0u, 0u, none) == MEHAS_OK);
                }
                if (role == 2) {
                    CHECK(vts[b]->nbr_update(ctl_mem[0], &m) == MEHAS_OK);
                    CHECK(vts[b]->nbr_update(ctl_mem[1], &m) == MEHAS_OK);
                }
                CHECK(vts[b]->step(ctl_mem[0], (uint32_t)k, &s, &o1, &st) == MEHAS_OK);
                CHECK(vts[b]->step(ctl_mem[1], (uint32_t)k, &s, &o0, &st) == MEHAS_OK);
                if (role == 1) {
                    zr[0] = fr(off) + fr(A) * sin(w * t);
                    zr[1] = fr(A) * w * cos(w * t);
                    zr[2] = -fr(A) * w * w * sin(w * t);
                    expect = -(c.kp[0] * zr[0] + c.kp[1] * zr[1] + c.kp[2] * zr[2]) - fr(A) * w * w * w * cos(w * t);
                } else {
                    expect = -(c.kp[0] * unq(m.z1_m_q24, MEHAS_Q_X1) + c.kp[1] * unq(m.z2_m_s_q24, MEHAS_Q_X2) +
                               c.kp[2] * unq(m.z3_m_s2_q16, MEHAS_Q_Z3));
                }
                {
                    const double got = unq(o1.v_m_s3_q8, MEHAS_Q_S) - unq(o0.v_m_s3_q8, MEHAS_Q_S);
                    if (fabs(got - expect) > worst_def[b]) worst_def[b] = fabs(got - expect);
                }
            }
        }
        printf("test_core: role %u: worst |(v_role - v_consensus) - definition| float %.3g, fixed %.3g m/s^3\n", role,
               worst_def[0], worst_def[1]);
        /* 2 LSB of Q8 from the two outputs' rounding, plus the gains' relative rounding (float32) */
        CHECK(worst_def[0] <= 2.0 / 256 + 1e-6 * 60);
        CHECK(worst_def[1] <= 2.0 / 256 + 1e-6 * 60);
        /* fixed against float, predictive linearization, 20000 steps */
        cc.lin = 0;
        for (b = 0; b < 2; b++)
            CHECK(set_role((unsigned)b, vts[b], &cc, role, role == 1 ? 1u : 0u, role == 1 ? sine : none) == MEHAS_OK);
        for (k = 0; k < 20000; k++) {
            const double t = k * 1e-4;
            mehas_sensors_t s;
            mehas_state_msg_t m, st;
            double u[2];
            synth_inputs(k, t, &s, &m);
            for (b = 0; b < 2; b++) {
                mehas_output_t o;
                if (role == 2 && k > 0) CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
                CHECK(vts[b]->step(ctl_mem[b], (uint32_t)k, &s, &o, &st) == MEHAS_OK);
                u[b] = unq(o.u_V_q24, MEHAS_Q_U);
            }
            if (fabs(u[0] - u[1]) > worst_du) worst_du = fabs(u[0] - u[1]);
        }
        printf("test_core: role %u, 20000 steps: worst |u_fixed - u_float| %.3g V\n", role, worst_du);
        CHECK(worst_du <= 1e-5);
    }
}

int main(void)
{
    CHECK(strcmp(mehas_core_float.name, "float") == 0);
    CHECK(strcmp(mehas_core_fixed.name, "fixed") == 0);
    test_param_table();
    test_param_set();
    test_configure();
    test_step_vs_reference();
    test_multistep();
    test_vel_est_in_loop();
    test_extremes();
    test_stale();
    test_nbr_update_slot();
    test_roles();
    return MTEST_SUMMARY("test_core");
}
