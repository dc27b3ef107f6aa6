/*
 * test_pdo.c - the node as a standard CSP drive, by frames as on the bus:
 * dynamic PDO mapping by the CiA 301 procedure and each abort code of it,
 * CSP targets (0x607A, 0x687A) by a remapped RPDO reaching the servo (the
 * achieved positions, from a TPDO remapped to 0x6064/0x6864, against the
 * reference servo of node_harness.c), the limit rule and the setpoint
 * timeout on that path, targets by SDO, per-axis RPDOs, SYNC without a
 * counter (0x1019 = 0) and with a short one, and remote requests on a TPDO;
 * also under bus jitter, and 0x1016:1.
 */
#include <math.h>
#include <string.h>

#include "check.h"
#include "node_harness.h"
#include "od.h"

#define SDO_RX 0x601u
#define SDO_TX 0x581u
#define PI 3.14159265358979323846

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

/* Expedited download of len bytes: 0, the abort code, or 0xFFFFFFFF for no answer. */
static uint32_t wr(uint16_t index, uint8_t sub, uint32_t value, uint8_t len)
{
    const uint8_t req[8] = {(uint8_t)(0x23 | ((4 - len) << 2)),
                            (uint8_t)index,
                            (uint8_t)(index >> 8),
                            sub,
                            (uint8_t)value,
                            (uint8_t)(value >> 8),
                            (uint8_t)(value >> 16),
                            (uint8_t)(value >> 24)};
    rx_raw(SDO_RX, 8, req, 0);
    drain();
    const node_frame_t *f = find(SDO_TX);
    if (f == NULL) {
        return 0xFFFFFFFFu;
    }
    return f->data[0] == 0x80 ? le32(&f->data[4]) : (f->data[0] == 0x60 ? 0 : 0xFFFFFFFEu);
}

/* Expedited upload: the value (0xFFFFFFFF on an abort or no answer). */
static uint32_t rd(uint16_t index, uint8_t sub)
{
    const uint8_t req[8] = {0x40, (uint8_t)index, (uint8_t)(index >> 8), sub, 0, 0, 0, 0};
    rx_raw(SDO_RX, 8, req, 0);
    drain();
    const node_frame_t *f = find(SDO_TX);
    if (f == NULL || f->data[0] == 0x80) {
        return 0xFFFFFFFFu;
    }
    const unsigned len = 4u - ((f->data[0] >> 2) & 3u);
    const uint32_t v = le32(&f->data[4]);
    return len == 4u ? v : v & ((1u << (8u * len)) - 1u);
}

/* The CiA 301 procedure for one PDO: disable, count 0, entries, count, enable. */
static void map_pdo(uint16_t comm, uint32_t cob, unsigned count, const uint32_t *entries)
{
    CHECK_EQ(wr(comm, 1, cob | OD_COB_NOT_VALID, 4), 0);
    CHECK_EQ(wr((uint16_t)(comm + 0x200u), 0, 0, 1), 0);
    for (unsigned i = 0; i < count; i++) {
        CHECK_EQ(wr((uint16_t)(comm + 0x200u), (uint8_t)(i + 1u), entries[i], 4), 0);
    }
    CHECK_EQ(wr((uint16_t)(comm + 0x200u), 0, count, 1), 0);
    CHECK_EQ(wr(comm, 1, cob, 4), 0);
}

static const uint32_t csp_rpdo[2] = {0x607A0020u, 0x687A0020u};
static const uint32_t csp_tpdo[2] = {0x60640020u, 0x68640020u};

/* RPDO1 0x607A/0x687A, TPDO1 0x6064/0x6864: the standard CSP mapping. */
static void map_csp(void)
{
    map_pdo(0x1400, 0x201, 2, csp_rpdo);
    map_pdo(0x1800, 0x40000181u, 2, csp_tpdo);
}

static void put32(uint8_t *d, int32_t v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof(u));
    for (int i = 0; i < 4; i++) {
        d[i] = (uint8_t)(u >> (8 * i));
    }
}

