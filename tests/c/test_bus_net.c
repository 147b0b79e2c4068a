/* test_bus_net.c - the SIL field bus (sim/bus/bus_net.c): delivery periods from hand-computed
 * frame ends, arbitration order, per-link delay matrix, neighbour_delay_periods as a floor,
 * loss statistics, queue overflow, determinism (docs/bus.md, "The bus in the SIL loop"). */
#include "bus_net.h"
#include "mtest.h"

#include <stdlib.h>

#define T_S 1e-4 /* a 10 kHz control period */

typedef struct {
    size_t recv[256], send[256];
    uint64_t k[256];
    unsigned n;
    uint64_t now;
} got_t;

static void on_deliver(void *user, size_t receiver, size_t sender, const void *payload)
{
    got_t *g = (got_t *)user;
    uint32_t tag;
    memcpy(&tag, payload, sizeof tag);
    if (g->n < 256u) {
        g->recv[g->n] = receiver;
        g->send[g->n] = sender;
        g->k[g->n] = g->now;
        g->n++;
    }
    (void)tag;
}

static busnet_cfg_t *base_cfg(busnet_kind_t kind, size_t n)
{
    static busnet_cfg_t c;
    size_t i, j;
    memset(&c, 0, sizeof c);
    c.kind = kind;
    c.nominal_bps = 1e6;
    c.data_bps = 5e6;
    c.n_nodes = n;
    c.period_s = T_S;
    c.min_delay_periods = 1u;
    c.frames_per_msg = 1u;
    c.seed = 1u;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) c.link[i][j] = (uint8_t)(i != j);
    return &c;
}

static void run_to(busnet_t *b, got_t *g, uint64_t k_end)
{
    uint64_t k;
    for (k = g->now; k <= k_end; k++) {
        g->now = k;
        busnet_period(b, k, on_deliver, g);
    }
    g->now = k_end + 1u;
}

/* the period at which receiver r got sender s's message (UINT64_MAX: never) */
static uint64_t when(const got_t *g, size_t r, size_t s)
{
    unsigned i;
    for (i = 0; i < g->n; i++)
        if (g->recv[i] == r && g->send[i] == s) return g->k[i];
    return UINT64_MAX;
}

