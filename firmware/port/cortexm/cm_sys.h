/* cm_sys.h - the common Cortex-M layer: startup, SysTick time base, semihosting (test builds),
 * the SLCAN line and the fault report. Board-independent; see cm_board.h for the board part. */
#ifndef MEHAS_CM_SYS_H
#define MEHAS_CM_SYS_H

#include <stdint.h>

#include "mehas_proto.h"

/* The word startup writes over the free stack; tools/pil reads the high-water mark from it. */
#define CM_STACK_PAINT 0x5AC4D0E5u

/* ---- time base (SysTick, 1 ms interrupt + the down-counter for the microseconds) ---------- */
void cm_time_init(void);
uint64_t cm_time_us(void);

/* ---- the node-id strap: a word outside .data/.bss that the board's boot environment sets
 * (a DIP switch or option byte on hardware; QEMU's `-device loader,addr=...,data=...`).
 * Valid when its upper half is CM_STRAP_MAGIC; the low 7 bits are the node id. ----------- */
#define CM_STRAP_MAGIC 0x4D48u /* "MH" */
uint8_t cm_strap_node_id(void); /* 0 when the strap is absent or invalid */

/* ---- the SLCAN line over the board UART ------------------------------------------------- */
#define CM_BUS_FIELD 0u
#define CM_BUS_IO 1u
/* Moves received bytes from the UART into the receive queues while both have room (flow
 * control: a full queue leaves the byte in the UART). Handles the LAWICEL commands O, C, S,
 * V, N. Call it often; it never blocks. */
void cm_line_service(void);
/* Sends one frame as an SLCAN line, waiting for the UART (receiving meanwhile). Returns 0, or
 * MEHAS_ERR_STATE while the host has not opened the channel (the frame is dropped). */
int cm_line_send(const mehas_frame_t *f);
/* Takes one received frame of a bus (CM_BUS_FIELD, CM_BUS_IO): 1 with a frame, 0 when none. */
int cm_line_recv(uint8_t bus, mehas_frame_t *f);
/* Sleeps (WFI) until a byte arrives or the next SysTick, unless a frame is queued or a byte
 * is waiting. Lets an emulator run its I/O instead of a spinning guest. */
void cm_line_idle(void);
/* Whether the host opened the channel ('O'). */
int cm_line_is_open(void);
/* Counters: frames dropped while closed; malformed lines. */
uint32_t cm_line_dropped(void);
uint32_t cm_line_bad_lines(void);

/* ---- semihosting: MEHAS_TEST_BUILD only; empty in a product image ----------------------- */
void cm_semi_puts(const char *s);
void cm_semi_exit(uint32_t code);

/* ---- fault handling -------------------------------------------------------------------- */
/* The node id the fault report names, and the hook that puts the valve safe (set by the board
 * main before anything can fault). */
void cm_fault_setup(uint8_t node_id, void (*valve_safe)(void));
/* Called by every fault vector: valve safe, STATUS(FAULT) on the bus, then (test build) exit
 * with code CM_EXIT_HARDFAULT or (product) keep reporting. Never returns. */
void cm_fault_report(const char *what);
/* Whether the valve is in its safe state (cm_port.c): 1 after mehas_port_valve_safe() until the
 * next mehas_port_write_valve(). */
int cm_port_valve_is_safe(void);
/* Set by cm_fault_report before it sends: the line then ignores the forced-fault command. */
extern volatile uint8_t cm_in_fault;
#define CM_EXIT_HARDFAULT 3u

#endif