static int32_t get32(const uint8_t *d)
{
    const uint32_t u = le32(d);
    int32_t v;
    memcpy(&v, &u, sizeof(v));
    return v;
}

static void rx_targets(int32_t j1_raw, int32_t j2_raw)
{
    uint8_t d[8];
    put32(d, j1_raw);
    put32(d + 4, j2_raw);
    rx_raw(0x201, 8, d, 0);
}

static void test_mapping_procedure(void)
{
    boot_unlimited();
    drain();
    /* while the PDO is valid: the mapping is not writable, the COB-ID only by bit 31 */
    CHECK_EQ(wr(0x1600, 0, 0, 1), OD_ABORT_UNSUPPORTED);
    CHECK_EQ(wr(0x1600, 1, 0x607A0020u, 4), OD_ABORT_UNSUPPORTED);
    CHECK_EQ(wr(0x1400, 1, 0x202, 4), OD_ABORT_VALUE);
    CHECK_EQ(wr(0x1400, 1, 0x80000202u, 4), OD_ABORT_VALUE);  /* not its own id */
    CHECK_EQ(wr(0x1400, 1, 0xA0000201u, 4), OD_ABORT_VALUE);  /* 29-bit */
    CHECK_EQ(wr(0x1800, 1, 0x181, 4), OD_ABORT_VALUE);        /* RTR allowed: not supported */
    CHECK_EQ(wr(0x1800, 1, 0xC0000181u, 4), 0);
    CHECK_EQ(wr(0x1800, 1, 0x40000181u, 4), 0);
    /* transmission types */
    CHECK_EQ(wr(0x1400, 2, 241, 1), OD_ABORT_VALUE);
    CHECK_EQ(wr(0x1400, 2, 254, 1), 0);
    CHECK_EQ(wr(0x1400, 2, 1, 1), 0);
    CHECK_EQ(wr(0x1800, 2, 0, 1), OD_ABORT_VALUE);
    CHECK_EQ(wr(0x1800, 2, 255, 1), OD_ABORT_VALUE);
    /* a) disable; c) before b): entries only with the count at 0 */
    CHECK_EQ(wr(0x1400, 1, 0x80000201u, 4), 0);
    CHECK_EQ(wr(0x1600, 1, 0x607A0020u, 4), OD_ABORT_UNSUPPORTED);
    CHECK_EQ(wr(0x1600, 0, 0, 1), 0);
    /* c) entries: existing, mappable into an RPDO, with the object's length */
    CHECK_EQ(wr(0x1600, 1, 0x12340020u, 4), OD_ABORT_NO_OBJECT);
    CHECK_EQ(wr(0x1600, 1, 0x10000020u, 4), OD_ABORT_NOT_MAPPABLE);  /* const */
    CHECK_EQ(wr(0x1600, 1, 0x60410010u, 4), OD_ABORT_NOT_MAPPABLE);  /* ro: TPDO only */
    CHECK_EQ(wr(0x1600, 1, 0x60650020u, 4), OD_ABORT_NOT_MAPPABLE);  /* PDOMapping=0 */
    CHECK_EQ(wr(0x1600, 1, 0x607A0010u, 4), OD_ABORT_NOT_MAPPABLE);  /* 16 of 32 bits */
    CHECK_EQ(wr(0x1600, 9, 0x607A0020u, 4), OD_ABORT_NO_SUB);
    CHECK_EQ(wr(0x1600, 1, 0x607A0020u, 4), 0);
    CHECK_EQ(wr(0x1600, 2, 0x687A0020u, 4), 0);
    CHECK_EQ(wr(0x1600, 3, 0x60400010u, 4), 0);
    /* d) the count: at most 8 entries, 64 bits */
    CHECK_EQ(wr(0x1600, 0, 9, 1), OD_ABORT_MAP_LENGTH);
    CHECK_EQ(wr(0x1600, 0, 3, 1), OD_ABORT_MAP_LENGTH);  /* 80 bits */
    CHECK_EQ(rd(0x1600, 0), 0);
    /* the protected objects only in their own layout */
    CHECK_EQ(wr(0x1600, 3, 0x20110008u, 4), 0);
    CHECK_EQ(wr(0x1600, 1, 0x20100118u, 4), 0);
    CHECK_EQ(wr(0x1600, 0, 1, 1), OD_ABORT_MAP_INCOMPATIBLE);
    CHECK_EQ(wr(0x1600, 2, 0x20100218u, 4), 0);
    CHECK_EQ(wr(0x1600, 4, 0x20120008u, 4), 0);
    CHECK_EQ(wr(0x1600, 0, 4, 1), 0);  /* the protected layout again */
    CHECK_EQ(wr(0x1600, 0, 0, 1), 0);
    /* a TPDO maps what can be read, not what can only be written */
    CHECK_EQ(wr(0x1800, 1, 0xC0000181u, 4), 0);
    CHECK_EQ(wr(0x1A00, 0, 0, 1), 0);
    CHECK_EQ(wr(0x1A00, 1, 0x20100118u, 4), OD_ABORT_NOT_MAPPABLE);
    CHECK_EQ(wr(0x1A00, 1, 0x60410010u, 4), 0);
    CHECK_EQ(wr(0x1A00, 2, 0x60640020u, 4), 0);
    CHECK_EQ(wr(0x1A00, 0, 2, 1), 0);
    CHECK_EQ(wr(0x1A00, 1, 0x60410010u, 4), OD_ABORT_UNSUPPORTED);  /* count not 0 */
    CHECK_EQ(wr(0x1800, 1, 0x40000181u, 4), 0);
    CHECK_EQ(rd(0x1A00, 2), 0x60640020u);
    /* a disabled RPDO's frames are not acted on, counted as unsupported */
    rx_nmt(PROTO_NMT_START, 1);
    const uint32_t unsupported = n.counters.rx_unsupported;
    rx_targets(0, 0);
    CHECK_EQ(n.counters.rx_unsupported, unsupported + 1);
    /* mapping refused in operational too while valid; reset communication restores */
    CHECK_EQ(wr(0x1A00, 0, 0, 1), OD_ABORT_UNSUPPORTED);
    rx_nmt(PROTO_NMT_RESET_COMMUNICATION, 1);
    drain();
    CHECK_EQ(rd(0x1400, 1), 0x201u);
    CHECK_EQ(rd(0x1600, 0), 4);
    CHECK_EQ(rd(0x1600, 1), 0x20100118u);
    CHECK_EQ(rd(0x1600, 5), 0);
    CHECK_EQ(rd(0x1800, 1), 0x40000181u);
    CHECK_EQ(rd(0x1A00, 0), 3);
    CHECK_EQ(rd(0x1A00, 2), 0x20000218u);
}

