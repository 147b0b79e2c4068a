/* mehas-slcan-link - the host-side link between emulated boards' SLCAN UARTs and a bench's
 * buses (docs/targets.md).
 *
 *   mehas-slcan-link --bus BUS --node ID=HOST:PORT [--node ID=HOST:PORT ...]
 *                    [--handshake-timeout-s S] [--quiet]
 *
 * Each --node is a board whose UART is a TCP server (QEMU `-serial tcp:HOST:PORT,server=on,
 * wait=off,nodelay=on`). The link connects, handshakes (V until the board answers, then O;
 * the board sends nothing before O), and then moves frames:
 *   board -> bus     IO_VALVE to the I/O bus; every other frame to the field bus and to the
 *                    other boards of this link (they share the field bus segment: the bus layer
 *                    never hands a socket its own frames back, so the link forwards them itself)
 *   field bus -> every board
 *   I/O bus -> the board whose id the IO_SENS_A/B frame names
 * Frames this process sent never come back from the bus (mehas_bus drops its own datagrams by
 * source port, as a SocketCAN raw socket does). Writes to a board are buffered and sent as the
 * board takes them (its UART's flow control backs up the TCP stream); the link always reads.
 * Exit: 0 when every board closed its connection or on SIGINT/SIGTERM, 1 run-time failure (no
 * connection, no handshake within the timeout), 2 bad arguments.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "mehas_bus.h"
#include "mehas_proto.h"
#include "mehas_slcan.h"

#define MAX_BOARDS 32
#define OUT_CAP (1u << 20) /* bytes waiting for one board: far more than a lockstep period needs */

static volatile sig_atomic_t g_stop;
static void on_signal(int sig) { (void)sig; g_stop = 1; }

typedef struct {
    int id;
    char host[128];
    char port[16];
    int fd;
    int open;               /* handshake done */
    int closed;             /* the board closed its end */
    mehas_slcan_rx_t rx;
    unsigned char *out;     /* ring of bytes for the board */
    size_t out_head, out_len;
    uint64_t to_board, from_board, bad_lines, out_overflow;
} board_t;

static board_t boards[MAX_BOARDS];
static int n_boards;
static int quiet;

static void out_put(board_t *b, const char *p, size_t n)
{
    size_t i;
    if (b->out_len + n > OUT_CAP) {
        b->out_overflow++;
        return;
    }
    for (i = 0; i < n; i++) b->out[(b->out_head + b->out_len + i) % OUT_CAP] = (unsigned char)p[i];
    b->out_len += n;
}

static void out_frame(board_t *b, const mehas_frame_t *f)
{
    char line[32];
    const int n = mehas_slcan_encode(f, line, sizeof line);
    if (n > 0) {
        out_put(b, line, (size_t)n);
        b->to_board++;
    }
}

static int out_flush(board_t *b)
{
    while (b->out_len > 0) {
        const size_t chunk = b->out_head + b->out_len > OUT_CAP ? OUT_CAP - b->out_head : b->out_len;
        const ssize_t w = send(b->fd, b->out + b->out_head, chunk, MSG_NOSIGNAL);
        if (w < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK) return 0;
            if (errno == EINTR) continue;
            return -1;
        }
        b->out_head = (b->out_head + (size_t)w) % OUT_CAP;
        b->out_len -= (size_t)w;
    }
    return 0;
}

