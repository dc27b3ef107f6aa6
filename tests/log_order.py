"""in_cycle_order(): one node's feedback read from a CAN log, put in cycle order."""

from __future__ import annotations

from cocontour.link import proto


def in_cycle_order(rows: list[tuple[int, float, float]], node: int) -> list[tuple[float, float]]:
    """One node's feedback (cycle nibble, joint 1, joint 2) in log order, put in cycle order.

    On vcan in a guest with 2 CPUs a node that the kernel moved between CPUs can have one of
    its frames overtaken by its next ones (the nodes run without --pin-cpu; README, choice 17),
    so the log's order is not the cycle order. With the default window of 8 cycles a feedback
    is at most 7 places late (the host sends SYNC k + 8 only after the feedback of cycle k),
    so the n-th feedback in the log belongs to the one cycle k from n - 7 to n + 8 whose
    nibble (proto/README.md: SYNC counter k mod 240 + 1, mod 16) it carries; every cycle must
    then have exactly one."""
    placed: dict[int, tuple[float, float]] = {}
    for n, (nibble, j1, j2) in enumerate(rows):
        ks = [k for k in range(max(0, n - 7), n + 9) if proto.feedback_cycle(proto.sync_counter(k)) == nibble]
        assert len(ks) == 1, f"node {node}: feedback {n} of the log (nibble {nibble}) fits no one cycle near it: {ks}"
        assert ks[0] not in placed, f"node {node}: two feedbacks of cycle {ks[0]} in the log"
        placed[ks[0]] = (j1, j2)
    assert sorted(placed) == list(range(len(rows))), f"node {node}: feedback of some cycles missing from the log"
    moved = sum(k != n for n, k in enumerate(placed))
    if moved:
        print(f"node {node}: {moved} feedbacks out of cycle order in the log")
    return [placed[k] for k in range(len(rows))]
