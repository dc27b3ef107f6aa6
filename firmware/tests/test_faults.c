/*
 * test_faults.c - the setpoint timeout (max_missed consecutive SYNCs without
 * a valid setpoint: quick stop, EMCY 0x8250, recovery by NMT start or reset),
 * and frames the node must not act on: for each one, the whole node is
 * unchanged but for rx_frames and the one counter that says why (and the
 * rejected count where it is a rejection); and that every frame the
 * port's receive filter (node_rx_filters) drops is one of those.
 */
#include <stddef.h>
#include <string.h>

#include "check.h"
#include "node_harness.h"

/* Start with the default limits out of the way, host present, max_missed as given. */
static void start(uint32_t max_missed)
{
    node_config_t c;
    node_config_default(&c);
    c.accel_limit_rad_s2[0] = c.accel_limit_rad_s2[1] = 1e6;
    c.max_missed = max_missed;
    boot(&c);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    drain();
}

static uint8_t counter_of(int k)
{
    return (uint8_t)(k % 240 + 1);
}

/* ---- setpoint timeout --------------------------------------------------- */

static void test_setpoint_timeout(void)
{
    node_config_t d;
    node_config_default(&d);
    CHECK_EQ(d.max_missed, 20);
    start(20);
    reference_t ref;
    ref_init(&ref);
    int32_t y[2];
    proto_feedback_t fb;
    const double a[2] = {quantised(0.25), quantised(-0.5)};
    int k = 0;
    for (; k < 5; k++) {
        rx_setpoint(a[0], a[1], counter_of(k));
        rx_sync(counter_of(k));
        drain();
        ref_cycle(&ref, a, y);
    }
    /* 19 SYNCs without a setpoint: MISSED, still following */
    bool ok = true;
    for (int i = 0; i < 19; i++, k++) {
        rx_sync(counter_of(k));
        drain();
        ref_cycle(&ref, a, y);
        ok = ok && n_out == 1 && feedback(&fb) && fb.status == PROTO_STATUS_MISSED &&
             fb.position_raw[0] == y[0];
    }
    CHECK(ok);
    CHECK(!node_in_fault(&n));
    CHECK_EQ(n.missed_run, 19);
    /* the 20th: EMCY 0x8250 before the TPDO1, which has MISSED | FAULT */
    rx_sync(counter_of(k));
    drain();
    ref_cycle(&ref, a, y);
    proto_emcy_t e;
    CHECK(n_out == 2 && out[0].id == 0x081 && out[1].id == 0x181);
    CHECK(emcy(&e) && e.code == 0x8250 && e.error_register == 0x11 && e.joint == 0xFF &&
          e.sync_counter == counter_of(k));
    CHECK(feedback(&fb) && fb.status == (PROTO_STATUS_MISSED | PROTO_STATUS_FAULT) &&
          fb.position_raw[1] == y[1]);
    CHECK(node_in_fault(&n));
    CHECK(n.fault == NODE_FAULT_SETPOINT_TIMEOUT);
    CHECK(node_motion_state(&n) == NODE_MOTION_QUICK_STOP);
    CHECK_EQ(n.counters.setpoint_timeouts, 1);
    CHECK_EQ(n.counters.missed, 20);
    k++;

    /* quick stop: setpoints ignored, the last applied one held, FAULT only */
    const double b[2] = {quantised(0.3), quantised(-0.45)};
    for (; k < 100; k++) {
        rx_setpoint(b[0], b[1], counter_of(k));
        rx_sync(counter_of(k));
        drain();
        ref_cycle(&ref, a, y);
        ok = ok && feedback(&fb) && fb.status == PROTO_STATUS_FAULT && fb.position_raw[0] == y[0] &&
             fb.position_raw[1] == y[1];
    }
    CHECK(ok);
    CHECK_EQ(n.counters.rx_ignored_fault, 100 - 25);
    CHECK_EQ(n.counters.missed, 20);
    CHECK_EQ(n.counters.rejected, 0);
    CHECK_EQ(n.counters.emcy_sent, 1);
    /* TPDO2 after the 100th SYNC says so */
    proto_status_t st;
    const node_frame_t *f = find(0x281);
    CHECK(f != NULL && proto_status_unpack(&st, f->data, f->len) == 0 &&
          st.flags == PROTO_STATUS_FAULT && st.last_emcy == 0x8250 && st.missed == 20 &&
          st.nmt_state == PROTO_STATE_OPERATIONAL);

    /* NMT start clears it: error reset, then following again */
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    CHECK(emcy(&e) && e.code == 0x0000 && e.error_register == 0 && e.joint == 0xFF);
    CHECK(!node_in_fault(&n));
    CHECK(node_motion_state(&n) == NODE_MOTION_FOLLOWING);
    CHECK_EQ(n.missed_run, 0);
    rx_setpoint(b[0], b[1], 7);
    rx_sync(7);
    drain();
    ref_cycle(&ref, b, y);
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == y[0]);
}

