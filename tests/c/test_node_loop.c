/* test_node_loop.c - the target main loop (firmware/app/mehas_node_loop.c) on a fake port:
 * N nodes, each a mehas_node_loop_t over the port contract (port.h), share one fake CAN field
 * bus; the fake ADC samples the real plant (sim/plant), the fake DAC drives it. A run started by
 * real ARM/START frames must reproduce SIL (sim/sil/sil_run.c) bit for bit, both core builds;
 * then parameters saved to the fake flash come back after a reboot (and a corrupted record does
 * not), a failed sensor read faults the node with the valve safe, and an ESTOP frame too. The
 * fake port is a unit-test stand-in for a target's peripherals, nothing more. */
#include <stdio.h>
#include <string.h>

#include "eha_plant.h"
#include "mehas_core_vt.h"
#include "mehas_node_loop.h"
#include "mtest.h"
#include "port.h"
#include "scenario.h"
#include "sil_run.h"

#ifndef SCENARIO_DIR
#define SCENARIO_DIR "scenarios"
#endif

#define MAXN 8
#define QCAP 4096u

/* ---- the fake port: one instance per node, selected by `cur` -------------------------------- */
typedef struct {
    mehas_frame_t q[QCAP];
    uint64_t q_at_us[QCAP]; /* when each frame arrives (is receivable) */
    uint32_t head, tail;
    int32_t u_V_q24;
    uint32_t safe_calls;
    uint64_t first_safe_us; /* time of the first safe-state call since it was cleared (0: none) */
    int sensor_fail;
    uint8_t nv[2][MEHAS_PORT_NV_SLOT_BYTES]; /* two flash slots; 0xFF = erased */
    int nv_cut;            /* >= 0: the power fails after this many byte operations of a write */
    uint32_t nv_writes;
    uint8_t bus_state;     /* MEHAS_BUS_STATE_* the port reports */
    int tx_full;           /* the transmit mailbox refuses every frame */
} fake_node_t;

static fake_node_t fake[MAXN];
static size_t n_fake, cur;
static uint64_t now_us;
static eha_plant_t plant;
static uint32_t frames_sent;

static void q_push_at(fake_node_t *p, const mehas_frame_t *f, uint64_t at_us)
{
    if (p->head - p->tail < QCAP) {
        p->q_at_us[p->head % QCAP] = at_us;
        p->q[p->head++ % QCAP] = *f;
    }
}

static void q_push(fake_node_t *p, const mehas_frame_t *f) { q_push_at(p, f, 0u); }

int mehas_port_init(void) { return MEHAS_OK; }
uint64_t mehas_port_time_us(void) { return now_us; }
int mehas_port_wait_until_us(uint64_t t_us)
{
    if (t_us > now_us) now_us = t_us; /* simulated time: the wait is instant */
    return MEHAS_OK;
}
int mehas_port_read_sensors(mehas_sensors_t *s)
{
    if (fake[cur].sensor_fail) return MEHAS_ERR_STATE;
    s->x1_m_q24 = sil_q(plant.x[cur][0], MEHAS_Q_X1);
    s->x2_m_s_q24 = sil_q(plant.x[cur][1], MEHAS_Q_X2);
    s->x3_N_q11 = sil_q(plant.x[cur][2], MEHAS_Q_X3);
    mehas_sensors_quantize(s); /* the resolution SIL and HIL use */
    return MEHAS_OK;
}
int mehas_port_write_valve(int32_t u) { fake[cur].u_V_q24 = u; return MEHAS_OK; }
void mehas_port_valve_safe(void)
{
    fake[cur].u_V_q24 = 0;
    fake[cur].safe_calls++;
    if (fake[cur].first_safe_us == 0u) fake[cur].first_safe_us = now_us;
}
int mehas_port_can_send(uint8_t bus, const mehas_frame_t *f)
{
    size_t i;
    if (bus != MEHAS_PORT_BUS_FIELD) return MEHAS_ERR_ARG;
    if (fake[cur].tx_full || fake[cur].bus_state == MEHAS_BUS_STATE_OFF) return MEHAS_ERR_STATE;
    for (i = 0; i < n_fake; i++)
        if (i != cur) q_push(&fake[i], f);
    frames_sent++;
    return MEHAS_OK;
}
uint8_t mehas_port_can_state(uint8_t bus) { (void)bus; return fake[cur].bus_state; }
int mehas_port_can_recv(uint8_t bus, mehas_frame_t *f)
{
    fake_node_t *p = &fake[cur];
    if (bus != MEHAS_PORT_BUS_FIELD || p->tail == p->head || p->q_at_us[p->tail % QCAP] > now_us) return 0;
    *f = p->q[p->tail++ % QCAP];
    return 1;
}
/* A flash that tears: a write erases the slot byte by byte (to 0xFF), then programs len bytes;
 * with nv_cut >= 0 the power fails after nv_cut of those byte operations and the slot keeps what
 * was done by then (erased prefix + old rest, or new prefix + erased rest). */
