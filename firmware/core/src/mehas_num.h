/* mehas_num.h - the numeric layer: the controller is written once against these primitives and
 * built twice. Internal to the core.
 *
 * Signals (mehas_num_t) carry a fixed Q format per signal (MEHAS_Q_* in mehas.h, Q_* below);
 * every primitive names the Q formats of its operands and result. In the float build the Q
 * arguments are ignored and the primitives are plain float32 arithmetic.
 *
 * Fixed build: signals are int32 with value = raw * 2^-Q. Gains (mehas_gain_t) are block floating
 * point, value = m * 2^-e with |m| in [2^29, 2^30) (or m = 0), so a parameter keeps 30
 * significant bits whatever its magnitude. Products use int64 intermediates. Every primitive
 * rounds to nearest (ties up) and SATURATES to the int32 range of its result; none wraps.
 * Right shifts of negative values rely on arithmetic shift, checked at compile time below.
 */
#ifndef MEHAS_NUM_H
#define MEHAS_NUM_H

#include <stdint.h>
#include "mehas/mehas.h"

/* The primitives are a few instructions each and sit on the control step's path: always
 * inline them, also under -Os (which otherwise outlines the ones used often and pays a call per
 * signal operation). The larger fixed-point ones (square root, division, left shifts) are
 * MH_INLINE_BIG: the compiler decides (code size matters on a Cortex-M0+). */
#if defined(__GNUC__)
#define MH_INLINE static inline __attribute__((always_inline))
#else
#define MH_INLINE static inline
#endif
#define MH_INLINE_BIG static inline

/* A branch hint for the layout (the clamp is the rare side); no effect on any value. */
#if defined(__GNUC__)
#define MH_LIKELY(x) __builtin_expect(!!(x), 1)
#else
#define MH_LIKELY(x) (x)
#endif

/* Internal formats beyond the API ones. */
#define Q_X1 MEHAS_Q_X1
#define Q_X2 MEHAS_Q_X2
#define Q_X3 MEHAS_Q_X3
#define Q_Z3 MEHAS_Q_Z3
#define Q_V MEHAS_Q_S
#define Q_U MEHAS_Q_U
#define Q_P 0    /* pressure [Pa], +-2.1e9 Pa */
#define Q_PHI 15 /* sqrt(pressure) [sqrt(Pa)], +-65536 */
#define Q_T 31   /* period [s], < 1 s */
#define Q_TAU 24 /* extrapolation horizon [s], < 128 s */
#define Q_X3D 4  /* force rate [N/s], +-1.3e8 N/s */
#define Q_FLOW 8 /* sqrt(Pa)*V, +-8.4e6 */
#define Q_ACC_GUARD 8 /* extra fractional bits kept in accumulators */

#ifdef MEHAS_NUMERIC_FIXED

/* Arithmetic right shift of negative values is implementation-defined in C99; the core needs
 * it to be arithmetic (true for GCC, Clang, IAR, armcc). Fails to compile otherwise. */
typedef char mehas_asr_check_[((-8 >> 1) == -4) ? 1 : -1];

typedef int64_t mh_acc_t;

MH_INLINE int32_t mh_sat32(int64_t v)
{
    return (v > (int64_t)INT32_MAX) ? INT32_MAX : ((v < (int64_t)INT32_MIN) ? INT32_MIN : (int32_t)v);
}

/* Converting an unsigned value above the signed maximum to the signed type is
 * implementation-defined in C99; the core needs it to be modulo 2^N (two's complement: GCC,
 * Clang, IAR, armcc), so that a pair of 32-bit words is an int64 for free. Fails to compile
 * otherwise. */
typedef char mehas_mod_conv_check_[((int64_t)(uint64_t)0xFFFFFFFF00000000ull == -((int64_t)1 << 32)) ? 1 : -1];

/* The int64 with high word hi and low word lo (two's complement). */
MH_INLINE int64_t mh_i64_words(uint32_t hi, uint32_t lo)
{
    return (int64_t)(((uint64_t)hi << 32) | (uint64_t)lo);
}

/* (v + 2^(sh-1)) >> sh for 0 < sh <= 62 and |v| <= 2^62, on 32-bit words: the compiler's
 * 64-bit shift by a variable amount is a library call on Cortex-M. Exact (same result as the
 * 64-bit expression). Q: any; cannot overflow. */
MH_INLINE int64_t mh_rshr64(int64_t v, int32_t sh)
{
    uint32_t lo = (uint32_t)v; /* modulo 2^32: well defined */
    int32_t hi = (int32_t)(v >> 32); /* |hi| <= 2^30 */
    if (sh <= 32) {
        const uint32_t l2 = lo + ((uint32_t)1u << (sh - 1));
        hi += (l2 < lo) ? 1 : 0; /* carry */
        if (sh == 32) {
            return (int64_t)hi;
        }
        return mh_i64_words((uint32_t)(hi >> sh), (l2 >> sh) | ((uint32_t)hi << (32 - sh)));
    }
    hi += (int32_t)((uint32_t)1u << (sh - 33)); /* the rounding bit lies in the high word */
    return (int64_t)(hi >> (sh - 32));
}

/* v * 2^n for n > 0, saturating to +-(2^61) (so that an accumulator at +-2^62 plus a saturated
 * term cannot overflow int64). |v| must be < 2^62. Q: any; saturates. */
MH_INLINE int64_t mh_shl64_sat(int64_t v, int32_t n)
{
    const int64_t lim = (int64_t)1 << 61;
    {
        if (v == 0) {
            return 0;
        }
        if (n >= 61) {
            return (v > 0) ? lim : -lim;
        }
        if (v >= (lim >> n)) {
            return lim;
        }
        if (v <= -(lim >> n)) {
            return -lim;
        }
        return v * ((int64_t)1 << n);
    }
}

/* v * 2^-sh, rounded; sh < 0 shifts left, saturating to +-(2^61). |v| must be < 2^62.
 * Q: any; saturates. */
MH_INLINE int64_t mh_shift64(int64_t v, int32_t sh)
{
    if (sh > 0) {
        return (sh > 62) ? 0 : mh_rshr64(v, sh);
    }
    return (sh < 0) ? mh_shl64_sat(v, -sh) : v;
}

/* a * b, exact, as two words hi * 2^32 + lo, from four 16 x 16 -> 32-bit products: ARMv6-M
 * (Cortex-M0/M0+) has no long multiply, and the compiler's 64 x 64 helper does twice this work.
 * The high halves are signed (a >> 16 in [-2^15, 2^15)) and the low halves unsigned, so every
 * partial product and partial sum fits int32 (the largest, 32767 * 65535 + 65535, is below
 * 2^31) and no sign fix-up is needed. Q: any; exact. */
MH_INLINE void mh_mul_words_c(int32_t a, int32_t b, int32_t *hi, uint32_t *lo)
{
    const int32_t ah = a >> 16, bh = b >> 16;
    const int32_t al = (int32_t)((uint32_t)a & 0xFFFFu), bl = (int32_t)((uint32_t)b & 0xFFFFu);
    const uint32_t ll = (uint32_t)al * (uint32_t)bl;
    const int32_t t = ah * bl + (int32_t)(ll >> 16);               /* |t| < 2^31 */
    const int32_t t2 = al * bh + (int32_t)((uint32_t)t & 0xFFFFu); /* |t2| < 2^31 */
    *hi = ah * bh + (t >> 16) + (t2 >> 16);
    *lo = ((uint32_t)t2 << 16) | (ll & 0xFFFFu);
}

/* The same product on ARMv6-M with GCC or clang: the steps of mh_mul_words_c (the reference) written
 * out in Thumb-1, four MULS and sixteen data-processing instructions in five low registers. The
 * compiler's version of the same C spills partial products to the stack inside the step's
 * loops (register pressure on eight low registers). Same value for every a, b: the bench checks
 * it against mh_mul_words_c on the Cortex-M0 model (tools/bench/target_bench.py, "primitives"),
 * and every step of the bench equals the host's. -DMEHAS_NO_ASM builds the C forms instead.
 * Q: any; exact. */
