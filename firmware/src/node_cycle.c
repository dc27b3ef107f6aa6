/*
 * node_cycle.c - the node's SYNC-driven servo cycle (node.h): RPDO1
 * setpoints and their checks (CRC, counter, the limit rule of limit.h),
 * the SYNC (apply or hold, servo step, TPDO1, every 100th TPDO2, the
 * setpoint timeout), RPDO2 controlwords and the CiA 402 drives of
 * drive.h. node.c dispatches the frames here (node_priv.h).
 */
#include "node.h"

#include <string.h>

#include "node_od.h"
#include "node_priv.h"

/* ---- joint limit rule (limit.h) ----------------------------------------- */

static uint16_t limit_emcy_code(limit_verdict_t v)
{
    return v == LIMIT_ACCEL ? PROTO_EMCY_SETPOINT_ACCEL : PROTO_EMCY_SETPOINT_VEL;
}

/* A setpoint refused by the limit rule: LIMIT, one EMCY per run. */
static void refuse_for_limit(node_t *n, limit_verdict_t verdict, uint8_t joint)
{
    node_reject(n, &n->counters.setpoint_limit);
    n->status_pending |= PROTO_STATUS_LIMIT;
    n->limit_refused = true;
    if (!n->limit_active) {  /* one EMCY per run of refusals */
        n->limit_active = true;
        node_errors_changed(n);
        node_queue_emcy(n, limit_emcy_code(verdict), joint);
    }
}

/* A setpoint passed every check: latch it for its SYNC, end a LIMIT run. */
static void latch(node_t *n, const int32_t raw[NODE_JOINTS], uint8_t counter, bool any)
{
    n->latch_full = true;
    n->latch_any = any;
    n->latch_counter = counter;
    for (int j = 0; j < NODE_JOINTS; j++) {
        n->latch_raw[j] = raw[j];
        n->target_raw[j] = raw[j];
    }
    node_count(&n->counters.setpoint_accepted);
    if (n->limit_active) {
        n->limit_active = false;
        node_errors_changed(n);
    }
}

static double hold_rad(const node_t *n, int j);

/* ---- setpoints ---------------------------------------------------------- */

/* The protected setpoint frame (proto/README.md): CRC, counter, limit rule. */
static void on_setpoint(node_t *n, const node_frame_t *f)
{
    proto_setpoint_t sp;
    if (proto_setpoint_unpack(&sp, f->data, f->len) != 0) {
        node_reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        node_count(&n->counters.rx_not_operational);
        return;
    }
    if (n->fault != 0) {
        node_count(&n->counters.rx_ignored_fault);
        return;
    }
    if (!node_drives_enabled(n)) {
        node_count(&n->counters.rx_ignored_disabled);
        return;
    }
    /* CRC first: the counter of a corrupted frame is not to be trusted. */
    if (!proto_setpoint_crc_ok((uint16_t)f->id, f->data, f->len)) {
        node_reject(n, &n->counters.setpoint_crc);
        return;
    }
    if (n->latch_full) {
        node_reject(n, sp.counter == n->latch_counter ? &n->counters.setpoint_repeat
                                                      : &n->counters.setpoint_stale);
        return;
    }
    const bool counter_valid =
        sp.counter >= PROTO_SYNC_COUNTER_MIN && sp.counter <= node_sync_modulus(n);
    const bool counter_expected =
        !n->sync_seen || sp.counter == node_sync_next(n, n->last_sync_counter);
    if (!counter_valid || !counter_expected) {
        node_reject(n, &n->counters.setpoint_stale);
        return;
    }
    uint8_t joint = 0;
    double u_rad[NODE_JOINTS];
    for (int j = 0; j < NODE_JOINTS; j++) {
        u_rad[j] = proto_position_decode(sp.position_raw[j]);
    }
    const limit_verdict_t verdict = limit_check(&n->limit, n->servo, u_rad, &joint);
    if (verdict != LIMIT_OK) {
        refuse_for_limit(n, verdict, joint);
        return;
    }
    for (int j = 0; j < NODE_JOINTS; j++) {
        n->setpoint_raw[j] = sp.position_raw[j];
    }
    n->setpoint_counter = sp.counter;
    n->setpoint_crc = f->data[7];
    latch(n, sp.position_raw, sp.counter, false);
}

/*
 * CSP targets (0x607A, 0x687A) from a mapped RPDO or SDO, have[j] for the
 * joints given: the others keep the target latched for the next SYNC, or
 * hold. No counter and no CRC: the limit rule, then latched for whichever
 * SYNC comes next (a later one before it replaces it). Returns 0, or the
 * SDO abort code; counted only for a PDO (by_pdo).
 */
