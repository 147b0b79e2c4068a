/* mehas_port_blank.c - the port contract (port.h) with nothing behind it, and the main loop a
 * target runs. It shows what a port must provide and proves that the core, the protocol and the
 * node application link on every target (make cross: Cortex-M0+ fixed, Cortex-M4F float). A
 * real port replaces each stub with its timer, ADC, DAC, CAN controller and flash. */
#include "mehas_node_loop.h"
#include "port.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

int mehas_port_init(void) { return MEHAS_OK; }
uint64_t mehas_port_time_us(void) { return 0u; }
int mehas_port_wait_until_us(uint64_t t_us) { (void)t_us; return MEHAS_OK; }
int mehas_port_read_sensors(mehas_sensors_t *out)
{
    out->x1_m_q24 = 0;
    out->x2_m_s_q24 = 0;
    out->x3_N_q11 = 0;
    return MEHAS_OK;
}
int mehas_port_write_valve(int32_t u_V_q24) { (void)u_V_q24; return MEHAS_OK; }
void mehas_port_valve_safe(void) {}
int mehas_port_can_send(uint8_t bus, const mehas_frame_t *frame) { (void)bus; (void)frame; return MEHAS_OK; }
int mehas_port_can_recv(uint8_t bus, mehas_frame_t *frame) { (void)bus; (void)frame; return 0; }
uint8_t mehas_port_can_state(uint8_t bus) { (void)bus; return MEHAS_BUS_STATE_ACTIVE; }
int mehas_port_nv_write(uint8_t slot, const uint8_t *data, uint32_t len)
{
    (void)slot; (void)data; (void)len;
    return MEHAS_OK;
}
int mehas_port_nv_read(uint8_t slot, uint8_t *data, uint32_t len)
{
    uint32_t i;
    (void)slot;
    for (i = 0; i < len; i++) data[i] = 0xFFu; /* erased */
    return MEHAS_OK;
}

/* The controller instance: static, sized for the build's core (no malloc). */
static mehas_ctl_t ctl;
static mehas_node_loop_t loop;

int main(void)
{
    if (mehas_node_loop_init(&loop, &MEHAS_VT_NAME, &ctl, 1u, 0, 0) != MEHAS_OK) {
        mehas_port_valve_safe();
        return 1;
    }
    for (;;) {
        mehas_node_loop_period(&loop);
    }
}
