/* board.c - BBC micro:bit (nRF51822, Cortex-M0, 16 MHz; QEMU machine microbit). The M0+
 * image runs here unchanged (ARMv6-M). UART0 at 0x40002000 is the SLCAN line (docs/targets.md).
 * Registers per the nRF51 Series Reference Manual v3.0, ch. 29: tasks STARTRX 0x000,
 * STARTTX 0x008; events RXDRDY 0x108, TXDRDY 0x11C; ENABLE 0x500 (4 = on), RXD 0x518,
 * TXD 0x51C, BAUDRATE 0x524 (0x10000000 = 1 Mbaud). */
#include "cm_board.h"

#define UART_BASE 0x40002000u
#define REG(off) (*(volatile uint32_t *)(UART_BASE + (off)))
#define TASKS_STARTRX REG(0x000u)
#define TASKS_STARTTX REG(0x008u)
#define EVENTS_RXDRDY REG(0x108u)
#define EVENTS_TXDRDY REG(0x11Cu)
#define UART_INTENSET REG(0x304u)
#define UART_INTENCLR REG(0x308u)
#define UART_ENABLE REG(0x500u)
#define UART_PSELTXD REG(0x50Cu)
#define UART_PSELRXD REG(0x514u)
#define UART_RXD REG(0x518u)
#define UART_TXD REG(0x51Cu)
#define UART_BAUDRATE REG(0x524u)

const uint32_t cm_board_core_hz = 16000000u;
const char cm_board_name[] = "microbit (nRF51, Cortex-M0; M0+ image)";

static uint8_t tx_busy;

void cm_board_uart_init(void)
{
    UART_PSELTXD = 24u; /* micro:bit: P0.24 TX, P0.25 RX (the interface chip's USB serial) */
    UART_PSELRXD = 25u;
    UART_BAUDRATE = 0x10000000u;
    UART_ENABLE = 4u;
    EVENTS_RXDRDY = 0u;
    EVENTS_TXDRDY = 0u;
    TASKS_STARTRX = 1u;
    TASKS_STARTTX = 1u;
    tx_busy = 0u;
}

int cm_board_uart_rx(uint8_t *b)
{
    if (!EVENTS_RXDRDY) return 0;
    EVENTS_RXDRDY = 0u;
    *b = (uint8_t)UART_RXD; /* reading RXD pops the FIFO; RXDRDY comes back if more is waiting */
    return 1;
}

/* UART0 is IRQ 2 on the nRF51 (Reference Manual, instantiation table). */
const uint32_t cm_board_uart_irqn = 2u;

int cm_board_uart_wake_arm(void)
{
    UART_INTENSET = 1u << 2; /* RXDRDY */
    return EVENTS_RXDRDY != 0u;
}

void cm_board_uart_wake_isr(void) { UART_INTENCLR = 1u << 2; }

int cm_board_uart_tx_ready(void)
{
    if (tx_busy && EVENTS_TXDRDY) {
        EVENTS_TXDRDY = 0u;
        tx_busy = 0u;
    }
    return !tx_busy;
}

void cm_board_uart_tx(uint8_t b)
{
    tx_busy = 1u;
    UART_TXD = b;
}
