/*
 * test_port.c - what the SocketCAN port can be tested for without a bus:
 * a clear, actionable error for a missing interface or a kernel without
 * AF_CAN, the receive filter's errors, and safe closing; each received
 * record as a node frame, built here by the kernel's layout (struct
 * can_frame, struct canfd_frame: can_id at 0, len at 4, data at 8; EFF,
 * RTR and ERR the top three bits of can_id); and the batched receive and
 * send on a record-preserving socket pair standing in for the CAN socket;
 * and the pinning of the sending thread to its CPU.
 */
#define _GNU_SOURCE /* socketpair(); SO_RXQ_OVFL, SO_TIMESTAMP */

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sched.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "check.h"
#include "port.h"

/* the Linux ABI (linux/can.h), spelled out here */
#define K_EFF 0x80000000u
#define K_RTR 0x40000000u
#define K_ERR 0x20000000u
#define K_MTU 16u
#define K_FD_MTU 72u

/* A record of the kernel's layout in rec[0 .. K_FD_MTU - 1]. */
static void make_record(uint8_t *rec, uint32_t can_id, uint8_t len, const uint8_t *data, size_t n)
{
    memset(rec, 0xA5, K_FD_MTU);  /* what the record leaves unset is not read */
    memcpy(rec, &can_id, sizeof(can_id));
    rec[4] = len;
    rec[5] = rec[6] = rec[7] = 0;
    memcpy(rec + 8, data, n);
}

static void test_decode(void)
{
    port_t p;
    memset(&p, 0, sizeof(p));
    memcpy(p.ifname, "vcan9", 6);
    uint8_t rec[K_FD_MTU];
    uint8_t payload[64];
    for (size_t i = 0; i < sizeof(payload); i++) {
        payload[i] = (uint8_t)(0x10u + i);
    }
    node_frame_t f;

    /* classical */
    make_record(rec, 0x181u, 8, payload, 8);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.id, 0x181u);
    CHECK_EQ(f.flags, 0);
    CHECK_EQ(f.len, 8);
    CHECK(memcmp(f.data, payload, 8) == 0);
    /* a shorter one: the rest of data is zero, not the record's bytes */
    make_record(rec, 0x080u, 1, payload, 1);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.id, 0x080u);
    CHECK_EQ(f.len, 1);
    CHECK_EQ(f.data[0], 0x10u);
    CHECK_EQ(f.data[1], 0);
    CHECK_EQ(f.data[7], 0);
    /* a classical record claiming more than 8 bytes: the length as it came
     * (the node counts a bad length), 8 bytes of payload */
    make_record(rec, 0x201u, 15, payload, 8);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.len, 15);
    CHECK(memcmp(f.data, payload, 8) == 0);

    /* CAN FD: the size tells it; its length, 8 bytes of its payload */
    make_record(rec, 0x201u, 12, payload, 12);
    CHECK_EQ(port_decode_frame(&p, rec, K_FD_MTU, &f), 0);
    CHECK_EQ(f.flags, NODE_FRAME_FD);
    CHECK_EQ(f.id, 0x201u);
    CHECK_EQ(f.len, 12);
    CHECK(memcmp(f.data, payload, 8) == 0);

    /* error frame: the class bits as id, EFF ignored on it */
    make_record(rec, K_ERR | 0x004u, 8, payload, 8);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.flags, NODE_FRAME_ERR);
    CHECK_EQ(f.id, 0x004u);
    make_record(rec, K_ERR | K_EFF | 0x040u, 8, payload, 8);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.flags, NODE_FRAME_ERR);
    CHECK_EQ(f.id, 0x040u);

    /* 29-bit id, RTR, both; an 11-bit id keeps 11 bits */
    make_record(rec, K_EFF | 0x12345678u, 2, payload, 2);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.flags, NODE_FRAME_EFF);
    CHECK_EQ(f.id, 0x12345678u);
    make_record(rec, K_RTR | 0x181u, 0, payload, 0);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.flags, NODE_FRAME_RTR);
    CHECK_EQ(f.id, 0x181u);
    CHECK_EQ(f.len, 0);
    make_record(rec, K_EFF | K_RTR | 0x1FFFFFFFu, 0, payload, 0);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.flags, NODE_FRAME_EFF | NODE_FRAME_RTR);
    CHECK_EQ(f.id, 0x1FFFFFFFu);
    make_record(rec, 0x981u, 0, payload, 0);
    CHECK_EQ(port_decode_frame(&p, rec, K_MTU, &f), 0);
    CHECK_EQ(f.id, 0x181u);

    /* any other size is an incomplete frame, named so */
    const size_t bad[] = {0, 8, K_MTU - 1, K_MTU + 1, K_FD_MTU - 1};
    for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
        p.error[0] = '\0';
        CHECK_EQ(port_decode_frame(&p, rec, bad[i], &f), -1);
        CHECK_MSG(strstr(p.error, "vcan9") != NULL &&
                      strstr(p.error, "incomplete CAN frame") != NULL,
                  "%s", p.error);
    }
    CHECK_MSG(strstr(p.error, "(71 bytes)") != NULL, "%s", p.error);
}

