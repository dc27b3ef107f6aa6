/*
 * test_node.c - the node state machine driven by frames and time alone:
 * boot-up and heartbeats, NMT transitions and resets, the SYNC cycle against
 * a reference servo, missed/stale/repeated/corrupted/foreign setpoints,
 * malformed frames, the host heartbeat consumer, and a random-frame soak.
 * The limit rule and the setpoint timeout are in test_limits.c and
 * test_faults.c; the harness is node_harness.h.
 */
#include <errno.h>
#include <string.h>

#include "check.h"
#include "node_harness.h"

/* ---- tests -------------------------------------------------------------- */

static void test_config(void)
{
    node_config_t c;
    node_config_default(&c);
    CHECK_EQ(node_init(&n, &c), 0);
    c.node_id = 0;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    c.node_id = 127;  /* the host's heartbeat id */
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    node_config_default(&c);
    c.kp_per_s = 0.0;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    node_config_default(&c);
    c.ts_us = 0;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    /* gains outside the physical range (servo.h; issue 15) */
    node_config_default(&c);
    c.kp_per_s = 1e300;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    c.kp_per_s = 1e-300;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    node_config_default(&c);
    c.ts_us = 10000;  /* Ts beyond the fastest time constant, 8.5 ms */
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    c.ts_us = 2113;
    CHECK_EQ(node_init(&n, &c), 0);
    node_config_default(&c);
    c.accel_limit_rad_s2[1] = 0.0;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    node_config_default(&c);
    c.vel_limit_rad_s[0] = -1.0;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    node_config_default(&c);
    c.heartbeat_period_ms = 65536;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    node_config_default(&c);
    c.max_missed = 65536;
    CHECK_EQ(node_init(&n, &c), -EINVAL);
    c.max_missed = 0;  /* off */
    CHECK_EQ(node_init(&n, &c), 0);
    node_config_default(&c);
    c.node_id = 2;
    c.vel_limit_rad_s[0] = 1.5;
    CHECK_EQ(node_init(&n, &c), 0);
    CHECK(n.config.accel_limit_rad_s2[0] == 0.63 && n.config.vel_limit_rad_s[0] == 1.5);
    drain();
    CHECK(n_out == 1 && out[0].id == 0x702 && out[0].data[0] == 0x00);
}

static void test_heartbeat_producer(void)
{
    boot_unlimited();
    CHECK_EQ(node_next_timer_us(&n, now_us), 100 * MS);
    node_process(&n, now_us + 100 * MS - 1);
    drain();
    CHECK_EQ(n_out, 0);
    now_us += 100 * MS;
    node_process(&n, now_us);
    drain();
    CHECK(n_out == 1 && out[0].id == 0x701 && out[0].len == 1 && out[0].data[0] == 0x7F);
    /* late by 40 ms: the period does not drift */
    now_us += 140 * MS;
    node_process(&n, now_us);
    drain();
    CHECK_EQ(n_out, 1);
    CHECK_EQ(node_next_timer_us(&n, now_us), 60 * MS);
    /* a long stall sends one heartbeat, not a burst */
    now_us += 5000 * MS;
    node_process(&n, now_us);
    node_process(&n, now_us);
    drain();
    CHECK_EQ(n_out, 1);
    CHECK_EQ(node_next_timer_us(&n, now_us), 100 * MS);

    /* heartbeat 0 = off, host timeout 0 = off: no timer at all */
    node_config_t c;
    node_config_default(&c);
    c.heartbeat_period_ms = 0;
    c.host_timeout_ms = 0;
    boot(&c);
    CHECK(node_next_timer_us(&n, now_us) == UINT64_MAX);
    node_process(&n, now_us + 10000 * MS);
    drain();
    CHECK_EQ(n_out, 0);
}

static uint8_t heartbeat_state(void)
{
    now_us += 100 * MS;
    node_process(&n, now_us);
    drain();
    const node_frame_t *f = find(0x701);
    return f != NULL ? f->data[0] : 0xEE;
}

