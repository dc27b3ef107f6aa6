/*
 * test_proto.c - frame pack/unpack: CRC check values, position rounding and
 * saturation, round trips, length and range validation, and the golden
 * vectors of proto/vectors.txt (shared with the Python tests).
 */
#define _POSIX_C_SOURCE 200809L /* strtok_r */

#include <errno.h>
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "proto.h"

/* ---- CRC ---------------------------------------------------------------- */

/* The oracle: CRC-8 SAE J1850 bit by bit from its definition (poly 0x1D,
 * MSB first, init 0xFF, xorout 0xFF), not proto.c's table. */
static uint8_t crc8_bitwise(const uint8_t *data, size_t len)
{
    unsigned crc = 0xFFu;
    for (size_t i = 0; i < len; i++) {
        crc ^= data[i];
        for (int bit = 0; bit < 8; bit++) {
            crc = (crc & 0x80u) ? ((crc << 1) ^ 0x1Du) & 0xFFu : (crc << 1) & 0xFFu;
        }
    }
    return (uint8_t)(crc ^ 0xFFu);
}

/* Every entry of the table (one byte after any register value: the CRC of
 * two bytes covers each (register, byte) pair), and random setpoints. */
static void test_crc_table(void)
{
    bool all = true;
    for (unsigned a = 0; a < 256u; a++) {
        for (unsigned b = 0; b < 256u; b++) {
            const uint8_t two[2] = {(uint8_t)a, (uint8_t)b};
            all = all && proto_crc8_j1850(two, 2) == crc8_bitwise(two, 2);
        }
    }
    CHECK(all);
    uint32_t x = 12345u;
    for (int i = 0; i < 2000; i++) {
        uint8_t d[9];
        for (int k = 0; k < 9; k++) {
            x = x * 1664525u + 1013904223u;
            d[k] = (uint8_t)(x >> 24);
        }
        const uint16_t cob = (uint16_t)(0x200u + (x >> 8) % 128u);
        const uint8_t with_id[9] = {
            (uint8_t)(cob & 0xFFu), (uint8_t)(cob >> 8), d[0], d[1], d[2], d[3], d[4], d[5], d[6]};
        all = all && proto_setpoint_crc(cob, d) == crc8_bitwise(with_id, 9);
    }
    CHECK(all);
}

static void test_crc(void)
{
    const uint8_t check[] = "123456789";
    CHECK_EQ(proto_crc8_j1850(check, 9), 0x4B);
    /* AUTOSAR SWS CRC Library examples for CRC-8 SAE J1850 */
    static const struct {
        uint8_t data[9];
        size_t len;
        uint8_t crc;
    } examples[] = {
        {{0x00, 0x00, 0x00, 0x00}, 4, 0x59},
        {{0xF2, 0x01, 0x83}, 3, 0x37},
        {{0x0F, 0xAA, 0x00, 0x55}, 4, 0x79},
        {{0x00, 0xFF, 0x55, 0x11}, 4, 0xB8},
        {{0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF}, 9, 0xCB},
        {{0x92, 0x6B, 0x55}, 3, 0x8C},
        {{0xFF, 0xFF, 0xFF, 0xFF}, 4, 0x74},
    };
    for (size_t i = 0; i < sizeof(examples) / sizeof(examples[0]); i++) {
        CHECK_EQ(proto_crc8_j1850(examples[i].data, examples[i].len), examples[i].crc);
    }
    /* the setpoint CRC is the plain CRC over data id + bytes 0..6 */
    const uint8_t data[8] = {0x81, 0xc4, 0x03, 0x7f, 0x3b, 0xfc, 0x03, 0x00};
    uint8_t buf[9] = {0x01, 0x02};
    memcpy(&buf[2], data, 7);
    CHECK_EQ(proto_setpoint_crc(0x201, data), proto_crc8_j1850(buf, 9));
}

/* ---- positions ---------------------------------------------------------- */

