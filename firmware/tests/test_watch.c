/*
 * test_watch.c - the host heartbeat watch in main.c's loop (node.h,
 * node_on_rx_batch()), driven by loop_pass() with explicit clock values:
 * a node that was not scheduled restarts its watch instead of blaming the
 * host; a heartbeat waiting behind other frames, or further back than one
 * batch, is read before any verdict; a host that is gone is still found
 * within the timeout and its setpoints find the fault set; a flood cannot
 * hide it; several cycles read in one batch run as they would one by one.
 */
#include <string.h>

#include "check.h"
#include "node_harness.h"

#define BATCH 64 /* main.c's PENDING_BATCH_MAX */

static void start(uint32_t host_timeout_ms)
{
    node_config_t c;
    node_config_default(&c);
    c.accel_limit_rad_s2[0] = c.accel_limit_rad_s2[1] = 1e6;
    c.host_timeout_ms = host_timeout_ms;
    boot(&c);
    q_host_heartbeat();
    q_nmt(PROTO_NMT_START, 1);
    loop_pass(BATCH);
    CHECK(node_nmt_state(&n) == PROTO_STATE_OPERATIONAL && n.host_state == NODE_HOST_PRESENT);
}

static uint8_t counter_of(int k)
{
    return (uint8_t)(k % 240 + 1);
}

static void q_cycle(int k)
{
    q_setpoint(0.001 * k, -0.001 * k, counter_of(k));
    q_sync(counter_of(k));
}

/* How many frames with this id the last pass sent. */
static int sent(uint32_t id)
{
    int count = 0;
    for (int i = 0; i < n_out; i++) {
        count += out[i].id == id;
    }
    return count;
}

/* Every TPDO1 of the last pass has this status. */
static bool all_status(uint8_t status)
{
    bool ok = sent(0x181) > 0;
    for (int i = 0; i < n_out; i++) {
        proto_feedback_t fb;
        if (out[i].id == 0x181) {
            ok = ok && proto_feedback_unpack(&fb, out[i].data, out[i].len) == 0 &&
                 fb.status == status;
        }
    }
    return ok;
}

/* A host alive at 1 kHz, its heartbeat every 100 ms, the node prompt. */
static int run_alive(int k, int cycles)
{
    for (int i = 0; i < cycles; i++, k++) {
        now_us += 1 * MS;
        if (k % 100 == 0) {
            q_host_heartbeat();
        }
        q_cycle(k);
        loop_pass(BATCH);
    }
    return k;
}

/* ---- the node was not scheduled ----------------------------------------- */

static void test_stall_heartbeat_queued(void)
{
    start(500);
    int k = run_alive(1, 150);
    CHECK(!node_in_fault(&n) && n.counters.own_stalls == 0);

    /* no CPU for 2 s; the host went on, its frames wait, a heartbeat among them */
    now_us += 2000 * MS;
    q_cycle(k++);
    q_cycle(k++);
    q_host_heartbeat();
    q_cycle(k++);
    loop_pass(BATCH);
    CHECK(!node_in_fault(&n));
    CHECK_EQ(n.counters.own_stalls, 1);
    CHECK_EQ(n.counters.host_timeouts, 0);
    CHECK_EQ(sent(0x181), 3);
    CHECK(all_status(0));
    CHECK_EQ(sent(0x081), 0);
    k = run_alive(k, 50);
    CHECK(!node_in_fault(&n) && n.counters.own_stalls == 1 && n.counters.missed == 0);

    /* just longer than the host timeout: a stall too; just shorter: none */
    now_us += 502 * MS;
    q_host_heartbeat();
    q_cycle(k++);
    loop_pass(BATCH);
    CHECK(!node_in_fault(&n) && all_status(0));
    CHECK_EQ(n.counters.own_stalls, 2);
    now_us += 500 * MS;
    q_host_heartbeat();
    q_cycle(k++);
    loop_pass(BATCH);
    CHECK(!node_in_fault(&n) && all_status(0));
    CHECK_EQ(n.counters.own_stalls, 2);
}

static void test_stall_between_reads(void)
{
    /* reads of one batch 0.5 s apart, the heartbeat last: no stall, and no
     * verdict before it is read; then 1.5 s between two reads: a stall */
    start(500);
    int k = run_alive(0, 101);
    now_us += 1 * MS;
    q_cycle(k++);
    q_cycle(k++);
    q_host_heartbeat();
    loop_pass_spaced(BATCH, 500 * MS);
    CHECK(!node_in_fault(&n) && all_status(0) && sent(0x181) == 2);
    CHECK_EQ(n.counters.own_stalls, 0);  /* 500 ms apart: no stall yet */
    now_us += 1 * MS;
    q_cycle(k++);  /* the setpoint, 1.5 s, its SYNC; no heartbeat */
    loop_pass_spaced(BATCH, 1500 * MS);
    CHECK(!node_in_fault(&n) && all_status(0));
    CHECK_EQ(n.counters.own_stalls, 1);
    CHECK_EQ(n.host_last_us, now_us);  /* restarted at the read after it */
}