static void test_nmt(void)
{
    boot_unlimited();
    rx_nmt(PROTO_NMT_START, 2);  /* another node */
    drain();
    CHECK_EQ(n_out, 0);
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_PRE_OPERATIONAL);
    CHECK_EQ(n.counters.rx_foreign, 1);
    CHECK_EQ(n.counters.rejected, 0);

    rx_nmt(PROTO_NMT_START, 0);  /* all nodes */
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_OPERATIONAL);
    CHECK_EQ(heartbeat_state(), 0x05);
    rx_nmt(PROTO_NMT_STOP, 1);
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_STOPPED);
    CHECK_EQ(heartbeat_state(), 0x04);
    rx_nmt(PROTO_NMT_START, 1);
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_OPERATIONAL);
    rx_nmt(PROTO_NMT_ENTER_PRE_OPERATIONAL, 1);
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_PRE_OPERATIONAL);
    CHECK_EQ(heartbeat_state(), 0x7F);

    /* unknown command, wrong length: rejected, no change */
    rx_nmt(0x03, 1);
    const uint8_t short_nmt[1] = {PROTO_NMT_START};
    rx_raw(PROTO_COB_NMT, 1, short_nmt, 0);
    drain();
    CHECK_EQ(n_out, 0);
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_PRE_OPERATIONAL);
    CHECK_EQ(n.counters.rx_bad_value, 1);
    CHECK_EQ(n.counters.rx_bad_length, 1);
    CHECK_EQ(n.counters.rejected, 2);

    /* reset communication: boot-up again, counters re-initialised */
    rx_nmt(PROTO_NMT_START, 1);
    rx_nmt(PROTO_NMT_RESET_COMMUNICATION, 1);
    drain();
    CHECK(n_out == 1 && out[0].id == 0x701 && out[0].data[0] == 0x00);
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_PRE_OPERATIONAL);
    CHECK_EQ(n.counters.rejected, 0);
    CHECK_EQ(n.counters.nmt_commands, 1);
    /* the heartbeat period restarts at the next node_process() */
    node_process(&n, now_us);
    CHECK_EQ(node_next_timer_us(&n, now_us), 100 * MS);

    /* reset node, addressed to all */
    rx_nmt(PROTO_NMT_START, 0);
    rx_nmt(PROTO_NMT_RESET_NODE, 0);
    drain();
    CHECK(n_out == 1 && out[0].id == 0x701 && out[0].data[0] == 0x00);
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_PRE_OPERATIONAL);

    /* SYNC and setpoints outside operational: ignored, no feedback */
    rx_setpoint(0.1, 0.2, 1);
    rx_sync(1);
    drain();
    CHECK_EQ(n_out, 0);
    CHECK_EQ(n.counters.rx_not_operational, 2);
    CHECK_EQ(n.counters.rejected, 0);
}

/* Lockstep: setpoints then SYNC for cycles k = 0 .. 299, across the wrap. */
static void test_cycle(void)
{
    boot_unlimited();
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    reference_t ref;
    ref_init(&ref);
    bool all_feedback = true, all_positions = true, all_cycles = true, all_status = true;
    int statuses = 0;
    for (int k = 0; k < 300; k++) {
        const uint8_t c = (uint8_t)(k % 240 + 1);
        const double u[2] = {quantised(0.8 + 0.3 * sin(k * 0.01)),
                             quantised(-1.2 + 0.5 * cos(k * 0.013))};
        rx_setpoint(u[0], u[1], c);
        rx_sync(c);
        drain();
        int32_t y[2];
        ref_cycle(&ref, u, y);
        proto_feedback_t fb;
        if (!feedback(&fb)) {
            all_feedback = false;
            continue;
        }
        if (k == 0) {  /* y_0 = u_0 */
            CHECK(fb.position_raw[0] == raw_of(u[0]) && fb.position_raw[1] == raw_of(u[1]));
        }
        all_positions = all_positions && fb.position_raw[0] == y[0] && fb.position_raw[1] == y[1];
        all_cycles = all_cycles && fb.cycle == c % 16 && fb.cycle == (k + 1) % 16;
        all_status = all_status && fb.status == 0;
        /* the node's servo is the reference's, bit for bit */
        all_positions = all_positions && n.servo[0].position_rad == servo_position_rad(&ref.s[0]) &&
                        n.servo[1].velocity_rad_s == ref.s[1].velocity_rad_s;
        const node_frame_t *st = find(0x281);
        if ((k + 1) % 100 == 0) {
            proto_status_t s;
            CHECK(n_out == 2 && out[0].id == 0x181 && st == &out[1]);
            CHECK(st != NULL && proto_status_unpack(&s, st->data, st->len) == 0 &&
                  s.nmt_state == 5 && s.flags == 0 && s.rejected == 0 && s.missed == 0 &&
                  s.last_emcy == 0);
            statuses++;
        } else {
            all_feedback = all_feedback && n_out == 1 && st == NULL;
        }
    }
    CHECK(all_feedback);
    CHECK(all_positions);
    CHECK(all_cycles);
    CHECK(all_status);
    CHECK_EQ(statuses, 3);
    CHECK_EQ(n.counters.syncs, 300);
    CHECK_EQ(n.counters.setpoint_accepted, 300);
    CHECK_EQ(n.counters.missed, 0);
    CHECK_EQ(n.counters.sync_gaps, 0);
    CHECK_EQ(n.counters.rejected, 0);
}

