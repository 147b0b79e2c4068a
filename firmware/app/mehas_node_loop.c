/* mehas_node_loop.c - the node's main loop on a target port (see mehas_node_loop.h). */
#include "mehas_node_loop.h"

#include "port.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

/* ---- the parameter record in non-volatile storage: two slots (A/B) ----------------------------
 *
 * A record is little-endian 32-bit words:
 *   magic "MEHS", format version, sequence number, payload length [bytes],
 *   payload: every core parameter value (binary32 bits, id order, each index) and every node
 *            parameter 64..MEHAS_NPARAM_END-1 (binary32 bits),
 *   CRC-32 of everything before it.
 * SAVE writes the slot that does not hold the newest intact record, with the next sequence
 * number, so a power cut during SAVE leaves the other slot (the set before) intact: after a
 * reboot the node holds the old set or the new one. At boot the newest record that is intact
 * (magic, version, length, CRC-32) and whose every value passes the parameter-write validation
 * (mehas_node_param_apply) is used; otherwise the given set, and nv_status says why. */
#define NV_MAGIC 0x4D454853u /* "MEHS" */
#define NV_VERSION 1u
#define NV_HEADER_WORDS 4u
#define NV_CORE_VALUES ((uint32_t)MEHAS_PARAM_COUNT - 2u + 2u * MEHAS_MAX_NEIGHBOURS) /* scalars + nbr_id[] + nbr_weight[] */
#define NV_NODE_VALUES ((uint32_t)MEHAS_NPARAM_END - (uint32_t)MEHAS_NPARAM_HEARTBEAT_PERIOD_MS)
#define NV_PAYLOAD_BYTES (4u * (NV_CORE_VALUES + NV_NODE_VALUES))
#define NV_RECORD_BYTES (4u * NV_HEADER_WORDS + NV_PAYLOAD_BYTES + 4u)

typedef char nv_record_fits_a_slot[(NV_RECORD_BYTES <= MEHAS_PORT_NV_SLOT_BYTES) ? 1 : -1];

static uint8_t nv_buf[NV_RECORD_BYTES];

static void put_u32(uint8_t *b, uint32_t v)
{
    b[0] = (uint8_t)(v & 0xFFu);
    b[1] = (uint8_t)((v >> 8) & 0xFFu);
    b[2] = (uint8_t)((v >> 16) & 0xFFu);
    b[3] = (uint8_t)((v >> 24) & 0xFFu);
}

static uint32_t get_u32(const uint8_t *b)
{
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}

/* The count of values parameter id has (1, or MEHAS_MAX_NEIGHBOURS). */
static uint32_t param_count(uint32_t id)
{
    return (id == (uint32_t)MEHAS_PARAM_NBR_ID || id == (uint32_t)MEHAS_PARAM_NBR_WEIGHT) ? MEHAS_MAX_NEIGHBOURS : 1u;
}

/* Checks slot's record in nv_buf: MEHAS_NV_STORED with its sequence number and the set it
 * holds (validated value by value through the parameter-write path), or the reason it is not
 * usable. */
static uint8_t nv_check(uint8_t slot, uint32_t *seq, mehas_params_t *p, mehas_node_cfg_t *c)
{
    uint32_t i, id, k, off;
    int erased = 1;
    if (mehas_port_nv_read(slot, nv_buf, NV_RECORD_BYTES) != MEHAS_OK) return MEHAS_NV_READ_FAILED;
    for (i = 0; i < NV_RECORD_BYTES && erased; i++) erased = nv_buf[i] == 0xFFu;
    if (erased) return MEHAS_NV_EMPTY;
    if (get_u32(nv_buf) != NV_MAGIC || get_u32(nv_buf + 12) != NV_PAYLOAD_BYTES ||
        mehas_crc32(nv_buf, NV_RECORD_BYTES - 4u) != get_u32(nv_buf + NV_RECORD_BYTES - 4u)) {
        return MEHAS_NV_CORRUPT;
    }
    if (get_u32(nv_buf + 4) != NV_VERSION) return MEHAS_NV_VERSION;
    *seq = get_u32(nv_buf + 8);
    mehas_params_default(p);
    mehas_node_cfg_default(c);
    off = 4u * NV_HEADER_WORDS;
    for (id = 0; id < (uint32_t)MEHAS_PARAM_COUNT; id++) {
        for (k = 0; k < param_count(id); k++, off += 4u) {
            if (id != (uint32_t)MEHAS_PARAM_NODE_ID &&
                mehas_node_param_apply(p, c, id, k, get_u32(nv_buf + off)) != MEHAS_OK) {
                return MEHAS_NV_REJECTED;
            }
        }
    }
    for (id = (uint32_t)MEHAS_NPARAM_HEARTBEAT_PERIOD_MS; id < (uint32_t)MEHAS_NPARAM_END; id++, off += 4u) {
        if (mehas_node_param_apply(p, c, id, 0u, get_u32(nv_buf + off)) != MEHAS_OK) return MEHAS_NV_REJECTED;
    }
    return MEHAS_NV_STORED;
}

