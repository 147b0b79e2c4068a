/* mehas_bus.c - classic CAN buses for Linux host programs (see mehas_bus.h): bus-spec parsing,
 * receive filters, error-frame state, and open/send/receive dispatched to the transport
 * (mehas_bus_transport_t, mehas_bus_internal.h): SocketCAN in mehas_bus_socketcan.c, python-can's
 * udp_multicast in mehas_bus_udp.c. The clocks and scheduling are in mehas_host.c. */
#define _GNU_SOURCE

#include "mehas_bus.h"
#include "mehas_bus_internal.h"

#include <arpa/inet.h>
#include <errno.h>
#include <net/if.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/error.h>

#define UDP_DEFAULT_GROUP "239.74.163.2"
#define UDP_DEFAULT_PORT 43113u
#define SPEC_MAX 256

/* ---- small helpers ---------------------------------------------------------------------- */

void mehas_bus_seterr(char *err, size_t len, const char *fmt, ...)
{
    va_list ap;
    if (err == NULL || len == 0) return;
    va_start(ap, fmt);
    (void)vsnprintf(err, len, fmt, ap);
    va_end(ap);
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
        mehas_bus_seterr(err, el, "bus spec '%s': empty interface name", spec);
        return -1;
    }
    if (n >= IFNAMSIZ) {
        mehas_bus_seterr(err, el, "bus spec '%s': interface name '%s' too long (at most %d characters)", spec, s,
               IFNAMSIZ - 1);
        return -1;
    }
    for (i = 0; i < n; i++) {
        unsigned char ch = (unsigned char)s[i];
        if (ch <= ' ' || ch == '/' || ch == ':' || ch >= 0x7F) {
            mehas_bus_seterr(err, el, "bus spec '%s': bad interface name '%s'", spec, s);
            return -1;
        }
    }
    if (strcmp(s, ".") == 0 || strcmp(s, "..") == 0) {
        mehas_bus_seterr(err, el, "bus spec '%s': bad interface name '%s'", spec, s);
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
    mehas_bus_seterr(err, el, "bus spec '%s': bad port '%s' (expected 1..65535)", spec, s);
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
        mehas_bus_seterr(err, el, "bus spec '%s': empty multicast group", spec);
        return -1;
    }
    if (glen >= sizeof grp) glen = sizeof grp - 1;
    memcpy(grp, s, glen);
    grp[glen] = '\0';
    if (inet_pton(AF_INET, grp, &in) != 1) {
        mehas_bus_seterr(err, el, "bus spec '%s': bad multicast group '%s' (expected an IPv4 address in 224.0.0.0/4)",
               spec, grp);
        return -1;
    }
    h = ntohl(in.s_addr);
    if ((h & 0xF0000000u) != 0xE0000000u) {
        mehas_bus_seterr(err, el, "bus spec '%s': '%s' is not an IPv4 multicast group (224.0.0.0/4)", spec, grp);
        return -1;
    }
    if (colon && parse_port(spec, colon + 1, &port, err, el) != 0) return -1;
    memset(a, 0, sizeof *a);
    a->kind = MEHAS_BUS_UDP;
    if (inet_ntop(AF_INET, &in, a->name, sizeof a->name) == NULL) {
        mehas_bus_seterr(err, el, "bus spec '%s': bad multicast group '%s'", spec, grp);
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
            mehas_bus_seterr(err, el, "bus spec '%s': unknown transport '%s' (expected socketcan:IFACE or "
                   "udp[:GROUP[:PORT]]; for an interface write socketcan:%s)", spec, s, s);
        else
            mehas_bus_seterr(err, el, "bus spec '%s': unknown transport '%.*s' (expected socketcan:IFACE or "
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
            mehas_bus_seterr(err, el, "bus spec '%s': no default I/O port after 65535; give io=GROUP:PORT", spec);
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
            mehas_bus_seterr(err, el, "bus spec '%s': interface '%s' has no trailing number, so there is no default "
                   "I/O bus; give io=IFACE", spec, field->name);
            return -1;
        }
        if (nd > 9) {
            mehas_bus_seterr(err, el, "bus spec '%s': interface number too long; give io=IFACE", spec);
            return -1;
        }
        for (i = d; i < n; i++) v = v * 10u + (unsigned long)(field->name[i] - '0');
        w = snprintf(out, sizeof out, "%.*s%0*lu", (int)d, field->name, (int)nd, v + 1u);
        if (w < 0 || (size_t)w >= IFNAMSIZ) {
            mehas_bus_seterr(err, el, "bus spec '%s': default I/O interface '%s' too long; give io=IFACE", spec, out);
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
        mehas_bus_seterr(err, err_len, "empty bus spec (expected socketcan:IFACE or udp[:GROUP[:PORT]], optionally ,io=IOBUS)");
        return -1;
    }
    n = strlen(spec);
    if (n >= sizeof buf) {
        mehas_bus_seterr(err, err_len, "bus spec too long (%zu characters)", n);
        return -1;
    }
    {
        /* every message below quotes the spec: a control character in it would break the
         * one-line message (a newline would split it), so it is refused first, by position */
        size_t k;
        for (k = 0; k < n; k++) {
            unsigned char ch = (unsigned char)spec[k];
            if (ch < 0x20u || ch == 0x7Fu) {
                mehas_bus_seterr(err, err_len, "bus spec has a control character (0x%02X) at offset %zu", (unsigned)ch, k);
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
            mehas_bus_seterr(err, err_len, "bus spec '%s': only one option (io=IOBUS) is allowed", spec);
            return -1;
        }
        if (strncmp(opt, "io=", 3) != 0) {
            mehas_bus_seterr(err, err_len, "bus spec '%s': unknown option '%s' (expected io=IOBUS)", spec, opt);
            return -1;
        }
        v = opt + 3;
        if (v[0] == '\0') {
            mehas_bus_seterr(err, err_len, "bus spec '%s': empty io= value", spec);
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
        mehas_bus_seterr(err, err_len, "bus spec '%s': the I/O bus is the field bus", spec);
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

/* ---- error frames ------------------------------------------------------------------------- */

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

void mehas_bus_note_error_frame(mehas_bus_t *bus, uint32_t err_class, const uint8_t *data, size_t len)
{
    int st = mehas_bus_error_state(err_class, data, len);
    bus->rx_error_frames++;
    if (st >= 0) bus->can_state = (uint8_t)st;
}

/* ---- open / close ---------------------------------------------------------------------------- */

static const mehas_bus_transport_t *transport_of(mehas_bus_kind_t kind)
{
    if (kind == MEHAS_BUS_SOCKETCAN) return &mehas_bus_transport_socketcan;
    if (kind == MEHAS_BUS_UDP) return &mehas_bus_transport_udp;
    return NULL;
}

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

int mehas_bus_open(mehas_bus_t *bus, const mehas_bus_addr_t *addr, const mehas_bus_filter_t *filters,
                   size_t n_filters, char *err, size_t err_len)
{
    const mehas_bus_transport_t *tr;
    int r;
    if (bus == NULL || addr == NULL) {
        mehas_bus_seterr(err, err_len, "mehas_bus_open: no bus or address");
        return -1;
    }
    bus_reset(bus);
    mehas_bus_format(addr, bus->label, sizeof bus->label);
    if (n_filters > MEHAS_BUS_MAX_FILTERS || (n_filters > 0 && filters == NULL)) {
        mehas_bus_seterr(err, err_len, "%s: %zu filters (at most %d)", bus->label, n_filters, MEHAS_BUS_MAX_FILTERS);
        return -1;
    }
    if (addr->name[0] == '\0' || memchr(addr->name, '\0', sizeof addr->name) == NULL) {
        mehas_bus_seterr(err, err_len, "mehas_bus_open: empty or unterminated address");
        return -1;
    }
    tr = transport_of(addr->kind);
    if (tr == NULL) {
        mehas_bus_seterr(err, err_len, "mehas_bus_open: unknown bus kind %d", (int)addr->kind);
        return -1;
    }
    r = tr->open(bus, addr, filters, n_filters, err, err_len);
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
    const mehas_bus_transport_t *tr;
    if (bus == NULL || f == NULL) return -EINVAL;
    if (bus->tx_fd < 0) return -EBADF;
    if (f->id > 0x7FFu || f->dlc > 8u) return -EINVAL;
    tr = transport_of(bus->kind);
    return tr != NULL ? tr->send(bus, f) : -EBADF;
}

int mehas_bus_recv(mehas_bus_t *bus, mehas_frame_t *f, int timeout_ms, uint64_t *rx_time_us)
{
    const mehas_bus_transport_t *tr;
    uint64_t deadline = 0;
    unsigned skips = 0;
    if (bus == NULL || f == NULL) return -EINVAL;
    if (bus->rx_fd < 0) return -EBADF;
    tr = transport_of(bus->kind);
    if (tr == NULL) return -EBADF;
    if (timeout_ms > 0) deadline = mehas_mono_us() + (uint64_t)timeout_ms * 1000u;
    for (;;) {
        struct pollfd pfd;
        int wait_ms, pr;
        int r = tr->read(bus, f);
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
