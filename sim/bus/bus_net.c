/* bus_net.c - SIL field bus: CAN model + per-link delay, jitter, loss (bus_net.h). */
#include "bus_net.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* CAN ids as the bench uses them (docs/protocol.md): function code << 7 | node id */
#define ID_STATE(node) ((0x2u << 7) | (uint32_t)(node))
#define ID_STATE_S(node) ((0x3u << 7) | (uint32_t)(node))
#define ID_STATUS(node) ((0xEu << 7) | (uint32_t)(node))
#define ID_SUP_HB (0xEu << 7)
#define TAG_BACKGROUND 0xFFFFFFFFu

/* a state message on its way: its frames on the bus, then per receiver */
typedef struct {
    int used;
    size_t sender;
    uint64_t k;                      /* sender period */
    double t_queued_s;
    unsigned frames_left;            /* frames still queued or on the bus */
    int dropped;                     /* a frame was refused by the full queue */
    double arrival_s[BUSNET_MAX_NODES]; /* per receiver: the latest frame's arrival */
    uint8_t lost[BUSNET_MAX_NODES];
    unsigned char payload[BUSNET_PAYLOAD_MAX];
    size_t len;
} flight_t;

typedef struct {
    uint64_t period;                 /* delivered at the start of this period */
    double arrival_s;
    uint64_t seq;
    size_t receiver, sender;
    uint64_t k_sent;
    double t_queued_s;
    unsigned char payload[BUSNET_PAYLOAD_MAX];
} delivery_t;

typedef struct {
    double *v;
    size_t n, cap;
} dvec_t;

struct busnet {
    busnet_cfg_t cfg;
    canbus_sim_t *sim;
    flight_t *flight;                /* pool of in-flight messages */
    size_t n_flight;
    delivery_t *heap;                /* min-heap by (period, arrival, sender, seq) */
    size_t heap_n, heap_cap;
    uint64_t seq;
    uint64_t rng;
    uint8_t bad[BUSNET_MAX_NODES][BUSNET_MAX_NODES]; /* Gilbert-Elliott state per link */
    double next_status_s, next_sup_s;
    uint64_t k_now;
    dvec_t frame_lat[BUSNET_CLASSES], deliv_lat;
    busnet_report_t r;
    int oom;
};

