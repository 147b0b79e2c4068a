/* scenario.c - load, validate and complete a mehas scenario file (see docs/scenario.md). */
#include "scenario.h"
#include "toml_lite.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define SCN_JACOBI_MAX_SWEEPS 100
#define SCN_P_SYM_RTOL 1e-9        /* |P_ij - P_ji| <= rtol * max|P| */
#define SCN_DIVIDER_RTOL 1e-9      /* rate_hz / consensus_rate_hz integral within rtol */
#define SCN_MAX_SUBSTEPS 10000u
#define SCN_MAX_DELAY_PERIODS 100000u
#define SCN_MAX_DIVIDER 1000000u

typedef struct {
    const char *name;
    char *err;
    size_t err_len;
} scn_ctx_t;

/* Writes "<name>: <sect>.<key>: <problem>" (or "<name>: <sect>: <problem>" when key is NULL). */
static int scn_fail(scn_ctx_t *c, const char *sect, const char *key, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    (void)vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (c->err != NULL && c->err_len > 0) {
        if (key != NULL) (void)snprintf(c->err, c->err_len, "%s: %s.%s: %s", c->name, sect, key, msg);
        else (void)snprintf(c->err, c->err_len, "%s: %s: %s", c->name, sect, msg);
    }
    return -1;
}

/* ------------------------------------------------------------------ typed readers */

static const char *nonfinite_name(double f)
{
    if (isnan(f)) return "nan";
    return f > 0 ? "inf" : "-inf";
}

static int scn_missing(scn_ctx_t *c, const tl_value_t *tbl, const char *sect, const char *key)
{
    if (tbl == NULL) return scn_fail(c, sect, key, "missing required key (no [%s] table)", sect);
    return scn_fail(c, sect, key, "missing required key");
}

/* A finite number (integer or float literal). `where` prefixes the problem, e.g. "element [2]: ". */
static int read_number(scn_ctx_t *c, const char *sect, const char *key, const char *where,
                       const tl_value_t *v, double *out)
{
    if (v->type == TL_INTEGER) {
        *out = (double)v->i;
        return 0;
    }
    if (v->type == TL_FLOAT) {
        if (!isfinite(v->f)) return scn_fail(c, sect, key, "%smust be finite, got %s", where, nonfinite_name(v->f));
        *out = v->f;
        return 0;
    }
    return scn_fail(c, sect, key, "%sexpected a number, got %s", where, tl_type_name(v->type));
}

static int read_uint(scn_ctx_t *c, const char *sect, const char *key, const tl_value_t *v,
                     unsigned lo, unsigned hi, unsigned *out)
{
    double f;
    if (v->type == TL_INTEGER) {
        if (v->i < (long long)lo || v->i > (long long)hi)
            return scn_fail(c, sect, key, "must be an integer in [%u, %u], got %lld", lo, hi, v->i);
        *out = (unsigned)v->i;
        return 0;
    }
    if (v->type != TL_FLOAT) return scn_fail(c, sect, key, "expected an integer, got %s", tl_type_name(v->type));
    f = v->f;
    if (!isfinite(f)) return scn_fail(c, sect, key, "must be finite, got %s", nonfinite_name(f));
    if (floor(f) != f) return scn_fail(c, sect, key, "expected an integer, got %g", f);
    if (f < (double)lo || f > (double)hi)
        return scn_fail(c, sect, key, "must be an integer in [%u, %u], got %g", lo, hi, f);
    *out = (unsigned)f;
    return 0;
}

static int read_string(scn_ctx_t *c, const char *sect, const char *key, const tl_value_t *v, const char **out)
{
    if (v->type != TL_STRING) return scn_fail(c, sect, key, "expected a string, got %s", tl_type_name(v->type));
    *out = v->s;
    return 0;
}

/* An array of exactly `want` finite numbers. `what` describes the length, e.g. "one per node". */
static int read_vector(scn_ctx_t *c, const char *sect, const char *key, const tl_value_t *v, size_t want,
                       const char *what, double *out)
{
    size_t i;
    char where[64];
    if (v->type != TL_ARRAY)
        return scn_fail(c, sect, key, "expected an array of %zu numbers (%s), got %s", want, what,
                        tl_type_name(v->type));
    if (v->n_items != want)
        return scn_fail(c, sect, key, "wrong length: expected %zu elements (%s), got %zu", want, what, v->n_items);
    for (i = 0; i < want; i++) {
        (void)snprintf(where, sizeof where, "element [%zu]: ", i);
        if (read_number(c, sect, key, where, &v->items[i], &out[i]) != 0) return -1;
    }
    return 0;
}

/* Row `r` of a matrix: an array of exactly `cols` finite numbers. */
static int read_row(scn_ctx_t *c, const char *sect, const char *key, const char *mname, const tl_value_t *row,
                    size_t r, size_t cols, const char *what, double *out)
{
    size_t j;
    char where[64];
    if (row->type != TL_ARRAY)
        return scn_fail(c, sect, key, "row %zu: expected an array of %zu numbers, got %s", r, cols,
                        tl_type_name(row->type));
    if (row->n_items != cols)
        return scn_fail(c, sect, key, "row %zu: wrong length: expected %zu elements (%s), got %zu", r, cols, what,
                        row->n_items);
    for (j = 0; j < cols; j++) {
        (void)snprintf(where, sizeof where, "%s[%zu][%zu]: ", mname, r, j);
        if (read_number(c, sect, key, where, &row->items[j], &out[j]) != 0) return -1;
    }
    return 0;
}

static int req_number(scn_ctx_t *c, const tl_value_t *tbl, const char *sect, const char *key, double *out)
{
    const tl_value_t *v = tl_get(tbl, key);
    if (v == NULL) return scn_missing(c, tbl, sect, key);
    return read_number(c, sect, key, "", v, out);
}

static int opt_number(scn_ctx_t *c, const tl_value_t *tbl, const char *sect, const char *key, double def,
                      double *out, int *given)
{
    const tl_value_t *v = tl_get(tbl, key);
    if (given != NULL) *given = v != NULL;
    if (v == NULL) {
        *out = def;
        return 0;
    }
    return read_number(c, sect, key, "", v, out);
}

static int opt_positive(scn_ctx_t *c, const tl_value_t *tbl, const char *sect, const char *key, double def,
                        double *out)
{
    if (opt_number(c, tbl, sect, key, def, out, NULL) != 0) return -1;
    if (!(*out > 0.0)) return scn_fail(c, sect, key, "must be > 0, got %g", *out);
    return 0;
}

static int opt_uint(scn_ctx_t *c, const tl_value_t *tbl, const char *sect, const char *key, unsigned def,
                    unsigned lo, unsigned hi, unsigned *out)
{
    const tl_value_t *v = tl_get(tbl, key);
    if (v == NULL) {
        *out = def;
        return 0;
    }
    return read_uint(c, sect, key, v, lo, hi, out);
}

