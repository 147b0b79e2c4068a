/* arm_params.h - the 2-DOF arm load's parameters and their validation (docs/arm.md).
 *
 * Plain C99, no model code: the scenario loader (config/scenario.c) checks a [load] kind =
 * "arm2dof" table with arm2dof_check, and the arm model (sim/load/arm2dof.cpp, C++/Eigen) takes
 * the same struct. The check needs the crank's inverse (is the whole stroke reachable, without a
 * dead centre?), so the inverse crank lives here too; the model's forward crank is in
 * sim/load/arm2dof.cpp. The geometry is described in sim/load/arm2dof.h.
 */
#ifndef MEHAS_ARM_PARAMS_H
#define MEHAS_ARM_PARAMS_H

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    double link_length_m[2];       /* l1, l2 > 0 */
    double link_mass_kg[2];        /* m1, m2 > 0 */
    double link_com_m[2];          /* lc1, lc2: joint to centre of mass, in [0, l] */
    double link_inertia_kg_m2[2];  /* I1, I2 about the centre of mass, >= 0 */
    double gravity_m_s2;           /* >= 0 */
    double crank_radius_m[2];      /* r_i > 0 */
    double crank_anchor_m[2];      /* a_i > r_i */
    double crank_angle_rad[2];     /* beta_i: crank angle at phi = 0, in (0, pi) */
    double balance_q_rad[2];       /* q0: the joint angles at x1 = 0 */
} arm2dof_params_t;

/* 0 if the parameters are valid and the stroke map is monotonic over [x_min_m, x_max_m] for both
 * cylinders; -1 otherwise. On -1, writes a one-line reason into why (if why_len > 0). */
int arm2dof_check(const arm2dof_params_t *p, double x_min_m, double x_max_m, char *why, unsigned long why_len);

/* Inverse crank: the joint angle at piston position x_m. 0 ok, -1 if x_m is unreachable. */
int arm2dof_joint_from_stroke(const arm2dof_params_t *p, unsigned i, double x_m, double *q_rad);

#ifdef __cplusplus
}
#endif

#endif /* MEHAS_ARM_PARAMS_H */
