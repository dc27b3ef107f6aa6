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
 *   0x1006      U32  rw     communication cycle period, us: --ts-us at reset
 *                           communication; 0 (not used) or Ts, else 0x06090030
 *   0x1008      VISIBLE_STRING const "cocontour-node" (segmented upload)
 *   0x1014      U32  const  0x80 + node id, COB-ID EMCY
 *   0x1016 1    U32  rw     heartbeat consumer: node 127 << 16 | ms, at reset
 *                           communication --host-timeout-ms; node id 127 (the
 *                           host) or 0 (entry unused: no consumer), bits
 *                           24..31 zero, else 0x06090030
 *   0x1017      U16  rw     heartbeat producer time, ms (0 = off, else >= 10)
 *   0x1018 1-4  U32  const  identity: vendor 0, product 0x00C0C001, revision 0x00010000, serial 0
 *   0x1019      U8   rw     synchronous counter overflow value: 240 at reset
 *                           communication; 0 = SYNC without a counter, 2..240
 *                           = with one, 1..value (0x06090030 else); written
 *                           only while 0x1006 is 0 and not in operational
 *                           (0x08000022)
 *   0x1400/1401 RPDO1/2 communication (:1 COB-ID, :2 transmission type),
 *   0x1600/1601 RPDO1/2 mapping (:0 count, :1..8 entries),
 *   0x1800/1801 TPDO1/2 communication, 0x1A00/1A01 mapping: rw, dynamic
 *   mapping by the CiA 301 procedure (below); reset communication restores
 *   the defaults (the project's frames of proto/README.md)
 *   0x2000 1-2  INTEGER24 ro   joint actual positions of the last TPDO1
 *   0x2001      U8   ro     TPDO1 byte 6: cycle (low nibble) | status << 4
 *   0x2010 1-2  INTEGER24 ro   joint target positions of the last accepted RPDO1
 *   0x2011      U8   ro     its counter, 0x2012 U8 ro its CRC: read-only by
 *                           SDO (0x06010002), RPDO-mappable (protected
 *                           layout only), since setpoints must pass the
 *                           RPDO1 protection
 *   0x2020 1-5  TPDO2 content: NMT state U8, flags U8, rejected U16,
 *                           missed U16, last EMCY U16 (ro)
 *   0x2030      REAL32 ro   the servo model's Kp, 1/s (--kp), 0x2031 Kv, 1/s
 *                           (--kv), 0x2032 Ts, s (--ts-us / 1e6): eq. (8)
 *                           as the node runs it (a double, rounded to 32 bits)
 *   0x6040 controlword U16 rw, 0x6041 statusword U16 ro, 0x6060 modes of
 *   operation I8 rw (only 8, csp), 0x6061 display I8 ro, 0x6064 position
 *   actual I32 ro, 0x6065 following error window U32 rw (<= 0xFFFFFF or
 *   0xFFFFFFFF = off), 0x6066 following error time out U16 rw (ms),
 *   0x606C velocity actual I32 ro, 0x607A target position I32 rw (the
 *   target accepted last, by any RPDO profile or SDO; a write is a CSP
 *   setpoint for the next SYNC, checked by the limit rule, int24 range:
 *   0x06090031/0x06090032 beyond it, 0x08000022 while the node does not
 *   follow setpoints, 0x08000020 refused by the limit rule), 0x60C2 1 U8 / 2 I8
 *   interpolation time period (value, 10^index s = Ts), 0x60F4 following
 *   error actual I32 ro, 0x6502 supported drive modes U32 const 0x80;
 *   and the same at +0x800 for axis 2.
 *
 * PDO mapping (CiA 301): 0x14xx/0x18xx:1 is the COB-ID with bit 31 set
 * while the PDO is not valid and, for a TPDO, bit 30 always set (RTR not
 * allowed: a remote request on a TPDO's COB-ID is never answered); bits
 * 0..10 must stay the PDO's predefined COB-ID (0x200/0x300/0x180/0x280 +
 * node id) and bits 11..29 zero (0x06090030), and while the PDO is valid
 * only bit 31 may change (0x06090030). Transmission type: RPDO 0..240
 * (synchronous) or 254/255 (acted on at reception); TPDO 1..240 (after
 * every n-th SYNC since NMT start); others 0x06090030. The mapping
 * (0x16xx/0x1Axx) is written while the PDO is not valid (0x06010000
 * otherwise): sub 0 set to 0, entries 1..8 written (0x06010000 while sub 0
 * is not 0), then sub 0 set to the count: it is then checked, 0x06020000
 * for an object that does not exist, 0x06040041 for one that cannot be
 * mapped in that direction or whose length is not the object's, 0x06040042
 * for more than 8 entries or 64 bits, 0x06040043 for 0x2010..0x2012 in
 * anything but the protected setpoint layout (0x2010:1, 0x2010:2, 0x2011,
 * 0x2012, in that order). Mappable: TPDO 0x2000:1..2, 0x2001, 0x2020:1..5,
 * 0x6040, 0x6041, 0x6060, 0x6061, 0x6064, 0x606C, 0x607A, 0x60F4 (and
 * axis 2's); RPDO 0x6040, 0x6060, 0x607A (and axis 2's), the protected
 * layout.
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
 * too low (heartbeat producer 1..9 ms), 0x08000020 a target refused by
 * the limit rule, 0x08000022
 * (device state, above), and the PDO codes above: 0x06010000,
 * 0x06040041, 0x06040042, 0x06040043.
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
#define OD_REAL32 0x0008u
#define OD_VISIBLE_STRING 0x0009u
#define OD_INTEGER24 0x0010u

/* SDO abort codes. */
#define OD_ABORT_TOGGLE 0x05030000u
#define OD_ABORT_COMMAND 0x05040001u
#define OD_ABORT_UNSUPPORTED 0x06010000u
#define OD_ABORT_WRITE_ONLY 0x06010001u
#define OD_ABORT_READ_ONLY 0x06010002u
#define OD_ABORT_NO_OBJECT 0x06020000u
#define OD_ABORT_NOT_MAPPABLE 0x06040041u
#define OD_ABORT_MAP_LENGTH 0x06040042u
#define OD_ABORT_MAP_INCOMPATIBLE 0x06040043u
#define OD_ABORT_LENGTH 0x06070010u
#define OD_ABORT_LENGTH_HIGH 0x06070012u
#define OD_ABORT_LENGTH_LOW 0x06070013u
#define OD_ABORT_NO_SUB 0x06090011u
#define OD_ABORT_VALUE 0x06090030u
#define OD_ABORT_VALUE_HIGH 0x06090031u
#define OD_ABORT_VALUE_LOW 0x06090032u
#define OD_ABORT_STORE 0x08000020u
#define OD_ABORT_STATE 0x08000022u

#define OD_AXIS_OFFSET 0x800u
#define OD_DEVICE_NAME "cocontour-node"
#define OD_DEVICE_TYPE 0x00020192u
#define OD_PRODUCT_CODE 0x00C0C001u
#define OD_REVISION 0x00010000u
#define OD_HEARTBEAT_MIN_MS 10u
#define OD_FE_WINDOW_OFF 0xFFFFFFFFu
#define OD_FE_WINDOW_MAX 0x00FFFFFFu

/* PDOs: RPDO1, RPDO2, TPDO1, TPDO2 (od_pdo_t index, OD_VAR_PDO_* axis). */
enum { OD_RPDO1 = 0, OD_RPDO2, OD_TPDO1, OD_TPDO2, OD_PDOS };
#define OD_PDO_MAP_MAX 8u
#define OD_COB_NOT_VALID 0x80000000u  /* COB-ID bit 31: the PDO does not exist */
#define OD_COB_NO_RTR 0x40000000u     /* COB-ID bit 30: no RTR (TPDO; always set) */
#define OD_SYNC_OVERFLOW_DEFAULT 240u /* 0x1019 at reset communication */

/* One PDO's communication and mapping parameters (0x14xx/0x18xx, 0x16xx/0x1Axx). */
typedef struct {
    uint32_t cob_id;                  /* with bits 31 and 30 */
    uint8_t type;                     /* transmission type */
    uint8_t count;                    /* mapped entries, 0 = mapping disabled */
    uint32_t map[OD_PDO_MAP_MAX];     /* index << 16 | sub << 8 | bits */
} od_pdo_t;

/* The project's default PDOs of proto/README.md for node_id (RPDO1 the
 * protected setpoint, RPDO2 the controlwords, TPDO1 feedback, TPDO2 status). */
void od_pdo_defaults(od_pdo_t pdo[OD_PDOS], uint8_t node_id);

/* RPDO1's default mapping: the protected setpoint frame (counter and CRC). */
bool od_pdo_is_protected(const od_pdo_t *pdo);

/* The mapped length of a PDO in bytes (its entries' bits / 8). */
uint8_t od_pdo_length(const od_pdo_t *pdo);

/*
 * The application's values behind the objects. "axis" is the axis (0 or 1)
 * of a CiA 402 object, or the joint of 0x2000/0x2010, or the PDO (below),
 * else 0. Values are
 * the object's bits, little-endian on the bus: signed ones as two's
 * complement, counts already saturated to the object's size.
 */
typedef enum {
    OD_VAR_NODE_ID = 0,         /* 1..126 (the COB-ID objects add it) */
    OD_VAR_CYCLE_US,            /* Ts (--ts-us): 0x60C2 derived from it, 0x1006's check */
    OD_VAR_CYCLE_PERIOD_US,     /* 0x1006, writable (od.c checks 0 or Ts) */
    OD_VAR_SYNC_OVERFLOW,       /* 0x1019, writable (od.c checks 0, 2..240, and when) */
    OD_VAR_CONSUMER,            /* 0x1016:1, node id << 16 | ms, writable (od.c checks) */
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
    OD_VAR_TARGET,              /* 0x607A, increments, writable (od.c checks int24) */
    OD_VAR_FE_ACTUAL,           /* 0x60F4, increments */
    OD_VAR_KP,                  /* 0x2030, REAL32 bits */
    OD_VAR_KV,                  /* 0x2031, REAL32 bits */
    OD_VAR_TS,                  /* 0x2032, REAL32 bits, s */
    /* PDO parameters, axis = the PDO (OD_RPDO1 ..), for a mapping entry
     * the PDO * OD_PDO_MAP_MAX + entry - 1; writable, od.c checks them */
    OD_VAR_PDO_COB_ID,
    OD_VAR_PDO_TYPE,
    OD_VAR_PDO_COUNT,
    OD_VAR_PDO_MAP,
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

/*
 * What a mapping entry names, for the PDO code of the node: returns 0 and
 * the object's variable, axis and size in bytes, or an abort code (as a
 * mapping write would get it; rpdo: for an RPDO, else a TPDO).
 */
uint32_t od_map_resolve(uint32_t entry, bool rpdo, od_var_t *var, int *axis, uint8_t *bytes);

/* Check a value written by an RPDO to a writable variable as an SDO write
 * would be: 0 or the abort code (the value is a mapped object's bits). */
uint32_t od_check_value(const od_app_t *app, const void *ctx, od_var_t var, int axis,
                        uint32_t value);

/* Pack a TPDO from its mapping: the frame's length, or -1 if an entry
 * cannot be read (a mapping od.c accepted always can). */
int od_tpdo_pack(const od_app_t *app, const void *ctx, const od_pdo_t *pdo, uint8_t data[8]);

/* Reset the SDO server (a transfer in progress is dropped). */
void od_sdo_reset(od_sdo_t *sdo);

/* Positions and velocities in the dictionary's units: increments of 5e-7
 * rad, rounded; positions within the int24 range (0 for NaN), velocities
 * within int32. */
int32_t od_increments(double rad);
int32_t od_increments_per_s(double rad_s);

#endif /* COCONTOUR_OD_H */
