/*
 * od.c - the object dictionary and the SDO server; see od.h.
 */
#include "od.h"

#include <math.h>
#include <string.h>

#include "cia402.h"
#include "proto.h"

/* What an entry's value is: an application variable (od_var_t, through
 * od_app_t), or one of these, which od.c makes itself. */
enum {
    V_CONST = OD_VAR_COUNT,  /* entry value */
    V_CONST_NODEID,          /* entry value + node id */
    V_STRING,                /* device name */
    V_ST_FLAGS,              /* 0x2020:2: the status nibble of the feedback byte */
    V_MODE_DISPLAY,          /* 0x6061: the mode */
    V_IP_VALUE,              /* 0x60C2:1 and :2, from Ts */
    V_IP_INDEX,
};

/* A_RPDO: read-only by SDO (0x06010002, as A_RO), written only by the
 * protected RPDO1, whose counter and CRC an SDO write of one field could not
 * pass; the EDS says `ro` with PDOMapping=1 (tests/test_eds.py). */
enum od_access { A_RO = 0, A_CONST, A_RW, A_RPDO };

/* PDO mappability: P_T in a TPDO, P_R in an RPDO, P_RT both; P_PROT only
 * in the protected setpoint layout (od_pdo_is_protected()). */
enum od_pdo { P_NO = 0, P_T = 1, P_R = 2, P_RT = 3, P_PROT = 4 };

typedef struct {
    uint16_t index;
    uint8_t sub;
    uint8_t type;
    uint8_t access;
    uint8_t var;        /* od_var_t or V_* */
    uint8_t joint;      /* 0x2000, 0x2010; the PDO (or PDO * 8 + entry - 1) */
    uint8_t pdo;        /* enum od_pdo */
    uint32_t value;     /* V_CONST, V_CONST_NODEID */
} od_entry_t;

#define MAP(index, sub, bits) (((uint32_t)(index) << 16) | ((uint32_t)(sub) << 8) | (bits))

/* A PDO's communication record, and its mapping (8 entries). */
/* clang-format off */
#define PDO_COMM(index, pdo)                                                    \
    {index, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, P_NO, 2},                     \
    {index, 1, OD_UNSIGNED32, A_RW, OD_VAR_PDO_COB_ID, pdo, P_NO, 0},           \
    {index, 2, OD_UNSIGNED8, A_RW, OD_VAR_PDO_TYPE, pdo, P_NO, 0}
#define PDO_ENTRY(index, pdo, e)                                                \
    {index, e, OD_UNSIGNED32, A_RW, OD_VAR_PDO_MAP, (pdo) * OD_PDO_MAP_MAX + (e) - 1u, P_NO, 0}
#define PDO_MAPPING(index, pdo)                                                 \
    {index, 0, OD_UNSIGNED8, A_RW, OD_VAR_PDO_COUNT, pdo, P_NO, 0},             \
    PDO_ENTRY(index, pdo, 1), PDO_ENTRY(index, pdo, 2), PDO_ENTRY(index, pdo, 3), \
    PDO_ENTRY(index, pdo, 4), PDO_ENTRY(index, pdo, 5), PDO_ENTRY(index, pdo, 6), \
    PDO_ENTRY(index, pdo, 7), PDO_ENTRY(index, pdo, 8)
/* clang-format on */