/* What counts as missed, and what restarts the run. */
static void test_missed_run(void)
{
    /* a valid setpoint ends the run */
    start(20);
    int k = 0;
    for (int round = 0; round < 5; round++) {
        for (int i = 0; i < 19; i++, k++) {
            rx_sync(counter_of(k));
        }
        rx_setpoint(0.1, 0.1, counter_of(k));
        rx_sync(counter_of(k));
        k++;
    }
    drain();
    CHECK(!node_in_fault(&n));
    CHECK_EQ(n.counters.missed, 5 * 19);

    /* SYNCs before the first setpoint since NMT start count */
    start(20);
    for (k = 0; k < 20; k++) {
        rx_sync(counter_of(k));
    }
    CHECK(node_in_fault(&n));

    /* rejected setpoints (here: CRC) leave the SYNC without one: they count */
    start(20);
    for (k = 0; k < 20; k++) {
        uint8_t d[8];
        pack_setpoint(d, 0.1, 0.1, counter_of(k), 0x201);
        d[7] ^= 1u;
        rx_raw(0x201, 8, d, 0);
        rx_sync(counter_of(k));
    }
    CHECK(node_in_fault(&n));
    CHECK_EQ(n.counters.setpoint_crc, 20);

    /* max_missed 0 = off; 1 = the first missed SYNC */
    start(0);
    for (k = 0; k < 1000; k++) {
        rx_sync(counter_of(k));
    }
    drain();
    CHECK(!node_in_fault(&n));
    CHECK_EQ(n.counters.missed, 1000);
    CHECK(find(0x081) == NULL);
    start(1);
    rx_setpoint(0.1, 0.1, 1);
    rx_sync(1);
    CHECK(!node_in_fault(&n));
    rx_sync(2);
    CHECK(node_in_fault(&n));

    /* outside operational SYNCs are ignored: nothing is missed */
    start(20);
    rx_nmt(PROTO_NMT_ENTER_PRE_OPERATIONAL, 1);
    for (k = 0; k < 50; k++) {
        rx_sync(counter_of(k));
    }
    CHECK(!node_in_fault(&n));
    CHECK_EQ(n.missed_run, 0);
}

/* Recovery, and the two faults together. */
static void test_setpoint_timeout_recovery(void)
{
    /* reset node and reset communication clear it too */
    start(20);
    for (int k = 0; k < 20; k++) {
        rx_sync(counter_of(k));
    }
    CHECK(node_in_fault(&n));
    rx_nmt(PROTO_NMT_RESET_NODE, 1);
    CHECK(!node_in_fault(&n));
    CHECK_EQ(n.counters.setpoint_timeouts, 0);
    start(20);
    for (int k = 0; k < 20; k++) {
        rx_sync(counter_of(k));
    }
    rx_nmt(PROTO_NMT_RESET_COMMUNICATION, 0);
    CHECK(!node_in_fault(&n));

    /* quick stop, then the host is lost too: NMT start without the host
     * clears only the setpoint timeout, and sends no error reset */
    start(20);
    for (int k = 0; k < 20; k++) {
        rx_sync(counter_of(k));
    }
    now_us += 501 * MS;
    node_process(&n, now_us);
    drain();
    CHECK(n.fault == (NODE_FAULT_SETPOINT_TIMEOUT | NODE_FAULT_HOST_LOST));
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    CHECK(n.fault == NODE_FAULT_HOST_LOST);
    CHECK(find(0x081) == NULL);
    CHECK_EQ(n.error_register, 0x11);
    /* host back: the next NMT start clears the rest */
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    proto_emcy_t e;
    CHECK(emcy(&e) && e.code == 0x0000 && e.error_register == 0);
    CHECK(!node_in_fault(&n));

    /* in stopped the fault is kept and no EMCY is sent; NMT start clears it */
    start(20);
    for (int k = 0; k < 20; k++) {
        rx_sync(counter_of(k));
    }
    rx_nmt(PROTO_NMT_STOP, 1);
    drain();
    CHECK(node_in_fault(&n));
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    CHECK(!node_in_fault(&n));
    CHECK(emcy(&e) && e.code == 0x0000);
}

