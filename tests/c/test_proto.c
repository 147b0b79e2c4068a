/* test_proto.c - the CAN codec (firmware/proto/mehas_proto.c) against docs/protocol.md:
 * CRC-8 SAE J1850 check values, every frame's layout and round trip (rounding, saturation at
 * the signal's range, never wrapping), end-to-end checks (bit flips, counter 15, repetition,
 * loss with wrap, DLC, order of the checks, saturating statistics), broadcast-period recovery
 * from the counter, the quantize functions and the alive counter.
 *
 * The reference side is written independently of the codec: fields are read from the frame as
 * one 64-bit little-endian word, and the wire quantization is floor((v + 2^(k-1)) / 2^k) in
 * int64 with explicit clamping.
 */
#include <stdint.h>
#include <string.h>

#include "mehas_proto.h"
#include "mtest.h"

/* ---- helpers -------------------------------------------------------------------------------- */
static uint32_t rng_state = 0x12345678u;
static uint32_t rnd(void) /* xorshift32 */
{
    uint32_t x = rng_state;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    rng_state = x;
    return x;
}

static int32_t u2s(uint32_t u) /* two's complement reinterpretation, portable */
{
    return (u & 0x80000000u) ? -(int32_t)(~u) - 1 : (int32_t)u;
}

/* Random int32: uniform, small, or near a power of two, so every range is exercised. */
static int32_t rnd_i32(void)
{
    uint32_t sel = rnd() % 4u;
    uint32_t r = rnd();
    if (sel == 0u) {
        return u2s(r);
    }
    if (sel == 1u) {
        return (int32_t)(r % 2001u) - 1000;
    }
    {
        uint32_t sh = rnd() % 31u;
        int32_t mag = (int32_t)(r >> (31u - sh));  /* < 2^(sh+1) */
        return (rnd() & 1u) ? -mag : mag;
    }
}

static uint8_t rnd_u8(void) { return (uint8_t)(rnd() & 0xFFu); }

static uint64_t frame_word(const mehas_frame_t *f)
{
    uint64_t w = 0u;
    unsigned i;
    for (i = 0; i < 8u; i++) {
        w |= (uint64_t)f->data[i] << (8u * i);
    }
    return w;
}

static uint64_t field_u(uint64_t w, unsigned start, unsigned len)
{
    uint64_t mask = (len >= 64u) ? ~(uint64_t)0 : (((uint64_t)1 << len) - 1u);
    return (w >> start) & mask;
}

static int64_t field_s(uint64_t w, unsigned start, unsigned len)
{
    uint64_t v = field_u(w, start, len);
    if ((v >> (len - 1u)) & 1u) {
        return (int64_t)v - ((int64_t)1 << len);
    }
    return (int64_t)v;
}

static uint64_t span(unsigned start, unsigned len)
{
    return (((uint64_t)1 << len) - 1u) << start;
}

/* floor((v + 2^(k-1)) / 2^k), clamped to the signed len-bit range */
static int64_t ref_wire(int64_t v, unsigned k, unsigned len)
{
    int64_t hi = ((int64_t)1 << (len - 1u)) - 1;
    int64_t lo = -hi - 1;
    int64_t n = (k == 0u) ? v : v + ((int64_t)1 << (k - 1u));
    int64_t d = (int64_t)1 << k;
    int64_t q = n / d;
    if ((n % d) != 0 && n < 0) {
        q--;
    }
    return q > hi ? hi : (q < lo ? lo : q);
}

static int64_t ref_core(int64_t v, unsigned k, unsigned len)
{
    return ref_wire(v, k, len) * ((int64_t)1 << k);
}

static uint64_t sat_u(uint64_t v, unsigned len)
{
    uint64_t max = ((uint64_t)1 << len) - 1u;
    return v > max ? max : v;
}

/* The e2e header occupies bits 0..11 of every frame. */
#define E2E_BITS span(0u, 12u)

static void check_header(const mehas_frame_t *f, uint32_t fn, uint32_t node, uint8_t counter,
                         uint64_t used, const char *what)
{
    uint64_t w = frame_word(f);
    uint8_t buf[9];
    mehas_rx_stats_t st;
    memset(&st, 0, sizeof st);
    CHECK_MSG(f->id == ((fn << 7) | node), "%s: id 0x%X", what, (unsigned)f->id);
    CHECK_MSG(f->dlc == 8u, "%s: dlc", what);
    CHECK_MSG(field_u(w, 8u, 4u) == counter, "%s: counter", what);
    CHECK_MSG((w & ~(used | E2E_BITS)) == 0u, "%s: unused bits set: %016llx", what,
              (unsigned long long)(w & ~(used | E2E_BITS)));
    /* CRC over [id lo, id hi, data[1..7]] */
    buf[0] = (uint8_t)(f->id & 0xFFu);
    buf[1] = (uint8_t)(f->id >> 8);
    memcpy(&buf[2], &f->data[1], 7u);
    CHECK_MSG(f->data[0] == mehas_crc8_j1850(buf, 9u), "%s: crc", what);
    CHECK_MSG(mehas_e2e_check(f, NULL, &st) == MEHAS_RX_OK && st.accepted == 1u, "%s: e2e", what);
}

/* ---- CRC ------------------------------------------------------------------------------------ */
static void test_crc(void)
{
    static const struct { const char *hex; uint8_t crc; } vec[] = {
        /* AUTOSAR SWS CRC Library, CRC8 (SAE J1850) check values */
        {"00000000", 0x59u}, {"F20183", 0x37u}, {"0FAA0055", 0x79u}, {"00FF5511", 0xB8u},
        {"332255AABBCCDDEEFF", 0xCBu}, {"926B55", 0x8Cu}, {"FFFFFFFF", 0x74u},
    };
    const uint8_t check[] = "123456789";
    unsigned i, j;
    CHECK(mehas_crc8_j1850(check, 9u) == 0x4Bu);
    CHECK(mehas_crc8_j1850(check, 0u) == 0x00u); /* init ^ xorout */
    /* CRC-32 (ISO-HDLC, zlib) check values */
    CHECK(mehas_crc32(check, 9u) == 0xCBF43926u);
    CHECK(mehas_crc32(check, 0u) == 0x00000000u);
    CHECK(mehas_crc32((const uint8_t *)"The quick brown fox jumps over the lazy dog", 43u) == 0x414FA339u);
    for (i = 0; i < sizeof vec / sizeof vec[0]; i++) {
        uint8_t b[16];
        unsigned n = (unsigned)strlen(vec[i].hex) / 2u;
        for (j = 0; j < n; j++) {
            unsigned v;
            sscanf(&vec[i].hex[2u * j], "%2x", &v);
            b[j] = (uint8_t)v;
        }
        CHECK_MSG(mehas_crc8_j1850(b, n) == vec[i].crc, "vector %s", vec[i].hex);
    }
    /* e2e CRC: data ID low byte, high byte, bytes 1..7; byte 0 is not covered */
    for (i = 0; i < 200u; i++) {
        uint8_t d[8], buf[9];
        uint32_t id = rnd() & 0x7FFu;
        for (j = 0; j < 8u; j++) {
            d[j] = rnd_u8();
        }
        buf[0] = (uint8_t)(id & 0xFFu);
        buf[1] = (uint8_t)(id >> 8);
        memcpy(&buf[2], &d[1], 7u);
        CHECK(mehas_e2e_crc(id, d) == mehas_crc8_j1850(buf, 9u));
        d[0] ^= 0x5Au;
        CHECK(mehas_e2e_crc(id, d) == mehas_crc8_j1850(buf, 9u));
    }
}

