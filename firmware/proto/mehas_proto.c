/* mehas_proto.c - the mehas CAN protocol codec (docs/protocol.md, firmware/proto/mehas.dbc).
 *
 * Portable C99: no OS headers, no dynamic memory, no floating-point code (linked into the
 * fixed-point Cortex-M0+ build; PARAM values cross as IEEE-754 binary32 bit patterns).
 *
 * Signals are little endian (Intel): a signal of length L at start bit s occupies bits
 * s..s+L-1 of the frame's 64-bit little-endian word. Core Q formats are converted to the wire
 * formats by a right shift with round-to-nearest (ties toward +infinity, i.e. (v + h) >> k) and
 * saturation at the signal's range; unpacking sign-extends and scales back by 2^k (exact).
 */
#include <stddef.h> /* offsetof, in the layout tables */

#include "mehas_proto.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

/* ---- bit fields ----------------------------------------------------------------------------- */
/* A field of len bits (1..32) at start bit `start` (start + len <= 64) touches at most five
 * bytes: bytes start/8 .. (start + len - 1)/8. Both helpers work on those bytes as one 32-bit
 * window (the first four) plus a fifth byte for a field that overhangs it, with no loop: every
 * call site passes constant start and len, so the tests below fold away and a field costs a few
 * loads, shifts and masks (the bit-at-a-time loop they replace cost ~60 instructions a field on
 * a Cortex-M4). Same result as that loop for every start and len (tests/c/test_proto.c). */
#define BITS_INLINE MEHAS_PROTO_INLINE

/* The readers (mehas_bits_mask_, _get_, _sign_extend_, _from_wire_) are in mehas_proto.h: the
 * inline receive path of STATE uses them too. */

/* byte i of the window: the bits bm of it become those of bv */
BITS_INLINE void merge_byte(uint8_t *b, uint32_t bm, uint32_t bv)
{
    *b = (uint8_t)(((uint32_t)*b & ~bm) | (bv & bm));
}

BITS_INLINE void put_bits(uint8_t d[8], uint32_t start, uint32_t len, uint32_t v)
{
    const uint32_t byte = start >> 3, bit = start & 7u;
    const uint32_t nbytes = (bit + len + 7u) >> 3; /* 1..5 */
    const uint32_t m = mehas_bits_mask_(len);
    const uint32_t wm = m << bit, wv = (v & m) << bit; /* the 32-bit window's bits */
    /* written out, not a loop: -Os does not unroll one */
    merge_byte(&d[byte], wm & 0xFFu, wv);
    if (nbytes > 1u) {
        merge_byte(&d[byte + 1u], (wm >> 8) & 0xFFu, wv >> 8);
    }
    if (nbytes > 2u) {
        merge_byte(&d[byte + 2u], (wm >> 16) & 0xFFu, wv >> 16);
    }
    if (nbytes > 3u) {
        merge_byte(&d[byte + 3u], wm >> 24, wv >> 24);
    }
    if (nbytes > 4u) { /* bit > 0: the field's top bit bits are in the fifth byte */
        merge_byte(&d[byte + 4u], m >> (32u - bit), (v & m) >> (32u - bit));
    }
}



BITS_INLINE void put_signed(uint8_t d[8], uint32_t start, uint32_t len, int32_t v)
{
    put_bits(d, start, len, (uint32_t)v); /* conversion to unsigned is modulo 2^32 */
}

BITS_INLINE int32_t get_signed(const uint8_t d[8], uint32_t start, uint32_t len)
{
    return mehas_bits_sign_extend_(mehas_bits_get_(d, start, len), len);
}

/* Unsigned field: saturates at 2^len - 1. */
BITS_INLINE void put_unsigned_sat(uint8_t d[8], uint32_t start, uint32_t len, uint32_t v)
{
    uint32_t max = (len >= 32u) ? 0xFFFFFFFFu : ((1u << len) - 1u);
    put_bits(d, start, len, (v > max) ? max : v);
}

/* ---- Q conversions -------------------------------------------------------------------------- */
/* Core value v (Q_core) -> wire value (Q_core - k) in a signed field of len bits, k >= 0:
 * round to nearest, saturate at [-2^(len-1), 2^(len-1) - 1]. On 32-bit words (no int64 on the
 * hot path): with v = q 2^k + r, 0 <= r < 2^k, floor((v + 2^(k-1)) / 2^k) = q + bit k-1 of v,
 * which cannot overflow; q = floor(v / 2^k) without shifting a negative value. */
