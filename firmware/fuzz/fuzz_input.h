/*
 * fuzz_input.h - the input format of fuzz_node.c, shared with the seed
 * generator make_seeds.c. An input is a short configuration, then records
 * until the input ends (a record cut short by the end is dropped).
 *
 * Configuration, 4 bytes (all zero = the defaults of cocontour-node):
 *   c0  node id = 1 + c0 % 3
 *   c1  max_missed = (c1 + 20) % 25   (0 = off)
 *   c2  bits 0-1 heartbeat ms {100, 0, 1, 65535}, bits 2-3 host timeout ms
 *       {500, 0, 1, 65535}, bits 4-5 Ts us {1000, 250, 2000, 1000000}, bits 6-7
 *       gains Kp/Kv {25/150 overdamped, 100/225 underdamped (zeta 0.75),
 *       25/100 critically damped, 100/400 stiff}; gains and Ts the node
 *       refuses (servo.h: 100/225 at 2 ms, 100/400 at 2 ms, any at 1 s)
 *       are checked to be refused, then run at the defaults
 *   c3  bits 0-1 accel limit rad/s^2 {0.63, 1e-3, 100, 1e9}, bits 2-3 vel
 *       limit rad/s {0 (none), 0.5, 0.01, 10}
 *
 * Record: one op byte, low nibble the op (mod FUZZ_OP_COUNT), high nibble
 * p, then the op's bytes:
 *   RAW       id lo, id hi, len (mod 65), data[min(len, 8)]; flags = p
 *   NMT       cmd, node: cmd = p & 8 ? cmd : {start, stop, pre-op,
 *             reset node, reset comm}[cmd % 5]; node = {all, own, own, node}[p & 3]
 *   SYNC      p < 15: the host's next counter after skipping p (p > 0: lost
 *             SYNCs); p = 15: one more byte, the counter as is
 *   SETPOINT  j1 (int24 LE), j2 (int24 LE); counter = the next one unless
 *             p & 1 (then one more byte, the counter); p & 2: CRC corrupted;
 *             p & 4: CRC of another node's COB-ID. Also resets the plan below.
 *   PLAN      d1, d2 (int8): the plan's second differences, in quanta times
 *             (p + 1); one setpoint for the next counter
 *   HOST_HB   p = 0: state operational; else one more byte, the state
 *   TIME      t lo, t hi: the clock advances by t << (p % 12) us, then
 *             node_process()
 *   CYCLE     d1, d2 (int8): p + 1 cycles of PLAN (quanta), SYNC, Ts later
 *   SILENT    p + 1 SYNCs without setpoints, Ts apart
 *   ID_RAW    len (mod 65), flags, data[min(len, 8)]; id = a list of ids
 *             that matter to this node, indexed by p
 *   PROCESS   node_process() now
 *   SDO       sel, sub, d0..d3: an SDO request to this node: command byte
 *             from a list by p (p = 15: sel itself), index from a list of
 *             the dictionary's (and a few missing) by sel % 32, sub = sub % 8
 *             unless that is 7 (then sub as is), data d0..d3
 *   CONTROLWORD c lo, c hi: p bit 0 axis, bit 1 by RPDO2 (the other axis
 *             keeps its controlword) else by SDO, bit 2 a state command
 *             from a list by c lo, else the raw value
 *
 * Configuration c3 bit 4: --cia402; bit 5: following error window 20
 * increments, time out 0 ms (reaches the following error fault).
 */
#ifndef COCONTOUR_FUZZ_INPUT_H
#define COCONTOUR_FUZZ_INPUT_H

#define FUZZ_CONFIG_LEN 4

enum fuzz_op {
    FUZZ_OP_RAW = 0,
    FUZZ_OP_NMT,
    FUZZ_OP_SYNC,
    FUZZ_OP_SETPOINT,
    FUZZ_OP_PLAN,
    FUZZ_OP_HOST_HB,
    FUZZ_OP_TIME,
    FUZZ_OP_CYCLE,
    FUZZ_OP_SILENT,
    FUZZ_OP_ID_RAW,
    FUZZ_OP_PROCESS,
    FUZZ_OP_SDO,
    FUZZ_OP_CONTROLWORD,
    FUZZ_OP_COUNT
};

/* op byte of a record */
#define FUZZ_REC(op, p) ((unsigned char)(((unsigned)(p) << 4) | (unsigned)(op)))

#endif /* COCONTOUR_FUZZ_INPUT_H */