/* Optional string that must be one of names[0..n); index into *out, default def. */
static int opt_choice(scn_ctx_t *c, const tl_value_t *tbl, const char *sect, const char *key,
                      const char *const *names, size_t n, size_t def, size_t *out)
{
    const tl_value_t *v = tl_get(tbl, key);
    const char *s = NULL;
    size_t i;
    char allowed[160], shown[72];
    size_t used = 0;
    if (v == NULL) {
        *out = def;
        return 0;
    }
    if (read_string(c, sect, key, v, &s) != 0) return -1;
    for (i = 0; i < n; i++) {
        if (strcmp(s, names[i]) == 0) {
            *out = i;
            return 0;
        }
    }
    allowed[0] = '\0';
    for (i = 0; i < n && used < sizeof allowed; i++) {
        int w = snprintf(allowed + used, sizeof allowed - used, "%s\"%s\"", i ? ", " : "", names[i]);
        if (w < 0) break;
        used += (size_t)w;
    }
    tl_quote(s, shown, sizeof shown);
    return scn_fail(c, sect, key, "unknown value \"%s\" (allowed: %s)", shown, allowed);
}

/* Every key of table `tbl` must be in allowed[] (NULL-terminated). */
static int check_keys(scn_ctx_t *c, const tl_value_t *tbl, const char *sect, const char *const *allowed)
{
    size_t k;
    if (tbl == NULL) return 0;
    for (k = 0; k < tbl->n_kvs; k++) {
        const char *key = tbl->kvs[k]->key;
        size_t a;
        int ok = 0;
        for (a = 0; allowed[a] != NULL; a++) {
            if (strcmp(key, allowed[a]) == 0) {
                ok = 1;
                break;
            }
        }
        if (!ok) {
            char shown[72];
            tl_quote(key, shown, sizeof shown);
            return scn_fail(c, sect, shown, "unknown key");
        }
    }
    return 0;
}

/* ------------------------------------------------------------------ numerics */

