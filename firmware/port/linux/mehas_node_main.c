/* mehas-node - one EHA node controller on Linux: the real core, the node application and the
 * mehas CAN protocol over SocketCAN or python-can's UDP multicast bus (docs/node.md).
 *
 *   mehas-node --bus BUS --node ID [--numeric float|fixed] [--scenario S.toml | --params FILE]
 *              [--lockstep | --realtime] [--store FILE] [--sup-timeout-ms N] [--rt-prio P]
 *              [--mlockall] [--neighbours-via-io] [--quiet]
 *
 * Lockstep (default): every control period is triggered by the emulator's sensor pair on the
 * I/O bus; before a period that needs neighbour states broadcast in the previous one, the node
 * waits for them (lockstep_wait_ms), so HIL reproduces SIL exactly. Real time: periods follow
 * CLOCK_MONOTONIC with absolute clock_nanosleep; the latest sensor sample is used.
 * SIGINT/SIGTERM: valve to 0 V, exit 0.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "mehas_bus.h"
#include "mehas_core_vt.h"
#include "mehas_node.h"
#include "mehas_param_file.h"
#include "node_params.h"
#include "scenario.h"

static volatile sig_atomic_t g_stop;
static void on_signal(int sig) { (void)sig; g_stop = 1; }


typedef struct {
    mehas_bus_t field, io;
    mehas_node_t node;
    int quiet;
    const char *store_path;
    uint32_t tx_errors;
    uint32_t field_tx;      /* frames sent on the field bus (bus-load figures) */
    int tx_failed;          /* a field-bus frame was refused since the last bus check */
    uint32_t tx_blocked_periods;
    uint32_t drain_capped;  /* drains that stopped at MEHAS_FIELD_DRAIN_MAX with frames left */
    uint64_t field_rx;      /* field-bus frames read (mehas ones and not) */
    /* --neighbours-via-io (or a scenario with a [bus] table): neighbour STATE/STATE_S frames come
     * only from the emulator's relay on the I/O bus (mehas_proto.h, MEHAS_FN_IO_RELAY); direct
     * ones on the field bus are skipped and lockstep does not wait for them */
    int nbrs_via_io;
    uint32_t relay_next_id;  /* the id IO_RELAY announced for the next I/O frame; 0: none */
    uint64_t relay_rx, field_state_skipped;
} ctx_t;

/* At most this many field-bus frames are handled per drain, as in the target loop
 * (firmware/app/mehas_node_loop.c): a babbling sender cannot starve the control period, whose
 * sensor pair and valve command go first; what is left waits for the next drain. */
#define MEHAS_FIELD_DRAIN_MAX 1024

static void flush(ctx_t *c, mehas_node_out_t *out)
{
    uint8_t i;
    for (i = 0; i < out->n; i++) {
        mehas_bus_t *b = out->bus[i] == MEHAS_NODE_BUS_IO ? &c->io : &c->field;
        int rc = mehas_bus_send_wait(b, &out->f[i]);
        if (rc != 0) {
            c->tx_errors++;
            if (b == &c->field) c->tx_failed = 1;
        } else if (b == &c->field) {
            c->field_tx++;
        }
    }
    out->n = 0;
}

static int store_save(void *user, const mehas_params_t *p, const mehas_node_cfg_t *cfg)
{
    ctx_t *c = (ctx_t *)user;
    char err[512];
    if (c->store_path == NULL) return MEHAS_ERR_STATE;
    if (mehas_param_file_save(c->store_path, p, cfg, err, sizeof err) != 0) {
        fprintf(stderr, "mehas-node %u: SAVE failed: %s\n", c->node.node_id, err);
        return MEHAS_ERR_STATE;
    }
    return MEHAS_OK;
}

