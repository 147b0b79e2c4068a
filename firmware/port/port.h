/* port.h - what a target must provide to run a mehas node (the port contract).
 *
 * The core (firmware/core) never calls these: it is pure. The node application that drives the
 * core (state machine, CAN protocol, timing) calls them, so a new target implements exactly
 * this file. firmware/port/blank/ implements every function as a stub that compiles anywhere;
 * firmware/port/linux/ implements them on SocketCAN and clock_nanosleep.
 *
 * All functions return 0 (MEHAS_OK) or a negative mehas_err_t unless stated.
 */
#ifndef MEHAS_PORT_H
#define MEHAS_PORT_H

#include <stdint.h>
#include "mehas/mehas.h"

#define MEHAS_PORT_BUS_FIELD 0u /* neighbour states, supervisor traffic */
#define MEHAS_PORT_BUS_IO 1u    /* HIL only: stands in for the ADC/DAC wiring */

typedef struct {
    uint32_t id;      /* 11-bit identifier */
    uint8_t len;      /* 0..8 */
    uint8_t data[8];
} mehas_port_frame_t;

int mehas_port_init(void);

/* Monotonic time [us]. */
uint64_t mehas_port_time_us(void);

/* Blocks until the absolute monotonic time t_us (the period boundary). */
int mehas_port_wait_until_us(uint64_t t_us);

/* Samples the sensors at the start of a period. */
int mehas_port_read_sensors(mehas_sensors_t *out);

/* Applies the valve command, held until the next call. */
int mehas_port_write_valve(int32_t u_V_q24);

/* Puts the valve in its safe state at once (0 V, spool centred). Must not fail. */
void mehas_port_valve_safe(void);

/* Classic CAN. recv is non-blocking: returns 1 with a frame, 0 when none is pending. */
int mehas_port_can_send(uint8_t bus, const mehas_port_frame_t *frame);
int mehas_port_can_recv(uint8_t bus, mehas_port_frame_t *frame);

/* Non-volatile parameter storage (save/restore). load returns MEHAS_ERR_STATE when empty. */
int mehas_port_params_save(const mehas_params_t *params);
int mehas_port_params_load(mehas_params_t *params);

#endif
