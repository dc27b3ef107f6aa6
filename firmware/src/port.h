/*
 * port.h - the CAN driver boundary (CANopenNode habit): the only interface
 * between the node and a real bus. port_socketcan.c implements it on Linux
 * SocketCAN; it is the only file that includes <linux/can.h> or sockets.
 *
 * The port never prints: on failure it returns -1 and leaves a one-line,
 * perror-style message naming the interface (and what to do) in
 * port_t.error, for main.c to print.
 */
#ifndef COCONTOUR_PORT_H
#define COCONTOUR_PORT_H

#include <stdbool.h>
#include <stddef.h>

#include "compiler.h"
#include "node.h"

#define PORT_IFNAME_MAX 16   /* IFNAMSIZ, with the terminating NUL */
#define PORT_ERROR_MAX 384

/* port_send() result when the kernel's transmit queue was full. */
#define PORT_DROPPED 1

typedef struct {
    int fd;                          /* -1 when closed */
    bool fd_frames;                  /* CAN FD frames are received (and counted) */
    char ifname[PORT_IFNAME_MAX];
    char error[PORT_ERROR_MAX];      /* last failure, "" if none */
} port_t;

/*
 * Open a raw CAN socket bound to ifname, with error frames and (where the
 * kernel allows) CAN FD frames delivered, non-blocking. Returns 0 or -1.
 * p is always initialised, so port_close() is safe after a failure.
 */
COCO_NODISCARD int port_open(port_t *p, const char *ifname);

/*
 * Receive only frames with 11-bit ids that pass one of filters[0 .. count-1]
 * (node_rx_filters()), and error frames still: a kernel filter
 * (CAN_RAW_FILTER), so that other nodes' traffic neither wakes the process
 * nor reaches the node. RTR and CAN FD frames that pass still arrive (the
 * node counts them); 29-bit frames do not. Returns 0 or -1; count is 1 to
 * PORT_FILTER_MAX.
 */
#define PORT_FILTER_MAX 16u
COCO_NODISCARD int port_set_filter(port_t *p, const node_rx_filter_t *filters, size_t count);

/*
 * Wait up to timeout_ms (0 = do not wait) for one frame. Returns 1 with
 * *frame filled, 0 if none arrived (timeout, or a signal interrupted the
 * wait: the caller checks its flags and calls again), -1 on error.
 */
COCO_NODISCARD int port_recv(port_t *p, node_frame_t *frame, int timeout_ms);

/*
 * Send one classical frame (11-bit id, len <= 8). Returns 0 when sent,
 * PORT_DROPPED if the transmit queue is full (the frame is lost), -1 on
 * error.
 */
COCO_NODISCARD int port_send(port_t *p, const node_frame_t *frame);

/* Close the socket if open. Returns 0, or -1 if close() failed. */
COCO_NODISCARD int port_close(port_t *p);

#endif /* COCONTOUR_PORT_H */