#if defined(__ARM_ARCH_6M__) && defined(__GNUC__) && !defined(MEHAS_NO_ASM)
#define MH_ASM_ARMV6M 1
MH_INLINE void mh_mul_words(int32_t a, int32_t b, int32_t *hi, uint32_t *lo)
{
    uint32_t ra = (uint32_t)a, rb = (uint32_t)b, ah, bh, t;
    __asm__(".syntax unified\n\t"          /* GCC hands Thumb-1 inline asm over in divided syntax */
            "asrs %[ah], %[a], #16\n\t"  /* ah = a >> 16 (signed) */
            "uxth %[a], %[a]\n\t"        /* al */
            "asrs %[bh], %[b], #16\n\t"  /* bh */
            "uxth %[b], %[b]\n\t"        /* bl */
            "movs %[t], %[a]\n\t"
            "muls %[t], %[b]\n\t"        /* ll = al bl */
            "muls %[b], %[ah]\n\t"       /* ah bl */
            "muls %[a], %[bh]\n\t"       /* al bh */
            "muls %[ah], %[bh]\n\t"      /* ah bh */
            "lsrs %[bh], %[t], #16\n\t"
            "adds %[b], %[b], %[bh]\n\t" /* t1 = ah bl + (ll >> 16) */
            "uxth %[bh], %[b]\n\t"
            "adds %[a], %[a], %[bh]\n\t" /* t2 = al bh + (t1 & 0xFFFF) */
            "asrs %[b], %[b], #16\n\t"
            "adds %[ah], %[ah], %[b]\n\t"
            "asrs %[b], %[a], #16\n\t"
            "adds %[ah], %[ah], %[b]\n\t" /* hi = ah bh + (t1 >> 16) + (t2 >> 16) */
            "lsls %[a], %[a], #16\n\t"
            "uxth %[t], %[t]\n\t"
            "orrs %[t], %[a]"              /* lo = (t2 << 16) | (ll & 0xFFFF) */
            : [a] "+l"(ra), [b] "+l"(rb), [ah] "=&l"(ah), [bh] "=&l"(bh), [t] "=&l"(t)
            :
            : "cc");
    *hi = (int32_t)ah;
    *lo = t;
}
#else
#define MH_ASM_ARMV6M 0
MH_INLINE void mh_mul_words(int32_t a, int32_t b, int32_t *hi, uint32_t *lo) { mh_mul_words_c(a, b, hi, lo); }
#endif

MH_INLINE int64_t mh_mul64_parts(int32_t a, int32_t b)
{
    int32_t hi;
    uint32_t lo;
    mh_mul_words(a, b, &hi, &lo);
    return mh_i64_words((uint32_t)hi, lo);
}

/* Signal/gain product, 32 x 32 -> 64 bits. Q: qa + qb; exact (cannot overflow). */
MH_INLINE int64_t mh_mul64(int32_t a, int32_t b)
{
#if defined(__ARM_ARCH_6M__)
    return mh_mul64_parts(a, b);
#else
    return (int64_t)a * (int64_t)b; /* one SMULL on ARMv7-M, one IMUL on x86-64 */
#endif
}

MH_INLINE int64_t mh_clamp62(int64_t v)
{
    const int64_t lim = (int64_t)1 << 62;
    return (v > lim) ? lim : ((v < -lim) ? -lim : v);
}

/* -2^30 <= hi < 2^30 (an int64 with high word hi is inside the +-2^62 clamp but for +2^62
 * itself): bits 31 and 30 of hi are equal. Two instructions on ARMv6-M, no constants. */
MH_INLINE int mh_in_clamp(int32_t hi)
{
    return ((((uint32_t)hi ^ ((uint32_t)hi << 1)) & 0x80000000u) == 0u);
}

/* acc + (thi 2^32 + tlo) on 32-bit words: *ahi, *alo. The callers bound the sum's high word
 * (below 2^31 in magnitude), so nothing overflows. Q: any; exact. */
MH_INLINE void mh_add_words_c(mh_acc_t acc, int32_t thi, uint32_t tlo, int32_t *ahi, uint32_t *alo)
{
    *alo = (uint32_t)acc + tlo; /* modulo 2^32 */
    *ahi = (int32_t)(acc >> 32) + thi + ((*alo < tlo) ? 1 : 0);
}
#if MH_ASM_ARMV6M
/* The same in Thumb-1, ADDS and ADCS (the compiler forms the carry with a compare and a negate).
 * Checked against mh_add_words_c (bench_prims.c). */
MH_INLINE void mh_add_words(mh_acc_t acc, int32_t thi, uint32_t tlo, int32_t *ahi, uint32_t *alo)
{
    uint32_t al = (uint32_t)acc, ah = (uint32_t)(acc >> 32);
    __asm__(".syntax unified\n\t"
            "adds %[al], %[al], %[tl]\n\t"
            "adcs %[ah], %[th]"
            : [al] "+l"(al), [ah] "+l"(ah)
            : [tl] "l"(tlo), [th] "l"((uint32_t)thi)
            : "cc");
    *ahi = (int32_t)ah;
    *alo = al;
}
#else
MH_INLINE void mh_add_words(mh_acc_t acc, int32_t thi, uint32_t tlo, int32_t *ahi, uint32_t *alo)
{
    mh_add_words_c(acc, thi, tlo, ahi, alo);
}
#endif

/* The words of acc + round((hi 2^32 + lo) 2^-sh), 0 < sh < 32, |hi| < 2^30 (a product as in
 * mh_acc_prod_words): *ahi, *alo. The sum's high word is at most 2^30 + 2^29 + 1 in magnitude,
 * so nothing overflows. Q: as mh_acc_prod_words; exact (no clamp here). */
MH_INLINE void mh_acc_round_add_c(mh_acc_t acc, int32_t hi, uint32_t lo, int32_t sh, int32_t *ahi, uint32_t *alo)
{
    const uint32_t l2 = lo + ((uint32_t)1u << (sh - 1));
    uint32_t tlo;
    hi += (l2 < lo) ? 1 : 0; /* no carry out of hi = 2^30, which has lo = 0 */
    tlo = (l2 >> sh) | ((uint32_t)hi << (32 - sh));
    *alo = (uint32_t)acc + tlo;                      /* modulo 2^32 */
    *ahi = (int32_t)(acc >> 32) + (hi >> sh) + ((*alo < tlo) ? 1 : 0);
}

/* The same on ARMv6-M with GCC or clang, in Thumb-1, nine instructions in seven low registers. The
 * rounding needs no add of 2^(sh-1) with its carry: round(P 2^-sh) = floor(P 2^-sh) + bit sh-1
 * of P, and LSRS by sh leaves that bit in the carry flag (ORRS keeps it), so the accumulator's
 * low-word ADCS adds it, and the high-word ADCS carries on. Checked against mh_acc_round_add_c
 * like mh_mul_words (bench_prims.c). */
#if MH_ASM_ARMV6M
MH_INLINE void mh_acc_round_add(mh_acc_t acc, int32_t hi, uint32_t lo, int32_t sh, int32_t *ahi, uint32_t *alo)
{
    uint32_t rh = (uint32_t)hi, rl = lo, al = (uint32_t)acc, ah = (uint32_t)(acc >> 32), t, u;
    const uint32_t rs = (uint32_t)sh;
    __asm__(".syntax unified\n\t"
            "movs %[t], #32\n\t"
            "subs %[t], %[t], %[s]\n\t"
            "movs %[u], %[h]\n\t"
            "lsls %[u], %[t]\n\t"        /* hi << (32 - sh) */
            "asrs %[h], %[s]\n\t"        /* the term's high word, floor */
            "lsrs %[l], %[s]\n\t"        /* C = bit sh-1 of lo: the rounding bit */
            "orrs %[l], %[u]\n\t"        /* the term's low word, floor (C unchanged) */
            "adcs %[al], %[l]\n\t"       /* acc + term + rounding bit */
            "adcs %[ah], %[h]"
            : [h] "+l"(rh), [l] "+l"(rl), [al] "+l"(al), [ah] "+l"(ah), [t] "=&l"(t), [u] "=&l"(u)
            : [s] "l"(rs)
            : "cc");
    *ahi = (int32_t)ah;
    *alo = al;
}
#else
MH_INLINE void mh_acc_round_add(mh_acc_t acc, int32_t hi, uint32_t lo, int32_t sh, int32_t *ahi, uint32_t *alo)
{
    mh_acc_round_add_c(acc, hi, lo, sh, ahi, alo);
}
#endif

