/*
 * drive.h - one axis of the node as a CiA 402 drive: the state machine of
 * cia402.h, its controlword, modes of operation, following error (0x60F4,
 * window 0x6065, time out 0x6066) and statusword, and how the node's own
 * state shows in them. Pure; the node keeps one drive_t per joint and acts on
 * what the calls return (drive_event_t), e.g. sends EMCY 0x8611 when an
 * axis trips; it needs no 402 state of its own.
 *
 * Two ways (drive_config_t.obey, cocontour-node's --cia402 / --no-cia402):
 *  - obey: the controlword drives the state machine. The node follows
 *    setpoints only while every axis is in operation enabled
 *    (drive_enabled()). A node FAULT (quick stop) turns operation enabled
 *    into quick stop active (drive_node_fault()), and enable operation is
 *    refused while it lasts. The following error beyond the window for
 *    longer than the time out, in operation enabled or quick stop active,
 *    trips the axis: fault reaction active (DRIVE_TRIPPED), then fault at
 *    the node's next cycle (drive_step()); fault reset (rising edge of
 *    controlword bit 7) goes to switch on disabled (DRIVE_FAULT_RESET).
 *    Statusword bit 9 (remote) is set.
 *  - not obey: the controlword is stored and read back, nothing else. The
 *    axis shows "operation enabled" while the node is operational and
 *    follows setpoints, "quick stop active" in a node FAULT, "switch on
 *    disabled" otherwise; it never trips (0x60F4 and statusword bit 13 are
 *    still computed).
 * Statusword bit 12 (target followed) is set in operation enabled while the
 * node follows setpoints; bit 13 while the following error is beyond the
 * window.
 */
#ifndef COCONTOUR_DRIVE_H
#define COCONTOUR_DRIVE_H

#include <stdbool.h>
#include <stdint.h>

#include "cia402.h"

#define DRIVE_FE_WINDOW_OFF 0xFFFFFFFFu  /* 0x6065: no following error check */

typedef struct {
    bool obey;                   /* the controlword drives the state machine */
    uint32_t fe_window;          /* 0x6065 default, increments of 5e-7 rad */
    uint16_t fe_timeout_ms;      /* 0x6066 default */
    uint32_t ts_us;              /* one SYNC, for the time out */
} drive_config_t;

/* One axis. Fields are read-only for users; use the functions. */
typedef struct {
    drive_config_t config;
    cia402_state_t state;
    uint16_t controlword;        /* 0x6040, last written */
    int8_t mode;                 /* 0x6060 */
    uint32_t fe_window;          /* 0x6065, increments */
    uint16_t fe_timeout_ms;      /* 0x6066 */
    int32_t fe_actual;           /* 0x60F4, demand - actual at the last SYNC */
    uint64_t fe_beyond_us;       /* time |fe_actual| has been beyond the window */
} drive_t;

/* What the node must act on after a call. */
typedef enum {
    DRIVE_NO_EVENT = 0,
    DRIVE_TRIPPED,      /* following error: fault reaction active now (EMCY 0x8611) */
    DRIVE_FAULT_RESET,  /* the axis left fault (the error register changes) */
} drive_event_t;

/* Configure, then both resets below. */
void drive_init(drive_t *d, const drive_config_t *config);

/* Reset node: modes of operation 8 (csp), 0x6065 and 0x6066 their defaults. */
void drive_reset_application(drive_t *d);

/* Reset communication: switch on disabled, controlword 0, no following error. */
void drive_reset(drive_t *d);

/* A controlword (0x6040 by SDO, or RPDO2). node_fault: the node is in
 * FAULT (quick stop), which refuses enable operation. */
drive_event_t drive_controlword(drive_t *d, uint16_t cw, bool node_fault);

/* The node is in FAULT: operation enabled becomes quick stop active (obey). */
void drive_node_fault(drive_t *d);

/* The node's cycle: fault reaction active becomes fault. */
static inline void drive_step(drive_t *d)
{
    d->state = cia402_step(d->state);
}

/*
 * At a SYNC: demand_rad (the setpoint acting over the sample) minus
 * actual_rad (the position sampled at the SYNC) becomes 0x60F4; beyond the
 * window for longer than the time out it trips the axis (obey only).
 */
drive_event_t drive_following_error(drive_t *d, double demand_rad, double actual_rad);

/* The axis lets the node follow setpoints: in operation enabled, or not obeying. */
static inline bool drive_enabled(const drive_t *d)
{
    return !d->config.obey || d->state == CIA402_OPERATION_ENABLED;
}

/* The axis is in fault reaction active or fault (error register bit 5). */
static inline bool drive_faulted(const drive_t *d)
{
    return d->config.obey && (d->state == CIA402_FAULT_REACTION_ACTIVE || d->state == CIA402_FAULT);
}

/* 0x6041. node_fault: the node is in FAULT; operational: NMT operational;
 * following: the node follows setpoints (no FAULT, every axis enabled). */
uint16_t drive_statusword(const drive_t *d, bool node_fault, bool operational, bool following);

/* Parameters written by SDO (od.h checks the ranges): 0x6060, 0x6065, 0x6066. */
void drive_set_mode(drive_t *d, int8_t mode);
void drive_set_fe_window(drive_t *d, uint32_t window);
void drive_set_fe_timeout(drive_t *d, uint16_t timeout_ms);

#endif /* COCONTOUR_DRIVE_H */
