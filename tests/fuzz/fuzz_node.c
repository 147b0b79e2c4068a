/* fuzz_node.c - libFuzzer harness: the node application (firmware/app/mehas_node.c) with the
 * real codec and both real core builds, driven through every state by the fuzz input.
 *
 * Input: a 4-byte set-up (core build, observer, neighbours, consensus divider, node id,
 * supervisor timeout), then operations, one byte of kind each followed by its operands:
 *   0 raw field-bus frame (id, dlc, data as given)      4 control period (tick step, sensors)
 *   1 field-bus frame of a chosen function, protected   5 time advance
 *   2 raw I/O-bus frame                                 6 poll (heartbeats, supervisor timeout)
 *   3 I/O-bus frame, protected                          7 RUN_CMD (ARM, START, STOP, RESET_FAULT)
 * "Protected" frames get a valid CRC and alive counter, so the fuzzer reaches the state machine
 * and the payload handling, not only the E2E drop path; raw frames exercise the drops.
 *
 * After every operation the invariants of docs/node.md are checked: the state is a valid one
 * (never BOOT again) and FAULT exactly when a fault is recorded; the valve command is 0 V (the
 * safe value) unless the node stepped the core in RUNNING, and within the valve limit; the
 * IO_VALVE frame carries the returned command; every queued frame is a valid, protected mehas
 * frame of this node on the right bus, and a STATUS frame's active and stale neighbours add up
 * to the configured ones; no output frame is dropped; the node id never changes.
 */
#include <string.h>

#include "fuzz_util.h"
#include "mehas_core_vt.h"
#include "mehas_node.h"

static unsigned char ctl_mem[16384];
static mehas_node_t node;

/* storage hooks: one saved set in memory, so SAVE and RESTORE are fuzzed too */
static int saved_valid;
static mehas_params_t saved_p;
static mehas_node_cfg_t saved_c;
static int st_save(void *user, const mehas_params_t *p, const mehas_node_cfg_t *c)
{
    (void)user;
    saved_p = *p;
    saved_c = *c;
    saved_valid = 1;
    return MEHAS_OK;
}
static int st_load(void *user, mehas_params_t *p, mehas_node_cfg_t *c)
{
    (void)user;
    if (!saved_valid) return MEHAS_ERR_STATE;
    *p = saved_p;
    *c = saved_c;
    return MEHAS_OK;
}

static uint32_t f32_bits(float v)
{
    uint32_t b;
    memcpy(&b, &v, sizeof b);
    return b;
}

static float bits_f32(uint32_t b)
{
    float v;
    memcpy(&v, &b, sizeof v);
    return v;
}

static const uint8_t field_fns[] = {MEHAS_FN_ESTOP,     MEHAS_FN_RUN_CMD,   MEHAS_FN_STATE,     MEHAS_FN_STATE_S,
                                    MEHAS_FN_PARAM_REQ, MEHAS_FN_STATUS,    MEHAS_FN_PARAM_RSP, MEHAS_FN_IO_SENS_A,
                                    MEHAS_FN_IO_VALVE,  0x7u,               0xDu,               0xFu};
static const uint8_t io_fns[] = {MEHAS_FN_IO_SENS_A, MEHAS_FN_IO_SENS_B, MEHAS_FN_IO_VALVE, MEHAS_FN_STATE, 0x9u};

static void check_out(const mehas_node_t *n, const mehas_node_out_t *out)
{
    uint8_t i;
    FZ_ASSERT(out->n < MEHAS_NODE_OUT_MAX); /* room left: nothing was dropped */
    for (i = 0; i < out->n; i++) {
        const mehas_frame_t *f = &out->f[i];
        uint32_t fn = MEHAS_CAN_FN(f->id);
        FZ_ASSERT(f->dlc == 8u && f->id <= 0x7FFu);
        FZ_ASSERT(mehas_e2e_check(f, NULL, NULL) == MEHAS_RX_OK);
        FZ_ASSERT(MEHAS_CAN_NODE(f->id) == n->node_id);
        FZ_ASSERT(fn == MEHAS_FN_STATUS || fn == MEHAS_FN_STATE || fn == MEHAS_FN_STATE_S || fn == MEHAS_FN_PARAM_RSP ||
                  fn == MEHAS_FN_IO_VALVE);
        FZ_ASSERT(out->bus[i] == (fn == MEHAS_FN_IO_VALVE ? MEHAS_NODE_BUS_IO : MEHAS_NODE_BUS_FIELD));
        if (fn == MEHAS_FN_STATUS) {
            mehas_status_wire_t s;
            uint8_t ids[MEHAS_MAX_NEIGHBOURS];
            uint32_t n_cfg = mehas_node_neighbours(n, ids);
            mehas_unpack_status(f, &s);
            /* the neighbours in the sum and those left out add up to the configured ones */
            if (s.state == MEHAS_NODE_RUNNING) {
                FZ_ASSERT(s.n_active <= n_cfg && s.n_active + s.n_stale == n_cfg);
            } else {
                FZ_ASSERT(s.n_active == 0u && s.n_stale == 0u);
            }
            /* a fault is one of the listed codes, or "neighbour id lost" (0x80 | id, id 1..127) */
            FZ_ASSERT(s.state >= MEHAS_NODE_IDLE && s.state <= MEHAS_NODE_FAULT &&
                      (s.fault <= MEHAS_FAULT_NBR_ISOLATED ||
                       ((s.fault & MEHAS_FAULT_NBR_LOST_BASE) != 0u && (s.fault & 0x7Fu) != 0u)));
            FZ_ASSERT((s.state == MEHAS_NODE_FAULT) == (s.fault != MEHAS_FAULT_NONE));
            FZ_ASSERT(s.run_id_lsb == (n->run_id & 0x1Fu));
        }
    }
}

