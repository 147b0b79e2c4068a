/* port.h - what a target must provide to run a mehas node (the port contract).
 *
 * The core (firmware/core) never calls these: it is pure. The portable node loop
 * (firmware/app/mehas_node_loop.c: state machine, CAN protocol, timing) calls them, so a new
 * target implements exactly this file and calls mehas_node_loop_period() from its main loop.
 * firmware/port/blank/ implements every function as a stub that compiles anywhere (make cross
 * links it for Cortex-M0+ and M4F). The Linux HIL node (firmware/port/linux/) drives the same
 * node application from SocketCAN or UDP, with the emulator's I/O bus standing in for the ADC
 * and DAC below.
 *
 * All functions return 0 (MEHAS_OK) or a negative mehas_err_t unless stated.
 */
#ifndef MEHAS_PORT_H
#define MEHAS_PORT_H

#include <stdint.h>
#include "mehas/mehas.h"
#include "mehas_proto.h" /* mehas_frame_t: 11-bit id, dlc, 8 data bytes */

#define MEHAS_PORT_BUS_FIELD 0u /* neighbour states, supervisor traffic */

int mehas_port_init(void);

/* Monotonic time [us]; must not wrap within the node's life (64 bits of microseconds). */
uint64_t mehas_port_time_us(void);

/* Blocks until the absolute monotonic time t_us (the period boundary); returns at once when
 * t_us has passed. */
int mehas_port_wait_until_us(uint64_t t_us);

/* Samples the sensors at the start of a period (ADC). A negative return is a sensor fault. */
int mehas_port_read_sensors(mehas_sensors_t *out);

/* Applies the valve command (DAC), held until the next call. */
int mehas_port_write_valve(int32_t u_V_q24);

/* Puts the valve in its safe state at once (0 V, spool centred). Must not fail. */
void mehas_port_valve_safe(void);

/* Classic CAN. send queues one frame (MEHAS_ERR_STATE when the mailbox/queue is full, any other
 * negative value for another refusal: the loop counts each as a transmit failure, and a full
 * queue for MEHAS_TX_BLOCKED_PERIODS periods in a row faults a running node); recv is
 * non-blocking: returns 1 with a frame, 0 when none is pending. */
int mehas_port_can_send(uint8_t bus, const mehas_frame_t *frame);
int mehas_port_can_recv(uint8_t bus, mehas_frame_t *frame);

/* The controller's fault-confinement state now: MEHAS_BUS_STATE_ACTIVE, _PASSIVE or _OFF
 * (mehas_proto.h), e.g. from the error counters / status register. Called once per period. A
 * port that cannot tell returns MEHAS_BUS_STATE_ACTIVE. Bus-off faults an ARMED or RUNNING node;
 * the port may restart the controller (automatic bus-off recovery) but the node stays in FAULT
 * until a RESET_FAULT arrives after the port reports the bus back. */
uint8_t mehas_port_can_state(uint8_t bus);

/* Non-volatile storage: two slots (0 = A, 1 = B) of at least MEHAS_PORT_NV_SLOT_BYTES each, for
 * the parameter record (the loop writes the format: sequence number, version, length, CRC-32;
 * docs/node.md). write erases the slot and programs len bytes from its start; a power cut may
 * stop it anywhere (the slot then holds any mix of erased, old and new bytes), but it must never
 * touch the other slot. read copies the slot's first len bytes (an erased slot reads 0xFF). */
#define MEHAS_PORT_NV_SLOT_BYTES 512u
int mehas_port_nv_write(uint8_t slot, const uint8_t *data, uint32_t len);
int mehas_port_nv_read(uint8_t slot, uint8_t *data, uint32_t len);

#endif
