/*
 * node_priv.h - what node.c and node_cycle.c share. Private to the node's
 * own files: the rest of the firmware uses node.h.
 *
 *   node.c        init, resets, NMT, heartbeats, EMCY and the error
 *                 register, the transmit queue, SDO
 *   node_cycle.c  RPDOs (the protected setpoint, mapped CSP targets and
 *                 controlwords), the SYNC cycle (TPDOs), the CiA 402 drives
 *   node_rx.c     the frame dispatch: which of their handlers a frame goes to
 *
 * node_rx.c calls both, node_cycle.c calls node.c, node.c neither.
 */
#ifndef COCONTOUR_NODE_PRIV_H
#define COCONTOUR_NODE_PRIV_H

#include <stdbool.h>
#include <stdint.h>

#include "node.h"

/* Counters saturate, never wrap. */
static inline void node_count(uint32_t *c)
{
    if (*c < UINT32_MAX) {
        (*c)++;
    }
}

/* This node's COB-ID of a function code. */
static inline uint32_t node_own_cob(const node_t *n, uint32_t base)
{
    return base + n->config.node_id;
}

/* The SYNC counter's modulus: 0x1019, or 240 for SYNCs without a counter
 * (the node then counts them itself). */
static inline uint8_t node_sync_modulus(const node_t *n)
{
    return n->sync_overflow != 0 ? n->sync_overflow : (uint8_t)PROTO_SYNC_COUNTER_MAX;
}

/* The SYNC counter after c (the modulus wraps to 1). */
static inline uint8_t node_sync_next(const node_t *n, uint8_t c)
{
    return (uint8_t)(c >= node_sync_modulus(n) ? PROTO_SYNC_COUNTER_MIN : c + 1u);
}

/* ---- node.c ------------------------------------------------------------- */

/* Queue a frame whose data was packed into data with pack result len
 * (a pack error or a full queue counts tx_overflow). */
void node_tx_push(node_t *n, uint32_t id, const uint8_t *data, int len);

/* EMCY with the current error register; none in stopped (CiA 301). */
void node_queue_emcy(node_t *n, uint16_t code, uint8_t joint);

/* Recompute the error register after an error came or went; EMCY 0x0000
 * when the last one goes. A node FAULT puts the enabled drives in quick stop. */
void node_errors_changed(node_t *n);

/* A frame this node consumes was refused: count it by reason and in total. */
void node_reject(node_t *n, uint32_t *reason);

/* The handlers of node.c's frames (node_rx.c hands them in). */
void node_on_nmt(node_t *n, const node_frame_t *f);
void node_on_host_heartbeat(node_t *n, const node_frame_t *f, uint64_t now_us);
void node_on_sdo(node_t *n, const node_frame_t *f);

/* ---- node_cycle.c ------------------------------------------------------- */

/* A frame on a valid RPDO's COB-ID (pdo OD_RPDO1 or OD_RPDO2): the
 * protected setpoint if its mapping is that layout, else by its mapping. */
void node_on_rpdo(node_t *n, int pdo, const node_frame_t *f);
void node_on_sync(node_t *n, const node_frame_t *f);

/* A CSP target (0x607A/0x687A) written by SDO: 0 or the SDO abort code. */
uint32_t node_target_by_sdo(node_t *n, int axis, int32_t raw);

/* Every drive lets the node follow setpoints (always without --cia402). */
bool node_drives_enabled(const node_t *n);

#endif /* COCONTOUR_NODE_PRIV_H */
