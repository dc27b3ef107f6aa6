/*
 * test_limits.c - the joint limit rule (node.h), on the servo's predicted
 * motion: valid plans are never refused, sent as they are or compensated
 * for the servo's lag (random plans at the limits, setpoints and SYNCs lost,
 * a short Ts); steps and sustained excess are; the node agrees with an
 * independent oracle (its own discretisation of eq. 8 and its own
 * bookkeeping) on every setpoint not within 1e-9 of a threshold; LIMIT,
 * EMCY 0xFF01/0xFF02 once per run and the error reset after it. limit.h
 * by itself, against hand-computed cases: test_limit.c.
 */
#include <math.h>
#include <string.h>

#include "check.h"
#include "node_harness.h"

#define Q PROTO_POSITION_RAD_PER_LSB
#define KP 25.0
#define KV 150.0

static uint32_t lcg_state;

static double uniform(void)  /* [0, 1) */
{
    lcg_state = lcg_state * 1664525u + 1013904223u;
    return (double)(lcg_state >> 8) / 16777216.0;
}

/* Start a node (operational, host heartbeat present) with these limits. */
static void start(double accel_rad_s2, double vel_rad_s, uint32_t ts_us, uint32_t max_missed)
{
    node_config_t c;
    node_config_default(&c);
    c.accel_limit_rad_s2[0] = c.accel_limit_rad_s2[1] = accel_rad_s2;
    c.vel_limit_rad_s[0] = c.vel_limit_rad_s[1] = vel_rad_s;
    c.ts_us = ts_us;
    c.max_missed = max_missed;
    boot(&c);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    drain();
}

static uint8_t counter_of(int k)
{
    return (uint8_t)(k % 240 + 1);
}

/* Setpoint for cycle k (both joints), then SYNC k. Returns true if refused. */
static bool cycle_raw(int k, int32_t j1, int32_t j2)
{
    const uint32_t before = n.counters.setpoint_limit;
    rx_setpoint_raw(j1, j2, counter_of(k));
    const bool refused = n.counters.setpoint_limit != before;
    rx_sync(counter_of(k));
    drain();
    return refused;
}

/* ---- the oracle's servo: its own ZOH discretisation ---------------------- */

/* expm of a 3x3 matrix by a Taylor series with scaling and squaring (Van
 * Loan's block matrix [[A, B], [0, 0]] Ts gives Phi and Gamma at once). */
typedef struct {
    double phi[2][2], gamma[2];
} zoh_t;

static zoh_t zoh_oracle(double ts_s)
{
    double m[3][3] = {{0, ts_s, 0}, {-KP * KV * ts_s, -KV * ts_s, KP * KV * ts_s}, {0, 0, 0}};
    const int squarings = 10;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            m[i][j] /= 1024.0;
        }
    }
    double e[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    double term[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    for (int t = 1; t <= 20; t++) {
        double nt[3][3] = {{0}};
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                for (int l = 0; l < 3; l++) {
                    nt[i][j] += term[i][l] * m[l][j] / t;
                }
            }
        }
        memcpy(term, nt, sizeof(term));
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                e[i][j] += term[i][j];
            }
        }
    }
    for (int s = 0; s < squarings; s++) {
        double sq[3][3] = {{0}};
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                for (int l = 0; l < 3; l++) {
                    sq[i][j] += e[i][l] * e[l][j];
                }
            }
        }
        memcpy(e, sq, sizeof(e));
    }
    zoh_t z = {{{e[0][0], e[0][1]}, {e[1][0], e[1][1]}}, {e[0][2], e[1][2]}};
    return z;
}

/* ---- plans ------------------------------------------------------------- */

/* A random plan with |second difference| <= A and |first difference| <= V
 * (rad per sample, before rounding): piecewise-constant accelerations drawn
 * in [-A, A], often exactly +-A, velocity clamped to +-V; it starts at rest. */
typedef struct {
    double p, v, d2, a_max, v_max;
    int left;  /* samples until the next acceleration */
} plan_t;

static void plan_init(plan_t *pl, double a_max, double v_max)
{
    memset(pl, 0, sizeof(*pl));
    pl->p = (uniform() - 0.5) * 2.0 + uniform() * Q;  /* any fraction of a quantum */
    pl->a_max = a_max;
    pl->v_max = v_max;
    pl->left = 3;
}

