/* test_scenario.c - scenario loader (config/scenario.c) and TOML subset parser (config/toml_lite.c). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mtest.h"
#include "scenario.h"
#include "toml_lite.h"

#ifndef SCENARIO_DIR
#define SCENARIO_DIR "scenarios"
#endif

/* The paper's case, exactly as in the scenario reference (note the UTF-8 comments). */
static const char *const PAPER =
    "[plant]\n"
    "theta = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]   # \xce\xb8" "1..\xce\xb8" "6, SI\n"
    "supply_pressure_Pa = 4.0e6\n"
    "return_pressure_Pa = 2.0e5\n"
    "piston_area_m2 = 4.91e-4\n"
    "[load]\n"
    "kind = \"sine\"                    # \"none\" | \"sine\" | \"constant\"\n"
    "amplitude_N = [0.5, 0.3]         # per node\n"
    "omega_rad_s = 1.5707963\n"
    "[topology]\n"
    "adjacency = [[0, 1], [1, 0]]     # a_ij, symmetric, zero diagonal\n"
    "[control]\n"
    "rate_hz = 10000                  # inner loop\n"
    "consensus_rate_hz = 1000         # optional: neighbour exchange; default = rate_hz\n"
    "Kp = [-600.0, -250.0, -29.0]\n"
    "P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]\n"
    "c = 0.5                          # optional: default 1/\xce\xbb" "2(L)\n"
    "observer = \"paper\"               # \"paper\" | \"local\" | \"none\"\n"
    "Qd = [10.0, 10.0]\n"
    "Md = [4.0, 4.0]\n"
    "linearization = \"predictive\"     # \"predictive\" | \"naive\"\n"
    "[initial]\n"
    "x = [[0.03, 0.01, 100.0], [-0.02, -0.01, -100.0]]   # per node: m, m/s, N\n"
    "[run]\n"
    "duration_s = 10.0\n";

/* Required keys only. */
static const char *const MINIMAL =
    "[plant]\n"
    "theta = [500, 50, 0.5, 5.63e5, 348, 1130]\n"
    "supply_pressure_Pa = 4e6\n"
    "return_pressure_Pa = 2e5\n"
    "piston_area_m2 = 4.91e-4\n"
    "[topology]\n"
    "adjacency = [[0, 1], [1, 0]]\n"
    "[control]\n"
    "rate_hz = 5000\n"
    "poles = [-15, -20, -8]\n"
    "P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]\n"
    "[initial]\n"
    "x = [[0, 0, 0], [0.01, 0, 0]]\n"
    "[run]\n"
    "duration_s = 1\n";

static scenario_t g_scn; /* large: keep off the stack */
static char g_text[2][65536];
static int g_text_i;

/* Copies base into a scratch buffer with the first occurrence of `from` replaced by `to`. Two
 * buffers alternate, so replace(replace(...), ...) is fine. */
static const char *replace(const char *base, const char *from, const char *to)
{
    const char *hit = strstr(base, from);
    char *out;
    size_t pre, lf = strlen(from), lt = strlen(to), lb = strlen(base);
    if (hit == NULL || lb - lf + lt + 1 > sizeof g_text[0]) {
        fprintf(stderr, "replace: '%s' not found or too long\n", from);
        abort();
    }
    g_text_i ^= 1;
    out = g_text[g_text_i];
    pre = (size_t)(hit - base);
    memcpy(out, base, pre);
    memcpy(out + pre, to, lt);
    memcpy(out + pre + lt, hit + lf, lb - pre - lf + 1);
    return out;
}

/* Parse must fail; the one-line message must start with "t.toml: " and contain want1 (and want2). */
#define EXPECT_FAIL(text, want1, want2) expect_fail_((text), (want1), (want2), __LINE__)
static void expect_fail_(const char *text, const char *want1, const char *want2, int line)
{
    char err[512];
    int rc;
    err[0] = '\0';
    rc = scenario_parse("t.toml", text, &g_scn, err, sizeof err);
    CHECK_MSG(rc == -1, "line %d: expected failure, got rc %d", line, rc);
    CHECK_MSG(strncmp(err, "t.toml: ", 8) == 0, "line %d: message '%s' lacks the name prefix", line, err);
    CHECK_MSG(strchr(err, '\n') == NULL, "line %d: message '%s' has a newline", line, err);
    CHECK_MSG(strstr(err, want1) != NULL, "line %d: message '%s' lacks '%s'", line, err, want1);
    if (want2 != NULL) CHECK_MSG(strstr(err, want2) != NULL, "line %d: message '%s' lacks '%s'", line, err, want2);
    CHECK_MSG(g_scn.n_nodes == 0, "line %d: output not cleared on error", line);
}

#define EXPECT_OK(text) expect_ok_((text), __LINE__)
static int expect_ok_(const char *text, int line)
{
    char err[512];
    int rc;
    err[0] = '\0';
    rc = scenario_parse("t.toml", text, &g_scn, err, sizeof err);
    CHECK_MSG(rc == 0, "line %d: expected success, got '%s'", line, err);
    return rc;
}