/* ---- frames --------------------------------------------------------------------------------- */
/* Inputs around the edges of a signal's range in the core format, plus the int32 rails. */
static int32_t edge_value(unsigned k, unsigned len, unsigned i)
{
    int64_t hi = (((int64_t)1 << (len - 1u)) - 1) << k;
    int64_t lo = -(((int64_t)1 << (len - 1u)) << k);
    int64_t half = (k == 0u) ? 0 : (int64_t)1 << (k - 1u);
    int64_t c[] = {INT32_MIN, INT32_MAX, 0, 1, -1, half, -half, half - 1, -half - 1,
                   hi, hi + half - 1, hi + half, hi + 1000, lo, lo - half, lo - half - 1,
                   lo - 1000, hi - 1, lo + 1, INT32_MAX - 1, INT32_MIN + 1};
    int64_t v = c[i % (sizeof c / sizeof c[0])];
    if (v > INT32_MAX) v = INT32_MAX;
    if (v < INT32_MIN) v = INT32_MIN;
    return (int32_t)v;
}
#define N_EDGE 21u

static int32_t pick(unsigned it, unsigned k, unsigned len)
{
    return (it < N_EDGE) ? edge_value(k, len, it) : rnd_i32();
}

static void test_state(void)
{
    unsigned it;
    for (it = 0; it < 3000u; it++) {
        mehas_state_wire_t v, o;
        mehas_frame_t f;
        uint8_t node = (uint8_t)(rnd() % 128u), c = (uint8_t)(rnd() % 15u);
        uint64_t w;
        memset(&v, 0, sizeof v);
        v.z1_m_q24 = pick(it, 5u, 20u);
        v.z2_m_s_q24 = pick((it + 5u) % 3000u, 11u, 16u);
        v.z3_m_s2_q16 = pick((it + 11u) % 3000u, 8u, 16u);
        v.s_m_s3_q8 = pick((it + 3u) % 3000u, 0u, 28u);
        v.dhat_m_s2_q16 = pick((it + 7u) % 3000u, 6u, 20u);
        v.limit_flags = rnd_u8();

        mehas_pack_state(&f, node, c, &v);
        check_header(&f, MEHAS_FN_STATE, node, c, span(12u, 20u) | span(32u, 16u) | span(48u, 16u), "STATE");
        w = frame_word(&f);
        CHECK(field_s(w, 12u, 20u) == ref_wire(v.z1_m_q24, 5u, 20u));
        CHECK(field_s(w, 32u, 16u) == ref_wire(v.z2_m_s_q24, 11u, 16u));
        CHECK(field_s(w, 48u, 16u) == ref_wire(v.z3_m_s2_q16, 8u, 16u));
        memset(&o, 0x55, sizeof o);
        mehas_unpack_state(&f, &o);
        CHECK_MSG(o.z1_m_q24 == ref_core(v.z1_m_q24, 5u, 20u), "z1 %ld -> %ld", (long)v.z1_m_q24, (long)o.z1_m_q24);
        CHECK(o.z2_m_s_q24 == ref_core(v.z2_m_s_q24, 11u, 16u));
        CHECK(o.z3_m_s2_q16 == ref_core(v.z3_m_s2_q16, 8u, 16u));

        mehas_pack_state_s(&f, node, c, &v);
        check_header(&f, MEHAS_FN_STATE_S, node, c, span(12u, 28u) | span(40u, 20u) | span(60u, 4u), "STATE_S");
        w = frame_word(&f);
        CHECK(field_s(w, 12u, 28u) == ref_wire(v.s_m_s3_q8, 0u, 28u));
        CHECK(field_s(w, 40u, 20u) == ref_wire(v.dhat_m_s2_q16, 6u, 20u));
        CHECK(field_u(w, 60u, 4u) == (uint32_t)(v.limit_flags & 0x0Fu));
        memset(&o, 0x55, sizeof o);
        mehas_unpack_state_s(&f, &o);
        CHECK(o.s_m_s3_q8 == ref_core(v.s_m_s3_q8, 0u, 28u));
        CHECK(o.dhat_m_s2_q16 == ref_core(v.dhat_m_s2_q16, 6u, 20u));
        CHECK(o.limit_flags == (v.limit_flags & 0x0Fu));
    }
}

/* Saturation at the exact range, and monotonic (never wraps) across and beyond it. */
static void test_saturation(void)
{
    mehas_frame_t f;
    mehas_state_wire_t v, o;
    mehas_sensors_t s, so;
    int64_t x;
    int32_t prev_z1 = INT32_MIN, prev_z2 = INT32_MIN, prev_z3 = INT32_MIN, prev_s = INT32_MIN;
    int32_t prev_d = INT32_MIN, prev_x = INT32_MIN;
    int mono = 1;
    memset(&v, 0, sizeof v);
    memset(&s, 0, sizeof s);

    /* big values saturate at the signal's range */
    v.z1_m_q24 = INT32_MAX; v.z2_m_s_q24 = INT32_MAX; v.z3_m_s2_q16 = INT32_MAX;
    v.s_m_s3_q8 = INT32_MAX; v.dhat_m_s2_q16 = INT32_MAX;
    mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    mehas_pack_state_s(&f, 1u, 0u, &v); mehas_unpack_state_s(&f, &o);
    CHECK(o.z1_m_q24 == ((1 << 19) - 1) * 32);           /* 1 m - 2^-19 */
    CHECK(o.z2_m_s_q24 == ((1 << 15) - 1) * (1 << 11));  /* 4 m/s - 2^-13 */
    CHECK(o.z3_m_s2_q16 == ((1 << 15) - 1) * (1 << 8));  /* 128 - 2^-8 */
    CHECK(o.s_m_s3_q8 == (1 << 27) - 1);
    CHECK(o.dhat_m_s2_q16 == ((1 << 19) - 1) * 64);
    v.z1_m_q24 = INT32_MIN; v.z2_m_s_q24 = INT32_MIN; v.z3_m_s2_q16 = INT32_MIN;
    v.s_m_s3_q8 = INT32_MIN; v.dhat_m_s2_q16 = INT32_MIN;
    mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    mehas_pack_state_s(&f, 1u, 0u, &v); mehas_unpack_state_s(&f, &o);
    CHECK(o.z1_m_q24 == -(1 << 24));
    CHECK(o.z2_m_s_q24 == -(1 << 26));
    CHECK(o.z3_m_s2_q16 == -(1 << 23));
    CHECK(o.s_m_s3_q8 == -(1 << 27));
    CHECK(o.dhat_m_s2_q16 == -(1 << 25));
    /* 2 m saturates at +1 m, -1.5 m at -1 m; 1 m exactly saturates to the top code */
    v.z1_m_q24 = 2 << 24; mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    CHECK(o.z1_m_q24 == (1 << 24) - 32);
    v.z1_m_q24 = -(3 << 23); mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    CHECK(o.z1_m_q24 == -(1 << 24));
    v.z1_m_q24 = -(1 << 24); mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    CHECK(o.z1_m_q24 == -(1 << 24));
    /* rounding to nearest, ties up; negative values */
    v.z1_m_q24 = 16; mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    CHECK(o.z1_m_q24 == 32);
    v.z1_m_q24 = 15; mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    CHECK(o.z1_m_q24 == 0);
    v.z1_m_q24 = -16; mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    CHECK(o.z1_m_q24 == 0);
    v.z1_m_q24 = -17; mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    CHECK(o.z1_m_q24 == -32);
    v.z1_m_q24 = -123456 * 32; mehas_pack_state(&f, 1u, 0u, &v); mehas_unpack_state(&f, &o);
    CHECK(o.z1_m_q24 == -123456 * 32);

    s.x1_m_q24 = INT32_MAX; s.x2_m_s_q24 = INT32_MIN; s.x3_N_q11 = INT32_MIN;
    mehas_pack_sens_a(&f, 1u, 0u, &s); mehas_unpack_sens_a(&f, &so);
    mehas_pack_sens_b(&f, 1u, 0u, &s); mehas_unpack_sens_b(&f, &so);
    CHECK(so.x1_m_q24 == ((1 << 25) - 1) * 4);  /* 8 m - 2^-22 */
    CHECK(so.x2_m_s_q24 == -(1 << 27));         /* -8 m/s */
    CHECK(so.x3_N_q11 == INT32_MIN);            /* x3 is int32 as is */
    s.x3_N_q11 = INT32_MAX;
    mehas_pack_sens_b(&f, 1u, 0u, &s); mehas_unpack_sens_b(&f, &so);
    CHECK(so.x3_N_q11 == INT32_MAX);

    /* sweep the whole int32 range: outputs never decrease */
    for (x = INT32_MIN; x <= INT32_MAX; x += 65521) {
        int32_t xv = (int32_t)x;
        v.z1_m_q24 = v.z2_m_s_q24 = v.z3_m_s2_q16 = v.s_m_s3_q8 = v.dhat_m_s2_q16 = xv;
        s.x1_m_q24 = xv;
        mehas_pack_state(&f, 2u, 1u, &v); mehas_unpack_state(&f, &o);
        mehas_pack_state_s(&f, 2u, 1u, &v); mehas_unpack_state_s(&f, &o);
        mehas_pack_sens_a(&f, 2u, 1u, &s); mehas_unpack_sens_a(&f, &so);
        if (o.z1_m_q24 < prev_z1 || o.z2_m_s_q24 < prev_z2 || o.z3_m_s2_q16 < prev_z3 ||
            o.s_m_s3_q8 < prev_s || o.dhat_m_s2_q16 < prev_d || so.x1_m_q24 < prev_x) {
            mono = 0;
        }
        if ((x >= 0) != (o.z1_m_q24 >= 0 || x > -8)) {
            mono = 0; /* sign kept (values in [-8, 0) round to 0) */
        }
        prev_z1 = o.z1_m_q24; prev_z2 = o.z2_m_s_q24; prev_z3 = o.z3_m_s2_q16;
        prev_s = o.s_m_s3_q8; prev_d = o.dhat_m_s2_q16; prev_x = so.x1_m_q24;
    }
    CHECK_MSG(mono, "saturating conversions are monotonic over int32");
}

