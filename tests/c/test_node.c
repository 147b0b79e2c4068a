/* test_node.c - the node application (firmware/app) with the real codec and both real core builds:
 * state machine, parameter protocol, end-to-end drops, neighbour handling, heartbeat timeout. */
#include <stdio.h>
#include <string.h>

#include "mehas_core_vt.h"
#include "mehas_node.h"
#include "mtest.h"

static unsigned char mem[8192];
static uint8_t ctr_run, ctr_req, ctr_hb, ctr_estop;

static void run_cmd(mehas_node_t *n, uint8_t target, uint8_t cmd, uint16_t run, uint32_t t0, uint64_t now,
                    mehas_node_out_t *out)
{
    mehas_frame_t f;
    mehas_run_cmd_wire_t c;
    c.cmd = cmd;
    c.run_id = run;
    c.t0_tick = t0;
    mehas_pack_run_cmd(&f, target, mehas_counter_next(&ctr_run), &c);
    mehas_node_on_field_frame(n, &f, now, out);
}

static int param_req(mehas_node_t *n, uint8_t op, uint8_t id, uint8_t index, uint32_t v, mehas_param_rsp_wire_t *rsp)
{
    mehas_frame_t f;
    mehas_param_req_wire_t q;
    mehas_node_out_t out;
    uint8_t i;
    q.op = op;
    q.param_id = id;
    q.param_index = index;
    q.value_f32 = v;
    out.n = 0;
    mehas_pack_param_req(&f, n->node_id, mehas_counter_next(&ctr_req), &q);
    mehas_node_on_field_frame(n, &f, 0, &out);
    for (i = 0; i < out.n; i++) {
        if (MEHAS_CAN_FN(out.f[i].id) == MEHAS_FN_PARAM_RSP) {
            CHECK(out.f[i].id == MEHAS_CAN_ID(MEHAS_FN_PARAM_RSP, n->node_id));
            CHECK(mehas_e2e_check(&out.f[i], NULL, NULL) == MEHAS_RX_OK);
            mehas_unpack_param_rsp(&out.f[i], rsp);
            return 1;
        }
    }
    return 0;
}

