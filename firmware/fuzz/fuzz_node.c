/*
 * fuzz_node.c - libFuzzer harness for the node's frame handling: a fuzz
 * input (format in fuzz_input.h) is a node configuration and a sequence of
 * frames, plans, SYNCs and clock advances, fed the way cocontour-node's
 * main loop does (node_process, drain, node_on_frame, drain). After every
 * step the invariants below are checked; a broken one prints what and
 * calls abort(), which libFuzzer reports as a crash with the input saved.
 *
 *   clang -fsanitize=fuzzer,address,undefined   (make fuzz / fuzz-smoke)
 *   replay_main.c gives the same harness a main() for any compiler.
 *
 * Invariants:
 *  - the node never queues more than its ring holds between two drains
 *    (tx_overflow stays 0), and every frame it sends is a classical frame
 *    on one of its own COB-IDs with that frame's length and valid fields:
 *    EMCY codes of proto.h with a matching error register and joint,
 *    TPDO1 cycle = SYNC counter mod 16, TPDO2 only in operational (a
 *    remapped TPDO: its mapping's length, valid, in operational),
 *    boot-up only after a reset, no EMCY in stopped;
 *  - NMT state stopped, operational or pre-operational; servo state
 *    finite, and within the int24 range with the overdamped gains;
 *  - counters never go back except at a reset (then they restart from the
 *    reset command); rx_frames counts every frame once; a frame moves at
 *    most one reason counter and rejected by at most one;
 *  - FAULT reasons known, the error register follows FAULT and LIMIT,
 *    a latched setpoint only when operational, not in FAULT, for the next
 *    SYNC; the limit history is in order, empty only while the servo is
 *    not seated (NMT start keeps it);
 *    the missed run never exceeds max_missed; node_process() leaves no
 *    timer due (the main loop cannot spin);
 *  - SDO: every answer is 8 bytes on 0x580 + node id, a known server
 *    command (expedited or segmented upload, download response, segment)
 *    or an abort with one of od.h's codes; at most one answer per request;
 *  - CiA 402: axis states valid; without --cia402 they never leave switch
 *    on disabled (the shown state is derived); with it, a setpoint is only
 *    accepted while both axes are operation enabled, and EMCY 0x8611 only
 *    with register bits 0x21 and a joint;
 *  - the limit rule cannot be opened (check_motion(): an applied setpoint
 *    moves the servo within the stride-1 bound for its hold weight, a
 *    duplicated or out-of-order SYNC is no servo step, a refusal does not
 *    widen the hold weight), whatever frames came before;
 *  - soundness of the limit rule (only while the PDOs and 0x1019 are the
 *    defaults, which the harness's host model assumes): while everything the node applied since
 *    NMT start came from a plan whose unrounded second differences are
 *    within the acceleration limit and whose first differences are within
 *    the velocity limit (PLAN and CYCLE records, with lost SYNCs and
 *    setpoints allowed), no setpoint is refused for LIMIT.
 */
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_input.h"
#include "node.h"
#include "od.h"
#include "proto.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

#define INVARIANT(cond)                                                                            \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            fprintf(stderr, "fuzz_node: invariant failed: %s (%s:%d)\n", #cond, __FILE__,          \
                    __LINE__);                                                                     \
            abort();                                                                               \
        }                                                                                          \
    } while (0)

#define N_COUNTERS (sizeof(node_counters_t) / sizeof(uint32_t))
_Static_assert(sizeof(node_counters_t) % sizeof(uint32_t) == 0, "counters are uint32_t");

/* ---- input -------------------------------------------------------------- */

typedef struct {
    const uint8_t *p;
    size_t left;
} input_t;

static bool take(input_t *in, uint8_t *out, size_t len)
{
    if (in->left < len) {
        in->left = 0;
        return false;
    }
    memcpy(out, in->p, len);
    in->p += len;
    in->left -= len;
    return true;
}

/* ---- the run ------------------------------------------------------------ */

typedef struct {
    node_t node;
    node_config_t config;
    uint64_t now_us;
    uint8_t host_counter;   /* last SYNC counter the host sent, 0 = none */
    uint64_t host_index;    /* SYNCs the host counted (as the node counts them) */
    bool tight_bound;       /* overdamped or critically damped gains */
    /* the plan, per joint (rad, rad per sample) */
    double plan_pos[NODE_JOINTS];
    double plan_vel[NODE_JOINTS];
    uint64_t plan_index;    /* host_index of its last sample */
    bool plan_valid;        /* all the node applied since NMT start is within the limits */
    bool refused;           /* a setpoint was refused for LIMIT since the last SYNC */
    uint32_t sdo_answers;   /* SDO answers in the current drain */
} run_t;

static run_t r;

/* overdamped (the defaults), underdamped (zeta 0.75), critically damped, stiff (servo.h) */
static const double gains[4][2] = {{25.0, 150.0}, {100.0, 225.0}, {25.0, 100.0}, {100.0, 400.0}};

