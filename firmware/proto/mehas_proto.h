/* mehas_proto.h - the mehas CAN protocol (docs/protocol.md, firmware/proto/mehas.dbc): frame
 * identifiers, end-to-end protection and the pack/unpack functions for every frame.
 *
 * Portable C99 like the core: no OS headers, no dynamic memory, no floating-point code (it is
 * linked into the fixed-point Cortex-M0+ build). Physical values cross as the core's int32 Q
 * formats; packing rounds to the wire format and saturates at the signal's range, never wraps.
 */
#ifndef MEHAS_PROTO_H
#define MEHAS_PROTO_H

#include <stddef.h> /* offsetof, in the layout tables */
#include <stdint.h>
#include "mehas/mehas.h"

#if defined(__GNUC__)
#define MEHAS_PROTO_INLINE static inline __attribute__((always_inline))
#else
#define MEHAS_PROTO_INLINE static inline
#endif

/* Identifiers (ID = function << 7 | node), value codes and the signal layout of every frame:
 * generated from firmware/proto/mehas_proto.toml (tools/gen_proto.py, docs/protocol.md). */
#include "mehas_proto_layout.h"

/* The emulator's field-bus relay (a scenario with a [bus] table, docs/bus.md "The bus on the
 * bench"): on the I/O bus, IO_RELAY(receiver) announces that the next I/O-bus frame is a field
 * frame (STATE or STATE_S, its own 11-bit id and payload, unchanged) delivered to that receiver.
 * The I/O bus has one sender, so the announcement and its frame stay together. DLC 2: the
 * relayed frame's id, little-endian. Not in mehas_proto.toml: a bench-only framing, no signals. */
#define MEHAS_FN_IO_RELAY 0x7u
#define MEHAS_IO_RELAY_DLC 2u

typedef struct {
    uint32_t id;      /* 11-bit */
    uint8_t dlc;      /* always 8 for valid mehas frames */
    uint8_t data[8];
} mehas_frame_t;

/* ---- end-to-end protection ---------------------------------------------------------------- */
/* CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF, not reflected) over n bytes at p.
 * Check value: "123456789" -> 0x4B. */
uint8_t mehas_crc8_j1850(const uint8_t *p, uint32_t n);

/* CRC-32 (ISO-HDLC / zlib: reflected poly 0xEDB88320, init and xorout 0xFFFFFFFF) over n bytes
 * at p, bitwise (no table). Check value: "123456789" -> 0xCBF43926. Used for the parameter
 * record in non-volatile storage, not on the wire. */
uint32_t mehas_crc32(const uint8_t *p, uint32_t n);

/* CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over id low byte, id high byte, data[1..7]. */
uint8_t mehas_e2e_crc(uint32_t id, const uint8_t data[8]);

/* Sets the counter nibble (low nibble of byte 1) and then the CRC (byte 0). counter < 15
 * (a larger value is reduced modulo 15: 15 is never sent). */
void mehas_e2e_protect(mehas_frame_t *f, uint8_t counter);

/* Receive-side counters for one bus. All saturate at UINT32_MAX. */
typedef struct {
    uint32_t accepted;
    uint32_t bad_dlc;        /* DLC != 8 */
    uint32_t unknown_id;     /* not a mehas ID, or not for this receiver */
    uint32_t crc_errors;
    uint32_t bad_counter;    /* counter value 15 */
    uint32_t repeated;       /* counter equal to the last accepted of that ID */
    uint32_t lost;           /* frames missing by counter jumps */
} mehas_rx_stats_t;

/* Per-ID receive state: last accepted counter. */
typedef struct {
    uint8_t valid;
    uint8_t last_counter;
} mehas_rx_track_t;

typedef enum {
    MEHAS_RX_OK = 0,
    MEHAS_RX_BAD_DLC = -1,
    MEHAS_RX_CRC = -2,
    MEHAS_RX_BAD_COUNTER = -3,
    MEHAS_RX_REPEATED = -4
} mehas_rx_result_t;

