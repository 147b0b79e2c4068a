/* fuzz_proto.c - libFuzzer harness: the frame codec and the end-to-end check
 * (firmware/proto/mehas_proto.c).
 *
 * The input is a sequence of 13-byte records: flags, id (2 bytes, little endian), dlc, data[8],
 * node. Each record is one received frame and one value to encode:
 *   - the frame goes through mehas_e2e_check with one receive track for all records, checked
 *     against a reference model of docs/protocol.md (outcome and every counter); flags bit 0
 *     re-protects the frame first (CRC and counter made valid) so the counter logic is reached,
 *     bit 1 then keeps the input's DLC, bit 2 sets the counter to 15 under a valid CRC;
 *   - every unpack function reads the frame; pack(unpack(frame)) must decode to the same values
 *     (decode(encode(y)) == y for every decodable y) and pass the E2E check;
 *   - the record's bytes, read as the fields of every frame kind, are packed and unpacked: the
 *     result must be the value rounded and saturated as the wire format says (an independent
 *     reference of the signal layout in firmware/proto/mehas.dbc), and single-bit corruptions
 *     of the packed frame must be detected;
 *   - mehas_state_tick must return a broadcast period with the frame's counter, at most 14
 *     broadcast periods old.
 */
#include <string.h>

#include "fuzz_util.h"
#include "mehas_proto.h"

/* ---- reference wire quantization (firmware/proto/mehas.dbc): round half up, saturate ---- */
static int64_t ref_floor_div(int64_t x, int64_t d) /* d > 0 */
{
    return x >= 0 ? x / d : -((-x + d - 1) / d);
}

/* core value v -> wire value in a signed field of len bits, dropping k fraction bits */
static int64_t ref_wire(int64_t v, unsigned k, unsigned len)
{
    int64_t hi = ((int64_t)1 << (len - 1u)) - 1, lo = -hi - 1;
    int64_t w = (k == 0u) ? v : ref_floor_div(v + ((int64_t)1 << (k - 1u)), (int64_t)1 << k);
    return w > hi ? hi : (w < lo ? lo : w);
}

static int32_t ref_quant(int32_t v, unsigned k, unsigned len)
{
    return (int32_t)(ref_wire(v, k, len) * ((int64_t)1 << k));
}

static uint8_t ref_sat(uint32_t v, unsigned len)
{
    uint32_t max = (1u << len) - 1u;
    return (uint8_t)(v > max ? max : v);
}

/* ---- reference E2E receiver -------------------------------------------------------------- */
typedef struct {
    int valid;
    unsigned last;
    mehas_rx_stats_t st;
} ref_rx_t;

static void ref_inc(uint32_t *c, uint32_t n) { *c = (*c > 0xFFFFFFFFu - n) ? 0xFFFFFFFFu : *c + n; }

static int ref_check(ref_rx_t *r, const mehas_frame_t *f)
{
    uint8_t buf[9];
    unsigned ctr;
    if (f->dlc != 8u) {
        ref_inc(&r->st.bad_dlc, 1u);
        return MEHAS_RX_BAD_DLC;
    }
    buf[0] = (uint8_t)(f->id & 0xFFu);
    buf[1] = (uint8_t)((f->id >> 8) & 0xFFu);
    memcpy(buf + 2, f->data + 1, 7);
    if (mehas_crc8_j1850(buf, 9u) != f->data[0]) {
        ref_inc(&r->st.crc_errors, 1u);
        return MEHAS_RX_CRC;
    }
    ctr = f->data[1] & 0x0Fu;
    if (ctr == 15u) {
        ref_inc(&r->st.bad_counter, 1u);
        return MEHAS_RX_BAD_COUNTER;
    }
    if (r->valid && ctr == r->last) {
        ref_inc(&r->st.repeated, 1u);
        return MEHAS_RX_REPEATED;
    }
    if (r->valid) {
        ref_inc(&r->st.lost, (ctr + 15u - r->last) % 15u - 1u);
    }
    r->valid = 1;
    r->last = ctr;
    ref_inc(&r->st.accepted, 1u);
    return MEHAS_RX_OK;
}

