/*
 * make_seeds.c - writes the hand-made starting corpus of fuzz_node.c
 * (format in fuzz_input.h): valid runs the fuzzer can mutate from.
 *
 *   make-seeds DIR     writes DIR/seed-*.bin (DIR must exist)
 *
 *   plan       host heartbeat, NMT start, 600 cycles of a valid plan at the
 *              acceleration limit, heartbeats and host heartbeats between
 *   limit      a plan, then a jump: refused (LIMIT), a run of refusals,
 *              quick stop, NMT start, the plan again
 *   timeout    25 SYNCs without setpoints: quick stop; NMT start; more
 *   host-lost  the host heartbeat stops: FAULT; it comes back; NMT start
 *   malformed  every kind of frame the node must not act on, between cycles
 *   resets     stop, pre-operational, reset communication, reset node
 *   vel-limit  0.5 rad/s limit, a plan that cruises at it and lost frames
 *   config-a   node 2, Ts 250 us, underdamped gains, max_missed off, 1 ms heartbeat
 *   config-b   node 3, stiff gains, 100 rad/s^2
 *   sdo        reads of every index in the harness's list, writes, bad
 *              requests, a segmented upload (the device name), aborts
 *   cia402     --cia402: both axes to operation enabled by SDO and RPDO2,
 *              a plan, quick stop, a timeout, re-enable, disable
 *   following  --cia402 with a tight following error window: a plan trips
 *              the fault (EMCY 0x8611), fault reset, enable again
 *   csp        RPDO1 remapped to 0x607A/0x687A and TPDO1 to 0x6064/0x6864
 *              by the CiA 301 procedure, 0x1019 = 0, a ramp of targets
 *              with SYNCs without a counter, a step beyond the limits
 */
#include <stdbool.h>
#include <stdio.h>
#include <string.h>

#include "fuzz_input.h"

typedef struct {
    unsigned char b[65536];
    size_t len;
} seed_t;

static void put(seed_t *s, unsigned char c)
{
    if (s->len < sizeof(s->b)) {
        s->b[s->len++] = c;
    }
}

static void config(seed_t *s, unsigned char c0, unsigned char c1, unsigned char c2,
                   unsigned char c3)
{
    s->len = 0;
    put(s, c0);
    put(s, c1);
    put(s, c2);
    put(s, c3);
}

static void rec(seed_t *s, enum fuzz_op op, unsigned p)
{
    put(s, FUZZ_REC(op, p));
}

static void host_hb(seed_t *s)
{
    rec(s, FUZZ_OP_HOST_HB, 0);
}

static void nmt(seed_t *s, unsigned char cmd_index)  /* 0 start .. 4 reset comm, own node */
{
    rec(s, FUZZ_OP_NMT, 1);
    put(s, cmd_index);
    put(s, 0);
}

/* n cycles (1..16 per record) with second differences d1, d2 (/127 of the limit) */
static void cycles(seed_t *s, int count, signed char d1, signed char d2)
{
    while (count > 0) {
        const int k = count > 16 ? 16 : count;
        rec(s, FUZZ_OP_CYCLE, (unsigned)(k - 1));
        put(s, (unsigned char)d1);
        put(s, (unsigned char)d2);
        count -= k;
    }
}

static void wait_us(seed_t *s, unsigned us)  /* us < 65536 << 11 */
{
    unsigned shift = 0;
    while ((us >> shift) > 0xFFFFu) {
        shift++;
    }
    rec(s, FUZZ_OP_TIME, shift);
    put(s, (unsigned char)((us >> shift) & 0xFFu));
    put(s, (unsigned char)((us >> shift) >> 8));
}

/* A rest-to-rest move: accelerate, cruise, decelerate. */
static void move(seed_t *s, signed char d, int ramp, int cruise)
{
    cycles(s, ramp, d, (signed char)-d);
    cycles(s, cruise, 0, 0);
    cycles(s, ramp, (signed char)-d, d);
}

