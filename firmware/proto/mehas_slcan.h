/* mehas_slcan.h - SLCAN (LAWICEL ASCII) lines: encoding and a pure line parser.
 *
 * A CAN frame crosses a byte stream (a UART, a TCP socket) as one ASCII line ended by CR:
 *   tIIILDD..\r    classic data frame: IIII = 3 hex digits of the 11-bit id, L = DLC 0..8,
 *                  then 2 hex digits per data byte (upper or lower case accepted)
 *   TIIIIIIIILDD..\r  29-bit data frame (parsed, never used by mehas)
 *   rIIIL\r / RIIIIIIIIL\r   remote frames (parsed, never used by mehas)
 *   O\r C\r Sn\r V\r N\r      open, close, bit rate n (0..8), version, serial number
 *   \r              an empty line: the LAWICEL acknowledge
 *   \a (BEL)        the LAWICEL error reply; it also ends a line
 * A line is at most MEHAS_SLCAN_LINE_MAX bytes without its terminator; a longer one is
 * reported once as MEHAS_SLCAN_ERR_LONG when its terminator comes.
 *
 * Pure C99: no I/O, no allocation, no floating point, bounded loops (it runs in the M0+ image
 * and is fuzzed on the host). Every function returns a mehas_slcan_kind_t >= 0 or a negative
 * error.
 */
#ifndef MEHAS_SLCAN_H
#define MEHAS_SLCAN_H

#include <stdint.h>

#include "mehas_proto.h"

#define MEHAS_SLCAN_LINE_MAX 30u /* "T" + 8 + 1 + 16 = 26; a little slack for commands */

typedef enum {
    MEHAS_SLCAN_NONE = 0,      /* feed: no complete line yet */
    MEHAS_SLCAN_FRAME = 1,     /* 't': classic 11-bit data frame in msg->frame */
    MEHAS_SLCAN_EXT_FRAME = 2, /* 'T': 29-bit data frame (id in msg->frame.id, 29 bits) */
    MEHAS_SLCAN_REMOTE = 3,    /* 'r' or 'R': remote frame (no data) */
    MEHAS_SLCAN_OPEN = 4,      /* 'O' */
    MEHAS_SLCAN_CLOSE = 5,     /* 'C' */
    MEHAS_SLCAN_SPEED = 6,     /* 'Sn', n in msg->arg (0..8) */
    MEHAS_SLCAN_VERSION = 7,   /* 'V' alone (a query), or 'Vxxxx' (a reply: msg->arg = xxxx as hex) */
    MEHAS_SLCAN_SERIAL = 8,    /* 'N' alone, or 'Nxxxx' */
    MEHAS_SLCAN_ACK = 9,       /* an empty line */
    MEHAS_SLCAN_NACK = 10,     /* BEL */
    MEHAS_SLCAN_TX_ACK = 11,   /* 'z' or 'Z' (a device's acknowledge of a transmit) */
    MEHAS_SLCAN_OTHER = 12     /* any other command letter, in msg->cmd */
} mehas_slcan_kind_t;

#define MEHAS_SLCAN_ERR_SYNTAX (-1) /* bad hex digit, wrong length, DLC > 8, id out of range */
#define MEHAS_SLCAN_ERR_LONG (-2)   /* the line was longer than MEHAS_SLCAN_LINE_MAX */
#define MEHAS_SLCAN_ERR_ARG (-3)    /* a NULL pointer or a too-small output buffer */

typedef struct {
    char cmd;             /* the line's first byte (0 for an empty line, '\a' for BEL) */
    uint32_t arg;         /* SPEED: n; VERSION / SERIAL reply: the hex value */
    mehas_frame_t frame;  /* FRAME, EXT_FRAME (id only), REMOTE (id, dlc) */
} mehas_slcan_msg_t;

/* Line assembler state: zero it (or call mehas_slcan_rx_init) before the first byte. */
typedef struct {
    char line[MEHAS_SLCAN_LINE_MAX];
    uint8_t len;
    uint8_t overflow;     /* the current line outgrew line[]: it is skipped to its end */
} mehas_slcan_rx_t;

void mehas_slcan_rx_init(mehas_slcan_rx_t *rx);

/* Parses one line of len bytes (without its CR). term is the byte that ended it ('\r' or
 * '\a'; a BEL ending an empty line is a NACK). Returns the kind, filling msg. */
int mehas_slcan_parse_line(const char *line, uint32_t len, char term, mehas_slcan_msg_t *msg);

/* Feeds one received byte. Returns MEHAS_SLCAN_NONE until a terminator completes a line,
 * then the line's kind (or a negative error) with msg filled. LF bytes are ignored. */
int mehas_slcan_feed(mehas_slcan_rx_t *rx, uint8_t byte, mehas_slcan_msg_t *msg);

/* Encodes a classic frame (id <= 0x7FF, dlc <= 8) as "tIIIL<data>\r" into out (cap bytes, no
 * NUL written). Returns the number of bytes (5 + 2 * dlc + 1), or MEHAS_SLCAN_ERR_ARG. */
int mehas_slcan_encode(const mehas_frame_t *f, char *out, uint32_t cap);

#endif