static void test_positions(void)
{
    int32_t raw = 12345;
    CHECK_EQ(proto_position_encode(0.0, &raw), 0);
    CHECK_EQ(raw, 0);
    CHECK_EQ(proto_position_encode(5e-7, &raw), 0);
    CHECK_EQ(raw, 1);
    CHECK_EQ(proto_position_encode(-5e-7, &raw), 0);
    CHECK_EQ(raw, -1);
    CHECK_EQ(proto_position_encode(0.5, &raw), 0);
    CHECK_EQ(raw, 1000000);
    /* nearest quantum, ties to even like Python's round() */
    CHECK_EQ(proto_position_encode(2.4e-7, &raw), 0);
    CHECK_EQ(raw, 0);
    CHECK_EQ(proto_position_encode(2.6e-7, &raw), 0);
    CHECK_EQ(raw, 1);
    CHECK_EQ(proto_position_encode(2.5e-7, &raw), 0);  /* exactly 0.5 quantum */
    CHECK_EQ(raw, 0);
    CHECK_EQ(proto_position_encode(-2.6e-7, &raw), 0);
    CHECK_EQ(raw, -1);
    /* range ends, and saturation beyond them */
    CHECK_EQ(proto_position_encode(4.1943035, &raw), 0);
    CHECK_EQ(raw, PROTO_POSITION_RAW_MAX);
    CHECK_EQ(proto_position_encode(-4.194304, &raw), 0);
    CHECK_EQ(raw, PROTO_POSITION_RAW_MIN);
    CHECK_EQ(proto_position_encode(4.194304, &raw), PROTO_SATURATED);
    CHECK_EQ(raw, PROTO_POSITION_RAW_MAX);
    CHECK_EQ(proto_position_encode(-4.1943046, &raw), PROTO_SATURATED);
    CHECK_EQ(raw, PROTO_POSITION_RAW_MIN);
    CHECK_EQ(proto_position_encode(INFINITY, &raw), PROTO_SATURATED);
    CHECK_EQ(raw, PROTO_POSITION_RAW_MAX);
    CHECK_EQ(proto_position_encode(-INFINITY, &raw), PROTO_SATURATED);
    CHECK_EQ(raw, PROTO_POSITION_RAW_MIN);
    raw = 77;
    CHECK_EQ(proto_position_encode(NAN, &raw), -EINVAL);
    CHECK_EQ(raw, 77);
    /* decode is raw * 5e-7 */
    CHECK_NEAR(proto_position_decode(1), 5e-7, 0.0);
    CHECK_NEAR(proto_position_decode(PROTO_POSITION_RAW_MIN), -4.194304, 1e-15);
    /* encode(decode(raw)) == raw over the range */
    bool all = true;
    for (int32_t r = PROTO_POSITION_RAW_MIN; r <= PROTO_POSITION_RAW_MAX; r += 997) {
        int32_t back;
        all = all && proto_position_encode(proto_position_decode(r), &back) == 0 && back == r;
    }
    CHECK(all);
}

/* ---- round trips and validation ---------------------------------------- */