int mehas_port_nv_write(uint8_t slot, const uint8_t *d, uint32_t len)
{
    fake_node_t *p = &fake[cur];
    uint32_t i, ops = 0;
    if (slot > 1u || len > MEHAS_PORT_NV_SLOT_BYTES) return MEHAS_ERR_ARG;
    p->nv_writes++;
    for (i = 0; i < MEHAS_PORT_NV_SLOT_BYTES; i++, ops++) {
        if (p->nv_cut >= 0 && ops >= (uint32_t)p->nv_cut) return MEHAS_ERR_STATE; /* power cut */
        p->nv[slot][i] = 0xFFu;
    }
    for (i = 0; i < len; i++, ops++) {
        if (p->nv_cut >= 0 && ops >= (uint32_t)p->nv_cut) return MEHAS_ERR_STATE;
        p->nv[slot][i] = d[i];
    }
    return MEHAS_OK;
}
int mehas_port_nv_read(uint8_t slot, uint8_t *d, uint32_t len)
{
    if (slot > 1u || len > MEHAS_PORT_NV_SLOT_BYTES) return MEHAS_ERR_ARG;
    memcpy(d, fake[cur].nv[slot], len);
    return MEHAS_OK;
}

static void nv_erase_all(fake_node_t *p)
{
    memset(p->nv, 0xFF, sizeof p->nv);
    p->nv_cut = -1;
}

static void fake_reset(void)
{
    size_t i;
    memset(fake, 0, sizeof fake);
    for (i = 0; i < MAXN; i++) nv_erase_all(&fake[i]);
}

/* ---- helpers ------------------------------------------------------------------------------ */
static unsigned char mem[MAXN][16384];
static mehas_node_loop_t loops[MAXN];
static uint8_t ctr_run, ctr_req, ctr_estop;

static void to_all(const mehas_frame_t *f)
{
    size_t i;
    for (i = 0; i < n_fake; i++) q_push(&fake[i], f);
}

static void run_cmd_all(uint8_t cmd, uint16_t run, uint32_t t0)
{
    mehas_frame_t f;
    mehas_run_cmd_wire_t c;
    c.cmd = cmd;
    c.run_id = run;
    c.t0_tick = t0;
    mehas_pack_run_cmd(&f, 0, mehas_counter_next(&ctr_run), &c);
    to_all(&f);
}

/* The supervisor's heartbeat (session 0x5E55, run hb_run) every 50 ms of simulated time:
 * supervision is on by default in ARMED and RUNNING. */
static uint16_t hb_run;
static uint64_t hb_last_us;
static uint8_t ctr_hb;

static void sup_heartbeat_due(void)
{
    if (hb_run != 0u && (hb_last_us == 0u || now_us - hb_last_us >= 50000u)) {
        mehas_frame_t f;
        mehas_sup_hb_wire_t h;
        size_t i;
        h.run_id = hb_run;
        h.sup_state = 1u;
        h.session_id = 0x5E55u;
        mehas_pack_sup_heartbeat(&f, mehas_counter_next(&ctr_hb), &h);
        for (i = 0; i < n_fake; i++) q_push(&fake[i], &f);
        hb_last_us = now_us == 0u ? 1u : now_us;
    }
}

