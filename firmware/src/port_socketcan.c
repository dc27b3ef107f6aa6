/*
 * port_socketcan.c - port.h on Linux SocketCAN (raw CAN socket), in the
 * manner of can-utils' candump/cansend: every syscall checked, received and
 * sent lengths compared with the frame size, EINTR is "go on". Frames move in
 * batches, one recvmmsg() or sendmmsg() for all of them: a system call costs
 * more than handling a frame where the node runs emulated.
 */
#define _GNU_SOURCE  /* recvmmsg(), sendmmsg(), sched_getcpu(); if_nametoindex(), struct ifreq */

#include "port.h"

#include <errno.h>
#include <fcntl.h>
#include <net/if.h>
#include <poll.h>
#include <sched.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>

_Static_assert(PORT_IFNAME_MAX == IFNAMSIZ, "interface name buffer is IFNAMSIZ");
_Static_assert(sizeof(((node_frame_t *)0)->data) == CAN_MAX_DLEN,
               "node frames carry a classical CAN payload");
_Static_assert(PORT_CAN_MTU == CAN_MTU && PORT_CANFD_MTU == CANFD_MTU, "the kernel's record sizes");
_Static_assert(offsetof(struct canfd_frame, len) == 4 && offsetof(struct canfd_frame, data) == 8 &&
                   offsetof(struct can_frame, data) == 8,
               "the record layout port.h describes");

/* What to do when there is no CAN interface; takes the interface name twice. */
#define HOW_TO_CREATE                                                                              \
    "create it: sudo ip link add dev %s type vcan && sudo ip link set up %s "                      \
    "(or run through tools/vcan-run where the kernel has no CAN)"

COCO_PRINTF(2, 3)
static void set_error(port_t *p, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    (void)vsnprintf(p->error, sizeof(p->error), fmt, ap);
    va_end(ap);
}

/* "what(ifname): strerror", the perror() form. */
static void set_errno_error(port_t *p, const char *what, int err)
{
    set_error(p, "%s(%s): %s", what, p->ifname, strerror(err));
}

int port_open(port_t *p, const char *ifname)
{
    memset(p, 0, sizeof(*p));
    p->fd = -1;
    const size_t name_len = strlen(ifname);
    if (name_len == 0 || name_len >= sizeof(p->ifname)) {
        set_error(p, "interface name '%s': must be 1 to %d characters", ifname,
                  PORT_IFNAME_MAX - 1);
        return -1;
    }
    memcpy(p->ifname, ifname, name_len + 1);

    const int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) {
        const int err = errno;
        if (err == EAFNOSUPPORT || err == EPROTONOSUPPORT) {
            set_error(p,
                      "socket(PF_CAN, SOCK_RAW, CAN_RAW) for %s: %s: this kernel has no "
                      "SocketCAN (AF_CAN): sudo modprobe vcan, then " HOW_TO_CREATE,
                      p->ifname, strerror(err), p->ifname, p->ifname);
        } else {
            set_errno_error(p, "socket", err);
        }
        return -1;
    }
    p->fd = fd;

    const unsigned int ifindex = if_nametoindex(p->ifname);
    if (ifindex == 0) {
        const int err = errno;
        if (err == ENODEV || err == ENXIO) {
            set_error(p, "%s: no such CAN interface: " HOW_TO_CREATE, p->ifname, p->ifname,
                      p->ifname);
        } else {
            set_errno_error(p, "if_nametoindex", err);
        }
        goto fail;
    }

    /* Error frames of every class, so that the node can count them. */
    const can_err_mask_t err_mask = CAN_ERR_MASK;
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &err_mask, sizeof(err_mask)) != 0) {
        set_errno_error(p, "setsockopt CAN_RAW_ERR_FILTER", errno);
        goto fail;
    }
    /* CAN FD frames too (to count and ignore them); older kernels lack it. */
    const int enable = 1;
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &enable, sizeof(enable)) == 0) {
        p->fd_frames = true;
    } else if (errno != ENOPROTOOPT) {
        set_errno_error(p, "setsockopt CAN_RAW_FD_FRAMES", errno);
        goto fail;
    }
    /* The receive queue's drops, so that a flood the node could not keep up
     * with shows in its summary (an emulated node can lag the bus). */
    if (setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &enable, sizeof(enable)) == 0) {
        p->rx_drops_known = true;
    } else if (errno != ENOPROTOOPT) {
        set_errno_error(p, "setsockopt SO_RXQ_OVFL", errno);
        goto fail;
    }

    /* Non-blocking: a full transmit queue must not stall the servo cycle. */
    const int fl = fcntl(fd, F_GETFL);
    if (fl < 0 || fcntl(fd, F_SETFL, fl | O_NONBLOCK) != 0) {
        set_errno_error(p, "fcntl O_NONBLOCK", errno);
        goto fail;
    }

    struct sockaddr_can addr;
    memset(&addr, 0, sizeof(addr));
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof(addr)) != 0) {
        const int err = errno;
        if (err == ENODEV) {
            set_error(p, "bind(%s): %s: is it a CAN interface? " HOW_TO_CREATE, p->ifname,
                      strerror(err), p->ifname, p->ifname);
        } else {
            set_errno_error(p, "bind", err);
        }
        goto fail;
    }
    return 0;

