/* eha_plant.c - nonlinear EHA plant (Qi et al., eq. 1), classic RK4 with zero-order-hold input.
 * See eha_plant.h for the model and the physical limits. */
#include "eha_plant.h"

#include <math.h>

/* Which physical limit the right-hand side had to enforce (used for the hit counters). */
typedef struct {
    int pressure_blocked;
    int stop_blocked;
} deriv_flags_t;

/* |x3| <= Ap*(ps - pr): both chamber pressures stay in [pr, ps] (Remark 1). With a relief valve
 * (relief_pressure_Pa > 0) the chambers, p1,2 = (ps + pr +- pL)/2 as the pressure transducers read
 * them (eha_sensors.c), are capped at the relief pressure pv: |pL| <= 2 pv - ps - pr (docs/arm.md). */
static double pressure_bound_N(const eha_plant_params_t *p)
{
    if (p->relief_pressure_Pa > 0.0) {
        return p->piston_area_m2 * (2.0 * p->relief_pressure_Pa - p->supply_pressure_Pa - p->return_pressure_Pa);
    }
    return p->piston_area_m2 * (p->supply_pressure_Pa - p->return_pressure_Pa);
}

static double clamp_u_V(const eha_plant_params_t *p, double u_V)
{
    /* A NaN command would poison the state; treat it as a closed valve. */
    if (isnan(u_V)) {
        return 0.0;
    }
    if (u_V > p->valve_limit_V) {
        return p->valve_limit_V;
    }
    if (u_V < -p->valve_limit_V) {
        return -p->valve_limit_V;
    }
    return u_V;
}

/* The DAC: mid-tread quantization of the clamped command to 2*limit/2^bits, kept inside the limit. */
static double dac_V(const eha_plant_params_t *p, double u_V)
{
    double step_V;
    double q_V;
    if (p->valve_dac_bits == 0u) {
        return u_V;
    }
    step_V = 2.0 * p->valve_limit_V / ldexp(1.0, (int)p->valve_dac_bits);
    q_V = step_V * floor(u_V / step_V + 0.5);
    /* two's-complement codes: -limit .. limit - step */
    if (q_V > p->valve_limit_V - step_V) q_V = p->valve_limit_V - step_V;
    if (q_V < -p->valve_limit_V) q_V = -p->valve_limit_V;
    return q_V;
}

/* The spool of node i after dt_s of its first-order lag toward the held command (exact solution). */
static double spool_after_V(const eha_plant_t *plant, size_t i, double dt_s)
{
    const double tau_s = plant->p.spool_time_constant_s;
    if (!(tau_s > 0.0)) {
        return plant->u_V[i];
    }
    return plant->u_V[i] + (plant->spool_V[i] - plant->u_V[i]) * exp(-dt_s / tau_s);
}

/* sgn(0) = 0, as in the paper: with u = 0 there is no flow term at all. */
static double sgn(double v)
{
    return (v > 0.0) ? 1.0 : ((v < 0.0) ? -1.0 : 0.0);
}

static void deriv_impl(const eha_plant_params_t *p, const double x[3], double u_V, double load_N,
                       double dx[3], deriv_flags_t *flags)
{
    const double *th = p->theta;
    const double u_clamped_V = clamp_u_V(p, u_V);
    const double bound_N = pressure_bound_N(p);
    const double d_m_s2 = -th[2] * load_N; /* d = -F_L/m, th3 = 1/m */

    /* Inside the bound the argument is >= pr > 0; RK4 stage states may overshoot, so guard. */
    double phi_arg_Pa = p->supply_pressure_Pa - sgn(u_clamped_V) * x[2] / p->piston_area_m2;
    if (phi_arg_Pa < 0.0) {
        phi_arg_Pa = 0.0;
    }

    dx[0] = x[1];
    dx[1] = -th[0] * x[0] - th[1] * x[1] + th[2] * x[2] + d_m_s2;
    dx[2] = -th[3] * x[1] - th[4] * x[2] + th[5] * sqrt(phi_arg_Pa) * u_clamped_V;

    flags->pressure_blocked = 0;
    flags->stop_blocked = 0;

    /* A chamber cannot go below pr or above ps: the load force stops growing at the bound. */
    if ((x[2] >= bound_N && dx[2] > 0.0) || (x[2] <= -bound_N && dx[2] < 0.0)) {
        dx[2] = 0.0;
        flags->pressure_blocked = 1;
    }

    /* Inelastic stop: the stop takes the outward force as long as the piston is not leaving it. */
    if (p->has_end_stops) {
        const int at_min = x[0] <= p->stroke_min_m && dx[1] < 0.0 && x[1] <= 0.0;
        const int at_max = x[0] >= p->stroke_max_m && dx[1] > 0.0 && x[1] >= 0.0;
        if (at_min || at_max) {
            dx[0] = 0.0;
            dx[1] = 0.0;
            flags->stop_blocked = 1;
        }
    }
}