/* A smooth joint trajectory in CSP by the remapped RPDO1: TPDO1 (0x6064,
 * 0x6864) is the reference servo's y_k exactly, at every SYNC. */
static void test_csp_stream(void)
{
    boot_unlimited();
    drain();
    map_csp();
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    reference_t ref;
    ref_init(&ref);
    int exact = 0;
    const int cycles = 400;
    for (int k = 0; k < cycles; k++) {
        const double t = (double)k / (double)cycles;
        const double u[2] = {quantised(0.2 * (1.0 - cos(PI * t))), quantised(-0.1 * sin(PI * t))};
        const int32_t raw[2] = {raw_of(u[0]), raw_of(u[1])};
        rx_targets(raw[0], raw[1]);
        rx_sync((uint8_t)(k % 240 + 1));
        drain();
        int32_t y[2];
        ref_cycle(&ref, u, y);
        const node_frame_t *f = find(0x181);
        CHECK(f != NULL && f->len == 8);
        if (f != NULL && f->len == 8 && get32(f->data) == y[0] && get32(f->data + 4) == y[1]) {
            exact++;
        }
        CHECK(find(0x281) == NULL || k % 100 == 99);  /* TPDO2 still every 100th */
    }
    CHECK_EQ(exact, cycles);
    CHECK_EQ(n.counters.setpoint_accepted, (uint32_t)cycles);
    CHECK_EQ(n.counters.missed, 0);
    CHECK_EQ(rd(0x607A, 0), (uint32_t)raw_of(0.2 * (1.0 - cos(PI * 399.0 / 400.0))));
    /* a wrong length is rejected */
    const uint32_t bad = n.counters.rx_bad_length;
    rx_raw(0x201, 4, (const uint8_t[4]){0}, 0);
    CHECK_EQ(n.counters.rx_bad_length, bad + 1);
}

