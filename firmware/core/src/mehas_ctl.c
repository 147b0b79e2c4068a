/* mehas_ctl.c - the synchronization controller of one node, written once for both numeric builds.
 *
 * Per period k (docs/core.md has the derivation):
 *   z      = [x1, x2, -th1 x1 - th2 x2 + th3 x3]                 (Lie-derivative coordinates)
 *   dhat   : observer update (paper eq. 12 distributed, or the local DOB, or none)
 *   zc     = z, with zc3 = z3 + dhat for the local observer        (control coordinates)
 *   e      = sum_j a_ij (zc - z_j)                                 (neighbours, extrapolated)
 *   s      = -Kv e = Bc^T P^-1 e                                   (broadcast with zc)
 *   v      = Kp zc + c Kv e + comp,   comp = q dhat (paper) | th2 dhat (local) | 0
 *   u      = (v - Lf^3 h) / (th3 th6 sqrt(ps - sgn(.) x3/Ap))      (eq. 5-6, sign from numerator)
 * Predictive linearization: u is computed once from x(t_k), the plant model is stepped T/2 with
 * it (Euler), and u is recomputed at the predicted mid-period state, with neighbours
 * extrapolated to the same instant. Under a zero-order hold this makes the linearization error
 * second order in T instead of first order (notes §3).
 */
#include "mehas_num.h"
#include "mehas_params_internal.h"
#include "mehas/mehas_vel_est.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */
#include "mehas/mehas_traj.h"

enum { LIN_PREDICTIVE = 0, LIN_NAIVE = 1 };
enum { OBS_PAPER = 0, OBS_LOCAL = 1, OBS_NONE = 2 };

/* The step's helpers: inlined in the float build (a few FPU instructions each); in the fixed
 * build the compiler decides, for code size on a Cortex-M0+. */
#ifdef MEHAS_NUMERIC_FIXED
#define CTL_INLINE static
#else
#define CTL_INLINE MH_INLINE
#endif

/* The consensus reuses the extrapolation horizon of the previous neighbour when the ages are
 * equal (neighbours that sent in the same period): two signal products saved per neighbour in
 * the fixed build; in the float build the test costs more than the two multiplies. The same
 * values either way. */
#ifdef MEHAS_NUMERIC_FIXED
#define CTL_SHARE_TAU 1
#else
#define CTL_SHARE_TAU 0
#endif

/* Fixed build only, where each saves a multi-word product or a library call; on the M4F the
 * three multiply-adds and the UDIV cost less than the tests:
 * - CTL_VCONS_FROM_S: c Kv e = -c s from the guarded accumulator of s (one product, not three);
 * - CTL_BC_PHASE: tick % consensus_divider counted from step to step;
 * - CTL_ZC3_ONE: without the local observer (zc3 = z3) the second pass's two z3 terms in one
 *   product;
 * - CTL_TAU_TABLE: the extrapolation horizons of the short ages from a table filled at configure
 *   time (two signal products per step, or per distinct age, saved). */
#ifdef MEHAS_NUMERIC_FIXED
#define CTL_VCONS_FROM_S 1
#define CTL_BC_PHASE 1
#define CTL_ZC3_ONE 1
#define CTL_TAU_TABLE 1
#else
#define CTL_VCONS_FROM_S 0
#define CTL_BC_PHASE 0
#define CTL_ZC3_ONE 0
#define CTL_TAU_TABLE 0
#endif

const char *mehas_numeric_name(void)
{
#ifdef MEHAS_NUMERIC_FIXED
    return "fixed";
#else
    return "float";
#endif
}

static void bytes_zero(void *p, uint32_t n)
{
    unsigned char *b = (unsigned char *)p;
    uint32_t i;
    for (i = 0; i < n; i++) {
        b[i] = 0u;
    }
}

int mehas_ctl_init(mehas_ctl_t *ctl)
{
    if (ctl == 0) {
        return MEHAS_ERR_ARG;
    }
    bytes_zero(ctl, (uint32_t)sizeof *ctl);
    return MEHAS_OK;
}

static mehas_gain_t gain_param(const mehas_params_t *p, mehas_param_id_t id)
{
    mehas_gain_t g;
    (void)mh_gain_from_f32(p->scalar_f32[id], &g); /* validated before use */
    return g;
}

static int32_t int_param(const mehas_params_t *p, mehas_param_id_t id)
{
    return mehas_f32_to_int(p->scalar_f32[id]);
}

/* a > b for gains */
static int gain_gt(mehas_gain_t a, mehas_gain_t b)
{
    return mh_gain_sign(mh_gain_add(a, mh_gain_neg(b))) > 0;
}

/* A neighbour's extrapolation horizon over `age` periods, tau = 2 age (T/2), and tau^2/2, Q_TAU
 * (the step's expressions; configure tabulates them for the short ages in the fixed build). */
static mehas_num_t tau_of(mehas_num_t half_period_s, uint32_t age)
{
    return mh_smul(half_period_s, Q_T, mh_from_raw((int32_t)(2u * age), 0), 0, Q_TAU);
}
static mehas_num_t tau2h_of(mehas_num_t tau)
{
    return mh_half(mh_smul(tau, Q_TAU, tau, Q_TAU, Q_TAU));
}

/* ---- velocity from position (docs/arm.md, "The velocity estimator") ---------------------------
 * With MEHAS_PARAM_VEL_EST_BW_RAD_S > 0 the node does not use the sensor's velocity: the step
 * replaces x2 by the estimate from x1 before anything reads it. The estimator is integer only in
 * both numeric builds (mehas_vel_est.c), so both see the same x2. */

/* A validated binary32 pattern in [2^-16, 2^8) as Q16, rounded to nearest: integer only. */
static uint32_t f32_to_q16(uint32_t bits)
{
    const int32_t e = (int32_t)((bits >> 23) & 0xFFu) - 127;
    const uint32_t m = (bits & 0x7FFFFFu) | 0x800000u; /* value = m 2^(e-23), Q16 = m 2^(e-7) */
    if ((bits & 0x7FFFFFFFu) == 0u || e < -16) {
        return 0u;
    }
    if (e > 7) {
        return 0xFFFFFFFFu; /* >= 256: outside the domain (vel_est_zeta <= 4 is validated before) */
    }
    if (e == 7) {
        return m;
    }
    return (m + (1u << (uint32_t)(6 - e))) >> (uint32_t)(7 - e);
}

/* Configures c->vel from the parameter set (c->period_us set). MEHAS_ERR_CONFIG when the
 * estimator's discrete loop would leave its stability region (mehas_vel_est_configure). */