static double plan_next(plan_t *pl)
{
    const double p = pl->p;
    if (pl->left-- <= 0) {
        const double r = uniform();
        pl->d2 = r < 0.3 ? pl->a_max : r < 0.6 ? -pl->a_max : (2.0 * uniform() - 1.0) * pl->a_max;
        pl->left = 30 + (int)(uniform() * 40.0);  /* as a planner's segments: 30 .. 70 */
    }
    /* stay in the int24 range: head back at full acceleration beyond 3 rad */
    if (p > 3.0) {
        pl->d2 = -pl->a_max;
    } else if (p < -3.0) {
        pl->d2 = pl->a_max;
    }
    double v = pl->v + pl->d2;
    if (v > pl->v_max) {
        v = pl->v_max;
    } else if (v < -pl->v_max) {
        v = -pl->v_max;
    }
    pl->v = v;
    pl->p = p + v;
    return p;
}

/* Exact inversion of the servo model (host/cocontour/compensate.py): the
 * setpoint that brings the position to the next target in one step. */
typedef struct {
    zoh_t z;
    double p, v;
} inverter_t;

static void inverter_init(inverter_t *inv, double ts_s, double p0)
{
    inv->z = zoh_oracle(ts_s);
    inv->p = p0;
    inv->v = 0.0;
}

static double inverter_next(inverter_t *inv, double target)
{
    const zoh_t *z = &inv->z;
    const double u = (target - z->phi[0][0] * inv->p - z->phi[0][1] * inv->v) / z->gamma[0];
    const double v = z->phi[1][0] * inv->p + z->phi[1][1] * inv->v + z->gamma[1] * u;
    inv->p = target;
    inv->v = v;
    return u;
}

/* Valid plans: never a LIMIT, whatever is lost on the way. compensated:
 * the setpoints are the exact inverse of the plan (the desired joints are
 * the plan), else the plan itself. */
static void check_valid_plans(double accel_rad_s2, double vel_rad_s, uint32_t ts_us, double loss,
                              int samples, bool compensated)
{
    const double ts_s = ts_us * 1e-6;
    const double a_max = accel_rad_s2 * ts_s * ts_s;
    /* plan velocity bound: the limit if there is one, else 0.1 rad/s to stay in range */
    const double v_max = (vel_rad_s > 0.0 ? vel_rad_s : 0.1) * ts_s;
    start(accel_rad_s2, vel_rad_s, ts_us, 0);
    plan_t pl[2];
    inverter_t inv[2];
    plan_init(&pl[0], a_max, v_max);
    plan_init(&pl[1], a_max, v_max);
    double u[2];
    for (int j = 0; j < 2; j++) {
        u[j] = plan_next(&pl[j]);  /* the first setpoint: where the plan starts, at rest */
        inverter_init(&inv[j], ts_s, u[j]);
        (void)inverter_next(&inv[j], u[j]);  /* y_1 = u_0 */
    }
    int lost = 0;
    double max_step = 0.0;
    for (int k = 0; k < samples; k++) {
        if (k > 0) {
            for (int j = 0; j < 2; j++) {
                const double q = plan_next(&pl[j]);
                const double next = compensated ? inverter_next(&inv[j], q) : q;
                max_step = fmax(max_step, fabs(next - u[j]));
                u[j] = next;
            }
        }
        if (k == 0 || uniform() >= loss) {
            rx_setpoint_raw(raw_of(u[0]), raw_of(u[1]), counter_of(k));
        } else {
            lost++;
        }
        if (k == 0 || uniform() >= loss) {
            rx_sync(counter_of(k));
        } else {
            lost++;
        }
        drain();
    }
    CHECK_MSG(n.counters.setpoint_limit == 0,
              "a_lim %g, v_lim %g, Ts %u us, loss %g, %s: %u of %d refused", accel_rad_s2,
              vel_rad_s, (unsigned)ts_us, loss, compensated ? "compensated" : "as planned",
              (unsigned)n.counters.setpoint_limit, samples);
    /* the allowance for a lost setpoint covers these plans' setpoint steps */
    CHECK_MSG(loss == 0.0 || max_step <= NODE_LIMIT_HOLD_STEP_RAD, "largest setpoint step %g rad",
              max_step);
    CHECK(loss == 0.0 ? n.counters.missed == 0 : lost > 0 && n.counters.missed > 0);
    CHECK(!node_in_fault(&n));
}

