/* test_canbus.c - the CAN bus model (sim/bus/canbus_model.c) against hand-computed frames,
 * arbitration order and the bench's load figures (docs/bus.md). */
#include "canbus_model.h"
#include "mtest.h"

typedef struct {
    uint32_t order[16];
    double t_start[16], t_end[16];
    unsigned n;
} log_t;

static void on_done(void *user, const canbus_msg_t *m, double t0, double t1)
{
    log_t *l = (log_t *)user;
    if (l->n < 16u) {
        l->order[l->n] = m->id;
        l->t_start[l->n] = t0;
        l->t_end[l->n] = t1;
        l->n++;
    }
}

static canbus_msg_t msg(uint32_t id, unsigned node, double t)
{
    canbus_msg_t m;
    memset(&m, 0, sizeof m);
    m.id = id;
    m.node = (uint8_t)node;
    m.payload_bytes = 8u;
    m.t_queued_s = t;
    return m;
}

int main(void)
{
    const canbus_cfg_t classic = {CANBUS_CLASSIC, 1e6, 0.0}, fd = {CANBUS_FD, 1e6, 5e6};
    static canbus_sim_t s;
    log_t l;
    unsigned nb, db, n;
    canbus_report_t r;
    canbus_traffic_t t;

    /* classic frames by hand: 11-bit id, 8 bytes: 34 + 64 + 13 = 111 bits, stuffing
     * floor((34 + 64 - 1) / 4) = 24 more: 135; 29-bit id: 54 + 64 + 13 + 29 = 160; no data: 47 / 55 */
    CHECK(canbus_classic_bits(8, 0, 0) == 111u);
    CHECK(canbus_classic_bits(8, 0, 1) == 135u);
    CHECK(canbus_classic_bits(8, 1, 1) == 160u);
    CHECK(canbus_classic_bits(0, 0, 0) == 47u);
    CHECK(canbus_classic_bits(0, 0, 1) == 55u);
    CHECK_NEAR(canbus_frame_time_s(&classic, 8, 0, 1), 135e-6, 1e-15);
    /* CAN FD, 11-bit id, 16 bytes: nominal SOF..BRS 17 + 4 stuff + 13 = 34 bits; data ESI+DLC 5
     * + 128 + (floor(149/4) - 4 = 33) stuff + 4 stuff count + CRC-17 + 6 fixed stuff = 193 bits */
    n = canbus_fd_bits(16, 0, 1, &nb, &db);
    CHECK(n == 16u && nb == 34u && db == 193u);
    CHECK_NEAR(canbus_frame_time_s(&fd, 16, 0, 1), 34e-6 + 193.0 / 5e6, 1e-15);
    /* 64 bytes: data 5 + 512 + (floor(533/4) - 4 = 129) + 4 + CRC-21 + 7 = 678 */
    n = canbus_fd_bits(64, 0, 1, &nb, &db);
    CHECK(n == 64u && nb == 34u && db == 678u);
    /* lengths round up to the FD set; above 64 is refused */
    CHECK(canbus_fd_bits(9, 0, 1, &nb, &db) == 12u);
    CHECK(canbus_fd_bits(33, 0, 1, &nb, &db) == 48u);
    CHECK(canbus_fd_bits(65, 0, 1, &nb, &db) == 0u);

    /* arbitration: three nodes ready at once; the lowest id wins each round */
    canbus_sim_init(&s, &classic, 1);
    memset(&l, 0, sizeof l);
    { canbus_msg_t a = msg(0x181, 1, 0.0), b = msg(0x102, 2, 0.0), c = msg(0x101, 0, 0.0);
      CHECK(canbus_sim_submit(&s, &a) == 0 && canbus_sim_submit(&s, &b) == 0 && canbus_sim_submit(&s, &c) == 0); }
    canbus_sim_run(&s, 1.0, on_done, &l);
    CHECK(l.n == 3u && l.order[0] == 0x101u && l.order[1] == 0x102u && l.order[2] == 0x181u);
    CHECK_NEAR(l.t_end[2], 3 * 135e-6, 1e-12);
    /* no preemption: a low-priority frame on the bus finishes before a higher one queued meanwhile */
    canbus_sim_init(&s, &classic, 1);
    memset(&l, 0, sizeof l);
    { canbus_msg_t a = msg(0x300, 1, 0.0), b = msg(0x100, 2, 1e-6);
      (void)canbus_sim_submit(&s, &a); (void)canbus_sim_submit(&s, &b); }
    canbus_sim_run(&s, 1.0, on_done, &l);
    CHECK(l.n == 2u && l.order[0] == 0x300u && l.order[1] == 0x100u);
    CHECK_NEAR(l.t_start[1], 135e-6, 1e-12);
    /* a node's own queue goes by priority too; a full queue drops and counts */
    canbus_sim_init(&s, &classic, 1);
    memset(&l, 0, sizeof l);
    { canbus_msg_t a = msg(0x205, 3, 0.0), b = msg(0x105, 3, 0.0);
      (void)canbus_sim_submit(&s, &a); (void)canbus_sim_submit(&s, &b); }
    canbus_sim_run(&s, 1.0, on_done, &l);
    CHECK(l.n == 2u && l.order[0] == 0x105u);
    canbus_sim_init(&s, &classic, 1);
    for (n = 0; n < CANBUS_QUEUE_LEN + 3u; n++) { canbus_msg_t a = msg(0x200 + n, 4, 0.0); (void)canbus_sim_submit(&s, &a); }
    CHECK(s.dropped == 3u);

    /* the bench's load: 4 nodes, 1 kHz exchange, local observer, 10 Hz heartbeats, 20 Hz
     * supervisor: (4 * 1010 + 20) * 135 us = 54.8 % of 1 Mbit/s */
    memset(&t, 0, sizeof t);
    t.n_nodes = 4; t.exchange_hz = 1000.0; t.paper_observer = 0; t.heartbeat_hz = 10.0; t.sup_heartbeat_hz = 20.0;
    canbus_plan(&classic, &t, 1.0, &r);
    printf("test_canbus: 4 nodes at 1 kHz on classic CAN 1 Mbit/s: load %.1f %%, STATE latency p50 %.0f us, p99 %.0f us, max %.0f us\n",
           100 * r.load, r.lat_p50_s[0] * 1e6, r.lat_p99_s[0] * 1e6, r.lat_max_s[0] * 1e6);
    CHECK_NEAR(r.offered_load, (4 * 1010 + 20) * 135e-6, 1e-9);
    CHECK(r.load <= 0.60 && r.load > 0.50);
    /* nothing lost, and at the end at most the last round is still queued: the bus keeps up */
    CHECK(r.dropped == 0u && r.backlog_end <= 4.0 + 2.0);
    CHECK(r.lat_max_s[0] <= 5 * 135e-6 + 1e-9); /* at worst behind the 3 other states and a heartbeat */
    /* the largest N that fits 70 % of classic CAN, and of CAN FD (same 8-byte frames) */
    {
        unsigned nc = 0, nf = 0;
        for (n = 1; n < 60; n++) {
            t.n_nodes = n;
            canbus_plan(&classic, &t, 0.2, &r);
            if (r.offered_load <= 0.70) nc = n;
            canbus_plan(&fd, &t, 0.2, &r);
            if (r.offered_load <= 0.70) nf = n;
        }
        printf("test_canbus: largest N within 70 %% at a 1 kHz exchange (local observer): classic %u, CAN FD 1/5 Mbit/s %u\n", nc, nf);
        CHECK(nc == 5u);
        CHECK(nf > nc);
    }
    /* overload: the paper observer doubles the frames; 4 nodes need 109 % and the queues grow */
    t.n_nodes = 4; t.paper_observer = 1;
    canbus_plan(&classic, &t, 0.2, &r);
    printf("test_canbus: overloaded (4 nodes, paper observer, 1 kHz): offered %.0f %%, STATE latency max %.2f ms, %llu dropped\n",
           100 * r.offered_load, r.lat_max_s[0] * 1e3, (unsigned long long)r.dropped);
    CHECK(r.offered_load > 1.0 && r.load > 0.99);
    CHECK(r.lat_max_s[0] > 1e-3 || r.dropped > 0u);
    return MTEST_SUMMARY("test_canbus");
}