/* Eigenvalues of the symmetric n x n matrix a (destroyed), cyclic Jacobi, ascending in eig. */
static void jacobi_eigenvalues(size_t n, double a[SCN_MAX_NODES][SCN_MAX_NODES], double eig[SCN_MAX_NODES])
{
    unsigned sweep;
    size_t p, q, r, i;
    double norm2 = 0.0;
    for (p = 0; p < n; p++)
        for (q = 0; q < n; q++) norm2 += a[p][q] * a[p][q];
    for (sweep = 0; sweep < SCN_JACOBI_MAX_SWEEPS; sweep++) {
        double off2 = 0.0;
        for (p = 0; p < n; p++)
            for (q = p + 1; q < n; q++) off2 += 2.0 * a[p][q] * a[p][q];
        if (off2 <= 1e-32 * norm2 || off2 == 0.0) break;
        for (p = 0; p < n; p++) {
            for (q = p + 1; q < n; q++) {
                double apq = a[p][q], theta, t, cs, sn;
                if (apq == 0.0) continue;
                theta = (a[q][q] - a[p][p]) / (2.0 * apq);
                if (fabs(theta) > 1e150) t = 0.5 / theta;
                else t = (theta >= 0.0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                cs = 1.0 / sqrt(t * t + 1.0);
                sn = t * cs;
                a[p][p] -= t * apq;
                a[q][q] += t * apq;
                a[p][q] = 0.0;
                a[q][p] = 0.0;
                for (r = 0; r < n; r++) {
                    double arp, arq;
                    if (r == p || r == q) continue;
                    arp = a[r][p];
                    arq = a[r][q];
                    a[r][p] = cs * arp - sn * arq;
                    a[p][r] = a[r][p];
                    a[r][q] = sn * arp + cs * arq;
                    a[q][r] = a[r][q];
                }
            }
        }
    }
    for (i = 0; i < n; i++) eig[i] = a[i][i];
    for (i = 1; i < n; i++) { /* insertion sort */
        double v = eig[i];
        size_t j = i;
        while (j > 0 && eig[j - 1] > v) {
            eig[j] = eig[j - 1];
            j--;
        }
        eig[j] = v;
    }
}

/* Second-smallest eigenvalue of L = D - A. */
static double laplacian_lambda2(size_t n, double adj[SCN_MAX_NODES][SCN_MAX_NODES])
{
    double lap[SCN_MAX_NODES][SCN_MAX_NODES];
    double eig[SCN_MAX_NODES];
    size_t i, j;
    for (i = 0; i < n; i++) {
        double d = 0.0;
        for (j = 0; j < n; j++) {
            lap[i][j] = -adj[i][j];
            d += adj[i][j];
        }
        lap[i][i] = d; /* diagonal of adj is zero */
    }
    jacobi_eigenvalues(n, lap, eig);
    return n >= 2 ? eig[1] : 0.0;
}

/* ------------------------------------------------------------------ sections */

static const char *const k_root[] = {"plant", "load", "topology", "control", "initial", "run", "sensors", "safety", "bus", NULL};
static const char *const k_plant[] = {"theta", "supply_pressure_Pa", "return_pressure_Pa", "piston_area_m2",
                                      "valve_limit_V", "end_stops_m", "substeps", "valve_dac_bits",
                                      "spool_time_constant_s", "relief_pressure_Pa", NULL};
static const char *const k_load[] = {"kind", "amplitude_N", "omega_rad_s", "link_length_m", "link_mass_kg",
                                     "link_com_m", "link_inertia_kg_m2", "gravity_m_s2", "crank_radius_m",
                                     "crank_anchor_m", "crank_angle_rad", "balance_q_rad", NULL};
static const char *const k_topology[] = {"adjacency", NULL};
static const char *const k_control[] = {"rate_hz", "consensus_rate_hz", "Kp", "poles", "P", "c", "observer", "Qd",
                                        "Md", "local_observer_gain_per_s", "linearization", "valve_limit_V",
                                        "sqrt_margin_Pa", "neighbour_delay_periods", "neighbour_timeout_s",
                                        "delta", "k", "theta_nominal", "compute_latency_us", NULL};
static const char *const k_initial[] = {"x", NULL};
static const char *const k_run[] = {"duration_s", NULL};
static const char *const k_safety[] = {"on_neighbour_loss", NULL};
static const char *const k_sensors[] = {"position_quantum_m", "velocity_quantum_m_s", "force_quantum_N",
                                        "position_noise_m", "velocity_noise_m_s", "force_noise_N", "seed",
                                        "force_from", "pressure_quantum_Pa", "pressure_noise_Pa", "velocity",
                                        "velocity_bandwidth_rad_s", "velocity_zeta", NULL};

static int load_plant(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    const char *S = "plant";
    eha_plant_params_t *p = &s->plant;
    const tl_value_t *v;
    size_t i;

    v = tl_get(t, "theta");
    if (v == NULL) return scn_missing(c, t, S, "theta");
    if (read_vector(c, S, "theta", v, 6, "theta1..theta6", p->theta) != 0) return -1;
    for (i = 0; i < 6; i++) {
        if (p->theta[i] < 0.0)
            return scn_fail(c, S, "theta", "element [%zu]: theta%zu must be >= 0, got %g", i, i + 1, p->theta[i]);
    }
    if (!(p->theta[2] > 0.0)) return scn_fail(c, S, "theta", "element [2]: theta3 = 1/m must be > 0, got %g", p->theta[2]);
    if (!(p->theta[5] > 0.0)) return scn_fail(c, S, "theta", "element [5]: theta6 must be > 0, got %g", p->theta[5]);

    if (req_number(c, t, S, "supply_pressure_Pa", &p->supply_pressure_Pa) != 0) return -1;
    if (req_number(c, t, S, "return_pressure_Pa", &p->return_pressure_Pa) != 0) return -1;
    if (p->return_pressure_Pa < 0.0)
        return scn_fail(c, S, "return_pressure_Pa", "must be >= 0, got %g", p->return_pressure_Pa);
    if (!(p->supply_pressure_Pa > p->return_pressure_Pa))
        return scn_fail(c, S, "supply_pressure_Pa", "must be greater than plant.return_pressure_Pa (%g), got %g",
                        p->return_pressure_Pa, p->supply_pressure_Pa);
    if (req_number(c, t, S, "piston_area_m2", &p->piston_area_m2) != 0) return -1;
    if (!(p->piston_area_m2 > 0.0)) return scn_fail(c, S, "piston_area_m2", "must be > 0, got %g", p->piston_area_m2);
    if (opt_positive(c, t, S, "valve_limit_V", 10.0, &p->valve_limit_V) != 0) return -1;

    v = tl_get(t, "end_stops_m");
    p->has_end_stops = 0;
    p->stroke_min_m = 0.0;
    p->stroke_max_m = 0.0;
    if (v != NULL) {
        double es[2];
        if (read_vector(c, S, "end_stops_m", v, 2, "[min, max]", es) != 0) return -1;
        if (!(es[0] < es[1]))
            return scn_fail(c, S, "end_stops_m", "min must be < max, got [%g, %g]", es[0], es[1]);
        p->has_end_stops = 1;
        p->stroke_min_m = es[0];
        p->stroke_max_m = es[1];
    }
    /* the valve's drive: DAC resolution and spool lag; 0 = ideal (the default) */
    if (opt_uint(c, t, S, "valve_dac_bits", 0u, 0u, 24u, &p->valve_dac_bits) != 0) return -1;
    if (p->valve_dac_bits == 1u)
        return scn_fail(c, S, "valve_dac_bits", "must be 0 (ideal) or 2..24, got 1");
    if (opt_number(c, t, S, "spool_time_constant_s", 0.0, &p->spool_time_constant_s, NULL) != 0) return -1;
    if (!(p->spool_time_constant_s >= 0.0))
        return scn_fail(c, S, "spool_time_constant_s", "must be >= 0 (0 = ideal), got %g", p->spool_time_constant_s);
    /* the relief valve: caps each chamber's pressure (0 = none, the default; docs/arm.md) */
    if (opt_number(c, t, S, "relief_pressure_Pa", 0.0, &p->relief_pressure_Pa, NULL) != 0) return -1;
    if (p->relief_pressure_Pa != 0.0 &&
        !(p->relief_pressure_Pa > 0.5 * (p->supply_pressure_Pa + p->return_pressure_Pa) &&
          p->relief_pressure_Pa <= p->supply_pressure_Pa))
        return scn_fail(c, S, "relief_pressure_Pa",
                        "must be 0 (none) or in ((supply + return)/2, supply] = (%g, %g] Pa (the chambers' mean pressure is "
                        "(supply + return)/2), got %g",
                        0.5 * (p->supply_pressure_Pa + p->return_pressure_Pa), p->supply_pressure_Pa, p->relief_pressure_Pa);
    return opt_uint(c, t, S, "substeps", 4u, 1u, SCN_MAX_SUBSTEPS, &s->plant_substeps);
}

static int load_topology(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    const char *S = "topology", *K = "adjacency";
    const tl_value_t *v = tl_get(t, K);
    size_t n, i, j, head = 0, tail = 0;
    size_t queue[SCN_MAX_NODES];
    int seen[SCN_MAX_NODES];
    double (*a)[SCN_MAX_NODES] = s->adjacency;

    if (v == NULL) return scn_missing(c, t, S, K);
    if (v->type != TL_ARRAY)
        return scn_fail(c, S, K, "expected an array of rows (N x N numbers), got %s", tl_type_name(v->type));
    n = v->n_items;
    if (n < 2) return scn_fail(c, S, K, "need at least 2 nodes, got %zu", n);
    if (n > SCN_MAX_NODES) return scn_fail(c, S, K, "too many nodes: %zu (limit %u)", n, (unsigned)SCN_MAX_NODES);
    for (i = 0; i < n; i++) {
        const tl_value_t *row = &v->items[i];
        if (row->type == TL_ARRAY && row->n_items != n)
            return scn_fail(c, S, K, "not square: row %zu has %zu elements but there are %zu rows", i, row->n_items, n);
        if (read_row(c, S, K, "a", row, i, n, "one per node", a[i]) != 0) return -1;
    }
    for (i = 0; i < n; i++) {
        if (a[i][i] != 0.0) return scn_fail(c, S, K, "nonzero diagonal: a[%zu][%zu] = %g", i, i, a[i][i]);
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            if (a[i][j] < 0.0) return scn_fail(c, S, K, "negative weight: a[%zu][%zu] = %g", i, j, a[i][j]);
        }
    }
    for (i = 0; i < n; i++) {
        for (j = i + 1; j < n; j++) {
            if (a[i][j] != a[j][i])
                return scn_fail(c, S, K, "not symmetric: a[%zu][%zu] = %.12g but a[%zu][%zu] = %.12g", i, j, a[i][j], j,
                                i, a[j][i]);
        }
    }
    /* connectivity: BFS from node 0 over edges with a_ij > 0 */
    for (i = 0; i < n; i++) seen[i] = 0;
    seen[0] = 1;
    queue[tail++] = 0;
    while (head < tail) {
        size_t u = queue[head++];
        for (j = 0; j < n; j++) {
            if (a[u][j] > 0.0 && !seen[j]) {
                seen[j] = 1;
                queue[tail++] = j;
            }
        }
    }
    for (i = 0; i < n; i++) {
        if (!seen[i]) return scn_fail(c, S, K, "graph is disconnected: node %zu is not reachable from node 0", i);
    }
    s->n_nodes = n;
    s->lambda2 = laplacian_lambda2(n, a);
    if (!(s->lambda2 > 0.0) || !isfinite(s->lambda2))
        return scn_fail(c, S, K, "graph is numerically disconnected (lambda2 = %g)", s->lambda2);
    return 0;
}

/* [load] kind = "arm2dof": the 2-DOF arm (sim/load/arm2dof.h, docs/arm.md). Every key is optional;
 * the defaults are the bench arm of scenarios/paper_sec5.toml. The arm's own rules (ranges, the crank
 * fitting the stroke) are checked by arm2dof_check, the one place they live. */
