/* mehas_node_loop.h - the node's main loop on a target port (port.h): what an MCU runs.
 *
 * Each call to mehas_node_loop_period() is one control period:
 *   1. wait for the period boundary (absolute), read the time;
 *   2. hand every received field-bus frame to the node application (commands, parameters,
 *      neighbour states);
 *   3. sample the sensors (ADC) and run the period: the core steps when RUNNING, the valve
 *      command goes to the DAC (0 V otherwise; the safe state in FAULT);
 *   4. heartbeats and the supervisor timeout, then send what the application queued;
 *   5. the bus state (port: bus-off, transmit failures) to the application.
 * An overrun (the boundary already passed by a whole period) resumes at the present period and
 * is counted. Portable C99: no OS, no malloc, no floating-point code.
 */
#ifndef MEHAS_NODE_LOOP_H
#define MEHAS_NODE_LOOP_H
#include <stdint.h>
#include "mehas_node.h"

typedef struct {
    mehas_node_t node;
    uint64_t boundary_us;   /* the next period boundary */
    uint32_t overruns;      /* periods skipped because the loop was late */
    uint32_t tx_errors;     /* frames the port refused */
    uint32_t tx_blocked_periods; /* periods in a row with a refused frame (0: the last sent all) */
    uint8_t tx_failed;      /* a frame was refused in this period */
    uint32_t sensor_errors; /* failed sensor reads (each faults the node) */
    int32_t last_u_V_q24;   /* the command written in the last period */
    uint64_t tick;          /* boundary_us / tick_period_us, kept by counting (no division a period) */
    uint32_t tick_period_us; /* the period tick counts in */
} mehas_node_loop_t;

/* Inits the port and the node. The parameter set comes from non-volatile storage when a valid
 * record is there, else from `params` (NULL: defaults). ctl_mem: core->ctl_size bytes. */
int mehas_node_loop_init(mehas_node_loop_t *L, const mehas_core_vt_t *core, void *ctl_mem, uint8_t node_id,
                         const mehas_params_t *params, const mehas_node_cfg_t *cfg);

/* One control period (see above). */
void mehas_node_loop_period(mehas_node_loop_t *L);

#endif
