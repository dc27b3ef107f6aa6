"""in_cycle_order(): one node's feedback read from the host's log of a lockstep run, put in cycle order."""

from __future__ import annotations

from cocontour.link import proto
from cocontour.upload.options import DEFAULT_WINDOW


def in_cycle_order(rows: list[tuple[int, float, float]], node: int, window: int = DEFAULT_WINDOW,
                   ) -> list[tuple[float, float]]:
    """One node's feedback (cycle nibble, joint 1, joint 2) as the host's own --log of a
    lockstep run with `window` cycles in flight holds it, put in cycle order.

    On vcan in a guest with 2 CPUs a node that the kernel moved between CPUs can have one of
    its frames overtaken by its next ones (the nodes run without --pin-cpu; README, choice 17),
    so the log's order is not the cycle order. The host sends SYNC k + window only after it
    read the feedback of cycle k, and logs each frame as it reads it, so a feedback is at
    most window - 1 places late there; with a window up to 8, the n-th feedback of the log
    belongs to the one cycle k from n - 7 to n + 8 whose nibble (proto/README.md: SYNC
    counter k mod 240 + 1, mod 16) it carries. Every cycle must then have exactly one."""
    half = proto.CYCLE_MODULUS // 2      # n - 7 .. n + 8: one cycle of each nibble
    assert 1 <= window <= half, f"a window of {window} cycles needs more than the nibble"
    placed: dict[int, tuple[float, float]] = {}
    for n, (nibble, j1, j2) in enumerate(rows):
        ks = [k for k in range(max(0, n - half + 1), n + half + 1)
              if proto.feedback_cycle(proto.sync_counter(k)) == nibble]
        assert len(ks) == 1, f"node {node}: feedback {n} of the log (nibble {nibble}) fits no one cycle near it: {ks}"
        assert ks[0] not in placed, f"node {node}: two feedbacks of cycle {ks[0]} in the log"
        placed[ks[0]] = (j1, j2)
    assert sorted(placed) == list(range(len(rows))), f"node {node}: feedback of some cycles missing from the log"
    late = sum(n > k for n, k in enumerate(placed))
    if late:
        print(f"node {node}: {late} feedbacks later in the log than their cycle")
    return [placed[k] for k in range(len(rows))]