static void one_period_all(void)
{
    sup_heartbeat_due();
    for (cur = 0; cur < n_fake; cur++) {
        mehas_node_loop_period(&loops[cur]);
        /* the loop skips the IO_VALVE frame only inside its own period: a port that drives
         * mehas_node_period itself (the PIL lockstep loop) still gets the frame */
        CHECK(loops[cur].node.no_valve_frame == 0u);
    }
}

typedef struct {
    double x[20000][MAXN][3];
    double u[20000][MAXN];
    size_t rows;
} traj_t;

static traj_t sil_traj, loop_traj;

static int sil_row(void *user, const sil_row_t *row)
{
    traj_t *t = (traj_t *)user;
    size_t i;
    for (i = 0; i < row->n_nodes; i++) {
        memcpy(t->x[t->rows][i], row->x[i], sizeof t->x[0][0]);
        t->u[t->rows][i] = row->u_V[i];
    }
    t->rows++;
    return 0;
}

/* The scenario through the target loop on the fake port; returns rows. */
static size_t run_loops(const scenario_t *scn, const mehas_core_vt_t *core, size_t n_periods)
{
    size_t i, k;
    const double T = 1.0 / scn->rate_hz;
    const uint32_t t0 = 5u; /* START for period 5: the nodes boot at time 0 */
    char err[256];
    fake_reset();
    n_fake = scn->n_nodes;
    now_us = 0;
    frames_sent = 0;
    CHECK(eha_plant_init(&plant, scn->n_nodes, &scn->plant, &scn->load, (const double(*)[3])scn->x0) == 0);
    for (i = 0; i < n_fake; i++) {
        mehas_params_t p;
        CHECK(core->ctl_size <= sizeof mem[i]);
        CHECK_MSG(scenario_node_params(scn, i, &p, err, sizeof err) == 0, "%s", err);
        cur = i;
        CHECK(mehas_node_loop_init(&loops[i], core, mem[i], (uint8_t)(i + 1), &p, NULL) == MEHAS_OK);
    }
    hb_run = 3u;
    hb_last_us = 0u;
    sup_heartbeat_due(); /* the session that arms */
    run_cmd_all(MEHAS_CMD_ARM, 3, 0);
    run_cmd_all(MEHAS_CMD_START, 3, t0);
    /* boot to t0: the nodes arm and start; the plant waits at x0 */
    while (loops[0].boundary_us / mehas_node_period_us(&loops[0].node) < t0) one_period_all();
    loop_traj.rows = 0;
    for (k = 0; k < n_periods; k++) {
        one_period_all();
        for (i = 0; i < n_fake; i++) {
            memcpy(loop_traj.x[k][i], plant.x[i], sizeof plant.x[i]);
            loop_traj.u[k][i] = sil_unq(fake[i].u_V_q24, MEHAS_Q_U);
            eha_plant_set_u(&plant, i, loop_traj.u[k][i]);
        }
        loop_traj.rows++;
        eha_plant_advance(&plant, T, scn->plant_substeps);
    }
    for (i = 0; i < n_fake; i++) CHECK(loops[i].node.state == MEHAS_NODE_RUNNING && loops[i].overruns == 0u);
    return loop_traj.rows;
}

