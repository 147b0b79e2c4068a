/* mehas-emu - the plant emulator: the real plant model (sim/plant) on the same CAN protocol as a
 * real bench. It sends each node's sensor samples on the I/O bus, receives the valve commands,
 * integrates, and publishes the truth over LCM (docs/emulator.md).
 *
 *   mehas-emu --bus BUS --scenario S.toml (--lockstep | --realtime) [--csv OUT.csv]
 *             [--lcm URL|none] [--lcm-every N] [--wait-start] [--run-id N] [--node-timeout-ms MS]
 *             [--start-timeout-s S] [--duration-s S] [--rt-prio P] [--bus-report F.json] [--quiet]
 *
 * Without --wait-start the emulator starts the run itself once every node of the scenario has
 * sent a heartbeat (ARM, then START at period 0); with it, it waits until a supervisor has
 * started every node. Start order of the processes does not matter.
 * Exit: 0 ok, 1 run-time failure (no heartbeat, a node refused to arm), 2 bad input.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

#include <lcm/eventlog.h>
#include <lcm/lcm.h>
#include "mehas_io_sample_t.h"
#include "mehas_truth_t.h"

#include "eha_plant.h"
#include "bus_scn.h"
#include "eha_sensors.h"
#include "mehas_bus.h"
#include "mehas_proto.h"
#include "scenario.h"

static volatile sig_atomic_t g_stop;
static void on_signal(int sig) { (void)sig; g_stop = 1; }


static int64_t wall_us(void)
{
    struct timeval tv;
    gettimeofday(&tv, NULL);
    return (int64_t)tv.tv_sec * 1000000 + tv.tv_usec;
}

#define MAXN SCN_MAX_NODES

typedef struct {
    scenario_t scn;
    eha_plant_t plant;
    mehas_bus_t field, io;
    int quiet;
    /* node bookkeeping, index i = node id - 1 */
    uint8_t state[MAXN], fault[MAXN], seen[MAXN], dead[MAXN];
    mehas_rx_track_t trk_status[MAXN], trk_valve[MAXN];
    mehas_rx_stats_t rx_field, rx_io;
    uint8_t ctr_run, ctr_sens_a[MAXN], ctr_sens_b[MAXN];
    uint16_t run_id;
    uint32_t t0_tick;
    int start_seen;
    /* sensor model (sim/plant/eha_sensors.h, shared with SIL) */
    eha_sensors_t sens;
    uint32_t tx_errors, dropped_nodes;
    int follow_stop;        /* --wait-start: a STOP from the supervisor ends the run */
    int supervise;          /* without --wait-start the emulator is the run's supervisor: heartbeats */
    int serving;            /* --serve, waiting for the next START: a node's FAULT (e-stop, ...) is the
                             * supervisor's business, and a reset node can start again */
    uint16_t session_id;    /* its supervisor session (random per process, never 0) */
    uint8_t ctr_hb;
    uint64_t last_hb_us;
    uint32_t hb_sent;
    uint64_t hb_max_gap_us; /* the longest gap between two heartbeats (a stalled loop shows here) */
    double meas[MAXN][3];   /* the sensor samples sent this period (after the sensor model) */
    /* [bus] table (lockstep): the emulator is the field bus between the nodes (docs/bus.md, "The
     * bus on the bench"): the SIL bus model, fed with the nodes' STATE/STATE_S frames, relayed to
     * each receiver on the I/O bus */
    busnet_t *bus;
    uint8_t state_silent[MAXN]; /* sent no state for a broadcast period in time: not waited for */
    uint64_t relayed;            /* field frames relayed to a receiver */
    uint32_t states_missed;      /* broadcast periods without a node's state (dropped for silence) */
} emu_t;

static int any_running(emu_t *e)
{
    size_t i;
    for (i = 0; i < e->scn.n_nodes; i++)
        if (e->state[i] == MEHAS_NODE_RUNNING && !e->dead[i]) return 1;
    return 0;
}

static int32_t q(double v, int qf)
{
    double s = ldexp(v, qf);
    if (!(s == s)) return 0;
    if (s >= 2147483647.0) return INT32_MAX;
    if (s <= -2147483648.0) return INT32_MIN;
    return (int32_t)lround(s);
}

static void send(emu_t *e, mehas_bus_t *b, const mehas_frame_t *f)
{
    if (mehas_bus_send_wait(b, f) != 0) e->tx_errors++;
}

/* Field bus: node heartbeats and run commands (to learn a supervisor's START). */
static void handle_field(emu_t *e, const mehas_frame_t *f)
{
    uint32_t fn = MEHAS_CAN_FN(f->id), node = MEHAS_CAN_NODE(f->id);
    if (fn == MEHAS_FN_STATUS && node >= 1 && node <= e->scn.n_nodes) {
        mehas_status_wire_t s;
        if (mehas_e2e_check(f, &e->trk_status[node - 1], &e->rx_field) != MEHAS_RX_OK) return;
        mehas_unpack_status(f, &s);
        e->state[node - 1] = s.state;
        e->fault[node - 1] = s.fault;
        e->seen[node - 1] = 1;
    } else if (fn == MEHAS_FN_RUN_CMD) {
        mehas_run_cmd_wire_t c;
        if (mehas_e2e_check(f, NULL, &e->rx_field) != MEHAS_RX_OK) return;
        mehas_unpack_run_cmd(f, &c);
        if (c.cmd == MEHAS_CMD_START) {
            e->run_id = c.run_id;
            e->t0_tick = c.t0_tick;
            e->start_seen = 1;
        }
    }
}

static void drain_field(emu_t *e, int timeout_ms)
{
    mehas_frame_t f;
    int first = 1;
    while (mehas_bus_recv(&e->field, &f, first ? timeout_ms : 0, NULL) > 0) {
        first = 0;
        handle_field(e, &f);
    }
}

static const char *state_name(uint8_t s)
{
    static const char *const n[] = {"BOOT", "IDLE", "ARMED", "RUNNING", "FAULT"};
    return s < 5 ? n[s] : "?";
}

/* Waits until every node satisfies pred; resends `resend` every second. Returns 0, or -1 on
 * timeout/stop with the missing nodes listed. */
static void send_run_cmd(emu_t *e, uint8_t cmd);
static void heartbeat_due(emu_t *e);

