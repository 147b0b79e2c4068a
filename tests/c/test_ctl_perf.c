/* test_ctl_perf.c - the control step's cost-saving paths (docs/targets-perf.md), both real
 * builds, under UBSan:
 *  1. broadcast_due is tick % consensus_divider == 0 for any tick sequence: consecutive ticks
 *     (the counted phase), jumps, repeats, backwards, the 2^32 wrap, and after a reset.
 *  2. c Kv e = -c s: with a consensus error so large that s leaves the accumulator's guarded
 *     int32 range (the three-product path of the fixed build) and just inside it, the fixed
 *     and float builds agree on u within the stated fixed-vs-float bound (4e-6 V + 2e-4 |u|)
 *     and on s within 0.05 m/s^3 + 1e-4 |s|.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "mehas_core_vt.h"
#include "mtest.h"

static unsigned char ctl_mem[2][8192];

static int make(const mehas_core_vt_t *vt, int b, uint32_t divider, uint32_t observer, double kv_scale)
{
    mehas_params_t p;
    int rc = 0;
    if (vt->ctl_size > sizeof ctl_mem[0]) return -100;
    mehas_params_default(&p);
    rc |= mehas_params_set(&p, MEHAS_PARAM_NODE_ID, 0, mtest_f32(1));
    rc |= mehas_params_set(&p, MEHAS_PARAM_CONSENSUS_DIVIDER, 0, mtest_f32(divider));
    rc |= mehas_params_set(&p, MEHAS_PARAM_OBSERVER, 0, mtest_f32(observer));
    rc |= mehas_params_set(&p, MEHAS_PARAM_NBR_TIMEOUT_US, 0, mtest_f32(1e6));
    rc |= mehas_params_set(&p, MEHAS_PARAM_KV0, 0, mtest_f32(-6.147008547 * kv_scale));
    rc |= mehas_params_set(&p, MEHAS_PARAM_KV1, 0, mtest_f32(-2.461538462 * kv_scale));
    rc |= mehas_params_set(&p, MEHAS_PARAM_KV2, 0, mtest_f32(-0.3448107448 * kv_scale));
    rc |= mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 0, mtest_f32(2));
    rc |= mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, 0, mtest_f32(1.0));
    rc |= mehas_params_set(&p, MEHAS_PARAM_NBR_ID, 1, mtest_f32(3));
    rc |= mehas_params_set(&p, MEHAS_PARAM_NBR_WEIGHT, 1, mtest_f32(0.5));
    if (rc != 0) return -101;
    if (vt->init(ctl_mem[b]) != MEHAS_OK) return -102;
    rc = vt->configure(ctl_mem[b], &p);
    return rc != MEHAS_OK ? rc : vt->reset(ctl_mem[b]);
}

static uint32_t rng = 2463534242u;
static uint32_t xs(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}

static void test_broadcast_phase(void)
{
    const mehas_core_vt_t *vts[2] = {&mehas_core_float, &mehas_core_fixed};
    const uint32_t dividers[] = {1u, 2u, 7u, 10u, 1000u};
    int b;
    for (b = 0; b < 2; b++) {
        uint32_t di;
        for (di = 0; di < sizeof dividers / sizeof dividers[0]; di++) {
            const uint32_t div = dividers[di];
            uint32_t tick = 0xFFFFFFFFu - 3000u, i, bad = 0u;
            mehas_sensors_t s = {0, 0, 0};
            mehas_output_t o;
            mehas_state_msg_t st;
            CHECK(make(vts[b], b, div, 1u, 1.0) == MEHAS_OK);
            for (i = 0; i < 20000u; i++) {
                const uint32_t r = xs() % 64u;
                if (i == 10000u) {
                    CHECK(vts[b]->reset(ctl_mem[b]) == MEHAS_OK);
                }
                if (r == 0u) {
                    tick = xs(); /* a jump anywhere */
                } else if (r == 1u) {
                    tick -= xs() % 50u; /* backwards, or a repeat */
                } else if (r == 2u) {
                    tick += 2u + xs() % 3000u; /* a gap */
                } else {
                    tick++; /* the common case: the next period (wraps at 2^32) */
                }
                CHECK(vts[b]->step(ctl_mem[b], tick, &s, &o, &st) == MEHAS_OK);
                bad += (o.broadcast_due != (uint8_t)(tick % div == 0u)) ? 1u : 0u;
            }
            CHECK_MSG(bad == 0u, "%s, divider %u: broadcast_due wrong in %u of 20000 steps", vts[b]->name, div, bad);
        }
    }
}

