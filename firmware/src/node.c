/*
 * node.c - the node state machine; behaviour summarised in node.h.
 */
#include "node.h"

#include "node_od.h"

#include <errno.h>
#include <math.h>
#include <string.h>

#define US_PER_MS 1000u
#define US_PER_S 1e6

_Static_assert(OD_FE_WINDOW_OFF == DRIVE_FE_WINDOW_OFF, "0x6065 off is the drive's off");

/* ---- small helpers ------------------------------------------------------ */

/* Counters saturate, never wrap. */
static void count(uint32_t *c)
{
    if (*c < UINT32_MAX) {
        (*c)++;
    }
}

static uint16_t saturate_u16(uint32_t v)
{
    return v > UINT16_MAX ? (uint16_t)UINT16_MAX : (uint16_t)v;
}

/* now - since, 0 if the clock appears to go backwards. */
static uint64_t elapsed_us(uint64_t now_us, uint64_t since_us)
{
    return now_us > since_us ? now_us - since_us : 0u;
}

static uint32_t own_cob(const node_t *n, uint32_t base)
{
    return base + n->config.node_id;
}

static bool drives_enabled(const node_t *n);

/* ---- outgoing queue ----------------------------------------------------- */

/* Queue a frame whose data was packed into data with pack result len. */
static void tx_push(node_t *n, uint32_t id, const uint8_t *data, int len)
{
    if (len < 0 || len > PROTO_MAX_LEN || n->tx_count >= NODE_TX_QUEUE_LEN) {
        count(&n->counters.tx_overflow);
        return;
    }
    node_frame_t *f = &n->tx[(n->tx_head + n->tx_count) % NODE_TX_QUEUE_LEN];
    memset(f, 0, sizeof(*f));
    f->id = id;
    f->len = (uint8_t)len;
    memcpy(f->data, data, (size_t)len);
    n->tx_count++;
    count(&n->counters.tx_frames);
}

static void tx_clear(node_t *n)
{
    n->tx_head = 0;
    n->tx_count = 0;
}

static void queue_heartbeat(node_t *n, uint8_t state)
{
    uint8_t data[PROTO_MAX_LEN];
    const proto_heartbeat_t hb = {.state = state};
    tx_push(n, own_cob(n, PROTO_COB_HEARTBEAT_BASE), data,
            proto_heartbeat_pack(data, &hb, sizeof(data)));
}

/* EMCY with the current error register; none in stopped (CiA 301). */
static void queue_emcy(node_t *n, uint16_t code, uint8_t joint)
{
    if (n->nmt_state == PROTO_STATE_STOPPED) {
        return;
    }
    uint8_t data[PROTO_MAX_LEN];
    const proto_emcy_t emcy = {
        .code = code,
        .error_register = n->error_register,
        .joint = joint,
        .sync_counter = n->last_sync_counter,
    };
    tx_push(n, own_cob(n, PROTO_COB_EMCY_BASE), data, proto_emcy_pack(data, &emcy, sizeof(data)));
    n->last_emcy_code = code;
    count(&n->counters.emcy_sent);
}

/*
 * Recompute the error register (object 0x1001) from the errors present:
 * FAULT -> generic + communication, LIMIT -> generic + manufacturer-specific.
 * When the last error goes, send EMCY 0x0000 "error reset" (CiA 301).
 */
static void errors_changed(node_t *n)
{
    const uint8_t before = n->error_register;
    uint8_t reg = 0;
    if (n->fault != 0) {
        reg |= PROTO_ERREG_GENERIC | PROTO_ERREG_COMMUNICATION;
    }
    if (n->limit_active) {
        reg |= PROTO_ERREG_GENERIC | PROTO_ERREG_MANUFACTURER;
    }
    for (int j = 0; j < NODE_JOINTS; j++) {
        if (drive_faulted(&n->axis[j])) {
            reg |= PROTO_ERREG_GENERIC | PROTO_ERREG_DEVICE_PROFILE;
        }
        if (n->fault != 0) {
            drive_node_fault(&n->axis[j]);  /* quick stop active for an enabled axis */
        }
    }
    n->error_register = reg;
    if (before != 0 && reg == 0) {
        queue_emcy(n, PROTO_EMCY_ERROR_RESET, PROTO_EMCY_JOINT_NODE);
    }
}

/* ---- resets ------------------------------------------------------------- */

