/* test_arm.c - the 2-DOF arm load (sim/load) and the plant with it (sim/plant), against facts
 * computed here independently of the model code: energy, virtual work, kinetic energy from the
 * links' centre-of-mass velocities. */
#include "arm2dof.h"
#include "eha_plant.h"
#include "mtest.h"
#include "scenario.h"
#include "eha_sensors.h"

#include <math.h>
#include <string.h>

/* scenarios/paper_sec5.toml's arm (docs/arm.md) */
static arm2dof_params_t bench_arm(void)
{
    arm2dof_params_t a;
    memset(&a, 0, sizeof a);
    a.link_length_m[0] = 0.40;
    a.link_length_m[1] = 0.50;
    a.link_mass_kg[0] = 5.0;
    a.link_mass_kg[1] = 5.0;
    a.link_com_m[0] = 0.20;
    a.link_com_m[1] = 0.30;
    a.link_inertia_kg_m2[0] = 0.0666667;
    a.link_inertia_kg_m2[1] = 0.1041667;
    a.gravity_m_s2 = 9.81;
    a.crank_radius_m[0] = a.crank_radius_m[1] = 0.06;
    a.crank_anchor_m[0] = a.crank_anchor_m[1] = 0.20;
    a.crank_angle_rad[0] = a.crank_angle_rad[1] = 1.0471975511965976; /* 60 deg at balance */
    a.balance_q_rad[0] = 1.8627; /* the pose at x1 = 0 (docs/arm.md) */
    a.balance_q_rad[1] = 0.4929;
    return a;
}

static eha_plant_params_t bench_plant(double th2, double th4, double th5, double th6)
{
    eha_plant_params_t p;
    memset(&p, 0, sizeof p);
    p.theta[0] = 500.0;
    p.theta[1] = th2;
    p.theta[2] = 0.5;
    p.theta[3] = th4;
    p.theta[4] = th5;
    p.theta[5] = th6;
    p.supply_pressure_Pa = 4e6;
    p.return_pressure_Pa = 2e5;
    p.piston_area_m2 = 4.91e-4;
    p.valve_limit_V = 10.0;
    p.has_end_stops = 1;
    p.stroke_min_m = -0.025;
    p.stroke_max_m = 0.069;
    return p;
}

/* The links' potential energy from the centre-of-mass heights (not the model's G). */
static double potential_J(const arm2dof_params_t *a, const double q[2])
{
    const double y1 = a->link_com_m[0] * sin(q[0]);
    const double y2 = a->link_length_m[0] * sin(q[0]) + a->link_com_m[1] * sin(q[0] + q[1]);
    return a->gravity_m_s2 * (a->link_mass_kg[0] * y1 + a->link_mass_kg[1] * y2);
}

/* Kinetic energy from the centres of mass' velocities (finite difference of their positions)
 * and the links' rotation rates, not from M(q). */
static double kinetic_from_com_J(const arm2dof_params_t *a, const double q[2], const double qd[2])
{
    const double h = 1e-7;
    double qa[2], qb[2];
    double p1a[2], p1b[2], p2a[2], p2b[2];
    double v1x, v1y, v2x, v2y, w1, w2;
    int s;
    for (s = 0; s < 2; ++s) {
        qa[s] = q[s] - h * qd[s];
        qb[s] = q[s] + h * qd[s];
    }
    p1a[0] = a->link_com_m[0] * cos(qa[0]);
    p1a[1] = a->link_com_m[0] * sin(qa[0]);
    p1b[0] = a->link_com_m[0] * cos(qb[0]);
    p1b[1] = a->link_com_m[0] * sin(qb[0]);
    p2a[0] = a->link_length_m[0] * cos(qa[0]) + a->link_com_m[1] * cos(qa[0] + qa[1]);
    p2a[1] = a->link_length_m[0] * sin(qa[0]) + a->link_com_m[1] * sin(qa[0] + qa[1]);
    p2b[0] = a->link_length_m[0] * cos(qb[0]) + a->link_com_m[1] * cos(qb[0] + qb[1]);
    p2b[1] = a->link_length_m[0] * sin(qb[0]) + a->link_com_m[1] * sin(qb[0] + qb[1]);
    v1x = (p1b[0] - p1a[0]) / (2.0 * h);
    v1y = (p1b[1] - p1a[1]) / (2.0 * h);
    v2x = (p2b[0] - p2a[0]) / (2.0 * h);
    v2y = (p2b[1] - p2a[1]) / (2.0 * h);
    w1 = qd[0];
    w2 = qd[0] + qd[1];
    return 0.5 * a->link_mass_kg[0] * (v1x * v1x + v1y * v1y) + 0.5 * a->link_inertia_kg_m2[0] * w1 * w1 +
           0.5 * a->link_mass_kg[1] * (v2x * v2x + v2y * v2y) + 0.5 * a->link_inertia_kg_m2[1] * w2 * w2;
}