double busnet_uniform(uint64_t *state)
{
    uint64_t z = (*state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

static void dvec_push(busnet_t *b, dvec_t *d, double x)
{
    if (d->n == d->cap) {
        size_t cap = d->cap ? 2u * d->cap : 1024u;
        double *nv = (double *)realloc(d->v, cap * sizeof *nv);
        if (nv == NULL) {
            b->oom = 1;
            return;
        }
        d->v = nv;
        d->cap = cap;
    }
    d->v[d->n++] = x;
}

busnet_t *busnet_create(const busnet_cfg_t *cfg)
{
    busnet_t *b;
    size_t i;
    if (cfg->n_nodes < 1u || cfg->n_nodes > BUSNET_MAX_NODES || !(cfg->period_s > 0.0) || cfg->frames_per_msg < 1u ||
        cfg->frames_per_msg > 2u)
        return NULL;
    b = (busnet_t *)calloc(1, sizeof *b);
    if (b == NULL) return NULL;
    b->cfg = *cfg;
    if (b->cfg.min_delay_periods < 1u) b->cfg.min_delay_periods = 1u;
    b->sim = (canbus_sim_t *)calloc(1, sizeof *b->sim);
    b->n_flight = cfg->n_nodes * CANBUS_QUEUE_LEN + 1u; /* each unfinished message holds a queued frame */
    b->flight = (flight_t *)calloc(b->n_flight, sizeof *b->flight);
    if (b->sim == NULL || b->flight == NULL) {
        busnet_free(b);
        return NULL;
    }
    {
        canbus_cfg_t c;
        c.kind = cfg->kind == BUSNET_FD ? CANBUS_FD : CANBUS_CLASSIC;
        c.nominal_bps = cfg->nominal_bps;
        c.data_bps = cfg->data_bps;
        canbus_sim_init(b->sim, &c, 1);
    }
    b->rng = cfg->seed;
    b->r.age_min = BUSNET_AGE_BINS;
    for (i = 0; i < BUSNET_CLASSES; i++) b->frame_lat[i].n = 0;
    return b;
}

void busnet_free(busnet_t *b)
{
    size_t i;
    if (b == NULL) return;
    for (i = 0; i < BUSNET_CLASSES; i++) free(b->frame_lat[i].v);
    free(b->deliv_lat.v);
    free(b->heap);
    free(b->flight);
    free(b->sim);
    free(b);
}

static int del_less(const delivery_t *a, const delivery_t *c)
{
    if (a->period != c->period) return a->period < c->period;
    if (a->arrival_s != c->arrival_s) return a->arrival_s < c->arrival_s;
    if (a->sender != c->sender) return a->sender < c->sender;
    return a->seq < c->seq;
}

static void heap_push(busnet_t *b, const delivery_t *d)
{
    size_t i;
    if (b->heap_n == b->heap_cap) {
        size_t cap = b->heap_cap ? 2u * b->heap_cap : 256u;
        delivery_t *nh = (delivery_t *)realloc(b->heap, cap * sizeof *nh);
        if (nh == NULL) {
            b->oom = 1;
            return;
        }
        b->heap = nh;
        b->heap_cap = cap;
    }
    i = b->heap_n++;
    b->heap[i] = *d;
    while (i > 0u) {
        size_t p = (i - 1u) / 2u;
        if (!del_less(&b->heap[i], &b->heap[p])) break;
        {
            delivery_t t = b->heap[p];
            b->heap[p] = b->heap[i];
            b->heap[i] = t;
        }
        i = p;
    }
}

static void heap_pop(busnet_t *b, delivery_t *out)
{
    size_t i = 0;
    *out = b->heap[0];
    b->heap[0] = b->heap[--b->heap_n];
    for (;;) {
        size_t l = 2u * i + 1u, r = l + 1u, m = i;
        if (l < b->heap_n && del_less(&b->heap[l], &b->heap[m])) m = l;
        if (r < b->heap_n && del_less(&b->heap[r], &b->heap[m])) m = r;
        if (m == i) break;
        {
            delivery_t t = b->heap[m];
            b->heap[m] = b->heap[i];
            b->heap[i] = t;
        }
        i = m;
    }
}

/* One frame of message f reached the end of its transmission at t_end_s: per receiving link,
 * loss (Gilbert-Elliott state first, then the independent loss) and delay + jitter. */
static void frame_arrived(busnet_t *b, flight_t *f, double t_end_s)
{
    const busnet_cfg_t *c = &b->cfg;
    size_t i;
    const size_t j = f->sender;
    for (i = 0; i < c->n_nodes; i++) {
        double a;
        int lost = 0;
        if (i == j || !c->link[i][j]) continue;
        if (c->burst_enter > 0.0) {
            /* the link's chain moves once per frame, then the frame sees the state's loss */
            const double u = busnet_uniform(&b->rng);
            if (b->bad[i][j]) {
                if (u < c->burst_exit) b->bad[i][j] = 0u;
            } else if (u < c->burst_enter) {
                b->bad[i][j] = 1u;
            }
            if (b->bad[i][j] && busnet_uniform(&b->rng) < c->burst_loss) lost = 1;
        }
        if (c->loss > 0.0 && busnet_uniform(&b->rng) < c->loss) lost = 1;
        a = t_end_s + c->delay_s[i][j];
        if (c->jitter_s > 0.0) a += c->jitter_s * busnet_uniform(&b->rng);
        if (lost) f->lost[i] = 1u;
        if (a > f->arrival_s[i]) f->arrival_s[i] = a;
    }
}

static void flight_finish(busnet_t *b, flight_t *f)
{
    const busnet_cfg_t *c = &b->cfg;
    size_t i;
    const size_t j = f->sender;
    for (i = 0; i < c->n_nodes; i++) {
        delivery_t d;
        double p;
        if (i == j || !c->link[i][j]) continue;
        if (f->dropped) {
            b->r.link_dropped++;
            continue;
        }
        if (f->lost[i]) {
            b->r.link_lost++;
            continue;
        }
        /* the first period start at or after arrival (a 1e-9 period tolerance absorbs rounding in k T) */
        p = ceil(f->arrival_s[i] / c->period_s - 1e-9);
        d.period = f->k + c->min_delay_periods;
        if (p > (double)d.period) d.period = (uint64_t)p;
        d.arrival_s = f->arrival_s[i];
        d.seq = b->seq++;
        d.receiver = i;
        d.sender = j;
        d.k_sent = f->k;
        d.t_queued_s = f->t_queued_s;
        memcpy(d.payload, f->payload, f->len);
        heap_push(b, &d);
    }
    f->used = 0;
}

static void on_frame_done(void *user, const canbus_msg_t *m, double t_start_s, double t_end_s)
{
    busnet_t *b = (busnet_t *)user;
    unsigned cls;
    (void)t_start_s;
    switch (m->id >> 7) {
    case 0x2u: cls = BUSNET_CLASS_STATE; break;
    case 0x3u: cls = BUSNET_CLASS_STATE_S; break;
    default: cls = (m->id & 0x7Fu) == 0u ? BUSNET_CLASS_SUP_HB : BUSNET_CLASS_STATUS; break;
    }
    b->r.frames_sent[cls]++;
    dvec_push(b, &b->frame_lat[cls], t_end_s - m->t_queued_s);
    if (m->tag != TAG_BACKGROUND && m->tag < b->n_flight) {
        flight_t *f = &b->flight[m->tag];
        frame_arrived(b, f, t_end_s);
        if (--f->frames_left == 0u) flight_finish(b, f);
    }
}

static int submit(busnet_t *b, uint32_t id, unsigned queue, uint32_t tag, double t_s)
{
    return canbus_sim_submit8(b->sim, id, queue, tag, t_s);
}

void busnet_send(busnet_t *b, size_t j, uint64_t k, double t_send_s, const void *payload, size_t len)
{
    flight_t *f = NULL;
    size_t s, i;
    if (j >= b->cfg.n_nodes || len > BUSNET_PAYLOAD_MAX) return;
    b->r.msgs_sent++;
    for (s = 0; s < b->n_flight; s++) {
        if (!b->flight[s].used) {
            f = &b->flight[s];
            break;
        }
    }
    if (f == NULL) { /* cannot happen: each unfinished message holds a frame in a 32-deep queue */
        b->oom = 1;
        return;
    }
    memset(f, 0, sizeof *f);
    f->used = 1;
    f->sender = j;
    f->k = k;
    f->t_queued_s = t_send_s;
    memcpy(f->payload, payload, len);
    f->len = len;
    for (i = 0; i < b->cfg.n_nodes; i++) f->arrival_s[i] = t_send_s;
    if (b->cfg.kind == BUSNET_IDEAL) {
        /* no bitrate, no arbitration: the message "ends" when sent, then the link model */
        frame_arrived(b, f, t_send_s);
        flight_finish(b, f);
        return;
    }
    {
        const unsigned q = (unsigned)j + 1u;
        if (b->cfg.frames_per_msg == 2u) {
            if (submit(b, ID_STATE_S(q), q, (uint32_t)s, t_send_s) == 0) f->frames_left++;
            else f->dropped = 1;
        }
        if (submit(b, ID_STATE(q), q, (uint32_t)s, t_send_s) == 0) f->frames_left++;
        else f->dropped = 1;
        if (f->frames_left == 0u) flight_finish(b, f);
    }
}

void busnet_period(busnet_t *b, uint64_t k, busnet_deliver_fn deliver, void *user)
{
    const busnet_cfg_t *c = &b->cfg;
    const double t = (double)k * c->period_s;
    b->k_now = k;
    if (c->kind != BUSNET_IDEAL) {
        /* background traffic released up to t_k, in time order with the run of the bus */
        for (;;) {
            double tn = t;
            int which = 0;
            if (c->heartbeat_hz > 0.0 && b->next_status_s < tn) {
                tn = b->next_status_s;
                which = 1;
            }
            if (c->sup_heartbeat_hz > 0.0 && b->next_sup_s < tn) {
                tn = b->next_sup_s;
                which = 2;
            }
            if (which == 0) break;
            canbus_sim_run(b->sim, tn, on_frame_done, b);
            if (which == 1) {
                size_t i;
                for (i = 0; i < c->n_nodes; i++) (void)submit(b, ID_STATUS(i + 1u), (unsigned)i + 1u, TAG_BACKGROUND, tn);
                b->next_status_s += 1.0 / c->heartbeat_hz;
            } else {
                (void)submit(b, ID_SUP_HB, 0u, TAG_BACKGROUND, tn);
                b->next_sup_s += 1.0 / c->sup_heartbeat_hz;
            }
        }
        canbus_sim_run(b->sim, t, on_frame_done, b);
    }
    while (b->heap_n > 0u && b->heap[0].period <= k) {
        delivery_t d;
        uint64_t age;
        heap_pop(b, &d);
        age = k - d.k_sent;
        b->r.age_hist[age < BUSNET_AGE_BINS - 1u ? age : BUSNET_AGE_BINS - 1u]++;
        if (age < b->r.age_min) b->r.age_min = (unsigned)age;
        if (age > b->r.age_max) b->r.age_max = age < 0xFFFFFFFFu ? (unsigned)age : 0xFFFFFFFFu;
        b->r.link_delivered++;
        dvec_push(b, &b->deliv_lat, t - d.t_queued_s);
        if (deliver != NULL) deliver(user, d.receiver, d.sender, d.payload);
    }
}

static int cmp_double(const void *a, const void *c)
{
    const double x = *(const double *)a, y = *(const double *)c;
    return (x > y) - (x < y);
}

/* nearest-rank percentiles of a copy of d */
static void percentiles(const dvec_t *d, busnet_pct_t *p)
{
    double *v;
    memset(p, 0, sizeof *p);
    p->n = d->n;
    if (d->n == 0u) return;
    v = (double *)malloc(d->n * sizeof *v);
    if (v == NULL) return;
    memcpy(v, d->v, d->n * sizeof *v);
    qsort(v, d->n, sizeof *v, cmp_double);
    {
        size_t i50 = (size_t)ceil(0.50 * (double)d->n), i99 = (size_t)ceil(0.99 * (double)d->n);
        p->p50_s = v[(i50 ? i50 : 1u) - 1u];
        p->p99_s = v[(i99 ? i99 : 1u) - 1u];
        p->max_s = v[d->n - 1u];
    }
    free(v);
}

void busnet_report(const busnet_t *b, busnet_report_t *r)
{
    size_t i, f;
    *r = b->r;
    r->simulated_s = (double)b->k_now * b->cfg.period_s;
    r->load = r->simulated_s > 0.0 ? b->sim->busy_s / r->simulated_s : 0.0;
    if (r->load > 1.0) r->load = 1.0; /* the last frame may end past the last period start */
    r->frames_dropped = b->sim->dropped;
    for (i = 0; i < BUSNET_CLASSES; i++) percentiles(&b->frame_lat[i], &r->frame_latency[i]);
    percentiles(&b->deliv_lat, &r->delivery_latency);
    r->backlog_end = 0u;
    for (i = 0; i < CANBUS_MAX_NODES; i++) r->backlog_end += b->sim->qn[i];
    r->link_pending = b->heap_n;
    for (f = 0; f < b->n_flight; f++) {
        if (!b->flight[f].used) continue;
        for (i = 0; i < b->cfg.n_nodes; i++)
            if (i != b->flight[f].sender && b->cfg.link[i][b->flight[f].sender]) r->link_pending++;
    }
    if (r->age_min == BUSNET_AGE_BINS) r->age_min = 0u;
    r->out_of_memory = b->oom;
}

static const char *const class_name[BUSNET_CLASSES] = {"STATE", "STATE_S", "STATUS", "SUP_HB"};

static void pct_json(FILE *f, const busnet_pct_t *p)
{
    fprintf(f, "{\"n\": %llu, \"p50\": %.9g, \"p99\": %.9g, \"max\": %.9g}", (unsigned long long)p->n, p->p50_s,
            p->p99_s, p->max_s);
}

void busnet_report_json(FILE *f, const busnet_report_t *r, const char *kind, double nominal_bps, double data_bps)
{
    size_t c, a, first = 1;
    fprintf(f, "{\"kind\": \"%s\", \"bitrate_bps\": %.9g, \"data_bitrate_bps\": %.9g, \"simulated_s\": %.9g, \"load\": %.9g,\n",
            kind, nominal_bps, data_bps, r->simulated_s, r->load);
    fputs(" \"frames\": {", f);
    for (c = 0; c < BUSNET_CLASSES; c++) {
        fprintf(f, "%s\"%s\": {\"sent\": %llu, \"latency_s\": ", c ? ", " : "", class_name[c],
                (unsigned long long)r->frames_sent[c]);
        pct_json(f, &r->frame_latency[c]);
        fputc('}', f);
    }
    fprintf(f, "},\n \"frames_dropped\": %llu, \"backlog_end\": %llu,\n", (unsigned long long)r->frames_dropped,
            (unsigned long long)r->backlog_end);
    fprintf(f, " \"messages_sent\": %llu, \"links\": {\"delivered\": %llu, \"lost\": %llu, \"dropped\": %llu, \"pending\": %llu},\n",
            (unsigned long long)r->msgs_sent, (unsigned long long)r->link_delivered, (unsigned long long)r->link_lost,
            (unsigned long long)r->link_dropped, (unsigned long long)r->link_pending);
    fputs(" \"delivery_latency_s\": ", f);
    pct_json(f, &r->delivery_latency);
    fprintf(f, ",\n \"age_periods\": {\"min\": %u, \"max\": %u, \"hist\": {", r->age_min, r->age_max);
    for (a = 0; a < BUSNET_AGE_BINS; a++) {
        if (r->age_hist[a] == 0u) continue;
        fprintf(f, "%s\"%s%zu\": %llu", first ? "" : ", ", a == BUSNET_AGE_BINS - 1u ? ">=" : "", a,
                (unsigned long long)r->age_hist[a]);
        first = 0;
    }
    fprintf(f, "}},\n \"out_of_memory\": %s}\n", r->out_of_memory ? "true" : "false");
}

void busnet_report_line(char *buf, size_t len, const busnet_report_t *r, const char *kind)
{
    (void)snprintf(buf, len,
                   "bus %s: load %.1f %%, STATE frame latency p50 %.0f us p99 %.0f us max %.0f us; delivery p50 %.0f us "
                   "p99 %.0f us max %.0f us; links delivered %llu lost %llu dropped %llu; frames dropped %llu",
                   kind, 100.0 * r->load, 1e6 * r->frame_latency[BUSNET_CLASS_STATE].p50_s,
                   1e6 * r->frame_latency[BUSNET_CLASS_STATE].p99_s, 1e6 * r->frame_latency[BUSNET_CLASS_STATE].max_s,
                   1e6 * r->delivery_latency.p50_s, 1e6 * r->delivery_latency.p99_s, 1e6 * r->delivery_latency.max_s,
                   (unsigned long long)r->link_delivered, (unsigned long long)r->link_lost,
                   (unsigned long long)r->link_dropped, (unsigned long long)r->frames_dropped);
}
