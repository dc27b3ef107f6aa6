/*
 * node.h - one robot's CANopen-style node: NMT, SYNC-driven servo cycle,
 * setpoint protection, heartbeat producer and host-heartbeat consumer.
 *
 * Pure code (CANopenNode habit): no sockets, no clock reads, no printing.
 * The caller passes frames and the monotonic time in, then drains the
 * outgoing queue. Frames are read in batches: what waits in the receive
 * queue, up to a bound, each with a clock reading taken at or after it was
 * read, and one more after the last (main.c reads the whole batch in one go
 * and the clock once after it, one reading for all):
 *
 *     node_init(&n, &config);                  // queues the boot-up heartbeat
 *     for (;;) {
 *         read a batch (wait for its first frame at most node_next_timer_us());
 *         node_on_rx_batch(&n, &batch, now_us);          // now_us: after the reads
 *         for each frame i: node_on_frame(&n, &frame[i], read_us[i]), send;
 *         node_process(&n, now_us);            // timers
 *         while (node_pop_tx(&n, &out)) send(out);
 *     }
 *
 * No allocation; everything lives in node_t.
 *
 * Behaviour (proto/README.md is the reference):
 *  - NMT (0x000, addressed to this node id or 0): start -> operational,
 *    stop -> stopped, enter pre-operational, reset node (servo, counters and
 *    communication re-initialised, boot-up again), reset communication
 *    (counters and communication re-initialised, servo kept, boot-up again).
 *    Every NMT start also restarts the "since NMT start" bookkeeping: the
 *    setpoint counter rule, the TPDO2 counters and the 100-SYNC TPDO2 period;
 *    not what the limit rule knows of the servo's motion (below).
 *  - PDOs (od.h): CiA 301 dynamic mapping; reset communication restores the
 *    defaults below (proto/README.md). An RPDO mapped as the protected
 *    setpoint (RPDO1's default) is checked as the next bullet says; any
 *    other RPDO is taken by its mapping (operational only, its length; every
 *    value checked first): controlwords and modes act at once, targets
 *    (0x607A, 0x687A; an SDO write of them too) go through the joint limit
 *    rule and are latched for whichever SYNC comes next, a later one
 *    replacing them; the setpoint timeout counts SYNCs without either.
 *  - RPDO1 setpoint (operational only): CRC checked first (corrupted or sent
 *    on another node's COB-ID), then the counter must be the next expected
 *    SYNC counter (any 1..240 before the first SYNC since NMT start); a
 *    second one for the same SYNC is a repeat. Then the joint limit rule
 *    below. Rejected setpoints are counted and set REJECTED in the next
 *    feedback; the first valid one is kept.
 *  - SYNC (operational only; with a counter 1..0x1019, or without one when
 *    0x1019 is 0, counted by the node; with a counter, one not ahead of the
 *    last, a duplicate or out of order, is rejected as no new sample,
 *    counted in sync_stale): sample y_k, apply the setpoint latched for this
 *    counter (the first one applied since the servo was reset seats the servo
 *    at rest there, so y_0 = u_0), or hold the last applied one and flag
 *    MISSED; step the servo, then send each TPDO whose n-th SYNC since NMT
 *    start this is (its transmission type), packed from its mapping: by
 *    default TPDO1 {y_k, counter mod 16, status} every SYNC and TPDO2 after
 *    every 100th.
 *  - Setpoint timeout: max_missed consecutive SYNCs (0 = off) without a valid
 *    setpoint, whatever the reason (none came, it was rejected, its SYNC was
 *    lost), put the node in quick stop: FAULT (reason
 *    NODE_FAULT_SETPOINT_TIMEOUT), EMCY 0x8250 "RPDO timeout" (register
 *    0x11, joint 0xFF) queued before that SYNC's TPDO1, which carries
 *    MISSED | FAULT. Cleared by NMT start, reset node, reset communication.
 *  - Heartbeat producer every heartbeat_period_ms (0 = off), first one a
 *    period after the boot-up message.
 *  - Host heartbeat consumer (0x77F), armed by the first host heartbeat:
 *    silence longer than host_timeout_ms (0 = off) -> FAULT, EMCY 0x8130
 *    (register 0x11, joint 0xFF), setpoints ignored and the servo held at
 *    the last applied setpoint. FAULT clears on NMT start once a host
 *    heartbeat was received again (EMCY 0x0000 "error reset" is sent), or
 *    on reset node / reset communication.
 *    Only silence the node saw counts. The verdict is given after the
 *    receive queue was read empty (node_on_rx_batch(), node_process()),
 *    never while a frame is handed in: a heartbeat may wait behind it. A
 *    node that ran late restarts its watch instead (node_on_rx_batch()).
 *  - FAULT for any reason is "quick stop active" (node_motion_state()):
 *    setpoints ignored, each SYNC holds the last applied one. When the last
 *    error clears (FAULT and LIMIT), EMCY 0x0000 "error reset" is sent with
 *    register 0. As CiA 301 requires, no EMCY is sent in the stopped state.
 *  - SDO requests (0x600 + id, 8 bytes; pre-operational and operational)
 *    are answered by the server of od.h on 0x580 + id; RPDO2 (0x300 + id,
 *    4 bytes, operational) carries by default the controlwords of both axes.
 *    TPDOs do not answer remote requests (COB-ID bit 30 set).
 *  - CiA 402 (od.h, cia402.h; firmware/README.md): without config.cia402
 *    each axis shows "operation enabled" while the node follows setpoints
 *    (operational, no FAULT), "quick stop active" in FAULT; the controlword
 *    is stored only. With it, setpoints are latched only while both axes
 *    are in operation enabled (else ignored, counted rx_ignored_disabled;
 *    SYNCs hold, feedback FAULT); a node FAULT turns operation enabled into
 *    quick stop active; the following error beyond 0x6065 for longer than
 *    0x6066 faults the axis (EMCY 0x8611, register 0x21, the joint).
 *  - Frames that are malformed (wrong length, RTR, CAN FD, error frames,
 *    29-bit ids) or not for this node never change state; each is counted by
 *    reason in node_counters_t. Malformed frames on an id this node consumes
 *    also count as rejected (REJECTED bit, TPDO2); other nodes' traffic
 *    does not.
 *
 * Joint limit rule (RPDO1, after the CRC and counter checks; LIMIT bit):
 * a setpoint that would make the joint's *motion* (the node's own servo
 * model, servo.h) accelerate or move beyond accel_limit_rad_s2 /
 * vel_limit_rad_s is refused: not latched (the SYNC holds the last valid
 * setpoint, MISSED), counted in setpoint_limit and as rejected, LIMIT and
 * REJECTED in the next feedback. The first refusal of a run sends EMCY
 * 0xFF01 (acceleration) or 0xFF02 (velocity), register 0x81 (generic +
 * manufacturer-specific), joint 0 or 1 (the first that broke a limit,
 * acceleration checked before velocity); the next accepted setpoint or NMT
 * start ends the run (and error reset follows if nothing else is wrong).
 * The motion, not the setpoints: a plan compensated for the servo's lag
 * (host/cocontour/compensate.py) has setpoints that lead the joints and
 * step where the plan's acceleration does, while the joints stay within
 * the limits; a plan sent as it is passes as well.
 *
 * The rule itself, its guarantee (a valid plan is never refused, whatever
 * setpoints or SYNCs are lost) and what it catches: limit.h. The node
 * records the servo positions of its SYNCs for it (once the servo is
 * seated, until reset node; kept over NMT start and reset communication,
 * so that a start from any sender cannot open the rule) and tells it of
 * lost setpoints and SYNCs: a SYNC that holds because no valid setpoint
 * came, and the SYNCs a counter skips. Not a SYNC that holds because the
 * rule refused its setpoint (a valid plan is never refused; counted as a
 * loss, a far setpoint sent again and again got through after five
 * refusals), nor a duplicated or out-of-order SYNC (above). What is left:
 * any frame that makes a SYNC hold (a SYNC from another sender, an NMT
 * command that drops the latched setpoint) looks like a lost setpoint and
 * widens the allowance as one does, up to the setpoint timeout (README,
 * "What the limit rule resists").
 */