static uint32_t on_targets(node_t *n, const int32_t raw[NODE_JOINTS], const bool have[NODE_JOINTS],
                           bool by_pdo)
{
    uint32_t *ignored = NULL;
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        ignored = &n->counters.rx_not_operational;
    } else if (n->fault != 0) {
        ignored = &n->counters.rx_ignored_fault;
    } else if (!node_drives_enabled(n)) {
        ignored = &n->counters.rx_ignored_disabled;
    }
    if (ignored != NULL) {
        if (by_pdo) {
            node_count(ignored);
        }
        return OD_ABORT_STATE;
    }
    int32_t u_raw[NODE_JOINTS];
    double u_rad[NODE_JOINTS];
    for (int j = 0; j < NODE_JOINTS; j++) {
        u_raw[j] = have[j]         ? raw[j]
                   : n->latch_full ? n->latch_raw[j]
                                   : od_increments(hold_rad(n, j));
        u_rad[j] = proto_position_decode(u_raw[j]);
    }
    uint8_t joint = 0;
    const limit_verdict_t verdict = limit_check(&n->limit, n->servo, u_rad, &joint);
    if (verdict != LIMIT_OK) {
        refuse_for_limit(n, verdict, joint);
        return OD_ABORT_STORE;
    }
    latch(n, u_raw, n->sync_seen ? node_sync_next(n, n->last_sync_counter) : 0u, true);
    return 0;
}

uint32_t node_target_by_sdo(node_t *n, int axis, int32_t raw)
{
    int32_t t[NODE_JOINTS] = {0};
    bool have[NODE_JOINTS] = {false};
    t[axis] = raw;
    have[axis] = true;
    return on_targets(n, t, have, false);
}

/* An RPDO by its mapping: every value checked first (none is acted on if
 * one is out of range), then the controlwords and modes at once, then the
 * targets for the next SYNC. */
static void on_mapped_rpdo(node_t *n, const od_pdo_t *p, const node_frame_t *f)
{
    if (f->len != od_pdo_length(p)) {
        node_reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        node_count(&n->counters.rx_not_operational);
        return;
    }
    od_var_t vars[OD_PDO_MAP_MAX];
    int axes[OD_PDO_MAP_MAX];
    uint32_t values[OD_PDO_MAP_MAX];
    unsigned at = 0;
    for (unsigned i = 0; i < p->count; i++) {
        uint8_t bytes = 0;
        if (od_map_resolve(p->map[i], true, &vars[i], &axes[i], &bytes) != 0 || at + bytes > 8u) {
            node_reject(n, &n->counters.rx_bad_value);  /* cannot happen: od.c checked it */
            return;
        }
        uint32_t v = 0;
        for (unsigned b = 0; b < bytes; b++) {
            v |= (uint32_t)f->data[at + b] << (8u * b);
        }
        if (bytes < 4u && vars[i] == OD_VAR_TARGET && (v >> (8u * bytes - 1u)) != 0) {
            v |= ~0u << (8u * bytes);  /* cannot happen: 0x607A maps as 32 bits */
        }
        at += bytes;
        values[i] = v;
        if (od_check_value(&node_od_app, n, vars[i], axes[i], v) != 0) {
            node_reject(n, &n->counters.rx_bad_value);
            return;
        }
    }
    int32_t targets[NODE_JOINTS] = {0};
    bool have[NODE_JOINTS] = {false};
    bool controlwords = false;
    for (unsigned i = 0; i < p->count; i++) {
        if (vars[i] == OD_VAR_TARGET) {
            memcpy(&targets[axes[i]], &values[i], sizeof(int32_t));
            have[axes[i]] = true;
        } else {
            controlwords = controlwords || vars[i] == OD_VAR_CONTROLWORD;
            (void)node_od_app.write(n, vars[i], axes[i], values[i]);
        }
    }
    if (controlwords) {
        node_count(&n->counters.controlwords);
    }
    if (have[0] || have[1]) {
        (void)on_targets(n, targets, have, true);
    }
}

void node_on_rpdo(node_t *n, int pdo, const node_frame_t *f)
{
    const od_pdo_t *p = &n->pdo[pdo];
    if (od_pdo_is_protected(p)) {
        on_setpoint(n, f);
    } else {
        on_mapped_rpdo(n, p, f);
    }
}

/* ---- CiA 402 (drive.h) -------------------------------------------------- */

