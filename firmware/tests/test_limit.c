/*
 * test_limit.c - the limit rule of limit.h by itself, against cases
 * computed by hand: its derivation (a first-order servo whose allowances
 * follow from geometric series), its verdicts (histories at rest, at a
 * constant acceleration beyond only the tenth stride's bound and a
 * constant velocity beyond only the twentieth), the hold weight's growth
 * and decay, and the history ring across wraps. The rule in the node,
 * against an independent oracle and random plans: test_limits.c.
 */
#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "check.h"
#include "limit.h"
#include "servo.h"

/*
 * A servo built by hand for limit_init(): a first-order lag, p' = a p +
 * (1 - a) u (velocity unused), a = 0.81. Its pulse response is
 * g_n = (1 - a) a^n, so G = max(1, sum g) = 1, the largest pole is a and
 * r = sqrt(a) = 0.9; by the geometric series T_s(0) = 2 (1 - a^s) (2 - a^s)
 * for the second differences and 2 (1 - a^s) for the first, and for s <= 3
 * these are the maxima over a of T_s(a) / r^a (the later tails shrink
 * faster than r^a), so K_s D and K'_s D are those times 1 mrad.
 */
#define LAG_A 0.81

static servo_t lag_servo(void)
{
    servo_t s;
    memset(&s, 0, sizeof(s));
    s.phi[0][0] = LAG_A;
    s.gamma[0] = 1.0 - LAG_A;
    return s;
}

/* Servos that are only positions, for limit_seat()/limit_step(), and a probe
 * whose predicted position is the setpoint itself (Phi = 0, gamma1 = 1),
 * for limit_check(): p = u. */
static void set_positions(servo_t sv[2], double p1, double p2)
{
    memset(sv, 0, 2 * sizeof(*sv));
    sv[0].position_rad = p1;
    sv[1].position_rad = p2;
}

static limit_verdict_t check_u(const limit_t *l, double u1, double u2, uint8_t *joint)
{
    servo_t probe[2];
    memset(probe, 0, sizeof(probe));
    probe[0].gamma[0] = probe[1].gamma[0] = 1.0;
    const double u[2] = {u1, u2};
    *joint = 0xAA;
    return limit_check(l, probe, u, joint);
}

/* Record positions P_(count-1) .. P_0 = f(count - 1) .. f(0), oldest first. */
static void fill(limit_t *l, int count, double (*f)(int k))
{
    servo_t sv[2];
    limit_reset(l);
    for (int k = count - 1; k >= 0; k--) {
        set_positions(sv, f(k), -f(k));
        if (k == count - 1) {
            limit_seat(l, sv);
        } else {
            limit_step(l, sv, 0.0);
        }
    }
}

static double hand_accel; /* per step^2, for parabola() */
static double hand_vel;   /* per step, for line() */

static double at_rest(int k)
{
    (void)k;
    return 0.0;
}

/* x(t) = a t^2 / 2 at t = -k: the second difference of p = x(1) at stride s
 * against P_(s-1), P_(2s-1) is a s^2. */
static double parabola(int k)
{
    return 0.5 * hand_accel * (double)k * (double)k;
}

/* x(t) = v t at t = -k: the first difference of p = x(1) at stride s is s v. */
static double line(int k)
{
    return -hand_vel * (double)k;
}

static void test_limit_derivation(void)
{
    static limit_t l;
    const servo_t lag = lag_servo();
    const double accel[2] = {0.63, 0.63}, vel[2] = {0.5, 0.0};
    limit_init(&l, &lag, accel, vel, 1e-3);
    CHECK_NEAR(l.hold_decay, 0.9, 1e-15);
    CHECK_NEAR(l.response_gain, 1.0, 1e-12);
    for (uint32_t s = 1; s <= 3; s++) {
        const double as = pow(LAG_A, (double)s);
        CHECK_NEAR(l.hold_accel_rad[s - 1] / 1e-3, 2.0 * (1.0 - as) * (2.0 - as), 1e-12);
        CHECK_NEAR(l.hold_vel_rad[s - 1] / 1e-3, 2.0 * (1.0 - as), 1e-12);
    }
    /* (s^2 A + 2 q) G and (s V + q) G with A = 0.63e-6, V = 0.5e-3, G = 1 */
    CHECK_NEAR(l.accel_bound_rad[0][0], 1.63e-6, 1e-18);
    CHECK_NEAR(l.accel_bound_rad[1][9], 64.0e-6, 1e-18);
    CHECK_NEAR(l.vel_bound_rad[0][19], 10.0005e-3, 1e-15);
    CHECK(l.vel_limited[0] && !l.vel_limited[1]);
    CHECK_EQ(limit_history_count(&l), 0);
    CHECK(limit_hold_weight(&l) == 0.0);
}