void eha_plant_deriv(const eha_plant_params_t *p, const double x[3], double u_V, double load_N,
                     double dx[3])
{
    deriv_flags_t flags;
    deriv_impl(p, x, u_V, load_N, dx, &flags);
}

static int params_valid(const eha_plant_params_t *p)
{
    size_t k;
    for (k = 0; k < 6u; ++k) {
        if (!isfinite(p->theta[k])) {
            return 0;
        }
    }
    /* Written as negated comparisons so that NaN is rejected too. */
    if (!(p->piston_area_m2 > 0.0) || !isfinite(p->piston_area_m2)) {
        return 0;
    }
    if (!(p->return_pressure_Pa >= 0.0) || !(p->supply_pressure_Pa > p->return_pressure_Pa) ||
        !isfinite(p->supply_pressure_Pa)) {
        return 0;
    }
    if (!(p->valve_limit_V > 0.0) || !isfinite(p->valve_limit_V)) {
        return 0;
    }
    if (p->has_end_stops) {
        if (!(p->stroke_min_m < p->stroke_max_m) || !isfinite(p->stroke_min_m) ||
            !isfinite(p->stroke_max_m)) {
            return 0;
        }
    }
    if (p->valve_dac_bits == 1u || p->valve_dac_bits > 24u) {
        return 0;
    }
    if (!(p->spool_time_constant_s >= 0.0) || !isfinite(p->spool_time_constant_s)) {
        return 0;
    }
    if (p->relief_pressure_Pa != 0.0 &&
        !(p->relief_pressure_Pa > 0.5 * (p->supply_pressure_Pa + p->return_pressure_Pa) &&
          p->relief_pressure_Pa <= p->supply_pressure_Pa)) {
        return 0;
    }
    return 1;
}

static int load_valid(const eha_load_t *load, size_t n_nodes)
{
    size_t i;
    if (load->kind != EHA_LOAD_NONE && load->kind != EHA_LOAD_SINE &&
        load->kind != EHA_LOAD_CONSTANT && load->kind != EHA_LOAD_ARM2DOF) {
        return 0;
    }
    if (load->kind == EHA_LOAD_NONE || load->kind == EHA_LOAD_ARM2DOF) {
        return 1; /* the arm is checked against the stroke in eha_plant_init */
    }
    if (load->kind == EHA_LOAD_SINE && !isfinite(load->omega_rad_s)) {
        return 0;
    }
    for (i = 0; i < n_nodes; ++i) {
        if (!isfinite(load->amplitude_N[i])) {
            return 0;
        }
    }
    return 1;
}

static int state_valid(const eha_plant_params_t *p, const double x[3])
{
    const double bound_N = pressure_bound_N(p);
    if (!isfinite(x[0]) || !isfinite(x[1]) || !isfinite(x[2])) {
        return 0;
    }
    if (x[2] > bound_N || x[2] < -bound_N) {
        return 0;
    }
    if (p->has_end_stops && (x[0] < p->stroke_min_m || x[0] > p->stroke_max_m)) {
        return 0;
    }
    return 1;
}

/* ---- arm2dof: the two nodes coupled through the arm (sim/load/arm2dof.h, docs/arm.md) -------- */

/* Coupled state y = (q1, q2, q1', q2', x3_0, x3_1). */
enum { ARM_NY = 6 };

typedef struct {
    int pressure_blocked[2];
    int stop_blocked[2];
    double load_N[2];
} arm_flags_t;