static int wait_nodes(emu_t *e, int (*pred)(emu_t *, size_t), const char *what, double timeout_s, uint8_t resend_cmd)
{
    uint64_t t_end = mehas_mono_us() + (uint64_t)(timeout_s * 1e6), t_resend = mehas_mono_us() + 1000000u;
    for (;;) {
        size_t i, missing = 0;
        for (i = 0; i < e->scn.n_nodes; i++) {
            if (e->state[i] == MEHAS_NODE_FAULT && e->seen[i] && pred != NULL && !e->serving) {
                fprintf(stderr, "mehas-emu: node %zu is in FAULT (fault code %u) while waiting for %s\n", i + 1,
                        e->fault[i], what);
                return -1;
            }
            if (!pred(e, i)) missing++;
        }
        if (missing == 0) return 0;
        if (g_stop || mehas_mono_us() > t_end) {
            char list[512];
            size_t off = 0;
            for (i = 0; i < e->scn.n_nodes; i++)
                if (!pred(e, i) && off < sizeof list - 16)
                    off += (size_t)snprintf(list + off, sizeof list - off, "%s%zu (%s)", off ? ", " : "", i + 1,
                                            e->seen[i] ? state_name(e->state[i]) : "silent");
            if (g_stop)
                fprintf(stderr, "mehas-emu: stopped by a signal while waiting for %s: node %s\n", what, list);
            else
                fprintf(stderr, "mehas-emu: timed out after %.0f s waiting for %s: node %s\n", timeout_s, what, list);
            return -1;
        }
        heartbeat_due(e);
        if (resend_cmd != 0u && mehas_mono_us() > t_resend) {
            send_run_cmd(e, resend_cmd); /* idempotent: nodes already past it ignore it */
            t_resend = mehas_mono_us() + 1000000u;
        }
        drain_field(e, 20);
    }
}

static int p_seen(emu_t *e, size_t i) { return e->seen[i]; }
static int p_armed(emu_t *e, size_t i) { return e->state[i] == MEHAS_NODE_ARMED || e->state[i] == MEHAS_NODE_RUNNING; }
static int p_running(emu_t *e, size_t i) { return e->state[i] == MEHAS_NODE_RUNNING; }

/* Without --wait-start the emulator starts the run and is its supervisor: it sends the supervisor
 * heartbeat (every 50 ms; nodes time out after 500 ms by default) from the loops that step the
 * run, so an emulator that hangs stops the bench. */
#define EMU_HEARTBEAT_US 50000u
static void heartbeat_due(emu_t *e)
{
    uint64_t now = mehas_mono_us();
    if (e->supervise && now - e->last_hb_us >= EMU_HEARTBEAT_US) {
        mehas_frame_t f;
        mehas_sup_hb_wire_t h;
        h.run_id = e->run_id;
        h.sup_state = 1u;
        h.session_id = e->session_id;
        mehas_pack_sup_heartbeat(&f, mehas_counter_next(&e->ctr_hb), &h);
        send(e, &e->field, &f);
        if (e->hb_sent > 0u && now - e->last_hb_us > e->hb_max_gap_us) e->hb_max_gap_us = now - e->last_hb_us;
        e->hb_sent++;
        e->last_hb_us = now;
    }
}

static void send_run_cmd(emu_t *e, uint8_t cmd)
{
    mehas_frame_t f;
    mehas_run_cmd_wire_t c;
    c.cmd = cmd;
    c.run_id = e->run_id;
    c.t0_tick = e->t0_tick;
    mehas_pack_run_cmd(&f, 0u, mehas_counter_next(&e->ctr_run), &c);
    send(e, &e->field, &f);
}

typedef struct {
    FILE *csv;
    int csv_digits; /* significant digits per value (17 round-trips a double) */
    char csv_tmp[4096];
    const char *csv_path;
    lcm_t *lcm;
    unsigned lcm_every;
    uint64_t published;
    /* --truth-log DIR: every period's truth and I/O sample, one LCM log file per run, written
     * as DIR/run-<id>.lcmlog.part and renamed to DIR/run-<id>.lcmlog when the run ends. This is
     * the lossless record (udpm has no flow control); the live publication is for monitoring. */
    const char *truth_dir;
    lcm_eventlog_t *tlog;
    char tlog_part[4096], tlog_final[4096];
    int64_t tlog_events;
    int tlog_failed;
} out_t;

static int truth_log_open(out_t *o, uint16_t run_id)
{
    if (o->truth_dir == NULL) return 0;
    if (strlen(o->truth_dir) > sizeof o->tlog_final - 32u) {
        fprintf(stderr, "mehas-emu: --truth-log: path too long\n");
        return -1;
    }
    snprintf(o->tlog_final, sizeof o->tlog_final, "%s/run-%u.lcmlog", o->truth_dir, run_id);
    snprintf(o->tlog_part, sizeof o->tlog_part, "%s/run-%u.lcmlog.part", o->truth_dir, run_id);
    (void)remove(o->tlog_final); /* a stale log of an earlier run with the same id */
    o->tlog = lcm_eventlog_create(o->tlog_part, "w");
    o->tlog_events = 0;
    o->tlog_failed = 0;
    if (o->tlog == NULL) {
        fprintf(stderr, "mehas-emu: --truth-log %s: cannot create %s: %s\n", o->truth_dir, o->tlog_part, strerror(errno));
        return -1;
    }
    return 0;
}

static void truth_log_event(out_t *o, const char *channel, int64_t utime, void *data, int len)
{
    lcm_eventlog_event_t ev;
    if (o->tlog == NULL || o->tlog_failed || len < 0) return;
    ev.eventnum = o->tlog_events;
    ev.timestamp = utime;
    ev.channellen = (int32_t)strlen(channel);
    ev.datalen = len;
    ev.channel = (char *)channel;
    ev.data = data;
    if (lcm_eventlog_write_event(o->tlog, &ev) != 0) {
        fprintf(stderr, "mehas-emu: --truth-log: write to %s failed: %s (the log stops here)\n", o->tlog_part, strerror(errno));
        o->tlog_failed = 1;
        return;
    }
    o->tlog_events++;
}

/* Closes the run's truth log; renames it to its final name only when every event was written. */
static int truth_log_close(out_t *o)
{
    int rc = 0;
    if (o->tlog == NULL) return 0;
    if (fflush(o->tlog->f) != 0 || fsync(fileno(o->tlog->f)) != 0) o->tlog_failed = 1;
    lcm_eventlog_destroy(o->tlog);
    o->tlog = NULL;
    if (o->tlog_failed) {
        fprintf(stderr, "mehas-emu: --truth-log: %s is incomplete; left as .part\n", o->tlog_part);
        rc = -1;
    } else if (rename(o->tlog_part, o->tlog_final) != 0) {
        fprintf(stderr, "mehas-emu: --truth-log: rename to %s: %s\n", o->tlog_final, strerror(errno));
        rc = -1;
    }
    return rc;
}

