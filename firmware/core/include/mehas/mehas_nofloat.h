/* mehas_nofloat.h - in the fixed-point build, float and double cannot be used.
 *
 * Include it after every other header of a firmware source file (core, protocol, node
 * application). With MEHAS_NUMERIC_FIXED defined (the Cortex-M0+ build and the host's fixed
 * core), any later use of `float` or `double` fails to compile ("attempt to use poisoned"), so
 * no floating-point code can creep into the fixed build; `make test-cross` still checks the
 * objects for soft-float helpers and FPU instructions. Without MEHAS_NUMERIC_FIXED it does
 * nothing. tests/c/probe_nofloat.c proves it (make test-nofloat).
 */
#ifndef MEHAS_NOFLOAT_H
#define MEHAS_NOFLOAT_H
#if defined(MEHAS_NUMERIC_FIXED) && defined(__GNUC__)
#pragma GCC poison float double
#endif
#endif