static void arm_deriv(const eha_plant_t *plant, const double y[ARM_NY], const double u_V[2], double dy[ARM_NY],
                      arm_flags_t *fl)
{
    const eha_plant_params_t *p = &plant->p;
    const arm2dof_params_t *arm = &plant->load.arm;
    const double *th = p->theta;
    const double m_kg = 1.0 / th[2];
    const double mass_kg[2] = {m_kg, m_kg};
    double x[2][3];
    double f_N[2];
    double qdd[2];
    int locked[2] = {0, 0};
    unsigned i;
    unsigned pass;

    for (i = 0; i < 2u; ++i) {
        x[i][0] = arm2dof_stroke_m(arm, i, y[i]);
        x[i][1] = arm2dof_stroke_jac_m(arm, i, y[i]) * y[2u + i];
        x[i][2] = y[4u + i];
        /* net force on the piston before the arm: x3 - K x1 - b x2 = m (th3 x3 - th1 x1 - th2 x2) */
        f_N[i] = m_kg * (th[2] * x[i][2] - th[0] * x[i][0] - th[1] * x[i][1]);
    }
    /* A joint at its stop, pushed outward and not leaving, is held (inelastic stop). Locking one
     * joint changes the other's acceleration, so check again; two passes cover both joints. */
    for (pass = 0; pass < 3u; ++pass) {
        int changed = 0;
        arm2dof_coupled_accel(arm, y, y + 2, f_N, mass_kg, locked, qdd, fl->load_N);
        for (i = 0; i < 2u; ++i) {
            const int at_min = x[i][0] <= p->stroke_min_m && qdd[i] < 0.0 && y[2u + i] <= 0.0;
            const int at_max = x[i][0] >= p->stroke_max_m && qdd[i] > 0.0 && y[2u + i] >= 0.0;
            if (!locked[i] && (at_min || at_max)) {
                locked[i] = 1;
                changed = 1;
            }
        }
        if (!changed) {
            break;
        }
    }
    for (i = 0; i < 2u; ++i) {
        double dx[3];
        deriv_flags_t flags;
        /* x3' and the pressure bound exactly as for any other load, with F_L from the arm */
        deriv_impl(p, x[i], u_V[i], fl->load_N[i], dx, &flags);
        dy[i] = locked[i] ? 0.0 : y[2u + i];
        dy[2u + i] = qdd[i];
        dy[4u + i] = dx[2];
        fl->pressure_blocked[i] = flags.pressure_blocked;
        fl->stop_blocked[i] = locked[i];
    }
}

/* The coupled state y of the plant as it is now. */
static void arm_state(const eha_plant_t *plant, double y[ARM_NY])
{
    unsigned i;
    for (i = 0; i < 2u; ++i) {
        y[i] = plant->q_rad[i];
        y[2u + i] = plant->qd_rad_s[i];
        y[4u + i] = plant->x[i][2];
    }
}

/* x1, x2 of both nodes from q, q'; F_L at the current state. */
static void arm_sync(eha_plant_t *plant)
{
    double y[ARM_NY];
    double dy[ARM_NY];
    arm_flags_t fl;
    unsigned i;
    arm_state(plant, y);
    arm_deriv(plant, y, plant->spool_V, dy, &fl);
    for (i = 0; i < 2u; ++i) {
        plant->x[i][0] = arm2dof_stroke_m(&plant->load.arm, i, plant->q_rad[i]);
        plant->x[i][1] = arm2dof_stroke_jac_m(&plant->load.arm, i, plant->q_rad[i]) * plant->qd_rad_s[i];
        plant->arm_load_N[i] = fl.load_N[i];
    }
}