static int store_load(void *user, mehas_params_t *p, mehas_node_cfg_t *cfg)
{
    ctx_t *c = (ctx_t *)user;
    char err[512];
    if (c->store_path == NULL) return MEHAS_ERR_STATE;
    if (mehas_param_file_load(c->store_path, p, cfg, err, sizeof err) != 0) {
        fprintf(stderr, "mehas-node %u: RESTORE failed: %s\n", c->node.node_id, err);
        return MEHAS_ERR_STATE;
    }
    return MEHAS_OK;
}

static const char *state_name(uint8_t s)
{
    static const char *const n[] = {"BOOT", "IDLE", "ARMED", "RUNNING", "FAULT"};
    return s < 5 ? n[s] : "?";
}

static const char *fault_name(uint8_t f)
{
    static const char *const n[] = {"none", "supervisor heartbeat lost", "sensor timeout", "e-stop",
                                    "core error", "configure rejected", "I/O timeout", "bus-off",
                                    "transmit queue blocked", "no neighbour left"};
    static char nb[32];
    if ((f & MEHAS_FAULT_NBR_LOST_BASE) != 0u && (f & 0x7Fu) != 0u) {
        snprintf(nb, sizeof nb, "neighbour %u lost", f & 0x7Fu);
        return nb;
    }
    return f < 10 ? n[f] : "?";
}

static void report_state(ctx_t *c, uint8_t *last_state, uint8_t *last_fault)
{
    if (c->node.state != *last_state || c->node.fault != *last_fault) {
        if (c->node.state == MEHAS_NODE_FAULT) {
            /* the period from which on the valve command is 0 (the next one the node is asked for) */
            fprintf(stderr, "mehas-node %u: %s -> FAULT: %s; valve at 0 V from run period %lu\n", c->node.node_id,
                    state_name(*last_state), fault_name(c->node.fault),
                    c->node.stepped ? (unsigned long)c->node.k + 1ul : 0ul);
        } else if (!c->quiet) {
            fprintf(stderr, "mehas-node %u: %s -> %s (run %u)\n", c->node.node_id, state_name(*last_state),
                    state_name(c->node.state), c->node.run_id);
        }
        *last_state = c->node.state;
        *last_fault = c->node.fault;
    }
}

static void drain_field(ctx_t *c, mehas_node_out_t *out, int timeout_ms)
{
    mehas_frame_t f;
    int first = 1;
    uint32_t n;
    for (n = 0; n < MEHAS_FIELD_DRAIN_MAX; n++) {
        int rc = mehas_bus_recv(&c->field, &f, first ? timeout_ms : 0, NULL);
        first = 0;
        if (rc <= 0) return;
        c->field_rx++;
        if (c->nbrs_via_io && (MEHAS_CAN_FN(f.id) == MEHAS_FN_STATE || MEHAS_CAN_FN(f.id) == MEHAS_FN_STATE_S)) {
            c->field_state_skipped++; /* the relay delivers it, through the bus model */
            continue;
        }
        mehas_node_on_field_frame(&c->node, &f, mehas_mono_us(), out);
        if (out->n >= MEHAS_NODE_OUT_MAX - 2) flush(c, out);
    }
    c->drain_capped++;
}

/* Once per control period (and while idle): the field bus's controller state (SocketCAN error
 * frames; a UDP bus is always error-active) and refused transmissions, to the node. */
static void bus_check(ctx_t *c, mehas_node_out_t *out)
{
    c->tx_blocked_periods = c->tx_failed ? c->tx_blocked_periods + 1u : 0u;
    c->tx_failed = 0;
    mehas_node_bus_state(&c->node, c->field.can_state, c->tx_blocked_periods, out);
    flush(c, out);
}