/* Everything the coupled plant stores: the arm, the pistons (mass 1/th3, spring th1/th3) and the
 * oil (x3^2 / (2 th4): x3' = -th4 x2 is the only exchange when th5 = 0 and u = 0). */
static double total_energy_J(const eha_plant_t *pl)
{
    const double *th = pl->p.theta;
    const double m = 1.0 / th[2];
    const double K = th[0] / th[2];
    double e = 0.5 * 0.0;
    double qd_term[2] = {pl->qd_rad_s[0], pl->qd_rad_s[1]};
    size_t i;
    e += kinetic_from_com_J(&pl->load.arm, pl->q_rad, qd_term) + potential_J(&pl->load.arm, pl->q_rad);
    for (i = 0; i < 2u; ++i) {
        e += 0.5 * m * pl->x[i][1] * pl->x[i][1] + 0.5 * K * pl->x[i][0] * pl->x[i][0] +
             pl->x[i][2] * pl->x[i][2] / (2.0 * th[3]);
    }
    return e;
}

static eha_load_t arm_load(void)
{
    eha_load_t l;
    memset(&l, 0, sizeof l);
    l.kind = EHA_LOAD_ARM2DOF;
    l.arm = bench_arm();
    return l;
}

/* No friction (th2 = 0), no leakage (th5 = 0), no input: the total energy is constant. Also M(q)
 * symmetric positive definite along the trajectory, 1/2 q'^T M q' equal to the kinetic energy of
 * the links, and q'^T (M' - 2C) q' = 0. */
