/*
 * node.c - the node state machine; behaviour summarised in node.h. This
 * file: init and resets, NMT, the heartbeats, EMCY and the error register,
 * the transmit queue and SDO; the servo cycle is in node_cycle.c
 * (node_priv.h), the frame dispatch in node_rx.c, the object dictionary's
 * view in node_od.c.
 */
#include "node.h"

#include "node_od.h"
#include "node_priv.h"

#include <errno.h>
#include <math.h>
#include <string.h>

#define US_PER_MS 1000u
#define US_PER_S 1e6

_Static_assert(OD_FE_WINDOW_OFF == DRIVE_FE_WINDOW_OFF, "0x6065 off is the drive's off");

/* ---- small helpers ------------------------------------------------------ */

/* now - since, 0 if the clock appears to go backwards. */
static uint64_t elapsed_us(uint64_t now_us, uint64_t since_us)
{
    return now_us > since_us ? now_us - since_us : 0u;
}

/* ---- outgoing queue ----------------------------------------------------- */

/* Queue a frame whose data was packed into data with pack result len. */
void node_tx_push(node_t *n, uint32_t id, const uint8_t *data, int len)
{
    if (len < 0 || len > PROTO_MAX_LEN || n->tx_count >= NODE_TX_QUEUE_LEN) {
        node_count(&n->counters.tx_overflow);
        return;
    }
    node_frame_t *f = &n->tx[(n->tx_head + n->tx_count) % NODE_TX_QUEUE_LEN];
    memset(f, 0, sizeof(*f));
    f->id = id;
    f->len = (uint8_t)len;
    memcpy(f->data, data, (size_t)len);
    n->tx_count++;
    node_count(&n->counters.tx_frames);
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
    node_tx_push(n, node_own_cob(n, PROTO_COB_HEARTBEAT_BASE), data,
                 proto_heartbeat_pack(data, &hb, sizeof(data)));
}

/* EMCY with the current error register; none in stopped (CiA 301). */
void node_queue_emcy(node_t *n, uint16_t code, uint8_t joint)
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
    node_tx_push(n, node_own_cob(n, PROTO_COB_EMCY_BASE), data,
                 proto_emcy_pack(data, &emcy, sizeof(data)));
    n->last_emcy_code = code;
    node_count(&n->counters.emcy_sent);
}

/*
 * Recompute the error register (object 0x1001) from the errors present:
 * FAULT -> generic + communication, LIMIT -> generic + manufacturer-specific.
 * When the last error goes, send EMCY 0x0000 "error reset" (CiA 301).
 */
void node_errors_changed(node_t *n)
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
        node_queue_emcy(n, PROTO_EMCY_ERROR_RESET, PROTO_EMCY_JOINT_NODE);
    }
}

/* ---- resets ------------------------------------------------------------- */