/* ---- frames that must change nothing ------------------------------------ */

typedef struct {
    uint32_t id;
    uint8_t len;
    uint8_t flags;
    uint8_t data[8];
    size_t reason;  /* offsetof(node_counters_t, ...) */
    bool rejected;
    const char *what;
    bool idle_differs;  /* outside operational: rx_not_operational, not rejected */
} inert_frame_t;

#define C(field) offsetof(node_counters_t, field)

static const inert_frame_t inert[] = {
    /* wrong length on the ids this node consumes: rejected */
    {0x000, 0, 0, {0}, C(rx_bad_length), true, "NMT, 0 bytes", false},
    {0x000, 1, 0, {1}, C(rx_bad_length), true, "NMT start, 1 byte", false},
    {0x000, 3, 0, {0x81, 1, 0}, C(rx_bad_length), true, "NMT reset node, 3 bytes", false},
    {0x000, 8, 0, {0x82, 0}, C(rx_bad_length), true, "NMT reset communication, 8 bytes", false},
    {0x080, 0, 0, {0}, C(rx_bad_length), true, "SYNC, 0 bytes", false},
    {0x080, 2, 0, {2, 0}, C(rx_bad_length), true, "SYNC 2, 2 bytes", false},
    {0x080, 8, 0, {2}, C(rx_bad_length), true, "SYNC 2, 8 bytes", false},
    {0x201, 0, 0, {0}, C(rx_bad_length), true, "setpoint, 0 bytes", false},
    {0x201, 7, 0, {0, 0, 0, 0, 0, 0, 2}, C(rx_bad_length), true, "setpoint, 7 bytes", false},
    {0x77F, 0, 0, {0}, C(rx_bad_length), true, "host heartbeat, 0 bytes", false},
    {0x77F, 2, 0, {5, 5}, C(rx_bad_length), true, "host heartbeat, 2 bytes", false},
    /* values out of range on consumed ids: rejected */
    {0x000, 2, 0, {0x03, 1}, C(rx_bad_value), true, "NMT command 3", false},
    {0x080, 1, 0, {0}, C(rx_bad_value), true, "SYNC counter 0", true},
    {0x080, 1, 0, {241}, C(rx_bad_value), true, "SYNC counter 241", true},
    {0x77F, 1, 0, {0x42}, C(rx_bad_value), true, "host heartbeat state 0x42", false},
    /* unknown ids */
    {0x100, 4, 0, {0}, C(rx_unknown), false, "TIME", false},
    {0x7E5, 8, 0, {0x04, 1}, C(rx_unknown), false, "LSS", false},
    {0x050, 1, 0, {0}, C(rx_unknown), false, "0x050", false},
    {0x180, 7, 0, {0}, C(rx_unknown), false, "TPDO1 of node 0", false},
    {0x200, 8, 0, {0}, C(rx_unknown), false, "RPDO1 of node 0", false},
    {0x780, 1, 0, {0}, C(rx_unknown), false, "0x780", false},
    {0x1201, 8, 0, {0}, C(rx_unknown), false, "id beyond 11 bits without EFF", false},
    /* another node's ids */
    {0x000, 2, 0, {0x01, 2}, C(rx_foreign), false, "NMT start node 2", false},
    {0x000, 2, 0, {0x81, 126}, C(rx_foreign), false, "NMT reset node 126", false},
    {0x082, 8, 0, {0x30, 0x81, 0x11, 0xFF}, C(rx_foreign), false, "EMCY of node 2", false},
    {0x182, 7, 0, {0}, C(rx_foreign), false, "TPDO1 of node 2", false},
    {0x202, 8, 0, {0, 0, 0, 0, 0, 0, 2, 0}, C(rx_foreign), false, "setpoint of node 2", false},
    {0x282, 8, 0, {5}, C(rx_foreign), false, "TPDO2 of node 2", false},
    {0x302, 2, 0, {0x0F, 0}, C(rx_foreign), false, "RPDO2 of node 2", false},
    {0x602, 8, 0, {0x40}, C(rx_foreign), false, "SDO request to node 2", false},
    {0x702, 1, 0, {5}, C(rx_foreign), false, "heartbeat of node 2", false},
    {0x77E, 1, 0, {5}, C(rx_foreign), false, "heartbeat of node 126", false},
    /* this node's own transmit ids: another node with the same id? */
    {0x081, 8, 0, {0}, C(rx_own_cob_id), false, "EMCY of node 1", false},
    {0x181, 7, 0, {0}, C(rx_own_cob_id), false, "TPDO1 of node 1", false},
    {0x281, 8, 0, {0}, C(rx_own_cob_id), false, "TPDO2 of node 1", false},
    {0x701, 1, 0, {5}, C(rx_own_cob_id), false, "heartbeat of node 1", false},
    /* RPDO2 (controlwords, 4 bytes) and SDO requests (8 bytes) of this node, malformed */
    {0x301, 2, 0, {0x0F, 0}, C(rx_bad_length), true, "RPDO2 of node 1, 2 bytes", false},
    {0x601, 7, 0, {0x40, 0x00, 0x10}, C(rx_bad_length), true, "SDO request, 7 bytes", false},
    {0x301, 4, NODE_FRAME_RTR, {0}, C(rx_rtr_frames), true, "RTR RPDO2 of node 1", false},
    {0x601, 8, NODE_FRAME_FD, {0x40}, C(rx_fd_frames), true, "FD SDO request to node 1", false},
    /* RTR: rejected on consumed ids */
    {0x000, 2, NODE_FRAME_RTR, {1, 1}, C(rx_rtr_frames), true, "RTR NMT", false},
    {0x080, 1, NODE_FRAME_RTR, {2}, C(rx_rtr_frames), true, "RTR SYNC", false},
    {0x201, 8, NODE_FRAME_RTR, {0}, C(rx_rtr_frames), true, "RTR setpoint", false},
    {0x77F, 1, NODE_FRAME_RTR, {5}, C(rx_rtr_frames), true, "RTR host heartbeat", false},
    {0x181, 0, NODE_FRAME_RTR, {0}, C(rx_rtr_frames), false, "RTR TPDO1 of node 1", false},
    {0x202, 8, NODE_FRAME_RTR, {0}, C(rx_rtr_frames), false, "RTR setpoint of node 2", false},
    /* CAN FD: rejected on consumed ids, whatever the length */
    {0x000, 2, NODE_FRAME_FD, {1, 1}, C(rx_fd_frames), true, "FD NMT start, 2 bytes", false},
    {0x080, 64, NODE_FRAME_FD, {2}, C(rx_fd_frames), true, "FD SYNC, 64 bytes", false},
    {0x201, 12, NODE_FRAME_FD, {0}, C(rx_fd_frames), true, "FD setpoint, 12 bytes", false},
    {0x201, 8, NODE_FRAME_FD | NODE_FRAME_RTR, {0}, C(rx_fd_frames), true, "FD RTR", false},
    {0x77F, 1, NODE_FRAME_FD, {5}, C(rx_fd_frames), true, "FD host heartbeat", false},
    {0x555, 48, NODE_FRAME_FD, {0}, C(rx_fd_frames), false, "FD 0x555, 48 bytes", false},
    /* error frames: the id is the error class */
    {0x004, 8, NODE_FRAME_ERR, {0, 0x04}, C(rx_error_frames), false, "error, controller", false},
    {0x080, 1, NODE_FRAME_ERR, {2}, C(rx_error_frames), false, "error frame, SYNC id", false},
    {0x000,
     2,
     NODE_FRAME_ERR | NODE_FRAME_RTR | NODE_FRAME_FD,
     {1, 1},
     C(rx_error_frames),
     false,
     "error + RTR + FD",
     false},
    /* 29-bit identifiers */
    {0x000, 2, NODE_FRAME_EFF, {1, 1}, C(rx_extended), false, "29-bit id 0 (NMT start)", false},
    {0x201, 8, NODE_FRAME_EFF, {0}, C(rx_extended), false, "29-bit id 0x201", false},
    {0x1FFFFFFF, 8, NODE_FRAME_EFF | NODE_FRAME_FD, {0}, C(rx_extended), false, "29-bit FD", false},
};