/* The application: both servos at rest at 0 rad, no setpoint applied yet. */
static void reset_application(node_t *n)
{
    for (int j = 0; j < NODE_JOINTS; j++) {
        servo_reset(&n->servo[j], 0.0);
        n->applied_rad[j] = 0.0;
        drive_reset_application(&n->axis[j]);
    }
    n->servo_seated = false;
    limit_reset(&n->limit);  /* the servo's motion, not bookkeeping: kept over NMT start */
}

/* The CiA 402 axes after a reset: switch on disabled, no following error. */
static void reset_axes(node_t *n)
{
    for (int j = 0; j < NODE_JOINTS; j++) {
        drive_reset(&n->axis[j]);
        n->feedback_raw[j] = 0;
        n->setpoint_raw[j] = 0;
    }
    n->feedback_byte = 0;
    n->setpoint_counter = 0;
    n->setpoint_crc = 0;
    od_sdo_reset(&n->sdo);
}

/* What an NMT start begins afresh ("since NMT start" in proto/). */
static void restart_cycle_bookkeeping(node_t *n)
{
    n->sync_seen = false;
    n->sync_index = 0;
    n->latch_full = false;
    n->missed_run = 0;
    limit_restart(&n->limit);
    n->applied_index = 0;
    n->limit_active = false;
    n->status_pending = 0;
    n->syncs_to_status = NODE_STATUS_PERIOD_SYNCS;
    n->rejected_since_start = 0;
    n->missed_since_start = 0;
}

/* Communication: counters, SYNC, faults, heartbeats; boot-up, pre-operational. */
static void reset_communication(node_t *n)
{
    memset(&n->counters, 0, sizeof(n->counters));
    tx_clear(n);
    restart_cycle_bookkeeping(n);
    n->last_sync_counter = 0;
    n->fault = 0;
    n->error_register = 0;
    n->last_emcy_code = 0;
    n->heartbeat_ms = n->config.heartbeat_period_ms;
    n->heartbeat_armed = false;  /* the next node_process() starts the period */
    reset_axes(n);
    n->host_state = NODE_HOST_INACTIVE;
    n->host_last_us = 0;
    n->nmt_state = PROTO_STATE_BOOT_UP;
    queue_heartbeat(n, PROTO_STATE_BOOT_UP);
    n->nmt_state = PROTO_STATE_PRE_OPERATIONAL;
}

/* ---- configuration ------------------------------------------------------ */

void node_config_default(node_config_t *config)
{
    memset(config, 0, sizeof(*config));
    config->node_id = 1;
    config->kp_per_s = 25.0;
    config->kv_per_s = 150.0;
    config->ts_us = 1000;
    for (int j = 0; j < NODE_JOINTS; j++) {
        config->accel_limit_rad_s2[j] = 0.63;
        config->vel_limit_rad_s[j] = 0.0;
    }
    config->heartbeat_period_ms = 100;
    config->host_timeout_ms = 500;
    config->max_missed = 20;
    config->cia402 = false;
    config->following_error_window = 200000u;  /* 0.1 rad */
    config->following_error_timeout_ms = 50u;
}

static bool config_valid(const node_config_t *c)
{
    if (c->node_id < PROTO_NODE_ID_MIN || c->node_id > NODE_ID_MAX) {
        return false;
    }
    if (c->ts_us == 0 || c->heartbeat_period_ms > NODE_TIME_MS_MAX ||
        c->host_timeout_ms > NODE_TIME_MS_MAX || c->max_missed > NODE_MAX_MISSED_MAX ||
        (c->following_error_window > OD_FE_WINDOW_MAX &&
         c->following_error_window != OD_FE_WINDOW_OFF) ||
        c->following_error_timeout_ms > NODE_TIME_MS_MAX) {
        return false;
    }
    for (int j = 0; j < NODE_JOINTS; j++) {
        if (!isfinite(c->accel_limit_rad_s2[j]) || c->accel_limit_rad_s2[j] <= 0.0) {
            return false;
        }
        if (!isfinite(c->vel_limit_rad_s[j]) || c->vel_limit_rad_s[j] < 0.0) {
            return false;
        }
    }
    return true;  /* gains are checked by servo_init() */
}

