/* cm_main.c - the node image's main for the Cortex-M boards.
 *
 * Boot: the node id from the strap word, then mehas_node_loop_init (port, valve safe, NV
 * record or defaults, node application). Then one of:
 *   - lockstep (the PIL bench, the default): every control period is triggered by this node's
 *     sensor pair (IO_SENS_A/B with equal counters) from the plant emulator, as the Linux node
 *     does (docs/node.md); before a period that uses neighbour states the node waits for them
 *     (lockstep_wait_ms). The command goes back as IO_VALVE. So a PIL run equals SIL.
 *   - real time (strap flag CM_STRAP_REALTIME): mehas_node_loop_period() on the SysTick clock,
 *     what a board with a real ADC, DAC and CAN controller runs.
 *   - self-test (strap flag CM_STRAP_SELFTEST, test builds): a banner and 20 real-time periods
 *     over semihosting, then exit 0 (the boot smoke test).
 */
#include "cm_board.h"
#include "cm_sys.h"
#include "mehas_node_loop.h"
#include "port.h"

#define CM_STRAP_SELFTEST (1u << 8)
#define CM_STRAP_REALTIME (1u << 9)

extern volatile uint32_t __cm_strap; /* linker script: outside .data/.bss, never cleared */

static mehas_ctl_t ctl;
static mehas_node_loop_t loop;
static mehas_node_out_t out;
static uint32_t tx_errors;

static uint32_t strap_word(void)
{
    const uint32_t w = __cm_strap;
    return (w >> 16) == CM_STRAP_MAGIC ? w : 0u;
}

uint8_t cm_strap_node_id(void)
{
    const uint32_t id = strap_word() & 0x7Fu;
    return (uint8_t)id;
}

/* Decimal text of v into buf (at least 11 bytes). */
static const char *u32_text(uint32_t v, char *buf)
{
    char *p = buf + 10;
    *p = '\0';
    do {
        *--p = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u && p > buf);
    return p;
}

static void flush(void)
{
    uint8_t i;
    for (i = 0; i < out.n; i++) {
        const int rc = out.bus[i] == MEHAS_NODE_BUS_IO ? cm_line_send(&out.f[i])
                                                       : mehas_port_can_send(MEHAS_PORT_BUS_FIELD, &out.f[i]);
        if (rc != MEHAS_OK) tx_errors++;
    }
    out.n = 0;
}

static void drain_field(void)
{
    mehas_frame_t f;
    uint32_t i;
    for (i = 0; i < 256u && mehas_port_can_recv(MEHAS_PORT_BUS_FIELD, &f) == 1; i++) {
        mehas_node_on_field_frame(&loop.node, &f, mehas_port_time_us(), &out);
        if (out.n >= MEHAS_NODE_OUT_MAX - 2u) flush();
    }
    flush();
}

/* Lockstep: wait for the neighbour states due at run period k (broadcast at k - 1). A
 * neighbour that misses the wait is not waited for again until it is back (as mehas-node). */
static void lockstep_wait(uint32_t k, uint8_t missing[128])
{
    uint8_t ids[MEHAS_MAX_NEIGHBOURS];
    mehas_node_t *n = &loop.node;
    const uint32_t nn = mehas_node_neighbours(n, ids), div = mehas_node_divider(n);
    uint64_t deadline;
    uint32_t i;
    if (k == 0u || (k - 1u) % div != 0u) return;
    deadline = mehas_port_time_us() + (uint64_t)n->cfg.lockstep_wait_ms * 1000u;
    for (;;) {
        int all = 1;
        for (i = 0; i < nn; i++) {
            if (mehas_node_has_state(n, ids[i], k - 1u)) {
                missing[ids[i]] = 0u;
            } else if (!missing[ids[i]]) {
                all = 0;
            }
        }
        if (all) return;
        if (mehas_port_time_us() >= deadline) {
            for (i = 0; i < nn; i++)
                if (!mehas_node_has_state(n, ids[i], k - 1u)) missing[ids[i]] = 1u;
            return;
        }
        drain_field();
        cm_line_idle();
    }
}