/* round((hi 2^32 + lo) 2^-sh) for 32 <= sh <= 62 and |hi| <= 2^30 (any 32 x 32 product), from
 * the high word and the low word's top bit b: with k = sh - 32 the rounding constant 2^(sh-1) is
 * (2^k + b) / 2 in units of 2^32 (b alone for k = 0; 2^(k-1) for k >= 1, where b / 2 cannot carry
 * an integer numerator past a multiple of 2^k), so the result is (hi + ((2^k + b) >> 1)) >> k.
 * The same value as mh_rshr64 (which ignores lo for sh > 32). |hi + r| <= 2^30 + 2^29: no
 * overflow, and the result fits int32 (no saturation). Q: any; exact. */
MH_INLINE int32_t mh_round_hi_c(int32_t hi, uint32_t lo, int32_t sh)
{
    const int32_t k = sh - 32;
    const int32_t r = (int32_t)((((uint32_t)1u << k) + (lo >> 31)) >> 1);
    return (hi + r) >> k;
}
#if MH_ASM_ARMV6M
/* The same in Thumb-1: round = floor(hi 2^-k) + the bit below it, which is bit 31 of lo for k = 0
 * (LSLS by one puts it in the carry flag, and ASRS by a register holding 0 leaves the flag) and
 * bit k-1 of hi for k >= 1 (ASRS puts it there); ADCS adds it. Checked against mh_round_hi_c
 * (bench_prims.c). */
MH_INLINE int32_t mh_round_hi(int32_t hi, uint32_t lo, int32_t sh)
{
    uint32_t h = (uint32_t)hi, t;
    const uint32_t rk = (uint32_t)(sh - 32);
    __asm__(".syntax unified\n\t"
            "lsls %[t], %[l], #1\n\t"  /* C = bit 31 of lo */
            "asrs %[h], %[k]\n\t"      /* floor(hi 2^-k); C = bit k-1 of hi for k >= 1 */
            "movs %[t], #0\n\t"        /* (C unchanged) */
            "adcs %[h], %[t]"
            : [h] "+l"(h), [t] "=&l"(t)
            : [l] "l"(lo), [k] "l"(rk)
            : "cc");
    return (int32_t)h;
}
#else
MH_INLINE int32_t mh_round_hi(int32_t hi, uint32_t lo, int32_t sh) { return mh_round_hi_c(hi, lo, sh); }
#endif

/* acc + round(m x 2^-sh), clamped to +-2^62: the same value as
 * mh_clamp62(acc + mh_shift64(mh_mul64(m, x), sh)) for |acc| <= 2^62 and a gain mantissa m
 * (|m| < 2^30, so the term is below 2^61 and no add overflows), on 32-bit words for the common
 * shifts 0 < sh < 32 and, from the product's high word (mh_round_hi), 32 <= sh <= 62 (the others
 * take that expression). The shifted term's high word is then below 2^29 and the sum's at most
 * 2^30 + 2^29 + 1. Q: as mh_acc_gmac; clamps. */
/* (mh_acc_prod_second is the same sum without the clamp test, for an accumulator of one term;
 * written out here rather than called, which measured 47 cycles a step slower on the M0+.) */
MH_INLINE mh_acc_t mh_acc_prod_words(mh_acc_t acc, int32_t m, int32_t x, int32_t sh)
{
    if (sh > 0 && sh < 32) {
        int32_t hi, ahi;
        uint32_t lo, alo;
        mh_mul_words(m, x, &hi, &lo);
        mh_acc_round_add(acc, hi, lo, sh, &ahi, &alo); /* |ahi| <= 2^30 + 2^29 + 1 */
        if (MH_LIKELY(mh_in_clamp(ahi))) { /* -2^62 <= sum < 2^62: inside the clamp */
            return mh_i64_words((uint32_t)ahi, alo);
        }
        return mh_clamp62(mh_i64_words((uint32_t)ahi, alo));
    }
    if (sh >= 32 && sh <= 62) {
        /* the term fits one word (|t| <= 2^29 + 1): the sum on words, its high word at most
         * 2^30 + 1, then the clamp as above */
        int32_t hi, t, ahi;
        uint32_t lo, alo;
        mh_mul_words(m, x, &hi, &lo);
        t = mh_round_hi(hi, lo, sh);
        mh_add_words(acc, t >> 31, (uint32_t)t, &ahi, &alo);
        if (MH_LIKELY(mh_in_clamp(ahi))) {
            return mh_i64_words((uint32_t)ahi, alo);
        }
        return mh_clamp62(mh_i64_words((uint32_t)ahi, alo));
    }
    return mh_clamp62(acc + mh_shift64(mh_mul64(m, x), sh));
}

/* round(m x 2^-sh) as an accumulator that starts with it: the same value as
 * mh_acc_prod_words(0, m, x, sh) (|m| < 2^30). A single term is at most 2^61 in magnitude (2^60
 * on the word paths), inside the +-2^62 clamp, so there is no add and no clamp test. Q: as
 * mh_acc_gmac; exact. */
MH_INLINE mh_acc_t mh_acc_prod_first(int32_t m, int32_t x, int32_t sh)
{
    if (sh > 0 && sh < 32) {
        int32_t hi, ahi;
        uint32_t lo, alo;
        mh_mul_words(m, x, &hi, &lo);
        mh_acc_round_add(0, hi, lo, sh, &ahi, &alo);
        return mh_i64_words((uint32_t)ahi, alo);
    }
    if (sh >= 32 && sh <= 62) {
        int32_t hi;
        uint32_t lo;
        mh_mul_words(m, x, &hi, &lo);
        return (int64_t)mh_round_hi(hi, lo, sh);
    }
    return mh_shift64(mh_mul64(m, x), sh); /* |.| <= 2^61: the clamp cannot act */
}

/* acc + round(m x 2^-sh) for |acc| <= 2^61 (an accumulator holding one term: mh_acc_prod_first,
 * mh_acc_from): the same value as mh_acc_prod_words(acc, m, x, sh), whose clamp cannot act on a
 * sum of two terms of at most 2^61 each (|sum| <= 2^62), so it has no clamp test. Q: as
 * mh_acc_gmac; exact. */
MH_INLINE mh_acc_t mh_acc_prod_second(mh_acc_t acc, int32_t m, int32_t x, int32_t sh)
{
    if (sh > 0 && sh < 32) {
        int32_t hi, ahi;
        uint32_t lo, alo;
        mh_mul_words(m, x, &hi, &lo);
        mh_acc_round_add(acc, hi, lo, sh, &ahi, &alo);
        return mh_i64_words((uint32_t)ahi, alo);
    }
    if (sh >= 32 && sh <= 62) {
        int32_t hi, t, ahi;
        uint32_t lo, alo;
        mh_mul_words(m, x, &hi, &lo);
        t = mh_round_hi(hi, lo, sh);
        mh_add_words(acc, t >> 31, (uint32_t)t, &ahi, &alo);
        return mh_i64_words((uint32_t)ahi, alo);
    }
    return acc + mh_shift64(mh_mul64(m, x), sh); /* |.| <= 2^62: the clamp cannot act */
}

/* round((hi 2^32 + lo) 2^-sh) saturated to int32, 0 < sh < 32, |hi| < 2^30 (a product of a
 * gain mantissa or a 16-bit value with an int32, or two int32 below 2^31 in magnitude but for
 * INT32_MIN^2, whose hi = 2^30 has lo = 0 and no carry). Q: any; saturates. */