static void configure(const uint8_t c[FUZZ_CONFIG_LEN])
{
    static const uint32_t heartbeat_ms[4] = {100, 0, 1, 65535};
    static const uint32_t host_ms[4] = {500, 0, 1, 65535};
    static const uint32_t ts_us[4] = {1000, 250, 2000, 1000000};
    static const double accel[4] = {0.63, 1e-3, 100.0, 1e9};
    static const double vel[4] = {0.0, 0.5, 0.01, 10.0};
    node_config_t *k = &r.config;
    node_config_default(k);
    k->node_id = (uint8_t)(1u + c[0] % 3u);
    k->max_missed = (uint32_t)(c[1] + 20u) % 25u;
    k->heartbeat_period_ms = heartbeat_ms[c[2] & 3u];
    k->host_timeout_ms = host_ms[(c[2] >> 2) & 3u];
    k->ts_us = ts_us[(c[2] >> 4) & 3u];
    const unsigned g = (c[2] >> 6) & 3u;
    k->kp_per_s = gains[g][0];
    k->kv_per_s = gains[g][1];
    r.tight_bound = g != 1;
    for (int j = 0; j < NODE_JOINTS; j++) {
        k->accel_limit_rad_s2[j] = accel[c[3] & 3u];
        k->vel_limit_rad_s[j] = vel[(c[3] >> 2) & 3u];
    }
    k->cia402 = (c[3] & 0x10u) != 0;
    if (c[3] & 0x20u) {  /* a tight following error check, to reach its fault */
        k->following_error_window = 20u;
        k->following_error_timeout_ms = 0u;
    }
}

static uint32_t own(uint32_t base)
{
    return base + r.config.node_id;
}

static uint8_t other_node(void)
{
    return (uint8_t)(r.config.node_id % 3u + 1u);
}

/* ---- invariants --------------------------------------------------------- */

typedef struct {
    node_counters_t counters;
    uint8_t nmt_state;
} before_t;

static void counters_as_array(const node_counters_t *c, uint32_t out[N_COUNTERS])
{
    memcpy(out, c, sizeof(*c));
}

static bool is_state(uint8_t s)
{
    return s == PROTO_STATE_STOPPED || s == PROTO_STATE_OPERATIONAL ||
           s == PROTO_STATE_PRE_OPERATIONAL;
}

/* The node's PDOs and SYNC counter are still those of proto/README.md. */
static bool comm_default(const node_t *n)
{
    od_pdo_t d[OD_PDOS];
    od_pdo_defaults(d, r.config.node_id);
    return memcmp(d, n->pdo, sizeof(d)) == 0 && n->sync_overflow == OD_SYNC_OVERFLOW_DEFAULT;
}

static void check_sent(const node_frame_t *f, const before_t *b, bool reset)
{
    const node_t *n = &r.node;
    INVARIANT(f->flags == 0 && f->len <= PROTO_MAX_LEN);
    const bool tpdo1 = f->id == own(PROTO_COB_TPDO1_BASE);
    if ((tpdo1 || f->id == own(PROTO_COB_TPDO2_BASE)) && !comm_default(n)) {
        /* remapped: as long as its mapping, in operational, and valid */
        const od_pdo_t *p = &n->pdo[tpdo1 ? OD_TPDO1 : OD_TPDO2];
        INVARIANT(f->len == od_pdo_length(p) && (p->cob_id & OD_COB_NOT_VALID) == 0);
        INVARIANT(n->nmt_state == PROTO_STATE_OPERATIONAL);
        return;
    }
    if (f->id == own(PROTO_COB_EMCY_BASE)) {
        proto_emcy_t e;
        INVARIANT(proto_emcy_unpack(&e, f->data, f->len) == 0);
        INVARIANT(b->nmt_state != PROTO_STATE_STOPPED || n->nmt_state != PROTO_STATE_STOPPED);
        INVARIANT(e.sync_counter <= PROTO_SYNC_COUNTER_MAX);
        INVARIANT(f->data[5] == 0 && f->data[6] == 0 && f->data[7] == 0);
        switch (e.code) {
        case PROTO_EMCY_ERROR_RESET:
            INVARIANT(e.error_register == 0 && e.joint == PROTO_EMCY_JOINT_NODE);
            break;
        case PROTO_EMCY_HEARTBEAT:
        case PROTO_EMCY_RPDO_TIMEOUT:
            INVARIANT((e.error_register & 0x11u) == 0x11u && e.joint == PROTO_EMCY_JOINT_NODE);
            break;
        case PROTO_EMCY_SETPOINT_ACCEL:
        case PROTO_EMCY_SETPOINT_VEL:
            INVARIANT((e.error_register & 0x81u) == 0x81u && e.joint < NODE_JOINTS);
            break;
        case PROTO_EMCY_FOLLOWING_ERROR:
            INVARIANT(r.config.cia402);
            INVARIANT((e.error_register & 0x21u) == 0x21u && e.joint < NODE_JOINTS);
            break;
        default:
            INVARIANT(e.code == 0 && "an EMCY code of proto.h");
        }
    } else if (f->id == own(PROTO_COB_TPDO1_BASE)) {
        proto_feedback_t fb;
        INVARIANT(proto_feedback_unpack(&fb, f->data, f->len) == 0);
        INVARIANT(fb.cycle == n->last_sync_counter % PROTO_CYCLE_MODULUS);
        INVARIANT(fb.status <= PROTO_STATUS_MASK);
        INVARIANT(n->nmt_state == PROTO_STATE_OPERATIONAL);
    } else if (f->id == own(PROTO_COB_TPDO2_BASE)) {
        proto_status_t st;
        INVARIANT(proto_status_unpack(&st, f->data, f->len) == 0);
        INVARIANT(st.nmt_state == PROTO_STATE_OPERATIONAL && st.flags <= PROTO_STATUS_MASK);
    } else if (f->id == own(PROTO_COB_SDO_TX_BASE)) {
        INVARIANT(f->len == PROTO_SDO_LEN);
        const uint8_t cmd = f->data[0];
        if (cmd == 0x80u) {
            const uint32_t code = (uint32_t)f->data[4] | (uint32_t)f->data[5] << 8 |
                                  (uint32_t)f->data[6] << 16 | (uint32_t)f->data[7] << 24;
            static const uint32_t known[] = {
                OD_ABORT_TOGGLE,           OD_ABORT_COMMAND,      OD_ABORT_READ_ONLY,
                OD_ABORT_NO_OBJECT,        OD_ABORT_LENGTH,       OD_ABORT_LENGTH_HIGH,
                OD_ABORT_LENGTH_LOW,       OD_ABORT_NO_SUB,       OD_ABORT_VALUE,
                OD_ABORT_VALUE_HIGH,       OD_ABORT_VALUE_LOW,    OD_ABORT_STORE,
                OD_ABORT_UNSUPPORTED,      OD_ABORT_NOT_MAPPABLE, OD_ABORT_MAP_LENGTH,
                OD_ABORT_MAP_INCOMPATIBLE, OD_ABORT_STATE};
            bool ok = false;
            for (size_t i = 0; i < sizeof(known) / sizeof(known[0]); i++) {
                ok = ok || code == known[i];
            }
            INVARIANT(ok && "an SDO abort code of od.h");
        } else {
            INVARIANT(cmd == 0x60u || cmd == 0x41u || (cmd & 0xF3u) == 0x43u ||
                      (cmd & 0xE0u) == 0x00u);
        }
        INVARIANT(n->nmt_state != PROTO_STATE_STOPPED);
        INVARIANT(++r.sdo_answers <= 1u);
    } else if (f->id == own(PROTO_COB_HEARTBEAT_BASE)) {
        INVARIANT(f->len == PROTO_HEARTBEAT_LEN);
        INVARIANT(f->data[0] == PROTO_STATE_BOOT_UP ? reset : is_state(f->data[0]));
    } else {
        INVARIANT(f->id == 0 && "a frame on one of this node's COB-IDs");
    }
}

