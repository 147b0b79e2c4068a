/* canbus_model.h - a CAN bus as it really is: frame times at a bitrate, worst-case bit stuffing,
 * ID-priority arbitration, a transmit queue per node, virtual time.
 *
 * Host-side C99, no allocation (fixed tables), used by the SIL runner's planned-load report
 * (`mehas-sil --check --json`, "bus") and by its tests. Frame formats from ISO 11898-1:2015;
 * the worst-case stuffing bound for classic frames is the one of Davis, Burns, Bril and Lukkien,
 * "Controller Area Network (CAN) schedulability analysis: Refuted, revisited and revised",
 * Real-Time Systems 35(3), 2007, eq. (1): C = (g + 8s + 13 + floor((g + 8s - 1)/4)) bit times,
 * g = 34 (11-bit id) or 54 (29-bit id). docs/bus.md derives both formats.
 */
#ifndef CANBUS_MODEL_H
#define CANBUS_MODEL_H

#include <stddef.h>
#include <stdint.h>

typedef enum { CANBUS_CLASSIC = 0, CANBUS_FD = 1 } canbus_kind_t;

typedef struct {
    canbus_kind_t kind;
    double nominal_bps;  /* arbitration (and, classic, the whole frame) bitrate, e.g. 1e6 */
    double data_bps;     /* CAN FD data phase (bit-rate switch), e.g. 5e6; ignored for classic */
} canbus_cfg_t;

/* Classic data frame bits: payload 0..8 bytes; ext_id 0 = 11-bit id; worst = 1 adds the
 * worst-case stuff bits, 0 gives the frame without stuffing. Includes the 3-bit interframe space. */
unsigned canbus_classic_bits(unsigned payload_bytes, int ext_id, int worst);

/* CAN FD frame with bit-rate switch: bits sent at the nominal rate (arbitration phase, from SOF
 * to BRS, plus CRC delimiter, ACK, EOF and interframe space) and at the data rate (ESI, DLC,
 * data, stuff count, CRC with its fixed stuff bits). payload_bytes is rounded up to the next
 * valid FD length (0..8, 12, 16, 20, 24, 32, 48, 64); returns that length, 0 for > 64. */
unsigned canbus_fd_bits(unsigned payload_bytes, int ext_id, int worst, unsigned *nominal_bits, unsigned *data_bits);

/* Duration of one frame [s] on bus c (worst = worst-case stuffing). */
double canbus_frame_time_s(const canbus_cfg_t *c, unsigned payload_bytes, int ext_id, int worst);

/* ---- arbitration and queueing in virtual time ------------------------------------------- */
#define CANBUS_MAX_NODES 65u /* queue 0: the supervisor; 1..64: the nodes */
#define CANBUS_QUEUE_LEN 32u

typedef struct {
    uint32_t id;          /* 11-bit (or 29-bit with ext) identifier: the lower wins arbitration */
    uint8_t ext;
    uint8_t payload_bytes;
    uint8_t node;         /* sender, 0..CANBUS_MAX_NODES-1 */
    uint32_t tag;         /* the caller's (e.g. message class) */
    double t_queued_s;    /* when it entered the sender's transmit queue */
} canbus_msg_t;

/* Called for each frame when its transmission ends (t_start: arbitration won). */
typedef void (*canbus_done_fn)(void *user, const canbus_msg_t *m, double t_start_s, double t_end_s);

typedef struct {
    canbus_cfg_t cfg;
    int worst;                                   /* frame times with worst-case stuffing */
    canbus_msg_t q[CANBUS_MAX_NODES][CANBUS_QUEUE_LEN];
    unsigned qn[CANBUS_MAX_NODES];
    double t_s;                                  /* virtual time: the bus is idle from here */
    double busy_s;                               /* total time the bus carried frames */
    uint64_t sent, dropped;                      /* frames sent; frames refused (queue full) */
} canbus_sim_t;

void canbus_sim_init(canbus_sim_t *s, const canbus_cfg_t *cfg, int worst);

/* Queues m at its sender (a node's queue is ordered by id, as a controller with one mailbox per
 * pending frame sends its highest priority first). Returns 0, or -1 when that queue is full
 * (the frame is dropped and counted). */
int canbus_sim_submit(canbus_sim_t *s, const canbus_msg_t *m);
/* The bench's frames: an 11-bit id with 8 payload bytes, queued by node at t_s. */
int canbus_sim_submit8(canbus_sim_t *s, uint32_t id, unsigned node, uint32_t tag, double t_s);

/* Runs the bus up to t_until_s: whenever the bus is idle and frames are queued (queued no later
 * than that instant), the lowest id among the queue heads wins and is sent to its end. A frame
 * whose transmission starts before t_until_s completes even past it (no preemption on CAN). */
void canbus_sim_run(canbus_sim_t *s, double t_until_s, canbus_done_fn done, void *user);

/* ---- the bench's planned traffic -------------------------------------------------------- */
typedef enum { CANBUS_CLASS_STATE = 0, CANBUS_CLASS_STATE_S = 1, CANBUS_CLASS_STATUS = 2, CANBUS_CLASS_SUP_HB = 3,
               CANBUS_CLASSES = 4 } canbus_class_t;

typedef struct {
    unsigned n_nodes;        /* 1..CANBUS_MAX_NODES-1 (ids 1..n) */
    double exchange_hz;      /* neighbour-state broadcast rate (consensus_rate_hz) */
    int paper_observer;      /* 1: each broadcast is STATE_S + STATE (two frames) */
    double heartbeat_hz;     /* each node's STATUS rate (default 10 Hz) */
    double sup_heartbeat_hz; /* the supervisor's heartbeat rate (default 20 Hz) */
} canbus_traffic_t;

typedef struct {
    double load;                       /* busy time / simulated time */
    double offered_load;               /* what the traffic would need (can exceed 1) */
    uint64_t sent[CANBUS_CLASSES], dropped;
    double lat_p50_s[CANBUS_CLASSES], lat_p99_s[CANBUS_CLASSES], lat_max_s[CANBUS_CLASSES];
    double backlog_end;                /* frames still queued at the end (overload grows it) */
} canbus_report_t;

/* Simulates duration_s of the bench's periodic traffic on bus c (worst-case stuffing, every node
 * broadcasting at the same instant: the worst phasing, which a common START gives) and reports
 * load and per-class latency (queued to end of frame; percentiles at 1 us resolution). */
void canbus_plan(const canbus_cfg_t *c, const canbus_traffic_t *t, double duration_s, canbus_report_t *r);

#endif