static void test_valid_plans_pass(void)
{
    lcg_state = 2024u;
    for (int c = 0; c < 2; c++) {
        const bool comp = c == 1;
        check_valid_plans(0.63, 0.0, 1000, 0.0, 20000, comp);
        check_valid_plans(0.63, 0.4, 1000, 0.0, 20000, comp);
        check_valid_plans(0.63, 0.0, 1000, 0.01, 20000, comp);  /* setpoints and SYNCs lost */
        check_valid_plans(0.63, 0.0, 1000, 0.05, 20000, comp);
        check_valid_plans(0.63, 0.05, 1000, 0.05, 20000, comp);
        check_valid_plans(0.63, 0.0, 250, 0.0, 20000, comp);  /* A = 0.08 q: rounding rules */
        /* compensated, these step by up to 0.05 rad: beyond the allowance for a hold */
        check_valid_plans(100.0, 0.5, 1000, comp ? 0.0 : 0.01, 20000, comp);
        check_valid_plans(0.01, 0.0, 2000, 0.0, 5000, comp);  /* the longest Ts of the gains */
    }
}

/* Hold the servo at rest at p (raw) for 600 cycles from cycle *k. */
static void settle(int *k, int32_t p1, int32_t p2)
{
    for (int i = 0; i < 600; i++, (*k)++) {
        CHECK(!cycle_raw(*k, p1, p2));
    }
}

/* The threshold at stride 1 at rest: the predicted position moves by Gamma1
 * times the step, against (A + 2 q) (sum |g| = 1 here): 0.9136 mrad. */
static void test_step_threshold(void)
{
    start(0.63, 0.0, 1000, 0);
    const double threshold = (0.63e-6 + 2.0 * Q) * (1.0 + NODE_LIMIT_SLACK) / n.servo[0].gamma[0];
    CHECK_MSG(fabs(threshold - 0.9136e-3) < 1e-6, "%g", threshold);
    int k = 0;
    settle(&k, 1000, -2000);
    CHECK(!cycle_raw(k++, 1000, -2000 + raw_of(0.995 * threshold)));
    CHECK_EQ(n.counters.setpoint_limit, 0);

    start(0.63, 0.0, 1000, 0);
    k = 0;
    settle(&k, 1000, -2000);
    CHECK(cycle_raw(k++, 1000, -2000 + raw_of(1.005 * threshold)));
    proto_feedback_t fb;
    CHECK(feedback(&fb) &&
          fb.status == (PROTO_STATUS_MISSED | PROTO_STATUS_REJECTED | PROTO_STATUS_LIMIT));
    proto_emcy_t e;
    CHECK(emcy(&e) && e.code == 0xFF01 && e.error_register == 0x81 && e.joint == 1 &&
          e.sync_counter == counter_of(k - 2));
    CHECK_EQ(n.counters.setpoint_limit, 1);
    CHECK_EQ(n.counters.rejected, 1);
    CHECK_EQ(n.counters.missed, 1);
    CHECK_EQ(n.error_register, 0x81);
    CHECK(!node_in_fault(&n));
    /* a jump of 0.1 rad is refused too, on joint 0 now; no second EMCY in the run */
    CHECK(cycle_raw(k++, 1000 + 200000, -2000));
    CHECK(find(0x081) == NULL);
    CHECK(feedback(&fb) && (fb.status & PROTO_STATUS_LIMIT));
    /* back where it is held: accepted, and the error reset follows */
    CHECK(!cycle_raw(k++, 1000, -2000));
    CHECK(emcy(&e) && e.code == 0x0000 && e.error_register == 0 && e.joint == 0xFF);
    CHECK(feedback(&fb) && fb.status == 0);
    CHECK_EQ(n.error_register, 0);
    CHECK(n.applied_rad[0] == proto_position_decode(1000));
}

/* After a lost setpoint (a hold) the bound widens by the hold weight times
 * the allowance, which decays; a step of 6 mrad is still refused right
 * after one loss, and the bound is the tight one again a second later. */
