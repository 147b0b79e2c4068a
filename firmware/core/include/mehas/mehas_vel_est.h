/* mehas_vel_est.h - velocity from position: a second-order tracking observer for a node whose bench
 * measures position but not velocity (the paper's Section 5 bench). docs/arm.md has the design and
 * its effect on the loop.
 *
 * Continuous model (bandwidth w [rad/s], damping zeta):
 *     e = x - xh,   xh' = vh + 2 zeta w e,   vh' = w^2 e
 * so Vh(s)/V(s) = w^2 / (s^2 + 2 zeta w s + w^2) (a second-order low-pass; Xh/X has the numerator
 * 2 zeta w s + w^2): a position ramp is tracked without error, a constant acceleration a with a
 * velocity lag 2 zeta a / w; a sine of frequency W lags by about 2 zeta W / w rad. Discretised (forward Euler) at the
 * control period T, once per sample x_k:
 *     e_k = x_k - xh_k;   xh_{k+1} = xh_k + T vh_k + k1 e_k;   vh_{k+1} = vh_k + k2 e_k
 * with k1 = 2 zeta w T and k2 = w^2 T.
 *
 * Contract: pure C99, integer arithmetic only in every build (int32 API, int64 inside, no float
 * code, no division in the per-sample step), no memory allocation, constant work per call.
 * Formats (value = raw * 2^-Q):
 *   x_m_q24        position input      Q24 (MEHAS_Q_X1)
 *   v_m_s_q24      velocity output     Q24 (MEHAS_Q_X2)
 *   xh, vh         internal state      Q40 in int64 (16 guard bits)
 *   k1             gain                Q31, 0 < k1 <= 0.5
 *   k2             gain [1/s]          Q16 (k2 * e_q24 is directly Q40)
 *   T              period [s]          Q32 (period_us * 2^32 / 1e6, rounded)
 * Saturation: e is saturated to int32 (a position jump larger than 128 m), vh to the int32 range
 * of its Q24 value, xh to +-2^61 (Q40; it may overshoot the input's range, so the loop recovers
 * from any jump); the output is rounded to nearest (ties up). Any saturation sets
 * `saturated` (sticky until reset); the estimator never wraps.
 * Error bound (tests/c/test_vel_est.c): the only rounding that matters is e to Q24 (at most 0.5 LSB
 * of position per sample), which the loop passes on like sensor noise. Against the same recursion
 * in double precision the estimate stays within 2 w + 2 LSB (Q24 m/s; w in rad/s), e.g. 602 LSB =
 * 3.6e-5 m/s at w = 300 rad/s; a ramp is tracked to the same bound once settled.
 */
#ifndef MEHAS_VEL_EST_H
#define MEHAS_VEL_EST_H

#include <stdint.h>

#include "mehas/mehas.h"

#ifdef __cplusplus
extern "C" {
#endif

/* mehas_vel_est_t is defined in mehas/mehas.h (the controller instance holds one). */

/* Configures from integers: bandwidth w in rad/s (1 .. 100000), zeta in Q16 (0 < zeta <= 4.0,
 * i.e. 1 .. 262144) and the control period in microseconds (1 .. 500000). MEHAS_ERR_ARG on NULL or
 * an argument out of its range; MEHAS_ERR_CONFIG when the discrete loop would not be well inside
 * its stability region: k1 = 2 zeta w T > 0.5 or w T > 0.5. On error *est is unchanged.
 * On success the estimator is reset. */
int mehas_vel_est_configure(mehas_vel_est_t *est, uint32_t bandwidth_rad_s, uint32_t zeta_q16,
                            uint32_t period_us);

/* Forgets the state (keeps the gains): the next sample primes it. */
void mehas_vel_est_reset(mehas_vel_est_t *est);

/* One control period: feeds the position sample, returns the velocity estimate in Q24 m/s
 * (the estimate after this sample). The first sample after a reset returns 0. */
int32_t mehas_vel_est_step(mehas_vel_est_t *est, int32_t x_m_q24);

#ifdef __cplusplus
}
#endif

#endif /* MEHAS_VEL_EST_H */