/* The bus's timing does not matter: targets late (after their SYNC), lost,
 * sent twice, SYNCs twice in a row; each axis's TPDO pairs y_k (0x6064)
 * with the target applied at SYNC k (0x607A), and the reference servo
 * driven by the reported targets gives every y_k exactly. */
static void test_csp_jitter(void)
{
    boot_unlimited();
    drain();
    CHECK_EQ(wr(0x1006, 0, 0, 4), 0);
    CHECK_EQ(wr(0x1019, 0, 0, 1), 0);
    map_pdo(0x1400, 0x201, 2, csp_rpdo);
    const uint32_t axis1[2] = {0x60640020u, 0x607A0020u};
    const uint32_t axis2[2] = {0x68640020u, 0x687A0020u};
    map_pdo(0x1800, 0x40000181u, 2, axis1);
    CHECK_EQ(wr(0x1801, 2, 1, 1), 0);
    map_pdo(0x1801, 0x40000281u, 2, axis2);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    reference_t ref;
    ref_init(&ref);
    uint32_t seed = 12345u;
    int exact = 0, syncs = 0;
    bool late = false;
    int32_t late_raw[2] = {0, 0};
    for (int k = 0; k < 2000; k++) {
        const double t = (double)k / 2000.0;
        const int32_t raw[2] = {raw_of(0.05 * (1.0 - cos(PI * t))), raw_of(-0.03 * sin(PI * t))};
        seed = seed * 1103515245u + 12345u;
        const unsigned r = (seed >> 16) % 8u;
        if (late) {
            rx_targets(late_raw[0], late_raw[1]);
            late = false;
        }
        if (r == 0) {  /* late: after this SYNC */
            late = true;
            late_raw[0] = raw[0];
            late_raw[1] = raw[1];
        } else if (r == 1) {  /* lost */
        } else if (r == 2) {  /* twice */
            rx_targets(raw[0], raw[1]);
            rx_targets(raw[0], raw[1]);
        } else {
            rx_targets(raw[0], raw[1]);
        }
        const int n_syncs = r == 3 ? 2 : 1;  /* two SYNCs in a row */
        for (int i = 0; i < n_syncs; i++) {
            rx_raw(PROTO_COB_SYNC, 0, NULL, 0);
            drain();
            const node_frame_t *f1 = find(0x181), *f2 = find(0x281);
            CHECK(f1 != NULL && f2 != NULL);
            if (f1 == NULL || f2 == NULL) {
                continue;
            }
            const double u[2] = {proto_position_decode(get32(f1->data + 4)),
                                 proto_position_decode(get32(f2->data + 4))};
            int32_t y[2];
            ref_cycle(&ref, u, y);
            exact += get32(f1->data) == y[0] && get32(f2->data) == y[1];
            syncs++;
        }
    }
    CHECK_EQ(exact, syncs);
    CHECK(n.counters.missed > 100);
    CHECK_EQ(n.counters.setpoint_limit, 0);
}

