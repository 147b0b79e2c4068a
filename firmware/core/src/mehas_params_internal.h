/* mehas_params_internal.h - binary32 helpers shared by the parameter path and configure. */
#ifndef MEHAS_PARAMS_INTERNAL_H
#define MEHAS_PARAMS_INTERNAL_H
#include <stdint.h>
#include "mehas/mehas.h"

int mehas_f32_is_finite(uint32_t bits);
int mehas_f32_is_integer(uint32_t bits);
/* Integer value of an integer-valued pattern with |v| < 2^30. */
int32_t mehas_f32_to_int(uint32_t bits);
/* Range/finite/integer check of one value for parameter id (no store). */
int mehas_param_check(mehas_param_id_t id, uint32_t bits);
#endif
