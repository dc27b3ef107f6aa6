/*
 * node_harness.c - see node_harness.h.
 */
#include "node_harness.h"

#include <string.h>

#include "check.h"

node_t n;
uint64_t now_us;
node_frame_t out[OUT_MAX];
int n_out;

/* ---- harness ------------------------------------------------------------ */

void drain(void)
{
    n_out = 0;
    node_frame_t f;
    while (node_pop_tx(&n, &f)) {
        if (n_out < OUT_MAX) {
            out[n_out++] = f;
        }
    }
}

void rx_raw(uint32_t id, uint8_t len, const uint8_t *data, uint8_t flags)
{
    node_frame_t f;
    memset(&f, 0, sizeof(f));
    f.id = id;
    f.len = len;
    f.flags = flags;
    if (data != NULL) {
        memcpy(f.data, data, len < PROTO_MAX_LEN ? len : PROTO_MAX_LEN);
    }
    node_on_frame(&n, &f, now_us);
}

/* ---- main.c's loop ------------------------------------------------------ */

static node_frame_t queue[QUEUE_MAX];
static int queue_head, queue_len;

void q_raw(uint32_t id, uint8_t len, const uint8_t *data)
{
    CHECK(queue_len < QUEUE_MAX);
    if (queue_len >= QUEUE_MAX) {
        return;
    }
    node_frame_t *f = &queue[(queue_head + queue_len) % QUEUE_MAX];
    memset(f, 0, sizeof(*f));
    f->id = id;
    f->len = len;
    memcpy(f->data, data, len < PROTO_MAX_LEN ? len : PROTO_MAX_LEN);
    queue_len++;
}

void q_sync(uint8_t counter)
{
    q_raw(PROTO_COB_SYNC, 1, &counter);
}

void q_setpoint(double j1_rad, double j2_rad, uint8_t counter)
{
    uint8_t d[8];
    pack_setpoint(d, j1_rad, j2_rad, counter, 0x201);
    q_raw(0x201, 8, d);
}

void q_host_heartbeat(void)
{
    const uint8_t d = PROTO_STATE_OPERATIONAL;
    q_raw(PROTO_COB_HOST_HEARTBEAT, 1, &d);
}

void q_nmt(uint8_t command, uint8_t node_id)
{
    const uint8_t d[2] = {command, node_id};
    q_raw(PROTO_COB_NMT, 2, d);
}

int queued(void)
{
    return queue_len;
}

/* Append what the node queued to out[]. */
static void drain_more(void)
{
    node_frame_t f;
    while (node_pop_tx(&n, &f)) {
        if (n_out < OUT_MAX) {
            out[n_out++] = f;
        }
    }
}

void loop_pass(int bound)
{
    loop_pass_spaced(bound, 0);
}

void loop_pass_spaced(int bound, uint64_t read_step_us)
{
    static node_frame_t frames[QUEUE_MAX];
    static uint64_t read_us[QUEUE_MAX];
    int count = 0;
    while (count < bound && queue_len > 0) {
        frames[count] = queue[queue_head];
        now_us += count > 0 ? read_step_us : 0;
        read_us[count] = now_us;
        queue_head = (queue_head + 1) % QUEUE_MAX;
        queue_len--;
        count++;
    }
    const node_rx_batch_t batch = {
        .frames = frames,
        .read_us = read_us,
        .count = (size_t)count,
        .queue_empty = queue_len == 0,
    };
    n_out = 0;
    node_on_rx_batch(&n, &batch, now_us);
    drain_more();
    for (int i = 0; i < count; i++) {
        node_on_frame(&n, &frames[i], read_us[i]);
        drain_more();
    }
    node_process(&n, now_us);
    drain_more();
}

uint64_t loop_wait_us(void)
{
    const uint64_t wait_us = node_next_timer_us(&n, now_us);
    const uint64_t wait_ms = wait_us / 1000u + (wait_us % 1000u != 0);
    return (wait_ms > 100u ? 100u : wait_ms) * 1000u;
}

void rx_nmt(uint8_t command, uint8_t node_id)
{
    const uint8_t d[2] = {command, node_id};
    rx_raw(PROTO_COB_NMT, 2, d, 0);
}