MH_INLINE int32_t mh_round_words_c(int32_t hi, uint32_t lo, int32_t sh)
{
    int32_t rh;
    uint32_t rl;
    const uint32_t l2 = lo + ((uint32_t)1u << (sh - 1));
    hi += (l2 < lo) ? 1 : 0;
    rl = (l2 >> sh) | ((uint32_t)hi << (32 - sh));
    rh = hi >> sh;
    if (rh == ((int32_t)rl >> 31)) { /* the result fits int32 */
        return (int32_t)rl;
    }
    return (rh < 0) ? INT32_MIN : INT32_MAX;
}
#if MH_ASM_ARMV6M
/* The same on ARMv6-M with GCC or clang: the rounded words in Thumb-1 with the rounding bit from LSRS in
 * the carry flag (as mh_acc_round_add), immediate shifts when sh is a constant at the call site
 * (a signal product) and register shifts otherwise, then the fit test and rails in C (the
 * rounded int64's words h, r: it fits int32 when h is r's sign; the rail has h's sign). Checked
 * against mh_round_words_c (bench_prims.c). */
MH_INLINE int32_t mh_round_words(int32_t hi, uint32_t lo, int32_t sh)
{
    uint32_t h = (uint32_t)hi, l = lo, t;
    if (__builtin_constant_p(sh)) {
        __asm__(".syntax unified\n\t"
                "lsls %[t], %[h], %[s2]\n\t"  /* hi << (32 - sh) */
                "asrs %[h], %[h], %[s]\n\t"   /* the high word, floor */
                "lsrs %[l], %[l], %[s]\n\t"   /* C = bit sh-1: the rounding bit */
                "orrs %[l], %[t]\n\t"         /* the low word, floor (C unchanged) */
                "movs %[t], #0\n\t"           /* (C unchanged) */
                "adcs %[l], %[t]\n\t"
                "adcs %[h], %[t]"
                : [h] "+l"(h), [l] "+l"(l), [t] "=&l"(t)
                : [s] "i"(sh), [s2] "i"(32 - sh)
                : "cc");
    } else {
        uint32_t u;
        const uint32_t rs = (uint32_t)sh;
        __asm__(".syntax unified\n\t"
                "movs %[t], #32\n\t"
                "subs %[t], %[t], %[s]\n\t"
                "movs %[u], %[h]\n\t"
                "lsls %[u], %[t]\n\t"         /* hi << (32 - sh) */
                "asrs %[h], %[s]\n\t"         /* the high word, floor */
                "lsrs %[l], %[s]\n\t"         /* C = bit sh-1: the rounding bit */
                "orrs %[l], %[u]\n\t"         /* the low word, floor (C unchanged) */
                "movs %[u], #0\n\t"           /* (C unchanged) */
                "adcs %[l], %[u]\n\t"
                "adcs %[h], %[u]"
                : [h] "+l"(h), [l] "+l"(l), [t] "=&l"(t), [u] "=&l"(u)
                : [s] "l"(rs)
                : "cc");
    }
    if (MH_LIKELY((int32_t)h == ((int32_t)l >> 31))) {
        return (int32_t)l;
    }
    return ((int32_t)h < 0) ? INT32_MIN : INT32_MAX;
}
#else
MH_INLINE int32_t mh_round_words(int32_t hi, uint32_t lo, int32_t sh) { return mh_round_words_c(hi, lo, sh); }
#endif

/* round(m x 2^-sh) saturated to int32: the same value as mh_sat32(mh_shift64(mh_mul64(m, x), sh)),
 * on 32-bit words for 0 < sh < 32 and 32 <= sh <= 62 (a constant sh folds the tests away).
 * Q: Q(m) + Q(x) - sh; saturates. */
MH_INLINE int32_t mh_gmul_words(int32_t m, int32_t x, int32_t sh)
{
    if (sh > 0 && sh < 32) {
        int32_t hi;
        uint32_t lo;
        mh_mul_words(m, x, &hi, &lo);
        return mh_round_words(hi, lo, sh);
    }
    if (sh >= 32 && sh <= 62) { /* the result fits int32 whatever a and b */
        int32_t hi;
        uint32_t lo;
        mh_mul_words(m, x, &hi, &lo);
        return mh_round_hi(hi, lo, sh);
    }
    return mh_sat32(mh_shift64(mh_mul64(m, x), sh));
}

/* a * b exactly as two words for |a| < 2^15 (a short factor, e.g. an extrapolation horizon):
 * two 16 x 16 products instead of four (b's high half signed, its low half unsigned; every
 * partial sum fits int32). Q: any; exact. */
MH_INLINE void mh_mul_words16(int32_t a, int32_t b, int32_t *hi, uint32_t *lo)
{
    const int32_t bh = b >> 16, bl = (int32_t)((uint32_t)b & 0xFFFFu);
    const int32_t t = a * bl;              /* |t| < 2^31 */
    const int32_t u = a * bh + (t >> 16);  /* |u| <= 2^30 + 2^15 */
    *hi = u >> 16;
    *lo = ((uint32_t)u << 16) | ((uint32_t)t & 0xFFFFu);
}

/* 1 when a is a short factor for mh_smul16 (|a| < 2^15). */
MH_INLINE int mh_fits16(int32_t a) { return (a >= -32767) && (a <= 32767); }

/* Signal * signal as mh_smul (the same value: round, saturate) for a short first factor,
 * mh_fits16(a). Q: qa + qb -> qr; saturates. */
MH_INLINE int32_t mh_smul16(int32_t a, int32_t qa, int32_t b, int32_t qb, int32_t qr)
{
    const int32_t sh = qa + qb - qr;
    if (sh > 0 && sh < 32) {
        int32_t hi;
        uint32_t lo;
        mh_mul_words16(a, b, &hi, &lo);
        return mh_round_words(hi, lo, sh);
    }
    return mh_sat32(mh_shift64(mh_mul64(a, b), sh));
}

/* a + b, a - b, -a: same Q in and out; saturate. */
/* On 32-bit words (the same results as saturating the int64 sum, which a Cortex-M0 forms on
 * two words): the sum wraps modulo 2^32, and it overflowed when both operands have the sign
 * opposite to it (a - b: when a and b differ in sign and the result differs from a); the rail
 * then has a's sign. */
MH_INLINE int32_t mh_add_c(int32_t a, int32_t b)
{
    const uint32_t r = (uint32_t)a + (uint32_t)b;
    if (((((uint32_t)a ^ r) & ((uint32_t)b ^ r)) >> 31) != 0u) {
        return (a < 0) ? INT32_MIN : INT32_MAX;
    }
    return (int32_t)r;
}
MH_INLINE int32_t mh_sub_c(int32_t a, int32_t b)
{
    const uint32_t r = (uint32_t)a - (uint32_t)b;
    if (((((uint32_t)a ^ (uint32_t)b) & ((uint32_t)a ^ r)) >> 31) != 0u) {
        return (a < 0) ? INT32_MIN : INT32_MAX;
    }
    return (int32_t)r;
}
#if MH_ASM_ARMV6M
/* The same on ARMv6-M with GCC or clang, in Thumb-1: ADDS or SUBS (insn) and a branch on the overflow flag
 * (the compiler forms the test from the sign bits, four more instructions and their operand
 * moves); the rail, on the rare side, by a's sign. One body for both, so they cannot drift.
 * Checked against mh_add_c and mh_sub_c like mh_mul_words (bench_prims.c). */
#define MH_SAT_ADDSUB_(name, insn)                                       \
    MH_INLINE int32_t name(int32_t a, int32_t b)                         \
    {                                                                    \
        int32_t r;                                                       \
        __asm__(".syntax unified\n\t" insn " %[r], %[a], %[b]\n\t"      \
                "bvc 1f\n\t"                                             \
                "movs %[r], #1\n\t"                                      \
                "lsls %[r], %[r], #31\n\t"                               \
                "subs %[r], #1\n\t" /* INT32_MAX */                      \
                "cmp %[a], #0\n\t"                                       \
                "bge 1f\n\t"                                             \
                "adds %[r], #1\n" /* INT32_MIN */                         \
                "1:"                                                     \
                : [r] "=&l"(r)                                           \
                : [a] "l"(a), [b] "l"(b)                                 \
                : "cc");                                                 \
        return r;                                                        \
    }