/* frame: the frame handed over in this step, NULL for a node_process() step. */
static void check_step(const before_t *b, const node_frame_t *frame, bool reset)
{
    node_t *n = &r.node;

    /* what was sent */
    INVARIANT(n->tx_count <= NODE_TX_QUEUE_LEN);
    INVARIANT(n->counters.tx_overflow == 0);
    r.sdo_answers = 0;
    node_frame_t f;
    while (node_pop_tx(n, &f)) {
        check_sent(&f, b, reset);
    }
    INVARIANT(n->tx_count == 0);

    /* states */
    INVARIANT(is_state(n->nmt_state));
    for (int j = 0; j < NODE_JOINTS; j++) {
        const double p = n->servo[j].position_rad, v = n->servo[j].velocity_rad_s;
        INVARIANT(isfinite(p) && isfinite(v));
        INVARIANT(fabs(p) <= (r.tight_bound ? 4.194304 * (1.0 + 1e-9) : 1e3));
        INVARIANT(isfinite(n->applied_rad[j]) && fabs(n->applied_rad[j]) <= 4.194304);
    }
    INVARIANT((n->fault & ~NODE_FAULT_ALL) == 0);
    INVARIANT((node_motion_state(n) == NODE_MOTION_QUICK_STOP) == (n->fault != 0));
    uint8_t reg = (uint8_t)((n->fault ? 0x11u : 0u) | (n->limit_active ? 0x81u : 0u));
    bool all_enabled = true;
    for (int j = 0; j < NODE_JOINTS; j++) {
        const cia402_state_t st = n->axis[j].state;
        INVARIANT(st <= CIA402_FAULT);
        INVARIANT(r.config.cia402 || st == CIA402_SWITCH_ON_DISABLED);
        INVARIANT(n->axis[j].mode == CIA402_MODE_CSP);
        if (st == CIA402_FAULT_REACTION_ACTIVE || st == CIA402_FAULT) {
            reg |= 0x21u;
        }
        all_enabled = all_enabled && st == CIA402_OPERATION_ENABLED;
    }
    INVARIANT(n->error_register == reg);
    if (frame != NULL && !reset && r.config.cia402 &&
        n->counters.setpoint_accepted > b->counters.setpoint_accepted) {
        INVARIANT(all_enabled);
    }
    if (n->latch_full) {
        INVARIANT(n->nmt_state == PROTO_STATE_OPERATIONAL && n->fault == 0);
        INVARIANT(n->latch_any || (n->latch_counter >= PROTO_SYNC_COUNTER_MIN &&
                                   n->latch_counter <= PROTO_SYNC_COUNTER_MAX));
        const unsigned mod = n->sync_overflow != 0 ? n->sync_overflow : PROTO_SYNC_COUNTER_MAX;
        const unsigned next = n->last_sync_counter >= mod ? 1u : n->last_sync_counter + 1u;
        INVARIANT(n->latch_any || !n->sync_seen || n->latch_counter == next);
    }
    const uint32_t history = limit_history_count(&n->limit);
    INVARIANT(history <= NODE_LIMIT_HISTORY);
    /* positions from the seat on (a seat records two: y_0 and the step
     * after it), until reset node; NMT start keeps them */
    INVARIANT(n->servo_seated ? history >= 2 : history == 0);
    for (uint32_t s = 0; s < history; s++) {
        for (int j = 0; j < NODE_JOINTS; j++) {
            INVARIANT(isfinite(limit_history_at(&n->limit, s, j)));
        }
    }
    if (history > 0) {  /* P_0 is where the servo is */
        for (int j = 0; j < NODE_JOINTS; j++) {
            INVARIANT(limit_history_at(&n->limit, 0, j) == servo_position_rad(&n->servo[j]));
        }
    }
    const double w = limit_hold_weight(&n->limit);
    INVARIANT(n->servo_seated || w == 0.0);
    INVARIANT(isfinite(w) && w >= 0.0);
    INVARIANT(n->config.max_missed == 0 || n->missed_run <= n->config.max_missed);
    INVARIANT(n->missed_run <= n->missed_since_start);
    INVARIANT(n->missed_since_start <= n->counters.missed);
    INVARIANT(n->rejected_since_start <= n->counters.rejected);
    for (int t = 0; t < 2; t++) {
        INVARIANT(n->tpdo_syncs_left[t] >= 1 && n->tpdo_syncs_left[t] <= PROTO_SYNC_COUNTER_MAX);
    }

    /* counters */
    uint32_t now_c[N_COUNTERS], was_c[N_COUNTERS];
    counters_as_array(&n->counters, now_c);
    counters_as_array(&b->counters, was_c);
    const node_counters_t *c = &n->counters;
    if (reset) {
        if (frame != NULL) {  /* counting starts again from the reset command */
            INVARIANT(c->rx_frames == 0 && c->nmt_commands == 1 && c->tx_frames == 1);
        }
    } else {
        for (size_t i = 0; i < N_COUNTERS; i++) {
            INVARIANT(now_c[i] >= was_c[i]);
        }
        INVARIANT(c->rx_frames == b->counters.rx_frames + (frame != NULL ? 1u : 0u));
        if (frame == NULL) {  /* timers only */
            INVARIANT(c->host_timeouts <= b->counters.host_timeouts + 1u);
        } else {
            /* at most one reason: ignored, malformed, setpoint */
            const uint32_t moved = (c->rx_error_frames - b->counters.rx_error_frames) +
                                   (c->rx_extended - b->counters.rx_extended) +
                                   (c->rx_foreign - b->counters.rx_foreign) +
                                   (c->rx_own_cob_id - b->counters.rx_own_cob_id) +
                                   (c->rx_unknown - b->counters.rx_unknown) +
                                   (c->rx_unsupported - b->counters.rx_unsupported) +
                                   (c->rx_not_operational - b->counters.rx_not_operational) +
                                   (c->rx_ignored_fault - b->counters.rx_ignored_fault) +
                                   (c->rx_ignored_disabled - b->counters.rx_ignored_disabled) +
                                   (c->rx_fd_frames - b->counters.rx_fd_frames) +
                                   (c->rx_rtr_frames - b->counters.rx_rtr_frames) +
                                   (c->rx_bad_length - b->counters.rx_bad_length) +
                                   (c->rx_bad_value - b->counters.rx_bad_value) +
                                   (c->sync_stale - b->counters.sync_stale) +
                                   (c->setpoint_accepted - b->counters.setpoint_accepted) +
                                   (c->setpoint_crc - b->counters.setpoint_crc) +
                                   (c->setpoint_stale - b->counters.setpoint_stale) +
                                   (c->setpoint_repeat - b->counters.setpoint_repeat) +
                                   (c->setpoint_limit - b->counters.setpoint_limit);
            INVARIANT(moved <= 1u);
            INVARIANT(c->rejected - b->counters.rejected <= 1u);
            INVARIANT(c->syncs - b->counters.syncs <= 1u);
        }
    }
}