static void test_sensors(void)
{
    unsigned it;
    for (it = 0; it < 3000u; it++) {
        mehas_sensors_t s, o;
        mehas_frame_t f;
        uint8_t node = (uint8_t)(rnd() % 128u), c = (uint8_t)(rnd() % 15u);
        uint64_t w;
        s.x1_m_q24 = pick(it, 2u, 26u);
        s.x2_m_s_q24 = pick((it + 4u) % 3000u, 2u, 26u);
        s.x3_N_q11 = pick((it + 9u) % 3000u, 1u, 32u);
        mehas_pack_sens_a(&f, node, c, &s);
        check_header(&f, MEHAS_FN_IO_SENS_A, node, c, span(12u, 26u) | span(38u, 26u), "IO_SENS_A");
        w = frame_word(&f);
        CHECK(field_s(w, 12u, 26u) == ref_wire(s.x1_m_q24, 2u, 26u));
        CHECK(field_s(w, 38u, 26u) == ref_wire(s.x2_m_s_q24, 2u, 26u));
        o.x1_m_q24 = o.x2_m_s_q24 = o.x3_N_q11 = 12345;
        mehas_unpack_sens_a(&f, &o);
        CHECK(o.x1_m_q24 == ref_core(s.x1_m_q24, 2u, 26u));
        CHECK(o.x2_m_s_q24 == ref_core(s.x2_m_s_q24, 2u, 26u));
        CHECK(o.x3_N_q11 == 12345); /* untouched */

        mehas_pack_sens_b(&f, node, c, &s);
        check_header(&f, MEHAS_FN_IO_SENS_B, node, c, span(12u, 32u), "IO_SENS_B");
        w = frame_word(&f);
        CHECK(field_s(w, 12u, 32u) == s.x3_N_q11);
        mehas_unpack_sens_b(&f, &o);
        CHECK(o.x3_N_q11 == s.x3_N_q11);
        CHECK(o.x1_m_q24 == ref_core(s.x1_m_q24, 2u, 26u)); /* untouched */
    }
}

static void test_valve(void)
{
    unsigned it;
    for (it = 0; it < 2000u; it++) {
        mehas_valve_wire_t v, o, qv;
        mehas_frame_t f;
        uint8_t node = (uint8_t)(rnd() % 128u), c = (uint8_t)(rnd() % 15u);
        uint64_t w;
        v.u_V_q24 = pick(it, 1u, 32u);
        v.dhat_m_s2_q16 = pick(it + 7u, 1u, 32u);
        v.limit_flags = rnd_u8();
        mehas_pack_valve(&f, node, c, &v);
        check_header(&f, MEHAS_FN_IO_VALVE, node, c, span(12u, 32u) | span(44u, 16u) | span(60u, 4u), "IO_VALVE");
        w = frame_word(&f);
        CHECK(field_s(w, 12u, 32u) == v.u_V_q24);
        CHECK(field_s(w, 44u, 16u) == ref_wire(v.dhat_m_s2_q16, 6u, 16u));
        CHECK(field_u(w, 60u, 4u) == (uint32_t)(v.limit_flags & 0x0Fu));
        mehas_unpack_valve(&f, &o);
        CHECK(o.u_V_q24 == v.u_V_q24);
        CHECK(o.dhat_m_s2_q16 == ref_core(v.dhat_m_s2_q16, 6u, 16u));
        CHECK(o.limit_flags == (v.limit_flags & 0x0Fu));
        qv = v;
        mehas_valve_quantize(&qv);
        CHECK(qv.u_V_q24 == o.u_V_q24 && qv.dhat_m_s2_q16 == o.dhat_m_s2_q16);
    }
}

