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
    mehas_sup_hb_wire_t hb = {1, 1};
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

int main(void)
{
    test_state_machine(&mehas_core_float);
    test_state_machine(&mehas_core_fixed);
    test_e2e_and_neighbours(&mehas_core_float);
    test_e2e_and_neighbours(&mehas_core_fixed);
    test_neighbour_node0(&mehas_core_float);
    test_neighbour_node0(&mehas_core_fixed);
    return MTEST_SUMMARY("test_node");
}