static void test_stall_heartbeat_lost(void)
{
    /* the stall's heartbeats did not survive (a full receive queue): the
     * watch restarts at the reading after the stall, and then finds a host
     * that stays silent */
    start(500);
    int k = run_alive(0, 120);
    now_us += 3000 * MS;
    const uint64_t resumed_us = now_us;
    q_cycle(k++);
    loop_pass(BATCH);
    CHECK(!node_in_fault(&n) && all_status(0));
    CHECK_EQ(n.counters.own_stalls, 1);
    while (!node_in_fault(&n) && now_us < resumed_us + 2000 * MS) {
        now_us += loop_wait_us();
        loop_pass(BATCH);
    }
    CHECK(node_in_fault(&n) && n.fault == NODE_FAULT_HOST_LOST);
    CHECK(now_us > resumed_us + 500 * MS && now_us <= resumed_us + 501 * MS);
    CHECK_EQ(n.counters.own_stalls, 1);
}

static void test_late_heartbeat_behind_frames(void)
{
    /* late by 450 ms, less than a stall; the last heartbeat read is 549 ms
     * old, the next one waits behind a cycle: read before any verdict */
    start(500);
    int k = run_alive(0, 100);  /* the heartbeat of k = 0 was read at the first pass */
    const uint64_t heard_us = now_us - 99 * MS;
    CHECK_EQ(n.host_last_us, heard_us);
    now_us += 450 * MS;
    q_cycle(k++);
    q_host_heartbeat();
    q_cycle(k++);
    loop_pass(BATCH);
    CHECK(now_us - heard_us > 500 * MS);
    CHECK(!node_in_fault(&n) && all_status(0));
    CHECK_EQ(n.counters.own_stalls, 0);
    CHECK_EQ(n.host_last_us, now_us);

    /* the same without the heartbeat: the host was silent for 549 ms */
    start(500);
    k = run_alive(0, 100);
    now_us += 450 * MS;
    q_cycle(k++);
    loop_pass(BATCH);
    CHECK(node_in_fault(&n) && n.counters.own_stalls == 0 && all_status(PROTO_STATUS_FAULT));
}

static void test_backlog(void)
{
    /* late by 450 ms with more than a batch waiting, the heartbeat near the
     * end: no verdict before the queue was read empty */
    start(500);
    int k = run_alive(0, 100);
    now_us += 450 * MS;
    for (int i = 0; i < 150; i++) {
        q_cycle(k++);
    }
    q_host_heartbeat();
    q_cycle(k++);
    int passes = 0;
    bool fault = false;
    while (queued() > 0 && passes < 10) {
        loop_pass(BATCH);  /* main.c reads on without waiting */
        fault = fault || node_in_fault(&n) || sent(0x081) > 0;
        passes++;
        now_us += 100;  /* 0.1 ms a pass */
    }
    CHECK_EQ(passes, 5);
    CHECK(!fault);
    CHECK(n.counters.missed == 0 && n.counters.own_stalls == 0 && n.counters.host_timeouts == 0);

    /* a flood that never lets the queue empty does not hide a host that is
     * gone, and the node's own heartbeat goes on */
    start(500);
    k = run_alive(0, 1);
    const uint64_t heard_us = n.host_last_us;
    const uint8_t d[8] = {0};
    int own_heartbeats = 0;
    uint64_t fault_us = 0;
    for (int pass = 0; pass < 1000 && fault_us == 0; pass++) {
        now_us += 1 * MS;
        while (queued() < 2 * BATCH) {
            q_raw(0x555, 8, d);
        }
        loop_pass(BATCH);
        own_heartbeats += sent(0x701);
        if (node_in_fault(&n)) {
            fault_us = now_us;
        }
    }
    CHECK(fault_us > heard_us + 500 * MS && fault_us <= heard_us + 1002 * MS);
    CHECK(own_heartbeats >= 5);
}

/* ---- a host that is gone ------------------------------------------------ */

/* The host stops; main.c waits as node_next_timer_us() says, and each
 * wake-up comes 0.2 ms late (a loaded machine, poll() in whole ms). */