/* The application: both servos at rest at 0 rad, no setpoint applied yet. */
static void reset_application(node_t *n)
{
    for (int j = 0; j < NODE_JOINTS; j++) {
        servo_reset(&n->servo[j], 0.0);
        n->applied_rad[j] = 0.0;
        n->actual_rad[j] = 0.0;
        n->target_raw[j] = 0;
        drive_reset_application(&n->axis[j]);
    }
    n->servo_seated = false;
    limit_reset(&n->limit);  /* the servo's motion, not bookkeeping: kept over NMT start */
    n->sync_index = 0;
    n->applied_index = 0;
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

/*
 * What an NMT start begins afresh ("since NMT start" in proto/). Not what
 * the limit rule knows of the servo's motion (its positions, the hold
 * weight, the SYNC index of the last applied setpoint): the servo did not
 * move while the node was not operational, and goes on from there, so an
 * NMT start (from the host or any other sender) cannot open the rule to a
 * far setpoint. Only a servo reset (reset node) clears that.
 */
static void restart_cycle_bookkeeping(node_t *n)
{
    n->sync_seen = false;
    n->latch_full = false;
    n->latch_any = false;
    n->missed_run = 0;
    n->limit_active = false;
    n->limit_refused = false;
    n->status_pending = 0;
    for (int t = 0; t < 2; t++) {
        n->tpdo_syncs_left[t] = n->pdo[OD_TPDO1 + t].type;
    }
    n->rejected_since_start = 0;
    n->missed_since_start = 0;
}

/* Communication: counters, SYNC, faults, heartbeats; boot-up, pre-operational. */
static void reset_communication(node_t *n)
{
    memset(&n->counters, 0, sizeof(n->counters));
    tx_clear(n);
    od_pdo_defaults(n->pdo, n->config.node_id);
    n->cycle_period_us = n->config.ts_us;
    n->sync_overflow = OD_SYNC_OVERFLOW_DEFAULT;
    n->config.host_timeout_ms = n->consumer_default_ms;
    n->consumer_entry = (uint32_t)PROTO_HOST_NODE_ID << 16 | n->consumer_default_ms;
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
    n->clock_seen = false;  /* no stall across a reset: the watch is disarmed */
    n->rx_backlog = false;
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
    /* damped, Ts small against the loop's time constants (servo.h) */
    return servo_check_gains(c->kp_per_s, c->kv_per_s, (double)c->ts_us / US_PER_S, NULL) ==
           SERVO_GAINS_OK;
}

int node_init(node_t *n, const node_config_t *config)
{
    memset(n, 0, sizeof(*n));
    if (!config_valid(config)) {
        return -EINVAL;
    }
    n->config = *config;
    n->consumer_default_ms = config->host_timeout_ms;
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
void node_reject(node_t *n, uint32_t *reason)
{
    node_count(reason);
    node_count(&n->counters.rejected);
    node_count(&n->rejected_since_start);
    n->status_pending |= PROTO_STATUS_REJECTED;
}

size_t node_rx_filters(const node_t *n, node_rx_filter_t filters[NODE_RX_FILTERS])
{
    /* Exact ids, not "any function code of this node id": a mask on the node id
     * would also let in 0x000 + id (no function code), and a flood there filled
     * the socket's queue until setpoints were dropped. */
    /* received: RPDO1..4 and SDO requests (acted on, or counted); sent by this
     * node: EMCY, TPDO1..4, SDO answers, heartbeat (another sender there is
     * counted in rx_own_cob_id) */
    static const uint32_t own_bases[] = {
        PROTO_COB_RPDO1_BASE,
        PROTO_COB_RPDO2_BASE,
        0x400u,
        0x500u,
        PROTO_COB_SDO_RX_BASE,
        PROTO_COB_EMCY_BASE,
        PROTO_COB_TPDO1_BASE,
        PROTO_COB_TPDO2_BASE,
        0x380u,
        0x480u,
        PROTO_COB_SDO_TX_BASE,
        PROTO_COB_HEARTBEAT_BASE,
    };
    _Static_assert(3u + sizeof(own_bases) / sizeof(own_bases[0]) == NODE_RX_FILTERS,
                   "NODE_RX_FILTERS counts every filter");
    size_t k = 0;
    filters[k++] = (node_rx_filter_t){PROTO_COB_NMT, PROTO_COB_ID_MAX};
    filters[k++] = (node_rx_filter_t){PROTO_COB_SYNC, PROTO_COB_ID_MAX};
    filters[k++] = (node_rx_filter_t){PROTO_COB_HOST_HEARTBEAT, PROTO_COB_ID_MAX};
    for (size_t i = 0; i < sizeof(own_bases) / sizeof(own_bases[0]); i++) {
        filters[k++] = (node_rx_filter_t){own_bases[i] + n->config.node_id, PROTO_COB_ID_MAX};
    }
    return k;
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
    node_errors_changed(n);
}

void node_on_nmt(node_t *n, const node_frame_t *f)
{
    proto_nmt_t nmt;
    if (proto_nmt_unpack(&nmt, f->data, f->len) != 0) {
        node_reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (nmt.node_id != PROTO_NMT_ALL_NODES && nmt.node_id != n->config.node_id) {
        node_count(&n->counters.rx_foreign);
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
        node_reject(n, &n->counters.rx_bad_value);
        return;
    }
    /* After a reset the counters start again from this command. */
    node_count(&n->counters.nmt_commands);
}

/* ---- host heartbeat consumer -------------------------------------------- */

static bool is_nmt_state(uint8_t s)
{
    return s == PROTO_STATE_BOOT_UP || s == PROTO_STATE_STOPPED || s == PROTO_STATE_OPERATIONAL ||
           s == PROTO_STATE_PRE_OPERATIONAL;
}

void node_on_host_heartbeat(node_t *n, const node_frame_t *f, uint64_t now_us)
{
    proto_heartbeat_t hb;
    if (proto_heartbeat_unpack(&hb, f->data, f->len) != 0) {
        node_reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (!is_nmt_state(hb.state)) {
        node_reject(n, &n->counters.rx_bad_value);
        return;
    }
    node_count(&n->counters.host_heartbeats);
    n->host_state = NODE_HOST_PRESENT;
    n->host_last_us = now_us;
}

static uint64_t host_timeout_us(const node_t *n)
{
    return (uint64_t)n->config.host_timeout_ms * US_PER_MS;
}

static bool is_host_heartbeat(const node_frame_t *f)
{
    proto_heartbeat_t hb;
    return f->flags == 0 && f->id == PROTO_COB_HOST_HEARTBEAT &&
           proto_heartbeat_unpack(&hb, f->data, f->len) == 0 && is_nmt_state(hb.state);
}

/* While a backlog is read, the verdict waits, at most one host timeout. */
static bool verdict_deferred(const node_t *n, uint64_t now_us)
{
    return n->rx_backlog && elapsed_us(now_us, n->rx_backlog_since_us) <= host_timeout_us(n);
}

static void check_host_timeout(node_t *n, uint64_t now_us)
{
    if (n->config.host_timeout_ms == 0 || n->host_state != NODE_HOST_PRESENT ||
        verdict_deferred(n, now_us)) {
        return;
    }
    if (elapsed_us(now_us, n->host_last_us) <= host_timeout_us(n)) {
        return;
    }
    n->host_state = NODE_HOST_LOST;
    node_count(&n->counters.host_timeouts);
    n->fault |= NODE_FAULT_HOST_LOST;
    node_errors_changed(n);
    n->latch_full = false;  /* hold position: the pending setpoint is not applied */
    node_queue_emcy(n, PROTO_EMCY_HEARTBEAT, PROTO_EMCY_JOINT_NODE);
}

/*
 * A clock reading of the node's own loop. While the watch runs, the node
 * asks to be woken at least every half host timeout (node_next_timer_us());
 * a gap between two readings longer than the host timeout (+ the caller's
 * wake-up slack) is then the node's own: it was not scheduled, and the
 * silence it saw is no verdict on the host.
 */
static void clock_reading(node_t *n, uint64_t now_us)
{
    if (n->clock_seen && n->config.host_timeout_ms != 0) {
        if (elapsed_us(now_us, n->clock_last_us) > host_timeout_us(n) + NODE_WAKE_SLACK_US) {
            node_count(&n->counters.own_stalls);
            if (n->host_state == NODE_HOST_PRESENT) {
                n->host_last_us = now_us;  /* restart the watch */
            }
        }
    }
    if (!n->clock_seen || now_us > n->clock_last_us) {
        n->clock_last_us = now_us;
    }
    n->clock_seen = true;
}

void node_on_rx_batch(node_t *n, const node_rx_batch_t *batch, uint64_t now_us)
{
    bool heard = false;
    for (size_t i = 0; i < batch->count; i++) {
        clock_reading(n, batch->read_us[i]);
        heard = heard || is_host_heartbeat(&batch->frames[i]);
    }
    clock_reading(n, now_us);
    if (!batch->queue_empty) {
        if (!n->rx_backlog) {
            n->rx_backlog = true;
            n->rx_backlog_since_us = now_us;
        }
    } else {
        n->rx_backlog = false;
    }
    if (!heard) {
        check_host_timeout(n, now_us);  /* deferred while a backlog is read */
    }
}

/* ---- SDO (od.h; node_od.c is the node's side) --------------------------- */

void node_on_sdo(node_t *n, const node_frame_t *f)
{
    if (f->len != PROTO_MAX_LEN) {
        node_reject(n, &n->counters.rx_bad_length);
        return;
    }
    if (n->nmt_state == PROTO_STATE_STOPPED) {
        node_count(&n->counters.rx_not_operational);  /* CiA 301: no SDO in stopped */
        return;
    }
    node_count(&n->counters.sdo_requests);
    uint8_t resp[PROTO_MAX_LEN];
    const od_sdo_result_t r = od_sdo_request(&n->sdo, &node_od_app, n, f->data, resp);
    if (r == OD_SDO_ABORTED) {
        node_count(&n->counters.sdo_aborts);
    }
    if (r != OD_SDO_SILENT) {
        node_tx_push(n, node_own_cob(n, PROTO_COB_SDO_TX_BASE), resp, PROTO_MAX_LEN);
    }
}

/* ---- entry points ------------------------------------------------------- */

static void heartbeat_producer(node_t *n, uint64_t now_us)
{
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

void node_process(node_t *n, uint64_t now_us)
{
    check_host_timeout(n, now_us);
    for (int j = 0; j < NODE_JOINTS; j++) {
        drive_step(&n->axis[j]);  /* fault reaction active -> fault */
    }
    heartbeat_producer(n, now_us);
}

uint64_t node_next_timer_us(const node_t *n, uint64_t now_us)
{
    uint64_t next = UINT64_MAX;
    if (n->heartbeat_ms != 0) {
        next = n->heartbeat_armed ? elapsed_us(n->heartbeat_next_us, now_us) : 0u;
    }
    if (n->config.host_timeout_ms != 0 && n->host_state == NODE_HOST_PRESENT) {
        /* The timeout fires once more than host_timeout_ms have elapsed
         * (and no backlog defers it). */
        uint64_t deadline_us = n->host_last_us + host_timeout_us(n) + 1u;
        if (n->rx_backlog && n->rx_backlog_since_us + host_timeout_us(n) + 1u > deadline_us) {
            deadline_us = n->rx_backlog_since_us + host_timeout_us(n) + 1u;
        }
        uint64_t left_us = elapsed_us(deadline_us, now_us);
        if (left_us > host_timeout_us(n) / 2u) {
            left_us = host_timeout_us(n) / 2u;  /* the stall watch's pulse (clock_reading()) */
        }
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