static void test_missed(void)
{
    boot_unlimited();
    rx_nmt(PROTO_NMT_START, 1);
    /* SYNC before any setpoint: MISSED, the servo holds where it is (0) */
    rx_sync(1);
    drain();
    proto_feedback_t fb;
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_MISSED && fb.position_raw[0] == 0 &&
          fb.position_raw[1] == 0 && fb.cycle == 1);
    /* the first applied setpoint seats the servo: y = u exactly */
    reference_t ref;
    ref_init(&ref);
    const double u0[2] = {quantised(0.5), quantised(-0.25)};
    rx_setpoint(u0[0], u0[1], 2);
    rx_sync(2);
    drain();
    int32_t y[2];
    ref_cycle(&ref, u0, y);
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == raw_of(u0[0]) &&
          fb.position_raw[1] == raw_of(u0[1]));
    const double u1[2] = {quantised(0.6), quantised(-0.2)};
    rx_setpoint(u1[0], u1[1], 3);
    rx_sync(3);
    drain();
    ref_cycle(&ref, u1, y);
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == y[0]);
    /* SYNC 4 without a setpoint: the last one (u1) is held */
    rx_sync(4);
    drain();
    ref_cycle(&ref, u1, y);
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_MISSED && fb.position_raw[0] == y[0] &&
          fb.position_raw[1] == y[1]);
    rx_sync(5);
    drain();
    ref_cycle(&ref, u1, y);
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_MISSED && fb.position_raw[1] == y[1]);
    /* and follows again */
    rx_setpoint(u0[0], u0[1], 6);
    rx_sync(6);
    drain();
    ref_cycle(&ref, u0, y);
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == y[0]);
    CHECK_EQ(n.counters.missed, 3);
    CHECK_EQ(n.missed_since_start, 3);
    CHECK_EQ(n.counters.rejected, 0);
    /* a lost SYNC: the setpoint for 7 is dropped when SYNC 8 arrives */
    rx_setpoint(u1[0], u1[1], 7);
    rx_sync(8);
    drain();
    ref_cycle(&ref, u0, y);
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_MISSED && fb.position_raw[0] == y[0] &&
          fb.cycle == 8);
    CHECK_EQ(n.counters.setpoint_unused, 1);
    CHECK_EQ(n.counters.sync_gaps, 1);
}

