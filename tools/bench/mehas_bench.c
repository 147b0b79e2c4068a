/* mehas-bench - measured figures, printed with how they were measured (`make bench`). Not a test.
 *
 *   controller step: ns per mehas_ctl_step for each numeric build, 1 and 8 neighbours
 *   SIL: real-time factor (simulated s / wall s) for 2 and 16 nodes at 10 kHz
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "sil_run.h"

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* A scenario text for n nodes on a ring with one chord per node (weights 1), paper plant. */
static void scenario_text(char *buf, size_t len, size_t n, const char *observer)
{
    size_t i, j, off = 0;
    off += (size_t)snprintf(buf + off, len - off,
                            "[plant]\ntheta = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]\nsupply_pressure_Pa = 4.0e6\n"
                            "return_pressure_Pa = 2.0e5\npiston_area_m2 = 4.91e-4\n[load]\nkind = \"sine\"\namplitude_N = [");
    for (i = 0; i < n; i++) off += (size_t)snprintf(buf + off, len - off, "%s0.4", i ? ", " : "");
    off += (size_t)snprintf(buf + off, len - off, "]\nomega_rad_s = 1.5707963\n[topology]\nadjacency = [");
    for (i = 0; i < n; i++) {
        off += (size_t)snprintf(buf + off, len - off, "%s[", i ? ", " : "");
        for (j = 0; j < n; j++) {
            size_t d = (i > j) ? i - j : j - i;
            int a = (i != j) && (d == 1 || d == n - 1 || (n > 4 && d == n / 2));
            off += (size_t)snprintf(buf + off, len - off, "%s%d", j ? ", " : "", a);
        }
        off += (size_t)snprintf(buf + off, len - off, "]");
    }
    off += (size_t)snprintf(buf + off, len - off,
                            "]\n[control]\nrate_hz = 10000\nconsensus_rate_hz = 1000\nKp = [-600.0, -250.0, -29.0]\n"
                            "P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]\nobserver = \"%s\"\n"
                            "[initial]\nx = [",
                            observer);
    for (i = 0; i < n; i++)
        off += (size_t)snprintf(buf + off, len - off, "%s[%.4f, 0.0, 0.0]", i ? ", " : "", 0.03 * cos((double)i));
    (void)snprintf(buf + off, len - off, "]\n[run]\nduration_s = 1.0\n");
}

static double bench_step(const mehas_core_vt_t *core, unsigned n_nbrs, unsigned iters)
{
    static unsigned char mem[8192];
    static char text[65536];
    static scenario_t scn;
    char err[256];
    mehas_params_t p;
    unsigned k, j, rep;
    double best[5];
    size_t n = n_nbrs + 1;
    mehas_sensors_t s;
    mehas_output_t o;
    mehas_state_msg_t m, st;
    volatile int32_t sink = 0;
    /* node 1 of a star: n_nbrs neighbours */
    scenario_text(text, sizeof text, n < 3 ? 3 : n, "local");
    if (scenario_parse("bench", text, &scn, err, sizeof err) != 0) {
        fprintf(stderr, "bench: %s\n", err);
        exit(1);
    }
    for (j = 0; j < scn.n_nodes; j++) scn.adjacency[0][j] = scn.adjacency[j][0] = (j != 0 && j <= n_nbrs) ? 1.0 : 0.0;
    if (scenario_node_params(&scn, 0, &p, err, sizeof err) != 0 || core->init(mem) != 0 || core->configure(mem, &p) != 0 ||
        core->reset(mem) != 0) {
        fprintf(stderr, "bench: configure failed: %s\n", err);
        exit(1);
    }
    memset(&m, 0, sizeof m);
    for (rep = 0; rep < 5; rep++) {
        double t0 = now_s();
        for (k = 0; k < iters; k++) {
            s.x1_m_q24 = (int32_t)(k * 37u % 100000u);
            s.x2_m_s_q24 = (int32_t)(k * 91u % 100000u);
            s.x3_N_q11 = (int32_t)(k * 13u % 100000u) - 50000;
            if (k % 10u == 0u) { /* 1 kHz neighbour exchange under a 10 kHz loop */
                for (j = 0; j < n_nbrs; j++) {
                    m.node_id = (uint8_t)(j + 2);
                    m.tick = k;
                    m.z1_m_q24 = (int32_t)(j * 1000u + k);
                    (void)core->nbr_update(mem, &m);
                }
            }
            (void)core->step(mem, k, &s, &o, &st);
            sink += o.u_V_q24;
        }
        best[rep] = (now_s() - t0) / iters * 1e9;
    }
    (void)sink;
    qsort(best, 5, sizeof best[0], cmp_d);
    return best[2];
}

static double bench_sil(const mehas_core_vt_t *core, size_t n, double sim_s)
{
    static char text[65536];
    static scenario_t scn;
    char err[256];
    double t0, wall;
    scenario_text(text, sizeof text, n, "local");
    if (scenario_parse("bench", text, &scn, err, sizeof err) != 0) {
        fprintf(stderr, "bench: %s\n", err);
        exit(1);
    }
    t0 = now_s();
    if (sil_run(&scn, core, (uint64_t)(sim_s * scn.rate_hz), NULL, NULL, err, sizeof err) != 0) {
        fprintf(stderr, "bench: %s\n", err);
        exit(1);
    }
    wall = now_s() - t0;
    return sim_s / wall;
}

int main(void)
{
    const mehas_core_vt_t *cores[2] = {&mehas_core_float, &mehas_core_fixed};
    unsigned nb[2] = {1, 8};
    size_t nodes[2] = {2, 16};
    int c, i;
    char cpu[256] = "unknown";
    FILE *f = fopen("/proc/cpuinfo", "r");
    if (f) {
        char line[512];
        while (fgets(line, sizeof line, f)) {
            if (strncmp(line, "model name", 10) == 0) {
                char *p = strchr(line, ':');
                if (p) {
                    snprintf(cpu, sizeof cpu, "%s", p + 2);
                    cpu[strcspn(cpu, "\n")] = '\0';
                }
                break;
            }
        }
        fclose(f);
    }
    printf("mehas bench (host: %s; build: gcc -O2; wall clock CLOCK_MONOTONIC)\n", cpu);
    printf("reproduce: make bench   (or build/bin/mehas-bench)\n\n");
    printf("controller step, local observer, predictive linearization, 1 kHz neighbour updates;\n"
           "median of 5 runs of 200000 steps:\n");
    for (c = 0; c < 2; c++)
        for (i = 0; i < 2; i++)
            printf("  %-5s core, %u neighbour%s: %8.1f ns/step\n", cores[c]->name, nb[i], nb[i] > 1 ? "s" : " ",
                   bench_step(cores[c], nb[i], 200000));
    printf("\nSIL real-time factor (simulated s / wall s), 10 kHz loop, 1 kHz consensus, RK4 4 sub-steps,\n"
           "ring + chord graph, no CSV output, 2 s simulated:\n");
    for (c = 0; c < 2; c++)
        for (i = 0; i < 2; i++)
            printf("  %-5s core, %2zu nodes: %8.1f x real time\n", cores[c]->name, nodes[i],
                   bench_sil(cores[c], nodes[i], 2.0));
    return 0;
}
