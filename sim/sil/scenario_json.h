/* scenario_json.h - the resolved scenario (scenario_t and each node's core parameter set) as one
 * JSON object: `mehas-sil SCENARIO --check --json`. See scenario_json.c. */
#ifndef MEHAS_SCENARIO_JSON_H
#define MEHAS_SCENARIO_JSON_H

#include <stdio.h>
#include "scenario.h"

/* Writes the JSON object for scenario s (loaded from path) to f. */
void scenario_write_json(FILE *f, const char *path, const scenario_t *s);

/* Replaces control.P (and the Kv derived from it) after loading: `mehas-sil --P`, which
 * `mehas design --synthesize` uses to check a synthesized P through the same path.
 * Kv is derived as the loader derives it (scenario_kv_from_P). Returns 0, or -1 with a message
 * when P is not finite, symmetric and positive definite. */
int scenario_set_P(scenario_t *s, const double P[3][3], char *err, size_t err_len);

#endif
