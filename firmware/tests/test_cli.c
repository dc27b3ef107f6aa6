/*
 * test_cli.c - argument parsing of cocontour-node and servo-replay.
 */
#include <string.h>

#include "check.h"
#include "cli.h"

#define ARGC(a) ((int)(sizeof(a) / sizeof((a)[0])))

static char err[CLI_ERROR_MAX];

/* Parse; on failure the message must name `option`. */
static int parse_node(cli_node_options_t *opt, int argc, const char *argv[])
{
    err[0] = '\0';
    return cli_parse_node(opt, argc, argv, err, sizeof(err));
}

static void check_node_error(int argc, const char *argv[], const char *option)
{
    cli_node_options_t opt;
    const int rc = parse_node(&opt, argc, argv);
    CHECK_MSG(rc == -1 && strstr(err, option) != NULL, "'%s' not named in '%s'", option, err);
}

static void test_node_defaults(void)
{
    const char *argv[] = {"cocontour-node"};
    cli_node_options_t opt;
    CHECK_EQ(parse_node(&opt, ARGC(argv), argv), 0);
    CHECK(strcmp(opt.channel, "vcan0") == 0);
    CHECK_EQ(opt.node.node_id, 1);
    CHECK(opt.node.kp_per_s == 25.0 && opt.node.kv_per_s == 150.0);
    CHECK_EQ(opt.node.ts_us, 1000);
    CHECK(opt.node.accel_limit_rad_s2[0] == 0.63 && opt.node.accel_limit_rad_s2[1] == 0.63);
    CHECK(opt.node.vel_limit_rad_s[0] == 0.0 && opt.node.vel_limit_rad_s[1] == 0.0);
    CHECK_EQ(opt.node.heartbeat_period_ms, 100);
    CHECK_EQ(opt.node.host_timeout_ms, 500);
    CHECK_EQ(opt.node.max_missed, 20);
    CHECK(opt.node.cia402);  /* the process is a CiA 402 drive (cocontour upload drives it) */
    CHECK_EQ(opt.node.following_error_window, 200000);
    CHECK_EQ(opt.node.following_error_timeout_ms, 50);
    CHECK(!opt.help);
}

static void test_node_options(void)
{
    const char *argv[] = {"cocontour-node",
                          "--node-id",
                          "2",
                          "--channel=can1",
                          "--kp",
                          "30.5",
                          "--kv=120",
                          "--ts-us",
                          "500",
                          "--accel-limit",
                          "0.5,0.75",
                          "--vel-limit=1,2.5",
                          "--heartbeat-ms",
                          "0",
                          "--host-timeout-ms",
                          "1000",
                          "--max-missed",
                          "5",
                          "--cia402"};
    cli_node_options_t opt;
    CHECK_EQ(parse_node(&opt, ARGC(argv), argv), 0);
    CHECK(opt.node.cia402);
    const char *no402[] = {"cocontour-node", "--no-cia402"};
    cli_node_options_t opt_off;
    CHECK_EQ(parse_node(&opt_off, ARGC(no402), no402), 0);
    CHECK(!opt_off.node.cia402);
    const char *off_on[] = {"cocontour-node", "--no-cia402", "--cia402"};
    CHECK_EQ(parse_node(&opt_off, ARGC(off_on), off_on), 0);
    CHECK(opt_off.node.cia402);  /* the last one wins */
    CHECK(!opt_off.pin_cpu);     /* by default the kernel may move the node */
    const char *pin[] = {"cocontour-node", "--pin-cpu"};
    cli_node_options_t opt_pin;
    CHECK_EQ(parse_node(&opt_pin, ARGC(pin), pin), 0);
    CHECK(opt_pin.pin_cpu);
    CHECK_EQ(opt.node.node_id, 2);
    CHECK(strcmp(opt.channel, "can1") == 0);
    CHECK(opt.node.kp_per_s == 30.5 && opt.node.kv_per_s == 120.0);
    CHECK_EQ(opt.node.ts_us, 500);
    CHECK(opt.node.accel_limit_rad_s2[0] == 0.5 && opt.node.accel_limit_rad_s2[1] == 0.75);
    CHECK(opt.node.vel_limit_rad_s[0] == 1.0 && opt.node.vel_limit_rad_s[1] == 2.5);
    CHECK_EQ(opt.node.heartbeat_period_ms, 0);
    CHECK_EQ(opt.node.host_timeout_ms, 1000);
    CHECK_EQ(opt.node.max_missed, 5);
    /* the result is a valid node configuration */
    static node_t node;
    CHECK_EQ(node_init(&node, &opt.node), 0);

    const char *help[] = {"cocontour-node", "--kp", "3", "-h"};
    CHECK_EQ(parse_node(&opt, ARGC(help), help), 0);
    CHECK(opt.help);

    /* --max-missed 0 = off and 65535 are valid node configurations */
    const char *off[] = {"cocontour-node", "--max-missed=0"};
    CHECK_EQ(parse_node(&opt, ARGC(off), off), 0);
    CHECK_EQ(opt.node.max_missed, 0);
    CHECK_EQ(node_init(&node, &opt.node), 0);
    const char *most[] = {"cocontour-node", "--max-missed", "65535"};
    CHECK_EQ(parse_node(&opt, ARGC(most), most), 0);
    CHECK_EQ(node_init(&node, &opt.node), 0);
    CHECK(strstr(cli_node_usage, "--max-missed N") != NULL);
}