static int vel_est_configure(mehas_ctl_t *c, const mehas_params_t *p)
{
    const int32_t bw = mehas_f32_to_int(p->ext_f32[MEHAS_PARAM_VEL_EST_BW_RAD_S - MEHAS_PARAM_EXT_FIRST]);
    const uint32_t zeta_q16 = f32_to_q16(p->ext_f32[MEHAS_PARAM_VEL_EST_ZETA - MEHAS_PARAM_EXT_FIRST]);
    c->vel_est_on = 0u;
    if (bw <= 0) {
        return MEHAS_OK;
    }
    if (mehas_vel_est_configure(&c->vel, (uint32_t)bw, zeta_q16, c->period_us) != MEHAS_OK) {
        return MEHAS_ERR_CONFIG;
    }
    c->vel_est_on = 1u;
    return MEHAS_OK;
}

/* The samples the step uses: *in, or a copy with x2 = the estimate from x1. */
static const mehas_sensors_t *vel_est_input(mehas_ctl_t *c, const mehas_sensors_t *in, mehas_sensors_t *buf)
{
    if (c->vel_est_on == 0u) {
        return in;
    }
    *buf = *in;
    buf->x2_m_s_q24 = mehas_vel_est_step(&c->vel, in->x1_m_q24);
    return buf;
}

/* ---- leader and followers (docs/core.md, "Leader and followers") ------------------------------
 * role 0 (consensus): nothing changes, and the step does no extra arithmetic.
 * role 1 (leader):   v = Kp (zc - zref) + r''' + c Kv e + comp, zref = [r, r', r''] of the
 *                    reference (mehas_traj.h); a leader has no neighbours (e = 0).
 * role 2 (follower): v = Kp (zc - zbar) + c Kv e + comp, zbar = sum_j a_ij z_j / sum_j a_ij over
 *                    the active neighbours; zbar = zc - e / W needs no second sum. With no active
 *                    neighbour the Kp term acts on zc, as in role 0.
 * Either is today's v plus the term role_term() returns: -Kp zref + r''' or -Kp zbar. */
enum { ROLE_CONSENSUS = 0, ROLE_LEADER = 1, ROLE_FOLLOWER = 2 };

/* 0: the role hooks compiled out, for tests/c/test_roles_off.c, which checks that role 0 steps
 * bit for bit as a core without them does. */
#ifndef MEHAS_CTL_ROLES
#define MEHAS_CTL_ROLES 1
#endif

/* The role's code stays out of the step's body: role 0 pays only the test of c->role. */
#if defined(__GNUC__)
#define CTL_OUTLINE static __attribute__((noinline))
#else
#define CTL_OUTLINE static
#endif

static uint32_t ext_param(const mehas_params_t *p, mehas_param_id_t id)
{
    return p->ext_f32[(uint32_t)id - (uint32_t)MEHAS_PARAM_EXT_FIRST];
}

/* After the neighbour table and Kp are set. MEHAS_ERR_CONFIG: a leader with neighbours, a follower
 * without, a reference on a node that is not the leader, or a reference mehas_traj_configure
 * refuses. */
static int role_configure(mehas_ctl_t *c, const mehas_params_t *p, mehas_gain_t period)
{
    const uint32_t role = (uint32_t)mehas_f32_to_int(ext_param(p, MEHAS_PARAM_ROLE));
    const uint32_t kind = (uint32_t)mehas_f32_to_int(ext_param(p, MEHAS_PARAM_REF_KIND));
    const mehas_gain_t half = mh_gain_inv(mh_gain_from_int(2));
    const mehas_gain_t h = mh_gain_mul(period, half), h2h = mh_gain_mul(mh_gain_mul(h, h), half);
    uint32_t rp[4], i;
    c->role = (uint8_t)role;
    if ((role == ROLE_LEADER && c->n_nbrs != 0u) || (role == ROLE_FOLLOWER && c->n_nbrs == 0u) ||
        (role != ROLE_LEADER && kind != (uint32_t)MEHAS_TRAJ_NONE)) {
        return MEHAS_ERR_CONFIG;
    }
    for (i = 0; i < 4u; i++) {
        rp[i] = ext_param(p, (mehas_param_id_t)((uint32_t)MEHAS_PARAM_REF_P0 + i));
    }
    if (mehas_traj_configure(&c->traj, kind, rp, c->period_us) != MEHAS_OK) {
        return MEHAS_ERR_CONFIG;
    }
    for (i = 0; i < 3u; i++) {
        c->kpn[i] = mh_gain_neg(c->kp[i]);
    }
    /* -Kp zbar' with zbar' = zbar moved on over h along the chain of integrators, as the
     * neighbours are (v_cons_mid): the gains folded here */
    c->kpmn1 = mh_gain_neg(mh_gain_add(c->kp[1], mh_gain_mul(h, c->kp[0])));
    c->kpmn2 = mh_gain_neg(mh_gain_add(mh_gain_add(c->kp[2], mh_gain_mul(h, c->kp[1])), mh_gain_mul(h2h, c->kp[0])));
    c->inv_lii = (c->n_nbrs != 0u) ? mh_gain_inv(c->lii) : mh_gain_from_int(0);
    return MEHAS_OK;
}

