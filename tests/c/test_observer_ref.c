/* test_observer_ref.c - the disturbance observers of both real core builds against an
 * independent double-precision reference, over thousands of steps under load.
 *
 * The reference below is written from docs/core.md ("The control law as implemented"), not
 * from the core's source: the paper observer (eq. 12 in distributed form, forward Euler, with the
 * node's own s_i of the last period and the neighbours' latest broadcast s_j), the local DOB
 * (dhat = xi + l x2, xi integrated by the trapezoid rule on z3), the consensus term with the
 * neighbours extrapolated along their chain of integrators, and the naive and predictive
 * linearizations. It keeps its own observer state in double precision.
 *
 * The bench: node 1 is the real plant model (sim/plant, RK4) under a sine load force, driven by
 * the reference's u; node 2 is a neighbour moving on a sine, broadcasting its state and s_j one
 * period old, every consensus period. Every period the same quantized sensor samples and
 * neighbour messages go to the reference and to both builds, and dhat and u of each build are
 * compared with the reference's. Errors may only come from each implementation's own arithmetic
 * and from its observer state drifting over the run; the plant closes the loop on the
 * reference, so every build sees exactly the inputs the reference sees.
 *
 * Stated bounds (docs/core.md, "Error bounds"), per step over the whole run:
 *   |dhat - dhat_ref| <= DHAT_ABS + DHAT_REL |dhat_ref|
 *   |u - u_ref|       <= U_ABS + U_REL |u_ref|
 * The worst errors are printed. A deliberate perturbation of the reference makes the test fail:
 * build with -DOBSREF_PERTURB=1.01 (observer gains l and q 1 % off in the reference only), e.g.
 *   cc -std=c99 -O2 -DOBSREF_PERTURB=1.01 -Ifirmware/core/include -Ifirmware/port/host -Isim/plant \
 *      -Itests/c tests/c/test_observer_ref.c firmware/port/host/mehas_core_select.c \
 *      firmware/core/src/mehas_params.c sim/plant/eha_plant.c build/obj/rel/core_*.o -lm
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "eha_plant.h"
#include "mehas_core_vt.h"
#include "mtest.h"

#ifndef OBSREF_PERTURB
#define OBSREF_PERTURB 1.0
#endif

#define DHAT_ABS 1e-3 /* m/s^2 */
#define DHAT_REL 2e-5
#define U_ABS 1e-6    /* V */
#define U_REL 1e-4

#define STEPS 20000u

static double unq(int32_t raw, int q) { return ldexp((double)raw, -q); }
static int32_t toq(double v, int q)
{
    double s = ldexp(v, q);
    if (s >= 2147483647.0) return INT32_MAX;
    if (s <= -2147483648.0) return INT32_MIN;
    return (int32_t)lround(s);
}
/* the value a build receives: parameters cross as binary32 */
static double fr(double v) { return (double)(float)v; }

typedef struct {
    double theta[6], ps, area, kp[3], kv[3], c, qd, md, l, umax, margin, w;
    unsigned period_us, divider, lin, obs, timeout_us;
} cfg_t;

static void cfg_default(cfg_t *c)
{
    static const double th[6] = {500, 50, 0.5, 5.63e5, 348, 1130};
    memset(c, 0, sizeof *c);
    memcpy(c->theta, th, sizeof th);
    c->ps = 4e6;
    c->area = 4.91e-4;
    c->kp[0] = -600; c->kp[1] = -250; c->kp[2] = -29;
    c->kv[0] = -6.147008547; c->kv[1] = -2.461538462; c->kv[2] = -0.3448107448;
    c->c = 0.5; c->qd = 10; c->md = 4; c->l = 50; c->umax = 10; c->margin = 1e4; c->w = 1.5;
    c->period_us = 100; c->divider = 1; c->lin = 0; c->obs = 1; c->timeout_us = 50000;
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
    rc |= mehas_params_set(p, MEHAS_PARAM_NBR_ID, 0, mtest_f32(2));
    rc |= mehas_params_set(p, MEHAS_PARAM_NBR_WEIGHT, 0, mtest_f32(c->w));
    return rc;
}

/* ---- the reference (docs/core.md), double precision ------------------------------------------ */
typedef struct {
    double z[3], s;   /* the neighbour's message as received (quantized) */
    uint32_t tick;
    int valid;
} ref_nbr_t;

typedef struct {
    cfg_t c;
    double T, l, q, md; /* observer gains as the reference uses them */
    int started;
    double xi, dhat, z3_prev, s_prev;
    ref_nbr_t nbr;
} ref_t;

static void ref_init(ref_t *r, const cfg_t *c)
{
    memset(r, 0, sizeof *r);
    r->c = *c;
    r->T = c->period_us * 1e-6;
    r->l = fr(c->l) * OBSREF_PERTURB;
    r->q = fr(c->qd) * OBSREF_PERTURB;
    r->md = fr(c->md);
}