void rx_sync(uint8_t counter)
{
    rx_raw(PROTO_COB_SYNC, 1, &counter, 0);
}

void rx_host_heartbeat(void)
{
    const uint8_t d = PROTO_STATE_OPERATIONAL;
    rx_raw(PROTO_COB_HOST_HEARTBEAT, 1, &d, 0);
}

/* A setpoint sent on cob, with the CRC computed for crc_cob. */
void pack_setpoint(uint8_t d[8], double j1_rad, double j2_rad, uint8_t counter, uint16_t crc_cob)
{
    proto_setpoint_t sp = {.counter = counter};
    CHECK_EQ(proto_position_encode(j1_rad, &sp.position_raw[0]), 0);
    CHECK_EQ(proto_position_encode(j2_rad, &sp.position_raw[1]), 0);
    CHECK_EQ(proto_setpoint_pack(d, &sp, 8, crc_cob), 8);
}

void rx_setpoint(double j1_rad, double j2_rad, uint8_t counter)
{
    uint8_t d[8];
    pack_setpoint(d, j1_rad, j2_rad, counter, 0x201);
    rx_raw(0x201, 8, d, 0);
}

void rx_setpoint_raw(int32_t j1_raw, int32_t j2_raw, uint8_t counter)
{
    const proto_setpoint_t sp = {.position_raw = {j1_raw, j2_raw}, .counter = counter};
    uint8_t d[8];
    CHECK_EQ(proto_setpoint_pack(d, &sp, 8, 0x201), 8);
    rx_raw(0x201, 8, d, 0);
}

/* Quantised as it travels: what the node will apply. */
double quantised(double rad)
{
    int32_t raw = 0;
    if (proto_position_encode(rad, &raw) < 0) {
        CHECK_MSG(false, "cannot encode %g", rad);
    }
    return proto_position_decode(raw);
}

int32_t raw_of(double rad)
{
    int32_t raw = 0;
    if (proto_position_encode(rad, &raw) < 0) {
        CHECK_MSG(false, "cannot encode %g", rad);
    }
    return raw;
}

/* Find the first drained frame with this id; NULL if none. */
const node_frame_t *find(uint32_t id)
{
    for (int i = 0; i < n_out; i++) {
        if (out[i].id == id) {
            return &out[i];
        }
    }
    return NULL;
}

/* The single TPDO1 of the last drain. */
bool feedback(proto_feedback_t *fb)
{
    const node_frame_t *f = find(0x181);
    return f != NULL && proto_feedback_unpack(fb, f->data, f->len) == 0;
}

bool emcy(proto_emcy_t *e)
{
    const node_frame_t *f = find(0x081);
    return f != NULL && proto_emcy_unpack(e, f->data, f->len) == 0;
}

void boot(const node_config_t *config)
{
    now_us = 1000 * MS;
    queue_head = queue_len = 0;
    CHECK_EQ(node_init(&n, config), 0);
    drain();
    CHECK_EQ(n_out, 1);
    CHECK(n_out == 1 && out[0].id == 0x701 && out[0].len == 1 && out[0].data[0] == 0x00);
    CHECK_EQ(node_nmt_state(&n), PROTO_STATE_PRE_OPERATIONAL);
    node_process(&n, now_us);  /* starts the heartbeat period */
}

void boot_unlimited(void)
{
    node_config_t c;
    node_config_default(&c);
    c.accel_limit_rad_s2[0] = c.accel_limit_rad_s2[1] = 1e6;
    boot(&c);
}

void ref_init(reference_t *r)
{
    for (int j = 0; j < 2; j++) {
        CHECK_EQ(servo_init(&r->s[j], 25.0, 150.0, 1e-3), 0);
    }
    r->seated = false;
}

/* y_k for this SYNC, then step with u (quantised as on the bus). */
void ref_cycle(reference_t *r, const double u_rad[2], int32_t y_raw[2])
{
    for (int j = 0; j < 2; j++) {
        if (!r->seated) {
            servo_reset(&r->s[j], u_rad[j]);
        }
        y_raw[j] = raw_of(servo_position_rad(&r->s[j]));
        (void)servo_step(&r->s[j], u_rad[j]);
    }
    r->seated = true;
}