/* The limit rule and the setpoint timeout on the standard path. */
static void test_csp_protection(void)
{
    node_config_t c;
    node_config_default(&c);
    boot(&c);
    drain();
    map_csp();
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    rx_targets(0, 0);
    rx_sync(1);
    drain();
    CHECK_EQ(n.counters.setpoint_accepted, 1);
    /* an NMT start keeps what the rule knows of the servo's motion: a
     * 0.05 rad step as the first or second setpoint after it is refused
     * as any other (issue 15) */
    rx_nmt(PROTO_NMT_START, 1);
    rx_targets(raw_of(0.05), 0);
    CHECK_EQ(n.counters.setpoint_limit, 1);
    rx_targets(0, 0);
    rx_sync(1);
    drain();
    rx_targets(raw_of(0.05), 0);
    CHECK_EQ(n.counters.setpoint_limit, 2);
    drain();
    proto_emcy_t e;
    CHECK(emcy(&e) && e.code == PROTO_EMCY_SETPOINT_ACCEL && e.joint == 0);
    /* after reset node the first setpoint seats the servo at rest: the same
     * step as the second setpoint is refused for acceleration */
    rx_nmt(PROTO_NMT_RESET_NODE, 1);
    drain();
    map_csp();
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    rx_targets(0, 0);
    rx_sync(1);
    drain();
    rx_targets(raw_of(0.05), 0);
    drain();
    CHECK(emcy(&e) && e.code == PROTO_EMCY_SETPOINT_ACCEL && e.joint == 0);
    CHECK_EQ(n.counters.setpoint_limit, 1);
    CHECK_EQ(rd(0x607A, 0), 0);  /* the refused target is not taken */
    rx_sync(2);
    drain();
    CHECK_EQ(n.counters.missed, 1);
    rx_targets(0, 0);  /* accepted: the LIMIT run ends */
    rx_sync(3);
    drain();
    CHECK(emcy(&e) && e.code == PROTO_EMCY_ERROR_RESET);
    /* a target for the next SYNC, replaced by a later one before it */
    rx_targets(raw_of(1e-4), 0);
    rx_targets(raw_of(2e-4), 0);
    rx_sync(4);
    drain();
    CHECK_EQ(n.applied_rad[0], quantised(2e-4));
    /* no targets: the setpoint timeout after 20 SYNCs */
    for (uint8_t k = 5; k < 25; k++) {
        rx_sync(k);
        drain();
        if (k == 24) {
            CHECK(emcy(&e) && e.code == PROTO_EMCY_RPDO_TIMEOUT);
        }
    }
    CHECK(node_in_fault(&n));
    const uint32_t ignored = n.counters.rx_ignored_fault;
    rx_targets(0, 0);
    CHECK_EQ(n.counters.rx_ignored_fault, ignored + 1);
}