BITS_INLINE int32_t q_to_wire(int32_t v, uint32_t k, uint32_t len)
{
    const int32_t hi = (int32_t)((1u << (len - 1u)) - 1u), lo = -hi - 1;
    int32_t w = v;
    if (k > 0u) {
        const uint32_t u = (uint32_t)v; /* modulo 2^32 */
        const int32_t q = (v >= 0) ? (int32_t)(u >> k) : -(int32_t)((~u) >> k) - 1;
        w = q + (int32_t)((u >> (k - 1u)) & 1u);
    }
    if (w > hi) {
        w = hi;
    } else if (w < lo) {
        w = lo;
    }
    return w;
}


/* A signal's C value -> wire -> C value: the rounding and saturation the wire applies. */
static int32_t quant(int32_t v, const mehas_sig_layout_t *s)
{
    return mehas_bits_from_wire_(q_to_wire(v, s->shift, s->len), s->shift);
}

/* ---- end-to-end protection ------------------------------------------------------------------ */
/* CRC-8 SAE J1850 (poly 0x1D), one byte per table look-up: crc8_table[i] is the bitwise
 * update of i (eight shifts with the polynomial), so the result is that of the bitwise CRC. */
const uint8_t mehas_crc8_table[256] = {
    0x00u, 0x1Du, 0x3Au, 0x27u, 0x74u, 0x69u, 0x4Eu, 0x53u, 0xE8u, 0xF5u, 0xD2u, 0xCFu, 0x9Cu, 0x81u, 0xA6u, 0xBBu,
    0xCDu, 0xD0u, 0xF7u, 0xEAu, 0xB9u, 0xA4u, 0x83u, 0x9Eu, 0x25u, 0x38u, 0x1Fu, 0x02u, 0x51u, 0x4Cu, 0x6Bu, 0x76u,
    0x87u, 0x9Au, 0xBDu, 0xA0u, 0xF3u, 0xEEu, 0xC9u, 0xD4u, 0x6Fu, 0x72u, 0x55u, 0x48u, 0x1Bu, 0x06u, 0x21u, 0x3Cu,
    0x4Au, 0x57u, 0x70u, 0x6Du, 0x3Eu, 0x23u, 0x04u, 0x19u, 0xA2u, 0xBFu, 0x98u, 0x85u, 0xD6u, 0xCBu, 0xECu, 0xF1u,
    0x13u, 0x0Eu, 0x29u, 0x34u, 0x67u, 0x7Au, 0x5Du, 0x40u, 0xFBu, 0xE6u, 0xC1u, 0xDCu, 0x8Fu, 0x92u, 0xB5u, 0xA8u,
    0xDEu, 0xC3u, 0xE4u, 0xF9u, 0xAAu, 0xB7u, 0x90u, 0x8Du, 0x36u, 0x2Bu, 0x0Cu, 0x11u, 0x42u, 0x5Fu, 0x78u, 0x65u,
    0x94u, 0x89u, 0xAEu, 0xB3u, 0xE0u, 0xFDu, 0xDAu, 0xC7u, 0x7Cu, 0x61u, 0x46u, 0x5Bu, 0x08u, 0x15u, 0x32u, 0x2Fu,
    0x59u, 0x44u, 0x63u, 0x7Eu, 0x2Du, 0x30u, 0x17u, 0x0Au, 0xB1u, 0xACu, 0x8Bu, 0x96u, 0xC5u, 0xD8u, 0xFFu, 0xE2u,
    0x26u, 0x3Bu, 0x1Cu, 0x01u, 0x52u, 0x4Fu, 0x68u, 0x75u, 0xCEu, 0xD3u, 0xF4u, 0xE9u, 0xBAu, 0xA7u, 0x80u, 0x9Du,
    0xEBu, 0xF6u, 0xD1u, 0xCCu, 0x9Fu, 0x82u, 0xA5u, 0xB8u, 0x03u, 0x1Eu, 0x39u, 0x24u, 0x77u, 0x6Au, 0x4Du, 0x50u,
    0xA1u, 0xBCu, 0x9Bu, 0x86u, 0xD5u, 0xC8u, 0xEFu, 0xF2u, 0x49u, 0x54u, 0x73u, 0x6Eu, 0x3Du, 0x20u, 0x07u, 0x1Au,
    0x6Cu, 0x71u, 0x56u, 0x4Bu, 0x18u, 0x05u, 0x22u, 0x3Fu, 0x84u, 0x99u, 0xBEu, 0xA3u, 0xF0u, 0xEDu, 0xCAu, 0xD7u,
    0x35u, 0x28u, 0x0Fu, 0x12u, 0x41u, 0x5Cu, 0x7Bu, 0x66u, 0xDDu, 0xC0u, 0xE7u, 0xFAu, 0xA9u, 0xB4u, 0x93u, 0x8Eu,
    0xF8u, 0xE5u, 0xC2u, 0xDFu, 0x8Cu, 0x91u, 0xB6u, 0xABu, 0x10u, 0x0Du, 0x2Au, 0x37u, 0x64u, 0x79u, 0x5Eu, 0x43u,
    0xB2u, 0xAFu, 0x88u, 0x95u, 0xC6u, 0xDBu, 0xFCu, 0xE1u, 0x5Au, 0x47u, 0x60u, 0x7Du, 0x2Eu, 0x33u, 0x14u, 0x09u,
    0x7Fu, 0x62u, 0x45u, 0x58u, 0x0Bu, 0x16u, 0x31u, 0x2Cu, 0x97u, 0x8Au, 0xADu, 0xB0u, 0xE3u, 0xFEu, 0xD9u, 0xC4u,
};