fail:
    (void)close(fd);  /* the first error is the one reported */
    p->fd = -1;
    return -1;
}

int port_set_filter(port_t *p, const node_rx_filter_t *filters, size_t count)
{
    if (count == 0 || count > PORT_FILTER_MAX) {
        set_error(p, "receive filter on %s: %zu filters, must be 1 to %u", p->ifname, count,
                  PORT_FILTER_MAX);
        return -1;
    }
    struct can_filter cf[PORT_FILTER_MAX];
    for (size_t i = 0; i < count; i++) {
        if (filters[i].id > CAN_SFF_MASK || filters[i].mask > CAN_SFF_MASK) {
            set_error(p, "receive filter on %s: id 0x%x mask 0x%x is not an 11-bit filter",
                      p->ifname, (unsigned)filters[i].id, (unsigned)filters[i].mask);
            return -1;
        }
        /* EFF in the mask but not in the id: 11-bit frames only; any RTR bit */
        cf[i].can_id = filters[i].id;
        cf[i].can_mask = filters[i].mask | CAN_EFF_FLAG;
    }
    if (setsockopt(p->fd, SOL_CAN_RAW, CAN_RAW_FILTER, cf, (socklen_t)(count * sizeof(cf[0]))) !=
        0) {
        set_errno_error(p, "setsockopt CAN_RAW_FILTER", errno);
        return -1;
    }
    return 0;
}

/* "what(ifname): strerror", with what to do for an interface that is down. */
static void set_io_error(port_t *p, const char *what, int err)
{
    if (err == ENETDOWN) {
        set_error(p, "%s(%s): %s: bring it up: sudo ip link set up %s", what, p->ifname,
                  strerror(err), p->ifname);
    } else {
        set_errno_error(p, what, err);
    }
}

int port_decode_frame(port_t *p, const void *record, size_t nbytes, node_frame_t *frame)
{
    memset(frame, 0, sizeof(*frame));
    if (nbytes == CANFD_MTU) {
        frame->flags |= NODE_FRAME_FD;
    } else if (nbytes != CAN_MTU) {
        set_error(p, "recvmmsg(%s): incomplete CAN frame (%zu bytes)", p->ifname, nbytes);
        return -1;
    }
    /* Classical frames share their layout with the head of struct
     * canfd_frame: the head holds all the node takes of either. */
    struct canfd_frame cf;
    memcpy(&cf, record, CAN_MTU);
    if (cf.can_id & CAN_ERR_FLAG) {
        frame->flags |= NODE_FRAME_ERR;
        frame->id = cf.can_id & CAN_ERR_MASK;
    } else if (cf.can_id & CAN_EFF_FLAG) {
        frame->flags |= NODE_FRAME_EFF;
        frame->id = cf.can_id & CAN_EFF_MASK;
    } else {
        frame->id = cf.can_id & CAN_SFF_MASK;
    }
    if (cf.can_id & CAN_RTR_FLAG) {
        frame->flags |= NODE_FRAME_RTR;
    }
    frame->len = cf.len;
    const size_t copy = cf.len < sizeof(frame->data) ? cf.len : sizeof(frame->data);
    memcpy(frame->data, cf.data, copy);
    return 0;
}