static void arm_rk4_substep(eha_plant_t *plant, double h_s)
{
    const eha_plant_params_t *p = &plant->p;
    const double bound_N = pressure_bound_N(p);
    double y[ARM_NY], ys[ARM_NY], k1[ARM_NY], k2[ARM_NY], k3[ARM_NY], k4[ARM_NY];
    double u0_V[2], um_V[2], ue_V[2];
    arm_flags_t fl_start, fl_stage;
    unsigned i;
    unsigned k;

    arm_state(plant, y);
    for (i = 0; i < 2u; ++i) {
        u0_V[i] = spool_after_V(plant, i, 0.0);
        um_V[i] = spool_after_V(plant, i, 0.5 * h_s);
        ue_V[i] = spool_after_V(plant, i, h_s);
    }
    arm_deriv(plant, y, u0_V, k1, &fl_start);
    for (k = 0; k < ARM_NY; ++k) ys[k] = y[k] + 0.5 * h_s * k1[k];
    arm_deriv(plant, ys, um_V, k2, &fl_stage);
    for (k = 0; k < ARM_NY; ++k) ys[k] = y[k] + 0.5 * h_s * k2[k];
    arm_deriv(plant, ys, um_V, k3, &fl_stage);
    for (k = 0; k < ARM_NY; ++k) ys[k] = y[k] + h_s * k3[k];
    arm_deriv(plant, ys, ue_V, k4, &fl_stage);
    for (i = 0; i < 2u; ++i) plant->spool_V[i] = ue_V[i];
    for (k = 0; k < ARM_NY; ++k) y[k] += h_s / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);

    for (i = 0; i < 2u; ++i) {
        const double x1_m = arm2dof_stroke_m(&plant->load.arm, i, y[i]);
        int pressure_hit = fl_start.pressure_blocked[i];
        int stop_hit = fl_start.stop_blocked[i];
        if (y[4u + i] > bound_N) {
            y[4u + i] = bound_N;
            pressure_hit = 1;
        } else if (y[4u + i] < -bound_N) {
            y[4u + i] = -bound_N;
            pressure_hit = 1;
        }
        /* Inelastic impact at the joint limit (the stroke's ends through the crank): q clamped,
         * outward joint velocity lost. The crank is monotonic (J > 0), so x1 and q agree in sign. */
        if (x1_m <= p->stroke_min_m) {
            if (x1_m < p->stroke_min_m || y[2u + i] < 0.0) stop_hit = 1;
            (void)arm2dof_joint_from_stroke(&plant->load.arm, i, p->stroke_min_m, &y[i]);
            if (y[2u + i] < 0.0) y[2u + i] = 0.0;
        } else if (x1_m >= p->stroke_max_m) {
            if (x1_m > p->stroke_max_m || y[2u + i] > 0.0) stop_hit = 1;
            (void)arm2dof_joint_from_stroke(&plant->load.arm, i, p->stroke_max_m, &y[i]);
            if (y[2u + i] > 0.0) y[2u + i] = 0.0;
        }
        plant->q_rad[i] = y[i];
        plant->qd_rad_s[i] = y[2u + i];
        plant->x[i][2] = y[4u + i];
        if (pressure_hit) plant->pressure_limit_hits[i]++;
        if (stop_hit) plant->end_stop_hits[i]++;
    }
    arm_sync(plant);
}

int eha_plant_init(eha_plant_t *plant, size_t n_nodes, const eha_plant_params_t *params,
                   const eha_load_t *load, const double x0[][3])
{
    size_t i;
    size_t k;
    double q0_rad[2] = {0.0, 0.0};
    double qd0_rad_s[2] = {0.0, 0.0};

    if (plant == NULL || params == NULL || n_nodes == 0u || n_nodes > EHA_MAX_NODES) {
        return -1;
    }
    if (!params_valid(params)) {
        return -1;
    }
    if (load != NULL && !load_valid(load, n_nodes)) {
        return -1;
    }
    if (x0 != NULL) {
        for (i = 0; i < n_nodes; ++i) {
            if (!state_valid(params, x0[i])) {
                return -1;
            }
        }
    }
    if (load != NULL && load->kind == EHA_LOAD_ARM2DOF) {
        if (n_nodes != 2u || !params->has_end_stops || !(params->theta[2] > 0.0) ||
            arm2dof_check(&load->arm, params->stroke_min_m, params->stroke_max_m, NULL, 0u) != 0) {
            return -1;
        }
        for (i = 0; i < 2u; ++i) {
            const double x1_m = x0 != NULL ? x0[i][0] : 0.0;
            const double x2_m_s = x0 != NULL ? x0[i][1] : 0.0;
            if (x1_m < params->stroke_min_m || x1_m > params->stroke_max_m ||
                arm2dof_joint_from_stroke(&load->arm, (unsigned)i, x1_m, &q0_rad[i]) != 0) {
                return -1;
            }
            qd0_rad_s[i] = x2_m_s / arm2dof_stroke_jac_m(&load->arm, (unsigned)i, q0_rad[i]);
        }
    }
    /* Validate everything before writing, so a failed init leaves *plant untouched. */

    plant->n_nodes = n_nodes;
    plant->p = *params;
    if (load != NULL) {
        plant->load = *load;
    } else {
        /* NULL load means no external load. */
        plant->load.kind = EHA_LOAD_NONE;
        plant->load.omega_rad_s = 0.0;
        for (i = 0; i < EHA_MAX_NODES; ++i) {
            plant->load.amplitude_N[i] = 0.0;
        }
    }
    plant->t_s = 0.0;
    /* Zero every slot, used or not, so nothing depends on the caller's memory. */
    for (i = 0; i < EHA_MAX_NODES; ++i) {
        for (k = 0; k < 3u; ++k) {
            /* NULL x0 means start at rest at the origin. */
            plant->x[i][k] = (x0 != NULL && i < n_nodes) ? x0[i][k] : 0.0;
        }
        plant->u_V[i] = 0.0;
        plant->spool_V[i] = 0.0;
        plant->end_stop_hits[i] = 0u;
        plant->pressure_limit_hits[i] = 0u;
    }
    for (i = 0; i < 2u; ++i) {
        plant->q_rad[i] = q0_rad[i];
        plant->qd_rad_s[i] = qd0_rad_s[i];
        plant->arm_load_N[i] = 0.0;
    }
    if (plant->load.kind == EHA_LOAD_ARM2DOF) {
        arm_sync(plant); /* x1, x2 exactly as the crank maps q, q'; F_L at t = 0 */
    }
    return 0;
}