/* The port on one end of a SOCK_SEQPACKET pair (records kept whole, as on a
 * raw CAN socket), non-blocking as port_open() makes it; peer the other end. */
static int pair_port(port_t *p, int *peer)
{
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) != 0) {
        return -1;
    }
    memset(p, 0, sizeof(*p));
    memcpy(p->ifname, "pair0", 6);
    p->fd = sv[0];
    *peer = sv[1];
    const int fl = fcntl(sv[0], F_GETFL);
    const int peer_fl = fcntl(sv[1], F_GETFL);
    if (fl < 0 || fcntl(sv[0], F_SETFL, fl | O_NONBLOCK) != 0 || peer_fl < 0 ||
        fcntl(sv[1], F_SETFL, peer_fl | O_NONBLOCK) != 0) {
        (void)close(sv[0]);
        (void)close(sv[1]);
        return -1;
    }
    return 0;
}

/* One control message (level, type, len bytes of data) at buf, 8-byte aligned; its space. */
static size_t put_cmsg(unsigned char *buf, int level, int type, const void *data, size_t len,
                       size_t cmsg_len)
{
    struct cmsghdr h;
    memset(&h, 0, sizeof(h));
    h.cmsg_level = level;
    h.cmsg_type = type;
    h.cmsg_len = cmsg_len;
    memcpy(buf, &h, sizeof(h));
    memcpy(buf + CMSG_LEN(0), data, len);
    return CMSG_SPACE(len);
}

static void test_rx_drops_of(void)
{
    _Alignas(struct cmsghdr) unsigned char buf[256];
    memset(buf, 0, sizeof(buf));
    uint32_t drops = 99;
    const uint32_t count = 1234;
    const uint64_t stamp[2] = {7, 8};  /* a struct timeval's size */

    /* none: not reported, *drops untouched */
    CHECK(!port_rx_drops_of(buf, 0, &drops));
    CHECK_EQ(drops, 99);
    /* the count alone */
    size_t n =
        put_cmsg(buf, SOL_SOCKET, SO_RXQ_OVFL, &count, sizeof(count), CMSG_LEN(sizeof(count)));
    CHECK(port_rx_drops_of(buf, n, &drops));
    CHECK_EQ(drops, 1234);
    /* after a timestamp */
    drops = 99;
    n = put_cmsg(buf, SOL_SOCKET, SO_TIMESTAMP, stamp, sizeof(stamp), CMSG_LEN(sizeof(stamp)));
    n += put_cmsg(buf + n, SOL_SOCKET, SO_RXQ_OVFL, &count, sizeof(count), CMSG_LEN(sizeof(count)));
    CHECK(port_rx_drops_of(buf, n, &drops));
    CHECK_EQ(drops, 1234);
    /* too short to hold the count, or another level's option of that number: not it */
    drops = 99;
    n = put_cmsg(buf, SOL_SOCKET, SO_RXQ_OVFL, &count, sizeof(count), CMSG_LEN(2));
    CHECK(!port_rx_drops_of(buf, n, &drops));
    n = put_cmsg(buf, SOL_SOCKET + 1, SO_RXQ_OVFL, &count, sizeof(count), CMSG_LEN(sizeof(count)));
    CHECK(!port_rx_drops_of(buf, n, &drops));
    CHECK_EQ(drops, 99);
}

/* The drop count through port_recv_batch() from a real kernel queue: a UDP
 * socket on loopback (its records are whole datagrams, here CAN-record
 * sized) with SO_RXQ_OVFL and a small queue, sent more than it holds before
 * it is read. Every datagram is either read or counted as dropped (UDP and
 * the CAN raw socket share the kernel's count, sk_drops, its stamp on each
 * queued record, and the control message that reports it). */
