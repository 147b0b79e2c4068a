/* scenario_json.c - the resolved scenario as JSON, for the programs that are not C.
 *
 * The C loader (scenario.c) is the one authority on what a valid scenario is and on every value
 * derived from it (defaults, Kp from poles, lambda2, c, Kv, the per-node parameter sets that the
 * core accepts). `mehas-sil SCENARIO --check --json` prints this object, and the supervisor
 * (mehas_supervisor/scenario.py) reads it instead of parsing TOML itself. docs/scenario.md
 * describes the fields.
 */
#include "scenario_json.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "canbus_model.h"
#include "sil_run.h"

static void jnum(FILE *f, double v)
{
    if (isfinite(v))
        fprintf(f, "%.17g", v);
    else
        fputs("null", f);
}

static void jvec(FILE *f, const double *v, size_t n)
{
    size_t i;
    fputc('[', f);
    for (i = 0; i < n; i++) {
        if (i) fputs(", ", f);
        jnum(f, v[i]);
    }
    fputc(']', f);
}

static void jstr(FILE *f, const char *s)
{
    fputc('"', f);
    for (; *s; s++) {
        unsigned char ch = (unsigned char)*s;
        if (ch == '"' || ch == '\\')
            fprintf(f, "\\%c", ch);
        else if (ch < 0x20)
            fprintf(f, "\\u%04x", ch);
        else
            fputc(ch, f);
    }
    fputc('"', f);
}

static const char *load_kind_name(eha_load_kind_t k)
{
    switch (k) {
    case EHA_LOAD_NONE: return "none";
    case EHA_LOAD_SINE: return "sine";
    case EHA_LOAD_CONSTANT: return "constant";
    case EHA_LOAD_ARM2DOF: return "arm2dof";
    default: return "other";
    }
}

int scenario_set_P(scenario_t *s, const double P[3][3], char *err, size_t err_len)
{
    double Kv[3], pivot_value = 0.0;
    size_t i, j, pivot = 0;
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++)
            if (!isfinite(P[i][j]) || P[i][j] != P[j][i]) {
                snprintf(err, err_len, "--P: not a finite symmetric 3 x 3 matrix");
                return -1;
            }
    /* the loader's derivation, so a P given here and the same P in the file give the same Kv */
    switch (scenario_kv_from_P(P, Kv, &pivot, &pivot_value)) {
    case -1:
        snprintf(err, err_len, "--P: not positive definite (Cholesky pivot %zu = %g)", pivot, pivot_value);
        return -1;
    case -2:
        snprintf(err, err_len, "--P: singular");
        return -1;
    default: break;
    }
    memcpy(s->P, P, sizeof s->P);
    memcpy(s->Kv, Kv, sizeof s->Kv);
    return 0;
}