MH_SAT_ADDSUB_(mh_add, "adds")
MH_SAT_ADDSUB_(mh_sub, "subs")
#undef MH_SAT_ADDSUB_
#elif defined(__GNUC__) && (__GNUC__ >= 5)
/* With GCC elsewhere the overflow test is the builtin; the same values as the word forms. */
#define MH_SAT_ADDSUB_(name, overflows)                                  \
    MH_INLINE int32_t name(int32_t a, int32_t b)                         \
    {                                                                    \
        int32_t r;                                                       \
        if (overflows(a, b, &r)) {                                       \
            return (a < 0) ? INT32_MIN : INT32_MAX;                      \
        }                                                                \
        return r;                                                        \
    }
MH_SAT_ADDSUB_(mh_add, __builtin_add_overflow)
MH_SAT_ADDSUB_(mh_sub, __builtin_sub_overflow)
#undef MH_SAT_ADDSUB_
#else
MH_INLINE int32_t mh_add(int32_t a, int32_t b) { return mh_add_c(a, b); }
MH_INLINE int32_t mh_sub(int32_t a, int32_t b) { return mh_sub_c(a, b); }
#endif
MH_INLINE int32_t mh_neg_c(int32_t a) { return (a == INT32_MIN) ? INT32_MAX : -a; }
#if MH_ASM_ARMV6M
/* The same in Thumb-1: NEGS sets the overflow flag for INT32_MIN only, whose rail INT32_MAX is
 * the wrapped result minus one. Checked against mh_neg_c (bench_prims.c). */
MH_INLINE int32_t mh_neg(int32_t a)
{
    int32_t r;
    __asm__(".syntax unified\n\t"
            "negs %[r], %[a]\n\t"
            "bvc 1f\n\t"
            "subs %[r], #1\n"
            "1:"
            : [r] "=&l"(r)
            : [a] "l"(a)
            : "cc");
    return r;
}
#else
MH_INLINE int32_t mh_neg(int32_t a) { return mh_neg_c(a); }
#endif
/* a / 2 (same Q), rounded. */
MH_INLINE int32_t mh_half(int32_t a) { return (a >> 1) + (a & 1); } /* floor((a + 1) / 2): no overflow */

/* Re-scale Q qa -> Q qr; saturates. */
MH_INLINE int32_t mh_conv(int32_t a, int32_t qa, int32_t qr)
{
    return mh_sat32(mh_shift64((int64_t)a, qa - qr));
}

/* Signal * signal: Q qa * Q qb -> Q qr; int64 product, rounds, saturates. */
MH_INLINE int32_t mh_smul(int32_t a, int32_t qa, int32_t b, int32_t qb, int32_t qr)
{
#if defined(__ARM_ARCH_6M__)
    return mh_gmul_words(a, b, qa + qb - qr);
#else
    return mh_sat32(mh_shift64(mh_mul64(a, b), qa + qb - qr));
#endif
}

/* round(m x 2^-sh) saturated to int32, for a gain mantissa m and its shift at the call site (the
 * body of mh_gmul; the compiler decides whether to call it, and then it takes three register
 * arguments). Q: Q(m) + Q(x) - sh; rounds, saturates. */
MH_INLINE_BIG int32_t mh_gmul_sh(int32_t m, int32_t x, int32_t sh)
{
#if defined(__ARM_ARCH_6M__)
    return mh_gmul_words(m, x, sh);
#else
    return mh_sat32(mh_shift64(mh_mul64(m, x), sh));
#endif
}

/* Gain * signal: (m 2^-e) * Q qx -> Q qr; rounds, saturates. */
MH_INLINE int32_t mh_gmul(mehas_gain_t g, int32_t x, int32_t qx, int32_t qr)
{
    return mh_gmul_sh(g.m, x, g.e + qx - qr);
}

/* Signal with a small integer factor n (|n| < 2^31), Q unchanged; saturates. */
MH_INLINE int32_t mh_imul(int32_t x, int32_t n) { return mh_sat32(mh_mul64(x, n)); }

/* Accumulators: int64 at Q (qr + Q_ACC_GUARD), clamped to +-2^62 after every add. A term is at
 * most 2^61 in magnitude (a gain mantissa, |m| < 2^30, times an int32; a left shift saturates at
 * 2^61), so no add can overflow. */
MH_INLINE mh_acc_t mh_acc_zero(void) { return 0; }
MH_INLINE mh_acc_t mh_acc_gmac(mh_acc_t acc, mehas_gain_t g, int32_t x, int32_t qx, int32_t qr)
{
#if defined(__ARM_ARCH_6M__)
    return mh_acc_prod_words(acc, g.m, x, g.e + qx - (qr + Q_ACC_GUARD));
#else
    return mh_clamp62(acc + mh_shift64(mh_mul64(g.m, x), g.e + qx - (qr + Q_ACC_GUARD)));
#endif
}
MH_INLINE mh_acc_t mh_acc_add(mh_acc_t acc, int32_t x, int32_t qx, int32_t qr)
{
    const int32_t n = (qr + Q_ACC_GUARD) - qx; /* a constant at every call site */
    if (n > 0 && n < 31) {
        /* x 2^n < 2^61 never saturates; the sum is formed on words and clamped as below */
        int32_t ahi;
        uint32_t alo;
        mh_add_words(acc, x >> (32 - n), (uint32_t)x << n, &ahi, &alo);
        if (MH_LIKELY(mh_in_clamp(ahi))) {
            return mh_i64_words((uint32_t)ahi, alo);
        }
        return mh_clamp62(mh_i64_words((uint32_t)ahi, alo));
    }
    return mh_clamp62(acc + mh_shift64((int64_t)x, qx - (qr + Q_ACC_GUARD)));
}
/* An accumulator that starts with its first term: the same as adding it to mh_acc_zero() (a
 * single term cannot reach the clamp: no add, no clamp test). Q: as mh_acc_gmac / mh_acc_add. */
MH_INLINE mh_acc_t mh_acc_gmul(mehas_gain_t g, int32_t x, int32_t qx, int32_t qr)
{
#if defined(__ARM_ARCH_6M__)
    return mh_acc_prod_first(g.m, x, g.e + qx - (qr + Q_ACC_GUARD));
#else
    return mh_acc_gmac(mh_acc_zero(), g, x, qx, qr);
#endif
}
/* The second term of an accumulator: acc holds one term (mh_acc_gmul, mh_acc_from; |acc| <=
 * 2^61), so the sum cannot reach the clamp: the same value as mh_acc_gmac without the clamp
 * test. Q: as mh_acc_gmac. */
MH_INLINE mh_acc_t mh_acc_gmac2(mh_acc_t acc, mehas_gain_t g, int32_t x, int32_t qx, int32_t qr)
{
#if defined(__ARM_ARCH_6M__)
    return mh_acc_prod_second(acc, g.m, x, g.e + qx - (qr + Q_ACC_GUARD));
#else
    return mh_acc_gmac(acc, g, x, qx, qr);
#endif
}
MH_INLINE mh_acc_t mh_acc_from(int32_t x, int32_t qx, int32_t qr) { return mh_acc_add(mh_acc_zero(), x, qx, qr); }
/* The sum of two accumulators of the same Q, clamped to +-2^62 (|a|, |b| <= 2^62; the tests
 * come before the add, so it cannot overflow). Q: as its operands; clamps. */
MH_INLINE mh_acc_t mh_acc_sum(mh_acc_t a, mh_acc_t b)
{
    const int64_t lim = (int64_t)1 << 62;
    if (b > 0 && a > lim - b) {
        return lim;
    }
    if (b < 0 && a < -lim - b) {
        return -lim;
    }
    return a + b;
}
/* round(acc 2^-Q_ACC_GUARD) saturated to int32: the same value as
 * mh_sat32(mh_shift64(acc, Q_ACC_GUARD)) for |acc| <= 2^62, on 32-bit words (the rounded
 * int64's high word is hi >> Q_ACC_GUARD; it fits int32 when that is the low word's sign).
 * Q: qr (from qr + Q_ACC_GUARD); saturates. */
