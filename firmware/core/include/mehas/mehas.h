/* mehas.h - the per-node synchronization controller of one electrohydraulic actuator (EHA).
 *
 * Qi et al., "Control Synchronization Design of a Multiple Electrohydraulic Actuator System":
 * feedback linearization (eq. 5-6), pole placement Kp, a consensus term over a weighted graph
 * (eq. 13; a node hears its in-neighbours, so the graph may be directed) and a disturbance
 * observer (eq. 12, or a local one); optionally a leader that tracks a reference (mehas_traj.h)
 * and followers. See docs/core.md for the equations as implemented, the Q formats and the
 * error bounds.
 *
 * Contract
 *   - Pure C99. No OS or vendor headers, no dynamic memory, no recursion, bounded loops.
 *   - Time and I/O are injected: the caller passes the control-period index (`tick`) and the
 *     sensor samples; the core never reads a clock and never touches hardware.
 *   - One API for both numeric builds. Build with MEHAS_NUMERIC_FIXED defined for the fixed-point
 *     build (int32 signals, int64 intermediates, saturating; no floating-point code in the
 *     object), without it for the float32 build. All signals cross the API as int32 in the Q
 *     formats below, so the same API, CAN codec and tests serve both builds.
 *   - Parameters cross in through one path: mehas_params_set(), as IEEE-754 binary32 bit
 *     patterns (integers are passed as exact floats). Values outside a parameter's range are
 *     rejected with MEHAS_ERR_RANGE, never wrapped. mehas_ctl_configure() then checks the set as
 *     a whole and derives the working constants.
 *   - Not reentrant per instance; instances are independent.
 */
#ifndef MEHAS_H
#define MEHAS_H

#include <stdint.h>

#include "mehas_traj.h" /* mehas_traj_t: the leader's reference (integer only) */