int mehas_ctl_configure(mehas_ctl_t *ctl, const mehas_params_t *p)
{
    mehas_ctl_t c;
    mehas_gain_t a0, a1, a2, period, half, one, ps, margin;
    uint32_t i, k;
    int rc;
    if (ctl == 0 || p == 0) {
        return MEHAS_ERR_ARG;
    }
    /* Re-validate everything: the set may come from storage rather than mehas_params_set. */
    for (i = 0; i < (uint32_t)MEHAS_PARAM_NBR_ID; i++) {
        rc = mehas_param_check((mehas_param_id_t)i, p->scalar_f32[i]);
        if (rc != MEHAS_OK) {
            return rc;
        }
    }
    for (k = 0; k < MEHAS_MAX_NEIGHBOURS; k++) {
        rc = mehas_param_check(MEHAS_PARAM_NBR_ID, p->nbr_id_f32[k]);
        if (rc == MEHAS_OK) {
            rc = mehas_param_check(MEHAS_PARAM_NBR_WEIGHT, p->nbr_weight_f32[k]);
        }
        if (rc != MEHAS_OK) {
            return rc;
        }
    }
    for (i = (uint32_t)MEHAS_PARAM_EXT_FIRST; i < (uint32_t)MEHAS_PARAM_COUNT; i++) {
        rc = mehas_param_check((mehas_param_id_t)i, p->ext_f32[i - (uint32_t)MEHAS_PARAM_EXT_FIRST]);
        if (rc != MEHAS_OK) {
            return rc;
        }
    }
    bytes_zero(&c, (uint32_t)sizeof c);
    c.node_id = (uint8_t)int_param(p, MEHAS_PARAM_NODE_ID);
    c.period_us = (uint32_t)int_param(p, MEHAS_PARAM_PERIOD_US);
    c.consensus_divider = (uint16_t)int_param(p, MEHAS_PARAM_CONSENSUS_DIVIDER);
    c.linearization = (uint8_t)int_param(p, MEHAS_PARAM_LINEARIZATION);
    c.observer = (uint8_t)int_param(p, MEHAS_PARAM_OBSERVER);
    c.timeout_ticks = (uint32_t)int_param(p, MEHAS_PARAM_NBR_TIMEOUT_US) / c.period_us;
    /* The neighbour timeout bounds how far a neighbour's state is extrapolated; shorter than two
     * exchange periods it would drop every neighbour between two broadcasts, and 0 (once "never")
     * would extrapolate a silent neighbour without bound: both are configuration errors. */
    if (c.timeout_ticks < 2u * (uint32_t)c.consensus_divider) {
        return MEHAS_ERR_CONFIG;
    }
    if (vel_est_configure(&c, p) != MEHAS_OK) {
        return MEHAS_ERR_CONFIG;
    }

    c.th1 = gain_param(p, MEHAS_PARAM_THETA1);
    c.th2 = gain_param(p, MEHAS_PARAM_THETA2);
    c.th3 = gain_param(p, MEHAS_PARAM_THETA3);
    c.th4 = gain_param(p, MEHAS_PARAM_THETA4);
    c.th5 = gain_param(p, MEHAS_PARAM_THETA5);
    c.th6 = gain_param(p, MEHAS_PARAM_THETA6);
    c.th36 = mh_gain_mul(c.th3, c.th6);
    /* Lf^3 h = th1 th2 x1 - (th1 - th2^2 + th3 th4) x2 - (th2 th3 + th3 th5) x3  (eq. 4) */
    c.lf1 = mh_gain_mul(c.th1, c.th2);
    c.lf2 = mh_gain_add(mh_gain_add(c.th1, mh_gain_neg(mh_gain_mul(c.th2, c.th2))),
                        mh_gain_mul(c.th3, c.th4));
    c.lf3 = mh_gain_mul(c.th3, mh_gain_add(c.th2, c.th5));
    c.inv_area = mh_gain_inv(gain_param(p, MEHAS_PARAM_PISTON_AREA_M2));

    /* Kp must place the poles of s^3 + a2 s^2 + a1 s + a0 in the left half plane (Routh). */
    for (i = 0; i < 3u; i++) {
        c.kp[i] = gain_param(p, (mehas_param_id_t)((uint32_t)MEHAS_PARAM_KP0 + i));
        c.kvneg[i] = mh_gain_neg(gain_param(p, (mehas_param_id_t)((uint32_t)MEHAS_PARAM_KV0 + i)));
        c.ckv[i] = mh_gain_mul(gain_param(p, MEHAS_PARAM_C), mh_gain_neg(c.kvneg[i]));
    }
    a0 = mh_gain_neg(c.kp[0]);
    a1 = mh_gain_neg(c.kp[1]);
    a2 = mh_gain_neg(c.kp[2]);
    if (mh_gain_sign(a0) <= 0 || mh_gain_sign(a2) <= 0 || !gain_gt(mh_gain_mul(a1, a2), a0)) {
        return MEHAS_ERR_CONFIG;
    }

    c.qd = gain_param(p, MEHAS_PARAM_QD);
    c.l = gain_param(p, MEHAS_PARAM_LOCAL_GAIN_PER_S);
    period = mh_gain_mul(mh_gain_from_int((int32_t)c.period_us), mh_gain_inv(mh_gain_from_int(1000000)));
    half = mh_gain_inv(mh_gain_from_int(2));
    one = mh_gain_from_int(1);
    c.period_s = mh_gain_to_sig(period, Q_T);
    c.half_period_s = mh_gain_to_sig(mh_gain_mul(period, half), Q_T);
#if CTL_TAU_TABLE
    for (k = 0; k < MEHAS_TAU_TABLE; k++) {
        c.tau_tab[k] = tau_of(c.half_period_s, k);
        c.tau2h_tab[k] = tau2h_of(c.tau_tab[k]);
    }
#endif
    {
        /* combined constants of the predictive step (docs/core.md) */
        const mehas_gain_t h = mh_gain_mul(period, half), h2h = mh_gain_mul(mh_gain_mul(h, h), half);
        c.n1 = mh_gain_add(mh_gain_add(c.kp[0], mh_gain_neg(c.lf1)), mh_gain_neg(mh_gain_mul(c.kp[2], c.th1)));
        c.n2 = mh_gain_add(mh_gain_add(c.kp[1], c.lf2), mh_gain_neg(mh_gain_mul(c.kp[2], c.th2)));
        c.n3 = mh_gain_add(c.lf3, mh_gain_mul(c.kp[2], c.th3));
        c.kdl = mh_gain_add(c.kp[2], c.th2);
        c.inv_th36 = mh_gain_inv(c.th36);
        c.hth4n = mh_gain_neg(mh_gain_mul(h, c.th4));
        c.hth5n = mh_gain_neg(mh_gain_mul(h, c.th5));
        c.hth6 = mh_gain_mul(h, c.th6);
        c.vm1 = mh_gain_add(c.ckv[1], mh_gain_mul(h, c.ckv[0]));
        c.vm2 = mh_gain_add(mh_gain_add(c.ckv[2], mh_gain_mul(h, c.ckv[1])), mh_gain_mul(h2h, c.ckv[0]));
        c.vmw = mh_gain_neg(mh_gain_mul(h2h, c.ckv[0]));
    }
    c.lt = mh_gain_mul(c.l, period);
    c.qt = mh_gain_mul(c.qd, period);
    c.mdt = mh_gain_mul(gain_param(p, MEHAS_PARAM_MD), period);
    /* Discrete observers: keep the Euler/trapezoid steps well inside their stability region. */
    if (gain_gt(c.lt, half) || gain_gt(c.mdt, one)) {
        return MEHAS_ERR_CONFIG;
    }

    ps = gain_param(p, MEHAS_PARAM_SUPPLY_PRESSURE_PA);
    margin = gain_param(p, MEHAS_PARAM_SQRT_MARGIN_PA);
    if (!gain_gt(ps, margin)) {
        return MEHAS_ERR_CONFIG;
    }
    c.ps_pa = mh_gain_to_sig(ps, Q_P);
    c.margin_pa = mh_gain_to_sig(margin, Q_P);
    c.umax_g = gain_param(p, MEHAS_PARAM_VALVE_LIMIT_V);
    c.umax = mh_gain_to_sig(c.umax_g, Q_U);

    c.lii = mh_gain_from_int(0);
    for (k = 0; k < MEHAS_MAX_NEIGHBOURS; k++) {
        int32_t id = mehas_f32_to_int(p->nbr_id_f32[k]);
        mehas_gain_t w;
        (void)mh_gain_from_f32(p->nbr_weight_f32[k], &w);
        if (id == (int32_t)MEHAS_NBR_UNUSED || mh_gain_sign(w) <= 0) {
            continue;
        }
        if (id == (int32_t)c.node_id) {
            return MEHAS_ERR_CONFIG;
        }
        for (i = 0; i < c.n_nbrs; i++) {
            if (c.nbr[i].id == (uint8_t)id) {
                return MEHAS_ERR_CONFIG;
            }
        }
        c.nbr[c.n_nbrs].id = (uint8_t)id;
        c.nbr[c.n_nbrs].weight = w;
        c.n_nbrs++;
        c.lii = mh_gain_add(c.lii, w);
    }
    c.omdt = mh_gain_add(one, mh_gain_neg(c.mdt));
    c.qtl_neg = mh_gain_neg(mh_gain_mul(c.qt, c.lii));
    for (i = 0; i < c.n_nbrs; i++) {
        c.qtw[i] = mh_gain_mul(c.qt, c.nbr[i].weight);
    }
    c.vmw_l = mh_gain_mul(c.vmw, c.lii);
    c.ckv2_l = mh_gain_mul(c.ckv[2], c.lii);
    c.ckv2_l_neg = mh_gain_neg(c.ckv2_l);
    c.negc = mh_gain_neg(gain_param(p, MEHAS_PARAM_C));
    c.zc3m = mh_gain_add(c.vmw_l, c.ckv2_l_neg);
    c.m1 = mh_gain_add(c.n1, mh_gain_neg(mh_gain_mul(c.ckv2_l, c.th1)));
    c.m2 = mh_gain_add(c.n2, mh_gain_neg(mh_gain_mul(c.ckv2_l, c.th2)));
    c.m3 = mh_gain_add(c.n3, mh_gain_mul(c.ckv2_l, c.th3));
    if (MEHAS_CTL_ROLES && role_configure(&c, p, period) != MEHAS_OK) {
        return MEHAS_ERR_CONFIG;
    }
    c.configured = 1u;
    *ctl = c;
    return MEHAS_OK;
}