static void test_status(void)
{
    unsigned it;
    for (it = 0; it < 2000u; it++) {
        mehas_status_wire_t v, o;
        mehas_frame_t f;
        uint8_t node = (uint8_t)(1u + rnd() % 127u), c = (uint8_t)(rnd() % 15u);
        uint64_t w;
        uint64_t used = span(12u, 3u) | span(15u, 1u) | span(16u, 8u) | span(24u, 1u) | span(25u, 5u) |
                        span(30u, 5u) | span(35u, 8u) | span(43u, 8u) | span(51u, 8u) | span(59u, 5u);
        v.state = (it < 256u) ? (uint8_t)it : rnd_u8();
        v.fault = rnd_u8();
        v.numeric_fixed = (it % 3u == 0u) ? rnd_u8() : (uint8_t)(rnd() & 1u);
        v.n_active = (it % 2u == 0u) ? rnd_u8() : (uint8_t)(rnd() % 32u);
        v.n_stale = (it % 2u == 1u) ? rnd_u8() : (uint8_t)(rnd() % 32u);
        v.crc_errors = rnd_u8();
        v.counter_errors = rnd_u8();
        v.other_drops = rnd_u8();
        v.run_id_lsb = rnd_u8();
        v.nv_fallback = (it % 3u == 1u) ? rnd_u8() : (uint8_t)(rnd() & 1u);
        mehas_pack_status(&f, node, c, &v);
        check_header(&f, MEHAS_FN_STATUS, node, c, used, "STATUS");
        w = frame_word(&f);
        CHECK(field_u(w, 12u, 3u) == sat_u(v.state, 3u));
        CHECK(field_u(w, 15u, 1u) == sat_u(v.nv_fallback, 1u));
        CHECK(field_u(w, 16u, 8u) == v.fault);
        CHECK(field_u(w, 24u, 1u) == sat_u(v.numeric_fixed, 1u));
        CHECK(field_u(w, 25u, 5u) == sat_u(v.n_active, 5u));
        CHECK(field_u(w, 30u, 5u) == sat_u(v.n_stale, 5u));
        CHECK(field_u(w, 35u, 8u) == v.crc_errors);
        CHECK(field_u(w, 43u, 8u) == v.counter_errors);
        CHECK(field_u(w, 51u, 8u) == v.other_drops);
        CHECK(field_u(w, 59u, 5u) == (v.run_id_lsb & 0x1Fu)); /* low 5 bits, by definition */
        mehas_unpack_status(&f, &o);
        CHECK(o.state == sat_u(v.state, 3u));
        CHECK(o.nv_fallback == sat_u(v.nv_fallback, 1u));
        CHECK(o.fault == v.fault);
        CHECK(o.numeric_fixed == sat_u(v.numeric_fixed, 1u));
        CHECK(o.n_active == sat_u(v.n_active, 5u));
        CHECK(o.n_stale == sat_u(v.n_stale, 5u));
        CHECK(o.crc_errors == v.crc_errors);
        CHECK(o.counter_errors == v.counter_errors);
        CHECK(o.other_drops == v.other_drops);
        CHECK(o.run_id_lsb == (v.run_id_lsb & 0x1Fu));
    }
}

static void test_supervisor_frames(void)
{
    unsigned it;
    for (it = 0; it < 2000u; it++) {
        mehas_frame_t f;
        uint8_t c = (uint8_t)(rnd() % 15u), target = (uint8_t)(rnd() % 128u);
        uint64_t w;
        mehas_sup_hb_wire_t h, ho;
        mehas_run_cmd_wire_t r, ro;
        uint8_t reason = rnd_u8();

        h.run_id = (uint16_t)(rnd() & 0xFFFFu);
        h.sup_state = (it < 256u) ? (uint8_t)it : rnd_u8();
        h.session_id = (uint16_t)(rnd() & 0xFFFFu);
        mehas_pack_sup_heartbeat(&f, c, &h);
        check_header(&f, MEHAS_FN_STATUS, 0u, c, span(12u, 16u) | span(28u, 4u) | span(32u, 16u), "SUP_HEARTBEAT");
        CHECK(f.id == MEHAS_ID_SUP_HEARTBEAT && f.id == 0x700u);
        w = frame_word(&f);
        CHECK(field_u(w, 12u, 16u) == h.run_id);
        CHECK(field_u(w, 28u, 4u) == sat_u(h.sup_state, 4u));
        CHECK(field_u(w, 32u, 16u) == h.session_id);
        mehas_unpack_sup_heartbeat(&f, &ho);
        CHECK(ho.run_id == h.run_id && ho.sup_state == sat_u(h.sup_state, 4u) && ho.session_id == h.session_id);

        r.cmd = (it < 256u) ? (uint8_t)it : rnd_u8();
        r.run_id = (uint16_t)(rnd() & 0xFFFFu);
        r.t0_tick = (it == 1u) ? UINT32_MAX : rnd();
        mehas_pack_run_cmd(&f, target, c, &r);
        check_header(&f, MEHAS_FN_RUN_CMD, target, c, span(12u, 4u) | span(16u, 16u) | span(32u, 32u), "RUN_CMD");
        w = frame_word(&f);
        CHECK(field_u(w, 12u, 4u) == sat_u(r.cmd, 4u));
        CHECK(field_u(w, 16u, 16u) == r.run_id);
        CHECK(field_u(w, 32u, 32u) == r.t0_tick);
        mehas_unpack_run_cmd(&f, &ro);
        CHECK(ro.cmd == sat_u(r.cmd, 4u) && ro.run_id == r.run_id && ro.t0_tick == r.t0_tick);

        mehas_pack_estop(&f, c, reason);
        check_header(&f, MEHAS_FN_ESTOP, 0u, c, span(12u, 8u), "ESTOP");
        CHECK(f.id == MEHAS_ID_ESTOP && f.id == 0u);
        w = frame_word(&f);
        CHECK(field_u(w, 12u, 8u) == reason);
        CHECK(mehas_unpack_estop(&f) == reason);
    }
    {   /* target 0 = all */
        mehas_frame_t f;
        mehas_run_cmd_wire_t r = {MEHAS_CMD_START, 7u, 1000u};
        mehas_pack_run_cmd(&f, 0u, 0u, &r);
        CHECK(f.id == 0x080u);
    }
}

static void test_param(void)
{
    unsigned it;
    for (it = 0; it < 2000u; it++) {
        mehas_frame_t f;
        uint8_t node = (uint8_t)(rnd() % 128u), c = (uint8_t)(rnd() % 15u);
        uint64_t w, used = span(12u, 4u) | span(16u, 8u) | span(24u, 8u) | span(32u, 32u);
        mehas_param_req_wire_t q, qo;
        mehas_param_rsp_wire_t r, ro;
        q.op = (it < 256u) ? (uint8_t)it : rnd_u8();
        q.param_id = rnd_u8();
        q.param_index = rnd_u8();
        q.value_f32 = (it == 0u) ? 0xFFFFFFFFu : (it == 1u) ? 0x7FC00000u : rnd();
        mehas_pack_param_req(&f, node, c, &q);
        check_header(&f, MEHAS_FN_PARAM_REQ, node, c, used, "PARAM_REQ");
        w = frame_word(&f);
        CHECK(field_u(w, 12u, 4u) == sat_u(q.op, 4u));
        CHECK(field_u(w, 16u, 8u) == q.param_id);
        CHECK(field_u(w, 24u, 8u) == q.param_index);
        CHECK(field_u(w, 32u, 32u) == q.value_f32);
        mehas_unpack_param_req(&f, &qo);
        CHECK(qo.op == sat_u(q.op, 4u) && qo.param_id == q.param_id &&
              qo.param_index == q.param_index && qo.value_f32 == q.value_f32);

        r.op = (it < 256u) ? (uint8_t)it : rnd_u8();
        r.status = (it < 256u) ? (int8_t)((int)it - 128) : (int8_t)((int)(rnd() % 256u) - 128);
        r.param_id = rnd_u8();
        r.value_f32 = rnd();
        mehas_pack_param_rsp(&f, node, c, &r);
        check_header(&f, MEHAS_FN_PARAM_RSP, node, c, used, "PARAM_RSP");
        w = frame_word(&f);
        CHECK(field_u(w, 12u, 4u) == sat_u(r.op, 4u));
        CHECK(field_s(w, 16u, 8u) == r.status);
        CHECK(field_u(w, 24u, 8u) == r.param_id);
        CHECK(field_u(w, 32u, 32u) == r.value_f32);
        mehas_unpack_param_rsp(&f, &ro);
        CHECK(ro.op == sat_u(r.op, 4u) && ro.status == r.status && ro.param_id == r.param_id &&
              ro.value_f32 == r.value_f32);
    }
    {   /* every mehas_err_t survives as status */
        mehas_frame_t f;
        mehas_param_rsp_wire_t r = {MEHAS_OP_WRITE, (int8_t)MEHAS_ERR_UNKNOWN_NODE, 5u, 0x3F800000u}, ro;
        mehas_pack_param_rsp(&f, 3u, 4u, &r);
        mehas_unpack_param_rsp(&f, &ro);
        CHECK(ro.status == MEHAS_ERR_UNKNOWN_NODE && f.id == 0x583u);
    }
}

