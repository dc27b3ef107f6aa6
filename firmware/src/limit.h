/*
 * limit.h - the joint limit rule: is a setpoint within the acceleration and
 * velocity limits, judged on the *motion* it would make the servo model
 * (servo.h) do, given the servo's recent positions? Pure; no allocation.
 * The node keeps one limit_t and asks limit_check() about every setpoint
 * that passed the CRC and counter checks (what a refusal does: node.h).
 *
 * Use:
 *
 *     limit_init(&l, &servo[0], accel_rad_s2, vel_rad_s, ts_s);  // once, 32 KB of stack
 *     limit_seat(&l, servo);                  // the servo seated at its first setpoint
 *     v = limit_check(&l, servo, u, &joint);  // a candidate setpoint u, before it acts
 *     limit_lost_step(&l);                    // per SYNC lost before this one
 *     limit_step(&l, servo, held);            // after each servo step (held: below)
 *
 * The rule (the servo's positions are the history; "the node" is the user):
 *
 *   Notation: q = 5e-7 rad (one quantum), A_j = accel_limit_rad_s2[j] Ts^2,
 *   V_j = vel_limit_rad_s[j] Ts, D = LIMIT_HOLD_STEP_RAD = 1 mrad.
 *   The rule keeps the servo's positions after each of its last
 *   LIMIT_HISTORY = 20 steps since the servo was seated, P_0 (the current
 *   position) .. P_19 (one per SYNC processed; kept over NMT start, see
 *   below). A candidate u gives the
 *   predicted next position p = phi11 P_0 + phi12 v + gamma1 u (v the
 *   servo's velocity), i.e. exactly where the servo will be if u is applied.
 *
 *   Acceleration: for s = 1 .. LIMIT_STRIDE_MAX = 10 with P_(2s-1) kept:
 *       |p - 2 P_(s-1) + P_(2s-1)|  >  ((s^2 A_j + 2 q) G + w K_s D) (1 + 1e-6)
 *   refuses u (LIMIT_ACCEL). Velocity (vel_limit_rad_s[j] > 0): for
 *   s = 1 .. 20 with P_(s-1) kept:
 *       |p - P_(s-1)|  >  ((s V_j + q) G + w K'_s D) (1 + 1e-6)
 *   refuses it (LIMIT_VEL).
 *   G = sum |g_n| >= 1 over the servo's unit pulse response g (the position
 *   n + 1 steps after a unit setpoint over one step; 1 for the overdamped
 *   defaults, whose g >= 0 sums to the DC gain 1). w, the hold weight: each
 *   servo step multiplies it by r = sqrt(largest |pole| of Phi) (0.98428 at
 *   the defaults) and adds, for a held setpoint, the plan samples since the
 *   last applied one (1 for a single loss), for a step skipped by a lost
 *   SYNC, 1. K_s = max over a of T_s(a) / r^a, T_s(a) = sum over n >= a of
 *   |g_n - 2 g_(n-s) + g_(n-2s)| (K'_s with |g_n - g_(n-s)|); at the defaults
 *   K_1 D = 7.2 urad (11.5 A_j), K_10 D = 0.37 mrad (5.9 x 100 A_j). The
 *   positions and w are cleared only by a servo reset (limit_reset(): reset
 *   node); NMT start and reset communication keep both: they describe the
 *   servo's motion, which goes on from where it was (it does not step
 *   while the node is not operational), so a setpoint after an NMT start,
 *   from the host or any other sender, meets the same check as any other.
 *
 *   Guaranteed: a valid plan is never refused. Let the host send u_k = the
 *   plan p_k, or its exact inversion (the setpoints whose response is p_k),
 *   rounded to the nearest quantum, with |p_k - 2 p_(k-1) + p_(k-2)| <= A_j,
 *   |p_k - p_(k-1)| <= V_j, and every setpoint step |u_k - u_(k-1)| <= D.
 *   (i) Nothing lost: the positions are g * u. Rounding r_k (|r_k| <= q/2)
 *   adds g * r, at most G q/2, so at most 2 q G to a second difference and
 *   q G to a first. Sent as it is, a strided difference of g * p is g * (the
 *   same difference of p), at most G s^2 A_j (a second difference at stride
 *   s is the sum of s^2 ones at stride 1, weighted); compensated, the
 *   response is p itself (host and node invert the same model; 1e-6 covers
 *   rounding). (ii) Lost frames: a held setpoint differs from the lost one
 *   by at most D times the samples since the last applied one, and adds that
 *   times a pulse response, whose strided difference a steps later is at
 *   most D T_s(a) <= D K_s r^a; a step skipped by a lost SYNC plays the rest
 *   of the plan one sample early, which is a valid plan plus the response to
 *   the earlier setpoint steps (each <= D), at most D T_s(a) too. The hold
 *   weight sums exactly these factors, so w K_s D bounds them all. Not
 *   covered: a plan that moved on while the servo did not follow it (SYNCs
 *   lost across an NMT start, which restarts the counter rule so the node
 *   cannot count them; SYNCs ignored outside operational): the servo is
 *   that many samples behind it, and its next setpoints are, for the
 *   servo, the jump they are (found by the fuzzer). A plan after an NMT
 *   start goes on from where the servo is.
 *   The paper's plans have setpoint steps of at most 0.38 mrad compensated
 *   (method paper), 0.21 mrad (mono), 0.04 mrad (balanced), so D leaves a
 *   factor 2.6; a plan with larger steps may be refused after a loss.
 *   Caught: with w = 0 (nothing lost for about a second), a setpoint whose
 *   predicted position is more than (A_j + 2 q)(1 + 1e-6) off the line
 *   through the last two positions: at rest, a step of more than 0.91 mrad;
 *   just after one lost setpoint (w = 1) of more than 4.9 mrad; (stride 10) a
 *   joint motion with a constant acceleration above about a_lim + 2 q / (10
 *   Ts)^2 (0.64 rad/s^2 at the defaults) held over 21 samples; after an NMT
 *   start the same (the history is kept). Not caught: the first setpoint
 *   after boot or reset node seats the servo at rest there (the node does
 *   not know where the joint is) and has nothing to be compared with; the
 *   second is checked at stride 1 only (P_1 = P_0), so a step of more than
 *   0.91 mrad from the first is refused (EMCY 0xFF01); for w > 0 steps up
 *   to the widened bound (w grows only with losses the node sees: held
 *   setpoints, not refused ones, and SYNC counters that skip ahead; node.h).
 *   Positions beyond the int24 range cannot be sent, and an int24 is
 *   always finite: there is no "not finite" check.
 */