static double ref_z3(const cfg_t *c, const double x[3])
{
    return -fr(c->theta[0]) * x[0] - fr(c->theta[1]) * x[1] + fr(c->theta[2]) * x[2];
}

/* eq. 5-6: u = (v - Lf^3 h) / (th3 th6 phi), phi = sqrt(ps - sgn(u) x3/Ap) held >= sqrt(margin) */
static double ref_lin(const cfg_t *c, const double x[3], double v, double *phi)
{
    const double t1 = fr(c->theta[0]), t2 = fr(c->theta[1]), t3 = fr(c->theta[2]);
    const double t4 = fr(c->theta[3]), t5 = fr(c->theta[4]), t6 = fr(c->theta[5]);
    double lf3 = t1 * t2 * x[0] - (t1 - t2 * t2 + t3 * t4) * x[1] - (t2 * t3 + t3 * t5) * x[2];
    double num = v - lf3, sg = num > 0 ? 1.0 : (num < 0 ? -1.0 : 0.0);
    double dp = fr(c->ps) - sg * x[2] / fr(c->area), u;
    if (dp < fr(c->margin)) dp = fr(c->margin);
    *phi = sqrt(dp);
    u = num / (t3 * t6 * *phi);
    if (u > fr(c->umax)) u = fr(c->umax);
    if (u < -fr(c->umax)) u = -fr(c->umax);
    return u;
}

/* consensus over the (single) neighbour at tau = age T + extra: e = a (zc - z_j extrapolated) */
static void ref_cons(const ref_t *r, uint32_t tick, const double zc[3], double extra_s, int extrapolate, double e[3],
                     double *as, double *lii)
{
    const ref_nbr_t *n = &r->nbr;
    const double a = fr(r->c.w);
    double age, zj[3], tau;
    uint32_t timeout = r->c.timeout_us / r->c.period_us;
    e[0] = e[1] = e[2] = 0.0;
    *as = 0.0;
    *lii = 0.0;
    if (!n->valid) return;
    age = (double)(tick - n->tick);
    if (timeout > 0u && tick - n->tick > timeout) return;
    memcpy(zj, n->z, sizeof zj);
    if (extrapolate) {
        tau = age * r->T + extra_s;
        zj[0] += tau * n->z[1] + 0.5 * tau * tau * n->z[2];
        zj[1] += tau * n->z[2];
    }
    e[0] = a * (zc[0] - zj[0]);
    e[1] = a * (zc[1] - zj[1]);
    e[2] = a * (zc[2] - zj[2]);
    *as = a * n->s;
    *lii = a;
}

static double kv_dot(const cfg_t *c, const double e[3])
{
    return fr(c->kv[0]) * e[0] + fr(c->kv[1]) * e[1] + fr(c->kv[2]) * e[2];
}

/* One period; returns u, writes dhat and the broadcast s. */
static double ref_step(ref_t *r, uint32_t tick, const double x[3], double *dhat_out, double *s_out)
{
    const cfg_t *c = &r->c;
    const int pred = c->lin == 0u;
    double z3 = ref_z3(c, x), zc[3], e[3], as, lii, s, dhat = r->dhat, comp, v, u, phi;
    zc[0] = x[0];
    zc[1] = x[1];
    zc[2] = z3;
    if (c->obs == 1u) { /* local: dhat = xi + l x2, xi' = -l (z3 + dhat), trapezoid on z3 */
        if (!r->started) {
            r->xi = -r->l * x[1];
        } else {
            r->xi -= r->l * r->T * (0.5 * (r->z3_prev + z3) + r->dhat);
        }
        dhat = r->xi + r->l * x[1];
        zc[2] = z3 + dhat;
    }
    ref_cons(r, tick, zc, 0.0, pred, e, &as, &lii);
    s = -kv_dot(c, e);
    if (c->obs == 0u) { /* paper, eq. 12 distributed: dhat += T(-q (l_ii s_i - sum a_ij s_j) - Md dhat) */
        dhat = r->started ? dhat + r->T * (-r->q * (lii * r->s_prev - as) - r->md * dhat) : 0.0;
        comp = fr(c->qd) * dhat;
    } else if (c->obs == 1u) {
        comp = fr(c->theta[1]) * dhat;
    } else {
        dhat = 0.0;
        comp = 0.0;
    }
    v = fr(c->kp[0]) * zc[0] + fr(c->kp[1]) * zc[1] + fr(c->kp[2]) * zc[2] + fr(c->c) * kv_dot(c, e) + comp;
    u = ref_lin(c, x, v, &phi);
    if (pred) { /* Euler over T/2 with u, recompute at the mid-period state */
        const double h = 0.5 * r->T, d_est = c->obs == 1u ? dhat : 0.0;
        double xm[3], zm[3], em[3], asm_, liim;
        xm[0] = x[0] + h * x[1];
        xm[1] = x[1] + h * (z3 + d_est);
        xm[2] = x[2] + h * (-fr(c->theta[3]) * x[1] - fr(c->theta[4]) * x[2] + fr(c->theta[5]) * phi * u);
        zm[0] = xm[0];
        zm[1] = xm[1];
        zm[2] = ref_z3(c, xm) + (c->obs == 1u ? dhat : 0.0);
        ref_cons(r, tick, zm, h, 1, em, &asm_, &liim);
        v = fr(c->kp[0]) * zm[0] + fr(c->kp[1]) * zm[1] + fr(c->kp[2]) * zm[2] + fr(c->c) * kv_dot(c, em) + comp;
        u = ref_lin(c, xm, v, &phi);
    }
    r->dhat = dhat;
    r->z3_prev = z3;
    r->s_prev = s;
    r->started = 1;
    *dhat_out = dhat;
    *s_out = s;
    return u;
}