static void test_state_machine(const mehas_core_vt_t *core)
{
    static mehas_node_t n;
    mehas_node_out_t out = {0};
    mehas_param_rsp_wire_t rsp;
    mehas_sensors_t s = {1 << 20, 0, 0};
    int32_t u;
    CHECK(mehas_node_init(&n, core, mem, 3, NULL, NULL, 0) == MEHAS_OK);
    CHECK(n.state == MEHAS_NODE_IDLE);
    /* parameter round trip and refusal */
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_THETA1, 0, mtest_f32(700.0f), &rsp) == 1);
    CHECK(rsp.status == MEHAS_OK && rsp.value_f32 == mtest_f32(700.0f) && rsp.op == MEHAS_OP_WRITE);
    CHECK(param_req(&n, MEHAS_OP_READ, MEHAS_PARAM_THETA1, 0, 0, &rsp) == 1 && rsp.value_f32 == mtest_f32(700.0f));
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_THETA1, 0, mtest_f32(-1.0f), &rsp) == 1 && rsp.status == MEHAS_ERR_RANGE);
    CHECK(param_req(&n, MEHAS_OP_WRITE, 200, 0, mtest_f32(1.0f), &rsp) == 1 && rsp.status == MEHAS_ERR_PARAM_ID);
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_NPARAM_SUP_TIMEOUT_MS, 0, mtest_f32(250.0f), &rsp) == 1 && rsp.status == MEHAS_OK);
    CHECK(param_req(&n, MEHAS_OP_READ, MEHAS_NPARAM_SUP_TIMEOUT_MS, 0, 0, &rsp) == 1 && rsp.value_f32 == mtest_f32(250.0f));
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_NPARAM_SUP_TIMEOUT_MS, 0, mtest_f32(2.5f), &rsp) == 1 &&
          rsp.status == MEHAS_ERR_NOT_INTEGER);
    CHECK(param_req(&n, MEHAS_OP_SAVE, 0, 0, 0, &rsp) == 1 && rsp.status == MEHAS_ERR_STATE); /* no storage */
    /* neighbour 2 */
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_NBR_ID, 0, mtest_f32(2.0f), &rsp) == 1 && rsp.status == MEHAS_OK);
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_NBR_WEIGHT, 0, mtest_f32(1.0f), &rsp) == 1 && rsp.status == MEHAS_OK);
    /* a command for another node is ignored; ARM for all is not */
    run_cmd(&n, 4, MEHAS_CMD_ARM, 7, 0, 1000, &out);
    CHECK(n.state == MEHAS_NODE_IDLE);
    run_cmd(&n, 0, MEHAS_CMD_ARM, 7, 0, 1000, &out);
    CHECK(n.state == MEHAS_NODE_ARMED && n.run_id == 7);
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_THETA1, 0, mtest_f32(600.0f), &rsp) == 1 && rsp.status == MEHAS_ERR_STATE);
    run_cmd(&n, 0, MEHAS_CMD_START, 8, 0, 1000, &out); /* wrong run id */
    CHECK(n.state == MEHAS_NODE_ARMED);
    run_cmd(&n, 3, MEHAS_CMD_START, 7, 0, 1000, &out);
    CHECK(n.state == MEHAS_NODE_RUNNING);
    out.n = 0;
    u = mehas_node_period(&n, 0, &s, 2000, 0, &out);
    CHECK(u != 0);
    CHECK(out.n == 2); /* STATE (local observer: no STATE_S) + IO_VALVE */
    CHECK(MEHAS_CAN_FN(out.f[0].id) == MEHAS_FN_STATE && out.bus[0] == MEHAS_NODE_BUS_FIELD);
    CHECK(MEHAS_CAN_FN(out.f[1].id) == MEHAS_FN_IO_VALVE && out.bus[1] == MEHAS_NODE_BUS_IO);
    /* supervisor heartbeat timeout (250 ms after ARM, none seen) */
    out.n = 0;
    mehas_node_poll(&n, 1000 + 200000, &out);
    CHECK(n.state == MEHAS_NODE_RUNNING);
    mehas_node_poll(&n, 1000 + 300000, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_SUP_HEARTBEAT);
    out.n = 0;
    CHECK(mehas_node_period(&n, 1, &s, 400000, 1, &out) == 0); /* valve safe in FAULT */
    run_cmd(&n, 0, MEHAS_CMD_RESET_FAULT, 0, 0, 500000, &out);
    CHECK(n.state == MEHAS_NODE_IDLE && n.fault == MEHAS_FAULT_NONE);
    /* e-stop from any state */
    {
        mehas_frame_t f;
        run_cmd(&n, 0, MEHAS_CMD_ARM, 9, 0, 600000, &out);
        CHECK(n.state == MEHAS_NODE_ARMED);
        mehas_pack_estop(&f, mehas_counter_next(&ctr_estop), 42);
        mehas_node_on_field_frame(&n, &f, 600001, &out);
        CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_ESTOP && n.estop_reason == 42);
    }
}

static void test_e2e_and_neighbours(const mehas_core_vt_t *core)
{
    static mehas_node_t n;
    mehas_node_out_t out = {0};
    mehas_params_t p;
    mehas_frame_t f, g;
    mehas_state_wire_t w;
    mehas_sensors_t s = {0, 0, 0};
    mehas_sup_hb_wire_t hb = {1, 1, 0};
    uint32_t crc0;
    mehas_params_default(&p);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 0, mtest_f32(2.0f)) == MEHAS_OK);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, 0, mtest_f32(1.0f)) == MEHAS_OK);
    CHECK(mehas_node_init(&n, core, mem, 1, &p, NULL, 0) == MEHAS_OK);
    run_cmd(&n, 0, MEHAS_CMD_ARM, 1, 0, 0, &out);
    run_cmd(&n, 0, MEHAS_CMD_START, 1, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_RUNNING);
    (void)mehas_node_period(&n, 0, &s, 0, 0, &out);
    memset(&w, 0, sizeof w);
    w.z1_m_q24 = 1 << 22;
    mehas_pack_state(&f, 2, 1, &w); /* node 2, broadcast of period 1 */
    /* corrupted copy: dropped and counted */
    g = f;
    g.data[4] ^= 0x10;
    crc0 = n.rx_field.crc_errors;
    mehas_node_on_field_frame(&n, &g, 0, &out);
    CHECK(n.rx_field.crc_errors == crc0 + 1);
    CHECK(!mehas_node_has_state(&n, 2, 1));
    mehas_node_on_field_frame(&n, &f, 0, &out);
    CHECK(mehas_node_has_state(&n, 2, 1));
    mehas_node_on_field_frame(&n, &f, 0, &out); /* repetition */
    CHECK(n.rx_field.repeated == 1);
    g = f;
    g.dlc = 6;
    mehas_node_on_field_frame(&n, &g, 0, &out);
    CHECK(n.rx_field.bad_dlc == 1);
    g.id = 0x7F0; /* not a mehas function */
    g.dlc = 8;
    mehas_node_on_field_frame(&n, &g, 0, &out);
    CHECK(n.rx_field.unknown_id == 1);
    /* the state of period 1 is held back until period 2 is stepped */
    out.n = 0;
    (void)mehas_node_period(&n, 1, &s, 0, 1, &out);
    CHECK(n.last_out.n_active_nbrs == 0);
    (void)mehas_node_period(&n, 2, &s, 0, 2, &out);
    CHECK(n.last_out.n_active_nbrs == 1);
    /* supervisor heartbeats keep a configured node running */
    n.cfg.sup_timeout_ms = 100;
    mehas_pack_sup_heartbeat(&f, mehas_counter_next(&ctr_hb), &hb);
    mehas_node_on_field_frame(&n, &f, 50000, &out);
    mehas_node_poll(&n, 140000, &out);
    CHECK(n.state == MEHAS_NODE_RUNNING);
    mehas_node_poll(&n, 160000, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_SUP_HEARTBEAT);
}