static void test_round_trips(void)
{
    uint8_t buf[8];

    const proto_nmt_t nmt = {.command = PROTO_NMT_RESET_NODE, .node_id = 2};
    proto_nmt_t nmt2;
    CHECK_EQ(proto_nmt_pack(buf, &nmt, sizeof(buf)), PROTO_NMT_LEN);
    CHECK_EQ(buf[0], 0x81);
    CHECK_EQ(buf[1], 0x02);
    CHECK_EQ(proto_nmt_unpack(&nmt2, buf, 2), 0);
    CHECK(nmt2.command == nmt.command && nmt2.node_id == nmt.node_id);
    CHECK_EQ(proto_nmt_unpack(&nmt2, buf, 1), -EINVAL);
    CHECK_EQ(proto_nmt_unpack(&nmt2, buf, 3), -EINVAL);
    CHECK_EQ(proto_nmt_pack(buf, &nmt, 1), -EINVAL);
    const proto_nmt_t bad_nmt = {.command = 1, .node_id = 128};
    CHECK_EQ(proto_nmt_pack(buf, &bad_nmt, sizeof(buf)), -EINVAL);

    proto_sync_t sync = {.counter = 240}, sync2;
    CHECK_EQ(proto_sync_pack(buf, &sync, sizeof(buf)), 1);
    CHECK_EQ(proto_sync_unpack(&sync2, buf, 1), 0);
    CHECK_EQ(sync2.counter, 240);
    CHECK_EQ(proto_sync_unpack(&sync2, buf, 0), -EINVAL);
    sync.counter = 0;
    CHECK_EQ(proto_sync_pack(buf, &sync, sizeof(buf)), -EINVAL);
    sync.counter = 241;
    CHECK_EQ(proto_sync_pack(buf, &sync, sizeof(buf)), -EINVAL);
    CHECK_EQ(proto_sync_next(1), 2);
    CHECK_EQ(proto_sync_next(239), 240);
    CHECK_EQ(proto_sync_next(240), 1);

    memset(buf, 0xAA, sizeof(buf));
    const proto_emcy_t emcy = {
        .code = 0x8130, .error_register = 0x11, .joint = 0xFF, .sync_counter = 17};
    proto_emcy_t emcy2;
    CHECK_EQ(proto_emcy_pack(buf, &emcy, sizeof(buf)), 8);
    const uint8_t emcy_bytes[8] = {0x30, 0x81, 0x11, 0xff, 0x11, 0, 0, 0};
    CHECK(memcmp(buf, emcy_bytes, 8) == 0);
    CHECK_EQ(proto_emcy_unpack(&emcy2, buf, 8), 0);
    CHECK(emcy2.code == emcy.code && emcy2.error_register == emcy.error_register &&
          emcy2.joint == emcy.joint && emcy2.sync_counter == emcy.sync_counter);
    CHECK_EQ(proto_emcy_unpack(&emcy2, buf, 7), -EINVAL);
    CHECK_EQ(proto_emcy_pack(buf, &emcy, 7), -EINVAL);

    proto_feedback_t fb = {.position_raw = {PROTO_POSITION_RAW_MIN, PROTO_POSITION_RAW_MAX},
                           .cycle = 15,
                           .status = 0xF};
    proto_feedback_t fb2;
    CHECK_EQ(proto_feedback_pack(buf, &fb, sizeof(buf)), 7);
    CHECK_EQ(buf[6], 0xFF);
    CHECK_EQ(proto_feedback_unpack(&fb2, buf, 7), 0);
    CHECK(fb2.position_raw[0] == fb.position_raw[0] && fb2.position_raw[1] == fb.position_raw[1] &&
          fb2.cycle == 15 && fb2.status == 0xF);
    CHECK_EQ(proto_feedback_unpack(&fb2, buf, 8), -EINVAL);
    fb.position_raw[0] = -1;
    fb.position_raw[1] = 1;
    fb.cycle = 3;
    fb.status = PROTO_STATUS_REJECTED;
    CHECK_EQ(proto_feedback_pack(buf, &fb, sizeof(buf)), 7);
    const uint8_t fb_bytes[7] = {0xff, 0xff, 0xff, 0x01, 0x00, 0x00, 0x23};
    CHECK(memcmp(buf, fb_bytes, 7) == 0);
    fb.cycle = 16;
    CHECK_EQ(proto_feedback_pack(buf, &fb, sizeof(buf)), -EINVAL);
    fb.cycle = 0;
    fb.status = 0x10;
    CHECK_EQ(proto_feedback_pack(buf, &fb, sizeof(buf)), -EINVAL);
    fb.status = 0;
    fb.position_raw[1] = PROTO_POSITION_RAW_MAX + 1;
    CHECK_EQ(proto_feedback_pack(buf, &fb, sizeof(buf)), -EINVAL);
    fb.position_raw[1] = 0;
    CHECK_EQ(proto_feedback_pack(buf, &fb, 6), -EINVAL);

    const proto_status_t st = {
        .nmt_state = 5, .flags = 3, .rejected = 256, .missed = 513, .last_emcy = 0x8210};
    proto_status_t st2;
    CHECK_EQ(proto_status_pack(buf, &st, sizeof(buf)), 8);
    CHECK_EQ(proto_status_unpack(&st2, buf, 8), 0);
    CHECK(st2.nmt_state == 5 && st2.flags == 3 && st2.rejected == 256 && st2.missed == 513 &&
          st2.last_emcy == 0x8210);
    CHECK_EQ(proto_status_unpack(&st2, buf, 2), -EINVAL);
    const proto_status_t bad_st = {.flags = 0x10};
    CHECK_EQ(proto_status_pack(buf, &bad_st, sizeof(buf)), -EINVAL);

    proto_setpoint_t sp = {.position_raw = {246913, -246913}, .counter = 3, .crc = 0};
    proto_setpoint_t sp2;
    CHECK_EQ(proto_setpoint_pack(buf, &sp, sizeof(buf), 0x201), 8);
    const uint8_t sp_bytes[8] = {0x81, 0xc4, 0x03, 0x7f, 0x3b, 0xfc, 0x03, 0x99};
    CHECK(memcmp(buf, sp_bytes, 8) == 0);
    CHECK(proto_setpoint_crc_ok(0x201, buf, 8));
    CHECK(!proto_setpoint_crc_ok(0x202, buf, 8));
    CHECK(!proto_setpoint_crc_ok(0x201, buf, 7));
    CHECK_EQ(proto_setpoint_unpack(&sp2, buf, 8), 0);
    CHECK(sp2.position_raw[0] == 246913 && sp2.position_raw[1] == -246913 && sp2.counter == 3 &&
          sp2.crc == 0x99);
    CHECK_EQ(proto_setpoint_unpack(&sp2, buf, 7), -EINVAL);
    /* every single-bit error in the 8 bytes is detected */
    bool all_detected = true;
    for (int bit = 0; bit < 64; bit++) {
        uint8_t flipped[8];
        memcpy(flipped, buf, 8);
        flipped[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        all_detected = all_detected && !proto_setpoint_crc_ok(0x201, flipped, 8);
    }
    CHECK(all_detected);
    sp.counter = 0;
    CHECK_EQ(proto_setpoint_pack(buf, &sp, sizeof(buf), 0x201), -EINVAL);
    sp.counter = 241;
    CHECK_EQ(proto_setpoint_pack(buf, &sp, sizeof(buf), 0x201), -EINVAL);
    sp.counter = 1;
    CHECK_EQ(proto_setpoint_pack(buf, &sp, sizeof(buf), 0x800), -EINVAL);
    sp.position_raw[0] = PROTO_POSITION_RAW_MIN - 1;
    CHECK_EQ(proto_setpoint_pack(buf, &sp, sizeof(buf), 0x201), -EINVAL);

    const proto_heartbeat_t hb = {.state = PROTO_STATE_PRE_OPERATIONAL};
    proto_heartbeat_t hb2;
    CHECK_EQ(proto_heartbeat_pack(buf, &hb, sizeof(buf)), 1);
    CHECK_EQ(buf[0], 0x7F);
    CHECK_EQ(proto_heartbeat_unpack(&hb2, buf, 1), 0);
    CHECK_EQ(hb2.state, 0x7F);
    CHECK_EQ(proto_heartbeat_unpack(&hb2, buf, 2), -EINVAL);
    CHECK_EQ(proto_heartbeat_pack(buf, &hb, 0), -EINVAL);
}

void test_proto(void)
{
    test_crc();
    test_crc_table();
    test_positions();
    test_round_trips();
}

/* ---- golden vectors ----------------------------------------------------- */

#define VEC_MAX_KEYS 8

typedef struct {
    char frame[24];
    unsigned long cob_id;
    size_t dlc;
    uint8_t data[PROTO_MAX_LEN];
    int n_keys;
    char keys[VEC_MAX_KEYS][24];
    char values[VEC_MAX_KEYS][32];
} vector_t;

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    return -1;
}

