/*
 * cia402.c - the CiA 402 drive state machine; see cia402.h.
 */
#include "cia402.h"

/* Commands (CiA 402-2 table "device control commands"), bits 0..3 and 7. */
static bool is_shutdown(uint16_t cw)
{
    return (cw & 0x0087u) == 0x0006u;
}

static bool is_switch_on(uint16_t cw)
{
    return (cw & 0x008Fu) == 0x0007u;   /* also "disable operation" */
}

static bool is_enable_operation(uint16_t cw)
{
    return (cw & 0x008Fu) == 0x000Fu;
}

static bool is_disable_voltage(uint16_t cw)
{
    return (cw & 0x0082u) == 0x0000u;
}

static bool is_quick_stop(uint16_t cw)
{
    return (cw & 0x0086u) == 0x0002u;
}

cia402_state_t cia402_on_controlword(cia402_state_t s, uint16_t prev_cw, uint16_t cw)
{
    if (s == CIA402_FAULT_REACTION_ACTIVE) {
        return s;
    }
    if (s == CIA402_FAULT) {
        const bool rising =
            (cw & CIA402_CW_FAULT_RESET) != 0 && (prev_cw & CIA402_CW_FAULT_RESET) == 0;
        return rising ? CIA402_SWITCH_ON_DISABLED : s;
    }
    if (cw & CIA402_CW_FAULT_RESET) {
        return s;  /* no fault to reset: the command is masked */
    }
    if (is_disable_voltage(cw)) {
        return CIA402_SWITCH_ON_DISABLED;
    }
    switch (s) {
    case CIA402_SWITCH_ON_DISABLED:
        return is_shutdown(cw) ? CIA402_READY_TO_SWITCH_ON : s;
    case CIA402_READY_TO_SWITCH_ON:
        if (is_quick_stop(cw)) {
            return CIA402_SWITCH_ON_DISABLED;
        }
        if (is_switch_on(cw)) {
            return CIA402_SWITCHED_ON;
        }
        return is_enable_operation(cw) ? CIA402_OPERATION_ENABLED : s;
    case CIA402_SWITCHED_ON:
        if (is_quick_stop(cw)) {
            return CIA402_SWITCH_ON_DISABLED;
        }
        if (is_shutdown(cw)) {
            return CIA402_READY_TO_SWITCH_ON;
        }
        return is_enable_operation(cw) ? CIA402_OPERATION_ENABLED : s;
    case CIA402_OPERATION_ENABLED:
        if (is_quick_stop(cw)) {
            return CIA402_QUICK_STOP_ACTIVE;
        }
        if (is_shutdown(cw)) {
            return CIA402_READY_TO_SWITCH_ON;
        }
        return is_switch_on(cw) ? CIA402_SWITCHED_ON : s;
    case CIA402_QUICK_STOP_ACTIVE:
        return is_enable_operation(cw) ? CIA402_OPERATION_ENABLED : s;
    default:
        return CIA402_SWITCH_ON_DISABLED;
    }
}

cia402_state_t cia402_fault(cia402_state_t s)
{
    return s == CIA402_FAULT ? s : CIA402_FAULT_REACTION_ACTIVE;
}

cia402_state_t cia402_step(cia402_state_t s)
{
    return s == CIA402_FAULT_REACTION_ACTIVE ? CIA402_FAULT : s;
}

uint16_t cia402_statusword(cia402_state_t s)
{
    switch (s) {
    case CIA402_SWITCH_ON_DISABLED:
        return CIA402_SW_SWITCH_ON_DISABLED;
    case CIA402_READY_TO_SWITCH_ON:
        return CIA402_SW_QUICK_STOP | CIA402_SW_READY_TO_SWITCH_ON;
    case CIA402_SWITCHED_ON:
        return CIA402_SW_QUICK_STOP | CIA402_SW_SWITCHED_ON | CIA402_SW_READY_TO_SWITCH_ON |
               CIA402_SW_VOLTAGE_ENABLED;
    case CIA402_OPERATION_ENABLED:
        return CIA402_SW_QUICK_STOP | CIA402_SW_OPERATION_ENABLED | CIA402_SW_SWITCHED_ON |
               CIA402_SW_READY_TO_SWITCH_ON | CIA402_SW_VOLTAGE_ENABLED;
    case CIA402_QUICK_STOP_ACTIVE:
        return CIA402_SW_OPERATION_ENABLED | CIA402_SW_SWITCHED_ON | CIA402_SW_READY_TO_SWITCH_ON |
               CIA402_SW_VOLTAGE_ENABLED;
    case CIA402_FAULT_REACTION_ACTIVE:
        return CIA402_SW_FAULT | CIA402_SW_OPERATION_ENABLED | CIA402_SW_SWITCHED_ON |
               CIA402_SW_READY_TO_SWITCH_ON | CIA402_SW_VOLTAGE_ENABLED;
    case CIA402_FAULT:
    default:
        return CIA402_SW_FAULT;
    }
}