static void test_energy_and_inertia(void)
{
    const eha_plant_params_t p = bench_plant(0.0, 5.63e5, 0.0, 1130.0);
    const eha_load_t l = arm_load();
    const double x0[2][3] = {{0.012, 0.02, -330.0}, {0.03, -0.05, -230.0}};
    const double q_bal[2] = {-1.5707963267948966, 0.0};
    const double zero[2] = {0.0, 0.0};
    static eha_plant_t pl;
    double e0, e_bal, worst_rel = 0.0, worst_ke = 0.0, worst_skew = 0.0, min_eig = 1e9, worst_sym = 0.0;
    unsigned long step;
    CHECK(eha_plant_init(&pl, 2u, &p, &l, x0) == 0);
    CHECK_NEAR(pl.x[0][0], 0.012, 1e-12);
    CHECK_NEAR(pl.x[1][1], -0.05, 1e-12);
    e_bal = potential_J(&l.arm, q_bal) + 0.0 * kinetic_from_com_J(&l.arm, q_bal, zero);
    e0 = total_energy_J(&pl) - e_bal; /* > 0: measured from the balance pose at rest */
    CHECK(e0 > 0.0);
    for (step = 0; step < 100000ul; ++step) { /* 10 s at 10 kHz, 4 RK4 sub-steps */
        eha_plant_advance(&pl, 1e-4, 4u);
        if (step % 50u == 0u) {
            const double rel = fabs(total_energy_J(&pl) - e_bal - e0) / e0;
            double M[2][2], Ma[2][2], Mb[2][2], C[2][2], qa[2], qb[2];
            double tr, det, lmin, ke_m, ke_com, skew = 0.0;
            const double h = 1e-6;
            int r, c;
            if (rel > worst_rel) worst_rel = rel;
            arm2dof_mass(&l.arm, pl.q_rad, M);
            if (fabs(M[0][1] - M[1][0]) > worst_sym) worst_sym = fabs(M[0][1] - M[1][0]);
            tr = M[0][0] + M[1][1];
            det = M[0][0] * M[1][1] - M[0][1] * M[1][0];
            lmin = 0.5 * tr - sqrt(0.25 * tr * tr - det);
            if (lmin < min_eig) min_eig = lmin;
            ke_m = 0.5 * (pl.qd_rad_s[0] * (M[0][0] * pl.qd_rad_s[0] + M[0][1] * pl.qd_rad_s[1]) +
                          pl.qd_rad_s[1] * (M[1][0] * pl.qd_rad_s[0] + M[1][1] * pl.qd_rad_s[1]));
            ke_com = kinetic_from_com_J(&l.arm, pl.q_rad, pl.qd_rad_s);
            if (fabs(ke_m - ke_com) > worst_ke) worst_ke = fabs(ke_m - ke_com);
            /* M' = dM/dq q' by central difference along q' */
            for (r = 0; r < 2; ++r) {
                qa[r] = pl.q_rad[r] - h * pl.qd_rad_s[r];
                qb[r] = pl.q_rad[r] + h * pl.qd_rad_s[r];
            }
            arm2dof_mass(&l.arm, qa, Ma);
            arm2dof_mass(&l.arm, qb, Mb);
            arm2dof_coriolis(&l.arm, pl.q_rad, pl.qd_rad_s, C);
            for (r = 0; r < 2; ++r)
                for (c = 0; c < 2; ++c)
                    skew += pl.qd_rad_s[r] * ((Mb[r][c] - Ma[r][c]) / (2.0 * h) - 2.0 * C[r][c]) * pl.qd_rad_s[c];
            if (fabs(skew) > worst_skew) worst_skew = fabs(skew);
        }
    }
    CHECK_MSG(pl.end_stop_hits[0] == 0u && pl.end_stop_hits[1] == 0u, "the trajectory touched a stop");
    CHECK_MSG(pl.pressure_limit_hits[0] == 0u && pl.pressure_limit_hits[1] == 0u, "pressure bound touched");
    CHECK_MSG(worst_rel < 1e-6, "energy drift %.3g relative over 10 s (E0 = %.6g J)", worst_rel, e0);
    CHECK_MSG(worst_sym == 0.0, "M not symmetric: %.3g", worst_sym);
    CHECK_MSG(min_eig > 0.0, "M not positive definite: smallest eigenvalue %.3g", min_eig);
    CHECK_MSG(worst_ke < 1e-8, "1/2 q'^T M q' differs from the links' kinetic energy by %.3g J", worst_ke);
    CHECK_MSG(worst_skew < 1e-6, "q'^T (M' - 2C) q' = %.3g, not 0", worst_skew);
    printf("test_arm: energy drift %.3g relative over 10 s; min eig(M) %.4g kg m^2; |KE(M) - KE(com)| %.2g J\n",
           worst_rel, min_eig, worst_ke);
}

/* Static equilibrium: with x3 frozen (th4 = th5 = th6 = 0) and damping, the arm settles; there the
 * gravity torque (virtual work: dV/dq by finite difference of the centre-of-mass heights) equals
 * J^T F with J the finite-difference derivative of the stroke and F = x3 - K x1 the cylinder force. */
static eha_plant_params_t stiff_plant(eha_plant_params_t p)
{
    p.theta[0] = 2e4;
    return p;
}

