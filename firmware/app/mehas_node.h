/* mehas_node.h - the node application: the protocol, the state machine and the core, wired.
 *
 * Portable C99 like the core (no OS, no malloc, no clock reads, no floating-point code): the port
 * passes every received frame, the time and each control period in, and sends the frames this
 * layer queues. The Linux port (firmware/port/linux/mehas_node_main.c) drives it from SocketCAN
 * or UDP; an MCU port would drive it from its CAN ISR and timer.
 *
 *   BOOT -> IDLE            init done, parameters loaded (settable only in IDLE)
 *   IDLE -> ARMED           RUN_CMD ARM: the core is configured from the parameter set
 *   ARMED -> RUNNING        RUN_CMD START with the armed run id; runs from period t0 on
 *   RUNNING/ARMED -> IDLE   RUN_CMD STOP
 *   any -> FAULT            ESTOP (any ESTOP frame with a good CRC, whatever its counter),
 *                           supervisor heartbeat lost (ARMED/RUNNING, on by default), core error,
 *                           configure rejected, sensor timeout, neighbour lost (policy "fault"),
 *                           no neighbour left (policy "continue"), bus-off, transmit blocked.
 *                           The valve goes to 0 V at once. docs/node.md has the fault table.
 *   FAULT -> IDLE           RUN_CMD RESET_FAULT (refused for a bus fault while the bus is off)
 *
 * Supervisor sessions: every supervisor process picks a random session id, carried by its
 * heartbeat. A heartbeat with a new session id restarts the receive-counter tracking of the
 * supervisor's frames (RUN_CMD, PARAM_REQ, ESTOP, heartbeat), so a second process, whose
 * counters start at 0 again, is never dropped as "repeated". While ARMED or RUNNING only the
 * heartbeats of the session that armed the node, carrying the armed run id, count.
 */
#ifndef MEHAS_NODE_H
#define MEHAS_NODE_H

#include <stdint.h>

#include "mehas/mehas.h"
#include "mehas_core_vt.h"
#include "mehas_proto.h"

/* Node-level parameters, ids from 64 on (the core's are 0..MEHAS_PARAM_COUNT-1). */
typedef enum {
    MEHAS_NPARAM_HEARTBEAT_PERIOD_MS = 64, /* int 10..10000, default 100 */
    MEHAS_NPARAM_SUP_TIMEOUT_MS = 65,      /* int 0..60000, default 0 = no supervisor required */
    MEHAS_NPARAM_SENSOR_TIMEOUT_MS = 66,   /* int 1..60000, default 50 (real-time mode) */
    MEHAS_NPARAM_LOCKSTEP_WAIT_MS = 67,    /* int 0..60000, default 500: wait for due neighbour states */
    MEHAS_NPARAM_ON_NBR_LOSS = 68,         /* int 0..1, default 0: MEHAS_NBR_LOSS_* */
    MEHAS_NPARAM_END = 69,
    MEHAS_NPARAM_NV_STATUS = 96            /* read-only: MEHAS_NV_* (why the stored set is or is not in use) */
} mehas_nparam_id_t;

/* Where the parameter set in use came from (node parameter nv_status; STATUS nv_fallback is 1
 * for every code but MEHAS_NV_STORED). */
#define MEHAS_NV_STORED 0u      /* a stored record, validated like a parameter write */
#define MEHAS_NV_EMPTY 1u       /* nothing stored (every slot erased): the built-in or given set */
#define MEHAS_NV_CORRUPT 2u     /* no slot holds an intact record (magic, length or CRC-32 wrong) */
#define MEHAS_NV_VERSION 3u     /* an intact record of another format version */
#define MEHAS_NV_REJECTED 4u    /* an intact record with a value a parameter write refuses */
#define MEHAS_NV_READ_FAILED 5u /* the storage could not be read */
#define MEHAS_NV_NO_STORE 6u    /* no storage: the set the port started with (e.g. --scenario) */

/* What a node does when a configured neighbour's data is older than nbr_timeout_us (the
 * scenario's [safety] on_neighbour_loss; docs/node.md explains what the theory covers). */
#define MEHAS_NBR_LOSS_FAULT 0u    /* FAULT with MEHAS_FAULT_NBR_LOST(id), valve safe */
#define MEHAS_NBR_LOSS_CONTINUE 1u /* consensus over the remaining neighbours; FAULT
                                    * MEHAS_FAULT_NBR_ISOLATED when none is left */

