/*
 * node_priv.h - what node.c and node_cycle.c share. Private to the node's
 * own files: the rest of the firmware uses node.h.
 *
 *   node.c        init, resets, NMT, heartbeats, EMCY and the error
 *                 register, the transmit queue, SDO, the frame dispatch
 *   node_cycle.c  RPDO1 setpoints, the SYNC cycle (TPDO1, TPDO2), RPDO2
 *                 controlwords, the CiA 402 drives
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

/* ---- node_cycle.c ------------------------------------------------------- */

void node_on_setpoint(node_t *n, const node_frame_t *f);
void node_on_sync(node_t *n, const node_frame_t *f);
void node_on_controlwords(node_t *n, const node_frame_t *f);

/* Every drive lets the node follow setpoints (always without --cia402). */
bool node_drives_enabled(const node_t *n);

#endif /* COCONTOUR_NODE_PRIV_H */