#ifndef COCONTOUR_LIMIT_H
#define COCONTOUR_LIMIT_H

#include <stdbool.h>
#include <stdint.h>

#include "proto.h"
#include "servo.h"

#define LIMIT_JOINTS PROTO_JOINTS
#define LIMIT_STRIDE_MAX 10u                     /* longest stride of the acceleration check */
#define LIMIT_HISTORY (2u * LIMIT_STRIDE_MAX)    /* servo positions kept, P_0 .. P_19 */
#define LIMIT_SLACK 1e-6                         /* relative, for floating-point rounding */
#define LIMIT_HOLD_STEP_RAD 1e-3                 /* D: a lost setpoint is near the held one */

typedef enum {
    LIMIT_OK = 0,
    LIMIT_ACCEL,  /* a second difference beyond its bound */
    LIMIT_VEL,    /* a first difference beyond its bound */
} limit_verdict_t;

/*
 * The rule's state. The first group is derived by limit_init() and constant
 * after it; the rest is the history and the hold weight. Fields are
 * read-only for users (tests read them); use the functions.
 */
typedef struct {
    double accel_bound_rad[LIMIT_JOINTS][LIMIT_STRIDE_MAX];  /* (s^2 A_j + 2 q) G, [j][s - 1] */
    double vel_bound_rad[LIMIT_JOINTS][LIMIT_HISTORY];       /* (s V_j + q) G, [j][s - 1] */
    bool vel_limited[LIMIT_JOINTS];                          /* V_j > 0 */
    double hold_accel_rad[LIMIT_STRIDE_MAX];                 /* K_s D at [s - 1] */
    double hold_vel_rad[LIMIT_HISTORY];                      /* K'_s D at [s - 1] */
    double hold_decay;                                       /* r, per servo step */
    double response_gain;                                    /* G = sum |g|, >= 1 */

    /* Positions, newest first without wrapping: P_s of joint j is
     * history[j][head + s], s = 0 .. count - 1 (each written twice, at
     * head and head + LIMIT_HISTORY, so no read needs a modulo). */
    double history[LIMIT_JOINTS][2u * LIMIT_HISTORY];
    uint32_t head;                                           /* 0 .. LIMIT_HISTORY - 1 */
    uint32_t count;                                          /* 0 .. LIMIT_HISTORY */
    double hold_weight;                                      /* w */
} limit_t;

/*
 * Derive the bounds for the limits (accel_limit_rad_s2[j] > 0; vel_limit_rad_s[j]
 * >= 0, 0 = no velocity limit) at sample time ts_s from servo's coefficients
 * (its pulse response: one servo_t, every joint has the same gains), and
 * start with no history and w = 0. Uses 32 KB of stack, once.
 */
void limit_init(limit_t *l, const servo_t *servo, const double accel_limit_rad_s2[LIMIT_JOINTS],
                const double vel_limit_rad_s[LIMIT_JOINTS], double ts_s);

/* The servo was reset (put at rest somewhere new): no history, w = 0. */
void limit_reset(limit_t *l);

/* The servo was seated at rest at its first setpoint: record where (P_0). */
void limit_seat(limit_t *l, const servo_t servo[LIMIT_JOINTS]);

/* A servo step skipped by a lost SYNC: w = r w + 1. */
void limit_lost_step(limit_t *l);

/*
 * The servo took one step: w = r w + held, then record its positions.
 * held is 0 when a setpoint new for this SYNC was applied, else the plan
 * samples since the last applied setpoint (1 for a single lost setpoint).
 */
void limit_step(limit_t *l, const servo_t servo[LIMIT_JOINTS], double held);

/*
 * Judge setpoints u_rad (one per joint) for the servos' next step: LIMIT_OK,
 * or the first bound broken (joints in order, acceleration before velocity)
 * with its joint in *joint (left as it was for LIMIT_OK). With no history
 * every setpoint is LIMIT_OK.
 */
limit_verdict_t limit_check(const limit_t *l, const servo_t servo[LIMIT_JOINTS],
                            const double u_rad[LIMIT_JOINTS], uint8_t *joint);

/* The number of positions kept, 0 .. LIMIT_HISTORY. */
static inline uint32_t limit_history_count(const limit_t *l)
{
    return l->count;
}

/* P_s of joint j, s < limit_history_count(l): the servo's position s steps ago. */
static inline double limit_history_at(const limit_t *l, uint32_t s, int j)
{
    return l->history[j][l->head + s];
}

/* The hold weight w. */
static inline double limit_hold_weight(const limit_t *l)
{
    return l->hold_weight;
}

#endif /* COCONTOUR_LIMIT_H */
