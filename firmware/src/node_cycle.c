/*
 * node_cycle.c - the node's SYNC-driven servo cycle (node.h): RPDO1
 * setpoints and their checks (CRC, counter, the limit rule of limit.h),
 * the SYNC (apply or hold, servo step, TPDO1, every 100th TPDO2, the
 * setpoint timeout), RPDO2 controlwords and the CiA 402 drives of
 * drive.h. node.c dispatches the frames here (node_priv.h).
 */
#include "node.h"

#include "node_priv.h"

static uint16_t saturate_u16(uint32_t v)
{
    return v > UINT16_MAX ? (uint16_t)UINT16_MAX : (uint16_t)v;
}

/* ---- joint limit rule (limit.h) ----------------------------------------- */

static uint16_t limit_emcy_code(limit_verdict_t v)
{
    return v == LIMIT_ACCEL ? PROTO_EMCY_SETPOINT_ACCEL : PROTO_EMCY_SETPOINT_VEL;
}

/* ---- setpoints ---------------------------------------------------------- */

void node_on_setpoint(node_t *n, const node_frame_t *f)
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
        sp.counter >= PROTO_SYNC_COUNTER_MIN && sp.counter <= PROTO_SYNC_COUNTER_MAX;
    const bool counter_expected =
        !n->sync_seen || sp.counter == proto_sync_next(n->last_sync_counter);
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
        node_reject(n, &n->counters.setpoint_limit);
        n->status_pending |= PROTO_STATUS_LIMIT;
        if (!n->limit_active) {  /* one EMCY per run of refusals */
            n->limit_active = true;
            node_errors_changed(n);
            node_queue_emcy(n, limit_emcy_code(verdict), joint);
        }
        return;
    }
    n->latch_full = true;
    n->latch_counter = sp.counter;
    for (int j = 0; j < NODE_JOINTS; j++) {
        n->latch_raw[j] = sp.position_raw[j];
        n->setpoint_raw[j] = sp.position_raw[j];
    }
    n->setpoint_counter = sp.counter;
    n->setpoint_crc = f->data[7];
    node_count(&n->counters.setpoint_accepted);
    if (n->limit_active) {
        n->limit_active = false;
        node_errors_changed(n);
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

/* ---- RPDO2 -------------------------------------------------------------- */

void node_on_controlwords(node_t *n, const node_frame_t *f)
{
    if (f->len != PROTO_CONTROLWORDS_LEN) {
        node_reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        node_count(&n->counters.rx_not_operational);
        return;
    }
    node_count(&n->counters.controlwords);
    for (int j = 0; j < NODE_JOINTS; j++) {
        node_controlword(n, j, (uint16_t)(f->data[2 * j] | (uint16_t)(f->data[2 * j + 1] << 8)));
    }
}

/* ---- SYNC: one servo cycle ---------------------------------------------- */

/* The setpoint held when none is applied: the last applied one, or where
 * the servo is if none was applied since reset. */
static double hold_rad(const node_t *n, int j)
{
    return n->servo_seated ? n->applied_rad[j] : servo_position_rad(&n->servo[j]);
}

static void queue_feedback(node_t *n, const double y_rad[NODE_JOINTS], uint8_t counter,
                           uint8_t status)
{
    proto_feedback_t fb = {.cycle = (uint8_t)(counter % PROTO_CYCLE_MODULUS), .status = status};
    for (int j = 0; j < NODE_JOINTS; j++) {
        fb.position_raw[j] = 0;
        if (proto_position_encode(y_rad[j], &fb.position_raw[j]) != 0) {
            node_count(&n->counters.feedback_saturated);
        }
    }
    uint8_t data[PROTO_MAX_LEN];
    const int len = proto_feedback_pack(data, &fb, sizeof(data));
    node_tx_push(n, node_own_cob(n, PROTO_COB_TPDO1_BASE), data, len);
    if (len == PROTO_FEEDBACK_LEN) {
        for (int j = 0; j < NODE_JOINTS; j++) {
            n->feedback_raw[j] = fb.position_raw[j];
        }
        n->feedback_byte = data[6];
    }
}

static void queue_status(node_t *n, uint8_t flags)
{
    const proto_status_t st = {
        .nmt_state = n->nmt_state,
        .flags = flags,
        .rejected = saturate_u16(n->rejected_since_start),
        .missed = saturate_u16(n->missed_since_start),
        .last_emcy = n->last_emcy_code,
    };
    uint8_t data[PROTO_MAX_LEN];
    node_tx_push(n, node_own_cob(n, PROTO_COB_TPDO2_BASE), data,
                 proto_status_pack(data, &st, sizeof(data)));
}

void node_on_sync(node_t *n, const node_frame_t *f)
{
    proto_sync_t sync;
    if (proto_sync_unpack(&sync, f->data, f->len) != 0) {
        node_reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        node_count(&n->counters.rx_not_operational);
        return;
    }
    const uint8_t counter = sync.counter;
    unsigned lost_syncs = 0;  /* SYNCs lost since the last one */
    if (counter < PROTO_SYNC_COUNTER_MIN || counter > PROTO_SYNC_COUNTER_MAX) {
        node_reject(n, &n->counters.rx_bad_value);
        return;
    }
    if (n->sync_seen) {
        if (counter != proto_sync_next(n->last_sync_counter)) {
            node_count(&n->counters.sync_gaps);
        }
        /* SYNCs since the last one: the counter distance, 1..240 (240 for
         * the same counter again; lost runs of 240 or more look shorter). */
        const unsigned ahead = (unsigned)counter + PROTO_SYNC_COUNTER_MAX - n->last_sync_counter;
        const unsigned distance = (ahead - 1u) % PROTO_SYNC_COUNTER_MAX + 1u;
        n->sync_index += distance;
        lost_syncs = distance - 1u;
    } else {
        n->sync_index = 0;
    }
    n->sync_seen = true;
    n->last_sync_counter = counter;
    node_count(&n->counters.syncs);

    /* Which setpoint acts over this sample. */
    bool have_setpoint = false;
    if (n->latch_full) {
        if (n->latch_counter == counter) {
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
        limit_step(&n->limit, n->servo, applied ? 0.0 : (double)since);
    }
    check_following_error(n, u_rad, y_rad);

    status |= n->status_pending;
    n->status_pending = 0;
    queue_feedback(n, y_rad, counter, status);

    if (--n->syncs_to_status == 0) {
        n->syncs_to_status = NODE_STATUS_PERIOD_SYNCS;
        queue_status(n, status);
    }
}