/* Checks DLC, CRC and counter of f against track (updated on accept) and counts the outcome in
 * stats. Returns MEHAS_RX_OK when the frame is to be used. track may be NULL (no counter check
 * beyond the value 15). */
int mehas_e2e_check(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats);

/* Counter of a frame (low nibble of byte 1). */
uint8_t mehas_frame_counter(const mehas_frame_t *f);

/* ---- frames ------------------------------------------------------------------------------
 * pack_*: fills id, dlc = 8 and the payload, then protects it with `counter`.
 * unpack_*: reads the payload (call mehas_e2e_check first). */

typedef struct {                /* STATE + STATE_S, in the core's formats */
    int32_t z1_m_q24, z2_m_s_q24, z3_m_s2_q16;   /* STATE */
    int32_t s_m_s3_q8, dhat_m_s2_q16;            /* STATE_S */
    uint8_t limit_flags;                         /* STATE_S */
} mehas_state_wire_t;

void mehas_pack_state(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_state_wire_t *v);
void mehas_unpack_state(const mehas_frame_t *f, mehas_state_wire_t *v);      /* z1..z3 only */
void mehas_pack_state_s(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_state_wire_t *v);
void mehas_unpack_state_s(const mehas_frame_t *f, mehas_state_wire_t *v);    /* s, dhat, flags */

/* The receive path of the consensus frames: mehas_e2e_check(f, track, stats) and, when it
 * returns MEHAS_RX_OK, the unpack, in one call (the same checks, counters and values as the two
 * calls). mehas_rx_state writes z1..z3 of m (tick, node_id and s are the caller's);
 * mehas_rx_state_s is mehas_unpack_state_s's. w and m are untouched when the check fails.
 * f, track and stats must not be NULL. */
int mehas_rx_state(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats, mehas_state_msg_t *m);
int mehas_rx_state_s(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats, mehas_state_wire_t *w);

/* ---- the receive path of STATE, inline ----------------------------------------------------
 * The code behind mehas_e2e_check, mehas_unpack_state and mehas_rx_state, in the header so that
 * a node's receive loop runs it without a call per frame (mehas_node.h). Names ending in '_'
 * are this header's internals; use the functions above. */
extern const uint8_t mehas_crc8_table[256]; /* CRC-8 SAE J1850: [i] = the bitwise update of i */

MEHAS_PROTO_INLINE uint8_t mehas_crc8_update_(uint8_t crc, uint8_t b)
{
    return mehas_crc8_table[(uint8_t)(crc ^ b)];
}

/* d[0..3] as a little-endian word, on any host byte order; GCC merges the four byte loads into
 * one word load where the core allows unaligned loads (Cortex-M4), bytes elsewhere */
MEHAS_PROTO_INLINE uint32_t mehas_le32_(const uint8_t d[4])
{
    return (uint32_t)d[0] | ((uint32_t)d[1] << 8) | ((uint32_t)d[2] << 16) | ((uint32_t)d[3] << 24);
}

extern const uint8_t mehas_crc8_state_id[128]; /* the CRC-8 state after a STATE id's two bytes, per node */

/* The E2E CRC-8 (mehas_e2e_crc) of id and a payload given as its two little-endian words
 * lo = data[0..3], hi = data[4..7] (the receive path: the unpack reads the same two words). A STATE id's two look-ups are one
 * (mehas_crc8_state_id); a caller that has checked the function code folds the test away. */
