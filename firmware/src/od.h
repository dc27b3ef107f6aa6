/*
 * od.h - the node's CANopen object dictionary and its expedited SDO server
 * (CiA 301), with segmented upload for the one object longer than 4 bytes
 * (0x1008 device name). Pure: od_sdo_request() takes the 8 request bytes
 * and fills the 8 response bytes; node.c sends them on 0x580 + node id.
 * proto/cocontour.eds describes the same dictionary (the firmware test
 * reads every object of the EDS through this server).
 *
 * The dictionary knows nothing of node_t (CANopenNode's OD extension
 * pattern): it holds the object table, the constants and the SDO transfer
 * state, and reads and writes every live value through the od_app_t its
 * caller hands in, by od_var_t. The dependency runs one way: node.c ->
 * od.c, and od.c calls back only through od_app_t (node_od.c implements
 * it on the node).
 *
 * Two CiA 402 axes per node, by the multi-axis convention: joint 1 is
 * axis 1 at 0x6000.., joint 2 axis 2 at 0x6800.. (+0x800). This keeps the
 * bus design of proto/README.md (one node per robot, one RPDO1 setpoint and
 * one TPDO1 feedback for both joints per SYNC).
 *
 * Units: every position (0x6064, 0x607A, 0x60F4, 0x6065, 0x2000, 0x2010)
 * is in increments of 5e-7 rad, the int24 quantum of the PDOs, as INTEGER32
 * in the 402 objects; velocity 0x606C in increments per second.
 *
 * Object table (index, sub: type, access, value):
 *   0x1000      U32  const  0x00020192 device type: CiA 402, servo drive
 *   0x1001      U8   ro     error register
 *   0x1005      U32  const  0x00000080 COB-ID SYNC (consumer)
 *   0x1006      U32  const  communication cycle period, us (= --ts-us)
 *   0x1008      VISIBLE_STRING const "cocontour-node" (segmented upload)
 *   0x1014      U32  const  0x80 + node id, COB-ID EMCY
 *   0x1016 1    U32  const  heartbeat consumer: node 127, --host-timeout-ms
 *   0x1017      U16  rw     heartbeat producer time, ms (0 = off, else >= 10)
 *   0x1018 1-4  U32  const  identity: vendor 0, product 0x00C0C001, revision 0x00010000, serial 0
 *   0x1400/1401 RPDO1/2 communication, 0x1600/1601 mapping (const)
 *   0x1800/1801 TPDO1/2 communication, 0x1A00/1A01 mapping (const)
 *   0x2000 1-2  INTEGER24 ro   joint actual positions of the last TPDO1
 *   0x2001      U8   ro     TPDO1 byte 6: cycle (low nibble) | status << 4
 *   0x2010 1-2  INTEGER24 rww  joint target positions of the last accepted RPDO1
 *   0x2011      U8   rww    its counter, 0x2012 U8 rww its CRC (RPDO only:
 *                           an SDO write is refused with 0x08000020, since
 *                           setpoints must pass the RPDO1 protection)
 *   0x2020 1-5  TPDO2 content: NMT state U8, flags U8, rejected U16,
 *                           missed U16, last EMCY U16 (ro)
 *   0x6040 controlword U16 rw, 0x6041 statusword U16 ro, 0x6060 modes of
 *   operation I8 rw (only 8, csp), 0x6061 display I8 ro, 0x6064 position
 *   actual I32 ro, 0x6065 following error window U32 rw (<= 0xFFFFFF or
 *   0xFFFFFFFF = off), 0x6066 following error time out U16 rw (ms),
 *   0x606C velocity actual I32 ro, 0x607A target position I32 ro (the
 *   setpoint applied last; setpoints arrive by RPDO1), 0x60C2 1 U8 / 2 I8
 *   interpolation time period (value, 10^index s = Ts), 0x60F4 following
 *   error actual I32 ro, 0x6502 supported drive modes U32 const 0x80;
 *   and the same at +0x800 for axis 2.
 *
 * SDO aborts: 0x05030000 toggle bit, 0x05040001 command specifier
 * (block transfers, segmented download, a segment without a transfer),
 * 0x06010002 write to a read-only or const object, 0x06010001 read of a
 * write-only object (none exists: every object is readable),
 * 0x06020000 no such object, 0x06090011 no such sub-index, 0x06070012 /
 * 0x06070013 expedited download longer / shorter than the object,
 * 0x06070010 segmented download initiate whose size is not the object's,
 * 0x06090030 value not allowed (modes of operation other than 8),
 * 0x06090031 value too high (following error window), 0x06090032 value
 * too low (heartbeat producer 1..9 ms), 0x08000020 SDO write of an
 * RPDO-only object.
 */
#ifndef COCONTOUR_OD_H
#define COCONTOUR_OD_H

#include <stdbool.h>
#include <stdint.h>

/* CiA 301 data types (EDS DataType). */
#define OD_INTEGER8 0x0002u
#define OD_INTEGER16 0x0003u
#define OD_INTEGER32 0x0004u
#define OD_UNSIGNED8 0x0005u
#define OD_UNSIGNED16 0x0006u
#define OD_UNSIGNED32 0x0007u
#define OD_VISIBLE_STRING 0x0009u
#define OD_INTEGER24 0x0010u

