/* mehas_port_blank.c - the port contract with nothing behind it. It exists to show what a port
 * must provide and to prove that the core plus a port link on every target (make cross). */
#include "port.h"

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
int mehas_port_can_send(uint8_t bus, const mehas_port_frame_t *frame) { (void)bus; (void)frame; return MEHAS_OK; }
int mehas_port_can_recv(uint8_t bus, mehas_port_frame_t *frame) { (void)bus; (void)frame; return 0; }
int mehas_port_params_save(const mehas_params_t *params) { (void)params; return MEHAS_OK; }
int mehas_port_params_load(mehas_params_t *params) { (void)params; return MEHAS_ERR_STATE; }

/* A minimal node loop on the blank port: configure with defaults, run periods forever. */
static mehas_ctl_t ctl;
static mehas_params_t params;

int main(void)
{
    uint32_t tick = 0u;
    mehas_params_default(&params);
    if (mehas_port_init() != MEHAS_OK || mehas_ctl_init(&ctl) != MEHAS_OK ||
        mehas_ctl_configure(&ctl, &params) != MEHAS_OK || mehas_ctl_reset(&ctl) != MEHAS_OK) {
        mehas_port_valve_safe();
        return 1;
    }
    for (;;) {
        mehas_sensors_t s;
        mehas_output_t out;
        mehas_state_msg_t msg;
        mehas_port_frame_t f;
        uint64_t t_next = mehas_port_time_us() + ctl.period_us;
        while (mehas_port_can_recv(MEHAS_PORT_BUS_FIELD, &f) == 1) {
            /* decode neighbour states here (CAN codec) */
        }
        (void)mehas_port_read_sensors(&s);
        if (mehas_ctl_step(&ctl, tick, &s, &out, &msg) != MEHAS_OK) {
            mehas_port_valve_safe();
            return 1;
        }
        (void)mehas_port_write_valve(out.u_V_q24);
        tick++;
        (void)mehas_port_wait_until_us(t_next);
    }
}
