/* mehas_node.c - see mehas_node.h. */
#include "mehas_node.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

#if defined(__GNUC__)
#define NODE_NOINLINE __attribute__((noinline))
#define NODE_INLINE static inline __attribute__((always_inline))
#else
#define NODE_NOINLINE
#define NODE_INLINE static inline
#endif

/* ---- small helpers: integer <-> binary32 without floating-point code ---------------------- */
static uint32_t u32_to_f32(uint32_t v) /* exact for v < 2^24 */
{
    uint32_t e = 150u, m = v;
    if (v == 0u) {
        return 0u;
    }
    while (m >= (1u << 24)) {
        m >>= 1;
        e++;
    }
    while (m < (1u << 23)) {
        m <<= 1;
        e--;
    }
    return (e << 23) | (m & 0x7FFFFFu);
}

/* Integer value of a non-negative integer-valued binary32 below 2^31, or -1 if it is not one. */
static int32_t f32_to_u31(uint32_t b)
{
    int32_t e = (int32_t)((b >> 23) & 0xFFu) - 127;
    uint32_t m = (b & 0x7FFFFFu) | 0x800000u;
    if ((b & 0x7FFFFFFFu) == 0u) {
        return 0;
    }
    if ((b & 0x80000000u) != 0u || e < 0 || e > 30) {
        return -1;
    }
    if (e < 23) {
        if ((m & ((1u << (23 - e)) - 1u)) != 0u) {
            return -1;
        }
        return (int32_t)(m >> (23 - e));
    }
    return (int32_t)(m << (e - 23));
}

static uint8_t sat8(uint32_t v) { return (uint8_t)(v > 255u ? 255u : v); }

static void out_push(mehas_node_out_t *out, uint8_t bus, const mehas_frame_t *f)
{
    if (out != 0 && out->n < MEHAS_NODE_OUT_MAX) {
        out->bus[out->n] = bus;
        out->f[out->n] = *f;
        out->n++;
    }
}

void mehas_node_cfg_default(mehas_node_cfg_t *c)
{
    c->heartbeat_period_ms = 100u;
    c->sup_timeout_ms = MEHAS_NODE_SUP_TIMEOUT_DEFAULT_MS;
    c->sensor_timeout_ms = 50u;
    c->lockstep_wait_ms = 500u;
    c->on_nbr_loss = MEHAS_NBR_LOSS_FAULT;
}

/* Decodes the integers the periods and frames use from params, once per change of the
 * set (not per period: f32_to_u31 and the products cost more than the rest of a period's
 * bookkeeping). Called wherever n->params changes. */
static void node_params_changed(mehas_node_t *n)
{
    uint32_t k;
    int32_t t = f32_to_u31(n->params.scalar_f32[MEHAS_PARAM_PERIOD_US]);
    int32_t d = f32_to_u31(n->params.scalar_f32[MEHAS_PARAM_CONSENSUS_DIVIDER]);
    int32_t to_us = f32_to_u31(n->params.scalar_f32[MEHAS_PARAM_NBR_TIMEOUT_US]);
    n->period_us = t > 0 ? (uint32_t)t : 1000u; /* the set is validated (10..100000); 1 ms only as a guard */
    n->divider = d > 0 ? (uint32_t)d : 1u;
    n->paper_observer = (uint8_t)(f32_to_u31(n->params.scalar_f32[MEHAS_PARAM_OBSERVER]) == 0);
    /* k * T > timeout  <=>  k > floor(timeout / T), for integers k, T > 0, timeout >= 0 */
    n->nbr_arm_never = (uint8_t)(to_us < 0);
    n->nbr_arm_k = to_us < 0 ? 0u : (uint32_t)to_us / n->period_us;
    n->bcast_valid = 0u;
    /* the configured neighbours: a slot with an id 1..127 and a positive weight */
    n->n_cfg_nbrs = 0u;
    for (k = 0; k < MEHAS_MAX_NEIGHBOURS; k++) {
        int32_t id = f32_to_u31(n->params.nbr_id_f32[k]);
        uint32_t w = n->params.nbr_weight_f32[k];
        if (id > 0 && id <= 127 && (w & 0x7FFFFFFFu) != 0u && (w & 0x80000000u) == 0u) {
            n->cfg_nbr_ids[n->n_cfg_nbrs++] = (uint8_t)id;
        }
    }
}

uint32_t mehas_node_period_us(const mehas_node_t *n) { return n->period_us; }

