/*
 * od.c - the object dictionary and the SDO server; see od.h.
 */
#include "od.h"

#include <math.h>
#include <string.h>

/* What an entry's value is. */
enum od_var {
    V_CONST = 0,        /* entry value */
    V_CONST_NODEID,     /* entry value + node id */
    V_STRING,           /* device name */
    V_ERREG,
    V_TS_US,
    V_CONSUMER,
    V_HEARTBEAT,
    V_FB_POS,
    V_FB_BYTE,
    V_SP_POS,
    V_SP_COUNTER,
    V_SP_CRC,
    V_ST_NMT,
    V_ST_FLAGS,
    V_ST_REJECTED,
    V_ST_MISSED,
    V_ST_EMCY,
    /* per axis */
    V_CONTROLWORD,
    V_STATUSWORD,
    V_MODE,
    V_MODE_DISPLAY,
    V_POS_ACTUAL,
    V_FE_WINDOW,
    V_FE_TIMEOUT,
    V_VEL_ACTUAL,
    V_TARGET,
    V_IP_VALUE,
    V_IP_INDEX,
    V_FE_ACTUAL,
};

enum od_access { A_RO = 0, A_CONST, A_RW, A_RPDO };

typedef struct {
    uint16_t index;
    uint8_t sub;
    uint8_t type;
    uint8_t access;
    uint8_t var;
    uint8_t joint;      /* V_FB_POS, V_SP_POS */
    uint32_t value;     /* V_CONST, V_CONST_NODEID */
} od_entry_t;

#define MAP(index, sub, bits) (((uint32_t)(index) << 16) | ((uint32_t)(sub) << 8) | (bits))