/* ---- end-to-end checks ---------------------------------------------------------------------- */
/* One frame of every kind, with random payloads. */
static unsigned make_frames(mehas_frame_t *fr, uint8_t node, uint8_t c)
{
    mehas_state_wire_t sw;
    mehas_sensors_t s;
    mehas_valve_wire_t v;
    mehas_status_wire_t st = {3u, 0u, 1u, 4u, 1u, 2u, 3u, 4u, 5u, 1u};
    mehas_sup_hb_wire_t h = {0xBEEFu, 1u, 0x5A5Au};
    mehas_run_cmd_wire_t r = {MEHAS_CMD_START, 0x1234u, 0u};
    mehas_param_req_wire_t q = {MEHAS_OP_WRITE, 5u, 0u, 0u};
    mehas_param_rsp_wire_t p = {MEHAS_OP_READ, 0, 5u, 0u};
    unsigned n = 0;
    sw.z1_m_q24 = rnd_i32(); sw.z2_m_s_q24 = rnd_i32(); sw.z3_m_s2_q16 = rnd_i32();
    sw.s_m_s3_q8 = rnd_i32(); sw.dhat_m_s2_q16 = rnd_i32(); sw.limit_flags = rnd_u8();
    s.x1_m_q24 = rnd_i32(); s.x2_m_s_q24 = rnd_i32(); s.x3_N_q11 = rnd_i32();
    v.u_V_q24 = rnd_i32(); v.dhat_m_s2_q16 = rnd_i32(); v.limit_flags = rnd_u8();
    r.t0_tick = rnd(); q.value_f32 = rnd(); p.value_f32 = rnd();
    mehas_pack_state(&fr[n++], node, c, &sw);
    mehas_pack_state_s(&fr[n++], node, c, &sw);
    mehas_pack_sens_a(&fr[n++], node, c, &s);
    mehas_pack_sens_b(&fr[n++], node, c, &s);
    mehas_pack_valve(&fr[n++], node, c, &v);
    mehas_pack_status(&fr[n++], node, c, &st);
    mehas_pack_sup_heartbeat(&fr[n++], c, &h);
    mehas_pack_run_cmd(&fr[n++], node, c, &r);
    mehas_pack_estop(&fr[n++], c, rnd_u8());
    mehas_pack_param_req(&fr[n++], node, c, &q);
    mehas_pack_param_rsp(&fr[n++], node, c, &p);
    return n;
}

static void test_bit_flips(void)
{
    mehas_frame_t fr[16];
    unsigned n = make_frames(fr, 5u, 9u), i, b, b2;
    unsigned single_missed = 0, double_missed = 0, id_missed = 0, ok = 0;
    for (i = 0; i < n; i++) {
        mehas_rx_stats_t st;
        memset(&st, 0, sizeof st);
        ok += (mehas_e2e_check(&fr[i], NULL, &st) == MEHAS_RX_OK);
        for (b = 0; b < 64u; b++) {       /* every single-bit flip, CRC and counter bits too */
            mehas_frame_t g = fr[i];
            mehas_rx_track_t tr = {1u, 3u};
            memset(&st, 0, sizeof st);
            g.data[b / 8u] = (uint8_t)(g.data[b / 8u] ^ (1u << (b % 8u)));
            if (mehas_e2e_check(&g, &tr, &st) != MEHAS_RX_CRC || st.crc_errors != 1u ||
                st.accepted != 0u || tr.last_counter != 3u) {
                single_missed++;
            }
            for (b2 = b + 1u; b2 < 64u; b2++) {   /* every double-bit flip (0x11D is primitive) */
                mehas_frame_t g2 = g;
                g2.data[b2 / 8u] = (uint8_t)(g2.data[b2 / 8u] ^ (1u << (b2 % 8u)));
                if (mehas_e2e_check(&g2, NULL, NULL) != MEHAS_RX_CRC) {
                    double_missed++;
                }
            }
        }
        for (b = 0; b < 11u; b++) {       /* wrong addressing / masquerade: any ID bit */
            mehas_frame_t g = fr[i];
            g.id ^= 1u << b;
            if (mehas_e2e_check(&g, NULL, NULL) != MEHAS_RX_CRC) {
                id_missed++;
            }
        }
    }
    CHECK(ok == n);
    CHECK_MSG(single_missed == 0u, "%u single-bit flips not detected", single_missed);
    CHECK_MSG(double_missed == 0u, "%u double-bit flips not detected", double_missed);
    CHECK_MSG(id_missed == 0u, "%u ID bit flips not detected", id_missed);
}

static void set_counter_raw(mehas_frame_t *f, uint8_t c) /* any nibble, valid CRC */
{
    f->data[1] = (uint8_t)((f->data[1] & 0xF0u) | (c & 0x0Fu));
    f->data[0] = mehas_e2e_crc(f->id, f->data);
}

