/*
 * test_drive.c - one axis as a CiA 402 drive (drive.h) by itself: what each
 * call returns to the node (trips, fault resets), the following error's
 * time out counted in SYNCs, enable operation refused in a node FAULT, and
 * the statusword with and without obeying the controlword. The node with
 * its drives, by SDO and RPDO2: test_od.c.
 */
#include <string.h>

#include "check.h"
#include "drive.h"
#include "proto.h"

static drive_t axis_with(bool obey, uint32_t window, uint16_t timeout_ms)
{
    const drive_config_t c = {
        .obey = obey, .fe_window = window, .fe_timeout_ms = timeout_ms, .ts_us = 1000u};
    drive_t d;
    memset(&d, 0, sizeof(d));
    drive_init(&d, &c);
    return d;
}

static void enable(drive_t *d)
{
    CHECK_EQ(drive_controlword(d, 0x06, false), DRIVE_NO_EVENT);
    CHECK_EQ(drive_controlword(d, 0x0F, false), DRIVE_NO_EVENT);
    CHECK_EQ(d->state, CIA402_OPERATION_ENABLED);
}

static void test_drive_trip(void)
{
    /* window 100 increments (50 urad), time out 5 ms = 5 SYNCs of 1 ms */
    drive_t d = axis_with(true, 100u, 5u);
    CHECK_EQ(d.mode, CIA402_MODE_CSP);
    CHECK(!drive_enabled(&d) && !drive_faulted(&d));
    enable(&d);
    CHECK(drive_enabled(&d));
    const double beyond = 101 * PROTO_POSITION_RAD_PER_LSB;
    /* beyond for 5 ms is not longer than 5 ms; the 6th SYNC trips */
    for (int k = 1; k <= 5; k++) {
        CHECK_EQ(drive_following_error(&d, 0.3 + beyond, 0.3), DRIVE_NO_EVENT);
    }
    CHECK_EQ(d.fe_actual, 101);
    CHECK(drive_statusword(&d, false, true, true) & CIA402_SW_FOLLOWING_ERROR);
    CHECK_EQ(drive_following_error(&d, 0.3 + beyond, 0.3), DRIVE_TRIPPED);
    CHECK_EQ(d.state, CIA402_FAULT_REACTION_ACTIVE);
    CHECK(drive_faulted(&d) && !drive_enabled(&d));
    drive_step(&d);
    CHECK_EQ(d.state, CIA402_FAULT);
    CHECK_EQ(drive_statusword(&d, false, true, false), 0x2208);  /* fault, remote, beyond */
    /* a fault trips once: in fault the error goes on, no second event */
    CHECK_EQ(drive_following_error(&d, 0.3 + beyond, 0.3), DRIVE_NO_EVENT);
    /* fault reset: the rising edge of bit 7 */
    CHECK_EQ(drive_controlword(&d, 0x00, false), DRIVE_NO_EVENT);
    CHECK_EQ(drive_controlword(&d, 0x80, false), DRIVE_FAULT_RESET);
    CHECK_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    CHECK_EQ(drive_controlword(&d, 0x80, false), DRIVE_NO_EVENT);

    /* back within the window before the time out: the count starts again */
    d = axis_with(true, 100u, 5u);
    enable(&d);
    for (int k = 0; k < 5; k++) {
        CHECK_EQ(drive_following_error(&d, beyond, 0.0), DRIVE_NO_EVENT);
    }
    CHECK_EQ(drive_following_error(&d, 100 * PROTO_POSITION_RAD_PER_LSB, 0.0), DRIVE_NO_EVENT);
    CHECK_EQ(d.fe_beyond_us, 0);
    for (int k = 0; k < 5; k++) {
        CHECK_EQ(drive_following_error(&d, -beyond, 0.0), DRIVE_NO_EVENT);
    }
    CHECK_EQ(d.fe_actual, -101);
    CHECK_EQ(drive_following_error(&d, -beyond, 0.0), DRIVE_TRIPPED);

    /* not enabled, off, or not obeying: never trips */
    d = axis_with(true, 100u, 0u);
    CHECK_EQ(drive_following_error(&d, 1.0, 0.0), DRIVE_NO_EVENT);
    d = axis_with(true, DRIVE_FE_WINDOW_OFF, 0u);
    enable(&d);
    CHECK_EQ(drive_following_error(&d, 1.0, 0.0), DRIVE_NO_EVENT);
    CHECK_EQ(d.fe_actual, 2000000);
    CHECK(!(drive_statusword(&d, false, true, true) & CIA402_SW_FOLLOWING_ERROR));
    d = axis_with(false, 100u, 0u);
    for (int k = 0; k < 10; k++) {
        CHECK_EQ(drive_following_error(&d, 1.0, 0.0), DRIVE_NO_EVENT);
    }
    CHECK(drive_statusword(&d, false, true, true) & CIA402_SW_FOLLOWING_ERROR);
    /* 0x60F4 saturates at the int32 range */
    CHECK_EQ(drive_following_error(&d, 2000.0, 0.0), DRIVE_NO_EVENT);
    CHECK_EQ(d.fe_actual, INT32_MAX);
    CHECK_EQ(drive_following_error(&d, -2000.0, 0.0), DRIVE_NO_EVENT);
    CHECK_EQ(d.fe_actual, INT32_MIN);
}

