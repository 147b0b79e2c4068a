/* plant_params.h - the plant's and the load's parameters as a scenario sets them: plain structs,
 * no model code. The scenario loader (config/scenario.c) fills them; the plant model
 * (sim/plant/eha_plant.h) takes them. They live here so that a program that only reads
 * scenarios (the Linux node) needs nothing from sim/.
 */
#ifndef MEHAS_PLANT_PARAMS_H
#define MEHAS_PLANT_PARAMS_H

#include "arm_params.h"

#define EHA_MAX_NODES 64u

typedef struct {
    double theta[6];            /* th1..th6, SI */
    double supply_pressure_Pa;  /* ps */
    double return_pressure_Pa;  /* pr, 0 <= pr < ps */
    double piston_area_m2;      /* Ap > 0 */
    double valve_limit_V;       /* > 0; physical valve input range */
    int has_end_stops;          /* 0 = no end stops */
    double stroke_min_m;        /* with has_end_stops: stroke_min_m < stroke_max_m */
    double stroke_max_m;
    /* The valve's drive as a bench has it (0 = ideal, the default, which reproduces the plain model):
     * the command goes through a DAC of valve_dac_bits on +-valve_limit_V (mid-tread, step
     * 2*valve_limit_V / 2^bits), and the spool follows the DAC's output as a first-order lag with
     * time constant spool_time_constant_s (exact exponential within each RK4 sub-step). */
    unsigned valve_dac_bits;        /* 0 (ideal) or 2..24 */
    double spool_time_constant_s;   /* 0 (ideal) or > 0 */
    /* Relief valve (0 = none, the default): each chamber's pressure is capped at relief_pressure_Pa
     * (pr < relief <= ps), so |x3| <= Ap (relief - pr) instead of Ap (ps - pr) (docs/arm.md). */
    double relief_pressure_Pa;
} eha_plant_params_t;

typedef enum { EHA_LOAD_NONE = 0, EHA_LOAD_SINE = 1, EHA_LOAD_CONSTANT = 2, EHA_LOAD_ARM2DOF = 3 } eha_load_kind_t;

/* EHA_LOAD_ARM2DOF: exactly 2 nodes and end stops required. Node 0 (the paper's node 1) drives
 * the upper arm, node 1 the forearm (config/arm_params.h, sim/load/arm2dof.h). The nodes are then coupled: the plant
 * integrates the arm's joint angles q, q' and both x3 in one RK4 step, and x1 = s(q), x2 = J q'
 * are derived after every sub-step (docs/arm.md). m = 1/th3, K = th1/th3, b = th2/th3. */
typedef struct {
    eha_load_kind_t kind;
    double amplitude_N[EHA_MAX_NODES]; /* sine: F_L,i = A_i sin(omega t); constant: F_L,i = A_i */
    double omega_rad_s;                /* sine only */
    arm2dof_params_t arm;              /* arm2dof only */
} eha_load_t;

#endif /* MEHAS_PLANT_PARAMS_H */
