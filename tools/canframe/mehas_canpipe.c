/* mehas-canpipe - send and receive classic CAN frames on a mehas bus (SocketCAN or python-can's
 * udp_multicast) from the command line, in candump's ID#HEX notation.
 *
 *   mehas-canpipe [OPTIONS] send BUS [ID#HEX ...]    frames from the arguments, else one per
 *                                                    line from stdin
 *   mehas-canpipe [OPTIONS] recv BUS COUNT TIMEOUT_MS
 *       prints each received frame as an ID#HEX line (id 3 hex digits, data upper-case hex);
 *       exits 0 after COUNT frames, 1 when TIMEOUT_MS (total) ran out first. COUNT 0 = print
 *       until the timeout, exit 0. Once the bus is open it prints "mehas-canpipe: listening on
 *       LABEL" to stderr, so a caller knows when to start sending.
 *
 *   OPTIONS: --io        use the I/O bus of BUS instead of the field bus
 *            --gap-us N  send: pause N microseconds after each frame (pacing)
 *
 * Exit status: 0 ok, 1 timeout (recv) or send error, 2 usage error. */
#define _GNU_SOURCE

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "mehas_bus.h"

static int usage(void)
{
    fprintf(stderr, "usage: mehas-canpipe [--io] [--gap-us N] send BUS [ID#HEX ...]\n"
                    "       mehas-canpipe [--io] recv BUS COUNT TIMEOUT_MS\n"
                    "BUS: socketcan:IFACE | udp[:GROUP[:PORT]], optionally ,io=IOBUS\n");
    return 2;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* "123#DEADBEEF" (id: 1..3 hex digits, <= 7FF; data: 0..8 bytes as hex pairs, '.' separators
 * allowed as in cansend). Returns 0 or -1. */
static int parse_frame(const char *s, mehas_frame_t *f)
{
    uint32_t id = 0;
    size_t nd = 0;
    memset(f, 0, sizeof *f);
    while (*s && *s != '#') {
        int v = hexval(*s++);
        if (v < 0 || ++nd > 3) return -1;
        id = (id << 4) | (uint32_t)v;
    }
    if (nd == 0 || *s != '#' || id > 0x7FFu) return -1;
    s++;
    while (*s && *s != '\n' && *s != '\r') {
        int hi, lo;
        if (*s == '.') { s++; continue; }
        hi = hexval(s[0]);
        lo = hi >= 0 ? hexval(s[1]) : -1;
        if (hi < 0 || lo < 0 || f->dlc >= 8u) return -1;
        f->data[f->dlc++] = (uint8_t)((hi << 4) | lo);
        s += 2;
    }
    f->id = id;
    return 0;
}

static void print_frame(const mehas_frame_t *f)
{
    char line[32];
    int n = snprintf(line, sizeof line, "%03X#", (unsigned)f->id);
    uint8_t i;
    for (i = 0; i < f->dlc && i < 8u; i++) n += snprintf(line + n, sizeof line - (size_t)n, "%02X", f->data[i]);
    puts(line);
    fflush(stdout);
}

static uint64_t mono_ms(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000u + (uint64_t)ts.tv_nsec / 1000000u;
}

static void pause_us(long us)
{
    struct timespec ts;
    if (us <= 0) return;
    ts.tv_sec = us / 1000000L;
    ts.tv_nsec = (us % 1000000L) * 1000L;
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR) {
    }
}

static int parse_long(const char *s, long lo, long hi, long *out)
{
    char *end;
    long v;
    errno = 0;
    v = strtol(s, &end, 10);
    if (errno != 0 || end == s || *end != '\0' || v < lo || v > hi) return -1;
    *out = v;
    return 0;
}