static void test_loop_equals_sil(const char *path, const mehas_core_vt_t *core, size_t n_periods)
{
    scenario_t scn;
    char err[512];
    size_t k, i, d, diffs = 0;
    double worst_u = 0.0;
    CHECK_MSG(scenario_load(path, &scn, err, sizeof err) == 0, "%s", err);
    sil_traj.rows = 0;
    CHECK_MSG(sil_run(&scn, core, n_periods, sil_row, &sil_traj, err, sizeof err) == 0, "%s", err);
    CHECK(run_loops(&scn, core, n_periods) == n_periods && sil_traj.rows == n_periods);
    for (k = 0; k < n_periods; k++)
        for (i = 0; i < scn.n_nodes; i++) {
            double du = loop_traj.u[k][i] - sil_traj.u[k][i];
            if (du < 0) du = -du;
            if (du > worst_u) worst_u = du;
            for (d = 0; d < 3; d++) diffs += loop_traj.x[k][i][d] != sil_traj.x[k][i][d];
            diffs += loop_traj.u[k][i] != sil_traj.u[k][i];
        }
    CHECK_MSG(diffs == 0, "%s, %s core: %zu values differ from SIL (worst |du| %.3g V)", path, core->name, diffs, worst_u);
    {
        /* and the run did something: the spread shrank */
        double s0 = 0, s1 = 0;
        for (i = 1; i < scn.n_nodes; i++) {
            double a = loop_traj.x[0][i][0] - loop_traj.x[0][0][0], b = loop_traj.x[n_periods - 1][i][0] - loop_traj.x[n_periods - 1][0][0];
            s0 += a < 0 ? -a : a;
            s1 += b < 0 ? -b : b;
        }
        CHECK_MSG(s1 < 0.5 * s0, "%s: spread %.3g -> %.3g", path, s0, s1);
    }
    printf("test_node_loop: %s (%zu nodes, %s core, %zu periods): %s; %u field frames\n", path, scn.n_nodes,
           core->name, n_periods, diffs == 0 ? "loop == SIL for every x and u" : "loop DIFFERS from SIL", frames_sent);
}

static void param_write_then_save(uint8_t node, uint8_t id, float v)
{
    mehas_frame_t f;
    mehas_param_req_wire_t q;
    memset(&q, 0, sizeof q);
    q.op = MEHAS_OP_WRITE;
    q.param_id = id;
    q.value_f32 = mtest_f32(v);
    mehas_pack_param_req(&f, node, mehas_counter_next(&ctr_req), &q);
    to_all(&f);
    q.op = MEHAS_OP_SAVE;
    mehas_pack_param_req(&f, node, mehas_counter_next(&ctr_req), &q);
    to_all(&f);
}