/* Gains outside the physical range (servo.h): refused with the bound broken. */
static void test_node_gain_bounds(void)
{
    const char *a1[] = {"x", "--kp", "1e300"};
    check_node_error(ARGC(a1), a1, "--kp 1e+300 --kv 150 --ts-us 1000: damping ratio");
    CHECK(strstr(err, "below 0.707") != NULL);
    const char *a2[] = {"x", "--kp=1e-300"};
    check_node_error(ARGC(a2), a2, "above 3");
    const char *a3[] = {"x", "--ts-us", "10000"};
    check_node_error(ARGC(a3), a3, "the fastest closed-loop pole times Ts is 1.18, above 0.25");
    const char *a4[] = {"x", "--kp", "2.5", "--kv", "15", "--ts-us", "1000"};
    check_node_error(ARGC(a4), a4, "below 0.00407");
    /* the same gains at 10 ms: the loop scaled with Ts */
    const char *a5[] = {"x", "--kp", "2.5", "--kv", "15", "--ts-us", "10000"};
    cli_node_options_t opt;
    CHECK_EQ(parse_node(&opt, ARGC(a5), a5), 0);
    /* --help is not judged */
    const char *a6[] = {"x", "--kp", "1e300", "--help"};
    CHECK_EQ(parse_node(&opt, ARGC(a6), a6), 0);
    CHECK(opt.help);
}