static int connect_board(board_t *b, char *err, size_t len)
{
    struct addrinfo hints, *res = NULL, *ai;
    int one = 1, rc;
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    rc = getaddrinfo(b->host, b->port, &hints, &res);
    if (rc != 0) {
        snprintf(err, len, "node %d: %s:%s: %s", b->id, b->host, b->port, gai_strerror(rc));
        return -1;
    }
    b->fd = -1;
    for (ai = res; ai != NULL; ai = ai->ai_next) {
        int fd = socket(ai->ai_family, ai->ai_socktype, ai->ai_protocol);
        if (fd < 0) continue;
        if (connect(fd, ai->ai_addr, ai->ai_addrlen) == 0) {
            b->fd = fd;
            break;
        }
        close(fd);
    }
    freeaddrinfo(res);
    if (b->fd < 0) {
        snprintf(err, len, "node %d: cannot connect to %s:%s: %s", b->id, b->host, b->port, strerror(errno));
        return -1;
    }
    setsockopt(b->fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    fcntl(b->fd, F_SETFL, fcntl(b->fd, F_GETFL) | O_NONBLOCK);
    return 0;
}

/* Sends a frame received from board `from` (or from a bus when from < 0) where it belongs. */
static void route_from_board(int from, const mehas_frame_t *f, mehas_bus_t *field, mehas_bus_t *io, uint64_t *bus_err)
{
    const uint32_t fn = MEHAS_CAN_FN(f->id);
    int i;
    if (fn == MEHAS_FN_IO_VALVE) {
        if (mehas_bus_send_wait(io, f) != 0) (*bus_err)++;
        return;
    }
    if (fn == MEHAS_FN_IO_SENS_A || fn == MEHAS_FN_IO_SENS_B) return; /* a board never sends these */
    if (mehas_bus_send_wait(field, f) != 0) (*bus_err)++;
    for (i = 0; i < n_boards; i++)
        if (i != from && boards[i].open) out_frame(&boards[i], f);
}

static void on_board_bytes(int i, const unsigned char *p, size_t n, mehas_bus_t *field, mehas_bus_t *io, uint64_t *bus_err)
{
    board_t *b = &boards[i];
    size_t k;
    for (k = 0; k < n; k++) {
        mehas_slcan_msg_t m;
        const int kind = mehas_slcan_feed(&b->rx, p[k], &m);
        if (kind == MEHAS_SLCAN_NONE) continue;
        if (kind < 0) {
            b->bad_lines++;
        } else if (kind == MEHAS_SLCAN_VERSION && !b->open) {
            /* the board is up and reading: open the channel */
            out_put(b, "O\r", 2);
            b->open = 1;
            if (!quiet) fprintf(stderr, "mehas-slcan-link: node %d (%s:%s): handshake done (version %04X)\n", b->id, b->host, b->port, m.arg);
        } else if (kind == MEHAS_SLCAN_FRAME && b->open) {
            b->from_board++;
            route_from_board(i, &m.frame, field, io, bus_err);
        }
    }
}

static const char *const usage =
    "usage: mehas-slcan-link --bus BUS --node ID=HOST:PORT [--node ID=HOST:PORT ...] [--handshake-timeout-s S] [--quiet]\n"
    "  links boards' SLCAN UARTs (TCP servers, e.g. QEMU -serial tcp:...,server=on) to the bench's buses;\n"
    "  BUS as for mehas-node (docs/node.md). Default handshake timeout: 30 s.\n";

int main(int argc, char **argv)
{
    const char *bus_spec = NULL;
    double hs_timeout_s = 30.0;
    mehas_bus_addr_t fa, ia;
    static mehas_bus_t field, io;
    char err[600];
    struct pollfd pf[MAX_BOARDS + 2];
    uint64_t t_start, t_last_v = 0, bus_err = 0, from_field = 0, from_io = 0, own_ids = 0;
    int a, i, all_open_reported = 0;
    struct sigaction sa;

    for (a = 1; a < argc; a++) {
        const char *s = argv[a];
        const int more = a + 1 < argc;
        if (!strcmp(s, "-h") || !strcmp(s, "--help")) { fputs(usage, stdout); return 0; }
        else if (!strcmp(s, "--bus") && more) bus_spec = argv[++a];
        else if (!strcmp(s, "--node") && more) {
            const char *v = argv[++a], *eq = strchr(v, '='), *colon = strrchr(v, ':');
            char *end;
            long id;
            board_t *b;
            if (n_boards >= MAX_BOARDS) { fprintf(stderr, "mehas-slcan-link: at most %d --node\n", MAX_BOARDS); return 2; }
            id = strtol(v, &end, 10);
            if (eq == NULL || colon == NULL || colon < eq || end != eq || id < 1 || id > 127 ||
                (size_t)(colon - eq - 1) >= sizeof boards[0].host || strlen(colon + 1) == 0 || strlen(colon + 1) >= sizeof boards[0].port) {
                fprintf(stderr, "mehas-slcan-link: --node %s: expected ID=HOST:PORT with ID 1..127\n", v);
                return 2;
            }
            b = &boards[n_boards++];
            b->id = (int)id;
            memcpy(b->host, eq + 1, (size_t)(colon - eq - 1));
            b->host[colon - eq - 1] = '\0';
            snprintf(b->port, sizeof b->port, "%s", colon + 1);
        } else if (!strcmp(s, "--handshake-timeout-s") && more) {
            hs_timeout_s = atof(argv[++a]);
            if (!(hs_timeout_s > 0)) { fprintf(stderr, "mehas-slcan-link: --handshake-timeout-s: positive\n"); return 2; }
        } else if (!strcmp(s, "--quiet")) quiet = 1;
        else { fprintf(stderr, "mehas-slcan-link: %s: unknown option or missing value (see --help)\n", s); return 2; }
    }
    if (bus_spec == NULL || n_boards == 0) { fputs(usage, stderr); return 2; }
    if (mehas_bus_parse(bus_spec, &fa, &ia, err, sizeof err) != 0) { fprintf(stderr, "mehas-slcan-link: --bus: %s\n", err); return 2; }
    if (mehas_bus_open(&field, &fa, NULL, 0, err, sizeof err) != 0) { fprintf(stderr, "mehas-slcan-link: field bus: %s\n", err); return 1; }
    {
        mehas_bus_filter_t fl[2];
        fl[0] = mehas_bus_filter_fn(MEHAS_FN_IO_SENS_A);
        fl[1] = mehas_bus_filter_fn(MEHAS_FN_IO_SENS_B);
        if (mehas_bus_open(&io, &ia, fl, 2, err, sizeof err) != 0) { fprintf(stderr, "mehas-slcan-link: I/O bus: %s\n", err); return 1; }
    }
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    for (i = 0; i < n_boards; i++) {
        boards[i].out = malloc(OUT_CAP);
        if (boards[i].out == NULL) { fprintf(stderr, "mehas-slcan-link: out of memory\n"); return 1; }
        mehas_slcan_rx_init(&boards[i].rx);
    }
    /* the boards' servers may still be starting: retry each connection until the timeout */
    t_start = mehas_mono_us();
    for (i = 0; i < n_boards; i++) {
        while (connect_board(&boards[i], err, sizeof err) != 0) {
            if (g_stop || mehas_mono_us() - t_start > (uint64_t)(hs_timeout_s * 1e6)) {
                fprintf(stderr, "mehas-slcan-link: %s (gave up after %.0f s)\n", err, hs_timeout_s);
                return 1;
            }
            usleep(50000);
        }
    }
    t_start = mehas_mono_us();
    while (!g_stop) {
        int n_live = 0, all_open = 1, rc;
        const uint64_t now = mehas_mono_us();
        /* handshake: ask every board that has not answered yet for its version, every 100 ms */
        for (i = 0; i < n_boards; i++) {
            if (!boards[i].open && !boards[i].closed) {
                all_open = 0;
                if (now - t_last_v >= 100000u) out_put(&boards[i], "V\r", 2);
            }
        }
        if (!all_open && now - t_last_v >= 100000u) t_last_v = now;
        if (!all_open && now - t_start > (uint64_t)(hs_timeout_s * 1e6)) {
            for (i = 0; i < n_boards; i++)
                if (!boards[i].open)
                    fprintf(stderr, "mehas-slcan-link: node %d (%s:%s): no SLCAN answer to V within %.0f s\n", boards[i].id,
                            boards[i].host, boards[i].port, hs_timeout_s);
            return 1;
        }
        if (all_open && !all_open_reported) {
            all_open_reported = 1;
            if (!quiet) fprintf(stderr, "mehas-slcan-link: %d boards linked to %s\n", n_boards, bus_spec);
        }
        for (i = 0; i < n_boards; i++) {
            pf[i].fd = boards[i].closed ? -1 : boards[i].fd;
            pf[i].events = (short)(POLLIN | (boards[i].out_len > 0 ? POLLOUT : 0));
            pf[i].revents = 0;
            if (!boards[i].closed) n_live++;
        }
        if (n_live == 0) break;
        pf[n_boards].fd = field.rx_fd;
        pf[n_boards].events = POLLIN;
        pf[n_boards + 1].fd = io.rx_fd;
        pf[n_boards + 1].events = POLLIN;
        rc = poll(pf, (nfds_t)(n_boards + 2), all_open ? 100 : 20);
        if (rc < 0) {
            if (errno == EINTR) continue;
            perror("mehas-slcan-link: poll");
            return 1;
        }
        for (i = 0; i < n_boards; i++) {
            board_t *b = &boards[i];
            if (b->closed) continue;
            if (pf[i].revents & (POLLIN | POLLHUP | POLLERR)) {
                unsigned char buf[4096];
                const ssize_t r = recv(b->fd, buf, sizeof buf, 0);
                if (r > 0) on_board_bytes(i, buf, (size_t)r, &field, &io, &bus_err);
                else if (r == 0 || (errno != EAGAIN && errno != EINTR)) {
                    b->closed = 1;
                    b->open = 0;
                    if (!quiet) fprintf(stderr, "mehas-slcan-link: node %d closed its connection\n", b->id);
                }
            }
        }
        if (pf[n_boards].revents & POLLIN) {
            mehas_frame_t f;
            while (mehas_bus_recv(&field, &f, 0, NULL) > 0) {
                const uint32_t fn = MEHAS_CAN_FN(f.id), node = MEHAS_CAN_NODE(f.id);
                int own = 0;
                from_field++;
                /* frames only a node sends, with the id of a board of this link: our own frame
                 * echoed back, or a second node with the same id. Never handed to the boards. */
                if (node != 0u && (fn == MEHAS_FN_STATE || fn == MEHAS_FN_STATE_S || fn == MEHAS_FN_STATUS ||
                                   fn == MEHAS_FN_PARAM_RSP)) {
                    for (i = 0; i < n_boards; i++)
                        if ((uint32_t)boards[i].id == node) own = 1;
                }
                if (own) {
                    own_ids++;
                    continue;
                }
                for (i = 0; i < n_boards; i++)
                    if (boards[i].open) out_frame(&boards[i], &f);
            }
        }
        if (pf[n_boards + 1].revents & POLLIN) {
            mehas_frame_t f;
            while (mehas_bus_recv(&io, &f, 0, NULL) > 0) {
                const int node = (int)MEHAS_CAN_NODE(f.id);
                from_io++;
                for (i = 0; i < n_boards; i++)
                    if (boards[i].open && boards[i].id == node) out_frame(&boards[i], &f);
            }
        }
        for (i = 0; i < n_boards; i++) {
            if (!boards[i].closed && boards[i].out_len > 0 && out_flush(&boards[i]) != 0) {
                boards[i].closed = 1;
                boards[i].open = 0;
            }
        }
    }
    if (!quiet) {
        for (i = 0; i < n_boards; i++)
            fprintf(stderr, "mehas-slcan-link: node %d: %llu frames to it, %llu from it, %llu bad lines, %llu frames lost to a full buffer\n",
                    boards[i].id, (unsigned long long)boards[i].to_board, (unsigned long long)boards[i].from_board,
                    (unsigned long long)boards[i].bad_lines, (unsigned long long)boards[i].out_overflow);
        fprintf(stderr, "mehas-slcan-link: %llu field and %llu I/O frames from the buses, %llu bus send errors, "
                "%llu node frames with a linked board's id from the bus (echoes or duplicate ids, dropped)\n",
                (unsigned long long)from_field, (unsigned long long)from_io, (unsigned long long)bus_err,
                (unsigned long long)own_ids);
    }
    for (i = 0; i < n_boards; i++) {
        if (boards[i].fd >= 0) close(boards[i].fd);
        free(boards[i].out);
    }
    mehas_bus_close(&field);
    mehas_bus_close(&io);
    return 0;
}