static void check_paper_values(const scenario_t *s)
{
    size_t i, j;
    static const double theta[6] = {500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0};
    static const double P[3][3] = {{0.14, -0.33, -0.14}, {-0.33, 1.03, -1.47}, {-0.14, -1.47, 15.89}};
    CHECK(s->n_nodes == 2);
    for (i = 0; i < 6; i++) CHECK(s->plant.theta[i] == theta[i]);
    CHECK(s->plant.supply_pressure_Pa == 4.0e6);
    CHECK(s->plant.return_pressure_Pa == 2.0e5);
    CHECK(s->plant.piston_area_m2 == 4.91e-4);
    CHECK(s->plant.valve_limit_V == 10.0);
    CHECK(s->plant.has_end_stops == 0);
    CHECK(s->plant_substeps == 4u);
    CHECK(s->load.kind == EHA_LOAD_SINE);
    CHECK(s->load.amplitude_N[0] == 0.5);
    CHECK(s->load.amplitude_N[1] == 0.3);
    CHECK(s->load.omega_rad_s == 1.5707963);
    CHECK(s->adjacency[0][0] == 0.0 && s->adjacency[0][1] == 1.0);
    CHECK(s->adjacency[1][0] == 1.0 && s->adjacency[1][1] == 0.0);
    CHECK_NEAR(s->lambda2, 2.0, 1e-12);
    CHECK(s->rate_hz == 10000.0);
    CHECK(s->consensus_rate_hz == 1000.0);
    CHECK(s->consensus_divider == 10u);
    CHECK(s->Kp_from_poles == 0);
    CHECK(s->Kp[0] == -600.0 && s->Kp[1] == -250.0 && s->Kp[2] == -29.0);
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) CHECK(s->P[i][j] == P[i][j]);
    CHECK_NEAR(s->Kv[0], -6.14700855, 1e-6);
    CHECK_NEAR(s->Kv[1], -2.46153846, 1e-6);
    CHECK_NEAR(s->Kv[2], -0.34481074, 1e-6);
    CHECK(s->c == 0.5);
    CHECK(s->c_given == 1);
    CHECK(s->observer == SCN_OBSERVER_PAPER);
    CHECK(s->Qd[0] == 10.0 && s->Qd[1] == 10.0);
    CHECK(s->Md[0] == 4.0 && s->Md[1] == 4.0);
    CHECK(s->local_observer_gain_per_s == 50.0);
    CHECK(s->linearization == SCN_LIN_PREDICTIVE);
    CHECK(s->valve_limit_V == 10.0);
    CHECK(s->sqrt_margin_Pa == 1e4);
    CHECK(s->neighbour_delay_periods == 1u);
    CHECK(s->neighbour_timeout_s == 0.05);
    CHECK(s->delta == 0.1);
    CHECK(s->k == 1.0);
    CHECK(s->x0[0][0] == 0.03 && s->x0[0][1] == 0.01 && s->x0[0][2] == 100.0);
    CHECK(s->x0[1][0] == -0.02 && s->x0[1][1] == -0.01 && s->x0[1][2] == -100.0);
    CHECK(s->duration_s == 10.0);
}

static void test_paper(void)
{
    char err[512];
    static scenario_t from_file;
    if (EXPECT_OK(PAPER) == 0) check_paper_values(&g_scn);
    /* the shipped copy loads to the same values */
    err[0] = '\0';
    CHECK_MSG(scenario_load(SCENARIO_DIR "/paper_sec4.toml", &from_file, err, sizeof err) == 0, "%s", err);
    check_paper_values(&from_file);
}

static void test_ring4_file(void)
{
    char err[512];
    static scenario_t s;
    size_t i;
    err[0] = '\0';
    CHECK_MSG(scenario_load(SCENARIO_DIR "/ring4_weighted.toml", &s, err, sizeof err) == 0, "%s", err);
    CHECK(s.n_nodes == 4);
    CHECK(s.Kp_from_poles == 1);
    CHECK_NEAR(s.Kp[0], -600.0, 1e-9);
    CHECK_NEAR(s.Kp[1], -250.0, 1e-9);
    CHECK_NEAR(s.Kp[2], -29.0, 1e-9);
    CHECK(s.load.kind == EHA_LOAD_NONE);
    CHECK(s.observer == SCN_OBSERVER_LOCAL);
    CHECK(s.consensus_divider == 10u);
    CHECK_NEAR(s.lambda2, 1.81361212414439, 1e-10); /* numpy eigvalsh */
    CHECK(s.c_given == 0);
    CHECK_NEAR(s.c, 1.0 / 1.81361212414439, 1e-10);
    CHECK(s.duration_s == 3.0);
    CHECK(s.x0[0][0] == 0.03 && s.x0[3][0] == -0.03);
    for (i = 0; i < 4; i++) {
        CHECK(s.Qd[i] == 10.0);
        CHECK(s.Md[i] == 4.0);
    }
}

static void test_safety(void)
{
    char err[512];
    CHECK(scenario_parse("m", MINIMAL, &g_scn, err, sizeof err) == 0 && g_scn.on_neighbour_loss == SCN_NBR_LOSS_FAULT);
    CHECK_MSG(scenario_parse("m", replace(MINIMAL, "[run]\n", "[safety]\non_neighbour_loss = \"continue\"\n[run]\n"),
                             &g_scn, err, sizeof err) == 0, "%s", err);
    CHECK(g_scn.on_neighbour_loss == SCN_NBR_LOSS_CONTINUE);
    CHECK_MSG(scenario_parse("m", replace(MINIMAL, "[control]\n", "[control]\nneighbour_timeout_s = 0.0004\n"), &g_scn,
                             err, sizeof err) == 0, "%s", err); /* exactly two exchange periods */
}

