/*
 * proto.h - pack/unpack of every cocontour CAN frame (proto/README.md,
 * proto/cocontour.dbc; golden vectors in proto/vectors.txt).
 *
 * Classical CAN, 11-bit ids, CANopen predefined connection set, every field
 * little-endian. Structs hold raw signal values (cantools style); positions
 * are converted with proto_position_encode()/proto_position_decode().
 *
 * Conventions (cantools):
 *   int proto_X_pack(uint8_t *dst, const proto_X_t *src, size_t size)
 *       writes the frame's data bytes, returns the number written (the DLC)
 *       or -EINVAL if size is too small or a field is out of its range.
 *   int proto_X_unpack(proto_X_t *dst, const uint8_t *src, size_t len)
 *       returns 0, or -EINVAL if len is not the frame's DLC (dst untouched).
 *
 * Byte layouts (byte 0 first; values in hex):
 *
 *   NMT       0x000       2  [cmd] [node]                    01 01 = start node 1
 *   SYNC      0x080       1  [counter 1..240]                 11    = counter 17
 *   EMCY      0x080+n     8  [code lo][code hi][reg][joint][sync][00][00][00]
 *                            30 81 11 ff 11 00 00 00 = 0x8130, reg 0x11, node, SYNC 17
 *   TPDO1     0x180+n     7  [j1 int24 LE][j2 int24 LE][cycle | status << 4]
 *                            40 42 0f 40 39 d2 44 = 0.5 rad, -1.5 rad, cycle 4, LIMIT
 *   RPDO1     0x200+n     8  [j1 int24][j2 int24][counter][crc]
 *                            00 00 00 00 00 00 01 ba on 0x201 = 0, 0, counter 1
 *   TPDO2     0x280+n     8  [nmt state][flags][rejected u16][missed u16][last emcy u16]
 *                            05 01 00 00 03 00 00 00 = operational, MISSED, 0, 3, 0
 *   heartbeat 0x700+n     1  [state]   (host: 0x77F, 05)
 *
 * Setpoint CRC: CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF, check
 * 0x4B over "123456789") over COB-ID low byte, COB-ID high byte, bytes 0..6.
 */
#ifndef COCONTOUR_PROTO_H
#define COCONTOUR_PROTO_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "compiler.h"

/* ---- identifiers ------------------------------------------------------- */

#define PROTO_NODE_ID_MIN 1u
#define PROTO_NODE_ID_MAX 127u       /* CANopen range */
#define PROTO_HOST_NODE_ID 127u      /* the host's heartbeat node id */
#define PROTO_NMT_ALL_NODES 0u

#define PROTO_COB_NMT 0x000u
#define PROTO_COB_SYNC 0x080u
#define PROTO_COB_EMCY_BASE 0x080u
#define PROTO_COB_TPDO1_BASE 0x180u    /* feedback */
#define PROTO_COB_RPDO1_BASE 0x200u    /* setpoint */
#define PROTO_COB_TPDO2_BASE 0x280u    /* status */
#define PROTO_COB_RPDO2_BASE 0x300u    /* CiA 402 controlwords of both axes */
#define PROTO_COB_SDO_TX_BASE 0x580u   /* SDO server response */
#define PROTO_COB_SDO_RX_BASE 0x600u   /* SDO server request */
#define PROTO_COB_HEARTBEAT_BASE 0x700u
#define PROTO_COB_HOST_HEARTBEAT (PROTO_COB_HEARTBEAT_BASE + PROTO_HOST_NODE_ID)
#define PROTO_COB_ID_MAX 0x7FFu        /* 11-bit identifiers */

/* ---- data lengths (DLC) ------------------------------------------------ */

#define PROTO_NMT_LEN 2
#define PROTO_SYNC_LEN 1
#define PROTO_EMCY_LEN 8
#define PROTO_FEEDBACK_LEN 7
#define PROTO_STATUS_LEN 8
#define PROTO_SETPOINT_LEN 8
#define PROTO_HEARTBEAT_LEN 1
#define PROTO_CONTROLWORDS_LEN 4       /* RPDO2: controlword axis 1, axis 2 (u16 each) */
#define PROTO_SDO_LEN 8
#define PROTO_MAX_LEN 8                /* classical CAN */