/* Every axis lets the node follow setpoints (always without --cia402). */
bool node_drives_enabled(const node_t *n)
{
    for (int j = 0; j < NODE_JOINTS; j++) {
        if (!drive_enabled(&n->axis[j])) {
            return false;
        }
    }
    return true;
}

uint16_t node_statusword(const node_t *n, int axis)
{
    const bool following = n->fault == 0 && node_drives_enabled(n);
    return drive_statusword(&n->axis[axis], n->fault != 0, n->nmt_state == PROTO_STATE_OPERATIONAL,
                            following);
}

void node_controlword(node_t *n, int axis, uint16_t cw)
{
    if (drive_controlword(&n->axis[axis], cw, n->fault != 0) == DRIVE_FAULT_RESET) {
        node_errors_changed(n);
    }
}

/* At each SYNC: a following error beyond 0x6065 for longer than 0x6066
 * trips the axis (--cia402): EMCY 0x8611. */
static void check_following_error(node_t *n, const double u_rad[NODE_JOINTS],
                                  const double y_rad[NODE_JOINTS])
{
    for (int j = 0; j < NODE_JOINTS; j++) {
        if (drive_following_error(&n->axis[j], u_rad[j], y_rad[j]) == DRIVE_TRIPPED) {
            node_count(&n->counters.following_errors);
            node_errors_changed(n);
            node_queue_emcy(n, PROTO_EMCY_FOLLOWING_ERROR, (uint8_t)j);
        }
    }
}

/* ---- SYNC: one servo cycle ---------------------------------------------- */

/* The setpoint held when none is applied: the last applied one, or where
 * the servo is if none was applied since reset. */
static double hold_rad(const node_t *n, int j)
{
    return n->servo_seated ? n->applied_rad[j] : servo_position_rad(&n->servo[j]);
}

/* The feedback objects of this SYNC (0x2000, 0x2001, 0x6064), then every
 * valid TPDO whose n-th SYNC this is, packed by its mapping. */
static void queue_tpdos(node_t *n, const double y_rad[NODE_JOINTS], uint8_t counter, uint8_t status)
{
    for (int j = 0; j < NODE_JOINTS; j++) {
        n->actual_rad[j] = y_rad[j];
        n->feedback_raw[j] = 0;
        if (proto_position_encode(y_rad[j], &n->feedback_raw[j]) != 0) {
            node_count(&n->counters.feedback_saturated);
        }
    }
    n->feedback_byte = (uint8_t)((counter % PROTO_CYCLE_MODULUS) | (unsigned)status << 4);
    for (int t = 0; t < 2; t++) {
        const od_pdo_t *p = &n->pdo[OD_TPDO1 + t];
        if (n->tpdo_syncs_left[t] > 1u) {
            n->tpdo_syncs_left[t]--;
            continue;
        }
        n->tpdo_syncs_left[t] = p->type;
        if ((p->cob_id & OD_COB_NOT_VALID) != 0) {
            continue;
        }
        uint8_t data[PROTO_MAX_LEN];
        node_tx_push(n, p->cob_id & PROTO_COB_ID_MAX, data, od_tpdo_pack(&node_od_app, n, p, data));
    }
}

/*
 * A SYNC: with a counter (0x1019 = 2..240, one byte, 1..0x1019) or without
 * (0x1019 = 0: no byte, or one that is ignored; the node counts the SYNCs
 * itself, 1..240, and cannot see lost ones). With a counter, one whose
 * counter is not ahead of the last one by 1 .. 0x1019 / 2 (a duplicate, or
 * one out of order) is rejected (sync_stale): no servo step, no TPDO;
 * ahead by more than one, the SYNCs between are lost ones. Without a
 * counter every SYNC is a new one: a duplicate cannot be told from the
 * next SYNC, and steps the servo with the setpoint held, as a lost
 * setpoint does (README, "What the limit rule resists").
 */
