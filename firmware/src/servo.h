/*
 * servo.h - one joint's discrete position servo (eq. 8 of the paper).
 *
 * Continuous model, position loop gain Kp and velocity loop gain Kv (both 1/s):
 *
 *                      Kp Kv
 *     G(s) = ---------------------- ,   y = position (rad), u = setpoint (rad)
 *             s^2 + Kv s + Kp Kv
 *
 * State x = [p, v]^T (position rad, velocity rad/s):
 *
 *     x' = A x + B u,   A = [    0     1 ],   B = [   0   ],   y = C x,
 *                           [ -Kp Kv  -Kv ]       [ Kp Kv ]        C = [1 0]
 *
 * Zero-order hold at Ts (exact discretisation):
 *
 *     Phi = expm(A Ts),   Gamma = A^-1 (Phi - I) B
 *
 * Difference equation computed by servo_step(), one sample:
 *
 *     p[k+1] = phi11 p[k] + phi12 v[k] + gamma1 u[k]
 *     v[k+1] = phi21 p[k] + phi22 v[k] + gamma2 u[k]
 *     y[k]   = p[k]
 *
 * Closed form used by servo_init() (Cayley-Hamilton, expm(A t) = a0 I + a1 A).
 * With m = -Kv/2 and D = Kv^2/4 - Kp Kv (eigenvalues m +- sqrt(D)):
 *
 *     D > 0 (distinct real, overdamped):  d = sqrt(D),  S = sinh(d t)/d, C = cosh(d t)
 *     D = 0 (repeated, critically damped):               S = t,          C = 1
 *     D < 0 (complex, underdamped):       w = sqrt(-D), S = sin(w t)/w,  C = cos(w t)
 *
 *     a1 = e^(m t) S,   a0 = e^(m t) (C - m S)
 *
 *     Phi   = [ a0             a1           ]      Gamma = [ 1 - a0   ]
 *             [ -Kp Kv a1      a0 - Kv a1   ]              [ Kp Kv a1 ]
 *
 * (Gamma follows from A^-1 = [[-Kv, -1], [Kp Kv, 0]] / (Kp Kv); its first row
 * 1 - a0 makes the DC gain exactly 1: x = [u, 0] is a fixed point.)
 * The three cases join continuously; the sinh/sin forms avoid the cancellation
 * of (e^(l1 t) - e^(l2 t)) / (l1 - l2) near critical damping.
 *
 * Style: CMSIS-DSP filter instance. servo_init() derives the coefficients
 * once, servo_reset() puts the joint at rest, servo_step() advances one
 * sample. Double precision, no allocation, no global state.
 */
#ifndef COCONTOUR_SERVO_H
#define COCONTOUR_SERVO_H

#include "compiler.h"

/* One joint's servo instance. Fields are read-only for users. */
typedef struct {
    double phi[2][2];   /* state transition over one sample, row-major */
    double gamma[2];    /* input vector over one sample (per rad of setpoint) */
    double position_rad;
    double velocity_rad_s;
} servo_t;

/*
 * Derive Phi and Gamma for gains kp_per_s, kv_per_s (both > 0, finite) and
 * sample time ts_s (> 0, finite), then reset the state to rest at 0 rad.
 * Returns 0, or -EINVAL for a bad argument (the instance is then left at
 * rest with Phi = I, Gamma = 0, i.e. it holds its position).
 */
COCO_NODISCARD int servo_init(servo_t *s, double kp_per_s, double kv_per_s, double ts_s);

/* At rest (zero velocity) at position_rad. */
void servo_reset(servo_t *s, double position_rad);

/* One sample with setpoint u_rad held over it. Returns the new position. */
double servo_step(servo_t *s, double u_rad);

/* Current output y[k] (position, rad). */
static inline double servo_position_rad(const servo_t *s)
{
    return s->position_rad;
}

#endif /* COCONTOUR_SERVO_H */