static void test_recv_batch_counts_drops(void)
{
    const int rx = socket(AF_INET, SOCK_DGRAM, 0);
    const int tx = socket(AF_INET, SOCK_DGRAM, 0);
    CHECK(rx >= 0 && tx >= 0);
    struct sockaddr_in addr;
    memset(&addr, 0, sizeof(addr));
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t alen = sizeof(addr);
    const int on = 1, small = 4096;
    CHECK_EQ(bind(rx, (struct sockaddr *)&addr, sizeof(addr)), 0);
    CHECK_EQ(getsockname(rx, (struct sockaddr *)&addr, &alen), 0);
    CHECK_EQ(setsockopt(rx, SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof(on)), 0);
    CHECK_EQ(setsockopt(rx, SOL_SOCKET, SO_RCVBUF, &small, sizeof(small)), 0);
    const int fl = fcntl(rx, F_GETFL);
    CHECK(fl >= 0 && fcntl(rx, F_SETFL, fl | O_NONBLOCK) == 0);

    uint8_t rec[K_FD_MTU];
    const uint8_t data[8] = {1, 2, 3, 4, 5, 6, 7, 8};
    enum { SENT = 200 };
    for (unsigned i = 0; i < SENT; i++) {
        make_record(rec, 0x100u + i, 8, data, 8);
        CHECK_EQ(sendto(tx, rec, K_MTU, 0, (struct sockaddr *)&addr, sizeof(addr)), (ssize_t)K_MTU);
    }
    port_t p;
    memset(&p, 0, sizeof(p));
    memcpy(p.ifname, "udp0", 5);
    p.fd = rx;
    node_frame_t frames[PORT_RECV_BATCH_MAX];
    size_t count = 0, read = 0;
    unsigned last_id = 0;
    /* What the queue held, until 50 ms bring nothing more (delivery may lag
     * the send); then one more record, read until it is in: the kernel
     * stamps each record it queues with the drops so far, so those after
     * the last one queued show with the next that gets in. */
    for (bool sent_last = false; last_id != 0x7FFu;) {
        CHECK_EQ(port_recv_batch(&p, frames, PORT_RECV_BATCH_MAX, sent_last ? 5000 : 50, &count),
                 0);
        for (size_t i = 0; i < count; i++) {
            CHECK(frames[i].id > last_id);  /* in order, some skipped */
            last_id = frames[i].id;
        }
        read += count;
        if (count == 0) {
            CHECK(!sent_last);  /* it came within 5 s */
            if (sent_last) {
                break;
            }
            CHECK(read > 0 && read < SENT);  /* the queue held some, not all */
            make_record(rec, 0x7FFu, 8, data, 8);
            CHECK_EQ(sendto(tx, rec, K_MTU, 0, (struct sockaddr *)&addr, sizeof(addr)),
                     (ssize_t)K_MTU);
            sent_last = true;
        }
    }
    CHECK_EQ(read + p.rx_drops, SENT + 1);
    CHECK_EQ(port_close(&p), 0);
    CHECK_EQ(close(tx), 0);
}

