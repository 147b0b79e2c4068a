/* bus_scn.h - the field bus (bus_net.h) for a scenario's [bus] table: one configuration for the
 * SIL runner (sim/sil/sil_run.c) and the emulator's relay (sim/emulator/mehas_emu.c), so both
 * build the same model and draw the same PRNG sequence (docs/bus.md). Host-side C99. */
#ifndef BUS_SCN_H
#define BUS_SCN_H

#include "bus_net.h"
#include "scenario.h"

/* The bus for scn's [bus] table: NULL without one (*oom = 0) or when out of memory (*oom = 1).
 * Node STATUS heartbeats (10 Hz) and the supervisor's (20 Hz) are its background traffic. */
busnet_t *busnet_from_scenario(const scenario_t *scn, int *oom);

/* "ideal", "classic" or "fd": the kind's name in the bus report. */
const char *busnet_scenario_kind(const scenario_t *scn);

#endif
