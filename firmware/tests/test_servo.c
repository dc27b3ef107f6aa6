/*
 * test_servo.c - the discrete servo against independent oracles:
 *  - the closed-form continuous step response of the second-order system,
 *    written with (zeta, omega_n), at the sample instants (a ZOH
 *    discretisation is exact for a step input);
 *  - Phi and Gamma from a scaling-and-squaring Taylor series of the
 *    augmented matrix expm([[A, B], [0, 0]] Ts), in long double.
 */
#include <errno.h>
#include <math.h>

#include "check.h"
#include "servo.h"

/* Unit step response from rest at 0: position and velocity at t. */
static void step_response(double kp, double kv, double t, double *y, double *yd)
{
    const double wn = sqrt(kp * kv);
    const double zeta = kv / (2.0 * wn);
    if (zeta > 1.0) {
        const double r = sqrt(zeta * zeta - 1.0);
        const double p1 = -wn * (zeta - r);
        const double p2 = -wn * (zeta + r);
        *y = 1.0 + (p2 * exp(p1 * t) - p1 * exp(p2 * t)) / (p1 - p2);
        *yd = p1 * p2 * (exp(p1 * t) - exp(p2 * t)) / (p1 - p2);
    } else if (zeta == 1.0) {
        *y = 1.0 - (1.0 + wn * t) * exp(-wn * t);
        *yd = wn * wn * t * exp(-wn * t);
    } else {
        const double s = sqrt(1.0 - zeta * zeta);
        const double wd = wn * s;
        *y = 1.0 - exp(-zeta * wn * t) * (cos(wd * t) + zeta / s * sin(wd * t));
        *yd = wn / s * exp(-zeta * wn * t) * sin(wd * t);
    }
}

/* Max deviation from start + (target - start) * step_response over n samples. */
static void check_step(double kp, double kv, double ts_s, double start, double target, int n)
{
    servo_t s;
    CHECK_EQ(servo_init(&s, kp, kv, ts_s), 0);
    servo_reset(&s, start);
    double max_pos_err = 0.0;
    double max_vel_err = 0.0;
    for (int k = 0; k <= n; k++) {
        double y, yd;
        step_response(kp, kv, k * ts_s, &y, &yd);
        const double pos = start + (target - start) * y;
        const double vel = (target - start) * yd;
        max_pos_err = fmax(max_pos_err, fabs(servo_position_rad(&s) - pos));
        max_vel_err = fmax(max_vel_err, fabs(s.velocity_rad_s - vel));
        (void)servo_step(&s, target);
    }
    CHECK_MSG(max_pos_err < 1e-12, "Kp %g Kv %g Ts %g: position error %g", kp, kv, ts_s,
              max_pos_err);
    CHECK_MSG(max_vel_err < 1e-9, "Kp %g Kv %g Ts %g: velocity error %g", kp, kv, ts_s,
              max_vel_err);
    /* and it settles at the target */
    CHECK_NEAR(servo_position_rad(&s), target, 1e-9);
}

/* expm(M) for a 3x3 M by scaling and squaring with a Taylor series. */
static void expm3(long double m[3][3], long double out[3][3])
{
    long double norm = 0.0L;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            norm = fmaxl(norm, fabsl(m[i][j]));
        }
    }
    int squarings = 0;
    while (norm > 0.125L) {
        norm /= 2.0L;
        squarings++;
    }
    const long double scale = ldexpl(1.0L, -squarings);
    long double a[3][3], term[3][3], sum[3][3];
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            a[i][j] = m[i][j] * scale;
            term[i][j] = (i == j) ? 1.0L : 0.0L;
            sum[i][j] = term[i][j];
        }
    }
    for (int k = 1; k <= 30; k++) {
        long double next[3][3];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                long double acc = 0.0L;
                for (int l = 0; l < 3; l++) {
                    acc += term[i][l] * a[l][j];
                }
                next[i][j] = acc / (long double)k;
            }
        }
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                term[i][j] = next[i][j];
                sum[i][j] += term[i][j];
            }
        }
    }
    for (int s = 0; s < squarings; s++) {
        long double sq[3][3];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                long double acc = 0.0L;
                for (int l = 0; l < 3; l++) {
                    acc += sum[i][l] * sum[l][j];
                }
                sq[i][j] = acc;
            }
        }
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                sum[i][j] = sq[i][j];
            }
        }
    }
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            out[i][j] = sum[i][j];
        }
    }
}