#ifdef __cplusplus
extern "C" {
#endif

/* ---- build-time capacity ------------------------------------------------------------------ */
#ifndef MEHAS_MAX_NEIGHBOURS
#define MEHAS_MAX_NEIGHBOURS 16u /* neighbour table capacity per node */
#endif

#define MEHAS_VERSION_MAJOR 0
#define MEHAS_VERSION_MINOR 1

/* ---- API signal formats (int32, value = raw * 2^-Q) ---------------------------------------- */
#define MEHAS_Q_X1 24  /* position        [m]     range +-128 m,        LSB 6.0e-8 m    */
#define MEHAS_Q_X2 24  /* velocity        [m/s]   range +-128 m/s,      LSB 6.0e-8 m/s  */
#define MEHAS_Q_X3 11  /* force Ap*pL     [N]     range +-1.05e6 N,     LSB 4.9e-4 N    */
#define MEHAS_Q_Z3 16  /* z3, dhat        [m/s^2] range +-32768 m/s^2,  LSB 1.5e-5      */
#define MEHAS_Q_S 8    /* s_j, v          [m/s^3] range +-8.4e6 m/s^3,  LSB 3.9e-3      */
#define MEHAS_Q_U 24   /* valve command   [V]     range +-128 V,        LSB 6.0e-8 V    */

/* ---- errors: 0 ok, negative errors (one enum for the whole core) --------------------------- */
typedef enum {
    MEHAS_OK = 0,
    MEHAS_ERR_ARG = -1,          /* NULL pointer or argument out of its domain */
    MEHAS_ERR_PARAM_ID = -2,     /* unknown parameter id, or index out of range */
    MEHAS_ERR_RANGE = -3,        /* value outside the parameter's range (fixed-point formats) */
    MEHAS_ERR_NOT_FINITE = -4,   /* NaN or infinity */
    MEHAS_ERR_NOT_INTEGER = -5,  /* an integer parameter got a fractional value */
    MEHAS_ERR_STATE = -6,        /* call not allowed now (e.g. step before configure) */
    MEHAS_ERR_CONFIG = -7,       /* parameter set inconsistent as a whole (see configure) */
    MEHAS_ERR_UNKNOWN_NODE = -8  /* state message from a node that is not a configured neighbour */
} mehas_err_t;

/* ---- limiting states (not faults): bits of mehas_output_t.limit_flags ----------------------- */
#define MEHAS_LIMIT_VALVE 0x01u   /* u clamped to +-valve_limit_V */
#define MEHAS_LIMIT_SQRT 0x02u    /* sqrt argument raised to sqrt_margin_Pa */
#define MEHAS_LIMIT_NUMERIC 0x04u /* a signal reached the edge of its Q format (envelope left) */
#define MEHAS_LIMIT_NBR_STALE 0x08u /* at least one configured neighbour left the consensus sum */

/* ---- parameters ----------------------------------------------------------------------------- */
typedef enum {
    MEHAS_PARAM_NODE_ID = 0,            /* int, 0..127: this node's id */
    MEHAS_PARAM_PERIOD_US,              /* int, 10..100000: control period T [us] */
    MEHAS_PARAM_CONSENSUS_DIVIDER,      /* int, 1..1000: broadcast every N periods */
    MEHAS_PARAM_LINEARIZATION,          /* int, 0 = predictive (default), 1 = naive */
    MEHAS_PARAM_OBSERVER,               /* int, 0 = paper, 1 = local (default), 2 = none */
    MEHAS_PARAM_THETA1,                 /* th1 = K/m [1/s^2], 0..1e7 */
    MEHAS_PARAM_THETA2,                 /* th2 = b/m [1/s], 0..1e5 */
    MEHAS_PARAM_THETA3,                 /* th3 = 1/m [1/kg], 1e-6..1e3 */
    MEHAS_PARAM_THETA4,                 /* th4 [N/m], 0..1e9 */
    MEHAS_PARAM_THETA5,                 /* th5 [1/s], 0..1e5 */
    MEHAS_PARAM_THETA6,                 /* th6 [N/(s sqrt(Pa) V)], 1e-3..1e7 */
    MEHAS_PARAM_SUPPLY_PRESSURE_PA,     /* ps [Pa], 1e4..2e9 */
    MEHAS_PARAM_PISTON_AREA_M2,         /* Ap [m^2], 1e-7..1 */
    MEHAS_PARAM_KP0,                    /* Kp = [k0 k1 k2], z-feedback, each <= 0; Hurwitz checked */
    MEHAS_PARAM_KP1,
    MEHAS_PARAM_KP2,
    MEHAS_PARAM_KV0,                    /* Kv = -Bc^T P^-1, -1e7..1e7 */
    MEHAS_PARAM_KV1,
    MEHAS_PARAM_KV2,
    MEHAS_PARAM_C,                      /* consensus gain c (paper: 1/lambda2), 0..1e4 */
    MEHAS_PARAM_QD,                     /* q_i, paper observer compensation gain, 0..1e4 */
    MEHAS_PARAM_MD,                     /* M_d,i, paper observer leak [1/s], 0..1e4 */
    MEHAS_PARAM_LOCAL_GAIN_PER_S,       /* l, local observer bandwidth [1/s], 1e-2..1e4 */
    MEHAS_PARAM_VALVE_LIMIT_V,          /* |u| clamp [V], 1e-2..100 */
    MEHAS_PARAM_SQRT_MARGIN_PA,         /* lower guard on ps -+ pL [Pa], 1..1e9, < ps */
    MEHAS_PARAM_NBR_TIMEOUT_US,         /* int, 0..1e7: older neighbour data leaves the sum */
    MEHAS_PARAM_NBR_ID,                 /* indexed 0..MAX-1: int 0..127, or 255 = slot unused */
    MEHAS_PARAM_NBR_WEIGHT,             /* indexed 0..MAX-1: a_ij >= 0, 0..1e4 */
    /* appended after the indexed ones, so every earlier id (wire, parameter files) is unchanged */
    MEHAS_PARAM_VEL_EST_BW_RAD_S,       /* int, 0..100000: 0 = velocity measured (x2 from the sensor);
                                         * > 0 = estimated from position (mehas_vel_est.h), bandwidth [rad/s] */
    MEHAS_PARAM_VEL_EST_ZETA,           /* velocity estimator damping, 0.1..4 */
    /* leader and followers (docs/core.md "Leader and followers"; mehas_traj.h) */
    MEHAS_PARAM_ROLE,                   /* int: 0 = consensus (default), 1 = leader (no neighbours; tracks
                                         * the reference), 2 = follower (Kp on zc - weighted mean of its
                                         * neighbours) */
    MEHAS_PARAM_REF_KIND,               /* int: 0 = none (default), 1 = sine, 2 = trapezoid (leader only) */
    MEHAS_PARAM_REF_P0,                 /* sine: amplitude [m] >= 0; trapezoid: position [m] != 0; -100..100 */
    MEHAS_PARAM_REF_P1,                 /* sine: frequency [Hz] > 0; trapezoid: velocity [m/s] > 0; 0..1e5 */
    MEHAS_PARAM_REF_P2,                 /* sine: offset [m]; trapezoid: acceleration [m/s^2] > 0; -100..100 */
    MEHAS_PARAM_REF_P3,                 /* trapezoid: dwell [s] >= 0; 0..1e5 */
    MEHAS_PARAM_COUNT
} mehas_param_id_t;

#define MEHAS_NBR_UNUSED 255u

/* Raw, validated parameter values (IEEE-754 binary32 bit patterns). Fill it with
 * mehas_params_default() and mehas_params_set(); it is plain data and may be stored as is. */
#define MEHAS_PARAM_EXT_FIRST MEHAS_PARAM_VEL_EST_BW_RAD_S /* the scalars after the indexed ones */
typedef struct {
    uint32_t scalar_f32[MEHAS_PARAM_NBR_ID];
    uint32_t nbr_id_f32[MEHAS_MAX_NEIGHBOURS];
    uint32_t nbr_weight_f32[MEHAS_MAX_NEIGHBOURS];
    uint32_t ext_f32[MEHAS_PARAM_COUNT - MEHAS_PARAM_EXT_FIRST]; /* ids MEHAS_PARAM_EXT_FIRST.. */
} mehas_params_t;

/* Describes one parameter (for tools and ports): name, unit, count, bounds as f32 bits. */
typedef struct {
    const char *name;     /* e.g. "theta1" */
    const char *unit;     /* e.g. "1/s^2", "" */
    uint8_t count;        /* 1, or MEHAS_MAX_NEIGHBOURS for indexed parameters */
    uint8_t is_integer;
    uint32_t min_f32;     /* inclusive bounds, binary32 bit patterns */
    uint32_t max_f32;
    uint32_t default_f32;
} mehas_param_info_t;

/* NULL for an unknown id. */
const mehas_param_info_t *mehas_param_info(mehas_param_id_t id);

/* Sets every parameter to its default (the paper's simulation case where it has one). */
void mehas_params_default(mehas_params_t *p);

/* Validates one value against its range and stores it. index is 0 for scalar parameters.
 * Returns MEHAS_OK, MEHAS_ERR_ARG, MEHAS_ERR_PARAM_ID, MEHAS_ERR_NOT_FINITE,
 * MEHAS_ERR_NOT_INTEGER or MEHAS_ERR_RANGE; on error p is unchanged. */
int mehas_params_set(mehas_params_t *p, mehas_param_id_t id, uint32_t index, uint32_t value_f32);

/* Reads one stored value back. */
int mehas_params_get(const mehas_params_t *p, mehas_param_id_t id, uint32_t index,
                     uint32_t *value_f32);

/* ---- I/O records ----------------------------------------------------------------------------- */
typedef struct {
    int32_t x1_m_q24;    /* position     */
    int32_t x2_m_s_q24;  /* velocity     */
    int32_t x3_N_q11;    /* Ap * pL      */
} mehas_sensors_t;

/* The state a node broadcasts and its neighbours consume. z is in the node's control
 * coordinates (z3 includes dhat with the local observer), s_j = Bc^T P^-1 sum_k a_jk (z_j - z_k). */
typedef struct {
    uint32_t tick;           /* control period at which z was sampled */
    uint8_t node_id;
    int32_t z1_m_q24;
    int32_t z2_m_s_q24;
    int32_t z3_m_s2_q16;
    int32_t s_m_s3_q8;
} mehas_state_msg_t;

typedef struct {
    int32_t u_V_q24;          /* valve command to hold until the next period */
    int32_t dhat_m_s2_q16;    /* disturbance estimate (0 with observer none) */
    int32_t v_m_s3_q8;        /* the linear control v actually realized (diagnostics) */
    uint32_t limit_flags;     /* MEHAS_LIMIT_* */
    uint32_t stale_mask;      /* bit k: neighbour slot k configured but not in the sum */
    uint8_t n_active_nbrs;    /* neighbours in the consensus sum this period */
    uint8_t broadcast_due;    /* 1 when this period's state message should be sent */
} mehas_output_t;

/* ---- controller instance --------------------------------------------------------------------- */
#define MEHAS_TAU_TABLE 16u /* fixed build: ages (periods) whose extrapolation horizon is tabulated */
#ifdef MEHAS_NUMERIC_FIXED
typedef int32_t mehas_num_t;
typedef struct { int32_t m; int32_t e; } mehas_gain_t; /* value = m * 2^-e, |m| in [2^29, 2^30) */
#else
typedef float mehas_num_t;
typedef float mehas_gain_t;
#endif

/* The velocity estimator's state (firmware/core/include/mehas/mehas_vel_est.h has its contract):
 * integer only in both builds. */
typedef struct {
    int64_t xh_q40;      /* estimated position */
    int64_t vh_q40;      /* estimated velocity */
    int32_t k1_q31;
    int32_t k2_q16;
    int64_t t_q32;
    int primed;          /* 0 until the first sample: it sets xh = x, vh = 0 */
    int saturated;       /* sticky: a saturation happened since the last reset */
} mehas_vel_est_t;

typedef struct {
    uint8_t id;
    uint8_t valid;            /* a message has been received since reset */
    mehas_gain_t weight;      /* a_ij */
    mehas_state_msg_t msg;    /* latest message */
} mehas_nbr_t;

/* Opaque in spirit: fields may change between versions; use the functions. */
typedef struct {
    uint8_t configured;
    uint8_t started;
    uint8_t node_id;
    uint8_t linearization;
    uint8_t observer;
    uint8_t n_nbrs;
    uint16_t consensus_divider;
    uint32_t period_us;
    uint32_t timeout_ticks;
    /* derived constants */
    mehas_gain_t th1, th2, th3, th4, th5, th6, th36;
    mehas_gain_t lf1, lf2, lf3;          /* Lf^3 h = lf1 x1 - lf2 x2 - lf3 x3 */
    mehas_gain_t inv_area;               /* 1/Ap */
    mehas_gain_t kp[3], kvneg[3], ckv[3];/* Kp, -Kv, c*Kv */
    mehas_gain_t qd, lii;
    mehas_gain_t lt, qt, mdt, l;         /* l*T, q*T, Md*T, l */
    mehas_num_t ps_pa, margin_pa, umax;  /* Q_P, Q_P, Q_U */
    mehas_num_t period_s, half_period_s; /* Q_T */
    /* combined constants (configure time), predictive linearization, h = T/2:
     * v - Lf^3 h at t_k = n1 x1 + n2 x2 + n3 x3 + c Kv e + kdl dhat (local) | q dhat (paper) */
    mehas_gain_t n1, n2, n3, kdl;        /* Kp0 - lf1 - Kp2 th1, Kp1 + lf2 - Kp2 th2, lf3 + Kp2 th3, Kp2 + th2 */
    mehas_gain_t inv_th36;               /* 1/(th3 th6) */
    mehas_gain_t hth4n, hth5n, hth6;     /* -h th4, -h th5, h th6 */
    mehas_gain_t vm1, vm2, vmw;          /* ckv1 + h ckv0, ckv2 + h ckv1 + h^2/2 ckv0, -h^2/2 ckv0 */
    mehas_gain_t vmw_l, ckv2_l;          /* vmw lii, ckv2 lii: all neighbours active */
    mehas_gain_t ckv2_l_neg, m1, m2, m3; /* -ckv2 lii; n1 - ckv2 lii th1, n2 - ckv2 lii th2, n3 + ckv2 lii th3 */
    mehas_gain_t omdt, qtl_neg;          /* paper observer: 1 - Md T, -q T lii */
    mehas_gain_t negc, zc3m, umax_g;     /* -c (c Kv e = -c s); vmw lii - ckv2 lii (zc3 = z3); umax [V] */
    uint32_t bc_tick; uint16_t bc_phase; /* the last step's tick and tick % consensus_divider */
#ifdef MEHAS_NUMERIC_FIXED
    /* a neighbour's extrapolation horizon tau = age T and tau^2/2 (Q_TAU) for the ages below
     * MEHAS_TAU_TABLE, from configure (the step's own expression) */
    mehas_num_t tau_tab[MEHAS_TAU_TABLE], tau2h_tab[MEHAS_TAU_TABLE];
#endif
    mehas_gain_t qtw[MEHAS_MAX_NEIGHBOURS]; /* q T a_ij, in the order of nbr[] */
    /* run-time state */
    mehas_num_t xi, dhat, z3_prev, s_prev;
    mehas_nbr_t nbr[MEHAS_MAX_NEIGHBOURS];
    /* velocity from position (MEHAS_PARAM_VEL_EST_BW_RAD_S > 0): replaces the sensor's x2 */
    uint8_t vel_est_on;
    mehas_vel_est_t vel;
    /* leader and followers (MEHAS_PARAM_ROLE != 0) */
    uint8_t role;
    mehas_traj_t traj;                   /* the leader's reference */
    mehas_gain_t kpn[3], kpmn1, kpmn2;   /* -Kp; -(Kp1 + h Kp0), -(Kp2 + h Kp1 + h^2/2 Kp0) (mid-period) */
    mehas_gain_t inv_lii;                /* 1 / l_ii (follower, every neighbour active) */
} mehas_ctl_t;

/* Zeroes the instance (not configured). */
int mehas_ctl_init(mehas_ctl_t *ctl);

/* Checks the parameter set as a whole and derives the working constants. Errors:
 * MEHAS_ERR_CONFIG when Kp is not Hurwitz, sqrt margin >= ps, l*T > 0.5, Md*T > 1,
 * q*T or c*Kv too large, a neighbour id repeats or equals the node id; MEHAS_ERR_RANGE when a
 * derived constant leaves its format. On error the instance is left unconfigured. Stops a run. */
int mehas_ctl_configure(mehas_ctl_t *ctl, const mehas_params_t *params);

/* Clears observer and neighbour data so the next step starts a run. */
int mehas_ctl_reset(mehas_ctl_t *ctl);

/* Stores a neighbour's state message. MEHAS_ERR_UNKNOWN_NODE if msg->node_id is not a
 * configured neighbour. An older message than the stored one (by tick) is ignored. */
int mehas_ctl_nbr_update(mehas_ctl_t *ctl, const mehas_state_msg_t *msg);

/* mehas_ctl_nbr_update with the neighbour's slot: the k-th configured neighbour (in nbr_id order,
 * each id's first use with a positive weight) is slot k. A message whose node id is not slot's
 * is searched for like in mehas_ctl_nbr_update; the result is always that function's. Saves
 * the search on a receive path that knows the slot. */
int mehas_ctl_nbr_update_slot(mehas_ctl_t *ctl, uint32_t slot, const mehas_state_msg_t *msg);

/* One control period at `tick` (period index; ticks of consecutive calls increase by one).
 * Reads the sensor samples taken at the start of the period, writes the valve command to hold
 * over it and this node's state message (send it when out->broadcast_due). On an error it writes
 * neither out nor state_out (a caller may step into the output it keeps). */
int mehas_ctl_step(mehas_ctl_t *ctl, uint32_t tick, const mehas_sensors_t *in,
                   mehas_output_t *out, mehas_state_msg_t *state_out);

/* "float" or "fixed": which numeric build this object is. */
const char *mehas_numeric_name(void);

#ifdef __cplusplus
}
#endif

#endif /* MEHAS_H */