static void test_recv_batch(void)
{
    port_t p;
    int peer = -1;
    CHECK_EQ(pair_port(&p, &peer), 0);
    node_frame_t frames[PORT_RECV_BATCH_MAX];
    size_t count = 99;
    uint8_t rec[K_FD_MTU];
    const uint8_t data[8] = {1, 2, 3, 4, 5, 6, 7, 8};

    /* nothing waits: no frame, at once or after the wait */
    CHECK_EQ(port_recv_batch(&p, frames, 4, 0, &count), 0);
    CHECK_EQ(count, 0);
    count = 99;
    CHECK_EQ(port_recv_batch(&p, frames, 4, 1, &count), 0);
    CHECK_EQ(count, 0);

    /* five waiting, read in batches of two: 2, 2, then 1 (the queue empty) */
    for (uint32_t i = 0; i < 5; i++) {
        make_record(rec, 0x180u + i, (uint8_t)i, data, i);
        CHECK_EQ(write(peer, rec, i == 3 ? K_FD_MTU : K_MTU), (i == 3 ? K_FD_MTU : K_MTU));
    }
    const size_t expect[] = {2, 2, 1, 0};
    uint32_t next_id = 0x180u;
    for (size_t b = 0; b < sizeof(expect) / sizeof(expect[0]); b++) {
        CHECK_EQ(port_recv_batch(&p, frames, 2, 0, &count), 0);
        CHECK_EQ(count, expect[b]);
        for (size_t i = 0; i < count && i < 2; i++, next_id++) {
            CHECK_EQ(frames[i].id, next_id);
            CHECK_EQ(frames[i].len, next_id - 0x180u);
            CHECK_EQ(frames[i].flags, next_id == 0x183u ? NODE_FRAME_FD : 0);
        }
    }
    CHECK_EQ(next_id, 0x185u);

    /* one waiting among room for many; a wait that finds one */
    make_record(rec, 0x77Fu, 1, data, 1);
    CHECK_EQ(write(peer, rec, K_MTU), K_MTU);
    CHECK_EQ(port_recv_batch(&p, frames, PORT_RECV_BATCH_MAX, 50, &count), 0);
    CHECK_EQ(count, 1);
    CHECK_EQ(frames[0].id, 0x77Fu);

    /* a short record ends the batch with an error */
    CHECK_EQ(write(peer, rec, K_MTU), K_MTU);
    CHECK_EQ(write(peer, rec, 9), 9);
    CHECK_EQ(port_recv_batch(&p, frames, 4, 0, &count), -1);
    CHECK_MSG(strstr(p.error, "pair0") != NULL && strstr(p.error, "(9 bytes)") != NULL, "%s",
              p.error);

    /* batch bounds */
    CHECK_EQ(port_recv_batch(&p, frames, 0, 0, &count), -1);
    CHECK_EQ(port_recv_batch(&p, frames, PORT_RECV_BATCH_MAX + 1, 0, &count), -1);
    CHECK_MSG(strstr(p.error, "must be 1 to 64") != NULL, "%s", p.error);

    /* the peer gone: end of file is an incomplete frame, not a silent stop */
    CHECK_EQ(close(peer), 0);
    CHECK_EQ(port_recv_batch(&p, frames, 4, 0, &count), -1);
    CHECK_MSG(strstr(p.error, "(0 bytes)") != NULL, "%s", p.error);
    CHECK_EQ(port_close(&p), 0);
    CHECK_EQ(p.fd, -1);
    /* a closed port: the system call's error */
    CHECK_EQ(port_recv_batch(&p, frames, 4, 0, &count), -1);
    CHECK_MSG(strstr(p.error, "recvmmsg(pair0)") != NULL, "%s", p.error);
}

static void test_send_batch(void)
{
    port_t p;
    int peer = -1;
    CHECK_EQ(pair_port(&p, &peer), 0);
    node_frame_t frames[PORT_SEND_BATCH_MAX + 1];
    memset(frames, 0, sizeof(frames));
    for (size_t i = 0; i < PORT_SEND_BATCH_MAX + 1; i++) {
        frames[i].id = (uint32_t)(0x181u + i);
        frames[i].len = (uint8_t)(i % 9u);
        for (size_t k = 0; k < frames[i].len; k++) {
            frames[i].data[k] = (uint8_t)(i * 16u + k);
        }
    }
    size_t dropped = 99;

    /* all sent, in order, each a classical record of the kernel's layout */
    CHECK_EQ(port_send_batch(&p, frames, PORT_SEND_BATCH_MAX, &dropped), 0);
    CHECK_EQ(dropped, 0);
    for (size_t i = 0; i < PORT_SEND_BATCH_MAX; i++) {
        uint8_t rec[K_FD_MTU];
        CHECK_EQ(read(peer, rec, sizeof(rec)), K_MTU);
        uint32_t can_id;
        memcpy(&can_id, rec, sizeof(can_id));
        CHECK_EQ(can_id, frames[i].id);
        CHECK_EQ(rec[4], frames[i].len);
        CHECK(memcmp(rec + 8, frames[i].data, frames[i].len) == 0);
    }
    CHECK_EQ(port_send_batch(&p, frames, 0, &dropped), 0);
    CHECK_EQ(port_send_batch(&p, frames, PORT_SEND_BATCH_MAX + 1, &dropped), -1);

    /* a full transmit queue: every frame it refuses is counted, none sent */
    size_t sent_before_full = 0;
    for (;;) {  /* nobody reads the peer: its receive queue fills */
        CHECK_EQ(port_send_batch(&p, frames, 1, &dropped), 0);
        if (dropped != 0) {
            break;
        }
        sent_before_full++;
    }
    CHECK(sent_before_full > 0);
    CHECK_EQ(port_send_batch(&p, frames, 5, &dropped), 0);
    CHECK_EQ(dropped, 5);

    /* an invalid frame: those before it sent (here: dropped), then the error */
    frames[2].len = 9;
    CHECK_EQ(port_send_batch(&p, frames, 4, &dropped), -1);
    CHECK_EQ(dropped, 2);
    CHECK_MSG(strstr(p.error, "frame 0x183 with length 9 is not a classical 11-bit frame") != NULL,
              "%s", p.error);
    frames[2].len = 2;
    frames[0].id = 0x800u;
    CHECK_EQ(port_send_batch(&p, frames, 4, &dropped), -1);
    CHECK_EQ(dropped, 0);
    CHECK_MSG(strstr(p.error, "frame 0x800") != NULL, "%s", p.error);

    CHECK_EQ(close(peer), 0);
    CHECK_EQ(port_close(&p), 0);
    frames[0].id = 0x181u;
    CHECK_EQ(port_send_batch(&p, frames, 1, &dropped), -1);
    CHECK_MSG(strstr(p.error, "sendmmsg(pair0)") != NULL, "%s", p.error);
}

