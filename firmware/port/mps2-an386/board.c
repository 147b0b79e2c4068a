/* board.c - ARM MPS2+ AN386 (Cortex-M4 with FPU, 25 MHz; QEMU machine mps2-an386): CMSDK APB
 * UART0 at 0x40004000 is the SLCAN line (docs/targets.md). Registers per the CMSDK TRM
 * (ARM DDI0479C): DATA 0x00, STATE 0x04 (bit 0 TX full, bit 1 RX full), CTRL 0x08 (bit 0 TX
 * enable, bit 1 RX enable), BAUDDIV 0x10 (at least 16). */
#include "cm_board.h"

#define UART0_BASE 0x40004000u
#define UART_DATA (*(volatile uint32_t *)(UART0_BASE + 0x00u))
#define UART_STATE (*(volatile uint32_t *)(UART0_BASE + 0x04u))
#define UART_CTRL (*(volatile uint32_t *)(UART0_BASE + 0x08u))
#define UART_INTSTATUS (*(volatile uint32_t *)(UART0_BASE + 0x0Cu))
#define UART_BAUDDIV (*(volatile uint32_t *)(UART0_BASE + 0x10u))

const uint32_t cm_board_core_hz = 25000000u;
const char cm_board_name[] = "mps2-an386 (Cortex-M4F)";

void cm_board_uart_init(void)
{
    UART_BAUDDIV = 25000000u / 1000000u; /* 1 Mbaud on the board; QEMU needs >= 16 and ignores the rate */
    if (UART_BAUDDIV < 16u) UART_BAUDDIV = 16u;
    UART_CTRL = 0x3u;
}

int cm_board_uart_rx(uint8_t *b)
{
    if (!(UART_STATE & 0x2u)) return 0;
    *b = (uint8_t)UART_DATA;
    return 1;
}

/* UART0's RX interrupt is IRQ 0 on AN385/AN386 (Application Note AN386, interrupt map). */
const uint32_t cm_board_uart_irqn = 0u;

int cm_board_uart_wake_arm(void)
{
    UART_CTRL = 0x3u | 0x8u; /* RX interrupt enable */
    return (UART_STATE & 0x2u) != 0u;
}

void cm_board_uart_wake_isr(void)
{
    UART_CTRL = 0x3u;
    UART_INTSTATUS = 0x2u; /* W1C: RX */
}

int cm_board_uart_tx_ready(void) { return !(UART_STATE & 0x1u); }
void cm_board_uart_tx(uint8_t b) { UART_DATA = b; }
