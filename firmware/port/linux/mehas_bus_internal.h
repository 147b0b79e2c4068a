/* mehas_bus_internal.h - between the bus layer's units, and exposed for their tests: the
 * transport interface that mehas_bus.c dispatches to (mehas_bus_socketcan.c, mehas_bus_udp.c),
 * and python-can's udp_multicast wire format (one msgpack map per frame), encoder and bounded
 * decoder (mehas_bus_udp.c). Not an API for programs; use mehas_bus.h. */
#ifndef MEHAS_BUS_INTERNAL_H
#define MEHAS_BUS_INTERNAL_H

#include <stddef.h>
#include <stdint.h>

#include "mehas_bus.h"

/* Largest datagram we read; python-can reads at most 4096 bytes (its max_buffer). */
#define MEHAS_UDP_MAX_DATAGRAM 4096
/* An encoded classic frame is 149..157 bytes; this always suffices. */
#define MEHAS_UDP_ENCODED_MAX 192

/* One decoded python-can message (all fields, before the "is it a classic 11-bit data frame?"
 * decision). data points into the decoded buffer when it came as bin, else into array_data. */
typedef struct {
    double timestamp;           /* 0 when absent or nil */
    uint32_t arbitration_id;
    int is_extended_id, is_remote_frame, is_error_frame;
    int is_fd, bitrate_switch, error_state_indicator;
    uint64_t dlc;               /* == data_len when the key was absent */
    size_t data_len;            /* <= 64 */
    uint8_t data[64];
} mehas_udp_msg_t;

/* Encodes a classic frame exactly like python-can's pack_message (msgpack map of 11 entries in
 * python-can's key order, timestamp float64, channel nil, data bin8, flags false).
 * timestamp: CLOCK_REALTIME seconds. Returns the length, or 0 when f is not a classic frame
 * (id > 0x7FF, dlc > 8) or cap is too small. */
size_t mehas_udp_encode(const mehas_frame_t *f, double timestamp, uint8_t *buf, size_t cap);

/* Decodes one datagram. Accepts a map (fix/16/32) with string keys in any order; values nil,
 * bool, (u)int8..64, fixints, float32/64, str, bin, and for "data" also an array of ints
 * 0..255. Unknown keys with such simple values are skipped. Returns 0, or -1 when the datagram
 * is not a valid python-can message (wrong types, truncated, trailing bytes, arbitration_id
 * missing or out of range, dlc != data length for data frames, more than 64 data bytes). */
int mehas_udp_decode(const uint8_t *buf, size_t len, mehas_udp_msg_t *m);

/* Returns 1 and fills f when m is a classic 11-bit data frame (not extended, remote, error or
 * FD, dlc <= 8), else 0. */
int mehas_udp_to_frame(const mehas_udp_msg_t *m, mehas_frame_t *f);

/* 1 when id passes the filters (n == 0: everything passes). */
int mehas_bus_filter_pass(const mehas_bus_filter_t *filters, size_t n, uint32_t id);

/* ---- the transports behind mehas_bus.h ------------------------------------------------------ */

/* One transport. mehas_bus_open has checked the address and the filters, reset the bus
 * (descriptors -1) and set bus->label; it stores the filters in the bus after open succeeds. */
typedef struct {
    /* Opens rx_fd/tx_fd (and own_port) of bus. 0, or -1 with a one-line message in err and no
     * descriptor left open. */
    int (*open)(mehas_bus_t *bus, const mehas_bus_addr_t *addr, const mehas_bus_filter_t *filters,
                size_t n_filters, char *err, size_t err_len);
    /* Sends one classic 11-bit frame (checked by mehas_bus_send). 0 or -errno. */
    int (*send)(mehas_bus_t *bus, const mehas_frame_t *f);
    /* One non-blocking read: 1 with a frame that passes the filters, 0 when nothing is queued,
     * 2 when it consumed something not for us (counted in the bus), -errno on error. */
    int (*read)(mehas_bus_t *bus, mehas_frame_t *f);
} mehas_bus_transport_t;

extern const mehas_bus_transport_t mehas_bus_transport_socketcan; /* mehas_bus_socketcan.c */
extern const mehas_bus_transport_t mehas_bus_transport_udp;       /* mehas_bus_udp.c */

/* snprintf into err (if err_len > 0). */
void mehas_bus_seterr(char *err, size_t len, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

/* A received error frame (SocketCAN's layout): counts it, updates bus->can_state. */
void mehas_bus_note_error_frame(mehas_bus_t *bus, uint32_t err_class, const uint8_t *data, size_t len);

#endif