static void test_storage_sensor_fault_estop(const mehas_core_vt_t *core)
{
    uint32_t bits = 0;
    mehas_frame_t f;
    fake_reset();
    n_fake = 1;
    cur = 0;
    now_us = 0;
    memset(&plant, 0, sizeof plant);
    CHECK(mehas_node_loop_init(&loops[0], core, mem[0], 4, NULL, NULL) == MEHAS_OK);
    param_write_then_save(4, MEHAS_PARAM_THETA1, 640.0f);
    mehas_node_loop_period(&loops[0]);
    CHECK(mehas_node_param_read(&loops[0].node, MEHAS_PARAM_THETA1, 0, &bits) == MEHAS_OK && bits == mtest_f32(640.0f));
    CHECK(fake[0].nv_writes == 1u);
    /* reboot: the stored set comes back */
    CHECK(mehas_node_loop_init(&loops[0], core, mem[0], 4, NULL, NULL) == MEHAS_OK);
    CHECK(mehas_node_param_read(&loops[0].node, MEHAS_PARAM_THETA1, 0, &bits) == MEHAS_OK && bits == mtest_f32(640.0f));
    CHECK(loops[0].node.nv_status == MEHAS_NV_STORED);
    /* a corrupted record is refused: defaults, and STATUS says so (nv_fallback, nv_status) */
    fake[0].nv[0][40] ^= 0x40u;
    CHECK(mehas_node_loop_init(&loops[0], core, mem[0], 4, NULL, NULL) == MEHAS_OK);
    CHECK(mehas_node_param_read(&loops[0].node, MEHAS_PARAM_THETA1, 0, &bits) == MEHAS_OK && bits != mtest_f32(640.0f));
    CHECK(loops[0].node.nv_status == MEHAS_NV_CORRUPT);
    CHECK(mehas_node_param_read(&loops[0].node, MEHAS_NPARAM_NV_STATUS, 0, &bits) == MEHAS_OK &&
          bits == mtest_f32((float)MEHAS_NV_CORRUPT));
    {
        mehas_node_out_t o = {0};
        mehas_status_wire_t st;
        mehas_node_fault(&loops[0].node, MEHAS_FAULT_CORE, &o); /* any STATUS */
        CHECK(o.n == 1u);
        mehas_unpack_status(&o.f[0], &st);
        CHECK(st.nv_fallback == 1u);
        run_cmd_all(MEHAS_CMD_RESET_FAULT, 0, 0);
        mehas_node_loop_period(&loops[0]);
    }
    /* an intact record with a value a parameter write refuses (theta3 = -1; CRC recomputed) */
    {
        uint8_t *r = fake[0].nv[0];
        uint32_t off = 16u + 4u * (uint32_t)MEHAS_PARAM_THETA3, v = mtest_f32(-1.0f), crc, len = 0;
        fake[0].nv[0][40] ^= 0x40u; /* undo */
        r[off] = (uint8_t)v; r[off + 1] = (uint8_t)(v >> 8); r[off + 2] = (uint8_t)(v >> 16); r[off + 3] = (uint8_t)(v >> 24);
        len = 16u + ((uint32_t)r[12] | (uint32_t)r[13] << 8);
        crc = mehas_crc32(r, len);
        r[len] = (uint8_t)crc; r[len + 1] = (uint8_t)(crc >> 8); r[len + 2] = (uint8_t)(crc >> 16); r[len + 3] = (uint8_t)(crc >> 24);
        CHECK(mehas_node_loop_init(&loops[0], core, mem[0], 4, NULL, NULL) == MEHAS_OK);
        CHECK(loops[0].node.nv_status == MEHAS_NV_REJECTED);
        CHECK(mehas_node_param_read(&loops[0].node, MEHAS_PARAM_THETA1, 0, &bits) == MEHAS_OK && bits != mtest_f32(640.0f));
    }
    /* nothing stored */
    nv_erase_all(&fake[0]);
    CHECK(mehas_node_loop_init(&loops[0], core, mem[0], 4, NULL, NULL) == MEHAS_OK);
    CHECK(loops[0].node.nv_status == MEHAS_NV_EMPTY);
    /* a failed sensor read while running faults the node and the valve goes safe */
    while (fake[0].tail != fake[0].head) mehas_node_loop_period(&loops[0]);
    run_cmd_all(MEHAS_CMD_ARM, 5, 0);
    run_cmd_all(MEHAS_CMD_START, 5, (uint32_t)(loops[0].boundary_us / mehas_node_period_us(&loops[0].node)) + 2u);
    mehas_node_loop_period(&loops[0]);
    mehas_node_loop_period(&loops[0]);
    mehas_node_loop_period(&loops[0]);
    CHECK(loops[0].node.state == MEHAS_NODE_RUNNING);
    fake[0].sensor_fail = 1;
    fake[0].safe_calls = 0;
    mehas_node_loop_period(&loops[0]);
    CHECK(loops[0].node.state == MEHAS_NODE_FAULT && loops[0].node.fault == MEHAS_FAULT_SENSOR_TIMEOUT);
    CHECK(fake[0].u_V_q24 == 0 && fake[0].safe_calls > 0 && loops[0].sensor_errors == 1u);
    fake[0].sensor_fail = 0;
    run_cmd_all(MEHAS_CMD_RESET_FAULT, 0, 0);
    mehas_node_loop_period(&loops[0]);
    CHECK(loops[0].node.state == MEHAS_NODE_IDLE);
    /* ESTOP from ARMED */
    run_cmd_all(MEHAS_CMD_ARM, 6, 0);
    mehas_node_loop_period(&loops[0]);
    CHECK(loops[0].node.state == MEHAS_NODE_ARMED);
    mehas_pack_estop(&f, mehas_counter_next(&ctr_estop), 7);
    to_all(&f);
    fake[0].safe_calls = 0;
    mehas_node_loop_period(&loops[0]);
    CHECK(loops[0].node.state == MEHAS_NODE_FAULT && loops[0].node.fault == MEHAS_FAULT_ESTOP && fake[0].safe_calls > 0);
    /* an overrun: 10 periods late into period B (due B - 1), the loop handles B, skips B+1..B+8
     * and resumes at B+9, the present one */
    {
        const uint64_t P = mehas_node_period_us(&loops[0].node), B = loops[0].boundary_us;
        now_us = B + 9u * P + 1u;
        mehas_node_loop_period(&loops[0]);
        CHECK(loops[0].overruns == 8u && loops[0].boundary_us == B + 9u * P);
    }
}

