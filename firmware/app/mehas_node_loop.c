/* mehas_node_loop.c - the node's main loop on a target port (see mehas_node_loop.h). */
#include "mehas_node_loop.h"

#include "port.h"

#define NV_MAGIC 0x4D454853u /* "MEHS" */

/* The non-volatile record: the parameter set and the node's settings, then a CRC-8 over both. */
typedef struct {
    uint32_t magic;
    mehas_params_t params;
    mehas_node_cfg_t cfg;
} nv_record_t;

static uint8_t nv_buf[sizeof(nv_record_t) + 1u];

static void bytes_copy(uint8_t *dst, const uint8_t *src, uint32_t n)
{
    uint32_t i;
    for (i = 0; i < n; i++) dst[i] = src[i];
}

static int nv_save(void *user, const mehas_params_t *p, const mehas_node_cfg_t *c)
{
    nv_record_t r;
    uint32_t i;
    (void)user;
    for (i = 0; i < (uint32_t)sizeof r; i++) ((uint8_t *)&r)[i] = 0u; /* padding too: the CRC covers it */
    r.magic = NV_MAGIC;
    r.params = *p;
    r.cfg = *c;
    bytes_copy(nv_buf, (const uint8_t *)&r, (uint32_t)sizeof r);
    nv_buf[sizeof r] = mehas_crc8_j1850(nv_buf, (uint32_t)sizeof r);
    return mehas_port_nv_write(nv_buf, (uint32_t)sizeof nv_buf);
}

static int nv_load(void *user, mehas_params_t *p, mehas_node_cfg_t *c)
{
    nv_record_t r;
    int rc;
    (void)user;
    rc = mehas_port_nv_read(nv_buf, (uint32_t)sizeof nv_buf);
    if (rc != MEHAS_OK) return rc;
    if (mehas_crc8_j1850(nv_buf, (uint32_t)sizeof r) != nv_buf[sizeof r]) return MEHAS_ERR_STATE;
    bytes_copy((uint8_t *)&r, nv_buf, (uint32_t)sizeof r);
    if (r.magic != NV_MAGIC) return MEHAS_ERR_STATE;
    *p = r.params;
    *c = r.cfg;
    return MEHAS_OK;
}

static void send_queued(mehas_node_loop_t *L, mehas_node_out_t *out)
{
    uint8_t i;
    for (i = 0; i < out->n; i++) {
        /* the I/O-bus frames (IO_VALVE) are the HIL stand-in for the DAC: on a target the
         * command goes to mehas_port_write_valve instead */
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
    int rc;
    if (L == 0) return MEHAS_ERR_ARG;
    rc = mehas_port_init();
    if (rc != MEHAS_OK) return rc;
    mehas_port_valve_safe(); /* the first thing once the port is up: valve at 0 V until a run */
    if (params != 0) p = *params; else mehas_params_default(&p);
    if (cfg != 0) c = *cfg; else mehas_node_cfg_default(&c);
    (void)nv_load(0, &p, &c); /* a stored set wins; none (or a bad CRC): the given one */
    now_us = mehas_port_time_us();
    rc = mehas_node_init(&L->node, core, ctl_mem, node_id, &p, &c, now_us);
    if (rc != MEHAS_OK) return rc;
    L->node.storage.save = nv_save;
    L->node.storage.load = nv_load;
    L->node.storage.user = 0;
    period_us = mehas_node_period_us(&L->node);
    L->boundary_us = (now_us / period_us + 1u) * period_us;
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
    period_us = mehas_node_period_us(n);
    (void)mehas_port_wait_until_us(L->boundary_us);
    now_us = mehas_port_time_us();
    tick = L->boundary_us / period_us;
    /* every pending field frame, bounded by what one period can carry at 1 Mbit/s */
    for (i = 0; i < 1024u && mehas_port_can_recv(MEHAS_PORT_BUS_FIELD, &f) == 1; i++) {
        mehas_node_on_field_frame(n, &f, now_us, &out);
        if (out.n >= MEHAS_NODE_OUT_MAX - 2u) send_queued(L, &out);
    }
    send_queued(L, &out);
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
        u = mehas_node_period(n, (uint32_t)(tick - n->t0_tick), &s, now_us, 0u, &out);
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
    mehas_node_poll(n, now_us, &out);
    if (n->state == MEHAS_NODE_FAULT) mehas_port_valve_safe();
    send_queued(L, &out);
    /* the bus: bus-off or a transmit queue full for too long faults a running node */
    L->tx_blocked_periods = L->tx_failed ? L->tx_blocked_periods + 1u : 0u;
    L->tx_failed = 0u;
    mehas_node_bus_state(n, mehas_port_can_state(MEHAS_PORT_BUS_FIELD), L->tx_blocked_periods, &out);
    if (n->state == MEHAS_NODE_FAULT) mehas_port_valve_safe();
    send_queued(L, &out); /* a refusal here counts for the next period */
    L->boundary_us += period_us;
    now_us = mehas_port_time_us();
    if (now_us >= L->boundary_us + period_us) { /* late by a whole period: resume at the present one */
        L->overruns += (uint32_t)((now_us - L->boundary_us) / period_us);
        L->boundary_us = (now_us / period_us) * period_us;
    }
}
