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
#include "mehas_proto.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

/* ---- bit fields ----------------------------------------------------------------------------- */
/* A field of len bits (1..32) at start bit `start` (start + len <= 64) touches at most five
 * bytes: bytes start/8 .. (start + len - 1)/8. Both helpers work on those bytes as one 32-bit
 * window (the first four) plus a fifth byte for a field that overhangs it, with no loop: every
 * call site passes constant start and len, so the tests below fold away and a field costs a few
 * loads, shifts and masks (the bit-at-a-time loop they replace cost ~60 instructions a field on
 * a Cortex-M4). Same result as that loop for every start and len (tests/c/test_proto.c). */
#if defined(__GNUC__)
#define BITS_INLINE static inline __attribute__((always_inline))
#else
#define BITS_INLINE static inline
#endif

BITS_INLINE uint32_t field_mask(uint32_t len)
{
    return (len >= 32u) ? 0xFFFFFFFFu : ((1u << len) - 1u);
}

/* byte i of the window: the bits bm of it become those of bv */
BITS_INLINE void merge_byte(uint8_t *b, uint32_t bm, uint32_t bv)
{
    *b = (uint8_t)(((uint32_t)*b & ~bm) | (bv & bm));
}

BITS_INLINE void put_bits(uint8_t d[8], uint32_t start, uint32_t len, uint32_t v)
{
    const uint32_t byte = start >> 3, bit = start & 7u;
    const uint32_t nbytes = (bit + len + 7u) >> 3; /* 1..5 */
    const uint32_t m = field_mask(len);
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

BITS_INLINE uint32_t get_bits(const uint8_t d[8], uint32_t start, uint32_t len)
{
    const uint32_t byte = start >> 3, bit = start & 7u;
    const uint32_t nbytes = (bit + len + 7u) >> 3; /* 1..5 */
    uint32_t w = d[byte];
    if (nbytes > 1u) {
        w |= (uint32_t)d[byte + 1u] << 8;
    }
    if (nbytes > 2u) {
        w |= (uint32_t)d[byte + 2u] << 16;
    }
    if (nbytes > 3u) {
        w |= (uint32_t)d[byte + 3u] << 24;
    }
    w >>= bit;
    if (nbytes > 4u) { /* bit > 0 */
        w |= (uint32_t)d[byte + 4u] << (32u - bit);
    }
    return w & field_mask(len);
}

/* Two's complement field of len bits (1..32) -> int32, without implementation-defined casts. */
BITS_INLINE int32_t sign_extend(uint32_t raw, uint32_t len)
{
    if (len < 32u) {
        raw &= (1u << len) - 1u;
        if ((raw >> (len - 1u)) & 1u) {
            raw |= ~((1u << len) - 1u);
        }
    }
    if (raw & 0x80000000u) {
        return -(int32_t)(~raw) - 1;
    }
    return (int32_t)raw;
}

BITS_INLINE void put_signed(uint8_t d[8], uint32_t start, uint32_t len, int32_t v)
{
    put_bits(d, start, len, (uint32_t)v); /* conversion to unsigned is modulo 2^32 */
}

BITS_INLINE int32_t get_signed(const uint8_t d[8], uint32_t start, uint32_t len)
{
    return sign_extend(get_bits(d, start, len), len);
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

/* Wire value -> core value (exact: every wire range times 2^k fits int32). */
static int32_t q_from_wire(int32_t w, uint32_t k)
{
    return w * (int32_t)(1u << k);
}

/* The wire formats of the scaled signals: shift from the core's Q and field length. */
#define Z1_SHIFT 4u   /* Q24 -> Q20 */
#define Z1_LEN 21u
#define Z2_SHIFT 11u  /* Q24 -> Q13 */
#define Z2_LEN 16u
#define Z3_SHIFT 13u  /* Q16 -> Q3 */
#define Z3_LEN 15u
#define S_SHIFT 0u    /* Q8 as is, 28 bits: +-524288 m/s^3 */
#define S_LEN 28u
#define DHAT_SHIFT 6u /* Q16 -> Q10 */
#define DHAT_LEN 20u
#define X12_SHIFT 2u  /* Q24 -> Q22 */
#define X12_LEN 26u
#define VDHAT_LEN 16u /* IO_VALVE dhat: Q10 in 16 bits, +-32 m/s^2 (diagnostics) */

static int32_t quant(int32_t v, uint32_t k, uint32_t len)
{
    return q_from_wire(q_to_wire(v, k, len), k);
}

/* ---- end-to-end protection ------------------------------------------------------------------ */
/* CRC-8 SAE J1850 (poly 0x1D), one byte per table look-up: crc8_table[i] is the bitwise
 * update of i (eight shifts with the polynomial), so the result is that of the bitwise CRC. */
static const uint8_t crc8_table[256] = {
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

static uint8_t crc8_update(uint8_t crc, uint8_t b)
{
    return crc8_table[(uint8_t)(crc ^ b)];
}

uint8_t mehas_crc8_j1850(const uint8_t *p, uint32_t n)
{
    uint8_t crc = 0xFFu;
    uint32_t i;
    for (i = 0u; i < n; i++) {
        crc = crc8_update(crc, p[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t mehas_e2e_crc(uint32_t id, const uint8_t data[8])
{
    uint8_t crc = 0xFFu;
    uint32_t i;
    crc = crc8_update(crc, (uint8_t)(id & 0xFFu));
    crc = crc8_update(crc, (uint8_t)((id >> 8) & 0xFFu));
    for (i = 1u; i < 8u; i++) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

void mehas_e2e_protect(mehas_frame_t *f, uint8_t counter)
{
    uint32_t c = (uint32_t)counter % MEHAS_COUNTER_MOD; /* 15 is never sent */
    f->data[1] = (uint8_t)(((uint32_t)f->data[1] & 0xF0u) | c);
    f->data[0] = mehas_e2e_crc(f->id, f->data);
}

uint8_t mehas_frame_counter(const mehas_frame_t *f)
{
    return (uint8_t)(f->data[1] & 0x0Fu);
}

static void sat_inc(uint32_t *c, uint32_t n)
{
    *c = (*c > 0xFFFFFFFFu - n) ? 0xFFFFFFFFu : (*c + n);
}

int mehas_e2e_check(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats)
{
    uint8_t counter;
    if (f == 0 || f->dlc != 8u) {
        if (stats != 0) {
            sat_inc(&stats->bad_dlc, 1u);
        }
        return MEHAS_RX_BAD_DLC;
    }
    if (mehas_e2e_crc(f->id, f->data) != f->data[0]) {
        if (stats != 0) {
            sat_inc(&stats->crc_errors, 1u);
        }
        return MEHAS_RX_CRC;
    }
    counter = mehas_frame_counter(f);
    if (counter >= MEHAS_COUNTER_MOD) {
        if (stats != 0) {
            sat_inc(&stats->bad_counter, 1u);
        }
        return MEHAS_RX_BAD_COUNTER;
    }
    if (track != 0) {
        if (track->valid != 0u && track->last_counter < MEHAS_COUNTER_MOD) {
            uint32_t jump;
            if (counter == track->last_counter) {
                if (stats != 0) {
                    sat_inc(&stats->repeated, 1u);
                }
                return MEHAS_RX_REPEATED;
            }
            jump = ((uint32_t)counter + MEHAS_COUNTER_MOD - (uint32_t)track->last_counter) %
                   MEHAS_COUNTER_MOD; /* 1..14 */
            if (stats != 0) {
                sat_inc(&stats->lost, jump - 1u);
            }
        }
        track->valid = 1u;
        track->last_counter = counter;
    }
    if (stats != 0) {
        sat_inc(&stats->accepted, 1u);
    }
    return MEHAS_RX_OK;
}

/* ---- frames --------------------------------------------------------------------------------- */
static void frame_begin(mehas_frame_t *f, uint32_t fn, uint32_t node)
{
    uint32_t i;
    f->id = MEHAS_CAN_ID(fn, node);
    f->dlc = 8u;
    for (i = 0u; i < 8u; i++) {
        f->data[i] = 0u;
    }
}

/* STATE: z1 12|21 Q20, z2 33|16 Q13, z3 49|15 Q3 */
void mehas_pack_state(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_state_wire_t *v)
{
    frame_begin(f, MEHAS_FN_STATE, node);
    put_signed(f->data, 12u, Z1_LEN, q_to_wire(v->z1_m_q24, Z1_SHIFT, Z1_LEN));
    put_signed(f->data, 33u, Z2_LEN, q_to_wire(v->z2_m_s_q24, Z2_SHIFT, Z2_LEN));
    put_signed(f->data, 49u, Z3_LEN, q_to_wire(v->z3_m_s2_q16, Z3_SHIFT, Z3_LEN));
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_state(const mehas_frame_t *f, mehas_state_wire_t *v)
{
    v->z1_m_q24 = q_from_wire(get_signed(f->data, 12u, Z1_LEN), Z1_SHIFT);
    v->z2_m_s_q24 = q_from_wire(get_signed(f->data, 33u, Z2_LEN), Z2_SHIFT);
    v->z3_m_s2_q16 = q_from_wire(get_signed(f->data, 49u, Z3_LEN), Z3_SHIFT);
}

/* STATE_S: s 12|28 Q8, dhat 40|20 Q10, limit_flags 60|4 */
void mehas_pack_state_s(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_state_wire_t *v)
{
    frame_begin(f, MEHAS_FN_STATE_S, node);
    put_signed(f->data, 12u, S_LEN, q_to_wire(v->s_m_s3_q8, S_SHIFT, S_LEN));
    put_signed(f->data, 40u, DHAT_LEN, q_to_wire(v->dhat_m_s2_q16, DHAT_SHIFT, DHAT_LEN));
    put_bits(f->data, 60u, 4u, (uint32_t)v->limit_flags & 0x0Fu);
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_state_s(const mehas_frame_t *f, mehas_state_wire_t *v)
{
    v->s_m_s3_q8 = q_from_wire(get_signed(f->data, 12u, S_LEN), S_SHIFT);
    v->dhat_m_s2_q16 = q_from_wire(get_signed(f->data, 40u, DHAT_LEN), DHAT_SHIFT);
    v->limit_flags = (uint8_t)get_bits(f->data, 60u, 4u);
}

void mehas_state_msg_quantize(mehas_state_msg_t *msg)
{
    msg->z1_m_q24 = quant(msg->z1_m_q24, Z1_SHIFT, Z1_LEN);
    msg->z2_m_s_q24 = quant(msg->z2_m_s_q24, Z2_SHIFT, Z2_LEN);
    msg->z3_m_s2_q16 = quant(msg->z3_m_s2_q16, Z3_SHIFT, Z3_LEN);
    msg->s_m_s3_q8 = quant(msg->s_m_s3_q8, S_SHIFT, S_LEN);
}

uint32_t mehas_state_tick(uint8_t counter, uint32_t tick_now, uint32_t consensus_divider)
{
    uint32_t div = (consensus_divider == 0u) ? 1u : consensus_divider;
    uint32_t b_now = tick_now / div;
    uint32_t c = (uint32_t)counter % MEHAS_COUNTER_MOD;
    /* (b_now - c) mod 15 in 0..14, with no negative intermediate */
    uint32_t age = (b_now % MEHAS_COUNTER_MOD + MEHAS_COUNTER_MOD - c) % MEHAS_COUNTER_MOD;
    /* Modulo 2^32 like every tick: before period 0 the result wraps, and tick_now - result
     * is still the frame's age in ticks. */
    return (b_now - age) * div;
}

/* IO_SENS_A: x1 12|26 Q22, x2 38|26 Q22. IO_SENS_B: x3 12|32 Q11. */
void mehas_pack_sens_a(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_sensors_t *s)
{
    frame_begin(f, MEHAS_FN_IO_SENS_A, node);
    put_signed(f->data, 12u, X12_LEN, q_to_wire(s->x1_m_q24, X12_SHIFT, X12_LEN));
    put_signed(f->data, 38u, X12_LEN, q_to_wire(s->x2_m_s_q24, X12_SHIFT, X12_LEN));
    mehas_e2e_protect(f, counter);
}

void mehas_pack_sens_b(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_sensors_t *s)
{
    frame_begin(f, MEHAS_FN_IO_SENS_B, node);
    put_signed(f->data, 12u, 32u, s->x3_N_q11);
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_sens_a(const mehas_frame_t *f, mehas_sensors_t *s)
{
    s->x1_m_q24 = q_from_wire(get_signed(f->data, 12u, X12_LEN), X12_SHIFT);
    s->x2_m_s_q24 = q_from_wire(get_signed(f->data, 38u, X12_LEN), X12_SHIFT);
}

void mehas_unpack_sens_b(const mehas_frame_t *f, mehas_sensors_t *s)
{
    s->x3_N_q11 = get_signed(f->data, 12u, 32u);
}

void mehas_sensors_quantize(mehas_sensors_t *s)
{
    s->x1_m_q24 = quant(s->x1_m_q24, X12_SHIFT, X12_LEN);
    s->x2_m_s_q24 = quant(s->x2_m_s_q24, X12_SHIFT, X12_LEN);
    /* x3 crosses as int32 Q11 as is */
}

/* IO_VALVE: u 12|32 Q24 (as is: the actuator gain makes every microvolt count), dhat 44|16 Q10,
 * limit_flags 60|4 */
void mehas_pack_valve(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_valve_wire_t *v)
{
    frame_begin(f, MEHAS_FN_IO_VALVE, node);
    put_signed(f->data, 12u, 32u, v->u_V_q24);
    put_signed(f->data, 44u, VDHAT_LEN, q_to_wire(v->dhat_m_s2_q16, DHAT_SHIFT, VDHAT_LEN));
    put_bits(f->data, 60u, 4u, (uint32_t)v->limit_flags & 0x0Fu);
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_valve(const mehas_frame_t *f, mehas_valve_wire_t *v)
{
    v->u_V_q24 = get_signed(f->data, 12u, 32u);
    v->dhat_m_s2_q16 = q_from_wire(get_signed(f->data, 44u, VDHAT_LEN), DHAT_SHIFT);
    v->limit_flags = (uint8_t)get_bits(f->data, 60u, 4u);
}

void mehas_valve_quantize(mehas_valve_wire_t *v)
{
    v->dhat_m_s2_q16 = quant(v->dhat_m_s2_q16, DHAT_SHIFT, VDHAT_LEN);
}

/* STATUS: state 12|3, nv_fallback 15|1, fault 16|8, numeric 24|1, n_active 25|5, n_stale 30|5, crc_errors 35|8,
 * counter_errors 43|8, other_drops 51|8, run_id_lsb 59|5 (low 5 bits: masked, by definition). */
void mehas_pack_status(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_status_wire_t *v)
{
    frame_begin(f, MEHAS_FN_STATUS, node);
    put_unsigned_sat(f->data, 12u, 3u, v->state);
    put_unsigned_sat(f->data, 15u, 1u, v->nv_fallback);
    put_bits(f->data, 16u, 8u, v->fault);
    put_unsigned_sat(f->data, 24u, 1u, v->numeric_fixed);
    put_unsigned_sat(f->data, 25u, 5u, v->n_active);
    put_unsigned_sat(f->data, 30u, 5u, v->n_stale);
    put_bits(f->data, 35u, 8u, v->crc_errors);
    put_bits(f->data, 43u, 8u, v->counter_errors);
    put_bits(f->data, 51u, 8u, v->other_drops);
    put_bits(f->data, 59u, 5u, v->run_id_lsb & 0x1Fu);
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_status(const mehas_frame_t *f, mehas_status_wire_t *v)
{
    v->state = (uint8_t)get_bits(f->data, 12u, 3u);
    v->nv_fallback = (uint8_t)get_bits(f->data, 15u, 1u);
    v->fault = (uint8_t)get_bits(f->data, 16u, 8u);
    v->numeric_fixed = (uint8_t)get_bits(f->data, 24u, 1u);
    v->n_active = (uint8_t)get_bits(f->data, 25u, 5u);
    v->n_stale = (uint8_t)get_bits(f->data, 30u, 5u);
    v->crc_errors = (uint8_t)get_bits(f->data, 35u, 8u);
    v->counter_errors = (uint8_t)get_bits(f->data, 43u, 8u);
    v->other_drops = (uint8_t)get_bits(f->data, 51u, 8u);
    v->run_id_lsb = (uint8_t)get_bits(f->data, 59u, 5u);
}

/* SUP_HEARTBEAT: run_id 12|16, sup_state 28|4, session_id 32|16 */
void mehas_pack_sup_heartbeat(mehas_frame_t *f, uint8_t counter, const mehas_sup_hb_wire_t *v)
{
    frame_begin(f, MEHAS_FN_STATUS, 0u);
    put_bits(f->data, 12u, 16u, v->run_id);
    put_unsigned_sat(f->data, 28u, 4u, v->sup_state);
    put_bits(f->data, 32u, 16u, v->session_id);
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_sup_heartbeat(const mehas_frame_t *f, mehas_sup_hb_wire_t *v)
{
    v->run_id = (uint16_t)get_bits(f->data, 12u, 16u);
    v->sup_state = (uint8_t)get_bits(f->data, 28u, 4u);
    v->session_id = (uint16_t)get_bits(f->data, 32u, 16u);
}

/* RUN_CMD: cmd 12|4, run_id 16|16, t0_tick 32|32 */
void mehas_pack_run_cmd(mehas_frame_t *f, uint8_t target, uint8_t counter, const mehas_run_cmd_wire_t *v)
{
    frame_begin(f, MEHAS_FN_RUN_CMD, target);
    put_unsigned_sat(f->data, 12u, 4u, v->cmd);
    put_bits(f->data, 16u, 16u, v->run_id);
    put_bits(f->data, 32u, 32u, v->t0_tick);
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_run_cmd(const mehas_frame_t *f, mehas_run_cmd_wire_t *v)
{
    v->cmd = (uint8_t)get_bits(f->data, 12u, 4u);
    v->run_id = (uint16_t)get_bits(f->data, 16u, 16u);
    v->t0_tick = get_bits(f->data, 32u, 32u);
}

/* ESTOP: reason 12|8 */
void mehas_pack_estop(mehas_frame_t *f, uint8_t counter, uint8_t reason)
{
    frame_begin(f, MEHAS_FN_ESTOP, 0u);
    put_bits(f->data, 12u, 8u, reason);
    mehas_e2e_protect(f, counter);
}

uint8_t mehas_unpack_estop(const mehas_frame_t *f)
{
    return (uint8_t)get_bits(f->data, 12u, 8u);
}

/* PARAM_REQ: op 12|4, param_id 16|8, param_index 24|8, value 32|32 (binary32 bits) */
void mehas_pack_param_req(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_param_req_wire_t *v)
{
    frame_begin(f, MEHAS_FN_PARAM_REQ, node);
    put_unsigned_sat(f->data, 12u, 4u, v->op);
    put_bits(f->data, 16u, 8u, v->param_id);
    put_bits(f->data, 24u, 8u, v->param_index);
    put_bits(f->data, 32u, 32u, v->value_f32);
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_param_req(const mehas_frame_t *f, mehas_param_req_wire_t *v)
{
    v->op = (uint8_t)get_bits(f->data, 12u, 4u);
    v->param_id = (uint8_t)get_bits(f->data, 16u, 8u);
    v->param_index = (uint8_t)get_bits(f->data, 24u, 8u);
    v->value_f32 = get_bits(f->data, 32u, 32u);
}

/* PARAM_RSP: op 12|4, status 16|8 signed, param_id 24|8, value 32|32 (binary32 bits) */
void mehas_pack_param_rsp(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_param_rsp_wire_t *v)
{
    frame_begin(f, MEHAS_FN_PARAM_RSP, node);
    put_unsigned_sat(f->data, 12u, 4u, v->op);
    put_signed(f->data, 16u, 8u, v->status);
    put_bits(f->data, 24u, 8u, v->param_id);
    put_bits(f->data, 32u, 32u, v->value_f32);
    mehas_e2e_protect(f, counter);
}

void mehas_unpack_param_rsp(const mehas_frame_t *f, mehas_param_rsp_wire_t *v)
{
    v->op = (uint8_t)get_bits(f->data, 12u, 4u);
    v->status = (int8_t)get_signed(f->data, 16u, 8u);
    v->param_id = (uint8_t)get_bits(f->data, 24u, 8u);
    v->value_f32 = get_bits(f->data, 32u, 32u);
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
