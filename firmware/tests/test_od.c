/*
 * test_od.c - the object dictionary, the SDO server and the CiA 402 state
 * machine, driven by frames as on the bus (0x601 requests, 0x581 answers).
 *
 * The EDS check parses proto/cocontour.eds (independent of od.c's table)
 * and reads every object it lists: the answer must have the EDS's size
 * (expedited, or segmented for strings) and its default value, on a node
 * just booted with --cia402 and default options. And od.c alone, on a fake
 * application: which od_var_t and axis each object reaches, what od.c
 * derives itself, and that a write reaches the application only once its
 * access and range are checked.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "cia402.h"
#include "node_harness.h"
#include "od.h"

#define SDO_RX 0x601u
#define SDO_TX 0x581u

static void boot_cia402(bool cia402)
{
    node_config_t c;
    node_config_default(&c);
    c.accel_limit_rad_s2[0] = c.accel_limit_rad_s2[1] = 1e6;
    c.cia402 = cia402;
    boot(&c);
    drain();
}

/* One SDO request; the response in resp. Returns false if none came. */
static bool sdo(const uint8_t req[8], uint8_t resp[8])
{
    rx_raw(SDO_RX, 8, req, 0);
    drain();
    const node_frame_t *f = find(SDO_TX);
    if (f == NULL || f->len != 8) {
        return false;
    }
    memcpy(resp, f->data, 8);
    return true;
}

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

/* Expedited upload: 0 and the value (size in *len), or the abort code. */
static uint32_t sdo_read(uint16_t index, uint8_t sub, uint32_t *value, uint8_t *len)
{
    const uint8_t req[8] = {0x40, (uint8_t)index, (uint8_t)(index >> 8), sub, 0, 0, 0, 0};
    uint8_t r[8];
    if (!sdo(req, r)) {
        return 0xFFFFFFFFu;
    }
    if (r[0] == 0x80) {
        return le32(&r[4]);
    }
    CHECK_MSG((r[0] & 0xF3) == 0x43, "0x%04X:%u: cmd 0x%02X", index, sub, r[0]);
    CHECK_EQ(r[1] | r[2] << 8, index);
    CHECK_EQ(r[3], sub);
    *len = (uint8_t)(4 - ((r[0] >> 2) & 3));
    *value = le32(&r[4]) & (*len == 4 ? 0xFFFFFFFFu : ((1u << (8u * *len)) - 1u));
    return 0;
}

/* Expedited download of len bytes: 0 or the abort code. */
static uint32_t sdo_write(uint16_t index, uint8_t sub, uint32_t value, uint8_t len)
{
    const uint8_t req[8] = {(uint8_t)(0x23 | ((4 - len) << 2)),
                            (uint8_t)index,
                            (uint8_t)(index >> 8),
                            sub,
                            (uint8_t)value,
                            (uint8_t)(value >> 8),
                            (uint8_t)(value >> 16),
                            (uint8_t)(value >> 24)};
    uint8_t r[8];
    if (!sdo(req, r)) {
        return 0xFFFFFFFFu;
    }
    if (r[0] == 0x80) {
        return le32(&r[4]);
    }
    CHECK_EQ(r[0], 0x60);
    return 0;
}

/* Segmented upload of a string; returns its length or -1. */
static int sdo_read_string(uint16_t index, uint8_t sub, char *buf, size_t size)
{
    const uint8_t req[8] = {0x40, (uint8_t)index, (uint8_t)(index >> 8), sub, 0, 0, 0, 0};
    uint8_t r[8];
    if (!sdo(req, r) || r[0] != 0x41) {
        return -1;
    }
    const uint32_t total = le32(&r[4]);
    size_t got = 0;
    for (uint8_t toggle = 0;; toggle ^= 1u) {
        const uint8_t seg[8] = {(uint8_t)(0x60 | (toggle << 4)), 0, 0, 0, 0, 0, 0, 0};
        if (!sdo(seg, r) || (r[0] & 0xE0) != 0 || ((r[0] >> 4) & 1u) != toggle) {
            return -1;
        }
        const size_t chunk = 7u - ((r[0] >> 1) & 7u);
        if (got + chunk >= size) {
            return -1;
        }
        memcpy(buf + got, &r[1], chunk);
        got += chunk;
        if (r[0] & 1u) {
            break;
        }
    }
    buf[got] = '\0';
    return got == total ? (int)got : -1;
}

/* ---- the EDS ------------------------------------------------------------ */

typedef struct {
    unsigned index, sub;
    unsigned type;
    char access[8];
    char def[64];
    bool has_type, has_default, is_object;
} eds_obj_t;

