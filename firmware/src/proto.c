/*
 * proto.c - cocontour CAN frame pack/unpack; see proto.h for the layouts.
 */
#include "proto.h"

#include <errno.h>
#include <limits.h>
#include <math.h>

/* ---- size assumptions --------------------------------------------------- */

_Static_assert(CHAR_BIT == 8, "frames are packed byte by byte");
_Static_assert(PROTO_EMCY_LEN <= PROTO_MAX_LEN && PROTO_FEEDBACK_LEN <= PROTO_MAX_LEN &&
                   PROTO_STATUS_LEN <= PROTO_MAX_LEN && PROTO_SETPOINT_LEN <= PROTO_MAX_LEN,
               "every frame fits a classical CAN frame");
_Static_assert(PROTO_FEEDBACK_LEN == 2 * 3 + 1, "feedback: two int24 and one byte");
_Static_assert(PROTO_SETPOINT_LEN == 2 * 3 + 2, "setpoint: two int24, counter, CRC");
_Static_assert(PROTO_POSITION_RAW_MIN == -(1L << 23) && PROTO_POSITION_RAW_MAX == (1L << 23) - 1,
               "positions are signed 24-bit");
_Static_assert(PROTO_POSITION_RAW_MIN >= INT32_MIN && PROTO_POSITION_RAW_MAX <= INT32_MAX,
               "int24 fits int32_t");
_Static_assert(PROTO_SYNC_COUNTER_MAX % PROTO_CYCLE_MODULUS == 0,
               "cycle = counter mod 16 stays continuous across the counter wrap");
_Static_assert(PROTO_SYNC_COUNTER_MAX <= UINT8_MAX, "SYNC counter is one byte");
_Static_assert(PROTO_COB_HOST_HEARTBEAT == 0x77Fu, "host heartbeat COB-ID");

/* ---- little-endian helpers --------------------------------------------- */

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

static bool int24_in_range(int32_t v)
{
    return v >= PROTO_POSITION_RAW_MIN && v <= PROTO_POSITION_RAW_MAX;
}

/* Two's complement, 3 bytes, low byte first. v must be in the int24 range. */
static void put_int24(uint8_t *p, int32_t v)
{
    const uint32_t u = (uint32_t)v;
    p[0] = (uint8_t)(u & 0xFFu);
    p[1] = (uint8_t)((u >> 8) & 0xFFu);
    p[2] = (uint8_t)((u >> 16) & 0xFFu);
}

static int32_t get_int24(const uint8_t *p)
{
    const uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16);
    if (u & 0x800000u) {
        return (int32_t)u - (int32_t)0x1000000;
    }
    return (int32_t)u;
}

/* ---- positions ---------------------------------------------------------- */

int proto_position_encode(double position_rad, int32_t *raw)
{
    if (isnan(position_rad)) {
        return -EINVAL;
    }
    /* Same arithmetic as cantools: round((value - offset) / scale), where
     * round() ties to even, as nearbyint() does in the default rounding mode. */
    const double q = nearbyint(position_rad / PROTO_POSITION_RAD_PER_LSB);
    if (q > (double)PROTO_POSITION_RAW_MAX) {
        *raw = (int32_t)PROTO_POSITION_RAW_MAX;
        return PROTO_SATURATED;
    }
    if (q < (double)PROTO_POSITION_RAW_MIN) {
        *raw = (int32_t)PROTO_POSITION_RAW_MIN;
        return PROTO_SATURATED;
    }
    *raw = (int32_t)q;
    return 0;
}

double proto_position_decode(int32_t raw)
{
    return (double)raw * PROTO_POSITION_RAD_PER_LSB;
}

/* ---- CRC-8 SAE J1850 ------------------------------------------------------ */

#define CRC8_J1850_POLY 0x1Du
#define CRC8_J1850_INIT 0xFFu
#define CRC8_J1850_XOROUT 0xFFu

/* Bitwise, MSB first, no reflection. Nine bytes per setpoint: no table needed. */
static uint8_t crc8_update(uint8_t crc, uint8_t byte)
{
    crc ^= byte;
    for (int bit = 0; bit < 8; bit++) {
        crc = (uint8_t)((crc & 0x80u) ? ((unsigned)(crc << 1) ^ CRC8_J1850_POLY) : (unsigned)(crc << 1));
    }
    return crc;
}

uint8_t proto_crc8_j1850(const uint8_t *data, size_t len)
{
    uint8_t crc = CRC8_J1850_INIT;
    for (size_t i = 0; i < len; i++) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ CRC8_J1850_XOROUT);
}

uint8_t proto_setpoint_crc(uint16_t cob_id, const uint8_t *data)
{
    uint8_t crc = CRC8_J1850_INIT;
    crc = crc8_update(crc, (uint8_t)(cob_id & 0xFFu));
    crc = crc8_update(crc, (uint8_t)(cob_id >> 8));
    for (size_t i = 0; i < PROTO_SETPOINT_LEN - 1; i++) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ CRC8_J1850_XOROUT);
}

bool proto_setpoint_crc_ok(uint16_t cob_id, const uint8_t *data, size_t len)
{
    return len == PROTO_SETPOINT_LEN && proto_setpoint_crc(cob_id, data) == data[7];
}

/* ---- NMT ---------------------------------------------------------------- */

int proto_nmt_pack(uint8_t *dst, const proto_nmt_t *src, size_t size)
{
    if (size < PROTO_NMT_LEN || src->node_id > PROTO_NODE_ID_MAX) {
        return -EINVAL;
    }
    dst[0] = src->command;
    dst[1] = src->node_id;
    return PROTO_NMT_LEN;
}

int proto_nmt_unpack(proto_nmt_t *dst, const uint8_t *src, size_t len)
{
    if (len != PROTO_NMT_LEN) {
        return -EINVAL;
    }
    dst->command = src[0];
    dst->node_id = src[1];
    return 0;
}