/* Axis 1 objects; axis 2 is the same at + OD_AXIS_OFFSET (lookup()). */
static const od_entry_t od_table[] = {
    {0x1000, 0, OD_UNSIGNED32, A_CONST, V_CONST, 0, OD_DEVICE_TYPE},
    {0x1001, 0, OD_UNSIGNED8, A_RO, V_ERREG, 0, 0},
    {0x1005, 0, OD_UNSIGNED32, A_CONST, V_CONST, 0, PROTO_COB_SYNC},
    {0x1006, 0, OD_UNSIGNED32, A_CONST, V_TS_US, 0, 0},
    {0x1008, 0, OD_VISIBLE_STRING, A_CONST, V_STRING, 0, 0},
    {0x1014, 0, OD_UNSIGNED32, A_CONST, V_CONST_NODEID, 0, PROTO_COB_EMCY_BASE},
    {0x1016, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 1},
    {0x1016, 1, OD_UNSIGNED32, A_CONST, V_CONSUMER, 0, 0},
    {0x1017, 0, OD_UNSIGNED16, A_RW, V_HEARTBEAT, 0, 0},
    {0x1018, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 4},
    {0x1018, 1, OD_UNSIGNED32, A_CONST, V_CONST, 0, 0},
    {0x1018, 2, OD_UNSIGNED32, A_CONST, V_CONST, 0, OD_PRODUCT_CODE},
    {0x1018, 3, OD_UNSIGNED32, A_CONST, V_CONST, 0, OD_REVISION},
    {0x1018, 4, OD_UNSIGNED32, A_CONST, V_CONST, 0, 0},
    /* RPDO1 setpoint: synchronous (type 1) */
    {0x1400, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 2},
    {0x1400, 1, OD_UNSIGNED32, A_CONST, V_CONST_NODEID, 0, PROTO_COB_RPDO1_BASE},
    {0x1400, 2, OD_UNSIGNED8, A_CONST, V_CONST, 0, 1},
    /* RPDO2 controlwords: event-driven (type 255), acted on at reception */
    {0x1401, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 2},
    {0x1401, 1, OD_UNSIGNED32, A_CONST, V_CONST_NODEID, 0, PROTO_COB_RPDO2_BASE},
    {0x1401, 2, OD_UNSIGNED8, A_CONST, V_CONST, 0, 255},
    {0x1600, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 4},
    {0x1600, 1, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2010, 1, 24)},
    {0x1600, 2, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2010, 2, 24)},
    {0x1600, 3, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2011, 0, 8)},
    {0x1600, 4, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2012, 0, 8)},
    {0x1601, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 2},
    {0x1601, 1, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x6040, 0, 16)},
    {0x1601, 2, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x6840, 0, 16)},
    /* TPDO1 feedback: every SYNC (type 1); TPDO2 status: every 100th (type 100) */
    {0x1800, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 2},
    {0x1800, 1, OD_UNSIGNED32, A_CONST, V_CONST_NODEID, 0, PROTO_COB_TPDO1_BASE},
    {0x1800, 2, OD_UNSIGNED8, A_CONST, V_CONST, 0, 1},
    {0x1801, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 2},
    {0x1801, 1, OD_UNSIGNED32, A_CONST, V_CONST_NODEID, 0, PROTO_COB_TPDO2_BASE},
    {0x1801, 2, OD_UNSIGNED8, A_CONST, V_CONST, 0, NODE_STATUS_PERIOD_SYNCS},
    {0x1A00, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 3},
    {0x1A00, 1, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2000, 1, 24)},
    {0x1A00, 2, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2000, 2, 24)},
    {0x1A00, 3, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2001, 0, 8)},
    {0x1A01, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 5},
    {0x1A01, 1, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2020, 1, 8)},
    {0x1A01, 2, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2020, 2, 8)},
    {0x1A01, 3, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2020, 3, 16)},
    {0x1A01, 4, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2020, 4, 16)},
    {0x1A01, 5, OD_UNSIGNED32, A_CONST, V_CONST, 0, MAP(0x2020, 5, 16)},
    /* manufacturer-specific: the PDO fields */
    {0x2000, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 2},
    {0x2000, 1, OD_INTEGER24, A_RO, V_FB_POS, 0, 0},
    {0x2000, 2, OD_INTEGER24, A_RO, V_FB_POS, 1, 0},
    {0x2001, 0, OD_UNSIGNED8, A_RO, V_FB_BYTE, 0, 0},
    {0x2010, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 2},
    {0x2010, 1, OD_INTEGER24, A_RPDO, V_SP_POS, 0, 0},
    {0x2010, 2, OD_INTEGER24, A_RPDO, V_SP_POS, 1, 0},
    {0x2011, 0, OD_UNSIGNED8, A_RPDO, V_SP_COUNTER, 0, 0},
    {0x2012, 0, OD_UNSIGNED8, A_RPDO, V_SP_CRC, 0, 0},
    {0x2020, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 5},
    {0x2020, 1, OD_UNSIGNED8, A_RO, V_ST_NMT, 0, 0},
    {0x2020, 2, OD_UNSIGNED8, A_RO, V_ST_FLAGS, 0, 0},
    {0x2020, 3, OD_UNSIGNED16, A_RO, V_ST_REJECTED, 0, 0},
    {0x2020, 4, OD_UNSIGNED16, A_RO, V_ST_MISSED, 0, 0},
    {0x2020, 5, OD_UNSIGNED16, A_RO, V_ST_EMCY, 0, 0},
    /* CiA 402, axis 1 */
    {0x6040, 0, OD_UNSIGNED16, A_RW, V_CONTROLWORD, 0, 0},
    {0x6041, 0, OD_UNSIGNED16, A_RO, V_STATUSWORD, 0, 0},
    {0x6060, 0, OD_INTEGER8, A_RW, V_MODE, 0, 0},
    {0x6061, 0, OD_INTEGER8, A_RO, V_MODE_DISPLAY, 0, 0},
    {0x6064, 0, OD_INTEGER32, A_RO, V_POS_ACTUAL, 0, 0},
    {0x6065, 0, OD_UNSIGNED32, A_RW, V_FE_WINDOW, 0, 0},
    {0x6066, 0, OD_UNSIGNED16, A_RW, V_FE_TIMEOUT, 0, 0},
    {0x606C, 0, OD_INTEGER32, A_RO, V_VEL_ACTUAL, 0, 0},
    {0x607A, 0, OD_INTEGER32, A_RO, V_TARGET, 0, 0},
    {0x60C2, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, 2},
    {0x60C2, 1, OD_UNSIGNED8, A_CONST, V_IP_VALUE, 0, 0},
    {0x60C2, 2, OD_INTEGER8, A_CONST, V_IP_INDEX, 0, 0},
    {0x60F4, 0, OD_INTEGER32, A_RO, V_FE_ACTUAL, 0, 0},
    {0x6502, 0, OD_UNSIGNED32, A_CONST, V_CONST, 0, CIA402_SUPPORTED_MODES},
};

#define OD_N (sizeof(od_table) / sizeof(od_table[0]))