uint32_t mehas_node_divider(const mehas_node_t *n) { return n->divider; }

uint32_t mehas_node_neighbours(const mehas_node_t *n, uint8_t ids[MEHAS_MAX_NEIGHBOURS])
{
    uint32_t k;
    for (k = 0; k < n->n_cfg_nbrs; k++) {
        ids[k] = n->cfg_nbr_ids[k];
    }
    return n->n_cfg_nbrs;
}

static void queue_status(mehas_node_t *n, uint64_t now_us, mehas_node_out_t *out)
{
    mehas_frame_t f;
    mehas_status_wire_t s;
    uint32_t n_cfg = n->n_cfg_nbrs;
    s.state = n->state;
    s.fault = n->fault;
    s.numeric_fixed = (uint8_t)(n->core->name[1] == 'i'); /* "fixed" */
    s.n_active = n->state == MEHAS_NODE_RUNNING ? n->last_out.n_active_nbrs : 0u;
    s.n_stale = (uint8_t)(n->state == MEHAS_NODE_RUNNING ? n_cfg - n->last_out.n_active_nbrs : 0u);
    s.crc_errors = sat8(n->rx_field.crc_errors + n->rx_io.crc_errors);
    s.counter_errors = sat8(n->rx_field.repeated + n->rx_field.lost + n->rx_io.repeated + n->rx_io.lost);
    s.other_drops = sat8(n->rx_field.bad_dlc + n->rx_field.unknown_id + n->rx_field.bad_counter + n->rx_io.bad_dlc +
                         n->rx_io.unknown_id + n->rx_io.bad_counter);
    s.run_id_lsb = (uint8_t)(n->run_id & 0x1Fu);
    s.nv_fallback = (uint8_t)(n->nv_status != MEHAS_NV_STORED);
    mehas_pack_status(&f, n->node_id, mehas_counter_next(&n->ctr_status), &s);
    out_push(out, MEHAS_NODE_BUS_FIELD, &f);
    n->last_status_us = now_us;
}

void mehas_node_fault(mehas_node_t *n, uint8_t fault, mehas_node_out_t *out)
{
    n->state = MEHAS_NODE_FAULT;
    n->fault = fault;
    queue_status(n, n->last_status_us, out);
}

int mehas_node_init(mehas_node_t *n, const mehas_core_vt_t *core, void *ctl_mem, uint8_t node_id,
                    const mehas_params_t *params, const mehas_node_cfg_t *cfg, uint64_t now_us)
{
    uint32_t i;
    unsigned char *b = (unsigned char *)n;
    if (n == 0 || core == 0 || ctl_mem == 0 || node_id == 0u || node_id > 127u) {
        return MEHAS_ERR_ARG;
    }
    for (i = 0; i < (uint32_t)sizeof *n; i++) {
        b[i] = 0u;
    }
    n->core = core;
    n->ctl = ctl_mem;
    n->node_id = node_id;
    n->state = MEHAS_NODE_BOOT;
    if (params != 0) {
        n->params = *params;
    } else {
        mehas_params_default(&n->params);
    }
    if (cfg != 0) {
        n->cfg = *cfg;
    } else {
        mehas_node_cfg_default(&n->cfg);
    }
    /* the node id is the node's, whatever the set says */
    (void)mehas_params_set(&n->params, MEHAS_PARAM_NODE_ID, 0, u32_to_f32(node_id));
    node_params_changed(n);
    if (core->init(ctl_mem) != MEHAS_OK) {
        return MEHAS_ERR_ARG;
    }
    n->state = MEHAS_NODE_IDLE;
    n->last_status_us = now_us;
    return MEHAS_OK;
}

int mehas_node_param_write(mehas_node_t *n, uint32_t id, uint32_t index, uint32_t v)
{
    if (n->state != MEHAS_NODE_IDLE) {
        return MEHAS_ERR_STATE;
    }
    {
        int rc = mehas_node_param_apply(&n->params, &n->cfg, id, index, v);
        node_params_changed(n); /* a refused write leaves the set as it was; recomputing is harmless */
        return rc;
    }
}

