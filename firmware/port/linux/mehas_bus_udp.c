/* mehas_bus_udp.c - the UDP multicast transport of mehas_bus.h, in python-can's udp_multicast
 * wire format (one msgpack map per datagram), and that format's encoder and bounded decoder
 * (mehas_bus_internal.h). Receive filters run in user space (mehas_bus.c).
 *
 * Why a codec of its own and not Debian's msgpack-c (libmsgpack-dev): the frame is one fixed
 * map of 11 simple entries, so the encoder is ~60 lines and the decoder ~200; both work in the
 * caller's buffers and never allocate, which the node's real-time receive path needs (it runs
 * with mlockall and SCHED_FIFO). msgpack-c's unpacker builds its object tree in a msgpack_zone
 * that it mallocs (msgpack_unpack_next allocates a chunk per message; the library has no
 * allocator hook), accepts the whole msgpack grammar (nested maps, ext types) that a python-can
 * frame never uses and that we would reject afterwards anyway, and, as a prebuilt library, is
 * not instrumented when the fuzz harnesses (tests/fuzz/fuzz_udp_frame.c, make fuzz) run this
 * decoder under ASan/UBSan with coverage. Its packer could encode without allocating (a write
 * callback into a fixed buffer), but a codec split across two implementations would be harder
 * to check against python-can than one. */
#define _GNU_SOURCE

#include "mehas_bus.h"
#include "mehas_bus_internal.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <unistd.h>

#include <linux/can.h>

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

/* ---- the transport ---------------------------------------------------------------------- */

static void set_rcvbuf(int s, int bytes)
{
#ifdef SO_RCVBUFFORCE
    if (setsockopt(s, SOL_SOCKET, SO_RCVBUFFORCE, &bytes, sizeof bytes) == 0) return; /* needs CAP_NET_ADMIN */
#endif
    (void)setsockopt(s, SOL_SOCKET, SO_RCVBUF, &bytes, sizeof bytes);
}

static int udp_open(mehas_bus_t *bus, const mehas_bus_addr_t *addr, const mehas_bus_filter_t *filters, size_t n_filters,
                    char *err, size_t el)
{
    struct sockaddr_in grp, local;
    struct ip_mreq mreq;
    socklen_t sl;
    int rx = -1, tx = -1, one = 1, zero = 0, e;
    unsigned char ttl = 0, loop = 1;
    const char *what;

    (void)filters; /* user-space filters: mehas_bus_open keeps them in bus->filters */
    (void)n_filters;

    memset(&grp, 0, sizeof grp);
    grp.sin_family = AF_INET;
    grp.sin_port = htons(addr->port);
    if (inet_pton(AF_INET, addr->name, &grp.sin_addr) != 1 ||
        (ntohl(grp.sin_addr.s_addr) & 0xF0000000u) != 0xE0000000u || addr->port == 0) {
        mehas_bus_seterr(err, el, "%s: not an IPv4 multicast group and port", bus->label);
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
    mehas_bus_seterr(err, el, "%s: %s: %s%s", bus->label, what, strerror(e),
           (e == ENODEV || e == ENETUNREACH)
               ? " (no multicast route: run inside tools/netns-run.sh, or ip route add 224.0.0.0/4 dev lo)"
               : "");
    if (rx >= 0) (void)close(rx);
    if (tx >= 0) (void)close(tx);
    return -1;
}

static int udp_send(mehas_bus_t *bus, const mehas_frame_t *f)
{
    ssize_t n;
    uint8_t buf[MEHAS_UDP_ENCODED_MAX];
    size_t len = mehas_udp_encode(f, mehas_realtime_s(), buf, sizeof buf);
    if (len == 0) return -EINVAL;
    do n = send(bus->tx_fd, buf, len, 0); while (n < 0 && errno == EINTR);
    if (n < 0) return -errno;
    return (size_t)n == len ? 0 : -EIO;
}

/* One non-blocking read (mehas_bus_transport_t.read). */
static int udp_read(mehas_bus_t *bus, mehas_frame_t *f)
{
    ssize_t n;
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
        mehas_bus_note_error_frame(bus, m.arbitration_id & CAN_ERR_MASK, m.data, m.data_len);
        return 2;
    }
    if (!mehas_udp_to_frame(&m, f)) {
        bus->rx_extended++;
        return 2;
    }
    if (!mehas_bus_filter_pass(bus->filters, bus->n_filters, f->id)) return 2;
    return 1;
}

const mehas_bus_transport_t mehas_bus_transport_udp = {udp_open, udp_send, udp_read};