void eha_plant_set_u(eha_plant_t *plant, size_t i, double u_V)
{
    if (plant == NULL || i >= plant->n_nodes) {
        return;
    }
    plant->u_V[i] = dac_V(&plant->p, clamp_u_V(&plant->p, u_V));
    if (!(plant->p.spool_time_constant_s > 0.0)) {
        plant->spool_V[i] = plant->u_V[i];
    }
}

double eha_plant_load_N(const eha_plant_t *plant, size_t i, double t_s)
{
    if (plant == NULL || i >= plant->n_nodes) {
        return 0.0;
    }
    switch (plant->load.kind) {
    case EHA_LOAD_SINE:
        return plant->load.amplitude_N[i] * sin(plant->load.omega_rad_s * t_s);
    case EHA_LOAD_CONSTANT:
        return plant->load.amplitude_N[i];
    case EHA_LOAD_ARM2DOF:
        return i < 2u ? plant->arm_load_N[i] : 0.0;
    case EHA_LOAD_NONE:
    default:
        return 0.0;
    }
}

/* One classic RK4 sub-step of node i from t_s over h_s, then the hard limits and the counters. */
static void rk4_substep(eha_plant_t *plant, size_t i, double t_s, double h_s)
{
    const eha_plant_params_t *p = &plant->p;
    /* the spool at the stage times (all equal to the held command without a spool lag) */
    const double u_V = spool_after_V(plant, i, 0.0);
    const double u_mid_V = spool_after_V(plant, i, 0.5 * h_s);
    const double u_end_V = spool_after_V(plant, i, h_s);
    double *x = plant->x[i];
    double k1[3], k2[3], k3[3], k4[3], xs[3];
    deriv_flags_t flags_start, flags_stage;
    const double load_t_N = eha_plant_load_N(plant, i, t_s);
    const double load_mid_N = eha_plant_load_N(plant, i, t_s + 0.5 * h_s);
    const double load_end_N = eha_plant_load_N(plant, i, t_s + h_s);
    const double bound_N = pressure_bound_N(p);
    int pressure_hit;
    int stop_hit;
    size_t k;

    /* flags_start tells whether the sub-step began pressed against a limit. */
    deriv_impl(p, x, u_V, load_t_N, k1, &flags_start);
    for (k = 0; k < 3u; ++k) {
        xs[k] = x[k] + 0.5 * h_s * k1[k];
    }
    deriv_impl(p, xs, u_mid_V, load_mid_N, k2, &flags_stage);
    for (k = 0; k < 3u; ++k) {
        xs[k] = x[k] + 0.5 * h_s * k2[k];
    }
    deriv_impl(p, xs, u_mid_V, load_mid_N, k3, &flags_stage);
    for (k = 0; k < 3u; ++k) {
        xs[k] = x[k] + h_s * k3[k];
    }
    deriv_impl(p, xs, u_end_V, load_end_N, k4, &flags_stage);
    plant->spool_V[i] = u_end_V;
    for (k = 0; k < 3u; ++k) {
        x[k] += h_s / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);
    }

    /* The zeroed derivative only acts at the bound; the step may still overshoot it. */
    pressure_hit = flags_start.pressure_blocked;
    if (x[2] > bound_N) {
        x[2] = bound_N;
        pressure_hit = 1;
    } else if (x[2] < -bound_N) {
        x[2] = -bound_N;
        pressure_hit = 1;
    }

    stop_hit = flags_start.stop_blocked;
    if (p->has_end_stops) {
        /* Inelastic impact: position clamped, outward velocity lost. */
        if (x[0] <= p->stroke_min_m) {
            if (x[0] < p->stroke_min_m || x[1] < 0.0) {
                stop_hit = 1;
            }
            x[0] = p->stroke_min_m;
            if (x[1] < 0.0) {
                x[1] = 0.0;
            }
        } else if (x[0] >= p->stroke_max_m) {
            if (x[0] > p->stroke_max_m || x[1] > 0.0) {
                stop_hit = 1;
            }
            x[0] = p->stroke_max_m;
            if (x[1] > 0.0) {
                x[1] = 0.0;
            }
        }
    }

    if (pressure_hit) {
        plant->pressure_limit_hits[i]++;
    }
    if (stop_hit) {
        plant->end_stop_hits[i]++;
    }
}