/* Axis 1 objects; axis 2 is the same at + OD_AXIS_OFFSET (lookup()). */
static const od_entry_t od_table[] = {
    {0x1000, 0, OD_UNSIGNED32, A_CONST, V_CONST, 0, P_NO, OD_DEVICE_TYPE},
    {0x1001, 0, OD_UNSIGNED8, A_RO, OD_VAR_ERROR_REGISTER, 0, P_NO, 0},
    {0x1005, 0, OD_UNSIGNED32, A_CONST, V_CONST, 0, P_NO, PROTO_COB_SYNC},
    {0x1006, 0, OD_UNSIGNED32, A_RW, OD_VAR_CYCLE_PERIOD_US, 0, P_NO, 0},
    {0x1008, 0, OD_VISIBLE_STRING, A_CONST, V_STRING, 0, P_NO, 0},
    {0x1014, 0, OD_UNSIGNED32, A_CONST, V_CONST_NODEID, 0, P_NO, PROTO_COB_EMCY_BASE},
    {0x1016, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, P_NO, 1},
    {0x1016, 1, OD_UNSIGNED32, A_RW, OD_VAR_CONSUMER, 0, P_NO, 0},
    {0x1017, 0, OD_UNSIGNED16, A_RW, OD_VAR_HEARTBEAT_MS, 0, P_NO, 0},
    {0x1018, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, P_NO, 4},
    {0x1018, 1, OD_UNSIGNED32, A_CONST, V_CONST, 0, P_NO, 0},
    {0x1018, 2, OD_UNSIGNED32, A_CONST, V_CONST, 0, P_NO, OD_PRODUCT_CODE},
    {0x1018, 3, OD_UNSIGNED32, A_CONST, V_CONST, 0, P_NO, OD_REVISION},
    {0x1018, 4, OD_UNSIGNED32, A_CONST, V_CONST, 0, P_NO, 0},
    {0x1019, 0, OD_UNSIGNED8, A_RW, OD_VAR_SYNC_OVERFLOW, 0, P_NO, 0},
    /* PDOs (defaults: od_pdo_defaults()) */
    PDO_COMM(0x1400, OD_RPDO1),
    PDO_COMM(0x1401, OD_RPDO2),
    PDO_MAPPING(0x1600, OD_RPDO1),
    PDO_MAPPING(0x1601, OD_RPDO2),
    PDO_COMM(0x1800, OD_TPDO1),
    PDO_COMM(0x1801, OD_TPDO2),
    PDO_MAPPING(0x1A00, OD_TPDO1),
    PDO_MAPPING(0x1A01, OD_TPDO2),
    /* manufacturer-specific: the PDO fields */
    {0x2000, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, P_NO, 2},
    {0x2000, 1, OD_INTEGER24, A_RO, OD_VAR_FEEDBACK_POSITION, 0, P_T, 0},
    {0x2000, 2, OD_INTEGER24, A_RO, OD_VAR_FEEDBACK_POSITION, 1, P_T, 0},
    {0x2001, 0, OD_UNSIGNED8, A_RO, OD_VAR_FEEDBACK_BYTE, 0, P_T, 0},
    {0x2010, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, P_NO, 2},
    {0x2010, 1, OD_INTEGER24, A_RPDO, OD_VAR_SETPOINT_POSITION, 0, P_PROT, 0},
    {0x2010, 2, OD_INTEGER24, A_RPDO, OD_VAR_SETPOINT_POSITION, 1, P_PROT, 0},
    {0x2011, 0, OD_UNSIGNED8, A_RPDO, OD_VAR_SETPOINT_COUNTER, 0, P_PROT, 0},
    {0x2012, 0, OD_UNSIGNED8, A_RPDO, OD_VAR_SETPOINT_CRC, 0, P_PROT, 0},
    {0x2020, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, P_NO, 5},
    {0x2020, 1, OD_UNSIGNED8, A_RO, OD_VAR_NMT_STATE, 0, P_T, 0},
    {0x2020, 2, OD_UNSIGNED8, A_RO, V_ST_FLAGS, 0, P_T, 0},
    {0x2020, 3, OD_UNSIGNED16, A_RO, OD_VAR_REJECTED, 0, P_T, 0},
    {0x2020, 4, OD_UNSIGNED16, A_RO, OD_VAR_MISSED, 0, P_T, 0},
    {0x2020, 5, OD_UNSIGNED16, A_RO, OD_VAR_LAST_EMCY, 0, P_T, 0},
    /* the servo model (eq. 8) as the node was started */
    {0x2030, 0, OD_REAL32, A_RO, OD_VAR_KP, 0, P_NO, 0},
    {0x2031, 0, OD_REAL32, A_RO, OD_VAR_KV, 0, P_NO, 0},
    {0x2032, 0, OD_REAL32, A_RO, OD_VAR_TS, 0, P_NO, 0},
    /* CiA 402, axis 1 */
    {0x6040, 0, OD_UNSIGNED16, A_RW, OD_VAR_CONTROLWORD, 0, P_RT, 0},
    {0x6041, 0, OD_UNSIGNED16, A_RO, OD_VAR_STATUSWORD, 0, P_T, 0},
    {0x6060, 0, OD_INTEGER8, A_RW, OD_VAR_MODE, 0, P_RT, 0},
    {0x6061, 0, OD_INTEGER8, A_RO, V_MODE_DISPLAY, 0, P_T, 0},
    {0x6064, 0, OD_INTEGER32, A_RO, OD_VAR_POSITION_ACTUAL, 0, P_T, 0},
    {0x6065, 0, OD_UNSIGNED32, A_RW, OD_VAR_FE_WINDOW, 0, P_NO, 0},
    {0x6066, 0, OD_UNSIGNED16, A_RW, OD_VAR_FE_TIMEOUT, 0, P_NO, 0},
    {0x606C, 0, OD_INTEGER32, A_RO, OD_VAR_VELOCITY_ACTUAL, 0, P_T, 0},
    {0x607A, 0, OD_INTEGER32, A_RW, OD_VAR_TARGET, 0, P_RT, 0},
    {0x60C2, 0, OD_UNSIGNED8, A_CONST, V_CONST, 0, P_NO, 2},
    {0x60C2, 1, OD_UNSIGNED8, A_CONST, V_IP_VALUE, 0, P_NO, 0},
    {0x60C2, 2, OD_INTEGER8, A_CONST, V_IP_INDEX, 0, P_NO, 0},
    {0x60F4, 0, OD_INTEGER32, A_RO, OD_VAR_FE_ACTUAL, 0, P_T, 0},
    {0x6502, 0, OD_UNSIGNED32, A_CONST, V_CONST, 0, P_NO, CIA402_SUPPORTED_MODES},
};

