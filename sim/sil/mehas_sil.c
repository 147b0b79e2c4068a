#define _POSIX_C_SOURCE 200809L
/* mehas-sil - run a scenario in software-in-the-loop and write the truth as CSV.
 *
 *   mehas-sil SCENARIO.toml [--numeric float|fixed] [-o OUT.csv] [--duration-s S] [--every N] [--quiet]
 *             [--bus-report FILE.json]   (with a [bus] table: the bus's figures, docs/bus.md)
 *
 * Exit codes: 0 ok, 1 run-time failure, 2 bad input (one line on stderr naming the key; no
 * output file is created, and an existing one is left untouched).
 * The CSV is written to OUT.csv.tmp.<pid> and renamed on success, so a partial file never
 * carries the final name.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "scenario_json.h"
#include "sil_run.h"

static const char *const usage =
    "usage: mehas-sil SCENARIO.toml [--numeric float|fixed] [-o OUT.csv] [--duration-s S] [--every N] [--digits D] [--quiet]\n"
    "  Runs N controller cores and the nonlinear plant in lockstep and writes the truth as CSV\n"
    "  (t,x1_1,x2_1,x3_1,u_1,dhat_1,x1_2,...; one row per control period, SI units).\n"
    "  --numeric     core build: float (default) or fixed\n"
    "  -o FILE       output CSV (default sil.csv; '-' for stdout)\n"
    "  --duration-s  override [run] duration_s\n"
    "  --every N     write every N-th period only (default 1)\n"
    "  --digits D    significant digits per CSV value, 6..17 (default 10; 17 round-trips every double exactly)\n"
    "  --quiet       no summary line on stderr\n"
    "  --bus-report FILE.json  with a [bus] table: write the bus's figures (load, latency percentiles,\n"
    "                losses; docs/bus.md) to FILE.json ('-' for stdout)\n"
    "  --print-params  print each node's core parameter set (parameter-file format, docs/node.md) and exit\n"
    "  --check       validate only: the loader, then every node's parameter set through both core builds'\n"
    "                parameter path and configure; exit 0 (valid) or 2 with one line naming the key\n"
    "  --json        with --check: print the resolved scenario and every node's parameter set as JSON\n"
    "  --P p00,...,p22  with --check: replace control.P (row-major, 9 numbers; the design tool's synthesized P)\n";

typedef struct {
    FILE *f;
    unsigned every;
    int digits;
    uint64_t k;
    int header_done;
    int io_error;
} csv_t;

static int csv_row(void *user, const sil_row_t *r)
{
    csv_t *c = (csv_t *)user;
    size_t i;
    if (!c->header_done) {
        fputs("t", c->f);
        for (i = 0; i < r->n_nodes; i++) {
            fprintf(c->f, ",x1_%zu,x2_%zu,x3_%zu,u_%zu,dhat_%zu", i + 1, i + 1, i + 1, i + 1, i + 1);
        }
        fputc('\n', c->f);
        c->header_done = 1;
    }
    if (c->k++ % c->every != 0) {
        return 0;
    }
    fprintf(c->f, "%.*g", c->digits, r->t_s);
    for (i = 0; i < r->n_nodes; i++) {
        fprintf(c->f, ",%.*g,%.*g,%.*g,%.*g,%.*g", c->digits, r->x[i][0], c->digits, r->x[i][1], c->digits, r->x[i][2],
                c->digits, r->u_V[i], c->digits, r->dhat_m_s2[i]);
    }
    if (fputc('\n', c->f) == EOF) {
        c->io_error = 1;
        return 1;
    }
    return 0;
}

static int bad_input(const char *msg)
{
    fprintf(stderr, "mehas-sil: %s\n", msg);
    return 2;
}

int main(int argc, char **argv)
{
    const char *scn_path = NULL, *out_path = "sil.csv", *numeric = "float", *bus_report_path = NULL;
    static busnet_report_t bus_rep;
    double duration_override = -1.0;
    unsigned every = 1;
    int digits = 10;
    int quiet = 0, print_params = 0, check = 0, json = 0, a;
    int have_P = 0;
    double P_override[3][3];
    static scenario_t scn;
    char err[512], tmp_path[4096];
    const mehas_core_vt_t *core;
    csv_t csv;
    struct timespec t0, t1;
    double wall;
    uint64_t periods;

    for (a = 1; a < argc; a++) {
        const char *s = argv[a];
        if (strcmp(s, "-h") == 0 || strcmp(s, "--help") == 0) {
            fputs(usage, stdout);
            return 0;
        } else if (strcmp(s, "--numeric") == 0 && a + 1 < argc) {
            numeric = argv[++a];
        } else if (strcmp(s, "-o") == 0 && a + 1 < argc) {
            out_path = argv[++a];
        } else if (strcmp(s, "--duration-s") == 0 && a + 1 < argc) {
            char *end;
            duration_override = strtod(argv[++a], &end);
            if (*end != '\0' || !(duration_override > 0.0) || !isfinite(duration_override)) {
                return bad_input("--duration-s: must be a positive number of seconds");
            }
        } else if (strcmp(s, "--every") == 0 && a + 1 < argc) {
            char *end;
            long v = strtol(argv[++a], &end, 10);
            if (*end != '\0' || v < 1 || v > 1000000) {
                return bad_input("--every: must be an integer from 1 to 1000000");
            }
            every = (unsigned)v;
        } else if (strcmp(s, "--digits") == 0 && a + 1 < argc) {
            char *end;
            long v = strtol(argv[++a], &end, 10);
            if (*end != '\0' || v < 6 || v > 17) {
                return bad_input("--digits: must be an integer from 6 to 17");
            }
            digits = (int)v;
        } else if (strcmp(s, "--bus-report") == 0 && a + 1 < argc) {
            bus_report_path = argv[++a];
        } else if (strcmp(s, "--quiet") == 0) {
            quiet = 1;
        } else if (strcmp(s, "--print-params") == 0) {
            print_params = 1;
        } else if (strcmp(s, "--check") == 0) {
            check = 1;
        } else if (strcmp(s, "--json") == 0) {
            json = 1;
        } else if (strcmp(s, "--P") == 0 && a + 1 < argc) {
            const char *q = argv[++a];
            int r;
            for (r = 0; r < 9; r++) {
                char *end;
                P_override[r / 3][r % 3] = strtod(q, &end);
                if (end == q || !isfinite(P_override[r / 3][r % 3]) || (r < 8 ? *end != ',' : *end != '\0')) {
                    return bad_input("--P: nine comma-separated finite numbers, row-major");
                }
                q = end + 1;
            }
            have_P = 1;
        } else if (s[0] == '-' && s[1] != '\0') {
            snprintf(err, sizeof err, "%s: unknown option or missing value (see --help)", s);
            return bad_input(err);
        } else if (scn_path == NULL) {
            scn_path = s;
        } else {
            snprintf(err, sizeof err, "%s: only one scenario file is accepted", s);
            return bad_input(err);
        }
    }
    if (scn_path == NULL) {
        fputs(usage, stderr);
        return 2;
    }
    core = mehas_core_by_name(numeric);
    if (core == NULL) {
        snprintf(err, sizeof err, "--numeric: '%s' is not a numeric build (float | fixed)", numeric);
        return bad_input(err);
    }
    if (scenario_load(scn_path, &scn, err, sizeof err) != 0) {
        return bad_input(err);
    }
    if (duration_override > 0.0) {
        scn.duration_s = duration_override;
    }
    if (bus_report_path != NULL && scn.bus.kind == SCN_BUS_ABSENT) {
        snprintf(err, sizeof err, "--bus-report: %s has no [bus] table (the ideal delivery has no bus to report on)", scn_path);
        return bad_input(err);
    }
    if ((json || have_P) && !check) {
        return bad_input("--json and --P go with --check");
    }
    if (have_P && scenario_set_P(&scn, (const double(*)[3])P_override, err, sizeof err) != 0) {
        return bad_input(err);
    }
    if (check) {
        /* every node through both builds' parameter path and configure: a node of either kind
         * must accept its set */
        static const char *const builds[] = {"float", "fixed"};
        size_t b;
        for (b = 0; b < 2; b++) {
            if (sil_run(&scn, mehas_core_by_name(builds[b]), 1, NULL, NULL, err, sizeof err) != 0) {
                char e2[1024];
                snprintf(e2, sizeof e2, "%s: %s", scn_path, err);
                return bad_input(e2);
            }
        }
        if (json) scenario_write_json(stdout, scn_path, &scn);
        return fflush(stdout) == 0 ? 0 : 1;
    }
    if (print_params) {
        size_t i;
        for (i = 0; i < scn.n_nodes; i++) {
            mehas_params_t p;
            char name[64];
            double v;
            size_t j;
            if (scenario_node_params(&scn, i, &p, err, sizeof err) != MEHAS_OK) {
                char e2[1024];
                snprintf(e2, sizeof e2, "%s: %s", scn_path, err);
                return bad_input(e2);
            }
            printf("# node %zu\n", i + 1);
            for (j = 0; node_params_entry(&p, j, name, sizeof name, &v) == 0; j++) printf("%s = %.9g\n", name, v);
        }
        return 0;
    }
    /* A one-period dry run validates the parameter path, the core's configure and the plant's
     * bounds for every node before any output exists. */
    if (sil_run(&scn, core, 1, NULL, NULL, err, sizeof err) != 0) {
        char e2[1024];
        snprintf(e2, sizeof e2, "%s: %s", scn_path, err);
        return bad_input(e2);
    }

    memset(&csv, 0, sizeof csv);
    csv.every = every;
    csv.digits = digits;
    if (strcmp(out_path, "-") == 0) {
        csv.f = stdout;
        tmp_path[0] = '\0';
    } else {
        snprintf(tmp_path, sizeof tmp_path, "%s.tmp.%ld", out_path, (long)getpid());
        csv.f = fopen(tmp_path, "w");
        if (csv.f == NULL) {
            snprintf(err, sizeof err, "-o %s: cannot create: %s", out_path, strerror(errno));
            return bad_input(err);
        }
    }
    periods = (uint64_t)llround(scn.duration_s * scn.rate_hz);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    if (sil_run_bus(&scn, core, periods, csv_row, &csv, &bus_rep, err, sizeof err) != 0 || csv.io_error ||
        (csv.f != stdout && fclose(csv.f) != 0)) {
        if (csv.f != stdout && tmp_path[0] != '\0') {
            remove(tmp_path);
        }
        if (csv.io_error) {
            snprintf(err, sizeof err, "-o %s: write failed", out_path);
        }
        fprintf(stderr, "mehas-sil: %s: %s\n", scn_path, err);
        return 1;
    }
    if (tmp_path[0] != '\0' && rename(tmp_path, out_path) != 0) {
        fprintf(stderr, "mehas-sil: -o %s: cannot rename from %s: %s\n", out_path, tmp_path, strerror(errno));
        remove(tmp_path);
        return 1;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    wall = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    if (!quiet) {
        fprintf(stderr, "mehas-sil: %zu nodes, %llu periods (%.3f s simulated) with the %s core in %.3f s wall (%.1fx real time) -> %s\n",
                scn.n_nodes, (unsigned long long)periods, (double)periods / scn.rate_hz, core->name, wall,
                wall > 0 ? ((double)periods / scn.rate_hz) / wall : 0.0, out_path);
    }
    if (scn.bus.kind != SCN_BUS_ABSENT) {
        static const char *const kinds[] = {"none", "ideal", "classic", "fd"};
        const char *kind = kinds[scn.bus.kind];
        if (!quiet) {
            char line[640];
            busnet_report_line(line, sizeof line, &bus_rep, kind);
            fprintf(stderr, "mehas-sil: %s\n", line);
        }
        if (bus_report_path != NULL) {
            FILE *bf = strcmp(bus_report_path, "-") == 0 ? stdout : fopen(bus_report_path, "w");
            if (bf == NULL) {
                fprintf(stderr, "mehas-sil: --bus-report %s: cannot create: %s\n", bus_report_path, strerror(errno));
                return 1;
            }
            busnet_report_json(bf, &bus_rep, kind, scn.bus.bitrate_bps, scn.bus.data_bitrate_bps);
            if ((bf != stdout && fclose(bf) != 0) || (bf == stdout && fflush(stdout) != 0)) {
                fprintf(stderr, "mehas-sil: --bus-report %s: write failed\n", bus_report_path);
                return 1;
            }
        }
        if (bus_rep.out_of_memory) {
            fprintf(stderr, "mehas-sil: the bus's figures are incomplete (out of memory)\n");
            return 1;
        }
    }
    return 0;
}
