/* mehas_f32.h - the core's parameter values travel as IEEE 754 binary32 bit patterns
 * (mehas_params_set / mehas_params_get, the PARAM_* frames): conversions for host programs.
 * Host only (it uses double, which the fixed build forbids); header-only, static inline. */
#ifndef MEHAS_F32_H
#define MEHAS_F32_H

#include <stdint.h>
#include <string.h>

/* v rounded to binary32 (round to nearest), as its bit pattern. */
static inline uint32_t mehas_f32_bits(double v)
{
    float f = (float)v;
    uint32_t b;
    memcpy(&b, &f, sizeof b);
    return b;
}

/* The binary32 value of a bit pattern, widened exactly to double. */
static inline double mehas_f32_value(uint32_t bits)
{
    float f;
    memcpy(&f, &bits, sizeof f);
    return (double)f;
}

#endif /* MEHAS_F32_H */