static void sup_hb(mehas_node_t *n, uint8_t *ctr, uint16_t session, uint16_t run, uint64_t now, mehas_node_out_t *out)
{
    mehas_frame_t f;
    mehas_sup_hb_wire_t hb;
    hb.run_id = run;
    hb.sup_state = 1;
    hb.session_id = session;
    mehas_pack_sup_heartbeat(&f, mehas_counter_next(ctr), &hb);
    mehas_node_on_field_frame(n, &f, now, out);
}

static void estop(mehas_node_t *n, uint8_t target, uint8_t counter, uint64_t now, mehas_node_out_t *out)
{
    mehas_frame_t f;
    mehas_pack_estop(&f, counter, 9);
    f.id = MEHAS_CAN_ID(MEHAS_FN_ESTOP, target);
    mehas_e2e_protect(&f, counter);
    mehas_node_on_field_frame(n, &f, now, out);
}

/* issue 8: ESTOP acts whatever its counter; a new supervisor session restarts counter tracking;
 * supervision is on by default and counts only the arming session's heartbeat for its run. */
static void test_estop_and_sessions(const mehas_core_vt_t *core)
{
    static mehas_node_t n;
    mehas_node_out_t out = {0};
    mehas_frame_t f;
    uint8_t a_run = 0, a_hb = 0, b_run = 0, b_hb = 0;
    mehas_run_cmd_wire_t c = {MEHAS_CMD_ARM, 5, 0};
    CHECK(mehas_node_init(&n, core, mem, 2, NULL, NULL, 0) == MEHAS_OK);
    CHECK(n.cfg.sup_timeout_ms == 500u); /* on by default */
    /* supervisor A: heartbeat, ARM, ESTOP with counter 0 */
    sup_hb(&n, &a_hb, 0x1111, 5, 0, &out);
    mehas_pack_run_cmd(&f, 0, mehas_counter_next(&a_run), &c);
    mehas_node_on_field_frame(&n, &f, 1000, &out);
    CHECK(n.state == MEHAS_NODE_ARMED && n.armed_session == 0x1111);
    estop(&n, 0, 0, 2000, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_ESTOP);
    /* supervisor B, a new process: counters from 0 again. Without its heartbeat, its RUN_CMD
     * with counter 0 is taken for A's repeated frame (A's last one had counter 0)... */
    c.cmd = MEHAS_CMD_RESET_FAULT;
    mehas_pack_run_cmd(&f, 0, 0, &c);
    mehas_node_on_field_frame(&n, &f, 3000, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.rx_field.repeated == 1u);
    /* ...after its heartbeat (a new session) it is not */
    sup_hb(&n, &b_hb, 0x2222, 6, 4000, &out); /* counter 0, like A's first heartbeat */
    CHECK(n.sup_session == 0x2222 && n.rx_field.repeated == 1u);
    mehas_pack_run_cmd(&f, 0, mehas_counter_next(&b_run), &c);
    mehas_node_on_field_frame(&n, &f, 5000, &out);
    CHECK(n.state == MEHAS_NODE_IDLE);
    c.cmd = MEHAS_CMD_ARM;
    c.run_id = 6;
    mehas_pack_run_cmd(&f, 0, mehas_counter_next(&b_run), &c);
    mehas_node_on_field_frame(&n, &f, 6000, &out);
    CHECK(n.state == MEHAS_NODE_ARMED && n.armed_session == 0x2222);
    /* B's ESTOP with counter 0 (the counter A's ESTOP had) acts */
    estop(&n, 0, 0, 7000, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_ESTOP);
    /* a corrupted ESTOP does nothing; one for another node neither; one for this node acts */
    sup_hb(&n, &b_hb, 0x2222, 6, 8000, &out);
    c.cmd = MEHAS_CMD_RESET_FAULT;
    mehas_pack_run_cmd(&f, 0, mehas_counter_next(&b_run), &c);
    mehas_node_on_field_frame(&n, &f, 8000, &out);
    CHECK(n.state == MEHAS_NODE_IDLE);
    mehas_pack_estop(&f, 3, 9);
    f.data[3] ^= 1u;
    mehas_node_on_field_frame(&n, &f, 8000, &out);
    CHECK(n.state == MEHAS_NODE_IDLE);
    {
        uint32_t unknown0 = n.rx_field.unknown_id;
        estop(&n, 7, 4, 8000, &out);
        CHECK(n.state == MEHAS_NODE_IDLE && n.rx_field.unknown_id == unknown0); /* another node's: not a drop */
    }
    estop(&n, 2, 4, 8000, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_ESTOP);
    /* supervision: only the arming session's heartbeat for the armed run keeps the node ARMED */
    mehas_pack_run_cmd(&f, 0, mehas_counter_next(&b_run), &c);
    mehas_node_on_field_frame(&n, &f, 10000, &out);
    c.cmd = MEHAS_CMD_ARM;
    c.run_id = 7;
    mehas_pack_run_cmd(&f, 0, mehas_counter_next(&b_run), &c);
    mehas_node_on_field_frame(&n, &f, 10000, &out);
    CHECK(n.state == MEHAS_NODE_ARMED);
    {
        uint64_t t;
        for (t = 100000; t <= 1000000; t += 100000) {
            sup_hb(&n, &b_hb, 0x2222, 7, t, &out); /* the right one */
            mehas_node_poll(&n, t + 50000, &out);
        }
        CHECK(n.state == MEHAS_NODE_ARMED);
        for (t = 1100000; t <= 1700000; t += 100000) {
            sup_hb(&n, &b_hb, 0x2222, 8, t, &out);   /* wrong run id */
            sup_hb(&n, &a_hb, 0x1111, 7, t, &out);   /* another session */
            sup_hb(&n, &b_hb, 0x2222, 8, t + 1, &out);
            mehas_node_poll(&n, t + 50000, &out);
        }
        CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_SUP_HEARTBEAT);
    }
}