MEHAS_PROTO_INLINE uint8_t mehas_e2e_crc_w_(uint32_t id, uint32_t lo, uint32_t hi)
{
    uint8_t crc;
    if ((id >> 7) == MEHAS_FN_STATE) {
        crc = mehas_crc8_state_id[id & 0x7Fu];
    } else {
        crc = mehas_crc8_update_(0xFFu, (uint8_t)(id & 0xFFu));
        crc = mehas_crc8_update_(crc, (uint8_t)((id >> 8) & 0xFFu));
    }
    crc = mehas_crc8_update_(crc, (uint8_t)(lo >> 8));
    crc = mehas_crc8_update_(crc, (uint8_t)(lo >> 16));
    crc = mehas_crc8_update_(crc, (uint8_t)(lo >> 24));
    crc = mehas_crc8_update_(crc, (uint8_t)hi);
    crc = mehas_crc8_update_(crc, (uint8_t)(hi >> 8));
    crc = mehas_crc8_update_(crc, (uint8_t)(hi >> 16));
    crc = mehas_crc8_update_(crc, (uint8_t)(hi >> 24));
    return (uint8_t)(crc ^ 0xFFu);
}

/* The same over a payload in bytes (mehas_e2e_crc, mehas_e2e_protect): one CRC code */
MEHAS_PROTO_INLINE uint8_t mehas_e2e_crc_(uint32_t id, const uint8_t data[8])
{
    return mehas_e2e_crc_w_(id, mehas_le32_(&data[0]), mehas_le32_(&data[4]));
}

MEHAS_PROTO_INLINE void mehas_sat_inc_(uint32_t *c, uint32_t n)
{
    *c = (*c > 0xFFFFFFFFu - n) ? 0xFFFFFFFFu : (*c + n);
}

/* The counter part of mehas_e2e_check_ (counter 0..15, of a frame whose DLC and CRC passed). */
MEHAS_PROTO_INLINE int mehas_e2e_counter_(uint32_t counter, mehas_rx_track_t *track, mehas_rx_stats_t *stats)
{
    if (counter >= MEHAS_COUNTER_MOD) {
        mehas_sat_inc_(&stats->bad_counter, 1u);
        return MEHAS_RX_BAD_COUNTER;
    }
    if (track != 0) {
        const uint32_t last = track->last_counter;
        if (track->valid != 0u && last < MEHAS_COUNTER_MOD) {
            uint32_t jump;
            if (counter == last) {
                mehas_sat_inc_(&stats->repeated, 1u);
                return MEHAS_RX_REPEATED;
            }
            /* (counter - last) mod 15 in 1..14, both in 0..14 and different: no division */
            jump = counter - last;
            if (counter < last) {
                jump += MEHAS_COUNTER_MOD;
            }
            if (jump != 1u) { /* the common case, nothing lost, adds nothing */
                mehas_sat_inc_(&stats->lost, jump - 1u);
            }
        }
        track->valid = 1u;
        track->last_counter = (uint8_t)counter;
    }
    mehas_sat_inc_(&stats->accepted, 1u);
    return MEHAS_RX_OK;
}

/* mehas_e2e_check for f and stats not NULL (track may be), with f's payload given as its two
 * little-endian words lo = data[0..3], hi = data[4..7] (mehas_le32_), for a receive path that
 * unpacks from the same words. */
MEHAS_PROTO_INLINE int mehas_e2e_check_w_(const mehas_frame_t *f, uint32_t lo, uint32_t hi, mehas_rx_track_t *track,
                                          mehas_rx_stats_t *stats)
{
    if (f->dlc != 8u) {
        mehas_sat_inc_(&stats->bad_dlc, 1u);
        return MEHAS_RX_BAD_DLC;
    }
    if (mehas_e2e_crc_w_(f->id, lo, hi) != (lo & 0xFFu)) {
        mehas_sat_inc_(&stats->crc_errors, 1u);
        return MEHAS_RX_CRC;
    }
    return mehas_e2e_counter_((lo >> 8) & 0x0Fu, track, stats);
}

/* mehas_e2e_check for f and stats not NULL (track may be). */
MEHAS_PROTO_INLINE int mehas_e2e_check_(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats)
{
    return mehas_e2e_check_w_(f, mehas_le32_(&f->data[0]), mehas_le32_(&f->data[4]), track, stats);
}