/* msgs[i] holding one iovec, iov[i], onto the first len bytes of cf[i], for i < count. */
static void bind_msgs(struct mmsghdr *msgs, struct iovec *iov, struct canfd_frame *cf, size_t count,
                      size_t len)
{
    memset(msgs, 0, count * sizeof(msgs[0]));
    for (size_t i = 0; i < count; i++) {
        iov[i].iov_base = &cf[i];
        iov[i].iov_len = len;
        msgs[i].msg_hdr.msg_iov = &iov[i];
        msgs[i].msg_hdr.msg_iovlen = 1;
    }
}

bool port_rx_drops_of(const void *control, size_t controllen, uint32_t *drops)
{
    struct msghdr msg;
    memset(&msg, 0, sizeof(msg));
    msg.msg_control = (void *)(uintptr_t)control;  /* only read: CMSG_* take no const */
    msg.msg_controllen = controllen;
    for (struct cmsghdr *c = CMSG_FIRSTHDR(&msg); c != NULL; c = CMSG_NXTHDR(&msg, c)) {
        const size_t at = (size_t)((const char *)c - (const char *)control);
        if (c->cmsg_len > controllen - at) {
            return false;  /* a header claiming more than the buffer holds */
        }
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL &&
            c->cmsg_len >= CMSG_LEN(sizeof(uint32_t))) {
            memcpy(drops, CMSG_DATA(c), sizeof(uint32_t));
            return true;
        }
    }
    return false;
}

/* Room for one record's control data: the drop count (SO_RXQ_OVFL). */
typedef struct {
    _Alignas(struct cmsghdr) char buf[CMSG_SPACE(sizeof(uint32_t))];
} rx_control_t;

/* msgs[i] with rx_control[i] as its (empty) control buffer, for i < count. */
static void bind_control(struct mmsghdr *msgs, rx_control_t *control, size_t count)
{
    for (size_t i = 0; i < count; i++) {
        msgs[i].msg_hdr.msg_control = control[i].buf;
        msgs[i].msg_hdr.msg_controllen = sizeof(control[i].buf);
    }
}

int port_recv_batch(port_t *p, node_frame_t *frames, size_t max, int timeout_ms, size_t *count)
{
    *count = 0;
    if (max == 0 || max > PORT_RECV_BATCH_MAX) {
        set_error(p, "receive on %s: a batch of %zu frames, must be 1 to %u", p->ifname, max,
                  PORT_RECV_BATCH_MAX);
        return -1;
    }
    struct canfd_frame cf[PORT_RECV_BATCH_MAX];
    struct iovec iov[PORT_RECV_BATCH_MAX];
    struct mmsghdr msgs[PORT_RECV_BATCH_MAX];
    rx_control_t control[PORT_RECV_BATCH_MAX];
    bind_msgs(msgs, iov, cf, max, sizeof(cf[0]));
    bind_control(msgs, control, max);

    int n = recvmmsg(p->fd, msgs, (unsigned)max, MSG_DONTWAIT, NULL);
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK) && timeout_ms > 0) {
        /* Nothing waits: wait for the first frame, then read what came. */
        struct pollfd pfd = {.fd = p->fd, .events = POLLIN, .revents = 0};
        const int ready = poll(&pfd, 1, timeout_ms);
        if (ready < 0) {
            if (errno == EINTR) {
                return 0;
            }
            set_errno_error(p, "poll", errno);
            return -1;
        }
        if (ready == 0) {
            return 0;
        }
        if (pfd.revents & (POLLERR | POLLNVAL)) {
            set_error(p, "poll(%s): socket error (revents 0x%x)", p->ifname, (unsigned)pfd.revents);
            return -1;
        }
        n = recvmmsg(p->fd, msgs, (unsigned)max, MSG_DONTWAIT, NULL);
    }
    if (n < 0) {
        if (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK) {
            return 0;
        }
        set_io_error(p, "recvmmsg", errno);
        return -1;
    }
    for (size_t i = 0; i < (size_t)n; i++) {
        if (port_decode_frame(p, &cf[i], msgs[i].msg_len, &frames[i]) != 0) {
            return -1;
        }
        uint32_t drops = 0;
        if (msgs[i].msg_hdr.msg_flags & MSG_CTRUNC) {
            p->rx_drops_known = false;  /* the count did not fit: no longer known */
        } else if (port_rx_drops_of(msgs[i].msg_hdr.msg_control, msgs[i].msg_hdr.msg_controllen,
                                    &drops)) {
            p->rx_drops = drops;
        }
    }
    *count = (size_t)n;
    return 0;
}