/* Lockstep: wait for neighbour states due at run period k (broadcast at k - 1). */
static void lockstep_wait(ctx_t *c, uint32_t k, uint8_t missing[128], mehas_node_out_t *out)
{
    uint8_t ids[MEHAS_MAX_NEIGHBOURS];
    uint32_t n = mehas_node_neighbours(&c->node, ids), i, div = mehas_node_divider(&c->node);
    uint64_t deadline;
    if (k == 0 || (k - 1u) % div != 0u) return;
    deadline = mehas_mono_us() + (uint64_t)c->node.cfg.lockstep_wait_ms * 1000u;
    for (;;) {
        int all = 1;
        for (i = 0; i < n; i++) {
            if (mehas_node_has_state(&c->node, ids[i], k - 1u)) {
                if (missing[ids[i]]) {
                    fprintf(stderr, "mehas-node %u: neighbour %u is back at period %u\n", c->node.node_id, ids[i], k);
                    missing[ids[i]] = 0;
                }
            } else if (!missing[ids[i]]) {
                all = 0;
            }
        }
        if (all || g_stop) return;
        if (mehas_mono_us() >= deadline) {
            for (i = 0; i < n; i++) {
                if (!missing[ids[i]] && !mehas_node_has_state(&c->node, ids[i], k - 1u)) {
                    fprintf(stderr,
                            "mehas-node %u: neighbour %u sent no state for period %u within %u ms; not waiting for it "
                            "again until it returns\n",
                            c->node.node_id, ids[i], k - 1u, c->node.cfg.lockstep_wait_ms);
                    missing[ids[i]] = 1;
                }
            }
            return;
        }
        drain_field(c, out, 1);
        flush(c, out);
    }
}

/* A period's sensor pair, assembled from this node's IO_SENS_A and IO_SENS_B frames with equal
 * counters (the emulator's sample of one period). */
typedef struct {
    mehas_sensors_t s, pend;     /* the newest complete pair; the pair being assembled */
    int have_a, have_b, have_sample;
    uint8_t ctr_a, ctr_b, sample_ctr;
    uint64_t sample_us;          /* when the newest pair completed */
} sensor_pair_t;

/* Feeds one I/O-bus frame; returns 1 when it completes a pair (then s, sample_ctr and sample_us
 * are that pair's). */
static int sensor_pair_feed(ctx_t *c, sensor_pair_t *p, const mehas_frame_t *f, uint64_t now_us)
{
    const int which = mehas_node_on_io_frame(&c->node, f, &p->pend);
    if (which == 1) { p->have_a = 1; p->ctr_a = mehas_frame_counter(f); }
    if (which == 2) { p->have_b = 1; p->ctr_b = mehas_frame_counter(f); }
    if (!(p->have_a && p->have_b && p->ctr_a == p->ctr_b)) return 0;
    p->have_a = p->have_b = 0;
    p->s = p->pend;
    p->sample_ctr = p->ctr_a;
    p->sample_us = now_us;
    p->have_sample = 1;
    return 1;
}

/* An I/O-bus frame of the relay: IO_RELAY(this node) announces the next frame, a neighbour's
 * STATE/STATE_S, handed to the field-frame path as if it had come from the field bus. Returns 1
 * when the frame was the relay's (consumed), 0 for any other I/O frame. */
static int relay_feed(ctx_t *c, const mehas_frame_t *f, mehas_node_out_t *out)
{
    const uint32_t fn = MEHAS_CAN_FN(f->id);
    if (!c->nbrs_via_io) return 0;
    if (fn == MEHAS_FN_IO_RELAY) {
        c->relay_next_id = (MEHAS_CAN_NODE(f->id) == c->node.node_id && f->dlc == MEHAS_IO_RELAY_DLC)
                               ? (uint32_t)f->data[0] | ((uint32_t)f->data[1] << 8) : 0u;
        return 1;
    }
    if (fn == MEHAS_FN_STATE || fn == MEHAS_FN_STATE_S) {
        if (c->relay_next_id != 0u && f->id == c->relay_next_id) {
            c->relay_rx++;
            mehas_node_on_field_frame(&c->node, f, mehas_mono_us(), out);
        }
        c->relay_next_id = 0u; /* another receiver's, or unannounced: not ours */
        return 1;
    }
    c->relay_next_id = 0u;
    return 0;
}