#define OD_N (sizeof(od_table) / sizeof(od_table[0]))

/* The entry for index/sub and the axis it belongs to; NULL if none. The
 * table is in ascending (index, sub) order: a binary search (the TPDOs look
 * their entries up at every SYNC). */
static const od_entry_t *lookup(uint16_t index, uint8_t sub, int *axis, bool *index_exists)
{
    *axis = 0;
    *index_exists = false;
    uint16_t base = index;
    if (index >= 0x6000u + OD_AXIS_OFFSET && index < 0x7000u) {
        base = (uint16_t)(index - OD_AXIS_OFFSET);
        *axis = 1;
    }
    const uint32_t key = (uint32_t)base << 8 | sub;
    size_t lo = 0, hi = OD_N;
    while (lo < hi) {
        const size_t mid = lo + (hi - lo) / 2u;
        if (((uint32_t)od_table[mid].index << 8 | od_table[mid].sub) < key) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    *index_exists =
        (lo < OD_N && od_table[lo].index == base) || (lo > 0 && od_table[lo - 1u].index == base);
    if (lo < OD_N && od_table[lo].index == base && od_table[lo].sub == sub) {
        return &od_table[lo];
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

int32_t od_increments(double rad)
{
    int32_t raw = 0;
    if (proto_position_encode(rad, &raw) < 0) {
        return 0;  /* NaN: cannot happen, the servo state is finite */
    }
    return raw;
}

int32_t od_increments_per_s(double rad_s)
{
    const double v = rad_s / PROTO_POSITION_RAD_PER_LSB;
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

static uint32_t value_of(const od_app_t *app, const void *ctx, const od_entry_t *e, int axis)
{
    uint8_t ipv = 0;
    int8_t ipi = 0;
    switch (e->var) {
    case V_CONST:
        return e->value;
    case V_CONST_NODEID:
        return e->value + app->read(ctx, OD_VAR_NODE_ID, 0);
    case V_STRING:
        return 0;
    case V_ST_FLAGS:
        return (app->read(ctx, OD_VAR_FEEDBACK_BYTE, 0) & 0xFFu) >> 4;
    case V_MODE_DISPLAY:
        return app->read(ctx, OD_VAR_MODE, axis);
    case V_IP_VALUE:
        ip_period(app->read(ctx, OD_VAR_CYCLE_US, 0), &ipv, &ipi);
        return ipv;
    case V_IP_INDEX:
        ip_period(app->read(ctx, OD_VAR_CYCLE_US, 0), &ipv, &ipi);
        return (uint32_t)(uint8_t)ipi;
    default:
        return app->read(ctx, (od_var_t)e->var, axis + e->joint);
    }
}

uint32_t od_read(const od_app_t *app, const void *ctx, uint16_t index, uint8_t sub, uint8_t *buf,
                 uint8_t size, uint8_t *len)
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
        const uint32_t v = value_of(app, ctx, e, axis);
        for (uint8_t i = 0; i < sz; i++) {
            buf[i] = (uint8_t)(v >> (8u * i));
        }
    }
    *len = sz;
    return 0;
}

/* ---- PDOs --------------------------------------------------------------- */

static const uint32_t pdo_cob_base[OD_PDOS] = {PROTO_COB_RPDO1_BASE, PROTO_COB_RPDO2_BASE,
                                               PROTO_COB_TPDO1_BASE, PROTO_COB_TPDO2_BASE};

static const uint32_t protected_map[4] = {MAP(0x2010, 1, 24), MAP(0x2010, 2, 24), MAP(0x2011, 0, 8),
                                          MAP(0x2012, 0, 8)};

static bool is_rpdo(int pdo)
{
    return pdo == OD_RPDO1 || pdo == OD_RPDO2;
}

void od_pdo_defaults(od_pdo_t pdo[OD_PDOS], uint8_t node_id)
{
    memset(pdo, 0, sizeof(od_pdo_t) * OD_PDOS);
    static const uint8_t types[OD_PDOS] = {1, 255, 1, PROTO_STATUS_PERIOD_SYNCS};
    for (int i = 0; i < OD_PDOS; i++) {
        pdo[i].cob_id = pdo_cob_base[i] + node_id + (is_rpdo(i) ? 0u : OD_COB_NO_RTR);
        pdo[i].type = types[i];
    }
    memcpy(pdo[OD_RPDO1].map, protected_map, sizeof(protected_map));
    pdo[OD_RPDO1].count = 4;
    pdo[OD_RPDO2].map[0] = MAP(0x6040, 0, 16);
    pdo[OD_RPDO2].map[1] = MAP(0x6840, 0, 16);
    pdo[OD_RPDO2].count = 2;
    pdo[OD_TPDO1].map[0] = MAP(0x2000, 1, 24);
    pdo[OD_TPDO1].map[1] = MAP(0x2000, 2, 24);
    pdo[OD_TPDO1].map[2] = MAP(0x2001, 0, 8);
    pdo[OD_TPDO1].count = 3;
    for (uint8_t s = 1; s <= 5; s++) {
        pdo[OD_TPDO2].map[s - 1u] = MAP(0x2020, s, s <= 2 ? 8 : 16);
    }
    pdo[OD_TPDO2].count = 5;
}

bool od_pdo_is_protected(const od_pdo_t *pdo)
{
    return pdo->count == 4 && memcmp(pdo->map, protected_map, sizeof(protected_map)) == 0;
}

uint8_t od_pdo_length(const od_pdo_t *pdo)
{
    unsigned bits = 0;
    for (unsigned i = 0; i < pdo->count && i < OD_PDO_MAP_MAX; i++) {
        bits += pdo->map[i] & 0xFFu;
    }
    return (uint8_t)(bits / 8u);
}

uint32_t od_map_resolve(uint32_t entry, bool rpdo, od_var_t *var, int *axis, uint8_t *bytes)
{
    bool index_exists;
    const od_entry_t *e =
        lookup((uint16_t)(entry >> 16), (uint8_t)(entry >> 8), axis, &index_exists);
    if (e == NULL) {
        return OD_ABORT_NO_OBJECT;
    }
    const unsigned need = rpdo ? (unsigned)(P_R | P_PROT) : (unsigned)P_T;
    if ((e->pdo & need) == 0 || (entry & 0xFFu) != 8u * type_size(e->type)) {
        return OD_ABORT_NOT_MAPPABLE;
    }
    *var = (od_var_t)e->var;
    *axis += e->joint;
    *bytes = type_size(e->type);
    return 0;
}

/* Step d) of the CiA 301 procedure: the first count entries of pdo are a mapping. */
static uint32_t check_mapping(const od_app_t *app, const void *ctx, int pdo, uint32_t count)
{
    if (count > OD_PDO_MAP_MAX) {
        return OD_ABORT_MAP_LENGTH;
    }
    od_pdo_t p = {.count = (uint8_t)count};
    unsigned bits = 0;
    bool prot = false;
    for (uint32_t i = 0; i < count; i++) {
        p.map[i] = app->read(ctx, OD_VAR_PDO_MAP, pdo * (int)OD_PDO_MAP_MAX + (int)i);
        od_var_t var;
        int axis;
        uint8_t bytes;
        const uint32_t code = od_map_resolve(p.map[i], is_rpdo(pdo), &var, &axis, &bytes);
        if (code != 0) {
            return code;
        }
        prot = prot || var == OD_VAR_SETPOINT_POSITION || var == OD_VAR_SETPOINT_COUNTER ||
               var == OD_VAR_SETPOINT_CRC;
        bits += 8u * bytes;
    }
    if (bits > 64u) {
        return OD_ABORT_MAP_LENGTH;
    }
    if (prot && !od_pdo_is_protected(&p)) {
        return OD_ABORT_MAP_INCOMPATIBLE;
    }
    return 0;
}

static bool pdo_valid(const od_app_t *app, const void *ctx, int pdo)
{
    return (app->read(ctx, OD_VAR_PDO_COB_ID, pdo) & OD_COB_NOT_VALID) == 0;
}

static uint32_t check_cob_id(const od_app_t *app, const void *ctx, int pdo, uint32_t v)
{
    const uint32_t own = pdo_cob_base[pdo] + app->read(ctx, OD_VAR_NODE_ID, 0);
    if ((v & PROTO_COB_ID_MAX) != own || (v & 0x3FFFF800u) != 0) {
        return OD_ABORT_VALUE;  /* another id, or a 29-bit one */
    }
    if (!is_rpdo(pdo) && (v & OD_COB_NO_RTR) == 0) {
        return OD_ABORT_VALUE;  /* RTR is not supported */
    }
    const uint32_t cur = app->read(ctx, OD_VAR_PDO_COB_ID, pdo);
    if ((cur & OD_COB_NOT_VALID) == 0 && ((cur ^ v) & ~OD_COB_NOT_VALID) != 0) {
        return OD_ABORT_VALUE;  /* only bit 31 may change while the PDO is valid */
    }
    return 0;
}

/* ---- writes --------------------------------------------------------------- */

uint32_t od_check_value(const od_app_t *app, const void *ctx, od_var_t var, int axis, uint32_t v)
{
    const int pdo = axis / (int)OD_PDO_MAP_MAX;
    switch (var) {
    case OD_VAR_HEARTBEAT_MS:
        return v != 0 && v < OD_HEARTBEAT_MIN_MS ? OD_ABORT_VALUE_LOW : 0;
    case OD_VAR_CONTROLWORD:
    case OD_VAR_FE_TIMEOUT:
        return 0;
    case OD_VAR_MODE:
        return (int8_t)(uint8_t)v != CIA402_MODE_CSP ? OD_ABORT_VALUE : 0;
    case OD_VAR_FE_WINDOW:
        return v > OD_FE_WINDOW_MAX && v != OD_FE_WINDOW_OFF ? OD_ABORT_VALUE_HIGH : 0;
    case OD_VAR_CYCLE_PERIOD_US:
        return v != 0 && v != app->read(ctx, OD_VAR_CYCLE_US, 0) ? OD_ABORT_VALUE : 0;
    case OD_VAR_CONSUMER:  /* only the host's heartbeat is consumed */
        return (v >> 16) == PROTO_HOST_NODE_ID || (v >> 16) == 0 ? 0 : OD_ABORT_VALUE;
    case OD_VAR_SYNC_OVERFLOW:
        if (app->read(ctx, OD_VAR_CYCLE_PERIOD_US, 0) != 0 ||
            app->read(ctx, OD_VAR_NMT_STATE, 0) == PROTO_STATE_OPERATIONAL) {
            return OD_ABORT_STATE;
        }
        return v == 1u || v > PROTO_SYNC_COUNTER_MAX ? OD_ABORT_VALUE : 0;
    case OD_VAR_TARGET: {
        int32_t t;
        memcpy(&t, &v, sizeof(t));
        return t < PROTO_POSITION_RAW_MIN   ? OD_ABORT_VALUE_LOW
               : t > PROTO_POSITION_RAW_MAX ? OD_ABORT_VALUE_HIGH
                                            : 0;
    }
    case OD_VAR_PDO_COB_ID:
        return check_cob_id(app, ctx, axis, v);
    case OD_VAR_PDO_TYPE:
        if (is_rpdo(axis)) {
            return v <= PROTO_SYNC_COUNTER_MAX || v >= 254u ? 0 : OD_ABORT_VALUE;
        }
        return v >= 1u && v <= PROTO_SYNC_COUNTER_MAX ? 0 : OD_ABORT_VALUE;
    case OD_VAR_PDO_COUNT:
        if (pdo_valid(app, ctx, axis)) {
            return OD_ABORT_UNSUPPORTED;
        }
        return check_mapping(app, ctx, axis, v);
    case OD_VAR_PDO_MAP: {
        if (pdo_valid(app, ctx, pdo) || app->read(ctx, OD_VAR_PDO_COUNT, pdo) != 0) {
            return OD_ABORT_UNSUPPORTED;
        }
        od_var_t mapped;
        int mapped_axis;
        uint8_t bytes;
        return v == 0 ? 0 : od_map_resolve(v, is_rpdo(pdo), &mapped, &mapped_axis, &bytes);
    }
    default:
        return OD_ABORT_READ_ONLY;
    }
}

/* Write a value of the entry's size; returns 0 or the abort code. */
static uint32_t write_value(const od_app_t *app, void *ctx, const od_entry_t *e, int axis,
                            uint32_t v)
{
    if (e->access == A_RO || e->access == A_CONST || e->access == A_RPDO) {
        return OD_ABORT_READ_ONLY;
    }
    const int at = axis + e->joint;
    const uint32_t code = od_check_value(app, ctx, (od_var_t)e->var, at, v);
    return code != 0 ? code : app->write(ctx, (od_var_t)e->var, at, v);
}

int od_tpdo_pack(const od_app_t *app, const void *ctx, const od_pdo_t *pdo, uint8_t data[8])
{
    uint8_t len = 0;
    for (unsigned i = 0; i < pdo->count && i < OD_PDO_MAP_MAX; i++) {
        const uint32_t m = pdo->map[i];
        uint8_t buf[4];
        uint8_t n = 0;
        if (od_read(app, ctx, (uint16_t)(m >> 16), (uint8_t)(m >> 8), buf, sizeof(buf), &n) != 0 ||
            8u * n != (m & 0xFFu) || len + n > 8u) {
            return -1;
        }
        memcpy(&data[len], buf, n);
        len = (uint8_t)(len + n);
    }
    return len;
}

static void put_header(uint8_t resp[8], uint8_t cmd, uint16_t index, uint8_t sub)
{
    memset(resp, 0, 8);
    resp[0] = cmd;
    resp[1] = (uint8_t)(index & 0xFFu);
    resp[2] = (uint8_t)(index >> 8);
    resp[3] = sub;
}

static od_sdo_result_t put_abort(od_sdo_t *sdo, uint8_t resp[8], uint16_t index, uint8_t sub,
                                 uint32_t code)
{
    put_header(resp, 0x80u, index, sub);
    for (int i = 0; i < 4; i++) {
        resp[4 + i] = (uint8_t)(code >> (8 * i));
    }
    sdo->active = false;
    return OD_SDO_ABORTED;
}

void od_sdo_reset(od_sdo_t *sdo)
{
    memset(sdo, 0, sizeof(*sdo));
}

static od_sdo_result_t upload_initiate(od_sdo_t *sdo, const od_app_t *app, const void *ctx,
                                       uint16_t index, uint8_t sub, uint8_t resp[8])
{
    uint8_t buf[32];
    uint8_t len = 0;
    const uint32_t code = od_read(app, ctx, index, sub, buf, sizeof(buf), &len);
    if (code != 0) {
        return put_abort(sdo, resp, index, sub, code);
    }
    if (len <= 4) {  /* expedited, size indicated */
        put_header(resp, (uint8_t)(0x43u | ((4u - len) << 2)), index, sub);
        memcpy(&resp[4], buf, len);
        return OD_SDO_RESPONSE;
    }
    put_header(resp, 0x41u, index, sub);  /* segmented, size indicated */
    resp[4] = len;
    sdo->active = true;
    sdo->toggle = 0;
    sdo->index = index;
    sdo->sub = sub;
    sdo->offset = 0;
    return OD_SDO_RESPONSE;
}

static od_sdo_result_t upload_segment(od_sdo_t *sdo, const od_app_t *app, const void *ctx,
                                      uint8_t cmd, uint8_t resp[8])
{
    if (!sdo->active) {
        return put_abort(sdo, resp, 0, 0, OD_ABORT_COMMAND);
    }
    const uint16_t index = sdo->index;
    const uint8_t sub = sdo->sub;
    const uint8_t toggle = (uint8_t)((cmd >> 4) & 1u);
    if (toggle != sdo->toggle) {
        return put_abort(sdo, resp, index, sub, OD_ABORT_TOGGLE);
    }
    uint8_t buf[32];
    uint8_t len = 0;
    if (od_read(app, ctx, index, sub, buf, sizeof(buf), &len) != 0 || sdo->offset > len) {
        return put_abort(sdo, resp, index, sub, OD_ABORT_COMMAND);
    }
    const uint8_t left = (uint8_t)(len - sdo->offset);
    const uint8_t chunk = left > 7u ? 7u : left;
    const bool last = left <= 7u;
    memset(resp, 0, 8);
    resp[0] = (uint8_t)(((unsigned)toggle << 4) | ((7u - chunk) << 1) | (last ? 1u : 0u));
    memcpy(&resp[1], &buf[sdo->offset], chunk);
    sdo->offset = (uint8_t)(sdo->offset + chunk);
    sdo->toggle ^= 1u;
    if (last) {
        sdo->active = false;
    }
    return OD_SDO_RESPONSE;
}

static od_sdo_result_t download_initiate(od_sdo_t *sdo, const od_app_t *app, void *ctx,
                                         const uint8_t req[8], uint16_t index, uint8_t sub,
                                         uint8_t resp[8])
{
    int axis;
    bool index_exists;
    const od_entry_t *e = lookup(index, sub, &axis, &index_exists);
    if (e == NULL) {
        return put_abort(sdo, resp, index, sub,
                         index_exists ? OD_ABORT_NO_SUB : OD_ABORT_NO_OBJECT);
    }
    if (e->access == A_RO || e->access == A_CONST || e->access == A_RPDO) {
        return put_abort(sdo, resp, index, sub, OD_ABORT_READ_ONLY);
    }
    const bool expedited = (req[0] & 0x02u) != 0;
    const bool size_given = (req[0] & 0x01u) != 0;
    const uint8_t sz = type_size(e->type);
    if (!expedited) {
        const uint32_t total = (uint32_t)req[4] | (uint32_t)req[5] << 8 | (uint32_t)req[6] << 16 |
                               (uint32_t)req[7] << 24;
        return put_abort(sdo, resp, index, sub,
                         size_given && total != sz ? OD_ABORT_LENGTH : OD_ABORT_COMMAND);
    }
    const uint8_t len = size_given ? (uint8_t)(4u - ((req[0] >> 2) & 3u)) : sz;
    if (len > sz) {
        return put_abort(sdo, resp, index, sub, OD_ABORT_LENGTH_HIGH);
    }
    if (len < sz) {
        return put_abort(sdo, resp, index, sub, OD_ABORT_LENGTH_LOW);
    }
    uint32_t v = 0;
    for (uint8_t i = 0; i < sz; i++) {
        v |= (uint32_t)req[4 + i] << (8u * i);
    }
    const uint32_t code = write_value(app, ctx, e, axis, v);
    if (code != 0) {
        return put_abort(sdo, resp, index, sub, code);
    }
    put_header(resp, 0x60u, index, sub);
    return OD_SDO_RESPONSE;
}

od_sdo_result_t od_sdo_request(od_sdo_t *sdo, const od_app_t *app, void *ctx, const uint8_t req[8],
                               uint8_t resp[8])
{
    const uint8_t ccs = (uint8_t)(req[0] >> 5);
    const uint16_t index = (uint16_t)(req[1] | (uint16_t)(req[2] << 8));
    const uint8_t sub = req[3];
    switch (ccs) {
    case 1:
        sdo->active = false;
        return download_initiate(sdo, app, ctx, req, index, sub, resp);
    case 2:
        sdo->active = false;
        return upload_initiate(sdo, app, ctx, index, sub, resp);
    case 3:
        return upload_segment(sdo, app, ctx, req[0], resp);
    case 4:  /* abort from the client: end the transfer, no response */
        sdo->active = false;
        return OD_SDO_SILENT;
    default:  /* 0 download segment (none in progress), 5/6 block, 7 */
        return put_abort(sdo, resp, index, sub, OD_ABORT_COMMAND);
    }
}