/* ---- values ------------------------------------------------------------ */

enum proto_nmt_command {
    PROTO_NMT_START = 0x01,
    PROTO_NMT_STOP = 0x02,
    PROTO_NMT_ENTER_PRE_OPERATIONAL = 0x80,
    PROTO_NMT_RESET_NODE = 0x81,
    PROTO_NMT_RESET_COMMUNICATION = 0x82,
};

enum proto_nmt_state {
    PROTO_STATE_BOOT_UP = 0x00,
    PROTO_STATE_STOPPED = 0x04,
    PROTO_STATE_OPERATIONAL = 0x05,
    PROTO_STATE_PRE_OPERATIONAL = 0x7F,
};

/* Status bits as a 0..15 nibble: TPDO1 byte 6 bits 4..7, TPDO2 flags bits 0..3. */
#define PROTO_STATUS_MISSED 0x1u
#define PROTO_STATUS_REJECTED 0x2u
#define PROTO_STATUS_LIMIT 0x4u
#define PROTO_STATUS_FAULT 0x8u
#define PROTO_STATUS_MASK 0xFu

/* EMCY error codes (CiA 301) and error register bits (object 0x1001). */
#define PROTO_EMCY_ERROR_RESET 0x0000u
#define PROTO_EMCY_CAN_OVERRUN 0x8110u
#define PROTO_EMCY_HEARTBEAT 0x8130u
#define PROTO_EMCY_PDO_LENGTH 0x8210u
#define PROTO_EMCY_RPDO_TIMEOUT 0x8250u
/* Device-specific range 0xFF00..0xFFFF of CiA 301 (0x8611 "following
 * error" of CiA 402 stays free for the following-error check). */
#define PROTO_EMCY_FOLLOWING_ERROR 0x8611u  /* CiA 402, --cia402 only */
#define PROTO_EMCY_SETPOINT_ACCEL 0xFF01u  /* setpoint acceleration beyond limit */
#define PROTO_EMCY_SETPOINT_VEL 0xFF02u    /* setpoint velocity beyond limit */
#define PROTO_ERREG_GENERIC 0x01u
#define PROTO_ERREG_COMMUNICATION 0x10u
#define PROTO_ERREG_DEVICE_PROFILE 0x20u
#define PROTO_ERREG_MANUFACTURER 0x80u
#define PROTO_EMCY_JOINT_NODE 0xFFu    /* EMCY joint field: the node as a whole */

/* SYNC counter (CiA 301 counter, overflow value 240). 0 = "no SYNC yet" in EMCY. */
#define PROTO_SYNC_COUNTER_MIN 1u
#define PROTO_SYNC_COUNTER_MAX 240u
#define PROTO_CYCLE_MODULUS 16u        /* TPDO1 cycle = SYNC counter mod 16 */
#define PROTO_STATUS_PERIOD_SYNCS 100u /* TPDO2 after every 100th SYNC (transmission type 100) */

/* Positions: signed 24-bit, 5e-7 rad per quantum. */
#define PROTO_POSITION_RAD_PER_LSB 5e-7
#define PROTO_POSITION_RAW_MIN (-8388608L)
#define PROTO_POSITION_RAW_MAX 8388607L
#define PROTO_JOINTS 2

/* proto_position_encode() result when the value had to be clamped. */
#define PROTO_SATURATED 1

/* ---- frames (raw signal values) ---------------------------------------- */

typedef struct {
    uint8_t command;   /* enum proto_nmt_command */
    uint8_t node_id;   /* 0 = all nodes */
} proto_nmt_t;

typedef struct {
    uint8_t counter;   /* 1..240 */
} proto_sync_t;

typedef struct {
    uint16_t code;
    uint8_t error_register;
    uint8_t joint;         /* 0, 1, or PROTO_EMCY_JOINT_NODE */
    uint8_t sync_counter;  /* 0..240; bytes 5..7 are reserved, sent as 0 */
} proto_emcy_t;