void eha_plant_advance(eha_plant_t *plant, double dt_s, unsigned substeps)
{
    size_t i;
    unsigned k;
    double h_s;
    double t0_s;

    if (plant == NULL || !(dt_s > 0.0) || !isfinite(dt_s)) {
        return;
    }
    if (substeps == 0u) {
        substeps = 1u; /* header requires >= 1; be forgiving rather than divide by zero */
    }
    h_s = dt_s / (double)substeps;
    t0_s = plant->t_s;
    if (plant->load.kind == EHA_LOAD_ARM2DOF) {
        for (k = 0; k < substeps; ++k) {
            arm_rk4_substep(plant, h_s);
        }
        plant->t_s = t0_s + dt_s;
        return;
    }
    /* Nodes are decoupled in the plant, so each runs its own sub-steps. Sub-step times are
     * computed from t0 (not accumulated) so the load phase does not drift. */
    for (i = 0; i < plant->n_nodes; ++i) {
        for (k = 0; k < substeps; ++k) {
            rk4_substep(plant, i, t0_s + (double)k * h_s, h_s);
        }
    }
    plant->t_s = t0_s + dt_s;
}

void eha_plant_advance_latency(eha_plant_t *plant, double dt_s, unsigned substeps, const double *latency_s,
                               const double *u_new_V)
{
    unsigned char done[EHA_MAX_NODES];
    double t_s = 0.0;
    size_t i, left;
    if (plant == NULL || u_new_V == NULL) {
        return;
    }
    for (i = 0; i < plant->n_nodes; ++i) {
        done[i] = 0u;
    }
    left = plant->n_nodes;
    /* switching instants in increasing order; nodes switching at the same instant together */
    while (left > 0u) {
        double next_s = dt_s;
        for (i = 0; i < plant->n_nodes; ++i) {
            const double l_s = (latency_s != NULL && latency_s[i] > 0.0) ? latency_s[i] : 0.0;
            if (!done[i] && l_s < next_s) {
                next_s = l_s;
            }
        }
        if (next_s > t_s) {
            eha_plant_advance(plant, next_s - t_s, substeps);
            t_s = next_s;
        }
        for (i = 0; i < plant->n_nodes; ++i) {
            const double l_s = (latency_s != NULL && latency_s[i] > 0.0) ? latency_s[i] : 0.0;
            if (!done[i] && (l_s <= t_s || t_s >= dt_s)) {
                eha_plant_set_u(plant, i, u_new_V[i]);
                done[i] = 1u;
                left--;
            }
        }
    }
    if (t_s < dt_s) {
        eha_plant_advance(plant, dt_s - t_s, substeps);
    }
}