int mehas_ctl_reset(mehas_ctl_t *ctl)
{
    uint32_t k;
    if (ctl == 0) {
        return MEHAS_ERR_ARG;
    }
    if (ctl->configured == 0u) {
        return MEHAS_ERR_STATE;
    }
    ctl->started = 0u;
    ctl->xi = mh_zero();
    ctl->dhat = mh_zero();
    ctl->z3_prev = mh_zero();
    ctl->s_prev = mh_zero();
    mehas_vel_est_reset(&ctl->vel);
    for (k = 0; k < MEHAS_MAX_NEIGHBOURS; k++) {
        ctl->nbr[k].valid = 0u;
    }
    return MEHAS_OK;
}

/* Keeps msg in n when n holds nothing yet or msg is newer (wrap-safe): the latest sample only. */
CTL_INLINE void nbr_store(mehas_nbr_t *n, const mehas_state_msg_t *msg)
{
    if (n->valid == 0u || (int32_t)(msg->tick - n->msg.tick) > 0) {
        n->msg = *msg;
        n->valid = 1u;
    }
}

int mehas_ctl_nbr_update(mehas_ctl_t *ctl, const mehas_state_msg_t *msg)
{
    uint32_t k;
    if (ctl == 0 || msg == 0) {
        return MEHAS_ERR_ARG;
    }
    if (ctl->configured == 0u) {
        return MEHAS_ERR_STATE;
    }
    for (k = 0; k < ctl->n_nbrs; k++) {
        mehas_nbr_t *n = &ctl->nbr[k];
        if (n->id == msg->node_id) {
            nbr_store(n, msg);
            return MEHAS_OK;
        }
    }
    return MEHAS_ERR_UNKNOWN_NODE;
}

int mehas_ctl_nbr_update_slot(mehas_ctl_t *ctl, uint32_t slot, const mehas_state_msg_t *msg)
{
    if (ctl == 0 || msg == 0) {
        return MEHAS_ERR_ARG;
    }
    if (ctl->configured == 0u) {
        return MEHAS_ERR_STATE;
    }
    if (slot >= ctl->n_nbrs || ctl->nbr[slot].id != msg->node_id) {
        /* not the id the caller expects there (a caller's table can differ from nbr[], e.g. an
         * id above 127): the search, so the result is mehas_ctl_nbr_update's */
        return mehas_ctl_nbr_update(ctl, msg);
    }
    nbr_store(&ctl->nbr[slot], msg);
    return MEHAS_OK;
}

typedef struct {
    mehas_num_t x1, x2, x3; /* Q_X1, Q_X2, Q_X3 */
    mehas_num_t zc3;        /* Q_Z3, control coordinates */
} node_point_t;

typedef struct {
    mehas_num_t s;          /* Q_V: -Kv e */
    mehas_num_t v_cons;     /* Q_V: c Kv e */
    mh_acc_t qas;           /* Q_Z3 accumulator: q T sum_j a_ij s_j over active neighbours */
    mehas_num_t e1, e2, e3; /* Q_X1, Q_X2, Q_Z3: e = sum_j a_ij (zc - z_j) */
    mehas_gain_t lii;       /* sum of active weights */
    uint32_t stale_mask;
    uint8_t n_active;
} cons_t;

/* Consensus sums at t_k, each neighbour extrapolated over its age (2*age half periods) when
 * extrapolate; qas (the paper observer's input) only when want_paper. lii is the sum of the
 * active weights. Bounded by the neighbour table size. */