static void step_process(void)
{
    before_t b = {.counters = r.node.counters, .nmt_state = r.node.nmt_state};
    node_process(&r.node, r.now_us);
    check_step(&b, NULL, false);
    /* nothing left due: the main loop's poll() would not spin */
    INVARIANT(node_next_timer_us(&r.node, r.now_us) > 0);
}

/* Would this frame reset the node's communication? */
static bool is_reset(const node_frame_t *f)
{
    return f->id == PROTO_COB_NMT && f->flags == 0 && f->len == PROTO_NMT_LEN &&
           (f->data[0] == PROTO_NMT_RESET_NODE || f->data[0] == PROTO_NMT_RESET_COMMUNICATION) &&
           (f->data[1] == 0 || f->data[1] == r.config.node_id);
}

/* What the limit rule knew of the servo's motion before a frame. */
typedef struct {
    bool seated;
    double p0[NODE_JOINTS], p1[NODE_JOINTS];  /* P_0, P_1 */
    double w;
    bool sync_seen;
    uint8_t last_counter;
} motion_t;

static motion_t motion_before(const node_t *n)
{
    motion_t m = {.seated = n->servo_seated,
                  .w = limit_hold_weight(&n->limit),
                  .sync_seen = n->sync_seen,
                  .last_counter = n->last_sync_counter};
    for (int j = 0; m.seated && j < NODE_JOINTS; j++) {
        m.p0[j] = limit_history_at(&n->limit, 0, j);
        m.p1[j] = limit_history_at(&n->limit, 1, j);
    }
    return m;
}

/*
 * The limit rule cannot be opened, whatever frames came before (issue 15:
 * an NMT start from another sender, duplicated or out-of-order SYNCs, a
 * far setpoint sent again and again):
 *  - a SYNC that applies a setpoint to a seated servo moves it within the
 *    rule's stride-1 acceleration bound for the hold weight it had:
 *    |P_0' - 2 P_0 + P_1| <= ((A_j + 2 q) G + w K_1 D)(1 + 1e-6); with w = 0
 *    (nothing lost) that is the acceleration limit itself;
 *  - with 0x1019 set, a SYNC whose counter is not ahead of the last one
 *    (a duplicate, or out of order) is no servo step and leaves the hold
 *    weight as it was;
 *  - a SYNC after a refusal (LIMIT), with no SYNC lost before it, does not
 *    widen the hold weight: a refusal is no loss.
 * (Holding the last setpoint may brake harder than the limit: that is the
 * quick stop, not the rule's doing.)
 */
