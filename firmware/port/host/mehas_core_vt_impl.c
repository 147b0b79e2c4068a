/* mehas_core_vt_impl.c - compiled once per numeric build and bundled with that build of the core
 * (see mehas_core_vt.h). MEHAS_VT_NAME is mehas_core_float or mehas_core_fixed. */
#include "mehas_core_vt.h"
#include "mehas/mehas_nofloat.h" /* fixed build: float and double do not compile */

#ifndef MEHAS_VT_NAME
#error "define MEHAS_VT_NAME"
#endif

static int vt_init(void *c) { return mehas_ctl_init((mehas_ctl_t *)c); }
static int vt_configure(void *c, const mehas_params_t *p) { return mehas_ctl_configure((mehas_ctl_t *)c, p); }
static int vt_reset(void *c) { return mehas_ctl_reset((mehas_ctl_t *)c); }
static int vt_nbr_update(void *c, const mehas_state_msg_t *m) { return mehas_ctl_nbr_update((mehas_ctl_t *)c, m); }
static int vt_nbr_update_slot(void *c, uint32_t slot, const mehas_state_msg_t *m)
{
    return mehas_ctl_nbr_update_slot((mehas_ctl_t *)c, slot, m);
}
static int vt_step(void *c, uint32_t tick, const mehas_sensors_t *in, mehas_output_t *out, mehas_state_msg_t *st)
{
    return mehas_ctl_step((mehas_ctl_t *)c, tick, in, out, st);
}

const mehas_core_vt_t MEHAS_VT_NAME = {
#ifdef MEHAS_NUMERIC_FIXED
    "fixed",
#else
    "float",
#endif
    sizeof(mehas_ctl_t), vt_init, vt_configure, vt_reset, vt_nbr_update, vt_nbr_update_slot, vt_step};