static void check_protected(const mehas_frame_t *f, uint32_t fn, uint8_t node, uint8_t counter)
{
    mehas_frame_t g;
    unsigned bit;
    FZ_ASSERT(f->id == MEHAS_CAN_ID(fn, node) && f->id <= 0x7FFu && f->dlc == 8u);
    FZ_ASSERT(mehas_frame_counter(f) == counter % 15u);
    FZ_ASSERT(mehas_e2e_check(f, NULL, NULL) == MEHAS_RX_OK);
    /* every single-bit error in the frame (CRC byte, counter, payload) or in the 11-bit id is
     * a CRC mismatch: the CRC covers the id and bytes 1..7 */
    bit = (unsigned)(counter * 7u + node) % 75u;
    g = *f;
    if (bit < 64u) {
        g.data[bit / 8u] ^= (uint8_t)(1u << (bit % 8u));
    } else {
        g.id ^= 1u << (bit - 64u);
    }
    FZ_ASSERT(mehas_e2e_check(&g, NULL, NULL) == MEHAS_RX_CRC);
}

/* decode(frame) -> encode -> decode gives the same values, and the encoded frame is valid */
static void check_decode_roundtrip(const mehas_frame_t *f, uint8_t node, uint8_t counter)
{
    mehas_frame_t g;
    {
        mehas_state_wire_t a, b;
        memset(&a, 0, sizeof a);
        memset(&b, 0, sizeof b);
        mehas_unpack_state(f, &a);
        mehas_pack_state(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_STATE, node, counter);
        mehas_unpack_state(&g, &b);
        FZ_ASSERT(a.z1_m_q24 == b.z1_m_q24 && a.z2_m_s_q24 == b.z2_m_s_q24 && a.z3_m_s2_q16 == b.z3_m_s2_q16);
        mehas_unpack_state_s(f, &a);
        mehas_pack_state_s(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_STATE_S, node, counter);
        mehas_unpack_state_s(&g, &b);
        FZ_ASSERT(a.s_m_s3_q8 == b.s_m_s3_q8 && a.dhat_m_s2_q16 == b.dhat_m_s2_q16 && a.limit_flags == b.limit_flags);
    }
    {
        mehas_sensors_t a = {0, 0, 0}, b = {0, 0, 0};
        mehas_unpack_sens_a(f, &a);
        mehas_unpack_sens_b(f, &a);
        mehas_pack_sens_a(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_IO_SENS_A, node, counter);
        mehas_unpack_sens_a(&g, &b);
        mehas_pack_sens_b(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_IO_SENS_B, node, counter);
        mehas_unpack_sens_b(&g, &b);
        FZ_ASSERT(a.x1_m_q24 == b.x1_m_q24 && a.x2_m_s_q24 == b.x2_m_s_q24 && a.x3_N_q11 == b.x3_N_q11);
    }
    {
        mehas_valve_wire_t a, b;
        mehas_unpack_valve(f, &a);
        mehas_pack_valve(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_IO_VALVE, node, counter);
        mehas_unpack_valve(&g, &b);
        FZ_ASSERT(a.u_V_q24 == b.u_V_q24 && a.dhat_m_s2_q16 == b.dhat_m_s2_q16 && a.limit_flags == b.limit_flags);
    }
    {
        mehas_status_wire_t a, b;
        mehas_unpack_status(f, &a);
        mehas_pack_status(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_STATUS, node, counter);
        mehas_unpack_status(&g, &b);
        FZ_ASSERT(memcmp(&a, &b, sizeof a) == 0);
    }
    {
        mehas_sup_hb_wire_t a, b;
        mehas_unpack_sup_heartbeat(f, &a);
        mehas_pack_sup_heartbeat(&g, counter, &a);
        check_protected(&g, MEHAS_FN_STATUS, 0u, counter);
        mehas_unpack_sup_heartbeat(&g, &b);
        FZ_ASSERT(a.run_id == b.run_id && a.sup_state == b.sup_state);
    }
    {
        mehas_run_cmd_wire_t a, b;
        mehas_unpack_run_cmd(f, &a);
        mehas_pack_run_cmd(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_RUN_CMD, node, counter);
        mehas_unpack_run_cmd(&g, &b);
        FZ_ASSERT(a.cmd == b.cmd && a.run_id == b.run_id && a.t0_tick == b.t0_tick);
    }
    {
        uint8_t r = mehas_unpack_estop(f);
        mehas_pack_estop(&g, counter, r);
        check_protected(&g, MEHAS_FN_ESTOP, 0u, counter);
        FZ_ASSERT(mehas_unpack_estop(&g) == r);
    }
    {
        mehas_param_req_wire_t a, b;
        mehas_param_rsp_wire_t c, d;
        mehas_unpack_param_req(f, &a);
        mehas_pack_param_req(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_PARAM_REQ, node, counter);
        mehas_unpack_param_req(&g, &b);
        FZ_ASSERT(a.op == b.op && a.param_id == b.param_id && a.param_index == b.param_index &&
                  a.value_f32 == b.value_f32);
        mehas_unpack_param_rsp(f, &c);
        mehas_pack_param_rsp(&g, node, counter, &c);
        check_protected(&g, MEHAS_FN_PARAM_RSP, node, counter);
        mehas_unpack_param_rsp(&g, &d);
        FZ_ASSERT(c.op == d.op && c.status == d.status && c.param_id == d.param_id && c.value_f32 == d.value_f32);
    }
}