/* The thread ends on exactly the CPU it was on, and runs there; its CPU set
 * is given back after, for the tests that follow. */
static void test_pin_cpu(void)
{
    cpu_set_t before;
    CHECK_EQ(sched_getaffinity(0, sizeof(before), &before), 0);
    const int cpu = port_pin_cpu();
    CHECK_MSG(cpu >= 0, "port_pin_cpu() refused on a kernel that has sched_setaffinity");
    if (cpu < 0) {
        return;
    }
    CHECK(CPU_ISSET((size_t)cpu, &before));
    cpu_set_t after;
    CHECK_EQ(sched_getaffinity(0, sizeof(after), &after), 0);
    CHECK_EQ(CPU_COUNT(&after), 1);
    CHECK(CPU_ISSET((size_t)cpu, &after));
    CHECK_EQ(sched_getcpu(), cpu);
    CHECK_EQ(sched_setaffinity(0, sizeof(before), &before), 0);
}

void test_port(void)
{
    port_t p;
    /* No such interface anywhere: the message names it and says what to do,
     * whether this kernel lacks AF_CAN or only the interface. */
    CHECK_EQ(port_open(&p, "cocontour-nx0"), -1);
    CHECK_MSG(strstr(p.error, "cocontour-nx0") != NULL, "%s", p.error);
    CHECK_MSG(strstr(p.error, "sudo ip link add dev cocontour-nx0 type vcan") != NULL, "%s",
              p.error);
    CHECK_MSG(strstr(p.error, "tools/vcan-run") != NULL, "%s", p.error);
    CHECK_EQ(p.fd, -1);
    CHECK_EQ(port_close(&p), 0);

    /* the receive filter: bad arguments and a closed socket say so */
    const node_rx_filter_t filters[2] = {{0x080u, 0x7FFu}, {0x800u, 0x7FFu}};
    CHECK_EQ(port_set_filter(&p, filters, 0), -1);
    CHECK_MSG(strstr(p.error, "cocontour-nx0") != NULL, "%s", p.error);
    CHECK_EQ(port_set_filter(&p, filters, 2), -1);
    CHECK_MSG(strstr(p.error, "id 0x800 mask 0x7ff is not an 11-bit filter") != NULL, "%s",
              p.error);
    CHECK_EQ(port_set_filter(&p, filters, 1), -1);
    CHECK_MSG(strstr(p.error, "CAN_RAW_FILTER") != NULL, "%s", p.error);

    CHECK_EQ(port_open(&p, "an-interface-name-too-long"), -1);
    CHECK_MSG(strstr(p.error, "an-interface-name-too-long") != NULL, "%s", p.error);
    CHECK_EQ(port_open(&p, ""), -1);
    CHECK_EQ(port_close(&p), 0);

    test_decode();
    test_rx_drops_of();
    test_recv_batch_counts_drops();
    test_recv_batch();
    test_send_batch();
    test_pin_cpu();
}