static void test_step_after_a_loss(void)
{
    start(0.63, 0.0, 1000, 0);
    const double a = 0.63e-6, g1 = n.servo[0].gamma[0];
    CHECK_MSG(fabs(n.limit.hold_accel_rad[0] / NODE_LIMIT_HOLD_STEP_RAD - 7.219e-3) < 1e-5, "%g",
              n.limit.hold_accel_rad[0]);
    CHECK_MSG(fabs(n.limit.hold_decay - 0.98428) < 1e-5, "%g", n.limit.hold_decay);
    int k = 0;
    settle(&k, 0, 0);
    rx_sync(counter_of(k++));  /* no setpoint: a hold */
    drain();
    CHECK(limit_hold_weight(&n.limit) == 1.0);
    const double w1 = limit_hold_weight(&n.limit);
    const double wide =
        ((a + 2.0 * Q) + w1 * n.limit.hold_accel_rad[0]) * (1.0 + NODE_LIMIT_SLACK) / g1;
    CHECK_MSG(wide > 4.9e-3 && wide < 5.0e-3, "%g", wide);
    CHECK(!cycle_raw(k++, 0, raw_of(0.99 * wide)));
    CHECK(cycle_raw(k++, 0, raw_of(0.99 * wide + 6e-3)));
    CHECK_EQ(n.counters.setpoint_limit, 1);
    /* a lost SYNC counts three times: its step is skipped (1), and the next
     * SYNC holds the setpoint of two plan samples before (2) */
    start(0.63, 0.0, 1000, 0);
    k = 0;
    settle(&k, 0, 0);
    rx_setpoint_raw(0, 0, counter_of(k++));  /* its SYNC is lost */
    CHECK(!cycle_raw(k++, 0, 0));
    CHECK_EQ(n.counters.sync_gaps, 1);
    const double w = limit_hold_weight(&n.limit);
    CHECK_MSG(w > 2.9 && w < 3.0, "%g", w);
    for (int i = 0; i < 1000; i++) {
        CHECK(!cycle_raw(k++, 0, 0));
    }
    CHECK(limit_hold_weight(&n.limit) < 1e-6);
    CHECK(cycle_raw(k++, 0, raw_of(1.0e-3)));  /* the tight bound again: 0.91 mrad */
}

/* Sustained acceleration: a compensated plan at 0.66 rad/s^2 is caught by the
 * strided test, which stride 1 alone could not; at 0.63 never. */
static void test_sustained_acceleration(void)
{
    for (int c = 0; c < 2; c++) {
        const double a = c == 0 ? 0.66 : 0.63;
        start(0.63, 0.0, 1000, 0);
        inverter_t inv;
        inverter_init(&inv, 1e-3, 0.1);
        (void)inverter_next(&inv, 0.1);
        int refused_at = -1;
        CHECK(!cycle_raw(0, raw_of(0.1), 0));
        for (int k = 1; k < 2000 && refused_at < 0; k++) {
            const double t = (k - 1) * 1e-3;
            if (cycle_raw(k, raw_of(inverter_next(&inv, 0.1 + 0.5 * a * t * t)), 0)) {
                refused_at = k;
            }
        }
        if (c == 0) {
            /* stride 9 guarantees it by sample 20: 81 (0.66 - 0.63) > 2 q gain */
            CHECK_MSG(refused_at >= 3 && refused_at <= 22, "refused at sample %d", refused_at);
            proto_emcy_t e;
            CHECK(emcy(&e) && e.code == 0xFF01 && e.joint == 0);
        } else {
            CHECK_MSG(refused_at < 0, "refused at sample %d", refused_at);
        }
    }
}

/* Velocity: the first difference of the predicted positions at every
 * stride up to 20; none without a velocity limit. */
static void test_velocity(void)
{
    for (int c = 0; c < 2; c++) {
        const double v = c == 0 ? 0.5003 : 0.5;
        start(1e6, 0.5, 1000, 0);
        inverter_t inv;
        inverter_init(&inv, 1e-3, 0.3);
        (void)inverter_next(&inv, 0.3);
        int refused_at = -1;
        CHECK(!cycle_raw(0, 0, raw_of(0.3)));
        for (int k = 1; k < 200 && refused_at < 0; k++) {
            if (cycle_raw(k, 0, raw_of(inverter_next(&inv, 0.3 + v * 1e-3 * (k - 1))))) {
                refused_at = k;
            }
        }
        if (c == 0) {
            CHECK_MSG(refused_at >= 2 && refused_at <= 21, "refused at sample %d", refused_at);
            proto_emcy_t e;
            CHECK(emcy(&e) && e.code == 0xFF02 && e.error_register == 0x81 && e.joint == 1);
        } else {
            CHECK_MSG(refused_at < 0, "refused at sample %d", refused_at);
        }
    }
    /* no velocity limit (0): any speed the acceleration allows */
    start(0.63, 0.0, 1000, 0);
    inverter_t inv;
    inverter_init(&inv, 1e-3, -0.4);
    (void)inverter_next(&inv, -0.4);
    bool any = cycle_raw(0, raw_of(-0.4), 0);
    for (int k = 1; k < 1500; k++) {
        const double t = (k - 1) * 1e-3;
        any = any || cycle_raw(k, raw_of(inverter_next(&inv, -0.4 + 0.5 * 0.6 * t * t)), 0);
    }
    CHECK(!any);  /* 0.9 rad/s at the end */
}

