/* bench_port.c - the target bench's port (port.h) and entry points, linked into the Cortex-M
 * bench images in place of the blank port (mk/bench-target.mk). Everything else in the image is
 * the shipped code (core, protocol, node application, node loop) with the flags of `make cross`.
 *
 * The host (tools/bench/target_bench.py) runs the image in an instruction-counting emulator. It
 * writes one period's inputs into `bench_io` (recorded from a SIL run) and calls an entry point;
 * each entry point returns to the host. The host counts the instructions executed inside
 * mehas_ctl_step (bench_ctl_step) and inside mehas_node_loop_period (bench_loop_period).
 * Packing the period's received frames (bench_loop_prepare) is the work of the sender and of the
 * CAN controller, so it happens outside the measured call. */
#include "mehas_node_loop.h"
#include "port.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

#define BENCH_MAX_MSGS 32u
#define BENCH_MAX_FRAMES 80u

typedef struct {
    mehas_params_t params;     /* in: the node's parameter set */
    uint32_t node_id;          /* in */
    uint32_t tick;             /* in: step tick (bench_ctl_step) */
    mehas_sensors_t sens;      /* in: this period's sensor samples */
    uint32_t n_msgs;           /* in: neighbour messages delivered before this period */
    mehas_state_msg_t msgs[BENCH_MAX_MSGS];
    uint32_t run_cmd;          /* in (loop): 0 none, else MEHAS_CMD_ARM / MEHAS_CMD_START */
    uint32_t run_t0_tick;      /* in (loop): START's t0 */
    uint32_t paper_observer;   /* in (loop): the sender adds STATE_S frames */
    uint32_t divider;          /* in (loop): consensus divider (frame counter = tick / divider) */
    int32_t rc;                /* out */
    mehas_output_t out;        /* out: bench_ctl_step */
    mehas_state_msg_t st;      /* out: bench_ctl_step */
    int32_t u_V_q24;           /* out (loop): the command written to the DAC */
    uint32_t node_state;       /* out (loop) */
    uint32_t frames_sent;      /* out (loop) */
} bench_io_t;

bench_io_t bench_io;

static mehas_ctl_t ctl;
static mehas_node_loop_t loop;
static uint64_t now_us;
static mehas_frame_t rxq[BENCH_MAX_FRAMES];
static uint32_t rx_head, rx_tail;
static uint8_t run_ctr;

/* ---- port.h ---------------------------------------------------------------------------------- */
int mehas_port_init(void) { return MEHAS_OK; }
uint64_t mehas_port_time_us(void) { return now_us; }
int mehas_port_wait_until_us(uint64_t t_us)
{
    if (t_us > now_us) now_us = t_us; /* the host's clock: the wait is instant */
    return MEHAS_OK;
}
int mehas_port_read_sensors(mehas_sensors_t *out)
{
    *out = bench_io.sens;
    return MEHAS_OK;
}
int mehas_port_write_valve(int32_t u_V_q24)
{
    bench_io.u_V_q24 = u_V_q24;
    return MEHAS_OK;
}
void mehas_port_valve_safe(void) { bench_io.u_V_q24 = 0; }
int mehas_port_can_send(uint8_t bus, const mehas_frame_t *frame)
{
    (void)bus;
    (void)frame;
    bench_io.frames_sent++;
    return MEHAS_OK;
}
int mehas_port_can_recv(uint8_t bus, mehas_frame_t *frame)
{
    (void)bus;
    if (rx_tail == rx_head) return 0;
    *frame = rxq[rx_tail++];
    return 1;
}
uint8_t mehas_port_can_state(uint8_t bus)
{
    (void)bus;
    return MEHAS_BUS_STATE_ACTIVE;
}
/* no storage on the bench: every slot reads as erased flash, so the node starts from defaults */
int mehas_port_nv_write(uint8_t slot, const uint8_t *data, uint32_t len)
{
    (void)slot;
    (void)data;
    (void)len;
    return MEHAS_OK;
}
int mehas_port_nv_read(uint8_t slot, uint8_t *data, uint32_t len)
{
    uint32_t i;
    (void)slot;
    for (i = 0; i < len; i++) data[i] = 0xFFu;
    return MEHAS_OK;
}

/* ---- entry points (called by the host; kept by -Wl,-u in mk/bench-target.mk) -------------- */
void bench_ctl_setup(void);
void bench_ctl_feed(void);
void bench_ctl_step(void);
void bench_loop_setup(void);
void bench_loop_prepare(void);
void bench_loop_period(void);

void bench_ctl_setup(void)
{
    bench_io.rc = mehas_ctl_init(&ctl);
    if (bench_io.rc == MEHAS_OK) bench_io.rc = mehas_ctl_configure(&ctl, &bench_io.params);
    if (bench_io.rc == MEHAS_OK) bench_io.rc = mehas_ctl_reset(&ctl);
}

void bench_ctl_feed(void)
{
    uint32_t i;
    bench_io.rc = MEHAS_OK;
    for (i = 0; i < bench_io.n_msgs && i < BENCH_MAX_MSGS; i++) {
        int rc = mehas_ctl_nbr_update(&ctl, &bench_io.msgs[i]);
        if (rc != MEHAS_OK) bench_io.rc = rc;
    }
}

void bench_ctl_step(void)
{
    bench_io.rc = mehas_ctl_step(&ctl, bench_io.tick, &bench_io.sens, &bench_io.out, &bench_io.st);
}

void bench_loop_setup(void)
{
    now_us = 0u;
    rx_head = rx_tail = 0u;
    bench_io.rc = mehas_node_loop_init(&loop, &MEHAS_VT_NAME, &ctl, (uint8_t)bench_io.node_id, &bench_io.params, 0);
}

/* The frames the node finds in its CAN receive queue this period, as its neighbours and the
 * supervisor sent them. */
void bench_loop_prepare(void)
{
    uint32_t i;
    rx_head = rx_tail = 0u;
    bench_io.frames_sent = 0u;
    if (bench_io.run_cmd != 0u) {
        mehas_run_cmd_wire_t c;
        c.cmd = (uint8_t)bench_io.run_cmd;
        c.run_id = 7u;
        c.t0_tick = bench_io.run_t0_tick;
        mehas_pack_run_cmd(&rxq[rx_head++], 0u, mehas_counter_next(&run_ctr), &c);
    }
    for (i = 0; i < bench_io.n_msgs && i < BENCH_MAX_MSGS && rx_head + 2u <= BENCH_MAX_FRAMES; i++) {
        const mehas_state_msg_t *m = &bench_io.msgs[i];
        const mehas_state_wire_t w = mehas_state_wire_of(m, 0, 0u);
        uint8_t ctr = (uint8_t)((m->tick / bench_io.divider) % MEHAS_COUNTER_MOD);
        if (bench_io.paper_observer != 0u) mehas_pack_state_s(&rxq[rx_head++], m->node_id, ctr, &w);
        mehas_pack_state(&rxq[rx_head++], m->node_id, ctr, &w);
    }
}

void bench_loop_period(void)
{
    mehas_node_loop_period(&loop);
    bench_io.node_state = (uint32_t)loop.node.state;
}

int main(void)
{
    /* The host calls the entry points; a reset ends here. */
    for (;;) {
    }
}