static void test_static_equilibrium(void)
{
    /* a stiff cylinder spring (K = 4e4 N/m) makes the equilibrium stable: the raised upper arm
     * alone is an inverted pendulum */
    const eha_plant_params_t p = stiff_plant(bench_plant(2000.0, 0.0, 0.0, 0.0));
    const eha_load_t l = arm_load();
    const double x_target_m[2] = {0.02, 0.03};
    double x0[2][3];
    static eha_plant_t pl;
    const double K = p.theta[0] / p.theta[2];
    const double h = 1e-6;
    unsigned long step;
    unsigned i;
    /* the cylinder forces that hold the target pose, from virtual work computed here; the arm
     * starts 5 mm away from it and must settle there */
    {
        double q_t[2];
        for (i = 0; i < 2u; ++i) CHECK(arm2dof_joint_from_stroke(&l.arm, i, x_target_m[i], &q_t[i]) == 0);
        for (i = 0; i < 2u; ++i) {
            double qa[2] = {q_t[0], q_t[1]}, qb[2] = {q_t[0], q_t[1]};
            qa[i] -= h;
            qb[i] += h;
            x0[i][2] = (potential_J(&l.arm, qb) - potential_J(&l.arm, qa)) /
                           (arm2dof_stroke_m(&l.arm, i, qb[i]) - arm2dof_stroke_m(&l.arm, i, qa[i])) +
                       K * x_target_m[i];
            x0[i][0] = x_target_m[i] + (i == 0u ? 0.005 : -0.005);
            x0[i][1] = 0.0;
        }
    }
    CHECK(eha_plant_init(&pl, 2u, &p, &l, (const double(*)[3])x0) == 0);
    for (step = 0; step < 60000ul; ++step) eha_plant_advance(&pl, 1e-3, 4u); /* 60 s */
    CHECK_MSG(pl.end_stop_hits[0] == 0u && pl.end_stop_hits[1] == 0u, "settled on a stop, not in equilibrium");
    CHECK_MSG(fabs(pl.qd_rad_s[0]) < 1e-9 && fabs(pl.qd_rad_s[1]) < 1e-9, "not at rest: q' = %.3g, %.3g",
              pl.qd_rad_s[0], pl.qd_rad_s[1]);
    for (i = 0; i < 2u; ++i) {
        double qa[2] = {pl.q_rad[0], pl.q_rad[1]}, qb[2] = {pl.q_rad[0], pl.q_rad[1]};
        double grav_N_m, jac_m, force_N, G[2];
        qa[i] -= h;
        qb[i] += h;
        grav_N_m = (potential_J(&l.arm, qb) - potential_J(&l.arm, qa)) / (2.0 * h);
        jac_m = (arm2dof_stroke_m(&l.arm, i, qb[i]) - arm2dof_stroke_m(&l.arm, i, qa[i])) / (2.0 * h);
        force_N = pl.x[i][2] - K * pl.x[i][0];
        CHECK_MSG(fabs(grav_N_m - jac_m * force_N) <= 1e-6 * fabs(grav_N_m) + 1e-7,
                  "joint %u: gravity torque %.9g N m, J^T F %.9g N m", i, grav_N_m, jac_m * force_N);
        arm2dof_gravity(&l.arm, pl.q_rad, G);
        CHECK_NEAR(G[i], grav_N_m, 1e-6 * fabs(grav_N_m) + 1e-7);
        /* the arm pushes on the piston with exactly the cylinder force at rest */
        CHECK_NEAR(eha_plant_load_N(&pl, i, pl.t_s), force_N, 1e-6 * fabs(force_N) + 1e-9);
    }
    CHECK_NEAR(pl.x[0][0], x_target_m[0], 1e-6);
    CHECK_NEAR(pl.x[1][0], x_target_m[1], 1e-6);
    printf("test_arm: static equilibrium at x1 = %.6f, %.6f m (x3 = %.1f, %.1f N)\n", pl.x[0][0], pl.x[1][0],
           pl.x[0][2], pl.x[1][2]);
}

/* End stops: pushed against the stroke's end, the piston stays there and the stop counts. */
static void test_end_stop(void)
{
    eha_plant_params_t p = bench_plant(50.0, 5.63e5, 348.0, 1130.0);
    const eha_load_t l = arm_load();
    const double x0[2][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};
    static eha_plant_t pl;
    unsigned long step;
    p.stroke_min_m = -0.011;
    CHECK(eha_plant_init(&pl, 2u, &p, &l, x0) == 0);
    eha_plant_set_u(&pl, 0, 5.0);
    eha_plant_set_u(&pl, 1, -5.0);
    for (step = 0; step < 3000ul; ++step) eha_plant_advance(&pl, 1e-3, 4u);
    CHECK_NEAR(pl.x[0][0], p.stroke_max_m, 1e-12);
    CHECK_NEAR(pl.x[1][0], p.stroke_min_m, 1e-12);
    CHECK(pl.end_stop_hits[0] > 0u && pl.end_stop_hits[1] > 0u);
}

static void test_bad_arm(void)
{
    const eha_plant_params_t p = bench_plant(50.0, 5.63e5, 348.0, 1130.0);
    eha_load_t l = arm_load();
    static eha_plant_t pl;
    char why[128];
    CHECK(eha_plant_init(&pl, 3u, &p, &l, NULL) == -1); /* the arm has two joints */
    l.arm.crank_anchor_m[1] = 0.05;                     /* anchor inside the crank radius */
    CHECK(eha_plant_init(&pl, 2u, &p, &l, NULL) == -1);
    CHECK(arm2dof_check(&l.arm, -0.011, 0.069, why, sizeof why) == -1);
    CHECK(strstr(why, "crank_anchor_m[1]") != NULL);
    l = arm_load();
    CHECK(arm2dof_check(&l.arm, -0.011, 0.069, why, sizeof why) == 0);
    CHECK(arm2dof_check(&l.arm, -0.2, 0.069, why, sizeof why) == -1); /* beyond the crank's reach */
}