static void test_defaults(void)
{
    if (EXPECT_OK(MINIMAL) != 0) return;
    CHECK(g_scn.n_nodes == 2);
    CHECK(g_scn.load.kind == EHA_LOAD_NONE);
    CHECK(g_scn.plant.valve_limit_V == 10.0);
    CHECK(g_scn.plant.has_end_stops == 0);
    CHECK(g_scn.plant_substeps == 4u);
    CHECK(g_scn.consensus_rate_hz == 5000.0);
    CHECK(g_scn.consensus_divider == 1u);
    CHECK(g_scn.c_given == 0);
    CHECK_NEAR(g_scn.c, 0.5, 1e-12);
    CHECK(g_scn.observer == SCN_OBSERVER_LOCAL);
    CHECK(g_scn.Qd[0] == 10.0 && g_scn.Qd[1] == 10.0);
    CHECK(g_scn.Md[0] == 4.0 && g_scn.Md[1] == 4.0);
    CHECK(g_scn.local_observer_gain_per_s == 50.0);
    CHECK(g_scn.linearization == SCN_LIN_PREDICTIVE);
    CHECK(g_scn.valve_limit_V == 10.0);
    CHECK(g_scn.sqrt_margin_Pa == 1e4);
    CHECK(g_scn.neighbour_delay_periods == 1u);
    CHECK(g_scn.neighbour_timeout_s == 0.05);
    CHECK(g_scn.delta == 0.1);
    CHECK(g_scn.k == 1.0);

    /* optional keys given */
    if (EXPECT_OK(replace(MINIMAL, "[plant]\n",
                          "[plant]\nvalve_limit_V = 5\nend_stops_m = [-0.04, 0.04]\nsubsteps = 8.0\n")) == 0) {
        CHECK(g_scn.plant.valve_limit_V == 5.0);
        CHECK(g_scn.valve_limit_V == 5.0); /* control clamp defaults to the plant's */
        CHECK(g_scn.plant.has_end_stops == 1);
        CHECK(g_scn.plant.stroke_min_m == -0.04 && g_scn.plant.stroke_max_m == 0.04);
        CHECK(g_scn.plant_substeps == 8u);
    }
    if (EXPECT_OK(replace(MINIMAL, "[control]\n",
                          "[control]\nobserver = \"none\"\nlinearization = \"naive\"\nvalve_limit_V = 9\n"
                          "sqrt_margin_Pa = 5e4\nneighbour_delay_periods = 3\nneighbour_timeout_s = 0.1\n"
                          "delta = 0.01\nk = 2\nlocal_observer_gain_per_s = 80\nQd = [1, 2]\nMd = [3, 0]\n"
                          "consensus_rate_hz = 2500\n")) == 0) {
        CHECK(g_scn.observer == SCN_OBSERVER_NONE);
        CHECK(g_scn.linearization == SCN_LIN_NAIVE);
        CHECK(g_scn.valve_limit_V == 9.0);
        CHECK(g_scn.sqrt_margin_Pa == 5e4);
        CHECK(g_scn.neighbour_delay_periods == 3u);
        CHECK(g_scn.neighbour_timeout_s == 0.1);
        CHECK(g_scn.delta == 0.01 && g_scn.k == 2.0);
        CHECK(g_scn.local_observer_gain_per_s == 80.0);
        CHECK(g_scn.Qd[1] == 2.0 && g_scn.Md[1] == 0.0);
        CHECK(g_scn.consensus_divider == 2u);
    }
    if (EXPECT_OK(replace(MINIMAL, "[run]\n",
                          "[load]\nkind = \"constant\"\namplitude_N = [1, -2]\n[run]\n")) == 0) {
        CHECK(g_scn.load.kind == EHA_LOAD_CONSTANT);
        CHECK(g_scn.load.amplitude_N[1] == -2.0);
    }
    /* P symmetric within the 1e-9 relative tolerance is accepted (and symmetrised) */
    if (EXPECT_OK(replace(MINIMAL, "[-0.33, 1.03, -1.47]", "[-0.330000000001, 1.03, -1.47]")) == 0)
        CHECK(g_scn.P[0][1] == g_scn.P[1][0]);
    /* rate ratio integral within 1e-9: 3000 / (3000 / 7) */
    EXPECT_OK(replace(MINIMAL, "rate_hz = 5000\n", "rate_hz = 3000\nconsensus_rate_hz = 428.571428571428571\n"));
    if (g_scn.n_nodes) CHECK(g_scn.consensus_divider == 7u);
    /* tables and keys in any order, CRLF line ends, a quoted key */
    EXPECT_OK("[run]\r\n\"duration_s\" = 2\r\n[initial]\nx = [[0,0,0],[0,0,0],]\n[control]\nrate_hz = 1e3\n"
              "poles = [-1, -2, -3]\nP = [[1,0,0],[0,1,0],[0,0,1]]\n[topology]\nadjacency = [\n  [0, 1], # a\n"
              "  [1, 0],\n]\n[plant]\ntheta = [1,1,1,1,1,1]\nsupply_pressure_Pa = 1e6\nreturn_pressure_Pa = 0\n"
              "piston_area_m2 = 1\n");
}

static void test_poles(void)
{
    /* The paper's five sets: Kp1..Kp3 (Section 4, poles given) and Kpa, Kpb, Kpc (Section 5,
     * poles not printed; these real poles reproduce the printed gains exactly). */
    static const double poles[6][3] = {{-10, -15, -4}, {-15, -20, -8}, {-35, -15, -10},
                                       {-5, -15, -16}, {-10, -20, -22}, {-10, -15, -40}};
    static const double kp[6][3] = {{-600, -250, -29}, {-2400, -580, -43}, {-5250, -1025, -60},
                                    {-1200, -395, -36}, {-4400, -860, -52}, {-6000, -1150, -65}};
    size_t t, i;
    char line[128];
    for (t = 0; t < 6; t++) {
        (void)snprintf(line, sizeof line, "poles = [%g, %g, %g]\n", poles[t][0], poles[t][1], poles[t][2]);
        if (EXPECT_OK(replace(MINIMAL, "poles = [-15, -20, -8]\n", line)) != 0) continue;
        CHECK(g_scn.Kp_from_poles == 1);
        for (i = 0; i < 3; i++) {
            CHECK_NEAR(g_scn.Kp[i], kp[t][i], 1e-9);
            CHECK(g_scn.poles[i] == poles[t][i]);
        }
    }
}