static void run_lockstep(void)
{
    mehas_node_t *n = &loop.node;
    static uint8_t missing[128];
    mehas_sensors_t pend, s;
    mehas_frame_t f;
    uint8_t have_a = 0u, have_b = 0u, ctr_a = 0u, ctr_b = 0u;
    uint32_t k_next = 0u;
    int32_t u;
    pend.x1_m_q24 = pend.x2_m_s_q24 = pend.x3_N_q11 = 0;
    mehas_node_poll(n, mehas_port_time_us() + 1000000000u, &out); /* the first heartbeat now */
    n->last_status_us = mehas_port_time_us();
    flush();
    for (;;) {
        drain_field();
        while (cm_line_recv(CM_BUS_IO, &f) == 1) {
            const int which = mehas_node_on_io_frame(n, &f, &pend);
            uint8_t prev;
            if (which == 1) { have_a = 1u; ctr_a = mehas_frame_counter(&f); }
            if (which == 2) { have_b = 1u; ctr_b = mehas_frame_counter(&f); }
            if (!(have_a && have_b && ctr_a == ctr_b)) continue;
            have_a = have_b = 0u;
            s = pend;
            prev = n->state;
            if (n->state == MEHAS_NODE_RUNNING) lockstep_wait(k_next, missing);
            u = mehas_node_period(n, k_next, &s, mehas_port_time_us(), ctr_a, &out);
            if (n->state == MEHAS_NODE_FAULT) mehas_port_valve_safe();
            else (void)mehas_port_write_valve(u);
            flush();
            if (prev == MEHAS_NODE_RUNNING) k_next++;
            drain_field();
            mehas_node_poll(n, mehas_port_time_us(), &out);
            flush();
        }
        if (n->state != MEHAS_NODE_RUNNING) k_next = 0u;
        mehas_node_poll(n, mehas_port_time_us(), &out);
        if (n->state == MEHAS_NODE_FAULT) mehas_port_valve_safe();
        flush();
        cm_line_idle();
    }
}

static void self_test(void)
{
    char b[11];
    uint32_t i;
    uint64_t t0;
    cm_semi_puts("mehas: ");
    cm_semi_puts(cm_board_name);
    cm_semi_puts(" node ");
    cm_semi_puts(u32_text(loop.node.node_id, b));
    cm_semi_puts(", ");
    cm_semi_puts(MEHAS_VT_NAME.name);
    cm_semi_puts(" core, period ");
    cm_semi_puts(u32_text(mehas_node_period_us(&loop.node), b));
    cm_semi_puts(" us\n");
    t0 = mehas_port_time_us();
    for (i = 0; i < 20u; i++) mehas_node_loop_period(&loop);
    cm_semi_puts("mehas: 20 real-time periods in ");
    cm_semi_puts(u32_text((uint32_t)(mehas_port_time_us() - t0), b));
    cm_semi_puts(" us of SysTick time, state IDLE: ");
    cm_semi_puts(loop.node.state == MEHAS_NODE_IDLE ? "yes\n" : "no\n");
    cm_semi_exit(loop.node.state == MEHAS_NODE_IDLE && mehas_port_time_us() > t0 ? 0u : 1u);
}

int main(void)
{
    const uint32_t strap = strap_word();
    uint8_t id = cm_strap_node_id();
    if (id == 0u) id = 1u; /* no strap: node 1 */
    cm_fault_setup(id, mehas_port_valve_safe);
    if (mehas_node_loop_init(&loop, &MEHAS_VT_NAME, &ctl, id, 0, 0) != MEHAS_OK) cm_fault_report("node init failed");
#if defined(MEHAS_TEST_BUILD)
    if (strap & CM_STRAP_SELFTEST) self_test();
#else
    (void)self_test;
#endif
    if (strap & CM_STRAP_REALTIME) {
        for (;;) mehas_node_loop_period(&loop);
    }
    run_lockstep();
    return 0;
}