/* Phi and Gamma against the augmented-matrix exponential. */
static void check_against_expm(double kp, double kv, double ts_s)
{
    servo_t s;
    CHECK_EQ(servo_init(&s, kp, kv, ts_s), 0);
    const long double a0 = (long double)kp * (long double)kv;
    long double m[3][3] = {
        {0.0L, 1.0L, 0.0L},
        {-a0, -(long double)kv, a0},
        {0.0L, 0.0L, 0.0L},
    };
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            m[i][j] *= (long double)ts_s;
        }
    }
    long double e[3][3];
    expm3(m, e);
    double max_rel = 0.0;
    for (int i = 0; i < 2; i++) {
        for (int j = 0; j < 2; j++) {
            const double ref = (double)e[i][j];
            max_rel = fmax(max_rel, fabs(s.phi[i][j] - ref) / fmax(1.0, fabs(ref)));
        }
        const double ref = (double)e[i][2];
        max_rel = fmax(max_rel, fabs(s.gamma[i] - ref) / fmax(1.0, fabs(ref)));
    }
    CHECK_MSG(max_rel < 1e-12, "Kp %.17g Kv %.17g Ts %g: Phi/Gamma vs expm: %g", kp, kv, ts_s,
              max_rel);
}

static void test_bad_arguments(void)
{
    servo_t s;
    CHECK_EQ(servo_init(&s, 0.0, 150.0, 1e-3), -EINVAL);
    CHECK_EQ(servo_init(&s, 25.0, -1.0, 1e-3), -EINVAL);
    CHECK_EQ(servo_init(&s, 25.0, 150.0, 0.0), -EINVAL);
    CHECK_EQ(servo_init(&s, NAN, 150.0, 1e-3), -EINVAL);
    CHECK_EQ(servo_init(&s, 25.0, INFINITY, 1e-3), -EINVAL);
    CHECK_EQ(servo_init(&s, 25.0, 150.0, INFINITY), -EINVAL);
    /* a failed init holds its position */
    servo_reset(&s, 0.25);
    (void)servo_step(&s, 5.0);
    CHECK_NEAR(servo_position_rad(&s), 0.25, 0.0);
}

/* The gains the node accepts (servo.h): each bound on both sides. */
static void test_gain_bounds(void)
{
    servo_loop_t l;
    CHECK_EQ(servo_check_gains(25.0, 150.0, 1e-3, &l), SERVO_GAINS_OK);  /* the defaults */
    CHECK_NEAR(l.zeta, 0.5 * sqrt(6.0), 1e-15);
    CHECK_NEAR(l.fast_ts, 0.11830127, 1e-8);  /* 75 + sqrt(1875) 1/s */
    CHECK_NEAR(l.slow_ts, 0.03169873, 1e-8);  /* 75 - sqrt(1875) 1/s */
    /* the absurd gains of issue 15 */
    CHECK_EQ(servo_check_gains(1e300, 150.0, 1e-3, &l), SERVO_GAINS_UNDERDAMPED);
    CHECK_EQ(servo_check_gains(1e-300, 150.0, 1e-3, &l), SERVO_GAINS_OVERDAMPED);
    CHECK_EQ(servo_check_gains(25.0, 1e300, 1e-3, NULL), SERVO_GAINS_OVERDAMPED);
    CHECK_EQ(servo_check_gains(1e300, 4e300, 1e-3, NULL), SERVO_GAINS_TS_COARSE);  /* wn = inf */
    CHECK_EQ(servo_check_gains(1e-300, 4e-300, 1e-3, NULL), SERVO_GAINS_TS_FINE);
    /* damping: Kv / Kp from 2 to 36 */
    CHECK_EQ(servo_check_gains(25.0, 50.0, 1e-3, NULL), SERVO_GAINS_OK);
    CHECK_EQ(servo_check_gains(25.0, 49.9, 1e-3, NULL), SERVO_GAINS_UNDERDAMPED);
    CHECK_EQ(servo_check_gains(100.0, 10.0, 1e-3, NULL), SERVO_GAINS_UNDERDAMPED);
    CHECK_EQ(servo_check_gains(10.0, 360.0, 7e-4, NULL), SERVO_GAINS_OK);  /* wn Ts 0.042 */
    CHECK_EQ(servo_check_gains(10.0, 361.0, 7e-4, NULL), SERVO_GAINS_OVERDAMPED);
    /* Ts at the default gains: 129 us .. 2113 us */
    CHECK_EQ(servo_check_gains(25.0, 150.0, 128e-6, NULL), SERVO_GAINS_TS_FINE);
    CHECK_EQ(servo_check_gains(25.0, 150.0, 129e-6, NULL), SERVO_GAINS_OK);
    CHECK_EQ(servo_check_gains(25.0, 150.0, 2113e-6, NULL), SERVO_GAINS_OK);
    CHECK_EQ(servo_check_gains(25.0, 150.0, 2114e-6, &l), SERVO_GAINS_TS_COARSE);
    CHECK(l.fast_ts > 0.25 && l.fast_ts < 0.2501);
    /* underdamped within the band: |s| = wn, decay zeta wn */
    CHECK_EQ(servo_check_gains(100.0, 225.0, 1e-3, &l), SERVO_GAINS_OK);
    CHECK_NEAR(l.fast_ts, 0.15, 1e-12);
    CHECK_NEAR(l.slow_ts, 0.1125, 1e-12);
    CHECK_EQ(servo_check_gains(100.0, 225.0, 1.7e-3, NULL), SERVO_GAINS_TS_COARSE);
    /* not numbers */
    CHECK_EQ(servo_check_gains(0.0, 150.0, 1e-3, NULL), SERVO_GAINS_NOT_POSITIVE);
    CHECK_EQ(servo_check_gains(25.0, NAN, 1e-3, NULL), SERVO_GAINS_NOT_POSITIVE);
    CHECK_EQ(servo_check_gains(25.0, 150.0, INFINITY, NULL), SERVO_GAINS_NOT_POSITIVE);
    /* the decay bound is the limit rule's: the pulse response's tail
     * beyond 4096 samples is at most 1e-6 of it at the slowest Ts, for a
     * repeated pole (the worst case) and the defaults */
    const double slowest[3][3] = {{25.0, 100.0, 4.0744e-3 / 50.0},
                                  {25.0, 150.0, 129e-6},
                                  {100.0, 200.0, 4.0745e-5}};  /* zeta 0.707, sigma 100 */
    for (int c = 0; c < 3; c++) {
        servo_t s;
        CHECK_EQ(servo_init(&s, slowest[c][0], slowest[c][1], slowest[c][2]), 0);
        CHECK_EQ(servo_check_gains(slowest[c][0], slowest[c][1], slowest[c][2], NULL),
                 SERVO_GAINS_OK);
        double sum = 0.0, tail = 0.0;
        for (int i = 0; i < 40000; i++) {
            const double g = fabs(servo_step(&s, i == 0 ? 1.0 : 0.0));
            sum += g;
            tail += i >= (int)SERVO_SETTLE_SAMPLES ? g : 0.0;
        }
        CHECK_MSG(tail <= 1e-6 * sum, "Kp %g Kv %g: tail %g of %g", slowest[c][0], slowest[c][1],
                  tail, sum);
    }
}