/* ---- the bench -------------------------------------------------------------------------------- */
static unsigned char ctl_mem[2][8192];

typedef struct {
    double du, ddhat, ds;        /* worst absolute errors */
    double dhat_ref_max, u_ref_max;
    unsigned u_limited;          /* steps where the reference clamped u */
} worst_t;

static void run_case(const cfg_t *c, const char *label)
{
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    eha_plant_params_t pp;
    eha_load_t load;
    eha_plant_t plant;
    const double x0[1][3] = {{0.01, 0.0, 50.0}};
    const double T = c->period_us * 1e-6, wn = 2.0 * 3.14159265358979 * 0.7;
    mehas_params_t p;
    ref_t ref;
    worst_t w[2];
    uint32_t k;
    int b, fails0 = mtest_failed_;
    memset(w, 0, sizeof w);
    memset(&pp, 0, sizeof pp);
    memcpy(pp.theta, c->theta, sizeof pp.theta);
    pp.supply_pressure_Pa = c->ps;
    pp.return_pressure_Pa = 2e5;
    pp.piston_area_m2 = c->area;
    pp.valve_limit_V = c->umax;
    memset(&load, 0, sizeof load);
    load.kind = EHA_LOAD_SINE; /* F_L = 60 N sin(2 pi 1.3 t): d = -th3 F_L, 30 m/s^2 */
    load.amplitude_N[0] = 60.0;
    load.omega_rad_s = 2.0 * 3.14159265358979 * 1.3;
    CHECK(eha_plant_init(&plant, 1, &pp, &load, x0) == 0);
    CHECK(cfg_params(c, &p) == 0);
    for (b = 0; b < 2; b++) {
        CHECK(vts[b]->ctl_size <= sizeof ctl_mem[b]);
        CHECK(vts[b]->init(ctl_mem[b]) == MEHAS_OK && vts[b]->configure(ctl_mem[b], &p) == MEHAS_OK &&
              vts[b]->reset(ctl_mem[b]) == MEHAS_OK);
    }
    ref_init(&ref, c);
    for (k = 0; k < STEPS; k++) {
        mehas_sensors_t sn;
        double x[3], u_ref, dhat_ref, s_ref;
        /* the neighbour's broadcast of period k-1 (every consensus period), moving on a sine */
        if (k > 0u && (k - 1u) % c->divider == 0u) {
            double t = (k - 1u) * T, zi3;
            mehas_state_msg_t m;
            double zj[3], e[3];
            zj[0] = -0.02 + 0.015 * sin(wn * t);
            zj[1] = 0.015 * wn * cos(wn * t);
            zj[2] = -0.015 * wn * wn * sin(wn * t);
            zi3 = ref_z3(c, plant.x[0]);
            e[0] = fr(c->w) * (zj[0] - plant.x[0][0]); /* the neighbour's own consensus error */
            e[1] = fr(c->w) * (zj[1] - plant.x[0][1]);
            e[2] = fr(c->w) * (zj[2] - zi3);
            m.tick = k - 1u;
            m.node_id = 2;
            m.z1_m_q24 = toq(zj[0], MEHAS_Q_X1);
            m.z2_m_s_q24 = toq(zj[1], MEHAS_Q_X2);
            m.z3_m_s2_q16 = toq(zj[2], MEHAS_Q_Z3);
            m.s_m_s3_q8 = toq(-kv_dot(c, e), MEHAS_Q_S);
            for (b = 0; b < 2; b++) CHECK(vts[b]->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
            ref.nbr.valid = 1;
            ref.nbr.tick = m.tick;
            ref.nbr.z[0] = unq(m.z1_m_q24, MEHAS_Q_X1);
            ref.nbr.z[1] = unq(m.z2_m_s_q24, MEHAS_Q_X2);
            ref.nbr.z[2] = unq(m.z3_m_s2_q16, MEHAS_Q_Z3);
            ref.nbr.s = unq(m.s_m_s3_q8, MEHAS_Q_S);
        }
        sn.x1_m_q24 = toq(plant.x[0][0], MEHAS_Q_X1);
        sn.x2_m_s_q24 = toq(plant.x[0][1], MEHAS_Q_X2);
        sn.x3_N_q11 = toq(plant.x[0][2], MEHAS_Q_X3);
        x[0] = unq(sn.x1_m_q24, MEHAS_Q_X1);
        x[1] = unq(sn.x2_m_s_q24, MEHAS_Q_X2);
        x[2] = unq(sn.x3_N_q11, MEHAS_Q_X3);
        u_ref = ref_step(&ref, k, x, &dhat_ref, &s_ref);
        for (b = 0; b < 2; b++) {
            mehas_output_t o;
            mehas_state_msg_t st;
            double u, dhat, s, du, dd;
            CHECK(vts[b]->step(ctl_mem[b], k, &sn, &o, &st) == MEHAS_OK);
            u = unq(o.u_V_q24, MEHAS_Q_U);
            dhat = unq(o.dhat_m_s2_q16, MEHAS_Q_Z3);
            s = unq(st.s_m_s3_q8, MEHAS_Q_S);
            du = fabs(u - u_ref);
            dd = fabs(dhat - dhat_ref);
            if (du > w[b].du) w[b].du = du;
            if (dd > w[b].ddhat) w[b].ddhat = dd;
            if (fabs(s - s_ref) > w[b].ds) w[b].ds = fabs(s - s_ref);
            CHECK((o.limit_flags & MEHAS_LIMIT_NUMERIC) == 0u);
            CHECK_MSG(dd <= DHAT_ABS + DHAT_REL * fabs(dhat_ref), "%s %s step %u: dhat %.9g ref %.9g", label,
                      vts[b]->name, (unsigned)k, dhat, dhat_ref);
            CHECK_MSG(du <= U_ABS + U_REL * fabs(u_ref), "%s %s step %u: u %.9g ref %.9g", label, vts[b]->name,
                      (unsigned)k, u, u_ref);
            if (mtest_failed_ > fails0 + 10) break; /* enough evidence */
        }
        if (mtest_failed_ > fails0 + 10) break;
        if (fabs(dhat_ref) > w[0].dhat_ref_max) w[0].dhat_ref_max = fabs(dhat_ref);
        if (fabs(u_ref) > w[0].u_ref_max) w[0].u_ref_max = fabs(u_ref);
        if (fabs(u_ref) >= fr(c->umax)) w[0].u_limited++;
        eha_plant_set_u(&plant, 0, u_ref);
        eha_plant_advance(&plant, T, 4);
    }
    printf("test_observer_ref: %-22s %u steps: |dhat_ref| <= %.3g m/s^2, |u_ref| <= %.3g V (%u clamped); worst "
           "|ddhat| float %.3g fixed %.3g m/s^2, |du| float %.3g fixed %.3g V, |ds| float %.3g fixed %.3g m/s^3\n",
           label, (unsigned)k, w[0].dhat_ref_max, w[0].u_ref_max, w[0].u_limited, w[0].ddhat, w[1].ddhat, w[0].du,
           w[1].du, w[0].ds, w[1].ds);
    /* the case must exercise the observer: a load it estimates (local) or a consensus error it
     * integrates (paper), not a trajectory where dhat stays near 0 */
    if (k == STEPS) {
        CHECK_MSG(w[0].dhat_ref_max > (c->obs == 1u ? 10.0 : 1.0), "%s: dhat_ref stayed at %.3g", label,
                  w[0].dhat_ref_max);
    }
}

int main(void)
{
    static const struct { unsigned obs, lin, divider; const char *label; } cases[] = {
        {1, 0, 1, "local predictive /1"},  {1, 1, 1, "local naive /1"},  {1, 0, 10, "local predictive /10"},
        {0, 0, 1, "paper predictive /1"},  {0, 1, 1, "paper naive /1"},  {0, 0, 10, "paper predictive /10"},
    };
    size_t i;
    printf("test_observer_ref: bounds |ddhat| <= %.3g + %.3g |dhat_ref| m/s^2, |du| <= %.3g + %.3g |u_ref| V%s\n",
           DHAT_ABS, DHAT_REL, U_ABS, U_REL, OBSREF_PERTURB != 1.0 ? " (reference PERTURBED: this run must fail)" : "");
    for (i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        cfg_t c;
        cfg_default(&c);
        c.obs = cases[i].obs;
        c.lin = cases[i].lin;
        c.divider = cases[i].divider;
        run_case(&c, cases[i].label);
    }
    return MTEST_SUMMARY("test_observer_ref");
}