static void raw(seed_t *s, unsigned id, unsigned char len, unsigned flags,
                const unsigned char *data)
{
    rec(s, FUZZ_OP_RAW, flags);
    put(s, (unsigned char)(id & 0xFFu));
    put(s, (unsigned char)(id >> 8));
    put(s, len);
    for (unsigned i = 0; i < len && i < 8; i++) {
        put(s, data[i]);
    }
}

static void sdo(seed_t *s, unsigned p, unsigned char sel, unsigned char sub, unsigned value)
{
    rec(s, FUZZ_OP_SDO, p);
    put(s, sel);
    put(s, sub);
    for (int i = 0; i < 4; i++) {
        put(s, (unsigned char)(value >> (8 * i)));
    }
}

/* command list of the harness: 0 shutdown, 1 switch on, 2 enable, 3 quick
 * stop, 4 disable voltage, 5 fault reset; p bit 1: by RPDO2 */
static void controlword(seed_t *s, unsigned axis, bool rpdo, unsigned char command)
{
    rec(s, FUZZ_OP_CONTROLWORD, axis | (rpdo ? 2u : 0u) | 4u);
    put(s, command);
    put(s, 0);
}

static void enable_both(seed_t *s, bool rpdo)
{
    for (unsigned char c = 0; c < 3; c++) {
        controlword(s, 0, rpdo, c);
        controlword(s, 1, rpdo, c);
    }
}

static int write_seed(const char *dir, const char *name, const seed_t *s)
{
    char path[4096];
    (void)snprintf(path, sizeof(path), "%s/seed-%s.bin", dir, name);
    FILE *f = fopen(path, "wb");
    if (f == NULL || fwrite(s->b, 1, s->len, f) != s->len) {
        perror(path);
        if (f != NULL) {
            fclose(f);
        }
        return -1;
    }
    if (fclose(f) != 0) {
        perror(path);
        return -1;
    }
    return 0;
}