/*
 * The node against an oracle that keeps its own servo (zoh_oracle), its own
 * position history and hold count, and applies node.h's formulas: random
 * compensated plans slightly beyond both limits, with small jumps and lost
 * setpoints. Decisions within 1e-9 (relative) of a threshold are not
 * compared.
 */
static void test_against_oracle(void)
{
    enum { N = 8000, H = 20, W = 2048 };
    static double pos[N + 1][2];  /* oracle servo position after step i (pos[0] = y_0) */
    static bool hold[N];
    lcg_state = 77u;
    const double ts_s = 1e-3;
    const double a_lim = 0.63 * ts_s * ts_s, v_lim = 0.3 * ts_s;
    start(0.63, 0.3, 1000, 0);
    const zoh_t z = zoh_oracle(ts_s);
    /* the oracle's per-hold allowances: its own pulse response */
    double g[W + 2 * H];
    {
        double p = 0.0, v = 0.0;
        for (int i = 0; i < W + 2 * H; i++) {
            const double u = i == 0 ? 1.0 : 0.0;
            const double np = z.phi[0][0] * p + z.phi[0][1] * v + z.gamma[0] * u;
            v = z.phi[1][0] * p + z.phi[1][1] * v + z.gamma[1] * u;
            p = np;
            g[i] = p;
        }
    }
    /* hold decay: sqrt of the largest pole, from the characteristic polynomial */
    const double tr = z.phi[0][0] + z.phi[1][1];
    const double det = z.phi[0][0] * z.phi[1][1] - z.phi[0][1] * z.phi[1][0];
    const double r = sqrt(tr / 2.0 + sqrt(tr * tr / 4.0 - det));  /* real poles here */
    double c2[H + 1], c1[H + 1];
    for (int s = 1; s <= H; s++) {
        c2[s] = c1[s] = 0.0;
        for (int a = 0; a < W; a++) {  /* max over a of the tail from a, over r^a */
            double t2 = 0.0, t1 = 0.0;
            for (int i = a; i < W; i++) {
                const double b = i >= s ? g[i - s] : 0.0, c = i >= 2 * s ? g[i - 2 * s] : 0.0;
                t2 += fabs(g[i] - 2.0 * b + c);
                t1 += fabs(g[i] - b);
            }
            c2[s] = fmax(c2[s], t2 / pow(r, a));
            c1[s] = fmax(c1[s], t1 / pow(r, a));
        }
    }
    double weight = 0.0;
    int last_applied = 0;  /* cycle of the last applied setpoint */
    plan_t pl[2];
    inverter_t inv[2];
    plan_init(&pl[0], 1.05 * a_lim, 1.05 * v_lim);  /* beyond both limits at times */
    plan_init(&pl[1], 1.02 * a_lim, 1.03 * v_lim);
    double sp[2], sv[2] = {0.0, 0.0}, applied[2];
    int compared = 0, agreed = 0, refusals = 0, close = 0, holds_seen = 0;
    int steps = 0;  /* oracle servo steps */
    for (int k = 0; k < N; k++) {
        double u[2];
        for (int j = 0; j < 2; j++) {
            const double q = plan_next(&pl[j]);
            if (k == 0) {
                inverter_init(&inv[j], ts_s, q);
                (void)inverter_next(&inv[j], q);
                u[j] = q;
            } else {
                u[j] = inverter_next(&inv[j], q);
            }
            if (uniform() < 0.01) {
                u[j] += (uniform() - 0.5) * 8e-3;  /* jumps up to 4 mrad */
            }
            u[j] = proto_position_decode(raw_of(u[j]));
        }
        const bool lose = k > 0 && uniform() < 0.003;
        bool refuse = false, near = false;
        if (k > 0 && !lose) {
            const double held = weight;
            for (int j = 0; j < 2; j++) {
                const double p = z.phi[0][0] * sp[j] + z.phi[0][1] * sv[j] + z.gamma[0] * u[j];
                const int have = steps + 1 < H ? steps + 1 : H;  /* positions kept */
                for (int s = 1; s <= 10 && 2 * s <= have; s++) {
                    const double d2 = p - 2.0 * pos[steps + 1 - s][j] + pos[steps + 1 - 2 * s][j];
                    const double bound =
                        (s * s * a_lim + 2.0 * Q + held * c2[s] * 1e-3) * (1.0 + 1e-6);
                    refuse = refuse || fabs(d2) > bound;
                    near = near || fabs(fabs(d2) - bound) < 1e-9 * bound;
                }
                for (int s = 1; s <= have; s++) {
                    const double d1 = p - pos[steps + 1 - s][j];
                    const double bound = (s * v_lim + Q + held * c1[s] * 1e-3) * (1.0 + 1e-6);
                    refuse = refuse || fabs(d1) > bound;
                    near = near || fabs(fabs(d1) - bound) < 1e-9 * bound;
                }
            }
        }
        bool refused = false;
        if (!lose) {
            const uint32_t before = n.counters.setpoint_limit;
            rx_setpoint_raw(raw_of(u[0]), raw_of(u[1]), counter_of(k));
            refused = n.counters.setpoint_limit != before;
        }
        rx_sync(counter_of(k));
        drain();
        if (k > 0 && !lose) {
            if (near) {
                close++;
            } else {
                compared++;
                agreed += refused == refuse;
            }
        }
        refusals += refused;
        /* the oracle's servo takes the step */
        const bool applied_new = !lose && !refused;
        for (int j = 0; j < 2; j++) {
            if (k == 0) {
                sp[j] = u[j];
                pos[0][j] = u[j];
                applied[j] = u[j];
            } else if (applied_new) {
                applied[j] = u[j];
            }
            const double np = z.phi[0][0] * sp[j] + z.phi[0][1] * sv[j] + z.gamma[0] * applied[j];
            sv[j] = z.phi[1][0] * sp[j] + z.phi[1][1] * sv[j] + z.gamma[1] * applied[j];
            sp[j] = np;
            pos[steps + 1][j] = np;
        }
        hold[steps] = k > 0 && !applied_new;
        holds_seen += hold[steps];
        if (!hold[steps]) {
            last_applied = k;
        }
        /* a hold widens only for a lost setpoint, not a refused one */
        weight = r * weight + (hold[steps] && lose ? (double)(k - last_applied) : 0.0);
        steps++;
        /* the node's servo is where the oracle's is */
        CHECK_MSG(fabs(servo_position_rad(&n.servo[0]) - sp[0]) < 1e-12, "k %d", k);
    }
    CHECK_EQ(agreed, compared);
    CHECK_MSG(compared > N / 2 && refusals > 30 && refusals < N / 4 && close < 10 &&
                  holds_seen > 20,
              "%d compared, %d refused, %d too close to call, %d holds", compared, refusals, close,
              holds_seen);
}