static void test_node_errors(void)
{
    const char *a1[] = {"x", "--kp", "abc"};
    check_node_error(ARGC(a1), a1, "--kp");
    const char *a2[] = {"x", "--kv", "-1"};
    check_node_error(ARGC(a2), a2, "--kv");
    const char *a3[] = {"x", "--kp", "0"};
    check_node_error(ARGC(a3), a3, "--kp");
    const char *a4[] = {"x", "--node-id", "127"};
    check_node_error(ARGC(a4), a4, "--node-id");
    const char *a5[] = {"x", "--node-id", "0"};
    check_node_error(ARGC(a5), a5, "--node-id");
    const char *a6[] = {"x", "--node-id", "1x"};
    check_node_error(ARGC(a6), a6, "--node-id");
    const char *a7[] = {"x", "--ts-us", "-5"};
    check_node_error(ARGC(a7), a7, "--ts-us");
    const char *a8[] = {"x", "--accel-limit", "0.63"};
    check_node_error(ARGC(a8), a8, "--accel-limit");
    const char *a9[] = {"x", "--accel-limit", "0.63,0.63,1"};
    check_node_error(ARGC(a9), a9, "--accel-limit");
    const char *a10[] = {"x", "--vel-limit", "1,nan"};
    check_node_error(ARGC(a10), a10, "--vel-limit");
    const char *a11[] = {"x", "--heartbeat-ms", "65536"};
    check_node_error(ARGC(a11), a11, "--heartbeat-ms");
    const char *a12[] = {"x", "--host-timeout-ms"};
    check_node_error(ARGC(a12), a12, "--host-timeout-ms");
    const char *a13[] = {"x", "--channel", "a-very-long-interface-name"};
    check_node_error(ARGC(a13), a13, "--channel");
    const char *a14[] = {"x", "--frobnicate", "1"};
    check_node_error(ARGC(a14), a14, "--frobnicate");
    const char *a15[] = {"x", "vcan0"};
    check_node_error(ARGC(a15), a15, "vcan0");
    const char *a16[] = {"x", "--help=yes"};
    check_node_error(ARGC(a16), a16, "--help");
    const char *a_cia402[] = {"x", "--cia402=1"};
    check_node_error(ARGC(a_cia402), a_cia402, "--cia402: takes no value");
    const char *a_no_cia402[] = {"x", "--no-cia402=1"};
    check_node_error(ARGC(a_no_cia402), a_no_cia402, "--no-cia402: takes no value");
    const char *a_pin[] = {"x", "--pin-cpu=0"};
    check_node_error(ARGC(a_pin), a_pin, "--pin-cpu: takes no value");
    const char *a17[] = {"x", "--kp", " 25"};
    check_node_error(ARGC(a17), a17, "--kp");
    const char *a18[] = {"x", "--kp", "1e999"};
    check_node_error(ARGC(a18), a18, "--kp");
    const char *a19[] = {"x", "--node-id", "99999999999999999999"};
    check_node_error(ARGC(a19), a19, "--node-id");
    const char *a20[] = {"x", "--max-missed", "65536"};
    check_node_error(ARGC(a20), a20, "--max-missed");
    const char *a21[] = {"x", "--max-missed", "-1"};
    check_node_error(ARGC(a21), a21, "--max-missed");
    const char *a22[] = {"x", "--max-missed", "20x"};
    check_node_error(ARGC(a22), a22, "--max-missed");
    const char *a23[] = {"x", "--max-missed"};
    check_node_error(ARGC(a23), a23, "--max-missed");
}

static void test_replay(void)
{
    cli_replay_options_t opt;
    const char *a1[] = {"servo-replay"};
    CHECK_EQ(cli_parse_replay(&opt, ARGC(a1), a1, err, sizeof(err)), 0);
    CHECK(opt.kp_per_s == 25.0 && opt.kv_per_s == 150.0 && opt.ts_us == 1000);
    const char *a2[] = {"servo-replay", "--kp", "100", "--kv", "50", "--ts-us", "250"};
    CHECK_EQ(cli_parse_replay(&opt, ARGC(a2), a2, err, sizeof(err)), 0);
    CHECK(opt.kp_per_s == 100.0 && opt.kv_per_s == 50.0 && opt.ts_us == 250);
    const char *a3[] = {"servo-replay", "--node-id", "1"};
    CHECK_EQ(cli_parse_replay(&opt, ARGC(a3), a3, err, sizeof(err)), -1);
    CHECK(strstr(err, "--node-id") != NULL);
    const char *a4[] = {"servo-replay", "--ts-us", "0"};
    CHECK_EQ(cli_parse_replay(&opt, ARGC(a4), a4, err, sizeof(err)), -1);
    CHECK(strstr(err, "--ts-us") != NULL);
}

void test_cli(void)
{
    test_node_defaults();
    test_node_options();
    test_node_errors();
    test_node_gain_bounds();
    test_replay();
}