/* issue 8: an ESTOP that arrives at a random instant puts the valve safe within one control
 * period of its arrival (the loop's structure: frames are taken at every period boundary); a
 * bus-off or a transmit queue full for MEHAS_TX_BLOCKED_PERIODS periods faults a running node,
 * and only a RESET after the bus is back clears it. Simulated time. */
static void test_estop_latency_and_bus_faults(const mehas_core_vt_t *core)
{
    const uint32_t trials = 500u;
    uint32_t t, i, worst_us = 0u;
    uint64_t sum_us = 0u, P;
    uint32_t rng = 12345u;
    uint16_t run = 20u;
    fake_reset();
    n_fake = 1;
    cur = 0;
    now_us = 0;
    memset(&plant, 0, sizeof plant);
    CHECK(mehas_node_loop_init(&loops[0], core, mem[0], 1, NULL, NULL) == MEHAS_OK);
    P = mehas_node_period_us(&loops[0].node);
    for (t = 0; t < trials; t++) {
        mehas_frame_t f;
        uint64_t t_arrive, lat;
        run++;
        hb_run = run;
        hb_last_us = 0u;
        run_cmd_all(MEHAS_CMD_RESET_FAULT, 0, 0);
        sup_heartbeat_due();
        run_cmd_all(MEHAS_CMD_ARM, run, 0);
        run_cmd_all(MEHAS_CMD_START, run, (uint32_t)(loops[0].boundary_us / P) + 1u);
        for (i = 0; i < 5u; i++) one_period_all();
        CHECK(loops[0].node.state == MEHAS_NODE_RUNNING);
        rng = rng * 1103515245u + 12345u;
        /* between the boundary just handled and the next one, anywhere */
        t_arrive = loops[0].boundary_us - P + 1u + (uint64_t)((rng >> 8) % (uint32_t)P);
        mehas_pack_estop(&f, (uint8_t)(t % 15u), 1);
        q_push_at(&fake[0], &f, t_arrive);
        fake[0].first_safe_us = 0u;
        for (i = 0; i < 3u && fake[0].first_safe_us == 0u; i++) one_period_all();
        CHECK(loops[0].node.state == MEHAS_NODE_FAULT && loops[0].node.fault == MEHAS_FAULT_ESTOP);
        CHECK(fake[0].first_safe_us >= t_arrive && fake[0].u_V_q24 == 0);
        lat = fake[0].first_safe_us - t_arrive;
        CHECK_MSG(lat <= P, "ESTOP latency %llu us > one period (%llu us)", (unsigned long long)lat, (unsigned long long)P);
        if (lat > worst_us) worst_us = (uint32_t)lat;
        sum_us += lat;
    }
    printf("test_node_loop: ESTOP at %u random instants (%s core, period %llu us): valve safe after %.1f us on average, "
           "%u us at worst (bound: one period), simulated time\n", trials, core->name, (unsigned long long)P,
           (double)sum_us / trials, worst_us);
    /* bus-off while RUNNING */
    hb_run = ++run;
    hb_last_us = 0u;
    run_cmd_all(MEHAS_CMD_RESET_FAULT, 0, 0);
    sup_heartbeat_due();
    run_cmd_all(MEHAS_CMD_ARM, run, 0);
    run_cmd_all(MEHAS_CMD_START, run, (uint32_t)(loops[0].boundary_us / P) + 1u);
    for (i = 0; i < 5u; i++) one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_RUNNING);
    fake[0].bus_state = MEHAS_BUS_STATE_PASSIVE;
    one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_RUNNING); /* error-passive: a warning */
    fake[0].bus_state = MEHAS_BUS_STATE_OFF;
    fake[0].safe_calls = 0u;
    one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_FAULT && loops[0].node.fault == MEHAS_FAULT_BUS_OFF);
    CHECK(fake[0].safe_calls > 0u && fake[0].u_V_q24 == 0);
    run_cmd_all(MEHAS_CMD_RESET_FAULT, 0, 0);
    for (i = 0; i < 3u; i++) one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_FAULT); /* still off: refused */
    fake[0].bus_state = MEHAS_BUS_STATE_ACTIVE;
    for (i = 0; i < 3u; i++) one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_FAULT); /* back, but no recovery without a RESET */
    run_cmd_all(MEHAS_CMD_RESET_FAULT, 0, 0);
    one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_IDLE);
    /* a transmit queue that stays full */
    hb_run = ++run;
    hb_last_us = 0u;
    sup_heartbeat_due();
    run_cmd_all(MEHAS_CMD_ARM, run, 0);
    run_cmd_all(MEHAS_CMD_START, run, (uint32_t)(loops[0].boundary_us / P) + 1u);
    for (i = 0; i < 5u; i++) one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_RUNNING);
    fake[0].tx_full = 1;
    for (i = 0; i < 100u && loops[0].node.state == MEHAS_NODE_RUNNING; i++) one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_FAULT && loops[0].node.fault == MEHAS_FAULT_TX_BLOCKED);
    CHECK_MSG(i + 1u >= MEHAS_TX_BLOCKED_PERIODS && i <= MEHAS_TX_BLOCKED_PERIODS + 1u, "faulted after %u periods", i + 1u);
    CHECK(fake[0].u_V_q24 == 0);
    run_cmd_all(MEHAS_CMD_RESET_FAULT, 0, 0);
    for (i = 0; i < 3u; i++) one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_FAULT);
    fake[0].tx_full = 0;
    one_period_all(); /* sends again */
    run_cmd_all(MEHAS_CMD_RESET_FAULT, 0, 0);
    one_period_all();
    CHECK(loops[0].node.state == MEHAS_NODE_IDLE);
    hb_run = 0u;
}