typedef char mehas_acc_guard_check_[(Q_ACC_GUARD > 0 && Q_ACC_GUARD < 32) ? 1 : -1];
MH_INLINE int32_t mh_acc_out_c(mh_acc_t acc, int32_t qr)
{
    const uint32_t lo = (uint32_t)acc, l2 = lo + ((uint32_t)1u << (Q_ACC_GUARD - 1));
    const int32_t hi = (int32_t)(acc >> 32) + ((l2 < lo) ? 1 : 0); /* |hi| <= 2^30 + 1 */
    const uint32_t r = (l2 >> Q_ACC_GUARD) | ((uint32_t)hi << (32 - Q_ACC_GUARD));
    (void)qr;
    if ((hi >> Q_ACC_GUARD) == ((int32_t)r >> 31)) {
        return (int32_t)r;
    }
    return (hi < 0) ? INT32_MIN : INT32_MAX;
}
#if MH_ASM_ARMV6M
/* The same on ARMv6-M with GCC or clang: the accumulator's words rounded by mh_round_words at the constant
 * shift G, its Thumb-1 form with immediate shifts and the rounding bit from the carry flag (|hi| <=
 * 2^30 for |acc| <= 2^62, and hi = 2^30 only with lo = 0, as it requires). Checked against
 * mh_acc_out_c (bench_prims.c). */
MH_INLINE int32_t mh_acc_out(mh_acc_t acc, int32_t qr)
{
    (void)qr;
    return mh_round_words((int32_t)(acc >> 32), (uint32_t)acc, Q_ACC_GUARD);
}
#else
MH_INLINE int32_t mh_acc_out(mh_acc_t acc, int32_t qr) { return mh_acc_out_c(acc, qr); }
#endif
/* The accumulator as a signal in Q (qr + Q_ACC_GUARD), exact, when it fits int32 (returns 1);
 * else 0 and *x untouched. Q: qr + Q_ACC_GUARD; no rounding, no saturation. */
MH_INLINE int mh_acc_guarded(mh_acc_t acc, int32_t *x)
{
    const int32_t hi = (int32_t)(acc >> 32), lo = (int32_t)(uint32_t)acc; /* modulo 2^32 */
    if (hi != (lo >> 31)) {
        return 0;
    }
    *x = lo;
    return 1;
}

/* Saturation test on a result: true when a value sits on the rail of its format. */
MH_INLINE int mh_at_rail(int32_t a) { return (a == INT32_MAX) || (a == INT32_MIN); }

/* API raw <-> internal: identical formats in the fixed build. */
MH_INLINE int32_t mh_from_raw(int32_t raw, int32_t q) { (void)q; return raw; }
MH_INLINE int32_t mh_to_raw(int32_t a, int32_t q) { (void)q; return a; }
MH_INLINE int32_t mh_zero(void) { return 0; }
MH_INLINE int mh_is_pos(int32_t a) { return a > 0; }
MH_INLINE int mh_is_neg(int32_t a) { return a < 0; }
MH_INLINE int mh_lt(int32_t a, int32_t b) { return a < b; }
MH_INLINE int32_t mh_min(int32_t a, int32_t b) { return a < b ? a : b; }
MH_INLINE int32_t mh_max(int32_t a, int32_t b) { return a > b ? a : b; }

/* One step of the digit-by-digit square root: brings down the bit pair `pair` (see mh_sqrt_pa). */
MH_INLINE void mh_sqrt_digit(uint32_t *rem, uint32_t *root, uint32_t pair)
{
    const uint32_t r = (*rem << 2) | pair, trial = (*root << 2) | 1u;
    if (r >= trial) {
        *rem = r - trial;
        *root = (*root << 1) | 1u;
    } else {
        *rem = r;
        *root <<= 1;
    }
}

/* The same step with a zero pair: 4 rem >= 4 root + 1 <=> rem > root. */
MH_INLINE void mh_sqrt_zero_digit(uint32_t *rem, uint32_t *root)
{
    if (*rem > *root) {
        *rem = ((*rem - *root) << 2) - 1u;
        *root = (*root << 1) | 1u;
    } else {
        *rem <<= 2;
        *root <<= 1;
    }
}

/* sqrt(p) for p [Pa] in Q_P (p >= 0) -> Q_PHI: round(sqrt(p * 2^30)), correctly rounded.
 * Digit by digit on 32-bit words (no 64-bit arithmetic): 16 steps bring down the bit pairs of
 * p, 15 more bring down the 30 zero bits of the scaling, a last half step rounds to nearest.
 * The remainder stays below 2 root + 1 < 2^32 (root < 2^30.5), so every step fits in uint32;
 * (rem - root) * 4 - 1 is computed modulo 2^32 and its true value fits. Saturates (cannot
 * exceed 2^31 for p < 2^31). */
MH_INLINE_BIG int32_t mh_sqrt_pa(int32_t p_pa)
{
    uint32_t x, rem = 0u, root = 0u;
    int i;
    if (p_pa <= 0) {
        return 0;
    }
    x = (uint32_t)p_pa;
    /* leading zero pairs leave rem = root = 0: start at the first pass with a non-zero pair
     * (a pressure of a few MPa has its top 4 pairs zero) */
    i = (x >= 0x1000000u) ? 30 : ((x >= 0x10000u) ? 22 : 14);
    for (; i >= 0; i -= 4) { /* integer part: the 16 bit pairs of p, two per pass */
        mh_sqrt_digit(&rem, &root, (x >> i) & 3u);
        mh_sqrt_digit(&rem, &root, (x >> (i - 2)) & 3u);
    }
    for (i = 0; i < Q_PHI - 1; i += 2) { /* fraction: a zero pair each, two per pass */
        mh_sqrt_zero_digit(&rem, &root);
        mh_sqrt_zero_digit(&rem, &root);
    }
    mh_sqrt_zero_digit(&rem, &root); /* Q_PHI = 15 is odd */
    if (rem > root) {
        root++; /* round to nearest: sqrt >= root + 1/2 <=> rem > root */
    }
    return mh_sat32((int64_t)root);
}

/* Number of leading zero bits of a non-zero uint32. */
MH_INLINE int32_t mh_clz32(uint32_t v)
{
#if defined(__GNUC__)
    return (int32_t)__builtin_clz(v);
#else
    int32_t n = 0;
    while ((v & 0x80000000u) == 0u) {
        v <<= 1;
        n++;
    }
    return n;
#endif
}

/* One step of the restoring division (mh_div_gs): the next quotient bit. rem < dn < 2^31. */
MH_INLINE void mh_div_bit(uint32_t *rem, uint32_t *q, uint32_t dn)
{
    const uint32_t r = *rem << 1;
    if (r >= dn) {
        *rem = r - dn;
        *q = (*q << 1) | 1u;
    } else {
        *rem = r;
        *q <<= 1;
    }
}

/* num / (g * d): num in Q qn, g a gain, d a signal in Q qd -> Q qr. Dividend and divisor are
 * normalized first, so the quotient keeps 30 significant bits before the final rounding.
 * Saturates; d*g must be > 0 (else the result is the rail of num's sign).
 * Dividend and divisor are normalized into [2^30, 2^31) with a count of leading zeros, and
 * the quotient comes from a restoring division on 32-bit words, at most 32 steps: no 64-bit
 * division, and the time is bounded. */
