/*
 * cli.c - argument parsing; see cli.h.
 */
#include "cli.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char cli_node_usage[] =
    "usage: cocontour-node [--node-id N] [--channel IFACE] [--kp KP] [--kv KV]\n"
    "                      [--ts-us TS] [--accel-limit A1,A2] [--vel-limit V1,V2]\n"
    "                      [--heartbeat-ms MS] [--host-timeout-ms MS] [--max-missed N]\n"
    "                      [--no-cia402] [--pin-cpu]\n"
    "\n"
    "One robot's servo node on SocketCAN: NMT slave, SYNC-driven discrete servo\n"
    "of both joints, feedback per SYNC (proto/README.md).\n"
    "\n"
    "  --node-id N           CANopen node id, 1..126 (default 1)\n"
    "  --channel IFACE       CAN interface (default vcan0)\n"
    "  --kp KP               position loop gain, 1/s (default 25)\n"
    "  --kv KV               velocity loop gain, 1/s (default 150)\n"
    "  --ts-us TS            servo sample time, us, 1..1000000 (default 1000)\n"
    "  --accel-limit A1,A2   joint acceleration limits, rad/s^2 (default 0.63,0.63);\n"
    "                        a setpoint needing more is refused (LIMIT, EMCY 0xFF01)\n"
    "  --vel-limit V1,V2     joint velocity limits, rad/s (default none); a setpoint\n"
    "                        needing more is refused (LIMIT, EMCY 0xFF02)\n"
    "  --heartbeat-ms MS     heartbeat period, 0 = off, <= 65535 (default 100)\n"
    "  --host-timeout-ms MS  host heartbeat timeout, 0 = off, <= 65535 (default 500)\n"
    "  --max-missed N        quick stop after N consecutive SYNCs without a valid\n"
    "                        setpoint (EMCY 0x8250), 0 = off, <= 65535 (default 20)\n"
    "  --no-cia402           follow setpoints whenever operational, the axes showing\n"
    "                        \"operation enabled\" (no CiA 402 state machine); by\n"
    "                        default setpoints are followed only while both CiA 402\n"
    "                        axes are in \"operation enabled\" (controlwords\n"
    "                        0x6040/0x6840 by SDO or RPDO2; following error fault,\n"
    "                        EMCY 0x8611), as cocontour upload drives them\n"
    "  --cia402              the default, accepted for older scripts\n"
    "  --pin-cpu             stay on the CPU the node starts on, so that on vcan its\n"
    "                        frames reach the bus in the order sent (slower under\n"
    "                        emulation); by default the kernel may move it\n"
    "  -h, --help            show this help\n";

const char cli_replay_usage[] =
    "usage: servo-replay [--kp KP] [--kv KV] [--ts-us TS] < setpoints\n"
    "\n"
    "Reads one joint setpoint u_k (rad) per line on stdin and prints the servo\n"
    "output y_k per line (%.17g): y_0 = u_0 (at rest there), then y_{k+1} after\n"
    "one sample with u_k. Same model and defaults as cocontour-node.\n"
    "\n"
    "  --kp KP      position loop gain, 1/s (default 25)\n"
    "  --kv KV      velocity loop gain, 1/s (default 150)\n"
    "  --ts-us TS   sample time, us, 1..1000000 (default 1000)\n"
    "  -h, --help   show this help\n";

/* ---- value parsers ------------------------------------------------------ */

int cli_parse_positive(const char *option, const char *text, bool allow_zero, double *out,
                       char *err, size_t err_size)
{
    const char *what = allow_zero ? "a number >= 0" : "a positive number";
    if (text[0] == '\0' || isspace((unsigned char)text[0])) {
        (void)snprintf(err, err_size, "%s: expected %s, got '%s'", option, what, text);
        return -1;
    }
    char *end = NULL;
    errno = 0;
    const double v = strtod(text, &end);
    if (*end != '\0' || errno == ERANGE || !isfinite(v) || v < 0.0 || (!allow_zero && v == 0.0)) {
        (void)snprintf(err, err_size, "%s: expected %s, got '%s'", option, what, text);
        return -1;
    }
    *out = v;
    return 0;
}