/* The scenario keys: [load] kind = "arm2dof" and [control] theta_nominal. */
static const char *scn_text(char *buf, size_t len, const char *load_extra, const char *control_extra, int nodes3,
                            int stops)
{
    (void)snprintf(buf, len,
                   "[plant]\ntheta = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]\nsupply_pressure_Pa = 4e6\n"
                   "return_pressure_Pa = 2e5\npiston_area_m2 = 4.91e-4\n%s"
                   "[load]\nkind = \"arm2dof\"\n%s"
                   "[topology]\nadjacency = %s\n"
                   "[control]\nrate_hz = 10000\nKp = [-600.0, -250.0, -29.0]\n"
                   "P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]\n%s"
                   "[initial]\nx = %s\n[run]\nduration_s = 1.0\n",
                   stops ? "end_stops_m = [-0.011, 0.069]\n" : "", load_extra,
                   nodes3 ? "[[0, 1, 0], [1, 0, 1], [0, 1, 0]]" : "[[0, 1], [1, 0]]", control_extra,
                   nodes3 ? "[[0, 0, 0], [0, 0, 0], [0, 0, 0]]" : "[[-0.011, 0, -324], [0.067, 0, -325]]");
    return buf;
}

static void test_scenario_keys(void)
{
    static char buf[2048];
    static scenario_t s;
    char err[256];
    const arm2dof_params_t want = bench_arm();
    int k;
    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "", "", 0, 1), &s, err, sizeof err) == 0);
    CHECK(s.load.kind == EHA_LOAD_ARM2DOF);
    /* the defaults are the bench arm of scenarios/paper_sec5.toml */
    CHECK_NEAR(s.load.arm.link_mass_kg[0], want.link_mass_kg[0], 0.0);
    CHECK_NEAR(s.load.arm.balance_q_rad[1], want.balance_q_rad[1], 0.0);
    CHECK_NEAR(s.load.arm.crank_anchor_m[1], want.crank_anchor_m[1], 0.0);
    CHECK_NEAR(s.load.arm.gravity_m_s2, 9.81, 0.0);
    for (k = 0; k < 6; ++k) { /* theta_nominal defaults to the plant's theta, bit for bit */
        CHECK(s.theta_nominal[0][k] == s.plant.theta[k] && s.theta_nominal[1][k] == s.plant.theta[k]);
    }
    CHECK(s.theta_nominal_given == 0);

    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "link_mass_kg = [4.0, 3.0]\n",
                                            "theta_nominal = [550.0, 55.0, 0.55, 6e5, 350.0, 1200.0]\n", 0, 1),
                         &s, err, sizeof err) == 0);
    CHECK_NEAR(s.load.arm.link_mass_kg[1], 3.0, 0.0);
    CHECK_NEAR(s.theta_nominal[1][2], 0.55, 0.0);
    CHECK_NEAR(s.plant.theta[2], 0.5, 0.0);
    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "", "theta_nominal = [[1, 0.1, 0.01, 5e5, 300, 1000], "
                                                                 "[2, 0.2, 0.02, 5e5, 300, 1000]]\n", 0, 1),
                         &s, err, sizeof err) == 0);
    CHECK_NEAR(s.theta_nominal[0][2], 0.01, 0.0);
    CHECK_NEAR(s.theta_nominal[1][2], 0.02, 0.0);

    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "", "theta_nominal = [[1, 0.1, 0.01, 5e5, 300, 1000]]\n", 0, 1),
                         &s, err, sizeof err) == -1);
    CHECK_MSG(strstr(err, "control.theta_nominal: wrong number of rows") != NULL, "%s", err);
    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "", "theta_nominal = [1, 0.1, 0, 5e5, 300, 1000]\n", 0, 1),
                         &s, err, sizeof err) == -1);
    CHECK_MSG(strstr(err, "theta3 = 1/m must be > 0") != NULL, "%s", err);
    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "", "", 1, 1), &s, err, sizeof err) == -1);
    CHECK_MSG(strstr(err, "a.toml: load.kind: \"arm2dof\" needs exactly 2 nodes") != NULL, "%s", err);
    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "", "", 0, 0), &s, err, sizeof err) == -1);
    CHECK_MSG(strstr(err, "needs plant.end_stops_m") != NULL, "%s", err);
    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "amplitude_N = [1, 2]\n", "", 0, 1), &s, err, sizeof err) == -1);
    CHECK_MSG(strstr(err, "load.amplitude_N: not used") != NULL, "%s", err);
    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "crank_anchor_m = [0.2, 0.05]\n", "", 0, 1), &s, err,
                         sizeof err) == -1);
    CHECK_MSG(strstr(err, "a.toml: load: crank_anchor_m[1] must be finite and > crank_radius_m") != NULL, "%s", err);
    CHECK(scenario_parse("a.toml", scn_text(buf, sizeof buf, "link_com_m = [0.2]\n", "", 0, 1), &s, err, sizeof err) == -1);
    CHECK_MSG(strstr(err, "load.link_com_m: wrong length") != NULL, "%s", err);
    {
        static char text[2600];
        (void)snprintf(text, sizeof text, "%s[sensors]\nforce_from = \"pressures\"\nforce_noise_N = 1.0\n",
                       scn_text(buf, sizeof buf, "", "", 0, 1));
        CHECK(scenario_parse("a.toml", text, &s, err, sizeof err) == -1);
        CHECK_MSG(strstr(err, "sensors.force_from: \"pressures\" measures x3") != NULL, "%s", err);
        (void)snprintf(text, sizeof text, "%s[sensors]\npressure_noise_Pa = 100.0\n", scn_text(buf, sizeof buf, "", "", 0, 1));
        CHECK(scenario_parse("a.toml", text, &s, err, sizeof err) == -1);
        CHECK_MSG(strstr(err, "need force_from = \"pressures\"") != NULL, "%s", err);
        (void)snprintf(text, sizeof text, "%s[sensors]\nforce_from = \"pressures\"\npressure_quantum_Pa = 1e3\n",
                       scn_text(buf, sizeof buf, "", "", 0, 1));
        CHECK(scenario_parse("a.toml", text, &s, err, sizeof err) == 0);
        CHECK(s.sensor_force_from_pressures == 1 && s.sensor_pressure_quantum_Pa == 1e3);
    }
    /* an arm key with another kind is named, not ignored */
    CHECK(scenario_parse("b.toml",
                         "[plant]\ntheta = [500.0, 50.0, 0.5, 5.63e5, 348.0, 1130.0]\nsupply_pressure_Pa = 4e6\n"
                         "return_pressure_Pa = 2e5\npiston_area_m2 = 4.91e-4\n[load]\nkind = \"none\"\n"
                         "crank_radius_m = [0.06, 0.06]\n[topology]\nadjacency = [[0, 1], [1, 0]]\n[control]\n"
                         "rate_hz = 10000\nKp = [-600.0, -250.0, -29.0]\n"
                         "P = [[0.14, -0.33, -0.14], [-0.33, 1.03, -1.47], [-0.14, -1.47, 15.89]]\n"
                         "[initial]\nx = [[0, 0, 0], [0, 0, 0]]\n[run]\nduration_s = 1.0\n",
                         &s, err, sizeof err) == -1);
    CHECK_MSG(strstr(err, "load.crank_radius_m: only used with kind \"arm2dof\"") != NULL, "%s", err);
}

