/* mehas_bus.c - classic CAN buses for Linux host programs: SocketCAN raw sockets and
 * python-can's udp_multicast transport (see mehas_bus.h). C99 + POSIX + Linux socket APIs. */
#define _GNU_SOURCE

#include "mehas_bus.h"
#include "mehas_bus_internal.h"

#include <arpa/inet.h>
#include <errno.h>
#include <net/if.h>
#include <netinet/in.h>
#include <poll.h>
#include <sched.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>
#include <linux/can/error.h>

#define UDP_DEFAULT_GROUP "239.74.163.2"
#define UDP_DEFAULT_PORT 43113u
#define SPEC_MAX 256

/* ---- small helpers ---------------------------------------------------------------------- */

static void seterr(char *err, size_t len, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static void seterr(char *err, size_t len, const char *fmt, ...)
{
    va_list ap;
    if (err == NULL || len == 0) return;
    va_start(ap, fmt);
    (void)vsnprintf(err, len, fmt, ap);
    va_end(ap);
}

uint64_t mehas_mono_us(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

void mehas_sched_fifo(const char *prog, int prio)
{
    struct sched_param sp;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = prio;
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0)
        fprintf(stderr, "%s: SCHED_FIFO priority %d not permitted (%s): needs root or CAP_SYS_NICE; continuing with the default scheduler\n",
                prog, prio, strerror(errno));
}

static double realtime_s(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

mehas_bus_filter_t mehas_bus_filter_id(uint32_t id)
{
    mehas_bus_filter_t f;
    f.id = id & 0x7FFu;
    f.mask = 0x7FFu;
    return f;
}

mehas_bus_filter_t mehas_bus_filter_fn(uint32_t fn)
{
    mehas_bus_filter_t f;
    f.id = MEHAS_CAN_ID(fn & 0xFu, 0u);
    f.mask = 0x780u;
    return f;
}

int mehas_bus_filter_pass(const mehas_bus_filter_t *filters, size_t n, uint32_t id)
{
    size_t i;
    if (n == 0 || filters == NULL) return 1;
    for (i = 0; i < n; i++) {
        if ((id & filters[i].mask) == (filters[i].id & filters[i].mask)) return 1;
    }
    return 0;
}

/* ---- spec parsing -------------------------------------------------------------------------- */

static int parse_iface(const char *spec, const char *s, mehas_bus_addr_t *a, char *err, size_t el)
{
    size_t n = strlen(s), i;
    if (n == 0) {
        seterr(err, el, "bus spec '%s': empty interface name", spec);
        return -1;
    }
    if (n >= IFNAMSIZ) {
        seterr(err, el, "bus spec '%s': interface name '%s' too long (at most %d characters)", spec, s,
               IFNAMSIZ - 1);
        return -1;
    }
    for (i = 0; i < n; i++) {
        unsigned char ch = (unsigned char)s[i];
        if (ch <= ' ' || ch == '/' || ch == ':' || ch >= 0x7F) {
            seterr(err, el, "bus spec '%s': bad interface name '%s'", spec, s);
            return -1;
        }
    }
    if (strcmp(s, ".") == 0 || strcmp(s, "..") == 0) {
        seterr(err, el, "bus spec '%s': bad interface name '%s'", spec, s);
        return -1;
    }
    memset(a, 0, sizeof *a);
    a->kind = MEHAS_BUS_SOCKETCAN;
    memcpy(a->name, s, n + 1);
    return 0;
}

static int parse_port(const char *spec, const char *s, uint16_t *port, char *err, size_t el)
{
    unsigned long v = 0;
    size_t i, n = strlen(s);
    if (n == 0 || n > 5) goto bad;
    for (i = 0; i < n; i++) {
        if (s[i] < '0' || s[i] > '9') goto bad;
        v = v * 10u + (unsigned long)(s[i] - '0');
    }
    if (v < 1u || v > 65535u) goto bad;
    *port = (uint16_t)v;
    return 0;
bad:
    seterr(err, el, "bus spec '%s': bad port '%s' (expected 1..65535)", spec, s);
    return -1;
}

/* "GROUP[:PORT]" */
static int parse_udp(const char *spec, const char *s, uint16_t default_port, mehas_bus_addr_t *a,
                     char *err, size_t el)
{
    char grp[SPEC_MAX];
    const char *colon = strchr(s, ':');
    size_t glen = colon ? (size_t)(colon - s) : strlen(s);
    struct in_addr in;
    uint16_t port = default_port;
    uint32_t h;

    if (glen == 0) {
        seterr(err, el, "bus spec '%s': empty multicast group", spec);
        return -1;
    }
    if (glen >= sizeof grp) glen = sizeof grp - 1;
    memcpy(grp, s, glen);
    grp[glen] = '\0';
    if (inet_pton(AF_INET, grp, &in) != 1) {
        seterr(err, el, "bus spec '%s': bad multicast group '%s' (expected an IPv4 address in 224.0.0.0/4)",
               spec, grp);
        return -1;
    }
    h = ntohl(in.s_addr);
    if ((h & 0xF0000000u) != 0xE0000000u) {
        seterr(err, el, "bus spec '%s': '%s' is not an IPv4 multicast group (224.0.0.0/4)", spec, grp);
        return -1;
    }
    if (colon && parse_port(spec, colon + 1, &port, err, el) != 0) return -1;
    memset(a, 0, sizeof *a);
    a->kind = MEHAS_BUS_UDP;
    if (inet_ntop(AF_INET, &in, a->name, sizeof a->name) == NULL) {
        seterr(err, el, "bus spec '%s': bad multicast group '%s'", spec, grp);
        return -1;
    }
    a->port = port;
    return 0;
}

/* "socketcan:IFACE" | "udp[:GROUP[:PORT]]" */
static int parse_one(const char *spec, const char *s, mehas_bus_addr_t *a, char *err, size_t el)
{
    if (strncmp(s, "socketcan:", 10) == 0) return parse_iface(spec, s + 10, a, err, el);
    if (strcmp(s, "udp") == 0) {
        memset(a, 0, sizeof *a);
        a->kind = MEHAS_BUS_UDP;
        strcpy(a->name, UDP_DEFAULT_GROUP);
        a->port = (uint16_t)UDP_DEFAULT_PORT;
        return 0;
    }
    if (strncmp(s, "udp:", 4) == 0) return parse_udp(spec, s + 4, (uint16_t)UDP_DEFAULT_PORT, a, err, el);
    {
        const char *colon = strchr(s, ':');
        int wlen = (int)(colon ? (size_t)(colon - s) : strlen(s));
        if (colon == NULL && wlen > 0)
            seterr(err, el, "bus spec '%s': unknown transport '%s' (expected socketcan:IFACE or "
                   "udp[:GROUP[:PORT]]; for an interface write socketcan:%s)", spec, s, s);
        else
            seterr(err, el, "bus spec '%s': unknown transport '%.*s' (expected socketcan:IFACE or "
                   "udp[:GROUP[:PORT]])", spec, wlen, s);
    }
    return -1;
}

/* SocketCAN default partner: the trailing number + 1 (vcan0 -> vcan1, can09 -> can10). */
static int default_io(const char *spec, const mehas_bus_addr_t *field, mehas_bus_addr_t *io, char *err,
                      size_t el)
{
    *io = *field;
    if (field->kind == MEHAS_BUS_UDP) {
        if (field->port == 65535u) {
            seterr(err, el, "bus spec '%s': no default I/O port after 65535; give io=GROUP:PORT", spec);
            return -1;
        }
        io->port = (uint16_t)(field->port + 1u);
        return 0;
    } else {
        size_t n = strlen(field->name), d = n, nd;
        unsigned long v = 0;
        char out[64];
        int w;
        size_t i;
        while (d > 0 && field->name[d - 1] >= '0' && field->name[d - 1] <= '9') d--;
        nd = n - d;
        if (nd == 0) {
            seterr(err, el, "bus spec '%s': interface '%s' has no trailing number, so there is no default "
                   "I/O bus; give io=IFACE", spec, field->name);
            return -1;
        }
        if (nd > 9) {
            seterr(err, el, "bus spec '%s': interface number too long; give io=IFACE", spec);
            return -1;
        }
        for (i = d; i < n; i++) v = v * 10u + (unsigned long)(field->name[i] - '0');
        w = snprintf(out, sizeof out, "%.*s%0*lu", (int)d, field->name, (int)nd, v + 1u);
        if (w < 0 || (size_t)w >= IFNAMSIZ) {
            seterr(err, el, "bus spec '%s': default I/O interface '%s' too long; give io=IFACE", spec, out);
            return -1;
        }
        memcpy(io->name, out, (size_t)w + 1u);
        return 0;
    }
}

static int addr_equal(const mehas_bus_addr_t *a, const mehas_bus_addr_t *b)
{
    return a->kind == b->kind && strcmp(a->name, b->name) == 0 && (a->kind != MEHAS_BUS_UDP || a->port == b->port);
}

int mehas_bus_parse(const char *spec, mehas_bus_addr_t *field, mehas_bus_addr_t *io, char *err, size_t err_len)
{
    char buf[SPEC_MAX];
    char *opt;
    mehas_bus_addr_t f, i;
    size_t n;

    if (spec == NULL || spec[0] == '\0') {
        seterr(err, err_len, "empty bus spec (expected socketcan:IFACE or udp[:GROUP[:PORT]], optionally ,io=IOBUS)");
        return -1;
    }
    n = strlen(spec);
    if (n >= sizeof buf) {
        seterr(err, err_len, "bus spec too long (%zu characters)", n);
        return -1;
    }
    {
        /* every message below quotes the spec: a control character in it would break the
         * one-line message (a newline would split it), so it is refused first, by position */
        size_t k;
        for (k = 0; k < n; k++) {
            unsigned char ch = (unsigned char)spec[k];
            if (ch < 0x20u || ch == 0x7Fu) {
                seterr(err, err_len, "bus spec has a control character (0x%02X) at offset %zu", (unsigned)ch, k);
                return -1;
            }
        }
    }
    memcpy(buf, spec, n + 1);
    opt = strchr(buf, ',');
    if (opt) *opt++ = '\0';
    if (parse_one(spec, buf, &f, err, err_len) != 0) return -1;
    if (opt == NULL) {
        if (default_io(spec, &f, &i, err, err_len) != 0) return -1;
    } else {
        const char *v;
        if (strchr(opt, ',') != NULL) {
            seterr(err, err_len, "bus spec '%s': only one option (io=IOBUS) is allowed", spec);
            return -1;
        }
        if (strncmp(opt, "io=", 3) != 0) {
            seterr(err, err_len, "bus spec '%s': unknown option '%s' (expected io=IOBUS)", spec, opt);
            return -1;
        }
        v = opt + 3;
        if (v[0] == '\0') {
            seterr(err, err_len, "bus spec '%s': empty io= value", spec);
            return -1;
        }
        if (strncmp(v, "socketcan:", 10) == 0 || strcmp(v, "udp") == 0 || strncmp(v, "udp:", 4) == 0) {
            if (parse_one(spec, v, &i, err, err_len) != 0) return -1;
        } else if (f.kind == MEHAS_BUS_SOCKETCAN) {
            if (parse_iface(spec, v, &i, err, err_len) != 0) return -1;
        } else {
            if (parse_udp(spec, v, f.port, &i, err, err_len) != 0) return -1;
        }
    }
    if (addr_equal(&f, &i)) {
        seterr(err, err_len, "bus spec '%s': the I/O bus is the field bus", spec);
        return -1;
    }
    if (field) *field = f;
    if (io) *io = i;
    return 0;
}

void mehas_bus_format(const mehas_bus_addr_t *a, char *out, size_t len)
{
    if (out == NULL || len == 0) return;
    if (a == NULL) {
        (void)snprintf(out, len, "?");
    } else if (a->kind == MEHAS_BUS_SOCKETCAN) {
        (void)snprintf(out, len, "socketcan:%.*s", (int)sizeof a->name, a->name);
    } else if (a->kind == MEHAS_BUS_UDP) {
        (void)snprintf(out, len, "udp:%.*s:%u", (int)sizeof a->name, a->name, (unsigned)a->port);
    } else {
        (void)snprintf(out, len, "?");
    }
}

/* ---- msgpack: python-can's udp_multicast wire format ---------------------------------------- */

typedef struct {
    uint8_t *p;
    size_t cap, n;
    int overflow;
} wbuf_t;

static void put(wbuf_t *w, const void *src, size_t k)
{
    if (w->overflow || w->cap - w->n < k) {
        w->overflow = 1;
        return;
    }
    memcpy(w->p + w->n, src, k);
    w->n += k;
}

static void put_u8(wbuf_t *w, uint8_t b) { put(w, &b, 1); }

static void put_be(wbuf_t *w, uint64_t v, size_t k)
{
    uint8_t b[8];
    size_t i;
    for (i = 0; i < k; i++) b[i] = (uint8_t)(v >> (8u * (k - 1u - i)));
    put(w, b, k);
}

static void put_key(wbuf_t *w, const char *s)
{
    size_t n = strlen(s); /* every key is shorter than 32: fixstr */
    put_u8(w, (uint8_t)(0xA0u | n));
    put(w, s, n);
}

static void put_uint(wbuf_t *w, uint32_t v)
{
    if (v < 0x80u) {
        put_u8(w, (uint8_t)v);
    } else if (v <= 0xFFu) {
        put_u8(w, 0xCC);
        put_be(w, v, 1);
    } else if (v <= 0xFFFFu) {
        put_u8(w, 0xCD);
        put_be(w, v, 2);
    } else {
        put_u8(w, 0xCE);
        put_be(w, v, 4);
    }
}

size_t mehas_udp_encode(const mehas_frame_t *f, double timestamp, uint8_t *buf, size_t cap)
{
    wbuf_t w;
    uint64_t bits;
    if (f == NULL || buf == NULL || f->id > 0x7FFu || f->dlc > 8u) return 0;
    w.p = buf;
    w.cap = cap;
    w.n = 0;
    w.overflow = 0;
    memcpy(&bits, &timestamp, sizeof bits);
    put_u8(&w, 0x8B); /* fixmap, 11 entries, python-can's key order */
    put_key(&w, "timestamp");
    put_u8(&w, 0xCB);
    put_be(&w, bits, 8);
    put_key(&w, "arbitration_id");
    put_uint(&w, f->id);
    put_key(&w, "is_extended_id");
    put_u8(&w, 0xC2);
    put_key(&w, "is_remote_frame");
    put_u8(&w, 0xC2);
    put_key(&w, "is_error_frame");
    put_u8(&w, 0xC2);
    put_key(&w, "channel");
    put_u8(&w, 0xC0);
    put_key(&w, "dlc");
    put_uint(&w, f->dlc);
    put_key(&w, "data");
    put_u8(&w, 0xC4);
    put_u8(&w, f->dlc);
    put(&w, f->data, f->dlc);
    put_key(&w, "is_fd");
    put_u8(&w, 0xC2);
    put_key(&w, "bitrate_switch");
    put_u8(&w, 0xC2);
    put_key(&w, "error_state_indicator");
    put_u8(&w, 0xC2);
    return w.overflow ? 0 : w.n;
}

typedef struct {
    const uint8_t *p;
    size_t n, i;
} rbuf_t;

enum { V_NIL, V_BOOL, V_UINT, V_NINT, V_FLOAT, V_STR, V_BIN, V_ARRAY };

typedef struct {
    int t;
    uint64_t u;          /* V_BOOL, V_UINT; V_ARRAY: element count */
    int64_t s;           /* V_NINT (< 0) */
    double d;            /* V_FLOAT */
    const uint8_t *ptr;  /* V_STR, V_BIN */
    size_t len;
} val_t;

static int take(rbuf_t *r, size_t k, const uint8_t **out)
{
    if (r->n - r->i < k) return -1;
    *out = r->p + r->i;
    r->i += k;
    return 0;
}

static int take_be(rbuf_t *r, size_t k, uint64_t *v)
{
    const uint8_t *q;
    size_t i;
    if (take(r, k, &q) != 0) return -1;
    *v = 0;
    for (i = 0; i < k; i++) *v = (*v << 8) | q[i];
    return 0;
}

static void set_signed(val_t *v, uint64_t raw, unsigned bits)
{
    uint64_t sign = (uint64_t)1 << (bits - 1u);
    if ((raw & sign) == 0) {
        v->t = V_UINT;
        v->u = raw;
    } else {
        /* two's complement of a `bits`-wide value: -(2^bits - raw), without overflow */
        uint64_t mag = (bits == 64u) ? (~raw + 1u) : (((uint64_t)1 << bits) - raw);
        v->t = V_NINT;
        v->s = (mag == sign && bits == 64u) ? INT64_MIN : -(int64_t)mag;
    }
}

/* Reads one value of a simple type; for arrays only the header (v->u = count). */
static int read_val(rbuf_t *r, val_t *v)
{
    const uint8_t *q;
    uint64_t x;
    uint8_t b;
    size_t k = 0;
    memset(v, 0, sizeof *v);
    if (take(r, 1, &q) != 0) return -1;
    b = q[0];
    if (b <= 0x7Fu) { v->t = V_UINT; v->u = b; return 0; }
    if (b >= 0xE0u) { v->t = V_NINT; v->s = (int64_t)b - 256; return 0; }
    if ((b & 0xE0u) == 0xA0u) { v->t = V_STR; v->len = b & 0x1Fu; return take(r, v->len, &v->ptr); }
    if ((b & 0xF0u) == 0x90u) { v->t = V_ARRAY; v->u = b & 0x0Fu; return 0; }
    switch (b) {
    case 0xC0: v->t = V_NIL; return 0;
    case 0xC2: v->t = V_BOOL; v->u = 0; return 0;
    case 0xC3: v->t = V_BOOL; v->u = 1; return 0;
    case 0xC4: case 0xD9: k = 1; break;
    case 0xC5: case 0xDA: k = 2; break;
    case 0xC6: case 0xDB: k = 4; break;
    case 0xCA: {
        uint32_t u32;
        float fl;
        if (take_be(r, 4, &x) != 0) return -1;
        u32 = (uint32_t)x;
        memcpy(&fl, &u32, sizeof fl);
        v->t = V_FLOAT;
        v->d = (double)fl;
        return 0;
    }
    case 0xCB:
        if (take_be(r, 8, &x) != 0) return -1;
        memcpy(&v->d, &x, sizeof v->d);
        v->t = V_FLOAT;
        return 0;
    case 0xCC: case 0xCD: case 0xCE: case 0xCF:
        if (take_be(r, (size_t)1 << (b - 0xCCu), &x) != 0) return -1;
        v->t = V_UINT;
        v->u = x;
        return 0;
    case 0xD0: case 0xD1: case 0xD2: case 0xD3: {
        size_t nb = (size_t)1 << (b - 0xD0u);
        if (take_be(r, nb, &x) != 0) return -1;
        set_signed(v, x, (unsigned)(nb * 8u));
        return 0;
    }
    case 0xDC: case 0xDD:
        if (take_be(r, b == 0xDC ? 2u : 4u, &x) != 0) return -1;
        v->t = V_ARRAY;
        v->u = x;
        return 0;
    default:
        return -1; /* maps, ext types, 0xC1: not part of a python-can frame */
    }
    /* str8/16/32, bin8/16/32 */
    if (take_be(r, k, &x) != 0) return -1;
    v->t = (b == 0xC4 || b == 0xC5 || b == 0xC6) ? V_BIN : V_STR;
    if (x > (uint64_t)(r->n - r->i)) return -1;
    v->len = (size_t)x;
    return take(r, v->len, &v->ptr);
}

static int as_flag(const val_t *v, int *out)
{
    switch (v->t) {
    case V_BOOL: case V_UINT: *out = v->u != 0; return 0;
    case V_NINT: *out = 1; return 0;
    case V_NIL: *out = 0; return 0;
    default: return -1;
    }
}

static int key_is(const val_t *k, const char *name)
{
    size_t n = strlen(name);
    return k->len == n && memcmp(k->ptr, name, n) == 0;
}

int mehas_udp_decode(const uint8_t *buf, size_t len, mehas_udp_msg_t *m)
{
    rbuf_t r;
    const uint8_t *q;
    uint64_t count, e;
    int have_id = 0, have_dlc = 0;

    memset(m, 0, sizeof *m);
    if (buf == NULL) return -1;
    r.p = buf;
    r.n = len;
    r.i = 0;
    if (take(&r, 1, &q) != 0) return -1;
    if ((q[0] & 0xF0u) == 0x80u) count = q[0] & 0x0Fu;
    else if (q[0] == 0xDE) { if (take_be(&r, 2, &count) != 0) return -1; }
    else if (q[0] == 0xDF) { if (take_be(&r, 4, &count) != 0) return -1; }
    else return -1;

    /* every entry takes at least 2 bytes, so the loop is bounded by len */
    for (e = 0; e < count; e++) {
        val_t k, v;
        if (read_val(&r, &k) != 0 || k.t != V_STR) return -1;
        if (read_val(&r, &v) != 0) return -1;
        if (v.t == V_ARRAY) {
            uint64_t j;
            if (!key_is(&k, "data") || v.u > sizeof m->data) return -1;
            for (j = 0; j < v.u; j++) {
                val_t el;
                if (read_val(&r, &el) != 0 || el.t != V_UINT || el.u > 0xFFu) return -1;
                m->data[j] = (uint8_t)el.u;
            }
            m->data_len = (size_t)v.u;
            continue;
        }
        if (key_is(&k, "timestamp")) {
            if (v.t == V_FLOAT) m->timestamp = v.d;
            else if (v.t == V_UINT) m->timestamp = (double)v.u;
            else if (v.t == V_NINT) m->timestamp = (double)v.s;
            else if (v.t == V_NIL) m->timestamp = 0.0;
            else return -1;
        } else if (key_is(&k, "arbitration_id")) {
            if (v.t != V_UINT || v.u > 0xFFFFFFFFu) return -1;
            m->arbitration_id = (uint32_t)v.u;
            have_id = 1;
        } else if (key_is(&k, "dlc")) {
            if (v.t == V_NIL) continue;
            if (v.t != V_UINT) return -1;
            m->dlc = v.u;
            have_dlc = 1;
        } else if (key_is(&k, "data")) {
            if (v.t == V_NIL) {
                m->data_len = 0;
            } else if (v.t == V_BIN) {
                if (v.len > sizeof m->data) return -1;
                if (v.len) memcpy(m->data, v.ptr, v.len);
                m->data_len = v.len;
            } else {
                return -1;
            }
        } else if (key_is(&k, "is_extended_id")) {
            if (as_flag(&v, &m->is_extended_id) != 0) return -1;
        } else if (key_is(&k, "is_remote_frame")) {
            if (as_flag(&v, &m->is_remote_frame) != 0) return -1;
        } else if (key_is(&k, "is_error_frame")) {
            if (as_flag(&v, &m->is_error_frame) != 0) return -1;
        } else if (key_is(&k, "is_fd")) {
            if (as_flag(&v, &m->is_fd) != 0) return -1;
        } else if (key_is(&k, "bitrate_switch")) {
            if (as_flag(&v, &m->bitrate_switch) != 0) return -1;
        } else if (key_is(&k, "error_state_indicator")) {
            if (as_flag(&v, &m->error_state_indicator) != 0) return -1;
        }
        /* "channel" and unknown keys: any simple value, ignored */
    }
    if (r.i != r.n) return -1; /* trailing bytes */
    if (!have_id) return -1;
    if (m->is_extended_id ? m->arbitration_id >= 0x20000000u : m->arbitration_id >= 0x800u) return -1;
    if (!have_dlc) m->dlc = m->data_len;
    if (!m->is_remote_frame && m->dlc != (uint64_t)m->data_len) return -1;
    return 0;
}

int mehas_udp_to_frame(const mehas_udp_msg_t *m, mehas_frame_t *f)
{
    if (m->is_extended_id || m->is_remote_frame || m->is_error_frame || m->is_fd) return 0;
    if (m->dlc > 8u || m->data_len > 8u) return 0;
    memset(f, 0, sizeof *f);
    f->id = m->arbitration_id;
    f->dlc = (uint8_t)m->dlc;
    memcpy(f->data, m->data, m->data_len);
    return 1;
}

/* An error frame (SocketCAN's layout: error class in the id, details in data[1]) -> the
 * controller state it reports, or -1 when it says nothing about the state. */
int mehas_bus_error_state(uint32_t err_class, const uint8_t *data, size_t len)
{
    if (err_class & CAN_ERR_BUSOFF) return MEHAS_BUS_STATE_OFF;
    if (err_class & CAN_ERR_RESTARTED) return MEHAS_BUS_STATE_ACTIVE;
    if ((err_class & CAN_ERR_CRTL) && len > 1u) {
        if (data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE)) return MEHAS_BUS_STATE_PASSIVE;
#ifdef CAN_ERR_CRTL_ACTIVE
        if (data[1] & CAN_ERR_CRTL_ACTIVE) return MEHAS_BUS_STATE_ACTIVE;
#endif
    }
    return -1;
}

static void note_error_frame(mehas_bus_t *bus, uint32_t err_class, const uint8_t *data, size_t len)
{
    int st = mehas_bus_error_state(err_class, data, len);
    bus->rx_error_frames++;
    if (st >= 0) bus->can_state = (uint8_t)st;
}

/* ---- open / close ---------------------------------------------------------------------------- */

static void bus_reset(mehas_bus_t *b)
{
    memset(b, 0, sizeof *b);
    b->rx_fd = -1;
    b->tx_fd = -1;
}

void mehas_bus_close(mehas_bus_t *bus)
{
    if (bus == NULL) return;
    if (bus->tx_fd >= 0 && bus->tx_fd != bus->rx_fd) (void)close(bus->tx_fd);
    if (bus->rx_fd >= 0) (void)close(bus->rx_fd);
    bus->rx_fd = -1;
    bus->tx_fd = -1;
}

static int open_socketcan(mehas_bus_t *bus, const mehas_bus_addr_t *addr, const mehas_bus_filter_t *filters,
                          size_t n_filters, char *err, size_t el)
{
    struct sockaddr_can sa;
    unsigned idx;
    int s, one = 1, e;

    s = socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
    if (s < 0) {
        e = errno;
        seterr(err, el, "%s: socket: %s%s", bus->label, strerror(e),
               e == EAFNOSUPPORT ? " (this kernel has no SocketCAN; use a udp bus)" : "");
        return -1;
    }
    idx = if_nametoindex(addr->name);
    if (idx == 0) {
        e = errno;
        seterr(err, el, "%s: no such interface (%s)", bus->label, strerror(e));
        (void)close(s);
        return -1;
    }
    if (n_filters > 0) {
        struct can_filter cf[MEHAS_BUS_MAX_FILTERS];
        size_t i;
        for (i = 0; i < n_filters; i++) {
            uint32_t m = filters[i].mask & CAN_SFF_MASK;
            cf[i].can_id = filters[i].id & m;
            cf[i].can_mask = m | CAN_EFF_FLAG | CAN_RTR_FLAG; /* standard data frames only */
        }
        if (setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, cf, (socklen_t)(n_filters * sizeof cf[0])) != 0) {
            e = errno;
            seterr(err, el, "%s: setsockopt(CAN_RAW_FILTER): %s", bus->label, strerror(e));
            (void)close(s);
            return -1;
        }
    }
#ifdef SO_RXQ_OVFL
    (void)setsockopt(s, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one); /* best effort */
#endif
    {
        /* error frames: bus-off, controller (error-passive / back to active), restarted */
        can_err_mask_t em = CAN_ERR_BUSOFF | CAN_ERR_CRTL | CAN_ERR_RESTARTED;
        if (setsockopt(s, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &em, sizeof em) != 0) {
            e = errno;
            seterr(err, el, "%s: setsockopt(CAN_RAW_ERR_FILTER): %s", bus->label, strerror(e));
            (void)close(s);
            return -1;
        }
    }
    (void)one;
    memset(&sa, 0, sizeof sa);
    sa.can_family = AF_CAN;
    sa.can_ifindex = (int)idx;
    if (bind(s, (struct sockaddr *)&sa, sizeof sa) != 0) {
        e = errno;
        seterr(err, el, "%s: bind: %s", bus->label, strerror(e));
        (void)close(s);
        return -1;
    }
    bus->rx_fd = s;
    bus->tx_fd = s;
    return 0;
}

