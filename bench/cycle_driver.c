/*
 * cycle_driver.c - N lockstep cycles of one firmware node through its pure
 * API, for callgrind (instructions per cycle) and memcheck (heap use).
 *
 *     cc -O2 -Ifirmware/src bench/cycle_driver.c firmware/src/{servo,proto,cia402,drive,limit,od,node_od,node,node_cycle,node_rx}.c -lm
 *     valgrind --tool=callgrind ./cycle-driver 2000
 *
 * The node is robot A (node 1) with cocontour-node's defaults. Start-up:
 * node_init, a host heartbeat, NMT start. Then every cycle k is what node 1
 * reads on the shared bus, each frame followed by node_process() and a
 * drain of node_pop_tx() (as main.c does after every frame):
 *
 *     RPDO1 0x201 (its setpoint), RPDO1 0x202 (node 2's), SYNC, TPDO1 0x182
 *     (node 2's feedback); every 100th cycle also the host heartbeat 0x77F.
 *
 * The setpoints follow a slow cosine from rest, well inside the joint limits
 * (0.2 rad, 1 rad/s: 0.2 rad/s^2 < 0.63; from rest, because the servo starts
 * at rest at the first setpoint and the node judges the motion it would
 * make), so every one is accepted and none is
 * MISSED. Frames are built outside the handlers, by build_cycle(). Each kind
 * of frame goes through its own noinline wrapper (on_own_setpoint, ...), so
 * callgrind's inclusive cost of a wrapper is the node's cost for that frame
 * kind. The run ends by printing its counters, so the bench can check that
 * the cycles went as meant (accepted == syncs == N, missed == rejected == 0).
 *
 * No allocation here either: everything is static or on the stack.
 */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "node.h"
#include "proto.h"

#define NOINLINE __attribute__((noinline))
#define TS_US 1000u
#define HOST_HEARTBEAT_EVERY 100u

static node_t g_node;
static unsigned long g_tx_frames;
static unsigned long g_checksum;

typedef struct {
    node_frame_t own_setpoint;
    node_frame_t other_setpoint;
    node_frame_t sync;
    node_frame_t other_feedback;
} cycle_frames_t;

static void die(const char *what)
{
    fprintf(stderr, "cycle-driver: error: %s\n", what);
    exit(1);
}

static void set_frame(node_frame_t *f, uint32_t id, const uint8_t *data, int len)
{
    if (len < 0 || len > PROTO_MAX_LEN) {
        die("a frame did not pack");
    }
    memset(f, 0, sizeof(*f));
    f->id = id;
    f->len = (uint8_t)len;
    memcpy(f->data, data, (size_t)len);
}

static int32_t raw_of(double rad)
{
    int32_t raw = 0;
    if (proto_position_encode(rad, &raw) != 0) {
        die("position out of range");
    }
    return raw;
}

/* The frames of cycle k (not measured: outside the node's handlers). */
static NOINLINE void build_cycle(unsigned long k, cycle_frames_t *c)
{
    const uint8_t counter = (uint8_t)(k % PROTO_SYNC_COUNTER_MAX + 1u);
    const double t = (double)k * (TS_US * 1e-6);
    uint8_t buf[PROTO_MAX_LEN];

    proto_setpoint_t sp = {.counter = counter};
    sp.position_raw[0] = raw_of(0.3 + 0.2 * (1.0 - cos(t)));
    sp.position_raw[1] = raw_of(1.0 - 0.2 * (1.0 - cos(t)));
    set_frame(&c->own_setpoint, PROTO_COB_RPDO1_BASE + 1u, buf,
              proto_setpoint_pack(buf, &sp, sizeof(buf), PROTO_COB_RPDO1_BASE + 1u));
    sp.position_raw[0] = raw_of(-0.3 + 0.2 * cos(t));
    set_frame(&c->other_setpoint, PROTO_COB_RPDO1_BASE + 2u, buf,
              proto_setpoint_pack(buf, &sp, sizeof(buf), PROTO_COB_RPDO1_BASE + 2u));

    const proto_sync_t sync = {.counter = counter};
    set_frame(&c->sync, PROTO_COB_SYNC, buf, proto_sync_pack(buf, &sync, sizeof(buf)));

    proto_feedback_t fb = {.cycle = (uint8_t)(counter % PROTO_CYCLE_MODULUS)};
    fb.position_raw[0] = sp.position_raw[0];
    fb.position_raw[1] = sp.position_raw[1];
    set_frame(&c->other_feedback, PROTO_COB_TPDO1_BASE + 2u, buf,
              proto_feedback_pack(buf, &fb, sizeof(buf)));
}