/* The valve's drive: DAC quantization on +-valve_limit_V and the spool's first-order lag. */
static void test_valve_drive(void)
{
    eha_plant_params_t p = bench_plant(50.0, 5.63e5, 348.0, 1130.0);
    const double x0[2][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};
    const double step_V = 20.0 / 4096.0;
    static eha_plant_t pl, ideal;
    p.has_end_stops = 0;
    p.valve_dac_bits = 12u;
    CHECK(eha_plant_init(&pl, 2u, &p, NULL, x0) == 0);
    eha_plant_set_u(&pl, 0, 0.0031);
    CHECK_NEAR(pl.u_V[0], step_V, 0.0);       /* 0.0031 V is nearer one step (4.88 mV) than zero */
    eha_plant_set_u(&pl, 0, 0.0024);
    CHECK_NEAR(pl.u_V[0], 0.0, 0.0);
    eha_plant_set_u(&pl, 0, -1.2345);
    CHECK_NEAR(pl.u_V[0], -253.0 * step_V, 0.0);
    eha_plant_set_u(&pl, 0, 12.0);
    CHECK_NEAR(pl.u_V[0], 10.0 - step_V, 0.0); /* two's-complement codes end one step short of +10 V */
    eha_plant_set_u(&pl, 0, -12.0);
    CHECK_NEAR(pl.u_V[0], -10.0, 0.0);
    p.valve_dac_bits = 1u;
    CHECK(eha_plant_init(&pl, 2u, &p, NULL, x0) == -1);

    /* spool: tau = 5 ms; after one time constant the spool is at 1 - 1/e of a step command */
    p.valve_dac_bits = 0u;
    p.spool_time_constant_s = 0.005;
    CHECK(eha_plant_init(&pl, 2u, &p, NULL, x0) == 0);
    p.spool_time_constant_s = 0.0;
    CHECK(eha_plant_init(&ideal, 2u, &p, NULL, x0) == 0);
    eha_plant_set_u(&pl, 0, 1.0);
    eha_plant_set_u(&ideal, 0, 1.0);
    eha_plant_advance(&pl, 0.0025, 4u);
    eha_plant_advance(&pl, 0.0025, 3u);
    eha_plant_advance(&ideal, 0.005, 4u);
    CHECK_NEAR(pl.spool_V[0], 1.0 - exp(-1.0), 1e-12);
    CHECK_NEAR(ideal.spool_V[0], 1.0, 0.0);
    /* the lagging spool lets less oil in: over the first 0.5 ms (0.1 tau) the flow integral is
     * (t - tau (1 - e^(-t/tau))) / t = 4.8 % of the ideal valve's */
    p.spool_time_constant_s = 0.005;
    CHECK(eha_plant_init(&pl, 2u, &p, NULL, x0) == 0);
    p.spool_time_constant_s = 0.0;
    CHECK(eha_plant_init(&ideal, 2u, &p, NULL, x0) == 0);
    eha_plant_set_u(&pl, 0, 1.0);
    eha_plant_set_u(&ideal, 0, 1.0);
    eha_plant_advance(&pl, 0.0005, 4u);
    eha_plant_advance(&ideal, 0.0005, 4u);
    CHECK_MSG(pl.x[0][2] > 0.03 * ideal.x[0][2] && pl.x[0][2] < 0.07 * ideal.x[0][2],
              "x3 %.6g N with the lag, %.6g N without", pl.x[0][2], ideal.x[0][2]);
}