static void test_rest_and_timing(void)
{
    servo_t s;
    CHECK_EQ(servo_init(&s, 25.0, 150.0, 1e-3), 0);
    /* at rest at u with input u: stays */
    servo_reset(&s, 0.7);
    double worst = 0.0;
    for (int k = 0; k < 10000; k++) {
        worst = fmax(worst, fabs(servo_step(&s, 0.7) - 0.7));
    }
    CHECK_MSG(worst < 1e-15, "drift at rest %g", worst);
    CHECK_NEAR(s.velocity_rad_s, 0.0, 1e-15);
    /* DC gain 1: Gamma's first entry is 1 - Phi11, Phi21 = -Gamma2 */
    CHECK_NEAR(s.gamma[0], 1.0 - s.phi[0][0], 0.0);
    CHECK_NEAR(s.phi[1][0], -s.gamma[1], 0.0);
    /* servo_step returns the new position, servo_position_rad reads it */
    servo_reset(&s, 0.0);
    const double y1 = servo_step(&s, 1.0);
    CHECK_NEAR(y1, servo_position_rad(&s), 0.0);
    CHECK_NEAR(y1, s.gamma[0], 0.0);  /* from rest at 0: y_1 = Gamma1 u_0 */
}

void test_servo(void)
{
    test_bad_arguments();
    test_gain_bounds();
    test_rest_and_timing();

    /* overdamped: the project's gains */
    check_step(25.0, 150.0, 1e-3, 0.0, 1.0, 2000);
    check_step(25.0, 150.0, 1e-3, 0.3, -0.2, 2000);
    check_step(25.0, 150.0, 1e-4, -1.0, 2.5, 10000);
    /* critically damped: Kv = 4 Kp */
    check_step(25.0, 100.0, 1e-3, 0.0, 1.0, 2000);
    check_step(50.0, 200.0, 2e-3, 1.5, -0.5, 1000);
    /* underdamped */
    check_step(100.0, 50.0, 1e-3, 0.0, 1.0, 3000);
    check_step(400.0, 20.0, 1e-3, -0.4, 0.6, 3000);
    check_step(100.0, 50.0, 1e-2, 0.0, 1.0, 300);

    check_against_expm(25.0, 150.0, 1e-3);
    check_against_expm(25.0, 150.0, 1e-2);
    check_against_expm(25.0, 100.0, 1e-3);
    check_against_expm(100.0, 50.0, 1e-3);
    check_against_expm(400.0, 20.0, 5e-3);
    /* either side of critical damping: no cancellation */
    check_against_expm(25.0 * (1.0 - 1e-9), 100.0, 1e-3);
    check_against_expm(25.0 * (1.0 + 1e-9), 100.0, 1e-3);
    check_against_expm(25.0 * (1.0 - 1e-15), 100.0, 1e-3);
    check_against_expm(25.0 * (1.0 + 1e-15), 100.0, 1e-3);
}
