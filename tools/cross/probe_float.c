/* probe_float.c - a deliberate violation for the link allowlist's self-check (make test-cross):
 * linked into a copy of the M0+ image, it pulls in soft-float and libm code that the allowlist
 * must reject. Never part of a real image. */
#include <math.h>
#include <stdint.h>

float mehas_probe_float(uint32_t a, int64_t b);
float mehas_probe_float(uint32_t a, int64_t b)
{
    const double d = (double)b;   /* __aeabi_l2d */
    const float f = (float)a;     /* __aeabi_ui2f */
    return sinf(f) + (float)d;    /* sinf, __aeabi_d2f, __aeabi_fadd */
}