static int run_lockstep(ctx_t *c)
{
    mehas_node_out_t out = {0};
    sensor_pair_t pair;
    uint8_t last_state = c->node.state, last_fault = c->node.fault;
    uint8_t missing[128] = {0};
    uint32_t k_next = 0, seq_errors = 0;
    struct pollfd pf[2];
    memset(&pair, 0, sizeof pair);
    pf[0].fd = c->field.rx_fd;
    pf[0].events = POLLIN;
    pf[1].fd = c->io.rx_fd;
    pf[1].events = POLLIN;
    mehas_node_poll(&c->node, mehas_mono_us() + 1000000000u, &out); /* first heartbeat now */
    c->node.last_status_us = mehas_mono_us();
    flush(c, &out);
    while (!g_stop) {
        mehas_frame_t f;
        int rc = poll(pf, 2, 10);
        if (rc < 0 && errno != EINTR) {
            perror("mehas-node: poll");
            return 1;
        }
        drain_field(c, &out, 0);
        flush(c, &out);
        while (mehas_bus_recv(&c->io, &f, 0, NULL) > 0) {
            if (relay_feed(c, &f, &out)) {
                flush(c, &out);
                continue;
            }
            if (sensor_pair_feed(c, &pair, &f, mehas_mono_us())) {
                uint8_t prev = c->node.state;
                if (c->node.state == MEHAS_NODE_RUNNING) {
                    if (pair.sample_ctr != (uint8_t)(k_next % MEHAS_COUNTER_MOD)) {
                        seq_errors++;
                        fprintf(stderr, "mehas-node %u: sensor pair counter %u, expected %u (period %u)\n",
                                c->node.node_id, pair.sample_ctr, k_next % MEHAS_COUNTER_MOD, k_next);
                    }
                    if (!c->nbrs_via_io) lockstep_wait(c, k_next, missing, &out);
                }
                (void)mehas_node_period(&c->node, k_next, &pair.s, mehas_mono_us(), pair.sample_ctr, &out);
                flush(c, &out);
                bus_check(c, &out);
                if (prev == MEHAS_NODE_RUNNING) k_next++;
                /* a fast lockstep keeps this loop busy: commands (STOP, ESTOP, parameter
                 * requests), heartbeats and the supervisor timeout must not wait for the I/O
                 * queue to run dry */
                drain_field(c, &out, 0);
                mehas_node_poll(&c->node, mehas_mono_us(), &out);
                flush(c, &out);
            }
        }
        if (c->node.state != MEHAS_NODE_RUNNING) {
            k_next = 0;
            bus_check(c, &out); /* no periods to count by: every poll */
        }
        mehas_node_poll(&c->node, mehas_mono_us(), &out);
        flush(c, &out);
        report_state(c, &last_state, &last_fault);
    }
    if (!c->quiet)
        fprintf(stderr, "mehas-node %u: stopped after %u periods; field tx: %u frames; field rx: %llu frames, %u ok, %u crc, %u repeated, %u lost, %u other, %u drains capped at %u; io rx: %u ok, %u crc; %u sequence errors, %u tx errors\n",
                c->node.node_id, c->node.periods_run, c->field_tx, (unsigned long long)c->field_rx,
                c->node.rx_field.accepted, c->node.rx_field.crc_errors,
                c->node.rx_field.repeated, c->node.rx_field.lost,
                c->node.rx_field.bad_dlc + c->node.rx_field.unknown_id + c->node.rx_field.bad_counter,
                c->drain_capped, MEHAS_FIELD_DRAIN_MAX, c->node.rx_io.accepted, c->node.rx_io.crc_errors, seq_errors,
                c->tx_errors);
    if (!c->quiet && c->nbrs_via_io)
        fprintf(stderr, "mehas-node %u: neighbours via the I/O-bus relay: %llu frames relayed, %llu direct field-bus state frames skipped\n",
                c->node.node_id, (unsigned long long)c->relay_rx, (unsigned long long)c->field_state_skipped);
    return 0;
}

/* The run period a sensor pair belongs to: the emulator sends period k's pair at the start of
 * [t0 + kT, t0 + (k+1)T) with counter k mod 15, so a pair that arrives just after the next
 * boundary still names its own period. */