/* ---- SYNC --------------------------------------------------------------- */

int proto_sync_pack(uint8_t *dst, const proto_sync_t *src, size_t size)
{
    if (size < PROTO_SYNC_LEN || src->counter < PROTO_SYNC_COUNTER_MIN ||
        src->counter > PROTO_SYNC_COUNTER_MAX) {
        return -EINVAL;
    }
    dst[0] = src->counter;
    return PROTO_SYNC_LEN;
}

int proto_sync_unpack(proto_sync_t *dst, const uint8_t *src, size_t len)
{
    if (len != PROTO_SYNC_LEN) {
        return -EINVAL;
    }
    dst->counter = src[0];
    return 0;
}

/* ---- EMCY --------------------------------------------------------------- */

int proto_emcy_pack(uint8_t *dst, const proto_emcy_t *src, size_t size)
{
    if (size < PROTO_EMCY_LEN || src->sync_counter > PROTO_SYNC_COUNTER_MAX) {
        return -EINVAL;
    }
    put_u16(&dst[0], src->code);
    dst[2] = src->error_register;
    dst[3] = src->joint;
    dst[4] = src->sync_counter;
    dst[5] = 0;
    dst[6] = 0;
    dst[7] = 0;
    return PROTO_EMCY_LEN;
}

int proto_emcy_unpack(proto_emcy_t *dst, const uint8_t *src, size_t len)
{
    if (len != PROTO_EMCY_LEN) {
        return -EINVAL;
    }
    dst->code = get_u16(&src[0]);
    dst->error_register = src[2];
    dst->joint = src[3];
    dst->sync_counter = src[4];
    return 0;
}

/* ---- TPDO1 feedback ----------------------------------------------------- */

int proto_feedback_pack(uint8_t *dst, const proto_feedback_t *src, size_t size)
{
    if (size < PROTO_FEEDBACK_LEN || !int24_in_range(src->position_raw[0]) ||
        !int24_in_range(src->position_raw[1]) || src->cycle >= PROTO_CYCLE_MODULUS ||
        src->status > PROTO_STATUS_MASK) {
        return -EINVAL;
    }
    put_int24(&dst[0], src->position_raw[0]);
    put_int24(&dst[3], src->position_raw[1]);
    dst[6] = (uint8_t)(src->cycle | (src->status << 4));
    return PROTO_FEEDBACK_LEN;
}

int proto_feedback_unpack(proto_feedback_t *dst, const uint8_t *src, size_t len)
{
    if (len != PROTO_FEEDBACK_LEN) {
        return -EINVAL;
    }
    dst->position_raw[0] = get_int24(&src[0]);
    dst->position_raw[1] = get_int24(&src[3]);
    dst->cycle = (uint8_t)(src[6] & 0x0Fu);
    dst->status = (uint8_t)(src[6] >> 4);
    return 0;
}

/* ---- TPDO2 status ------------------------------------------------------- */

int proto_status_pack(uint8_t *dst, const proto_status_t *src, size_t size)
{
    if (size < PROTO_STATUS_LEN || src->flags > PROTO_STATUS_MASK) {
        return -EINVAL;
    }
    dst[0] = src->nmt_state;
    dst[1] = src->flags;
    put_u16(&dst[2], src->rejected);
    put_u16(&dst[4], src->missed);
    put_u16(&dst[6], src->last_emcy);
    return PROTO_STATUS_LEN;
}

int proto_status_unpack(proto_status_t *dst, const uint8_t *src, size_t len)
{
    if (len != PROTO_STATUS_LEN) {
        return -EINVAL;
    }
    dst->nmt_state = src[0];
    dst->flags = src[1];
    dst->rejected = get_u16(&src[2]);
    dst->missed = get_u16(&src[4]);
    dst->last_emcy = get_u16(&src[6]);
    return 0;
}

/* ---- RPDO1 setpoint ----------------------------------------------------- */

int proto_setpoint_pack(uint8_t *dst, const proto_setpoint_t *src, size_t size, uint16_t cob_id)
{
    if (size < PROTO_SETPOINT_LEN || !int24_in_range(src->position_raw[0]) ||
        !int24_in_range(src->position_raw[1]) || src->counter < PROTO_SYNC_COUNTER_MIN ||
        src->counter > PROTO_SYNC_COUNTER_MAX || cob_id > PROTO_COB_ID_MAX) {
        return -EINVAL;
    }
    put_int24(&dst[0], src->position_raw[0]);
    put_int24(&dst[3], src->position_raw[1]);
    dst[6] = src->counter;
    dst[7] = proto_setpoint_crc(cob_id, dst);
    return PROTO_SETPOINT_LEN;
}

int proto_setpoint_unpack(proto_setpoint_t *dst, const uint8_t *src, size_t len)
{
    if (len != PROTO_SETPOINT_LEN) {
        return -EINVAL;
    }
    dst->position_raw[0] = get_int24(&src[0]);
    dst->position_raw[1] = get_int24(&src[3]);
    dst->counter = src[6];
    dst->crc = src[7];
    return 0;
}

/* ---- heartbeat ---------------------------------------------------------- */

int proto_heartbeat_pack(uint8_t *dst, const proto_heartbeat_t *src, size_t size)
{
    if (size < PROTO_HEARTBEAT_LEN) {
        return -EINVAL;
    }
    dst[0] = src->state;
    return PROTO_HEARTBEAT_LEN;
}

int proto_heartbeat_unpack(proto_heartbeat_t *dst, const uint8_t *src, size_t len)
{
    if (len != PROTO_HEARTBEAT_LEN) {
        return -EINVAL;
    }
    dst->state = src[0];
    return 0;
}