static void test_setpoint_protection(void)
{
    boot_unlimited();
    rx_nmt(PROTO_NMT_START, 1);
    reference_t ref;
    ref_init(&ref);
    int32_t y[2];
    proto_feedback_t fb;
    const double a[2] = {quantised(0.1), quantised(0.2)};
    const double b[2] = {quantised(0.3), quantised(-0.4)};

    /* before the first SYNC since NMT start any counter is accepted */
    rx_setpoint(a[0], a[1], 37);
    rx_sync(37);
    drain();
    ref_cycle(&ref, a, y);
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == y[0] && fb.cycle == 37 % 16);

    /* stale: 40 is not the next SYNC (38); then the right one is taken */
    rx_setpoint(b[0], b[1], 40);
    rx_setpoint(b[0], b[1], 37);  /* the SYNC already happened */
    rx_setpoint(b[0], b[1], 38);
    rx_sync(38);
    drain();
    ref_cycle(&ref, b, y);
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_REJECTED && fb.position_raw[0] == y[0] &&
          fb.position_raw[1] == y[1]);
    CHECK_EQ(n.counters.setpoint_stale, 2);

    /* REJECTED is for the feedback after the rejection only */
    rx_setpoint(b[0], b[1], 39);
    rx_sync(39);
    drain();
    ref_cycle(&ref, b, y);
    CHECK(feedback(&fb) && fb.status == 0);

    /* repeat: the first valid setpoint is kept */
    rx_setpoint(a[0], a[1], 40);
    rx_setpoint(b[0], b[1], 40);
    rx_sync(40);
    drain();
    ref_cycle(&ref, a, y);
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_REJECTED && fb.position_raw[0] == y[0] &&
          fb.position_raw[1] == y[1]);
    CHECK_EQ(n.counters.setpoint_repeat, 1);

    /* corrupted (one bit) and foreign (CRC of node 2 on node 1's COB-ID) */
    uint8_t d[8];
    pack_setpoint(d, b[0], b[1], 41, 0x201);
    d[2] ^= 0x10;
    rx_raw(0x201, 8, d, 0);
    pack_setpoint(d, b[0], b[1], 41, 0x202);
    rx_raw(0x201, 8, d, 0);
    rx_sync(41);  /* nothing valid: held and flagged */
    drain();
    ref_cycle(&ref, a, y);
    CHECK(feedback(&fb) && fb.status == (PROTO_STATUS_REJECTED | PROTO_STATUS_MISSED) &&
          fb.position_raw[0] == y[0]);
    CHECK_EQ(n.counters.setpoint_crc, 2);

    /* node 2's own setpoint is other traffic: not rejected */
    pack_setpoint(d, b[0], b[1], 42, 0x202);
    rx_raw(0x202, 8, d, 0);
    rx_setpoint(b[0], b[1], 42);
    rx_sync(42);
    drain();
    ref_cycle(&ref, b, y);
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == y[0]);
    CHECK_EQ(n.counters.rx_foreign, 1);
    CHECK_EQ(n.counters.rejected, 5);

    /* TPDO2 after the 100th SYNC since NMT start counts them */
    bool ok = true;
    for (int k = 6; k < 100; k++) {  /* SYNCs 37..42 were k = 0..5 */
        const uint8_t c = (uint8_t)(k + 37);
        rx_setpoint(b[0], b[1], c);
        rx_sync(c);
        drain();
        ref_cycle(&ref, b, y);
        ok = ok && (k == 99 ? n_out == 2 : n_out == 1) && feedback(&fb) && fb.status == 0 &&
             fb.position_raw[1] == y[1];
    }
    CHECK(ok);
    proto_status_t st;
    const node_frame_t *f = find(0x281);
    CHECK(f != NULL && proto_status_unpack(&st, f->data, f->len) == 0 && st.nmt_state == 5 &&
          st.rejected == 5 && st.missed == 1 && st.flags == 0 && st.last_emcy == 0);

    /* NMT start again: counters since start and the counter rule restart */
    rx_nmt(PROTO_NMT_START, 1);
    rx_setpoint(a[0], a[1], 200);
    rx_sync(200);
    drain();
    ref_cycle(&ref, a, y);
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == y[0]);
    CHECK_EQ(n.rejected_since_start, 0);
    CHECK_EQ(n.missed_since_start, 0);
    CHECK_EQ(n.counters.rejected, 5);
}

/* Snapshot of what malformed frames must not change. */
typedef struct {
    uint8_t state;
    double pos[2], vel[2];
    bool latch_full, sync_seen;
    uint8_t last_sync, fault;
} snapshot_t;

static snapshot_t snap(void)
{
    snapshot_t s;
    memset(&s, 0, sizeof(s));
    s.state = n.nmt_state;
    for (int j = 0; j < 2; j++) {
        s.pos[j] = n.servo[j].position_rad;
        s.vel[j] = n.servo[j].velocity_rad_s;
    }
    s.latch_full = n.latch_full;
    s.sync_seen = n.sync_seen;
    s.last_sync = n.last_sync_counter;
    s.fault = n.fault;
    return s;
}

static bool same(const snapshot_t *a, const snapshot_t *b)
{
    return a->state == b->state && a->pos[0] == b->pos[0] && a->pos[1] == b->pos[1] &&
           a->vel[0] == b->vel[0] && a->vel[1] == b->vel[1] && a->latch_full == b->latch_full &&
           a->sync_seen == b->sync_seen && a->last_sync == b->last_sync && a->fault == b->fault;
}

