/* probe_nofloat.c - must NOT compile with MEHAS_NUMERIC_FIXED (mehas_nofloat.h poisons float
 * and double) and must compile without it: `make test-nofloat` checks both, for the host
 * compiler and for arm-none-eabi-gcc with the Cortex-M0+ flags. */
#include "mehas/mehas.h"
#include "mehas/mehas_nofloat.h"

int32_t mehas_probe_nofloat(int32_t x);
int32_t mehas_probe_nofloat(int32_t x)
{
    double half = 0.5 * (double)x; /* the fixed build must reject this line */
    return (int32_t)half;
}