static uint32_t *counter_at(node_t *node, size_t offset)
{
    return (uint32_t *)(void *)((unsigned char *)&node->counters + offset);
}

/* Every inert frame in the state the node is in now. */
static void check_inert_frames(const char *state)
{
    static node_t before, expected;
    for (size_t i = 0; i < sizeof(inert) / sizeof(inert[0]); i++) {
        const inert_frame_t *t = &inert[i];
        const bool idle = t->idle_differs && n.nmt_state != PROTO_STATE_OPERATIONAL;
        const size_t reason = idle ? C(rx_not_operational) : t->reason;
        memcpy(&before, &n, sizeof(n));
        rx_raw(t->id, t->len, t->data, t->flags);
        memcpy(&expected, &before, sizeof(before));
        expected.counters.rx_frames++;
        (*counter_at(&expected, reason))++;
        if (t->rejected && !idle) {
            expected.counters.rejected++;
            expected.rejected_since_start++;
            expected.status_pending |= PROTO_STATUS_REJECTED;
        }
        CHECK_MSG(memcmp(&expected, &n, sizeof(n)) == 0, "%s: %s changed more than its counter",
                  state, t->what);
        CHECK_MSG(*counter_at(&n, reason) == *counter_at(&before, reason) + 1, "%s: %s", state,
                  t->what);
        /* compare the next frame with a clean slate */
        memcpy(&n, &before, sizeof(n));
    }
}