static void check_motion(const motion_t *m, const before_t *b, const node_frame_t *f, bool reset)
{
    const node_t *n = &r.node;
    if (reset) {
        r.refused = false;
        return;
    }
    const bool refused = r.refused;
    if (n->counters.setpoint_limit != b->counters.setpoint_limit) {
        r.refused = true;
    }
    if (n->counters.nmt_commands != b->counters.nmt_commands) {
        /* NMT start restarts the cycle: a SYNC after it without a
         * setpoint is a hold like any other, whatever was refused before */
        r.refused = false;
    }
    if (n->counters.syncs != b->counters.syncs) {
        r.refused = false;
        if (refused && n->counters.sync_gaps == b->counters.sync_gaps) {
            /* a refusal is no loss: the hold after it does not widen */
            INVARIANT(limit_hold_weight(&n->limit) <= m->w);
        }
    }
    if (!m->seated) {
        return;
    }
    const limit_t *l = &n->limit;
    if (n->counters.syncs != b->counters.syncs && n->applied_index == n->sync_index) {
        for (int j = 0; j < NODE_JOINTS; j++) {
            const double d2 = servo_position_rad(&n->servo[j]) - 2.0 * m->p0[j] + m->p1[j];
            const double bound =
                (l->accel_bound_rad[j][0] + m->w * l->hold_accel_rad[0]) * (1.0 + NODE_LIMIT_SLACK);
            INVARIANT(fabs(d2) <= bound * (1.0 + 1e-12));
        }
    }
    const bool sync = f->id == PROTO_COB_SYNC && f->flags == 0 && f->len == PROTO_SYNC_LEN;
    if (sync && b->nmt_state == PROTO_STATE_OPERATIONAL && m->sync_seen && n->sync_overflow != 0) {
        const unsigned mod = n->sync_overflow;
        const unsigned c = f->data[0];
        const unsigned distance = (c + mod - m->last_counter - 1u) % mod + 1u;
        if (c >= 1u && c <= mod && distance > mod / 2u) {
            INVARIANT(n->counters.syncs == b->counters.syncs);
            INVARIANT(limit_hold_weight(l) == m->w);
            for (int j = 0; j < NODE_JOINTS; j++) {
                INVARIANT(servo_position_rad(&n->servo[j]) == m->p0[j]);
            }
        }
    }
}

/* One frame as main.c does it. from_plan: a PLAN setpoint; sync_op: a SYNC the host counted. */
static void deliver(const node_frame_t *f, bool from_plan, bool sync_op)
{
    step_process();
    node_t *n = &r.node;
    before_t b = {.counters = n->counters, .nmt_state = n->nmt_state};
    const bool reset = is_reset(f);
    const bool was_seated = n->servo_seated;
    const motion_t m = motion_before(n);
    node_on_frame(n, f, r.now_us);
    check_step(&b, f, reset);
    check_motion(&m, &b, f, reset);
    if (!was_seated && n->servo_seated) {
        /* the servo starts at rest at the sample it is seated on: the plan
         * must be (nearly) at rest there too, not already moving on (a plan
         * that went on while the node did not follow it: not operational,
         * drive not enabled) */
        const double ts_s = (double)r.config.ts_us * 1e-6;
        for (int j = 0; j < NODE_JOINTS; j++) {
            if (fabs(r.plan_vel[j]) > r.config.accel_limit_rad_s2[j] * ts_s * ts_s) {
                r.plan_valid = false;
            }
        }
    }

    /* the limit rule's soundness, while the plan is valid */
    if (!comm_default(n)) {
        r.plan_valid = false;  /* the host's counting and framing no longer hold */
    }
    if (!reset) {
        if (n->counters.setpoint_accepted != b.counters.setpoint_accepted && !from_plan) {
            r.plan_valid = false;  /* something else was accepted: not the plan */
        }
        if (n->counters.setpoint_limit != b.counters.setpoint_limit && !from_plan) {
            /* something else was refused: if the plan's setpoint for that
             * SYNC is lost, the hold does not widen the allowance (node.h) */
            r.plan_valid = false;
        }
        if (n->counters.syncs != b.counters.syncs && !sync_op) {
            r.plan_valid = false;  /* a SYNC the host did not count */
        }
        if (sync_op && n->counters.syncs == b.counters.syncs &&
            b.nmt_state != PROTO_STATE_OPERATIONAL && n->servo_seated) {
            /* the host counted a SYNC the node ignored (not operational): its
             * servo did not step, and the NMT start after it forgets the gap,
             * so the plan no longer runs on the servo's time */
            r.plan_valid = false;
        }
        if (r.plan_valid && from_plan) {
            INVARIANT(n->counters.setpoint_limit == b.counters.setpoint_limit);
        }
    }
    if (!n->servo_seated && !n->sync_seen && limit_history_count(&n->limit) == 0 &&
        !n->latch_full) {
        /* reset node: the servo starts afresh where the next setpoint is (after
         * an NMT start it goes on moving as it did: the plan must too), and
         * at rest there: the plan starts at rest */
        r.plan_valid = true;
        for (int j = 0; j < NODE_JOINTS; j++) {
            r.plan_vel[j] = 0.0;
        }
        r.plan_index = r.host_index;
    }
}