int node_init(node_t *n, const node_config_t *config)
{
    memset(n, 0, sizeof(*n));
    if (!config_valid(config)) {
        return -EINVAL;
    }
    n->config = *config;
    const double ts_s = (double)config->ts_us / US_PER_S;
    for (int j = 0; j < NODE_JOINTS; j++) {
        if (servo_init(&n->servo[j], config->kp_per_s, config->kv_per_s, ts_s) != 0) {
            return -EINVAL;
        }
    }
    limit_init(&n->limit, &n->servo[0], config->accel_limit_rad_s2, config->vel_limit_rad_s, ts_s);
    const drive_config_t drive = {
        .obey = config->cia402,
        .fe_window = config->following_error_window,
        .fe_timeout_ms = (uint16_t)config->following_error_timeout_ms,
        .ts_us = config->ts_us,
    };
    for (int j = 0; j < NODE_JOINTS; j++) {
        drive_init(&n->axis[j], &drive);
    }
    reset_application(n);
    reset_communication(n);
    return 0;
}

/* ---- rejection ---------------------------------------------------------- */

/* A frame this node consumes was refused: count it by reason and in total. */
static void reject(node_t *n, uint32_t *reason)
{
    count(reason);
    count(&n->counters.rejected);
    count(&n->rejected_since_start);
    n->status_pending |= PROTO_STATUS_REJECTED;
}

/* Ids whose frames this node acts on. */
static bool is_consumed_id(const node_t *n, uint32_t id)
{
    return id == PROTO_COB_NMT || id == PROTO_COB_SYNC || id == PROTO_COB_HOST_HEARTBEAT ||
           id == own_cob(n, PROTO_COB_RPDO1_BASE) || id == own_cob(n, PROTO_COB_RPDO2_BASE) ||
           id == own_cob(n, PROTO_COB_SDO_RX_BASE);
}

/* Everything not consumed: sort by CANopen function code and node id. */
static void classify_other(node_t *n, uint32_t id)
{
    const uint32_t function = id & 0x780u;
    const uint32_t node_id = id & 0x07Fu;
    bool tx_function;  /* a node transmits on it */
    switch (function) {
    case PROTO_COB_EMCY_BASE:
    case PROTO_COB_TPDO1_BASE:
    case PROTO_COB_TPDO2_BASE:
    case 0x380u:  /* TPDO3 */
    case 0x480u:  /* TPDO4 */
    case PROTO_COB_SDO_TX_BASE:
    case PROTO_COB_HEARTBEAT_BASE:
        tx_function = true;
        break;
    case PROTO_COB_RPDO1_BASE:
    case PROTO_COB_RPDO2_BASE:
    case 0x400u:  /* RPDO3 */
    case 0x500u:  /* RPDO4 */
    case PROTO_COB_SDO_RX_BASE:
        tx_function = false;
        break;
    default:
        count(&n->counters.rx_unknown);
        return;
    }
    if (id > PROTO_COB_ID_MAX || node_id == 0) {
        count(&n->counters.rx_unknown);
    } else if (node_id != n->config.node_id) {
        count(&n->counters.rx_foreign);
    } else if (tx_function) {
        count(&n->counters.rx_own_cob_id);
    } else {
        count(&n->counters.rx_unsupported);  /* unreachable: RPDO2 and SDO are consumed */
    }
}

/* ---- NMT ---------------------------------------------------------------- */

/* NMT start: a new plan may begin; faults whose cause is gone clear. */
static void enter_operational(node_t *n)
{
    n->nmt_state = PROTO_STATE_OPERATIONAL;
    restart_cycle_bookkeeping(n);  /* also ends a LIMIT run */
    n->fault &= (uint8_t)~NODE_FAULT_SETPOINT_TIMEOUT;
    if (n->host_state == NODE_HOST_PRESENT) {
        n->fault &= (uint8_t)~NODE_FAULT_HOST_LOST;
    }
    errors_changed(n);
}