MH_INLINE_BIG int32_t mh_div_gs(int32_t num, int32_t qn, mehas_gain_t g, int32_t d, int32_t qd,
                                int32_t qr)
{
    int64_t den = mh_mul64(g.m, d); /* Q (g.e + qd), |den| < 2^61 */
    int32_t qden = g.e + qd;
    uint32_t an, dn, rem, q;
    int32_t k;
    int neg, i;
    if (den <= 0) {
        return (num >= 0) ? INT32_MAX : INT32_MIN;
    }
    /* normalize the divisor to 31 bits: den >> k with den >> k < 2^31 (truncating, k <= 30) */
    {
        const uint32_t hi = (uint32_t)(den >> 32), lo = (uint32_t)den;
        if (hi != 0u) {
            k = 33 - mh_clz32(hi); /* bit length of den is 64 - clz(hi); keep 31 bits */
            dn = (hi << (32 - k)) | (lo >> k);
        } else if (lo >= 0x80000000u) {
            k = 1;
            dn = lo >> 1;
        } else {
            k = 0;
            dn = lo;
        }
        qden -= k;
    }
    neg = num < 0;
    an = neg ? (uint32_t)0u - (uint32_t)num : (uint32_t)num;
    if (an == 0u) {
        return 0;
    }
    if (an < 0x40000000u) { /* normalize the dividend into [2^30, 2^31) */
        const int32_t j = mh_clz32(an) - 1;
        an <<= j;
        qn += j;
    } else if (an == 0x80000000u) { /* num = INT32_MIN: the same value as 2^30 in Q (qn - 1) */
        an = 0x40000000u;
        qn--;
    }
    if (dn < 0x40000000u) { /* a small divisor (not reached with phi >= 2^15): normalize it up */
        const int32_t j = mh_clz32(dn) - 1;
        dn <<= j;
        qden += j;
    }
    /* an, dn in [2^30, 2^31): the result is round(q 2^-sh) with q = floor(an 2^31 / dn) in
     * [2^30, 2^32). Only the bits of q down to the rounding bit count:
     * (q + 2^(sh-1)) >> sh = (floor(q / 2^(sh-1)) + 1) >> 1, and floor(q / 2^(sh-1)) is the
     * quotient with 32 - sh fraction bits, so the division stops there (same result). */
    {
        const int32_t sh = qn + 31 - qden - qr;
        const int32_t nfrac = (sh >= 1) ? 32 - sh : 31;
        int64_t qq;
        if (sh >= 33) {
            return 0; /* below half an LSB of the result */
        }
        rem = an;
        q = 0u;
        if (rem >= dn) {
            rem -= dn;
            q = 1u;
        }
        for (i = 0; i + 1 < nfrac; i += 2) { /* rem < dn < 2^31, so 2 rem fits; two bits per pass */
            mh_div_bit(&rem, &q, dn);
            mh_div_bit(&rem, &q, dn);
        }
        if (i < nfrac) {
            mh_div_bit(&rem, &q, dn);
        }
        qq = (sh >= 1) ? (((int64_t)q + 1) >> 1) : mh_shift64((int64_t)q, sh);
        return mh_sat32(neg ? -qq : qq);
    }
}

/* (a b) >> 32 for uint32 a, b, exact: three partial sums of 16 x 16 products on ARMv6-M (no
 * long multiply), one UMULL elsewhere. Q: Q(a) + Q(b) - 32; cannot overflow. */
MH_INLINE uint32_t mh_umulhi(uint32_t a, uint32_t b)
{
#if defined(__ARM_ARCH_6M__)
    const uint32_t ah = a >> 16, al = a & 0xFFFFu, bh = b >> 16, bl = b & 0xFFFFu;
    const uint32_t lh = al * bh, hl = ah * bl;
    const uint32_t mid = ((al * bl) >> 16) + (lh & 0xFFFFu) + (hl & 0xFFFFu); /* < 3 2^16 */
    return ah * bh + (lh >> 16) + (hl >> 16) + (mid >> 16);
#else
    return (uint32_t)(((uint64_t)a * (uint64_t)b) >> 32);
#endif
}

extern const uint16_t mh_rsqrt_seed[192]; /* mehas_gain.c */

/* 1/sqrt(p) for p [Pa] in Q_P, p >= 1 (the callers clamp p to the margin, >= 1 Pa), as a gain
 * m 2^-e, m in [2^29, 2^30): p = t 2^(32 - 2k) with t in [1/4, 1), so 1/sqrt(p) =
 * r 2^-(16 - k), r = 1/sqrt(t) in (1, 2]. r from a 192-entry seed (relative error <= 2^-8) and
 * two Newton steps y' = y (3 - t y^2) / 2, the first on 16-bit halves, the second on 32-bit
 * words (mh_umulhi): no division, no loop, no 64-bit arithmetic. Newton from a seed approaches
 * r from below (y' = r (1 - 3/2 eps^2 - eps^3/2) for y = r (1 + eps)); the result has a
 * relative error below 2^-27 (tests/c/test_fixed_prims.c: every p < 2^20, and a dense sweep to
 * 2^31, against the double 1/sqrt). p <= 0 gives the gain of 1/sqrt(1) (never reached).
 * Q: the gain's own exponent; cannot overflow or saturate. */
MH_INLINE_BIG mehas_gain_t mh_rsqrt_gain(int32_t p_pa)
{
    mehas_gain_t g;
    const uint32_t x = (p_pa > 0) ? (uint32_t)p_pa : 1u;
    int32_t k2 = 0;                        /* the even part of clz(x): 2k, 0..30 */
    uint32_t mx = x;                       /* becomes t in Q32: [2^30, 2^32) */
    if (mx < 0x10000u) {                   /* inline: no __clzsi2 call on ARMv6-M */
        mx <<= 16;
        k2 += 16;
    }
    if (mx < 0x1000000u) {
        mx <<= 8;
        k2 += 8;
    }
    if (mx < 0x10000000u) {
        mx <<= 4;
        k2 += 4;
    }
    if (mx < 0x40000000u) {
        mx <<= 2;
        k2 += 2;
    }
    const uint32_t y0 = mh_rsqrt_seed[(mx >> 24) - 64u]; /* Q15, < 2^16 */
    uint32_t c, y1, y2;
    int32_t e;
    /* first step on 16-bit halves: y0^2 < 2^32 (Q30), t y0^2 ~ 1 from t's and y0^2's top
     * halves (Q30, relative error < 2^-15), c = 3 - t y0^2 ~ 2 (Q30) */
    c = 0xC0000000u - (mx >> 16) * ((y0 * y0) >> 16);
    /* y1 = y0 c / 2 in Q30 (= y0 c 2^-16): y1 <= r <= 2, so y1 < 2^31; relative error below
     * 1.5 (2^-8)^2 + 2^-15 < 2^-14.3 */
    y1 = y0 * (c >> 16) + ((y0 * (c & 0xFFFFu)) >> 16);
    /* second step as a correction, y2 = y1 + y1 e / 2, e = 1 - t y1^2 (Q29 on 32-bit words):
     * e ~ 2 eps1 is below 2^-13.3, so |e| < 2^15.7 in Q29 and y1 e needs only y1's top 15 bits
     * (one 16 x 16 product, |(y1 >> 16) e| < 2^31) */
    e = (int32_t)(0x20000000u - mh_umulhi(mx, mh_umulhi(y1 << 1, y1)));
    y2 = y1 + (uint32_t)(((int32_t)(y1 >> 16) * e) >> 14); /* y1 e / 2 in Q30 = (y1 >> 16) e 2^16 / 2^30 */
    g.m = (int32_t)(y2 >> 1);        /* r in Q29 */
    g.e = 45 - (k2 >> 1);            /* 29 + 16 - k */
    if (g.m >= 0x40000000) {         /* r = 2 exactly: keep the mantissa below 2^30 */
        g.m = 0x20000000;
        g.e--;
    } else if (g.m < 0x20000000) {   /* cannot happen (y2 > 2^30); keeps the format whatever */
        g.m = 0x20000000;
    }
    return g;
}

/* The product of two gains at run time (m in [2^29, 2^30) or 0), truncated to 30 bits: relative
 * error below 2^-29. Q: a gain; cannot overflow (the exponents add). */
MH_INLINE mehas_gain_t mh_gain_mul_rt(mehas_gain_t a, mehas_gain_t b)
{
    mehas_gain_t g;
    const int neg = (a.m < 0) != (b.m < 0);
    const uint32_t am = (a.m < 0) ? (uint32_t)0u - (uint32_t)a.m : (uint32_t)a.m;
    const uint32_t bm = (b.m < 0) ? (uint32_t)0u - (uint32_t)b.m : (uint32_t)b.m;
    uint32_t p = mh_umulhi(am << 2, bm << 2); /* a.m b.m 2^-28: [2^30, 2^32) */
    if (am == 0u || bm == 0u) {
        g.m = 0;
        g.e = 0;
        return g;
    }
    g.e = a.e + b.e - 28;
    if (p >= 0x80000000u) {
        p >>= 2;
        g.e -= 2;
    } else {
        p >>= 1;
        g.e -= 1;
    }
    g.m = neg ? -(int32_t)p : (int32_t)p;
    return g;
}

