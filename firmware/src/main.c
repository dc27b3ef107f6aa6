/*
 * main.c - cocontour-node: wires the SocketCAN port to the node state
 * machine. Owns the arguments, the signals, the clock (CLOCK_MONOTONIC) and
 * all printing (a start line and an exit summary, both on stderr).
 *
 * Exit status: 0 after SIGINT/SIGTERM (nothing is sent after the signal),
 * 1 on a bus or system error, 2 on bad arguments.
 */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "cli.h"
#include "node.h"
#include "port.h"

#define PROG "cocontour-node"

_Static_assert(NODE_RX_FILTERS <= PORT_FILTER_MAX, "the port takes every filter of the node");
#define PENDING_BATCH_MAX 64     /* frames read and handled before the timers run */
_Static_assert(PENDING_BATCH_MAX <= PORT_RECV_BATCH_MAX, "a batch is read in one system call");
#define RECV_TIMEOUT_MAX_MS 100  /* bounds the wait when a signal races the poll */

static volatile sig_atomic_t g_stop = 0;

static void on_signal(int signo)
{
    (void)signo;
    g_stop = 1;
}

static int install_signals(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_signal;
    if (sigemptyset(&sa.sa_mask) != 0) {
        perror(PROG ": sigemptyset");
        return -1;
    }
    sa.sa_flags = 0;  /* no SA_RESTART: poll() returns EINTR at once */
    if (sigaction(SIGINT, &sa, NULL) != 0 || sigaction(SIGTERM, &sa, NULL) != 0) {
        perror(PROG ": sigaction");
        return -1;
    }
    return 0;
}

static int monotonic_us(uint64_t *now_us)
{
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) != 0) {
        perror(PROG ": clock_gettime(CLOCK_MONOTONIC)");
        return -1;
    }
    *now_us = (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
    return 0;
}

/* Send what the node queued, a batch per system call, unless a signal
 * asked to stop. */
static int drain(node_t *node, port_t *port, uint32_t *dropped)
{
    node_frame_t frames[PORT_SEND_BATCH_MAX];
    while (!g_stop) {
        size_t count = 0;
        while (count < PORT_SEND_BATCH_MAX && node_pop_tx(node, &frames[count])) {
            count++;
        }
        if (count == 0) {
            return 0;
        }
        size_t lost = 0;
        if (port_send_batch(port, frames, count, &lost) != 0) {
            fprintf(stderr, PROG ": error: %s\n", port->error);
            return -1;
        }
        *dropped = lost > UINT32_MAX - *dropped ? UINT32_MAX : *dropped + (uint32_t)lost;
    }
    return 0;
}

/* One batch of received frames (node.h, node_on_rx_batch()). */
typedef struct {
    node_frame_t frames[PENDING_BATCH_MAX];
    uint64_t read_us[PENDING_BATCH_MAX];
    size_t count;
    bool queue_empty;
    uint64_t now_us;  /* the clock, read once after the batch was read */
} batch_t;

/*
 * Read what waits in the receive queue, up to PENDING_BATCH_MAX frames, in
 * one go, waiting up to timeout_ms only if none waits; then read the clock
 * once, into now_us and every read_us[i]: each frame of the batch was read
 * at or before that time. Returns 0, or -1 after printing the error.
 */
static int read_batch(port_t *port, int timeout_ms, batch_t *b)
{
    b->count = 0;
    b->queue_empty = false;
    if (port_recv_batch(port, b->frames, PENDING_BATCH_MAX, timeout_ms, &b->count) != 0) {
        fprintf(stderr, PROG ": error: %s\n", port->error);
        return -1;
    }
    b->queue_empty = b->count < PENDING_BATCH_MAX;
    if (monotonic_us(&b->now_us) != 0) {
        return -1;
    }
    for (size_t i = 0; i < b->count; i++) {
        b->read_us[i] = b->now_us;
    }
    return 0;
}

/* Poll timeout: until the node's next timer, at most RECV_TIMEOUT_MAX_MS. */
static int recv_timeout_ms(const node_t *node, uint64_t now_us)
{
    const uint64_t wait_us = node_next_timer_us(node, now_us);
    const uint64_t wait_ms = wait_us / 1000u + (wait_us % 1000u != 0);
    return wait_ms > RECV_TIMEOUT_MAX_MS ? RECV_TIMEOUT_MAX_MS : (int)wait_ms;
}