#ifndef COCONTOUR_NODE_H
#define COCONTOUR_NODE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "compiler.h"
#include "drive.h"
#include "limit.h"
#include "od.h"
#include "proto.h"
#include "servo.h"

#define NODE_JOINTS PROTO_JOINTS
#define NODE_TX_QUEUE_LEN 16u
#define NODE_STATUS_PERIOD_SYNCS PROTO_STATUS_PERIOD_SYNCS  /* TPDO2 after every 100th SYNC */
#define NODE_ID_MAX 126u                /* 127 is the host's heartbeat id */
#define NODE_TIME_MS_MAX 65535u         /* CiA 301 heartbeat times are u16 ms */
#define NODE_MAX_MISSED_MAX 65535u
/* The limit rule's constants (limit.h), by their older names. */
#define NODE_LIMIT_STRIDE_MAX LIMIT_STRIDE_MAX
#define NODE_LIMIT_HISTORY LIMIT_HISTORY
#define NODE_LIMIT_SLACK LIMIT_SLACK
#define NODE_LIMIT_HOLD_STEP_RAD LIMIT_HOLD_STEP_RAD

/* ---- frames in and out -------------------------------------------------- */

#define NODE_FRAME_RTR 0x01u   /* remote transmission request */
#define NODE_FRAME_ERR 0x02u   /* error frame (id = error class bits) */
#define NODE_FRAME_FD 0x04u    /* CAN FD frame */
#define NODE_FRAME_EFF 0x08u   /* 29-bit identifier */