/* The CRC-8 state after a STATE frame's two id bytes (id = MEHAS_FN_STATE << 7 | node: low byte
 * node, high byte 1), per node: [node] = crc8_table[crc8_table[0xFF ^ node] ^ 0x01]. */
const uint8_t mehas_crc8_state_id[128] = {
    0x5Cu, 0x10u, 0xC4u, 0x88u, 0x71u, 0x3Du, 0xE9u, 0xA5u, 0x06u, 0x4Au, 0x9Eu, 0xD2u, 0x2Bu, 0x67u, 0xB3u, 0xFFu,
    0xE8u, 0xA4u, 0x70u, 0x3Cu, 0xC5u, 0x89u, 0x5Du, 0x11u, 0xB2u, 0xFEu, 0x2Au, 0x66u, 0x9Fu, 0xD3u, 0x07u, 0x4Bu,
    0x29u, 0x65u, 0xB1u, 0xFDu, 0x04u, 0x48u, 0x9Cu, 0xD0u, 0x73u, 0x3Fu, 0xEBu, 0xA7u, 0x5Eu, 0x12u, 0xC6u, 0x8Au,
    0x9Du, 0xD1u, 0x05u, 0x49u, 0xB0u, 0xFCu, 0x28u, 0x64u, 0xC7u, 0x8Bu, 0x5Fu, 0x13u, 0xEAu, 0xA6u, 0x72u, 0x3Eu,
    0xB6u, 0xFAu, 0x2Eu, 0x62u, 0x9Bu, 0xD7u, 0x03u, 0x4Fu, 0xECu, 0xA0u, 0x74u, 0x38u, 0xC1u, 0x8Du, 0x59u, 0x15u,
    0x02u, 0x4Eu, 0x9Au, 0xD6u, 0x2Fu, 0x63u, 0xB7u, 0xFBu, 0x58u, 0x14u, 0xC0u, 0x8Cu, 0x75u, 0x39u, 0xEDu, 0xA1u,
    0xC3u, 0x8Fu, 0x5Bu, 0x17u, 0xEEu, 0xA2u, 0x76u, 0x3Au, 0x99u, 0xD5u, 0x01u, 0x4Du, 0xB4u, 0xF8u, 0x2Cu, 0x60u,
    0x77u, 0x3Bu, 0xEFu, 0xA3u, 0x5Au, 0x16u, 0xC2u, 0x8Eu, 0x2Du, 0x61u, 0xB5u, 0xF9u, 0x00u, 0x4Cu, 0x98u, 0xD4u,
};