/* The entry for index/sub and the axis it belongs to; NULL if none. */
static const od_entry_t *lookup(uint16_t index, uint8_t sub, int *axis, bool *index_exists)
{
    *axis = 0;
    *index_exists = false;
    uint16_t base = index;
    if (index >= 0x6000u + OD_AXIS_OFFSET && index < 0x7000u) {
        base = (uint16_t)(index - OD_AXIS_OFFSET);
        *axis = 1;
    }
    for (size_t i = 0; i < OD_N; i++) {
        const od_entry_t *e = &od_table[i];
        if (e->index != base || (*axis == 1 && base < 0x6000u)) {
            continue;
        }
        *index_exists = true;
        if (e->sub == sub) {
            return e;
        }
    }
    return NULL;
}

static uint8_t type_size(uint8_t type)
{
    switch (type) {
    case OD_INTEGER8:
    case OD_UNSIGNED8:
        return 1;
    case OD_INTEGER16:
    case OD_UNSIGNED16:
        return 2;
    case OD_INTEGER24:
        return 3;
    case OD_VISIBLE_STRING:
        return (uint8_t)(sizeof(OD_DEVICE_NAME) - 1u);
    default:
        return 4;
    }
}

/* Increments of 5e-7 rad, rounded, within the int24 range. */
static int32_t increments(double rad)
{
    int32_t raw = 0;
    if (proto_position_encode(rad, &raw) < 0) {
        return 0;  /* NaN: cannot happen, the servo state is finite */
    }
    return raw;
}

static int32_t clamp_i32(double v)
{
    if (!(v > -2147483648.0)) {
        return INT32_MIN;
    }
    if (v >= 2147483647.0) {
        return INT32_MAX;
    }
    return (int32_t)lround(v);
}

/* 0x60C2: Ts = value * 10^index s, value 1..255 (Ts rounded if need be). */
static void ip_period(uint32_t ts_us, uint8_t *value, int8_t *index)
{
    uint32_t v = ts_us;
    int8_t e = -6;
    while (v > 255u || (v % 10u == 0u && v >= 10u && e < 0)) {
        v = (v + 5u) / 10u;
        e++;
    }
    *value = (uint8_t)v;
    *index = e;
}

static uint32_t value_of(const node_t *n, const od_entry_t *e, int axis)
{
    const drive_t *a = &n->axis[axis];
    uint8_t ipv = 0;
    int8_t ipi = 0;
    switch ((enum od_var)e->var) {
    case V_CONST:
        return e->value;
    case V_CONST_NODEID:
        return e->value + n->config.node_id;
    case V_STRING:
        return 0;
    case V_ERREG:
        return n->error_register;
    case V_TS_US:
        return n->config.ts_us;
    case V_CONSUMER:
        return ((uint32_t)PROTO_HOST_NODE_ID << 16) | (n->config.host_timeout_ms & 0xFFFFu);
    case V_HEARTBEAT:
        return n->heartbeat_ms;
    case V_FB_POS:
        return (uint32_t)n->feedback_raw[e->joint];
    case V_FB_BYTE:
        return n->feedback_byte;
    case V_SP_POS:
        return (uint32_t)n->setpoint_raw[e->joint];
    case V_SP_COUNTER:
        return n->setpoint_counter;
    case V_SP_CRC:
        return n->setpoint_crc;
    case V_ST_NMT:
        return n->nmt_state;
    case V_ST_FLAGS:
        return (uint32_t)(n->feedback_byte >> 4);
    case V_ST_REJECTED:
        return n->rejected_since_start > 0xFFFFu ? 0xFFFFu : n->rejected_since_start;
    case V_ST_MISSED:
        return n->missed_since_start > 0xFFFFu ? 0xFFFFu : n->missed_since_start;
    case V_ST_EMCY:
        return n->last_emcy_code;
    case V_CONTROLWORD:
        return a->controlword;
    case V_STATUSWORD:
        return node_statusword(n, axis);
    case V_MODE:
    case V_MODE_DISPLAY:
        return (uint32_t)(uint8_t)a->mode;
    case V_POS_ACTUAL:
        return (uint32_t)increments(servo_position_rad(&n->servo[axis]));
    case V_FE_WINDOW:
        return a->fe_window;
    case V_FE_TIMEOUT:
        return a->fe_timeout_ms;
    case V_VEL_ACTUAL:
        return (uint32_t)clamp_i32(n->servo[axis].velocity_rad_s / PROTO_POSITION_RAD_PER_LSB);
    case V_TARGET:
        return (uint32_t)increments(n->applied_rad[axis]);
    case V_IP_VALUE:
        ip_period(n->config.ts_us, &ipv, &ipi);
        return ipv;
    case V_IP_INDEX:
        ip_period(n->config.ts_us, &ipv, &ipi);
        return (uint32_t)(uint8_t)ipi;
    case V_FE_ACTUAL:
        return (uint32_t)a->fe_actual;
    default:
        return 0;
    }
}