static unsigned type_bytes(unsigned type)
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
    default:
        return 4;
    }
}

static void check_eds_object(const eds_obj_t *o, int *n_checked)
{
    if (!o->is_object || !o->has_type || !o->has_default) {
        return;
    }
    (*n_checked)++;
    if (o->type == OD_VISIBLE_STRING) {
        char s[64];
        const int len = sdo_read_string((uint16_t)o->index, (uint8_t)o->sub, s, sizeof(s));
        CHECK_MSG(len >= 0 && strcmp(s, o->def) == 0, "0x%04X: '%s'", o->index, o->def);
        return;
    }
    long long want;
    if (o->type == OD_REAL32) {  /* the bits of the decimal rounded to a float */
        const float f = (float)strtod(o->def, NULL);
        uint32_t bits;
        memcpy(&bits, &f, sizeof(bits));
        want = bits;
    } else if (strncmp(o->def, "$NODEID+", 8) == 0) {
        want = strtoll(o->def + 8, NULL, 0) + 1;  /* node 1 */
    } else {
        want = strtoll(o->def, NULL, 0);
    }
    const unsigned bytes = type_bytes(o->type);
    const uint32_t mask = bytes == 4 ? 0xFFFFFFFFu : ((1u << (8u * bytes)) - 1u);
    uint32_t v = 0;
    uint8_t len = 0;
    const uint32_t code = sdo_read((uint16_t)o->index, (uint8_t)o->sub, &v, &len);
    CHECK_MSG(code == 0, "0x%04X:%u: abort 0x%08X", o->index, o->sub, (unsigned)code);
    CHECK_MSG(len == bytes, "0x%04X:%u: %u bytes, EDS type 0x%04X", o->index, o->sub, len, o->type);
    CHECK_MSG(v == ((uint32_t)want & mask), "0x%04X:%u: 0x%X, EDS default %s", o->index, o->sub,
              (unsigned)v, o->def);
    /* access: a write to ro/const is refused as read-only */
    if (strcmp(o->access, "ro") == 0 || strcmp(o->access, "const") == 0) {
        CHECK_MSG(sdo_write((uint16_t)o->index, (uint8_t)o->sub, v, (uint8_t)bytes) ==
                      OD_ABORT_READ_ONLY,
                  "0x%04X:%u: writable", o->index, o->sub);
    }
}

static void copy_field(char *dst, size_t size, const char *src)
{
    size_t len = strlen(src);
    if (len >= size) {
        len = size - 1;
    }
    memcpy(dst, src, len);
    dst[len] = '\0';
}

static void test_eds(const char *path)
{
    FILE *f = fopen(path, "r");
    CHECK_MSG(f != NULL, "cannot open %s", path);
    if (f == NULL) {
        return;
    }
    boot_cia402(true);
    char line[256];
    eds_obj_t o;
    memset(&o, 0, sizeof(o));
    int n_checked = 0, n_sections = 0;
    while (fgets(line, sizeof(line), f) != NULL) {
        line[strcspn(line, "\r\n")] = '\0';
        if (line[0] == '[') {
            check_eds_object(&o, &n_checked);
            memset(&o, 0, sizeof(o));
            unsigned idx = 0, sub = 0;
            char tail[8] = "";
            if (sscanf(line, "[%4x%7[^]]]", &idx, tail) >= 1 && strlen(line) >= 6 &&
                strchr("0123456789ABCDEFabcdef", line[1]) != NULL) {
                if (tail[0] == '\0' || sscanf(tail, "sub%x", &sub) == 1) {
                    o.is_object = true;
                    o.index = idx;
                    o.sub = sub;
                    n_sections++;
                }
            }
        } else if (strncmp(line, "DataType=", 9) == 0) {
            o.type = (unsigned)strtoul(line + 9, NULL, 0);
            o.has_type = true;
        } else if (strncmp(line, "AccessType=", 11) == 0) {
            copy_field(o.access, sizeof(o.access), line + 11);
        } else if (strncmp(line, "DefaultValue=", 13) == 0) {
            copy_field(o.def, sizeof(o.def), line + 13);
            o.has_default = true;
        }
    }
    check_eds_object(&o, &n_checked);
    fclose(f);
    CHECK_MSG(n_checked >= 80, "only %d objects checked in %s", n_checked, path);
    CHECK(n_sections > n_checked);  /* records and arrays have no value */
}

/* ---- SDO aborts ----------------------------------------------------------- */

