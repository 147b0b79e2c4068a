/* mehas_bus.h - classic CAN buses for Linux host programs, two transports behind one interface:
 *
 *   SocketCAN raw sockets        "socketcan:IFACE"              e.g. socketcan:vcan0, socketcan:can0
 *   python-can udp_multicast     "udp[:GROUP[:PORT]]"           default 239.74.163.2:43113
 *
 * A bench uses two buses: the field bus and the I/O bus (HIL only). A bus spec names both:
 *
 *   BUS       := FIELD [ "," "io=" IOBUS ]
 *   socketcan:vcan0              field vcan0, I/O bus vcan0's default partner "vcan1"
 *   socketcan:vcan0,io=vcan5     I/O bus on vcan5
 *   udp                          field 239.74.163.2:43113, I/O 239.74.163.2:43114
 *   udp:239.74.163.9:5000        field there, I/O on port 5001 of the same group
 *   udp,io=239.74.163.3:43113    I/O on another group
 *
 * The UDP transport speaks python-can's udp_multicast wire format: one msgpack map per frame
 * with the keys timestamp, arbitration_id, is_extended_id, is_remote_frame, is_error_frame,
 * channel, dlc, data, is_fd, bitrate_switch, error_state_indicator, so python-can and its tools
 * attach with interface='udp_multicast'. Multicast TTL is 0 (never leaves the host) and loopback
 * is on; a process never receives the frames it sent itself (like a SocketCAN raw socket).
 *
 * Units: mehas_bus.c (spec parsing, filters, error-frame state, dispatch), mehas_bus_socketcan.c,
 * mehas_bus_udp.c (with the msgpack codec); the transport interface is in mehas_bus_internal.h.
 */
#ifndef MEHAS_BUS_H
#define MEHAS_BUS_H

#include <stddef.h>
#include <stdint.h>

#include "mehas_host.h" /* mehas_mono_us (the clock of rx_time_us), mehas_sched_fifo */
#include "mehas_proto.h"

typedef enum { MEHAS_BUS_SOCKETCAN = 1, MEHAS_BUS_UDP = 2 } mehas_bus_kind_t;

typedef struct {
    mehas_bus_kind_t kind;
    char name[64];          /* interface name, or multicast group (IPv4 dotted) */
    uint16_t port;          /* UDP only */
} mehas_bus_addr_t;

/* Parses a bus spec into the field and I/O bus addresses. Returns 0, or -1 with a one-line
 * message in err naming the problem. */
int mehas_bus_parse(const char *spec, mehas_bus_addr_t *field, mehas_bus_addr_t *io, char *err, size_t err_len);

/* Formats an address back as a spec ("socketcan:vcan0", "udp:239.74.163.2:43113"). */
void mehas_bus_format(const mehas_bus_addr_t *a, char *out, size_t len);

/* A receive filter: a frame passes when (frame.id & mask) == (id & mask). */
typedef struct {
    uint32_t id;
    uint32_t mask;          /* 0x7FF = exact id */
} mehas_bus_filter_t;

#define MEHAS_BUS_MAX_FILTERS 64

/* Filter for one exact 11-bit id. */
mehas_bus_filter_t mehas_bus_filter_id(uint32_t id);
/* Filter for every node of one function code (MEHAS_FN_*): id bits 10..7 == fn. */
mehas_bus_filter_t mehas_bus_filter_fn(uint32_t fn);

typedef struct {
    mehas_bus_kind_t kind;
    int rx_fd;              /* poll()-able */
    int tx_fd;
    uint16_t own_port;      /* UDP: source port of our own transmissions, filtered on receive */
    uint32_t rx_overruns;   /* SocketCAN: dropped by the kernel (SO_RXQ_OVFL) if available */
    uint32_t rx_malformed;  /* UDP: datagrams that were not a valid python-can frame */
    uint32_t rx_extended;   /* frames with 29-bit ids or remote frames: not ours */
    uint32_t rx_error_frames; /* error frames (SocketCAN: CAN_RAW_ERR_FILTER bus-off, controller, restarted) */
    uint8_t can_state;      /* MEHAS_BUS_STATE_* from the latest error frame that says (ACTIVE at open) */
    char label[80];
    size_t n_filters;       /* UDP: user-space filters (0 = receive everything) */
    mehas_bus_filter_t filters[MEHAS_BUS_MAX_FILTERS];
} mehas_bus_t;

/* Opens a bus. filters/n_filters: receive filters (exact 11-bit ids, or fn-masks built with
 * mehas_bus_filter_fn), at most MEHAS_BUS_MAX_FILTERS; NULL/0 = receive everything. SocketCAN
 * filters run in the kernel (CAN_RAW_FILTER), UDP filters in user space. Returns 0, or -1 with a
 * message in err (e.g. "socketcan:vcan0: socket: Address family not supported by protocol (this
 * kernel has no SocketCAN)"). On failure the bus holds no open descriptors. */
int mehas_bus_open(mehas_bus_t *bus, const mehas_bus_addr_t *addr, const mehas_bus_filter_t *filters,
                   size_t n_filters, char *err, size_t err_len);
void mehas_bus_close(mehas_bus_t *bus);

/* Sends one classic frame (dlc <= 8, 11-bit id). Returns 0 or -errno. */
int mehas_bus_send(mehas_bus_t *bus, const mehas_frame_t *f);

/* Receives one frame, waiting at most timeout_ms (0 = poll, -1 = forever). Returns 1 with a
 * frame, 0 on timeout, -errno on error (-EINTR when a signal interrupted the wait, so a
 * program's signal flag gets checked). Frames that are not classic 11-bit data frames are
 * counted and skipped. *rx_time_us (optional) gets the receive time, CLOCK_MONOTONIC. */
int mehas_bus_recv(mehas_bus_t *bus, mehas_frame_t *f, int timeout_ms, uint64_t *rx_time_us);

/* The controller state an error frame reports (SocketCAN layout: err_class = can_id &
 * CAN_ERR_MASK, details in data): MEHAS_BUS_STATE_OFF for CAN_ERR_BUSOFF, _ACTIVE for
 * CAN_ERR_RESTARTED or CAN_ERR_CRTL_ACTIVE, _PASSIVE for CAN_ERR_CRTL_RX/TX_PASSIVE; -1 when the
 * frame says nothing about the state. Received error frames update bus->can_state. */
int mehas_bus_error_state(uint32_t err_class, const uint8_t *data, size_t len);

/* mehas_bus_send, retrying briefly while the transmit queue is full (-ENOBUFS). */
int mehas_bus_send_wait(mehas_bus_t *bus, const mehas_frame_t *f);

#endif