/* The supervisor-heartbeat timeout when nothing else is configured [ms]. */
#define MEHAS_NODE_SUP_TIMEOUT_DEFAULT_MS 500u

typedef struct {
    uint32_t heartbeat_period_ms;
    uint32_t sup_timeout_ms;
    uint32_t sensor_timeout_ms;
    uint32_t lockstep_wait_ms;
    uint32_t on_nbr_loss;
} mehas_node_cfg_t;

#define MEHAS_NODE_BUS_FIELD 0u
#define MEHAS_NODE_BUS_IO 1u
#define MEHAS_NODE_OUT_MAX 8u

typedef struct {
    uint8_t n;
    uint8_t bus[MEHAS_NODE_OUT_MAX];
    mehas_frame_t f[MEHAS_NODE_OUT_MAX];
} mehas_node_out_t;

/* Storage hooks (save/restore of the parameter set); may be NULL (then SAVE/RESTORE nack). */
typedef struct {
    int (*save)(void *user, const mehas_params_t *p, const mehas_node_cfg_t *c);
    int (*load)(void *user, mehas_params_t *p, mehas_node_cfg_t *c);
    void *user;
} mehas_node_storage_t;

typedef struct {
    const mehas_core_vt_t *core;
    void *ctl;                      /* core instance memory, core->ctl_size bytes */
    mehas_node_storage_t storage;
    uint8_t node_id;
    uint8_t state;                  /* mehas_node_state_t */
    uint8_t fault;                  /* mehas_fault_t */
    uint8_t estop_reason;
    uint16_t run_id;
    uint32_t t0_tick;
    uint32_t k;                     /* run-relative period of the last step */
    uint8_t stepped;                /* at least one step in this run */
    mehas_params_t params;
    mehas_node_cfg_t cfg;
    /* transmit counters */
    uint8_t ctr_state, ctr_state_s, ctr_status, ctr_param_rsp;
    /* receive tracking */
    mehas_rx_track_t trk_state[128], trk_state_s[128];
    mehas_rx_track_t trk_run_cmd, trk_sup_hb, trk_param_req, trk_sens_a, trk_sens_b;
    mehas_rx_stats_t rx_field, rx_io;
    uint32_t nbr_seen_k[128];       /* run tick of the latest complete STATE per node id (+1; 0 = none) */
    /* States not yet old enough to use, per configured neighbour slot: two deep, because in
     * lockstep a neighbour can be one period ahead of us when its frames arrive. */
    uint8_t n_nbr_ids;
    uint8_t nbr_ids[MEHAS_MAX_NEIGHBOURS];
    mehas_state_msg_t pending[MEHAS_MAX_NEIGHBOURS][2];
    uint8_t pending_n[MEHAS_MAX_NEIGHBOURS];
    uint8_t any_pending;            /* some pending_n[] != 0 (a period without one skips the scan) */
    /* STATE + STATE_S pairing by counter (either may come first; a CAN controller that sends
     * by id priority sends STATE first), per neighbour slot; counter 15 = none held. The two
     * halves also have to name the same period (tick), so a half left over from a broadcast 15
     * broadcasts back never pairs with a new one. */
    mehas_state_msg_t half_state[MEHAS_MAX_NEIGHBOURS];
    int32_t half_s[MEHAS_MAX_NEIGHBOURS];
    uint32_t half_s_tick[MEHAS_MAX_NEIGHBOURS];
    uint8_t half_state_ctr[MEHAS_MAX_NEIGHBOURS], half_s_ctr[MEHAS_MAX_NEIGHBOURS];
    uint32_t unpaired;              /* STATE or STATE_S replaced before its partner came */
    uint64_t last_status_us, armed_us;
    /* the supervisor timeout runs from here: the latest counted heartbeat or ARM, whichever is
     * later (a heartbeat from before ARM does not count against us); kept where those change */
    uint64_t sup_ref_us;
    uint16_t sup_session;           /* session id of the latest supervisor heartbeat (0: none) */
    uint16_t armed_session;         /* the session current when the node was armed */
    uint8_t nbr_fault_armed;        /* neighbour-loss checks active (after nbr_timeout from t0) */
    uint8_t bus_state;              /* MEHAS_BUS_STATE_*, as the port last reported it */
    uint32_t tx_blocked_periods;    /* as the port last reported it */
    uint8_t nv_status;              /* MEHAS_NV_*, set by the port at boot */
    mehas_output_t last_out;
    uint32_t periods_run, state_frames_tx, state_frames_rx;
    /* Integers decoded from params when the set changes (init, a parameter write, RESTORE,
     * DEFAULTS), not per period or frame: params changes only through these functions. */
    uint32_t period_us;             /* MEHAS_PARAM_PERIOD_US (1000 if the set had none) */
    uint32_t divider;               /* MEHAS_PARAM_CONSENSUS_DIVIDER (>= 1) */
    uint32_t nbr_arm_k;             /* neighbour-loss checks from run period > this on */
    uint8_t nbr_arm_never;          /* nbr_timeout_us not an integer: never armed */
    uint8_t paper_observer;         /* MEHAS_PARAM_OBSERVER == 0 (STATE_S pairs with STATE) */
    uint8_t n_cfg_nbrs;             /* the configured neighbours (mehas_node_neighbours) */
    uint8_t cfg_nbr_ids[MEHAS_MAX_NEIGHBOURS];
    uint32_t bcast_k;               /* the run period of the last STATE broadcast, */
    uint8_t bcast_ctr;              /* its frame counter (bcast_k / divider) % MEHAS_COUNTER_MOD */
    uint8_t bcast_valid;            /* and whether there was one in this run */
    /* The receive side of a run, kept so a STATE frame costs no search and no division:
     * nbr_slot_of[id] is node id's slot in nbr_ids (0xFF: not a neighbour; set at START), and
     * rx_tick_now = (stepped ? k + 1 : 0), the period a frame's counter is read against, with
     * rx_b = rx_tick_now / divider, rx_phase = rx_tick_now % divider, rx_bm = rx_b % 15. */
    uint8_t nbr_slot_of[128];
    uint32_t rx_tick_now, rx_b, rx_phase;
    uint8_t rx_bm;
    /* Set while a port that writes the valve itself calls mehas_node_period (mehas_node_loop:
     * the DAC); 0 (the default after init) queues the IO_VALVE frame each period for the I/O
     * bus (the HIL and PIL stand-in). */
    uint8_t no_valve_frame;
} mehas_node_t;