static void consensus(const mehas_ctl_t *c, uint32_t tick, const node_point_t *pt, int extrapolate,
                      int want_paper, cons_t *out)
{
    mh_acc_t e1 = mh_acc_zero(), e2 = mh_acc_zero(), e3 = mh_acc_zero(), as = mh_acc_zero();
    mehas_num_t ev1, ev2, ev3;
    mehas_num_t tau = mh_zero(), tau2h = mh_zero(); /* extrapolation horizon for age tau_age */
    uint32_t tau_age = 0u, k;
    int have_tau = 0, tau_short = 0;
    uint32_t stale = 0u, n_active = 0u; /* out->stale_mask, out->n_active, stored once */
    out->lii = c->lii;
    for (k = 0; k < c->n_nbrs; k++) {
        const mehas_nbr_t *n = &c->nbr[k];
        int32_t dt = (int32_t)(tick - n->msg.tick);
        uint32_t age = (dt > 0) ? (uint32_t)dt : 0u;
        mehas_num_t z1, z2, z3;
        if (n->valid == 0u || age > c->timeout_ticks) { /* extrapolated at most timeout_ticks */
            stale |= (uint32_t)1u << k;
            continue;
        }
        z1 = mh_from_raw(n->msg.z1_m_q24, Q_X1);
        z2 = mh_from_raw(n->msg.z2_m_s_q24, Q_X2);
        z3 = mh_from_raw(n->msg.z3_m_s2_q16, Q_Z3);
        if (extrapolate) {
            /* chain of integrators: z1 += tau z2 + tau^2/2 z3, z2 += tau z3 */
            if (!CTL_SHARE_TAU || !have_tau || age != tau_age) {
#if CTL_TAU_TABLE
                if (age < MEHAS_TAU_TABLE) { /* the same values, from configure */
                    tau = c->tau_tab[age];
                    tau2h = c->tau2h_tab[age];
                } else
#endif
                {
                    tau = tau_of(c->half_period_s, age);
                    tau2h = tau2h_of(tau);
                }
                tau_short = mh_fits16(tau) && mh_fits16(tau2h);
                tau_age = age;
                have_tau = 1;
            }
            if (tau_short) { /* a horizon below 2 ms (Q_TAU): short products */
                z1 = mh_add(z1, mh_add(mh_smul16(tau, Q_TAU, z2, Q_X2, Q_X1), mh_smul16(tau2h, Q_TAU, z3, Q_Z3, Q_X1)));
                z2 = mh_add(z2, mh_smul16(tau, Q_TAU, z3, Q_Z3, Q_X2));
            } else {
                z1 = mh_add(z1, mh_add(mh_smul(tau, Q_TAU, z2, Q_X2, Q_X1), mh_smul(tau2h, Q_TAU, z3, Q_Z3, Q_X1)));
                z2 = mh_add(z2, mh_smul(tau, Q_TAU, z3, Q_Z3, Q_X2));
            }
        }
        e1 = mh_acc_gmac(e1, n->weight, mh_sub(pt->x1, z1), Q_X1, Q_X1);
        e2 = mh_acc_gmac(e2, n->weight, mh_sub(pt->x2, z2), Q_X2, Q_X2);
        e3 = mh_acc_gmac(e3, n->weight, mh_sub(pt->zc3, z3), Q_Z3, Q_Z3);
        if (want_paper) {
            as = mh_acc_gmac(as, c->qtw[k], mh_from_raw(n->msg.s_m_s3_q8, Q_V), Q_V, Q_Z3);
        }
        n_active++;
    }
    out->stale_mask = stale;
    out->n_active = (uint8_t)n_active;
    if (stale != 0u) {
        /* the weights of the neighbours in the sum, added in slot order as configure does */
        out->lii = mh_gain_from_int(0);
        for (k = 0; k < c->n_nbrs; k++) {
            if ((stale & ((uint32_t)1u << k)) == 0u) {
                out->lii = mh_gain_add(out->lii, c->nbr[k].weight);
            }
        }
    }
    ev1 = mh_acc_out(e1, Q_X1);
    ev2 = mh_acc_out(e2, Q_X2);
    ev3 = mh_acc_out(e3, Q_Z3);
    out->e1 = ev1;
    out->e2 = ev2;
    out->e3 = ev3;
    {
        /* s = -Kv e, and c Kv e = -c s: one product on s at Q_V + Q_ACC_GUARD (the accumulator
         * itself when it fits int32, fixed build) instead of three on e */
        mh_acc_t s = mh_acc_gmul(c->kvneg[0], ev1, Q_X1, Q_V);
        mehas_num_t sg;
        s = mh_acc_gmac2(s, c->kvneg[1], ev2, Q_X2, Q_V);
        s = mh_acc_gmac(s, c->kvneg[2], ev3, Q_Z3, Q_V);
        out->s = mh_acc_out(s, Q_V);
        if (CTL_VCONS_FROM_S && mh_acc_guarded(s, &sg)) {
            out->v_cons = mh_acc_out(mh_acc_gmul(c->negc, sg, Q_V + Q_ACC_GUARD, Q_V), Q_V);
        } else { /* |s| beyond the guarded format: the three products */
            mh_acc_t vc = mh_acc_gmul(c->ckv[0], ev1, Q_X1, Q_V);
            vc = mh_acc_gmac2(vc, c->ckv[1], ev2, Q_X2, Q_V);
            vc = mh_acc_gmac(vc, c->ckv[2], ev3, Q_Z3, Q_V);
            out->v_cons = mh_acc_out(vc, Q_V);
        }
    }
    out->qas = as;
}

/* c Kv e at the predicted mid-period state, from the consensus at t_k (cs, neighbours
 * extrapolated). Over h = T/2 every neighbour's extrapolation moves on along its chain of
 * integrators (z1 += h z2 + h^2/2 z3, z2 += h z3), and this node's own prediction is the same
 * chain for x1 and x2 (x1' = x1 + h x2, x2' = x2 + h zc3, the predictor below), so with
 * W = sum of the active weights the sums over the neighbours at t_k + T/2 are
 *   e1' = e1 + h e2 + h^2/2 (e3 - W zc3),   e2' = e2 + h e3,   e3' = e3 + W (zc3' - zc3)
 * (the same quantity as summing the extrapolated neighbours again, in O(1) instead of O(N)). */
static mehas_num_t v_cons_mid(const mehas_ctl_t *c, const cons_t *cs, const node_point_t *pt,
                              const node_point_t *mid)
{
    /* c Kv e' = ckv0 e1 + vm1 e2 + vm2 e3 + vmw (W zc3) + ckv2 W (zc3' - zc3), the constants
     * folded at configure time (5 products instead of 9 with every neighbour active, else 7) */
    const mehas_gain_t w = cs->lii;
    mh_acc_t vc = mh_acc_gmul(c->ckv[0], cs->e1, Q_X1, Q_V);
    vc = mh_acc_gmac2(vc, c->vm1, cs->e2, Q_X2, Q_V);
    vc = mh_acc_gmac(vc, c->vm2, cs->e3, Q_Z3, Q_V);
    if (cs->stale_mask == 0u) { /* W = lii: its products folded at configure time */
        vc = mh_acc_gmac(vc, c->vmw_l, pt->zc3, Q_Z3, Q_V);
        vc = mh_acc_gmac(vc, c->ckv2_l, mh_sub(mid->zc3, pt->zc3), Q_Z3, Q_V);
    } else { /* fewer neighbours: cheaper than the full sum by their terms */
        vc = mh_acc_gmac(vc, c->vmw, mh_gmul(w, pt->zc3, Q_Z3, Q_Z3), Q_Z3, Q_V);
        vc = mh_acc_gmac(vc, c->ckv[2], mh_gmul(w, mh_sub(mid->zc3, pt->zc3), Q_Z3, Q_Z3), Q_Z3, Q_V);
    }
    return mh_acc_out(vc, Q_V);
}