static int copy_token(char *dst, size_t size, const char *src)
{
    if (strlen(src) >= size) {
        return -1;
    }
    strcpy(dst, src);
    return 0;
}

/* "<frame> <cob-id hex> <dlc> <hex bytes> key=value ..." */
static int parse_vector(char *line, vector_t *v)
{
    memset(v, 0, sizeof(*v));
    char *save = NULL;
    const char *frame = strtok_r(line, " \t\r\n", &save);
    const char *cob = strtok_r(NULL, " \t\r\n", &save);
    const char *dlc = strtok_r(NULL, " \t\r\n", &save);
    const char *hex = strtok_r(NULL, " \t\r\n", &save);
    if (!frame || !cob || !dlc || !hex || copy_token(v->frame, sizeof(v->frame), frame) != 0) {
        return -1;
    }
    char *end = NULL;
    v->cob_id = strtoul(cob, &end, 16);
    if (*end != '\0' || v->cob_id > PROTO_COB_ID_MAX) {
        return -1;
    }
    v->dlc = (size_t)strtoul(dlc, &end, 10);
    if (*end != '\0' || v->dlc > PROTO_MAX_LEN || strlen(hex) != 2 * v->dlc) {
        return -1;
    }
    for (size_t i = 0; i < v->dlc; i++) {
        const int hi = hex_digit(hex[2 * i]);
        const int lo = hex_digit(hex[2 * i + 1]);
        if (hi < 0 || lo < 0) {
            return -1;
        }
        v->data[i] = (uint8_t)(hi * 16 + lo);
    }
    for (char *kv = strtok_r(NULL, " \t\r\n", &save); kv; kv = strtok_r(NULL, " \t\r\n", &save)) {
        char *eq = strchr(kv, '=');
        if (eq == NULL || v->n_keys >= VEC_MAX_KEYS) {
            return -1;
        }
        *eq = '\0';
        if (copy_token(v->keys[v->n_keys], sizeof(v->keys[0]), kv) != 0 ||
            copy_token(v->values[v->n_keys], sizeof(v->values[0]), eq + 1) != 0) {
            return -1;
        }
        v->n_keys++;
    }
    return 0;
}