static const char *state_name(uint8_t state)
{
    switch (state) {
    case PROTO_STATE_BOOT_UP:
        return "boot-up";
    case PROTO_STATE_STOPPED:
        return "stopped";
    case PROTO_STATE_OPERATIONAL:
        return "operational";
    case PROTO_STATE_PRE_OPERATIONAL:
        return "pre-operational";
    default:
        return "?";
    }
}

/* ", FAULT (host heartbeat lost, setpoint timeout)" or "". */
static void describe_fault(const node_t *node, char *buf, size_t size)
{
    buf[0] = '\0';
    if (!node_in_fault(node)) {
        return;
    }
    const bool host = (node->fault & NODE_FAULT_HOST_LOST) != 0;
    const bool setpoint = (node->fault & NODE_FAULT_SETPOINT_TIMEOUT) != 0;
    (void)snprintf(buf, size, ", FAULT (quick stop: %s%s%s)", host ? "host heartbeat lost" : "",
                   host && setpoint ? ", " : "", setpoint ? "setpoint timeout" : "");
}

static void print_summary(const node_t *node, const port_t *port, uint32_t tx_dropped)
{
    const node_counters_t *c = &node->counters;
    char fault[96];
    describe_fault(node, fault, sizeof(fault));
    char rx_drops[32] = "not reported by this kernel";
    if (port->rx_drops_known) {
        (void)snprintf(rx_drops, sizeof(rx_drops), "%u", (unsigned)port->rx_drops);
    }
    /* one line of the summary per line here (clang-format would pack PROG onto the
     * previous literal) */
    /* clang-format off */
    fprintf(stderr,
            PROG ": node %u on %s exiting (%s%s): syncs %u, missed %u, rejected %u, "
            "setpoint timeouts %u\n"
            PROG ":   setpoints accepted %u, crc %u, stale %u, repeat %u, beyond limits %u, "
            "unused %u, ignored in fault %u\n"
            PROG ":   rx %u: bad length %u, bad value %u, rtr %u, fd %u, error frames %u, "
            "extended %u, foreign %u, own cob-id %u, unknown %u, unsupported %u, "
            "not operational %u\n"
            PROG ":   nmt %u, host heartbeats %u, host timeouts %u, own stalls %u, emcy %u, "
            "sync gaps %u, sync stale %u, feedback saturated %u, tx %u, tx queue overflow %u, tx dropped %u\n"
            PROG ":   sdo %u (aborted %u), controlwords %u, following errors %u, "
            "ignored while disabled %u\n"
            PROG ":   rx queue drops %s\n",
            (unsigned)node->config.node_id, port->ifname, state_name(node_nmt_state(node)), fault,
            (unsigned)c->syncs, (unsigned)c->missed, (unsigned)c->rejected,
            (unsigned)c->setpoint_timeouts, (unsigned)c->setpoint_accepted,
            (unsigned)c->setpoint_crc, (unsigned)c->setpoint_stale, (unsigned)c->setpoint_repeat,
            (unsigned)c->setpoint_limit, (unsigned)c->setpoint_unused,
            (unsigned)c->rx_ignored_fault, (unsigned)c->rx_frames, (unsigned)c->rx_bad_length,
            (unsigned)c->rx_bad_value, (unsigned)c->rx_rtr_frames,
            (unsigned)c->rx_fd_frames, (unsigned)c->rx_error_frames, (unsigned)c->rx_extended,
            (unsigned)c->rx_foreign, (unsigned)c->rx_own_cob_id, (unsigned)c->rx_unknown,
            (unsigned)c->rx_unsupported, (unsigned)c->rx_not_operational,
            (unsigned)c->nmt_commands, (unsigned)c->host_heartbeats, (unsigned)c->host_timeouts,
            (unsigned)c->own_stalls, (unsigned)c->emcy_sent, (unsigned)c->sync_gaps,
            (unsigned)c->sync_stale,
            (unsigned)c->feedback_saturated, (unsigned)c->tx_frames, (unsigned)c->tx_overflow,
            (unsigned)tx_dropped,
            (unsigned)c->sdo_requests, (unsigned)c->sdo_aborts, (unsigned)c->controlwords,
            (unsigned)c->following_errors, (unsigned)c->rx_ignored_disabled, rx_drops);
    /* clang-format on */
}

