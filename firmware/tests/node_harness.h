/*
 * node_harness.h - drives the node under test (test_node.c, test_limits.c,
 * test_faults.c) with frames and time: one node `n` at time `now_us`, and
 * the frames it sent at the last drain() in out[0 .. n_out-1].
 */
#ifndef COCONTOUR_NODE_HARNESS_H
#define COCONTOUR_NODE_HARNESS_H

#include <stdbool.h>
#include <stdint.h>

#include "node.h"
#include "proto.h"
#include "servo.h"

#define MS 1000u /* us */
#define OUT_MAX 64

extern node_t n;                  /* static storage: node_t holds the TX ring */
extern uint64_t now_us;
extern node_frame_t out[OUT_MAX]; /* frames from the last drain() */
extern int n_out;

/* Take every queued frame into out[] (the first OUT_MAX). */
void drain(void);

/* Hand the node one frame at now_us (data may be NULL; at most 8 bytes are copied). */
void rx_raw(uint32_t id, uint8_t len, const uint8_t *data, uint8_t flags);
void rx_nmt(uint8_t command, uint8_t node_id);
void rx_sync(uint8_t counter);
void rx_host_heartbeat(void);

/*
 * The receive queue of main.c's loop: frames queued by the q_*() calls wait
 * until loop_pass() reads them, as main.c does: at most `bound` frames (all
 * read at now_us), node_on_rx_batch(), node_on_frame() for each, draining
 * what it sent, then node_process(). out[] gets everything the pass sent.
 */
#define QUEUE_MAX 512
void q_raw(uint32_t id, uint8_t len, const uint8_t *data);
void q_sync(uint8_t counter);
void q_setpoint(double j1_rad, double j2_rad, uint8_t counter);
void q_host_heartbeat(void);
void q_nmt(uint8_t command, uint8_t node_id);
int queued(void);
void loop_pass(int bound);
/* The same with the reads read_step_us apart from now_us on; now_us ends at the last. */
void loop_pass_spaced(int bound, uint64_t read_step_us);
/* What main.c waits after a pass: node_next_timer_us(), in whole ms, at most 100 ms. */
uint64_t loop_wait_us(void);

/* A setpoint's 8 data bytes, with the CRC computed for crc_cob. */
void pack_setpoint(uint8_t d[8], double j1_rad, double j2_rad, uint8_t counter, uint16_t crc_cob);
/* A valid setpoint for node 1 (0x201). */
void rx_setpoint(double j1_rad, double j2_rad, uint8_t counter);
/* The same from raw positions (quanta). */
void rx_setpoint_raw(int32_t j1_raw, int32_t j2_raw, uint8_t counter);

/* Quantised as it travels: what the node will apply. */
double quantised(double rad);
int32_t raw_of(double rad);

/* The first drained frame with this id; NULL if none. */
const node_frame_t *find(uint32_t id);
/* The single TPDO1 of node 1 in the last drain. */
bool feedback(proto_feedback_t *fb);
/* The EMCY of node 1 in the last drain. */
bool emcy(proto_emcy_t *e);

/* node_init at 1 s, check the boot-up message, start the heartbeat period. */
void boot(const node_config_t *config);
/* The default configuration with the joint limits out of the way
 * (1e6 rad/s^2): the tests of everything but the limit rule. */
void boot_unlimited(void);

/* Two reference servos with the node's default gains, in the node's timing. */
typedef struct {
    servo_t s[2];
    bool seated;
} reference_t;

void ref_init(reference_t *r);
/* y_k for this SYNC, then step with u (quantised as on the bus). */
void ref_cycle(reference_t *r, const double u_rad[2], int32_t y_raw[2]);

#endif /* COCONTOUR_NODE_HARNESS_H */