int cli_parse_uint(const char *option, const char *text, uint32_t min, uint32_t max, uint32_t *out,
                   char *err, size_t err_size)
{
    if (!isdigit((unsigned char)text[0])) {
        (void)snprintf(err, err_size, "%s: expected an integer %u..%u, got '%s'", option,
                       (unsigned)min, (unsigned)max, text);
        return -1;
    }
    char *end = NULL;
    errno = 0;
    const unsigned long v = strtoul(text, &end, 10);
    if (*end != '\0' || errno == ERANGE || v < min || v > max) {
        (void)snprintf(err, err_size, "%s: expected an integer %u..%u, got '%s'", option,
                       (unsigned)min, (unsigned)max, text);
        return -1;
    }
    *out = (uint32_t)v;
    return 0;
}

/* "A1,A2": two numbers > 0 (or >= 0). */
static int parse_pair(const char *option, const char *text, const char *unit, double out[2],
                      char *err, size_t err_size)
{
    const char *comma = strchr(text, ',');
    char first[64];
    const size_t first_len = comma ? (size_t)(comma - text) : 0;
    if (comma == NULL || strchr(comma + 1, ',') != NULL || first_len >= sizeof(first)) {
        (void)snprintf(err, err_size, "%s: expected two positive numbers V1,V2 (%s), got '%s'",
                       option, unit, text);
        return -1;
    }
    memcpy(first, text, first_len);
    first[first_len] = '\0';
    double v[2];
    if (cli_parse_positive(option, first, false, &v[0], err, err_size) != 0 ||
        cli_parse_positive(option, comma + 1, false, &v[1], err, err_size) != 0) {
        (void)snprintf(err, err_size, "%s: expected two positive numbers V1,V2 (%s), got '%s'",
                       option, unit, text);
        return -1;
    }
    out[0] = v[0];
    out[1] = v[1];
    return 0;
}

/* ---- the option loop ---------------------------------------------------- */

typedef int (*option_handler)(void *opt, const char *name, const char *value, char *err,
                              size_t err_size);

typedef struct {
    const char *name;        /* "--kp" */
    bool takes_value;
    option_handler handle;
} option_spec_t;

static int parse_options(const option_spec_t *specs, size_t n_specs, void *opt, int argc,
                         const char *const argv[], char *err, size_t err_size)
{
    for (int i = 1; i < argc; i++) {
        const char *arg = argv[i];
        if (strcmp(arg, "-h") == 0) {
            arg = "--help";
        }
        if (strncmp(arg, "--", 2) != 0 || arg[2] == '\0') {
            (void)snprintf(err, err_size, "unexpected argument '%s'", arg);
            return -1;
        }
        const char *eq = strchr(arg, '=');
        const size_t name_len = eq ? (size_t)(eq - arg) : strlen(arg);
        const option_spec_t *spec = NULL;
        for (size_t s = 0; s < n_specs; s++) {
            if (strlen(specs[s].name) == name_len && strncmp(specs[s].name, arg, name_len) == 0) {
                spec = &specs[s];
                break;
            }
        }
        if (spec == NULL) {
            (void)snprintf(err, err_size, "unknown option '%.*s'", (int)name_len, arg);
            return -1;
        }
        const char *value = NULL;
        if (spec->takes_value) {
            if (eq != NULL) {
                value = eq + 1;
            } else if (i + 1 < argc) {
                value = argv[++i];
            } else {
                (void)snprintf(err, err_size, "%s: missing value", spec->name);
                return -1;
            }
        } else if (eq != NULL) {
            (void)snprintf(err, err_size, "%s: takes no value", spec->name);
            return -1;
        }
        if (spec->handle(opt, spec->name, value, err, err_size) != 0) {
            return -1;
        }
    }
    return 0;
}