void scenario_write_json(FILE *f, const char *path, const scenario_t *s)
{
    size_t i, j, n = s->n_nodes;
    static const char *const obs[] = {"paper", "local", "none"};
    fputs("{\n \"scenario\": ", f);
    jstr(f, path);
    fprintf(f, ",\n \"n_nodes\": %zu,\n", n);
    /* [plant] */
    fputs(" \"theta\": ", f);
    jvec(f, s->plant.theta, 6);
    fputs(",\n \"supply_pressure_Pa\": ", f);
    jnum(f, s->plant.supply_pressure_Pa);
    fputs(",\n \"return_pressure_Pa\": ", f);
    jnum(f, s->plant.return_pressure_Pa);
    fputs(",\n \"piston_area_m2\": ", f);
    jnum(f, s->plant.piston_area_m2);
    fputs(",\n \"plant_valve_limit_V\": ", f);
    jnum(f, s->plant.valve_limit_V);
    fputs(",\n \"end_stops_m\": ", f);
    if (s->plant.has_end_stops) {
        double es[2];
        es[0] = s->plant.stroke_min_m;
        es[1] = s->plant.stroke_max_m;
        jvec(f, es, 2);
    } else {
        fputs("null", f);
    }
    fprintf(f, ",\n \"plant_substeps\": %u,\n", s->plant_substeps);
    /* [load] */
    fputs(" \"load_kind\": ", f);
    jstr(f, load_kind_name(s->load.kind));
    fputs(",\n \"load_amplitude_N\": ", f);
    jvec(f, s->load.amplitude_N, n);
    fputs(",\n \"load_omega_rad_s\": ", f);
    jnum(f, s->load.omega_rad_s);
    /* [topology] */
    fputs(",\n \"adjacency\": [", f);
    for (i = 0; i < n; i++) {
        if (i) fputs(", ", f);
        jvec(f, s->adjacency[i], n);
    }
    fputs("],\n \"lambda2\": ", f);
    jnum(f, s->lambda2);
    fprintf(f, ",\n \"directed\": %s,\n \"spanning_tree_roots\": [", s->directed ? "true" : "false");
    for (i = 0; i < s->n_roots; i++) fprintf(f, "%s%zu", i ? ", " : "", s->roots[i]);
    fputs("]", f);
    if (s->has_leader) { /* [leader] */
        fprintf(f, ",\n \"leader\": {\"node\": %zu, \"reference\": \"%s\", \"p\": ", s->leader,
                s->ref_kind == 2u ? "trapezoid" : "sine");
        jvec(f, s->ref_p, 4);
        fputs("}", f);
    } else {
        fputs(",\n \"leader\": null", f);
    }
    /* [control] */
    fputs(",\n \"rate_hz\": ", f);
    jnum(f, s->rate_hz);
    fputs(",\n \"consensus_rate_hz\": ", f);
    jnum(f, s->consensus_rate_hz);
    fprintf(f, ",\n \"consensus_divider\": %u,\n \"Kp\": ", s->consensus_divider);
    jvec(f, s->Kp, 3);
    fprintf(f, ",\n \"Kp_from_poles\": %s,\n \"poles_given\": ", s->Kp_from_poles ? "true" : "false");
    if (s->Kp_from_poles)
        jvec(f, s->poles, 3);
    else
        fputs("null", f);
    fputs(",\n \"P\": [", f);
    for (i = 0; i < 3; i++) {
        if (i) fputs(", ", f);
        jvec(f, s->P[i], 3);
    }
    fputs("],\n \"Kv\": ", f);
    jvec(f, s->Kv, 3);
    fputs(",\n \"c\": ", f);
    jnum(f, s->c);
    fprintf(f, ",\n \"c_given\": %s,\n \"observer\": ", s->c_given ? "true" : "false");
    jstr(f, (unsigned)s->observer < 3u ? obs[s->observer] : "?");
    fputs(",\n \"Qd\": ", f);
    jvec(f, s->Qd, n);
    fputs(",\n \"Md\": ", f);
    jvec(f, s->Md, n);
    fputs(",\n \"local_observer_gain_per_s\": ", f);
    jnum(f, s->local_observer_gain_per_s);
    fputs(",\n \"linearization\": ", f);
    jstr(f, s->linearization == SCN_LIN_NAIVE ? "naive" : "predictive");
    fputs(",\n \"valve_limit_V\": ", f);
    jnum(f, s->valve_limit_V);
    fputs(",\n \"sqrt_margin_Pa\": ", f);
    jnum(f, s->sqrt_margin_Pa);
    fprintf(f, ",\n \"neighbour_delay_periods\": %u,\n \"neighbour_timeout_s\": ", s->neighbour_delay_periods);
    jnum(f, s->neighbour_timeout_s);
    fputs(",\n \"delta\": ", f);
    jnum(f, s->delta);
    fputs(",\n \"k\": ", f);
    jnum(f, s->k);
    /* [initial], [run], [sensors] */
    fputs(",\n \"x0\": [", f);
    for (i = 0; i < n; i++) {
        if (i) fputs(", ", f);
        jvec(f, s->x0[i], 3);
    }
    fputs("],\n \"duration_s\": ", f);
    jnum(f, s->duration_s);
    fputs(",\n \"sensor_quantum\": ", f);
    jvec(f, s->sensor_quantum, 3);
    fputs(",\n \"sensor_noise\": ", f);
    jvec(f, s->sensor_noise, 3);
    fprintf(f, ",\n \"sensor_seed\": %lu,\n", s->sensor_seed);
    /* [bus] (null: absent, the ideal delivery) */
    if (s->bus.kind == SCN_BUS_ABSENT) {
        fputs(" \"bus\": null,\n", f);
    } else {
        static const char *const kinds[] = {"none", "ideal", "classic", "fd"};
        fprintf(f, " \"bus\": {\"kind\": \"%s\", \"bitrate_bps\": ", kinds[s->bus.kind]);
        jnum(f, s->bus.bitrate_bps);
        fputs(", \"data_bitrate_bps\": ", f);
        jnum(f, s->bus.data_bitrate_bps);
        fputs(", \"delay_s\": [", f);
        for (i = 0; i < n; i++) {
            if (i) fputs(", ", f);
            jvec(f, s->bus.delay_s[i], n);
        }
        fputs("], \"jitter_s\": ", f);
        jnum(f, s->bus.jitter_s);
        fputs(", \"loss\": ", f);
        jnum(f, s->bus.loss);
        fputs(", \"burst_enter\": ", f);
        jnum(f, s->bus.burst_enter);
        fputs(", \"burst_exit\": ", f);
        jnum(f, s->bus.burst_exit);
        fputs(", \"burst_loss\": ", f);
        jnum(f, s->bus.burst_loss);
        fprintf(f, ", \"seed\": %lu},\n", s->bus.seed);
    }
    /* the field bus this plan needs: every node's state broadcast at the exchange rate (two
     * frames with the paper observer), 10 Hz node heartbeats, the supervisor's 20 Hz, worst-case
     * stuffing, on classic CAN at 1 Mbit/s, on CAN FD at 1/5 Mbit/s and, as "scenario", on the
     * scenario's own [bus] when it is classic or fd (sim/bus, docs/bus.md) */
    {
        static const canbus_cfg_t buses[2] = {{CANBUS_CLASSIC, 1e6, 0.0}, {CANBUS_FD, 1e6, 5e6}};
        static const char *const names[2] = {"classic_1M", "fd_1M_5M"};
        canbus_traffic_t t;
        canbus_report_t r;
        size_t b;
        t.n_nodes = (unsigned)n;
        t.exchange_hz = s->consensus_rate_hz;
        t.paper_observer = s->observer == SCN_OBSERVER_PAPER;
        t.heartbeat_hz = 10.0;
        t.sup_heartbeat_hz = 20.0;
        fputs(" \"bus_plan\": {", f);
        for (b = 0; b < 3; b++) {
            canbus_cfg_t own; /* b == 2: the scenario's own [bus], when it has a bitrate */
            const canbus_cfg_t *cfg = &buses[b < 2 ? b : 0];
            if (b == 2) {
                if (s->bus.kind != SCN_BUS_CLASSIC && s->bus.kind != SCN_BUS_FD) break;
                own.kind = s->bus.kind == SCN_BUS_FD ? CANBUS_FD : CANBUS_CLASSIC;
                own.nominal_bps = s->bus.bitrate_bps;
                own.data_bps = s->bus.data_bitrate_bps;
                cfg = &own;
            }
            canbus_plan(cfg, &t, 0.05, &r);
            fprintf(f, "%s\"%s\": {\"offered_load\": ", b ? ", " : "", b < 2 ? names[b] : "scenario");
            jnum(f, r.offered_load);
            fputs(", \"state_latency_max_s\": ", f);
            jnum(f, r.lat_max_s[CANBUS_CLASS_STATE]);
            fputc('}', f);
        }
        fputs("},\n", f);
    }
    /* the per-node core parameter sets, as binary32 values (the core's own table and names) */
    fputs(" \"node_params\": [", f);
    for (i = 0; i < n; i++) {
        mehas_params_t p;
        char err[256], name[64];
        double v;
        size_t k;
        fputs(i ? ",\n  {" : "\n  {", f);
        if (scenario_node_params(s, i, &p, err, sizeof err) != MEHAS_OK) {
            fputs("}", f);
            continue;
        }
        for (k = 0; node_params_entry(&p, k, name, sizeof name, &v) == 0; k++) {
            if (k > 0) fputs(", ", f);
            jstr(f, name);
            fputs(": ", f);
            jnum(f, v);
        }
        fputs("}", f);
    }
    fputs("\n ]\n}\n", f);
    (void)j;
}