static void test_lambda2(void)
{
    /* weighted 3-node path a - b: lambda2 = a + b - sqrt(a^2 + b^2 - a b) */
    const double a = 2.0, b = 0.5;
    const char *text = replace(replace(MINIMAL, "adjacency = [[0, 1], [1, 0]]",
                                       "adjacency = [[0, 2, 0], [2, 0, 0.5], [0, 0.5, 0]]"),
                               "x = [[0, 0, 0], [0.01, 0, 0]]", "x = [[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]]");
    static char big[65536];
    size_t n = SCN_MAX_NODES, i, j, used = 0;
    if (EXPECT_OK(text) == 0) {
        CHECK(g_scn.n_nodes == 3);
        CHECK_NEAR(g_scn.lambda2, a + b - sqrt(a * a + b * b - a * b), 1e-12);
        CHECK_NEAR(g_scn.c, 1.0 / (a + b - sqrt(a * a + b * b - a * b)), 1e-12);
    }
    /* complete graph K4: lambda2 = 4 */
    text = replace(replace(MINIMAL, "adjacency = [[0, 1], [1, 0]]",
                           "adjacency = [[0,1,1,1],[1,0,1,1],[1,1,0,1],[1,1,1,0]]"),
                   "x = [[0, 0, 0], [0.01, 0, 0]]", "x = [[0,0,0],[0,0,0],[0,0,0],[0,0,0]]");
    if (EXPECT_OK(text) == 0) CHECK_NEAR(g_scn.lambda2, 4.0, 1e-12);
    /* cycle of SCN_MAX_NODES nodes: lambda2 = 2 - 2 cos(2 pi / n) */
    used += (size_t)snprintf(big + used, sizeof big - used,
                             "[plant]\ntheta = [500, 50, 0.5, 5.63e5, 348, 1130]\nsupply_pressure_Pa = 4e6\n"
                             "return_pressure_Pa = 2e5\npiston_area_m2 = 4.91e-4\n[topology]\nadjacency = [\n");
    for (i = 0; i < n; i++) {
        used += (size_t)snprintf(big + used, sizeof big - used, "[");
        for (j = 0; j < n; j++)
            used += (size_t)snprintf(big + used, sizeof big - used, "%s%d", j ? "," : "",
                                     (j == (i + 1) % n || i == (j + 1) % n) ? 1 : 0);
        used += (size_t)snprintf(big + used, sizeof big - used, "],\n");
    }
    used += (size_t)snprintf(big + used, sizeof big - used,
                             "]\n[control]\nrate_hz = 1000\nKp = [-600, -250, -29]\n"
                             "P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]\n"
                             "[initial]\nx = [\n");
    for (i = 0; i < n; i++) used += (size_t)snprintf(big + used, sizeof big - used, "[0, 0, 0],\n");
    (void)snprintf(big + used, sizeof big - used, "]\n[run]\nduration_s = 1\n");
    if (EXPECT_OK(big) == 0) {
        CHECK(g_scn.n_nodes == SCN_MAX_NODES);
        CHECK_NEAR(g_scn.lambda2, 2.0 - 2.0 * cos(2.0 * 3.14159265358979323846 / (double)n), 1e-12);
    }
}

static void test_too_many_nodes(void)
{
    static char big[65536];
    size_t n = SCN_MAX_NODES + 1, i, j, used = 0;
    used += (size_t)snprintf(big + used, sizeof big - used,
                             "[plant]\ntheta = [500, 50, 0.5, 5.63e5, 348, 1130]\nsupply_pressure_Pa = 4e6\n"
                             "return_pressure_Pa = 2e5\npiston_area_m2 = 4.91e-4\n[topology]\nadjacency = [\n");
    for (i = 0; i < n; i++) {
        used += (size_t)snprintf(big + used, sizeof big - used, "[");
        for (j = 0; j < n; j++) used += (size_t)snprintf(big + used, sizeof big - used, "%s%d", j ? "," : "", i != j);
        used += (size_t)snprintf(big + used, sizeof big - used, "],\n");
    }
    (void)snprintf(big + used, sizeof big - used, "]\n");
    EXPECT_FAIL(big, "topology.adjacency", "too many nodes");
}