/* 0x607A by SDO, and one RPDO per axis (each with its controlword). */
static void test_csp_sdo_and_per_axis(void)
{
    node_config_t c;
    node_config_default(&c);
    c.accel_limit_rad_s2[0] = c.accel_limit_rad_s2[1] = 1e6;
    c.cia402 = true;
    boot(&c);
    drain();
    CHECK_EQ(wr(0x607A, 0, 1000, 4), OD_ABORT_STATE);  /* pre-operational */
    CHECK_EQ(wr(0x607A, 0, 0x00800000u, 4), OD_ABORT_VALUE_HIGH);
    CHECK_EQ(wr(0x687A, 0, 0xFF7FFFFFu, 4), OD_ABORT_VALUE_LOW);
    const uint32_t axis1[2] = {0x60400010u, 0x607A0020u};
    const uint32_t axis2[2] = {0x68400010u, 0x687A0020u};
    map_pdo(0x1400, 0x201, 2, axis1);
    map_pdo(0x1401, 0x301, 2, axis2);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    CHECK_EQ(wr(0x607A, 0, 1000, 4), OD_ABORT_STATE);  /* axes not enabled */
    static const uint16_t cws[3] = {0x06, 0x07, 0x0F};
    for (int i = 0; i < 3; i++) {
        uint8_t d[6] = {(uint8_t)cws[i], 0, 0, 0, 0, 0};
        rx_raw(0x201, 6, d, 0);
        rx_raw(0x301, 6, d, 0);
    }
    CHECK_EQ(rd(0x6041, 0), 0x1237);
    CHECK_EQ(rd(0x6841, 0), 0x1237);
    CHECK_EQ(n.counters.controlwords, 6);
    /* axis 1 by its RPDO, axis 2 by SDO: one setpoint for the SYNC */
    uint8_t d[6] = {0x0F, 0, 0, 0, 0, 0};
    put32(d + 2, 2000);
    rx_raw(0x201, 6, d, 0);
    CHECK_EQ(wr(0x687A, 0, (uint32_t)-3000, 4), 0);
    rx_sync(1);
    drain();
    CHECK_EQ(n.applied_rad[0], proto_position_decode(2000));
    CHECK_EQ(n.applied_rad[1], proto_position_decode(-3000));
    /* a mode other than 8 in an RPDO: rejected, nothing acted on */
    const uint32_t mode[1] = {0x60600008u};
    CHECK_EQ(wr(0x1401, 1, 0x80000301u, 4), 0);
    CHECK_EQ(wr(0x1601, 0, 0, 1), 0);
    CHECK_EQ(wr(0x1601, 1, mode[0], 4), 0);
    CHECK_EQ(wr(0x1601, 0, 1, 1), 0);
    CHECK_EQ(wr(0x1401, 1, 0x301, 4), 0);
    const uint32_t bad = n.counters.rx_bad_value;
    rx_raw(0x301, 1, (const uint8_t[1]){1}, 0);
    CHECK_EQ(n.counters.rx_bad_value, bad + 1);
    rx_raw(0x301, 1, (const uint8_t[1]){8}, 0);
    CHECK_EQ(n.counters.rx_bad_value, bad + 1);
}

/* 0x1019: a SYNC without a counter when 0, a shorter counter when > 1. */
static void test_sync_counter(void)
{
    boot_unlimited();
    drain();
    CHECK_EQ(rd(0x1019, 0), 240);
    CHECK_EQ(rd(0x1006, 0), 1000);
    CHECK_EQ(wr(0x1019, 0, 0, 1), OD_ABORT_STATE);  /* 0x1006 is not 0 */
    CHECK_EQ(wr(0x1006, 0, 500, 4), OD_ABORT_VALUE);  /* not Ts */
    CHECK_EQ(wr(0x1006, 0, 0, 4), 0);
    CHECK_EQ(wr(0x1019, 0, 1, 1), OD_ABORT_VALUE);
    CHECK_EQ(wr(0x1019, 0, 241, 1), OD_ABORT_VALUE);
    CHECK_EQ(wr(0x1019, 0, 0, 1), 0);
    CHECK_EQ(wr(0x1006, 0, 1000, 4), 0);
    map_csp();
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    CHECK_EQ(wr(0x1006, 0, 0, 4), 0);
    CHECK_EQ(wr(0x1019, 0, 16, 1), OD_ABORT_STATE);  /* operational */
    reference_t ref;
    ref_init(&ref);
    int exact = 0;
    for (int k = 0; k < 300; k++) {
        const double u[2] = {quantised(1e-6 * k * k / 10.0), 0.0};
        rx_targets(raw_of(u[0]), 0);
        rx_raw(PROTO_COB_SYNC, 0, NULL, 0);  /* DLC 0 */
        drain();
        int32_t y[2];
        ref_cycle(&ref, u, y);
        const node_frame_t *f = find(0x181);
        if (f != NULL && f->len == 8 && get32(f->data) == y[0]) {
            exact++;
        }
    }
    CHECK_EQ(exact, 300);
    CHECK_EQ(n.counters.syncs, 300);
    CHECK_EQ(n.counters.sync_gaps, 0);
    CHECK_EQ(n.last_sync_counter, 300 - 240);  /* counted by the node, 1..240 */
    rx_sync(7);  /* a counter byte is ignored */
    CHECK_EQ(n.counters.syncs, 301);
    CHECK_EQ(n.last_sync_counter, 61);
    const uint32_t bad = n.counters.rx_bad_length;
    rx_raw(PROTO_COB_SYNC, 2, (const uint8_t[2]){1, 2}, 0);
    CHECK_EQ(n.counters.rx_bad_length, bad + 1);
    /* 0x1019 = 16: counters 1..16, 16 wraps to 1 */
    rx_nmt(PROTO_NMT_ENTER_PRE_OPERATIONAL, 1);
    CHECK_EQ(wr(0x1019, 0, 16, 1), 0);
    rx_nmt(PROTO_NMT_START, 1);
    for (uint8_t k = 0; k < 40; k++) {
        rx_sync((uint8_t)(k % 16 + 1));
    }
    CHECK_EQ(n.counters.sync_gaps, 0);
    const uint32_t value = n.counters.rx_bad_value;
    rx_sync(17);
    CHECK_EQ(n.counters.rx_bad_value, value + 1);
    rx_raw(PROTO_COB_SYNC, 0, NULL, 0);
    CHECK_EQ(n.counters.rx_bad_length, bad + 2);
    rx_nmt(PROTO_NMT_RESET_COMMUNICATION, 1);
    CHECK_EQ(rd(0x1019, 0), 240);
}

