/* test_bus_udp.c - tests of firmware/port/linux/mehas_bus*.c: bus spec parsing and formatting,
 * the python-can udp_multicast wire format (msgpack encoder/decoder, fuzzed), and two UDP buses
 * talking in one process. The bus part needs a private network namespace with multicast on
 * loopback: run it as  tools/netns-run.sh /tmp/test_bus_udp  */
#define _GNU_SOURCE

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "mehas_bus.h"
#include "mehas_bus_internal.h"
#include "mtest.h"

/* ---- helpers ------------------------------------------------------------------------------- */

static uint64_t now_us(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static uint32_t rng_state = 0x12345678u;
static uint32_t rnd(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static mehas_frame_t mk_frame(uint32_t id, uint8_t dlc, uint8_t seed)
{
    mehas_frame_t f;
    uint8_t i;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.dlc = dlc;
    for (i = 0; i < dlc; i++) f.data[i] = (uint8_t)(seed + 17u * i);
    return f;
}

static int frame_eq(const mehas_frame_t *a, const mehas_frame_t *b)
{
    return a->id == b->id && a->dlc == b->dlc && memcmp(a->data, b->data, a->dlc) == 0;
}

static size_t unhex(const char *h, uint8_t *out, size_t cap)
{
    size_t n = 0;
    while (h[0] && h[1] && n < cap) {
        unsigned v;
        if (sscanf(h, "%2x", &v) != 1) break;
        out[n++] = (uint8_t)v;
        h += 2;
    }
    return n;
}

/* decode from an exact-size heap copy so ASan catches any read past the end */
static int decode_copy(const uint8_t *buf, size_t len, mehas_udp_msg_t *m)
{
    uint8_t *p = malloc(len ? len : 1);
    int r;
    if (p == NULL) return -2;
    if (len) memcpy(p, buf, len);
    r = mehas_udp_decode(len ? p : NULL, len, m);
    free(p);
    return r;
}

/* ---- spec parsing ----------------------------------------------------------------------------- */

static void check_parse_ok(const char *spec, mehas_bus_kind_t fk, const char *fname, unsigned fport,
                           mehas_bus_kind_t ik, const char *iname, unsigned iport)
{
    mehas_bus_addr_t f, i, f2, i2;
    char err[160] = "", s1[100], s2[100];
    int r = mehas_bus_parse(spec, &f, &i, err, sizeof err);
    CHECK_MSG(r == 0, "parse '%s': %s", spec, err);
    if (r != 0) return;
    CHECK_MSG(f.kind == fk && strcmp(f.name, fname) == 0 && (fk != MEHAS_BUS_UDP || f.port == fport),
              "'%s' field: kind %d name %s port %u", spec, (int)f.kind, f.name, (unsigned)f.port);
    CHECK_MSG(i.kind == ik && strcmp(i.name, iname) == 0 && (ik != MEHAS_BUS_UDP || i.port == iport),
              "'%s' io: kind %d name %s port %u", spec, (int)i.kind, i.name, (unsigned)i.port);
    /* format -> parse round trip */
    mehas_bus_format(&f, s1, sizeof s1);
    mehas_bus_format(&i, s2, sizeof s2);
    {
        char both[220];
        (void)snprintf(both, sizeof both, "%s,io=%s", s1, s2);
        r = mehas_bus_parse(both, &f2, &i2, err, sizeof err);
        CHECK_MSG(r == 0 && f2.kind == f.kind && strcmp(f2.name, f.name) == 0 && f2.port == f.port &&
                      i2.kind == i.kind && strcmp(i2.name, i.name) == 0 && i2.port == i.port,
                  "round trip '%s' -> '%s': %s", spec, both, r ? err : "differs");
    }
}

static void check_parse_err(const char *spec, const char *needle)
{
    mehas_bus_addr_t f, i;
    char err[200];
    int r;
    memset(err, 0, sizeof err);
    r = mehas_bus_parse(spec, &f, &i, err, sizeof err);
    CHECK_MSG(r == -1, "parse '%s' should fail", spec ? spec : "(null)");
    CHECK_MSG(strstr(err, needle) != NULL && strchr(err, '\n') == NULL, "parse '%s': error '%s' lacks '%s'",
              spec ? spec : "(null)", err, needle);
}

static void test_parse(void)
{
    const mehas_bus_kind_t S = MEHAS_BUS_SOCKETCAN, U = MEHAS_BUS_UDP;
    char out[64];
    mehas_bus_addr_t a;

    check_parse_ok("socketcan:vcan0", S, "vcan0", 0, S, "vcan1", 0);
    check_parse_ok("socketcan:can0", S, "can0", 0, S, "can1", 0);
    check_parse_ok("socketcan:can9", S, "can9", 0, S, "can10", 0);
    check_parse_ok("socketcan:can09", S, "can09", 0, S, "can10", 0);
    check_parse_ok("socketcan:slcan007", S, "slcan007", 0, S, "slcan008", 0);
    check_parse_ok("socketcan:vcan0,io=vcan5", S, "vcan0", 0, S, "vcan5", 0);
    check_parse_ok("socketcan:mybus,io=other", S, "mybus", 0, S, "other", 0);
    check_parse_ok("socketcan:vcan0,io=socketcan:vcan7", S, "vcan0", 0, S, "vcan7", 0);
    check_parse_ok("socketcan:abcdefghijklmn0", S, "abcdefghijklmn0", 0, S, "abcdefghijklmn1", 0); /* 15 chars */
    check_parse_ok("udp", U, "239.74.163.2", 43113, U, "239.74.163.2", 43114);
    check_parse_ok("udp:239.74.163.9:5000", U, "239.74.163.9", 5000, U, "239.74.163.9", 5001);
    check_parse_ok("udp:239.74.163.9", U, "239.74.163.9", 43113, U, "239.74.163.9", 43114);
    check_parse_ok("udp:224.0.0.251:1", U, "224.0.0.251", 1, U, "224.0.0.251", 2);
    check_parse_ok("udp:239.255.255.255:65534", U, "239.255.255.255", 65534, U, "239.255.255.255", 65535);
    check_parse_ok("udp,io=239.74.163.3:43113", U, "239.74.163.2", 43113, U, "239.74.163.3", 43113);
    check_parse_ok("udp,io=239.74.163.3", U, "239.74.163.2", 43113, U, "239.74.163.3", 43113);
    check_parse_ok("udp:239.1.1.1:7000,io=udp:239.1.1.2:7100", U, "239.1.1.1", 7000, U, "239.1.1.2", 7100);
    check_parse_ok("udp,io=socketcan:vcan3", U, "239.74.163.2", 43113, S, "vcan3", 0);

    /* a control character is refused by position, never echoed (found by tests/fuzz/fuzz_bus_spec.c:
     * the message quoted the spec, so a newline in it split the one-line message) */
    check_parse_err("udp9.7\n.70", "control character (0x0A) at offset 6");
    check_parse_err("socketcan:vcan0\t", "control character (0x09) at offset 15");
    check_parse_err("udp,io=\x7f", "control character (0x7F) at offset 7");

    /* field/io may be NULL */
    CHECK(mehas_bus_parse("udp", NULL, NULL, NULL, 0) == 0);

    check_parse_err(NULL, "empty bus spec");
    check_parse_err("", "empty bus spec");
    check_parse_err("foo:bar", "unknown transport 'foo'");
    check_parse_err("can:vcan0", "unknown transport 'can'");
    check_parse_err("vcan0", "socketcan:vcan0");
    check_parse_err("udp6", "unknown transport");
    check_parse_err("socketcan:", "empty interface name");
    check_parse_err("socketcan:abcdefghijklmno0", "too long");
    check_parse_err("socketcan:vcan0,io=abcdefghijklmnopq", "too long");
    check_parse_err("socketcan:abcdefghijklmn9", "too long"); /* default partner ...n10 is 16 chars */
    check_parse_err("socketcan:vcan", "io=");
    check_parse_err("socketcan:bad name0", "bad interface name");
    check_parse_err("socketcan:a/b0", "bad interface name");
    check_parse_err("socketcan:vcan0,io=vcan0", "is the field bus");
    check_parse_err("socketcan:vcan0,io=", "empty io=");
    check_parse_err("socketcan:vcan0,foo=1", "unknown option");
    check_parse_err("socketcan:vcan0,io=vcan1,io=vcan2", "only one option");
    check_parse_err("udp:", "empty multicast group");
    check_parse_err("udp::5000", "empty multicast group");
    check_parse_err("udp:10.0.0.1", "not an IPv4 multicast group");
    check_parse_err("udp:240.0.0.1", "not an IPv4 multicast group");
    check_parse_err("udp:223.255.255.255", "not an IPv4 multicast group");
    check_parse_err("udp:239.1.2", "bad multicast group");
    check_parse_err("udp:hostname", "bad multicast group");
    check_parse_err("udp:ff02::1", "bad multicast group");
    check_parse_err("udp:239.1.2.3:0", "bad port");
    check_parse_err("udp:239.1.2.3:65536", "bad port");
    check_parse_err("udp:239.1.2.3:700000", "bad port");
    check_parse_err("udp:239.1.2.3:12a", "bad port");
    check_parse_err("udp:239.1.2.3:", "bad port");
    check_parse_err("udp:239.1.2.3:-1", "bad port");
    check_parse_err("udp:239.1.2.3:80:81", "bad port");
    check_parse_err("udp:239.1.2.3:65535", "no default I/O port");
    check_parse_err("udp,io=239.74.163.2:43113", "is the field bus");
    check_parse_err("udp,io=10.1.1.1", "not an IPv4 multicast group");
    check_parse_err("udp,io=239.74.163.3:x", "bad port");
    check_parse_err("udp,bogus", "unknown option");
    {
        char longspec[400];
        memset(longspec, 'a', sizeof longspec - 1);
        longspec[sizeof longspec - 1] = '\0';
        check_parse_err(longspec, "too long");
    }
    /* a tiny error buffer is truncated, not overrun (ASan would tell) */
    {
        char small[8];
        CHECK(mehas_bus_parse("nonsense", NULL, NULL, small, sizeof small) == -1);
        CHECK(strlen(small) == sizeof small - 1);
    }

    memset(&a, 0, sizeof a);
    a.kind = MEHAS_BUS_UDP;
    strcpy(a.name, "239.74.163.2");
    a.port = 43113;
    mehas_bus_format(&a, out, sizeof out);
    CHECK(strcmp(out, "udp:239.74.163.2:43113") == 0);
    a.kind = MEHAS_BUS_SOCKETCAN;
    strcpy(a.name, "vcan0");
    mehas_bus_format(&a, out, sizeof out);
    CHECK(strcmp(out, "socketcan:vcan0") == 0);
    mehas_bus_format(&a, out, 5);
    CHECK(strcmp(out, "sock") == 0);
}

/* ---- filters ------------------------------------------------------------------------------------- */

static void test_filters(void)
{
    mehas_bus_filter_t fl[2];
    fl[0] = mehas_bus_filter_id(0x123);
    fl[1] = mehas_bus_filter_fn(MEHAS_FN_STATE_S);
    CHECK(fl[0].id == 0x123u && fl[0].mask == 0x7FFu);
    CHECK(fl[1].id == MEHAS_CAN_ID(MEHAS_FN_STATE_S, 0) && fl[1].mask == 0x780u);
    CHECK(mehas_bus_filter_pass(fl, 0, 0x7FF) == 1);
    CHECK(mehas_bus_filter_pass(NULL, 0, 0x001) == 1);
    CHECK(mehas_bus_filter_pass(fl, 2, 0x123) == 1);
    CHECK(mehas_bus_filter_pass(fl, 2, 0x122) == 0);
    CHECK(mehas_bus_filter_pass(fl, 2, MEHAS_CAN_ID(MEHAS_FN_STATE_S, 0)) == 1);
    CHECK(mehas_bus_filter_pass(fl, 2, MEHAS_CAN_ID(MEHAS_FN_STATE_S, 127)) == 1);
    CHECK(mehas_bus_filter_pass(fl, 2, MEHAS_CAN_ID(MEHAS_FN_IO_SENS_A, 5)) == 0);
}

/* ---- msgpack wire format ------------------------------------------------------------------------- */

/* python-can 4.6.1: pack_message(Message(arbitration_id=0x123, data=[1,2,3], is_extended_id=False))
 * (timestamp 0.0) */
static const char *PYCAN_GOLDEN =
    "8ba974696d657374616d70cb0000000000000000ae6172626974726174696f6e5f6964cd0123ae69735f657874656e"
    "6465645f6964c2af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65c2a76368616e6e65"
    "6cc0a3646c6303a464617461c403010203a569735f6664c2ae626974726174655f737769746368c2b56572726f725f"
    "73746174655f696e64696361746f72c2";

/* tiny msgpack writer for hand-made test datagrams */
typedef struct {
    uint8_t b[1024];
    size_t n;
} mp_t;
static void mp_raw(mp_t *m, const void *p, size_t k)
{
    if (m->n + k <= sizeof m->b) { memcpy(m->b + m->n, p, k); m->n += k; }
}
static void mp_u8(mp_t *m, unsigned v) { uint8_t b = (uint8_t)v; mp_raw(m, &b, 1); }
static void mp_be(mp_t *m, uint64_t v, unsigned k)
{
    while (k--) mp_u8(m, (unsigned)((v >> (8u * k)) & 0xFFu));
}
static void mp_str(mp_t *m, const char *s)
{
    size_t n = strlen(s);
    mp_u8(m, 0xA0u | (unsigned)n);
    mp_raw(m, s, n);
}
static void mp_str8(mp_t *m, const char *s)
{
    size_t n = strlen(s);
    mp_u8(m, 0xD9);
    mp_u8(m, (unsigned)n);
    mp_raw(m, s, n);
}
static void mp_bin(mp_t *m, const uint8_t *d, size_t n)
{
    mp_u8(m, 0xC4);
    mp_u8(m, (unsigned)n);
    mp_raw(m, d, n);
}
static void mp_f64(mp_t *m, double d)
{
    uint64_t u;
    memcpy(&u, &d, sizeof u);
    mp_u8(m, 0xCB);
    mp_be(m, u, 8);
}

/* a full python-can message with chosen flags */
static size_t mp_message(mp_t *m, uint32_t id, int ext, int rtr, int errf, int fd, const uint8_t *d, size_t n)
{
    m->n = 0;
    mp_u8(m, 0x8B);
    mp_str(m, "timestamp"); mp_f64(m, 1700000000.25);
    mp_str(m, "arbitration_id"); mp_u8(m, 0xCE); mp_be(m, id, 4);
    mp_str(m, "is_extended_id"); mp_u8(m, ext ? 0xC3 : 0xC2);
    mp_str(m, "is_remote_frame"); mp_u8(m, rtr ? 0xC3 : 0xC2);
    mp_str(m, "is_error_frame"); mp_u8(m, errf ? 0xC3 : 0xC2);
    mp_str(m, "channel"); mp_u8(m, 0xC0);
    mp_str(m, "dlc"); mp_u8(m, (unsigned)n);
    mp_str(m, "data"); mp_bin(m, d, n);
    mp_str(m, "is_fd"); mp_u8(m, fd ? 0xC3 : 0xC2);
    mp_str(m, "bitrate_switch"); mp_u8(m, 0xC2);
    mp_str(m, "error_state_indicator"); mp_u8(m, 0xC2);
    return m->n;
}

static void test_msgpack(void)
{
    uint8_t gold[256], buf[MEHAS_UDP_ENCODED_MAX];
    size_t gn = unhex(PYCAN_GOLDEN, gold, sizeof gold), n, k;
    mehas_frame_t f = mk_frame(0x123, 3, 0), g;
    mehas_udp_msg_t m;
    mp_t mp;
    uint8_t d8[8] = {1, 2, 3, 4, 5, 6, 7, 8}, d12[12] = {0};

    /* byte-exact with python-can */
    f.data[0] = 1; f.data[1] = 2; f.data[2] = 3;
    n = mehas_udp_encode(&f, 0.0, buf, sizeof buf);
    CHECK_MSG(n == gn && memcmp(buf, gold, n) == 0, "encoding differs from python-can (%zu vs %zu bytes)", n, gn);
    CHECK(decode_copy(gold, gn, &m) == 0);
    CHECK(m.arbitration_id == 0x123u && m.dlc == 3u && m.data_len == 3u && m.data[2] == 3u && m.timestamp == 0.0);
    CHECK(!m.is_extended_id && !m.is_remote_frame && !m.is_error_frame && !m.is_fd);

    /* round trips over id encodings (fixint, uint8, uint16) and all dlcs */
    {
        const uint32_t ids[] = {0, 1, 127, 128, 255, 256, 0x123, 0x7FF};
        size_t a;
        uint8_t dlc;
        int ok = 1;
        for (a = 0; a < sizeof ids / sizeof ids[0]; a++) {
            for (dlc = 0; dlc <= 8; dlc++) {
                f = mk_frame(ids[a], dlc, (uint8_t)(a * 31u + dlc));
                n = mehas_udp_encode(&f, 1700000000.123456, buf, sizeof buf);
                if (n == 0 || n > MEHAS_UDP_ENCODED_MAX || decode_copy(buf, n, &m) != 0 || !mehas_udp_to_frame(&m, &g) ||
                    !frame_eq(&f, &g) || m.timestamp != 1700000000.123456) {
                    ok = 0;
                    fprintf(stderr, "round trip failed: id %u dlc %u\n", (unsigned)ids[a], (unsigned)dlc);
                }
                /* every strict prefix is truncated input */
                for (k = 0; k < n; k++) {
                    if (decode_copy(buf, k, &m) != -1) {
                        ok = 0;
                        fprintf(stderr, "truncation to %zu of %zu bytes accepted\n", k, n);
                        break;
                    }
                }
                /* too small output buffer */
                if (mehas_udp_encode(&f, 0.0, buf, n - 1) != 0) ok = 0;
            }
        }
        CHECK(ok);
    }
    f = mk_frame(0x800, 8, 0);
    CHECK(mehas_udp_encode(&f, 0.0, buf, sizeof buf) == 0);
    f = mk_frame(0x100, 8, 0);
    f.dlc = 9;
    CHECK(mehas_udp_encode(&f, 0.0, buf, sizeof buf) == 0);

    /* any key order, other int/float/str encodings, unknown keys, data as array, map16 */
    mp.n = 0;
    mp_u8(&mp, 0xDE); mp_be(&mp, 8, 2);
    mp_str(&mp, "data"); mp_u8(&mp, 0x92); mp_u8(&mp, 0xCC); mp_u8(&mp, 0xAA); mp_u8(&mp, 0xCC); mp_u8(&mp, 0xBB);
    mp_str8(&mp, "unknown_key"); mp_str(&mp, "some text");
    mp_str(&mp, "dlc"); mp_u8(&mp, 0xD0); mp_u8(&mp, 2);                 /* int8 2 */
    mp_str(&mp, "x"); mp_u8(&mp, 0xD3); mp_be(&mp, 0xFFFFFFFFFFFFFFFFu, 8); /* int64 -1 */
    mp_str(&mp, "arbitration_id"); mp_u8(&mp, 0xCF); mp_be(&mp, 0x7FF, 8);
    mp_str(&mp, "timestamp"); mp_u8(&mp, 0xCA); mp_be(&mp, 0x40490FDBu, 4); /* float32 pi */
    mp_str(&mp, "is_fd"); mp_u8(&mp, 0xC2);
    mp_str(&mp, "channel"); mp_str(&mp, "vcan0");
    CHECK(decode_copy(mp.b, mp.n, &m) == 0);
    CHECK(m.arbitration_id == 0x7FFu && m.dlc == 2u && m.data_len == 2u && m.data[0] == 0xAAu && m.data[1] == 0xBBu);
    CHECK_NEAR(m.timestamp, 3.14159274, 1e-6);
    CHECK(mehas_udp_to_frame(&m, &g) == 1 && g.id == 0x7FFu && g.dlc == 2u);

    /* minimal: only arbitration_id and data (dlc from the data length); map32 header */
    mp.n = 0;
    mp_u8(&mp, 0xDF); mp_be(&mp, 2, 4);
    mp_str(&mp, "arbitration_id"); mp_u8(&mp, 5);
    mp_str(&mp, "data"); mp_bin(&mp, d8, 8);
    CHECK(decode_copy(mp.b, mp.n, &m) == 0 && m.dlc == 8u && mehas_udp_to_frame(&m, &g) == 1 && g.data[7] == 8u);

    /* not ours: extended, remote, error, FD, dlc > 8 -> decodes, to_frame 0 */
    mp_message(&mp, 0x1ABCDEF, 1, 0, 0, 0, d8, 8);
    CHECK(decode_copy(mp.b, mp.n, &m) == 0 && m.is_extended_id && mehas_udp_to_frame(&m, &g) == 0);
    mp_message(&mp, 0x123, 0, 1, 0, 0, d8, 0);
    CHECK(decode_copy(mp.b, mp.n, &m) == 0 && mehas_udp_to_frame(&m, &g) == 0);
    mp_message(&mp, 0x123, 0, 0, 1, 0, d8, 8);
    CHECK(decode_copy(mp.b, mp.n, &m) == 0 && mehas_udp_to_frame(&m, &g) == 0);
    mp_message(&mp, 0x123, 0, 0, 0, 1, d12, 12);
    CHECK(decode_copy(mp.b, mp.n, &m) == 0 && m.data_len == 12u && mehas_udp_to_frame(&m, &g) == 0);
    mp_message(&mp, 0x123, 0, 0, 0, 0, d12, 9);
    CHECK(decode_copy(mp.b, mp.n, &m) == 0 && mehas_udp_to_frame(&m, &g) == 0);
    mp_message(&mp, 0x123, 0, 0, 0, 1, d8, 8); /* FD with 8 bytes is still not classic */
    CHECK(decode_copy(mp.b, mp.n, &m) == 0 && mehas_udp_to_frame(&m, &g) == 0);

    /* malformed */
    {
        static const struct {
            size_t len;
            uint8_t b[8];
        } cases[] = {
            {4, {0x93, 1, 2, 3}},                          /* array, not a map */
            {1, {0xC0}},                                   /* nil */
            {3, {0x81, 0x01, 0x02}},                       /* integer key */
            {7, {0x81, 0xA1, 'a', 0x81, 0xA1, 'b', 0x01}}, /* nested map */
            {6, {0x81, 0xA1, 'a', 0xD4, 0x01, 0x02}},      /* fixext1 */
            {4, {0x81, 0xA1, 'a', 0xC1}},                  /* never-used byte */
            {5, {0x81, 0xA1, 'a', 0x91, 0x01}},            /* array under an unknown key */
            {1, {0x80}},                                   /* empty map: no arbitration_id */
            {3, {0x81, 0xA1, 'a'}},                        /* key without value */
        };
        size_t c;
        for (c = 0; c < sizeof cases / sizeof cases[0]; c++)
            CHECK_MSG(decode_copy(cases[c].b, cases[c].len, &m) == -1, "malformed case %zu accepted", c);
        CHECK(decode_copy(gold, 0, &m) == -1);
    }
    {
        uint8_t t[300];
        /* trailing byte */
        memcpy(t, gold, gn);
        t[gn] = 0xC0;
        CHECK(decode_copy(t, gn + 1, &m) == -1);
    }
    mp_message(&mp, 0x800, 0, 0, 0, 0, d8, 8); /* 11-bit id out of range */
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);
    mp_message(&mp, 0x20000000, 1, 0, 0, 0, d8, 8); /* 29-bit id out of range */
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);
    mp.n = 0; /* dlc != data length */
    mp_u8(&mp, 0x83);
    mp_str(&mp, "arbitration_id"); mp_u8(&mp, 5);
    mp_str(&mp, "dlc"); mp_u8(&mp, 8);
    mp_str(&mp, "data"); mp_bin(&mp, d8, 7);
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);
    mp.n = 0; /* negative id */
    mp_u8(&mp, 0x82);
    mp_str(&mp, "arbitration_id"); mp_u8(&mp, 0xFF);
    mp_str(&mp, "data"); mp_bin(&mp, d8, 1);
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);
    mp.n = 0; /* data array element > 255 */
    mp_u8(&mp, 0x82);
    mp_str(&mp, "arbitration_id"); mp_u8(&mp, 5);
    mp_str(&mp, "data"); mp_u8(&mp, 0x91); mp_u8(&mp, 0xCD); mp_be(&mp, 300, 2);
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);
    mp.n = 0; /* 65 data bytes */
    mp_u8(&mp, 0x82);
    mp_str(&mp, "arbitration_id"); mp_u8(&mp, 5);
    mp_u8(&mp, 0xA4); mp_raw(&mp, "data", 4); mp_u8(&mp, 0xC4); mp_u8(&mp, 65);
    for (k = 0; k < 65; k++) mp_u8(&mp, 0);
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);
    mp.n = 0; /* map32 claiming 4 billion entries */
    mp_u8(&mp, 0xDF); mp_be(&mp, 0xFFFFFFFFu, 4);
    mp_str(&mp, "arbitration_id"); mp_u8(&mp, 5);
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);
    mp.n = 0; /* str32 with a huge length */
    mp_u8(&mp, 0x81); mp_u8(&mp, 0xDB); mp_be(&mp, 0xFFFFFFF0u, 4); mp_raw(&mp, "abc", 3);
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);
    mp.n = 0; /* flag with a string value */
    mp_u8(&mp, 0x83);
    mp_str(&mp, "arbitration_id"); mp_u8(&mp, 5);
    mp_str(&mp, "data"); mp_bin(&mp, d8, 1);
    mp_str(&mp, "is_fd"); mp_str(&mp, "no");
    CHECK(decode_copy(mp.b, mp.n, &m) == -1);

    /* fuzz: random bytes, and random mutations of valid datagrams; must never crash */
    {
        uint8_t fb[400];
        unsigned it, acc = 0, rej = 0, bad_len = 0;
        for (it = 0; it < 200000u; it++) {
            size_t len;
            if (it & 1u) {
                len = rnd() % sizeof fb;
                for (k = 0; k < len; k++) fb[k] = (uint8_t)rnd();
                if (len && (it & 2u)) fb[0] = (uint8_t)(0x80u | (rnd() & 0x0Fu)); /* start like a map */
            } else {
                unsigned flips = 1u + rnd() % 4u, j;
                f = mk_frame(rnd() & 0x7FFu, (uint8_t)(rnd() % 9u), (uint8_t)rnd());
                len = mehas_udp_encode(&f, (double)rnd(), fb, sizeof fb);
                for (j = 0; j < flips; j++) fb[rnd() % len] = (uint8_t)rnd();
                if (rnd() & 1u) len = rnd() % (len + 1u);
            }
            if (decode_copy(fb, len, &m) == 0) {
                acc++;
                if (m.data_len > 64u) bad_len++;
                if (mehas_udp_to_frame(&m, &g) && (g.dlc > 8u || g.id > 0x7FFu)) bad_len++;
            } else {
                rej++;
            }
        }
        printf("fuzz: %u accepted, %u rejected\n", acc, rej);
        CHECK(rej > 100000u);
        CHECK(bad_len == 0);
    }
}