static const char *vec_get(const vector_t *v, const char *key)
{
    for (int i = 0; i < v->n_keys; i++) {
        if (strcmp(v->keys[i], key) == 0) {
            return v->values[i];
        }
    }
    return NULL;
}

/* An integer key; sets *ok false if absent or malformed. */
static long vec_int(const vector_t *v, const char *key, bool *ok)
{
    const char *s = vec_get(v, key);
    if (s == NULL) {
        *ok = false;
        return 0;
    }
    char *end = NULL;
    const long value = strtol(s, &end, 10);
    if (*end != '\0' || end == s) {
        *ok = false;
    }
    return value;
}

/* A *_rad key as raw quanta: round(value / 5e-7), as the file says, and the
 * firmware's encoder must agree without saturating. */
static int32_t vec_raw(const vector_t *v, const char *key, bool *ok)
{
    const char *s = vec_get(v, key);
    if (s == NULL) {
        *ok = false;
        return 0;
    }
    char *end = NULL;
    const double rad = strtod(s, &end);
    if (*end != '\0' || end == s) {
        *ok = false;
        return 0;
    }
    const double expected = nearbyint(rad / 5e-7);
    int32_t raw = 0;
    if (proto_position_encode(rad, &raw) != 0 || (double)raw != expected ||
        fabs(proto_position_decode(raw) - rad) > 1e-12) {
        *ok = false;
    }
    return raw;
}