/* z3 = th3 x3 - th1 x1 - th2 x2, Q_Z3 */
CTL_INLINE mehas_num_t z3_of(const mehas_ctl_t *c, mehas_num_t x1, mehas_num_t x2, mehas_num_t x3)
{
    mh_acc_t a = mh_acc_gmul(c->th3, x3, Q_X3, Q_Z3);
    a = mh_acc_gmac2(a, c->th1, mh_neg(x1), Q_X1, Q_Z3);
    a = mh_acc_gmac(a, c->th2, mh_neg(x2), Q_X2, Q_Z3);
    return mh_acc_out(a, Q_Z3);
}

/* v = Kp zc + c Kv e + comp, Q_V */
CTL_INLINE mehas_num_t v_of(const mehas_ctl_t *c, const node_point_t *pt, mehas_num_t v_cons, mehas_num_t comp)
{
    mh_acc_t a = mh_acc_gmul(c->kp[0], pt->x1, Q_X1, Q_V);
    a = mh_acc_gmac2(a, c->kp[1], pt->x2, Q_X2, Q_V);
    a = mh_acc_gmac(a, c->kp[2], pt->zc3, Q_Z3, Q_V);
    a = mh_acc_add(a, v_cons, Q_V, Q_V);
    a = mh_acc_add(a, comp, Q_V, Q_V);
    return mh_acc_out(a, Q_V);
}

/* Feedback linearization (eq. 5-6) from num = v - Lf^3 h (Q_V). sgn(u) = sgn(num) because
 * gamma > 0. Returns u in Q_U, clamped to +-umax. */
CTL_INLINE mehas_num_t lin_u(const mehas_ctl_t *c, const node_point_t *pt, mehas_num_t num, uint32_t *flags)
{
    mehas_num_t pl, dp, u;
    if (mh_at_rail(num)) {
        *flags |= MEHAS_LIMIT_NUMERIC;
    }
    pl = mh_gmul(c->inv_area, pt->x3, Q_X3, Q_P);
    dp = mh_is_neg(num) ? mh_add(c->ps_pa, pl) : mh_sub(c->ps_pa, pl);
    if (mh_lt(dp, c->margin_pa)) {
        dp = c->margin_pa;
        *flags |= MEHAS_LIMIT_SQRT;
    }
    u = mh_valve_u(num, Q_V, c->th36, c->inv_th36, dp, Q_U); /* num / (th3 th6 sqrt(dp)) */
    if (mh_lt(c->umax, u)) {
        u = c->umax;
        *flags |= MEHAS_LIMIT_VALVE;
    } else if (mh_lt(u, mh_neg(c->umax))) {
        u = mh_neg(c->umax);
        *flags |= MEHAS_LIMIT_VALVE;
    }
    return u;
}

/* u from v: num = v - Lf^3 h, Lf^3 h = lf1 x1 - lf2 x2 - lf3 x3 (eq. 4). */
CTL_INLINE mehas_num_t linearize(const mehas_ctl_t *c, const node_point_t *pt, mehas_num_t v, uint32_t *flags)
{
    mh_acc_t a = mh_acc_from(v, Q_V, Q_V);
    a = mh_acc_gmac2(a, c->lf1, mh_neg(pt->x1), Q_X1, Q_V);
    a = mh_acc_gmac(a, c->lf2, pt->x2, Q_X2, Q_V);
    a = mh_acc_gmac(a, c->lf3, pt->x3, Q_X3, Q_V);
    return lin_u(c, pt, mh_acc_out(a, Q_V), flags);
}

/* The predictive step's first pass: the valve flow term F = phi u of eq. 5-6 at t_k, Q_FLOW, for
 * the model step over T/2. With u = num / (th3 th6 phi) clamped to +-umax, F = num / (th3 th6)
 * clamped to +-umax phi: no division. num = v - Lf^3 h comes from the combined constants in one
 * accumulator (n1 x1 + n2 x2 + n3 x3 + c Kv e + dterm, dterm = kdl dhat for the local observer,
 * q dhat for the paper one), so v is not formed here; the second pass forms the v and u that
 * are output. */
CTL_INLINE mehas_num_t predict_flow(const mehas_ctl_t *c, const node_point_t *pt, mehas_num_t v_cons,
                                    mehas_num_t dterm, uint32_t *flags)
{
    mh_acc_t a = mh_acc_gmul(c->n1, pt->x1, Q_X1, Q_V);
    mehas_num_t num, pl, dp, f, fmax;
    a = mh_acc_gmac2(a, c->n2, pt->x2, Q_X2, Q_V);
    a = mh_acc_gmac(a, c->n3, pt->x3, Q_X3, Q_V);
    a = mh_acc_add(a, v_cons, Q_V, Q_V);
    a = mh_acc_add(a, dterm, Q_V, Q_V);
    num = mh_acc_out(a, Q_V);
    if (mh_at_rail(num)) {
        *flags |= MEHAS_LIMIT_NUMERIC;
    }
    pl = mh_gmul(c->inv_area, pt->x3, Q_X3, Q_P);
    dp = mh_is_neg(num) ? mh_add(c->ps_pa, pl) : mh_sub(c->ps_pa, pl);
    if (mh_lt(dp, c->margin_pa)) {
        dp = c->margin_pa;
    }
    f = mh_gmul(c->inv_th36, num, Q_V, Q_FLOW);
    fmax = mh_umax_phi(c->umax, c->umax_g, Q_U, dp, Q_FLOW); /* umax sqrt(dp) */
    if (mh_lt(fmax, f)) {
        f = fmax;
    } else if (mh_lt(f, mh_neg(fmax))) {
        f = mh_neg(fmax);
    }
    return f;
}

/* The role's term of v (Q_V) at t_k (half = 0) or at the predicted mid-period t_k + T/2
 * (half = 1). Leader: -Kp zref + r''' from the reference at 2 tick + half half periods. Follower:
 * -Kp zbar with zbar = zc - e / W at t_k (W the active weights; 1/W from configure with every
 * neighbour active), moved on over T/2 for half = 1. Saturating, like every signal operation. */
