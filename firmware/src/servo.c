/*
 * servo.c - exact zero-order-hold discretisation of the joint servo model.
 * See servo.h for the model, the closed form and the difference equation.
 */
#include "servo.h"

#include <errno.h>
#include <math.h>
#include <stddef.h>

static int is_positive_finite(double x)
{
    return isfinite(x) && x > 0.0;
}

servo_gains_t servo_check_gains(double kp_per_s, double kv_per_s, double ts_s, servo_loop_t *loop)
{
    servo_loop_t l = {.zeta = (double)NAN, .fast_ts = (double)NAN, .slow_ts = (double)NAN};
    servo_gains_t verdict = SERVO_GAINS_OK;
    if (!is_positive_finite(kp_per_s) || !is_positive_finite(kv_per_s) ||
        !is_positive_finite(ts_s)) {
        verdict = SERVO_GAINS_NOT_POSITIVE;
    } else {
        l.zeta = 0.5 * sqrt(kv_per_s / kp_per_s);  /* no overflow, unlike Kv / (2 wn) */
        if (l.zeta < SERVO_ZETA_MIN) {
            verdict = SERVO_GAINS_UNDERDAMPED;
        } else if (l.zeta > SERVO_ZETA_MAX) {
            verdict = SERVO_GAINS_OVERDAMPED;
        } else {
            /* Kp and Kv within a factor 36 of each other here: wn may
             * still be infinite (then |s|max Ts is too) */
            const double wn = sqrt(kp_per_s) * sqrt(kv_per_s);
            const double root = l.zeta >= 1.0 ? sqrt(l.zeta * l.zeta - 1.0) : 0.0;
            const double fast = l.zeta >= 1.0 ? wn * (l.zeta + root) : wn;
            /* the slow real pole as wn^2 / fast, without cancellation */
            const double slow = l.zeta >= 1.0 ? wn / (l.zeta + root) : l.zeta * wn;
            l.fast_ts = fast * ts_s;
            l.slow_ts = slow * ts_s;
            if (!(l.fast_ts <= SERVO_FAST_TS_MAX)) {
                verdict = SERVO_GAINS_TS_COARSE;
            } else if (!(l.slow_ts >= SERVO_SLOW_TS_MIN)) {
                verdict = SERVO_GAINS_TS_FINE;
            }
        }
    }
    if (loop != NULL) {
        *loop = l;
    }
    return verdict;
}

int servo_init(servo_t *s, double kp_per_s, double kv_per_s, double ts_s)
{
    /* A safe default first: Phi = I, Gamma = 0 holds the position. */
    s->phi[0][0] = 1.0;
    s->phi[0][1] = 0.0;
    s->phi[1][0] = 0.0;
    s->phi[1][1] = 1.0;
    s->gamma[0] = 0.0;
    s->gamma[1] = 0.0;
    servo_reset(s, 0.0);

    if (!is_positive_finite(kp_per_s) || !is_positive_finite(kv_per_s) ||
        !is_positive_finite(ts_s)) {
        return -EINVAL;
    }

    const double a0_coef = kp_per_s * kv_per_s;  /* Kp Kv, 1/s^2 */
    const double a1_coef = kv_per_s;             /* Kv, 1/s */
    if (!isfinite(a0_coef)) {
        return -EINVAL;
    }

    /* Eigenvalues m +- sqrt(disc). */
    const double m = -0.5 * a1_coef;
    const double disc = 0.25 * a1_coef * a1_coef - a0_coef;
    const double t = ts_s;

    double big_s; /* S: sinh(d t)/d, t, or sin(w t)/w */
    double big_c; /* C: cosh(d t),   1, or cos(w t)   */
    if (disc > 0.0) {
        const double d = sqrt(disc);
        big_s = sinh(d * t) / d;
        big_c = cosh(d * t);
    } else if (disc < 0.0) {
        const double w = sqrt(-disc);
        big_s = sin(w * t) / w;
        big_c = cos(w * t);
    } else {
        big_s = t;
        big_c = 1.0;
    }

    const double emt = exp(m * t);
    const double alpha1 = emt * big_s;
    const double alpha0 = emt * (big_c - m * big_s);

    if (!isfinite(alpha0) || !isfinite(alpha1)) {
        return -EINVAL;
    }

    /* Phi = alpha0 I + alpha1 A */
    s->phi[0][0] = alpha0;
    s->phi[0][1] = alpha1;
    s->phi[1][0] = -a0_coef * alpha1;
    s->phi[1][1] = alpha0 - a1_coef * alpha1;
    /* Gamma = A^-1 (Phi - I) B */
    s->gamma[0] = 1.0 - alpha0;
    s->gamma[1] = a0_coef * alpha1;
    return 0;
}

void servo_reset(servo_t *s, double position_rad)
{
    s->position_rad = position_rad;
    s->velocity_rad_s = 0.0;
}

double servo_step(servo_t *s, double u_rad)
{
    const double p = s->position_rad;
    const double v = s->velocity_rad_s;
    s->position_rad = s->phi[0][0] * p + s->phi[0][1] * v + s->gamma[0] * u_rad;
    s->velocity_rad_s = s->phi[1][0] * p + s->phi[1][1] * v + s->gamma[1] * u_rad;
    return s->position_rad;
}