static uint64_t sample_tick(uint64_t tick_now, uint32_t t0_tick, uint8_t ctr)
{
    if (tick_now > t0_tick && (tick_now - t0_tick) % MEHAS_COUNTER_MOD != ctr &&
        (tick_now - 1u - t0_tick) % MEHAS_COUNTER_MOD == ctr) {
        return tick_now - 1u;
    }
    return tick_now;
}

/* Real time: run period k is [t0 + kT, t0 + (k+1)T) on CLOCK_MONOTONIC. The node sleeps to each
 * period boundary with absolute clock_nanosleep (its control tick), then waits for that period's
 * sensor pair and computes as soon as it is in (as a controller waits for its ADC conversion).
 * If the pair is not in by 90 % of the period (the emulator's deadline for a command), the node
 * computes with the pair it holds, so the core steps once per period whatever the host's timing;
 * that command carries the held pair's counter, and the emulator keeps the previous command. */
#define MEHAS_RT_MAX_CATCHUP 8u /* overrun periods stepped with the held pair; beyond: skipped */

/* Reads the I/O bus (and the relay's neighbour frames on it); returns 1 when a new complete pair
 * came in. */
static int rt_read_io(ctx_t *c, sensor_pair_t *r, uint64_t now_us, mehas_node_out_t *out)
{
    mehas_frame_t f;
    int fresh = 0;
    while (mehas_bus_recv(&c->io, &f, 0, NULL) > 0) {
        if (relay_feed(c, &f, out)) continue;
        fresh |= sensor_pair_feed(c, r, &f, now_us);
    }
    return fresh;
}