/* SAVE under power cuts: a fake flash that tears each write at a random byte operation (erase
 * or program), then a reboot. The node must come up with the set before the SAVE or the new one,
 * never a mix or garbage; SAVE is refused outside IDLE. */
static void test_power_cuts(const mehas_core_vt_t *core)
{
    const uint32_t cuts = 1000u;
    uint32_t t, old_v, new_v, got, corrupt = 0u, came_old = 0u, came_new = 0u, rng = 777u;
    uint32_t kp_old = 0u, kp_new;
    fake_reset();
    n_fake = 1;
    cur = 0;
    now_us = 0;
    memset(&plant, 0, sizeof plant);
    CHECK(mehas_node_loop_init(&loops[0], core, mem[0], 4, NULL, NULL) == MEHAS_OK);
    /* a first complete SAVE: theta1 = 600 */
    param_write_then_save(4, MEHAS_PARAM_THETA1, 600.0f);
    mehas_node_loop_period(&loops[0]);
    old_v = mtest_f32(600.0f);
    CHECK(mehas_node_param_read(&loops[0].node, MEHAS_PARAM_KP2, 0, &kp_old) == MEHAS_OK);
    for (t = 0; t < cuts; t++) {
        const float v = 601.0f + (float)t;
        int32_t cut;
        rng = rng * 1103515245u + 12345u;
        /* erase 512 + the record's bytes (header, every core and node value, CRC: mehas_node_loop.c)
         * + 20, so that cuts fall before and after the commit point */
        cut = (int32_t)((rng >> 8) % (MEHAS_PORT_NV_SLOT_BYTES + 4u * (4u + (uint32_t)MEHAS_PARAM_COUNT +
                                                                       2u * MEHAS_MAX_NEIGHBOURS +
                                                                       ((uint32_t)MEHAS_NPARAM_END - (uint32_t)MEHAS_NPARAM_HEARTBEAT_PERIOD_MS)) + 20u));
        new_v = mtest_f32(v);
        /* the new set changes two parameters: a mix would show */
        {
            mehas_frame_t f;
            mehas_param_req_wire_t q;
            memset(&q, 0, sizeof q);
            q.op = MEHAS_OP_WRITE;
            q.param_id = MEHAS_PARAM_KP2;
            q.value_f32 = mtest_f32(-29.0f - (float)(t % 7u) - 1.0f);
            mehas_pack_param_req(&f, 4, mehas_counter_next(&ctr_req), &q);
            to_all(&f);
        }
        kp_new = mtest_f32(-29.0f - (float)(t % 7u) - 1.0f);
        fake[0].nv_cut = cut;
        param_write_then_save(4, MEHAS_PARAM_THETA1, v);
        mehas_node_loop_period(&loops[0]);
        fake[0].nv_cut = -1;
        /* power back: reboot */
        CHECK(mehas_node_loop_init(&loops[0], core, mem[0], 4, NULL, NULL) == MEHAS_OK);
        CHECK(mehas_node_param_read(&loops[0].node, MEHAS_PARAM_THETA1, 0, &got) == MEHAS_OK);
        {
            uint32_t kp;
            CHECK(mehas_node_param_read(&loops[0].node, MEHAS_PARAM_KP2, 0, &kp) == MEHAS_OK);
            if (got == old_v && kp == kp_old && loops[0].node.nv_status == MEHAS_NV_STORED) {
                came_old++;
            } else if (got == new_v && kp == kp_new && loops[0].node.nv_status == MEHAS_NV_STORED) {
                came_new++;
                old_v = new_v;
                kp_old = kp_new;
            } else {
                corrupt++;
            }
        }
    }
    CHECK_MSG(corrupt == 0u, "%u of %u power cuts left a mixed or garbage set", corrupt, cuts);
    CHECK(came_old > 0u && came_new > 0u); /* cuts before and after the commit point both happened */
    printf("test_node_loop: %u random power cuts during SAVE (%s core), reboot after each: %u old set, %u new set, "
           "%u corruptions\n", cuts, core->name, came_old, came_new, corrupt);
    /* SAVE outside IDLE: refused, nothing written */
    {
        uint32_t w0 = fake[0].nv_writes;
        hb_run = 50u;
        hb_last_us = 0u;
        sup_heartbeat_due();
        run_cmd_all(MEHAS_CMD_ARM, 50, 0);
        one_period_all();
        CHECK(loops[0].node.state == MEHAS_NODE_ARMED);
        param_write_then_save(4, MEHAS_PARAM_THETA1, 999.0f);
        one_period_all();
        CHECK(fake[0].nv_writes == w0);
        hb_run = 0u;
    }
}

int main(void)
{
    const mehas_core_vt_t *cores[2] = {&mehas_core_float, &mehas_core_fixed};
    size_t c;
    for (c = 0; c < 2; c++) {
        /* 1.5 s each at 10 kHz: through the consensus transient */
        test_loop_equals_sil(SCENARIO_DIR "/paper_sec4.toml", cores[c], 15000);
        test_loop_equals_sil(SCENARIO_DIR "/ring4_weighted.toml", cores[c], 15000);
        test_storage_sensor_fault_estop(cores[c]);
        test_estop_latency_and_bus_faults(cores[c]);
        test_power_cuts(cores[c]);
    }
    return MTEST_SUMMARY("test_node_loop");
}