/* ---- cocontour-node ----------------------------------------------------- */

static int node_help(void *o, const char *name, const char *value, char *err, size_t n)
{
    (void)name;
    (void)value;
    (void)err;
    (void)n;
    ((cli_node_options_t *)o)->help = true;
    return 0;
}

static int node_id(void *o, const char *name, const char *value, char *err, size_t n)
{
    uint32_t v;
    if (cli_parse_uint(name, value, PROTO_NODE_ID_MIN, NODE_ID_MAX, &v, err, n) != 0) {
        return -1;
    }
    ((cli_node_options_t *)o)->node.node_id = (uint8_t)v;
    return 0;
}

static int node_channel(void *o, const char *name, const char *value, char *err, size_t n)
{
    const size_t len = strlen(value);
    if (len == 0 || len >= 16) { /* IFNAMSIZ */
        (void)snprintf(err, n, "%s: expected an interface name of 1 to 15 characters, got '%s'",
                       name, value);
        return -1;
    }
    ((cli_node_options_t *)o)->channel = value;
    return 0;
}

static int node_kp(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_positive(name, value, false, &((cli_node_options_t *)o)->node.kp_per_s, err,
                              n);
}

static int node_kv(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_positive(name, value, false, &((cli_node_options_t *)o)->node.kv_per_s, err,
                              n);
}

static int node_ts(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_uint(name, value, 1, CLI_TS_US_MAX, &((cli_node_options_t *)o)->node.ts_us,
                          err, n);
}

static int node_accel(void *o, const char *name, const char *value, char *err, size_t n)
{
    return parse_pair(name, value, "rad/s^2", ((cli_node_options_t *)o)->node.accel_limit_rad_s2,
                      err, n);
}

static int node_vel(void *o, const char *name, const char *value, char *err, size_t n)
{
    return parse_pair(name, value, "rad/s", ((cli_node_options_t *)o)->node.vel_limit_rad_s, err,
                      n);
}

static int node_heartbeat(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_uint(name, value, 0, NODE_TIME_MS_MAX,
                          &((cli_node_options_t *)o)->node.heartbeat_period_ms, err, n);
}

static int node_host_timeout(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_uint(name, value, 0, NODE_TIME_MS_MAX,
                          &((cli_node_options_t *)o)->node.host_timeout_ms, err, n);
}

static int node_max_missed(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_uint(name, value, 0, NODE_MAX_MISSED_MAX,
                          &((cli_node_options_t *)o)->node.max_missed, err, n);
}

static int node_cia402(void *o, const char *name, const char *value, char *err, size_t n)
{
    (void)value;
    (void)err;
    (void)n;
    ((cli_node_options_t *)o)->node.cia402 = strcmp(name, "--no-cia402") != 0;
    return 0;
}

static int node_pin_cpu(void *o, const char *name, const char *value, char *err, size_t n)
{
    (void)name;
    (void)value;
    (void)err;
    (void)n;
    ((cli_node_options_t *)o)->pin_cpu = true;
    return 0;
}