CTL_OUTLINE mehas_num_t role_term(const mehas_ctl_t *c, uint32_t tick, uint32_t half, node_point_t pv, cons_t cv)
{
    /* by value: the step's pt and cs do not escape, so role 0 keeps them in registers */
    const node_point_t *pt = &pv;
    const cons_t *cs = &cv;
    mh_acc_t a;
    if (c->role == (uint8_t)ROLE_LEADER) {
        mehas_ref_t r;
        mehas_traj_eval(&c->traj, tick, half, &r);
        a = mh_acc_gmul(c->kpn[0], mh_from_raw(r.r_m_q24, Q_X1), Q_X1, Q_V);
        a = mh_acc_gmac2(a, c->kpn[1], mh_from_raw(r.rd_m_s_q24, Q_X2), Q_X2, Q_V);
        a = mh_acc_gmac(a, c->kpn[2], mh_from_raw(r.rdd_m_s2_q16, Q_Z3), Q_Z3, Q_V);
        a = mh_acc_add(a, mh_from_raw(r.rddd_m_s3_q8, Q_V), Q_V, Q_V);
        return mh_acc_out(a, Q_V);
    }
    if (cs->n_active == 0u) {
        return mh_zero();
    }
    {
        const mehas_gain_t winv = (cs->stale_mask == 0u) ? c->inv_lii : mh_gain_inv(cs->lii);
        const mehas_num_t zb1 = mh_sub(pt->x1, mh_gmul(winv, cs->e1, Q_X1, Q_X1));
        const mehas_num_t zb2 = mh_sub(pt->x2, mh_gmul(winv, cs->e2, Q_X2, Q_X2));
        const mehas_num_t zb3 = mh_sub(pt->zc3, mh_gmul(winv, cs->e3, Q_Z3, Q_Z3));
        a = mh_acc_gmul(c->kpn[0], zb1, Q_X1, Q_V);
        a = mh_acc_gmac2(a, (half != 0u) ? c->kpmn1 : c->kpn[1], zb2, Q_X2, Q_V);
        a = mh_acc_gmac(a, (half != 0u) ? c->kpmn2 : c->kpn[2], zb3, Q_Z3, Q_V);
        return mh_acc_out(a, Q_V);
    }
}