/* BOOT -> IDLE with `params` (or defaults when NULL) and node id. ctl_mem: core->ctl_size bytes. */
int mehas_node_init(mehas_node_t *n, const mehas_core_vt_t *core, void *ctl_mem, uint8_t node_id,
                    const mehas_params_t *params, const mehas_node_cfg_t *cfg, uint64_t now_us);

void mehas_node_cfg_default(mehas_node_cfg_t *c);

/* Handles one received field-bus frame at now_us; may queue responses in out. */
void mehas_node_on_field_frame(mehas_node_t *n, const mehas_frame_t *f, uint64_t now_us, mehas_node_out_t *out);

/* mehas_node_on_field_frame for a frame with (f->id >> 7) == MEHAS_FN_STATE (queues nothing),
 * inline (below) so that a port's receive loop handles the frame of every consensus period
 * without a call: the E2E check, the unpack and the on-time delivery to the core. */
static inline void mehas_node_on_state_frame(mehas_node_t *n, const mehas_frame_t *f);

/* Checks one received I/O-bus frame. Returns 1 for this node's IO_SENS_A, 2 for IO_SENS_B
 * (accepted, payload decoded into s), 0 otherwise (dropped or not ours). */
int mehas_node_on_io_frame(mehas_node_t *n, const mehas_frame_t *f, mehas_sensors_t *s);

/* One control period: k_run is the period index relative to the run's t0 (tick - t0). Steps
 * the core when RUNNING, queues STATE_S/STATE when due, and returns the valve command (0 V
 * unless RUNNING). io_counter: counter for the IO_VALVE frame (echo of the sensor pair), which
 * is queued unless n->no_valve_frame is set. */
int32_t mehas_node_period(mehas_node_t *n, uint32_t k_run, const mehas_sensors_t *s, uint64_t now_us,
                          uint8_t io_counter, mehas_node_out_t *out);

/* mehas_node_period without the IO_VALVE frame (whatever no_valve_frame says), for a port that
 * writes the command to the valve itself (mehas_node_loop: the DAC). */