static void test_malformed(void)
{
    boot_unlimited();
    rx_nmt(PROTO_NMT_START, 1);
    rx_setpoint(0.1, 0.1, 1);
    rx_sync(1);
    rx_setpoint(0.2, 0.2, 2);  /* latched, waiting for SYNC 2 */
    drain();
    const snapshot_t before = snap();
    const uint32_t rx_before = n.counters.rx_frames;
    const uint8_t d[64] = {2, 1, 0x81, 0x01, 0, 0, 0, 0};

    /* wrong lengths on consumed ids: rejected */
    rx_raw(PROTO_COB_SYNC, 0, d, 0);
    rx_raw(PROTO_COB_SYNC, 2, d, 0);
    rx_raw(PROTO_COB_NMT, 1, d, 0);
    rx_raw(PROTO_COB_NMT, 3, d, 0);
    rx_raw(0x201, 7, d, 0);
    rx_raw(PROTO_COB_HOST_HEARTBEAT, 0, d, 0);
    CHECK_EQ(n.counters.rx_bad_length, 6);
    /* values out of range */
    const uint8_t zero = 0, big = 241, odd_state = 0x42;
    rx_raw(PROTO_COB_SYNC, 1, &zero, 0);
    rx_raw(PROTO_COB_SYNC, 1, &big, 0);
    rx_raw(PROTO_COB_HOST_HEARTBEAT, 1, &odd_state, 0);
    CHECK_EQ(n.counters.rx_bad_value, 3);
    /* RTR, FD: rejected on consumed ids, only counted elsewhere */
    rx_raw(PROTO_COB_SYNC, 1, d, NODE_FRAME_RTR);
    rx_raw(0x181, 0, NULL, NODE_FRAME_RTR);
    rx_raw(0x201, 12, d, NODE_FRAME_FD);
    rx_raw(PROTO_COB_NMT, 64, d, NODE_FRAME_FD);
    rx_raw(0x555, 8, d, NODE_FRAME_FD);
    CHECK_EQ(n.counters.rx_rtr_frames, 2);
    CHECK_EQ(n.counters.rx_fd_frames, 3);
    CHECK_EQ(n.counters.rejected, 6 + 3 + 1 + 2);
    /* error frames, 29-bit ids */
    rx_raw(0x004, 8, d, NODE_FRAME_ERR);
    rx_raw(PROTO_COB_NMT, 2, d, NODE_FRAME_EFF);
    rx_raw(0x201, 8, d, NODE_FRAME_EFF);
    CHECK_EQ(n.counters.rx_error_frames, 1);
    CHECK_EQ(n.counters.rx_extended, 2);
    /* other traffic */
    rx_raw(0x100, 4, d, 0);        /* TIME */
    rx_raw(0x7E5, 8, d, 0);        /* LSS */
    rx_raw(0x050, 1, d, 0);
    rx_raw(0x1234, 1, d, 0);       /* not an 11-bit id */
    CHECK_EQ(n.counters.rx_unknown, 4);
    rx_raw(0x182, 7, d, 0);
    rx_raw(0x702, 1, d, 0);
    rx_raw(0x082, 8, d, 0);
    rx_raw(0x5FF, 8, d, 0);
    CHECK_EQ(n.counters.rx_foreign, 4);
    rx_raw(0x181, 7, d, 0);
    rx_raw(0x701, 1, d, 0);
    CHECK_EQ(n.counters.rx_own_cob_id, 2);
    rx_raw(0x302, 4, d, 0);        /* node 2's RPDO2 and SDO: foreign (the SDO */
    rx_raw(0x602, 8, d, 0);        /* server and RPDO2 of node 1: test_od.c) */
    CHECK_EQ(n.counters.rx_foreign, 6);
    CHECK_EQ(n.counters.rx_unsupported, 0);
    CHECK_EQ(n.counters.rejected, 12);

    drain();
    CHECK_EQ(n_out, 0);
    const snapshot_t after = snap();
    CHECK(same(&before, &after));
    CHECK_EQ(n.counters.rx_frames - rx_before, 6 + 3 + 5 + 3 + 4 + 4 + 2 + 2);

    /* the latched setpoint still applies, and REJECTED is reported once */
    rx_sync(2);
    drain();
    proto_feedback_t fb;
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_REJECTED);
    CHECK_EQ(n.counters.missed, 0);
}