uint8_t mehas_crc8_j1850(const uint8_t *p, uint32_t n)
{
    uint8_t crc = 0xFFu;
    uint32_t i;
    for (i = 0u; i < n; i++) {
        crc = mehas_crc8_update_(crc, p[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t mehas_e2e_crc(uint32_t id, const uint8_t data[8])
{
    return mehas_e2e_crc_(id, data);
}

void mehas_e2e_protect(mehas_frame_t *f, uint8_t counter)
{
    uint32_t c = (uint32_t)counter % MEHAS_COUNTER_MOD; /* 15 is never sent */
    f->data[1] = (uint8_t)(((uint32_t)f->data[1] & 0xF0u) | c);
    f->data[0] = mehas_e2e_crc_(f->id, f->data);
}

uint8_t mehas_frame_counter(const mehas_frame_t *f)
{
    return (uint8_t)(f->data[1] & 0x0Fu);
}

int mehas_e2e_check(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats)
{
    mehas_rx_stats_t none = {0}; /* stats NULL: the outcome is counted nowhere */
    if (stats == 0) {
        stats = &none;
    }
    if (f == 0) {
        mehas_sat_inc_(&stats->bad_dlc, 1u);
        return MEHAS_RX_BAD_DLC;
    }
    return mehas_e2e_check_(f, track, stats);
}

/* ---- frames ---------------------------------------------------------------------------------
 * Every frame is packed and unpacked by its layout table (mehas_proto_layout.h, generated from
 * firmware/proto/mehas_proto.toml): each entry names the wire field and the C struct field
 * (offset and type) it carries, so no frame has code of its own. */
static const mehas_sig_layout_t lay_estop[MEHAS_SIG_ESTOP_COUNT] = MEHAS_LAYOUT_ESTOP;
static const mehas_sig_layout_t lay_run_cmd[MEHAS_SIG_RUN_CMD_COUNT] = MEHAS_LAYOUT_RUN_CMD;
static const mehas_sig_layout_t lay_state[MEHAS_SIG_STATE_COUNT] = MEHAS_LAYOUT_STATE;
static const mehas_sig_layout_t lay_state_s[MEHAS_SIG_STATE_S_COUNT] = MEHAS_LAYOUT_STATE_S;
static const mehas_sig_layout_t lay_sens_a[MEHAS_SIG_IO_SENS_A_COUNT] = MEHAS_LAYOUT_IO_SENS_A;
static const mehas_sig_layout_t lay_sens_b[MEHAS_SIG_IO_SENS_B_COUNT] = MEHAS_LAYOUT_IO_SENS_B;
static const mehas_sig_layout_t lay_valve[MEHAS_SIG_IO_VALVE_COUNT] = MEHAS_LAYOUT_IO_VALVE;
static const mehas_sig_layout_t lay_param_rsp[MEHAS_SIG_PARAM_RSP_COUNT] = MEHAS_LAYOUT_PARAM_RSP;
static const mehas_sig_layout_t lay_param_req[MEHAS_SIG_PARAM_REQ_COUNT] = MEHAS_LAYOUT_PARAM_REQ;
static const mehas_sig_layout_t lay_status[MEHAS_SIG_STATUS_COUNT] = MEHAS_LAYOUT_STATUS;
static const mehas_sig_layout_t lay_sup_hb[MEHAS_SIG_SUP_HEARTBEAT_COUNT] = MEHAS_LAYOUT_SUP_HEARTBEAT;

/* The C field of signal s in the struct at v. The field is an object of that type at that
 * offset (offsetof), so the access is well defined. Signed signals are carried by int8_t or
 * int32_t fields, unsigned ones by uint8_t, uint16_t or uint32_t (tools/gen_proto.py checks). */
BITS_INLINE int32_t field_get_signed(const void *v, const mehas_sig_layout_t *s)
{
    const uint8_t *p = (const uint8_t *)v + s->offset;
    if (s->ctype == MEHAS_C_INT8_T) {
        return *(const int8_t *)(const void *)p;
    }
    return *(const int32_t *)(const void *)p;
}

BITS_INLINE uint32_t field_get_unsigned(const void *v, const mehas_sig_layout_t *s)
{
    const uint8_t *p = (const uint8_t *)v + s->offset;
    if (s->ctype == MEHAS_C_UINT8_T) {
        return *p;
    }
    if (s->ctype == MEHAS_C_UINT16_T) {
        return *(const uint16_t *)(const void *)p;
    }
    return *(const uint32_t *)(const void *)p;
}

/* Stores w, which is in the field's range (the wire field is no wider than the C field), into
 * the C field of signal s. */
BITS_INLINE void field_set_signed(void *v, const mehas_sig_layout_t *s, int32_t w)
{
    uint8_t *p = (uint8_t *)v + s->offset;
    if (s->ctype == MEHAS_C_INT8_T) {
        *(int8_t *)(void *)p = (int8_t)w;
    } else {
        *(int32_t *)(void *)p = w;
    }
}

BITS_INLINE void field_set_unsigned(void *v, const mehas_sig_layout_t *s, uint32_t w)
{
    uint8_t *p = (uint8_t *)v + s->offset;
    if (s->ctype == MEHAS_C_UINT8_T) {
        *p = (uint8_t)w;
    } else if (s->ctype == MEHAS_C_UINT16_T) {
        *(uint16_t *)(void *)p = (uint16_t)w;
    } else {
        *(uint32_t *)(void *)p = w;
    }
}

/* One signal of the struct v into the payload d. SIGNED: rounded by the shift, saturated at the
 * field's range; UNSIGNED: saturated; MASK: the low len bits. */
BITS_INLINE void pack_sig(uint8_t d[8], const mehas_sig_layout_t *s, const void *v)
{
    uint32_t start = s->start, len = s->len;
    if (s->kind == MEHAS_SIG_SIGNED) {
        put_signed(d, start, len, q_to_wire(field_get_signed(v, s), s->shift, len));
    } else if (s->kind == MEHAS_SIG_MASK) {
        put_bits(d, start, len, field_get_unsigned(v, s) & ((len >= 32u) ? 0xFFFFFFFFu : ((1u << len) - 1u)));
    } else {
        put_unsigned_sat(d, start, len, field_get_unsigned(v, s));
    }
}

/* One signal of the payload into the struct v: signed fields sign-extended and scaled back by
 * the shift (exact), the others as unsigned integers. */
BITS_INLINE void unpack_sig(const uint8_t d[8], const mehas_sig_layout_t *s, void *v)
{
    if (s->kind == MEHAS_SIG_SIGNED) {
        field_set_signed(v, s, mehas_bits_from_wire_(get_signed(d, s->start, s->len), s->shift));
    } else {
        field_set_unsigned(v, s, mehas_bits_get_(d, s->start, s->len));
    }
}

BITS_INLINE void frame_begin_id(mehas_frame_t *f, uint32_t fn, uint32_t node)
{
    f->id = MEHAS_CAN_ID(fn, node);
    f->dlc = 8u;
    f->data[0] = 0u;
    f->data[1] = 0u;
    f->data[2] = 0u;
    f->data[3] = 0u;
    f->data[4] = 0u;
    f->data[5] = 0u;
    f->data[6] = 0u;
    f->data[7] = 0u;
}

/* Fills id, dlc = 8 and the payload from the struct v by the layout (n signals), then protects
 * it (pack_sig for each signal). */
static void pack_frame(mehas_frame_t *f, uint32_t fn, uint32_t node, uint8_t counter,
                       const mehas_sig_layout_t *lay, uint32_t n, const void *v)
{
    uint32_t i;
    frame_begin_id(f, fn, node);
    for (i = 0u; i < n; i++) {
        pack_sig(f->data, &lay[i], v);
    }
    mehas_e2e_protect(f, counter);
}

/* Reads the payload into the struct v by the layout. Fields not in the layout are left. */
static void unpack_frame(const mehas_frame_t *f, const mehas_sig_layout_t *lay, uint32_t n, void *v)
{
    uint32_t i;
    for (i = 0u; i < n; i++) {
        unpack_sig(f->data, &lay[i], v);
    }
}

/* The frames of every control or consensus period (STATE, STATE_S, the I/O frames) and the
 * node's STATUS heartbeat are packed and
 * unpacked by the same tables, written out signal by signal with the index a constant: the
 * table's entries then fold into the code (a field costs a few loads, shifts and masks, as in a
 * hand-written codec) instead of being read and dispatched at run time (about 5x the
 * instructions on a Cortex-M4). SIG_UNROLL(n, X) expands X(0) .. X(n - 1) for a constant n up to
 * SIG_UNROLL_MAX; the guards fold away, and an index at or past n is never evaluated. */
#define SIG_UNROLL_MAX 10u
#define SIG_UNROLL(n, X) \
    do {                 \
        if (0u < (n)) X(0u); \
        if (1u < (n)) X(1u); \
        if (2u < (n)) X(2u); \
        if (3u < (n)) X(3u); \
        if (4u < (n)) X(4u); \
        if (5u < (n)) X(5u); \
        if (6u < (n)) X(6u); \
        if (7u < (n)) X(7u); \
        if (8u < (n)) X(8u); \
        if (9u < (n)) X(9u); \
    } while (0)
#define SIG_IDX(i, n) ((i) < (n) ? (i) : 0u)
typedef char sig_unroll_covers_hot_frames[(MEHAS_SIG_STATE_COUNT <= SIG_UNROLL_MAX && MEHAS_SIG_STATE_S_COUNT <= SIG_UNROLL_MAX &&
                                           MEHAS_SIG_IO_SENS_A_COUNT <= SIG_UNROLL_MAX &&
                                           MEHAS_SIG_IO_SENS_B_COUNT <= SIG_UNROLL_MAX &&
                                           MEHAS_SIG_IO_VALVE_COUNT <= SIG_UNROLL_MAX &&
                                           MEHAS_SIG_STATUS_COUNT <= SIG_UNROLL_MAX)
                                              ? 1
                                              : -1];
#define PACK_FRAME_UNROLLED(f, fn, node, counter, lay, n, v)       \
    do {                                                             \
        frame_begin_id((f), (fn), (node));                           \
        SIG_UNROLL((n), PACK_ONE_);                                  \
        mehas_e2e_protect((f), (counter));                           \
    } while (0)
#define UNPACK_FRAME_UNROLLED(f, lay, n, v) SIG_UNROLL((n), UNPACK_ONE_)

/* The wire's rounding and saturation applied to every signed field of the struct v. */
static void quantize_fields(const mehas_sig_layout_t *lay, uint32_t n, void *v)
{
    uint32_t i;
    for (i = 0u; i < n; i++) {
        if (lay[i].kind == MEHAS_SIG_SIGNED) {
            field_set_signed(v, &lay[i], quant(field_get_signed(v, &lay[i]), &lay[i]));
        }
    }
}

void mehas_pack_state(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_state_wire_t *v)
{
#define PACK_ONE_(i) pack_sig(f->data, &lay_state[SIG_IDX(i, MEHAS_SIG_STATE_COUNT)], v)
    PACK_FRAME_UNROLLED(f, MEHAS_FN_STATE, node, counter, lay_state, MEHAS_SIG_STATE_COUNT, v);
#undef PACK_ONE_
}
void mehas_unpack_state(const mehas_frame_t *f, mehas_state_wire_t *v)
{
    /* the same code as the receive path's (mehas_proto.h), so the two cannot differ */
    mehas_state_msg_t m;
    mehas_unpack_state_(f, &m);
    v->z1_m_q24 = m.z1_m_q24;
    v->z2_m_s_q24 = m.z2_m_s_q24;
    v->z3_m_s2_q16 = m.z3_m_s2_q16;
}
void mehas_pack_state_s(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_state_wire_t *v)
{
#define PACK_ONE_(i) pack_sig(f->data, &lay_state_s[SIG_IDX(i, MEHAS_SIG_STATE_S_COUNT)], v)
    PACK_FRAME_UNROLLED(f, MEHAS_FN_STATE_S, node, counter, lay_state_s, MEHAS_SIG_STATE_S_COUNT, v);
#undef PACK_ONE_
}
void mehas_unpack_state_s(const mehas_frame_t *f, mehas_state_wire_t *v)
{
#define UNPACK_ONE_(i) unpack_sig(f->data, &lay_state_s[SIG_IDX(i, MEHAS_SIG_STATE_S_COUNT)], v)
    UNPACK_FRAME_UNROLLED(f, lay_state_s, MEHAS_SIG_STATE_S_COUNT, v);
#undef UNPACK_ONE_
}

int mehas_rx_state(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats, mehas_state_msg_t *m)
{
    return mehas_rx_state_(f, track, stats, m);
}

/* The E2E check inlined, then mehas_unpack_state_s (one call for the node's STATE_S path). */
int mehas_rx_state_s(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats, mehas_state_wire_t *w)
{
    const int rc = mehas_e2e_check_(f, track, stats);
    if (rc == MEHAS_RX_OK) {
        mehas_unpack_state_s(f, w);
    }
    return rc;
}

/* z1..z3 and s, as STATE and STATE_S carry them (the core's message has the same fields). */
void mehas_state_msg_quantize(mehas_state_msg_t *msg)
{
    mehas_state_wire_t w = mehas_state_wire_of(msg, 0, 0u);
    quantize_fields(lay_state, MEHAS_SIG_STATE_COUNT, &w);
    quantize_fields(lay_state_s, MEHAS_SIG_STATE_S_COUNT, &w);
    msg->z1_m_q24 = w.z1_m_q24;
    msg->z2_m_s_q24 = w.z2_m_s_q24;
    msg->z3_m_s2_q16 = w.z3_m_s2_q16;
    msg->s_m_s3_q8 = w.s_m_s3_q8;
}

uint32_t mehas_state_tick(uint8_t counter, uint32_t tick_now, uint32_t consensus_divider)
{
    uint32_t div = (consensus_divider == 0u) ? 1u : consensus_divider;
    uint32_t b_now = (div == 1u) ? tick_now : tick_now / div;
    uint32_t c = (counter < MEHAS_COUNTER_MOD) ? counter : (uint32_t)counter % MEHAS_COUNTER_MOD;
    /* (b_now - c) mod 15 in 0..14, with no negative intermediate (both terms in 0..14) */
    uint32_t bm = b_now % MEHAS_COUNTER_MOD;
    uint32_t age = (bm >= c) ? bm - c : bm + MEHAS_COUNTER_MOD - c;
    /* Modulo 2^32 like every tick: before period 0 the result wraps, and tick_now - result
     * is still the frame's age in ticks. */
    return (b_now - age) * div;
}

void mehas_pack_sens_a(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_sensors_t *s)
{
#define PACK_ONE_(i) pack_sig(f->data, &lay_sens_a[SIG_IDX(i, MEHAS_SIG_IO_SENS_A_COUNT)], s)
    PACK_FRAME_UNROLLED(f, MEHAS_FN_IO_SENS_A, node, counter, lay_sens_a, MEHAS_SIG_IO_SENS_A_COUNT, s);
#undef PACK_ONE_
}
void mehas_pack_sens_b(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_sensors_t *s)
{
#define PACK_ONE_(i) pack_sig(f->data, &lay_sens_b[SIG_IDX(i, MEHAS_SIG_IO_SENS_B_COUNT)], s)
    PACK_FRAME_UNROLLED(f, MEHAS_FN_IO_SENS_B, node, counter, lay_sens_b, MEHAS_SIG_IO_SENS_B_COUNT, s);
#undef PACK_ONE_
}
void mehas_unpack_sens_a(const mehas_frame_t *f, mehas_sensors_t *s)
{
#define UNPACK_ONE_(i) unpack_sig(f->data, &lay_sens_a[SIG_IDX(i, MEHAS_SIG_IO_SENS_A_COUNT)], s)
    UNPACK_FRAME_UNROLLED(f, lay_sens_a, MEHAS_SIG_IO_SENS_A_COUNT, s);
#undef UNPACK_ONE_
}
void mehas_unpack_sens_b(const mehas_frame_t *f, mehas_sensors_t *s)
{
#define UNPACK_ONE_(i) unpack_sig(f->data, &lay_sens_b[SIG_IDX(i, MEHAS_SIG_IO_SENS_B_COUNT)], s)
    UNPACK_FRAME_UNROLLED(f, lay_sens_b, MEHAS_SIG_IO_SENS_B_COUNT, s);
#undef UNPACK_ONE_
}
void mehas_sensors_quantize(mehas_sensors_t *s)
{
    quantize_fields(lay_sens_a, MEHAS_SIG_IO_SENS_A_COUNT, s);
    quantize_fields(lay_sens_b, MEHAS_SIG_IO_SENS_B_COUNT, s);
}

void mehas_pack_valve(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_valve_wire_t *v)
{
#define PACK_ONE_(i) pack_sig(f->data, &lay_valve[SIG_IDX(i, MEHAS_SIG_IO_VALVE_COUNT)], v)
    PACK_FRAME_UNROLLED(f, MEHAS_FN_IO_VALVE, node, counter, lay_valve, MEHAS_SIG_IO_VALVE_COUNT, v);
#undef PACK_ONE_
}
void mehas_unpack_valve(const mehas_frame_t *f, mehas_valve_wire_t *v)
{
    unpack_frame(f, lay_valve, MEHAS_SIG_IO_VALVE_COUNT, v);
}
void mehas_valve_quantize(mehas_valve_wire_t *v)
{
    quantize_fields(lay_valve, MEHAS_SIG_IO_VALVE_COUNT, v);
}

void mehas_pack_status(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_status_wire_t *v)
{
#define PACK_ONE_(i) pack_sig(f->data, &lay_status[SIG_IDX(i, MEHAS_SIG_STATUS_COUNT)], v)
    PACK_FRAME_UNROLLED(f, MEHAS_FN_STATUS, node, counter, lay_status, MEHAS_SIG_STATUS_COUNT, v);
#undef PACK_ONE_
}
void mehas_unpack_status(const mehas_frame_t *f, mehas_status_wire_t *v)
{
    unpack_frame(f, lay_status, MEHAS_SIG_STATUS_COUNT, v);
}

void mehas_pack_sup_heartbeat(mehas_frame_t *f, uint8_t counter, const mehas_sup_hb_wire_t *v)
{
    pack_frame(f, MEHAS_FN_SUP_HEARTBEAT, MEHAS_CAN_NODE(MEHAS_ID_SUP_HEARTBEAT), counter, lay_sup_hb,
               MEHAS_SIG_SUP_HEARTBEAT_COUNT, v);
}
void mehas_unpack_sup_heartbeat(const mehas_frame_t *f, mehas_sup_hb_wire_t *v)
{
    unpack_frame(f, lay_sup_hb, MEHAS_SIG_SUP_HEARTBEAT_COUNT, v);
}

void mehas_pack_run_cmd(mehas_frame_t *f, uint8_t target, uint8_t counter, const mehas_run_cmd_wire_t *v)
{
    pack_frame(f, MEHAS_FN_RUN_CMD, target, counter, lay_run_cmd, MEHAS_SIG_RUN_CMD_COUNT, v);
}
void mehas_unpack_run_cmd(const mehas_frame_t *f, mehas_run_cmd_wire_t *v)
{
    unpack_frame(f, lay_run_cmd, MEHAS_SIG_RUN_CMD_COUNT, v);
}

void mehas_pack_estop(mehas_frame_t *f, uint8_t counter, uint8_t reason)
{
    mehas_estop_wire_t v;
    v.reason = reason;
    pack_frame(f, MEHAS_FN_ESTOP, MEHAS_CAN_NODE(MEHAS_ID_ESTOP), counter, lay_estop, MEHAS_SIG_ESTOP_COUNT, &v);
}
uint8_t mehas_unpack_estop(const mehas_frame_t *f)
{
    mehas_estop_wire_t v;
    unpack_frame(f, lay_estop, MEHAS_SIG_ESTOP_COUNT, &v);
    return v.reason;
}

void mehas_pack_param_req(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_param_req_wire_t *v)
{
    pack_frame(f, MEHAS_FN_PARAM_REQ, node, counter, lay_param_req, MEHAS_SIG_PARAM_REQ_COUNT, v);
}
void mehas_unpack_param_req(const mehas_frame_t *f, mehas_param_req_wire_t *v)
{
    unpack_frame(f, lay_param_req, MEHAS_SIG_PARAM_REQ_COUNT, v);
}
void mehas_pack_param_rsp(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_param_rsp_wire_t *v)
{
    pack_frame(f, MEHAS_FN_PARAM_RSP, node, counter, lay_param_rsp, MEHAS_SIG_PARAM_RSP_COUNT, v);
}
void mehas_unpack_param_rsp(const mehas_frame_t *f, mehas_param_rsp_wire_t *v)
{
    unpack_frame(f, lay_param_rsp, MEHAS_SIG_PARAM_RSP_COUNT, v);
}

/* ---- CRC-32 for the non-volatile parameter record (not on the wire) ------------------------- */
uint32_t mehas_crc32(const uint8_t *p, uint32_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    uint32_t i, k;
    for (i = 0u; i < n; i++) {
        crc ^= (uint32_t)p[i];
        for (k = 0u; k < 8u; k++) {
            crc = (crc & 1u) ? ((crc >> 1) ^ 0xEDB88320u) : (crc >> 1);
        }
    }
    return crc ^ 0xFFFFFFFFu;
}
