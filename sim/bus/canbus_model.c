/* canbus_model.c - CAN frame times, arbitration and queueing in virtual time (canbus_model.h). */
#include "canbus_model.h"

#include <string.h>

unsigned canbus_classic_bits(unsigned payload_bytes, int ext_id, int worst)
{
    /* g: the bits exposed to stuffing besides the data: SOF, id, RTR/SRR+IDE(+id ext), r0/r1, DLC,
     * CRC (15); 13: CRC delimiter, ACK slot and delimiter, EOF (7), interframe space (3) */
    const unsigned g = ext_id ? 54u : 34u;
    const unsigned s = payload_bytes > 8u ? 8u : payload_bytes;
    const unsigned stuffed = g + 8u * s;
    return stuffed + 13u + (worst ? (stuffed - 1u) / 4u : 0u);
}

static unsigned fd_length(unsigned n)
{
    static const unsigned len[] = {12u, 16u, 20u, 24u, 32u, 48u, 64u};
    size_t i;
    if (n <= 8u) return n;
    for (i = 0; i < sizeof len / sizeof len[0]; i++)
        if (n <= len[i]) return len[i];
    return 0u;
}

unsigned canbus_fd_bits(unsigned payload_bytes, int ext_id, int worst, unsigned *nominal_bits, unsigned *data_bits)
{
    const unsigned n = fd_length(payload_bytes);
    /* arbitration phase, sent at the nominal rate: SOF, id, RRS/SRR, IDE, (id ext, RRS), FDF,
     * res, BRS */
    const unsigned arb = ext_id ? 36u : 17u;
    /* dynamically stuffed: SOF to the end of the data field (ESI and DLC: 5 bits) */
    const unsigned dyn = arb + 5u + 8u * n;
    const unsigned dyn_stuff = worst ? (dyn - 1u) / 4u : 0u;
    const unsigned arb_stuff = worst ? (arb - 1u) / 4u : 0u;
    /* stuff count (4), CRC-17 up to 16 bytes or CRC-21 above, with a fixed stuff bit before the
     * stuff count and after every 4 bits of it and the CRC: 6 or 7 (ISO 11898-1:2015 10.5) */
    const unsigned crc = n > 16u ? 21u : 17u;
    const unsigned fixed = n > 16u ? 7u : 6u;
    if (payload_bytes > 64u) {
        *nominal_bits = *data_bits = 0u;
        return 0u;
    }
    *nominal_bits = arb + arb_stuff + 13u; /* + CRC delimiter, ACK, ACK delimiter, EOF, IFS */
    *data_bits = 5u + 8u * n + (dyn_stuff - arb_stuff) + 4u + crc + fixed;
    return n;
}

double canbus_frame_time_s(const canbus_cfg_t *c, unsigned payload_bytes, int ext_id, int worst)
{
    if (c->kind == CANBUS_FD) {
        unsigned nb, db;
        canbus_fd_bits(payload_bytes, ext_id, worst, &nb, &db);
        return (double)nb / c->nominal_bps + (double)db / c->data_bps;
    }
    return (double)canbus_classic_bits(payload_bytes, ext_id, worst) / c->nominal_bps;
}

void canbus_sim_init(canbus_sim_t *s, const canbus_cfg_t *cfg, int worst)
{
    memset(s, 0, sizeof *s);
    s->cfg = *cfg;
    s->worst = worst;
}

/* Arbitration compares the identifier bits MSB first; a base-format frame beats an extended
 * one with the same 11 leading bits (its IDE bit is dominant). Compare on a 30-bit key. */
static uint32_t prio_key(const canbus_msg_t *m)
{
    return m->ext ? ((((m->id >> 18) & 0x7FFu) << 19) | (1u << 18) | (m->id & 0x3FFFFu))
                  : ((m->id & 0x7FFu) << 19);
}

int canbus_sim_submit(canbus_sim_t *s, const canbus_msg_t *m)
{
    unsigned node = m->node, n, i;
    if (node >= CANBUS_MAX_NODES) return -1;
    n = s->qn[node];
    if (n >= CANBUS_QUEUE_LEN) {
        s->dropped++;
        return -1;
    }
    /* insert by priority, FIFO among equal ids */
    i = n;
    while (i > 0u && prio_key(&s->q[node][i - 1u]) > prio_key(m)) {
        s->q[node][i] = s->q[node][i - 1u];
        i--;
    }
    s->q[node][i] = *m;
    s->qn[node] = n + 1u;
    return 0;
}

void canbus_sim_run(canbus_sim_t *s, double t_until_s, canbus_done_fn done, void *user)
{
    for (;;) {
        unsigned node, best = CANBUS_MAX_NODES;
        double t_next = -1.0;
        /* the earliest instant at which any queue head is ready, at or after the bus is idle */
        for (node = 0; node < CANBUS_MAX_NODES; node++) {
            unsigned i;
            for (i = 0; i < s->qn[node]; i++) {
                const double t = s->q[node][i].t_queued_s > s->t_s ? s->q[node][i].t_queued_s : s->t_s;
                if (t_next < 0.0 || t < t_next) t_next = t;
            }
        }
        if (t_next < 0.0 || t_next >= t_until_s) {
            if (s->t_s < t_until_s) s->t_s = t_until_s;
            return;
        }
        /* every frame ready at t_next contends: each node offers its highest-priority ready one */
        {
            uint32_t best_key = 0xFFFFFFFFu;
            unsigned best_i = 0u;
            for (node = 0; node < CANBUS_MAX_NODES; node++) {
                unsigned i;
                for (i = 0; i < s->qn[node]; i++) {
                    if (s->q[node][i].t_queued_s <= t_next) {
                        const uint32_t k = prio_key(&s->q[node][i]);
                        if (k < best_key) {
                            best_key = k;
                            best = node;
                            best_i = i;
                        }
                        break; /* the queue is in priority order: its first ready frame is its offer */
                    }
                }
            }
            {
                const canbus_msg_t m = s->q[best][best_i];
                const double dt = canbus_frame_time_s(&s->cfg, m.payload_bytes, m.ext, s->worst);
                unsigned i;
                for (i = best_i; i + 1u < s->qn[best]; i++) s->q[best][i] = s->q[best][i + 1u];
                s->qn[best]--;
                s->t_s = t_next + dt;
                s->busy_s += dt;
                s->sent++;
                if (done) done(user, &m, t_next, s->t_s);
            }
        }
    }
}