int mehas_node_param_apply(mehas_params_t *p, mehas_node_cfg_t *c, uint32_t id, uint32_t index, uint32_t v)
{
    int32_t iv;
    if (id < (uint32_t)MEHAS_PARAM_COUNT) {
        if (id == (uint32_t)MEHAS_PARAM_NODE_ID) {
            return MEHAS_ERR_RANGE; /* fixed by the port (--node) */
        }
        return mehas_params_set(p, (mehas_param_id_t)id, index, v);
    }
    if (id == (uint32_t)MEHAS_NPARAM_NV_STATUS) {
        return MEHAS_ERR_RANGE; /* read-only */
    }
    if (id < (uint32_t)MEHAS_NPARAM_HEARTBEAT_PERIOD_MS || id >= (uint32_t)MEHAS_NPARAM_END || index != 0u) {
        return MEHAS_ERR_PARAM_ID;
    }
    if (((v >> 23) & 0xFFu) == 0xFFu) {
        return MEHAS_ERR_NOT_FINITE;
    }
    iv = f32_to_u31(v);
    if (iv < 0) {
        return ((v & 0x80000000u) != 0u) ? MEHAS_ERR_RANGE : MEHAS_ERR_NOT_INTEGER;
    }
    switch (id) {
    case MEHAS_NPARAM_HEARTBEAT_PERIOD_MS:
        if (iv < 10 || iv > 10000) return MEHAS_ERR_RANGE;
        c->heartbeat_period_ms = (uint32_t)iv;
        break;
    case MEHAS_NPARAM_SUP_TIMEOUT_MS:
        if (iv > 60000) return MEHAS_ERR_RANGE;
        c->sup_timeout_ms = (uint32_t)iv;
        break;
    case MEHAS_NPARAM_SENSOR_TIMEOUT_MS:
        if (iv < 1 || iv > 60000) return MEHAS_ERR_RANGE;
        c->sensor_timeout_ms = (uint32_t)iv;
        break;
    case MEHAS_NPARAM_LOCKSTEP_WAIT_MS:
        if (iv > 60000) return MEHAS_ERR_RANGE;
        c->lockstep_wait_ms = (uint32_t)iv;
        break;
    default: /* MEHAS_NPARAM_ON_NBR_LOSS */
        if (iv > 1) return MEHAS_ERR_RANGE;
        c->on_nbr_loss = (uint32_t)iv;
        break;
    }
    return MEHAS_OK;
}

int mehas_node_param_get(const mehas_params_t *p, const mehas_node_cfg_t *c, uint32_t id, uint32_t index, uint32_t *v)
{
    if (id < (uint32_t)MEHAS_PARAM_COUNT) {
        return mehas_params_get(p, (mehas_param_id_t)id, index, v);
    }
    if (index != 0u) {
        return MEHAS_ERR_PARAM_ID;
    }
    switch (id) {
    case MEHAS_NPARAM_HEARTBEAT_PERIOD_MS: *v = u32_to_f32(c->heartbeat_period_ms); return MEHAS_OK;
    case MEHAS_NPARAM_SUP_TIMEOUT_MS: *v = u32_to_f32(c->sup_timeout_ms); return MEHAS_OK;
    case MEHAS_NPARAM_SENSOR_TIMEOUT_MS: *v = u32_to_f32(c->sensor_timeout_ms); return MEHAS_OK;
    case MEHAS_NPARAM_LOCKSTEP_WAIT_MS: *v = u32_to_f32(c->lockstep_wait_ms); return MEHAS_OK;
    case MEHAS_NPARAM_ON_NBR_LOSS: *v = u32_to_f32(c->on_nbr_loss); return MEHAS_OK;
    default: return MEHAS_ERR_PARAM_ID;
    }
}

int mehas_node_param_read(const mehas_node_t *n, uint32_t id, uint32_t index, uint32_t *v)
{
    if (id == (uint32_t)MEHAS_NPARAM_NV_STATUS && index == 0u) {
        *v = u32_to_f32(n->nv_status);
        return MEHAS_OK;
    }
    return mehas_node_param_get(&n->params, &n->cfg, id, index, v);
}

