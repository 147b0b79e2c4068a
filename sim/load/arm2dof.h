/* arm2dof.h - the 2-DOF arm load of the paper's Section 5 bench, behind a C interface.
 *
 * Implemented in C++17 with Eigen 3 (sim/load/arm2dof.cpp); the plant (sim/plant, C99) calls it.
 * Built with -fno-exceptions -fno-rtti and fixed-size matrices only, so it needs no C++ runtime
 * (no libstdc++, no heap): C programs link the object as it is. docs/arm.md has the derivation.
 *
 * Model: two links in a vertical plane (Spong, Hutchinson & Vidyasagar, "Robot Modeling and
 * Control", Wiley 2006, ch. 7, the planar elbow manipulator):
 *     M(q) q'' + C(q, q') q' + G(q) = J(q)^T F_L
 * q[0] = q1: upper-arm angle from the horizontal [rad], q[1] = q2: forearm angle relative to the
 * upper arm [rad]; gravity acts along -y. Cylinder i drives joint i through a crank: the rod end
 * sits at radius r_i on the link, the cylinder's base at distance a_i from the joint, so the
 * cylinder length is l_i(phi) = sqrt(a^2 + r^2 - 2 a r cos(phi + beta_i)), phi = q_i - q0_i, and
 * the piston position is x1_i = l_i(phi) - l_i(0): x1 = 0 at the balance pose q0.
 * J(q) = diag(dl_1/dq1, dl_2/dq2) maps q' to the piston velocities.
 *
 * The coupled model with the pistons (mass m_i each; eq. 1 of the paper per cylinder):
 *     (M + J^T m J) q'' = J^T f - J^T m J' q' - C q' - G,   f_i = x3_i - K_i x1_i - b_i x2_i
 * and the force the arm exerts on piston i is F_L,i = f_i - m_i x1_i''.
 */
#ifndef ARM2DOF_H
#define ARM2DOF_H

#include "arm_params.h" /* arm2dof_params_t, arm2dof_check, arm2dof_joint_from_stroke */

#ifdef __cplusplus
extern "C" {
#endif

/* M(q) (symmetric), C(q, q') (Christoffel form, so M' - 2C is skew), G(q) = dV/dq. */
void arm2dof_mass(const arm2dof_params_t *p, const double q_rad[2], double M[2][2]);
void arm2dof_coriolis(const arm2dof_params_t *p, const double q_rad[2], const double qd_rad_s[2], double C[2][2]);
void arm2dof_gravity(const arm2dof_params_t *p, const double q_rad[2], double G_N_m[2]);

/* The arm's kinetic plus potential energy [J] (potential zero at y = 0 of the shoulder). */
double arm2dof_energy_J(const arm2dof_params_t *p, const double q_rad[2], const double qd_rad_s[2]);

/* Crank of cylinder i (0 or 1): piston position x1 [m] at joint angle q_i, dx1/dq_i [m/rad] and
 * d2x1/dq_i2 [m/rad^2]. */
double arm2dof_stroke_m(const arm2dof_params_t *p, unsigned i, double q_rad);
double arm2dof_stroke_jac_m(const arm2dof_params_t *p, unsigned i, double q_rad);
double arm2dof_stroke_jac_dq_m(const arm2dof_params_t *p, unsigned i, double q_rad);

/* The coupled arm + pistons: q'' and F_L from the net piston forces f_N (x3 - K x1 - b x2) and the
 * piston masses. A joint with locked[i] != 0 is held by its end stop (q_i'' = 0). */
void arm2dof_coupled_accel(const arm2dof_params_t *p, const double q_rad[2], const double qd_rad_s[2],
                           const double f_N[2], const double piston_mass_kg[2], const int locked[2],
                           double qdd_rad_s2[2], double load_N[2]);

#ifdef __cplusplus
}
#endif

#endif /* ARM2DOF_H */