/* The servo's largest second difference over the SYNCs since track_start(),
 * per Ts^2: its applied acceleration, rad/s^2 (joint 1). */
static double track_pos[3];
static int track_n;
static double track_max;

static void track_start(void)
{
    track_n = 0;
    track_max = 0.0;
}

static void track(void)
{
    track_pos[0] = track_pos[1];
    track_pos[1] = track_pos[2];
    track_pos[2] = servo_position_rad(&n.servo[0]);
    if (++track_n >= 3) {
        track_max = fmax(track_max, fabs(track_pos[2] - 2.0 * track_pos[1] + track_pos[0]) / 1e-6);
    }
}

/* cycle_raw() and track() */
static bool tracked(int k, int32_t j1, int32_t j2)
{
    const bool refused = cycle_raw(k, j1, j2);
    track();
    return refused;
}

/*
 * Issue 15: an NMT start from another sender (to all nodes or to this
 * one, also after a reset communication), then a setpoint 50 mrad from the
 * servo with a correct CRC, as the first or the second setpoint after the
 * start. NMT start keeps what the rule knows of the servo's motion: the
 * far setpoint is refused (EMCY 0xFF01), and the servo's acceleration never
 * goes beyond the limit (it went to 89 rad/s^2 when the start emptied the
 * history). The host's plan then goes on.
 */