int32_t mehas_node_step_period(mehas_node_t *n, uint32_t k_run, const mehas_sensors_t *s, mehas_node_out_t *out);

/* Time-driven work: heartbeat emission, supervisor-heartbeat timeout. Call often (>= 100 Hz). */
void mehas_node_poll(mehas_node_t *n, uint64_t now_us, mehas_node_out_t *out);
/* The same, inline (below), for a port's loop that calls it every period. */
static inline void mehas_node_poll_inline(mehas_node_t *n, uint64_t now_us, mehas_node_out_t *out);

/* Enters FAULT with `fault` (valve safe, STATUS queued). */
void mehas_node_fault(mehas_node_t *n, uint8_t fault, mehas_node_out_t *out);

/* Periods in a row with a refused field-bus transmission after which an ARMED or RUNNING node
 * faults (MEHAS_FAULT_TX_BLOCKED): 10 periods, 1 ms at 10 kHz, 10 ms at 1 kHz. */
#define MEHAS_TX_BLOCKED_PERIODS 10u

/* Once per period from the port's loop: the field-bus controller state (MEHAS_BUS_STATE_*,
 * mehas_proto.h) and the number of periods in a row in which a transmission was refused (0 when
 * the last period sent everything). Bus-off, or tx_blocked_periods >= MEHAS_TX_BLOCKED_PERIODS,
 * while ARMED or RUNNING faults the node with the valve safe. A RESET_FAULT of such a fault is
 * refused while the bus is still off or the last period still failed to send. */
void mehas_node_bus_state(mehas_node_t *n, uint8_t bus_state, uint32_t tx_blocked_periods, mehas_node_out_t *out);
/* The same, inline (below), for a port's loop that calls it every period. */
static inline void mehas_node_bus_state_inline(mehas_node_t *n, uint8_t bus_state, uint32_t tx_blocked_periods,
                                               mehas_node_out_t *out);

/* Whether, in lockstep, the STATE of neighbour slot `id` for run period `k_due` has arrived. */
int mehas_node_has_state(const mehas_node_t *n, uint8_t id, uint32_t k_due);

/* Configured neighbour ids (from the parameter set), for lockstep waiting. Returns count. */
uint32_t mehas_node_neighbours(const mehas_node_t *n, uint8_t ids[MEHAS_MAX_NEIGHBOURS]);

/* Parameter access used by PARAM_REQ and by ports: id < MEHAS_PARAM_COUNT is the core's set,
 * 64.. the node's. Write only in IDLE (MEHAS_ERR_STATE otherwise). */
int mehas_node_param_write(mehas_node_t *n, uint32_t id, uint32_t index, uint32_t value_f32);
/* The validation and store of a parameter write, on a set outside a node (the node id is refused
 * like in a write): a stored record is loaded through this, value by value. */
int mehas_node_param_apply(mehas_params_t *p, mehas_node_cfg_t *c, uint32_t id, uint32_t index, uint32_t value_f32);
/* The read side of that (no nv_status: it is the node's, not the set's). */
int mehas_node_param_get(const mehas_params_t *p, const mehas_node_cfg_t *c, uint32_t id, uint32_t index, uint32_t *value_f32);
int mehas_node_param_read(const mehas_node_t *n, uint32_t id, uint32_t index, uint32_t *value_f32);

/* The control period T [us] (from the parameter set; integer code). */
uint32_t mehas_node_period_us(const mehas_node_t *n);
/* Run-relative consensus divider (from the parameter set). */
uint32_t mehas_node_divider(const mehas_node_t *n);

/* ---- the STATE path, inline (mehas_node_on_state_frame) ------------------------------------ */
#if defined(__GNUC__)
#define MEHAS_NODE_INLINE_ __attribute__((always_inline))
#else
#define MEHAS_NODE_INLINE_
#endif

/* mehas_state_tick(ctr, rx_tick_now, divider) from the kept quotients (ctr < 15, E2E-checked):
 * the period of the broadcast a STATE/STATE_S counter names. */
static inline MEHAS_NODE_INLINE_ uint32_t mehas_node_rx_tick_(const mehas_node_t *n, uint32_t ctr)
{
    const uint32_t bm = n->rx_bm;
    const uint32_t age = (bm >= ctr) ? bm - ctr : bm + MEHAS_COUNTER_MOD - ctr;
    return (n->rx_b - age) * n->divider;
}

