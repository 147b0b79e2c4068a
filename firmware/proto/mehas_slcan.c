/* mehas_slcan.c - SLCAN (LAWICEL) lines (see mehas_slcan.h). */
#include "mehas_slcan.h"

static const char hex_digits[16] = {'0', '1', '2', '3', '4', '5', '6', '7', '8', '9', 'A', 'B', 'C', 'D', 'E', 'F'};

/* One hex digit's value, or -1. */
static int hex_val(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

/* n hex digits at p (n <= 8) into *v; returns 0 or -1. */
static int hex_n(const char *p, uint32_t n, uint32_t *v)
{
    uint32_t i, acc = 0u;
    for (i = 0; i < n; i++) {
        const int d = hex_val(p[i]);
        if (d < 0) return -1;
        acc = (acc << 4) | (uint32_t)d;
    }
    *v = acc;
    return 0;
}

static void msg_clear(mehas_slcan_msg_t *msg)
{
    uint32_t i;
    msg->cmd = 0;
    msg->arg = 0u;
    msg->frame.id = 0u;
    msg->frame.dlc = 0u;
    for (i = 0; i < 8u; i++) msg->frame.data[i] = 0u;
}

/* A data or remote frame: id_digits 3 or 8; with_data 1 for t/T. */
static int parse_frame(const char *line, uint32_t len, uint32_t id_digits, int with_data, mehas_slcan_msg_t *msg)
{
    uint32_t id, dlc, i, b;
    if (len < 1u + id_digits + 1u) return MEHAS_SLCAN_ERR_SYNTAX;
    if (hex_n(line + 1, id_digits, &id) != 0) return MEHAS_SLCAN_ERR_SYNTAX;
    if (id > (id_digits == 3u ? 0x7FFu : 0x1FFFFFFFu)) return MEHAS_SLCAN_ERR_SYNTAX;
    if (hex_n(line + 1 + id_digits, 1u, &dlc) != 0 || dlc > 8u) return MEHAS_SLCAN_ERR_SYNTAX;
    if (len != 1u + id_digits + 1u + (with_data ? 2u * dlc : 0u)) return MEHAS_SLCAN_ERR_SYNTAX;
    msg->frame.id = id;
    msg->frame.dlc = (uint8_t)dlc;
    if (with_data) {
        for (i = 0; i < dlc; i++) {
            if (hex_n(line + 2u + id_digits + 2u * i, 2u, &b) != 0) return MEHAS_SLCAN_ERR_SYNTAX;
            msg->frame.data[i] = (uint8_t)b;
        }
    }
    if (!with_data) return MEHAS_SLCAN_REMOTE;
    return id_digits == 3u ? MEHAS_SLCAN_FRAME : MEHAS_SLCAN_EXT_FRAME;
}

/* A command with an optional hex argument of up to 8 digits. */
static int parse_cmd_arg(const char *line, uint32_t len, mehas_slcan_msg_t *msg)
{
    if (len > 9u) return MEHAS_SLCAN_ERR_SYNTAX;
    if (len > 1u && hex_n(line + 1, len - 1u, &msg->arg) != 0) return MEHAS_SLCAN_ERR_SYNTAX;
    return 0;
}

int mehas_slcan_parse_line(const char *line, uint32_t len, char term, mehas_slcan_msg_t *msg)
{
    if (msg == 0 || (line == 0 && len > 0u)) return MEHAS_SLCAN_ERR_ARG;
    msg_clear(msg);
    if (len == 0u) {
        msg->cmd = term == '\a' ? '\a' : 0;
        return term == '\a' ? MEHAS_SLCAN_NACK : MEHAS_SLCAN_ACK;
    }
    if (len > MEHAS_SLCAN_LINE_MAX) return MEHAS_SLCAN_ERR_LONG;
    msg->cmd = line[0];
    switch (line[0]) {
    case 't': return parse_frame(line, len, 3u, 1, msg);
    case 'T': return parse_frame(line, len, 8u, 1, msg);
    case 'r': return parse_frame(line, len, 3u, 0, msg);
    case 'R': return parse_frame(line, len, 8u, 0, msg);
    case 'O': return len == 1u ? MEHAS_SLCAN_OPEN : MEHAS_SLCAN_ERR_SYNTAX;
    case 'C': return len == 1u ? MEHAS_SLCAN_CLOSE : MEHAS_SLCAN_ERR_SYNTAX;
    case 'S':
        if (len != 2u || line[1] < '0' || line[1] > '8') return MEHAS_SLCAN_ERR_SYNTAX;
        msg->arg = (uint32_t)(line[1] - '0');
        return MEHAS_SLCAN_SPEED;
    case 'V': return parse_cmd_arg(line, len, msg) == 0 ? MEHAS_SLCAN_VERSION : MEHAS_SLCAN_ERR_SYNTAX;
    case 'N': return parse_cmd_arg(line, len, msg) == 0 ? MEHAS_SLCAN_SERIAL : MEHAS_SLCAN_ERR_SYNTAX;
    case 'z':
    case 'Z': return len == 1u ? MEHAS_SLCAN_TX_ACK : MEHAS_SLCAN_ERR_SYNTAX;
    default: return MEHAS_SLCAN_OTHER;
    }
}

void mehas_slcan_rx_init(mehas_slcan_rx_t *rx)
{
    if (rx == 0) return;
    rx->len = 0u;
    rx->overflow = 0u;
}

int mehas_slcan_feed(mehas_slcan_rx_t *rx, uint8_t byte, mehas_slcan_msg_t *msg)
{
    int rc;
    if (rx == 0 || msg == 0) return MEHAS_SLCAN_ERR_ARG;
    if (byte == (uint8_t)'\n') return MEHAS_SLCAN_NONE;
    if (byte == (uint8_t)'\r' || byte == 0x07u) {
        if (rx->overflow) {
            msg_clear(msg);
            rc = MEHAS_SLCAN_ERR_LONG;
        } else {
            rc = mehas_slcan_parse_line(rx->line, rx->len, (char)byte, msg);
        }
        rx->len = 0u;
        rx->overflow = 0u;
        return rc;
    }
    if (rx->len >= MEHAS_SLCAN_LINE_MAX) {
        rx->overflow = 1u;
        return MEHAS_SLCAN_NONE;
    }
    rx->line[rx->len++] = (char)byte;
    return MEHAS_SLCAN_NONE;
}

int mehas_slcan_encode(const mehas_frame_t *f, char *out, uint32_t cap)
{
    uint32_t i, n;
    if (f == 0 || out == 0 || f->id > 0x7FFu || f->dlc > 8u) return MEHAS_SLCAN_ERR_ARG;
    n = 6u + 2u * f->dlc;
    if (cap < n) return MEHAS_SLCAN_ERR_ARG;
    out[0] = 't';
    out[1] = hex_digits[(f->id >> 8) & 0xFu];
    out[2] = hex_digits[(f->id >> 4) & 0xFu];
    out[3] = hex_digits[f->id & 0xFu];
    out[4] = hex_digits[f->dlc];
    for (i = 0; i < f->dlc; i++) {
        out[5u + 2u * i] = hex_digits[f->data[i] >> 4];
        out[6u + 2u * i] = hex_digits[f->data[i] & 0xFu];
    }
    out[n - 1u] = '\r';
    return (int)n;
}
