/* target_trace.c - records one node's controller inputs and outputs during a SIL run, for the
 * target bench (tools/bench/target_bench.py replays them on the Cortex-M images).
 *
 *   mehas-target-trace SCENARIO.toml NODE_ID fixed|float N_PERIODS OUT.trace
 *
 * The SIL run is the real one (sim/sil/sil_run.c, the real plant, every node's real core). The
 * chosen build's table is wrapped so that the calls made on node NODE_ID's instance are written
 * to OUT.trace, one per line, in call order:
 *   P <MEHAS_PARAM_NBR_ID + 2*MEHAS_MAX_NEIGHBOURS hex words>   the parameter set it was configured with
 *   M tick node_id z1 z2 z3 s                                  a neighbour state message (nbr_update, _slot)
 *   S tick x1 x2 x3 u dhat v flags                             a step: sensors in, outputs out
 * Every value is the raw int32 of the API (Q formats of mehas.h). Exit 2 with one line on bad input. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mehas_core_vt.h"
#include "scenario.h"
#include "sil_run.h"

static const mehas_core_vt_t *inner;
static FILE *out_f;
static unsigned want_id;
static void *target_ctl;

static int w_init(void *c) { return inner->init(c); }
static int w_configure(void *c, const mehas_params_t *p)
{
    int rc = inner->configure(c, p);
    uint32_t i;
    /* node id: the parameter is an exact binary32 integer; compare with the wanted one's pattern */
    {
        float f = (float)want_id;
        uint32_t bits;
        memcpy(&bits, &f, sizeof bits);
        if (rc == MEHAS_OK && p->scalar_f32[MEHAS_PARAM_NODE_ID] == bits) {
            target_ctl = c;
            fprintf(out_f, "P");
            for (i = 0; i < (uint32_t)MEHAS_PARAM_NBR_ID; i++) fprintf(out_f, " %08x", (unsigned)p->scalar_f32[i]);
            for (i = 0; i < MEHAS_MAX_NEIGHBOURS; i++) fprintf(out_f, " %08x", (unsigned)p->nbr_id_f32[i]);
            for (i = 0; i < MEHAS_MAX_NEIGHBOURS; i++) fprintf(out_f, " %08x", (unsigned)p->nbr_weight_f32[i]);
            for (i = 0; i < (uint32_t)(MEHAS_PARAM_COUNT - MEHAS_PARAM_EXT_FIRST); i++) fprintf(out_f, " %08x", (unsigned)p->ext_f32[i]);
            fprintf(out_f, "\n");
        }
    }
    return rc;
}
static int w_reset(void *c) { return inner->reset(c); }
/* an M line for a neighbour message delivered to the traced node's core (either update call) */
static void trace_msg(const void *c, const mehas_state_msg_t *m)
{
    if (c == target_ctl) {
        fprintf(out_f, "M %u %u %d %d %d %d\n", (unsigned)m->tick, (unsigned)m->node_id, (int)m->z1_m_q24,
                (int)m->z2_m_s_q24, (int)m->z3_m_s2_q16, (int)m->s_m_s3_q8);
    }
}
static int w_nbr_update(void *c, const mehas_state_msg_t *m)
{
    trace_msg(c, m);
    return inner->nbr_update(c, m);
}
static int w_nbr_update_slot(void *c, uint32_t slot, const mehas_state_msg_t *m)
{
    trace_msg(c, m);
    return inner->nbr_update_slot(c, slot, m);
}
static int w_step(void *c, uint32_t tick, const mehas_sensors_t *in, mehas_output_t *o, mehas_state_msg_t *st)
{
    int rc = inner->step(c, tick, in, o, st);
    if (c == target_ctl && rc == MEHAS_OK) {
        fprintf(out_f, "S %u %d %d %d %d %d %d %u\n", (unsigned)tick, (int)in->x1_m_q24, (int)in->x2_m_s_q24,
                (int)in->x3_N_q11, (int)o->u_V_q24, (int)o->dhat_m_s2_q16, (int)o->v_m_s3_q8, (unsigned)o->limit_flags);
    }
    return rc;
}

int main(int argc, char **argv)
{
    static scenario_t scn;
    mehas_core_vt_t wrap;
    char err[512];
    char *end;
    unsigned long n_periods;
    if (argc != 6) {
        fprintf(stderr, "usage: %s SCENARIO.toml NODE_ID fixed|float N_PERIODS OUT.trace\n", argv[0]);
        return 2;
    }
    if (scenario_load(argv[1], &scn, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        return 2;
    }
    want_id = (unsigned)strtoul(argv[2], &end, 10);
    if (*end != '\0' || want_id < 1u || want_id > scn.n_nodes) {
        fprintf(stderr, "NODE_ID: must be 1..%zu, got '%s'\n", scn.n_nodes, argv[2]);
        return 2;
    }
    inner = mehas_core_by_name(argv[3]);
    if (inner == NULL) {
        fprintf(stderr, "numeric: must be fixed or float, got '%s'\n", argv[3]);
        return 2;
    }
    n_periods = strtoul(argv[4], &end, 10);
    if (*end != '\0' || n_periods == 0u) {
        fprintf(stderr, "N_PERIODS: must be a positive integer, got '%s'\n", argv[4]);
        return 2;
    }
    out_f = fopen(argv[5], "w");
    if (out_f == NULL) {
        fprintf(stderr, "%s: cannot write\n", argv[5]);
        return 2;
    }
    wrap = *inner;
    wrap.init = w_init;
    wrap.configure = w_configure;
    wrap.reset = w_reset;
    wrap.nbr_update = w_nbr_update;
    wrap.nbr_update_slot = w_nbr_update_slot;
    wrap.step = w_step;
    if (sil_run(&scn, &wrap, (uint64_t)n_periods, NULL, NULL, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        fclose(out_f);
        return 2;
    }
    if (fclose(out_f) != 0 || target_ctl == NULL) {
        fprintf(stderr, "%s: node %u was not recorded\n", argv[5], want_id);
        return 2;
    }
    return 0;
}