/* Internal (mehas_node.c): a checked neighbour STATE m of configured slot `slot` and counter ctr
 * that is not delivered on time at once: paired with its STATE_S, or held back. */
void mehas_node_state_rest_(mehas_node_t *n, uint32_t slot, uint32_t ctr, mehas_state_msg_t *m);

static inline MEHAS_NODE_INLINE_ void mehas_node_on_state_frame(mehas_node_t *n, const mehas_frame_t *f)
{
    const uint32_t src = MEHAS_CAN_NODE(f->id);
    mehas_state_msg_t m;
    uint32_t slot, ctr, lo, hi; /* lo, hi: data[0..3], data[4..7] */
    if (src == n->node_id) {
        n->rx_field.unknown_id++; /* our own id: not a neighbour's frame */
        return;
    }
    /* unpacked before the check (m is ours and unused when the check fails): the compiler then
     * stores z1..z3 at once instead of keeping payload bytes across the CRC in spilled registers */
    lo = mehas_le32_(&f->data[0]);
    hi = mehas_le32_(&f->data[4]);
    mehas_unpack_state_w_(lo, hi, &m);
    if (mehas_e2e_check_w_(f, lo, hi, &n->trk_state[src], &n->rx_field) != MEHAS_RX_OK) {
        return;
    }
    slot = n->nbr_slot_of[src];
    if (n->state != MEHAS_NODE_RUNNING || slot >= n->n_nbr_ids) {
        return;
    }
    ctr = (lo >> 8) & 0x0Fu; /* mehas_frame_counter, checked < 15 */
    m.node_id = (uint8_t)src;
    m.tick = mehas_node_rx_tick_(n, ctr); /* the sender's period: maybe one ahead of our last step */
    m.s_m_s3_q8 = 0;
    if (n->paper_observer || m.tick >= n->rx_tick_now) {
        mehas_node_state_rest_(n, slot, ctr, &m); /* pairs with STATE_S, or is held back */
    } else {
        /* on time, no STATE_S to wait for: the core has it now */
        n->nbr_seen_k[src] = m.tick + 1u;
        if (n->core->nbr_update_slot(n->ctl, slot, &m) == MEHAS_OK) { /* slot: no search by id */
            n->state_frames_rx++;
        }
    }
}

/* ms * 1000 as a 64-bit count, on 32 bits for the validated range (< 4,294,968 ms): no 64-bit
 * product each period on a core without a long multiply */
static inline MEHAS_NODE_INLINE_ uint64_t mehas_node_ms_to_us_(uint32_t ms)
{
    return ms < 4294967u ? (uint64_t)(ms * 1000u) : (uint64_t)ms * 1000u;
}

/* Internal (mehas_node.c): queues STATUS now (the heartbeat). */
void mehas_node_status_now_(mehas_node_t *n, uint64_t now_us, mehas_node_out_t *out);

static inline MEHAS_NODE_INLINE_ void mehas_node_poll_inline(mehas_node_t *n, uint64_t now_us, mehas_node_out_t *out)
{
    if (n->cfg.sup_timeout_ms > 0u && (n->state == MEHAS_NODE_ARMED || n->state == MEHAS_NODE_RUNNING)) {
        const uint64_t ref = n->sup_ref_us;
        if (now_us > ref && now_us - ref > mehas_node_ms_to_us_(n->cfg.sup_timeout_ms)) {
            mehas_node_fault(n, MEHAS_FAULT_SUP_HEARTBEAT, out);
            return;
        }
    }
    if (now_us - n->last_status_us >= mehas_node_ms_to_us_(n->cfg.heartbeat_period_ms)) {
        mehas_node_status_now_(n, now_us, out);
    }
}

/* Internal (mehas_node.c): the rare parts of a period, out of line. rx_tick_div_: rx_tick_now = t
 * and the quotients kept with it, divided from any t; pending_due_: the held-back states due at
 * k_run to the core; nbr_stale_: the loss policy for a stale neighbour (1: faulted); broadcast_:
 * queues STATE_S and STATE of st. */
