/*
 * node_rx.c - where a received frame goes: the node's own handlers (NMT,
 * the host heartbeat, SDO: node.c; SYNC and the RPDOs: node_cycle.c), or
 * the counters of what it does not consume. It sits above both files, so
 * that neither calls the other's handlers.
 */
#include "node.h"

#include "node_priv.h"

/* ---- which frames this node consumes -------------------------------------- */

/* The valid RPDO on this COB-ID (OD_RPDO1, OD_RPDO2), or -1. */
static int rpdo_on(const node_t *n, uint32_t id)
{
    for (int i = OD_RPDO1; i <= OD_RPDO2; i++) {
        const uint32_t cob = n->pdo[i].cob_id;
        if ((cob & OD_COB_NOT_VALID) == 0 && (cob & PROTO_COB_ID_MAX) == id) {
            return i;
        }
    }
    return -1;
}

/* Ids whose frames this node acts on. */
static bool is_consumed_id(const node_t *n, uint32_t id)
{
    return id == PROTO_COB_NMT || id == PROTO_COB_SYNC || id == PROTO_COB_HOST_HEARTBEAT ||
           rpdo_on(n, id) >= 0 || id == node_own_cob(n, PROTO_COB_SDO_RX_BASE);
}

/* Everything not consumed: sort by CANopen function code and node id. */
static void classify_other(node_t *n, uint32_t id)
{
    const uint32_t function = id & 0x780u;
    const uint32_t node_id = id & 0x07Fu;
    bool tx_function;  /* a node transmits on it */
    switch (function) {
    case PROTO_COB_EMCY_BASE:
    case PROTO_COB_TPDO1_BASE:
    case PROTO_COB_TPDO2_BASE:
    case 0x380u:  /* TPDO3 */
    case 0x480u:  /* TPDO4 */
    case PROTO_COB_SDO_TX_BASE:
    case PROTO_COB_HEARTBEAT_BASE:
        tx_function = true;
        break;
    case PROTO_COB_RPDO1_BASE:
    case PROTO_COB_RPDO2_BASE:
    case 0x400u:  /* RPDO3 */
    case 0x500u:  /* RPDO4 */
    case PROTO_COB_SDO_RX_BASE:
        tx_function = false;
        break;
    default:
        node_count(&n->counters.rx_unknown);
        return;
    }
    if (id > PROTO_COB_ID_MAX || node_id == 0) {
        node_count(&n->counters.rx_unknown);
    } else if (node_id != n->config.node_id) {
        node_count(&n->counters.rx_foreign);
    } else if (tx_function) {
        node_count(&n->counters.rx_own_cob_id);
    } else {
        node_count(&n->counters.rx_unsupported);  /* an RPDO not valid (bit 31) */
    }
}

/* ---- the entry point ------------------------------------------------------ */

void node_on_frame(node_t *n, const node_frame_t *f, uint64_t now_us)
{
    node_count(&n->counters.rx_frames);
    /* No host timeout verdict here, though a setpoint read after the host
     * deadline must find the fault already set: this frame may have waited
     * in the receive queue ahead of the host's heartbeat. The verdict comes
     * once the queue was read empty: node_on_rx_batch() gives it before the
     * batch's frames are handed in unless a host heartbeat is among them
     * (then the host was alive when they were read), node_process() after
     * them. */

    if (f->flags & NODE_FRAME_ERR) {
        node_count(&n->counters.rx_error_frames);
        return;
    }
    if (f->flags & NODE_FRAME_EFF) {
        node_count(&n->counters.rx_extended);
        return;
    }
    const bool consumed = is_consumed_id(n, f->id);
    if (f->flags & (NODE_FRAME_FD | NODE_FRAME_RTR)) {
        uint32_t *reason =
            (f->flags & NODE_FRAME_FD) ? &n->counters.rx_fd_frames : &n->counters.rx_rtr_frames;
        if (consumed) {
            node_reject(n, reason);
        } else {
            node_count(reason);
        }
        return;
    }

    if (f->id == PROTO_COB_NMT) {
        node_on_nmt(n, f);
    } else if (f->id == PROTO_COB_SYNC) {
        node_on_sync(n, f);
    } else if (f->id == PROTO_COB_HOST_HEARTBEAT) {
        node_on_host_heartbeat(n, f, now_us);
    } else if (rpdo_on(n, f->id) >= 0) {
        node_on_rpdo(n, rpdo_on(n, f->id), f);
    } else if (f->id == node_own_cob(n, PROTO_COB_SDO_RX_BASE)) {
        node_on_sdo(n, f);
    } else {
        classify_other(n, f->id);
    }
}