static void check_found(uint32_t host_timeout_ms)
{
    start(host_timeout_ms);
    /* alive: a heartbeat every half timeout (every 0.5 ms for 1 ms) */
    const uint64_t step_us = host_timeout_ms >= 2 ? host_timeout_ms / 2 * MS : MS / 2;
    for (int k = 0; k < 20; k++) {
        now_us += step_us;
        q_host_heartbeat();
        q_cycle(k);
        loop_pass(BATCH);
    }
    CHECK(!node_in_fault(&n) && all_status(0));
    const uint64_t heard_us = n.host_last_us;
    uint64_t fault_us = 0;
    int emcy_count = 0;
    for (int pass = 0; pass < 100000 && fault_us == 0; pass++) {
        now_us += loop_wait_us() + 200;
        loop_pass(BATCH);
        emcy_count += sent(0x081);
        if (node_in_fault(&n)) {
            fault_us = now_us;
        }
    }
    const uint64_t timeout_us = host_timeout_ms * MS;
    CHECK_MSG(fault_us > heard_us + timeout_us && fault_us <= heard_us + timeout_us + 1200,
              "timeout %u ms: fault %lld us after the last heartbeat", (unsigned)host_timeout_ms,
              (long long)(fault_us - heard_us));
    proto_emcy_t e;
    CHECK(emcy(&e) && e.code == 0x8130 && e.error_register == 0x11);
    CHECK_EQ(emcy_count, 1);
    CHECK_EQ(n.counters.own_stalls, 0);
    CHECK_EQ(n.counters.host_timeouts, 1);
}

static void test_host_gone(void)
{
    check_found(500);
    check_found(100);
    check_found(20);
    check_found(1);

    /* the wait is cut short by a setpoint read just after the deadline:
     * it finds the fault set, and its SYNC holds */
    start(500);
    int k = run_alive(0, 101);
    const uint64_t heard_us = n.host_last_us;
    const double held = n.applied_rad[0];
    now_us = heard_us + 500 * MS + 1;
    q_cycle(k++);
    loop_pass(BATCH);
    CHECK(n_out >= 2 && out[0].id == 0x081 && sent(0x181) == 1);
    CHECK(all_status(PROTO_STATUS_FAULT));
    CHECK_EQ(n.counters.rx_ignored_fault, 1);
    CHECK_EQ(n.counters.setpoint_accepted, 101);
    CHECK(n.applied_rad[0] == held);

    /* a heartbeat in the same batch, behind the setpoint: the host is there */
    start(500);
    k = run_alive(0, 101);
    now_us = n.host_last_us + 500 * MS + 1;
    q_cycle(k++);
    q_host_heartbeat();
    loop_pass(BATCH);
    CHECK(!node_in_fault(&n) && all_status(0));
}

/* ---- several cycles in one batch ---------------------------------------- */

#define CYCLES 130 /* past the 100th SYNC: TPDO2 too */

/* The TPDO1 and TPDO2 frames of the last pass, appended to log[]. */
static int log_cycle_frames(node_frame_t *log, int count)
{
    for (int i = 0; i < n_out; i++) {
        if (out[i].id == 0x181 || out[i].id == 0x281) {
            log[count++] = out[i];
        }
    }
    return count;
}

/* Setpoint A (this node), setpoint B (the other node), SYNC. */
static void q_window_cycle(int k)
{
    uint8_t d[8];
    q_setpoint(0.002 * k, -0.001 * k, counter_of(k));
    pack_setpoint(d, -0.002 * k, 0.001 * k, counter_of(k), 0x202);
    q_raw(0x202, 8, d);
    q_sync(counter_of(k));
}

static void test_cycles_in_one_batch(void)
{
    static node_frame_t one[2 * CYCLES], windowed[2 * CYCLES];
    int n_one = 0, n_windowed = 0;

    start(500);
    for (int k = 0; k < CYCLES; k++) {
        now_us += 1 * MS;
        q_window_cycle(k);
        loop_pass(BATCH);
        n_one = log_cycle_frames(one, n_one);
    }
    CHECK_EQ(n_one, CYCLES + 1);

    /* windows of 1..12 cycles back to back, some past the batch bound */
    start(500);
    int k = 0;
    for (int w = 1; k < CYCLES; w = w % 12 + 1) {
        for (int i = 0; i < w && k < CYCLES; i++, k++) {
            q_window_cycle(k);
        }
        now_us += (uint64_t)w * MS;
        do {
            loop_pass(w > 8 ? 16 : BATCH);
            n_windowed = log_cycle_frames(windowed, n_windowed);
        } while (queued() > 0);
    }
    CHECK_EQ(n_windowed, n_one);
    bool same = n_windowed == n_one;
    for (int i = 0; same && i < n_one; i++) {
        same = one[i].id == windowed[i].id && one[i].len == windowed[i].len &&
               memcmp(one[i].data, windowed[i].data, one[i].len) == 0;
    }
    CHECK(same);
    CHECK_EQ(n.counters.missed, 0);
    CHECK_EQ(n.counters.setpoint_accepted, CYCLES);
}

void test_watch(void)
{
    test_stall_heartbeat_queued();
    test_stall_between_reads();
    test_stall_heartbeat_lost();
    test_late_heartbeat_behind_frames();
    test_backlog();
    test_host_gone();
    test_cycles_in_one_batch();
}
