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
#include <stdint.h>

#include "compiler.h"
#include "node.h"

#define PORT_IFNAME_MAX 16   /* IFNAMSIZ, with the terminating NUL */
#define PORT_ERROR_MAX 384

/* Received records (port_decode_frame()): a classical frame is
 * PORT_CAN_MTU bytes, a CAN FD frame PORT_CANFD_MTU: the kernel's CAN_MTU
 * and CANFD_MTU. Both begin with the 32-bit can_id (host byte order, with
 * the EFF, RTR and ERR flags in its top bits), the length byte at offset 4
 * and the payload at offset 8. */
#define PORT_CAN_MTU 16u
#define PORT_CANFD_MTU 72u

/* The most frames port_recv_batch() reads, and port_send_batch() sends, in
 * one system call. */
#define PORT_RECV_BATCH_MAX 64u
#define PORT_SEND_BATCH_MAX NODE_TX_QUEUE_LEN

typedef struct {
    int fd;                          /* -1 when closed */
    bool fd_frames;                  /* CAN FD frames are received (and counted) */
    bool rx_drops_known;             /* the kernel reports rx_drops (SO_RXQ_OVFL) */
    uint32_t rx_drops;               /* frames the full receive queue dropped, to the last read */
    char ifname[PORT_IFNAME_MAX];
    char error[PORT_ERROR_MAX];      /* last failure, "" if none */
} port_t;

/*
 * Open a raw CAN socket bound to ifname, with error frames and (where the
 * kernel allows) CAN FD frames and the receive queue's drop count
 * delivered, non-blocking. Returns 0 or -1.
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
 * Read what waits in the receive queue, up to max frames (1 to
 * PORT_RECV_BATCH_MAX), in one system call (recvmmsg), into frames[0 ..
 * *count - 1] in the order received. Only when none waits and timeout_ms >
 * 0, wait up to timeout_ms for the first (one poll), then read again.
 * Returns 0, or -1 on error. *count < max means the queue was read empty
 * (or the wait timed out, or a signal interrupted it: the caller checks its
 * flags and calls again); *count == max, more frames may wait. p->rx_drops
 * is updated from the frames read (port_rx_drops_of()).
 */
COCO_NODISCARD int port_recv_batch(port_t *p, node_frame_t *frames, size_t max, int timeout_ms,
                                   size_t *count);

/*
 * One received record of nbytes bytes (PORT_CAN_MTU or PORT_CANFD_MTU) as a
 * node frame: the FD, ERR, EFF and RTR flags, the id without them, the
 * length byte as it came and at most 8 payload bytes. Returns 0, or -1 for a
 * record of any other size (an incomplete frame). No system call: what
 * port_recv_batch() does with each record.
 */
COCO_NODISCARD int port_decode_frame(port_t *p, const void *record, size_t nbytes,
                                     node_frame_t *frame);

/*
 * The kernel's count of frames its receive queue dropped (SO_RXQ_OVFL), from
 * one received record's control data (control[0 .. controllen - 1], a
 * struct msghdr's msg_control). Returns true and sets *drops if the record
 * carries it; the kernel attaches it only once the count is not 0. No
 * system call: what port_recv_batch() does with each record.
 */
COCO_NODISCARD bool port_rx_drops_of(const void *control, size_t controllen, uint32_t *drops);

/*
 * Send classical frames (11-bit id, len <= 8) frames[0 .. count - 1], count
 * 0 to PORT_SEND_BATCH_MAX, in order, in one system call (sendmmsg) unless
 * the kernel's transmit queue is full: each frame it refuses then is lost,
 * counted in *dropped, and the next ones are tried. Returns 0 (*dropped set),
 * or -1 on error (an invalid frame: those before it are sent).
 */
COCO_NODISCARD int port_send_batch(port_t *p, const node_frame_t *frames, size_t count,
                                   size_t *dropped);

/*
 * Keep the calling thread on the CPU it runs on now (sched_getcpu(),
 * sched_setaffinity()), so that every frame it sends enters the receive
 * path of a virtual CAN channel through one CPU's queue, in the order sent:
 * vcan hands a frame to the sending CPU's backlog, and two CPUs' backlogs
 * are not ordered against each other. A real controller's transmit queue is
 * one FIFO whatever the CPU, so there it changes nothing. Returns that CPU,
 * or -1 with errno set when the kernel refused (the thread then runs as it
 * was; not an error).
 */
COCO_NODISCARD int port_pin_cpu(void);

/* Close the socket if open. Returns 0, or -1 if close() failed. */
COCO_NODISCARD int port_close(port_t *p);

#endif /* COCONTOUR_PORT_H */