void mehas_node_rx_tick_div_(mehas_node_t *n, uint32_t t);
void mehas_node_pending_due_(mehas_node_t *n, uint32_t k_run);
int mehas_node_nbr_stale_(mehas_node_t *n, const mehas_output_t *o, mehas_node_out_t *out);
void mehas_node_broadcast_(mehas_node_t *n, uint32_t k_run, const mehas_state_msg_t *st, mehas_node_out_t *out);

/* rx_tick_now + 1 with its quotients counted on (the step's case). */
static inline MEHAS_NODE_INLINE_ void mehas_node_rx_tick_next_(mehas_node_t *n)
{
    if (++n->rx_phase == n->divider) {
        n->rx_phase = 0u;
        n->rx_b++;
        n->rx_bm = (uint8_t)(n->rx_bm + 1u == MEHAS_COUNTER_MOD ? 0u : n->rx_bm + 1u);
    }
    n->rx_tick_now++;
}

/* rx_tick_now = t (mehas_node_t): counted on from the last value when t follows it (each step),
 * divided otherwise, so a period pays no division. */
static inline MEHAS_NODE_INLINE_ void mehas_node_rx_tick_set_(mehas_node_t *n, uint32_t t)
{
    if (t == n->rx_tick_now + 1u && t != 0u) {
        mehas_node_rx_tick_next_(n);
    } else {
        mehas_node_rx_tick_div_(n, t);
    }
}

/* Neighbour loss: the core drops a neighbour whose data is older than nbr_timeout_us
 * (stale_mask; a neighbour never heard from is stale too). From nbr_timeout after t0 on, a
 * stale neighbour is a lost one (mehas_node_nbr_stale_). Returns 1 when the node faulted. */
static inline MEHAS_NODE_INLINE_ int mehas_node_check_neighbours_(mehas_node_t *n, uint32_t k_run, mehas_node_out_t *out)
{
    if (n->nbr_fault_armed == 0u) {
        if (n->nbr_arm_never || k_run <= n->nbr_arm_k) { /* k_run * T <= nbr_timeout_us */
            return 0;
        }
        n->nbr_fault_armed = 1u;
    }
    if (n->n_nbr_ids == 0u || n->last_out.stale_mask == 0u) {
        return 0;
    }
    return mehas_node_nbr_stale_(n, &n->last_out, out);
}

static inline MEHAS_NODE_INLINE_ int32_t mehas_node_step_period_inline(mehas_node_t *n, uint32_t k_run,
                                                                       const mehas_sensors_t *s, mehas_node_out_t *out)
{
    mehas_state_msg_t st;
    int32_t u;
    if (n->state != MEHAS_NODE_RUNNING) {
        return 0;
    }
    if (n->any_pending) { /* a held-back state (lockstep, a neighbour ahead): due now? */
        mehas_node_pending_due_(n, k_run);
    }
    /* into last_out: the core writes it only when it returns MEHAS_OK */
    if (n->core->step(n->ctl, k_run, s, &n->last_out, &st) != MEHAS_OK) {
        mehas_node_fault(n, MEHAS_FAULT_CORE, out);
        return 0;
    }
    n->k = k_run;
    n->stepped = 1u;
    mehas_node_rx_tick_set_(n, k_run + 1u);
    n->periods_run++;
    u = n->last_out.u_V_q24;
    if (mehas_node_check_neighbours_(n, k_run, out) != 0) {
        return 0;
    }
    if (n->last_out.broadcast_due != 0u) {
        mehas_node_broadcast_(n, k_run, &st, out);
    }
    return u;
}

/* Internal (mehas_node.c): the fault of a bus that is off or refuses to send (n->bus_state and
 * n->tx_blocked_periods already recorded), in ARMED or RUNNING. */
void mehas_node_bus_fault_(mehas_node_t *n, mehas_node_out_t *out);

static inline MEHAS_NODE_INLINE_ void mehas_node_bus_state_inline(mehas_node_t *n, uint8_t bus_state,
                                                                  uint32_t tx_blocked_periods, mehas_node_out_t *out)
{
    n->bus_state = bus_state;
    n->tx_blocked_periods = tx_blocked_periods;
    if (bus_state == MEHAS_BUS_STATE_OFF || tx_blocked_periods >= MEHAS_TX_BLOCKED_PERIODS) {
        mehas_node_bus_fault_(n, out); /* the rare side, out of line */
    }
}

#endif
