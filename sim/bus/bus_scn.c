/* bus_scn.c - see bus_scn.h (moved out of sim/sil/sil_run.c so the emulator's relay builds the
 * same bus). */
#include "bus_scn.h"

#include <string.h>

/* The bus for the scenario's [bus] table; NULL without one (or out of memory: *oom set). */
busnet_t *busnet_from_scenario(const scenario_t *scn, int *oom)
{
    static busnet_cfg_t cfg; /* large (per-link tables): not on the stack */
    size_t i, j;
    busnet_t *b;
    *oom = 0;
    if (scn->bus.kind == SCN_BUS_ABSENT) return NULL;
    memset(&cfg, 0, sizeof cfg);
    cfg.kind = scn->bus.kind == SCN_BUS_IDEAL ? BUSNET_IDEAL : scn->bus.kind == SCN_BUS_FD ? BUSNET_FD : BUSNET_CLASSIC;
    cfg.nominal_bps = scn->bus.bitrate_bps;
    cfg.data_bps = scn->bus.data_bitrate_bps;
    cfg.n_nodes = scn->n_nodes;
    cfg.period_s = 1.0 / scn->rate_hz;
    cfg.min_delay_periods = scn->neighbour_delay_periods;
    cfg.frames_per_msg = scn->observer == SCN_OBSERVER_PAPER ? 2u : 1u; /* STATE_S + STATE (docs/protocol.md) */
    cfg.heartbeat_hz = 10.0;      /* each node's STATUS (docs/protocol.md) */
    cfg.sup_heartbeat_hz = 20.0;  /* the supervisor's heartbeat */
    for (i = 0; i < scn->n_nodes; i++) {
        for (j = 0; j < scn->n_nodes; j++) {
            cfg.delay_s[i][j] = scn->bus.delay_s[i][j];
            cfg.link[i][j] = (uint8_t)(i != j && scn->adjacency[i][j] > 0.0);
        }
    }
    cfg.jitter_s = scn->bus.jitter_s;
    cfg.loss = scn->bus.loss;
    cfg.burst_enter = scn->bus.burst_enter;
    cfg.burst_exit = scn->bus.burst_exit;
    cfg.burst_loss = scn->bus.burst_loss;
    cfg.seed = (uint64_t)scn->bus.seed;
    b = busnet_create(&cfg);
    if (b == NULL) *oom = 1;
    return b;
}

const char *busnet_scenario_kind(const scenario_t *scn)
{
    return scn->bus.kind == SCN_BUS_IDEAL ? "ideal" : scn->bus.kind == SCN_BUS_FD ? "fd" : "classic";
}