/* Bit fields (mehas_proto.c describes them): the low len bits (1..32), the field of len bits at
 * start (start + len <= 64) of the little-endian payload read as one 32-bit window plus a fifth
 * byte, with no loop (constant start and len fold the tests away), two's complement -> int32,
 * and a wire value scaled back to the core's Q format (exact). */
MEHAS_PROTO_INLINE uint32_t mehas_bits_mask_(uint32_t len)
{
    return (len >= 32u) ? 0xFFFFFFFFu : ((1u << len) - 1u);
}

MEHAS_PROTO_INLINE uint32_t mehas_bits_get_(const uint8_t d[8], uint32_t start, uint32_t len)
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
    return w & mehas_bits_mask_(len);
}

MEHAS_PROTO_INLINE int32_t mehas_bits_sign_extend_(uint32_t raw, uint32_t len)
{
    if (len < 32u) {
        raw &= (1u << len) - 1u;
        if ((raw >> (len - 1u)) & 1u) {
            raw |= ~((1u << len) - 1u);
        }
    }
    if (raw & 0x80000000u) {
        return -(int32_t)(~raw) - 1; /* without implementation-defined casts */
    }
    return (int32_t)raw;
}

MEHAS_PROTO_INLINE int32_t mehas_bits_from_wire_(int32_t w, uint32_t k)
{
    return w * (int32_t)(1u << k);
}

/* The field of len bits at start (start + len <= 64) of the payload lo | hi << 32: constant start
 * and len fold it to a shift and a mask of one word, or of both for a field across them. */
MEHAS_PROTO_INLINE uint32_t mehas_bits_get_w_(uint32_t lo, uint32_t hi, uint32_t start, uint32_t len)
{
    uint32_t w;
    if (start >= 32u) {
        w = hi >> (start - 32u);
    } else if (start == 0u) {
        w = lo;
    } else {
        w = lo >> start;
        if (start + len > 32u) {
            w |= hi << (32u - start);
        }
    }
    return w & mehas_bits_mask_(len);
}

/* The signed field of len bits at start times 2^k (mehas_bits_from_wire_ of
 * mehas_bits_sign_extend_, the same value): the sign bit flipped and its weight subtracted, no
 * branch (a shift and a sign extension on the M4; measured against an exact division of the
 * field moved to the top of a word: 12 cycles a period slower on the M4, 39 faster on the M0+). */
MEHAS_PROTO_INLINE int32_t mehas_bits_signed_w_(uint32_t lo, uint32_t hi, uint32_t start, uint32_t len, uint32_t k)
{
    const uint32_t raw = mehas_bits_get_w_(lo, hi, start, len);
    if (len < 32u) {
        const uint32_t sign = 1u << (len - 1u);
        return mehas_bits_from_wire_((int32_t)(raw ^ sign) - (int32_t)sign, k);
    }
    return mehas_bits_from_wire_(mehas_bits_sign_extend_(raw, len), k);
}

/* z1..z3 of a STATE payload given as its two little-endian words (mehas_e2e_check_w_) into m, by
 * the generated layout (every STATE signal is signed). */
MEHAS_PROTO_INLINE void mehas_unpack_state_w_(uint32_t lo, uint32_t hi, mehas_state_msg_t *m)
{
    static const mehas_sig_layout_t lay[MEHAS_SIG_STATE_COUNT] = MEHAS_LAYOUT_STATE;
#define MEHAS_STATE_SIG_(i) mehas_bits_signed_w_(lo, hi, lay[i].start, lay[i].len, lay[i].shift)
    m->z1_m_q24 = MEHAS_STATE_SIG_(MEHAS_SIG_STATE_Z1);
    m->z2_m_s_q24 = MEHAS_STATE_SIG_(MEHAS_SIG_STATE_Z2);
    m->z3_m_s2_q16 = MEHAS_STATE_SIG_(MEHAS_SIG_STATE_Z3);
#undef MEHAS_STATE_SIG_
}

