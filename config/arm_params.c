/* arm_params.c - see arm_params.h. The crank (sim/load/arm2dof.h): the cylinder length at crank
 * angle phi is l(phi) = sqrt(a^2 + r^2 - 2 a r cos(phi + beta)), the piston position
 * x1 = l(phi) - l(0). */
#include "arm_params.h"

#include <math.h>
#include <stdio.h>

#define ARM_PI 3.14159265358979323846

static int fail(char *why, unsigned long why_len, const char *msg, unsigned i)
{
    if (why != NULL && why_len > 0u) {
        (void)snprintf(why, (size_t)why_len, msg, i);
    }
    return -1;
}

int arm2dof_joint_from_stroke(const arm2dof_params_t *p, unsigned i, double x_m, double *q_rad)
{
    const double a = p->crank_anchor_m[i], r = p->crank_radius_m[i], beta = p->crank_angle_rad[i];
    const double len = x_m + sqrt(a * a + r * r - 2.0 * a * r * cos(beta));
    const double cs = (a * a + r * r - len * len) / (2.0 * a * r);
    if (!(len > 0.0) || !(cs >= -1.0 && cs <= 1.0)) return -1;
    *q_rad = p->balance_q_rad[i] + acos(cs) - beta; /* the branch phi + beta in [0, pi] */
    return 0;
}

int arm2dof_check(const arm2dof_params_t *p, double x_min_m, double x_max_m, char *why, unsigned long why_len)
{
    unsigned i;
    if (p == NULL) return fail(why, why_len, "no arm parameters", 0u);
    if (!(p->gravity_m_s2 >= 0.0) || !isfinite(p->gravity_m_s2))
        return fail(why, why_len, "gravity_m_s2 must be finite and >= 0", 0u);
    for (i = 0; i < 2u; ++i) {
        double q_lo = 0.0, q_hi = 0.0, lo, hi;
        if (!(p->link_length_m[i] > 0.0) || !isfinite(p->link_length_m[i]))
            return fail(why, why_len, "link_length_m[%u] must be finite and > 0", i);
        if (!(p->link_mass_kg[i] > 0.0) || !isfinite(p->link_mass_kg[i]))
            return fail(why, why_len, "link_mass_kg[%u] must be finite and > 0", i);
        if (!(p->link_com_m[i] >= 0.0) || !(p->link_com_m[i] <= p->link_length_m[i]))
            return fail(why, why_len, "link_com_m[%u] must lie in [0, link_length_m]", i);
        if (!(p->link_inertia_kg_m2[i] >= 0.0) || !isfinite(p->link_inertia_kg_m2[i]))
            return fail(why, why_len, "link_inertia_kg_m2[%u] must be finite and >= 0", i);
        if (!(p->crank_radius_m[i] > 0.0) || !isfinite(p->crank_radius_m[i]))
            return fail(why, why_len, "crank_radius_m[%u] must be finite and > 0", i);
        if (!(p->crank_anchor_m[i] > p->crank_radius_m[i]) || !isfinite(p->crank_anchor_m[i]))
            return fail(why, why_len, "crank_anchor_m[%u] must be finite and > crank_radius_m", i);
        if (!(p->crank_angle_rad[i] > 0.0) || !(p->crank_angle_rad[i] < ARM_PI))
            return fail(why, why_len, "crank_angle_rad[%u] must lie in (0, pi)", i);
        if (!isfinite(p->balance_q_rad[i]))
            return fail(why, why_len, "balance_q_rad[%u] must be finite", i);
        /* the crank must be monotonic over the whole stroke: phi + beta stays inside (0, pi) */
        if (arm2dof_joint_from_stroke(p, i, x_min_m, &q_lo) != 0 || arm2dof_joint_from_stroke(p, i, x_max_m, &q_hi) != 0)
            return fail(why, why_len, "cylinder %u: the stroke does not fit the crank geometry", i);
        lo = q_lo - p->balance_q_rad[i] + p->crank_angle_rad[i];
        hi = q_hi - p->balance_q_rad[i] + p->crank_angle_rad[i];
        if (!(lo > 1e-3) || !(hi < ARM_PI - 1e-3))
            return fail(why, why_len, "cylinder %u: the crank passes a dead centre within the stroke", i);
    }
    return 0;
}