uint32_t od_read(const node_t *n, uint16_t index, uint8_t sub, uint8_t *buf, uint8_t size,
                 uint8_t *len)
{
    int axis;
    bool index_exists;
    const od_entry_t *e = lookup(index, sub, &axis, &index_exists);
    if (e == NULL) {
        return index_exists ? OD_ABORT_NO_SUB : OD_ABORT_NO_OBJECT;
    }
    const uint8_t sz = type_size(e->type);
    if (sz > size) {
        return OD_ABORT_LENGTH;
    }
    if (e->var == V_STRING) {
        memcpy(buf, OD_DEVICE_NAME, sz);
    } else {
        const uint32_t v = value_of(n, e, axis);
        for (uint8_t i = 0; i < sz; i++) {
            buf[i] = (uint8_t)(v >> (8u * i));
        }
    }
    *len = sz;
    return 0;
}

/* Write a value of the entry's size; returns 0 or the abort code. */
static uint32_t write_value(node_t *n, const od_entry_t *e, int axis, uint32_t v)
{
    if (e->access == A_RO || e->access == A_CONST) {
        return OD_ABORT_READ_ONLY;
    }
    if (e->access == A_RPDO) {
        return OD_ABORT_STORE;
    }
    drive_t *a = &n->axis[axis];
    switch ((enum od_var)e->var) {
    case V_HEARTBEAT:
        if (v != 0 && v < OD_HEARTBEAT_MIN_MS) {
            return OD_ABORT_VALUE_LOW;
        }
        n->heartbeat_ms = v;
        n->heartbeat_armed = false;  /* the next node_process() starts the period */
        return 0;
    case V_CONTROLWORD:
        node_controlword(n, axis, (uint16_t)v);
        return 0;
    case V_MODE:
        if ((int8_t)(uint8_t)v != CIA402_MODE_CSP) {
            return OD_ABORT_VALUE;
        }
        drive_set_mode(a, CIA402_MODE_CSP);
        return 0;
    case V_FE_WINDOW:
        if (v > OD_FE_WINDOW_MAX && v != OD_FE_WINDOW_OFF) {
            return OD_ABORT_VALUE_HIGH;
        }
        drive_set_fe_window(a, v);
        return 0;
    case V_FE_TIMEOUT:
        drive_set_fe_timeout(a, (uint16_t)v);
        return 0;
    default:
        return OD_ABORT_READ_ONLY;
    }
}

static void put_header(uint8_t resp[8], uint8_t cmd, uint16_t index, uint8_t sub)
{
    memset(resp, 0, 8);
    resp[0] = cmd;
    resp[1] = (uint8_t)(index & 0xFFu);
    resp[2] = (uint8_t)(index >> 8);
    resp[3] = sub;
}

static void put_abort(node_t *n, uint8_t resp[8], uint16_t index, uint8_t sub, uint32_t code)
{
    put_header(resp, 0x80u, index, sub);
    for (int i = 0; i < 4; i++) {
        resp[4 + i] = (uint8_t)(code >> (8 * i));
    }
    n->sdo.active = false;
    if (n->counters.sdo_aborts < UINT32_MAX) {
        n->counters.sdo_aborts++;
    }
}

void od_sdo_reset(node_t *n)
{
    memset(&n->sdo, 0, sizeof(n->sdo));
}

static void upload_initiate(node_t *n, uint16_t index, uint8_t sub, uint8_t resp[8])
{
    uint8_t buf[32];
    uint8_t len = 0;
    const uint32_t code = od_read(n, index, sub, buf, sizeof(buf), &len);
    if (code != 0) {
        put_abort(n, resp, index, sub, code);
        return;
    }
    if (len <= 4) {  /* expedited, size indicated */
        put_header(resp, (uint8_t)(0x43u | ((4u - len) << 2)), index, sub);
        memcpy(&resp[4], buf, len);
        return;
    }
    put_header(resp, 0x41u, index, sub);  /* segmented, size indicated */
    resp[4] = len;
    n->sdo.active = true;
    n->sdo.toggle = 0;
    n->sdo.index = index;
    n->sdo.sub = sub;
    n->sdo.offset = 0;
}