int mehas_ctl_step(mehas_ctl_t *ctl, uint32_t tick, const mehas_sensors_t *in, mehas_output_t *out,
                   mehas_state_msg_t *state_out)
{
    mehas_ctl_t *c = ctl;
    mehas_sensors_t in_est;
    node_point_t pt;
    cons_t cs;
    mehas_num_t z3, dhat, comp, v, u;
    uint32_t flags = 0u;
    const int predictive = (ctl != 0) && (ctl->linearization == LIN_PREDICTIVE);
    if (ctl == 0 || in == 0 || out == 0 || state_out == 0) {
        return MEHAS_ERR_ARG;
    }
    if (c->configured == 0u) {
        return MEHAS_ERR_STATE;
    }
    in = vel_est_input(c, in, &in_est);
    pt.x1 = mh_from_raw(in->x1_m_q24, Q_X1);
    pt.x2 = mh_from_raw(in->x2_m_s_q24, Q_X2);
    pt.x3 = mh_from_raw(in->x3_N_q11, Q_X3);
    z3 = z3_of(c, pt.x1, pt.x2, pt.x3);

    pt.zc3 = z3; /* control coordinates; the local observer adds dhat below */

    /* ---- observer ---- */
    dhat = c->dhat;
    if (c->observer == OBS_LOCAL) {
        /* dhat = xi + l x2, xi' = -l (z3 + dhat): dhat' = l (d - dhat), since x2' = z3 + d.
         * Trapezoid on z3 over the last period keeps the discretization error O(T^2). */
        if (c->started == 0u) {
            c->xi = mh_neg(mh_gmul(c->l, pt.x2, Q_X2, Q_Z3));
        } else {
            mehas_num_t z3avg = mh_half(mh_add(c->z3_prev, z3));
            c->xi = mh_sub(c->xi, mh_gmul(c->lt, mh_add(z3avg, c->dhat), Q_Z3, Q_Z3));
        }
        dhat = mh_add(c->xi, mh_gmul(c->l, pt.x2, Q_X2, Q_Z3));
        pt.zc3 = mh_add(z3, dhat);
    }
    consensus(c, tick, &pt, predictive, c->observer == OBS_PAPER, &cs);
    if (c->observer == OBS_PAPER) {
        /* eq. 12, distributed: dhat' = -q (l_ii s_i - sum_j a_ij s_j) - Md dhat, forward Euler
         * with last period's own s_i and the neighbours' latest s_j. */
        if (c->started == 0u) {
            dhat = mh_zero();
        } else {
            /* dhat - q T (l_ii s_i - sum_j a_ij s_j) - Md T dhat in one accumulator, with
             * (1 - Md T), q T a_ij and (with every neighbour active) q T l_ii from configure */
            mh_acc_t a = mh_acc_gmul(c->omdt, dhat, Q_Z3, Q_Z3);
            if (cs.stale_mask == 0u) {
                a = mh_acc_gmac2(a, c->qtl_neg, c->s_prev, Q_V, Q_Z3);
            } else {
                a = mh_acc_gmac2(a, c->qt, mh_neg(mh_gmul(cs.lii, c->s_prev, Q_V, Q_V)), Q_V, Q_Z3);
            }
            a = mh_acc_sum(a, cs.qas);
            dhat = mh_acc_out(a, Q_Z3);
        }
        comp = mh_gmul(c->qd, dhat, Q_Z3, Q_V);
    } else if (c->observer == OBS_LOCAL) {
        /* th2 dhat cancels the -th2 d entering z3'; the predictive step with every neighbour
         * active does not use it (kdl dhat there), so it is formed where it is used */
        comp = mh_zero();
    } else {
        dhat = mh_zero();
        comp = mh_zero();
    }
    if (mh_at_rail(z3) || mh_at_rail(dhat)) {
        flags |= MEHAS_LIMIT_NUMERIC;
    }

    /* ---- state message: sampled at t_k, in control coordinates ---- */
    state_out->tick = tick;
    state_out->node_id = c->node_id;
    state_out->z1_m_q24 = in->x1_m_q24; /* z1 = x1, z2 = x2: the samples as they came in */
    state_out->z2_m_s_q24 = in->x2_m_s_q24;
    state_out->z3_m_s2_q16 = mh_to_raw(pt.zc3, Q_Z3);
    state_out->s_m_s3_q8 = mh_to_raw(cs.s, Q_V);
    out->stale_mask = cs.stale_mask;
    out->n_active_nbrs = cs.n_active;

    /* ---- control ---- */
    if (!predictive) {
        if (c->observer == OBS_LOCAL) {
            comp = mh_gmul(c->th2, dhat, Q_Z3, Q_V);
        }
        if (MEHAS_CTL_ROLES && c->role != (uint8_t)ROLE_CONSENSUS) {
            comp = mh_add(comp, role_term(c, tick, 0u, pt, cs));
        }
        v = v_of(c, &pt, cs.v_cons, comp);
        u = linearize(c, &pt, v, &flags);
    } else {
        /* One Euler step of the model over T/2 with the nominal u, then recompute at the
         * predicted mid-period state. x2' = z3 + d uses dhat only where it estimates d. */
        const mehas_num_t h = c->half_period_s;
        const mehas_num_t d_est = (c->observer == OBS_LOCAL) ? dhat : mh_zero();
        node_point_t mid;
        mehas_num_t dterm = (c->observer == OBS_LOCAL) ? mh_gmul(c->kdl, dhat, Q_Z3, Q_V) : comp;
        mehas_num_t dterm_mid = dterm, r_mid = mh_zero(); /* the second pass's: + the role term at T/2 */
        mehas_num_t flow;
        const int led = MEHAS_CTL_ROLES && c->role != (uint8_t)ROLE_CONSENSUS;
        if (led) {
            r_mid = role_term(c, tick, 1u, pt, cs);
            dterm_mid = mh_add(dterm, r_mid);
            dterm = mh_add(dterm, role_term(c, tick, 0u, pt, cs));
        }
        flow = predict_flow(c, &pt, cs.v_cons, dterm, &flags);
        /* x3 += h x3dot, x3dot = -th4 x2 - th5 x3 + th6 F (h folded into the gains) */
        mh_acc_t a = mh_acc_gmul(c->hth4n, pt.x2, Q_X2, Q_X3);
        mehas_num_t dx3, z3m;
        a = mh_acc_gmac2(a, c->hth5n, pt.x3, Q_X3, Q_X3);
        a = mh_acc_gmac(a, c->hth6, flow, Q_FLOW, Q_X3);
        dx3 = mh_acc_out(a, Q_X3);
        mid.x1 = mh_add(pt.x1, mh_smul(h, Q_T, pt.x2, Q_X2, Q_X1));
        mid.x2 = mh_add(pt.x2, mh_smul(h, Q_T, mh_add(z3, d_est), Q_Z3, Q_X2));
        mid.x3 = mh_add(pt.x3, dx3);
        flags &= ~(MEHAS_LIMIT_VALVE | MEHAS_LIMIT_SQRT); /* the final u decides these */
        if (cs.stale_mask == 0u) {
            /* num' = v' - Lf^3 h' in one sum, z3' substituted into the consensus term
             * ckv2 W (z3' - z3) (constants m1..m3 from configure); then v' = num' + Lf^3 h'. */
            mehas_num_t num;
            mh_acc_t b = mh_acc_gmul(c->m1, mid.x1, Q_X1, Q_V);
            b = mh_acc_gmac2(b, c->m2, mid.x2, Q_X2, Q_V);
            b = mh_acc_gmac(b, c->m3, mid.x3, Q_X3, Q_V);
            if (!CTL_ZC3_ONE || c->observer == OBS_LOCAL) {
                b = mh_acc_gmac(b, c->ckv2_l_neg, z3, Q_Z3, Q_V);
                b = mh_acc_gmac(b, c->vmw_l, pt.zc3, Q_Z3, Q_V);
            } else { /* zc3 = z3: (vmw lii - ckv2 lii) z3, one product */
                b = mh_acc_gmac(b, c->zc3m, z3, Q_Z3, Q_V);
            }
            b = mh_acc_gmac(b, c->ckv[0], cs.e1, Q_X1, Q_V);
            b = mh_acc_gmac(b, c->vm1, cs.e2, Q_X2, Q_V);
            b = mh_acc_gmac(b, c->vm2, cs.e3, Q_Z3, Q_V);
            b = mh_acc_add(b, dterm_mid, Q_V, Q_V);
            num = mh_acc_out(b, Q_V);
            b = mh_acc_from(num, Q_V, Q_V);
            b = mh_acc_gmac2(b, c->lf1, mid.x1, Q_X1, Q_V);
            b = mh_acc_gmac(b, c->lf2, mh_neg(mid.x2), Q_X2, Q_V);
            b = mh_acc_gmac(b, c->lf3, mh_neg(mid.x3), Q_X3, Q_V);
            v = mh_acc_out(b, Q_V);
            u = lin_u(c, &mid, num, &flags);
        } else { /* fewer neighbours in the sums: the unfolded form */
            z3m = z3_of(c, mid.x1, mid.x2, mid.x3);
            mid.zc3 = (c->observer == OBS_LOCAL) ? mh_add(z3m, dhat) : z3m;
            if (c->observer == OBS_LOCAL) {
                comp = mh_gmul(c->th2, dhat, Q_Z3, Q_V);
            }
            v = v_of(c, &mid, v_cons_mid(c, &cs, &pt, &mid), led ? mh_add(comp, r_mid) : comp);
            u = linearize(c, &mid, v, &flags);
        }
        if (mh_at_rail(dx3)) {
            flags |= MEHAS_LIMIT_NUMERIC;
        }
    }
    if (cs.stale_mask != 0u) {
        flags |= MEHAS_LIMIT_NBR_STALE;
    }

    out->u_V_q24 = mh_to_raw(u, Q_U);
    out->dhat_m_s2_q16 = mh_to_raw(dhat, Q_Z3);
    out->v_m_s3_q8 = mh_to_raw(v, Q_V);
    if (c->vel_est_on != 0u && c->vel.saturated != 0) {
        flags |= MEHAS_LIMIT_NUMERIC;
    }
    out->limit_flags = flags;
    /* tick % consensus_divider, counted from the last step's when the ticks follow each other
     * (no library division on a Cortex-M0+); any other tick sequence takes the division */
#if CTL_BC_PHASE
    if (c->started != 0u && tick == c->bc_tick + 1u) {
        c->bc_phase = (uint16_t)((c->bc_phase + 1u == (uint32_t)c->consensus_divider) ? 0u : c->bc_phase + 1u);
    } else {
        c->bc_phase = (uint16_t)(tick % (uint32_t)c->consensus_divider);
    }
    c->bc_tick = tick;
    out->broadcast_due = (uint8_t)(c->bc_phase == 0u);
#else
    out->broadcast_due = (uint8_t)((tick % (uint32_t)c->consensus_divider) == 0u);
#endif

    c->dhat = dhat;
    c->z3_prev = z3;
    c->s_prev = cs.s;
    c->started = 1u;
    return MEHAS_OK;
}