static void arm_and_start(mehas_node_t *n, const mehas_params_t *p, const mehas_node_cfg_t *cfg,
                          const mehas_core_vt_t *core, uint8_t id, mehas_node_out_t *out)
{
    CHECK(mehas_node_init(n, core, mem, id, p, cfg, 0) == MEHAS_OK);
    n->cfg.sup_timeout_ms = 0u; /* not under test here */
    run_cmd(n, 0, MEHAS_CMD_ARM, 1, 0, 0, out);
    run_cmd(n, 0, MEHAS_CMD_START, 1, 0, 0, out);
    CHECK(n->state == MEHAS_NODE_RUNNING);
}

/* STATE and STATE_S of one broadcast are paired by counter, in either order; one lost. */
static void test_state_s_pairing(const mehas_core_vt_t *core)
{
    static mehas_node_t n;
    mehas_node_out_t out = {0};
    mehas_params_t p;
    mehas_frame_t st, ss;
    mehas_state_wire_t w;
    mehas_sensors_t s = {0, 0, 0};
    mehas_params_default(&p);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_OBSERVER, 0, mtest_f32(0.0f)) == MEHAS_OK); /* paper: sends STATE_S */
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 0, mtest_f32(2.0f)) == MEHAS_OK);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, 0, mtest_f32(1.0f)) == MEHAS_OK);
    arm_and_start(&n, &p, NULL, core, 1, &out);
    (void)mehas_node_period(&n, 0, &s, 0, 0, &out);
    memset(&w, 0, sizeof w);
    /* broadcast 1: STATE first (a controller sending by id priority), then STATE_S */
    w.z1_m_q24 = 1 << 20;
    w.s_m_s3_q8 = 1111;
    mehas_pack_state(&st, 2, 1, &w);
    mehas_pack_state_s(&ss, 2, 1, &w);
    mehas_node_on_field_frame(&n, &st, 0, &out);
    CHECK(!mehas_node_has_state(&n, 2, 1)); /* half a pair is not a state */
    mehas_node_on_field_frame(&n, &ss, 0, &out);
    CHECK(mehas_node_has_state(&n, 2, 1));
    CHECK(n.pending_n[0] == 1u && n.pending[0][0].tick == 1u && n.pending[0][0].s_m_s3_q8 == 1111);
    CHECK(n.pending[0][0].z1_m_q24 == (1 << 20));
    (void)mehas_node_period(&n, 1, &s, 0, 1, &out);
    (void)mehas_node_period(&n, 2, &s, 0, 2, &out); /* uses it */
    CHECK(n.pending_n[0] == 0u && n.last_out.n_active_nbrs == 1u);
    /* broadcast 3: STATE_S first, then STATE */
    w.s_m_s3_q8 = 3333;
    mehas_pack_state(&st, 2, 3, &w);
    mehas_pack_state_s(&ss, 2, 3, &w);
    mehas_node_on_field_frame(&n, &ss, 0, &out);
    CHECK(!mehas_node_has_state(&n, 2, 3));
    mehas_node_on_field_frame(&n, &st, 0, &out);
    CHECK(mehas_node_has_state(&n, 2, 3) && n.pending_n[0] == 1u && n.pending[0][0].s_m_s3_q8 == 3333);
    (void)mehas_node_period(&n, 3, &s, 0, 3, &out);
    (void)mehas_node_period(&n, 4, &s, 0, 4, &out);
    /* broadcast 5: its STATE_S is lost; broadcast 6 pairs with its own s, not with 5's */
    w.s_m_s3_q8 = 5555;
    mehas_pack_state(&st, 2, 5, &w);
    mehas_node_on_field_frame(&n, &st, 0, &out);
    (void)mehas_node_period(&n, 5, &s, 0, 5, &out);
    w.s_m_s3_q8 = 6666;
    mehas_pack_state_s(&ss, 2, 6, &w);
    mehas_node_on_field_frame(&n, &ss, 0, &out);
    CHECK(!mehas_node_has_state(&n, 2, 5) && n.pending_n[0] == 0u);
    mehas_pack_state(&st, 2, 6, &w);
    mehas_node_on_field_frame(&n, &st, 0, &out);
    CHECK(n.pending_n[0] == 1u && n.pending[0][0].tick == 6u && n.pending[0][0].s_m_s3_q8 == 6666);
    CHECK(n.unpaired == 1u); /* broadcast 5's STATE, replaced */
    /* and the one where STATE is lost: STATE_S 7 alone, then the pair 8 in STATE-first order */
    (void)mehas_node_period(&n, 6, &s, 0, 6, &out);
    (void)mehas_node_period(&n, 7, &s, 0, 7, &out);
    w.s_m_s3_q8 = 7777;
    mehas_pack_state_s(&ss, 2, 7, &w);
    mehas_node_on_field_frame(&n, &ss, 0, &out);
    w.s_m_s3_q8 = 8888;
    mehas_pack_state(&st, 2, 8, &w);
    mehas_pack_state_s(&ss, 2, 8, &w);
    mehas_node_on_field_frame(&n, &st, 0, &out);
    CHECK(!mehas_node_has_state(&n, 2, 8));
    mehas_node_on_field_frame(&n, &ss, 0, &out);
    CHECK(mehas_node_has_state(&n, 2, 8) && n.pending[0][n.pending_n[0] - 1u].s_m_s3_q8 == 8888);
    CHECK(n.unpaired == 2u);
}