static int load_arm(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    static const char *const S = "load";
    static const char *const keys[8] = {"link_length_m", "link_mass_kg", "link_com_m", "link_inertia_kg_m2",
                                        "crank_radius_m", "crank_anchor_m", "crank_angle_rad", "balance_q_rad"};
    arm2dof_params_t *a = &s->load.arm;
    double *dst[8];
    const double defs[8][2] = {{0.40, 0.50}, {5.0, 5.0}, {0.20, 0.30}, {0.0666667, 0.1041667},
                               {0.06, 0.06}, {0.20, 0.20}, {1.0471975511965976, 1.0471975511965976},
                               {1.8627, 0.4929}};
    const eha_plant_params_t *p = &s->plant;
    char why[160];
    size_t k;
    dst[0] = a->link_length_m;
    dst[1] = a->link_mass_kg;
    dst[2] = a->link_com_m;
    dst[3] = a->link_inertia_kg_m2;
    dst[4] = a->crank_radius_m;
    dst[5] = a->crank_anchor_m;
    dst[6] = a->crank_angle_rad;
    dst[7] = a->balance_q_rad;
    if (s->n_nodes != 2u)
        return scn_fail(c, S, "kind", "\"arm2dof\" needs exactly 2 nodes (upper arm, forearm), got %zu", s->n_nodes);
    if (!p->has_end_stops)
        return scn_fail(c, S, "kind", "\"arm2dof\" needs plant.end_stops_m (the stroke sets the joint limits)");
    for (k = 0; k < 8u; k++) {
        const tl_value_t *v = tl_get(t, keys[k]);
        if (v == NULL) {
            dst[k][0] = defs[k][0];
            dst[k][1] = defs[k][1];
        } else if (read_vector(c, S, keys[k], v, 2, "upper arm, forearm", dst[k]) != 0) {
            return -1;
        }
    }
    if (opt_number(c, t, S, "gravity_m_s2", 9.81, &a->gravity_m_s2, NULL) != 0) return -1;
    if (arm2dof_check(a, p->stroke_min_m, p->stroke_max_m, why, sizeof why) != 0) return scn_fail(c, S, NULL, "%s", why);
    return 0;
}

static int load_load(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    static const char *const kinds[] = {"none", "sine", "constant", "arm2dof"};
    static const char *const arm_keys[] = {"link_length_m", "link_mass_kg", "link_com_m", "link_inertia_kg_m2",
                                           "gravity_m_s2", "crank_radius_m", "crank_anchor_m", "crank_angle_rad",
                                           "balance_q_rad", NULL};
    const char *S = "load";
    const tl_value_t *v;
    size_t kind = 0;
    size_t k;
    eha_load_t *L = &s->load;
    if (opt_choice(c, t, S, "kind", kinds, 4, 0, &kind) != 0) return -1;
    if (kind == 3) {
        L->kind = EHA_LOAD_ARM2DOF;
        if (tl_get(t, "amplitude_N") != NULL)
            return scn_fail(c, S, "amplitude_N", "not used with kind \"arm2dof\" (the arm is the load)");
        if (tl_get(t, "omega_rad_s") != NULL)
            return scn_fail(c, S, "omega_rad_s", "not used with kind \"arm2dof\"");
        return load_arm(c, t, s);
    }
    for (k = 0; arm_keys[k] != NULL; k++) {
        if (tl_get(t, arm_keys[k]) != NULL)
            return scn_fail(c, S, arm_keys[k], "only used with kind \"arm2dof\", kind is \"%s\"", kinds[kind]);
    }
    L->kind = kind == 1 ? EHA_LOAD_SINE : kind == 2 ? EHA_LOAD_CONSTANT : EHA_LOAD_NONE;
    v = tl_get(t, "amplitude_N");
    if (v == NULL && L->kind != EHA_LOAD_NONE)
        return scn_fail(c, S, "amplitude_N", "missing required key (needed for kind \"%s\")", kinds[kind]);
    if (v != NULL && read_vector(c, S, "amplitude_N", v, s->n_nodes, "one per node", L->amplitude_N) != 0) return -1;
    v = tl_get(t, "omega_rad_s");
    if (v == NULL && L->kind == EHA_LOAD_SINE)
        return scn_fail(c, S, "omega_rad_s", "missing required key (needed for kind \"sine\")");
    if (v != NULL) {
        if (read_number(c, S, "omega_rad_s", "", v, &L->omega_rad_s) != 0) return -1;
        if (!(L->omega_rad_s > 0.0)) return scn_fail(c, S, "omega_rad_s", "must be > 0, got %g", L->omega_rad_s);
    }
    return 0;
}

int scenario_kv_from_P(const double P[3][3], double Kv[3], size_t *pivot, double *pivot_value)
{
    double Lc[3][3] = {{0.0}}, z[3], y[3];
    size_t i, j, k;
    /* Cholesky P = Lc Lc^T */
    for (j = 0; j < 3; j++) {
        double d = P[j][j];
        for (k = 0; k < j; k++) d -= Lc[j][k] * Lc[j][k];
        if (!(d > 0.0)) {
            if (pivot != NULL) *pivot = j;
            if (pivot_value != NULL) *pivot_value = d;
            return -1;
        }
        Lc[j][j] = sqrt(d);
        for (i = j + 1; i < 3; i++) {
            double e = P[i][j];
            for (k = 0; k < j; k++) e -= Lc[i][k] * Lc[j][k];
            Lc[i][j] = e / Lc[j][j];
        }
    }
    /* y = P^-1 e3: Lc z = e3, Lc^T y = z. Kv = -Bc^T P^-1 = -y^T (P^-1 symmetric). */
    for (i = 0; i < 3; i++) {
        double e = i == 2 ? 1.0 : 0.0;
        for (k = 0; k < i; k++) e -= Lc[i][k] * z[k];
        z[i] = e / Lc[i][i];
    }
    for (i = 3; i-- > 0;) {
        double e = z[i];
        for (k = i + 1; k < 3; k++) e -= Lc[k][i] * y[k];
        y[i] = e / Lc[i][i];
    }
    for (i = 0; i < 3; i++) {
        Kv[i] = -y[i];
        if (!isfinite(Kv[i])) return -2;
    }
    return 0;
}