static int run_realtime(ctx_t *c)
{
    mehas_node_out_t out = {0};
    sensor_pair_t r;
    int have_last = 0;
    uint8_t last_state = c->node.state, last_fault = c->node.fault;
    uint64_t last_tick = 0, boundary_us, compute_by_us;
    const uint32_t period_us = mehas_node_period_us(&c->node);
    uint32_t skipped = 0, held = 0, late = 0;
    struct pollfd pf[2];
    memset(&r, 0, sizeof r);
    compute_by_us = (9u * (uint64_t)period_us) / 10u;
    pf[0].fd = c->field.rx_fd;
    pf[0].events = POLLIN;
    pf[1].fd = c->io.rx_fd;
    pf[1].events = POLLIN;
    mehas_node_poll(&c->node, mehas_mono_us() + 1000000000u, &out);
    c->node.last_status_us = mehas_mono_us();
    flush(c, &out);
    boundary_us = (mehas_mono_us() / period_us + 1u) * period_us;
    while (!g_stop) {
        const uint64_t tick = boundary_us / period_us, deadline_us = boundary_us + compute_by_us;
        uint64_t now, next_k, t0, t0_us;
        mehas_sleep_until_us(boundary_us, &g_stop);
        now = mehas_mono_us();
        drain_field(c, &out, 0); /* may START a run: read t0 after it */
        flush(c, &out);
        t0 = c->node.t0_tick;
        t0_us = t0 * period_us;
        if (c->node.state == MEHAS_NODE_RUNNING && tick >= t0) {
            int done = 0;
            /* the oldest period of this run not yet computed; earlier overruns are stepped with the
             * held pair, in order, or skipped when too many */
            next_k = (have_last && last_tick >= t0) ? last_tick + 1u : t0;
            if (r.have_sample && r.sample_us >= t0_us) {
                uint32_t n = 0;
                while (next_k < tick && n < MEHAS_RT_MAX_CATCHUP && c->node.state == MEHAS_NODE_RUNNING) {
                    (void)mehas_node_period(&c->node, (uint32_t)(next_k - t0), &r.s, now, r.sample_ctr, &out);
                    last_tick = next_k++;
                    have_last = 1;
                    held++;
                    n++;
                }
            }
            if (next_k < tick) {
                skipped += (uint32_t)(tick - next_k);
            }
            /* this period: its pair, or the held one at the deadline */
            while (!done && !g_stop && c->node.state == MEHAS_NODE_RUNNING) {
                struct timespec ts;
                uint64_t ref_us;
                now = mehas_mono_us();
                if (rt_read_io(c, &r, now, &out)) {
                    if (sample_tick(tick, (uint32_t)t0, r.sample_ctr) == tick) {
                        (void)mehas_node_period(&c->node, (uint32_t)(tick - t0), &r.s, now, r.sample_ctr, &out);
                        done = 1;
                    } else {
                        late++; /* the previous period's pair, after its deadline: kept as the held one */
                    }
                }
                /* the age of the newest sample, counted from the run's start at the earliest:
                 * the first sample of a run may arrive just after the first compute instant */
                ref_us = (r.have_sample && r.sample_us >= t0_us) ? r.sample_us : t0_us;
                if (now > ref_us && now - ref_us > (uint64_t)c->node.cfg.sensor_timeout_ms * 1000u) {
                    mehas_node_fault(&c->node, MEHAS_FAULT_SENSOR_TIMEOUT, &out);
                    break;
                }
                if (!done && now >= deadline_us) {
                    if (r.have_sample && r.sample_us >= t0_us) {
                        (void)mehas_node_period(&c->node, (uint32_t)(tick - t0), &r.s, now, r.sample_ctr, &out);
                        held++;
                    } else {
                        skipped++; /* nothing of this run to compute with yet */
                    }
                    done = 1;
                }
                if (done) {
                    last_tick = tick;
                    have_last = 1;
                    break;
                }
                /* the field bus too: neighbour states, commands (STOP, ESTOP) while waiting */
                ts.tv_sec = (time_t)((deadline_us - now) / 1000000u);
                ts.tv_nsec = (long)(((deadline_us - now) % 1000000u) * 1000u);
                if (ppoll(pf, 2, &ts, NULL) < 0 && errno != EINTR) {
                    perror("mehas-node: ppoll");
                    return 1;
                }
                drain_field(c, &out, 0);
                flush(c, &out);
            }
        } else if (rt_read_io(c, &r, now, &out)) {
            (void)mehas_node_period(&c->node, 0, &r.s, now, r.sample_ctr, &out); /* 0 V answer */
        }
        flush(c, &out);
        mehas_node_poll(&c->node, now, &out);
        flush(c, &out);
        bus_check(c, &out);
        report_state(c, &last_state, &last_fault);
        boundary_us += period_us;
        now = mehas_mono_us();
        if (now >= boundary_us + period_us) { /* overran past the next boundary: resume at the present */
            boundary_us = (now / period_us) * period_us;
        }
    }
    if (!c->quiet)
        fprintf(stderr,
                "mehas-node %u: stopped after %u periods; %u computed with the held sample (none in by 90 %% of "
                "the period), %u samples came after that, %u periods skipped, %u tx errors\n",
                c->node.node_id, c->node.periods_run, held, late, skipped, c->tx_errors);
    if (!c->quiet && c->nbrs_via_io)
        fprintf(stderr, "mehas-node %u: neighbours via the I/O-bus relay: %llu frames relayed, %llu direct field-bus state frames skipped\n",
                c->node.node_id, (unsigned long long)c->relay_rx, (unsigned long long)c->field_state_skipped);
    return 0;
}

static const char *const usage =
    "usage: mehas-node --bus BUS --node ID [--numeric float|fixed] [--scenario S.toml | --params FILE]\n"
    "                  [--lockstep | --realtime] [--store FILE] [--sup-timeout-ms N] [--rt-prio P] [--mlockall] [--quiet]\n"
    "  BUS: socketcan:IFACE[,io=IFACE] | udp[:GROUP[:PORT]][,io=GROUP:PORT]   (docs/node.md)\n"
    "  --scenario    preload this node's parameters from a scenario (as if flashed and configured)\n"
    "  --params      preload from a parameter file (also the SAVE/RESTORE store unless --store)\n"
    "  --lockstep    periods driven by the emulator's sensor frames (default)\n"
    "  --realtime    periods from CLOCK_MONOTONIC, absolute clock_nanosleep\n"
    "  --rt-prio P   SCHED_FIFO priority P (needs CAP_SYS_NICE); --mlockall locks memory\n"
    "  --neighbours-via-io  neighbour states only from the emulator's bus relay on the I/O bus\n"
    "                (implied by a scenario with a [bus] table; docs/bus.md)\n";