static void emit_row(emu_t *e, out_t *o, uint64_t k, const double *u, const double *dh, const uint8_t *st)
{
    size_t i, n = e->scn.n_nodes;
    double t = (double)k * (1.0 / e->scn.rate_hz); /* as SIL writes it: t_k = k T */
    if (o->csv) {
        const int d = o->csv_digits;
        fprintf(o->csv, "%.*g", d, t);
        for (i = 0; i < n; i++)
            fprintf(o->csv, ",%.*g,%.*g,%.*g,%.*g,%.*g", d, e->plant.x[i][0], d, e->plant.x[i][1], d, e->plant.x[i][2], d,
                    u[i], d, dh[i]);
        fputc('\n', o->csv);
    }
    if ((o->lcm && k % o->lcm_every == 0) || o->tlog) {
        const int publish = o->lcm != NULL && k % o->lcm_every == 0;
        static double x1[MAXN], x2[MAXN], x3[MAXN], uu[MAXN], dd[MAXN], ld[MAXN];
        static int8_t ns[MAXN];
        mehas_truth_t m;
        for (i = 0; i < n; i++) {
            x1[i] = e->plant.x[i][0];
            x2[i] = e->plant.x[i][1];
            x3[i] = e->plant.x[i][2];
            uu[i] = u[i];
            dd[i] = dh[i];
            ld[i] = eha_plant_load_N(&e->plant, i, e->plant.t_s);
            ns[i] = (int8_t)st[i];
        }
        m.utime = wall_us();
        m.run_id = e->run_id;
        m.tick = (int64_t)k;
        m.t_s = t;
        m.n_nodes = (int16_t)n;
        m.x1_m = x1;
        m.x2_m_s = x2;
        m.x3_N = x3;
        m.u_V = uu;
        m.dhat_m_s2 = dd;
        m.load_N = ld;
        m.node_state = ns;
        if (publish && mehas_truth_t_publish(o->lcm, "MEHAS_TRUTH", &m) == 0) o->published++;
        if (o->tlog) {
            static uint8_t buf[64 + MAXN * 8 * 7];
            int len = mehas_truth_t_encode(buf, 0, (int)sizeof buf, &m);
            truth_log_event(o, "MEHAS_TRUTH", m.utime, buf, len);
        }
        {
            static double m1[MAXN], m2[MAXN], m3[MAXN];
            mehas_io_sample_t io;
            for (i = 0; i < n; i++) {
                m1[i] = e->meas[i][0];
                m2[i] = e->meas[i][1];
                m3[i] = e->meas[i][2];
            }
            io.utime = m.utime;
            io.run_id = m.run_id;
            io.tick = m.tick;
            io.n_nodes = m.n_nodes;
            io.x1_meas_m = m1;
            io.x2_meas_m_s = m2;
            io.x3_meas_N = m3;
            io.u_V = uu;
            if (publish) (void)mehas_io_sample_t_publish(o->lcm, "MEHAS_IO", &io);
            if (o->tlog) {
                static uint8_t buf[64 + MAXN * 8 * 4];
                int len = mehas_io_sample_t_encode(buf, 0, (int)sizeof buf, &io);
                truth_log_event(o, "MEHAS_IO", io.utime, buf, len);
            }
        }
    }
}

static void send_sensors(emu_t *e, size_t i, uint8_t ctr)
{
    mehas_sensors_t s;
    mehas_frame_t f;
    eha_sensors_measure(&e->sens, e->plant.x[i], e->meas[i]); /* the model SIL uses too */
    s.x1_m_q24 = q(e->meas[i][0], MEHAS_Q_X1);
    s.x2_m_s_q24 = q(e->meas[i][1], MEHAS_Q_X2);
    s.x3_N_q11 = q(e->meas[i][2], MEHAS_Q_X3);
    mehas_pack_sens_b(&f, (uint8_t)(i + 1), ctr, &s);
    send(e, &e->io, &f);
    mehas_pack_sens_a(&f, (uint8_t)(i + 1), ctr, &s);
    send(e, &e->io, &f);
}

/* Receives IO_VALVE frames; returns the node index answered for counter ctr, -1 otherwise. */
static int recv_valve(emu_t *e, int timeout_ms, uint8_t ctr, double *u, double *dh, uint8_t *st)
{
    mehas_frame_t f;
    int rc = mehas_bus_recv(&e->io, &f, timeout_ms, NULL);
    uint32_t node;
    mehas_valve_wire_t v;
    if (rc <= 0) return -2;
    node = MEHAS_CAN_NODE(f.id);
    if (MEHAS_CAN_FN(f.id) != MEHAS_FN_IO_VALVE) return -1; /* our own sensor frames are filtered */
    if (node < 1 || node > e->scn.n_nodes) {
        e->rx_io.unknown_id++;
        return -1;
    }
    if (mehas_e2e_check(&f, &e->trk_valve[node - 1], &e->rx_io) != MEHAS_RX_OK) return -1;
    mehas_unpack_valve(&f, &v);
    if (mehas_frame_counter(&f) != ctr) return -1; /* an answer to another period */
    u[node - 1] = ldexp((double)v.u_V_q24, -MEHAS_Q_U);
    dh[node - 1] = ldexp((double)v.dhat_m_s2_q16, -MEHAS_Q_Z3);
    st[node - 1] = e->state[node - 1]; /* from its latest heartbeat */
    return (int)node - 1;
}

/* ---- the field-bus relay ([bus] table, lockstep) ----------------------------------------------
 * One state message of node j for the bus model: the frames it broadcast in one period (STATE_S
 * then STATE with the paper observer, STATE alone otherwise), carried unchanged. */
typedef struct {
    uint8_t n;
    uint16_t id[2];
    uint8_t data[2][8];
} relay_msg_t;
typedef char relay_msg_fits_the_bus[sizeof(relay_msg_t) <= BUSNET_PAYLOAD_MAX ? 1 : -1];

/* busnet_period's delivery: the message's frames to the receiver on the I/O bus, each announced
 * by IO_RELAY(receiver) (mehas_proto.h). Sent before the period's sensor pairs, which are then
 * the barrier: a node reads its I/O socket in order. */