/* A neighbour silent longer than nbr_timeout_us: policy fault / continue; a timeout shorter
 * than two exchange periods (or 0) is refused at ARM. */
static void test_neighbour_loss(const mehas_core_vt_t *core)
{
    static mehas_node_t n;
    mehas_node_out_t out = {0};
    mehas_params_t p;
    mehas_node_cfg_t cfg;
    mehas_frame_t st;
    mehas_state_wire_t w;
    mehas_sensors_t s = {0, 0, 0};
    uint32_t k, k_fault = 0;
    const uint32_t timeout_ticks = 500u; /* default 50 ms at the default 100 us period */
    mehas_params_default(&p);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 0, mtest_f32(2.0f)) == MEHAS_OK);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, 0, mtest_f32(1.0f)) == MEHAS_OK);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 1, mtest_f32(3.0f)) == MEHAS_OK);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, 1, mtest_f32(1.0f)) == MEHAS_OK);
    memset(&w, 0, sizeof w);
    /* policy fault (the default): neighbour 3 sends until period 100, neighbour 2 throughout */
    arm_and_start(&n, &p, NULL, core, 1, &out);
    for (k = 0; k < 1000u && n.state == MEHAS_NODE_RUNNING; k++) {
        int32_t u;
        mehas_pack_state(&st, 2, (uint8_t)(k % 15u), &w);
        mehas_node_on_field_frame(&n, &st, 0, &out);
        if (k <= 100u) {
            mehas_pack_state(&st, 3, (uint8_t)(k % 15u), &w);
            mehas_node_on_field_frame(&n, &st, 0, &out);
        }
        out.n = 0;
        u = mehas_node_period(&n, k, &s, 0, (uint8_t)(k % 15u), &out);
        if (n.state == MEHAS_NODE_FAULT) {
            k_fault = k;
            CHECK(u == 0);
        }
    }
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_NBR_LOST(3));
    /* its last state was sampled at 100 (used from 101 on): stale once older than the timeout,
     * at the latest within the timeout plus one period */
    CHECK_MSG(k_fault > 100u + timeout_ticks && k_fault <= 100u + timeout_ticks + 2u, "fault at period %u", k_fault);
    /* a neighbour never heard from faults the node once the timeout has passed since t0 */
    arm_and_start(&n, &p, NULL, core, 1, &out);
    for (k = 0; k < 1000u && n.state == MEHAS_NODE_RUNNING; k++) {
        mehas_pack_state(&st, 3, (uint8_t)(k % 15u), &w);
        mehas_node_on_field_frame(&n, &st, 0, &out);
        (void)mehas_node_period(&n, k, &s, 0, 0, &out);
    }
    CHECK(n.fault == MEHAS_FAULT_NBR_LOST(2) && k == timeout_ticks + 2u); /* faulted in period 501 */
    /* policy continue: losing 3 is tolerated, losing 2 as well is not */
    mehas_node_cfg_default(&cfg);
    cfg.on_nbr_loss = MEHAS_NBR_LOSS_CONTINUE;
    arm_and_start(&n, &p, &cfg, core, 1, &out);
    for (k = 0; k < 3000u && n.state == MEHAS_NODE_RUNNING; k++) {
        if (k <= 1500u) {
            mehas_pack_state(&st, 2, (uint8_t)(k % 15u), &w);
            mehas_node_on_field_frame(&n, &st, 0, &out);
        }
        if (k <= 100u) {
            mehas_pack_state(&st, 3, (uint8_t)(k % 15u), &w);
            mehas_node_on_field_frame(&n, &st, 0, &out);
        }
        (void)mehas_node_period(&n, k, &s, 0, 0, &out);
        if (k == 1000u) CHECK(n.state == MEHAS_NODE_RUNNING && n.last_out.n_active_nbrs == 1u);
    }
    CHECK(n.fault == MEHAS_FAULT_NBR_ISOLATED && k > 1500u + timeout_ticks && k <= 1500u + timeout_ticks + 3u);
    /* a timeout shorter than two exchange periods, or 0, is a configuration error */
    CHECK(mehas_params_set(&p, MEHAS_PARAM_CONSENSUS_DIVIDER, 0, mtest_f32(10.0f)) == MEHAS_OK);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_TIMEOUT_US, 0, mtest_f32(1900.0f)) == MEHAS_OK); /* 19 < 20 periods */
    CHECK(mehas_node_init(&n, core, mem, 1, &p, NULL, 0) == MEHAS_OK);
    run_cmd(&n, 0, MEHAS_CMD_ARM, 1, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_CONFIG);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_TIMEOUT_US, 0, mtest_f32(0.0f)) == MEHAS_OK);
    CHECK(mehas_node_init(&n, core, mem, 1, &p, NULL, 0) == MEHAS_OK);
    run_cmd(&n, 0, MEHAS_CMD_ARM, 1, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_CONFIG);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_TIMEOUT_US, 0, mtest_f32(2000.0f)) == MEHAS_OK); /* exactly 2 */
    CHECK(mehas_node_init(&n, core, mem, 1, &p, NULL, 0) == MEHAS_OK);
    run_cmd(&n, 0, MEHAS_CMD_ARM, 1, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_ARMED);
}