static void handle_param_req(mehas_node_t *n, const mehas_frame_t *f, uint64_t now_us, mehas_node_out_t *out)
{
    mehas_param_req_wire_t q;
    mehas_param_rsp_wire_t r;
    mehas_frame_t rf;
    int rc = MEHAS_OK;
    mehas_unpack_param_req(f, &q);
    r.op = q.op;
    r.param_id = q.param_id;
    r.value_f32 = 0u;
    switch (q.op) {
    case MEHAS_OP_READ:
        rc = mehas_node_param_read(n, q.param_id, q.param_index, &r.value_f32);
        break;
    case MEHAS_OP_WRITE:
        rc = mehas_node_param_write(n, q.param_id, q.param_index, q.value_f32);
        if (rc == MEHAS_OK) {
            (void)mehas_node_param_read(n, q.param_id, q.param_index, &r.value_f32);
        }
        break;
    case MEHAS_OP_SAVE:
        /* only in IDLE: a flash write does not belong inside a running control period */
        rc = (n->storage.save == 0 || n->state != MEHAS_NODE_IDLE)
                 ? MEHAS_ERR_STATE
                 : n->storage.save(n->storage.user, &n->params, &n->cfg);
        break;
    case MEHAS_OP_RESTORE:
        if (n->state != MEHAS_NODE_IDLE) {
            rc = MEHAS_ERR_STATE;
        } else if (n->storage.load == 0) {
            rc = MEHAS_ERR_STATE;
        } else {
            mehas_params_t p;
            mehas_node_cfg_t c;
            rc = n->storage.load(n->storage.user, &p, &c);
            if (rc == MEHAS_OK) {
                n->params = p;
                n->cfg = c;
                (void)mehas_params_set(&n->params, MEHAS_PARAM_NODE_ID, 0, u32_to_f32(n->node_id));
                node_params_changed(n);
            }
        }
        break;
    case MEHAS_OP_DEFAULTS:
        if (n->state != MEHAS_NODE_IDLE) {
            rc = MEHAS_ERR_STATE;
        } else {
            mehas_params_default(&n->params);
            mehas_node_cfg_default(&n->cfg);
            (void)mehas_params_set(&n->params, MEHAS_PARAM_NODE_ID, 0, u32_to_f32(n->node_id));
            node_params_changed(n);
        }
        break;
    default:
        rc = MEHAS_ERR_ARG;
        break;
    }
    r.status = (int8_t)rc;
    mehas_pack_param_rsp(&rf, n->node_id, mehas_counter_next(&n->ctr_param_rsp), &r);
    out_push(out, MEHAS_NODE_BUS_FIELD, &rf);
    (void)now_us;
}

static void go_idle(mehas_node_t *n, uint64_t now_us, mehas_node_out_t *out)
{
    n->state = MEHAS_NODE_IDLE;
    n->fault = MEHAS_FAULT_NONE;
    queue_status(n, now_us, out);
}

/* A weighted neighbour slot naming node 0: the core accepts id 0, but node 0 is the supervisor
 * and the broadcast address, never a node (docs/protocol.md), and mehas_node_neighbours (the
 * STATUS counts, the hold-back slots, the lockstep wait) leaves it out. Such a set cannot ARM. */
static int node_has_nbr_zero(const mehas_node_t *n)
{
    uint32_t k;
    for (k = 0; k < MEHAS_MAX_NEIGHBOURS; k++) {
        uint32_t w = n->params.nbr_weight_f32[k];
        if (f32_to_u31(n->params.nbr_id_f32[k]) == 0 && (w & 0x7FFFFFFFu) != 0u && (w & 0x80000000u) == 0u) {
            return 1;
        }
    }
    return 0;
}

/* The division side of mehas_node_rx_tick_set_ (mehas_node.h): t that does not follow. */
void mehas_node_rx_tick_div_(mehas_node_t *n, uint32_t t)
{
    if (t != n->rx_tick_now) {
        n->rx_b = t / n->divider;
        n->rx_phase = t - n->rx_b * n->divider;
        n->rx_bm = (uint8_t)(n->rx_b % MEHAS_COUNTER_MOD);
    }
    n->rx_tick_now = t;
}