static void test_host_heartbeat(void)
{
    boot_unlimited();
    rx_nmt(PROTO_NMT_START, 1);
    reference_t ref;
    ref_init(&ref);
    int32_t y[2];
    proto_feedback_t fb;
    const double a[2] = {quantised(0.7), quantised(-0.7)};
    const double b[2] = {quantised(1.0), quantised(1.0)};

    /* not armed before the first host heartbeat */
    now_us += 10000 * MS;
    node_process(&n, now_us);
    drain();
    CHECK(find(0x081) == NULL);
    CHECK(!node_in_fault(&n));

    rx_host_heartbeat();
    const uint64_t hb_us = now_us;
    CHECK(node_next_timer_us(&n, now_us) <= 500 * MS + 1);
    rx_setpoint(a[0], a[1], 1);
    rx_sync(1);
    drain();
    ref_cycle(&ref, a, y);
    CHECK(feedback(&fb) && fb.status == 0);
    rx_setpoint(a[0], a[1], 2);  /* latched when the host is lost: not applied */

    now_us = hb_us + 500 * MS;  /* exactly the timeout: still fine */
    node_process(&n, now_us);
    drain();
    CHECK(find(0x081) == NULL);
    now_us += 1;
    node_process(&n, now_us);
    drain();
    const node_frame_t *f = find(0x081);
    proto_emcy_t emcy;
    CHECK(f != NULL && proto_emcy_unpack(&emcy, f->data, f->len) == 0 && emcy.code == 0x8130 &&
          emcy.error_register == 0x11 && emcy.joint == 0xFF && emcy.sync_counter == 1);
    CHECK(node_in_fault(&n));
    CHECK_EQ(n.counters.host_timeouts, 1);

    /* FAULT: setpoints ignored, position held at the last applied one */
    rx_sync(2);
    drain();
    ref_cycle(&ref, a, y);
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_FAULT && fb.position_raw[0] == y[0]);
    rx_setpoint(b[0], b[1], 3);
    rx_sync(3);
    drain();
    ref_cycle(&ref, a, y);
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_FAULT && fb.position_raw[0] == y[0] &&
          fb.position_raw[1] == y[1]);
    CHECK_EQ(n.counters.rx_ignored_fault, 1);
    CHECK_EQ(n.counters.missed, 0);
    CHECK_EQ(n.counters.rejected, 0);

    /* NMT start without the host back: still FAULT; 100 SYNCs -> TPDO2 */
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    CHECK_EQ(n_out, 0);
    CHECK(node_in_fault(&n));
    for (int k = 0; k < 100; k++) {
        rx_sync((uint8_t)(k + 4));
        drain();
        ref_cycle(&ref, a, y);
    }
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_FAULT && fb.position_raw[0] == y[0]);
    proto_status_t st;
    f = find(0x281);
    CHECK(f != NULL && proto_status_unpack(&st, f->data, f->len) == 0 &&
          st.flags == PROTO_STATUS_FAULT && st.last_emcy == 0x8130 && st.missed == 0);

    /* host back, but FAULT stays until NMT start */
    rx_host_heartbeat();
    rx_sync(104);
    drain();
    ref_cycle(&ref, a, y);
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_FAULT);
    rx_nmt(PROTO_NMT_START, 0);
    drain();
    f = find(0x081);
    CHECK(f != NULL && proto_emcy_unpack(&emcy, f->data, f->len) == 0 && emcy.code == 0 &&
          emcy.error_register == 0 && emcy.joint == 0xFF && emcy.sync_counter == 104);
    CHECK(!node_in_fault(&n));
    rx_setpoint(b[0], b[1], 9);  /* first since NMT start: any counter */
    rx_sync(9);
    drain();
    ref_cycle(&ref, b, y);
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == y[0] &&
          fb.position_raw[1] == y[1]);

    /* lost while stopped: FAULT, but no EMCY in stopped (CiA 301) */
    rx_nmt(PROTO_NMT_STOP, 1);
    now_us += 501 * MS;
    node_process(&n, now_us);
    drain();
    CHECK(find(0x081) == NULL);
    CHECK(node_in_fault(&n));
    CHECK_EQ(n.counters.host_timeouts, 2);

    /* reset node clears the fault and disarms the consumer */
    rx_nmt(PROTO_NMT_RESET_NODE, 1);
    drain();
    CHECK(!node_in_fault(&n));
    CHECK(n.host_state == NODE_HOST_INACTIVE);
    now_us += 10000 * MS;
    node_process(&n, now_us);
    drain();
    CHECK(find(0x081) == NULL);
}

