/* eha_plant.h - nonlinear electrohydraulic actuator model (Qi et al., eq. 1) for N nodes.
 *
 * Host-side C99 (double precision). Linked by the SIL runner and by the HIL emulator, so there is
 * exactly one plant implementation.
 *
 * States per node, SI: x[0] = x1 position [m], x[1] = x2 velocity [m/s], x[2] = x3 = Ap*pL force [N].
 *   x1' = x2
 *   x2' = -th1*x1 - th2*x2 + th3*x3 + d,        d = -th3 * F_L   (th3 = 1/m)
 *   x3' = -th4*x2 - th5*x3 + th6*sqrt(ps - sgn(u)*x3/Ap) * u
 * Physical limits kept by the model:
 *   - valve input saturates at +-valve_limit_V;
 *   - chamber pressures stay in [pr, ps], so |x3| <= Ap*(ps - pr) (Remark 1); at the bound the
 *     outward derivative of x3 is zeroed. The square-root argument is then always >= pr > 0;
 *   - optional end stops: x1 held in [stroke_min_m, stroke_max_m], inelastic (velocity zeroed,
 *     outward acceleration blocked).
 */
#ifndef EHA_PLANT_H
#define EHA_PLANT_H

#include <stddef.h>

#include "arm2dof.h"
#include "plant_params.h" /* eha_plant_params_t, eha_load_t, EHA_MAX_NODES */

typedef struct {
    size_t n_nodes;
    eha_plant_params_t p;
    eha_load_t load;
    double t_s;                        /* plant time */
    double x[EHA_MAX_NODES][3];        /* states, SI */
    double u_V[EHA_MAX_NODES];         /* held valve inputs (clamped to +-valve_limit_V, through the DAC) */
    double spool_V[EHA_MAX_NODES];     /* the spool's position in volts (== u_V without a spool lag) */
    unsigned long end_stop_hits[EHA_MAX_NODES];   /* count of steps that touched an end stop */
    unsigned long pressure_limit_hits[EHA_MAX_NODES]; /* count of steps that touched the pressure bound */
    /* arm2dof only: the arm's state and the force it exerted on each piston at t_s */
    double q_rad[2];
    double qd_rad_s[2];
    double arm_load_N[2];
} eha_plant_t;

/* Returns 0 on success, -1 on invalid arguments (n_nodes == 0 or > EHA_MAX_NODES, non-positive Ap,
 * ps <= pr, valve_limit_V <= 0, bad end stops, x0 outside the physical bounds; for arm2dof: not 2
 * nodes, no end stops, bad arm parameters (arm2dof_check)). For arm2dof, x0's x1 and x2 set q, q'
 * through the inverse crank. */
int eha_plant_init(eha_plant_t *plant, size_t n_nodes, const eha_plant_params_t *params,
                   const eha_load_t *load, const double x0[][3]);

/* Holds u for node i until the next call (zero-order hold). Clamps to +-valve_limit_V, then
 * quantizes to the DAC's step (valve_dac_bits > 0). */
void eha_plant_set_u(eha_plant_t *plant, size_t i, double u_V);

/* Advances all nodes by dt_s using `substeps` classic RK4 steps (substeps >= 1), u held.
 * arm2dof: one RK4 step of the coupled state (q, q', x3_0, x3_1) per sub-step. */
void eha_plant_advance(eha_plant_t *plant, double dt_s, unsigned substeps);

/* One control period with the commands taking effect within it: node i's u_new_V[i] replaces its
 * held command latency_s[i] after the start (each segment between two switching instants is
 * integrated with `substeps` RK4 steps). latency_s == NULL, or every latency 0, is exactly
 * eha_plant_set_u for each node followed by eha_plant_advance(plant, dt_s, substeps); a latency
 * >= dt_s sets the command at the end of the period. SIL and the emulator both call this, so a
 * compute latency keeps SIL == HIL bit for bit. */
void eha_plant_advance_latency(eha_plant_t *plant, double dt_s, unsigned substeps, const double *latency_s,
                               const double *u_new_V);

/* External load force F_L of node i at time t_s [N]. arm2dof: the force the arm exerted on the
 * piston at the plant's current time (t_s is ignored). */
double eha_plant_load_N(const eha_plant_t *plant, size_t i, double t_s);

/* The right-hand side for one node (exposed for tests): dx = f(x, u, F_L). Applies the valve
 * clamp, the pressure bound and the end stops exactly as the integrator does. */
void eha_plant_deriv(const eha_plant_params_t *p, const double x[3], double u_V, double load_N,
                     double dx[3]);

#endif /* EHA_PLANT_H */
