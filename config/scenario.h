/* scenario.h - the mehas scenario file (TOML, SI units): parse, validate, default.
 *
 * One loader for every C program that takes --scenario (SIL runner, emulator, Linux node).
 * The full key reference is docs/scenario.md; the loader and that document must agree.
 */
#ifndef MEHAS_SCENARIO_H
#define MEHAS_SCENARIO_H

#include <stddef.h>
#include "plant_params.h" /* eha_plant_params_t, eha_load_t, EHA_MAX_NODES: plain structs, no model */

#define SCN_MAX_NODES EHA_MAX_NODES

typedef enum { SCN_OBSERVER_PAPER = 0, SCN_OBSERVER_LOCAL = 1, SCN_OBSERVER_NONE = 2 } scn_observer_t;
typedef enum { SCN_LIN_PREDICTIVE = 0, SCN_LIN_NAIVE = 1 } scn_linearization_t;

/* [safety] on_neighbour_loss: the node's policy (MEHAS_NBR_LOSS_*, firmware/app/mehas_node.h). */
typedef enum { SCN_NBR_LOSS_FAULT = 0, SCN_NBR_LOSS_CONTINUE = 1 } scn_nbr_loss_t;

/* [bus] (optional; SIL): the field bus between the nodes (sim/bus, docs/bus.md). Absent: the
 * ideal delivery (every state message at the next period, neighbour_delay_periods). */
typedef enum { SCN_BUS_ABSENT = 0, SCN_BUS_IDEAL = 1, SCN_BUS_CLASSIC = 2, SCN_BUS_FD = 3 } scn_bus_kind_t;

typedef struct {
    scn_bus_kind_t kind;                  /* default SCN_BUS_ABSENT (no [bus] table) */
    double bitrate_bps;                   /* classic, FD arbitration: default 1e6 */
    double data_bitrate_bps;              /* FD data phase: default 5e6 */
    double delay_s[EHA_MAX_NODES][EHA_MAX_NODES]; /* [i][j]: the link j -> i (what i receives from j) */
    double jitter_s;                      /* uniform 0..jitter_s added per frame and link */
    double loss;                          /* independent loss probability per frame and link */
    double burst_enter, burst_exit;       /* Gilbert-Elliott per link: good -> bad, bad -> good per frame */
    double burst_loss;                    /* loss probability in the bad state, default 1 */
    unsigned long seed;                   /* the bus's PRNG seed, default 1 */
} scn_bus_t;

typedef struct {
    size_t n_nodes;                       /* from [initial] x (rows) == adjacency size */

    /* [plant] */
    eha_plant_params_t plant;             /* theta, pressures, area, valve_limit_V, end stops */
    unsigned plant_substeps;              /* RK4 sub-steps per control period, default 4 */

    /* [load] */
    eha_load_t load;

    /* [topology] */
    double adjacency[SCN_MAX_NODES][SCN_MAX_NODES]; /* symmetric, zero diagonal, >= 0, connected */
    double lambda2;                       /* algebraic connectivity of L (computed) */

    /* [control] */
    double rate_hz;                       /* inner loop rate */
    double consensus_rate_hz;             /* default rate_hz; rate_hz / consensus_rate_hz integer */
    unsigned consensus_divider;           /* rate_hz / consensus_rate_hz (computed) */
    double Kp[3];                         /* given, or from poles */
    int Kp_from_poles;                    /* 1 when [control] poles was given instead of Kp */
    double poles[3];                      /* real poles, valid when Kp_from_poles */
    double P[3][3];                       /* symmetric positive definite */
    double Kv[3];                         /* -Bc^T P^-1 (computed) */
    double c;                             /* default 1/lambda2 */
    int c_given;
    scn_observer_t observer;              /* default "local" */
    double Qd[SCN_MAX_NODES];             /* per node, default 10 */
    double Md[SCN_MAX_NODES];             /* per node, default 4 */
    double local_observer_gain_per_s;     /* default 50 */
    scn_linearization_t linearization;    /* default "predictive" */
    double valve_limit_V;                 /* controller's output clamp, default = plant valve_limit_V */
    double sqrt_margin_Pa;                /* guard on the sqrt argument, default 1e4 */
    unsigned neighbour_delay_periods;     /* SIL: control periods before a state reaches a neighbour, default 1 */
    double neighbour_timeout_s;           /* neighbour leaves the sum after this age, default 0.05 */
    double delta, k;                      /* LMI (14) constants, default 0.1 and 1 (design only) */
    double theta_nominal[SCN_MAX_NODES][6]; /* per node: the controller's theta (model mismatch), default = plant.theta */
    int theta_nominal_given;
    double compute_latency_us;            /* the command takes effect this long into its period, default 0 */

    /* [initial] */
    double x0[SCN_MAX_NODES][3];          /* per node: m, m/s, N */

    /* [run] */
    double duration_s;

    /* [sensors] (the bench sensor model of the emulator and SIL, sim/plant/eha_sensors.h; off by default) */
    double sensor_quantum[3];             /* quantization step: m, m/s, N (0 = none) */
    double sensor_noise[3];               /* white noise std dev: m, m/s, N (0 = none) */
    unsigned long sensor_seed;            /* default 1 */
    int sensor_force_from_pressures;      /* force_from = "pressures": x3 = Ap (p1 - p2); default "direct" */
    double sensor_pressure_quantum_Pa;    /* each pressure transducer's step (0 = none) */
    double sensor_pressure_noise_Pa;      /* each pressure transducer's noise std dev (0 = none) */
    int velocity_estimated;               /* velocity = "estimated": the node estimates x2 from x1; default "measured" */
    double velocity_bandwidth_rad_s;      /* the estimator's bandwidth, integer, default 300 */
    double velocity_zeta;                 /* its damping, default 1 */

    /* [safety] */
    scn_nbr_loss_t on_neighbour_loss;     /* default "fault" */

    /* [bus] */
    scn_bus_t bus;
} scenario_t;

/* Loads and validates `path`. On error returns -1 and writes exactly one line (no newline) to
 * err, of the form "<path>: <key>: <problem>", e.g.
 * "s.toml: topology.adjacency: not symmetric: a[0][1] = 1 but a[1][0] = 0.5". On success 0. */
int scenario_load(const char *path, scenario_t *out, char *err, size_t err_len);

/* Same, from a string already in memory (name is used in messages). */
int scenario_parse(const char *name, const char *text, scenario_t *out, char *err, size_t err_len);

/* Kv = -Bc^T P^-1 (the third row of P^-1, negated) through the Cholesky factor of P, as the
 * loader derives it from control.P. Returns 0; -1 when P is not positive definite (the failing
 * pivot's index and value in *pivot, *pivot_value, either may be NULL); -2 when the inverse is
 * not finite. P must be symmetric (only its lower triangle is read). */
int scenario_kv_from_P(const double P[3][3], double Kv[3], size_t *pivot, double *pivot_value);

#endif /* MEHAS_SCENARIO_H */