static void handle_run_cmd(mehas_node_t *n, const mehas_frame_t *f, uint64_t now_us, mehas_node_out_t *out)
{
    mehas_run_cmd_wire_t c;
    uint32_t target = MEHAS_CAN_NODE(f->id);
    if (target != 0u && target != n->node_id) {
        return;
    }
    mehas_unpack_run_cmd(f, &c);
    switch (c.cmd) {
    case MEHAS_CMD_ARM:
        if (n->state != MEHAS_NODE_IDLE) {
            return;
        }
        if (node_has_nbr_zero(n) || n->core->configure(n->ctl, &n->params) != MEHAS_OK) {
            n->run_id = c.run_id;
            mehas_node_fault(n, MEHAS_FAULT_CONFIG, out);
            return;
        }
        n->run_id = c.run_id;
        n->state = MEHAS_NODE_ARMED;
        n->armed_us = now_us;
        n->armed_session = n->sup_session;
        n->sup_ref_us = now_us; /* the timeout runs from ARM until a heartbeat of this session */
        queue_status(n, now_us, out);
        break;
    case MEHAS_CMD_START:
        if (n->state != MEHAS_NODE_ARMED || c.run_id != n->run_id) {
            return;
        }
        (void)n->core->reset(n->ctl);
        {
            uint32_t i;
            for (i = 0; i < 128u; i++) {
                n->trk_state[i].valid = 0u;
                n->trk_state_s[i].valid = 0u;
                n->nbr_seen_k[i] = 0u;
                n->nbr_slot_of[i] = 0xFFu;
            }
            n->n_nbr_ids = (uint8_t)mehas_node_neighbours(n, n->nbr_ids);
            for (i = n->n_nbr_ids; i-- > 0u;) { /* downwards: an id's first slot wins, as in a search */
                n->nbr_slot_of[n->nbr_ids[i]] = (uint8_t)i;
            }
            n->any_pending = 0u;
            for (i = 0; i < MEHAS_MAX_NEIGHBOURS; i++) {
                n->pending_n[i] = 0u;
                n->half_state_ctr[i] = MEHAS_COUNTER_MOD;
                n->half_s_ctr[i] = MEHAS_COUNTER_MOD;
            }
            n->nbr_fault_armed = 0u;
            n->bcast_valid = 0u;
        }
        n->trk_sens_a.valid = 0u; /* a new run restarts the I/O counters at 0 */
        n->trk_sens_b.valid = 0u;
        n->t0_tick = c.t0_tick;
        n->k = 0u;
        n->stepped = 0u;
        mehas_node_rx_tick_set_(n, 0u); /* not stepped yet: frames are read against period 0 */
        n->periods_run = 0u;
        n->state = MEHAS_NODE_RUNNING;
        queue_status(n, now_us, out);
        break;
    case MEHAS_CMD_STOP:
        if ((n->state == MEHAS_NODE_RUNNING || n->state == MEHAS_NODE_ARMED) && c.run_id == n->run_id) {
            go_idle(n, now_us, out);
        }
        break;
    case MEHAS_CMD_RESET_FAULT:
        /* a bus fault clears only once the bus is back */
        if (n->state == MEHAS_NODE_FAULT &&
            !((n->fault == MEHAS_FAULT_BUS_OFF || n->fault == MEHAS_FAULT_TX_BLOCKED) &&
              (n->bus_state == MEHAS_BUS_STATE_OFF || n->tx_blocked_periods > 0u))) {
            go_idle(n, now_us, out);
        }
        break;
    default:
        break;
    }
}

/* A half pair left over (its partner lost) is dropped and counted. */
static void drop_half_state(mehas_node_t *n, uint32_t slot)
{
    if (n->half_state_ctr[slot] != MEHAS_COUNTER_MOD) {
        n->half_state_ctr[slot] = MEHAS_COUNTER_MOD;
        n->unpaired++;
    }
}

static void drop_half_s(mehas_node_t *n, uint32_t slot)
{
    if (n->half_s_ctr[slot] != MEHAS_COUNTER_MOD) {
        n->half_s_ctr[slot] = MEHAS_COUNTER_MOD;
        n->unpaired++;
    }
}

/* A complete neighbour state (STATE with its s_j) for the core. Inline: every STATE pays it. */
NODE_INLINE void deliver_state(mehas_node_t *n, uint32_t slot, const mehas_state_msg_t *m)
{
    n->nbr_seen_k[m->node_id] = m->tick + 1u;
    /* A state sampled at or after the period we are about to step is held back until the
     * next one: every neighbour's data is at least one period old, on any transport. */
    if (m->tick >= n->rx_tick_now) {
        if (n->pending_n[slot] == 2u) { /* keep the two newest */
            n->pending[slot][0] = n->pending[slot][1];
            n->pending_n[slot] = 1u;
        }
        n->pending[slot][n->pending_n[slot]++] = *m;
        n->any_pending = 1u;
    } else if (n->core->nbr_update_slot(n->ctl, slot, m) == MEHAS_OK) {
        n->state_frames_rx++;
    }
}