/* Bus-off and a blocked transmit queue fault a running node; RESET only once the bus is back. */
static void test_bus_faults(const mehas_core_vt_t *core)
{
    static mehas_node_t n;
    mehas_node_out_t out = {0};
    uint32_t k;
    arm_and_start(&n, NULL, NULL, core, 1, &out);
    mehas_node_bus_state(&n, MEHAS_BUS_STATE_PASSIVE, 0, &out); /* a warning only */
    CHECK(n.state == MEHAS_NODE_RUNNING);
    mehas_node_bus_state(&n, MEHAS_BUS_STATE_OFF, 0, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_BUS_OFF);
    run_cmd(&n, 0, MEHAS_CMD_RESET_FAULT, 0, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_FAULT); /* the bus is still off */
    mehas_node_bus_state(&n, MEHAS_BUS_STATE_ACTIVE, 0, &out);
    CHECK(n.state == MEHAS_NODE_FAULT); /* no recovery by itself */
    run_cmd(&n, 0, MEHAS_CMD_RESET_FAULT, 0, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_IDLE);
    mehas_node_bus_state(&n, MEHAS_BUS_STATE_OFF, 0, &out);
    CHECK(n.state == MEHAS_NODE_IDLE); /* IDLE: no fault, nothing to make safe */
    mehas_node_bus_state(&n, MEHAS_BUS_STATE_ACTIVE, 0, &out);
    arm_and_start(&n, NULL, NULL, core, 1, &out);
    for (k = 1; k < MEHAS_TX_BLOCKED_PERIODS; k++) mehas_node_bus_state(&n, MEHAS_BUS_STATE_ACTIVE, k, &out);
    CHECK(n.state == MEHAS_NODE_RUNNING);
    mehas_node_bus_state(&n, MEHAS_BUS_STATE_ACTIVE, MEHAS_TX_BLOCKED_PERIODS, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_TX_BLOCKED);
    run_cmd(&n, 0, MEHAS_CMD_RESET_FAULT, 0, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_FAULT); /* still blocked */
    mehas_node_bus_state(&n, MEHAS_BUS_STATE_ACTIVE, 0, &out);
    run_cmd(&n, 0, MEHAS_CMD_RESET_FAULT, 0, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_IDLE);
}