/* The gains and Ts together (servo.h): one line saying which bound and how to meet it. */
static int check_gains(const node_config_t *c, char *err, size_t err_size)
{
    servo_loop_t loop;
    const servo_gains_t v =
        servo_check_gains(c->kp_per_s, c->kv_per_s, (double)c->ts_us * 1e-6, &loop);
    if (v == SERVO_GAINS_OK) {
        return 0;
    }
    char why[CLI_ERROR_MAX];
    switch (v) {
    case SERVO_GAINS_UNDERDAMPED:
        (void)snprintf(why, sizeof(why),
                       "damping ratio sqrt(Kv/Kp)/2 = %.3g is below 0.707: the servo would ring "
                       "(need Kv >= 2 Kp)",
                       loop.zeta);
        break;
    case SERVO_GAINS_OVERDAMPED:
        (void)snprintf(why, sizeof(why),
                       "damping ratio sqrt(Kv/Kp)/2 = %.3g is above 3: the servo would creep "
                       "(need Kv <= 36 Kp)",
                       loop.zeta);
        break;
    case SERVO_GAINS_TS_COARSE:
        (void)snprintf(why, sizeof(why),
                       "the fastest closed-loop pole times Ts is %.3g, above 0.25: Ts is not "
                       "small against the servo's time constants (a shorter --ts-us, or "
                       "smaller gains)",
                       loop.fast_ts);
        break;
    case SERVO_GAINS_TS_FINE:
        (void)snprintf(why, sizeof(why),
                       "the slowest closed-loop decay rate times Ts is %.3g, below 0.00407: "
                       "the servo's response would not die out within the 4096 samples the "
                       "limit rule sums (a longer --ts-us, or larger gains)",
                       loop.slow_ts);
        break;
    default:
        (void)snprintf(why, sizeof(why), "gains and Ts must be finite and positive");
        break;
    }
    (void)snprintf(err, err_size, "--kp %g --kv %g --ts-us %u: %s", c->kp_per_s, c->kv_per_s,
                   (unsigned)c->ts_us, why);
    return -1;
}

int cli_parse_node(cli_node_options_t *opt, int argc, const char *const argv[], char *err,
                   size_t err_size)
{
    static const option_spec_t specs[] = {
        {"--help", false, node_help},
        {"--node-id", true, node_id},
        {"--channel", true, node_channel},
        {"--kp", true, node_kp},
        {"--kv", true, node_kv},
        {"--ts-us", true, node_ts},
        {"--accel-limit", true, node_accel},
        {"--vel-limit", true, node_vel},
        {"--heartbeat-ms", true, node_heartbeat},
        {"--host-timeout-ms", true, node_host_timeout},
        {"--max-missed", true, node_max_missed},
        {"--cia402", false, node_cia402},
        {"--no-cia402", false, node_cia402},
        {"--pin-cpu", false, node_pin_cpu},
    };
    memset(opt, 0, sizeof(*opt));
    node_config_default(&opt->node);
    opt->node.cia402 = true;  /* the process is a CiA 402 drive; the library default is off */
    opt->channel = "vcan0";
    if (parse_options(specs, sizeof(specs) / sizeof(specs[0]), opt, argc, argv, err, err_size) !=
        0) {
        return -1;
    }
    return opt->help ? 0 : check_gains(&opt->node, err, err_size);
}

/* ---- servo-replay ------------------------------------------------------- */

static int replay_help(void *o, const char *name, const char *value, char *err, size_t n)
{
    (void)name;
    (void)value;
    (void)err;
    (void)n;
    ((cli_replay_options_t *)o)->help = true;
    return 0;
}

static int replay_kp(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_positive(name, value, false, &((cli_replay_options_t *)o)->kp_per_s, err, n);
}

static int replay_kv(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_positive(name, value, false, &((cli_replay_options_t *)o)->kv_per_s, err, n);
}

static int replay_ts(void *o, const char *name, const char *value, char *err, size_t n)
{
    return cli_parse_uint(name, value, 1, CLI_TS_US_MAX, &((cli_replay_options_t *)o)->ts_us, err,
                          n);
}

int cli_parse_replay(cli_replay_options_t *opt, int argc, const char *const argv[], char *err,
                     size_t err_size)
{
    static const option_spec_t specs[] = {
        {"--help", false, replay_help},
        {"--kp", true, replay_kp},
        {"--kv", true, replay_kv},
        {"--ts-us", true, replay_ts},
    };
    node_config_t defaults;
    node_config_default(&defaults);
    memset(opt, 0, sizeof(*opt));
    opt->kp_per_s = defaults.kp_per_s;
    opt->kv_per_s = defaults.kv_per_s;
    opt->ts_us = defaults.ts_us;
    return parse_options(specs, sizeof(specs) / sizeof(specs[0]), opt, argc, argv, err, err_size);
}
