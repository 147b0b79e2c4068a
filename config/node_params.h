/* node_params.h - a scenario's controller parameter set for one node: the mapping from scenario
 * keys to the core's parameter table (mehas_params_set). One mapping for every program that
 * configures a core from a scenario: SIL (sim/sil/sil_run.c), the Linux node (--scenario), and
 * `mehas-sil --check --json` (node_params), which the supervisor reads.
 *
 * Needs only the core's headers and config/scenario.h (no sim/ header), and links only
 * firmware/core/src/mehas_params.c besides config/.
 */
#ifndef MEHAS_NODE_PARAMS_H
#define MEHAS_NODE_PARAMS_H

#include <stddef.h>

#include "mehas/mehas.h"
#include "scenario.h"

/* Fills a core parameter set for node i (0-based; node id = i + 1) from the scenario: defaults
 * (mehas_params_default), then each value through mehas_params_set as binary32. On error returns
 * a negative mehas_err_t and writes "<key>: <problem>" to err. */
int scenario_node_params(const scenario_t *scn, size_t i, mehas_params_t *params, char *err, size_t err_len);

/* Entry j (0, 1, ...) of a parameter set in the core's table order, array parameters expanded:
 * its name ("Kp[1]", "c") and its value (the binary32 held, widened to double). Returns 0, or -1
 * past the last entry. For printing a set: `mehas-sil --params`, `--check --json`. */
int node_params_entry(const mehas_params_t *p, size_t j, char *name, size_t name_len, double *value);

#endif /* MEHAS_NODE_PARAMS_H */