static int run(const cli_node_options_t *opt)
{
    static node_t node;  /* large (TX ring); static, not on the stack */
    if (node_init(&node, &opt->node) != 0) {
        fprintf(stderr, PROG ": error: invalid configuration\n");
        return 2;
    }
    if (install_signals() != 0) {
        return 1;
    }
    /* Before the first frame: its frames then reach the bus in order (port.h). */
    errno = 0;
    const int cpu = opt->pin_cpu ? port_pin_cpu() : -1;
    char pinned[96];
    if (cpu >= 0) {
        (void)snprintf(pinned, sizeof(pinned), "on CPU %d", cpu);
    } else if (opt->pin_cpu) {
        (void)snprintf(pinned, sizeof(pinned), "not pinned (%s)",
                       errno != 0 ? strerror(errno) : "no CPU number from sched_getcpu");
    } else {
        (void)snprintf(pinned, sizeof(pinned), "any CPU");
    }
    port_t port;
    if (port_open(&port, opt->channel) != 0) {
        fprintf(stderr, PROG ": error: %s\n", port.error);
        return 1;
    }
    /* Other nodes' traffic does not wake it (node.h, node_rx_filters()). */
    node_rx_filter_t filters[NODE_RX_FILTERS];
    if (port_set_filter(&port, filters, node_rx_filters(&node, filters)) != 0) {
        fprintf(stderr, PROG ": error: %s\n", port.error);
        const int closed = port_close(&port);  /* the first error is the one reported */
        (void)closed;
        return 1;
    }
    const node_config_t *c = &node.config;
    /* clang-format off */
    fprintf(stderr,
            PROG ": node %u on %s: Kp %g 1/s, Kv %g 1/s, Ts %u us, accel limits %g,%g rad/s^2, "
            "vel limits %g,%g rad/s (0 = none), heartbeat %u ms, host timeout %u ms, "
            "max missed %u, CiA 402 %s, %s%s\n",
            (unsigned)c->node_id, port.ifname, c->kp_per_s, c->kv_per_s, (unsigned)c->ts_us,
            c->accel_limit_rad_s2[0], c->accel_limit_rad_s2[1], c->vel_limit_rad_s[0],
            c->vel_limit_rad_s[1], (unsigned)c->heartbeat_period_ms, (unsigned)c->host_timeout_ms,
            (unsigned)c->max_missed, c->cia402 ? "on" : "off", pinned,
            port.fd_frames ? "" : " (no CAN FD reception)");
    /* clang-format on */

    uint32_t tx_dropped = 0;
    int status = 0;
    if (drain(&node, &port, &tx_dropped) != 0) {  /* the boot-up message */
        status = 1;
    }
    static batch_t batch;
    int wait_ms = 0;
    while (status == 0 && !g_stop) {
        /* Every frame waiting is read, then the clock, before the host
         * timeout is judged: the host's heartbeat may wait behind the first
         * ones after the node got no CPU for a while. At most a bounded
         * batch, so that a flood of frames cannot starve the timers; the
         * next batch is then read without waiting. */
        if (read_batch(&port, wait_ms, &batch) != 0) {
            status = 1;
            break;
        }
        const uint64_t now_us = batch.now_us;
        if (g_stop) {
            break;
        }
        const node_rx_batch_t rx = {
            .frames = batch.frames,
            .read_us = batch.read_us,
            .count = batch.count,
            .queue_empty = batch.queue_empty,
        };
        node_on_rx_batch(&node, &rx, now_us);
        if (drain(&node, &port, &tx_dropped) != 0) {
            status = 1;
            break;
        }
        /* One at a time and in order: each SYNC runs its own servo cycle
         * with the setpoint read before it. */
        for (size_t i = 0; i < batch.count && status == 0; i++) {
            node_on_frame(&node, &batch.frames[i], batch.read_us[i]);
            if (drain(&node, &port, &tx_dropped) != 0) {
                status = 1;
            }
        }
        if (status != 0) {
            break;
        }
        /* The timers at the reading after the drain: frames that came in
         * while the batch was handled are still to be read. */
        node_process(&node, now_us);
        if (drain(&node, &port, &tx_dropped) != 0) {
            status = 1;
            break;
        }
        wait_ms = batch.queue_empty ? recv_timeout_ms(&node, now_us) : 0;
    }

    print_summary(&node, &port, tx_dropped);
    if (port_close(&port) != 0) {
        fprintf(stderr, PROG ": error: %s\n", port.error);
        status = 1;
    }
    return status;
}

int main(int argc, char *argv[])
{
    cli_node_options_t opt;
    char err[CLI_ERROR_MAX];
    if (cli_parse_node(&opt, argc, (const char *const *)argv, err, sizeof(err)) != 0) {
        fprintf(stderr, PROG ": error: %s\n%s", err, cli_node_usage);
        return 2;
    }
    if (opt.help) {
        fputs(cli_node_usage, stdout);
        return 0;
    }
    return run(&opt);
}
