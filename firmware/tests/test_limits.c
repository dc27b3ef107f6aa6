/*
 * test_limits.c - the setpoint joint limit rule (node.h): valid plans are
 * never refused (random plans at the limits, the worst case of rounding,
 * lost setpoints and SYNCs, a short Ts); steps and sustained excess are;
 * the node agrees with the plain stride formula (an independent oracle)
 * wherever the last 20 setpoints were applied; LIMIT, EMCY 0xFF01/0xFF02
 * once per run and the error reset after it.
 */
#include <math.h>
#include <string.h>

#include "check.h"
#include "node_harness.h"

#define Q PROTO_POSITION_RAD_PER_LSB
#define SLACK (1.0 + NODE_LIMIT_SLACK)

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

/* A random plan with |second difference| <= A and |first difference| <= V
 * (rad per sample, before rounding): piecewise-constant accelerations drawn
 * in [-A, A], often exactly +-A, velocity clamped to +-V. */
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
}

static double plan_next(plan_t *pl)
{
    const double p = pl->p;
    if (pl->left-- <= 0) {
        const double r = uniform();
        pl->d2 = r < 0.3 ? pl->a_max : r < 0.6 ? -pl->a_max : (2.0 * uniform() - 1.0) * pl->a_max;
        pl->left = (int)(uniform() * 40.0);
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

/* Valid plans: never a LIMIT, whatever is lost on the way. */
static void check_valid_plans(double accel_rad_s2, double vel_rad_s, uint32_t ts_us,
                              double loss, int samples)
{
    const double ts_s = ts_us * 1e-6;
    const double a_max = accel_rad_s2 * ts_s * ts_s;
    /* plan velocity bound: the limit if there is one, else 0.1 rad/s to stay in range */
    const double v_max = (vel_rad_s > 0.0 ? vel_rad_s : 0.1) * ts_s;
    start(accel_rad_s2, vel_rad_s, ts_us, 0);
    plan_t pl[2];
    plan_init(&pl[0], a_max, v_max);
    plan_init(&pl[1], a_max, v_max);
    int lost = 0;
    for (int k = 0; k < samples; k++) {
        const int32_t j1 = raw_of(plan_next(&pl[0]));
        const int32_t j2 = raw_of(plan_next(&pl[1]));
        if (uniform() >= loss) {
            rx_setpoint_raw(j1, j2, counter_of(k));
        } else {
            lost++;
        }
        if (uniform() >= loss) {
            rx_sync(counter_of(k));
        } else {
            lost++;
        }
        drain();
    }
    CHECK_MSG(n.counters.setpoint_limit == 0,
              "a_lim %g, v_lim %g, Ts %u us, loss %g: %u of %d refused", accel_rad_s2, vel_rad_s,
              (unsigned)ts_us, loss, (unsigned)n.counters.setpoint_limit, samples);
    CHECK(loss == 0.0 ? n.counters.missed == 0 : lost > 0 && n.counters.missed > 0);
    CHECK(!node_in_fault(&n));
}

static void test_valid_plans_pass(void)
{
    lcg_state = 2024u;
    check_valid_plans(0.63, 0.0, 1000, 0.0, 20000);
    check_valid_plans(0.63, 0.4, 1000, 0.0, 20000);
    check_valid_plans(0.63, 0.0, 1000, 0.02, 20000);  /* setpoints and SYNCs lost */
    check_valid_plans(0.63, 0.05, 1000, 0.05, 20000);
    check_valid_plans(0.63, 0.0, 250, 0.0, 20000);    /* A = 0.08 q: rounding rules */
    check_valid_plans(100.0, 2.0, 1000, 0.01, 20000);
    check_valid_plans(0.01, 0.0, 10000, 0.0, 5000);
}

/*
 * The worst case of rounding, built by hand: A = 1.0004 q (a_lim 0.5002
 * rad/s^2 at 1 ms), plan -0.4999 q, 0.4999 q, 2.5001 q (second difference
 * exactly A) rounds to 0, 0, 3: a second difference of A + 1.9996 q, within
 * A + 2 q. One quantum more is refused.
 */
static void test_worst_case_rounding(void)
{
    const double a_lim = 1.0004 * Q / 1e-6;
    const double p[3] = {-0.4999 * Q, 0.4999 * Q, 0.0};
    const double p2 = 2.0 * p[1] - p[0] + a_lim * 1e-6;
    CHECK(raw_of(p[0]) == 0 && raw_of(p[1]) == 0 && raw_of(p2) == 3);
    start(a_lim, 0.0, 1000, 0);
    CHECK(!cycle_raw(0, raw_of(p[0]), 0));
    CHECK(!cycle_raw(1, raw_of(p[1]), 0));
    CHECK(!cycle_raw(2, raw_of(p2), 0));
    start(a_lim, 0.0, 1000, 0);
    CHECK(!cycle_raw(0, 0, 0));
    CHECK(!cycle_raw(1, 0, 0));
    CHECK(cycle_raw(2, 4, 0));
}

/* The threshold of stride 1 exactly: (A + 2 q)(1 + 1e-6) off the line. */
static void test_step_threshold(void)
{
    /* defaults: A = 0.63e-6 rad = 1.26 q, so 3 quanta off the line pass, 4 do not */
    start(0.63, 0.0, 1000, 0);
    const int32_t v = 300;  /* quanta per sample: 0.15 rad/s */
    int k = 0;
    for (; k < 30; k++) {
        CHECK(!cycle_raw(k, 1000 + v * k, -2000 - v * k));
    }
    CHECK(!cycle_raw(k, 1000 + v * k + 3, -2000 - v * k));
    CHECK_EQ(n.counters.setpoint_limit, 0);

    start(0.63, 0.0, 1000, 0);
    for (k = 0; k < 30; k++) {
        CHECK(!cycle_raw(k, 1000 + v * k, -2000 - v * k));
    }
    CHECK(cycle_raw(k, 1000 + v * k, -2000 - v * k - 4));
    proto_feedback_t fb;
    CHECK(feedback(&fb) && fb.status == (PROTO_STATUS_MISSED | PROTO_STATUS_REJECTED |
                                         PROTO_STATUS_LIMIT));
    proto_emcy_t e;
    CHECK(emcy(&e) && e.code == 0xFF01 && e.error_register == 0x81 && e.joint == 1 &&
          e.sync_counter == counter_of(k - 1));
    CHECK_EQ(n.counters.setpoint_limit, 1);
    CHECK_EQ(n.counters.rejected, 1);
    CHECK_EQ(n.counters.missed, 1);
    CHECK_EQ(n.error_register, 0x81);
    CHECK(!node_in_fault(&n));
    /* a jump of 0.1 rad is refused too, on joint 0 now; no second EMCY in the run */
    k++;
    CHECK(cycle_raw(k, 1000 + v * k + 200000, -2000 - v * k));
    CHECK(find(0x081) == NULL);
    CHECK(feedback(&fb) && (fb.status & PROTO_STATUS_LIMIT));
    /* back on the plan (two samples on from the last applied one): accepted,
     * and the error reset follows because nothing else is wrong */
    k++;
    CHECK(!cycle_raw(k, 1000 + v * k, -2000 - v * k));
    CHECK(emcy(&e) && e.code == 0x0000 && e.error_register == 0 && e.joint == 0xFF);
    CHECK(feedback(&fb) && fb.status == 0);
    CHECK_EQ(n.error_register, 0);
    /* the servo held the last valid setpoint meanwhile, and follows again */
    CHECK(n.applied_rad[0] == proto_position_decode(1000 + v * k));
}

/* A step after a gap is caught through the earlier setpoints. */
static void test_step_after_gap(void)
{
    start(0.63, 0.0, 1000, 0);
    const int32_t v = -500;
    int k = 0;
    for (; k < 25; k++) {
        CHECK(!cycle_raw(k, v * k, 7));
    }
    rx_sync(counter_of(k));  /* no setpoint for k */
    drain();
    k++;
    /* a = 2, b = 1: bound 3 A + 3 q = 6.8 q; 20 off the line is refused, 6 is not */
    CHECK(cycle_raw(k, v * k + 20, 7));
    k++;
    CHECK(!cycle_raw(k, v * k, 7));  /* a = 3, b = 1 now: on the line passes */
    /* SYNC 28 lost: its setpoint is unused, the one for 29 is stale (the
     * latch expects 28), SYNC 29 is a gap of two. The setpoint for 30 is on
     * the line only if the index advanced by 2 there (by 1 it would look
     * like a velocity step of 3 v over a = 2). */
    k++;
    rx_setpoint_raw(v * k, 7, counter_of(k));
    k++;
    CHECK(!cycle_raw(k, v * k, 7));
    k++;
    CHECK(!cycle_raw(k, v * k, 7));
    CHECK_EQ(n.counters.setpoint_unused, 1);
    CHECK_EQ(n.counters.setpoint_stale, 1);
    CHECK_EQ(n.counters.sync_gaps, 1);
    CHECK_EQ(n.counters.setpoint_limit, 1);
    CHECK_EQ(n.counters.setpoint_accepted, 25 + 3);  /* 27, 28 (unused), 30 */
}

/* Sustained acceleration: 0.66 rad/s^2 is caught by the strided test, which
 * stride 1 alone (1.32 q against 3.26 q) could not; 0.63 never. */
static void test_sustained_acceleration(void)
{
    int refused_at = -1;
    start(0.63, 0.0, 1000, 0);
    for (int k = 0; k < 40 && refused_at < 0; k++) {
        const double t = k * 1e-3;
        if (cycle_raw(k, raw_of(0.1 + 0.5 * 0.66 * t * t), 0)) {
            refused_at = k;
        }
    }
    /* stride 9 guarantees it by sample 18: 1.32 s^2 - 2 > 1.26 s^2 + 2 */
    CHECK_MSG(refused_at >= 2 && refused_at <= 18, "refused at sample %d", refused_at);
    proto_emcy_t e;
    CHECK(emcy(&e) && e.code == 0xFF01 && e.joint == 0);
    /* which stride 1 alone would have let through */
    if (refused_at >= 2) {
        const double t0 = refused_at * 1e-3, t1 = t0 - 1e-3, t2 = t0 - 2e-3;
        const double d2 = (double)raw_of(0.1 + 0.33 * t0 * t0) - 2.0 * raw_of(0.1 + 0.33 * t1 * t1) +
                          raw_of(0.1 + 0.33 * t2 * t2);
        CHECK_MSG(fabs(d2) <= 0.63e-6 / Q + 2.0, "stride 1: %g quanta", d2);
    }

    start(0.63, 0.0, 1000, 0);
    bool any = false;
    for (int k = 0; k < 2000; k++) {  /* up to 1.26 rad/s, 1.36 rad */
        const double t = k * 1e-3;
        any = any || cycle_raw(k, 0, raw_of(-0.2 - 0.5 * 0.63 * t * t));
    }
    CHECK(!any);
}

/* Velocity: the first difference at every stride up to 20. */
static void test_velocity(void)
{
    /* 0.5 rad/s = 1000 q per sample, bound V + q = 1001 q: +1001 passes, +1002 does not */
    start(1e6, 0.5, 1000, 0);
    int k = 0;
    for (; k < 5; k++) {
        CHECK(!cycle_raw(k, 0, 1000 * k));
    }
    CHECK(!cycle_raw(k, 0, 1000 * k + 1));
    k++;
    CHECK(cycle_raw(k, 0, 1000 * (k - 1) + 1 + 1002));
    proto_emcy_t e;
    CHECK(emcy(&e) && e.code == 0xFF02 && e.error_register == 0x81 && e.joint == 1);

    /* a sustained 0.50006 rad/s (1000.12 q per sample) is within V + q at
     * stride 1, but stride 17 guarantees it is caught: 0.12 s > 2 */
    start(1e6, 0.5, 1000, 0);
    int refused_at = -1;
    for (k = 0; k < 40 && refused_at < 0; k++) {
        if (cycle_raw(k, raw_of(0.3 + 0.50006e-3 * k), 0)) {
            refused_at = k;
        }
    }
    CHECK_MSG(refused_at >= 1 && refused_at <= 17, "refused at sample %d", refused_at);
    CHECK(emcy(&e) && e.code == 0xFF02 && e.joint == 0);

    /* no velocity limit (0): any speed the acceleration allows */
    start(0.63, 0.0, 1000, 0);
    bool any = false;
    for (k = 0; k < 100; k++) {
        any = any || cycle_raw(k, 8000 * k - 400000, 0);  /* 4 rad/s */
    }
    CHECK(!any);
}

/* The node against the plain stride formula, wherever the last 20
 * setpoints were applied without gaps since NMT start. */
static void test_against_stride_oracle(void)
{
    enum { N = 6000 };
    static int32_t u[N][2];
    static bool applied[N];
    lcg_state = 77u;
    const double a_q = 0.63 * 1e-6 / Q;  /* A in quanta */
    const double v_q = 0.8 * 1e-3 / Q;
    start(0.63, 0.8, 1000, 0);
    plan_t pl[2];
    plan_init(&pl[0], 1.02 * 0.63e-6, 0.802e-3);  /* beyond both limits at times */
    plan_init(&pl[1], 1.01 * 0.63e-6, 0.801e-3);
    int compared = 0, agreed = 0, refusals = 0, compared_refusals = 0;
    for (int k = 0; k < N; k++) {
        for (int j = 0; j < 2; j++) {
            u[k][j] = raw_of(plan_next(&pl[j]));
            if (uniform() < 0.002) {
                u[k][j] += (int32_t)((uniform() - 0.5) * 20.0);  /* small jumps */
            }
        }
        bool gapless = true;
        for (int s = 1; s <= 20 && k - s >= 0; s++) {
            gapless = gapless && applied[k - s];
        }
        bool refuse = false;
        for (int j = 0; j < 2; j++) {
            for (int s = 1; s <= 10 && k - 2 * s >= 0; s++) {
                const double d2 = (double)u[k][j] - 2.0 * u[k - s][j] + u[k - 2 * s][j];
                refuse = refuse || fabs(d2) > (s * s * a_q + 2.0) * SLACK;
            }
            for (int s = 1; s <= 20 && k - s >= 0; s++) {
                const double d1 = (double)u[k][j] - u[k - s][j];
                refuse = refuse || fabs(d1) > (s * v_q + 1.0) * SLACK;
            }
        }
        const bool refused = cycle_raw(k, u[k][0], u[k][1]);
        applied[k] = !refused;
        refusals += refused;
        if (gapless) {
            compared++;
            agreed += refused == refuse;
            compared_refusals += refused;
        }
    }
    CHECK_EQ(agreed, compared);
    CHECK_MSG(compared > N / 5 && compared_refusals > 50 && refusals < N / 2,
              "%d compared, %d of them refused, %d refused in all", compared, compared_refusals,
              refusals);
}

/* NMT start begins a new plan: the history restarts (node.h says so). */
static void test_history_restarts_at_nmt_start(void)
{
    start(0.63, 0.0, 1000, 0);
    for (int k = 0; k < 30; k++) {
        CHECK(!cycle_raw(k, 100000, 100000));
    }
    CHECK_EQ(n.history_count, 20);
    rx_nmt(PROTO_NMT_START, 1);
    CHECK_EQ(n.history_count, 0);
    /* the first since NMT start has nothing to be compared with, the second
     * only the velocity limit (none here); from the third on, all */
    CHECK(!cycle_raw(0, -300000, 300000));
    CHECK(!cycle_raw(1, -300000 + 700, 300000));
    CHECK(!cycle_raw(2, -300000 + 1400, 300000));
    CHECK(cycle_raw(3, -300000 + 2100 + 4, 300000));
    CHECK_EQ(n.counters.setpoint_limit, 1);

    /* with a velocity limit, the second is checked against it */
    start(0.63, 0.5, 1000, 0);
    CHECK(!cycle_raw(0, 0, 0));
    CHECK(cycle_raw(1, 1002, 0));
}

void test_limits(void)
{
    test_valid_plans_pass();
    test_worst_case_rounding();
    test_step_threshold();
    test_step_after_gap();
    test_sustained_acceleration();
    test_velocity();
    test_against_stride_oracle();
    test_history_restarts_at_nmt_start();
}