static void test_rogue_nmt_start(void)
{
    for (int variant = 0; variant < 4; variant++) {
        start(0.63, 0.0, 1000, 0);
        track_start();
        int k = 0;
        for (; k < 30; k++) {
            CHECK(!tracked(k, 100000, -100000));  /* at rest at 0.05 rad */
        }
        if (variant == 2) {
            rx_nmt(PROTO_NMT_RESET_COMMUNICATION, 0);
        }
        rx_nmt(PROTO_NMT_START, variant == 1 ? 1 : 0);
        drain();
        CHECK_EQ(node_nmt_state(&n), PROTO_STATE_OPERATIONAL);
        CHECK_EQ(limit_history_count(&n.limit), 20);  /* kept */
        if (variant == 3) {  /* a first one where the servo is, then the far one */
            CHECK(!tracked(0, 100000, -100000));
            k = 1;
        } else {
            k = 0;  /* any counter goes before the first SYNC since NMT start */
        }
        const uint32_t emcys = n.counters.emcy_sent;
        CHECK_MSG(tracked(k, 200000, -100000), "variant %d", variant);  /* +50 mrad */
        CHECK_EQ(n.counters.setpoint_limit, 1);
        CHECK_EQ(n.counters.emcy_sent, emcys + 1);
        proto_emcy_t e;
        CHECK(emcy(&e) && e.code == PROTO_EMCY_SETPOINT_ACCEL && e.joint == 0);
        CHECK(!tracked(k + 1, 100000, -100000));  /* the host's plan goes on */
        for (int i = 0; i < 30; i++) {
            CHECK(tracked(k + 2 + i, 200000, -100000));  /* the rogue keeps trying */
        }
        CHECK_MSG(track_max <= 0.63 * (1.0 + 1e-6) + 2.0 * Q / 1e-6, "variant %d: %g rad/s^2",
                  variant, track_max);
    }
}

/*
 * Issue 15: the host's SYNC repeated (the same counter again), or an older
 * one, then a setpoint 1.5 mrad from the servo at rest: a duplicate or an
 * out-of-order SYNC is no new sample and no run of lost SYNCs (it widened
 * the lost-frame allowance to 2.2 mrad): rejected (sync_stale, REJECTED in
 * the next feedback), no servo step, no TPDO; the step is refused.
 */
static void test_duplicate_sync(void)
{
    for (int variant = 0; variant < 3; variant++) {
        start(0.63, 0.0, 1000, 0);
        track_start();
        int k = 0;
        for (; k < 30; k++) {
            CHECK(!tracked(k, 100000, -100000));
        }
        const double before = servo_position_rad(&n.servo[0]);
        const double w = limit_hold_weight(&n.limit);
        const uint32_t syncs = n.counters.syncs;
        /* the last counter again, the one before it, one 121 ahead (= 119 behind) */
        const int back[3] = {k - 1, k - 2, k + 120};
        rx_sync(counter_of(back[variant]));
        drain();
        CHECK_EQ(n_out, 0);  /* no TPDO */
        CHECK_EQ(n.counters.sync_stale, 1);
        CHECK_EQ(n.counters.syncs, syncs);
        CHECK(servo_position_rad(&n.servo[0]) == before);
        CHECK(limit_hold_weight(&n.limit) == w);
        CHECK_MSG(tracked(k, 103000, -100000), "variant %d", variant);  /* +1.5 mrad */
        proto_feedback_t fb;
        CHECK(feedback(&fb) &&
              fb.status == (PROTO_STATUS_REJECTED | PROTO_STATUS_LIMIT | PROTO_STATUS_MISSED));
        CHECK(!tracked(k + 1, 100000, -100000));
        CHECK_MSG(track_max <= 0.63 * (1.0 + 1e-6) + 2.0 * Q / 1e-6, "%g rad/s^2", track_max);
    }
    /* ahead by up to 0x1019 / 2 = 120 the SYNCs between are lost ones */
    start(0.63, 0.0, 1000, 0);
    for (int k = 0; k < 30; k++) {
        CHECK(!cycle_raw(k, 100000, -100000));
    }
    rx_sync(counter_of(29 + 120));
    CHECK_EQ(n.counters.sync_stale, 0);
    CHECK_EQ(n.counters.sync_gaps, 1);
    CHECK(limit_hold_weight(&n.limit) > 50.0);
}

void test_limits(void)
{
    test_valid_plans_pass();
    test_step_threshold();
    test_step_after_a_loss();
    test_sustained_acceleration();
    test_velocity();
    test_against_oracle();
    test_rogue_nmt_start();
    test_duplicate_sync();
}