/* s beyond the fixed build's guarded range (|s| >= 2^15 m/s^3 at Q_V + 8) and inside it */
static void test_vcons_paths(void)
{
    const double pos[] = {0.02, 0.2, 2.0, 20.0, 100.0}; /* neighbour 2's position offset [m] */
    const double kvs[] = {1.0, 30.0, 1000.0};           /* Kv scaled: s up to ~1e5 m/s^3 */
    unsigned i, obs, ki;
    double worst = 0;
    int saw_big = 0;
    for (ki = 0; ki < sizeof kvs / sizeof kvs[0]; ki++)
    for (obs = 0; obs < 3u; obs++) {
        for (i = 0; i < sizeof pos / sizeof pos[0]; i++) {
            mehas_output_t o[2];
            mehas_state_msg_t st[2];
            int b;
            for (b = 0; b < 2; b++) {
                const mehas_core_vt_t *vt = b ? &mehas_core_fixed : &mehas_core_float;
                mehas_sensors_t s = {(int32_t)lround(0.01 * 16777216.0), (int32_t)lround(-0.05 * 16777216.0), 2048 * 200};
                mehas_state_msg_t m;
                uint32_t k;
                CHECK(make(vt, b, 1u, obs, kvs[ki]) == MEHAS_OK);
                memset(&m, 0, sizeof m);
                for (k = 0; k < 3u; k++) {
                    m.node_id = 2;
                    m.tick = k;
                    m.z1_m_q24 = (int32_t)lround(pos[i] * 16777216.0);
                    m.z2_m_s_q24 = (int32_t)lround(0.3 * 16777216.0);
                    m.z3_m_s2_q16 = 65536 * 3;
                    m.s_m_s3_q8 = 256 * 40;
                    CHECK(vt->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
                    m.node_id = 3;
                    m.z1_m_q24 = (int32_t)lround(-0.01 * 16777216.0);
                    CHECK(vt->nbr_update(ctl_mem[b], &m) == MEHAS_OK);
                    CHECK(vt->step(ctl_mem[b], k, &s, &o[b], &st[b]) == MEHAS_OK);
                }
            }
            {
                const double uf = ldexp((double)o[0].u_V_q24, -24), ux = ldexp((double)o[1].u_V_q24, -24);
                const double sf = ldexp((double)st[0].s_m_s3_q8, -8), sx = ldexp((double)st[1].s_m_s3_q8, -8);
                const double vf = ldexp((double)o[0].v_m_s3_q8, -8), vx = ldexp((double)o[1].v_m_s3_q8, -8);
                const double e = fabs(ux - uf) / (4e-6 + 2e-4 * fabs(uf));
                if (fabs(sf) >= 32768.0) saw_big = 1;
                if (e > worst) worst = e;
                CHECK_MSG(fabs(ux - uf) <= 4e-6 + 2e-4 * fabs(uf), "obs %u, offset %g m: u fixed %.9g, float %.9g", obs, pos[i], ux, uf);
                CHECK_MSG(fabs(sx - sf) <= 0.05 + 1e-4 * fabs(sf), "obs %u, offset %g m: s fixed %.9g, float %.9g", obs, pos[i], sx, sf);
                CHECK_MSG(fabs(vx - vf) <= 0.05 + 1e-4 * fabs(vf), "obs %u, offset %g m: v fixed %.9g, float %.9g", obs, pos[i], vx, vf);
            }
        }
    }
    CHECK_MSG(saw_big, "no case took |s| beyond 2^15 m/s^3 (the fixed build's three-product path)");
    printf("test_ctl_perf: c Kv e = -c s, |s| up to beyond 2^15 m/s^3: worst |u_fixed - u_float| %.3g of the bound\n", worst);
}

int main(void)
{
    test_broadcast_phase();
    test_vcons_paths();
    return MTEST_SUMMARY("test_ctl_perf");
}
