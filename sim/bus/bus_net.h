/* bus_net.h - the field bus between SIL nodes: the CAN model (canbus_model.h) carrying every
 * node's state broadcasts, then per-link delay, jitter, independent and burst (Gilbert-Elliott)
 * loss, delivered to each receiver at the start of the first control period at or after arrival.
 *
 * Host-side C99 for the SIL runner (sim/sil/sil_run.c) and its tests; heap allocation at init
 * and for the delivery queue (a run's backlog is bounded by its delays). Virtual time only: t_k =
 * k T. Deterministic: one splitmix64 stream from the configured seed, drawn in a fixed order
 * (frame completion order, then receiver index). docs/bus.md, "The bus in the SIL loop".
 */
#ifndef BUS_NET_H
#define BUS_NET_H

#include <stddef.h>
#include <stdint.h>
#include "canbus_model.h"

#define BUSNET_MAX_NODES (CANBUS_MAX_NODES - 1u) /* node ids 1..64; queue 0 is the supervisor */
#define BUSNET_PAYLOAD_MAX 64u
#define BUSNET_AGE_BINS 4096u                    /* ages 0..4094 periods, the last bin: beyond */

typedef enum { BUSNET_IDEAL = 0, BUSNET_CLASSIC = 1, BUSNET_FD = 2 } busnet_kind_t;

typedef struct {
    busnet_kind_t kind;
    double nominal_bps, data_bps;        /* classic / FD arbitration, FD data */
    size_t n_nodes;
    double period_s;                     /* T: the control period */
    unsigned min_delay_periods;          /* a message is delivered no earlier than this many periods after it was sent (>= 1) */
    unsigned frames_per_msg;             /* 1 (STATE) or 2 (STATE_S + STATE: the paper observer) */
    double heartbeat_hz, sup_heartbeat_hz; /* background traffic: each node's STATUS, the supervisor's heartbeat (0 = none) */
    double delay_s[BUSNET_MAX_NODES][BUSNET_MAX_NODES]; /* [i][j]: link j -> i */
    uint8_t link[BUSNET_MAX_NODES][BUSNET_MAX_NODES];   /* 1: i uses j's state (a_ij > 0) */
    double jitter_s, loss, burst_enter, burst_exit, burst_loss;
    uint64_t seed;
} busnet_cfg_t;

/* the message classes on the bus */
enum { BUSNET_CLASS_STATE = 0, BUSNET_CLASS_STATE_S = 1, BUSNET_CLASS_STATUS = 2, BUSNET_CLASS_SUP_HB = 3,
       BUSNET_CLASSES = 4 };

typedef struct {
    double p50_s, p99_s, max_s;
    uint64_t n;
} busnet_pct_t;

typedef struct {
    double simulated_s;
    double load;                          /* busy time / simulated time (0 on the ideal bus) */
    uint64_t frames_sent[BUSNET_CLASSES];
    uint64_t frames_dropped;              /* refused by a full transmit queue */
    busnet_pct_t frame_latency[BUSNET_CLASSES]; /* queued -> end of frame on the bus */
    busnet_pct_t delivery_latency;        /* STATE message, per link: queued -> handed to the receiving core */
    uint64_t msgs_sent;                   /* state messages offered by the nodes */
    uint64_t link_delivered, link_lost, link_dropped, link_pending; /* per link: delivered, lost (loss model), dropped (queue full), still in flight at the end */
    uint64_t age_hist[BUSNET_AGE_BINS];   /* delivered messages by age at delivery: receiver period - sender's tick */
    unsigned age_min, age_max;
    uint64_t backlog_end;                 /* frames still queued at the end */
    int out_of_memory;                    /* a statistic or delivery could not be stored: the figures are incomplete */
} busnet_report_t;

typedef struct busnet busnet_t;

/* Allocates and initialises a bus for cfg (copied). NULL when out of memory or cfg invalid. */
busnet_t *busnet_create(const busnet_cfg_t *cfg);
void busnet_free(busnet_t *b);

/* Node j (0-based) sends a state message stamped with sender period k, queued at t_send_s
 * (within the period, after its step). payload: len <= BUSNET_PAYLOAD_MAX bytes, copied. */
void busnet_send(busnet_t *b, size_t j, uint64_t k, double t_send_s, const void *payload, size_t len);

/* Start of period k: runs the bus up to t_k = k T (background traffic released on the way) and
 * calls deliver(user, receiver, sender, payload) for every message due at period k, in the order
 * of arrival (ties: sender, then sequence). */
typedef void (*busnet_deliver_fn)(void *user, size_t receiver, size_t sender, const void *payload);
void busnet_period(busnet_t *b, uint64_t k, busnet_deliver_fn deliver, void *user);

/* The figures so far (the run's end: after the last busnet_period). */
void busnet_report(const busnet_t *b, busnet_report_t *r);

/* The report as one JSON object (docs/bus.md, "Bus report"); kind: "ideal", "classic", "fd". */
#include <stdio.h>
void busnet_report_json(FILE *f, const busnet_report_t *r, const char *kind, double nominal_bps, double data_bps);
/* One summary line (no newline) into buf. */
void busnet_report_line(char *buf, size_t len, const busnet_report_t *r, const char *kind);

/* Deterministic uniform [0, 1) from a splitmix64 state (exposed for tests). */
double busnet_uniform(uint64_t *state);

#endif