/* arbitrary values -> encode -> decode: rounded and saturated exactly as the wire format says */
static void check_encode(fz_in_t *in, uint8_t node, uint8_t counter)
{
    mehas_frame_t g;
    {
        mehas_state_wire_t a, b;
        mehas_state_msg_t m;
        a.z1_m_q24 = fz_i32(in);
        a.z2_m_s_q24 = fz_i32(in);
        a.z3_m_s2_q16 = fz_i32(in);
        a.s_m_s3_q8 = fz_i32(in);
        a.dhat_m_s2_q16 = fz_i32(in);
        a.limit_flags = fz_u8(in);
        mehas_pack_state(&g, node, counter, &a);
        mehas_unpack_state(&g, &b);
        FZ_ASSERT(b.z1_m_q24 == ref_quant(a.z1_m_q24, 5u, 20u));
        FZ_ASSERT(b.z2_m_s_q24 == ref_quant(a.z2_m_s_q24, 11u, 16u));
        FZ_ASSERT(b.z3_m_s2_q16 == ref_quant(a.z3_m_s2_q16, 8u, 16u));
        mehas_pack_state_s(&g, node, counter, &a);
        mehas_unpack_state_s(&g, &b);
        FZ_ASSERT(b.s_m_s3_q8 == ref_quant(a.s_m_s3_q8, 0u, 28u));
        FZ_ASSERT(b.dhat_m_s2_q16 == ref_quant(a.dhat_m_s2_q16, 6u, 20u));
        FZ_ASSERT(b.limit_flags == (a.limit_flags & 0x0Fu));
        /* the SIL's quantization function is the same map */
        m.tick = 0u;
        m.node_id = node;
        m.z1_m_q24 = a.z1_m_q24;
        m.z2_m_s_q24 = a.z2_m_s_q24;
        m.z3_m_s2_q16 = a.z3_m_s2_q16;
        m.s_m_s3_q8 = a.s_m_s3_q8;
        mehas_state_msg_quantize(&m);
        FZ_ASSERT(m.z1_m_q24 == ref_quant(a.z1_m_q24, 5u, 20u) && m.z2_m_s_q24 == ref_quant(a.z2_m_s_q24, 11u, 16u) &&
                  m.z3_m_s2_q16 == ref_quant(a.z3_m_s2_q16, 8u, 16u) && m.s_m_s3_q8 == ref_quant(a.s_m_s3_q8, 0u, 28u));
    }
    {
        mehas_sensors_t a, b = {0, 0, 0}, q;
        a.x1_m_q24 = fz_i32(in);
        a.x2_m_s_q24 = fz_i32(in);
        a.x3_N_q11 = fz_i32(in);
        mehas_pack_sens_a(&g, node, counter, &a);
        check_protected(&g, MEHAS_FN_IO_SENS_A, node, counter);
        mehas_unpack_sens_a(&g, &b);
        mehas_pack_sens_b(&g, node, counter, &a);
        mehas_unpack_sens_b(&g, &b);
        FZ_ASSERT(b.x1_m_q24 == ref_quant(a.x1_m_q24, 2u, 26u) && b.x2_m_s_q24 == ref_quant(a.x2_m_s_q24, 2u, 26u) &&
                  b.x3_N_q11 == a.x3_N_q11);
        q = a;
        mehas_sensors_quantize(&q);
        FZ_ASSERT(memcmp(&q, &b, sizeof q) == 0);
    }
    {
        mehas_valve_wire_t a, b;
        a.u_V_q24 = fz_i32(in);
        a.dhat_m_s2_q16 = fz_i32(in);
        a.limit_flags = fz_u8(in);
        mehas_pack_valve(&g, node, counter, &a);
        mehas_unpack_valve(&g, &b);
        FZ_ASSERT(b.u_V_q24 == a.u_V_q24 && b.dhat_m_s2_q16 == ref_quant(a.dhat_m_s2_q16, 6u, 16u) &&
                  b.limit_flags == (a.limit_flags & 0x0Fu));
        mehas_valve_quantize(&a);
        FZ_ASSERT(a.dhat_m_s2_q16 == b.dhat_m_s2_q16);
    }
    {
        mehas_status_wire_t a, b;
        a.state = fz_u8(in);
        a.fault = fz_u8(in);
        a.numeric_fixed = fz_u8(in);
        a.n_active = fz_u8(in);
        a.n_stale = fz_u8(in);
        a.crc_errors = fz_u8(in);
        a.counter_errors = fz_u8(in);
        a.other_drops = fz_u8(in);
        a.run_id_lsb = fz_u8(in);
        a.nv_fallback = fz_u8(in);
        mehas_pack_status(&g, node, counter, &a);
        mehas_unpack_status(&g, &b);
        FZ_ASSERT(b.nv_fallback == ref_sat(a.nv_fallback, 1u));
        FZ_ASSERT(b.state == ref_sat(a.state, 3u) && b.fault == a.fault && b.numeric_fixed == ref_sat(a.numeric_fixed, 1u) &&
                  b.n_active == ref_sat(a.n_active, 5u) && b.n_stale == ref_sat(a.n_stale, 5u) &&
                  b.crc_errors == a.crc_errors && b.counter_errors == a.counter_errors &&
                  b.other_drops == a.other_drops && b.run_id_lsb == (a.run_id_lsb & 0x1Fu));
    }
    {
        mehas_sup_hb_wire_t a, b;
        mehas_run_cmd_wire_t c, d;
        mehas_param_req_wire_t q, r;
        mehas_param_rsp_wire_t s, t;
        uint8_t reason = fz_u8(in);
        a.run_id = fz_u16(in);
        a.sup_state = fz_u8(in);
        mehas_pack_sup_heartbeat(&g, counter, &a);
        mehas_unpack_sup_heartbeat(&g, &b);
        FZ_ASSERT(b.run_id == a.run_id && b.sup_state == ref_sat(a.sup_state, 4u));
        c.cmd = fz_u8(in);
        c.run_id = fz_u16(in);
        c.t0_tick = fz_u32(in);
        mehas_pack_run_cmd(&g, node, counter, &c);
        mehas_unpack_run_cmd(&g, &d);
        FZ_ASSERT(d.cmd == ref_sat(c.cmd, 4u) && d.run_id == c.run_id && d.t0_tick == c.t0_tick);
        mehas_pack_estop(&g, counter, reason);
        FZ_ASSERT(mehas_unpack_estop(&g) == reason);
        q.op = fz_u8(in);
        q.param_id = fz_u8(in);
        q.param_index = fz_u8(in);
        q.value_f32 = fz_u32(in);
        mehas_pack_param_req(&g, node, counter, &q);
        mehas_unpack_param_req(&g, &r);
        FZ_ASSERT(r.op == ref_sat(q.op, 4u) && r.param_id == q.param_id && r.param_index == q.param_index &&
                  r.value_f32 == q.value_f32);
        s.op = fz_u8(in);
        s.status = (int8_t)(int)((int)fz_u8(in) - 128);
        s.param_id = fz_u8(in);
        s.value_f32 = fz_u32(in);
        mehas_pack_param_rsp(&g, node, counter, &s);
        mehas_unpack_param_rsp(&g, &t);
        FZ_ASSERT(t.op == ref_sat(s.op, 4u) && t.status == s.status && t.param_id == s.param_id &&
                  t.value_f32 == s.value_f32);
    }
}