/* A neighbour slot naming node 0 (the supervisor / broadcast address) cannot ARM: the core would
 * take node 0's STATE frames while the node's own neighbour list (STATUS counts, hold-back,
 * lockstep wait) leaves it out (found with tests/fuzz/fuzz_node.c, reproducer
 * tests/fuzz/corpus/node/regress_neighbour_node0). */
static void test_neighbour_node0(const mehas_core_vt_t *core)
{
    static mehas_node_t n;
    mehas_node_out_t out = {0};
    mehas_params_t p;
    mehas_params_default(&p);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 0, mtest_f32(0.0f)) == MEHAS_OK);
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, 0, mtest_f32(1.0f)) == MEHAS_OK);
    CHECK(mehas_node_init(&n, core, mem, 5, &p, NULL, 0) == MEHAS_OK);
    run_cmd(&n, 0, MEHAS_CMD_ARM, 1, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_FAULT && n.fault == MEHAS_FAULT_CONFIG);
    /* weight 0 leaves the slot unused: that set arms */
    CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, 0, mtest_f32(0.0f)) == MEHAS_OK);
    CHECK(mehas_node_init(&n, core, mem, 5, &p, NULL, 0) == MEHAS_OK);
    run_cmd(&n, 0, MEHAS_CMD_ARM, 1, 0, 0, &out);
    CHECK(n.state == MEHAS_NODE_ARMED);
}

/* The integers the node decodes once per parameter set (period, divider, observer, neighbour
 * timeout) follow every change of the set: a write, DEFAULTS, RESTORE; the STATE frame counter,
 * counted from broadcast to broadcast, equals (k / divider) % 15 over any period sequence; a
 * port that writes the valve itself gets no IO_VALVE frame. */
static mehas_params_t stored_p;
static mehas_node_cfg_t stored_c;
static int store_save(void *user, const mehas_params_t *p, const mehas_node_cfg_t *c)
{
    (void)user;
    stored_p = *p;
    stored_c = *c;
    return MEHAS_OK;
}
static int store_load(void *user, mehas_params_t *p, mehas_node_cfg_t *c)
{
    (void)user;
    *p = stored_p;
    *c = stored_c;
    return MEHAS_OK;
}

