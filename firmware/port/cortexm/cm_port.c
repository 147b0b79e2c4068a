/* cm_port.c - port.h on the common Cortex-M layer: SysTick time, the SLCAN line for the field
 * bus, the I/O bus's sensor frames standing in for the ADC, the valve command register
 * standing in for the DAC, and the NV record (cm_nv.c). */
#include "cm_board.h"
#include "cm_sys.h"
#include "port.h"

static volatile int32_t valve_u_V_q24; /* the DAC register's stand-in */
static volatile uint8_t valve_is_safe = 1u;
static mehas_sensors_t last_sample;

int mehas_port_init(void)
{
    cm_board_uart_init();
    cm_time_init();
    return MEHAS_OK;
}

uint64_t mehas_port_time_us(void) { return cm_time_us(); }

int mehas_port_wait_until_us(uint64_t t_us)
{
    while (cm_time_us() < t_us) cm_line_service();
    return MEHAS_OK;
}

/* The latest sensor pair from the I/O bus (IO_SENS_A/B with equal counters, this node's). */
int mehas_port_read_sensors(mehas_sensors_t *out)
{
    mehas_frame_t f;
    uint32_t n;
    for (n = 0; n < 16u && cm_line_recv(CM_BUS_IO, &f) == 1; n++) {
        if (MEHAS_CAN_FN(f.id) == MEHAS_FN_IO_SENS_A) mehas_unpack_sens_a(&f, &last_sample);
        if (MEHAS_CAN_FN(f.id) == MEHAS_FN_IO_SENS_B) mehas_unpack_sens_b(&f, &last_sample);
    }
    *out = last_sample;
    return MEHAS_OK;
}

int mehas_port_write_valve(int32_t u_V_q24)
{
    valve_u_V_q24 = u_V_q24;
    valve_is_safe = 0u;
    return MEHAS_OK;
}

void mehas_port_valve_safe(void)
{
    valve_u_V_q24 = 0;
    valve_is_safe = 1u;
}

int cm_port_valve_is_safe(void) { return valve_is_safe; }

int mehas_port_can_send(uint8_t bus, const mehas_frame_t *frame)
{
    if (bus != MEHAS_PORT_BUS_FIELD) return MEHAS_ERR_ARG;
    return cm_line_send(frame);
}

int mehas_port_can_recv(uint8_t bus, mehas_frame_t *frame)
{
    if (bus != MEHAS_PORT_BUS_FIELD) return MEHAS_ERR_ARG;
    return cm_line_recv(CM_BUS_FIELD, frame);
}

/* The field bus is an SLCAN line over a UART here: there is no CAN controller whose error
 * counters could go passive or off, so the state is always error-active (port.h allows that for
 * a port that cannot tell). A full transmit line is reported by cm_line_send as MEHAS_ERR_STATE,
 * which the loop counts toward the blocked-transmit fault. */
uint8_t mehas_port_can_state(uint8_t bus)
{
    (void)bus;
    return MEHAS_BUS_STATE_ACTIVE;
}
