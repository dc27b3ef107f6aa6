/*
 * limit.c - the joint limit rule; see limit.h.
 */
#include "limit.h"

#include <math.h>
#include <string.h>

/* samples of the pulse response (32 KB of stack, once): the node's gains
 * make it die out within them (servo.h, SERVO_SLOW_TS_MIN) */
#define PULSE_LEN SERVO_SETTLE_SAMPLES

/*
 * The allowances per unit hold weight (limit.h): from the servo's unit
 * pulse response g (position n + 1 steps after a unit setpoint over one
 * step), T_s(a) = sum over n >= a of |g_n - 2 g_(n-s) + g_(n-2s)| (and of
 * |g_n - g_(n-s)| for the velocity), K_s = max over a of T_s(a) / r^a with
 * r = hold_decay = sqrt(the largest |pole|), then times the hold step.
 */
static void derive_hold_allowances(limit_t *l, const servo_t *servo)
{
    double g[PULSE_LEN];
    servo_t s = *servo;
    servo_reset(&s, 0.0);
    for (uint32_t i = 0; i < PULSE_LEN; i++) {
        g[i] = servo_step(&s, i == 0 ? 1.0 : 0.0);
    }
    /* poles: eigenvalues of Phi; |largest| from trace and determinant */
    const double tr = s.phi[0][0] + s.phi[1][1];
    const double det = s.phi[0][0] * s.phi[1][1] - s.phi[0][1] * s.phi[1][0];
    const double disc = tr * tr / 4.0 - det;
    const double pole = disc >= 0.0 ? fabs(tr) / 2.0 + sqrt(disc) : sqrt(fmax(det, 0.0));
    l->hold_decay = sqrt(fmin(pole, 1.0));
    double sum = 0.0;
    for (uint32_t i = 0; i < PULSE_LEN; i++) {
        sum += fabs(g[i]);
    }
    l->response_gain = fmax(1.0, sum);
    for (uint32_t st = 1; st <= LIMIT_HISTORY; st++) {
        double t2 = 0.0, t1 = 0.0, k2 = 0.0, k1 = 0.0;
        double env = pow(l->hold_decay, (double)(PULSE_LEN - 1u));
        for (uint32_t i = PULSE_LEN; i-- > 0;) {  /* tails from the end */
            const double b = i >= st ? g[i - st] : 0.0;
            const double c = i >= 2u * st ? g[i - 2u * st] : 0.0;
            t2 += fabs(g[i] - 2.0 * b + c);
            t1 += fabs(g[i] - b);
            if (env > 0.0) {
                k2 = fmax(k2, t2 / env);
                k1 = fmax(k1, t1 / env);
            }
            env /= l->hold_decay;
        }
        if (st <= LIMIT_STRIDE_MAX) {
            l->hold_accel_rad[st - 1u] = k2 * LIMIT_HOLD_STEP_RAD;
        }
        l->hold_vel_rad[st - 1u] = k1 * LIMIT_HOLD_STEP_RAD;
    }
}

void limit_init(limit_t *l, const servo_t *servo, const double accel_limit_rad_s2[LIMIT_JOINTS],
                const double vel_limit_rad_s[LIMIT_JOINTS], double ts_s)
{
    memset(l, 0, sizeof(*l));
    derive_hold_allowances(l, servo);
    /* The parts of the bounds that do not depend on w, once per stride. */
    const double q = PROTO_POSITION_RAD_PER_LSB;
    const double gain = l->response_gain;
    for (int j = 0; j < LIMIT_JOINTS; j++) {
        const double accel_rad = accel_limit_rad_s2[j] * ts_s * ts_s;  /* A_j */
        const double vel_rad = vel_limit_rad_s[j] * ts_s;              /* V_j */
        for (uint32_t s = 1; s <= LIMIT_STRIDE_MAX; s++) {
            l->accel_bound_rad[j][s - 1u] = ((double)(s * s) * accel_rad + 2.0 * q) * gain;
        }
        for (uint32_t s = 1; s <= LIMIT_HISTORY; s++) {
            l->vel_bound_rad[j][s - 1u] = ((double)s * vel_rad + q) * gain;
        }
        l->vel_limited[j] = vel_rad > 0.0;
    }
    limit_reset(l);
}

void limit_reset(limit_t *l)
{
    l->head = 0;
    l->count = 0;
    l->hold_weight = 0.0;
}

/* The servos' positions become P_0, the older ones move up by one. */
static void record(limit_t *l, const servo_t servo[LIMIT_JOINTS])
{
    l->head = l->head == 0 ? LIMIT_HISTORY - 1u : l->head - 1u;
    for (int j = 0; j < LIMIT_JOINTS; j++) {
        const double p = servo_position_rad(&servo[j]);
        l->history[j][l->head] = p;
        l->history[j][l->head + LIMIT_HISTORY] = p;
    }
    if (l->count < LIMIT_HISTORY) {
        l->count++;
    }
}

void limit_seat(limit_t *l, const servo_t servo[LIMIT_JOINTS])
{
    record(l, servo);
}

void limit_lost_step(limit_t *l)
{
    l->hold_weight = l->hold_decay * l->hold_weight + 1.0;
}

void limit_step(limit_t *l, const servo_t servo[LIMIT_JOINTS], double held)
{
    l->hold_weight = l->hold_decay * l->hold_weight + held;
    record(l, servo);
}

limit_verdict_t limit_check(const limit_t *l, const servo_t servo[LIMIT_JOINTS],
                            const double u_rad[LIMIT_JOINTS], uint8_t *joint)
{
    const uint32_t count = l->count;
    if (count == 0) {
        return LIMIT_OK;
    }
    const double held = l->hold_weight;
    const uint32_t accel_strides = count / 2u < LIMIT_STRIDE_MAX ? count / 2u : LIMIT_STRIDE_MAX;
    for (int j = 0; j < LIMIT_JOINTS; j++) {
        const servo_t *sv = &servo[j];
        const double p = sv->phi[0][0] * sv->position_rad + sv->phi[0][1] * sv->velocity_rad_s +
                         sv->gamma[0] * u_rad[j];
        const double *h = &l->history[j][l->head];  /* h[s] = P_s */
        for (uint32_t s = 1; s <= accel_strides; s++) {
            const double d2 = p - 2.0 * h[s - 1u] + h[2u * s - 1u];
            const double bound = l->accel_bound_rad[j][s - 1u] + held * l->hold_accel_rad[s - 1u];
            if (fabs(d2) > bound * (1.0 + LIMIT_SLACK)) {
                *joint = (uint8_t)j;
                return LIMIT_ACCEL;
            }
        }
        if (l->vel_limited[j]) {
            for (uint32_t s = 1; s <= count; s++) {
                const double d1 = p - h[s - 1u];
                const double bound = l->vel_bound_rad[j][s - 1u] + held * l->hold_vel_rad[s - 1u];
                if (fabs(d1) > bound * (1.0 + LIMIT_SLACK)) {
                    *joint = (uint8_t)j;
                    return LIMIT_VEL;
                }
            }
        }
    }
    return LIMIT_OK;
}
