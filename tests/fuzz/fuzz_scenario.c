/* fuzz_scenario.c - libFuzzer harness: the scenario loader (config/scenario.c, over
 * config/toml_lite.c) from a memory buffer, scenario_parse().
 *
 * Checks (docs/scenario.md): a rejected file gives exactly one line, "<name>: ...", and a zeroed
 * structure; an accepted one holds what the loader guarantees: 2 <= N <= SCN_MAX_NODES, a
 * symmetric adjacency with a zero diagonal and non-negative finite weights, lambda2 > 0, finite
 * positive rates with an integer consensus divider >= 1, finite gains and initial state.
 */
#include <math.h>
#include <string.h>

#include "fuzz_util.h"
#include "scenario.h"

static char text[(1u << 16) + 1u];
static scenario_t scn;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char err[256];
    size_t i, j;
    static const unsigned char zero[sizeof(scenario_t)];
    if (size > sizeof text - 1u) return 0;
    memcpy(text, data, size);
    text[size] = '\0';
    memset(err, 'x', sizeof err);
    if (scenario_parse("f.toml", text, &scn, err, sizeof err) != 0) {
        FZ_ASSERT(memchr(err, '\0', sizeof err) != NULL);
        FZ_ASSERT(strncmp(err, "f.toml: ", 8) == 0 && strchr(err, '\n') == NULL);
        FZ_ASSERT(memcmp(&scn, zero, sizeof scn) == 0);
        return 0;
    }
    FZ_ASSERT(err[0] == '\0');
    FZ_ASSERT(scn.n_nodes >= 2u && scn.n_nodes <= SCN_MAX_NODES);
    for (i = 0; i < scn.n_nodes; i++) {
        FZ_ASSERT(scn.adjacency[i][i] == 0.0);
        for (j = 0; j < scn.n_nodes; j++) {
            FZ_ASSERT(isfinite(scn.adjacency[i][j]) && scn.adjacency[i][j] >= 0.0);
            FZ_ASSERT(scn.directed || scn.adjacency[i][j] == scn.adjacency[j][i]); /* directed: i hears j */
        }
        for (j = 0; j < 3u; j++) FZ_ASSERT(isfinite(scn.x0[i][j]));
        FZ_ASSERT(isfinite(scn.Qd[i]) && isfinite(scn.Md[i]));
    }
    FZ_ASSERT(isfinite(scn.lambda2) && scn.lambda2 > 0.0);
    FZ_ASSERT(isfinite(scn.rate_hz) && scn.rate_hz > 0.0);
    FZ_ASSERT(isfinite(scn.consensus_rate_hz) && scn.consensus_rate_hz > 0.0);
    FZ_ASSERT(scn.consensus_divider >= 1u);
    FZ_ASSERT(scn.observer <= SCN_OBSERVER_NONE && scn.linearization <= SCN_LIN_NAIVE);
    for (j = 0; j < 3u; j++) FZ_ASSERT(isfinite(scn.Kp[j]) && isfinite(scn.Kv[j]));
    FZ_ASSERT(isfinite(scn.c) && isfinite(scn.duration_s));
    return 0;
}