/* ---- two buses in one process -------------------------------------------------------------------- */

static int open_udp(mehas_bus_t *b, const char *spec, const mehas_bus_filter_t *fl, size_t nf)
{
    mehas_bus_addr_t field;
    char err[200];
    if (mehas_bus_parse(spec, &field, NULL, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        return -1;
    }
    if (mehas_bus_open(b, &field, fl, nf, err, sizeof err) != 0) {
        fprintf(stderr, "open %s: %s\n", spec, err);
        return -1;
    }
    return 0;
}

/* raw datagram to the group, as if from a foreign program */
static void raw_send(int s, const char *group, uint16_t port, const void *p, size_t n)
{
    struct sockaddr_in to;
    memset(&to, 0, sizeof to);
    to.sin_family = AF_INET;
    to.sin_port = htons(port);
    (void)inet_pton(AF_INET, group, &to.sin_addr);
    if (sendto(s, p, n, 0, (struct sockaddr *)&to, sizeof to) != (ssize_t)n) perror("raw sendto");
}

static void test_buses(void)
{
    mehas_bus_t a, b, c, d, e;
    mehas_frame_t f, g;
    uint64_t t0, t1, rx_t = 0;
    int r;
    char err[200];

    if (getenv("MEHAS_NETNS") == NULL)
        fprintf(stderr, "note: MEHAS_NETNS is not set; run this test via tools/netns-run.sh\n");
    r = open_udp(&a, "udp", NULL, 0);
    CHECK_MSG(r == 0, "cannot open a udp bus (run inside tools/netns-run.sh)");
    if (r != 0) return;
    CHECK(open_udp(&b, "udp", NULL, 0) == 0);
    CHECK(a.kind == MEHAS_BUS_UDP && a.rx_fd >= 0 && a.tx_fd >= 0 && a.rx_fd != a.tx_fd);
    CHECK(a.own_port != 0 && b.own_port != 0 && a.own_port != b.own_port && a.own_port != 43113u);
    CHECK(strcmp(a.label, "udp:239.74.163.2:43113") == 0);

    /* a -> b, not back to a */
    f = mk_frame(0x123, 8, 7);
    CHECK(mehas_bus_send(&a, &f) == 0);
    r = mehas_bus_recv(&b, &g, 1000, &rx_t);
    CHECK(r == 1 && frame_eq(&f, &g));
    CHECK(rx_t > 0 && now_us() - rx_t < 1000000u);
    CHECK(mehas_bus_recv(&a, &g, 100, NULL) == 0);
    /* b -> a, not back to b */
    f = mk_frame(0x7FF, 0, 0);
    CHECK(mehas_bus_send(&b, &f) == 0);
    CHECK(mehas_bus_recv(&a, &g, 1000, NULL) == 1 && frame_eq(&f, &g));
    CHECK(mehas_bus_recv(&b, &g, 100, NULL) == 0);
    /* order of several */
    {
        int ok = 1, i;
        for (i = 0; i < 50; i++) {
            f = mk_frame((uint32_t)i, (uint8_t)(i % 9), (uint8_t)i);
            if (mehas_bus_send(&a, &f) != 0) ok = 0;
        }
        for (i = 0; i < 50; i++) {
            f = mk_frame((uint32_t)i, (uint8_t)(i % 9), (uint8_t)i);
            if (mehas_bus_recv(&b, &g, 1000, NULL) != 1 || !frame_eq(&f, &g)) ok = 0;
        }
        CHECK(ok);
        CHECK(mehas_bus_recv(&a, &g, 0, NULL) == 0);
    }

    /* timeouts */
    t0 = now_us();
    CHECK(mehas_bus_recv(&b, &g, 0, NULL) == 0);
    t1 = now_us();
    CHECK(t1 - t0 < 20000u);
    t0 = now_us();
    CHECK(mehas_bus_recv(&b, &g, 150, NULL) == 0);
    t1 = now_us();
    CHECK_MSG(t1 - t0 >= 145000u && t1 - t0 < 600000u, "150 ms timeout took %llu us", (unsigned long long)(t1 - t0));

    /* invalid frames */
    f = mk_frame(0x800, 8, 0);
    CHECK(mehas_bus_send(&a, &f) == -EINVAL);
    f = mk_frame(0x100, 8, 0);
    f.dlc = 9;
    CHECK(mehas_bus_send(&a, &f) == -EINVAL);
    CHECK(mehas_bus_recv(&b, &g, 50, NULL) == 0);

    /* filters (user space): an exact id and a function code */
    {
        mehas_bus_filter_t fl[2];
        int got_123 = 0, got_fn = 0, other = 0;
        fl[0] = mehas_bus_filter_id(0x123);
        fl[1] = mehas_bus_filter_fn(MEHAS_FN_STATE_S);
        CHECK(open_udp(&c, "udp", fl, 2) == 0);
        f = mk_frame(0x124, 8, 1); (void)mehas_bus_send(&a, &f);
        f = mk_frame(0x123, 8, 2); (void)mehas_bus_send(&a, &f);
        f = mk_frame(MEHAS_CAN_ID(MEHAS_FN_IO_SENS_A, 5), 8, 3); (void)mehas_bus_send(&a, &f);
        f = mk_frame(MEHAS_CAN_ID(MEHAS_FN_STATE_S, 5), 8, 4); (void)mehas_bus_send(&a, &f);
        f = mk_frame(MEHAS_CAN_ID(MEHAS_FN_STATE_S, 127), 8, 5); (void)mehas_bus_send(&a, &f);
        while (mehas_bus_recv(&c, &g, 200, NULL) == 1) {
            if (g.id == 0x123u && g.data[0] == 2u) got_123++;
            else if (MEHAS_CAN_FN(g.id) == MEHAS_FN_STATE_S) got_fn++;
            else other++;
        }
        CHECK_MSG(got_123 == 1 && got_fn == 2 && other == 0, "filter: %d exact, %d fn, %d other", got_123, got_fn, other);
        /* b (no filter) saw all 5 */
        {
            int n = 0;
            while (mehas_bus_recv(&b, &g, 100, NULL) == 1) n++;
            CHECK_MSG(n == 5, "unfiltered bus got %d of 5", n);
        }
        mehas_bus_close(&c);
    }
    {
        mehas_bus_filter_t many[MEHAS_BUS_MAX_FILTERS + 1];
        mehas_bus_addr_t ad;
        memset(many, 0, sizeof many);
        CHECK(mehas_bus_parse("udp", &ad, NULL, err, sizeof err) == 0);
        CHECK(mehas_bus_open(&c, &ad, many, MEHAS_BUS_MAX_FILTERS + 1, err, sizeof err) == -1);
        CHECK(strstr(err, "filters") != NULL && c.rx_fd == -1 && c.tx_fd == -1);
    }

    /* isolation: another group on the same port, and the same group on another port */
    CHECK(open_udp(&d, "udp:239.74.163.3:43113", NULL, 0) == 0);
    CHECK(open_udp(&e, "udp:239.74.163.2:43114", NULL, 0) == 0);
    f = mk_frame(0x55, 8, 9);
    CHECK(mehas_bus_send(&a, &f) == 0);
    CHECK(mehas_bus_recv(&b, &g, 1000, NULL) == 1 && frame_eq(&f, &g));
    CHECK_MSG(mehas_bus_recv(&d, &g, 150, NULL) == 0, "other group on the same port received a frame");
    CHECK_MSG(mehas_bus_recv(&e, &g, 50, NULL) == 0, "same group on another port received a frame");
    f = mk_frame(0x56, 8, 10);
    CHECK(mehas_bus_send(&d, &f) == 0);
    CHECK(mehas_bus_recv(&a, &g, 150, NULL) == 0);
    CHECK(mehas_bus_recv(&b, &g, 50, NULL) == 0);
    mehas_bus_close(&d);
    mehas_bus_close(&e);

    /* malformed and foreign datagrams are counted and skipped */
    {
        int s = socket(AF_INET, SOCK_DGRAM, 0);
        uint8_t junk[300], enc[MEHAS_UDP_ENCODED_MAX], big[5000];
        mp_t mp;
        uint8_t d8[8] = {8, 7, 6, 5, 4, 3, 2, 1};
        size_t n, i;
        uint32_t mal0 = b.rx_malformed, ext0 = b.rx_extended;
        unsigned char ttl = 0;
        int sent_bad = 0;
        CHECK(s >= 0);
        (void)setsockopt(s, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl);
        raw_send(s, "239.74.163.2", 43113, junk, 0); /* empty */
        sent_bad++;
        for (i = 0; i < 40; i++) {
            size_t len = 1u + rnd() % sizeof junk, k;
            for (k = 0; k < len; k++) junk[k] = (uint8_t)rnd();
            junk[0] = 0xC1; /* never valid msgpack */
            raw_send(s, "239.74.163.2", 43113, junk, len);
            sent_bad++;
        }
        f = mk_frame(0x321, 8, 3);
        n = mehas_udp_encode(&f, 1.0, enc, sizeof enc);
        for (i = 1; i < n; i += 13) { /* truncations */
            raw_send(s, "239.74.163.2", 43113, enc, i);
            sent_bad++;
        }
        memset(big, 0, sizeof big); /* larger than MEHAS_UDP_MAX_DATAGRAM */
        memcpy(big, enc, n);
        raw_send(s, "239.74.163.2", 43113, big, sizeof big);
        sent_bad++;
        mp_message(&mp, 0x1234567, 1, 0, 0, 0, d8, 8); /* extended */
        raw_send(s, "239.74.163.2", 43113, mp.b, mp.n);
        mp_message(&mp, 0x100, 0, 0, 0, 1, d8, 8); /* FD */
        raw_send(s, "239.74.163.2", 43113, mp.b, mp.n);
        mp_message(&mp, 0x100, 0, 1, 0, 0, d8, 0); /* remote */
        raw_send(s, "239.74.163.2", 43113, mp.b, mp.n);
        mp_message(&mp, 0x222, 0, 0, 0, 0, d8, 8); /* a good one from a foreign program */
        raw_send(s, "239.74.163.2", 43113, mp.b, mp.n);
        r = mehas_bus_recv(&b, &g, 1000, NULL);
        CHECK(r == 1 && g.id == 0x222u && g.dlc == 8u && memcmp(g.data, d8, 8) == 0);
        CHECK_MSG(b.rx_malformed - mal0 == (uint32_t)sent_bad, "rx_malformed +%u, sent %d bad",
                  (unsigned)(b.rx_malformed - mal0), sent_bad);
        CHECK_MSG(b.rx_extended - ext0 == 3u, "rx_extended +%u", (unsigned)(b.rx_extended - ext0));
        /* a also got everything (nothing from its own port) */
        r = mehas_bus_recv(&a, &g, 1000, NULL);
        CHECK(r == 1 && g.id == 0x222u);
        CHECK(a.rx_malformed == (uint32_t)sent_bad && a.rx_extended == 3u);
        /* a flood of junk with a 0 timeout returns 0, not a frame and not a hang */
        for (i = 0; i < 100; i++) raw_send(s, "239.74.163.2", 43113, junk, 10);
        usleep(20000);
        CHECK(mehas_bus_recv(&b, &g, 0, NULL) == 0);
        CHECK(mehas_bus_recv(&b, &g, 50, NULL) == 0);
        close(s);
        (void)mehas_bus_recv(&a, &g, 50, NULL);
    }

    /* burst: 1000 frames back to back arrive complete (1 MiB receive buffer) */
    {
        int i, got = 0, inorder = 1;
        for (i = 0; i < 1000; i++) {
            f = mk_frame((uint32_t)(i & 0x7FF), 8, (uint8_t)i);
            f.data[1] = (uint8_t)(i >> 8);
            if (mehas_bus_send(&a, &f) != 0) break;
        }
        while (mehas_bus_recv(&b, &g, 500, NULL) == 1) {
            if (g.data[0] != (uint8_t)got || g.data[1] != (uint8_t)(got >> 8)) inorder = 0;
            got++;
        }
        printf("burst: %d of 1000 frames received\n", got);
        CHECK_MSG(got == 1000 && inorder, "burst: %d of 1000, in order %d", got, inorder);
    }

    /* close: idempotent, recv/send after close fail cleanly */
    mehas_bus_close(&a);
    mehas_bus_close(&a);
    CHECK(mehas_bus_recv(&a, &g, 0, NULL) == -EBADF);
    CHECK(mehas_bus_send(&a, &f) == -EBADF);
    mehas_bus_close(&b);
}

static void test_socketcan_open(void)
{
    mehas_bus_addr_t ad;
    mehas_bus_t bus;
    char err[200] = "";
    int r;
    CHECK(mehas_bus_parse("socketcan:mehasnone0", &ad, NULL, err, sizeof err) == 0);
    r = mehas_bus_open(&bus, &ad, NULL, 0, err, sizeof err);
    CHECK(r == -1 && bus.rx_fd == -1 && bus.tx_fd == -1);
    CHECK_MSG(strncmp(err, "socketcan:mehasnone0: ", 22) == 0, "err '%s'", err);
    printf("socketcan open error: %s\n", err);
    /* without SocketCAN the message says so; with it, the interface does not exist */
    CHECK(strstr(err, "no SocketCAN") != NULL || strstr(err, "no such interface") != NULL);
}

/* SocketCAN error frames -> controller state (linux/can/error.h layout). */
static void test_error_state(void)
{
    uint8_t d[8] = {0};
    CHECK(mehas_bus_error_state(0x040u, d, 8) == (int)MEHAS_BUS_STATE_OFF);      /* CAN_ERR_BUSOFF */
    CHECK(mehas_bus_error_state(0x100u, d, 8) == (int)MEHAS_BUS_STATE_ACTIVE);   /* CAN_ERR_RESTARTED */
    d[1] = 0x10u;                                                                /* CAN_ERR_CRTL_RX_PASSIVE */
    CHECK(mehas_bus_error_state(0x004u, d, 8) == (int)MEHAS_BUS_STATE_PASSIVE);
    d[1] = 0x20u;                                                                /* CAN_ERR_CRTL_TX_PASSIVE */
    CHECK(mehas_bus_error_state(0x004u, d, 8) == (int)MEHAS_BUS_STATE_PASSIVE);
    d[1] = 0x04u;                                                                /* RX warning only */
    CHECK(mehas_bus_error_state(0x004u, d, 8) == -1);
    CHECK(mehas_bus_error_state(0x004u, d, 1) == -1);                            /* no detail byte */
    CHECK(mehas_bus_error_state(0x002u, d, 8) == -1);                            /* lost arbitration */
    CHECK(mehas_bus_error_state(0x044u, d, 8) == (int)MEHAS_BUS_STATE_OFF);      /* bus-off wins */
}

int main(void)
{
    test_error_state();
    test_parse();
    test_filters();
    test_msgpack();
    test_socketcan_open();
    test_buses();
    return MTEST_SUMMARY("test_bus_udp");
}
