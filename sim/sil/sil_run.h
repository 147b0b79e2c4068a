/* sil_run.h - software-in-the-loop: N real controller cores + the real plant, in lockstep.
 *
 * Per control period k (t_k = k T):
 *   1. the states x_i(t_k) are sampled and quantized as the I/O bus carries them;
 *   2. state messages broadcast at period k - neighbour_delay_periods are delivered, quantized
 *      as the field bus carries them (so SIL and HIL exchange the same values);
 *   3. each core steps at tick k and returns u_k (quantized as the valve frame), held by the
 *      plant over [t_k, t_k + T);
 *   4. the plant integrates one period (RK4, sub-steps).
 * A row callback sees x(t_k), u_k and dhat_k.
 */
#ifndef MEHAS_SIL_RUN_H
#define MEHAS_SIL_RUN_H

#include <stddef.h>
#include <stdint.h>
#include "mehas_core_vt.h"
#include "node_params.h" /* scenario_node_params: the parameter set of each node */
#include "scenario.h"
#include "bus_net.h"      /* the [bus] field bus between the nodes (sim/bus) */

typedef struct {
    double t_s;
    size_t n_nodes;
    const double (*x)[3];   /* x[i][0..2], SI, at t_k */
    const double *u_V;      /* u_k per node */
    const double *dhat_m_s2;/* dhat_k per node */
    const uint32_t *limit_flags;
} sil_row_t;

/* Return non-zero to stop the run early. */
typedef int (*sil_row_fn)(void *user, const sil_row_t *row);

/* Runs the scenario for n_periods (0 = the scenario's duration). Returns 0, or -1 with a
 * message in err (parameter or configuration rejected by the core). */
int sil_run(const scenario_t *scn, const mehas_core_vt_t *core, uint64_t n_periods, sil_row_fn row_fn,
            void *user, char *err, size_t err_len);

/* sil_run, and with the scenario's [bus] table (scn->bus.kind != SCN_BUS_ABSENT) the state
 * messages cross the bus model (sim/bus/bus_net.h): each broadcast is queued at t_k +
 * compute_latency_us, arbitrates, then takes its link's delay, jitter and loss, and reaches the
 * receiver at the start of the first period at or after its arrival, and no earlier than
 * neighbour_delay_periods after it was sent. bus_report (may be NULL) receives the bus's figures;
 * without [bus] it is zeroed. */
int sil_run_bus(const scenario_t *scn, const mehas_core_vt_t *core, uint64_t n_periods, sil_row_fn row_fn,
                void *user, busnet_report_t *bus_report, char *err, size_t err_len);

/* Converts SI to the API's Q formats: rounds, saturates. */
int32_t sil_q(double v, int q);
double sil_unq(int32_t raw, int q);

#endif