static void test_inert_frames(void)
{
    _Static_assert(sizeof(node_counters_t) % sizeof(uint32_t) == 0, "counters are uint32_t");
    /* operational, servo seated and moving, a setpoint latched for the next
     * SYNC, the host present, some history and counts */
    start(20);
    for (int k = 0; k < 30; k++) {
        rx_setpoint(0.001 * k, -0.002 * k, counter_of(k));
        rx_sync(counter_of(k));
    }
    rx_setpoint(0.03, -0.06, counter_of(30));
    drain();
    CHECK(n.latch_full && n.servo_seated && limit_history_count(&n.limit) == 20);
    check_inert_frames("operational");
    /* the latched setpoint still applies at its SYNC */
    rx_sync(counter_of(30));
    CHECK(n.applied_rad[0] == quantised(0.03) && n.counters.missed == 0);

    /* quick stop */
    for (int k = 31; k < 51; k++) {
        rx_sync(counter_of(k));
    }
    drain();
    CHECK(node_in_fault(&n));
    check_inert_frames("quick stop");

    /* pre-operational, stopped */
    rx_nmt(PROTO_NMT_ENTER_PRE_OPERATIONAL, 1);
    drain();
    check_inert_frames("pre-operational");
    rx_nmt(PROTO_NMT_STOP, 1);
    drain();
    check_inert_frames("stopped");
}

/* ---- the receive filter (node_rx_filters) ------------------------------- */

static bool passes(const node_rx_filter_t *f, size_t count, uint32_t id)
{
    for (size_t i = 0; i < count; i++) {
        if ((id & f[i].mask) == f[i].id) {
            return true;
        }
    }
    return false;
}

/* Over every 11-bit id, in the state the node is in: a frame the filter
 * drops, of any length, changes nothing but rx_frames and rx_foreign or
 * rx_unknown; every id the node consumes (an RTR frame on it is rejected)
 * or counts as its own TX id passes. */