int main(int argc, char *argv[])
{
    if (argc != 2) {
        fprintf(stderr, "usage: make-seeds DIR\n");
        return 2;
    }
    const char *dir = argv[1];
    static seed_t s;
    int rc = 0;

    config(&s, 0, 0, 0, 0);
    host_hb(&s);
    nmt(&s, 0);
    for (int i = 0; i < 3; i++) {
        move(&s, 127, 60, 40);
        host_hb(&s);
        wait_us(&s, 100000);
        move(&s, -90, 50, 20);
    }
    rc |= write_seed(dir, "plan", &s);

    config(&s, 0, 0, 0, 0);
    host_hb(&s);
    nmt(&s, 0);
    move(&s, 127, 20, 10);
    rec(&s, FUZZ_OP_SETPOINT, 0);  /* a jump of 0.5 rad */
    const unsigned char jump[6] = {0x40, 0x42, 0x0F, 0x00, 0x00, 0x00};
    for (int i = 0; i < 6; i++) {
        put(&s, jump[i]);
    }
    rec(&s, FUZZ_OP_SYNC, 0);
    cycles(&s, 25, 0, 0);
    nmt(&s, 0);
    move(&s, 100, 20, 10);
    rc |= write_seed(dir, "limit", &s);

    config(&s, 0, 0, 0, 0);
    host_hb(&s);
    nmt(&s, 0);
    cycles(&s, 10, 50, 0);
    rec(&s, FUZZ_OP_SILENT, 15);
    rec(&s, FUZZ_OP_SILENT, 8);
    nmt(&s, 0);
    cycles(&s, 30, -50, 0);
    rc |= write_seed(dir, "timeout", &s);

    config(&s, 0, 0, 0, 0);
    host_hb(&s);
    nmt(&s, 0);
    cycles(&s, 20, 10, 10);
    wait_us(&s, 600000);
    rec(&s, FUZZ_OP_SILENT, 3);
    host_hb(&s);
    nmt(&s, 0);
    cycles(&s, 20, -10, -10);
    rc |= write_seed(dir, "host-lost", &s);

    config(&s, 0, 0, 0, 0);
    host_hb(&s);
    nmt(&s, 0);
    cycles(&s, 5, 0, 0);
    const unsigned char d[8] = {0x01, 0x01, 0x81, 0x05, 0, 0, 0x02, 0};
    for (unsigned p = 0; p < 16; p++) {  /* every id that matters, every length */
        for (unsigned char len = 0; len <= 9; len++) {
            rec(&s, FUZZ_OP_ID_RAW, p);
            put(&s, len);
            put(&s, 0);
            for (unsigned i = 0; i < len && i < 8; i++) {
                put(&s, d[i]);
            }
        }
        cycles(&s, 1, 0, 0);
    }
    raw(&s, 0x080, 1, 0x1, d);   /* RTR */
    raw(&s, 0x201, 12, 0x4, d);  /* FD */
    raw(&s, 0x000, 64, 0x4, d);
    raw(&s, 0x004, 8, 0x2, d);   /* error frame */
    raw(&s, 0x201, 8, 0x8, d);   /* 29-bit */
    raw(&s, 0x555, 8, 0x0, d);
    cycles(&s, 5, 0, 0);
    rc |= write_seed(dir, "malformed", &s);

    config(&s, 0, 0, 0, 0);
    host_hb(&s);
    nmt(&s, 0);
    cycles(&s, 10, 20, 0);
    nmt(&s, 1);  /* stop */
    rec(&s, FUZZ_OP_SILENT, 2);
    nmt(&s, 2);  /* pre-operational */
    nmt(&s, 0);
    cycles(&s, 10, -20, 0);
    nmt(&s, 4);  /* reset communication */
    rec(&s, FUZZ_OP_PROCESS, 0);
    nmt(&s, 0);
    cycles(&s, 10, 0, 5);
    nmt(&s, 3);  /* reset node */
    nmt(&s, 0);
    cycles(&s, 10, 0, -5);
    rc |= write_seed(dir, "resets", &s);

    config(&s, 0, 0, 0, 2u | 1u << 2);  /* 100 rad/s^2, velocity limit 0.5 rad/s */
    host_hb(&s);
    nmt(&s, 0);
    cycles(&s, 200, 127, 127);  /* up to the velocity limit and along it */
    rec(&s, FUZZ_OP_SYNC, 2);   /* two SYNCs lost */
    cycles(&s, 50, 0, 0);
    rec(&s, FUZZ_OP_SILENT, 3);
    cycles(&s, 200, -127, -127);
    rc |= write_seed(dir, "vel-limit", &s);

    /* node 2, max_missed off, 1 ms heartbeat, 65535 ms host timeout, Ts 250 us,
     * underdamped gains */
    config(&s, 1, 5, 0x2 | 0x3 << 2 | 0x1 << 4 | 0x1 << 6, 0);
    host_hb(&s);
    nmt(&s, 0);
    move(&s, 127, 30, 30);
    wait_us(&s, 2000);
    rec(&s, FUZZ_OP_SILENT, 15);
    rc |= write_seed(dir, "config-a", &s);

    config(&s, 2, 0, 0x3 << 6, 2);  /* node 3, stiff gains, 100 rad/s^2 */
    host_hb(&s);
    nmt(&s, 0);
    move(&s, 127, 30, 30);
    rec(&s, FUZZ_OP_SILENT, 15);
    rc |= write_seed(dir, "config-b", &s);

    config(&s, 0, 0, 0, 0);
    for (unsigned char sel = 0; sel < 32; sel++) {
        sdo(&s, 0, sel, 0, 0);            /* read sub 0 */
        sdo(&s, 0, sel, 1, 0);            /* read sub 1 */
    }
    sdo(&s, 0, 4, 0, 0);                  /* device name: segmented */
    sdo(&s, 7, 0, 0, 0);
    sdo(&s, 8, 0, 0, 0);
    sdo(&s, 7, 0, 0, 0);                  /* toggle error */
    sdo(&s, 2, 7, 0, 250);                /* heartbeat 250 ms */
    sdo(&s, 2, 7, 0, 5);                  /* too low */
    sdo(&s, 1, 19, 0, 1);                 /* mode 1: value */
    sdo(&s, 4, 20, 0, 0x01000000u);       /* window too high */
    sdo(&s, 4, 14, 1, 0);                 /* RPDO-only object */
    sdo(&s, 1, 17, 0, 6);                 /* controlword, 1 byte */
    sdo(&s, 6, 17, 0, 2);                 /* segmented download */
    sdo(&s, 10, 4, 0, 0);                 /* block upload */
    sdo(&s, 13, 0, 0, 0);                 /* ccs 7 */
    host_hb(&s);
    nmt(&s, 0);
    cycles(&s, 20, 0, 0);
    nmt(&s, 1);                           /* stopped: no SDO */
    sdo(&s, 0, 0, 0, 0);
    nmt(&s, 2);
    sdo(&s, 0, 0, 0, 0);
    rc |= write_seed(dir, "sdo", &s);

    config(&s, 0, 0, 0, 0x10);            /* --cia402 */
    host_hb(&s);
    nmt(&s, 0);
    cycles(&s, 5, 0, 0);                  /* not enabled: held */
    controlword(&s, 0, false, 0);
    controlword(&s, 0, false, 1);
    controlword(&s, 0, false, 2);
    enable_both(&s, true);
    move(&s, 127, 30, 30);
    controlword(&s, 1, false, 3);         /* quick stop axis 2 */
    cycles(&s, 5, 0, 0);
    controlword(&s, 1, false, 2);
    rec(&s, FUZZ_OP_SILENT, 15);
    rec(&s, FUZZ_OP_SILENT, 15);          /* setpoint timeout: quick stop */
    nmt(&s, 0);
    enable_both(&s, false);
    move(&s, 127, 30, 30);
    controlword(&s, 0, true, 4);          /* disable voltage */
    rc |= write_seed(dir, "cia402", &s);

    config(&s, 0, 0, 0, 0x30);            /* --cia402, tight following error */
    host_hb(&s);
    nmt(&s, 0);
    enable_both(&s, false);
    move(&s, 127, 30, 30);
    controlword(&s, 0, false, 5);         /* fault reset */
    controlword(&s, 1, false, 5);
    enable_both(&s, false);
    cycles(&s, 10, 0, 0);
    rc |= write_seed(dir, "following", &s);

    config(&s, 0, 0, 0, 0);
    /* the harness's SDO list: 9 0x1400, 11 0x1600, 5 0x1800, 1 0x1A00,
     * 3 0x1006, 2 0x1019; command 4 writes 4 bytes, 1 one byte */
    sdo(&s, 4, 9, 1, 0x80000201u);
    sdo(&s, 1, 11, 0, 0);
    sdo(&s, 4, 11, 1, 0x607A0020u);
    sdo(&s, 4, 11, 2, 0x687A0020u);
    sdo(&s, 1, 11, 0, 2);
    sdo(&s, 4, 9, 1, 0x201u);
    sdo(&s, 4, 5, 1, 0xC0000181u);
    sdo(&s, 1, 1, 0, 0);
    sdo(&s, 4, 1, 1, 0x60640020u);
    sdo(&s, 4, 1, 2, 0x68640020u);
    sdo(&s, 1, 1, 0, 2);
    sdo(&s, 4, 5, 1, 0x40000181u);
    sdo(&s, 4, 3, 0, 0);
    sdo(&s, 1, 2, 0, 0);
    host_hb(&s);
    nmt(&s, 0);
    for (unsigned k = 0; k < 60; k++) {
        const unsigned v = k * k;  /* increments: 0.5 urad * k^2 */
        const unsigned char t[8] = {(unsigned char)v, (unsigned char)(v >> 8), 0, 0,
                                    (unsigned char)v, (unsigned char)(v >> 8), 0, 0};
        raw(&s, 0x201, 8, 0, t);
        raw(&s, 0x080, 0, 0, t);
    }
    const unsigned char far[8] = {0, 0, 0x10, 0, 0, 0, 0, 0};
    raw(&s, 0x201, 8, 0, far);
    raw(&s, 0x080, 0, 0, far);
    rec(&s, FUZZ_OP_SILENT, 15);
    rc |= write_seed(dir, "csp", &s);

    return rc == 0 ? 0 : 1;
}
