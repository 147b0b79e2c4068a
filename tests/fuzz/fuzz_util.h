/* fuzz_util.h - shared by the libFuzzer harnesses in tests/fuzz/ (docs/testing.md, "Fuzzing").
 *
 * A harness defines LLVMFuzzerTestOneInput(data, size). It reads its operations from the input
 * with the fz_* readers below (an exhausted input reads as zeros, so every input is a complete
 * program), calls the code under test and checks invariants with FZ_ASSERT, which prints the
 * broken condition and aborts: libFuzzer then saves the input as crash-<sha1> and the run fails.
 */
#ifndef MEHAS_FUZZ_UTIL_H
#define MEHAS_FUZZ_UTIL_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

#define FZ_ASSERT(cond)                                                                         \
    do {                                                                                        \
        if (!(cond)) {                                                                          \
            fprintf(stderr, "%s:%d: invariant broken: %s\n", __FILE__, __LINE__, #cond);       \
            abort();                                                                            \
        }                                                                                       \
    } while (0)

typedef struct {
    const uint8_t *p;
    size_t n;
} fz_in_t;

static inline int fz_left(const fz_in_t *in) { return in->n > 0u; }

static inline uint8_t fz_u8(fz_in_t *in)
{
    uint8_t v = 0u;
    if (in->n > 0u) {
        v = in->p[0];
        in->p++;
        in->n--;
    }
    return v;
}

static inline uint16_t fz_u16(fz_in_t *in)
{
    uint16_t lo = fz_u8(in);
    return (uint16_t)(lo | (uint16_t)(fz_u8(in) << 8));
}

static inline uint32_t fz_u32(fz_in_t *in)
{
    uint32_t lo = fz_u16(in);
    return lo | ((uint32_t)fz_u16(in) << 16);
}

static inline int32_t fz_i32(fz_in_t *in)
{
    uint32_t u = fz_u32(in);
    return (u & 0x80000000u) ? -(int32_t)(~u) - 1 : (int32_t)u;
}

static inline void fz_bytes(fz_in_t *in, uint8_t *out, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++) out[i] = fz_u8(in);
}

#endif /* MEHAS_FUZZ_UTIL_H */
