"""one_cpu(): keep the calling thread on one CPU while it streams, so that its frames reach
the other sockets of a virtual CAN channel in the order they were sent.

A frame sent on vcan is handed to the receive path on the CPU that sent it
(netif_rx: that CPU's backlog queue). Each CPU's queue is emptied in order,
but two CPUs' queues are not ordered against each other, and the softirq
that empties one may be deferred to its ksoftirqd thread (kernels 4.9 to
6.4 defer every softirq to it once it is awake, "softirq: Let ksoftirqd do
its job"), which a busy machine, or a virtual CPU the hypervisor has
descheduled, keeps waiting for milliseconds. A sender that moved to the
other CPU meanwhile (woken there, or preempted inside sendmmsg) overtakes
its own earlier frames. In lockstep the nodes then see the SYNC of cycle k
after the setpoint of cycle k + 1: they refuse that setpoint (the latch is
full), hold at SYNC k + 1 and drop SYNC k as stale. That is what the
cooperative upload that `make test-under-load` stopped with "no feedback
from node 1 and node 2 for cycle 1608" shows: both nodes MISSED at 1609,
REJECTED at 1609 and 1612. (Inferred from those flags and the kernel's
code; probes that sent from a free, a pinned and a migrating thread saw no
frame out of order, so it is rare.)

Pinned, every frame of the stream goes through one CPU's queue, in order.
A real CAN controller's transmit queue is one FIFO whatever the CPU, so
there it changes nothing. Where the kernel refuses (or the platform has no
sched_setaffinity), the thread runs as it was.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from .mmsg import libc_function

_SCHED_GETCPU = libc_function("sched_getcpu", [])


def _current_cpu() -> int | None:
    """The CPU this thread runs on now (sched_getcpu(3)), None if the C library has none."""
    cpu = _SCHED_GETCPU() if _SCHED_GETCPU is not None else -1
    return cpu if cpu >= 0 else None


@contextmanager
def one_cpu() -> Iterator[int | None]:
    """Pin the calling thread to the CPU it runs on (or the lowest it may use) for the block;
    yields that CPU, or None when it could not be pinned. The thread's CPU set is restored
    after. Threads started inside the block inherit the pinning."""
    get, set_ = getattr(os, "sched_getaffinity", None), getattr(os, "sched_setaffinity", None)
    if get is None or set_ is None:
        yield None
        return
    allowed = get(0)
    cpu = _current_cpu()
    if cpu not in allowed:
        cpu = min(allowed)
    try:
        set_(0, {cpu})
    except OSError:
        yield None
        return
    try:
        yield cpu
    finally:
        try:
            set_(0, allowed)
        except OSError:
            pass