static int load_gains(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    const char *S = "control";
    const tl_value_t *kp = tl_get(t, "Kp"), *pl = tl_get(t, "poles"), *v;
    double a0, a1, a2, scale = 0.0, pivot_value = 0.0;
    size_t i, j, pivot = 0;

    if (kp != NULL && pl != NULL)
        return scn_fail(c, S, "Kp", "give exactly one of control.Kp and control.poles, not both");
    if (kp == NULL && pl == NULL) return scn_fail(c, S, "Kp", "missing required key (or give control.poles)");
    if (pl != NULL) {
        double *q = s->poles;
        if (read_vector(c, S, "poles", pl, 3, "three real closed-loop poles", q) != 0) return -1;
        for (i = 0; i < 3; i++) {
            if (!(q[i] < 0.0))
                return scn_fail(c, S, "poles", "element [%zu]: pole %g is not in the open left half-plane (must be < 0)",
                                i, q[i]);
        }
        a2 = -(q[0] + q[1] + q[2]);
        a1 = q[0] * q[1] + q[0] * q[2] + q[1] * q[2];
        a0 = -(q[0] * q[1] * q[2]);
        s->Kp[0] = -a0;
        s->Kp[1] = -a1;
        s->Kp[2] = -a2;
        s->Kp_from_poles = 1;
        if (!isfinite(a0) || !isfinite(a1) || !isfinite(a2))
            return scn_fail(c, S, "poles", "resulting Kp is not finite");
    } else {
        if (read_vector(c, S, "Kp", kp, 3, "Kp[0..2]", s->Kp) != 0) return -1;
        s->Kp_from_poles = 0;
        a0 = -s->Kp[0];
        a1 = -s->Kp[1];
        a2 = -s->Kp[2];
        if (!(a2 > 0.0 && a0 > 0.0 && a2 * a1 > a0))
            return scn_fail(c, S, "Kp",
                            "not Hurwitz: s^3 + (%g) s^2 + (%g) s + (%g) needs a2 = -Kp[2] > 0, a0 = -Kp[0] > 0 and "
                            "a2*a1 > a0",
                            a2, a1, a0);
    }

    v = tl_get(t, "P");
    if (v == NULL) return scn_missing(c, t, S, "P");
    if (v->type != TL_ARRAY) return scn_fail(c, S, "P", "expected a 3 x 3 array of numbers, got %s", tl_type_name(v->type));
    if (v->n_items != 3) return scn_fail(c, S, "P", "wrong length: expected 3 rows, got %zu", v->n_items);
    for (i = 0; i < 3; i++)
        if (read_row(c, S, "P", "P", &v->items[i], i, 3, "3 x 3", s->P[i]) != 0) return -1;
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++)
            if (fabs(s->P[i][j]) > scale) scale = fabs(s->P[i][j]);
    for (i = 0; i < 3; i++) {
        for (j = i + 1; j < 3; j++) {
            if (fabs(s->P[i][j] - s->P[j][i]) > SCN_P_SYM_RTOL * scale)
                return scn_fail(c, S, "P", "not symmetric: P[%zu][%zu] = %.12g but P[%zu][%zu] = %.12g", i, j, s->P[i][j],
                                j, i, s->P[j][i]);
            s->P[i][j] = s->P[j][i] = 0.5 * (s->P[i][j] + s->P[j][i]);
        }
    }
    switch (scenario_kv_from_P((const double(*)[3])s->P, s->Kv, &pivot, &pivot_value)) {
    case -1: return scn_fail(c, S, "P", "not positive definite (Cholesky pivot %zu = %g)", pivot, pivot_value);
    case -2: return scn_fail(c, S, "P", "inverse is not finite (P is near singular)");
    default: break;
    }
    return 0;
}

static int load_control(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    static const char *const observers[] = {"paper", "local", "none"};
    static const char *const lins[] = {"predictive", "naive"};
    const char *S = "control";
    const tl_value_t *v;
    size_t choice, i;
    double ratio, div;

    if (req_number(c, t, S, "rate_hz", &s->rate_hz) != 0) return -1;
    if (!(s->rate_hz > 0.0)) return scn_fail(c, S, "rate_hz", "must be > 0, got %g", s->rate_hz);
    if (opt_number(c, t, S, "consensus_rate_hz", s->rate_hz, &s->consensus_rate_hz, NULL) != 0) return -1;
    if (!(s->consensus_rate_hz > 0.0))
        return scn_fail(c, S, "consensus_rate_hz", "must be > 0, got %g", s->consensus_rate_hz);
    ratio = s->rate_hz / s->consensus_rate_hz;
    div = floor(ratio + 0.5);
    if (ratio < 1.0 - SCN_DIVIDER_RTOL)
        return scn_fail(c, S, "consensus_rate_hz", "must not exceed control.rate_hz (%g), got %g", s->rate_hz,
                        s->consensus_rate_hz);
    if (fabs(ratio - div) > SCN_DIVIDER_RTOL * ratio)
        return scn_fail(c, S, "consensus_rate_hz", "must divide control.rate_hz to an integer: %g / %g = %.10g",
                        s->rate_hz, s->consensus_rate_hz, ratio);
    if (div > (double)SCN_MAX_DIVIDER)
        return scn_fail(c, S, "consensus_rate_hz", "rate_hz / consensus_rate_hz = %g exceeds %u", div, SCN_MAX_DIVIDER);
    s->consensus_divider = (unsigned)div;

    if (load_gains(c, t, s) != 0) return -1;

    /* the controller's nominal theta, apart from the plant's (model mismatch): 6 numbers for every
     * node, or one row of 6 per node; default: the plant's theta */
    v = tl_get(t, "theta_nominal");
    s->theta_nominal_given = v != NULL;
    for (i = 0; i < s->n_nodes; i++) {
        size_t j;
        for (j = 0; j < 6; j++) s->theta_nominal[i][j] = s->plant.theta[j];
    }
    if (v != NULL) {
        const int per_node = v->type == TL_ARRAY && v->n_items > 0 && v->items[0].type == TL_ARRAY;
        if (!per_node) {
            if (read_vector(c, S, "theta_nominal", v, 6, "theta1..theta6, or one row of 6 per node",
                            s->theta_nominal[0]) != 0)
                return -1;
            for (i = 1; i < s->n_nodes; i++) memcpy(s->theta_nominal[i], s->theta_nominal[0], sizeof s->theta_nominal[0]);
        } else {
            if (v->n_items != s->n_nodes)
                return scn_fail(c, S, "theta_nominal", "wrong number of rows: expected %zu (one per node), got %zu",
                                s->n_nodes, v->n_items);
            for (i = 0; i < s->n_nodes; i++) {
                if (read_row(c, S, "theta_nominal", "theta_nominal", &v->items[i], i, 6, "theta1..theta6",
                             s->theta_nominal[i]) != 0)
                    return -1;
            }
        }
        for (i = 0; i < s->n_nodes; i++) {
            size_t j;
            for (j = 0; j < 6; j++) {
                if (s->theta_nominal[i][j] < 0.0)
                    return scn_fail(c, S, "theta_nominal", "node %zu: theta%zu must be >= 0, got %g", i + 1, j + 1,
                                    s->theta_nominal[i][j]);
            }
            if (!(s->theta_nominal[i][2] > 0.0))
                return scn_fail(c, S, "theta_nominal", "node %zu: theta3 = 1/m must be > 0, got %g", i + 1,
                                s->theta_nominal[i][2]);
            if (!(s->theta_nominal[i][5] > 0.0))
                return scn_fail(c, S, "theta_nominal", "node %zu: theta6 must be > 0, got %g", i + 1,
                                s->theta_nominal[i][5]);
        }
    }

    if (opt_number(c, t, S, "c", 1.0 / s->lambda2, &s->c, &s->c_given) != 0) return -1;
    if (!(s->c > 0.0)) return scn_fail(c, S, "c", "must be > 0, got %g", s->c);

    if (opt_choice(c, t, S, "observer", observers, 3, 1, &choice) != 0) return -1;
    s->observer = choice == 0 ? SCN_OBSERVER_PAPER : choice == 2 ? SCN_OBSERVER_NONE : SCN_OBSERVER_LOCAL;

    for (i = 0; i < s->n_nodes; i++) {
        s->Qd[i] = 10.0;
        s->Md[i] = 4.0;
    }
    v = tl_get(t, "Qd");
    if (v != NULL && read_vector(c, S, "Qd", v, s->n_nodes, "one per node", s->Qd) != 0) return -1;
    v = tl_get(t, "Md");
    if (v != NULL && read_vector(c, S, "Md", v, s->n_nodes, "one per node", s->Md) != 0) return -1;
    for (i = 0; i < s->n_nodes; i++) {
        if (s->Qd[i] < 0.0) return scn_fail(c, S, "Qd", "element [%zu]: must be >= 0, got %g", i, s->Qd[i]);
        if (s->Md[i] < 0.0) return scn_fail(c, S, "Md", "element [%zu]: must be >= 0, got %g", i, s->Md[i]);
    }

    if (opt_positive(c, t, S, "local_observer_gain_per_s", 50.0, &s->local_observer_gain_per_s) != 0) return -1;
    if (opt_choice(c, t, S, "linearization", lins, 2, 0, &choice) != 0) return -1;
    s->linearization = choice == 1 ? SCN_LIN_NAIVE : SCN_LIN_PREDICTIVE;
    if (opt_positive(c, t, S, "valve_limit_V", s->plant.valve_limit_V, &s->valve_limit_V) != 0) return -1;
    if (opt_positive(c, t, S, "sqrt_margin_Pa", 1e4, &s->sqrt_margin_Pa) != 0) return -1;
    if (!(s->sqrt_margin_Pa < s->plant.supply_pressure_Pa))
        return scn_fail(c, S, "sqrt_margin_Pa", "must be < plant.supply_pressure_Pa (%g), got %g",
                        s->plant.supply_pressure_Pa, s->sqrt_margin_Pa);
    /* the command takes effect this long after the period's start (SIL and the emulator in lockstep) */
    if (opt_number(c, t, S, "compute_latency_us", 0.0, &s->compute_latency_us, NULL) != 0) return -1;
    if (!(s->compute_latency_us >= 0.0 && s->compute_latency_us < 1e6 / s->rate_hz))
        return scn_fail(c, S, "compute_latency_us", "must be >= 0 and less than the period 1e6/rate_hz = %g us, got %g",
                        1e6 / s->rate_hz, s->compute_latency_us);
    if (opt_uint(c, t, S, "neighbour_delay_periods", 1u, 1u, SCN_MAX_DELAY_PERIODS, &s->neighbour_delay_periods) != 0)
        return -1;
    if (opt_positive(c, t, S, "neighbour_timeout_s", 0.05, &s->neighbour_timeout_s) != 0) return -1;
    /* the node's core refuses a timeout below two exchange periods (it would drop every
     * neighbour between two broadcasts); the check in whole control periods is the core's */
    if (floor(s->neighbour_timeout_s * 1e6 + 0.5) / floor(1e6 / s->rate_hz + 0.5) < 2.0 * (double)s->consensus_divider)
        return scn_fail(c, S, "neighbour_timeout_s",
                        "must be at least two exchange periods (2 / consensus_rate_hz = %g s), got %g",
                        2.0 / s->consensus_rate_hz, s->neighbour_timeout_s);
    if (opt_positive(c, t, S, "delta", 0.1, &s->delta) != 0) return -1;
    if (opt_positive(c, t, S, "k", 1.0, &s->k) != 0) return -1;
    return 0;
}