static void check_state_tick(uint8_t counter, uint32_t tick_now, uint32_t div_in)
{
    uint32_t div = div_in == 0u ? 1u : div_in;
    uint32_t t = mehas_state_tick(counter, tick_now, div_in);
    uint32_t b_now = tick_now / div;
    uint32_t age_ticks = tick_now - t; /* modulo 2^32, as documented */
    FZ_ASSERT(age_ticks / div <= 14u);
    if (b_now >= 14u) { /* no wrap before period 0 */
        FZ_ASSERT(t % div == 0u && (t / div) % 15u == counter % 15u && t <= tick_now);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fz_in_t in = {data, size};
    mehas_rx_track_t trk = {0u, 0u};
    mehas_rx_stats_t st;
    ref_rx_t ref;
    static const uint8_t check[] = "123456789";
    FZ_ASSERT(mehas_crc8_j1850(check, 9u) == 0x4Bu);
    memset(&st, 0, sizeof st);
    memset(&ref, 0, sizeof ref);
    while (fz_left(&in)) {
        mehas_frame_t f;
        uint8_t flags = fz_u8(&in), node, counter;
        int rc, want;
        f.id = fz_u16(&in);
        f.dlc = fz_u8(&in);
        fz_bytes(&in, f.data, 8);
        node = (uint8_t)(fz_u8(&in) & 0x7Fu);
        counter = (uint8_t)(flags >> 4);
        if (flags & 1u) {
            f.id &= 0x7FFu;
            f.dlc = (flags & 2u) ? f.dlc : 8u;
            mehas_e2e_protect(&f, counter);
            FZ_ASSERT(mehas_frame_counter(&f) == counter % 15u);
            if (flags & 4u) { /* counter 15 (never sent) with a valid CRC */
                f.data[1] |= 0x0Fu;
                f.data[0] = mehas_e2e_crc(f.id, f.data);
            }
        }
        /* the E2E CRC is the J1850 CRC over id low, id high, data[1..7] */
        {
            uint8_t buf[9];
            buf[0] = (uint8_t)(f.id & 0xFFu);
            buf[1] = (uint8_t)((f.id >> 8) & 0xFFu);
            memcpy(buf + 2, f.data + 1, 7);
            FZ_ASSERT(mehas_e2e_crc(f.id, f.data) == mehas_crc8_j1850(buf, 9u));
        }
        want = ref_check(&ref, &f);
        rc = mehas_e2e_check(&f, &trk, &st);
        FZ_ASSERT(rc == want);
        FZ_ASSERT(memcmp(&st, &ref.st, sizeof st) == 0);
        FZ_ASSERT(trk.valid == (ref.valid ? 1u : 0u) && (!ref.valid || trk.last_counter == ref.last));
        FZ_ASSERT(mehas_e2e_check(&f, NULL, NULL) == (want == MEHAS_RX_REPEATED ? MEHAS_RX_OK : want));
        check_decode_roundtrip(&f, node, counter);
        check_encode(&in, node, counter);
        check_state_tick(f.data[1], (uint32_t)f.data[2] | ((uint32_t)f.data[3] << 8) |
                                        ((uint32_t)f.data[4] << 16) | ((uint32_t)f.data[5] << 24),
                         (uint32_t)f.data[6] | ((uint32_t)(f.data[7] & 0x3u) << 8));
    }
    return 0;
}