static int send_one(mehas_bus_t *bus, const char *text, long gap_us)
{
    mehas_frame_t f;
    int rc, tries = 0;
    if (parse_frame(text, &f) != 0) {
        fprintf(stderr, "mehas-canpipe: bad frame '%s' (expected ID#HEX, e.g. 123#DEADBEEF)\n", text);
        return -1;
    }
    while ((rc = mehas_bus_send(bus, &f)) == -ENOBUFS && tries++ < 1000) pause_us(100);
    if (rc != 0) {
        fprintf(stderr, "mehas-canpipe: %s: send: %s\n", bus->label, strerror(-rc));
        return -1;
    }
    pause_us(gap_us);
    return 0;
}

int main(int argc, char **argv)
{
    mehas_bus_addr_t field, io;
    mehas_bus_t bus;
    char err[256];
    int use_io = 0, a = 1, rc = 0;
    long gap_us = 0;
    const char *cmd;

    while (a < argc && strncmp(argv[a], "--", 2) == 0) {
        if (strcmp(argv[a], "--io") == 0) {
            use_io = 1;
            a++;
        } else if (strcmp(argv[a], "--gap-us") == 0 && a + 1 < argc) {
            if (parse_long(argv[a + 1], 0, 10000000L, &gap_us) != 0) return usage();
            a += 2;
        } else {
            return usage();
        }
    }
    if (argc - a < 2) return usage();
    cmd = argv[a];
    if (strcmp(cmd, "send") != 0 && strcmp(cmd, "recv") != 0) return usage();
    if (strcmp(cmd, "recv") == 0 && argc - a != 4) return usage();
    if (mehas_bus_parse(argv[a + 1], &field, &io, err, sizeof err) != 0) {
        fprintf(stderr, "mehas-canpipe: %s\n", err);
        return 2;
    }
    if (mehas_bus_open(&bus, use_io ? &io : &field, NULL, 0, err, sizeof err) != 0) {
        fprintf(stderr, "mehas-canpipe: %s\n", err);
        return 1;
    }

    if (strcmp(cmd, "send") == 0) {
        int i;
        if (argc - a > 2) {
            for (i = a + 2; i < argc && rc == 0; i++)
                if (send_one(&bus, argv[i], gap_us) != 0) rc = 1;
        } else {
            char line[128];
            while (rc == 0 && fgets(line, sizeof line, stdin) != NULL) {
                char *p = line;
                while (*p == ' ' || *p == '\t') p++;
                if (*p == '\0' || *p == '\n' || *p == '#') continue;
                line[strcspn(line, "\r\n")] = '\0';
                if (send_one(&bus, p, gap_us) != 0) rc = 1;
            }
        }
    } else {
        long count, timeout_ms, got = 0;
        uint64_t deadline;
        mehas_frame_t f;
        if (parse_long(argv[a + 2], 0, 100000000L, &count) != 0 ||
            parse_long(argv[a + 3], 0, 86400000L, &timeout_ms) != 0) {
            mehas_bus_close(&bus);
            return usage();
        }
        fprintf(stderr, "mehas-canpipe: listening on %s\n", bus.label);
        fflush(stderr);
        deadline = mono_ms() + (uint64_t)timeout_ms;
        rc = count > 0 ? 1 : 0;
        while (count == 0 || got < count) {
            uint64_t now = mono_ms();
            int r;
            if (now >= deadline) break;
            r = mehas_bus_recv(&bus, &f, (int)(deadline - now), NULL);
            if (r == 1) {
                print_frame(&f);
                got++;
            } else if (r < 0 && r != -EINTR) {
                fprintf(stderr, "mehas-canpipe: %s: recv: %s\n", bus.label, strerror(-r));
                rc = 1;
                break;
            }
        }
        if (count > 0 && got >= count) rc = 0;
        if (rc != 0)
            fprintf(stderr, "mehas-canpipe: %s: got %ld of %ld frames before the timeout\n", bus.label, got, count);
        if (bus.rx_malformed || bus.rx_extended || bus.rx_overruns)
            fprintf(stderr, "mehas-canpipe: %s: skipped %u malformed, %u non-classic; %u kernel drops\n", bus.label,
                    (unsigned)bus.rx_malformed, (unsigned)bus.rx_extended, (unsigned)bus.rx_overruns);
    }
    mehas_bus_close(&bus);
    return rc;
}