/* The newest usable record of the two slots into p, c (MEHAS_NV_STORED), else the reason (the
 * worst one seen: rejected > version > corrupt > read failed > empty) and p, c unchanged.
 * *newest_slot / *newest_seq: the slot holding the newest intact record (2 and 0 when none). */
static uint8_t nv_best(mehas_params_t *p, mehas_node_cfg_t *c, uint8_t *newest_slot, uint32_t *newest_seq)
{
    static mehas_params_t sp;
    static mehas_node_cfg_t sc;
    uint8_t slot, why = MEHAS_NV_EMPTY, found = 0u;
    uint32_t seq = 0u, best_seq = 0u;
    *newest_slot = 2u;
    *newest_seq = 0u;
    for (slot = 0; slot < 2u; slot++) {
        uint8_t r = nv_check(slot, &seq, &sp, &sc);
        if (r == MEHAS_NV_STORED || r == MEHAS_NV_REJECTED) {
            /* intact: its sequence number counts for the next SAVE, usable or not */
            if (*newest_slot == 2u || seq - *newest_seq < 0x80000000u) {
                *newest_slot = slot;
                *newest_seq = seq;
            }
        }
        if (r == MEHAS_NV_STORED) {
            if (!found || seq - best_seq < 0x80000000u) { /* newer, modulo 2^32 */
                *p = sp;
                *c = sc;
                best_seq = seq;
            }
            found = 1u;
        } else if (r != MEHAS_NV_EMPTY && (why == MEHAS_NV_EMPTY || r > why)) {
            why = r;
        }
    }
    return found ? MEHAS_NV_STORED : why;
}

static int nv_save(void *user, const mehas_params_t *p, const mehas_node_cfg_t *c)
{
    static mehas_params_t sp;
    static mehas_node_cfg_t sc;
    uint8_t newest_slot;
    uint32_t newest_seq, id, k, off, v;
    (void)user;
    (void)nv_best(&sp, &sc, &newest_slot, &newest_seq);
    put_u32(nv_buf, NV_MAGIC);
    put_u32(nv_buf + 4, NV_VERSION);
    put_u32(nv_buf + 8, newest_slot == 2u ? 1u : newest_seq + 1u);
    put_u32(nv_buf + 12, NV_PAYLOAD_BYTES);
    off = 4u * NV_HEADER_WORDS;
    for (id = 0; id < (uint32_t)MEHAS_PARAM_COUNT; id++) {
        for (k = 0; k < param_count(id); k++, off += 4u) {
            v = 0u;
            (void)mehas_node_param_get(p, c, id, k, &v);
            put_u32(nv_buf + off, v);
        }
    }
    for (id = (uint32_t)MEHAS_NPARAM_HEARTBEAT_PERIOD_MS; id < (uint32_t)MEHAS_NPARAM_END; id++, off += 4u) {
        v = 0u;
        (void)mehas_node_param_get(p, c, id, 0u, &v);
        put_u32(nv_buf + off, v);
    }
    put_u32(nv_buf + off, mehas_crc32(nv_buf, off));
    /* the other slot than the newest record's: that one stays intact whatever happens here */
    return mehas_port_nv_write(newest_slot == 0u ? 1u : 0u, nv_buf, NV_RECORD_BYTES);
}

static int nv_load(void *user, mehas_params_t *p, mehas_node_cfg_t *c)
{
    uint8_t slot;
    uint32_t seq;
    (void)user;
    return nv_best(p, c, &slot, &seq) == MEHAS_NV_STORED ? MEHAS_OK : MEHAS_ERR_STATE;
}

static void send_queued(mehas_node_loop_t *L, mehas_node_out_t *out)
{
    uint8_t i;
    for (i = 0; i < out->n; i++) {
        /* no I/O-bus frame is queued (no_valve_frame: IO_VALVE is the HIL stand-in for the DAC,
         * on a target the command goes to mehas_port_write_valve); any other bus is not sent */
        if (out->bus[i] == MEHAS_NODE_BUS_FIELD && mehas_port_can_send(MEHAS_PORT_BUS_FIELD, &out->f[i]) != MEHAS_OK) {
            L->tx_errors++;
            L->tx_failed = 1u;
        }
    }
    out->n = 0;
}