static void test_errors(void)
{
    /* unknown tables and keys */
    EXPECT_FAIL(replace(PAPER, "[control]\n", "[control]\nKpp = [1, 2, 3]\n"), "control.Kpp: unknown key", NULL);
    EXPECT_FAIL(replace(PAPER, "[control]\n", "[control]\n\"odd\\nkey\" = 1\n"), "control.odd\\x0Akey: unknown key",
                NULL);
    EXPECT_FAIL(replace(PAPER, "observer = \"paper\"", "observer = \"pa\\tper\""), "control.observer",
                "\"pa\\x09per\"");
    EXPECT_FAIL(replace(PAPER, "[plant]\n", "[plant]\nmass_kg = 2\n"), "plant.mass_kg: unknown key", NULL);
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[run]\nseed = 1\n"), "run.seed: unknown key", NULL);
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[runs]\n"), "runs: unknown table", NULL);
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[plant.extra]\nq = 1\n[run]\n"), "plant.extra: unknown key", NULL);
    EXPECT_FAIL(replace(PAPER, "[plant]\n", "version = 1\n[plant]\n"), "version: unknown key", NULL);
    EXPECT_FAIL(replace(replace(PAPER, "[run]\nduration_s = 10.0\n", ""), "[plant]\n", "run = 10\n[plant]\n"),
                "run: expected a table", NULL);

    /* missing required keys */
    EXPECT_FAIL(replace(PAPER, "piston_area_m2 = 4.91e-4\n", ""), "plant.piston_area_m2", "missing");
    EXPECT_FAIL(replace(PAPER, "theta = ", "#theta = "), "plant.theta", "missing");
    EXPECT_FAIL(replace(PAPER, "supply_pressure_Pa = 4.0e6\n", ""), "plant.supply_pressure_Pa", "missing");
    EXPECT_FAIL(replace(PAPER, "return_pressure_Pa = 2.0e5\n", ""), "plant.return_pressure_Pa", "missing");
    EXPECT_FAIL(replace(PAPER, "adjacency = ", "#adjacency = "), "topology.adjacency", "missing");
    EXPECT_FAIL(replace(PAPER, "rate_hz = 10000 ", "#rate_hz = 10000 "), "control.rate_hz", "missing");
    EXPECT_FAIL(replace(PAPER, "P = [[", "#P = [["), "control.P", "missing");
    EXPECT_FAIL(replace(PAPER, "x = [[", "#x = [["), "initial.x", "missing");
    EXPECT_FAIL(replace(PAPER, "[run]\nduration_s = 10.0\n", ""), "run.duration_s", "missing");
    EXPECT_FAIL(replace(PAPER, "omega_rad_s = 1.5707963\n", ""), "load.omega_rad_s", "missing");
    EXPECT_FAIL(replace(PAPER, "amplitude_N = [0.5, 0.3]", "#"), "load.amplitude_N", "missing");

    /* wrong types */
    EXPECT_FAIL(replace(PAPER, "rate_hz = 10000 ", "rate_hz = \"fast\" "), "control.rate_hz", "expected a number");
    EXPECT_FAIL(replace(PAPER, "rate_hz = 10000 ", "rate_hz = true "), "control.rate_hz", "boolean");
    EXPECT_FAIL(replace(PAPER, "observer = \"paper\"", "observer = 1"), "control.observer", "expected a string");
    EXPECT_FAIL(replace(PAPER, "theta = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]", "theta = 500.0"),
                "plant.theta", "expected an array");
    EXPECT_FAIL(replace(PAPER, "theta = [500.0,", "theta = [\"500\","), "plant.theta", "element [0]");
    EXPECT_FAIL(replace(PAPER, "P = [[0.14, -0.33, -0.14],", "P = [0.14,"), "control.P", "row 0");
    EXPECT_FAIL(replace(PAPER, "adjacency = [[0, 1], [1, 0]]", "adjacency = [[0, 1], 1]"), "topology.adjacency",
                "row 1");
    EXPECT_FAIL(replace(PAPER, "kind = \"sine\"", "kind = sine"), "t.toml: line 7", "invalid value");
    EXPECT_FAIL(replace(MINIMAL, "[plant]\n", "[plant]\nsubsteps = 3.5\n"), "plant.substeps", "integer");
    EXPECT_FAIL(replace(MINIMAL, "[plant]\n", "[plant]\nsubsteps = 0\n"), "plant.substeps", NULL);
    EXPECT_FAIL(replace(MINIMAL, "[plant]\n", "[plant]\nsubsteps = \"4\"\n"), "plant.substeps", "integer");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nneighbour_delay_periods = 1.5\n"),
                "control.neighbour_delay_periods", "integer");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nneighbour_delay_periods = 0\n"),
                "control.neighbour_delay_periods", NULL);

    /* wrong lengths */
    EXPECT_FAIL(replace(PAPER, "theta = [500.0, 50.0, 0.5,", "theta = [50.0, 0.5,"), "plant.theta", "wrong length");
    EXPECT_FAIL(replace(PAPER, "Kp = [-600.0, -250.0, -29.0]", "Kp = [-600.0, -250.0]"), "control.Kp", "wrong length");
    EXPECT_FAIL(replace(PAPER, ", [-0.14, -1.47, 15.89]]", "]"), "control.P", "3 rows");
    EXPECT_FAIL(replace(PAPER, "[-0.14, -1.47, 15.89]", "[-0.14, -1.47]"), "control.P", "row 2");
    EXPECT_FAIL(replace(PAPER, "[[0.03, 0.01, 100.0],", "[[0.03, 0.01],"), "initial.x", "row 0");
    EXPECT_FAIL(replace(MINIMAL, "[plant]\n", "[plant]\nend_stops_m = [0.1]\n"), "plant.end_stops_m", "wrong length");

    /* NaN / inf anywhere */
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = nan "), "control.c", "finite");
    EXPECT_FAIL(replace(PAPER, "348.0, 1130.0]", "348.0, inf]"), "plant.theta", "finite");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[0, +nan], [1, 0]]"), "topology.adjacency", "finite");
    EXPECT_FAIL(replace(PAPER, "[-0.02, -0.01, -100.0]", "[-0.02, -0.01, -inf]"), "initial.x", "finite");
    EXPECT_FAIL(replace(PAPER, "duration_s = 10.0", "duration_s = inf"), "run.duration_s", "finite");
    EXPECT_FAIL(replace(PAPER, "15.89]]", "nan]]"), "control.P", "finite");
    EXPECT_FAIL(replace(PAPER, "Kp = [-600.0,", "Kp = [-inf,"), "control.Kp", "finite");
    EXPECT_FAIL(replace(PAPER, "amplitude_N = [0.5, 0.3]", "amplitude_N = [nan, 0.3]"), "load.amplitude_N", "finite");
    EXPECT_FAIL(replace(PAPER, "omega_rad_s = 1.5707963", "omega_rad_s = -nan"), "load.omega_rad_s", "finite");
    EXPECT_FAIL(replace(PAPER, "Qd = [10.0, 10.0]", "Qd = [10.0, inf]"), "control.Qd", "finite");
    EXPECT_FAIL(replace(PAPER, "rate_hz = 10000 ", "rate_hz = inf "), "control.rate_hz", "finite");
    EXPECT_FAIL(replace(PAPER, "supply_pressure_Pa = 4.0e6", "supply_pressure_Pa = 1e999"), "t.toml: line 3",
                "out of range");

    /* adjacency: shape, diagonal, sign, symmetry, connectivity */
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[0, 1], [1, 0, 1]]"), "topology.adjacency", "not square");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[0, 1, 1], [1, 0, 1]]"), "topology.adjacency", "not square");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[0, 1], [0.5, 0]]"), "topology.adjacency: not symmetric",
                "a[0][1] = 1 but a[1][0] = 0.5");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[1, 1], [1, 0]]"), "topology.adjacency", "nonzero diagonal");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[0, -1], [-1, 0]]"), "topology.adjacency", "negative");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[0, 0], [0, 0]]"), "topology.adjacency", "disconnected");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 2], [0, 0, 2, 0]]"),
                "topology.adjacency", "disconnected");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[[0]]"), "topology.adjacency", "at least 2");
    EXPECT_FAIL(replace(PAPER, "[[0, 1], [1, 0]]", "[]"), "topology.adjacency", NULL);

    /* P */
    EXPECT_FAIL(replace(PAPER, "[-0.33, 1.03, -1.47]", "[-0.331, 1.03, -1.47]"), "control.P", "not symmetric");
    EXPECT_FAIL(replace(PAPER, "P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]",
                        "P = [[1, 2, 0], [2, 1, 0], [0, 0, 1]]"),
                "control.P", "not positive definite");
    EXPECT_FAIL(replace(PAPER, "P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]",
                        "P = [[1, 0, 0], [0, 0, 0], [0, 0, 1]]"),
                "control.P", "not positive definite");

    /* malformed TOML */
    EXPECT_FAIL(replace(PAPER, "rate_hz = 10000 ", "rate_hz = "), "t.toml: line 13:", NULL);
    EXPECT_FAIL(replace(PAPER, "Qd = [10.0, 10.0]", "Qd = [10.0, 10.0"), "t.toml: line ", "array");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = \"0.5 "), "t.toml: line 17:", "unterminated string");
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[run]\nduration_s = 1\n"), "t.toml: line 26:", "duplicate key");
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[plant]\n[run]\n"), "t.toml: line 24:", "duplicate table");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = {x = 1} "), "t.toml: line 17:", "inline table");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 0.5 0.6 "), "t.toml: line 17:", NULL);
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c 0.5 "), "t.toml: line 17:", "expected '='");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c.d = 0.5 "), "t.toml: line 17:", "dotted");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = [[[[[0.5]]]]] "), "t.toml: line 17:", "nested");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 05 "), "t.toml: line 17:", "leading zero");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = .5 "), "t.toml: line 17:", NULL);
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 1. "), "t.toml: line 17:", NULL);
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 1__0 "), "t.toml: line 17:", NULL);
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 1979-05-27 "), "t.toml: line 17:", "date");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 0x10 "), "t.toml: line 17:", NULL);
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 99999999999999999999 "), "t.toml: line 17:", "out of range");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = \"\\q\" "), "t.toml: line 17:", "escape");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = [1,,2] "), "t.toml: line 17:", NULL);
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = \"\"\"x\"\"\" "), "t.toml: line 17:", "multi-line");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 0.5\r "), "t.toml: line 17:", NULL);
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 0.5 # \x01 "), "t.toml: line 17:", "control character");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 0.5 # \xce "), "t.toml: line 17:", "UTF-8");
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[run\n"), "t.toml: line 24:", NULL);
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[[run]]\n"), "t.toml: line 24:", "arrays of tables");
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[a.b.c.d.e]\n[run]\n"), "t.toml: line 24:", NULL);
    EXPECT_FAIL(replace(PAPER, "[run]\n", "[control.c]\n[run]\n"), "t.toml: line 24:", "not a table");
    EXPECT_FAIL("[plant]\ntheta = [1,\n2,\n", "t.toml: line 4:", "unterminated array");

    /* kind names */
    EXPECT_FAIL(replace(PAPER, "observer = \"paper\"", "observer = \"global\""), "control.observer", "unknown value");
    EXPECT_FAIL(replace(PAPER, "linearization = \"predictive\"", "linearization = \"exact\""),
                "control.linearization", "\"predictive\", \"naive\"");
    EXPECT_FAIL(replace(PAPER, "kind = \"sine\"", "kind = \"square\""), "load.kind", "unknown value");
    EXPECT_FAIL(replace(PAPER, "kind = \"sine\"", "kind = \"Sine\""), "load.kind", NULL);

    /* rates */
    EXPECT_FAIL(replace(PAPER, "rate_hz = 10000 ", "rate_hz = 0 "), "control.rate_hz", "> 0");
    EXPECT_FAIL(replace(PAPER, "rate_hz = 10000 ", "rate_hz = -10000 "), "control.rate_hz", "> 0");
    EXPECT_FAIL(replace(PAPER, "consensus_rate_hz = 1000 ", "consensus_rate_hz = 3000 "), "control.consensus_rate_hz",
                "integer");
    EXPECT_FAIL(replace(PAPER, "consensus_rate_hz = 1000 ", "consensus_rate_hz = 20000 "),
                "control.consensus_rate_hz", "exceed");
    EXPECT_FAIL(replace(PAPER, "consensus_rate_hz = 1000 ", "consensus_rate_hz = 0 "), "control.consensus_rate_hz",
                "> 0");

    /* duration */
    EXPECT_FAIL(replace(PAPER, "duration_s = 10.0", "duration_s = 0"), "run.duration_s", "> 0");
    EXPECT_FAIL(replace(PAPER, "duration_s = 10.0", "duration_s = -1.0"), "run.duration_s", "> 0");

    /* initial x rows vs adjacency size */
    EXPECT_FAIL(replace(PAPER, "[-0.02, -0.01, -100.0]]", "[-0.02, -0.01, -100.0], [0, 0, 0]]"), "initial.x",
                "3 rows but topology.adjacency has 2 nodes");
    EXPECT_FAIL(replace(PAPER, ", [-0.02, -0.01, -100.0]]", "]"), "initial.x", "1 rows");

    /* per-node arrays */
    EXPECT_FAIL(replace(PAPER, "Qd = [10.0, 10.0]", "Qd = [10.0]"), "control.Qd", "one per node");
    EXPECT_FAIL(replace(PAPER, "Md = [4.0, 4.0]", "Md = [4.0, 4.0, 4.0]"), "control.Md", "one per node");
    EXPECT_FAIL(replace(PAPER, "amplitude_N = [0.5, 0.3]", "amplitude_N = [0.5]"), "load.amplitude_N", "one per node");
    EXPECT_FAIL(replace(PAPER, "Qd = [10.0, 10.0]", "Qd = [10.0, -1.0]"), "control.Qd", ">= 0");

    /* pressures and area */
    EXPECT_FAIL(replace(PAPER, "supply_pressure_Pa = 4.0e6", "supply_pressure_Pa = 2.0e5"),
                "plant.supply_pressure_Pa", "greater than");
    EXPECT_FAIL(replace(PAPER, "supply_pressure_Pa = 4.0e6", "supply_pressure_Pa = 1e5"), "plant.supply_pressure_Pa",
                NULL);
    EXPECT_FAIL(replace(PAPER, "return_pressure_Pa = 2.0e5", "return_pressure_Pa = -1"), "plant.return_pressure_Pa",
                NULL);
    EXPECT_FAIL(replace(PAPER, "piston_area_m2 = 4.91e-4", "piston_area_m2 = 0"), "plant.piston_area_m2", "> 0");
    EXPECT_FAIL(replace(PAPER, "piston_area_m2 = 4.91e-4", "piston_area_m2 = -4.91e-4"), "plant.piston_area_m2",
                "> 0");
    EXPECT_FAIL(replace(PAPER, "0.5, 5.63e5", "0.0, 5.63e5"), "plant.theta", "theta3");
    EXPECT_FAIL(replace(PAPER, "[500.0,", "[-500.0,"), "plant.theta", ">= 0");

    /* Kp Hurwitz */
    EXPECT_FAIL(replace(PAPER, "Kp = [-600.0, -250.0, -29.0]", "Kp = [-600.0, -250.0, 29.0]"), "control.Kp",
                "Hurwitz");
    EXPECT_FAIL(replace(PAPER, "Kp = [-600.0, -250.0, -29.0]", "Kp = [600.0, -250.0, -29.0]"), "control.Kp",
                "Hurwitz");
    EXPECT_FAIL(replace(PAPER, "Kp = [-600.0, -250.0, -29.0]", "Kp = [-600.0, -10.0, -29.0]"), "control.Kp",
                "Hurwitz");
    EXPECT_FAIL(replace(PAPER, "Kp = [-600.0, -250.0, -29.0]", "Kp = [0, -250.0, -29.0]"), "control.Kp", "Hurwitz");

    /* Kp / poles: exactly one */
    EXPECT_FAIL(replace(PAPER, "Kp = [-600.0, -250.0, -29.0]", "Kp = [-600.0, -250.0, -29.0]\npoles = [-10, -15, -4]"),
                "control.Kp", "control.poles");
    EXPECT_FAIL(replace(PAPER, "Kp = [-600.0, -250.0, -29.0]", ""), "control.Kp", "missing");
    EXPECT_FAIL(replace(MINIMAL, "poles = [-15, -20, -8]", "poles = [-15, 0, -8]"), "control.poles", "left half-plane");
    EXPECT_FAIL(replace(MINIMAL, "poles = [-15, -20, -8]", "poles = [1, -20, -8]"), "control.poles", "left half-plane");
    EXPECT_FAIL(replace(MINIMAL, "poles = [-15, -20, -8]", "poles = [-15, -20]"), "control.poles", "wrong length");

    /* other optional-key constraints */
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = 0 "), "control.c", "> 0");
    EXPECT_FAIL(replace(PAPER, "c = 0.5 ", "c = -0.5 "), "control.c", "> 0");
    EXPECT_FAIL(replace(PAPER, "omega_rad_s = 1.5707963", "omega_rad_s = 0"), "load.omega_rad_s", "> 0");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nsqrt_margin_Pa = 4e6\n"), "control.sqrt_margin_Pa", "<");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nsqrt_margin_Pa = 0\n"), "control.sqrt_margin_Pa", "> 0");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nlocal_observer_gain_per_s = 0\n"),
                "control.local_observer_gain_per_s", "> 0");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nneighbour_timeout_s = -1\n"), "control.neighbour_timeout_s",
                "> 0");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nvalve_limit_V = 0\n"), "control.valve_limit_V", "> 0");
    /* issue 8: a timeout shorter than two exchange periods (MINIMAL: 5 kHz, exchange every
     * period: 0.4 ms) is refused; exactly two are accepted (below) */
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nneighbour_timeout_s = 0.0003\n"),
                "control.neighbour_timeout_s", "two exchange periods");
    EXPECT_FAIL(replace(PAPER, "[control]\n", "[control]\nneighbour_timeout_s = 0.0019\n"),
                "control.neighbour_timeout_s", "2 / consensus_rate_hz = 0.002 s");
    EXPECT_FAIL(replace(MINIMAL, "[run]\n", "[safety]\non_neighbour_loss = \"ignore\"\n[run]\n"),
                "safety.on_neighbour_loss", "\"fault\", \"continue\"");
    EXPECT_FAIL(replace(MINIMAL, "[run]\n", "[safety]\nneighbour_loss = \"fault\"\n[run]\n"),
                "safety.neighbour_loss", "unknown key");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\ndelta = 0\n"), "control.delta", "> 0");
    EXPECT_FAIL(replace(MINIMAL, "[control]\n", "[control]\nk = -1\n"), "control.k", "> 0");
    EXPECT_FAIL(replace(MINIMAL, "[plant]\n", "[plant]\nvalve_limit_V = -10\n"), "plant.valve_limit_V", "> 0");
    EXPECT_FAIL(replace(MINIMAL, "[plant]\n", "[plant]\nend_stops_m = [0.04, -0.04]\n"), "plant.end_stops_m", "min");
    EXPECT_FAIL(replace(MINIMAL, "[plant]\n", "[plant]\nend_stops_m = [-0.005, 0.005]\n"), "initial.x",
                "outside plant.end_stops_m");
    EXPECT_FAIL(replace(MINIMAL, "x = [[0, 0, 0],", "x = [[0, 0, 5000],"), "initial.x", "pressure bound");
}

