/* test_roles_off.c - role 0 (no [leader]) steps bit for bit as a core without the leader/follower
 * hooks (firmware/core/src/mehas_ctl.c built with MEHAS_CTL_ROLES=0, mk/leader.mk), in both
 * numeric builds: every output field and every state message over 20000 steps of synthetic
 * sensors and neighbour messages, for each observer, both linearizations, and a neighbour that
 * goes stale (the unfolded paths). */
#include "mehas/mehas.h"
#include "mehas_core_vt.h"
#include "mtest.h"

#include <math.h>

extern const mehas_core_vt_t mehas_core_float_noroles;
extern const mehas_core_vt_t mehas_core_fixed_noroles;

static unsigned char mem[4][8192];

static int32_t toq(double v, int q)
{
    return (int32_t)floor(ldexp(v, q) + 0.5);
}

static int params(unsigned obs, unsigned lin, mehas_params_t *p)
{
    static const double th[6] = {500, 50, 0.5, 5.63e5, 348, 1130};
    static const double kp[3] = {-600, -250, -29}, kv[3] = {-6.147008547, -2.461538462, -0.3448107448};
    int rc = 0;
    unsigned k;
    mehas_params_default(p);
    rc |= mehas_params_set(p, MEHAS_PARAM_NODE_ID, 0, mtest_f32(1));
    rc |= mehas_params_set(p, MEHAS_PARAM_CONSENSUS_DIVIDER, 0, mtest_f32(10));
    rc |= mehas_params_set(p, MEHAS_PARAM_LINEARIZATION, 0, mtest_f32(lin));
    rc |= mehas_params_set(p, MEHAS_PARAM_OBSERVER, 0, mtest_f32(obs));
    for (k = 0; k < 6; k++) rc |= mehas_params_set(p, (mehas_param_id_t)(MEHAS_PARAM_THETA1 + k), 0, mtest_f32(th[k]));
    for (k = 0; k < 3; k++) {
        rc |= mehas_params_set(p, (mehas_param_id_t)(MEHAS_PARAM_KP0 + k), 0, mtest_f32(kp[k]));
        rc |= mehas_params_set(p, (mehas_param_id_t)(MEHAS_PARAM_KV0 + k), 0, mtest_f32(kv[k]));
    }
    rc |= mehas_params_set(p, MEHAS_PARAM_NBR_TIMEOUT_US, 0, mtest_f32(5000)); /* 50 periods */
    for (k = 0; k < 2; k++) {
        rc |= mehas_params_set(p, MEHAS_PARAM_NBR_ID, k, mtest_f32(2 + k));
        rc |= mehas_params_set(p, MEHAS_PARAM_NBR_WEIGHT, k, mtest_f32(k == 0 ? 1.0 : 0.7));
    }
    return rc;
}

int main(void)
{
    const mehas_core_vt_t *vts[4] = {&mehas_core_float, &mehas_core_float_noroles, &mehas_core_fixed,
                                     &mehas_core_fixed_noroles};
    unsigned obs, lin;
    long compared = 0;
    for (obs = 0; obs < 3; obs++) {
        for (lin = 0; lin < 2; lin++) {
            mehas_params_t p;
            int b, k, differ = 0;
            CHECK(params(obs, lin, &p) == 0);
            for (b = 0; b < 4; b++) {
                CHECK(vts[b]->ctl_size <= sizeof mem[0]);
                CHECK(vts[b]->init(mem[b]) == MEHAS_OK && vts[b]->configure(mem[b], &p) == MEHAS_OK &&
                      vts[b]->reset(mem[b]) == MEHAS_OK);
            }
            for (k = 0; k < 20000; k++) {
                const double t = k * 1e-4;
                mehas_sensors_t s;
                mehas_state_msg_t m[2];
                mehas_output_t o[4];
                mehas_state_msg_t st[4];
                int j;
                for (j = 0; j < 2; j++) {
                    m[j].tick = (uint32_t)(k > 3 ? k - 3 : 0);
                    m[j].node_id = (uint8_t)(2 + j);
                    m[j].z1_m_q24 = toq(0.01 * cos(3 * t + j), MEHAS_Q_X1);
                    m[j].z2_m_s_q24 = toq(-0.03 * sin(3 * t + j), MEHAS_Q_X2);
                    m[j].z3_m_s2_q16 = toq(-0.09 * cos(3 * t + j), MEHAS_Q_Z3);
                    m[j].s_m_s3_q8 = toq(5 * sin(2 * t + j), MEHAS_Q_S);
                }
                s.x1_m_q24 = toq(0.02 * sin(2 * t), MEHAS_Q_X1);
                s.x2_m_s_q24 = toq(0.04 * cos(2 * t) + 0.001 * t, MEHAS_Q_X2);
                s.x3_N_q11 = toq(100 * sin(5 * t), MEHAS_Q_X3);
                for (b = 0; b < 4; b++) {
                    /* neighbour 3 falls silent for 1000 periods in the middle: stale paths */
                    CHECK(vts[b]->nbr_update(mem[b], &m[0]) == MEHAS_OK);
                    if (k < 8000 || k > 9000) CHECK(vts[b]->nbr_update(mem[b], &m[1]) == MEHAS_OK);
                    CHECK(vts[b]->step(mem[b], (uint32_t)k, &s, &o[b], &st[b]) == MEHAS_OK);
                }
                for (b = 0; b < 4; b += 2) {
                    const mehas_output_t *x = &o[b], *y = &o[b + 1];
                    if (x->u_V_q24 != y->u_V_q24 || x->dhat_m_s2_q16 != y->dhat_m_s2_q16 ||
                        x->v_m_s3_q8 != y->v_m_s3_q8 || x->limit_flags != y->limit_flags ||
                        x->stale_mask != y->stale_mask || x->n_active_nbrs != y->n_active_nbrs ||
                        x->broadcast_due != y->broadcast_due || st[b].z3_m_s2_q16 != st[b + 1].z3_m_s2_q16 ||
                        st[b].s_m_s3_q8 != st[b + 1].s_m_s3_q8 || st[b].z1_m_q24 != st[b + 1].z1_m_q24 ||
                        st[b].z2_m_s_q24 != st[b + 1].z2_m_s_q24 || st[b].tick != st[b + 1].tick) {
                        differ++;
                    }
                    compared++;
                }
            }
            CHECK_MSG(differ == 0, "observer %u, linearization %u: %d steps differ", obs, lin, differ);
        }
    }
    printf("test_roles_off: %ld steps compared (3 observers x 2 linearizations x 2 builds), role 0 == no hooks\n",
           compared);
    return MTEST_SUMMARY("test_roles_off");
}