static void check_node(const mehas_node_t *n, uint8_t id)
{
    uint32_t i;
    uint32_t bits = 0u;
    FZ_ASSERT(n->state >= MEHAS_NODE_IDLE && n->state <= MEHAS_NODE_FAULT);
    FZ_ASSERT(n->fault <= MEHAS_FAULT_NBR_ISOLATED ||
              ((n->fault & MEHAS_FAULT_NBR_LOST_BASE) != 0u && (n->fault & 0x7Fu) != 0u));
    FZ_ASSERT((n->state == MEHAS_NODE_FAULT) == (n->fault != MEHAS_FAULT_NONE));
    FZ_ASSERT(n->node_id == id);
    FZ_ASSERT(mehas_params_get(&n->params, MEHAS_PARAM_NODE_ID, 0, &bits) == MEHAS_OK && bits == f32_bits((float)id));
    FZ_ASSERT(n->n_nbr_ids <= MEHAS_MAX_NEIGHBOURS);
    if (n->state == MEHAS_NODE_RUNNING && n->stepped) FZ_ASSERT(n->last_out.n_active_nbrs <= n->n_nbr_ids);
    for (i = 0; i < MEHAS_MAX_NEIGHBOURS; i++) FZ_ASSERT(n->pending_n[i] <= 2u);
    FZ_ASSERT(mehas_node_period_us(n) >= 10u && mehas_node_period_us(n) <= 100000u);
    FZ_ASSERT(mehas_node_divider(n) >= 1u && mehas_node_divider(n) <= 1000u);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fz_in_t in = {data, size};
    const mehas_core_vt_t *core;
    mehas_params_t p;
    mehas_node_cfg_t cfg;
    mehas_sensors_t sens = {0, 0, 0};
    uint64_t now_us = 1000u;
    uint32_t k = 0u;
    uint8_t id, ctr_field[16], c0, c1, c2, c3, nn, i;
    memset(ctr_field, 0, sizeof ctr_field);
    c0 = fz_u8(&in);
    c1 = fz_u8(&in);
    c2 = fz_u8(&in);
    c3 = fz_u8(&in);
    core = (c0 & 1u) ? &mehas_core_fixed : &mehas_core_float;
    FZ_ASSERT(core->ctl_size <= sizeof ctl_mem);
    id = (uint8_t)(c1 % 127u + 1u);
    mehas_params_default(&p);
    (void)mehas_params_set(&p, MEHAS_PARAM_OBSERVER, 0, f32_bits((float)((c0 >> 1) % 3u)));
    (void)mehas_params_set(&p, MEHAS_PARAM_CONSENSUS_DIVIDER, 0, f32_bits((float)(1u + (c2 & 3u))));
    (void)mehas_params_set(&p, MEHAS_PARAM_LINEARIZATION, 0, f32_bits((float)((c2 >> 2) & 1u)));
    nn = (uint8_t)((c0 >> 3) & 7u);
    for (i = 0; i < nn; i++) {
        (void)mehas_params_set(&p, MEHAS_PARAM_NBR_ID, i, f32_bits((float)((id + 1u + i) % 128u)));
        (void)mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, i, f32_bits((float)(1u + ((c2 >> (3u + i % 5u)) & 1u))));
    }
    mehas_node_cfg_default(&cfg);
    cfg.sup_timeout_ms = (c3 & 0x80u) ? (uint32_t)(c3 & 0x7Fu) * 10u : 0u;
    saved_valid = 0;
    FZ_ASSERT(mehas_node_init(&node, core, ctl_mem, id, &p, &cfg, now_us) == MEHAS_OK);
    node.storage.save = st_save;
    node.storage.load = st_load;
    node.storage.user = 0;
    check_node(&node, id);

    while (fz_left(&in)) {
        mehas_node_out_t out;
        mehas_frame_t f;
        uint8_t op = fz_u8(&in), kind = (uint8_t)(op & 7u), sel = (uint8_t)(op >> 3);
        out.n = 0u;
        switch (kind) {
        case 0:
        case 2:
            f.id = fz_u16(&in);
            f.dlc = fz_u8(&in);
            fz_bytes(&in, f.data, 8);
            if (kind == 0) {
                mehas_node_on_field_frame(&node, &f, now_us, &out);
            } else {
                mehas_sensors_t s = sens;
                int r = mehas_node_on_io_frame(&node, &f, &s);
                FZ_ASSERT(r >= 0 && r <= 2);
                if (r == 0) FZ_ASSERT(memcmp(&s, &sens, sizeof s) == 0);
                sens = s;
            }
            break;
        case 1:
        case 3: {
            uint8_t src = fz_u8(&in), fn;
            fn = kind == 1 ? field_fns[sel % sizeof field_fns] : io_fns[sel % sizeof io_fns];
            /* mostly addressed as the node sees real traffic: own id for I/O, PARAM_REQ, RUN_CMD */
            if (src & 0x80u) src = (fn == MEHAS_FN_ESTOP || fn == MEHAS_FN_STATUS) ? 0u : id;
            f.id = MEHAS_CAN_ID(fn, src & 0x7Fu);
            f.dlc = 8u;
            fz_bytes(&in, f.data, 8);
            mehas_e2e_protect(&f, (sel & 0x10u) ? f.data[1] : mehas_counter_next(&ctr_field[fn & 0xFu]));
            if (kind == 1) {
                mehas_node_on_field_frame(&node, &f, now_us, &out);
            } else {
                mehas_sensors_t s = sens;
                int r = mehas_node_on_io_frame(&node, &f, &s);
                FZ_ASSERT(r >= 0 && r <= 2);
                if (r != 0) FZ_ASSERT(MEHAS_CAN_NODE(f.id) == id && (r == 1 ? fn == MEHAS_FN_IO_SENS_A : fn == MEHAS_FN_IO_SENS_B));
                sens = s;
            }
            break;
        }
        case 4: {
            uint8_t was = node.state, io_ctr = fz_u8(&in);
            uint8_t step = (uint8_t)(sel & 3u);
            int32_t u;
            uint32_t limit_q24;
            mehas_valve_wire_t vw;
            if (sel & 4u) { /* sensors from the input rather than the last I/O frames */
                sens.x1_m_q24 = fz_i32(&in) >> (sel >> 3);
                sens.x2_m_s_q24 = fz_i32(&in) >> (sel >> 3);
                sens.x3_N_q11 = fz_i32(&in) >> (sel >> 3);
            }
            k = (step == 3u) ? k + fz_u8(&in) : k + step; /* mostly +1; repeats and skips too */
            u = mehas_node_period(&node, k, &sens, now_us, io_ctr, &out);
            limit_q24 = (uint32_t)(bits_f32(node.params.scalar_f32[MEHAS_PARAM_VALVE_LIMIT_V]) * 16777216.0f) + 1u;
            FZ_ASSERT(out.n >= 1u && MEHAS_CAN_FN(out.f[out.n - 1u].id) == MEHAS_FN_IO_VALVE);
            mehas_unpack_valve(&out.f[out.n - 1u], &vw);
            FZ_ASSERT(vw.u_V_q24 == u);
            FZ_ASSERT(mehas_frame_counter(&out.f[out.n - 1u]) == io_ctr % 15u);
            if (was != MEHAS_NODE_RUNNING || node.state != MEHAS_NODE_RUNNING) {
                FZ_ASSERT(u == 0 && vw.dhat_m_s2_q16 == 0 && vw.limit_flags == 0u); /* safe value */
            }
            FZ_ASSERT((uint32_t)(u < 0 ? -(int64_t)u : (int64_t)u) <= limit_q24);
            break;
        }
        case 5:
            now_us += (uint64_t)fz_u16(&in) * (uint64_t)(1u + sel);
            break;
        case 6:
            mehas_node_poll(&node, now_us, &out);
            break;
        default: { /* 7: RUN_CMD */
            mehas_run_cmd_wire_t c;
            uint8_t a = fz_u8(&in);
            c.cmd = (uint8_t)(1u + (sel & 3u));
            c.run_id = (uint16_t)(a & 3u);
            c.t0_tick = (uint32_t)(a >> 2);
            mehas_pack_run_cmd(&f, (sel & 4u) ? 0u : id, mehas_counter_next(&ctr_field[MEHAS_FN_RUN_CMD]), &c);
            mehas_node_on_field_frame(&node, &f, now_us, &out);
            if (sel & 8u) k = c.t0_tick; /* the port's tick is run-relative from t0 */
            break;
        }
        }
        check_out(&node, &out);
        check_node(&node, id);
        {
            uint8_t ids[MEHAS_MAX_NEIGHBOURS];
            FZ_ASSERT(mehas_node_neighbours(&node, ids) <= MEHAS_MAX_NEIGHBOURS);
            (void)mehas_node_has_state(&node, op, k);
        }
    }
    return 0;
}