typedef struct {
    int32_t position_raw[PROTO_JOINTS]; /* actual positions, int24 */
    uint8_t cycle;                      /* 0..15 */
    uint8_t status;                     /* PROTO_STATUS_* bits, 0..15 */
} proto_feedback_t;

typedef struct {
    uint8_t nmt_state;
    uint8_t flags;         /* PROTO_STATUS_* bits, upper nibble 0 */
    uint16_t rejected;
    uint16_t missed;
    uint16_t last_emcy;
} proto_status_t;

typedef struct {
    int32_t position_raw[PROTO_JOINTS]; /* target positions, int24 */
    uint8_t counter;                    /* SYNC counter it is for, 1..240 */
    uint8_t crc;                        /* filled by unpack; pack computes it */
} proto_setpoint_t;

typedef struct {
    uint8_t state;         /* enum proto_nmt_state */
} proto_heartbeat_t;

/* ---- functions ---------------------------------------------------------- */

/*
 * rad -> raw, rounding to the nearest quantum (ties to even, as Python's
 * round() in cantools) and clamping to the int24 range. Returns 0, or
 * PROTO_SATURATED if clamped (raw is then the range end), or -EINVAL for NaN
 * (raw untouched).
 */
COCO_NODISCARD int proto_position_encode(double position_rad, int32_t *raw);
/* raw -> rad (raw * 5e-7, as cantools decodes). */
double proto_position_decode(int32_t raw);

/* CRC-8 SAE J1850 of a buffer (init 0xFF, xorout 0xFF). */
uint8_t proto_crc8_j1850(const uint8_t *data, size_t len);
/* Setpoint CRC over the data id (COB-ID lo, hi) and bytes 0..6 of data. */
uint8_t proto_setpoint_crc(uint16_t cob_id, const uint8_t *data);
/* True if byte 7 of an 8-byte setpoint matches its CRC for cob_id. */
bool proto_setpoint_crc_ok(uint16_t cob_id, const uint8_t *data, size_t len);

/* Next SYNC counter after c (240 wraps to 1). */
static inline uint8_t proto_sync_next(uint8_t c)
{
    return (uint8_t)(c >= PROTO_SYNC_COUNTER_MAX ? PROTO_SYNC_COUNTER_MIN : c + 1u);
}

COCO_NODISCARD int proto_nmt_pack(uint8_t *dst, const proto_nmt_t *src, size_t size);
COCO_NODISCARD int proto_nmt_unpack(proto_nmt_t *dst, const uint8_t *src, size_t len);
COCO_NODISCARD int proto_sync_pack(uint8_t *dst, const proto_sync_t *src, size_t size);
COCO_NODISCARD int proto_sync_unpack(proto_sync_t *dst, const uint8_t *src, size_t len);
COCO_NODISCARD int proto_emcy_pack(uint8_t *dst, const proto_emcy_t *src, size_t size);
COCO_NODISCARD int proto_emcy_unpack(proto_emcy_t *dst, const uint8_t *src, size_t len);
COCO_NODISCARD int proto_feedback_pack(uint8_t *dst, const proto_feedback_t *src, size_t size);
COCO_NODISCARD int proto_feedback_unpack(proto_feedback_t *dst, const uint8_t *src, size_t len);
COCO_NODISCARD int proto_status_pack(uint8_t *dst, const proto_status_t *src, size_t size);
COCO_NODISCARD int proto_status_unpack(proto_status_t *dst, const uint8_t *src, size_t len);
/* Packs and computes the CRC for cob_id (src->crc is ignored). */
COCO_NODISCARD int proto_setpoint_pack(uint8_t *dst, const proto_setpoint_t *src, size_t size,
                                       uint16_t cob_id);
/* Unpacks only; check the CRC with proto_setpoint_crc_ok(). */
COCO_NODISCARD int proto_setpoint_unpack(proto_setpoint_t *dst, const uint8_t *src, size_t len);
COCO_NODISCARD int proto_heartbeat_pack(uint8_t *dst, const proto_heartbeat_t *src, size_t size);
COCO_NODISCARD int proto_heartbeat_unpack(proto_heartbeat_t *dst, const uint8_t *src, size_t len);

#endif /* COCONTOUR_PROTO_H */