static int load_initial(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    const char *S = "initial", *K = "x";
    const tl_value_t *v = tl_get(t, K);
    const eha_plant_params_t *p = &s->plant;
    double fmax = p->piston_area_m2 * (p->supply_pressure_Pa - p->return_pressure_Pa);
    size_t i;
    if (v == NULL) return scn_missing(c, t, S, K);
    if (v->type != TL_ARRAY)
        return scn_fail(c, S, K, "expected an array of rows [m, m/s, N], one per node, got %s", tl_type_name(v->type));
    if (v->n_items > SCN_MAX_NODES)
        return scn_fail(c, S, K, "too many nodes: %zu rows (limit %u)", v->n_items, (unsigned)SCN_MAX_NODES);
    if (v->n_items != s->n_nodes)
        return scn_fail(c, S, K, "%zu rows but topology.adjacency has %zu nodes", v->n_items, s->n_nodes);
    for (i = 0; i < s->n_nodes; i++) {
        if (read_row(c, S, K, "x", &v->items[i], i, 3, "m, m/s, N", s->x0[i]) != 0) return -1;
        if (p->has_end_stops && (s->x0[i][0] < p->stroke_min_m || s->x0[i][0] > p->stroke_max_m))
            return scn_fail(c, S, K, "row %zu: position %g m is outside plant.end_stops_m [%g, %g]", i, s->x0[i][0],
                            p->stroke_min_m, p->stroke_max_m);
        if (fabs(s->x0[i][2]) > fmax)
            return scn_fail(c, S, K, "row %zu: force %g N exceeds the pressure bound Ap*(ps - pr) = %g N", i,
                            s->x0[i][2], fmax);
    }
    return 0;
}

static int load_run(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    if (req_number(c, t, "run", "duration_s", &s->duration_s) != 0) return -1;
    if (!(s->duration_s > 0.0)) return scn_fail(c, "run", "duration_s", "must be > 0, got %g", s->duration_s);
    return 0;
}

/* [safety] (optional): what a node does when a neighbour falls silent. */
static int load_safety(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    static const char *const policies[] = {"fault", "continue"};
    size_t choice;
    if (opt_choice(c, t, "safety", "on_neighbour_loss", policies, 2, 0, &choice) != 0) return -1;
    s->on_neighbour_loss = choice == 1 ? SCN_NBR_LOSS_CONTINUE : SCN_NBR_LOSS_FAULT;
    return 0;
}

