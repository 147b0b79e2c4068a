/* bench_prims.c - the fixed build's hand-written ARMv6-M primitives against their C references,
 * run on the Cortex-M0 model by tools/bench/target_bench.py (the host cannot execute Thumb-1):
 * mh_mul_words (four MULS) against mh_mul_words_c, mh_acc_round_add (the rounding bit through the
 * carry flag, ADCS carries) against mh_acc_round_add_c, mh_round_words (the same rounding, register
 * and immediate shifts) and mh_round_hi against their C forms, mh_add, mh_sub and mh_neg (the
 * overflow flag) against mh_add_c, mh_sub_c and mh_neg_c, mh_acc_out and mh_add_words (ADDS, ADCS)
 * against mh_acc_out_c and mh_add_words_c, over edge values and a pseudo-random sweep on the target itself. In the float image (no
 * fixed-point primitives) the entry point reports 0 cases. */
#include <stdint.h>

#include "mehas_num.h"

typedef struct {
    uint32_t n_cases;   /* out: cases compared */
    uint32_t bad_mul;   /* out: mh_mul_words != mh_mul_words_c */
    uint32_t bad_acc;   /* out: mh_acc_round_add, mh_round_words, mh_round_hi, mh_add, mh_sub, mh_neg,
                         * mh_acc_out or mh_add_words != its C form */
    uint32_t asm_used;  /* out: 1 when the image has the hand-written forms (MH_ASM_ARMV6M) */
} bench_prims_t;

bench_prims_t bench_prims;

void bench_prims_check(void);

#ifdef MEHAS_NUMERIC_FIXED
static uint32_t rng = 0x2545F491u;
static uint32_t next_u32(void) /* xorshift32 */
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}

static const uint32_t edge[] = {0u, 1u, 2u, 0x7FFFu, 0x8000u, 0xFFFFu, 0x10000u, 0x10001u, 0x1FFFFFFFu, 0x20000000u,
                                0x3FFFFFFFu, 0x40000000u, 0x7FFFFFFFu, 0x80000000u, 0x80000001u, 0xBFFFFFFFu,
                                0xC0000000u, 0xC0000001u, 0xE0000000u, 0xFFFF0000u, 0xFFFF8000u, 0xFFFFFFFEu,
                                0xFFFFFFFFu};
#define N_EDGE ((uint32_t)(sizeof edge / sizeof edge[0]))
#define N_RANDOM 20000u

static int32_t as_i32(uint32_t u) { return (u & 0x80000000u) ? -(int32_t)(~u) - 1 : (int32_t)u; }

static void check_pair(int32_t a, int32_t b, uint32_t sh, uint32_t acc_hi, uint32_t acc_lo)
{
    int32_t h1, h2, ah1, ah2;
    uint32_t l1, l2, al1, al2;
    mh_acc_t acc;
    bench_prims.n_cases++;
    mh_mul_words(a, b, &h1, &l1);
    mh_mul_words_c(a, b, &h2, &l2);
    if (h1 != h2 || l1 != l2) bench_prims.bad_mul++;
    /* the accumulate: a product of a gain mantissa (|m| < 2^30) with a signal, an accumulator
     * inside +-2^62 (high word in [-2^30, 2^30)), 0 < sh < 32 */
    {
        const int32_t m = as_i32((uint32_t)a & 0x7FFFFFFFu) >> 1; /* |m| < 2^30 */
        const int32_t hi_acc = as_i32(acc_hi) >> 2;                 /* [-2^29, 2^29) */
        mh_mul_words_c(m, b, &h2, &l2);
        acc = mh_i64_words((uint32_t)hi_acc, acc_lo);
        mh_acc_round_add(acc, h2, l2, (int32_t)sh, &ah1, &al1);
        mh_acc_round_add_c(acc, h2, l2, (int32_t)sh, &ah2, &al2);
        if (ah1 != ah2 || al1 != al2) bench_prims.bad_acc++;
        /* the rounded, saturated product: register shifts (sh here) and immediate ones (the
         * signal products' constant shifts, and both ends) */
        if (mh_round_words(h2, l2, (int32_t)sh) != mh_round_words_c(h2, l2, (int32_t)sh) ||
            mh_round_words(h2, l2, 1) != mh_round_words_c(h2, l2, 1) ||
            mh_round_words(h2, l2, 7) != mh_round_words_c(h2, l2, 7) ||
            mh_round_words(h2, l2, 16) != mh_round_words_c(h2, l2, 16) ||
            mh_round_words(h2, l2, 24) != mh_round_words_c(h2, l2, 24) ||
            mh_round_words(h2, l2, 31) != mh_round_words_c(h2, l2, 31) ||
            mh_round_hi(h2, l2, 31 + (int32_t)sh) != mh_round_hi_c(h2, l2, 31 + (int32_t)sh) ||
            mh_round_hi(h2, l2, 62) != mh_round_hi_c(h2, l2, 62)) {
            bench_prims.bad_acc++;
        }
    }
    /* the saturating add and subtract (Thumb-1: the overflow flag), the accumulator's output
     * (an accumulator inside +-2^62) */
    if (mh_add(a, b) != mh_add_c(a, b) || mh_sub(a, b) != mh_sub_c(a, b) || mh_neg(a) != mh_neg_c(a)) {
        bench_prims.bad_acc++;
    }
    {
        /* |hi| <= 2^30: half of them below 2^7 (the output fits int32), half wide (the rails) */
        const uint32_t n = (acc_lo & 1u) ? 24u + ((acc_lo >> 1) & 7u) : 1u + ((acc_lo >> 1) & 15u);
        acc = mh_i64_words((uint32_t)(as_i32(acc_hi) >> n), (uint32_t)b ^ acc_lo);
    }
    if (mh_acc_out(acc, 0) != mh_acc_out_c(acc, 0)) bench_prims.bad_acc++;
    {
        /* the two-word add: a term below 2^30 in magnitude on an accumulator inside +-2^62 */
        int32_t wh1, wh2;
        uint32_t wl1, wl2;
        mh_add_words(acc, a >> 2, (uint32_t)b, &wh1, &wl1);
        mh_add_words_c(acc, a >> 2, (uint32_t)b, &wh2, &wl2);
        if (wh1 != wh2 || wl1 != wl2) bench_prims.bad_acc++;
    }
}

void bench_prims_check(void)
{
    uint32_t i, j;
    bench_prims.n_cases = 0u;
    bench_prims.bad_mul = 0u;
    bench_prims.bad_acc = 0u;
    bench_prims.asm_used = MH_ASM_ARMV6M;
    for (i = 0; i < N_EDGE; i++) {
        for (j = 0; j < N_EDGE; j++) {
            check_pair(as_i32(edge[i]), as_i32(edge[j]), 1u + (i + j) % 31u, edge[j], edge[i]);
        }
    }
    for (i = 0; i < N_RANDOM; i++) {
        const uint32_t a = next_u32(), b = next_u32(), r = next_u32(), lo = next_u32();
        check_pair(as_i32(a), as_i32(b), 1u + r % 31u, r, lo);
    }
}
#else
void bench_prims_check(void)
{
    bench_prims.n_cases = 0u;
    bench_prims.bad_mul = 0u;
    bench_prims.bad_acc = 0u;
    bench_prims.asm_used = 0u;
}
#endif