/* SDO abort codes. */
#define OD_ABORT_TOGGLE 0x05030000u
#define OD_ABORT_COMMAND 0x05040001u
#define OD_ABORT_WRITE_ONLY 0x06010001u
#define OD_ABORT_READ_ONLY 0x06010002u
#define OD_ABORT_NO_OBJECT 0x06020000u
#define OD_ABORT_LENGTH 0x06070010u
#define OD_ABORT_LENGTH_HIGH 0x06070012u
#define OD_ABORT_LENGTH_LOW 0x06070013u
#define OD_ABORT_NO_SUB 0x06090011u
#define OD_ABORT_VALUE 0x06090030u
#define OD_ABORT_VALUE_HIGH 0x06090031u
#define OD_ABORT_VALUE_LOW 0x06090032u
#define OD_ABORT_STORE 0x08000020u

#define OD_AXIS_OFFSET 0x800u
#define OD_DEVICE_NAME "cocontour-node"
#define OD_DEVICE_TYPE 0x00020192u
#define OD_PRODUCT_CODE 0x00C0C001u
#define OD_REVISION 0x00010000u
#define OD_HEARTBEAT_MIN_MS 10u
#define OD_FE_WINDOW_OFF 0xFFFFFFFFu
#define OD_FE_WINDOW_MAX 0x00FFFFFFu

/*
 * The application's values behind the objects. "axis" is the axis (0 or 1)
 * of a CiA 402 object, or the joint of 0x2000/0x2010, else 0. Values are
 * the object's bits, little-endian on the bus: signed ones as two's
 * complement, counts already saturated to the object's size.
 */
typedef enum {
    OD_VAR_NODE_ID = 0,         /* 1..126 (the COB-ID objects add it) */
    OD_VAR_CYCLE_US,            /* Ts: 0x1006, and 0x60C2 derived from it */
    OD_VAR_HOST_TIMEOUT_MS,     /* 0x1016:1 (its low word) */
    OD_VAR_ERROR_REGISTER,      /* 0x1001 */
    OD_VAR_HEARTBEAT_MS,        /* 0x1017, writable (od.c checks 0 or >= 10) */
    OD_VAR_FEEDBACK_POSITION,   /* 0x2000:1..2 (joint), int24 */
    OD_VAR_FEEDBACK_BYTE,       /* 0x2001; 0x2020:2 is its status nibble */
    OD_VAR_SETPOINT_POSITION,   /* 0x2010:1..2 (joint), int24 */
    OD_VAR_SETPOINT_COUNTER,    /* 0x2011 */
    OD_VAR_SETPOINT_CRC,        /* 0x2012 */
    OD_VAR_NMT_STATE,           /* 0x2020:1 */
    OD_VAR_REJECTED,            /* 0x2020:3 */
    OD_VAR_MISSED,              /* 0x2020:4 */
    OD_VAR_LAST_EMCY,           /* 0x2020:5 */
    OD_VAR_CONTROLWORD,         /* 0x6040 (axis), writable */
    OD_VAR_STATUSWORD,          /* 0x6041 */
    OD_VAR_MODE,                /* 0x6060, writable (od.c checks 8), and 0x6061 */
    OD_VAR_POSITION_ACTUAL,     /* 0x6064, increments */
    OD_VAR_FE_WINDOW,           /* 0x6065, writable (od.c checks the range) */
    OD_VAR_FE_TIMEOUT,          /* 0x6066 ms, writable */
    OD_VAR_VELOCITY_ACTUAL,     /* 0x606C, increments per second */
    OD_VAR_TARGET,              /* 0x607A, increments */
    OD_VAR_FE_ACTUAL,           /* 0x60F4, increments */
    OD_VAR_COUNT
} od_var_t;

/* The application's side (CANopenNode: the OD extension's read and write),
 * called with the ctx given to od_sdo_request(). */
typedef struct {
    uint32_t (*read)(const void *ctx, od_var_t var, int axis);
    /* Called for writable variables only, with a value od.c has checked;
     * returns 0 or an SDO abort code. Acts at once. */
    uint32_t (*write)(void *ctx, od_var_t var, int axis, uint32_t value);
} od_app_t;

/* The SDO server's state: the one segmented upload in progress. */
typedef struct {
    bool active;
    uint8_t toggle;
    uint16_t index;
    uint8_t sub;
    uint8_t offset;
} od_sdo_t;

typedef enum {
    OD_SDO_SILENT = 0,   /* no response (a client's abort: the transfer ends) */
    OD_SDO_RESPONSE,     /* resp holds the response */
    OD_SDO_ABORTED,      /* resp holds an abort */
} od_sdo_result_t;

/*
 * Answer one SDO request (the 8 data bytes of a frame on 0x600 + node id):
 * fills resp unless OD_SDO_SILENT. Writes act on the application at once,
 * through app->write.
 */
od_sdo_result_t od_sdo_request(od_sdo_t *sdo, const od_app_t *app, void *ctx, const uint8_t req[8],
                               uint8_t resp[8]);

/* Read one object as the SDO server would: returns 0 and the value's
 * little-endian bytes in buf (*len bytes, at most size), or the abort code. */
uint32_t od_read(const od_app_t *app, const void *ctx, uint16_t index, uint8_t sub, uint8_t *buf,
                 uint8_t size, uint8_t *len);

/* Reset the SDO server (a transfer in progress is dropped). */
void od_sdo_reset(od_sdo_t *sdo);

/* Positions and velocities in the dictionary's units: increments of 5e-7
 * rad, rounded; positions within the int24 range (0 for NaN), velocities
 * within int32. */
int32_t od_increments(double rad);
int32_t od_increments_per_s(double rad_s);

#endif /* COCONTOUR_OD_H */