/* [sensors] (optional; emulator and SIL): quantization steps, white-noise standard deviations, force source. */
static int load_sensors(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    static const char *const S = "sensors";
    double seed;
    int i;
    const char *const qk[3] = {"position_quantum_m", "velocity_quantum_m_s", "force_quantum_N"};
    const char *const nk[3] = {"position_noise_m", "velocity_noise_m_s", "force_noise_N"};
    for (i = 0; i < 3; i++) {
        if (opt_number(c, t, S, qk[i], 0.0, &s->sensor_quantum[i], NULL) != 0) return -1;
        if (s->sensor_quantum[i] < 0.0) return scn_fail(c, S, qk[i], "must be >= 0, got %g", s->sensor_quantum[i]);
        if (opt_number(c, t, S, nk[i], 0.0, &s->sensor_noise[i], NULL) != 0) return -1;
        if (s->sensor_noise[i] < 0.0) return scn_fail(c, S, nk[i], "must be >= 0, got %g", s->sensor_noise[i]);
    }
    if (opt_number(c, t, S, "seed", 1.0, &seed, NULL) != 0) return -1;
    if (seed < 0.0 || seed > 4294967295.0 || seed != floor(seed))
        return scn_fail(c, S, "seed", "must be an integer 0..4294967295, got %g", seed);
    s->sensor_seed = (unsigned long)seed;
    {
        static const char *const froms[] = {"direct", "pressures"};
        size_t from = 0;
        if (opt_choice(c, t, S, "force_from", froms, 2, 0, &from) != 0) return -1;
        s->sensor_force_from_pressures = from == 1;
    }
    if (opt_number(c, t, S, "pressure_quantum_Pa", 0.0, &s->sensor_pressure_quantum_Pa, NULL) != 0) return -1;
    if (s->sensor_pressure_quantum_Pa < 0.0)
        return scn_fail(c, S, "pressure_quantum_Pa", "must be >= 0, got %g", s->sensor_pressure_quantum_Pa);
    if (opt_number(c, t, S, "pressure_noise_Pa", 0.0, &s->sensor_pressure_noise_Pa, NULL) != 0) return -1;
    if (s->sensor_pressure_noise_Pa < 0.0)
        return scn_fail(c, S, "pressure_noise_Pa", "must be >= 0, got %g", s->sensor_pressure_noise_Pa);
    if (s->sensor_force_from_pressures && (s->sensor_quantum[2] > 0.0 || s->sensor_noise[2] > 0.0))
        return scn_fail(c, S, "force_from", "\"pressures\" measures x3 through the pressure transducers: "
                                            "set pressure_quantum_Pa / pressure_noise_Pa, not force_quantum_N / force_noise_N");
    if (!s->sensor_force_from_pressures && (s->sensor_pressure_quantum_Pa > 0.0 || s->sensor_pressure_noise_Pa > 0.0))
        return scn_fail(c, S, "force_from", "pressure_quantum_Pa / pressure_noise_Pa need force_from = \"pressures\"");
    {
        /* velocity: measured (the sensor's x2), or estimated by the node from position */
        static const char *const vels[] = {"measured", "estimated"};
        size_t vel = 0;
        if (opt_choice(c, t, S, "velocity", vels, 2, 0, &vel) != 0) return -1;
        s->velocity_estimated = vel == 1;
    }
    if (opt_number(c, t, S, "velocity_bandwidth_rad_s", 300.0, &s->velocity_bandwidth_rad_s, NULL) != 0) return -1;
    if (!(s->velocity_bandwidth_rad_s >= 1.0 && s->velocity_bandwidth_rad_s <= 100000.0) ||
        s->velocity_bandwidth_rad_s != floor(s->velocity_bandwidth_rad_s))
        return scn_fail(c, S, "velocity_bandwidth_rad_s", "must be an integer 1..100000, got %g", s->velocity_bandwidth_rad_s);
    if (opt_number(c, t, S, "velocity_zeta", 1.0, &s->velocity_zeta, NULL) != 0) return -1;
    if (!(s->velocity_zeta >= 0.1 && s->velocity_zeta <= 4.0))
        return scn_fail(c, S, "velocity_zeta", "must be in [0.1, 4], got %g", s->velocity_zeta);
    /* the discrete estimator's stability region, as the core checks it (mehas_vel_est_configure) */
    if (s->velocity_estimated && (2.0 * s->velocity_zeta * s->velocity_bandwidth_rad_s / s->rate_hz > 0.5 ||
                                  s->velocity_bandwidth_rad_s / s->rate_hz > 0.5))
        return scn_fail(c, S, "velocity_bandwidth_rad_s",
                        "%g rad/s is too fast for control.rate_hz = %g: need 2 zeta w T <= 0.5 and w T <= 0.5 (w <= %g rad/s here)",
                        s->velocity_bandwidth_rad_s, s->rate_hz,
                        floor(0.5 * s->rate_hz / (s->velocity_zeta > 0.5 ? 2.0 * s->velocity_zeta : 1.0)));
    return 0;
}

/* [bus] (optional; SIL): kind, bitrates, per-link delay, jitter, loss, Gilbert-Elliott bursts. */
static const char *const k_bus[] = {"kind", "bitrate_bps", "data_bitrate_bps", "delay_s", "jitter_s", "loss",
                                    "burst_enter", "burst_exit", "burst_loss", "seed", NULL};

static int bus_probability(scn_ctx_t *c, const tl_value_t *t, const char *key, double def, double *out)
{
    if (opt_number(c, t, "bus", key, def, out, NULL) != 0) return -1;
    if (!(*out >= 0.0 && *out <= 1.0)) return scn_fail(c, "bus", key, "a probability: must be in [0, 1], got %g", *out);
    return 0;
}

static int load_bus(scn_ctx_t *c, const tl_value_t *t, scenario_t *s)
{
    static const char *const B = "bus";
    static const char *const kinds[] = {"ideal", "classic", "fd"};
    const size_t n = s->n_nodes;
    const tl_value_t *v;
    size_t kind = 0, i, j;
    double seed;
    scn_bus_t *b = &s->bus;
    memset(b, 0, sizeof *b);
    b->kind = SCN_BUS_ABSENT;
    b->bitrate_bps = 1e6;
    b->data_bitrate_bps = 5e6;
    b->burst_loss = 1.0;
    b->seed = 1u;
    if (t == NULL) return 0;
    if (check_keys(c, t, B, k_bus) != 0) return -1;
    if (opt_choice(c, t, B, "kind", kinds, 3, 0, &kind) != 0) return -1;
    b->kind = kind == 0 ? SCN_BUS_IDEAL : kind == 1 ? SCN_BUS_CLASSIC : SCN_BUS_FD;
    if (b->kind == SCN_BUS_IDEAL && tl_get(t, "bitrate_bps") != NULL)
        return scn_fail(c, B, "bitrate_bps", "kind \"ideal\" (the default) has no bitrate: set kind = \"classic\" or \"fd\"");
    if (b->kind != SCN_BUS_FD && tl_get(t, "data_bitrate_bps") != NULL)
        return scn_fail(c, B, "data_bitrate_bps", "only with kind = \"fd\"");
    if (opt_number(c, t, B, "bitrate_bps", 1e6, &b->bitrate_bps, NULL) != 0) return -1;
    if (!(b->bitrate_bps >= 1e4 && b->bitrate_bps <= 1e6))
        return scn_fail(c, B, "bitrate_bps", "must be in [1e4, 1e6] bit/s (ISO 11898 nominal rates), got %g", b->bitrate_bps);
    if (opt_number(c, t, B, "data_bitrate_bps", 5e6, &b->data_bitrate_bps, NULL) != 0) return -1;
    if (!(b->data_bitrate_bps >= b->bitrate_bps && b->data_bitrate_bps <= 1e7))
        return scn_fail(c, B, "data_bitrate_bps", "must be in [bitrate_bps = %g, 1e7] bit/s, got %g", b->bitrate_bps,
                        b->data_bitrate_bps);
    v = tl_get(t, "delay_s");
    if (v != NULL && v->type == TL_ARRAY) {
        /* per link: an N x N matrix, row i = what node i receives, [i][j] the link j -> i */
        if (v->n_items != n)
            return scn_fail(c, B, "delay_s", "wrong number of rows: expected %zu (one per node), got %zu", n, v->n_items);
        for (i = 0; i < n; i++) {
            if (read_row(c, B, "delay_s", "delay_s", &v->items[i], i, n, "one per node", b->delay_s[i]) != 0) return -1;
            for (j = 0; j < n; j++) {
                if (!(b->delay_s[i][j] >= 0.0 && b->delay_s[i][j] <= 10.0))
                    return scn_fail(c, B, "delay_s", "delay_s[%zu][%zu]: must be in [0, 10] s, got %g", i, j, b->delay_s[i][j]);
                if (i == j && b->delay_s[i][j] != 0.0)
                    return scn_fail(c, B, "delay_s", "delay_s[%zu][%zu]: the diagonal (a node to itself) must be 0, got %g", i, j,
                                    b->delay_s[i][j]);
            }
        }
    } else if (v != NULL) {
        double d;
        if (read_number(c, B, "delay_s", "", v, &d) != 0) return -1;
        if (!(d >= 0.0 && d <= 10.0)) return scn_fail(c, B, "delay_s", "must be in [0, 10] s, got %g", d);
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) b->delay_s[i][j] = i == j ? 0.0 : d;
    }
    if (opt_number(c, t, B, "jitter_s", 0.0, &b->jitter_s, NULL) != 0) return -1;
    if (!(b->jitter_s >= 0.0 && b->jitter_s <= 10.0)) return scn_fail(c, B, "jitter_s", "must be in [0, 10] s, got %g", b->jitter_s);
    if (bus_probability(c, t, "loss", 0.0, &b->loss) != 0) return -1;
    if (bus_probability(c, t, "burst_enter", 0.0, &b->burst_enter) != 0) return -1;
    if (bus_probability(c, t, "burst_exit", 1.0, &b->burst_exit) != 0) return -1;
    if (bus_probability(c, t, "burst_loss", 1.0, &b->burst_loss) != 0) return -1;
    if (b->burst_enter > 0.0 && !(b->burst_exit > 0.0))
        return scn_fail(c, B, "burst_exit", "must be > 0 when burst_enter > 0 (a burst would never end)");
    if (b->burst_enter == 0.0 && (tl_get(t, "burst_exit") != NULL || tl_get(t, "burst_loss") != NULL))
        return scn_fail(c, B, tl_get(t, "burst_exit") != NULL ? "burst_exit" : "burst_loss",
                        "needs burst_enter > 0 (the Gilbert-Elliott bad state is never entered)");
    if (opt_number(c, t, B, "seed", 1.0, &seed, NULL) != 0) return -1;
    if (seed < 0.0 || seed > 4294967295.0 || seed != floor(seed))
        return scn_fail(c, B, "seed", "must be an integer 0..4294967295, got %g", seed);
    b->seed = (unsigned long)seed;
    return 0;
}