static void send_frame(uint32_t id, uint8_t len, uint8_t flags, const uint8_t *data)
{
    node_frame_t f;
    memset(&f, 0, sizeof(f));
    f.id = id;
    f.len = len;
    f.flags = flags;
    memcpy(f.data, data, len < PROTO_MAX_LEN ? len : PROTO_MAX_LEN);
    deliver(&f, false, false);
}

static void send_setpoint(const int32_t raw[NODE_JOINTS], uint8_t counter, bool corrupt,
                          bool foreign_crc, bool from_plan)
{
    node_frame_t f;
    memset(&f, 0, sizeof(f));
    f.id = own(PROTO_COB_RPDO1_BASE);
    f.len = PROTO_SETPOINT_LEN;
    /* by hand, not proto_setpoint_pack(): any counter byte goes */
    for (int j = 0; j < NODE_JOINTS; j++) {
        uint32_t u;
        memcpy(&u, &raw[j], sizeof(u));
        f.data[3 * j] = (uint8_t)(u & 0xFFu);
        f.data[3 * j + 1] = (uint8_t)((u >> 8) & 0xFFu);
        f.data[3 * j + 2] = (uint8_t)((u >> 16) & 0xFFu);
    }
    f.data[6] = counter;
    const uint16_t crc_cob = (uint16_t)(foreign_crc ? PROTO_COB_RPDO1_BASE + other_node() : f.id);
    f.data[7] = proto_setpoint_crc(crc_cob, f.data);
    if (corrupt) {
        f.data[7] ^= 0x5Au;
    }
    deliver(&f, from_plan, false);
}

/* Indices worth asking for: every object of od.c, axis 2, and a few that are not. */
static const uint16_t sdo_indices[32] = {
    0x1000, 0x1A00, 0x1019, 0x1006, 0x1008, 0x1800, 0x1016, 0x1017, 0x1018, 0x1400, 0x1401,
    0x1600, 0x1A01, 0x2000, 0x2010, 0x2011, 0x2020, 0x6040, 0x6041, 0x6060, 0x6065, 0x6066,
    0x607A, 0x60C2, 0x60F4, 0x6840, 0x6841, 0x6860, 0x6865, 0x687A, 0x7041, 0x1234};

/* An SDO request: command by p, then index selector, sub, 4 data bytes. */
static void send_sdo(unsigned p, const uint8_t b[6])
{
    static const uint8_t commands[16] = {0x40, 0x2F, 0x2B, 0x27, 0x23, 0x22, 0x21, 0x60,
                                         0x70, 0x80, 0xA0, 0xC0, 0x00, 0xE0, 0x40, 0xFF};
    node_frame_t f;
    memset(&f, 0, sizeof(f));
    f.id = own(PROTO_COB_SDO_RX_BASE);
    f.len = PROTO_SDO_LEN;
    const uint16_t index = sdo_indices[b[0] % 32u];
    f.data[0] = p == 15u ? b[0] : commands[p];
    f.data[1] = (uint8_t)(index & 0xFFu);
    f.data[2] = (uint8_t)(index >> 8);
    f.data[3] = (uint8_t)(b[1] % 8u == 7u ? b[1] : b[1] % 8u);
    memcpy(&f.data[4], &b[2], 4);
    deliver(&f, false, false);
}

/* A controlword: p bit 0 axis, bit 1 by RPDO2 (else SDO), bit 2 a command
 * from the list (cw[0] selects) rather than the raw value. */
static void send_controlword(unsigned p, const uint8_t cw[2])
{
    static const uint16_t commands[8] = {0x06, 0x07, 0x0F, 0x02, 0x00, 0x80, 0x0B, 0x8F};
    const uint16_t value =
        (p & 4u) ? commands[cw[0] % 8u] : (uint16_t)((unsigned)cw[0] | (unsigned)cw[1] << 8);
    const unsigned axis = p & 1u;
    node_frame_t f;
    memset(&f, 0, sizeof(f));
    if (p & 2u) {
        f.id = own(PROTO_COB_RPDO2_BASE);
        f.len = PROTO_CONTROLWORDS_LEN;
        for (unsigned j = 0; j < NODE_JOINTS; j++) {  /* the other axis keeps its own */
            const uint16_t v = j == axis ? value : r.node.axis[j].controlword;
            f.data[2 * j] = (uint8_t)(v & 0xFFu);
            f.data[2 * j + 1] = (uint8_t)(v >> 8);
        }
    } else {
        const uint16_t index = (uint16_t)(0x6040u + axis * OD_AXIS_OFFSET);
        f.id = own(PROTO_COB_SDO_RX_BASE);
        f.len = PROTO_SDO_LEN;
        f.data[0] = 0x2B;
        f.data[1] = (uint8_t)(index & 0xFFu);
        f.data[2] = (uint8_t)(index >> 8);
        f.data[4] = (uint8_t)(value & 0xFFu);
        f.data[5] = (uint8_t)(value >> 8);
    }
    deliver(&f, false, false);
}

static uint8_t next_counter(void)
{
    return proto_sync_next(r.host_counter == 0 ? PROTO_SYNC_COUNTER_MAX : r.host_counter);
}

static void send_sync(unsigned skip)
{
    if (skip > 0u && !r.node.sync_seen && r.node.servo_seated) {
        /* SYNCs lost across an NMT start: it restarts the counter rule, so
         * the node cannot count them, and the servo is that many samples
         * behind a plan that moved on (node.h, "Guaranteed") */
        r.plan_valid = false;
    }
    for (unsigned i = 0; i <= skip; i++) {
        r.host_counter = next_counter();
        r.host_index++;
    }
    const uint8_t c = r.host_counter;
    node_frame_t f;
    memset(&f, 0, sizeof(f));
    f.id = PROTO_COB_SYNC;
    f.len = PROTO_SYNC_LEN;
    f.data[0] = c;
    deliver(&f, false, true);
}