static void test_limit_verdicts(void)
{
    static limit_t l, lv;
    const servo_t lag = lag_servo();
    const double accel[2] = {0.63, 0.63}, none[2] = {0.0, 0.0}, vel[2] = {0.5, 0.5};
    limit_init(&l, &lag, accel, none, 1e-3);
    limit_init(&lv, &lag, accel, vel, 1e-3);
    uint8_t joint;

    /* no history: nothing to compare with */
    CHECK_EQ(check_u(&l, 1.0, -1.0, &joint), LIMIT_OK);
    CHECK_EQ(joint, 0xAA);  /* untouched */

    /* one position: no second difference yet; the first at stride 1,
     * (V + q)(1 + 1e-6) = 0.5005005 mrad */
    fill(&lv, 1, at_rest);
    CHECK_EQ(check_u(&lv, 0.5005e-3, -0.5005e-3, &joint), LIMIT_OK);
    CHECK_EQ(check_u(&lv, 0.0, 0.5006e-3, &joint), LIMIT_VEL);
    CHECK_EQ(joint, 1);
    CHECK_EQ(check_u(&l, 0.0, 5e-3, &joint), LIMIT_OK);  /* no velocity limit */

    /* at rest, 20 positions: stride 1 allows (A + 2 q)(1 + 1e-6) = 1.6300016 urad */
    fill(&l, 20, at_rest);
    CHECK_EQ(check_u(&l, 1.6300e-6, -1.6300e-6, &joint), LIMIT_OK);
    CHECK_EQ(check_u(&l, 1.6301e-6, 0.0, &joint), LIMIT_ACCEL);
    CHECK_EQ(joint, 0);
    CHECK_EQ(check_u(&l, 0.0, -1.6301e-6, &joint), LIMIT_ACCEL);
    CHECK_EQ(joint, 1);

    /* a constant acceleration of 0.641e-6 per step^2 (0.641 rad/s^2): within
     * (s^2 A + 2 q) for s <= 9 (81 * 0.641 = 51.92 < 52.03 urad), beyond it at
     * s = 10 (64.1 > 64.000064 urad), so only the tenth stride catches it,
     * and it needs P_19 */
    hand_accel = 0.641e-6;
    fill(&l, 19, parabola);
    CHECK_EQ(check_u(&l, 0.5 * hand_accel, -0.5 * hand_accel, &joint), LIMIT_OK);
    fill(&l, 20, parabola);
    CHECK_EQ(check_u(&l, 0.5 * hand_accel, 0.0, &joint), LIMIT_ACCEL);
    hand_accel = 0.6399e-6;  /* 64 - 0.01 urad at s = 10 */
    fill(&l, 20, parabola);
    CHECK_EQ(check_u(&l, 0.5 * hand_accel, -0.5 * hand_accel, &joint), LIMIT_OK);

    /* a constant velocity of 0.500026 mrad per step: within (s V + q) for
     * s <= 19 (9.500494 < 9.5005095 mrad), beyond it at s = 20
     * (10.00052 > 10.0005100 mrad) */
    hand_vel = 0.500026e-3;
    fill(&lv, 19, line);
    CHECK_EQ(check_u(&lv, hand_vel, -hand_vel, &joint), LIMIT_OK);
    fill(&lv, 20, line);
    CHECK_EQ(check_u(&lv, hand_vel, -hand_vel, &joint), LIMIT_VEL);
    CHECK_EQ(joint, 0);
    fill(&l, 20, line);
    CHECK_EQ(check_u(&l, hand_vel, -hand_vel, &joint), LIMIT_OK);  /* no velocity limit */
}

static void test_limit_hold_weight(void)
{
    static limit_t l;
    const servo_t lag = lag_servo();
    const double accel[2] = {0.63, 0.63}, none[2] = {0.0, 0.0};
    limit_init(&l, &lag, accel, none, 1e-3);
    uint8_t joint;
    fill(&l, 20, at_rest);
    /* one lost SYNC: w = 1; stride 1 now allows (A + 2 q) + K_1 D =
     * 1.63 urad + 0.4522 mrad = 0.45383 mrad (times 1 + 1e-6) */
    limit_lost_step(&l);
    CHECK_NEAR(limit_hold_weight(&l), 1.0, 1e-15);
    CHECK_EQ(limit_history_count(&l), 20);  /* nothing recorded */
    CHECK_EQ(check_u(&l, 0.4538e-3, 0.0, &joint), LIMIT_OK);
    CHECK_EQ(check_u(&l, 0.4539e-3, 0.0, &joint), LIMIT_ACCEL);
    /* a step holding a setpoint two plan samples old: w = 0.9 * 1 + 2 */
    servo_t sv[2];
    set_positions(sv, 0.0, 0.0);
    limit_step(&l, sv, 2.0);
    CHECK_NEAR(limit_hold_weight(&l), 2.9, 1e-15);
    /* then ten steps with new setpoints: w = 2.9 * 0.9^10 = 1.0111675 */
    for (int i = 0; i < 10; i++) {
        limit_step(&l, sv, 0.0);
    }
    CHECK_NEAR(limit_hold_weight(&l), 1.0111674763, 1e-9);
    /* a reset clears w and the history */
    limit_reset(&l);
    CHECK(limit_hold_weight(&l) == 0.0);
    CHECK_EQ(limit_history_count(&l), 0);
}

/* The history is a ring written twice: P_s is right across every wrap. */
static void test_limit_history(void)
{
    static limit_t l;
    const servo_t lag = lag_servo();
    const double accel[2] = {0.63, 0.63}, none[2] = {0.0, 0.0};
    limit_init(&l, &lag, accel, none, 1e-3);
    servo_t sv[2];
    bool ok = true;
    for (int k = 0; k < 3 * (int)LIMIT_HISTORY + 7; k++) {
        set_positions(sv, (double)k, -(double)k);
        if (k == 0) {
            limit_seat(&l, sv);
        } else {
            limit_step(&l, sv, 0.0);
        }
        const uint32_t count = limit_history_count(&l);
        ok = ok && count == (k + 1 < (int)LIMIT_HISTORY ? (uint32_t)(k + 1) : LIMIT_HISTORY);
        for (uint32_t s = 0; s < count; s++) {
            ok = ok && limit_history_at(&l, s, 0) == (double)(k - (int)s) &&
                 limit_history_at(&l, s, 1) == -(double)(k - (int)s);
        }
    }
    CHECK(ok);
}

void test_limit(void)
{
    test_limit_derivation();
    test_limit_verdicts();
    test_limit_hold_weight();
    test_limit_history();
}