static void relay_deliver(void *user, size_t receiver, size_t sender, const void *payload)
{
    emu_t *e = (emu_t *)user;
    relay_msg_t m;
    uint8_t i;
    (void)sender;
    memcpy(&m, payload, sizeof m);
    for (i = 0; i < m.n && i < 2u; i++) {
        mehas_frame_t h, f;
        memset(&h, 0, sizeof h);
        h.id = MEHAS_CAN_ID(MEHAS_FN_IO_RELAY, (uint32_t)receiver + 1u);
        h.dlc = MEHAS_IO_RELAY_DLC;
        h.data[0] = (uint8_t)(m.id[i] & 0xFFu);
        h.data[1] = (uint8_t)(m.id[i] >> 8);
        f.id = m.id[i];
        f.dlc = 8u;
        memcpy(f.data, m.data[i], 8u);
        send(e, &e->io, &h);
        send(e, &e->io, &f);
        e->relayed++;
    }
}

/* After period k's valve commands: every node that broadcasts at k (k % consensus divider == 0)
 * and is not dropped for silence has sent its state frames of k on the field bus (counter
 * (k / divider) mod 15); wait for them (at most timeout_ms), then queue them on the bus model in
 * node order at k T + compute latency, exactly as sil_run.c does, so the model's draws match. */
static void relay_collect(emu_t *e, uint64_t k, int timeout_ms)
{
    const size_t n = e->scn.n_nodes;
    const uint64_t div = e->scn.consensus_divider ? e->scn.consensus_divider : 1u;
    const int need_s = e->scn.observer == SCN_OBSERVER_PAPER;
    const double T = 1.0 / e->scn.rate_hz;
    static relay_msg_t msg[MAXN];
    static uint8_t have[MAXN], have_s[MAXN];
    uint8_t ctr;
    uint64_t deadline;
    size_t i;
    if (k % div != 0u) return;
    ctr = (uint8_t)((k / div) % MEHAS_COUNTER_MOD);
    for (i = 0; i < n; i++) have[i] = have_s[i] = 0;
    deadline = mehas_mono_us() + (uint64_t)timeout_ms * 1000u;
    for (;;) {
        mehas_frame_t f;
        size_t waiting = 0;
        uint64_t now;
        int rc;
        for (i = 0; i < n; i++)
            if (!e->dead[i] && !e->state_silent[i] && !(have[i] && (!need_s || have_s[i]))) waiting++;
        now = mehas_mono_us();
        if (waiting == 0 || g_stop) break;
        if (now >= deadline) {
            for (i = 0; i < n; i++) {
                if (!e->dead[i] && !e->state_silent[i] && !(have[i] && (!need_s || have_s[i]))) {
                    fprintf(stderr, "mehas-emu: node %zu sent no state for period %llu within %d ms: not waiting for its "
                                    "state again until it sends one\n", i + 1, (unsigned long long)k, timeout_ms);
                    e->state_silent[i] = 1;
                }
            }
            break;
        }
        heartbeat_due(e);
        {
            int wait_ms = (int)((deadline - now) / 1000u) + 1;
            if (e->supervise && wait_ms > (int)(EMU_HEARTBEAT_US / 1000u)) wait_ms = (int)(EMU_HEARTBEAT_US / 1000u);
            rc = mehas_bus_recv(&e->field, &f, wait_ms, NULL);
        }
        if (rc <= 0) continue;
        {
            const uint32_t fn = MEHAS_CAN_FN(f.id), node = MEHAS_CAN_NODE(f.id);
            if ((fn == MEHAS_FN_STATE || fn == MEHAS_FN_STATE_S) && node >= 1u && node <= n) {
                relay_msg_t *m = &msg[node - 1u];
                const size_t j = node - 1u;
                if (mehas_e2e_check(&f, NULL, &e->rx_field) != MEHAS_RX_OK || mehas_frame_counter(&f) != ctr) continue;
                if (fn == MEHAS_FN_STATE_S && need_s && !have_s[j]) {
                    m->id[0] = (uint16_t)f.id;
                    memcpy(m->data[0], f.data, 8u);
                    have_s[j] = 1;
                } else if (fn == MEHAS_FN_STATE && !have[j]) {
                    m->id[1] = (uint16_t)f.id;
                    memcpy(m->data[1], f.data, 8u);
                    have[j] = 1;
                }
                if (have[j] && (!need_s || have_s[j]) && e->state_silent[j]) {
                    fprintf(stderr, "mehas-emu: node %zu sends its state again at period %llu\n", j + 1, (unsigned long long)k);
                    e->state_silent[j] = 0;
                }
            } else {
                handle_field(e, &f);
            }
        }
    }
    for (i = 0; i < n; i++) {
        relay_msg_t out;
        if (!(have[i] && (!need_s || have_s[i]))) {
            if (!e->dead[i]) e->states_missed++;
            continue;
        }
        memset(&out, 0, sizeof out);
        if (need_s) {
            out.id[0] = msg[i].id[0];
            memcpy(out.data[0], msg[i].data[0], 8u);
            out.id[1] = msg[i].id[1];
            memcpy(out.data[1], msg[i].data[1], 8u);
            out.n = 2u;
        } else {
            out.id[0] = msg[i].id[1];
            memcpy(out.data[0], msg[i].data[1], 8u);
            out.n = 1u;
        }
        busnet_send(e->bus, i, k, (double)k * T + e->scn.compute_latency_us * 1e-6, &out, sizeof out);
    }
}