int main(int argc, char **argv)
{
    const char *bus_spec = NULL, *numeric = "float", *scn_path = NULL, *params_path = NULL;
    int node_id = -1, realtime = 0, rt_prio = 0, lock_mem = 0, via_io = 0, a;
    long sup_timeout = -1;
    static ctx_t c;
    static unsigned char ctl_mem[8192];
    mehas_bus_addr_t fa, ia;
    mehas_params_t params;
    mehas_node_cfg_t cfg;
    const mehas_core_vt_t *core;
    char err[600];
    struct sigaction sa;

    memset(&c, 0, sizeof c);
    for (a = 1; a < argc; a++) {
        const char *s = argv[a];
        int more = a + 1 < argc;
        if (!strcmp(s, "-h") || !strcmp(s, "--help")) { fputs(usage, stdout); return 0; }
        else if (!strcmp(s, "--bus") && more) bus_spec = argv[++a];
        else if (!strcmp(s, "--node") && more) { char *e; long v = strtol(argv[++a], &e, 10); node_id = (*e || v < 1 || v > 127) ? -2 : (int)v; }
        else if (!strcmp(s, "--numeric") && more) numeric = argv[++a];
        else if (!strcmp(s, "--scenario") && more) scn_path = argv[++a];
        else if (!strcmp(s, "--params") && more) params_path = argv[++a];
        else if (!strcmp(s, "--store") && more) c.store_path = argv[++a];
        else if (!strcmp(s, "--lockstep")) realtime = 0;
        else if (!strcmp(s, "--realtime")) realtime = 1;
        else if (!strcmp(s, "--sup-timeout-ms") && more) { char *e; sup_timeout = strtol(argv[++a], &e, 10); if (*e || sup_timeout < 0 || sup_timeout > 60000) { fprintf(stderr, "mehas-node: --sup-timeout-ms: an integer 0..60000\n"); return 2; } }
        else if (!strcmp(s, "--rt-prio") && more) { char *e; long v = strtol(argv[++a], &e, 10); if (*e || v < 1 || v > 99) { fprintf(stderr, "mehas-node: --rt-prio: an integer 1..99\n"); return 2; } rt_prio = (int)v; }
        else if (!strcmp(s, "--mlockall")) lock_mem = 1;
        else if (!strcmp(s, "--neighbours-via-io")) via_io = 1;
        else if (!strcmp(s, "--quiet")) c.quiet = 1;
        else { fprintf(stderr, "mehas-node: %s: unknown option or missing value (see --help)\n", s); return 2; }
    }
    if (bus_spec == NULL || node_id == -1) { fputs(usage, stderr); return 2; }
    if (node_id < 0) { fprintf(stderr, "mehas-node: --node: an integer 1..127\n"); return 2; }
    if (scn_path && params_path) { fprintf(stderr, "mehas-node: --scenario and --params: give one of them\n"); return 2; }
    core = mehas_core_by_name(numeric);
    if (core == NULL) { fprintf(stderr, "mehas-node: --numeric: '%s' is not a numeric build (float | fixed)\n", numeric); return 2; }
    if (mehas_bus_parse(bus_spec, &fa, &ia, err, sizeof err) != 0) { fprintf(stderr, "mehas-node: --bus: %s\n", err); return 2; }

    mehas_params_default(&params);
    mehas_node_cfg_default(&cfg);
    if (scn_path != NULL) {
        static scenario_t scn;
        char e2[512];
        if (scenario_load(scn_path, &scn, err, sizeof err) != 0) { fprintf(stderr, "mehas-node: %s\n", err); return 2; }
        if ((size_t)node_id > scn.n_nodes) { fprintf(stderr, "mehas-node: --node %d: the scenario has %zu nodes\n", node_id, scn.n_nodes); return 2; }
        if (scenario_node_params(&scn, (size_t)node_id - 1u, &params, e2, sizeof e2) != 0) { fprintf(stderr, "mehas-node: %s: %s\n", scn_path, e2); return 2; }
        cfg.on_nbr_loss = scn.on_neighbour_loss == SCN_NBR_LOSS_CONTINUE ? MEHAS_NBR_LOSS_CONTINUE : MEHAS_NBR_LOSS_FAULT;
        if (scn.bus.kind != SCN_BUS_ABSENT) via_io = 1; /* the emulator is the bus: docs/bus.md */
    } else if (params_path != NULL) {
        if (mehas_param_file_load(params_path, &params, &cfg, err, sizeof err) != 0) { fprintf(stderr, "mehas-node: %s\n", err); return 2; }
        if (c.store_path == NULL) c.store_path = params_path;
    }
    if (sup_timeout >= 0) cfg.sup_timeout_ms = (uint32_t)sup_timeout;
    c.nbrs_via_io = via_io;

    if (rt_prio > 0) mehas_sched_fifo("mehas-node", rt_prio);
    if (lock_mem) mehas_lock_memory("mehas-node");

    if (mehas_bus_open(&c.field, &fa, NULL, 0, err, sizeof err) != 0) { fprintf(stderr, "mehas-node: field bus: %s\n", err); return 1; }
    {
        /* the I/O bus carries only our own sensor frames for this node; with the relay, every
         * IO_RELAY announcement and relayed state frame too (a frame follows its announcement,
         * whoever it is for: the pairing needs both) */
        mehas_bus_filter_t fl[5];
        fl[0].id = MEHAS_CAN_ID(MEHAS_FN_IO_SENS_A, node_id); fl[0].mask = 0x7FFu;
        fl[1].id = MEHAS_CAN_ID(MEHAS_FN_IO_SENS_B, node_id); fl[1].mask = 0x7FFu;
        fl[2] = mehas_bus_filter_fn(MEHAS_FN_IO_RELAY);
        fl[3] = mehas_bus_filter_fn(MEHAS_FN_STATE);
        fl[4] = mehas_bus_filter_fn(MEHAS_FN_STATE_S);
        if (mehas_bus_open(&c.io, &ia, fl, via_io ? 5u : 2u, err, sizeof err) != 0) { fprintf(stderr, "mehas-node: I/O bus: %s\n", err); return 1; }
    }
    if (mehas_node_init(&c.node, core, ctl_mem, (uint8_t)node_id, &params, &cfg, mehas_mono_us()) != MEHAS_OK || core->ctl_size > sizeof ctl_mem) {
        fprintf(stderr, "mehas-node: init failed\n");
        return 1;
    }
    /* the parameter file is this port's storage: a set loaded from it is the stored one */
    c.node.nv_status = (uint8_t)(params_path != NULL ? MEHAS_NV_STORED : MEHAS_NV_NO_STORE);
    c.node.storage.save = store_save;
    c.node.storage.load = store_load;
    c.node.storage.user = &c;

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    if (!c.quiet) {
        char fb[96], ib[96];
        mehas_bus_format(&fa, fb, sizeof fb);
        mehas_bus_format(&ia, ib, sizeof ib);
        fprintf(stderr, "mehas-node %d: %s core, %s mode, field %s, I/O %s%s\n", node_id, core->name,
                realtime ? "real-time" : "lockstep", fb, ib, cfg.sup_timeout_ms ? ", supervisor heartbeat required in ARMED/RUNNING" : ", NO supervisor heartbeat required");
    }
    a = realtime ? run_realtime(&c) : run_lockstep(&c);
    mehas_bus_close(&c.field);
    mehas_bus_close(&c.io);
    return a;
}