/* z1..z3 of a STATE frame into m: the node's receive path reads the same two words. */
MEHAS_PROTO_INLINE void mehas_unpack_state_(const mehas_frame_t *f, mehas_state_msg_t *m)
{
    mehas_unpack_state_w_(mehas_le32_(&f->data[0]), mehas_le32_(&f->data[4]), m);
}

/* mehas_rx_state: the check and the unpack of the node's receive path, on the same two words. */
MEHAS_PROTO_INLINE int mehas_rx_state_(const mehas_frame_t *f, mehas_rx_track_t *track, mehas_rx_stats_t *stats,
                                       mehas_state_msg_t *m)
{
    const uint32_t lo = mehas_le32_(&f->data[0]), hi = mehas_le32_(&f->data[4]);
    const int rc = mehas_e2e_check_w_(f, lo, hi, track, stats);
    if (rc == MEHAS_RX_OK) {
        mehas_unpack_state_w_(lo, hi, m);
    }
    return rc;
}

/* The frames' fields of a core state message (z1..z3, s), with the sender's dhat and limit flags
 * (STATE_S only). Inline: the node calls it on every broadcast. */
static inline mehas_state_wire_t mehas_state_wire_of(const mehas_state_msg_t *m, int32_t dhat_m_s2_q16,
                                                     uint8_t limit_flags)
{
    mehas_state_wire_t w;
    w.z1_m_q24 = m->z1_m_q24;
    w.z2_m_s_q24 = m->z2_m_s_q24;
    w.z3_m_s2_q16 = m->z3_m_s2_q16;
    w.s_m_s3_q8 = m->s_m_s3_q8;
    w.dhat_m_s2_q16 = dhat_m_s2_q16;
    w.limit_flags = limit_flags;
    return w;
}

/* The wire quantization as a function: msg -> pack -> unpack -> msg (z1..z3 and s). The SIL
 * runner applies it so that SIL and HIL exchange exactly the same values. */
void mehas_state_msg_quantize(mehas_state_msg_t *msg);

/* Recovers the broadcast period from a STATE/STATE_S counter (docs/protocol.md): returns
 * b * consensus_divider with b_now = tick_now / consensus_divider and
 * b = b_now - ((b_now - counter) mod 15), valid while the frame is less than 15 consensus
 * periods old. Arithmetic is modulo 2^32 like every tick: if b would be negative (tick_now
 * near 0) the result wraps, and tick_now - result is still the frame's age in ticks.
 * consensus_divider 0 is taken as 1. */
uint32_t mehas_state_tick(uint8_t counter, uint32_t tick_now, uint32_t consensus_divider);

/* IO_SENS_A: x1, x2; IO_SENS_B: x3 (wire formats: MEHAS_LAYOUT_IO_SENS_A/_B, docs/protocol.md). */
void mehas_pack_sens_a(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_sensors_t *s);
void mehas_pack_sens_b(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_sensors_t *s);
void mehas_unpack_sens_a(const mehas_frame_t *f, mehas_sensors_t *s);  /* x1, x2 */
void mehas_unpack_sens_b(const mehas_frame_t *f, mehas_sensors_t *s);  /* x3 */
/* The I/O quantization as a function (for SIL). */
void mehas_sensors_quantize(mehas_sensors_t *s);

typedef struct {
    int32_t u_V_q24;          /* int32 as is */
    int32_t dhat_m_s2_q16;    /* diagnostics: a narrower wire field than STATE_S's (docs/protocol.md) */
    uint8_t limit_flags;      /* MEHAS_LIMIT_* bits */
} mehas_valve_wire_t;
void mehas_pack_valve(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_valve_wire_t *v);
void mehas_unpack_valve(const mehas_frame_t *f, mehas_valve_wire_t *v);
/* The valve-frame quantization (dhat; u crosses exactly) as a function (for SIL). */
void mehas_valve_quantize(mehas_valve_wire_t *v);

