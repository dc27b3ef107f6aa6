/*
 * cia402.h - the CiA 402 drive state machine of one axis (CiA 402-2,
 * "device control"), pure: the controlword and the drive's conditions in,
 * the state and the statusword out. drive.h wraps one per axis.
 *
 * States and their statusword bits (mask 0x6F; bit 9 "remote" is added by
 * the caller when the controlword is obeyed, bit 12 in operation enabled):
 *
 *   switch on disabled      0x40    controlword "shutdown" (xxxx x110)  -> ready to switch on
 *   ready to switch on      0x21    "switch on" (xxxx 0111)             -> switched on
 *                                   "enable operation" (xxxx 1111)      -> operation enabled (3+4)
 *   switched on             0x23    "enable operation"                  -> operation enabled
 *                                   "shutdown"                          -> ready to switch on
 *   operation enabled       0x27    "disable operation" (xxxx 0111)     -> switched on
 *                                   "shutdown"                          -> ready to switch on
 *                                   "quick stop" (xxxx x01x)            -> quick stop active
 *   quick stop active       0x07    "enable operation"                  -> operation enabled
 *                                   (quick stop option code 6: stay in
 *                                   quick stop active until told)
 *   fault reaction active   0x0F    (the node's next cycle)             -> fault
 *   fault                   0x08    fault reset: rising edge of bit 7   -> switch on disabled
 *
 * From every state but fault reaction active and fault, "disable voltage"
 * (xxxx xx0x) goes to switch on disabled, and "quick stop" outside
 * operation enabled too. Bit 7 set masks every other command (CiA 402:
 * fault reset has priority). A fault (cia402_fault()) goes to fault
 * reaction active from any state but fault.
 */
#ifndef COCONTOUR_CIA402_H
#define COCONTOUR_CIA402_H

#include <stdbool.h>
#include <stdint.h>

typedef enum {
    CIA402_SWITCH_ON_DISABLED = 0,
    CIA402_READY_TO_SWITCH_ON,
    CIA402_SWITCHED_ON,
    CIA402_OPERATION_ENABLED,
    CIA402_QUICK_STOP_ACTIVE,
    CIA402_FAULT_REACTION_ACTIVE,
    CIA402_FAULT,
} cia402_state_t;

/* statusword bits */
#define CIA402_SW_READY_TO_SWITCH_ON 0x0001u
#define CIA402_SW_SWITCHED_ON 0x0002u
#define CIA402_SW_OPERATION_ENABLED 0x0004u
#define CIA402_SW_FAULT 0x0008u
#define CIA402_SW_VOLTAGE_ENABLED 0x0010u
#define CIA402_SW_QUICK_STOP 0x0020u        /* 0 = quick stop active */
#define CIA402_SW_SWITCH_ON_DISABLED 0x0040u
#define CIA402_SW_REMOTE 0x0200u
#define CIA402_SW_TARGET_FOLLOWED 0x1000u   /* csp: the drive follows the target */
#define CIA402_SW_FOLLOWING_ERROR 0x2000u

/* controlword bits */
#define CIA402_CW_FAULT_RESET 0x0080u

#define CIA402_MODE_CSP 8                    /* cyclic synchronous position */
#define CIA402_SUPPORTED_MODES 0x00000080u   /* 0x6502: bit 7 csp */

/* The state after controlword cw (previous controlword prev_cw). */
cia402_state_t cia402_on_controlword(cia402_state_t s, uint16_t prev_cw, uint16_t cw);

/* A fault: fault reaction active, unless already in fault. */
cia402_state_t cia402_fault(cia402_state_t s);

/* The node's cycle after a fault reaction: fault reaction active -> fault. */
cia402_state_t cia402_step(cia402_state_t s);

/* The statusword bits of the state (without remote, target, following error). */
uint16_t cia402_statusword(cia402_state_t s);

/* True in the states where the drive holds torque: switched on .. quick stop. */
static inline bool cia402_follows(cia402_state_t s)
{
    return s == CIA402_OPERATION_ENABLED;
}

#endif /* COCONTOUR_CIA402_H */