/*
 * A CAN frame as the node sees it. len is the payload length as received;
 * it can exceed 8 only for CAN FD frames (flag NODE_FRAME_FD), of which data
 * holds the first 8 bytes. Frames the node sends are classical, len <= 8.
 */
typedef struct {
    uint32_t id;
    uint8_t len;
    uint8_t flags;
    uint8_t data[PROTO_MAX_LEN];
} node_frame_t;

/* ---- configuration ------------------------------------------------------ */

typedef struct {
    uint8_t node_id;               /* 1..126 */
    double kp_per_s;               /* position loop gain Kp, 1/s */
    double kv_per_s;               /* velocity loop gain Kv, 1/s */
    uint32_t ts_us;                /* servo sample time Ts */
    /* Joint limits of the setpoint limit rule (above). Acceleration > 0;
     * velocity 0 = no limit. */
    double accel_limit_rad_s2[NODE_JOINTS];
    double vel_limit_rad_s[NODE_JOINTS];
    uint32_t heartbeat_period_ms;  /* producer period, 0 = off, <= 65535 */
    uint32_t host_timeout_ms;      /* consumer timeout, 0 = off, <= 65535 */
    uint32_t max_missed;           /* setpoint timeout in SYNCs, 0 = off, <= 65535 */
    /* CiA 402 (od.h): false = each axis shows "operation enabled" while the
     * node follows setpoints, as before; true = setpoints are followed only
     * while both axes are in "operation enabled" by their controlwords. */
    bool cia402;
    uint32_t following_error_window;      /* 0x6065 default, increments; 0xFFFFFFFF = off */
    uint32_t following_error_timeout_ms;  /* 0x6066 default, <= 65535 */
} node_config_t;

/* The defaults of cocontour-node: node 1, Kp 25, Kv 150, Ts 1000 us,
 * acceleration limits 0.63 rad/s^2, no velocity limit, 100 ms, 500 ms,
 * 20 missed setpoints (as Franka's 1 kHz interface). */
void node_config_default(node_config_t *config);

/* ---- diagnostics -------------------------------------------------------- */

/*
 * Counters since the last reset node / reset communication, saturating at
 * UINT32_MAX. Every frame given to node_on_frame() counts in rx_frames and,
 * unless it was acted on, in exactly one reason counter below; `rejected`
 * sums the reasons that are rejections (see node_reject() in node.c). Not in
 * the object dictionary yet (the exit summary prints them).
 */