int mehas_node_loop_init(mehas_node_loop_t *L, const mehas_core_vt_t *core, void *ctl_mem, uint8_t node_id,
                         const mehas_params_t *params, const mehas_node_cfg_t *cfg)
{
    mehas_params_t p;
    mehas_node_cfg_t c;
    uint64_t now_us, period_us;
    uint8_t nv;
    int rc;
    if (L == 0) return MEHAS_ERR_ARG;
    rc = mehas_port_init();
    if (rc != MEHAS_OK) return rc;
    mehas_port_valve_safe(); /* the first thing once the port is up: valve at 0 V until a run */
    if (params != 0) p = *params; else mehas_params_default(&p);
    if (cfg != 0) c = *cfg; else mehas_node_cfg_default(&c);
    {
        /* a usable stored set wins; else the given one, and nv_status says why */
        uint8_t slot;
        uint32_t seq;
        nv = nv_best(&p, &c, &slot, &seq);
    }
    now_us = mehas_port_time_us();
    rc = mehas_node_init(&L->node, core, ctl_mem, node_id, &p, &c, now_us);
    if (rc != MEHAS_OK) return rc;
    L->node.nv_status = nv;
    L->node.storage.save = nv_save;
    L->node.storage.load = nv_load;
    L->node.storage.user = 0;
    period_us = mehas_node_period_us(&L->node);
    L->boundary_us = (now_us / period_us + 1u) * period_us;
    L->tick = L->boundary_us / period_us;
    L->tick_period_us = (uint32_t)period_us;
    L->overruns = 0u;
    L->tx_errors = 0u;
    L->tx_blocked_periods = 0u;
    L->tx_failed = 0u;
    L->sensor_errors = 0u;
    L->last_u_V_q24 = 0;
    return MEHAS_OK;
}

void mehas_node_loop_period(mehas_node_loop_t *L)
{
    mehas_node_t *n = &L->node;
    mehas_node_out_t out;
    mehas_frame_t f;
    mehas_sensors_t s;
    uint64_t now_us, tick, period_us;
    uint32_t i;
    int32_t u;
    out.n = 0;
    period_us = n->period_us; /* mehas_node_period_us, without the call */
    (void)mehas_port_wait_until_us(L->boundary_us);
    now_us = mehas_port_time_us();
    /* tick = boundary_us / period_us without a 64-bit division each period: the division only
     * when the period changed (a new parameter set); else the count kept below, exact because
     * floor((b + p) / p) = floor(b / p) + 1 for any b */
    if ((uint64_t)L->tick_period_us != period_us) {
        L->tick = L->boundary_us / period_us;
        L->tick_period_us = (uint32_t)period_us;
    }
    tick = L->tick;
    /* every pending field frame, bounded by what one period can carry at 1 Mbit/s */
    for (i = 0; i < 1024u && mehas_port_can_recv(MEHAS_PORT_BUS_FIELD, &f) == 1; i++) {
        if ((f.id >> 7) == MEHAS_FN_STATE) {
            mehas_node_on_state_frame(n, &f); /* most of the traffic: inline, queues nothing */
        } else {
            mehas_node_on_field_frame(n, &f, now_us, &out);
            if (out.n >= MEHAS_NODE_OUT_MAX - 2u) send_queued(L, &out);
        }
    }
    if (out.n != 0u) send_queued(L, &out);
    if (mehas_port_read_sensors(&s) != MEHAS_OK) {
        L->sensor_errors++;
        s.x1_m_q24 = 0;
        s.x2_m_s_q24 = 0;
        s.x3_N_q11 = 0;
        if (n->state == MEHAS_NODE_RUNNING || n->state == MEHAS_NODE_ARMED) {
            mehas_node_fault(n, MEHAS_FAULT_SENSOR_TIMEOUT, &out);
        }
    }
    if (n->state == MEHAS_NODE_RUNNING && tick >= n->t0_tick) {
        /* this loop writes the command to the DAC (below): no IO_VALVE frame to pack; a port
         * that drives mehas_node_period itself (the PIL lockstep loop) still gets its frame */
        u = mehas_node_step_period_inline(n, (uint32_t)(tick - n->t0_tick), &s, &out); /* mehas_node_step_period */
    } else {
        u = 0; /* not running (or before t0): 0 V */
    }
    if (n->state == MEHAS_NODE_FAULT) {
        mehas_port_valve_safe();
        u = 0;
    } else {
        (void)mehas_port_write_valve(u);
    }
    L->last_u_V_q24 = u;
    mehas_node_poll_inline(n, now_us, &out); /* mehas_node_poll */
    if (n->state == MEHAS_NODE_FAULT) mehas_port_valve_safe();
    if (out.n != 0u) send_queued(L, &out);
    /* the bus: bus-off or a transmit queue full for too long faults a running node */
    {
        const uint32_t blocked = L->tx_failed ? L->tx_blocked_periods + 1u : 0u;
        L->tx_blocked_periods = blocked;
        L->tx_failed = 0u;
        mehas_node_bus_state_inline(n, mehas_port_can_state(MEHAS_PORT_BUS_FIELD), blocked, &out);
    }
    if (n->state == MEHAS_NODE_FAULT) mehas_port_valve_safe();
    if (out.n != 0u) send_queued(L, &out); /* a refusal here counts for the next period */
    L->boundary_us += period_us;
    L->tick++;
    now_us = mehas_port_time_us();
    if (now_us >= L->boundary_us + period_us) { /* late by a whole period: resume at the present one */
        L->overruns += (uint32_t)((now_us - L->boundary_us) / period_us);
        L->tick = now_us / period_us;
        L->boundary_us = L->tick * period_us;
    }
}
