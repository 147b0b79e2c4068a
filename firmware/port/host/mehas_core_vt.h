/* mehas_core_vt.h - both numeric builds of the real core in one host program.
 *
 * The core is compiled twice (float, fixed). Each build is partially linked with the adapter
 * below into one object whose only global symbol is its table (mehas_core_float or
 * mehas_core_fixed), so host programs (SIL runner, Linux node, emulator tests) can pick the
 * build at run time with --numeric. The I/O records and the parameter set are integer-only and
 * identical in both builds; only the instance differs, so it is handled as opaque memory.
 */
#ifndef MEHAS_CORE_VT_H
#define MEHAS_CORE_VT_H

#include <stddef.h>
#include "mehas/mehas.h"

typedef struct {
    const char *name;    /* "float" or "fixed" */
    size_t ctl_size;     /* bytes of one controller instance */
    int (*init)(void *ctl);
    int (*configure)(void *ctl, const mehas_params_t *params);
    int (*reset)(void *ctl);
    int (*nbr_update)(void *ctl, const mehas_state_msg_t *msg);
    int (*nbr_update_slot)(void *ctl, uint32_t slot, const mehas_state_msg_t *msg);
    int (*step)(void *ctl, uint32_t tick, const mehas_sensors_t *in, mehas_output_t *out,
                mehas_state_msg_t *state_out);
} mehas_core_vt_t;

extern const mehas_core_vt_t mehas_core_float;
extern const mehas_core_vt_t mehas_core_fixed;

/* "float" | "fixed" -> table, NULL otherwise. */
const mehas_core_vt_t *mehas_core_by_name(const char *name);

/* Text for a mehas_err_t. */
const char *mehas_err_str(int err);

#endif