typedef struct {
    uint32_t rx_frames;             /* all frames given to node_on_frame() */
    /* ignored, never rejected */
    uint32_t rx_error_frames;       /* CAN error frames */
    uint32_t rx_extended;           /* 29-bit identifiers */
    uint32_t rx_foreign;            /* another node's COB-IDs, NMT for another node */
    uint32_t rx_own_cob_id;         /* this node's TX COB-IDs: duplicate node id on the bus? */
    uint32_t rx_unknown;            /* ids outside the predefined connection set */
    uint32_t rx_unsupported;        /* this node's RPDO COB-ID while the RPDO is not valid */
    uint32_t rx_not_operational;    /* SYNC/RPDO1 outside operational (CiA 301: ignored) */
    uint32_t rx_ignored_fault;      /* setpoints ignored while FAULT */
    uint32_t rx_ignored_disabled;   /* setpoints ignored (--cia402): an axis not enabled */
    /* malformed: rejected when on an id this node consumes */
    uint32_t rx_fd_frames;          /* CAN FD frames */
    uint32_t rx_rtr_frames;         /* remote requests */
    uint32_t rx_bad_length;         /* DLC differs from the frame's */
    uint32_t rx_bad_value;          /* NMT command, SYNC counter, heartbeat state out of range */
    /* setpoints */
    uint32_t setpoint_accepted;
    uint32_t setpoint_crc;          /* corrupted, or sent on another node's COB-ID */
    uint32_t setpoint_stale;        /* counter not the next expected SYNC counter */
    uint32_t setpoint_repeat;       /* a second one for a SYNC that has one */
    uint32_t setpoint_limit;        /* beyond the joint limits (LIMIT) */
    uint32_t setpoint_unused;       /* latched, but the SYNC had another counter */
    /* cycle */
    uint32_t nmt_commands;          /* NMT commands acted on */
    uint32_t sdo_requests;          /* SDO requests answered (abort or not) */
    uint32_t sdo_aborts;            /* of which answered with an abort */
    uint32_t controlwords;          /* RPDO2 frames acted on */
    uint32_t following_errors;      /* CiA 402 following error faults (EMCY 0x8611) */
    uint32_t host_heartbeats;
    uint32_t syncs;                 /* SYNCs processed in operational */
    uint32_t sync_gaps;             /* SYNC counter not the successor of the last one */
    uint32_t sync_stale;            /* SYNC counter not ahead of the last: rejected */
    uint32_t missed;                /* SYNCs without a valid setpoint */
    uint32_t rejected;              /* all rejected frames */
    uint32_t feedback_saturated;    /* actual positions clamped to the int24 range */
    uint32_t host_timeouts;
    uint32_t own_stalls;            /* the node ran late by more than the host timeout */
    uint32_t setpoint_timeouts;     /* quick stops after max_missed missed SYNCs */
    uint32_t emcy_sent;
    uint32_t tx_frames;             /* frames queued */
    uint32_t tx_overflow;           /* frames dropped: queue full (or a pack error) */
} node_counters_t;

/* ---- the node ----------------------------------------------------------- */

/* Reasons for FAULT (bits). */
#define NODE_FAULT_HOST_LOST 0x01u         /* host heartbeat timed out */
#define NODE_FAULT_SETPOINT_TIMEOUT 0x02u  /* max_missed SYNCs without a setpoint */
#define NODE_FAULT_ALL (NODE_FAULT_HOST_LOST | NODE_FAULT_SETPOINT_TIMEOUT)

/*
 * What the joints do. Derived from the FAULT reasons, so it cannot disagree
 * with them; the CiA 402 axes map QUICK_STOP onto "quick stop active" (and
 * FOLLOWING onto "operation enabled" without --cia402).
 */
typedef enum {
    NODE_MOTION_FOLLOWING = 0,  /* setpoints are applied */
    NODE_MOTION_QUICK_STOP,     /* setpoints ignored, the last applied one held */
} node_motion_t;

typedef enum {
    NODE_HOST_INACTIVE = 0,   /* no host heartbeat seen since reset */
    NODE_HOST_PRESENT,        /* heartbeats arriving */
    NODE_HOST_LOST,           /* timed out; PRESENT again on the next one */
} node_host_state_t;

/* All fields are private to the node's files (node.c, node_cycle.c,
 * node_od.c) except config and counters (read-only). config is as given
 * to node_init() but for host_timeout_ms, which follows 0x1016:1 (reset
 * communication restores it). */