enum { V_NMT, V_SYNC, V_EMCY, V_FEEDBACK, V_STATUS, V_SETPOINT, V_HEARTBEAT, V_HOST_HB, V_COUNT };
static const char *const vector_names[V_COUNT] = {
    "nmt", "sync", "emcy", "feedback", "status", "setpoint", "heartbeat", "host_heartbeat",
};

/* Check one vector both ways. Returns the kind, or -1 if unknown. */
static int check_vector(const vector_t *v, unsigned long line_no)
{
    uint8_t packed[PROTO_MAX_LEN];
    int len = -EINVAL;
    bool ok = true;          /* keys present and well formed */
    bool fields = false;     /* unpacked fields equal the keys */
    unsigned long want_cob = 0;
    int kind = -1;
    for (int k = 0; k < V_COUNT; k++) {
        if (strcmp(v->frame, vector_names[k]) == 0) {
            kind = k;
        }
    }
    const long node = vec_get(v, "node") ? vec_int(v, "node", &ok) : 0;

    switch (kind) {
    case V_NMT: {
        const proto_nmt_t ref = {.command = (uint8_t)vec_int(v, "command", &ok),
                                 .node_id = (uint8_t)node};
        proto_nmt_t got;
        fields = proto_nmt_unpack(&got, v->data, v->dlc) == 0 && got.command == ref.command &&
                 got.node_id == ref.node_id;
        len = proto_nmt_pack(packed, &ref, sizeof(packed));
        want_cob = PROTO_COB_NMT;
        break;
    }
    case V_SYNC: {
        const proto_sync_t ref = {.counter = (uint8_t)vec_int(v, "counter", &ok)};
        proto_sync_t got;
        fields = proto_sync_unpack(&got, v->data, v->dlc) == 0 && got.counter == ref.counter;
        len = proto_sync_pack(packed, &ref, sizeof(packed));
        want_cob = PROTO_COB_SYNC;
        break;
    }
    case V_EMCY: {
        const proto_emcy_t ref = {.code = (uint16_t)vec_int(v, "code", &ok),
                                  .error_register = (uint8_t)vec_int(v, "register", &ok),
                                  .joint = (uint8_t)vec_int(v, "joint", &ok),
                                  .sync_counter = (uint8_t)vec_int(v, "sync_counter", &ok)};
        proto_emcy_t got;
        fields = proto_emcy_unpack(&got, v->data, v->dlc) == 0 && got.code == ref.code &&
                 got.error_register == ref.error_register && got.joint == ref.joint &&
                 got.sync_counter == ref.sync_counter;
        len = proto_emcy_pack(packed, &ref, sizeof(packed));
        want_cob = PROTO_COB_EMCY_BASE + (unsigned long)node;
        break;
    }
    case V_FEEDBACK: {
        const proto_feedback_t ref = {
            .position_raw = {vec_raw(v, "joint1_rad", &ok), vec_raw(v, "joint2_rad", &ok)},
            .cycle = (uint8_t)vec_int(v, "cycle", &ok),
            .status = (uint8_t)vec_int(v, "status", &ok)};
        proto_feedback_t got;
        fields = proto_feedback_unpack(&got, v->data, v->dlc) == 0 &&
                 got.position_raw[0] == ref.position_raw[0] &&
                 got.position_raw[1] == ref.position_raw[1] && got.cycle == ref.cycle &&
                 got.status == ref.status;
        len = proto_feedback_pack(packed, &ref, sizeof(packed));
        want_cob = PROTO_COB_TPDO1_BASE + (unsigned long)node;
        break;
    }
    case V_STATUS: {
        const proto_status_t ref = {.nmt_state = (uint8_t)vec_int(v, "nmt_state", &ok),
                                    .flags = (uint8_t)vec_int(v, "flags", &ok),
                                    .rejected = (uint16_t)vec_int(v, "rejected", &ok),
                                    .missed = (uint16_t)vec_int(v, "missed", &ok),
                                    .last_emcy = (uint16_t)vec_int(v, "last_emcy", &ok)};
        proto_status_t got;
        fields = proto_status_unpack(&got, v->data, v->dlc) == 0 &&
                 got.nmt_state == ref.nmt_state && got.flags == ref.flags &&
                 got.rejected == ref.rejected && got.missed == ref.missed &&
                 got.last_emcy == ref.last_emcy;
        len = proto_status_pack(packed, &ref, sizeof(packed));
        want_cob = PROTO_COB_TPDO2_BASE + (unsigned long)node;
        break;
    }
    case V_SETPOINT: {
        const proto_setpoint_t ref = {
            .position_raw = {vec_raw(v, "joint1_rad", &ok), vec_raw(v, "joint2_rad", &ok)},
            .counter = (uint8_t)vec_int(v, "counter", &ok)};
        proto_setpoint_t got;
        const uint16_t cob = (uint16_t)v->cob_id;
        fields = proto_setpoint_unpack(&got, v->data, v->dlc) == 0 &&
                 got.position_raw[0] == ref.position_raw[0] &&
                 got.position_raw[1] == ref.position_raw[1] && got.counter == ref.counter &&
                 proto_setpoint_crc_ok(cob, v->data, v->dlc) &&
                 /* the other robot's COB-ID fails the CRC */
                 !proto_setpoint_crc_ok((uint16_t)(cob ^ 0x3u), v->data, v->dlc);
        len = proto_setpoint_pack(packed, &ref, sizeof(packed), cob);
        want_cob = PROTO_COB_RPDO1_BASE + (unsigned long)node;
        break;
    }
    case V_HEARTBEAT:
    case V_HOST_HB: {
        const proto_heartbeat_t ref = {.state = (uint8_t)vec_int(v, "state", &ok)};
        proto_heartbeat_t got;
        fields = proto_heartbeat_unpack(&got, v->data, v->dlc) == 0 && got.state == ref.state;
        len = proto_heartbeat_pack(packed, &ref, sizeof(packed));
        want_cob = kind == V_HOST_HB ? PROTO_COB_HOST_HEARTBEAT
                                     : PROTO_COB_HEARTBEAT_BASE + (unsigned long)node;
        break;
    }
    default:
        CHECK_MSG(false, "vectors line %lu: unknown frame '%s'", line_no, v->frame);
        return -1;
    }

    CHECK_MSG(ok, "vectors line %lu (%s): missing or malformed key", line_no, v->frame);
    CHECK_MSG(fields, "vectors line %lu (%s): unpacked fields differ from the keys", line_no,
              v->frame);
    CHECK_MSG(len == (int)v->dlc && memcmp(packed, v->data, v->dlc) == 0,
              "vectors line %lu (%s): packing the keys gives other bytes", line_no, v->frame);
    CHECK_MSG(v->cob_id == want_cob, "vectors line %lu (%s): COB-ID 0x%03lx, expected 0x%03lx",
              line_no, v->frame, v->cob_id, want_cob);
    return kind;
}

void test_vectors(const char *path)
{
    FILE *f = fopen(path, "r");
    CHECK_MSG(f != NULL, "cannot open the golden vectors %s", path);
    if (f == NULL) {
        return;
    }
    unsigned seen[V_COUNT] = {0};
    char line[512];
    unsigned long line_no = 0;
    while (fgets(line, sizeof(line), f) != NULL) {
        line_no++;
        if (line[0] == '#' || line[strspn(line, " \t\r\n")] == '\0') {
            continue;
        }
        vector_t v;
        if (parse_vector(line, &v) != 0) {
            CHECK_MSG(false, "%s line %lu: malformed", path, line_no);
            continue;
        }
        const int kind = check_vector(&v, line_no);
        if (kind >= 0) {
            seen[kind]++;
        }
    }
    CHECK_MSG(!ferror(f), "reading %s", path);
    (void)fclose(f);
    for (int k = 0; k < V_COUNT; k++) {
        CHECK_MSG(seen[k] > 0, "%s: no '%s' vector", path, vector_names[k]);
    }
}