static int run_lockstep(emu_t *e, out_t *o, uint64_t n_periods, int node_timeout_ms)
{
    const size_t n = e->scn.n_nodes;
    const double T = 1.0 / e->scn.rate_hz;
    static double u[MAXN], dh[MAXN], ue[MAXN], lat_s[MAXN];
    static uint8_t st[MAXN], got[MAXN];
    uint64_t k, t_start = mehas_mono_us();
    size_t i;
    for (k = 0; k < n_periods && !g_stop; k++) {
        const uint8_t ctr = (uint8_t)(k % MEHAS_COUNTER_MOD);
        size_t answered = 0, alive = 0;
        uint64_t deadline;
        /* [bus]: what the bus delivers at period k reaches each receiver before its sensor pair */
        if (e->bus != NULL) busnet_period(e->bus, k, relay_deliver, e);
        for (i = 0; i < n; i++) {
            got[i] = 0;
            if (!e->dead[i]) alive++;
            send_sensors(e, i, ctr);
        }
        deadline = mehas_mono_us() + (uint64_t)node_timeout_ms * 1000u;
        while (answered < alive && !g_stop) {
            uint64_t now = mehas_mono_us();
            int who;
            if (now >= deadline) {
                for (i = 0; i < n; i++) {
                    if (!got[i] && !e->dead[i]) {
                        fprintf(stderr,
                                "mehas-emu: node %zu sent no valve command for period %llu within %d ms: dropping it "
                                "(its valve is held at 0 V)\n",
                                i + 1, (unsigned long long)k, node_timeout_ms);
                        e->dead[i] = 1;
                        e->dropped_nodes++;
                        u[i] = 0.0;
                        dh[i] = 0.0;
                        st[i] = MEHAS_NODE_FAULT;
                    }
                }
                break;
            }
            heartbeat_due(e);
            {
                /* wake at least every heartbeat period while waiting */
                int wait_ms = (int)((deadline - now) / 1000u) + 1;
                if (e->supervise && wait_ms > (int)(EMU_HEARTBEAT_US / 1000u)) wait_ms = (int)(EMU_HEARTBEAT_US / 1000u);
                who = recv_valve(e, wait_ms, ctr, u, dh, st);
            }
            if (who >= 0 && !got[who]) {
                got[who] = 1;
                if (e->dead[who]) {
                    fprintf(stderr, "mehas-emu: node %d answers again at period %llu\n", who + 1, (unsigned long long)k);
                    e->dead[who] = 0;
                } else {
                    answered++;
                }
            }
        }
        /* dead nodes that answered late this period are already back; others stay at 0 V */
        if (e->bus != NULL) relay_collect(e, k, node_timeout_ms);
        emit_row(e, o, k, u, dh, st);
        for (i = 0; i < n; i++) {
            ue[i] = e->dead[i] ? 0.0 : u[i];
            lat_s[i] = e->scn.compute_latency_us * 1e-6; /* declared: as SIL does */
        }
        eha_plant_advance_latency(&e->plant, T, e->scn.plant_substeps, lat_s, ue);
        if ((k & 255u) == 0u) {
            drain_field(e, 0);
            if (e->follow_stop && !any_running(e)) {
                if (!e->quiet) fprintf(stderr, "mehas-emu: the nodes left RUNNING at period %llu: run ended\n", (unsigned long long)k);
                k++;
                break;
            }
        }
        if (!e->quiet && k > 0 && k % (uint64_t)(e->scn.rate_hz) == 0)
            fprintf(stderr, "mehas-emu: %.0f s simulated (%.0f %%), %.0f periods/s\n", (double)k * T,
                    100.0 * (double)k / (double)n_periods, (double)k / ((double)(mehas_mono_us() - t_start) * 1e-6));
    }
    return (int)k;
}

/* Real time with [bus]: the model runs on the run's clock (CLOCK_MONOTONIC from t0). A node's
 * state message is queued on the model at the receive time of its STATE frame (not earlier than
 * the model's present, the last period start), stamped with the broadcast period its counter
 * names; the model's deliveries go out at each period start, before the sensor pairs. */
static void rt_state_frame(emu_t *e, const mehas_frame_t *f, uint64_t rx_us, uint64_t start_us, uint64_t k)
{
    static relay_msg_t half[MAXN];   /* STATE_S waiting for its STATE (paper observer) */
    static uint8_t half_ctr[MAXN];
    static uint8_t half_valid[MAXN];
    const uint32_t fn = MEHAS_CAN_FN(f->id), node = MEHAS_CAN_NODE(f->id);
    const int need_s = e->scn.observer == SCN_OBSERVER_PAPER;
    const uint64_t div = e->scn.consensus_divider ? e->scn.consensus_divider : 1u;
    const double T = 1.0 / e->scn.rate_hz;
    uint8_t ctr;
    size_t j;
    relay_msg_t m;
    uint64_t kb, back, k_sender;
    double t_s;
    if (node < 1u || node > e->scn.n_nodes) return;
    if (mehas_e2e_check(f, NULL, &e->rx_field) != MEHAS_RX_OK) return;
    j = node - 1u;
    ctr = mehas_frame_counter(f);
    if (fn == MEHAS_FN_STATE_S) {
        if (!need_s) return;
        half[j].id[0] = (uint16_t)f->id;
        memcpy(half[j].data[0], f->data, 8u);
        half_ctr[j] = ctr;
        half_valid[j] = 1;
        return;
    }
    memset(&m, 0, sizeof m);
    if (need_s) {
        if (!half_valid[j] || half_ctr[j] != ctr) return; /* its STATE_S never came */
        half_valid[j] = 0;
        m = half[j];
        m.id[1] = (uint16_t)f->id;
        memcpy(m.data[1], f->data, 8u);
        m.n = 2u;
    } else {
        m.id[0] = (uint16_t)f->id;
        memcpy(m.data[0], f->data, 8u);
        m.n = 1u;
    }
    /* the newest broadcast period at or before k whose counter is ctr */
    kb = k / div;
    back = (kb % MEHAS_COUNTER_MOD + MEHAS_COUNTER_MOD - ctr) % MEHAS_COUNTER_MOD;
    k_sender = kb >= back ? (kb - back) * div : 0u;
    t_s = rx_us > start_us ? (double)(rx_us - start_us) * 1e-6 : 0.0;
    if (t_s < (double)k * T) t_s = (double)k * T;
    busnet_send(e->bus, j, k_sender, t_s, &m, sizeof m);
}

/* Real time with [bus]: every field frame waiting now (states to the model, the rest as usual). */
static void rt_drain_field(emu_t *e, uint64_t start_us, uint64_t k)
{
    mehas_frame_t f;
    uint64_t rx_us = 0;
    while (mehas_bus_recv(&e->field, &f, 0, &rx_us) > 0) {
        const uint32_t fn = MEHAS_CAN_FN(f.id);
        if (fn == MEHAS_FN_STATE || fn == MEHAS_FN_STATE_S) rt_state_frame(e, &f, rx_us ? rx_us : mehas_mono_us(), start_us, k);
        else handle_field(e, &f);
    }
}

/* Real time: period k starts at t0 + k T (absolute clock_nanosleep). The sensor pair of period k
 * goes out at its start; the nodes compute half a period later (their phase, docs/node.md) and
 * answer. A command that arrives within 90 % of the period takes effect in that period at the
 * instant its frame arrived (measured on the emulator's clock from the sending of the period's
 * sensor pair, which is the period's start unless the emulator itself runs late); a late one
 * leaves the previous command held and the period is counted late, per node. */