static void test_e2e_counter(void)
{
    mehas_frame_t f;
    mehas_rx_track_t tr;
    mehas_rx_stats_t st;
    mehas_state_wire_t v;
    unsigned i, dlc;
    memset(&v, 0, sizeof v);
    v.z1_m_q24 = 1 << 20;

    /* counter 15: dropped, counted, track unchanged */
    memset(&st, 0, sizeof st);
    tr.valid = 1u; tr.last_counter = 14u;
    mehas_pack_state(&f, 2u, 0u, &v);
    set_counter_raw(&f, 15u);
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_BAD_COUNTER);
    CHECK(st.bad_counter == 1u && st.accepted == 0u && st.crc_errors == 0u);
    CHECK(tr.valid == 1u && tr.last_counter == 14u);
    CHECK(mehas_e2e_check(&f, NULL, &st) == MEHAS_RX_BAD_COUNTER && st.bad_counter == 2u);
    /* order: a bad CRC is counted as CRC even with counter 15; bad DLC before CRC */
    f.data[0] ^= 1u;
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_CRC && st.crc_errors == 1u && st.bad_counter == 2u);
    f.dlc = 7u;
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_BAD_DLC && st.bad_dlc == 1u && st.crc_errors == 1u);

    /* protect never sends 15 */
    mehas_pack_state(&f, 2u, 15u, &v);
    CHECK(mehas_frame_counter(&f) == 0u);
    mehas_pack_state(&f, 2u, 29u, &v);
    CHECK(mehas_frame_counter(&f) == 14u);

    /* wrong DLC, any value but 8; a valid frame otherwise */
    memset(&st, 0, sizeof st);
    tr.valid = 0u; tr.last_counter = 0u;
    mehas_pack_state(&f, 2u, 4u, &v);
    for (dlc = 0; dlc < 256u; dlc++) {
        mehas_frame_t g = f;
        g.dlc = (uint8_t)dlc;
        if (dlc == 8u) continue;
        CHECK(mehas_e2e_check(&g, &tr, &st) == MEHAS_RX_BAD_DLC);
    }
    CHECK(st.bad_dlc == 255u && st.accepted == 0u && tr.valid == 0u);
    CHECK(mehas_e2e_check(NULL, &tr, &st) == MEHAS_RX_BAD_DLC && st.bad_dlc == 256u);

    /* first frame accepted whatever its counter; repetition; wrap 14 -> 0; loss */
    memset(&st, 0, sizeof st);
    tr.valid = 0u; tr.last_counter = 0u;
    mehas_pack_state(&f, 2u, 13u, &v);
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK && tr.valid == 1u && tr.last_counter == 13u);
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_REPEATED && st.repeated == 1u);
    CHECK(tr.last_counter == 13u && st.accepted == 1u && st.lost == 0u);
    mehas_pack_state(&f, 2u, 14u, &v);
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK && st.lost == 0u);
    mehas_pack_state(&f, 2u, 0u, &v);                        /* wrap 14 -> 0: no loss */
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK && st.lost == 0u && tr.last_counter == 0u);
    mehas_pack_state(&f, 2u, 3u, &v);                        /* 0 -> 3: 2 lost */
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK && st.lost == 2u);
    mehas_pack_state(&f, 2u, 12u, &v);                       /* 3 -> 12: 8 lost */
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK && st.lost == 10u);
    mehas_pack_state(&f, 2u, 1u, &v);                        /* 12 -> 1 over the wrap: 3 lost */
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK && st.lost == 13u);
    mehas_pack_state(&f, 2u, 0u, &v);                        /* 1 -> 0: a jump of 14, 13 lost */
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK && st.lost == 26u);
    CHECK(st.accepted == 7u && st.repeated == 1u);

    /* a long in-order stream over many wraps: nothing lost, nothing repeated */
    {
        uint8_t c = 0u;
        memset(&st, 0, sizeof st);
        tr.valid = 0u;
        for (i = 0; i < 1000u; i++) {
            mehas_pack_state(&f, 7u, mehas_counter_next(&c), &v);
            CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK);
        }
        CHECK(st.accepted == 1000u && st.lost == 0u && st.repeated == 0u);
    }
    /* random drops (gaps < 15) are counted exactly, duplicates are dropped */
    {
        uint8_t c = 0u;
        uint32_t sent = 0, dropped = 0, dup = 0, run = 0;
        memset(&st, 0, sizeof st);
        tr.valid = 0u;
        for (i = 0; i < 5000u; i++) {
            uint32_t r = rnd() % 10u;
            mehas_pack_state(&f, 7u, mehas_counter_next(&c), &v);
            sent++;
            if (i > 0u && r < 3u && run < 13u) {   /* lose it */
                dropped++;
                run++;
                continue;
            }
            run = 0;
            CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK);
            if (r == 9u) {
                dup++;
                CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_REPEATED);
            }
        }
        /* one more accepted frame reveals a gap left at the very end */
        mehas_pack_state(&f, 7u, mehas_counter_next(&c), &v);
        sent++;
        CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK);
        CHECK_MSG(st.lost == dropped, "lost %u, dropped %u", (unsigned)st.lost, (unsigned)dropped);
        CHECK(st.accepted == sent - dropped && st.repeated == dup);
    }
    /* track NULL: no repetition check */
    memset(&st, 0, sizeof st);
    mehas_pack_state(&f, 2u, 5u, &v);
    CHECK(mehas_e2e_check(&f, NULL, &st) == MEHAS_RX_OK && mehas_e2e_check(&f, NULL, &st) == MEHAS_RX_OK);
    CHECK(st.accepted == 2u && st.repeated == 0u);
    /* stats NULL */
    tr.valid = 0u;
    CHECK(mehas_e2e_check(&f, &tr, NULL) == MEHAS_RX_OK && mehas_e2e_check(&f, &tr, NULL) == MEHAS_RX_REPEATED);
}

static void test_e2e_saturation(void)
{
    mehas_frame_t f, g;
    mehas_rx_track_t tr = {1u, 0u};
    mehas_rx_stats_t st;
    mehas_state_wire_t v;
    memset(&v, 0, sizeof v);
    memset(&st, 0xFF, sizeof st); /* every count at UINT32_MAX */
    mehas_pack_state(&f, 1u, 0u, &v);
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_REPEATED);
    mehas_pack_state(&f, 1u, 10u, &v);
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK);
    g = f; g.dlc = 0u;
    CHECK(mehas_e2e_check(&g, &tr, &st) == MEHAS_RX_BAD_DLC);
    g = f; g.data[3] ^= 0x10u;
    CHECK(mehas_e2e_check(&g, &tr, &st) == MEHAS_RX_CRC);
    g = f; set_counter_raw(&g, 15u);
    CHECK(mehas_e2e_check(&g, &tr, &st) == MEHAS_RX_BAD_COUNTER);
    CHECK(st.accepted == UINT32_MAX && st.bad_dlc == UINT32_MAX && st.crc_errors == UINT32_MAX &&
          st.bad_counter == UINT32_MAX && st.repeated == UINT32_MAX && st.lost == UINT32_MAX &&
          st.unknown_id == UINT32_MAX);
    /* lost saturates on a partial add too */
    memset(&st, 0, sizeof st);
    st.lost = UINT32_MAX - 2u;
    tr.valid = 1u; tr.last_counter = 0u;
    mehas_pack_state(&f, 1u, 6u, &v);                  /* 5 lost */
    CHECK(mehas_e2e_check(&f, &tr, &st) == MEHAS_RX_OK && st.lost == UINT32_MAX);
    CHECK(st.unknown_id == 0u); /* counted by callers */
}

/* ---- broadcast period recovery -------------------------------------------------------------- */
static void test_state_tick(void)
{
    static const uint32_t divs[] = {1u, 2u, 3u, 4u, 5u, 7u, 10u, 14u, 15u, 16u, 30u, 100u, 999u,
                                    1000u, 4096u, 65535u, 1000003u, 0x7FFFFFFFu, 0xFFFFFFFEu, UINT32_MAX};
    unsigned di, ti, a, bad = 0, wrap_bad = 0, count = 0;
    for (di = 0; di < sizeof divs / sizeof divs[0]; di++) {
        uint32_t div = divs[di];
        uint32_t top = UINT32_MAX / div; /* largest b_now */
        for (ti = 0; ti < 120u; ti++) {
            uint32_t b_now, phase, tick_now;
            if (ti < 20u) b_now = ti;                        /* near 0 */
            else if (ti < 40u) b_now = top - (ti - 20u) * (top >= 20u ? 1u : 0u); /* near top */
            else b_now = (top == 0u) ? 0u : rnd() % (top + (top < UINT32_MAX ? 1u : 0u));
            if (b_now > top) b_now = top;
            phase = (ti % 3u == 0u) ? 0u : (ti % 3u == 1u) ? div - 1u : rnd() % div;
            if ((uint64_t)b_now * div + phase > UINT32_MAX) {
                phase = UINT32_MAX - b_now * div;
            }
            tick_now = b_now * div + phase;
            for (a = 0; a < 15u; a++) {                      /* frame age 0..14 periods */
                uint32_t got, want;
                uint8_t counter;
                count++;
                if (a <= b_now) {
                    uint32_t b = b_now - a;
                    counter = (uint8_t)(b % 15u);
                    want = b * div;
                    got = mehas_state_tick(counter, tick_now, div);
                    if (got != want) {
                        if (bad++ < 5u) fprintf(stderr, "state_tick(%u, %lu, %lu) = %lu, want %lu\n",
                                                counter, (unsigned long)tick_now, (unsigned long)div,
                                                (unsigned long)got, (unsigned long)want);
                    }
                } else {
                    /* before period 0: modulo 2^32, the age in ticks still comes out right */
                    counter = (uint8_t)((b_now + 15u - a) % 15u);
                    got = mehas_state_tick(counter, tick_now, div);
                    want = (uint32_t)(b_now - a) * div;  /* wraps */
                    if (got != want || (uint32_t)(tick_now - got) != phase + a * div) {
                        wrap_bad++;
                    }
                }
            }
        }
    }
    CHECK_MSG(bad == 0u, "%u of %u recoveries wrong", bad, count);
    CHECK_MSG(wrap_bad == 0u, "%u wrapped recoveries wrong", wrap_bad);

    /* exhaustive small range: every tick, divider 1..20, every counter value */
    bad = 0;
    {
        uint32_t div, t, c;
        for (div = 1u; div <= 20u; div++) {
            for (t = 0; t < 4000u; t++) {
                uint32_t b_now = t / div;
                for (c = 0; c < 15u; c++) {
                    uint32_t got = mehas_state_tick((uint8_t)c, t, div);
                    uint32_t age = (uint32_t)(t - got);
                    /* a multiple of div, sample period carries counter c, age in [0, 15 div) */
                    if (got % div != 0u || (got / div) % 15u != c ||
                        age >= 15u * div) {
                        if (b_now >= 14u) bad++;
                    }
                }
            }
        }
    }
    CHECK_MSG(bad == 0u, "%u exhaustive recoveries wrong", bad);
    /* the sender side: broadcast ticks are multiples of the divider, counter = b mod 15 */
    {
        uint32_t div = 10u, t;
        bad = 0;
        for (t = 0; t < 100000u; t += div) {
            uint8_t c = (uint8_t)((t / div) % 15u);
            uint32_t k;
            for (k = 0; k < 14u * div; k += 7u) {
                if (mehas_state_tick(c, t + k, div) != t) bad++;
            }
        }
        CHECK(bad == 0u);
    }
    CHECK(mehas_state_tick(3u, 1000u, 0u) == mehas_state_tick(3u, 1000u, 1u)); /* 0 taken as 1 */
    CHECK(mehas_state_tick(0u, UINT32_MAX, 1u) == UINT32_MAX - (UINT32_MAX % 15u));
}