void mehas_node_state_rest_(mehas_node_t *n, uint32_t slot, uint32_t ctr, mehas_state_msg_t *m)
{
    if (!n->paper_observer) {
        deliver_state(n, slot, m); /* no STATE_S is sent: held back (it is not due yet) */
    } else if (n->half_s_ctr[slot] == ctr && n->half_s_tick[slot] == m->tick) {
        m->s_m_s3_q8 = n->half_s[slot];
        n->half_s_ctr[slot] = MEHAS_COUNTER_MOD;
        drop_half_state(n, slot);
        deliver_state(n, slot, m);
    } else {
        drop_half_state(n, slot); /* its STATE_S never came */
        n->half_state[slot] = *m;
        n->half_state_ctr[slot] = (uint8_t)ctr;
    }
}

/* STATE_S (s_j of broadcast b): paired with STATE(b) by the counter and period, either order. */
static void on_state_s(mehas_node_t *n, const mehas_frame_t *f)
{
    const uint32_t src = MEHAS_CAN_NODE(f->id);
    mehas_state_wire_t w;
    uint32_t slot, ctr, tick;
    if (src == n->node_id) {
        n->rx_field.unknown_id++;
        return;
    }
    if (mehas_rx_state_s(f, &n->trk_state_s[src], &n->rx_field, &w) != MEHAS_RX_OK) {
        return;
    }
    slot = n->nbr_slot_of[src];
    if (n->state != MEHAS_NODE_RUNNING || slot >= n->n_nbr_ids) {
        return;
    }
    ctr = (uint32_t)f->data[1] & 0x0Fu;
    tick = mehas_node_rx_tick_(n, ctr);
    if (n->half_state_ctr[slot] == ctr && n->half_state[slot].tick == tick) {
        mehas_state_msg_t m = n->half_state[slot];
        m.s_m_s3_q8 = w.s_m_s3_q8;
        n->half_state_ctr[slot] = MEHAS_COUNTER_MOD;
        drop_half_s(n, slot);
        deliver_state(n, slot, &m);
    } else {
        drop_half_s(n, slot); /* its STATE never came */
        n->half_s[slot] = w.s_m_s3_q8;
        n->half_s_tick[slot] = tick;
        n->half_s_ctr[slot] = (uint8_t)ctr;
    }
}

/* Every other field frame (commands, parameters, heartbeats, e-stop): kept out of line, so the
 * STATE path does not pay its stack frame. */
static NODE_NOINLINE void on_other_frame(mehas_node_t *n, const mehas_frame_t *f, uint64_t now_us,
                                         mehas_node_out_t *out)
{
    const uint32_t fn = MEHAS_CAN_FN(f->id), src = MEHAS_CAN_NODE(f->id);
    mehas_rx_track_t *trk = 0;
    if (f->id > 0x7FFu) {
        n->rx_field.unknown_id++;
        return;
    }
    if (fn == MEHAS_FN_ESTOP && (src == 0u || src == n->node_id)) {
        /* An e-stop acts whatever its counter (no repetition filter: a second supervisor
         * process starts its counters at 0 again); only DLC, CRC and the counter value 15 are
         * checked. It is idempotent, so a burst of copies is harmless. */
        if (mehas_e2e_check(f, 0, &n->rx_field) == MEHAS_RX_OK) {
            n->estop_reason = mehas_unpack_estop(f);
            mehas_node_fault(n, MEHAS_FAULT_ESTOP, out);
        }
        return;
    }
    if (fn == MEHAS_FN_STATUS && src == 0u && f->dlc == 8u && mehas_e2e_crc(f->id, f->data) == f->data[0]) {
        /* a supervisor heartbeat with a good CRC: a new session restarts the counter tracking
         * of every supervisor frame, before this frame's own counter is checked */
        mehas_sup_hb_wire_t hb;
        mehas_unpack_sup_heartbeat(f, &hb);
        if (hb.session_id != n->sup_session) {
            n->sup_session = hb.session_id;
            n->trk_run_cmd.valid = 0u;
            n->trk_param_req.valid = 0u;
            n->trk_sup_hb.valid = 0u;
        }
    }
    switch (fn) {
    case MEHAS_FN_RUN_CMD: trk = &n->trk_run_cmd; break;
    case MEHAS_FN_PARAM_REQ: trk = (src == n->node_id) ? &n->trk_param_req : 0; break;
    case MEHAS_FN_STATUS: trk = (src == 0u) ? &n->trk_sup_hb : 0; break;
    case MEHAS_FN_PARAM_RSP: return; /* other nodes' answers: not for us */
    default: trk = 0; break;
    }
    if (trk == 0) {
        if (fn != MEHAS_FN_STATUS && fn != MEHAS_FN_PARAM_REQ && fn != MEHAS_FN_ESTOP) {
            n->rx_field.unknown_id++;
        }
        return; /* another node's STATUS / PARAM_REQ / ESTOP: legitimate, not ours */
    }
    if (mehas_e2e_check(f, trk, &n->rx_field) != MEHAS_RX_OK) {
        return;
    }
    switch (fn) {
    case MEHAS_FN_RUN_CMD:
        handle_run_cmd(n, f, now_us, out);
        break;
    case MEHAS_FN_STATUS: {
        /* in ARMED/RUNNING only the arming session's heartbeat for the armed run counts */
        mehas_sup_hb_wire_t hb;
        mehas_unpack_sup_heartbeat(f, &hb);
        if ((n->state != MEHAS_NODE_ARMED && n->state != MEHAS_NODE_RUNNING) ||
            (hb.session_id == n->armed_session && hb.run_id == n->run_id)) {
            n->sup_ref_us = now_us < n->armed_us ? n->armed_us : now_us;
        }
        break;
    }
    case MEHAS_FN_PARAM_REQ:
        handle_param_req(n, f, now_us, out);
        break;
    default:
        break;
    }
}