static uint32_t raw_request(uint8_t b0, uint16_t index, uint8_t sub, uint32_t data)
{
    const uint8_t req[8] = {b0,
                            (uint8_t)index,
                            (uint8_t)(index >> 8),
                            sub,
                            (uint8_t)data,
                            (uint8_t)(data >> 8),
                            (uint8_t)(data >> 16),
                            (uint8_t)(data >> 24)};
    uint8_t r[8];
    if (!sdo(req, r)) {
        return 0xFFFFFFFFu;
    }
    return r[0] == 0x80 ? le32(&r[4]) : 0;
}

static void test_aborts(void)
{
    boot_cia402(true);
    uint32_t v;
    uint8_t len;
    CHECK_EQ(sdo_read(0x1234, 0, &v, &len), OD_ABORT_NO_OBJECT);
    CHECK_EQ(sdo_read(0x6FFF, 0, &v, &len), OD_ABORT_NO_OBJECT);
    CHECK_EQ(sdo_read(0x1800, 0, &v, &len), 0);
    CHECK_EQ(sdo_read(0x1018, 9, &v, &len), OD_ABORT_NO_SUB);
    CHECK_EQ(sdo_read(0x6041, 1, &v, &len), OD_ABORT_NO_SUB);
    CHECK_EQ(sdo_read(0x7041, 0, &v, &len), OD_ABORT_NO_OBJECT);  /* no third axis */
    CHECK_EQ(sdo_write(0x6041, 0, 0, 2), OD_ABORT_READ_ONLY);
    CHECK_EQ(sdo_write(0x1000, 0, 0, 4), OD_ABORT_READ_ONLY);
    CHECK_EQ(sdo_write(0x6040, 0, 6, 1), OD_ABORT_LENGTH_LOW);
    CHECK_EQ(sdo_write(0x6040, 0, 6, 4), OD_ABORT_LENGTH_HIGH);
    CHECK_EQ(sdo_write(0x6060, 0, 1, 1), OD_ABORT_VALUE);
    CHECK_EQ(sdo_write(0x6860, 0, 0xFF, 1), OD_ABORT_VALUE);
    CHECK_EQ(sdo_write(0x6060, 0, 8, 1), 0);
    CHECK_EQ(sdo_write(0x6065, 0, 0x01000000u, 4), OD_ABORT_VALUE_HIGH);
    CHECK_EQ(sdo_write(0x6865, 0, 0xFFFFFFFFu, 4), 0);
    CHECK_EQ(sdo_read(0x6865, 0, &v, &len), 0);
    CHECK_EQ(v, 0xFFFFFFFFu);
    CHECK_EQ(sdo_write(0x1017, 0, 5, 2), OD_ABORT_VALUE_LOW);
    CHECK_EQ(sdo_write(0x2010, 1, 5, 3), OD_ABORT_READ_ONLY);   /* RPDO1 only */
    CHECK_EQ(sdo_write(0x2010, 2, 5, 3), OD_ABORT_READ_ONLY);
    CHECK_EQ(sdo_write(0x2011, 0, 5, 1), OD_ABORT_READ_ONLY);
    CHECK_EQ(sdo_write(0x2012, 0, 5, 1), OD_ABORT_READ_ONLY);
    CHECK_EQ(sdo_write(0x2010, 1, 5, 4), OD_ABORT_READ_ONLY);   /* before the length check */
    CHECK_EQ(raw_request(0xE0, 0x1000, 0, 0), OD_ABORT_COMMAND);   /* ccs 7 */
    CHECK_EQ(raw_request(0xA0, 0x1008, 0, 0), OD_ABORT_COMMAND);   /* block upload */
    CHECK_EQ(raw_request(0xC0, 0x6040, 0, 0), OD_ABORT_COMMAND);   /* block download */
    CHECK_EQ(raw_request(0x60, 0, 0, 0), OD_ABORT_COMMAND);        /* segment, none active */
    CHECK_EQ(raw_request(0x00, 0, 0, 0), OD_ABORT_COMMAND);        /* download segment */
    CHECK_EQ(raw_request(0x21, 0x6040, 0, 3), OD_ABORT_LENGTH);    /* segmented, 3 bytes */
    CHECK_EQ(raw_request(0x21, 0x6040, 0, 2), OD_ABORT_COMMAND);   /* segmented, right size */
    CHECK_EQ(raw_request(0x22, 0x6040, 0, 0x0006), 0);             /* expedited, no size */
    CHECK_EQ(sdo_read(0x6040, 0, &v, &len), 0);
    CHECK_EQ(v, 6);
    /* toggle error in a segmented upload */
    const uint8_t init[8] = {0x40, 0x08, 0x10, 0, 0, 0, 0, 0};
    uint8_t r[8];
    CHECK(sdo(init, r) && r[0] == 0x41 && le32(&r[4]) == strlen(OD_DEVICE_NAME));
    CHECK_EQ(raw_request(0x70, 0, 0, 0), OD_ABORT_TOGGLE);
    /* a client abort ends a transfer without an answer */
    CHECK(sdo(init, r) && r[0] == 0x41);
    const uint8_t abort_req[8] = {0x80, 0x08, 0x10, 0, 0, 0, 0x04, 0x05};
    CHECK(!sdo(abort_req, r));
    CHECK_EQ(raw_request(0x60, 0, 0, 0), OD_ABORT_COMMAND);
    char s[32];
    CHECK_EQ(sdo_read_string(0x1008, 0, s, sizeof(s)), (int)strlen(OD_DEVICE_NAME));
    CHECK(strcmp(s, OD_DEVICE_NAME) == 0);
    /* malformed requests: rejected, no answer; none in stopped */
    const uint32_t bad = n.counters.rx_bad_length;
    rx_raw(SDO_RX, 4, init, 0);
    drain();
    CHECK_EQ(n.counters.rx_bad_length, bad + 1);
    CHECK(find(SDO_TX) == NULL);
    rx_nmt(PROTO_NMT_STOP, 1);
    CHECK(!sdo(init, r));
    rx_nmt(PROTO_NMT_ENTER_PRE_OPERATIONAL, 1);
    CHECK(sdo(init, r));
    /* 0x1017 write: the producer runs at the new period */
    CHECK_EQ(sdo_write(0x1017, 0, 250, 2), 0);
    CHECK_EQ(sdo_read(0x1017, 0, &v, &len), 0);
    CHECK_EQ(v, 250);
    node_process(&n, now_us);
    now_us += 249 * MS;
    node_process(&n, now_us);
    drain();
    CHECK(find(0x701) == NULL);
    now_us += 1 * MS;
    node_process(&n, now_us);
    drain();
    CHECK(find(0x701) != NULL);
    rx_nmt(PROTO_NMT_RESET_COMMUNICATION, 1);
    CHECK_EQ(sdo_read(0x1017, 0, &v, &len), 0);
    CHECK_EQ(v, 100);
    CHECK_EQ(n.counters.sdo_aborts, 0);  /* counters restart at reset communication */
}