static int scenario_from_text(scn_ctx_t *c, const char *text, size_t len, scenario_t *out)
{
    char terr[256];
    tl_value_t *root;
    const tl_value_t *sec[8];
    const char *const *sec_keys[8] = {k_plant, k_load, k_topology, k_control, k_initial, k_run, k_sensors, k_safety};
    size_t i;
    int rc = -1;

    memset(out, 0, sizeof *out);
    root = tl_parse(text, len, terr, sizeof terr);
    if (root == NULL) {
        if (c->err != NULL && c->err_len > 0) (void)snprintf(c->err, c->err_len, "%s: %s", c->name, terr);
        return -1;
    }
    /* structure first: unknown tables / keys */
    for (i = 0; i < root->n_kvs; i++) {
        const tl_kv_t *kv = root->kvs[i];
        size_t a;
        int known = 0;
        for (a = 0; k_root[a] != NULL; a++)
            if (strcmp(kv->key, k_root[a]) == 0) known = 1;
        if (!known) {
            char shown[72];
            tl_quote(kv->key, shown, sizeof shown);
            (void)scn_fail(c, shown, NULL, kv->val.type == TL_TABLE ? "unknown table" : "unknown key");
            goto done;
        }
        if (kv->val.type != TL_TABLE) {
            (void)scn_fail(c, kv->key, NULL, "expected a table, got %s", tl_type_name(kv->val.type));
            goto done;
        }
    }
    for (i = 0; i < 8; i++) {
        sec[i] = tl_get(root, k_root[i]);
        if (check_keys(c, sec[i], k_root[i], sec_keys[i]) != 0) goto done;
    }
    if (load_plant(c, sec[0], out) != 0) goto done;
    if (load_topology(c, sec[2], out) != 0) goto done;
    if (load_load(c, sec[1], out) != 0) goto done;
    if (load_control(c, sec[3], out) != 0) goto done;
    if (load_initial(c, sec[4], out) != 0) goto done;
    if (load_run(c, sec[5], out) != 0) goto done;
    if (load_sensors(c, sec[6], out) != 0) goto done;
    if (load_safety(c, sec[7], out) != 0) goto done;
    if (load_bus(c, tl_get(root, "bus"), out) != 0) goto done;
    rc = 0;
done:
    tl_free(root);
    if (rc != 0) memset(out, 0, sizeof *out);
    return rc;
}

int scenario_parse(const char *name, const char *text, scenario_t *out, char *err, size_t err_len)
{
    scn_ctx_t c;
    c.name = name != NULL ? name : "<scenario>";
    c.err = err;
    c.err_len = err_len;
    if (err != NULL && err_len > 0) err[0] = '\0';
    if (out == NULL) {
        if (err != NULL && err_len > 0) (void)snprintf(err, err_len, "%s: no output structure", c.name);
        return -1;
    }
    if (text == NULL) {
        memset(out, 0, sizeof *out);
        if (err != NULL && err_len > 0) (void)snprintf(err, err_len, "%s: no input text", c.name);
        return -1;
    }
    return scenario_from_text(&c, text, strlen(text), out);
}

int scenario_load(const char *path, scenario_t *out, char *err, size_t err_len)
{
    scn_ctx_t c;
    FILE *f;
    char *buf;
    size_t len = 0;
    int rc;
    c.name = path != NULL ? path : "<scenario>";
    c.err = err;
    c.err_len = err_len;
    if (err != NULL && err_len > 0) err[0] = '\0';
    if (out == NULL || path == NULL) {
        if (err != NULL && err_len > 0) (void)snprintf(err, err_len, "%s: no path or output structure", c.name);
        return -1;
    }
    memset(out, 0, sizeof *out);
    f = fopen(path, "rb");
    if (f == NULL) {
        if (err != NULL && err_len > 0) (void)snprintf(err, err_len, "%s: cannot open: %s", path, strerror(errno));
        return -1;
    }
    buf = (char *)malloc((size_t)TL_MAX_INPUT + 1u);
    if (buf == NULL) {
        fclose(f);
        if (err != NULL && err_len > 0) (void)snprintf(err, err_len, "%s: out of memory", path);
        return -1;
    }
    len = fread(buf, 1, (size_t)TL_MAX_INPUT + 1u, f);
    if (ferror(f)) {
        int read_errno = errno; /* EISDIR for a directory: say so, not just "read error" */
        fclose(f);
        free(buf);
        if (err != NULL && err_len > 0)
            (void)snprintf(err, err_len, "%s: cannot read: %s", path, strerror(read_errno));
        return -1;
    }
    fclose(f);
    if (len > TL_MAX_INPUT) {
        free(buf);
        if (err != NULL && err_len > 0)
            (void)snprintf(err, err_len, "%s: file larger than %u bytes", path, (unsigned)TL_MAX_INPUT);
        return -1;
    }
    rc = scenario_from_text(&c, buf, len, out);
    free(buf);
    return rc;
}