void mehas_node_on_field_frame(mehas_node_t *n, const mehas_frame_t *f, uint64_t now_us, mehas_node_out_t *out)
{
    const uint32_t hi = f->id >> 7; /* the function code when the id has 11 bits */
    if (hi == MEHAS_FN_STATE) {
        mehas_node_on_state_frame(n, f);
    } else if (hi == MEHAS_FN_STATE_S) {
        on_state_s(n, f);
    } else {
        on_other_frame(n, f, now_us, out);
    }
}

int mehas_node_has_state(const mehas_node_t *n, uint8_t id, uint32_t k_due)
{
    return id < 128u && n->nbr_seen_k[id] >= k_due + 1u;
}

int mehas_node_on_io_frame(mehas_node_t *n, const mehas_frame_t *f, mehas_sensors_t *s)
{
    const uint32_t fn = MEHAS_CAN_FN(f->id), dst = MEHAS_CAN_NODE(f->id);
    if (dst != n->node_id || (fn != MEHAS_FN_IO_SENS_A && fn != MEHAS_FN_IO_SENS_B)) {
        if (fn != MEHAS_FN_IO_SENS_A && fn != MEHAS_FN_IO_SENS_B && fn != MEHAS_FN_IO_VALVE) {
            n->rx_io.unknown_id++;
        }
        return 0;
    }
    if (mehas_e2e_check(f, fn == MEHAS_FN_IO_SENS_A ? &n->trk_sens_a : &n->trk_sens_b, &n->rx_io) != MEHAS_RX_OK) {
        return 0;
    }
    if (fn == MEHAS_FN_IO_SENS_A) {
        mehas_unpack_sens_a(f, s);
        return 1;
    }
    mehas_unpack_sens_b(f, s);
    return 2;
}

/* Neighbour loss, once the checks are armed and a configured neighbour is stale
 * (mehas_node_check_neighbours_): policy "fault" faults naming the first stale one; "continue"
 * faults only when no neighbour is left. Returns 1 when the node faulted. */
int mehas_node_nbr_stale_(mehas_node_t *n, const mehas_output_t *o, mehas_node_out_t *out)
{
    uint32_t i;
    if (n->cfg.on_nbr_loss == MEHAS_NBR_LOSS_CONTINUE) {
        if (o->n_active_nbrs != 0u) {
            return 0;
        }
        mehas_node_fault(n, MEHAS_FAULT_NBR_ISOLATED, out);
        return 1;
    }
    for (i = 0; i < n->n_nbr_ids && (o->stale_mask & ((uint32_t)1u << i)) == 0u; i++) {
    }
    mehas_node_fault(n, MEHAS_FAULT_NBR_LOST(i < n->n_nbr_ids ? n->nbr_ids[i] : 0u), out);
    return 1;
}