static void test_toml_direct(void)
{
    char err[256];
    const tl_value_t *v;
    tl_value_t *root;
    static const char doc[] =
        "# top comment \xe2\x9c\x93\n"
        "a = 1_000\n"
        "b = -5.63e5\n"
        "c = +1E-3\n"
        "d = [ [1, 2], [\"x\", true],\n"
        "      # comment inside\n"
        "      [], ]\n"
        "e = \"tab\\there \\u00e9 \\U0001F600 \\\"q\\\"\"\n"
        "f = 'lit\\eral'\n"
        "\"quoted key\" = false\n"
        "[t.\"u v\"]\n"
        "g = -inf\n"
        "h = nan\n"
        "[t]\n"
        "i = 0\n";
    root = tl_parse(doc, sizeof doc - 1, err, sizeof err);
    CHECK_MSG(root != NULL, "%s", err);
    if (root == NULL) return;
    v = tl_get(root, "a");
    CHECK(v != NULL && v->type == TL_INTEGER && v->i == 1000);
    v = tl_get(root, "b");
    CHECK(v != NULL && v->type == TL_FLOAT && v->f == -5.63e5);
    v = tl_get(root, "c");
    CHECK(v != NULL && v->type == TL_FLOAT && v->f == 1e-3);
    v = tl_get(root, "d");
    CHECK(v != NULL && v->type == TL_ARRAY && v->n_items == 3);
    if (v != NULL && v->n_items == 3) {
        CHECK(v->items[0].type == TL_ARRAY && v->items[0].n_items == 2 && v->items[0].items[1].i == 2);
        CHECK(v->items[1].items[0].type == TL_STRING && strcmp(v->items[1].items[0].s, "x") == 0);
        CHECK(v->items[1].items[1].type == TL_BOOLEAN && v->items[1].items[1].b == 1);
        CHECK(v->items[2].type == TL_ARRAY && v->items[2].n_items == 0);
        CHECK(v->line == 5);
    }
    v = tl_get(root, "e");
    CHECK(v != NULL && v->type == TL_STRING &&
          strcmp(v->s, "tab\there \xc3\xa9 \xf0\x9f\x98\x80 \"q\"") == 0);
    v = tl_get(root, "f");
    CHECK(v != NULL && v->type == TL_STRING && strcmp(v->s, "lit\\eral") == 0);
    v = tl_get(root, "quoted key");
    CHECK(v != NULL && v->type == TL_BOOLEAN && v->b == 0);
    v = tl_get(tl_get(tl_get(root, "t"), "u v"), "g");
    CHECK(v != NULL && v->type == TL_FLOAT && isinf(v->f) && v->f < 0);
    v = tl_get(tl_get(tl_get(root, "t"), "u v"), "h");
    CHECK(v != NULL && v->type == TL_FLOAT && isnan(v->f));
    v = tl_get(tl_get(root, "t"), "i");
    CHECK(v != NULL && v->type == TL_INTEGER && v->i == 0);
    tl_free(root);

    /* NUL byte inside the input (length-delimited) */
    root = tl_parse("a = 1\n# x\0y\n", 12, err, sizeof err);
    CHECK(root == NULL && strstr(err, "line 2") != NULL && strstr(err, "NUL") != NULL);
    tl_free(root);
    /* element limit */
    {
        size_t n = TL_MAX_ELEMENTS + 1, i, used;
        char *big = (char *)malloc(n * 2 + 16);
        if (big != NULL) {
            used = (size_t)sprintf(big, "a = [");
            for (i = 0; i < n; i++) {
                big[used++] = '0';
                big[used++] = ',';
            }
            big[used++] = ']';
            root = tl_parse(big, used, err, sizeof err);
            CHECK(root == NULL && strstr(err, "too many array elements") != NULL);
            tl_free(root);
            free(big);
        }
    }
    /* truncated inputs: every prefix of the paper scenario parses or fails cleanly */
    {
        size_t len = strlen(PAPER), cut;
        int fails = 0;
        for (cut = 0; cut <= len; cut++) {
            root = tl_parse(PAPER, cut, err, sizeof err);
            if (root == NULL) {
                fails++;
                CHECK_MSG(strncmp(err, "line ", 5) == 0, "cut %zu: '%s'", cut, err);
            }
            tl_free(root);
        }
        CHECK(fails > 0);
    }
    /* an empty document is a valid (empty) table */
    root = tl_parse("", 0, err, sizeof err);
    CHECK(root != NULL && root->type == TL_TABLE && root->n_kvs == 0);
    tl_free(root);
}

static void test_api_edges(void)
{
    char err[8];
    static scenario_t s;
    /* tiny or absent error buffers do not overflow */
    CHECK(scenario_parse("t.toml", "[run]\nduration_s = 0\n", &s, err, sizeof err) == -1);
    CHECK(strlen(err) < sizeof err);
    CHECK(scenario_parse("t.toml", "x = ", &s, NULL, 0) == -1);
    CHECK(scenario_parse("t.toml", NULL, &s, err, sizeof err) == -1);
    {
        char big[256];
        CHECK(scenario_load("/nonexistent/dir/s.toml", &s, big, sizeof big) == -1);
        CHECK(strncmp(big, "/nonexistent/dir/s.toml: ", 25) == 0);
    }
}

int main(void)
{
    test_safety();
    test_paper();
    test_ring4_file();
    test_defaults();
    test_poles();
    test_lambda2();
    test_too_many_nodes();
    test_errors();
    test_toml_direct();
    test_api_edges();
    return MTEST_SUMMARY("test_scenario");
}