/* mehas_node_state_t, mehas_fault_t (STATUS state and fault codes): mehas_proto_layout.h */
/* The fault code naming a lost neighbour (id 1..127). */
#define MEHAS_FAULT_NBR_LOST(id) ((uint8_t)((uint32_t)MEHAS_FAULT_NBR_LOST_BASE | ((uint32_t)(id) & 0x7Fu)))

/* Field-bus controller states (ISO 11898-1 fault confinement), as a port reports them. */
#define MEHAS_BUS_STATE_ACTIVE 0u  /* error-active */
#define MEHAS_BUS_STATE_PASSIVE 1u /* error-passive: still sends, a warning */
#define MEHAS_BUS_STATE_OFF 2u     /* bus-off: the controller no longer takes part */

typedef struct {
    uint8_t state, fault, numeric_fixed, n_active, n_stale;
    uint8_t crc_errors, counter_errors, other_drops; /* saturating */
    uint8_t run_id_lsb;
    uint8_t nv_fallback;  /* 1: the parameter set in use is not a stored record (why: node
                           * parameter nv_status, docs/node.md) */
} mehas_status_wire_t;
/* pack: every field saturates at its signal's range, except run_id_lsb, which is masked (the
 * signal is defined as the low bits of the run id). */
void mehas_pack_status(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_status_wire_t *v);
void mehas_unpack_status(const mehas_frame_t *f, mehas_status_wire_t *v);

typedef struct {
    uint16_t run_id;
    uint8_t sup_state;
    uint16_t session_id; /* random per supervisor process, never 0: a new value restarts the
                          * node's receive-counter tracking of supervisor frames */
} mehas_sup_hb_wire_t;
void mehas_pack_sup_heartbeat(mehas_frame_t *f, uint8_t counter, const mehas_sup_hb_wire_t *v);
void mehas_unpack_sup_heartbeat(const mehas_frame_t *f, mehas_sup_hb_wire_t *v);

/* cmd: MEHAS_CMD_ARM, _START, _STOP, _RESET_FAULT (mehas_proto_layout.h) */
typedef struct {
    uint8_t cmd;
    uint16_t run_id;
    uint32_t t0_tick;
} mehas_run_cmd_wire_t;
void mehas_pack_run_cmd(mehas_frame_t *f, uint8_t target, uint8_t counter, const mehas_run_cmd_wire_t *v);
void mehas_unpack_run_cmd(const mehas_frame_t *f, mehas_run_cmd_wire_t *v);

typedef struct {
    uint8_t reason;
} mehas_estop_wire_t;
void mehas_pack_estop(mehas_frame_t *f, uint8_t counter, uint8_t reason);
uint8_t mehas_unpack_estop(const mehas_frame_t *f);

/* op: MEHAS_OP_READ, _WRITE, _SAVE, _RESTORE, _DEFAULTS (mehas_proto_layout.h) */
typedef struct {
    uint8_t op;
    uint8_t param_id;
    uint8_t param_index;
    uint32_t value_f32;
} mehas_param_req_wire_t;
typedef struct {
    uint8_t op;
    int8_t status;
    uint8_t param_id;
    uint32_t value_f32;
} mehas_param_rsp_wire_t;
void mehas_pack_param_req(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_param_req_wire_t *v);
void mehas_unpack_param_req(const mehas_frame_t *f, mehas_param_req_wire_t *v);
void mehas_pack_param_rsp(mehas_frame_t *f, uint8_t node, uint8_t counter, const mehas_param_rsp_wire_t *v);
void mehas_unpack_param_rsp(const mehas_frame_t *f, mehas_param_rsp_wire_t *v);

/* Alive counter for one transmitted ID: returns the value to send and advances (0..14). */
static inline uint8_t mehas_counter_next(uint8_t *c)
{
    uint8_t v = *c;
    *c = (uint8_t)((v + 1u) % MEHAS_COUNTER_MOD);
    return v;
}

#endif /* MEHAS_PROTO_H */