void mehas_node_bus_fault_(mehas_node_t *n, mehas_node_out_t *out)
{
    if (n->state == MEHAS_NODE_ARMED || n->state == MEHAS_NODE_RUNNING) {
        if (n->bus_state == MEHAS_BUS_STATE_OFF) {
            mehas_node_fault(n, MEHAS_FAULT_BUS_OFF, out);
        } else if (n->tx_blocked_periods >= MEHAS_TX_BLOCKED_PERIODS) {
            mehas_node_fault(n, MEHAS_FAULT_TX_BLOCKED, out);
        }
    }
}

void mehas_node_bus_state(mehas_node_t *n, uint8_t bus_state, uint32_t tx_blocked_periods, mehas_node_out_t *out)
{
    mehas_node_bus_state_inline(n, bus_state, tx_blocked_periods, out);
}

void mehas_node_pending_due_(mehas_node_t *n, uint32_t k_run)
{
    uint32_t i, j, left = 0u;
    for (i = 0; i < n->n_nbr_ids; i++) {
        uint8_t keep = 0u;
        for (j = 0; j < n->pending_n[i]; j++) { /* oldest first */
            if (n->pending[i][j].tick < k_run) {
                if (n->core->nbr_update_slot(n->ctl, i, &n->pending[i][j]) == MEHAS_OK) {
                    n->state_frames_rx++;
                }
            } else {
                n->pending[i][keep++] = n->pending[i][j];
            }
        }
        n->pending_n[i] = keep;
        left += keep;
    }
    n->any_pending = (uint8_t)(left != 0u);
}

void mehas_node_broadcast_(mehas_node_t *n, uint32_t k_run, const mehas_state_msg_t *st, mehas_node_out_t *out)
{
    const mehas_output_t *o = &n->last_out;
    mehas_state_wire_t w;
    mehas_frame_t f;
    /* (k_run / divider) % 15 without a division each broadcast: counted from the last broadcast
     * when this one follows it by one divider (exact, as floor((b + d) / d) = floor(b / d) + 1),
     * divided otherwise */
    uint8_t ctr;
    if (n->bcast_valid && k_run > n->bcast_k && k_run - n->bcast_k == n->divider) {
        ctr = (uint8_t)(n->bcast_ctr + 1u == MEHAS_COUNTER_MOD ? 0u : n->bcast_ctr + 1u);
    } else {
        ctr = (uint8_t)((k_run / n->divider) % MEHAS_COUNTER_MOD);
    }
    n->bcast_k = k_run;
    n->bcast_ctr = ctr;
    n->bcast_valid = 1u;
    w = mehas_state_wire_of(st, o->dhat_m_s2_q16, (uint8_t)o->limit_flags);
    /* STATE_S first, so a receiver has s_j when STATE(b) arrives */
    if (n->paper_observer) {
        mehas_pack_state_s(&f, n->node_id, ctr, &w);
        out_push(out, MEHAS_NODE_BUS_FIELD, &f);
    }
    mehas_pack_state(&f, n->node_id, ctr, &w);
    out_push(out, MEHAS_NODE_BUS_FIELD, &f);
    n->state_frames_tx++;
}

int32_t mehas_node_step_period(mehas_node_t *n, uint32_t k_run, const mehas_sensors_t *s, mehas_node_out_t *out)
{
    return mehas_node_step_period_inline(n, k_run, s, out);
}

int32_t mehas_node_period(mehas_node_t *n, uint32_t k_run, const mehas_sensors_t *s, uint64_t now_us,
                          uint8_t io_counter, mehas_node_out_t *out)
{
    const int32_t u = mehas_node_step_period(n, k_run, s, out);
    if (!n->no_valve_frame) {
        mehas_frame_t f;
        mehas_valve_wire_t vw;
        vw.u_V_q24 = u;
        vw.dhat_m_s2_q16 = (n->state == MEHAS_NODE_RUNNING) ? n->last_out.dhat_m_s2_q16 : 0;
        vw.limit_flags = (uint8_t)(n->state == MEHAS_NODE_RUNNING ? (n->last_out.limit_flags & 0x0Fu) : 0u);
        mehas_pack_valve(&f, n->node_id, io_counter, &vw);
        out_push(out, MEHAS_NODE_BUS_IO, &f);
    }
    (void)now_us;
    return u;
}

void mehas_node_poll(mehas_node_t *n, uint64_t now_us, mehas_node_out_t *out)
{
    mehas_node_poll_inline(n, now_us, out);
}

void mehas_node_status_now_(mehas_node_t *n, uint64_t now_us, mehas_node_out_t *out)
{
    queue_status(n, now_us, out);
}