static void test_drive_node_fault(void)
{
    drive_t d = axis_with(true, 100u, 5u);
    enable(&d);
    drive_node_fault(&d);
    CHECK_EQ(d.state, CIA402_QUICK_STOP_ACTIVE);
    CHECK(!drive_enabled(&d));
    /* enable operation refused while the node is in FAULT, taken after */
    CHECK_EQ(drive_controlword(&d, 0x0F, true), DRIVE_NO_EVENT);
    CHECK_EQ(d.state, CIA402_QUICK_STOP_ACTIVE);
    CHECK_EQ(drive_controlword(&d, 0x0F, false), DRIVE_NO_EVENT);
    CHECK_EQ(d.state, CIA402_OPERATION_ENABLED);
    /* without obeying: the controlword is kept, the state never moves */
    d = axis_with(false, 100u, 5u);
    CHECK_EQ(drive_controlword(&d, 0x0F, false), DRIVE_NO_EVENT);
    CHECK_EQ(d.controlword, 0x0F);
    CHECK_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    drive_node_fault(&d);
    CHECK_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    CHECK(drive_enabled(&d) && !drive_faulted(&d));
}

static void test_drive_statusword(void)
{
    /* not obeying: the node's state shows (README, "With --no-cia402") */
    drive_t d = axis_with(false, 100u, 5u);
    CHECK_EQ(drive_statusword(&d, false, true, true), 0x1037);
    CHECK_EQ(drive_statusword(&d, false, true, false), 0x0037);
    CHECK_EQ(drive_statusword(&d, true, true, false), 0x0017);
    CHECK_EQ(drive_statusword(&d, false, false, false), 0x0040);
    /* obeying: its own state, remote */
    d = axis_with(true, 100u, 5u);
    CHECK_EQ(drive_statusword(&d, false, true, false), 0x0240);
    enable(&d);
    CHECK_EQ(drive_statusword(&d, false, true, true), 0x1237);
    CHECK_EQ(drive_statusword(&d, false, true, false), 0x0237);
    /* the resets */
    drive_set_fe_window(&d, 7u);
    drive_set_fe_timeout(&d, 9u);
    drive_reset(&d);
    CHECK_EQ(d.state, CIA402_SWITCH_ON_DISABLED);
    CHECK_EQ(d.controlword, 0);
    CHECK(d.fe_window == 7u && d.fe_timeout_ms == 9u);  /* kept over reset communication */
    drive_reset_application(&d);
    CHECK(d.fe_window == 100u && d.fe_timeout_ms == 5u && d.mode == CIA402_MODE_CSP);
}

void test_drive(void)
{
    test_drive_trip();
    test_drive_node_fault();
    test_drive_statusword();
}
