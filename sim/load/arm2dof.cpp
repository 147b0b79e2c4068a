// arm2dof.cpp - the 2-DOF arm load (see arm2dof.h and docs/arm.md). C++17, Eigen 3, fixed-size
// matrices only: no heap, no exceptions, no RTTI, so the object needs no C++ runtime.
// The parameters' validation and the inverse crank are plain C in config/arm_params.c: the
// scenario loader needs them without the model.
#define EIGEN_NO_MALLOC 1          // any hidden heap use aborts instead of allocating
#define EIGEN_NO_IO 1
#include <Eigen/Dense>

#include <cmath>

#include "arm2dof.h"

namespace {

using Mat2 = Eigen::Matrix2d;
using Vec2 = Eigen::Vector2d;

struct Crank {
    double a, r, beta, q0;
};

Crank crank_of(const arm2dof_params_t *p, unsigned i)
{
    return Crank{p->crank_anchor_m[i], p->crank_radius_m[i], p->crank_angle_rad[i], p->balance_q_rad[i]};
}

// Cylinder length at crank angle phi (joint angle minus its balance angle).
double cyl_len_m(const Crank &c, double phi)
{
    return std::sqrt(c.a * c.a + c.r * c.r - 2.0 * c.a * c.r * std::cos(phi + c.beta));
}

Mat2 mass(const arm2dof_params_t *p, const double q[2])
{
    const double m1 = p->link_mass_kg[0], m2 = p->link_mass_kg[1];
    const double l1 = p->link_length_m[0];
    const double lc1 = p->link_com_m[0], lc2 = p->link_com_m[1];
    const double I1 = p->link_inertia_kg_m2[0], I2 = p->link_inertia_kg_m2[1];
    const double c2 = std::cos(q[1]);
    Mat2 M;
    M(0, 0) = m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2) + I1 + I2;
    M(0, 1) = m2 * (lc2 * lc2 + l1 * lc2 * c2) + I2;
    M(1, 0) = M(0, 1);
    M(1, 1) = m2 * lc2 * lc2 + I2;
    return M;
}

Mat2 coriolis(const arm2dof_params_t *p, const double q[2], const double qd[2])
{
    // h = -m2 l1 lc2 sin q2; Christoffel symbols of the first kind of M(q).
    const double h = -p->link_mass_kg[1] * p->link_length_m[0] * p->link_com_m[1] * std::sin(q[1]);
    Mat2 C;
    C(0, 0) = h * qd[1];
    C(0, 1) = h * (qd[0] + qd[1]);
    C(1, 0) = -h * qd[0];
    C(1, 1) = 0.0;
    return C;
}

Vec2 gravity(const arm2dof_params_t *p, const double q[2])
{
    const double g = p->gravity_m_s2;
    const double m1 = p->link_mass_kg[0], m2 = p->link_mass_kg[1];
    const double l1 = p->link_length_m[0];
    const double lc1 = p->link_com_m[0], lc2 = p->link_com_m[1];
    const double c1 = std::cos(q[0]), c12 = std::cos(q[0] + q[1]);
    return Vec2((m1 * lc1 + m2 * l1) * g * c1 + m2 * lc2 * g * c12, m2 * lc2 * g * c12);
}

}  // namespace