/* The valve command of eq. 5-6, u = num / (g sqrt(dp)), num in Q qn, g = th3 th6 > 0 (its
 * inverse g_inv from configure), dp >= 1 [Pa] in Q_P -> Q qr: num (g_inv / sqrt(dp)) with the
 * inverse square root above and a run-time gain product, no division and no square root. Relative
 * error below 2^-26 before the final rounding. Saturates to int32 (the caller clamps to +-umax);
 * g <= 0 gives the rail of num's sign (as mh_div_gs). */
MH_INLINE_BIG int32_t mh_valve_u(int32_t num, int32_t qn, mehas_gain_t g, mehas_gain_t g_inv, int32_t dp_pa,
                                 int32_t qr)
{
    if (g.m <= 0) {
        return (num >= 0) ? INT32_MAX : INT32_MIN;
    }
    return mh_gmul(mh_gain_mul_rt(g_inv, mh_rsqrt_gain(dp_pa)), num, qn, qr);
}

/* umax sqrt(dp): umax [V] as a gain (umax_g; the signal umax in Q qu is the float build's),
 * dp >= 1 [Pa] in Q_P -> Q qr, as (umax / sqrt(dp)) dp: the inverse square root above, one
 * run-time gain product and one product with dp. Relative error below 2^-26 before the final
 * rounding; rounds, saturates. */
MH_INLINE_BIG int32_t mh_umax_phi(int32_t umax, mehas_gain_t umax_g, int32_t qu, int32_t dp_pa, int32_t qr)
{
    (void)umax;
    (void)qu;
    return mh_gmul(mh_gain_mul_rt(umax_g, mh_rsqrt_gain(dp_pa)), dp_pa, Q_P, qr);
}

#else /* float32 build */

#include <math.h>

typedef float mh_acc_t;

MH_INLINE float mh_add(float a, float b) { return a + b; }
MH_INLINE float mh_sub(float a, float b) { return a - b; }
MH_INLINE float mh_neg(float a) { return -a; }
MH_INLINE float mh_half(float a) { return 0.5f * a; }
MH_INLINE float mh_conv(float a, int32_t qa, int32_t qr) { (void)qa; (void)qr; return a; }
MH_INLINE float mh_smul(float a, int32_t qa, float b, int32_t qb, int32_t qr)
{
    (void)qa; (void)qb; (void)qr;
    return a * b;
}
MH_INLINE float mh_gmul(float g, float x, int32_t qx, int32_t qr)
{
    (void)qx; (void)qr;
    return g * x;
}
MH_INLINE float mh_imul(float x, int32_t n) { return x * (float)n; }
MH_INLINE int mh_fits16(float a) { (void)a; return 1; }
MH_INLINE float mh_smul16(float a, int32_t qa, float b, int32_t qb, int32_t qr)
{
    (void)qa; (void)qb; (void)qr;
    return a * b;
}
MH_INLINE mh_acc_t mh_acc_zero(void) { return 0.0f; }
MH_INLINE mh_acc_t mh_acc_gmac(mh_acc_t acc, float g, float x, int32_t qx, int32_t qr)
{
    (void)qx; (void)qr;
    return acc + g * x;
}
MH_INLINE mh_acc_t mh_acc_add(mh_acc_t acc, float x, int32_t qx, int32_t qr)
{
    (void)qx; (void)qr;
    return acc + x;
}
/* An accumulator that starts with its first term (0 + p = p but for the sign of a zero). */
MH_INLINE mh_acc_t mh_acc_gmul(float g, float x, int32_t qx, int32_t qr)
{
    (void)qx; (void)qr;
    return g * x;
}
MH_INLINE mh_acc_t mh_acc_gmac2(mh_acc_t acc, float g, float x, int32_t qx, int32_t qr)
{
    return mh_acc_gmac(acc, g, x, qx, qr);
}
MH_INLINE mh_acc_t mh_acc_from(float x, int32_t qx, int32_t qr) { (void)qx; (void)qr; return x; }
MH_INLINE mh_acc_t mh_acc_sum(mh_acc_t a, mh_acc_t b) { return a + b; }
MH_INLINE float mh_acc_out(mh_acc_t acc, int32_t qr) { (void)qr; return acc; }
MH_INLINE int mh_acc_guarded(mh_acc_t acc, float *x) { *x = acc; return 1; }
MH_INLINE int mh_at_rail(float a) { (void)a; return 0; }

/* 2^-q and 2^q for q in [0, 126], exact, built from the binary32 exponent field (no loop, no
 * libm): a constant when q is (every call site). */
MH_INLINE float mh_pow2_neg(int32_t q)
{
    union { uint32_t u; float f; } p; /* C99 TC3: reading another member reinterprets */
    p.u = (uint32_t)(127 - q) << 23;
    return p.f;
}
MH_INLINE float mh_pow2(int32_t q)
{
    union { uint32_t u; float f; } p;
    p.u = (uint32_t)(127 + q) << 23;
    return p.f;
}
MH_INLINE float mh_from_raw(int32_t raw, int32_t q) { return (float)raw * mh_pow2_neg(q); }
/* Rounds to nearest and saturates to int32 (NaN -> 0). a * 2^q is exact, so it equals the
 * division a / 2^-q bit for bit. */
MH_INLINE int32_t mh_to_raw(float a, int32_t q)
{
    float s = a * mh_pow2(q);
    if (s >= 0.0f) {
        return (s >= 2147483520.0f) ? INT32_MAX : (int32_t)(s + 0.5f);
    }
    if (s < 0.0f) {
        return (s <= -2147483648.0f) ? INT32_MIN : (int32_t)(s - 0.5f);
    }
    return 0; /* NaN */
}
MH_INLINE float mh_zero(void) { return 0.0f; }
MH_INLINE int mh_is_pos(float a) { return a > 0.0f; }
MH_INLINE int mh_is_neg(float a) { return a < 0.0f; }
MH_INLINE int mh_lt(float a, float b) { return a < b; }
MH_INLINE float mh_min(float a, float b) { return a < b ? a : b; }
MH_INLINE float mh_max(float a, float b) { return a > b ? a : b; }
MH_INLINE float mh_sqrt_pa(float p_pa) { return (p_pa > 0.0f) ? sqrtf(p_pa) : 0.0f; }
MH_INLINE float mh_div_gs(float num, int32_t qn, float g, float d, int32_t qd, int32_t qr)
{
    (void)qn; (void)qd; (void)qr;
    return num / (g * d);
}

/* The same quantities as the fixed build's (u = num / (g sqrt(dp)), umax sqrt(dp)), computed
 * as before: a square root and a division (VSQRT, VDIV on the M4F). */
MH_INLINE float mh_valve_u(float num, int32_t qn, float g, float g_inv, float dp_pa, int32_t qr)
{
    (void)g_inv;
    return mh_div_gs(num, qn, g, mh_sqrt_pa(dp_pa), Q_PHI, qr);
}
MH_INLINE float mh_umax_phi(float umax, float umax_g, int32_t qu, float dp_pa, int32_t qr)
{
    (void)umax_g;
    return mh_smul(umax, qu, mh_sqrt_pa(dp_pa), Q_PHI, qr);
}

#endif

/* Gain arithmetic, used at configure time only (mehas_gain.c). */
int mh_gain_from_f32(uint32_t bits, mehas_gain_t *g);  /* MEHAS_OK or MEHAS_ERR_NOT_FINITE */
mehas_gain_t mh_gain_mul(mehas_gain_t a, mehas_gain_t b);
mehas_gain_t mh_gain_add(mehas_gain_t a, mehas_gain_t b);
mehas_gain_t mh_gain_neg(mehas_gain_t a);
mehas_gain_t mh_gain_inv(mehas_gain_t a);              /* a != 0 */
mehas_gain_t mh_gain_from_int(int32_t n);
int mh_gain_sign(mehas_gain_t a);                      /* -1, 0, +1 */
/* Gain as a signal in Q q (rounded, saturating): for constants like ps or T. */
mehas_num_t mh_gain_to_sig(mehas_gain_t g, int32_t q);

#endif /* MEHAS_NUM_H */
