/*
 * drive.c - one axis as a CiA 402 drive; see drive.h.
 */
#include "drive.h"

#include <math.h>

#include "proto.h"

#define US_PER_MS 1000u

void drive_init(drive_t *d, const drive_config_t *config)
{
    d->config = *config;
    drive_reset_application(d);
    drive_reset(d);
}

void drive_reset_application(drive_t *d)
{
    d->mode = CIA402_MODE_CSP;
    d->fe_window = d->config.fe_window;
    d->fe_timeout_ms = d->config.fe_timeout_ms;
}

void drive_reset(drive_t *d)
{
    d->state = CIA402_SWITCH_ON_DISABLED;
    d->controlword = 0;
    d->fe_actual = 0;
    d->fe_beyond_us = 0;
}

drive_event_t drive_controlword(drive_t *d, uint16_t cw, bool node_fault)
{
    const uint16_t prev = d->controlword;
    d->controlword = cw;
    if (!d->config.obey) {
        return DRIVE_NO_EVENT;  /* kept for reading back; the axis follows the node */
    }
    const cia402_state_t before = d->state;
    cia402_state_t next = cia402_on_controlword(before, prev, cw);
    if (next == CIA402_OPERATION_ENABLED && node_fault) {
        next = before;  /* not while the node is in FAULT (quick stop) */
    }
    d->state = next;
    if (next == before) {
        return DRIVE_NO_EVENT;
    }
    d->fe_beyond_us = 0;
    return before == CIA402_FAULT ? DRIVE_FAULT_RESET : DRIVE_NO_EVENT;
}

void drive_node_fault(drive_t *d)
{
    if (d->config.obey && d->state == CIA402_OPERATION_ENABLED) {
        d->state = CIA402_QUICK_STOP_ACTIVE;
    }
}

static bool fe_beyond(const drive_t *d)
{
    if (d->fe_window == DRIVE_FE_WINDOW_OFF) {
        return false;
    }
    const int64_t fe = d->fe_actual;
    return (fe < 0 ? -fe : fe) > (int64_t)d->fe_window;
}

drive_event_t drive_following_error(drive_t *d, double demand_rad, double actual_rad)
{
    const double fe = (demand_rad - actual_rad) / PROTO_POSITION_RAD_PER_LSB;
    d->fe_actual = fe >= 2147483647.0    ? INT32_MAX
                   : fe <= -2147483648.0 ? INT32_MIN
                                         : (int32_t)lround(fe);
    if (!fe_beyond(d)) {
        d->fe_beyond_us = 0;
        return DRIVE_NO_EVENT;
    }
    const uint32_t ts_us = d->config.ts_us;
    if (d->fe_beyond_us < UINT64_MAX - ts_us) {
        d->fe_beyond_us += ts_us;
    }
    const bool enabled =
        d->state == CIA402_OPERATION_ENABLED || d->state == CIA402_QUICK_STOP_ACTIVE;
    if (!d->config.obey || !enabled || d->fe_beyond_us <= (uint64_t)d->fe_timeout_ms * US_PER_MS) {
        return DRIVE_NO_EVENT;
    }
    d->state = cia402_fault(d->state);
    return DRIVE_TRIPPED;
}

/* The state the axis shows: its own when obeying, else the node's. */
static cia402_state_t shown_state(const drive_t *d, bool node_fault, bool operational)
{
    if (d->config.obey) {
        return d->state;
    }
    if (node_fault) {
        return CIA402_QUICK_STOP_ACTIVE;
    }
    return operational ? CIA402_OPERATION_ENABLED : CIA402_SWITCH_ON_DISABLED;
}

uint16_t drive_statusword(const drive_t *d, bool node_fault, bool operational, bool following)
{
    const cia402_state_t st = shown_state(d, node_fault, operational);
    uint16_t sw = cia402_statusword(st);
    if (d->config.obey) {
        sw |= CIA402_SW_REMOTE;
    }
    if (st == CIA402_OPERATION_ENABLED && following) {
        sw |= CIA402_SW_TARGET_FOLLOWED;
    }
    if (fe_beyond(d)) {
        sw |= CIA402_SW_FOLLOWING_ERROR;
    }
    return sw;
}

void drive_set_mode(drive_t *d, int8_t mode)
{
    d->mode = mode;
}

void drive_set_fe_window(drive_t *d, uint32_t window)
{
    d->fe_window = window;
}

void drive_set_fe_timeout(drive_t *d, uint16_t timeout_ms)
{
    d->fe_timeout_ms = timeout_ms;
}