/* The sensor model: the force from two pressure transducers, each quantized. */
static void test_pressure_transducers(void)
{
    const eha_plant_params_t p = bench_plant(50.0, 5.63e5, 348.0, 1130.0);
    const double zero[3] = {0.0, 0.0, 0.0};
    const double x[3] = {0.0123, -0.0456, 500.0};
    double m[3];
    eha_sensors_t s;
    double p1, p2;
    eha_sensors_init(&s, zero, zero, 1u, 0, 0.0, 0.0, &p);
    CHECK(eha_sensors_ideal(&s));
    eha_sensors_measure(&s, x, m);
    CHECK(m[0] == x[0] && m[1] == x[1] && m[2] == x[2]);
    /* 1 kPa steps: p1,2 = (ps + pr +- x3/Ap)/2 rounded to 1 kPa, x3 = Ap (p1 - p2) */
    eha_sensors_init(&s, zero, zero, 1u, 1, 1000.0, 0.0, &p);
    CHECK(!eha_sensors_ideal(&s));
    eha_sensors_measure(&s, x, m);
    p1 = 1000.0 * floor(0.5 * (4.2e6 + 500.0 / 4.91e-4) / 1000.0 + 0.5);
    p2 = 1000.0 * floor(0.5 * (4.2e6 - 500.0 / 4.91e-4) / 1000.0 + 0.5);
    CHECK_NEAR(m[2], 4.91e-4 * (p1 - p2), 1e-9);
    CHECK(fabs(m[2] - 500.0) <= 4.91e-4 * 1000.0); /* within one pressure step times Ap */
    CHECK(m[0] == x[0] && m[1] == x[1]);
}

int main(void)
{
    test_scenario_keys();
    test_pressure_transducers();
    test_valve_drive();
    test_energy_and_inertia();
    test_static_equilibrium();
    test_end_stop();
    test_bad_arm();
    return MTEST_SUMMARY("test_arm");
}
