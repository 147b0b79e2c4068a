/* mtest.h - a minimal C test harness: CHECK macros, one summary line per program.
 * Each test program ends with MTEST_SUMMARY(), which prints "NAME: N passed, N failed" and
 * returns non-zero when anything failed. */
#ifndef MTEST_H
#define MTEST_H
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

static int mtest_passed_;
static int mtest_failed_;

#define CHECK(cond)                                                                             \
    do {                                                                                        \
        if (cond) { mtest_passed_++; }                                                          \
        else { mtest_failed_++; fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); } \
    } while (0)

#define CHECK_MSG(cond, ...)                                                                    \
    do {                                                                                        \
        if (cond) { mtest_passed_++; }                                                          \
        else { mtest_failed_++; fprintf(stderr, "%s:%d: CHECK failed: %s: ", __FILE__, __LINE__, #cond); \
               fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); }                             \
    } while (0)

#define CHECK_NEAR(a, b, tol)                                                                   \
    do {                                                                                        \
        double a_ = (double)(a), b_ = (double)(b), t_ = (double)(tol);                          \
        if (fabs(a_ - b_) <= t_) { mtest_passed_++; }                                           \
        else { mtest_failed_++; fprintf(stderr, "%s:%d: CHECK_NEAR failed: %s = %.12g, %s = %.12g, tol %.3g\n", \
               __FILE__, __LINE__, #a, a_, #b, b_, t_); }                                       \
    } while (0)

#define MTEST_SUMMARY(name)                                                                     \
    (printf("%s: %d passed, %d failed\n", (name), mtest_passed_, mtest_failed_), mtest_failed_ != 0)

/* The binary32 bit pattern of v rounded to float: how parameters travel (mehas_params_set). */
static inline uint32_t mtest_f32(double v)
{
    float f = (float)v;
    uint32_t b;
    memcpy(&b, &f, sizeof b);
    return b;
}

#endif