/* RTR is not allowed on the TPDOs (COB-ID bit 30): a remote request gets
 * no answer and changes nothing but its count. */
static void test_rtr(void)
{
    boot_unlimited();
    drain();
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    drain();
    CHECK(rd(0x1800, 1) & OD_COB_NO_RTR);
    CHECK(rd(0x1801, 1) & OD_COB_NO_RTR);
    const uint32_t rejected = n.counters.rejected;
    rx_raw(0x181, 0, NULL, NODE_FRAME_RTR);
    rx_raw(0x281, 0, NULL, NODE_FRAME_RTR);
    drain();
    CHECK_EQ(n_out, 0);
    CHECK_EQ(n.counters.rx_rtr_frames, 2);
    CHECK_EQ(n.counters.rejected, rejected);
}

/* 0x1016:1: the host's heartbeat consumer, rw; reset communication restores it. */
static void test_consumer(void)
{
    boot_unlimited();
    drain();
    CHECK_EQ(rd(0x1016, 1), 0x007F01F4u);
    CHECK_EQ(wr(0x1016, 1, 0x00050064u, 4), OD_ABORT_VALUE);  /* node 5: not consumed */
    CHECK_EQ(wr(0x1016, 1, 0x017F0064u, 4), OD_ABORT_VALUE);  /* reserved bits */
    CHECK_EQ(wr(0x1016, 1, 0x007F0064u, 4), 0);               /* 100 ms */
    CHECK_EQ(rd(0x1016, 1), 0x007F0064u);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    now_us += 100 * MS;
    node_process(&n, now_us);
    CHECK(!node_in_fault(&n));
    now_us += 1 * MS;
    node_process(&n, now_us);
    CHECK(node_in_fault(&n));
    drain();
    /* unused entry: no consumer */
    CHECK_EQ(wr(0x1016, 1, 0, 4), 0);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    CHECK(!node_in_fault(&n));
    now_us += 10000 * MS;
    node_process(&n, now_us);
    CHECK(!node_in_fault(&n));
    rx_nmt(PROTO_NMT_RESET_COMMUNICATION, 1);
    CHECK_EQ(rd(0x1016, 1), 0x007F01F4u);
    CHECK_EQ(n.config.host_timeout_ms, 500);
}

void test_pdo(void)
{
    test_consumer();
    test_mapping_procedure();
    test_csp_stream();
    test_csp_jitter();
    test_csp_protection();
    test_csp_sdo_and_per_axis();
    test_sync_counter();
    test_rtr();
}