typedef struct {
    node_config_t config;
    node_counters_t counters;

    uint8_t nmt_state;                   /* enum proto_nmt_state */

    /* servo, one per joint */
    servo_t servo[NODE_JOINTS];
    bool servo_seated;                   /* a setpoint was applied since servo reset */
    double applied_rad[NODE_JOINTS];     /* last applied setpoint */

    /* SYNC and setpoint latch, since NMT start */
    bool sync_seen;
    uint8_t last_sync_counter;           /* 0 = none since reset */
    uint64_t sync_index;                 /* of the last SYNC, since the servo was reset */
    bool latch_full;
    bool latch_any;                      /* a CSP target: for the next SYNC */
    uint8_t latch_counter;
    int32_t latch_raw[NODE_JOINTS];
    uint32_t missed_run;                 /* consecutive SYNCs without a setpoint */

    /* joint limit rule (limit.h): the servo's positions and hold weight since
     * it was reset (kept over NMT start and reset communication) */
    limit_t limit;
    uint64_t applied_index;              /* sync_index of the last applied setpoint */
    bool limit_active;                   /* the last setpoint was refused (LIMIT) */
    bool limit_refused;                  /* one was refused since the last SYNC */
    uint8_t status_pending;              /* REJECTED/LIMIT since the previous feedback */
    uint32_t tpdo_syncs_left[2];         /* SYNCs until TPDO1, TPDO2 (0x18xx:2) */
    uint32_t rejected_since_start;       /* TPDO2 */
    uint32_t missed_since_start;         /* TPDO2 */

    /* faults and EMCY */
    uint8_t fault;                       /* NODE_FAULT_* bits; 0 = following setpoints */
    uint8_t error_register;              /* object 0x1001 */
    uint16_t last_emcy_code;

    /* CiA 402 axes, SDO server, last PDO contents (objects 0x2000..0x2012) */
    drive_t axis[NODE_JOINTS];           /* CiA 402, one drive per joint (drive.h) */
    od_sdo_t sdo;                        /* SDO server (od.h) */
    int32_t feedback_raw[NODE_JOINTS];   /* 0x2000: the last TPDO1 */
    uint8_t feedback_byte;               /* 0x2001: its byte 6 */
    int32_t setpoint_raw[NODE_JOINTS];   /* 0x2010: the last accepted RPDO1 */
    uint8_t setpoint_counter;            /* 0x2011 */
    uint8_t setpoint_crc;                /* 0x2012 */
    int32_t target_raw[NODE_JOINTS];     /* 0x607A: the target accepted last */
    double actual_rad[NODE_JOINTS];      /* 0x6064: sampled at the last SYNC */

    /* communication parameters, restored by reset communication */
    od_pdo_t pdo[OD_PDOS];               /* 0x1400.., 0x1600.., 0x1800.., 0x1A00.. */
    uint32_t cycle_period_us;            /* 0x1006 */
    uint8_t sync_overflow;               /* 0x1019: 0 = SYNC without a counter */
    uint32_t consumer_entry;             /* 0x1016:1; config.host_timeout_ms follows */
    uint32_t consumer_default_ms;        /* host_timeout_ms as node_init() was given it */

    /* heartbeat producer */
    uint32_t heartbeat_ms;               /* 0x1017, config default at reset communication */
    bool heartbeat_armed;
    uint64_t heartbeat_next_us;

    /* host heartbeat consumer */
    node_host_state_t host_state;
    uint64_t host_last_us;
    /* the node's own clock readings (node_on_rx_batch, node_process) */
    bool clock_seen;
    uint64_t clock_last_us;              /* the latest reading */
    bool rx_backlog;                     /* the last batch stopped at the caller's bound */
    uint64_t rx_backlog_since_us;        /* the first batch of that run */

    /* outgoing queue (ring) */
    node_frame_t tx[NODE_TX_QUEUE_LEN];
    uint32_t tx_head;
    uint32_t tx_count;
} node_t;

/*
 * Validate config, derive the servo, enter pre-operational with the boot-up
 * heartbeat queued. Returns 0, or -EINVAL for a bad config (node unusable).
 */
COCO_NODISCARD int node_init(node_t *n, const node_config_t *config);

/*
 * A batch of frames read from the receive queue in one go, in the order
 * read. read_us[i] is a clock reading taken at or after frames[i] was read,
 * not before read_us[i - 1] (main.c: the one reading after the batch, the
 * same for every frame).
 * queue_empty: the reads went on until the queue was empty (false: the
 * caller's batch bound stopped them, more frames may wait).
 */