int main(void)
{
    static got_t g;
    busnet_t *b;
    busnet_report_t r;
    uint32_t tag = 0u;
    unsigned i;

    /* classic 1 Mbit/s, three nodes broadcasting at t = 0 in the order 2, 0, 1: arbitration by id
     * (0x101 < 0x102 < 0x103) sends node 0, 1, 2; frames of 135 us end at 135, 270, 405 us: the
     * first period starts at or after them are k = 2, 3, 5 */
    b = busnet_create(base_cfg(BUSNET_CLASSIC, 3));
    CHECK(b != NULL);
    memset(&g, 0, sizeof g);
    busnet_period(b, 0, on_deliver, &g);
    busnet_send(b, 2, 0, 0.0, &tag, sizeof tag);
    busnet_send(b, 0, 0, 0.0, &tag, sizeof tag);
    busnet_send(b, 1, 0, 0.0, &tag, sizeof tag);
    g.now = 1;
    run_to(b, &g, 10);
    CHECK(when(&g, 1, 0) == 2u && when(&g, 2, 0) == 2u);
    CHECK(when(&g, 0, 1) == 3u && when(&g, 2, 1) == 3u);
    CHECK(when(&g, 0, 2) == 5u && when(&g, 1, 2) == 5u);
    CHECK(g.n == 6u);
    busnet_report(b, &r);
    CHECK(r.frames_sent[BUSNET_CLASS_STATE] == 3u);
    CHECK_NEAR(r.frame_latency[BUSNET_CLASS_STATE].max_s, 405e-6, 1e-12);
    CHECK_NEAR(r.frame_latency[BUSNET_CLASS_STATE].p50_s, 270e-6, 1e-12);
    CHECK(r.age_min == 2u && r.age_max == 5u && r.age_hist[2] == 2u && r.age_hist[3] == 2u && r.age_hist[5] == 2u);
    CHECK_NEAR(r.load, 405e-6 / (10 * T_S), 1e-12);
    busnet_free(b);

    /* CAN FD 1/5 Mbit/s: one 8-byte frame's latency is its worst-case frame time (56.6 us, as
     * canbus_frame_time_s computes it and test_canbus checks by hand); delivered at the next period */
    b = busnet_create(base_cfg(BUSNET_FD, 2));
    memset(&g, 0, sizeof g);
    busnet_send(b, 0, 0, 0.0, &tag, sizeof tag);
    g.now = 1;
    run_to(b, &g, 3);
    CHECK(when(&g, 1, 0) == 1u);
    busnet_report(b, &r);
    {
        const canbus_cfg_t fd = {CANBUS_FD, 1e6, 5e6};
        CHECK_NEAR(r.frame_latency[BUSNET_CLASS_STATE].max_s, canbus_frame_time_s(&fd, 8, 0, 1), 1e-12);
    }
    busnet_free(b);

    /* ideal bus, per-link delays: link 1 -> 0 takes 3.5 T (period 4), 0 -> 1 none (period 1) */
    {
        busnet_cfg_t *c = base_cfg(BUSNET_IDEAL, 2);
        c->delay_s[0][1] = 3.5 * T_S;
        b = busnet_create(c);
        memset(&g, 0, sizeof g);
        busnet_send(b, 0, 0, 0.0, &tag, sizeof tag);
        busnet_send(b, 1, 0, 0.0, &tag, sizeof tag);
        g.now = 1;
        run_to(b, &g, 6);
        CHECK(when(&g, 1, 0) == 1u && when(&g, 0, 1) == 4u);
        busnet_free(b);
        /* a delay of exactly 3 periods arrives at a period start: delivered then */
        c->delay_s[0][1] = 3.0 * T_S;
        b = busnet_create(c);
        memset(&g, 0, sizeof g);
        busnet_send(b, 1, 7, 7.0 * T_S, &tag, sizeof tag);
        g.now = 8;
        run_to(b, &g, 12);
        CHECK(when(&g, 0, 1) == 10u);
        busnet_free(b);
        /* neighbour_delay_periods is a floor */
        c->delay_s[0][1] = 0.0;
        c->min_delay_periods = 3u;
        b = busnet_create(c);
        memset(&g, 0, sizeof g);
        busnet_send(b, 1, 0, 0.0, &tag, sizeof tag);
        g.now = 1;
        run_to(b, &g, 5);
        CHECK(when(&g, 0, 1) == 3u);
        busnet_free(b);
    }

    /* jitter: delay 2 T plus uniform [0, 3 T): every message reaches the receiver 2..5 periods
     * after it was sent, and the draws spread over that range */
    {
        busnet_cfg_t *c = base_cfg(BUSNET_IDEAL, 2);
        uint64_t k, seen[8] = {0};
        int inside = 1;
        c->delay_s[1][0] = 2.0 * T_S;
        c->jitter_s = 3.0 * T_S;
        c->link[0][1] = 0u;
        b = busnet_create(c);
        for (k = 0; k < 2000u; k++) {
            busnet_period(b, k, NULL, NULL);
            if (k % 10u == 0u) busnet_send(b, 0, k, (double)k * T_S, &tag, sizeof tag);
        }
        busnet_period(b, 2000u, NULL, NULL);
        busnet_report(b, &r);
        for (i = 0; i < BUSNET_AGE_BINS; i++) {
            if (r.age_hist[i] == 0u) continue;
            if (i < 2u || i > 5u) inside = 0;
            else seen[i] = r.age_hist[i];
        }
        CHECK(inside && r.link_delivered == 200u);
        CHECK(seen[3] > 0u && seen[4] > 0u && seen[5] > 0u);
        busnet_free(b);
    }

    /* a link that is not in the graph carries nothing */
    {
        busnet_cfg_t *c = base_cfg(BUSNET_IDEAL, 3);
        c->link[2][0] = 0u;
        b = busnet_create(c);
        memset(&g, 0, sizeof g);
        busnet_send(b, 0, 0, 0.0, &tag, sizeof tag);
        g.now = 1;
        run_to(b, &g, 2);
        CHECK(when(&g, 1, 0) == 1u && when(&g, 2, 0) == UINT64_MAX && g.n == 1u);
        busnet_free(b);
    }

    /* independent loss 0.3 over 20000 link draws: within 5 binomial standard deviations */
    {
        busnet_cfg_t *c = base_cfg(BUSNET_IDEAL, 2);
        uint64_t k;
        double sd;
        c->loss = 0.3;
        c->seed = 12345u;
        b = busnet_create(c);
        memset(&g, 0, sizeof g);
        for (k = 0; k < 10000u; k++) {
            busnet_period(b, k, NULL, NULL);
            busnet_send(b, 0, k, (double)k * T_S, &tag, sizeof tag);
            busnet_send(b, 1, k, (double)k * T_S, &tag, sizeof tag);
        }
        busnet_period(b, 10001u, NULL, NULL);
        busnet_report(b, &r);
        sd = sqrt(20000.0 * 0.3 * 0.7);
        CHECK(r.link_lost + r.link_delivered == 20000u);
        CHECK_MSG(fabs((double)r.link_lost - 6000.0) <= 5.0 * sd, "lost %llu of 20000", (unsigned long long)r.link_lost);
        busnet_free(b);
    }

    /* a full transmit queue: 40 messages at once from one node, 32 fit */
    b = busnet_create(base_cfg(BUSNET_CLASSIC, 2));
    for (i = 0; i < 40u; i++) busnet_send(b, 0, 0, 0.0, &tag, sizeof tag);
    memset(&g, 0, sizeof g);
    g.now = 1;
    run_to(b, &g, 100);
    busnet_report(b, &r);
    CHECK(r.frames_dropped == 8u && r.link_dropped == 8u && r.link_delivered == 32u);
    /* FIFO among equal ids: the k-th frame ends at 135 k us */
    CHECK(when(&g, 1, 0) == 2u);
    CHECK(g.k[31] == (uint64_t)ceil(32.0 * 135e-6 / T_S - 1e-9));
    busnet_free(b);

    /* determinism: jitter and loss from the seed, the same twice, another seed otherwise */
    {
        static got_t g2, g3;
        int same = 1, differ = 0;
        uint64_t seeds[3] = {7u, 7u, 8u};
        got_t *gs[3] = {&g, &g2, &g3};
        unsigned s, m;
        for (s = 0; s < 3u; s++) {
            busnet_cfg_t *c = base_cfg(BUSNET_CLASSIC, 3);
            uint64_t k;
            c->jitter_s = 5.0 * T_S;
            c->loss = 0.2;
            c->seed = seeds[s];
            b = busnet_create(c);
            memset(gs[s], 0, sizeof *gs[s]);
            for (k = 0; k < 60u; k++) {
                gs[s]->now = k;
                busnet_period(b, k, on_deliver, gs[s]);
                if (k % 10u == 0u && k < 50u)
                    for (m = 0; m < 3u; m++) busnet_send(b, m, k, (double)k * T_S, &tag, sizeof tag);
            }
            busnet_free(b);
        }
        same = g.n == g2.n;
        for (m = 0; same && m < g.n; m++) same = g.k[m] == g2.k[m] && g.recv[m] == g2.recv[m] && g.send[m] == g2.send[m];
        differ = g.n != g3.n;
        for (m = 0; !differ && m < g.n; m++) differ = g.k[m] != g3.k[m] || g.recv[m] != g3.recv[m] || g.send[m] != g3.send[m];
        CHECK(same);
        CHECK(differ);
    }
    {
        uint64_t st = 99u;
        int ok = 1;
        for (i = 0; i < 100000u; i++) {
            const double u = busnet_uniform(&st);
            if (!(u >= 0.0 && u < 1.0)) ok = 0;
        }
        CHECK(ok);
    }
    return MTEST_SUMMARY("test_bus_net");
}
