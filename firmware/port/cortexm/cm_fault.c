/* cm_fault.c - what every fault vector does: the valve to its safe state first, then a
 * STATUS frame saying FAULT on the field bus, then (test build) a semihosting exit with
 * CM_EXIT_HARDFAULT, or (product image) the same STATUS every 100 ms until a reset. The
 * exception runs at HardFault priority, so SysTick cannot tick: the 100 ms are counted with
 * the SysTick COUNTFLAG (one per millisecond), polled. */
#include "cm_sys.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)

static uint8_t fault_node_id = 1u;
static void (*fault_valve_safe)(void);

void cm_fault_setup(uint8_t node_id, void (*valve_safe)(void))
{
    fault_node_id = node_id;
    fault_valve_safe = valve_safe;
}

static void send_fault_status(uint8_t *ctr)
{
    mehas_frame_t f;
    mehas_status_wire_t s;
    s.state = MEHAS_NODE_FAULT;
    /* today's protocol has no code for a CPU fault: it is reported as a core error */
    s.fault = MEHAS_FAULT_CORE;
    s.numeric_fixed = 0u;
#if defined(MEHAS_NUMERIC_FIXED)
    s.numeric_fixed = 1u;
#endif
    s.n_active = 0u;
    s.n_stale = 0u;
    s.crc_errors = 0u;
    s.counter_errors = 0u;
    s.other_drops = 0u;
    s.run_id_lsb = 0u;
    mehas_pack_status(&f, fault_node_id, mehas_counter_next(ctr), &s);
    (void)cm_line_send(&f);
}

void cm_fault_report(const char *what)
{
    uint8_t ctr = 0u;
    uint32_t ms;
    if (fault_valve_safe != 0) fault_valve_safe();
    cm_in_fault = 1u;
    send_fault_status(&ctr);
    cm_semi_puts("mehas: ");
    cm_semi_puts(what);
    cm_semi_puts(cm_port_valve_is_safe() ? ": valve safe (0 V), FAULT reported\n" : ": valve NOT safe, FAULT reported\n");
#if defined(MEHAS_TEST_BUILD)
    cm_semi_exit(CM_EXIT_HARDFAULT);
#endif
    for (;;) {
        for (ms = 0u; ms < 100u;) {
            if (SYST_CSR & (1u << 16)) ms++;
        }
        send_fault_status(&ctr);
    }
}