static void advance(uint64_t dt_us)
{
    r.now_us += dt_us;
    step_process();
}

/*
 * One plan sample for the next SYNC: second differences d[j] (p + 1) / 127
 * of the acceleration limit, velocity kept within the velocity limit,
 * rounded to quanta. Samples for SYNCs the plan missed move on at constant
 * velocity. Valid while every |d| (p + 1) <= 127 and nothing saturates.
 */
static void plan_step(const int8_t d[NODE_JOINTS], unsigned p)
{
    const double ts_s = (double)r.config.ts_us * 1e-6;
    const uint64_t target = r.host_index + 1u;
    int32_t raw[NODE_JOINTS];
    bool saturated = false;
    const bool repeat = r.plan_index >= target;  /* this SYNC has its sample already */
    for (int j = 0; j < NODE_JOINTS; j++) {
        const double a_max = r.config.accel_limit_rad_s2[j] * ts_s * ts_s;
        const double v_max = r.config.vel_limit_rad_s[j] * ts_s;
        if (!repeat) {
            for (uint64_t i = r.plan_index + 1u; i < target && i < r.plan_index + 300u; i++) {
                r.plan_pos[j] += r.plan_vel[j];
            }
            if (target - r.plan_index >= 300u) {
                r.plan_valid = false;
            }
            if (abs(d[j]) * (int)(p + 1u) > 127) {
                r.plan_valid = false;
            }
            double v = r.plan_vel[j] + (double)d[j] * (double)(p + 1u) / 127.0 * a_max;
            if (v_max > 0.0) {
                v = v > v_max ? v_max : v < -v_max ? -v_max : v;
            }
            if (fabs(v) > NODE_LIMIT_HOLD_STEP_RAD) {
                r.plan_valid = false;  /* steps beyond the allowance for a hold (node.h) */
            }
            r.plan_vel[j] = v;
            r.plan_pos[j] += v;
        }
        if (!isfinite(r.plan_pos[j]) || fabs(r.plan_pos[j]) > 4.19) {
            r.plan_pos[j] = 0.0;  /* back in range: a jump */
            r.plan_vel[j] = 0.0;
            r.plan_valid = false;
        }
        saturated = proto_position_encode(r.plan_pos[j], &raw[j]) != 0 || saturated;
    }
    r.plan_index = target;
    if (saturated) {
        r.plan_valid = false;
    }
    send_setpoint(raw, next_counter(), false, false, true);
}

/* ---- records ------------------------------------------------------------ */