static void test_resets_and_servo(void)
{
    boot_unlimited();
    rx_nmt(PROTO_NMT_START, 1);
    for (int k = 0; k < 50; k++) {  /* seated at 0, then a step to 1 */
        rx_setpoint(k == 0 ? 0.0 : 1.0, -1.0, (uint8_t)(k + 1));
        rx_sync((uint8_t)(k + 1));
    }
    drain();
    const double pos_before = n.servo[0].position_rad;
    CHECK(pos_before > 0.0 && pos_before < 1.0);

    /* reset communication keeps the servo where it is */
    rx_nmt(PROTO_NMT_RESET_COMMUNICATION, 1);
    rx_nmt(PROTO_NMT_START, 1);
    rx_setpoint(0.2, 0.2, 1);
    rx_sync(1);
    drain();
    proto_feedback_t fb;
    CHECK(feedback(&fb) && fb.position_raw[0] == raw_of(pos_before));

    /* reset node re-seats it at the next first setpoint: y_0 = u_0 */
    rx_nmt(PROTO_NMT_RESET_NODE, 1);
    rx_nmt(PROTO_NMT_START, 1);
    rx_setpoint(-0.3, 0.4, 1);
    rx_sync(1);
    drain();
    CHECK(feedback(&fb) && fb.status == 0 && fb.position_raw[0] == raw_of(-0.3) &&
          fb.position_raw[1] == raw_of(0.4));
}

/* Random frames: never crash, never overflow, the state stays a valid one. */
static void test_random_frames(void)
{
    boot_unlimited();
    rx_host_heartbeat();
    uint32_t lcg = 12345u;
    bool valid = true;
    for (int i = 0; i < 50000; i++) {
        lcg = lcg * 1664525u + 1013904223u;
        const uint32_t r = lcg;
        uint8_t d[8];
        for (int b = 0; b < 8; b++) {
            lcg = lcg * 1664525u + 1013904223u;
            d[b] = (uint8_t)(lcg >> 24);
        }
        /* bias towards the ids the node consumes */
        static const uint32_t ids[] = {0x000, 0x080, 0x201, 0x77F, 0x181, 0x202};
        const uint32_t id = (r & 3u) ? ids[(r >> 2) % 6u] : (r >> 8) & 0x7FFu;
        const uint8_t len = (uint8_t)((r >> 20) % 9u);
        const uint8_t flags = ((r >> 28) == 0) ? (uint8_t)((r >> 24) & 0xFu) : 0;
        if (id == PROTO_COB_NMT && len == 2) {
            d[1] = (uint8_t)(d[1] & 1u);  /* reach this node or all nodes more often */
        }
        if (id == 0x201 && len == 8) {
            d[7] = proto_setpoint_crc(0x201, d);  /* some pass the CRC */
        }
        now_us += (r >> 16) & 0x3FFu;
        rx_raw(id, len, d, flags);
        if ((i & 7) == 0) {
            node_process(&n, now_us);
        }
        valid = valid && n.tx_count <= NODE_TX_QUEUE_LEN;
        drain();
        const uint8_t s = node_nmt_state(&n);
        valid = valid && (s == PROTO_STATE_OPERATIONAL || s == PROTO_STATE_STOPPED ||
                          s == PROTO_STATE_PRE_OPERATIONAL);
        valid = valid && isfinite(n.servo[0].position_rad) && isfinite(n.servo[1].position_rad);
        for (int k = 0; k < n_out; k++) {
            valid = valid && out[k].len <= 8 && (out[k].id & 0x7Fu) == 1u;
        }
    }
    CHECK(valid);
    CHECK_EQ(n.counters.tx_overflow, 0);
}

void test_node(void)
{
    test_config();
    test_heartbeat_producer();
    test_nmt();
    test_cycle();
    test_missed();
    test_setpoint_protection();
    test_malformed();
    test_host_heartbeat();
    test_resets_and_servo();
    test_random_frames();
}