/* ---- quantize == pack + unpack -------------------------------------------------------------- */
static void test_quantize(void)
{
    unsigned it;
    for (it = 0; it < 5000u; it++) {
        mehas_state_msg_t m, q;
        mehas_state_wire_t w, o;
        mehas_sensors_t s, sq, so;
        mehas_frame_t f;
        m.tick = rnd();
        m.node_id = (uint8_t)(rnd() % 128u);
        m.z1_m_q24 = pick(it, 5u, 20u);
        m.z2_m_s_q24 = pick((it + 1u) % 5000u, 11u, 16u);
        m.z3_m_s2_q16 = pick((it + 2u) % 5000u, 8u, 16u);
        m.s_m_s3_q8 = pick((it + 3u) % 5000u, 4u, 24u);
        q = m;
        mehas_state_msg_quantize(&q);
        memset(&w, 0, sizeof w);
        w.z1_m_q24 = m.z1_m_q24;
        w.z2_m_s_q24 = m.z2_m_s_q24;
        w.z3_m_s2_q16 = m.z3_m_s2_q16;
        w.s_m_s3_q8 = m.s_m_s3_q8;
        memset(&o, 0, sizeof o);
        mehas_pack_state(&f, m.node_id, 0u, &w);
        mehas_unpack_state(&f, &o);
        mehas_pack_state_s(&f, m.node_id, 0u, &w);
        mehas_unpack_state_s(&f, &o);
        CHECK(q.z1_m_q24 == o.z1_m_q24 && q.z2_m_s_q24 == o.z2_m_s_q24 &&
              q.z3_m_s2_q16 == o.z3_m_s2_q16 && q.s_m_s3_q8 == o.s_m_s3_q8);
        CHECK(q.tick == m.tick && q.node_id == m.node_id);
        /* idempotent */
        m = q;
        mehas_state_msg_quantize(&q);
        CHECK(memcmp(&m, &q, sizeof m) == 0);

        s.x1_m_q24 = pick(it, 2u, 26u);
        s.x2_m_s_q24 = pick((it + 5u) % 5000u, 2u, 26u);
        s.x3_N_q11 = rnd_i32();
        sq = s;
        mehas_sensors_quantize(&sq);
        mehas_pack_sens_a(&f, 1u, 0u, &s);
        mehas_unpack_sens_a(&f, &so);
        mehas_pack_sens_b(&f, 1u, 0u, &s);
        mehas_unpack_sens_b(&f, &so);
        CHECK(sq.x1_m_q24 == so.x1_m_q24 && sq.x2_m_s_q24 == so.x2_m_s_q24 && sq.x3_N_q11 == so.x3_N_q11);
        CHECK(sq.x3_N_q11 == s.x3_N_q11);
    }
}

static void test_counter_next(void)
{
    uint8_t c = 0u;
    unsigned i, ok = 1;
    for (i = 0; i < 100u; i++) {
        uint8_t v = mehas_counter_next(&c);
        if (v != i % 15u || c != (i + 1u) % 15u) ok = 0;
    }
    CHECK(ok);
    c = 14u;
    CHECK(mehas_counter_next(&c) == 14u && c == 0u);
}

static void test_ids(void)
{
    CHECK(MEHAS_CAN_ID(MEHAS_FN_STATE, 3u) == 0x103u);
    CHECK(MEHAS_CAN_ID(MEHAS_FN_STATE_S, 3u) == 0x183u);
    CHECK(MEHAS_CAN_ID(MEHAS_FN_IO_SENS_A, 127u) == 0x27Fu);
    CHECK(MEHAS_CAN_ID(MEHAS_FN_IO_SENS_B, 1u) == 0x281u);
    CHECK(MEHAS_CAN_ID(MEHAS_FN_IO_VALVE, 1u) == 0x301u);
    CHECK(MEHAS_CAN_ID(MEHAS_FN_PARAM_RSP, 1u) == 0x581u);
    CHECK(MEHAS_CAN_ID(MEHAS_FN_PARAM_REQ, 1u) == 0x601u);
    CHECK(MEHAS_CAN_ID(MEHAS_FN_STATUS, 8u) == 0x708u);
    CHECK(MEHAS_CAN_FN(0x708u) == MEHAS_FN_STATUS && MEHAS_CAN_NODE(0x708u) == 8u);
    CHECK(MEHAS_ID_ESTOP == 0u && MEHAS_ID_SUP_HEARTBEAT == 0x700u);
}

/* The codec's table CRC-8 equals the bitwise definition (poly 0x1D, init and xorout 0xFF). */
static uint8_t crc8_bitwise(const uint8_t *p, uint32_t n)
{
    uint32_t c = 0xFFu, i, k;
    for (i = 0; i < n; i++) {
        c ^= p[i];
        for (k = 0; k < 8u; k++) c = (c & 0x80u) ? ((c << 1) ^ 0x1Du) & 0xFFu : (c << 1) & 0xFFu;
    }
    return (uint8_t)(c ^ 0xFFu);
}

static void test_crc_table(void)
{
    uint8_t b[64];
    uint32_t seed = 12345u, n, i;
    int t;
    for (i = 0; i < 256u; i++) {
        b[0] = (uint8_t)i;
        CHECK(mehas_crc8_j1850(b, 1u) == crc8_bitwise(b, 1u));
    }
    for (t = 0; t < 20000; t++) {
        seed = seed * 1103515245u + 12345u;
        n = 1u + (seed >> 16) % 64u;
        for (i = 0; i < n; i++) {
            seed = seed * 1103515245u + 12345u;
            b[i] = (uint8_t)(seed >> 16);
        }
        CHECK(mehas_crc8_j1850(b, n) == crc8_bitwise(b, n));
    }
    /* the STATE id prefix table, and the word form of the E2E CRC for every 11-bit id */
    for (i = 0; i < 128u; i++) {
        const uint32_t id = MEHAS_CAN_ID(MEHAS_FN_STATE, i);
        b[0] = (uint8_t)(id & 0xFFu);
        b[1] = (uint8_t)(id >> 8);
        CHECK((uint32_t)mehas_crc8_state_id[i] == (0xFFu & ~(uint32_t)crc8_bitwise(b, 2u))); /* the state: no xorout */
    }
    for (i = 0; i < 2048u; i++) {
        uint8_t d[8];
        uint32_t k, bad = 0u;
        for (t = 0; t < 16; t++) {
            for (k = 0; k < 8u; k++) {
                seed = seed * 1103515245u + 12345u;
                d[k] = (uint8_t)(seed >> 16);
            }
            /* against the CRC-8 of [id lo, id hi, data[1..7]] byte by byte (mehas_e2e_crc is the
             * word form itself) */
            b[0] = (uint8_t)(i & 0xFFu);
            b[1] = (uint8_t)(i >> 8);
            memcpy(&b[2], &d[1], 7u);
            bad += mehas_e2e_crc_w_(i, mehas_le32_(&d[0]), mehas_le32_(&d[4])) != mehas_crc8_j1850(b, 9u);
        }
        CHECK_MSG(bad == 0u, "mehas_e2e_crc_w_ differs from the CRC-8 of id and payload for id 0x%03x", (unsigned)i);
    }
}