static void upload_segment(node_t *n, uint8_t cmd, uint8_t resp[8])
{
    if (!n->sdo.active) {
        put_abort(n, resp, 0, 0, OD_ABORT_COMMAND);
        return;
    }
    const uint16_t index = n->sdo.index;
    const uint8_t sub = n->sdo.sub;
    const uint8_t toggle = (uint8_t)((cmd >> 4) & 1u);
    if (toggle != n->sdo.toggle) {
        put_abort(n, resp, index, sub, OD_ABORT_TOGGLE);
        return;
    }
    uint8_t buf[32];
    uint8_t len = 0;
    if (od_read(n, index, sub, buf, sizeof(buf), &len) != 0 || n->sdo.offset > len) {
        put_abort(n, resp, index, sub, OD_ABORT_COMMAND);
        return;
    }
    const uint8_t left = (uint8_t)(len - n->sdo.offset);
    const uint8_t chunk = left > 7u ? 7u : left;
    const bool last = left <= 7u;
    memset(resp, 0, 8);
    resp[0] = (uint8_t)(((unsigned)toggle << 4) | ((7u - chunk) << 1) | (last ? 1u : 0u));
    memcpy(&resp[1], &buf[n->sdo.offset], chunk);
    n->sdo.offset = (uint8_t)(n->sdo.offset + chunk);
    n->sdo.toggle ^= 1u;
    if (last) {
        n->sdo.active = false;
    }
}

static void download_initiate(node_t *n, const uint8_t req[8], uint16_t index, uint8_t sub,
                              uint8_t resp[8])
{
    int axis;
    bool index_exists;
    const od_entry_t *e = lookup(index, sub, &axis, &index_exists);
    if (e == NULL) {
        put_abort(n, resp, index, sub, index_exists ? OD_ABORT_NO_SUB : OD_ABORT_NO_OBJECT);
        return;
    }
    if (e->access == A_RO || e->access == A_CONST) {
        put_abort(n, resp, index, sub, OD_ABORT_READ_ONLY);
        return;
    }
    const bool expedited = (req[0] & 0x02u) != 0;
    const bool size_given = (req[0] & 0x01u) != 0;
    const uint8_t sz = type_size(e->type);
    if (!expedited) {
        const uint32_t total = (uint32_t)req[4] | (uint32_t)req[5] << 8 |
                               (uint32_t)req[6] << 16 | (uint32_t)req[7] << 24;
        put_abort(n, resp, index, sub,
                  size_given && total != sz ? OD_ABORT_LENGTH : OD_ABORT_COMMAND);
        return;
    }
    const uint8_t len = size_given ? (uint8_t)(4u - ((req[0] >> 2) & 3u)) : sz;
    if (len > sz) {
        put_abort(n, resp, index, sub, OD_ABORT_LENGTH_HIGH);
        return;
    }
    if (len < sz) {
        put_abort(n, resp, index, sub, OD_ABORT_LENGTH_LOW);
        return;
    }
    uint32_t v = 0;
    for (uint8_t i = 0; i < sz; i++) {
        v |= (uint32_t)req[4 + i] << (8u * i);
    }
    const uint32_t code = write_value(n, e, axis, v);
    if (code != 0) {
        put_abort(n, resp, index, sub, code);
        return;
    }
    put_header(resp, 0x60u, index, sub);
}

bool od_sdo_request(node_t *n, const uint8_t req[8], uint8_t resp[8])
{
    const uint8_t ccs = (uint8_t)(req[0] >> 5);
    const uint16_t index = (uint16_t)(req[1] | (uint16_t)(req[2] << 8));
    const uint8_t sub = req[3];
    if (n->counters.sdo_requests < UINT32_MAX) {
        n->counters.sdo_requests++;
    }
    switch (ccs) {
    case 1:
        n->sdo.active = false;
        download_initiate(n, req, index, sub, resp);
        return true;
    case 2:
        n->sdo.active = false;
        upload_initiate(n, index, sub, resp);
        return true;
    case 3:
        upload_segment(n, req[0], resp);
        return true;
    case 4:  /* abort from the client: end the transfer, no response */
        n->sdo.active = false;
        return false;
    default:  /* 0 download segment (none in progress), 5/6 block, 7 */
        put_abort(n, resp, index, sub, OD_ABORT_COMMAND);
        return true;
    }
}