void node_on_sync(node_t *n, const node_frame_t *f)
{
    proto_sync_t sync = {.counter = 0};
    const bool counted = n->sync_overflow != 0;
    if (counted ? proto_sync_unpack(&sync, f->data, f->len) != 0 : f->len > PROTO_SYNC_LEN) {
        node_reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        node_count(&n->counters.rx_not_operational);
        return;
    }
    const unsigned modulus = node_sync_modulus(n);
    if (!counted) {
        sync.counter = n->sync_seen ? node_sync_next(n, n->last_sync_counter) : 1u;
    }
    const uint8_t counter = sync.counter;
    unsigned lost_syncs = 0;  /* SYNCs lost since the last one */
    if (counter < PROTO_SYNC_COUNTER_MIN || counter > modulus) {
        node_reject(n, &n->counters.rx_bad_value);
        return;
    }
    if (n->sync_seen) {
        /* SYNCs since the last one: the counter distance, 1..modulus (the
         * modulus for the same counter again). */
        const unsigned ahead = (unsigned)counter + modulus - n->last_sync_counter;
        const unsigned distance = (ahead - 1u) % modulus + 1u;
        if (counted && distance > modulus / 2u) {
            /* Not ahead of the last one: a duplicate (the same counter) or
             * one out of order. SYNCs are counted by their counter, not by
             * arrival: it is no new sample, and taking it for a run of lost
             * SYNCs would widen the limit rule's allowance (issue 15). */
            node_reject(n, &n->counters.sync_stale);
            return;
        }
        if (counter != node_sync_next(n, n->last_sync_counter)) {
            node_count(&n->counters.sync_gaps);
        }
        n->sync_index += distance;
        lost_syncs = distance - 1u;
    } else {
        n->sync_index++;  /* the first since NMT start: SYNCs lost before it are not seen */
    }
    n->sync_seen = true;
    n->last_sync_counter = counter;
    node_count(&n->counters.syncs);

    /* Which setpoint acts over this sample. */
    bool have_setpoint = false;
    if (n->latch_full) {
        if (n->latch_any || n->latch_counter == counter) {
            have_setpoint = true;
        } else {
            node_count(&n->counters.setpoint_unused);
        }
        n->latch_full = false;
    }
    uint8_t status = 0;
    double u_rad[NODE_JOINTS];
    if (n->fault != 0 || !node_drives_enabled(n)) {
        status |= PROTO_STATUS_FAULT;  /* not following setpoints */
        for (int j = 0; j < NODE_JOINTS; j++) {
            u_rad[j] = hold_rad(n, j);
        }
    } else if (have_setpoint) {
        for (int j = 0; j < NODE_JOINTS; j++) {
            u_rad[j] = proto_position_decode(n->latch_raw[j]);
            if (!n->servo_seated) {
                servo_reset(&n->servo[j], u_rad[j]);  /* y_0 = u_0 */
            }
            n->applied_rad[j] = u_rad[j];
        }
        if (!n->servo_seated) {
            limit_seat(&n->limit, n->servo);  /* y_0, where the servo was seated */
        }
        n->servo_seated = true;
        n->missed_run = 0;
    } else {
        status |= PROTO_STATUS_MISSED;
        node_count(&n->counters.missed);
        node_count(&n->missed_since_start);
        node_count(&n->missed_run);
        for (int j = 0; j < NODE_JOINTS; j++) {
            u_rad[j] = hold_rad(n, j);
        }
        if (n->config.max_missed != 0 && n->missed_run >= n->config.max_missed) {
            /* Setpoint timeout: quick stop, holding where it is told to. */
            n->fault |= NODE_FAULT_SETPOINT_TIMEOUT;
            node_count(&n->counters.setpoint_timeouts);
            node_errors_changed(n);
            node_queue_emcy(n, PROTO_EMCY_RPDO_TIMEOUT, PROTO_EMCY_JOINT_NODE);
            status |= PROTO_STATUS_FAULT;
        }
    }

    /* y_k is sampled at this SYNC, before u_k acts. */
    double y_rad[NODE_JOINTS];
    for (int j = 0; j < NODE_JOINTS; j++) {
        y_rad[j] = servo_position_rad(&n->servo[j]);
        (void)servo_step(&n->servo[j], u_rad[j]);
    }
    if (n->servo_seated) {  /* the limit rule's history of the joint motion */
        for (unsigned i = 0; i < lost_syncs; i++) {
            limit_lost_step(&n->limit);  /* a step skipped: its setpoint never acted */
        }
        const bool applied = have_setpoint && n->fault == 0 && node_drives_enabled(n);
        if (applied) {
            n->applied_index = n->sync_index;
        }
        const uint64_t since =
            n->sync_index > n->applied_index ? n->sync_index - n->applied_index : 1u;
        /* A setpoint held because the rule refused the one for this SYNC is
         * no lost frame: a valid plan is never refused, and widening the
         * allowance for it would let a setpoint sent again and again through
         * after a few refusals (issue 15). */
        const bool widen = !applied && !n->limit_refused;
        limit_step(&n->limit, n->servo, widen ? (double)since : 0.0);
    }
    n->limit_refused = false;
    check_following_error(n, u_rad, y_rad);

    status |= n->status_pending;
    n->status_pending = 0;
    queue_tpdos(n, y_rad, counter, status);
}