static void test_cached_params(const mehas_core_vt_t *core)
{
    static mehas_node_t n;
    mehas_node_out_t out = {0};
    mehas_param_rsp_wire_t rsp;
    mehas_params_t p;
    mehas_sensors_t s = {0, 0, 0};
    uint32_t i, k, frames = 0, bad = 0;
    static const uint32_t divs[] = {1u, 2u, 3u, 7u, 10u};
    CHECK(mehas_node_init(&n, core, mem, 1, NULL, NULL, 0) == MEHAS_OK);
    n.storage.save = store_save;
    n.storage.load = store_load;
    n.storage.user = 0;
    CHECK(mehas_node_period_us(&n) == 100u && mehas_node_divider(&n) == 1u);
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_PERIOD_US, 0, mtest_f32(250.0f), &rsp) == 1 && rsp.status == MEHAS_OK);
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_CONSENSUS_DIVIDER, 0, mtest_f32(4.0f), &rsp) == 1 &&
          rsp.status == MEHAS_OK);
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_OBSERVER, 0, mtest_f32(0.0f), &rsp) == 1 && rsp.status == MEHAS_OK);
    CHECK(mehas_node_period_us(&n) == 250u && mehas_node_divider(&n) == 4u && n.paper_observer == 1u);
    CHECK(param_req(&n, MEHAS_OP_WRITE, MEHAS_PARAM_PERIOD_US, 0, mtest_f32(-5.0f), &rsp) == 1 &&
          rsp.status != MEHAS_OK);
    CHECK(mehas_node_period_us(&n) == 250u); /* a refused write changes nothing */
    CHECK(param_req(&n, MEHAS_OP_SAVE, 0, 0, 0, &rsp) == 1 && rsp.status == MEHAS_OK);
    CHECK(param_req(&n, MEHAS_OP_DEFAULTS, 0, 0, 0, &rsp) == 1 && rsp.status == MEHAS_OK);
    CHECK(mehas_node_period_us(&n) == 100u && mehas_node_divider(&n) == 1u && n.paper_observer == 0u);
    CHECK(param_req(&n, MEHAS_OP_RESTORE, 0, 0, 0, &rsp) == 1 && rsp.status == MEHAS_OK);
    CHECK(mehas_node_period_us(&n) == 250u && mehas_node_divider(&n) == 4u && n.paper_observer == 1u);
    /* the frame counter of every STATE over consecutive periods, jumps, repeats and restarts */
    for (i = 0; i < sizeof divs / sizeof divs[0]; i++) {
        mehas_params_default(&p);
        CHECK(mehas_params_set(&p, MEHAS_PARAM_CONSENSUS_DIVIDER, 0, mtest_f32((float)divs[i])) == MEHAS_OK);
        CHECK(mehas_params_set(&p, MEHAS_PARAM_NBR_TIMEOUT_US, 0, mtest_f32(1.0e7f)) == MEHAS_OK);
        arm_and_start(&n, &p, NULL, core, 1, &out);
        for (k = 0; k < 3000u && n.state == MEHAS_NODE_RUNNING; k++) {
            /* mostly consecutive; a jump of 1..40 every 97th; a repeat every 211th; a restart */
            uint32_t kr = k < 1000u ? k : k < 2000u ? k + (k / 97u) * 23u - (k % 211u == 0u ? 1u : 0u)
                                                  : k - 2000u;
            uint8_t j;
            if (k == 2000u) {
                run_cmd(&n, 0, MEHAS_CMD_STOP, 1, 0, 0, &out);
                arm_and_start(&n, &p, NULL, core, 1, &out);
            }
            out.n = 0;
            (void)mehas_node_period(&n, kr, &s, 0, 0, &out);
            for (j = 0; j < out.n; j++) {
                if (MEHAS_CAN_FN(out.f[j].id) == MEHAS_FN_STATE) {
                    frames++;
                    bad += mehas_frame_counter(&out.f[j]) != (kr / divs[i]) % MEHAS_COUNTER_MOD;
                    bad += kr % divs[i] != 0u;
                }
            }
        }
        CHECK(n.state == MEHAS_NODE_RUNNING);
    }
    CHECK_MSG(bad == 0u && frames > 3000u, "%u STATE frames, %u wrong counters", frames, bad);
    /* no_valve_frame: the period queues STATE only */
    mehas_params_default(&p);
    arm_and_start(&n, &p, NULL, core, 1, &out);
    n.no_valve_frame = 1u;
    out.n = 0;
    (void)mehas_node_period(&n, 0, &s, 0, 0, &out);
    CHECK(out.n == 1u && MEHAS_CAN_FN(out.f[0].id) == MEHAS_FN_STATE);
}

int main(void)
{
    test_cached_params(&mehas_core_float);
    test_cached_params(&mehas_core_fixed);
    test_estop_and_sessions(&mehas_core_float);
    test_state_s_pairing(&mehas_core_float);
    test_state_s_pairing(&mehas_core_fixed);
    test_neighbour_loss(&mehas_core_float);
    test_neighbour_loss(&mehas_core_fixed);
    test_bus_faults(&mehas_core_float);
    test_state_machine(&mehas_core_float);
    test_state_machine(&mehas_core_fixed);
    test_e2e_and_neighbours(&mehas_core_float);
    test_e2e_and_neighbours(&mehas_core_fixed);
    test_neighbour_node0(&mehas_core_float);
    test_neighbour_node0(&mehas_core_fixed);
    return MTEST_SUMMARY("test_node");
}
