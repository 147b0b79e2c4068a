/* cm_line.c - the SLCAN line over the board UART (docs/targets.md).
 *
 * One UART carries both buses as LAWICEL lines: the host-side link (tools/pil) routes each
 * frame by its function code (IO_SENS_A/B/IO_VALVE are the I/O bus, the rest the field bus).
 * Receiving: bytes go through the pure line parser (firmware/proto/mehas_slcan.c) into one
 * queue per bus; a byte is taken from the UART only while both queues have room, otherwise it
 * stays there and the host's writes back up (target-side flow control). Command replies (O, C,
 * S, V, N) are queued and sent between frames, so receiving never transmits and nothing recurses.
 * Frames reach the host only after it opened the channel ('O'): the handshake.
 */
#include "cm_board.h"
#include "cm_sys.h"
#include "mehas_slcan.h"
#include "port.h"

#define FIELD_Q 32u
#define IO_Q 8u
#define REPLY_MAX 16u

typedef struct {
    mehas_frame_t f[FIELD_Q];
    uint8_t head, tail, count, cap;
} frame_q_t;

static frame_q_t q_field = {{{0u, 0u, {0u}}}, 0u, 0u, 0u, FIELD_Q};
static frame_q_t q_io = {{{0u, 0u, {0u}}}, 0u, 0u, 0u, IO_Q};
static mehas_slcan_rx_t rx;
static uint8_t is_open;
static uint8_t reply[REPLY_MAX];
static uint8_t reply_len;
static uint32_t n_dropped, n_bad;
volatile uint8_t cm_in_fault;

static void q_put(frame_q_t *q, const mehas_frame_t *f)
{
    q->f[q->tail] = *f;
    q->tail = (uint8_t)((q->tail + 1u) % q->cap);
    q->count++;
}

static int q_get(frame_q_t *q, mehas_frame_t *f)
{
    if (q->count == 0u) return 0;
    *f = q->f[q->head];
    q->head = (uint8_t)((q->head + 1u) % q->cap);
    q->count--;
    return 1;
}

static void reply_add(const char *s)
{
    uint32_t i;
    for (i = 0; s[i] != '\0' && i < REPLY_MAX; i++) {
        if (reply_len < REPLY_MAX) reply[reply_len++] = (uint8_t)s[i];
    }
}

/* Sends queued replies while the UART takes bytes (never waits). */
static void reply_flush(void)
{
    uint8_t i = 0u, j;
    while (i < reply_len && cm_board_uart_tx_ready()) cm_board_uart_tx(reply[i++]);
    for (j = 0u; i < reply_len; i++, j++) reply[j] = reply[i];
    reply_len = j;
}

#if defined(MEHAS_TEST_BUILD)
/* 'F': the valve commanded to 1 V, then a forced HardFault (an undefined instruction): the
 * fault test sees the handler take the valve from a live command to its safe state. */
static void cm_force_fault(void)
{
    if (cm_in_fault) return; /* the fault report receives too: a second 'F' there would lock up */
    (void)mehas_port_write_valve((int32_t)1 << 24);
    __asm__ volatile("udf #0");
}
#endif

static void on_line(int kind, const mehas_slcan_msg_t *m)
{
    uint32_t fn;
    switch (kind) {
    case MEHAS_SLCAN_FRAME:
        if (!is_open) {
            n_dropped++;
            break;
        }
        fn = MEHAS_CAN_FN(m->frame.id);
        q_put(fn == MEHAS_FN_IO_SENS_A || fn == MEHAS_FN_IO_SENS_B ? &q_io : &q_field, &m->frame);
        break;
    case MEHAS_SLCAN_OPEN: is_open = 1u; reply_add("\r"); break;
    case MEHAS_SLCAN_CLOSE: is_open = 0u; reply_add("\r"); break;
    case MEHAS_SLCAN_SPEED: reply_add("\r"); break;       /* the UART has no bit rate to set */
    case MEHAS_SLCAN_VERSION: reply_add("V1013\r"); break; /* hardware 1.0, software 1.3 */
    case MEHAS_SLCAN_SERIAL: reply_add("NMH01\r"); break;
    case MEHAS_SLCAN_NONE:
    case MEHAS_SLCAN_ACK:
    case MEHAS_SLCAN_NACK:
    case MEHAS_SLCAN_TX_ACK: break;
    case MEHAS_SLCAN_EXT_FRAME:
    case MEHAS_SLCAN_REMOTE: n_dropped++; break; /* not mehas frames */
    default:
#if defined(MEHAS_TEST_BUILD)
        if (m->cmd == 'F' && kind == MEHAS_SLCAN_OTHER) cm_force_fault(); /* test builds only */
#endif
        n_bad++;
        reply_add("\a");
        break;
    }
}

/* Takes bytes while both queues can hold one more frame: at most one frame completes per byte. */
static void rx_pump(void)
{
    uint32_t n;
    uint8_t b;
    mehas_slcan_msg_t m;
    for (n = 0; n < 64u; n++) {
        int kind;
        if (q_field.count >= q_field.cap || q_io.count >= q_io.cap) return;
        if (reply_len > REPLY_MAX - 8u) return; /* a reply could not be queued */
        if (!cm_board_uart_rx(&b)) return;
        kind = mehas_slcan_feed(&rx, b, &m);
        if (kind != MEHAS_SLCAN_NONE) on_line(kind, &m);
    }
}

void cm_line_service(void)
{
    rx_pump();
    reply_flush();
}

static void tx_byte(uint8_t b)
{
    while (!cm_board_uart_tx_ready()) rx_pump(); /* the host drains us while it writes to us */
    cm_board_uart_tx(b);
}

int cm_line_send(const mehas_frame_t *f)
{
    char buf[32];
    int n, i;
    cm_line_service();
    while (reply_len > 0u) reply_flush();
    if (!is_open) {
        n_dropped++;
        return MEHAS_ERR_STATE;
    }
    n = mehas_slcan_encode(f, buf, (uint32_t)sizeof buf);
    if (n < 0) return MEHAS_ERR_ARG;
    for (i = 0; i < n; i++) tx_byte((uint8_t)buf[i]);
    return MEHAS_OK;
}

int cm_line_recv(uint8_t bus, mehas_frame_t *f)
{
    cm_line_service();
    return q_get(bus == CM_BUS_IO ? &q_io : &q_field, f);
}

void cm_line_idle(void)
{
    __asm__ volatile("cpsid i" ::: "memory");
    /* with interrupts masked, a wake-up that fires now stays pending and WFI returns at once */
    if (q_field.count == 0u && q_io.count == 0u && reply_len == 0u && !cm_board_uart_wake_arm()) {
        __asm__ volatile("wfi" ::: "memory");
    }
    __asm__ volatile("cpsie i" ::: "memory");
}

int cm_line_is_open(void) { return is_open; }
uint32_t cm_line_dropped(void) { return n_dropped; }
uint32_t cm_line_bad_lines(void) { return n_bad; }