static void check_rx_filters(const char *state)
{
    static node_t before, expected;
    node_rx_filter_t f[NODE_RX_FILTERS];
    const size_t count = node_rx_filters(&n, f);
    CHECK_EQ(count, NODE_RX_FILTERS);
    int dropped_ok = 0, dropped = 0, missing = 0, passed = 0;
    static const uint8_t lens[] = {0, 1, 2, 4, 7, 8};
    const uint8_t data[8] = {0x01, 0x01, 0x05, 0x7F, 0x11, 0x22, 0x01, 0x5A};
    for (uint32_t id = 0; id <= PROTO_COB_ID_MAX; id++) {
        memcpy(&before, &n, sizeof(n));
        rx_raw(id, 0, NULL, NODE_FRAME_RTR);
        const bool consumed = n.counters.rejected == before.counters.rejected + 1;
        memcpy(&n, &before, sizeof(n));
        rx_raw(id, 0, NULL, 0);
        const bool own = n.counters.rx_own_cob_id == before.counters.rx_own_cob_id + 1;
        memcpy(&n, &before, sizeof(n));
        if (passes(f, count, id)) {
            passed++;
            continue;
        }
        missing += consumed || own;
        for (size_t l = 0; l < sizeof(lens); l++) {
            rx_raw(id, lens[l], data, 0);
            dropped++;
            for (int c = 0; c < 2; c++) {
                memcpy(&expected, &before, sizeof(before));
                expected.counters.rx_frames++;
                if (c == 0) {
                    expected.counters.rx_foreign++;
                } else {
                    expected.counters.rx_unknown++;
                }
                dropped_ok += memcmp(&expected, &n, sizeof(n)) == 0;
            }
            memcpy(&n, &before, sizeof(n));
        }
    }
    CHECK_MSG(missing == 0, "%s: %d ids the node acts on are filtered out", state, missing);
    CHECK_MSG(dropped_ok == dropped, "%s: %d of %d frames filtered out only counted", state,
              dropped_ok, dropped);
    CHECK_MSG(passed == 3 + 12, "%s: %d ids pass", state, passed);  /* 3 + 12 of this node */
}

static void test_rx_filters(void)
{
    start(20);
    for (int k = 0; k < 30; k++) {
        rx_setpoint(0.001 * k, -0.002 * k, counter_of(k));
        rx_sync(counter_of(k));
    }
    rx_setpoint(0.03, -0.06, counter_of(30));
    drain();
    check_rx_filters("operational");
    rx_nmt(PROTO_NMT_ENTER_PRE_OPERATIONAL, 1);
    drain();
    check_rx_filters("pre-operational");
    rx_nmt(PROTO_NMT_STOP, 1);
    drain();
    check_rx_filters("stopped");
    /* node 126: its SDO request and heartbeat pass, node 1's and 127's not */
    node_config_t c;
    node_config_default(&c);
    c.node_id = 126;
    CHECK_EQ(node_init(&n, &c), 0);
    node_rx_filter_t f[NODE_RX_FILTERS];
    CHECK_EQ(node_rx_filters(&n, f), NODE_RX_FILTERS);
    CHECK(passes(f, NODE_RX_FILTERS, 0x67E) && passes(f, NODE_RX_FILTERS, 0x77E) &&
          passes(f, NODE_RX_FILTERS, 0x77F) && passes(f, NODE_RX_FILTERS, 0x000) &&
          passes(f, NODE_RX_FILTERS, 0x080));
    CHECK(!passes(f, NODE_RX_FILTERS, 0x601) && !passes(f, NODE_RX_FILTERS, 0x201) &&
          !passes(f, NODE_RX_FILTERS, 0x07F) && !passes(f, NODE_RX_FILTERS, 0x081));
    CHECK(!passes(f, NODE_RX_FILTERS, 0x07E));  /* the node id without a function code */
    check_rx_filters("node 126");
}

void test_faults(void)
{
    test_rx_filters();
    test_setpoint_timeout();
    test_missed_run();
    test_setpoint_timeout_recovery();
    test_inert_frames();
}