extern "C" {

void arm2dof_mass(const arm2dof_params_t *p, const double q_rad[2], double M[2][2])
{
    const Mat2 m = mass(p, q_rad);
    for (int r = 0; r < 2; ++r)
        for (int c = 0; c < 2; ++c) M[r][c] = m(r, c);
}

void arm2dof_coriolis(const arm2dof_params_t *p, const double q_rad[2], const double qd_rad_s[2], double C[2][2])
{
    const Mat2 m = coriolis(p, q_rad, qd_rad_s);
    for (int r = 0; r < 2; ++r)
        for (int c = 0; c < 2; ++c) C[r][c] = m(r, c);
}

void arm2dof_gravity(const arm2dof_params_t *p, const double q_rad[2], double G_N_m[2])
{
    const Vec2 g = gravity(p, q_rad);
    G_N_m[0] = g(0);
    G_N_m[1] = g(1);
}

double arm2dof_energy_J(const arm2dof_params_t *p, const double q_rad[2], const double qd_rad_s[2])
{
    const Vec2 qd(qd_rad_s[0], qd_rad_s[1]);
    const double kinetic = 0.5 * qd.dot(mass(p, q_rad) * qd);
    const double m1 = p->link_mass_kg[0], m2 = p->link_mass_kg[1];
    const double potential =
        p->gravity_m_s2 * (m1 * p->link_com_m[0] * std::sin(q_rad[0]) +
                           m2 * (p->link_length_m[0] * std::sin(q_rad[0]) + p->link_com_m[1] * std::sin(q_rad[0] + q_rad[1])));
    return kinetic + potential;
}

double arm2dof_stroke_m(const arm2dof_params_t *p, unsigned i, double q_rad)
{
    const Crank c = crank_of(p, i);
    return cyl_len_m(c, q_rad - c.q0) - cyl_len_m(c, 0.0);
}

double arm2dof_stroke_jac_m(const arm2dof_params_t *p, unsigned i, double q_rad)
{
    const Crank c = crank_of(p, i);
    const double phi = q_rad - c.q0;
    return c.a * c.r * std::sin(phi + c.beta) / cyl_len_m(c, phi);
}

double arm2dof_stroke_jac_dq_m(const arm2dof_params_t *p, unsigned i, double q_rad)
{
    const Crank c = crank_of(p, i);
    const double phi = q_rad - c.q0;
    const double len = cyl_len_m(c, phi);
    const double dl = c.a * c.r * std::sin(phi + c.beta) / len;
    return (c.a * c.r * std::cos(phi + c.beta) - dl * dl) / len;
}

void arm2dof_coupled_accel(const arm2dof_params_t *p, const double q_rad[2], const double qd_rad_s[2],
                           const double f_N[2], const double piston_mass_kg[2], const int locked[2],
                           double qdd_rad_s2[2], double load_N[2])
{
    const Vec2 qd(qd_rad_s[0], qd_rad_s[1]);
    Vec2 jac, jac_dq;
    for (unsigned i = 0; i < 2u; ++i) {
        jac(i) = arm2dof_stroke_jac_m(p, i, q_rad[i]);
        jac_dq(i) = arm2dof_stroke_jac_dq_m(p, i, q_rad[i]);
    }
    const Vec2 mp(piston_mass_kg[0], piston_mass_kg[1]);
    const Vec2 f(f_N[0], f_N[1]);
    // Reflected inertia M + J^T m J and the right-hand side J^T f - J^T m J' q' - C q' - G.
    // J is diagonal, so J' q' has elements (dJ_i/dq_i) q_i'^2.
    Mat2 Mr = mass(p, q_rad);
    Mr.diagonal() += (mp.array() * jac.array().square()).matrix();
    const Vec2 jdot_qd = (jac_dq.array() * qd.array().square()).matrix();
    const Vec2 rhs = (jac.array() * (f.array() - mp.array() * jdot_qd.array())).matrix() -
                     coriolis(p, q_rad, qd_rad_s) * qd - gravity(p, q_rad);
    Vec2 qdd = Vec2::Zero();
    if (locked[0] == 0 && locked[1] == 0) {
        qdd = Mr.llt().solve(rhs);
    } else if (locked[0] == 0) {
        qdd(0) = rhs(0) / Mr(0, 0);
    } else if (locked[1] == 0) {
        qdd(1) = rhs(1) / Mr(1, 1);
    }
    for (unsigned i = 0; i < 2u; ++i) {
        qdd_rad_s2[i] = qdd(i);
        // the piston's acceleration x1'' = J q'' + J' q'^2; the arm takes f - m x1''
        load_N[i] = f(i) - mp(i) * (jac(i) * qdd(i) + jdot_qd(i));
    }
}

}  // extern "C"