/* mehas_rx_state / mehas_rx_state_s (the node's receive path in one call) against the two calls
 * they replace, mehas_e2e_check then the unpack, on the same stream of frames: valid, corrupted,
 * repeated, skipped counters and wrong lengths. The result, the tracker, every statistic and the
 * values must agree, and the output stays untouched when the check fails. */
static void test_rx_state(void)
{
    mehas_rx_track_t tr_ref = {0u, 0u}, tr_rx = {0u, 0u}, tr_w = {0u, 0u}, ts_ref = {0u, 0u}, ts_rx = {0u, 0u};
    mehas_rx_stats_t st_ref, st_rx, st_w, ss_ref, ss_rx;
    unsigned it, agree = 0, accepted = 0, refused = 0, agree_w = 0, n_w = 0;
    uint8_t c = 0u;
    memset(&st_ref, 0, sizeof st_ref);
    memset(&st_rx, 0, sizeof st_rx);
    memset(&st_w, 0, sizeof st_w);
    memset(&ss_ref, 0, sizeof ss_ref);
    memset(&ss_rx, 0, sizeof ss_rx);
    for (it = 0; it < 20000u; it++) {
        mehas_state_wire_t v, o, w;
        mehas_state_msg_t m;
        mehas_frame_t f;
        const uint32_t what = rnd() % 8u;
        int r_ref, r_rx, s_frame = (int)(rnd() % 2u);
        memset(&v, 0, sizeof v);
        v.z1_m_q24 = rnd_i32();
        v.z2_m_s_q24 = rnd_i32();
        v.z3_m_s2_q16 = rnd_i32();
        v.s_m_s3_q8 = rnd_i32();
        v.dhat_m_s2_q16 = rnd_i32();
        v.limit_flags = rnd_u8();
        c = (what == 1u) ? c : (uint8_t)((c + ((what == 2u) ? 1u + rnd() % 3u : 1u)) % 15u); /* 1: repeat */
        if (s_frame) {
            mehas_pack_state_s(&f, 7u, c, &v);
        } else {
            mehas_pack_state(&f, 7u, c, &v);
        }
        if (what == 3u) {
            f.data[rnd() % 8u] ^= (uint8_t)(1u << (rnd() % 8u)); /* a flipped bit */
        } else if (what == 4u) {
            f.dlc = (uint8_t)(rnd() % 8u);                       /* short */
        } else if (what == 5u) {
            f.data[1] = (uint8_t)((f.data[1] & 0xF0u) | 0x0Fu);  /* counter 15 */
            f.data[0] = mehas_e2e_crc(f.id, f.data);
        }
        memset(&o, 0x55, sizeof o);
        memset(&w, 0x55, sizeof w);
        memset(&m, 0x55, sizeof m);
        if (s_frame) {
            r_ref = mehas_e2e_check(&f, &ts_ref, &ss_ref);
            if (r_ref == MEHAS_RX_OK) {
                mehas_unpack_state_s(&f, &o);
            }
            r_rx = mehas_rx_state_s(&f, &ts_rx, &ss_rx, &w);
            agree += (r_ref == r_rx && memcmp(&o, &w, sizeof o) == 0 && memcmp(&ts_ref, &ts_rx, sizeof ts_ref) == 0 &&
                      memcmp(&ss_ref, &ss_rx, sizeof ss_ref) == 0);
        } else {
            mehas_state_msg_t m_ref;
            memset(&m_ref, 0x55, sizeof m_ref);
            r_ref = mehas_e2e_check(&f, &tr_ref, &st_ref);
            if (r_ref == MEHAS_RX_OK) {
                /* the fields decoded bit by bit (test_state's layout), not by the codec's unpack:
                 * mehas_unpack_state is the word path itself */
                const uint64_t fw = frame_word(&f);
                m_ref.z1_m_q24 = (int32_t)(field_s(fw, 12u, 20u) * ((int64_t)1 << 5));
                m_ref.z2_m_s_q24 = (int32_t)(field_s(fw, 32u, 16u) * ((int64_t)1 << 11));
                m_ref.z3_m_s2_q16 = (int32_t)(field_s(fw, 48u, 16u) * ((int64_t)1 << 8));
            }
            r_rx = mehas_rx_state(&f, &tr_rx, &st_rx, &m);
            agree += (r_ref == r_rx && memcmp(&m_ref, &m, sizeof m) == 0 && memcmp(&tr_ref, &tr_rx, sizeof tr_ref) == 0 &&
                      memcmp(&st_ref, &st_rx, sizeof st_ref) == 0);
            {
                /* the node's path: the payload as two words, unpacked before the check */
                const uint32_t lo = mehas_le32_(&f.data[0]), hi = mehas_le32_(&f.data[4]);
                mehas_state_msg_t m_w;
                int r_w;
                memset(&m_w, 0x55, sizeof m_w);
                mehas_unpack_state_w_(lo, hi, &m_w);
                r_w = mehas_e2e_check_w_(&f, lo, hi, &tr_w, &st_w);
                agree_w += (r_w == r_ref && memcmp(&tr_ref, &tr_w, sizeof tr_ref) == 0 &&
                            memcmp(&st_ref, &st_w, sizeof st_ref) == 0 &&
                            (r_w != MEHAS_RX_OK || (m_w.z1_m_q24 == m_ref.z1_m_q24 && m_w.z2_m_s_q24 == m_ref.z2_m_s_q24 &&
                                                    m_w.z3_m_s2_q16 == m_ref.z3_m_s2_q16)));
                n_w++;
            }
        }
        accepted += (r_ref == MEHAS_RX_OK);
        refused += (r_ref != MEHAS_RX_OK);
    }
    CHECK_MSG(agree == 20000u, "mehas_rx_state(_s) and check + unpack disagree on %u of 20000 frames", 20000u - agree);
    CHECK_MSG(n_w > 5000u && agree_w == n_w, "the word path (mehas_e2e_check_w_, mehas_unpack_state_w_) disagrees on %u of %u STATE frames",
              n_w - agree_w, n_w);
    CHECK_MSG(accepted > 5000u && refused > 5000u, "the stream exercises both sides: %u accepted, %u refused",
              accepted, refused);
}

int main(void)
{
    test_crc();
    test_crc_table();
    test_ids();
    test_state();
    test_saturation();
    test_sensors();
    test_valve();
    test_status();
    test_supervisor_frames();
    test_param();
    test_bit_flips();
    test_rx_state();
    test_e2e_counter();
    test_e2e_saturation();
    test_state_tick();
    test_quantize();
    test_counter_next();
    return MTEST_SUMMARY("test_proto");
}
