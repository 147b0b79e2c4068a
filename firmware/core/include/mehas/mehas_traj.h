/* mehas_traj.h - the leader's reference trajectory: a sine or a periodic trapezoidal position
 * profile, evaluated from the control-period index alone (docs/core.md, "Leader and followers").
 *
 * Contract: pure C99, integer arithmetic only in every build (no float code, so the float and the
 * fixed core produce the same reference bit for bit, and SIL == HIL), no memory allocation, no
 * recursion, constant work per evaluation (the sine's Horner loop has a fixed 7 steps). Configure
 * uses a small unsigned pseudo-float (32-bit mantissa, rounded to nearest) with 64-bit divisions.
 * The evaluation has no division, except that the trapezoid's takes tick % cycle (one 32-bit
 * division, a library call on a Cortex-M0+).
 *
 * Time: n = 2 tick + half counts half periods h = T/2 since START (tick 0), so the predictive step
 * can ask for t_k + T/2. The trajectory is a function of n only.
 *
 * Output formats (value = raw * 2^-Q), each saturated to int32 (configure rejects parameter sets
 * whose peak values do not fit, so saturation does not happen for a configured trajectory):
 *   r_m_q24      r        position      Q24 (MEHAS_Q_X1)
 *   rd_m_s_q24   r'       velocity      Q24 (MEHAS_Q_X2)
 *   rdd_m_s2_q16 r''      acceleration  Q16 (MEHAS_Q_Z3)
 *   rddd_m_s3_q8 r'''     jerk          Q8  (MEHAS_Q_S)
 *
 * Sine: r = offset + A sin(w t), w = 2 pi f. The phase advances by an integer step of
 *   round(f h 2^32) turns Q32 per half period, so the realized frequency is step / (h 2^32), within
 *   0.5 / step relative of f (5e-6 at f = 0.5 Hz, T = 100 us); f T <= 1/4 is required. sin is a
 *   degree-15 odd Taylor polynomial on the quarter wave in Q30, absolute error <= 1e-8
 *   (tests/c/test_traj.c); each output is A w^k times it, rounded once.
 * Trapezoid: from 0 to position_m at the cruise velocity with the acceleration ramps, a dwell, the
 *   same move back to 0, a dwell, and again (period 2 (move + dwell)). The ramp and the move
 *   durations are rounded to whole half periods (Na = round(v / (a h)) >= 1, Nm = round(|D| / (v h))
 *   >= Na: |D| >= v^2 / a, no triangular profile), and the cruise velocity is then set so that
 *   the distance is exactly D: v' = D / ((Nm - Na) h), a' = v' / (Na h) (both within about 1 / Na
 *   and 1 / Nm relative of the given ones). r''' = 0: the jerk of a trapezoid is a train of
 *   impulses at the corners, which no sampled feedforward can carry.
 */
#ifndef MEHAS_TRAJ_H
#define MEHAS_TRAJ_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum { MEHAS_TRAJ_NONE = 0, MEHAS_TRAJ_SINE = 1, MEHAS_TRAJ_TRAPEZOID = 2 };

typedef struct {
    int32_t r_m_q24;
    int32_t rd_m_s_q24;
    int32_t rdd_m_s2_q16;
    int32_t rddd_m_s3_q8;
} mehas_ref_t;

typedef struct {
    uint8_t kind;            /* MEHAS_TRAJ_* */
    int8_t sign;             /* trapezoid: direction of the first move, +1 or -1 */
    /* sine */
    uint32_t step_q32;       /* phase step per half period [turns Q32] */
    int32_t off_m_q24;       /* offset */
    int32_t amp[4];          /* A w^k: Q24 m, Q24 m/s, Q16 m/s^2, Q8 m/s^3 */
    /* trapezoid (in half periods) */
    uint32_t na, nc, nd;     /* ramp, cruise, dwell */
    uint32_t n_cycle;        /* 2 (2 na + nc + nd) */
    uint64_t k2_m, k1_m, vh_m; /* a' h^2 / 2 [m], a' h [m/s], v' h [m] as value 2^e, e chosen at
                                * configure so that value * n <= 2^62 for every n of the segment */
    int32_t k2_e, k1_e, vh_e;
    uint32_t acc_m;            /* a' in Q16 */
    int32_t acc_e;             /* 16 */
    int32_t d_m_q24;         /* |D| */
    int32_t da_m_q24;        /* distance at the end of the ramp, a' h^2 na^2 / 2 */
} mehas_traj_t;

/* Configures from binary32 patterns (validated parameter values):
 *   sine:      p[0] amplitude_m >= 0, p[1] frequency_hz > 0, p[2] offset_m
 *   trapezoid: p[0] position_m != 0, p[1] velocity_m_s > 0, p[2] acceleration_m_s2 > 0, p[3] dwell_s >= 0
 * and the control period in microseconds (1 .. 1e6). MEHAS_ERR_ARG on NULL or an unknown kind;
 * MEHAS_ERR_CONFIG when the trajectory cannot be realized (f T > 1/4, |D| < v^2 / a, a segment
 * longer than 2^28 half periods, a peak value that does not fit its output format).
 * MEHAS_TRAJ_NONE always configures (and evaluates to zeros). On error *t is unchanged. */
int mehas_traj_configure(mehas_traj_t *t, uint32_t kind, const uint32_t p_f32[4], uint32_t period_us);

/* The reference at n = 2 tick + half half periods after START (half is 0 or 1). */
void mehas_traj_eval(const mehas_traj_t *t, uint32_t tick, uint32_t half, mehas_ref_t *out);

/* sin(2 pi phase / 2^32) in Q30, |error| <= 1e-8 (exposed for the unit test). */
int32_t mehas_traj_sin_q30(uint32_t phase_q32);

#ifdef __cplusplus
}
#endif

#endif /* MEHAS_TRAJ_H */
