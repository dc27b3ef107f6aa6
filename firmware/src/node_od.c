/*
 * node_od.c - od.h's application side on a node_t (node_od.h): each
 * od_var_t is a field of the node, its drives or its servos, in the
 * dictionary's units. Part of the node: it reads node_t's fields, which are
 * private to node.c and this file; writes go through node.h and drive.h.
 */
#include "node_od.h"

#include "node.h"
#include "node_priv.h"

#include <float.h>
#include <string.h>

_Static_assert(sizeof(float) == sizeof(uint32_t) && FLT_MANT_DIG == 24 && FLT_MAX_EXP == 128,
               "REAL32 objects are IEEE 754 single precision");

static uint32_t saturate_u16(uint32_t v)
{
    return v > 0xFFFFu ? 0xFFFFu : v;
}

/* A REAL32 object's bits: the node's double, rounded to the nearest float. */
static uint32_t real32_bits(double v)
{
    const float f = (float)v;
    uint32_t bits;
    memcpy(&bits, &f, sizeof(bits));
    return bits;
}

/* The PDO of a PDO variable's axis, kept in range (od.c passes 0..3). */
static int pdo_of(int axis)
{
    return axis >= 0 && axis < OD_PDOS ? axis : 0;
}

/* The axis of a CiA 402 variable, kept in range (a PDO variable's is not one). */
static int axis_of(int axis)
{
    return axis >= 0 && axis < NODE_JOINTS ? axis : 0;
}

static uint32_t node_od_read(const void *ctx, od_var_t var, int at)
{
    const node_t *n = ctx;
    const int axis = var >= OD_VAR_PDO_COB_ID ? at : axis_of(at);
    const drive_t *d = &n->axis[axis_of(at)];
    switch (var) {
    case OD_VAR_NODE_ID:
        return n->config.node_id;
    case OD_VAR_CYCLE_US:
        return n->config.ts_us;
    case OD_VAR_CYCLE_PERIOD_US:
        return n->cycle_period_us;
    case OD_VAR_SYNC_OVERFLOW:
        return n->sync_overflow;
    case OD_VAR_CONSUMER:
        return n->consumer_entry;
    case OD_VAR_ERROR_REGISTER:
        return n->error_register;
    case OD_VAR_HEARTBEAT_MS:
        return n->heartbeat_ms;
    case OD_VAR_FEEDBACK_POSITION:
        return (uint32_t)n->feedback_raw[axis];
    case OD_VAR_FEEDBACK_BYTE:
        return n->feedback_byte;
    case OD_VAR_SETPOINT_POSITION:
        return (uint32_t)n->setpoint_raw[axis];
    case OD_VAR_SETPOINT_COUNTER:
        return n->setpoint_counter;
    case OD_VAR_SETPOINT_CRC:
        return n->setpoint_crc;
    case OD_VAR_NMT_STATE:
        return n->nmt_state;
    case OD_VAR_REJECTED:
        return saturate_u16(n->rejected_since_start);
    case OD_VAR_MISSED:
        return saturate_u16(n->missed_since_start);
    case OD_VAR_LAST_EMCY:
        return n->last_emcy_code;
    case OD_VAR_CONTROLWORD:
        return d->controlword;
    case OD_VAR_STATUSWORD:
        return node_statusword(n, axis);
    case OD_VAR_MODE:
        return (uint32_t)(uint8_t)d->mode;
    case OD_VAR_POSITION_ACTUAL:
        return (uint32_t)od_increments(n->actual_rad[axis]);
    case OD_VAR_FE_WINDOW:
        return d->fe_window;
    case OD_VAR_FE_TIMEOUT:
        return d->fe_timeout_ms;
    case OD_VAR_VELOCITY_ACTUAL:
        return (uint32_t)od_increments_per_s(n->servo[axis].velocity_rad_s);
    case OD_VAR_TARGET:
        return (uint32_t)n->target_raw[axis];
    case OD_VAR_FE_ACTUAL:
        return (uint32_t)d->fe_actual;
    case OD_VAR_KP:
        return real32_bits(n->config.kp_per_s);
    case OD_VAR_KV:
        return real32_bits(n->config.kv_per_s);
    case OD_VAR_TS:
        return real32_bits((double)n->config.ts_us * 1e-6);
    case OD_VAR_PDO_COB_ID:
        return n->pdo[pdo_of(axis)].cob_id;
    case OD_VAR_PDO_TYPE:
        return n->pdo[pdo_of(axis)].type;
    case OD_VAR_PDO_COUNT:
        return n->pdo[pdo_of(axis)].count;
    case OD_VAR_PDO_MAP:
        return n->pdo[pdo_of(axis / (int)OD_PDO_MAP_MAX)].map[axis % (int)OD_PDO_MAP_MAX];
    case OD_VAR_COUNT:
    default:
        return 0;
    }
}

static uint32_t node_od_write(void *ctx, od_var_t var, int at, uint32_t value)
{
    node_t *n = ctx;
    const int axis = var >= OD_VAR_PDO_COB_ID ? at : axis_of(at);
    drive_t *d = &n->axis[axis_of(at)];
    int32_t target;
    switch (var) {
    case OD_VAR_CYCLE_PERIOD_US:
        n->cycle_period_us = value;
        return 0;
    case OD_VAR_SYNC_OVERFLOW:
        n->sync_overflow = (uint8_t)value;
        return 0;
    case OD_VAR_CONSUMER:  /* the consumer's timeout follows it (node.h) */
        n->consumer_entry = value;
        n->config.host_timeout_ms = (value >> 16) == PROTO_HOST_NODE_ID ? value & 0xFFFFu : 0u;
        return 0;
    case OD_VAR_TARGET:
        memcpy(&target, &value, sizeof(target));
        return node_target_by_sdo(n, axis, target);
    case OD_VAR_PDO_COB_ID:
        n->pdo[pdo_of(axis)].cob_id = value;
        return 0;
    case OD_VAR_PDO_TYPE:
        n->pdo[pdo_of(axis)].type = (uint8_t)value;
        if (pdo_of(axis) >= OD_TPDO1) {  /* the next one after that many SYNCs */
            n->tpdo_syncs_left[pdo_of(axis) - OD_TPDO1] = value;
        }
        return 0;
    case OD_VAR_PDO_COUNT:
        n->pdo[pdo_of(axis)].count = (uint8_t)value;
        return 0;
    case OD_VAR_PDO_MAP:
        n->pdo[pdo_of(axis / (int)OD_PDO_MAP_MAX)].map[axis % (int)OD_PDO_MAP_MAX] = value;
        return 0;
    case OD_VAR_HEARTBEAT_MS:
        n->heartbeat_ms = value;
        n->heartbeat_armed = false;  /* the next node_process() starts the period */
        return 0;
    case OD_VAR_CONTROLWORD:
        node_controlword(n, axis, (uint16_t)value);
        return 0;
    case OD_VAR_MODE:
        drive_set_mode(d, (int8_t)(uint8_t)value);
        return 0;
    case OD_VAR_FE_WINDOW:
        drive_set_fe_window(d, value);
        return 0;
    case OD_VAR_FE_TIMEOUT:
        drive_set_fe_timeout(d, (uint16_t)value);
        return 0;
    default:
        return OD_ABORT_READ_ONLY;
    }
}

const od_app_t node_od_app = {
    .read = node_od_read,
    .write = node_od_write,
};