static int run_realtime(emu_t *e, out_t *o, uint64_t n_periods)
{
    const size_t n = e->scn.n_nodes;
    const double T = 1.0 / e->scn.rate_hz;
    const uint64_t period_us = (uint64_t)llround(1e6 / e->scn.rate_hz);
    static double u[MAXN], dh[MAXN], lat_s[MAXN], arr_s[MAXN];
    static uint8_t st[MAXN];
    uint64_t k = 0, start = (uint64_t)e->t0_tick * period_us, late = 0, overruns = 0;
    uint64_t lat_sum_us = 0, lat_n = 0, lat_max_us = 0, t_sent; /* measured command latency */
    size_t i;
    while (k < n_periods && !g_stop) {
        const uint8_t ctr = (uint8_t)(k % MEHAS_COUNTER_MOD);
        const uint64_t t_k = start + k * period_us, deadline = t_k + (9u * period_us) / 10u;
        size_t answered = 0;
        static uint8_t got[MAXN];
        mehas_sleep_until_us(t_k, &g_stop);
        if (e->bus != NULL) {
            rt_drain_field(e, start, k);   /* what came in since the last look, on the model first */
            busnet_period(e->bus, k, relay_deliver, e);
        }
        for (i = 0; i < n; i++) {
            got[i] = 0;
            send_sensors(e, i, ctr);
        }
        /* latency is measured from the sensor pair's send (= t_k unless the emulator itself is late) */
        t_sent = mehas_mono_us();
        while (answered < n && !g_stop) {
            uint64_t now = mehas_mono_us();
            int who;
            if (now >= deadline) break;
            if (e->bus != NULL) {
                /* both buses: the nodes' state frames go onto the model as they come */
                struct pollfd pf[2];
                pf[0].fd = e->field.rx_fd;
                pf[0].events = POLLIN;
                pf[1].fd = e->io.rx_fd;
                pf[1].events = POLLIN;
                (void)poll(pf, 2, (int)((deadline - now + 999u) / 1000u));
                rt_drain_field(e, start, k);
                who = recv_valve(e, 0, ctr, u, dh, st);
            } else {
                who = recv_valve(e, (int)((deadline - now + 999u) / 1000u), ctr, u, dh, st);
            }
            if (who >= 0 && !got[who]) {
                const uint64_t at = mehas_mono_us();
                const uint64_t lat_us = at > t_sent ? at - t_sent : 0u;
                got[who] = 1;
                answered++;
                arr_s[who] = (double)lat_us * 1e-6;
                lat_sum_us += lat_us;
                lat_n++;
                if (lat_us > lat_max_us) lat_max_us = lat_us;
            }
        }
        late += n - answered;
        heartbeat_due(e);
        emit_row(e, o, k, u, dh, st);
        /* each command takes effect when its frame arrived (a late node's held command: no change) */
        for (i = 0; i < n; i++) lat_s[i] = got[i] ? arr_s[i] : 0.0;
        eha_plant_advance_latency(&e->plant, T, e->scn.plant_substeps, lat_s, u);
        if (e->bus != NULL) rt_drain_field(e, start, k);
        else if ((k & 255u) == 0u) drain_field(e, 0);
        k++;
        if (mehas_mono_us() > start + k * period_us) overruns++;
    }
    if (!e->quiet)
        fprintf(stderr, "mehas-emu: real time: %llu node-periods late (command held), %llu emulator overruns; "
                        "command latency from the sensor samples: mean %.0f us, max %llu us (applied as measured)\n",
                (unsigned long long)late, (unsigned long long)overruns,
                lat_n ? (double)lat_sum_us / (double)lat_n : 0.0, (unsigned long long)lat_max_us);
    return (int)k;
}

/* The run's bus report, as mehas-sil prints and writes it (docs/bus.md, "Bus report"); frees the
 * bus. Returns 0, or -1 when the file cannot be written or the figures are incomplete. */
static int bus_report_done(emu_t *e, const char *path)
{
    static busnet_report_t rep;
    const char *kind = busnet_scenario_kind(&e->scn);
    int rc = 0;
    busnet_report(e->bus, &rep);
    busnet_free(e->bus);
    e->bus = NULL;
    if (!e->quiet) {
        char line[640];
        busnet_report_line(line, sizeof line, &rep, kind);
        fprintf(stderr, "mehas-emu: %s\n", line);
        fprintf(stderr, "mehas-emu: relay: %llu frames relayed on the I/O bus, %u broadcast periods without a node's state\n",
                (unsigned long long)e->relayed, e->states_missed);
    }
    if (path != NULL) {
        FILE *bf = strcmp(path, "-") == 0 ? stdout : fopen(path, "w");
        if (bf == NULL) {
            fprintf(stderr, "mehas-emu: --bus-report %s: cannot create: %s\n", path, strerror(errno));
            return -1;
        }
        busnet_report_json(bf, &rep, kind, e->scn.bus.bitrate_bps, e->scn.bus.data_bitrate_bps);
        if ((bf != stdout && fclose(bf) != 0) || (bf == stdout && fflush(stdout) != 0)) {
            fprintf(stderr, "mehas-emu: --bus-report %s: write failed\n", path);
            rc = -1;
        }
    }
    if (rep.out_of_memory) {
        fprintf(stderr, "mehas-emu: the bus's figures are incomplete (out of memory)\n");
        rc = -1;
    }
    return rc;
}

static const char *const usage =
    "usage: mehas-emu --bus BUS --scenario S.toml (--lockstep | --realtime) [--csv OUT.csv] [--lcm URL|none]\n"
    "                 [--csv-digits D] [--lcm-every N] [--truth-log DIR] [--wait-start] [--run-id N] [--node-timeout-ms MS] [--start-timeout-s S]\n"
    "                 [--duration-s S] [--rt-prio P] [--bus-report FILE.json] [--quiet]\n"
    "  BUS as for mehas-node (docs/node.md). --lcm default: udpm://239.255.76.67:7667?ttl=0\n"
    "  --wait-start   wait for a supervisor's ARM/START instead of starting the run itself; a STOP ends the run\n"
    "  --csv-digits D significant digits per CSV value, 6..17 (default 10; 17 round-trips a double exactly)\n"
    "  --truth-log DIR  every period's truth and I/O sample into DIR/run-<run id>.lcmlog (LCM log format,\n"
    "                 renamed from .part when the run ends): the lossless record; udpm may drop under load\n"
    "  --bus-report F with a [bus] table: the bus report as JSON into F (- = stdout), as mehas-sil writes it;\n"
    "                 the scenario's [bus] makes the emulator the field bus between the nodes (docs/bus.md)\n"
    "  --serve        with --wait-start: after each run, reset the plant and wait for the next START\n"
    "  --rt-prio P    SCHED_FIFO priority P, 1..99 (needs root or CAP_SYS_NICE; real-time mode)\n";

