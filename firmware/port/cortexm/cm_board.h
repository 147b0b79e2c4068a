/* cm_board.h - what a Cortex-M board file provides to the common Cortex-M port (cm_*.c).
 *
 * A board supplies its UART (the SLCAN line that carries the field bus and, in PIL, the I/O
 * bus), its core clock, where its node-id strap word lives and its linker script. Everything
 * else (startup, SysTick time base, fault handlers, SLCAN framing, port.h) is common. All
 * functions are polled: no UART interrupt is used, so a full receive queue simply leaves the
 * byte in the UART, which is the target-side flow control (docs/targets.md).
 */
#ifndef MEHAS_CM_BOARD_H
#define MEHAS_CM_BOARD_H

#include <stdint.h>

/* Core clock [Hz] (the SysTick reference). */
extern const uint32_t cm_board_core_hz;
/* Board name for the boot banner. */
extern const char cm_board_name[];

/* Enables the UART (receiver and transmitter). */
void cm_board_uart_init(void);
/* Returns 1 with a received byte in *b, 0 when none is waiting. The byte leaves the UART. */
int cm_board_uart_rx(uint8_t *b);
/* Returns 1 when the transmitter can take a byte now. */
int cm_board_uart_tx_ready(void);
/* Writes one byte; call only when cm_board_uart_tx_ready() said 1. */
void cm_board_uart_tx(uint8_t b);

/* Wake-up on receive: the UART's RX interrupt is used only to end a WFI. arm enables it (and
 * returns 1 when a byte is already waiting), the ISR disarms it. cm_board_uart_irqn is its
 * NVIC line. */
extern const uint32_t cm_board_uart_irqn;
int cm_board_uart_wake_arm(void);
void cm_board_uart_wake_isr(void);

#endif