static void set_rcvbuf(int s, int bytes)
{
#ifdef SO_RCVBUFFORCE
    if (setsockopt(s, SOL_SOCKET, SO_RCVBUFFORCE, &bytes, sizeof bytes) == 0) return; /* needs CAP_NET_ADMIN */
#endif
    (void)setsockopt(s, SOL_SOCKET, SO_RCVBUF, &bytes, sizeof bytes);
}

static int open_udp(mehas_bus_t *bus, const mehas_bus_addr_t *addr, char *err, size_t el)
{
    struct sockaddr_in grp, local;
    struct ip_mreq mreq;
    socklen_t sl;
    int rx = -1, tx = -1, one = 1, zero = 0, e;
    unsigned char ttl = 0, loop = 1;
    const char *what;

    memset(&grp, 0, sizeof grp);
    grp.sin_family = AF_INET;
    grp.sin_port = htons(addr->port);
    if (inet_pton(AF_INET, addr->name, &grp.sin_addr) != 1 ||
        (ntohl(grp.sin_addr.s_addr) & 0xF0000000u) != 0xE0000000u || addr->port == 0) {
        seterr(err, el, "%s: not an IPv4 multicast group and port", bus->label);
        return -1;
    }

    /* receive socket: shared port (python-can and other mehas processes bind it too) */
    what = "socket";
    rx = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (rx < 0) goto fail;
    what = "setsockopt(SO_REUSEADDR)";
    if (setsockopt(rx, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) != 0) goto fail;
    what = "setsockopt(SO_REUSEPORT)";
    if (setsockopt(rx, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one) != 0) goto fail;
#ifdef IP_MULTICAST_ALL
    /* only our group: without this a socket bound to the port also gets other groups joined on
     * the host (e.g. an I/O bus on another group with the same port) */
    (void)setsockopt(rx, IPPROTO_IP, IP_MULTICAST_ALL, &zero, sizeof zero);
#endif
    /* 4 MB: about 5000 queued frames (each datagram costs ~800 bytes of buffer), half a second at
     * the full rate of a 1 Mbit/s CAN bus, so a host scheduling stall drops nothing */
    set_rcvbuf(rx, 4 << 20);
    /* bind to the group address (filters by destination), fall back to INADDR_ANY */
    what = "bind";
    if (bind(rx, (struct sockaddr *)&grp, sizeof grp) != 0) {
        memset(&local, 0, sizeof local);
        local.sin_family = AF_INET;
        local.sin_addr.s_addr = htonl(INADDR_ANY);
        local.sin_port = grp.sin_port;
        if (bind(rx, (struct sockaddr *)&local, sizeof local) != 0) goto fail;
    }
    memset(&mreq, 0, sizeof mreq);
    mreq.imr_multiaddr = grp.sin_addr;
    mreq.imr_interface.s_addr = htonl(INADDR_ANY);
    what = "setsockopt(IP_ADD_MEMBERSHIP)";
    if (setsockopt(rx, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq) != 0) goto fail;

    /* transmit socket: its own ephemeral port identifies our frames on receive. Bound without
     * SO_REUSEADDR so the kernel picks a port nobody else holds; SO_REUSEADDR is set only
     * afterwards so that a later python-can/mehas bus on that port number can still bind it. */
    what = "socket";
    tx = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (tx < 0) goto fail;
    memset(&local, 0, sizeof local);
    local.sin_family = AF_INET;
    local.sin_addr.s_addr = htonl(INADDR_ANY);
    local.sin_port = 0;
    what = "bind (transmit socket)";
    if (bind(tx, (struct sockaddr *)&local, sizeof local) != 0) goto fail;
    sl = sizeof local;
    what = "getsockname";
    if (getsockname(tx, (struct sockaddr *)&local, &sl) != 0) goto fail;
    (void)setsockopt(tx, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
#ifdef IP_MULTICAST_ALL
    (void)setsockopt(tx, IPPROTO_IP, IP_MULTICAST_ALL, &zero, sizeof zero);
#endif
    what = "setsockopt(IP_MULTICAST_TTL)";
    if (setsockopt(tx, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl) != 0) goto fail;
    what = "setsockopt(IP_MULTICAST_LOOP)";
    if (setsockopt(tx, IPPROTO_IP, IP_MULTICAST_LOOP, &loop, sizeof loop) != 0) goto fail;
    what = "connect";
    if (connect(tx, (struct sockaddr *)&grp, sizeof grp) != 0) goto fail;

    bus->rx_fd = rx;
    bus->tx_fd = tx;
    bus->own_port = ntohs(local.sin_port);
    return 0;

fail:
    e = errno;
    seterr(err, el, "%s: %s: %s%s", bus->label, what, strerror(e),
           (e == ENODEV || e == ENETUNREACH)
               ? " (no multicast route: run inside tools/netns-run.sh, or ip route add 224.0.0.0/4 dev lo)"
               : "");
    if (rx >= 0) (void)close(rx);
    if (tx >= 0) (void)close(tx);
    return -1;
}

int mehas_bus_open(mehas_bus_t *bus, const mehas_bus_addr_t *addr, const mehas_bus_filter_t *filters,
                   size_t n_filters, char *err, size_t err_len)
{
    int r;
    if (bus == NULL || addr == NULL) {
        seterr(err, err_len, "mehas_bus_open: no bus or address");
        return -1;
    }
    bus_reset(bus);
    mehas_bus_format(addr, bus->label, sizeof bus->label);
    if (n_filters > MEHAS_BUS_MAX_FILTERS || (n_filters > 0 && filters == NULL)) {
        seterr(err, err_len, "%s: %zu filters (at most %d)", bus->label, n_filters, MEHAS_BUS_MAX_FILTERS);
        return -1;
    }
    if (addr->name[0] == '\0' || memchr(addr->name, '\0', sizeof addr->name) == NULL) {
        seterr(err, err_len, "mehas_bus_open: empty or unterminated address");
        return -1;
    }
    if (addr->kind == MEHAS_BUS_SOCKETCAN) {
        r = open_socketcan(bus, addr, filters, n_filters, err, err_len);
    } else if (addr->kind == MEHAS_BUS_UDP) {
        r = open_udp(bus, addr, err, err_len);
    } else {
        seterr(err, err_len, "mehas_bus_open: unknown bus kind %d", (int)addr->kind);
        return -1;
    }
    if (r != 0) {
        bus_reset(bus);
        mehas_bus_format(addr, bus->label, sizeof bus->label);
        return -1;
    }
    bus->kind = addr->kind;
    bus->n_filters = n_filters;
    if (n_filters > 0) memcpy(bus->filters, filters, n_filters * sizeof filters[0]);
    return 0;
}

/* ---- send / receive ---------------------------------------------------------------------------- */

int mehas_bus_send(mehas_bus_t *bus, const mehas_frame_t *f)
{
    ssize_t n;
    if (bus == NULL || f == NULL) return -EINVAL;
    if (bus->tx_fd < 0) return -EBADF;
    if (f->id > 0x7FFu || f->dlc > 8u) return -EINVAL;
    if (bus->kind == MEHAS_BUS_SOCKETCAN) {
        struct can_frame cf;
        memset(&cf, 0, sizeof cf);
        cf.can_id = f->id;
        cf.len = f->dlc;
        memcpy(cf.data, f->data, f->dlc);
        do n = write(bus->tx_fd, &cf, sizeof cf); while (n < 0 && errno == EINTR);
        if (n < 0) return -errno;
        return (size_t)n == sizeof cf ? 0 : -EIO;
    } else {
        uint8_t buf[MEHAS_UDP_ENCODED_MAX];
        size_t len = mehas_udp_encode(f, realtime_s(), buf, sizeof buf);
        if (len == 0) return -EINVAL;
        do n = send(bus->tx_fd, buf, len, 0); while (n < 0 && errno == EINTR);
        if (n < 0) return -errno;
        return (size_t)n == len ? 0 : -EIO;
    }
}

/* One non-blocking read: 1 frame, 0 nothing queued, 2 consumed something that is not for us,
 * -errno on error. */
static int read_one(mehas_bus_t *bus, mehas_frame_t *f)
{
    ssize_t n;
    if (bus->kind == MEHAS_BUS_SOCKETCAN) {
        struct can_frame cf;
        struct iovec iov;
        struct msghdr mh;
        struct cmsghdr *c;
        union {
            char buf[CMSG_SPACE(sizeof(uint32_t))];
            struct cmsghdr align;
        } ctrl;
        iov.iov_base = &cf;
        iov.iov_len = sizeof cf;
        memset(&mh, 0, sizeof mh);
        mh.msg_iov = &iov;
        mh.msg_iovlen = 1;
        mh.msg_control = ctrl.buf;
        mh.msg_controllen = sizeof ctrl.buf;
        n = recvmsg(bus->rx_fd, &mh, MSG_DONTWAIT);
        if (n < 0) return (errno == EAGAIN || errno == EWOULDBLOCK) ? 0 : (errno == EINTR ? 2 : -errno);
        for (c = CMSG_FIRSTHDR(&mh); c != NULL; c = CMSG_NXTHDR(&mh, c)) {
#ifdef SO_RXQ_OVFL
            if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL &&
                c->cmsg_len >= CMSG_LEN(sizeof(uint32_t))) {
                uint32_t drops;
                memcpy(&drops, CMSG_DATA(c), sizeof drops);
                /* the kernel's running count for this socket, as of when this frame was
                 * queued: drops show up with the first frame queued after them */
                bus->rx_overruns = drops;
            }
#endif
        }
        if ((size_t)n == sizeof cf && (cf.can_id & CAN_ERR_FLAG) != 0) {
            note_error_frame(bus, cf.can_id & CAN_ERR_MASK, cf.data, cf.len > 8u ? 8u : cf.len);
            return 2;
        }
        if ((size_t)n != sizeof cf || (cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0 ||
            cf.len > 8u) {
            bus->rx_extended++;
            return 2;
        }
        if (!mehas_bus_filter_pass(bus->filters, bus->n_filters, cf.can_id & CAN_SFF_MASK)) return 2;
        memset(f, 0, sizeof *f);
        f->id = cf.can_id & CAN_SFF_MASK;
        f->dlc = cf.len;
        memcpy(f->data, cf.data, cf.len);
        return 1;
    } else {
        uint8_t buf[MEHAS_UDP_MAX_DATAGRAM];
        struct sockaddr_in src;
        socklen_t sl = sizeof src;
        mehas_udp_msg_t m;
        memset(&src, 0, sizeof src);
        n = recvfrom(bus->rx_fd, buf, sizeof buf, MSG_DONTWAIT | MSG_TRUNC, (struct sockaddr *)&src, &sl);
        if (n < 0) return (errno == EAGAIN || errno == EWOULDBLOCK) ? 0 : (errno == EINTR ? 2 : -errno);
        if (src.sin_family == AF_INET && ntohs(src.sin_port) == bus->own_port) return 2; /* our own */
        if ((size_t)n > sizeof buf || mehas_udp_decode(buf, (size_t)n, &m) != 0) {
            bus->rx_malformed++;
            return 2;
        }
        if (m.is_error_frame) {
            /* python-can carries SocketCAN's error-frame layout; on the user-space bus an error
             * frame stands for this controller's state change (fault injection in tests) */
            note_error_frame(bus, m.arbitration_id & CAN_ERR_MASK, m.data, m.data_len);
            return 2;
        }
        if (!mehas_udp_to_frame(&m, f)) {
            bus->rx_extended++;
            return 2;
        }
        if (!mehas_bus_filter_pass(bus->filters, bus->n_filters, f->id)) return 2;
        return 1;
    }
}

int mehas_bus_recv(mehas_bus_t *bus, mehas_frame_t *f, int timeout_ms, uint64_t *rx_time_us)
{
    uint64_t deadline = 0;
    unsigned skips = 0;
    if (bus == NULL || f == NULL) return -EINVAL;
    if (bus->rx_fd < 0) return -EBADF;
    if (timeout_ms > 0) deadline = mehas_mono_us() + (uint64_t)timeout_ms * 1000u;
    for (;;) {
        struct pollfd pfd;
        int wait_ms, pr;
        int r = read_one(bus, f);
        if (r == 1) {
            if (rx_time_us) *rx_time_us = mehas_mono_us();
            return 1;
        }
        if (r < 0) return r;
        if (r == 2) {
            /* skipped a datagram: keep reading, but never past the deadline */
            skips++;
            if (timeout_ms == 0 && skips >= 4096u) return 0;
            if (timeout_ms > 0 && (skips & 63u) == 0 && mehas_mono_us() >= deadline) return 0;
            continue;
        }
        if (timeout_ms == 0) return 0;
        if (timeout_ms < 0) {
            wait_ms = -1;
        } else {
            uint64_t now = mehas_mono_us();
            if (now >= deadline) return 0;
            wait_ms = (int)((deadline - now + 999u) / 1000u);
        }
        pfd.fd = bus->rx_fd;
        pfd.events = POLLIN;
        pfd.revents = 0;
        pr = poll(&pfd, 1, wait_ms);
        if (pr < 0) return -errno;
        if (pr == 0 && timeout_ms > 0 && mehas_mono_us() >= deadline) return 0;
        if (pfd.revents & POLLNVAL) return -EBADF;
    }
}

int mehas_bus_send_wait(mehas_bus_t *bus, const mehas_frame_t *f)
{
    int rc, tries = 0;
    /* a full transmit queue (ENOBUFS on vcan) is transient: retry for up to ~4 ms */
    while ((rc = mehas_bus_send(bus, f)) == -ENOBUFS && tries++ < 200) {
        struct timespec ts = {0, 20000};
        nanosleep(&ts, NULL);
    }
    return rc;
}