static NOINLINE void drain_tx(void)
{
    node_frame_t out;
    while (node_pop_tx(&g_node, &out)) {
        g_tx_frames++;
        g_checksum = g_checksum * 31u + out.id + out.data[0] + out.data[3];
    }
}

static NOINLINE void process_timers(uint64_t now_us)
{
    node_process(&g_node, now_us);
}

static NOINLINE void on_own_setpoint(const node_frame_t *f, uint64_t now_us)
{
    node_on_frame(&g_node, f, now_us);
}

static NOINLINE void on_foreign(const node_frame_t *f, uint64_t now_us)
{
    node_on_frame(&g_node, f, now_us);
}

static NOINLINE void on_sync(const node_frame_t *f, uint64_t now_us)
{
    node_on_frame(&g_node, f, now_us);
}

static NOINLINE void on_host_heartbeat(const node_frame_t *f, uint64_t now_us)
{
    node_on_frame(&g_node, f, now_us);
}

static NOINLINE void on_nmt(const node_frame_t *f, uint64_t now_us)
{
    node_on_frame(&g_node, f, now_us);
}

/* One frame as main.c handles it: the frame, the timers, then the drain. */
static void deliver(void (*handler)(const node_frame_t *, uint64_t), const node_frame_t *f,
                    uint64_t now_us)
{
    handler(f, now_us);
    process_timers(now_us);
    drain_tx();
}

int main(int argc, char *argv[])
{
    if (argc != 2) {
        fprintf(stderr, "usage: cycle-driver N\n");
        return 2;
    }
    char *end = NULL;
    const unsigned long n_cycles = strtoul(argv[1], &end, 10);
    if (end == argv[1] || *end != '\0') {
        fprintf(stderr, "cycle-driver: error: N must be a whole number, got '%s'\n", argv[1]);
        return 2;
    }

    node_config_t config;
    node_config_default(&config);
    config.node_id = 1;
    if (node_init(&g_node, &config) != 0) {
        die("node_init refused the default configuration");
    }
    drain_tx(); /* boot-up */

    uint64_t now_us = 1000000u;
    uint8_t buf[PROTO_MAX_LEN];
    node_frame_t host_hb, start;
    const proto_heartbeat_t hb = {.state = PROTO_STATE_OPERATIONAL};
    set_frame(&host_hb, PROTO_COB_HOST_HEARTBEAT, buf, proto_heartbeat_pack(buf, &hb, sizeof(buf)));
    const proto_nmt_t nmt = {.command = PROTO_NMT_START, .node_id = 1};
    set_frame(&start, PROTO_COB_NMT, buf, proto_nmt_pack(buf, &nmt, sizeof(buf)));
    deliver(on_host_heartbeat, &host_hb, now_us);
    deliver(on_nmt, &start, now_us);

    cycle_frames_t c;
    for (unsigned long k = 0; k < n_cycles; k++) {
        build_cycle(k, &c);
        now_us += TS_US;
        deliver(on_own_setpoint, &c.own_setpoint, now_us);
        deliver(on_foreign, &c.other_setpoint, now_us + 10u);
        deliver(on_sync, &c.sync, now_us + 20u);
        deliver(on_foreign, &c.other_feedback, now_us + 30u);
        if (k % HOST_HEARTBEAT_EVERY == 0) {
            deliver(on_host_heartbeat, &host_hb, now_us + 40u);
        }
    }

    const node_counters_t *k = &g_node.counters;
    printf("cycles %lu syncs %u accepted %u missed %u rejected %u limit %u tx %lu state 0x%02x "
           "checksum %lu\n",
           n_cycles, (unsigned)k->syncs, (unsigned)k->setpoint_accepted, (unsigned)k->missed,
           (unsigned)k->rejected, (unsigned)k->setpoint_limit, g_tx_frames,
           (unsigned)node_nmt_state(&g_node), g_checksum);
    return 0;
}