int main(int argc, char **argv)
{
    const char *bus_spec = NULL, *scn_path = NULL, *lcm_url = "udpm://239.255.76.67:7667?ttl=0", *bus_report_path = NULL;
    int mode = -1, wait_start = 0, serve = 0, node_timeout_ms = 2000, a, rc = 0;
    double start_timeout_s = 30.0, duration = -1.0;
    long rt_prio = 0;
    static emu_t e;
    static out_t o;
    mehas_bus_addr_t fa, ia;
    char err[600];
    uint64_t n_periods, t0;
    int done;
    struct sigaction sa;
    memset(&e, 0, sizeof e);
    memset(&o, 0, sizeof o);
    o.lcm_every = 1;
    o.csv_digits = 10;
    e.run_id = 1;
    for (a = 1; a < argc; a++) {
        const char *s = argv[a];
        int more = a + 1 < argc;
        if (!strcmp(s, "-h") || !strcmp(s, "--help")) { fputs(usage, stdout); return 0; }
        else if (!strcmp(s, "--bus") && more) bus_spec = argv[++a];
        else if (!strcmp(s, "--scenario") && more) scn_path = argv[++a];
        else if (!strcmp(s, "--lockstep")) mode = 0;
        else if (!strcmp(s, "--realtime")) mode = 1;
        else if (!strcmp(s, "--csv") && more) o.csv_path = argv[++a];
        else if (!strcmp(s, "--lcm") && more) lcm_url = argv[++a];
        else if (!strcmp(s, "--truth-log") && more) o.truth_dir = argv[++a];
        else if (!strcmp(s, "--bus-report") && more) bus_report_path = argv[++a];
        else if (!strcmp(s, "--csv-digits") && more) { char *end; long v = strtol(argv[++a], &end, 10); if (*end || v < 6 || v > 17) { fprintf(stderr, "mehas-emu: --csv-digits: an integer 6..17\n"); return 2; } o.csv_digits = (int)v; }
        else if (!strcmp(s, "--lcm-every") && more) { long v = atol(argv[++a]); if (v < 1) { fprintf(stderr, "mehas-emu: --lcm-every: a positive integer\n"); return 2; } o.lcm_every = (unsigned)v; }
        else if (!strcmp(s, "--wait-start")) wait_start = 1;
        else if (!strcmp(s, "--serve")) serve = 1;
        else if (!strcmp(s, "--run-id") && more) { long v = atol(argv[++a]); if (v < 1 || v > 65535) { fprintf(stderr, "mehas-emu: --run-id: 1..65535\n"); return 2; } e.run_id = (uint16_t)v; }
        else if (!strcmp(s, "--node-timeout-ms") && more) { node_timeout_ms = atoi(argv[++a]); if (node_timeout_ms < 1) { fprintf(stderr, "mehas-emu: --node-timeout-ms: a positive integer\n"); return 2; } }
        else if (!strcmp(s, "--start-timeout-s") && more) { start_timeout_s = atof(argv[++a]); if (!(start_timeout_s > 0)) { fprintf(stderr, "mehas-emu: --start-timeout-s: positive\n"); return 2; } }
        else if (!strcmp(s, "--duration-s") && more) { duration = atof(argv[++a]); if (!(duration > 0)) { fprintf(stderr, "mehas-emu: --duration-s: positive\n"); return 2; } }
        else if (!strcmp(s, "--rt-prio") && more) { char *end; rt_prio = strtol(argv[++a], &end, 10); if (*end || rt_prio < 1 || rt_prio > 99) { fprintf(stderr, "mehas-emu: --rt-prio: an integer 1..99\n"); return 2; } }
        else if (!strcmp(s, "--quiet")) e.quiet = 1;
        else { fprintf(stderr, "mehas-emu: %s: unknown option or missing value (see --help)\n", s); return 2; }
    }
    if (bus_spec == NULL || scn_path == NULL || mode < 0) { fputs(usage, stderr); return 2; }
    if (mehas_bus_parse(bus_spec, &fa, &ia, err, sizeof err) != 0) { fprintf(stderr, "mehas-emu: --bus: %s\n", err); return 2; }
    if (scenario_load(scn_path, &e.scn, err, sizeof err) != 0) { fprintf(stderr, "mehas-emu: %s\n", err); return 2; }
    if (duration > 0) e.scn.duration_s = duration;
    if (bus_report_path != NULL && e.scn.bus.kind == SCN_BUS_ABSENT) {
        fprintf(stderr, "mehas-emu: --bus-report: %s has no [bus] table (the ideal delivery has no bus to report on)\n", scn_path);
        return 2;
    }
    if (eha_plant_init(&e.plant, e.scn.n_nodes, &e.scn.plant, &e.scn.load, (const double(*)[3])e.scn.x0) != 0) {
        fprintf(stderr, "mehas-emu: %s: initial.x: a state is outside the plant's physical bounds\n", scn_path);
        return 2;
    }
    eha_sensors_init(&e.sens, e.scn.sensor_quantum, e.scn.sensor_noise, e.scn.sensor_seed, e.scn.sensor_force_from_pressures,
                             e.scn.sensor_pressure_quantum_Pa, e.scn.sensor_pressure_noise_Pa, &e.scn.plant);
    e.sens.velocity_absent = e.scn.velocity_estimated; /* the node estimates it: no velocity sent */
    n_periods = (uint64_t)llround(e.scn.duration_s * e.scn.rate_hz);

    if (strcmp(lcm_url, "none") != 0) {
        o.lcm = lcm_create(lcm_url);
        if (o.lcm == NULL) {
            fprintf(stderr, "mehas-emu: --lcm %s: cannot create the LCM instance (no multicast route? see docs/emulator.md)\n", lcm_url);
            return 1;
        }
    }
    if (rt_prio > 0) mehas_sched_fifo("mehas-emu", (int)rt_prio);
    if (mehas_bus_open(&e.field, &fa, NULL, 0, err, sizeof err) != 0) { fprintf(stderr, "mehas-emu: field bus: %s\n", err); return 1; }
    {
        mehas_bus_filter_t fl[1];
        fl[0].id = MEHAS_CAN_ID(MEHAS_FN_IO_VALVE, 0u);
        fl[0].mask = 0x780u; /* all IO_VALVE frames */
        if (mehas_bus_open(&e.io, &ia, fl, 1, err, sizeof err) != 0) { fprintf(stderr, "mehas-emu: I/O bus: %s\n", err); return 1; }
    }
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);

    if (serve && !wait_start) { fprintf(stderr, "mehas-emu: --serve needs --wait-start\n"); return 2; }
    e.follow_stop = wait_start;
    e.supervise = !wait_start;
    {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        e.session_id = (uint16_t)(((uint32_t)getpid() * 2654435761u ^ (uint32_t)ts.tv_nsec) % 65535u + 1u);
    }
    if (!e.quiet) fprintf(stderr, "mehas-emu: %zu nodes, %s, waiting for their heartbeats\n", e.scn.n_nodes, mode ? "real time" : "lockstep");
    if (wait_nodes(&e, p_seen, "heartbeats", start_timeout_s, 0u) != 0) return 1;
    do {
        size_t i;
        if (!wait_start) {
            uint64_t period_us = (uint64_t)llround(1e6 / e.scn.rate_hz);
            send_run_cmd(&e, MEHAS_CMD_ARM);
            if (wait_nodes(&e, p_armed, "ARMED", 10.0, MEHAS_CMD_ARM) != 0) return 1;
            /* lockstep: period 0 is the first sensor pair; real time: 200 ms from now */
            e.t0_tick = mode ? (uint32_t)((mehas_mono_us() + 200000u) / period_us) : 0u;
            send_run_cmd(&e, MEHAS_CMD_START);
            if (wait_nodes(&e, p_running, "RUNNING", 10.0, MEHAS_CMD_START) != 0) return 1;
        } else {
            e.start_seen = 0;
            if (!e.quiet) fprintf(stderr, "mehas-emu: waiting for the supervisor to start the run\n");
            e.serving = serve;
            if (wait_nodes(&e, p_running, "RUNNING (the supervisor's START)", serve ? 1e9 : start_timeout_s, 0u) != 0)
                return g_stop ? 0 : 1;
            e.serving = 0;
            if (mode == 1 && !e.start_seen) { fprintf(stderr, "mehas-emu: nodes are running but the START frame was not seen\n"); return 1; }
        }
        for (i = 0; i < e.scn.n_nodes; i++) {
            e.trk_valve[i].valid = 0u; /* counters restart with the run */
            e.dead[i] = 0;
        }
        if (o.csv_path && o.csv == NULL) {
            snprintf(o.csv_tmp, sizeof o.csv_tmp, "%s.tmp.%ld", o.csv_path, (long)getpid());
            o.csv = fopen(o.csv_tmp, "w");
            if (o.csv == NULL) { fprintf(stderr, "mehas-emu: --csv %s: %s\n", o.csv_path, strerror(errno)); return 1; }
            fputs("t", o.csv);
            for (i = 0; i < e.scn.n_nodes; i++) fprintf(o.csv, ",x1_%zu,x2_%zu,x3_%zu,u_%zu,dhat_%zu", i + 1, i + 1, i + 1, i + 1, i + 1);
            fputc('\n', o.csv);
        }
        if (truth_log_open(&o, e.run_id) != 0) return 1;
        if (!e.quiet) fprintf(stderr, "mehas-emu: run %u started, %llu periods\n", e.run_id, (unsigned long long)n_periods);
        if (e.scn.bus.kind != SCN_BUS_ABSENT) {
            int oom = 0;
            e.bus = busnet_from_scenario(&e.scn, &oom);
            e.relayed = 0;
            e.states_missed = 0;
            for (i = 0; i < e.scn.n_nodes; i++) e.state_silent[i] = 0;
            if (e.bus == NULL) { fprintf(stderr, "mehas-emu: the [bus] model: out of memory\n"); return 1; }
        }
        t0 = mehas_mono_us();
        done = mode ? run_realtime(&e, &o, n_periods) : run_lockstep(&e, &o, n_periods, node_timeout_ms);
        if (e.bus != NULL && bus_report_done(&e, bus_report_path) != 0) return 1;
        if (!wait_start) send_run_cmd(&e, MEHAS_CMD_STOP);
        if (o.tlog != NULL) {
            int64_t logged = o.tlog_events / 2;
            if (truth_log_close(&o) != 0 && !serve) return 1;
            if (!e.quiet) fprintf(stderr, "mehas-emu: truth log %s: %lld periods\n", o.tlog_final, (long long)logged);
        }
        if (o.csv) {
            if (fclose(o.csv) != 0 || rename(o.csv_tmp, o.csv_path) != 0) {
                fprintf(stderr, "mehas-emu: --csv %s: %s\n", o.csv_path, strerror(errno));
                return 1;
            }
            o.csv = NULL;
            o.csv_path = NULL; /* the first run only */
        }
        {
            double wall = (double)(mehas_mono_us() - t0) * 1e-6;
            fprintf(stderr,
                    "mehas-emu: %d periods in %.2f s (%.0f periods/s); I/O rx: %u ok, %u crc, %u repeated, %u lost, %u other; "
                    "%u nodes dropped; %llu LCM messages; %u tx errors\n",
                    done, wall, wall > 0 ? done / wall : 0.0, e.rx_io.accepted, e.rx_io.crc_errors, e.rx_io.repeated,
                    e.rx_io.lost, e.rx_io.bad_dlc + e.rx_io.unknown_id + e.rx_io.bad_counter, e.dropped_nodes,
                    (unsigned long long)o.published, e.tx_errors);
            if (e.supervise)
                fprintf(stderr, "mehas-emu: supervisor heartbeat: %u sent, longest gap %.1f ms\n", e.hb_sent,
                        (double)e.hb_max_gap_us * 1e-3);
        }
        if (serve && !g_stop) {
            /* back to the initial state for the next run */
            if (eha_plant_init(&e.plant, e.scn.n_nodes, &e.scn.plant, &e.scn.load, (const double(*)[3])e.scn.x0) != 0) return 1;
            eha_sensors_init(&e.sens, e.scn.sensor_quantum, e.scn.sensor_noise, e.scn.sensor_seed, e.scn.sensor_force_from_pressures,
                             e.scn.sensor_pressure_quantum_Pa, e.scn.sensor_pressure_noise_Pa, &e.scn.plant);
            e.sens.velocity_absent = e.scn.velocity_estimated;
            /* wait until the nodes have left RUNNING before looking for the next START */
            while (!g_stop && any_running(&e)) drain_field(&e, 20);
        }
    } while (serve && !g_stop);
    rc = g_stop ? 1 : 0;
    if (o.lcm) lcm_destroy(o.lcm);
    mehas_bus_close(&e.field);
    mehas_bus_close(&e.io);
    return serve ? 0 : rc;
}