/* ---- CiA 402 -------------------------------------------------------------- */

static uint16_t statusword(int axis)
{
    uint32_t v = 0;
    uint8_t len = 0;
    CHECK_EQ(sdo_read((uint16_t)(0x6041u + (unsigned)axis * OD_AXIS_OFFSET), 0, &v, &len), 0);
    return (uint16_t)v;
}

static void controlword(int axis, uint16_t cw)
{
    CHECK_EQ(sdo_write((uint16_t)(0x6040u + (unsigned)axis * OD_AXIS_OFFSET), 0, cw, 2), 0);
}

static void enable(int axis)
{
    controlword(axis, 0x06);
    CHECK_EQ(statusword(axis) & 0x6F, 0x21);
    controlword(axis, 0x07);
    CHECK_EQ(statusword(axis) & 0x6F, 0x23);
    controlword(axis, 0x0F);
    CHECK_EQ(statusword(axis) & 0x6F, 0x27);
}

static void test_state_machine_pure(void)
{
    cia402_state_t s = CIA402_SWITCH_ON_DISABLED;
    s = cia402_on_controlword(s, 0, 0x0F);
    CHECK_EQ(s, CIA402_SWITCH_ON_DISABLED);  /* enable needs shutdown first */
    s = cia402_on_controlword(s, 0, 0x06);
    CHECK_EQ(s, CIA402_READY_TO_SWITCH_ON);
    CHECK_EQ(cia402_on_controlword(s, 6, 0x0F), CIA402_OPERATION_ENABLED);
    CHECK_EQ(cia402_on_controlword(s, 6, 0x02), CIA402_SWITCH_ON_DISABLED);
    CHECK_EQ(cia402_on_controlword(s, 6, 0x00), CIA402_SWITCH_ON_DISABLED);
    CHECK_EQ(cia402_on_controlword(s, 6, 0x86), CIA402_READY_TO_SWITCH_ON);
    s = CIA402_OPERATION_ENABLED;
    CHECK_EQ(cia402_on_controlword(s, 0xF, 0x07), CIA402_SWITCHED_ON);
    CHECK_EQ(cia402_on_controlword(s, 0xF, 0x06), CIA402_READY_TO_SWITCH_ON);
    CHECK_EQ(cia402_on_controlword(s, 0xF, 0x0B), CIA402_QUICK_STOP_ACTIVE);
    CHECK_EQ(cia402_on_controlword(s, 0xF, 0x0D), CIA402_SWITCH_ON_DISABLED);
    s = CIA402_QUICK_STOP_ACTIVE;
    CHECK_EQ(cia402_on_controlword(s, 0x2, 0x0F), CIA402_OPERATION_ENABLED);
    CHECK_EQ(cia402_on_controlword(s, 0x2, 0x00), CIA402_SWITCH_ON_DISABLED);
    CHECK_EQ(cia402_on_controlword(s, 0x2, 0x06), CIA402_QUICK_STOP_ACTIVE);
    s = cia402_fault(CIA402_OPERATION_ENABLED);
    CHECK_EQ(s, CIA402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(cia402_on_controlword(s, 0, 0x80), CIA402_FAULT_REACTION_ACTIVE);
    s = cia402_step(s);
    CHECK_EQ(s, CIA402_FAULT);
    CHECK_EQ(cia402_fault(s), CIA402_FAULT);
    CHECK_EQ(cia402_on_controlword(s, 0x80, 0x80), CIA402_FAULT);   /* no edge */
    CHECK_EQ(cia402_on_controlword(s, 0x00, 0x0F), CIA402_FAULT);
    CHECK_EQ(cia402_on_controlword(s, 0x0F, 0x8F), CIA402_SWITCH_ON_DISABLED);
    static const struct {
        cia402_state_t s;
        uint16_t mask, value;
    } sw[] = {
        {CIA402_SWITCH_ON_DISABLED, 0x4F, 0x40},
        {CIA402_READY_TO_SWITCH_ON, 0x6F, 0x21},
        {CIA402_SWITCHED_ON, 0x6F, 0x23},
        {CIA402_OPERATION_ENABLED, 0x6F, 0x27},
        {CIA402_QUICK_STOP_ACTIVE, 0x6F, 0x07},
        {CIA402_FAULT_REACTION_ACTIVE, 0x4F, 0x0F},
        {CIA402_FAULT, 0x4F, 0x08},
    };
    for (size_t i = 0; i < sizeof(sw) / sizeof(sw[0]); i++) {
        CHECK_EQ(cia402_statusword(sw[i].s) & sw[i].mask, sw[i].value);
    }
}

static void test_cia402_off(void)
{
    boot_cia402(false);
    CHECK_EQ(statusword(0), 0x0040);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    CHECK_EQ(statusword(0), 0x1037);
    CHECK_EQ(statusword(1), 0x1037);
    controlword(0, 0x00);  /* kept, but the axis follows the node */
    CHECK_EQ(statusword(0), 0x1037);
    rx_setpoint(0.01, 0.02, 1);
    rx_sync(1);
    drain();
    CHECK_EQ(n.counters.setpoint_accepted, 1);
    proto_feedback_t fb;
    CHECK(feedback(&fb) && fb.status == 0);
    /* host heartbeat lost: quick stop active */
    now_us += 600 * MS;
    node_process(&n, now_us);
    drain();
    CHECK_EQ(statusword(0) & 0x6F, 0x07);
    uint32_t v;
    uint8_t len;
    CHECK_EQ(sdo_read(0x607A, 0, &v, &len), 0);
    CHECK_EQ((int32_t)v, raw_of(0.01));
    CHECK_EQ(sdo_read(0x687A, 0, &v, &len), 0);
    CHECK_EQ((int32_t)v, raw_of(0.02));
    CHECK_EQ(sdo_read(0x2010, 2, &v, &len), 0);
    CHECK_EQ(v, (uint32_t)raw_of(0.02) & 0xFFFFFFu);
    CHECK_EQ(sdo_read(0x2011, 0, &v, &len), 0);
    CHECK_EQ(v, 1);
    CHECK_EQ(sdo_read(0x1001, 0, &v, &len), 0);
    CHECK_EQ(v, 0x11);
}

static void test_cia402_on(void)
{
    boot_cia402(true);
    CHECK_EQ(statusword(0), 0x0240);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    CHECK_EQ(statusword(0), 0x0240);
    /* not enabled: setpoints ignored, SYNC holds, FAULT in the feedback */
    rx_setpoint(0.01, 0.02, 1);
    rx_sync(1);
    drain();
    CHECK_EQ(n.counters.rx_ignored_disabled, 1);
    CHECK_EQ(n.counters.setpoint_accepted, 0);
    proto_feedback_t fb;
    CHECK(feedback(&fb) && fb.status == PROTO_STATUS_FAULT);
    enable(0);
    CHECK_EQ(statusword(0), 0x0237);  /* only axis 1: not following yet */
    rx_setpoint(0.01, 0.02, 2);
    CHECK_EQ(n.counters.rx_ignored_disabled, 2);
    /* axis 2 by RPDO2, with axis 1's controlword kept */
    const uint8_t cws[4][4] = {{0x0F, 0, 0x06, 0}, {0x0F, 0, 0x07, 0}, {0x0F, 0, 0x0F, 0}};
    for (int i = 0; i < 3; i++) {
        rx_raw(0x301, 4, cws[i], 0);
    }
    CHECK_EQ(n.counters.controlwords, 3);
    CHECK_EQ(statusword(0), 0x1237);
    CHECK_EQ(statusword(1), 0x1237);
    rx_sync(2);
    drain();
    rx_setpoint(0.01, 0.02, 3);
    rx_sync(3);
    drain();
    CHECK_EQ(n.counters.setpoint_accepted, 1);
    CHECK(feedback(&fb) && fb.status == 0);
    /* quick stop on axis 2: setpoints ignored */
    controlword(1, 0x02);
    CHECK_EQ(statusword(1) & 0x6F, 0x07);
    rx_setpoint(0.01, 0.02, 4);
    CHECK_EQ(n.counters.rx_ignored_disabled, 3);
    controlword(1, 0x0F);
    CHECK_EQ(statusword(1), 0x1237);
    /* setpoint timeout (node FAULT): both axes quick stop active */
    for (uint8_t c = 4; c < 4 + 20; c++) {
        rx_sync(c);
    }
    drain();
    CHECK(node_in_fault(&n));
    CHECK_EQ(statusword(0) & 0x6F, 0x07);
    CHECK_EQ(statusword(1) & 0x6F, 0x07);
    controlword(0, 0x0F);  /* not while the node is in FAULT */
    CHECK_EQ(statusword(0) & 0x6F, 0x07);
    rx_nmt(PROTO_NMT_START, 1);  /* clears the node FAULT, the axes stay */
    CHECK(!node_in_fault(&n));
    CHECK_EQ(statusword(0) & 0x6F, 0x07);
    controlword(0, 0x0F);
    controlword(1, 0x0F);
    CHECK_EQ(statusword(0), 0x1237);
    /* RPDO2: 4 bytes, operational only */
    const uint32_t bad = n.counters.rx_bad_length;
    rx_raw(0x301, 2, cws[0], 0);
    CHECK_EQ(n.counters.rx_bad_length, bad + 1);
    rx_nmt(PROTO_NMT_ENTER_PRE_OPERATIONAL, 1);
    const uint32_t idle = n.counters.rx_not_operational;
    rx_raw(0x301, 4, cws[0], 0);
    CHECK_EQ(n.counters.rx_not_operational, idle + 1);
    CHECK_EQ(n.counters.controlwords, 3);
    /* reset node: switch on disabled */
    rx_nmt(PROTO_NMT_RESET_NODE, 1);
    CHECK_EQ(statusword(0), 0x0240);
    CHECK_EQ(statusword(1), 0x0240);
}

static void test_following_error(void)
{
    boot_cia402(true);
    rx_host_heartbeat();
    rx_nmt(PROTO_NMT_START, 1);
    enable(0);
    enable(1);
    CHECK_EQ(sdo_write(0x6865, 0, 100, 4), 0);  /* axis 2: 100 increments, 2 ms */
    CHECK_EQ(sdo_write(0x6866, 0, 2, 2), 0);
    drain();
    rx_setpoint(0.0, 0.0, 1);
    rx_sync(1);
    drain();
    /* a step of 0.01 rad (20000 increments) on joint 2 */
    uint8_t c = 2;
    int syncs = 0;
    proto_emcy_t e;
    bool got = false;
    for (; c < 20 && !got; c++) {
        rx_setpoint(0.0, 0.01, c);
        rx_sync(c);
        drain();
        syncs++;
        got = emcy(&e);
    }
    CHECK(got);
    CHECK_EQ(e.code, PROTO_EMCY_FOLLOWING_ERROR);
    CHECK_EQ(e.joint, 1);
    CHECK_EQ(e.error_register, PROTO_ERREG_GENERIC | PROTO_ERREG_DEVICE_PROFILE);
    CHECK_EQ(syncs, 3);  /* beyond at the 1st, 2nd (2 ms, not more), 3rd SYNC */
    CHECK_EQ(n.counters.following_errors, 1);
    uint32_t v;
    uint8_t len;
    CHECK_EQ(sdo_read(0x68F4, 0, &v, &len), 0);
    CHECK((int32_t)v > 100);
    CHECK_EQ(statusword(1) & 0x4F, 0x0F);     /* fault reaction active */
    CHECK(statusword(1) & CIA402_SW_FOLLOWING_ERROR);
    node_process(&n, now_us);
    CHECK_EQ(statusword(1) & 0x4F, 0x08);     /* fault */
    CHECK_EQ(statusword(0) & 0x6F, 0x27);     /* axis 1 stays, but holds */
    rx_setpoint(0.0, 0.01, c);
    CHECK(n.counters.rx_ignored_disabled >= 1);
    CHECK_EQ(sdo_read(0x1001, 0, &v, &len), 0);
    CHECK_EQ(v, 0x21);
    controlword(1, 0x0F);
    CHECK_EQ(statusword(1) & 0x4F, 0x08);     /* only a fault reset leaves fault */
    drain();
    controlword(1, 0x80);                     /* rising edge of bit 7 */
    /* error reset EMCY once the last error is gone (queued before the answer) */
    CHECK(emcy(&e) && e.code == PROTO_EMCY_ERROR_RESET && e.error_register == 0);
    CHECK_EQ(statusword(1) & 0x4F, 0x40);
    controlword(1, 0x80);
    controlword(1, 0x06);
    CHECK_EQ(statusword(1) & 0x6F, 0x21);
}

/* ---- od.c by itself, on a fake application --------------------------------- */

/* The application's values, and every read and write od.c makes. */
typedef struct {
    uint32_t value[OD_VAR_COUNT][2];
} fake_app_t;

static struct {
    int reads, writes;
    od_var_t var;
    int axis;
    uint32_t value;
} seen;

static uint32_t fake_read(const void *ctx, od_var_t var, int axis)
{
    const fake_app_t *f = ctx;
    seen.reads++;
    seen.var = var;
    seen.axis = axis;
    return f->value[var][axis];
}

static uint32_t fake_write(void *ctx, od_var_t var, int axis, uint32_t value)
{
    fake_app_t *f = ctx;
    seen.writes++;
    seen.var = var;
    seen.axis = axis;
    seen.value = value;
    f->value[var][axis] = value;
    return 0;
}

static const od_app_t fake_app = {.read = fake_read, .write = fake_write};

static od_sdo_result_t fake_sdo(fake_app_t *f, od_sdo_t *sdo, uint8_t cmd, uint16_t index,
                                uint8_t sub, uint32_t v, uint8_t resp[8])
{
    const uint8_t req[8] = {
        cmd,        (uint8_t)index,    (uint8_t)(index >> 8), sub,
        (uint8_t)v, (uint8_t)(v >> 8), (uint8_t)(v >> 16),    (uint8_t)(v >> 24)};
    return od_sdo_request(sdo, &fake_app, f, req, resp);
}

/* 0x2030..0x2032: the servo model as the node was started, read-only. */
static void test_servo_objects(void)
{
    node_config_t c;
    node_config_default(&c);
    c.kp_per_s = 30.5;
    c.kv_per_s = 120.0;
    c.ts_us = 500;
    boot(&c);
    drain();
    const double want[3] = {30.5, 120.0, 500e-6};
    for (int i = 0; i < 3; i++) {
        uint32_t v = 0;
        uint8_t len = 0;
        CHECK_EQ(sdo_read((uint16_t)(0x2030 + i), 0, &v, &len), 0);
        float f;
        memcpy(&f, &v, sizeof(f));
        CHECK_EQ(len, 4);
        CHECK_MSG((double)f == (double)(float)want[i], "0x%04X: %g", 0x2030 + i, (double)f);
        CHECK_EQ(sdo_write((uint16_t)(0x2030 + i), 0, v, 4), OD_ABORT_READ_ONLY);
    }
}

static void test_od_alone(void)
{
    static fake_app_t f;
    memset(&f, 0, sizeof(f));
    memset(&seen, 0, sizeof(seen));
    od_sdo_t sdo;
    od_sdo_reset(&sdo);
    uint8_t r[8];
    /* the joint of 0x2000:2 and the axis of 0x6861 reach the application */
    f.value[OD_VAR_FEEDBACK_POSITION][1] = 0x123456u;
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x2000, 2, 0, r), OD_SDO_RESPONSE);
    CHECK(r[0] == 0x47 && le32(&r[4]) == 0x123456u);
    CHECK(seen.var == OD_VAR_FEEDBACK_POSITION && seen.axis == 1);
    f.value[OD_VAR_MODE][1] = 8;
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x6861, 0, 0, r), OD_SDO_RESPONSE);
    CHECK(r[0] == 0x4F && r[4] == 8 && seen.var == OD_VAR_MODE && seen.axis == 1);
    /* derived by od.c: the EMCY COB-ID from the node id, 0x60C2 from Ts, the
     * consumer; a PDO's COB-ID is the application's (the PDO as axis) */
    f.value[OD_VAR_NODE_ID][0] = 7;
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x1014, 0, 0, r), OD_SDO_RESPONSE);
    CHECK_EQ(le32(&r[4]), 0x87u);
    f.value[OD_VAR_PDO_COB_ID][1] = 0x307u;
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x1401, 1, 0, r), OD_SDO_RESPONSE);
    CHECK(le32(&r[4]) == 0x307u && seen.var == OD_VAR_PDO_COB_ID && seen.axis == OD_RPDO2);
    f.value[OD_VAR_CYCLE_US][0] = 250;
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x60C2, 1, 0, r), OD_SDO_RESPONSE);
    CHECK_EQ(r[4], 25);  /* 25 x 10^-5 s */
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x60C2, 2, 0, r), OD_SDO_RESPONSE);
    CHECK_EQ((int8_t)r[4], -5);
    f.value[OD_VAR_CONSUMER][0] = 0x007F2345u;
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x1016, 1, 0, r), OD_SDO_RESPONSE);
    CHECK_EQ(le32(&r[4]), 0x007F2345u);
    f.value[OD_VAR_FEEDBACK_BYTE][0] = 0xA3;
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x2020, 2, 0, r), OD_SDO_RESPONSE);
    CHECK_EQ(r[4], 0x0A);
    /* constants read nothing */
    const int reads = seen.reads;
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x1000, 0, 0, r), OD_SDO_RESPONSE);
    CHECK(le32(&r[4]) == OD_DEVICE_TYPE && seen.reads == reads);
    /* writes reach the application only once checked */
    CHECK_EQ(fake_sdo(&f, &sdo, 0x2B, 0x1017, 0, 5, r), OD_SDO_ABORTED);
    CHECK_EQ(le32(&r[4]), OD_ABORT_VALUE_LOW);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x2F, 0x6860, 0, 1, r), OD_SDO_ABORTED);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x23, 0x6065, 0, 0x01000000u, r), OD_SDO_ABORTED);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x2B, 0x6041, 0, 6, r), OD_SDO_ABORTED);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x27, 0x2010, 1, 6, r), OD_SDO_ABORTED);  /* RPDO only */
    CHECK_EQ(le32(&r[4]), OD_ABORT_READ_ONLY);
    CHECK_EQ(seen.writes, 0);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x2B, 0x6840, 0, 0x000F, r), OD_SDO_RESPONSE);
    CHECK(r[0] == 0x60 && seen.writes == 1 && seen.var == OD_VAR_CONTROLWORD && seen.axis == 1 &&
          seen.value == 0x000F);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x2B, 0x1017, 0, 10, r), OD_SDO_RESPONSE);
    CHECK(seen.writes == 2 && seen.var == OD_VAR_HEARTBEAT_MS && seen.value == 10);
    /* a segmented upload of the device name; a client abort is silent */
    CHECK_EQ(fake_sdo(&f, &sdo, 0x40, 0x1008, 0, 0, r), OD_SDO_RESPONSE);
    CHECK(r[0] == 0x41 && r[4] == sizeof(OD_DEVICE_NAME) - 1);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x60, 0, 0, 0, r), OD_SDO_RESPONSE);
    CHECK(r[0] == 0x00 && memcmp(&r[1], "cocont", 6) == 0);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x80, 0x1008, 0, 0, r), OD_SDO_SILENT);
    CHECK_EQ(fake_sdo(&f, &sdo, 0x70, 0, 0, 0, r), OD_SDO_ABORTED);  /* no transfer any more */
    /* the units */
    CHECK_EQ(od_increments(0.5), 1000000);
    CHECK_EQ(od_increments(5.0), 8388607);  /* int24 */
    CHECK_EQ(od_increments_per_s(-1.0), -2000000);
    CHECK_EQ(od_increments_per_s(2000.0), INT32_MAX);
}

void test_od(const char *eds_path)
{
    test_od_alone();
    test_state_machine_pure();
    test_eds(eds_path);
    test_servo_objects();
    test_aborts();
    test_cia402_off();
    test_cia402_on();
    test_following_error();
}