static int32_t int24_le(const uint8_t b[3])
{
    uint32_t v = (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16;
    if (v & 0x800000u) {
        v |= 0xFF000000u;
    }
    int32_t s;
    memcpy(&s, &v, sizeof(s));
    return s;
}

static void record(input_t *in, uint8_t op_byte)
{
    const unsigned op = (op_byte & 0x0Fu) % FUZZ_OP_COUNT;
    const unsigned p = op_byte >> 4;
    uint8_t b[8];
    switch (op) {
    case FUZZ_OP_RAW: {
        uint8_t hdr[3];
        if (!take(in, hdr, 3)) {
            return;
        }
        const uint8_t len = (uint8_t)(hdr[2] % 65u);
        uint8_t payload[8] = {0};
        if (!take(in, payload, len < 8 ? len : 8)) {
            return;
        }
        send_frame((uint32_t)hdr[0] | (uint32_t)hdr[1] << 8, len, (uint8_t)p, payload);
        break;
    }
    case FUZZ_OP_NMT: {
        if (!take(in, b, 2)) {
            return;
        }
        static const uint8_t cmds[5] = {PROTO_NMT_START, PROTO_NMT_STOP,
                                        PROTO_NMT_ENTER_PRE_OPERATIONAL, PROTO_NMT_RESET_NODE,
                                        PROTO_NMT_RESET_COMMUNICATION};
        const uint8_t nodes[4] = {0, r.config.node_id, r.config.node_id, b[1]};
        const uint8_t d[2] = {(p & 8u) ? b[0] : cmds[b[0] % 5u], nodes[p & 3u]};
        send_frame(PROTO_COB_NMT, PROTO_NMT_LEN, 0, d);
        break;
    }
    case FUZZ_OP_SYNC:
        if (p == 15u) {
            if (!take(in, b, 1)) {
                return;
            }
            r.plan_valid = false;  /* the host's count no longer holds */
            r.host_counter = b[0];
            node_frame_t f;
            memset(&f, 0, sizeof(f));
            f.id = PROTO_COB_SYNC;
            f.len = PROTO_SYNC_LEN;
            f.data[0] = b[0];
            deliver(&f, false, true);
            if (b[0] < PROTO_SYNC_COUNTER_MIN || b[0] > PROTO_SYNC_COUNTER_MAX) {
                r.host_counter = 0;
            }
        } else {
            send_sync(p);
        }
        break;
    case FUZZ_OP_SETPOINT: {
        if (!take(in, b, 6)) {
            return;
        }
        const int32_t raw[2] = {int24_le(&b[0]), int24_le(&b[3])};
        uint8_t counter = next_counter();
        if ((p & 1u) && !take(in, &counter, 1)) {
            return;
        }
        for (int j = 0; j < NODE_JOINTS; j++) {  /* the plan goes on from here: a jump */
            r.plan_pos[j] = proto_position_decode(raw[j]);
            r.plan_vel[j] = 0.0;
        }
        r.plan_valid = false;
        send_setpoint(raw, counter, (p & 2u) != 0, (p & 4u) != 0, false);
        break;
    }
    case FUZZ_OP_PLAN: {
        if (!take(in, b, 2)) {
            return;
        }
        const int8_t d[2] = {(int8_t)b[0], (int8_t)b[1]};
        plan_step(d, p);
        break;
    }
    case FUZZ_OP_HOST_HB: {
        uint8_t state = PROTO_STATE_OPERATIONAL;
        if (p != 0 && !take(in, &state, 1)) {
            return;
        }
        send_frame(PROTO_COB_HOST_HEARTBEAT, PROTO_HEARTBEAT_LEN, 0, &state);
        break;
    }
    case FUZZ_OP_TIME:
        if (!take(in, b, 2)) {
            return;
        }
        advance(((uint64_t)b[0] | (uint64_t)b[1] << 8) << (p % 12u));
        break;
    case FUZZ_OP_CYCLE: {
        if (!take(in, b, 2)) {
            return;
        }
        const int8_t d[2] = {(int8_t)b[0], (int8_t)b[1]};
        for (unsigned i = 0; i <= p; i++) {
            plan_step(d, 0);
            send_sync(0);
            advance(r.config.ts_us);
        }
        break;
    }
    case FUZZ_OP_SILENT:
        for (unsigned i = 0; i <= p; i++) {
            send_sync(0);
            advance(r.config.ts_us);
        }
        break;
    case FUZZ_OP_ID_RAW: {
        uint8_t hdr[2];
        if (!take(in, hdr, 2)) {
            return;
        }
        const uint32_t ids[16] = {PROTO_COB_NMT,
                                  PROTO_COB_SYNC,
                                  own(PROTO_COB_RPDO1_BASE),
                                  PROTO_COB_HOST_HEARTBEAT,
                                  own(PROTO_COB_EMCY_BASE),
                                  own(PROTO_COB_TPDO1_BASE),
                                  own(PROTO_COB_TPDO2_BASE),
                                  own(PROTO_COB_HEARTBEAT_BASE),
                                  PROTO_COB_RPDO1_BASE + other_node(),
                                  own(PROTO_COB_RPDO2_BASE),
                                  own(PROTO_COB_SDO_RX_BASE),
                                  own(PROTO_COB_SDO_TX_BASE),
                                  PROTO_COB_HEARTBEAT_BASE + other_node(),
                                  0x100u,
                                  0x7E5u,
                                  PROTO_COB_ID_MAX};
        const uint8_t len = (uint8_t)(hdr[0] % 65u);
        uint8_t payload[8] = {0};
        if (!take(in, payload, len < 8 ? len : 8)) {
            return;
        }
        send_frame(ids[p], len, (uint8_t)(hdr[1] & 0x0Fu), payload);
        break;
    }
    case FUZZ_OP_SDO: {
        uint8_t b6[6];
        if (!take(in, b6, sizeof(b6))) {
            return;
        }
        send_sdo(p, b6);
        break;
    }
    case FUZZ_OP_CONTROLWORD: {
        uint8_t cw[2];
        if (!take(in, cw, sizeof(cw))) {
            return;
        }
        send_controlword(p, cw);
        break;
    }
    case FUZZ_OP_PROCESS:
    default:
        step_process();
        break;
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    input_t in = {.p = data, .left = size};
    uint8_t c[FUZZ_CONFIG_LEN] = {0};
    (void)take(&in, c, sizeof(c));  /* a short input runs the defaults */
    memset(&r, 0, sizeof(r));
    configure(c);
    r.now_us = 1000000u;
    if (servo_check_gains(r.config.kp_per_s, r.config.kv_per_s, (double)r.config.ts_us * 1e-6,
                          NULL) != SERVO_GAINS_OK) {
        /* gains the node refuses (servo.h): refused, then the defaults */
        INVARIANT(node_init(&r.node, &r.config) == -EINVAL);
        node_config_t d;
        node_config_default(&d);
        r.config.kp_per_s = d.kp_per_s;
        r.config.kv_per_s = d.kv_per_s;
        r.config.ts_us = d.ts_us;
        r.tight_bound = true;
    }
    INVARIANT(node_init(&r.node, &r.config) == 0);
    before_t b = {.counters = r.node.counters, .nmt_state = PROTO_STATE_BOOT_UP};
    check_step(&b, NULL, true);  /* the boot-up message */
    r.plan_valid = true;
    step_process();
    uint8_t op;
    while (take(&in, &op, 1)) {
        record(&in, op);
    }
#ifdef FUZZ_STATS  /* what an input did (replay_main.c built with -DFUZZ_STATS) */
    const node_counters_t *k = &r.node.counters;
    fprintf(stderr,
            "fuzz_node: state 0x%02x fault %u, plan valid %d: syncs %u, accepted %u, limit %u, "
            "missed %u, setpoint timeouts %u, host timeouts %u, rejected %u, emcy %u, tx %u, "
            "sdo %u (aborts %u), controlwords %u, following errors %u, axes %d %d\n",
            r.node.nmt_state, r.node.fault, r.plan_valid, k->syncs, k->setpoint_accepted,
            k->setpoint_limit, k->missed, k->setpoint_timeouts, k->host_timeouts, k->rejected,
            k->emcy_sent, k->tx_frames, k->sdo_requests, k->sdo_aborts, k->controlwords,
            k->following_errors, (int)r.node.axis[0].state, (int)r.node.axis[1].state);
#endif
    return 0;
}