/* ---- planned traffic ------------------------------------------------------------------- */
#define HIST_BINS 20000u /* 1 us bins, 20 ms; later ones land in the last bin (max kept apart) */

typedef struct {
    uint32_t hist[CANBUS_CLASSES][HIST_BINS];
    uint64_t n[CANBUS_CLASSES];
    double max_s[CANBUS_CLASSES];
} plan_acc_t;

static void plan_done(void *user, const canbus_msg_t *m, double t_start_s, double t_end_s)
{
    plan_acc_t *a = (plan_acc_t *)user;
    const double lat = t_end_s - m->t_queued_s;
    double bin = lat * 1e6;
    unsigned b = bin >= (double)(HIST_BINS - 1u) ? HIST_BINS - 1u : (unsigned)bin;
    (void)t_start_s;
    a->hist[m->tag][b]++;
    a->n[m->tag]++;
    if (lat > a->max_s[m->tag]) a->max_s[m->tag] = lat;
}

static double percentile(const plan_acc_t *a, unsigned cls, double p)
{
    uint64_t want = (uint64_t)(p * (double)a->n[cls] + 0.999999), seen = 0;
    unsigned b;
    if (a->n[cls] == 0u) return 0.0;
    if (want < 1u) want = 1u;
    for (b = 0; b < HIST_BINS; b++) {
        seen += a->hist[cls][b];
        if (seen >= want) return ((double)b + 1.0) * 1e-6; /* upper edge of the bin */
    }
    return a->max_s[cls];
}

int canbus_sim_submit8(canbus_sim_t *s, uint32_t id, unsigned node, uint32_t tag, double t_s)
{
    canbus_msg_t m;
    m.id = id;
    m.ext = 0u;
    m.payload_bytes = 8u;
    m.node = (uint8_t)node;
    m.tag = tag;
    m.t_queued_s = t_s;
    return canbus_sim_submit(s, &m);
}

static void plan_submit(canbus_sim_t *s, uint32_t id, unsigned node, canbus_class_t cls, double t)
{
    (void)canbus_sim_submit8(s, id, node, (uint32_t)cls, t);
}

void canbus_plan(const canbus_cfg_t *c, const canbus_traffic_t *t, double duration_s, canbus_report_t *r)
{
    static canbus_sim_t sim;
    static plan_acc_t acc;
    const unsigned n = t->n_nodes < CANBUS_MAX_NODES ? t->n_nodes : CANBUS_MAX_NODES - 1u;
    const double frame = canbus_frame_time_s(c, 8u, 0, 1);
    double next_x = 0.0, next_hb = 0.0, next_sup = 0.0;
    unsigned i, k;
    memset(&acc, 0, sizeof acc);
    memset(r, 0, sizeof *r);
    canbus_sim_init(&sim, c, 1);
    r->offered_load = frame * ((double)n * (t->exchange_hz * (t->paper_observer ? 2.0 : 1.0) + t->heartbeat_hz) +
                               t->sup_heartbeat_hz);
    for (;;) {
        /* the next periodic release of any class, in time order (bounded by duration_s) */
        double tn = next_x;
        if (t->heartbeat_hz > 0.0 && next_hb < tn) tn = next_hb;
        if (t->sup_heartbeat_hz > 0.0 && next_sup < tn) tn = next_sup;
        if (tn >= duration_s) break;
        canbus_sim_run(&sim, tn, plan_done, &acc);
        if (tn == next_x) {
            for (i = 1; i <= n; i++) {
                if (t->paper_observer) plan_submit(&sim, (0x3u << 7) | i, i, CANBUS_CLASS_STATE_S, tn);
                plan_submit(&sim, (0x2u << 7) | i, i, CANBUS_CLASS_STATE, tn);
            }
            next_x += 1.0 / t->exchange_hz;
        }
        if (t->heartbeat_hz > 0.0 && tn == next_hb) {
            for (i = 1; i <= n; i++) plan_submit(&sim, (0xEu << 7) | i, i, CANBUS_CLASS_STATUS, tn);
            next_hb += 1.0 / t->heartbeat_hz;
        }
        if (t->sup_heartbeat_hz > 0.0 && tn == next_sup) {
            plan_submit(&sim, 0xEu << 7, 0u, CANBUS_CLASS_SUP_HB, tn);
            next_sup += 1.0 / t->sup_heartbeat_hz;
        }
    }
    canbus_sim_run(&sim, duration_s, plan_done, &acc);
    r->load = sim.busy_s / duration_s;
    if (r->load > 1.0) r->load = 1.0; /* the last frame may end past duration_s */
    r->dropped = sim.dropped;
    for (k = 0; k < (unsigned)CANBUS_CLASSES; k++) {
        r->sent[k] = acc.n[k];
        r->lat_p50_s[k] = percentile(&acc, k, 0.50);
        r->lat_p99_s[k] = percentile(&acc, k, 0.99);
        r->lat_max_s[k] = acc.max_s[k];
    }
    for (i = 0; i < CANBUS_MAX_NODES; i++) r->backlog_end += (double)sim.qn[i];
}
