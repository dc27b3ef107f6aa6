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
 * The gains and sample times the node accepts (issue 15), derived from the
 * model above. Closed loop s^2 + Kv s + Kp Kv: natural frequency
 * wn = sqrt(Kp Kv), damping ratio zeta = Kv / (2 wn) = sqrt(Kv / Kp) / 2,
 * poles s = wn (-zeta +- sqrt(zeta^2 - 1)); the exact ZOH puts them at
 * z = e^(s Ts), inside the unit circle for any Kp, Kv > 0, so what bounds
 * the gains is how well the loop is damped and how Ts compares with its
 * time constants:
 *
 *   damped      SERVO_ZETA_MIN <= zeta <= SERVO_ZETA_MAX: from 1/sqrt(2)
 *               (overshoot at most 4.3 %, no resonance peak in the
 *               closed loop's gain, so a setpoint never makes the joint go
 *               beyond it by much) to 3 (the slow pole then is 1/34 of
 *               the fast one: the loop creeps towards a setpoint, and
 *               from zeta = 3.98 on no Ts meets both bounds below).
 *   accurate    |s|max Ts <= SERVO_FAST_TS_MAX = 0.25: at least four
 *               samples per the fastest time constant (per 1/wn for complex
 *               poles), so the discrete loop resolves its own transient
 *               and the fastest discrete pole is e^-0.25 = 0.78 or slower
 *               (for complex poles their angle wn Ts is at most 14 degrees).
 *   decaying    the pulse response dies out within SERVO_SETTLE_SAMPLES =
 *               4096 samples: the limit rule (limit.c) sums it over those,
 *               and the tail beyond is at most 1e-6 of its sum, the rule's
 *               own slack. With sigma the slowest decay rate (the slow real
 *               pole, or zeta wn) and x = 4096 sigma Ts, that tail is at
 *               most (1 + x) e^-x (the repeated pole, the worst case for a
 *               given sigma; complex poles with zeta >= 0.707 give at most
 *               2 e^-x), <= 1e-6 for x >= 16.688: sigma Ts >=
 *               SERVO_SLOW_TS_MIN = 0.0040744, the slowest pole |z| <=
 *               0.99593 (the margin from the unit circle).
 *
 * The defaults Kp 25, Kv 150 (zeta 1.22, poles -31.7 and -118.3 1/s) meet
 * them for Ts from 129 us (slow pole) to 2113 us (fast pole); at Ts = 1 ms
 * |s|max Ts = 0.118 and sigma Ts = 0.0317.
 */
#define SERVO_ZETA_MIN 0.70710678118654752
#define SERVO_ZETA_MAX 3.0
#define SERVO_FAST_TS_MAX 0.25
#define SERVO_SLOW_TS_MIN 4.0744e-3  /* 16.688 / 4096, rounded up */
#define SERVO_SETTLE_SAMPLES 4096u

typedef enum {
    SERVO_GAINS_OK = 0,
    SERVO_GAINS_NOT_POSITIVE,  /* a gain or Ts not a finite number > 0 */
    SERVO_GAINS_UNDERDAMPED,   /* zeta < SERVO_ZETA_MIN */
    SERVO_GAINS_OVERDAMPED,    /* zeta > SERVO_ZETA_MAX */
    SERVO_GAINS_TS_COARSE,     /* |s|max Ts > SERVO_FAST_TS_MAX */
    SERVO_GAINS_TS_FINE,       /* sigma Ts < SERVO_SLOW_TS_MIN */
} servo_gains_t;

/* What servo_check_gains() found: zeta, |s|max Ts, sigma Ts. */
typedef struct {
    double zeta;
    double fast_ts;
    double slow_ts;
} servo_loop_t;

/* Judge gains and Ts by the bounds above (first broken, in the enum's
 * order); fills *loop as far as it got (may be NULL). */
servo_gains_t servo_check_gains(double kp_per_s, double kv_per_s, double ts_s, servo_loop_t *loop);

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