typedef struct {
    const node_frame_t *frames;
    const uint64_t *read_us;
    size_t count;
    bool queue_empty;
} node_rx_batch_t;

/* The wake-up slack allowed to the caller: poll() waits in whole ms. */
#define NODE_WAKE_SLACK_US 1000u

/*
 * Before the frames of a batch are handed to node_on_frame(): what the
 * batch tells the host heartbeat consumer; now_us is the clock read after
 * the last read (also with count 0, after a wait that timed out).
 *  1. Own stall: a gap between two consecutive clock readings (the last
 *     one given to the node, each read_us[i], now_us) longer than
 *     host_timeout_ms + NODE_WAKE_SLACK_US means the node was not
 *     scheduled (its timer wakes it at least every half host timeout while
 *     the watch runs): counted in own_stalls, and a running watch restarts
 *     as if the host had been heard at the reading after the gap.
 *  2. Verdict: if the queue was read empty and the batch holds no valid
 *     host heartbeat, the host timeout is judged now, before the frames,
 *     so that a setpoint read after a real timeout finds the fault set. A
 *     batch with a host heartbeat holds no verdict: the host was alive
 *     when the queue was read, and node_process() judges after its frames.
 *  3. Backlog: while batches stop at the caller's bound, the verdict waits
 *     for the queue to be read empty (a heartbeat may be further back),
 *     but not longer than host_timeout_ms, so a flood cannot hide a host
 *     that is gone.
 */
void node_on_rx_batch(node_t *n, const node_rx_batch_t *batch, uint64_t now_us);

/* Handle one received frame read at time now_us (monotonic). Gives no host
 * timeout verdict (node_on_rx_batch() and node_process() do). */
void node_on_frame(node_t *n, const node_frame_t *frame, uint64_t now_us);

/* Cyclic step: heartbeat producer, host heartbeat consumer timeout (not
 * while a backlog is read, node_on_rx_batch()). In main.c's loop, with the
 * clock read after the batch. */
void node_process(node_t *n, uint64_t now_us);

/* Microseconds from now_us until node_process() has work (0 = now,
 * UINT64_MAX = no timer running); while the host watch runs, at most half
 * the host timeout (the own-stall watch, node_on_rx_batch()). */
uint64_t node_next_timer_us(const node_t *n, uint64_t now_us);

/* Take the oldest queued outgoing frame. Returns false if the queue is empty. */
bool node_pop_tx(node_t *n, node_frame_t *out);

/*
 * A receive filter for the port: the frames with 11-bit ids that
 * node_on_frame() can do more with than count them as another node's or
 * unknown (rx_foreign, rx_unknown). An id passes a filter when
 * (id & mask) == filter.id. They are NMT 0x000, SYNC 0x080, the host
 * heartbeat 0x77F, and exactly the ids of this node that matter: its
 * RPDO1..4 and SDO requests, which it acts on or counts, and the ids it sends on
 * (EMCY, TPDO1..4, SDO answer, heartbeat), on which another sender
 * counts in rx_own_cob_id: a duplicate node id. 29-bit
 * frames are only counted (rx_extended) and need not pass. Fills filters[]
 * and returns how many (NODE_RX_FILTERS).
 */
typedef struct {
    uint32_t id;
    uint32_t mask;
} node_rx_filter_t;

#define NODE_RX_FILTERS 15u
size_t node_rx_filters(const node_t *n, node_rx_filter_t filters[NODE_RX_FILTERS]);

/* CiA 402: an axis's statusword (0x6041/0x6841), and a controlword
 * (0x6040/0x6840, by SDO or RPDO2) applied to it. axis is 0 or 1. */
uint16_t node_statusword(const node_t *n, int axis);
void node_controlword(node_t *n, int axis, uint16_t cw);

/* Convenience accessors. */
static inline uint8_t node_nmt_state(const node_t *n)
{
    return n->nmt_state;
}

static inline bool node_in_fault(const node_t *n)
{
    return n->fault != 0;
}

static inline node_motion_t node_motion_state(const node_t *n)
{
    return n->fault != 0 ? NODE_MOTION_QUICK_STOP : NODE_MOTION_FOLLOWING;
}

#endif /* COCONTOUR_NODE_H */