int port_send_batch(port_t *p, const node_frame_t *frames, size_t count, size_t *dropped)
{
    *dropped = 0;
    if (count > PORT_SEND_BATCH_MAX) {
        set_error(p, "send on %s: a batch of %zu frames, at most %u", p->ifname, count,
                  PORT_SEND_BATCH_MAX);
        return -1;
    }
    struct canfd_frame cf[PORT_SEND_BATCH_MAX];
    struct iovec iov[PORT_SEND_BATCH_MAX];
    struct mmsghdr msgs[PORT_SEND_BATCH_MAX];
    /* the frames up to the first that is no classical 11-bit frame */
    size_t valid = 0;
    while (valid < count && frames[valid].len <= CAN_MAX_DLEN && frames[valid].id <= CAN_SFF_MASK) {
        memset(&cf[valid], 0, sizeof(cf[valid]));
        cf[valid].can_id = frames[valid].id;
        cf[valid].len = frames[valid].len;
        memcpy(cf[valid].data, frames[valid].data, frames[valid].len);
        valid++;
    }
    bind_msgs(msgs, iov, cf, valid, CAN_MTU);

    size_t next = 0;
    while (next < valid) {
        const int n = sendmmsg(p->fd, &msgs[next], (unsigned)(valid - next), MSG_DONTWAIT);
        if (n > 0) {
            for (size_t i = next; i < next + (size_t)n; i++) {
                if (msgs[i].msg_len != CAN_MTU) {
                    set_error(p, "sendmmsg(%s): incomplete CAN frame (%u of %zu bytes)", p->ifname,
                              msgs[i].msg_len, (size_t)CAN_MTU);
                    return -1;
                }
            }
            next += (size_t)n;
            continue;
        }
        if (n == 0) {
            set_error(p, "sendmmsg(%s): no frame sent", p->ifname);
            return -1;
        }
        /* An error on msgs[next]: the ones before were sent. */
        if (errno == EINTR) {
            continue;
        }
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS) {
            (*dropped)++;  /* the transmit queue is full: this frame is lost */
            next++;
            continue;
        }
        set_io_error(p, "sendmmsg", errno);
        return -1;
    }
    if (valid < count) {
        set_error(p, "send(%s): frame 0x%x with length %u is not a classical 11-bit frame",
                  p->ifname, (unsigned)frames[valid].id, (unsigned)frames[valid].len);
        return -1;
    }
    return 0;
}

int port_pin_cpu(void)
{
    const int cpu = sched_getcpu();
    if (cpu < 0 || cpu >= CPU_SETSIZE) {
        return -1;
    }
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET((size_t)cpu, &one);
    return sched_setaffinity(0, sizeof(one), &one) == 0 ? cpu : -1;
}

int port_close(port_t *p)
{
    if (p->fd < 0) {
        return 0;
    }
    const int fd = p->fd;
    p->fd = -1;
    if (close(fd) != 0) {
        set_errno_error(p, "close", errno);
        return -1;
    }
    return 0;
}