static void on_nmt(node_t *n, const node_frame_t *f)
{
    proto_nmt_t nmt;
    if (proto_nmt_unpack(&nmt, f->data, f->len) != 0) {
        reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (nmt.node_id != PROTO_NMT_ALL_NODES && nmt.node_id != n->config.node_id) {
        count(&n->counters.rx_foreign);
        return;
    }
    switch (nmt.command) {
    case PROTO_NMT_START:
        enter_operational(n);
        break;
    case PROTO_NMT_STOP:
        n->nmt_state = PROTO_STATE_STOPPED;
        n->latch_full = false;
        break;
    case PROTO_NMT_ENTER_PRE_OPERATIONAL:
        n->nmt_state = PROTO_STATE_PRE_OPERATIONAL;
        n->latch_full = false;
        break;
    case PROTO_NMT_RESET_NODE:
        reset_application(n);
        reset_communication(n);
        break;
    case PROTO_NMT_RESET_COMMUNICATION:
        reset_communication(n);
        break;
    default:
        reject(n, &n->counters.rx_bad_value);
        return;
    }
    /* After a reset the counters start again from this command. */
    count(&n->counters.nmt_commands);
}

/* ---- host heartbeat consumer -------------------------------------------- */

static bool is_nmt_state(uint8_t s)
{
    return s == PROTO_STATE_BOOT_UP || s == PROTO_STATE_STOPPED ||
           s == PROTO_STATE_OPERATIONAL || s == PROTO_STATE_PRE_OPERATIONAL;
}

static void on_host_heartbeat(node_t *n, const node_frame_t *f, uint64_t now_us)
{
    proto_heartbeat_t hb;
    if (proto_heartbeat_unpack(&hb, f->data, f->len) != 0) {
        reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (!is_nmt_state(hb.state)) {
        reject(n, &n->counters.rx_bad_value);
        return;
    }
    count(&n->counters.host_heartbeats);
    n->host_state = NODE_HOST_PRESENT;
    n->host_last_us = now_us;
}

static uint64_t host_timeout_us(const node_t *n)
{
    return (uint64_t)n->config.host_timeout_ms * US_PER_MS;
}

static void check_host_timeout(node_t *n, uint64_t now_us)
{
    if (n->config.host_timeout_ms == 0 || n->host_state != NODE_HOST_PRESENT) {
        return;
    }
    if (elapsed_us(now_us, n->host_last_us) <= host_timeout_us(n)) {
        return;
    }
    n->host_state = NODE_HOST_LOST;
    count(&n->counters.host_timeouts);
    n->fault |= NODE_FAULT_HOST_LOST;
    errors_changed(n);
    n->latch_full = false;  /* hold position: the pending setpoint is not applied */
    queue_emcy(n, PROTO_EMCY_HEARTBEAT, PROTO_EMCY_JOINT_NODE);
}

/* ---- joint limit rule (limit.h) ----------------------------------------- */

static uint16_t limit_emcy_code(limit_verdict_t v)
{
    return v == LIMIT_ACCEL ? PROTO_EMCY_SETPOINT_ACCEL : PROTO_EMCY_SETPOINT_VEL;
}

/* ---- setpoints ---------------------------------------------------------- */

static void on_setpoint(node_t *n, const node_frame_t *f)
{
    proto_setpoint_t sp;
    if (proto_setpoint_unpack(&sp, f->data, f->len) != 0) {
        reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        count(&n->counters.rx_not_operational);
        return;
    }
    if (n->fault != 0) {
        count(&n->counters.rx_ignored_fault);
        return;
    }
    if (!drives_enabled(n)) {
        count(&n->counters.rx_ignored_disabled);
        return;
    }
    /* CRC first: the counter of a corrupted frame is not to be trusted. */
    if (!proto_setpoint_crc_ok((uint16_t)f->id, f->data, f->len)) {
        reject(n, &n->counters.setpoint_crc);
        return;
    }
    if (n->latch_full) {
        reject(n, sp.counter == n->latch_counter ? &n->counters.setpoint_repeat
                                                  : &n->counters.setpoint_stale);
        return;
    }
    const bool counter_valid =
        sp.counter >= PROTO_SYNC_COUNTER_MIN && sp.counter <= PROTO_SYNC_COUNTER_MAX;
    const bool counter_expected =
        !n->sync_seen || sp.counter == proto_sync_next(n->last_sync_counter);
    if (!counter_valid || !counter_expected) {
        reject(n, &n->counters.setpoint_stale);
        return;
    }
    uint8_t joint = 0;
    double u_rad[NODE_JOINTS];
    for (int j = 0; j < NODE_JOINTS; j++) {
        u_rad[j] = proto_position_decode(sp.position_raw[j]);
    }
    const limit_verdict_t verdict = limit_check(&n->limit, n->servo, u_rad, &joint);
    if (verdict != LIMIT_OK) {
        reject(n, &n->counters.setpoint_limit);
        n->status_pending |= PROTO_STATUS_LIMIT;
        if (!n->limit_active) {  /* one EMCY per run of refusals */
            n->limit_active = true;
            errors_changed(n);
            queue_emcy(n, limit_emcy_code(verdict), joint);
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
    count(&n->counters.setpoint_accepted);
    if (n->limit_active) {
        n->limit_active = false;
        errors_changed(n);
    }
}

/* ---- CiA 402 (drive.h) -------------------------------------------------- */

/* Every axis lets the node follow setpoints (always without --cia402). */
static bool drives_enabled(const node_t *n)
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
    const bool following = n->fault == 0 && drives_enabled(n);
    return drive_statusword(&n->axis[axis], n->fault != 0,
                            n->nmt_state == PROTO_STATE_OPERATIONAL, following);
}

void node_controlword(node_t *n, int axis, uint16_t cw)
{
    if (drive_controlword(&n->axis[axis], cw, n->fault != 0) == DRIVE_FAULT_RESET) {
        errors_changed(n);
    }
}

/* At each SYNC: a following error beyond 0x6065 for longer than 0x6066
 * trips the axis (--cia402): EMCY 0x8611. */
static void check_following_error(node_t *n, const double u_rad[NODE_JOINTS],
                                  const double y_rad[NODE_JOINTS])
{
    for (int j = 0; j < NODE_JOINTS; j++) {
        if (drive_following_error(&n->axis[j], u_rad[j], y_rad[j]) == DRIVE_TRIPPED) {
            count(&n->counters.following_errors);
            errors_changed(n);
            queue_emcy(n, PROTO_EMCY_FOLLOWING_ERROR, (uint8_t)j);
        }
    }
}

static void step_axes(node_t *n)
{
    for (int j = 0; j < NODE_JOINTS; j++) {
        drive_step(&n->axis[j]);
    }
}

/* ---- SDO and RPDO2 ------------------------------------------------------ */

static void on_sdo(node_t *n, const node_frame_t *f)
{
    if (f->len != PROTO_MAX_LEN) {
        reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state == PROTO_STATE_STOPPED) {
        count(&n->counters.rx_not_operational);  /* CiA 301: no SDO in stopped */
        return;
    }
    count(&n->counters.sdo_requests);
    uint8_t resp[PROTO_MAX_LEN];
    const od_sdo_result_t r = od_sdo_request(&n->sdo, &node_od_app, n, f->data, resp);
    if (r == OD_SDO_ABORTED) {
        count(&n->counters.sdo_aborts);
    }
    if (r != OD_SDO_SILENT) {
        tx_push(n, own_cob(n, PROTO_COB_SDO_TX_BASE), resp, PROTO_MAX_LEN);
    }
}

static void on_controlwords(node_t *n, const node_frame_t *f)
{
    if (f->len != PROTO_CONTROLWORDS_LEN) {
        reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        count(&n->counters.rx_not_operational);
        return;
    }
    count(&n->counters.controlwords);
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
            count(&n->counters.feedback_saturated);
        }
    }
    uint8_t data[PROTO_MAX_LEN];
    const int len = proto_feedback_pack(data, &fb, sizeof(data));
    tx_push(n, own_cob(n, PROTO_COB_TPDO1_BASE), data, len);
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
    tx_push(n, own_cob(n, PROTO_COB_TPDO2_BASE), data, proto_status_pack(data, &st, sizeof(data)));
}

static void on_sync(node_t *n, const node_frame_t *f)
{
    proto_sync_t sync;
    if (proto_sync_unpack(&sync, f->data, f->len) != 0) {
        reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state != PROTO_STATE_OPERATIONAL) {
        count(&n->counters.rx_not_operational);
        return;
    }
    const uint8_t counter = sync.counter;
    unsigned lost_syncs = 0;  /* SYNCs lost since the last one */
    if (counter < PROTO_SYNC_COUNTER_MIN || counter > PROTO_SYNC_COUNTER_MAX) {
        reject(n, &n->counters.rx_bad_value);
        return;
    }
    if (n->sync_seen) {
        if (counter != proto_sync_next(n->last_sync_counter)) {
            count(&n->counters.sync_gaps);
        }
        /* SYNCs since the last one: the counter distance, 1..240 (240 for
         * the same counter again; lost runs of 240 or more look shorter). */
        const unsigned distance =
            ((unsigned)counter + PROTO_SYNC_COUNTER_MAX - n->last_sync_counter - 1u) %
                PROTO_SYNC_COUNTER_MAX + 1u;
        n->sync_index += distance;
        lost_syncs = distance - 1u;
    } else {
        n->sync_index = 0;
    }
    n->sync_seen = true;
    n->last_sync_counter = counter;
    count(&n->counters.syncs);

    /* Which setpoint acts over this sample. */
    bool have_setpoint = false;
    if (n->latch_full) {
        if (n->latch_counter == counter) {
            have_setpoint = true;
        } else {
            count(&n->counters.setpoint_unused);
        }
        n->latch_full = false;
    }
    uint8_t status = 0;
    double u_rad[NODE_JOINTS];
    if (n->fault != 0 || !drives_enabled(n)) {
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
        count(&n->counters.missed);
        count(&n->missed_since_start);
        count(&n->missed_run);
        for (int j = 0; j < NODE_JOINTS; j++) {
            u_rad[j] = hold_rad(n, j);
        }
        if (n->config.max_missed != 0 && n->missed_run >= n->config.max_missed) {
            /* Setpoint timeout: quick stop, holding where it is told to. */
            n->fault |= NODE_FAULT_SETPOINT_TIMEOUT;
            count(&n->counters.setpoint_timeouts);
            errors_changed(n);
            queue_emcy(n, PROTO_EMCY_RPDO_TIMEOUT, PROTO_EMCY_JOINT_NODE);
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
        const bool applied = have_setpoint && n->fault == 0 && drives_enabled(n);
        if (applied) {
            n->applied_index = n->sync_index;
        }
        const uint64_t since = n->sync_index > n->applied_index ? n->sync_index - n->applied_index : 1u;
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

/* ---- entry points ------------------------------------------------------- */

void node_on_frame(node_t *n, const node_frame_t *f, uint64_t now_us)
{
    count(&n->counters.rx_frames);
    /* A frame arriving after the host deadline finds the fault already set. */
    check_host_timeout(n, now_us);

    if (f->flags & NODE_FRAME_ERR) {
        count(&n->counters.rx_error_frames);
        return;
    }
    if (f->flags & NODE_FRAME_EFF) {
        count(&n->counters.rx_extended);
        return;
    }
    const bool consumed = is_consumed_id(n, f->id);
    if (f->flags & (NODE_FRAME_FD | NODE_FRAME_RTR)) {
        uint32_t *reason = (f->flags & NODE_FRAME_FD) ? &n->counters.rx_fd_frames
                                                      : &n->counters.rx_rtr_frames;
        if (consumed) {
            reject(n, reason);
        } else {
            count(reason);
        }
        return;
    }

    if (f->id == PROTO_COB_NMT) {
        on_nmt(n, f);
    } else if (f->id == PROTO_COB_SYNC) {
        on_sync(n, f);
    } else if (f->id == PROTO_COB_HOST_HEARTBEAT) {
        on_host_heartbeat(n, f, now_us);
    } else if (f->id == own_cob(n, PROTO_COB_RPDO1_BASE)) {
        on_setpoint(n, f);
    } else if (f->id == own_cob(n, PROTO_COB_SDO_RX_BASE)) {
        on_sdo(n, f);
    } else if (f->id == own_cob(n, PROTO_COB_RPDO2_BASE)) {
        on_controlwords(n, f);
    } else {
        classify_other(n, f->id);
    }
}

void node_process(node_t *n, uint64_t now_us)
{
    check_host_timeout(n, now_us);
    step_axes(n);  /* fault reaction active -> fault */

    const uint64_t period_us = (uint64_t)n->heartbeat_ms * US_PER_MS;
    if (period_us == 0) {
        return;
    }
    if (!n->heartbeat_armed) {
        n->heartbeat_armed = true;
        n->heartbeat_next_us = now_us + period_us;
        return;
    }
    if (now_us >= n->heartbeat_next_us) {
        queue_heartbeat(n, n->nmt_state);
        n->heartbeat_next_us += period_us;          /* no drift */
        if (n->heartbeat_next_us <= now_us) {       /* fell behind: no burst */
            n->heartbeat_next_us = now_us + period_us;
        }
    }
}

uint64_t node_next_timer_us(const node_t *n, uint64_t now_us)
{
    uint64_t next = UINT64_MAX;
    if (n->heartbeat_ms != 0) {
        next = n->heartbeat_armed ? elapsed_us(n->heartbeat_next_us, now_us) : 0u;
    }
    if (n->config.host_timeout_ms != 0 && n->host_state == NODE_HOST_PRESENT) {
        /* The timeout fires once more than host_timeout_ms have elapsed. */
        const uint64_t deadline_us = n->host_last_us + host_timeout_us(n) + 1u;
        const uint64_t left_us = elapsed_us(deadline_us, now_us);
        if (left_us < next) {
            next = left_us;
        }
    }
    return next;
}

bool node_pop_tx(node_t *n, node_frame_t *out)
{
    if (n->tx_count == 0) {
        return false;
    }
    *out = n->tx[n->tx_head];
    n->tx_head = (n->tx_head + 1u) % NODE_TX_QUEUE_LEN;
    n->tx_count--;
    return true;
}
