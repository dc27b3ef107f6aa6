"""Why a run stopped: the RunStopped errors (their `reason` goes to RUN.json) and the
meanings of the nodes' EMCY codes."""

from __future__ import annotations

from ..core.errors import BusError

EMCY_MEANING = {
    0x8130: "host heartbeat lost (EMCY 0x8130)",
    0x8250: "setpoint timeout, quick stop (EMCY 0x8250)",
    0xFF01: "setpoint beyond the acceleration limit (EMCY 0xFF01)",
    0xFF02: "setpoint beyond the velocity limit (EMCY 0xFF02)",
}


class RunStopped(BusError):
    """The run stopped before its last cycle because of a node; `reason` is stored in RUN.json."""

    reason = "bus_error"

    def __init__(self, message: str, node: int | None = None, cycle: int | None = None) -> None:
        super().__init__(message)
        self.node = node
        self.cycle = cycle


class NodeLost(RunStopped):
    """Nothing of a node was read for the node timeout: its process died or it left the bus."""

    reason = "node_lost"


class FeedbackTimeout(RunStopped):
    """A node that is alive sent no feedback for a cycle within --timeout (lockstep)."""

    reason = "feedback_timeout"


class NodeFault(RunStopped):
    """A node reported FAULT: it is in quick stop and no longer follows setpoints."""

    reason = "node_fault"


class NodeReset(RunStopped):
    """A node sent a boot-up message in the middle of the run."""

    reason = "node_reset"


class DuplicateFeedback(RunStopped):
    """Lockstep: a node's feedback came twice for one cycle, so another sender uses its COB-ID."""

    reason = "duplicate_feedback"


class DuplicateNodeId(RunStopped):
    """Heartbeats of a run's node that one node cannot send: a state it was not commanded to,
    or more of them than its heartbeat period allows. Another device has its node id."""

    reason = "duplicate_node_id"


class SecondMaster(RunStopped):
    """A frame only this host may send came from another sender (NMT, SYNC, a setpoint,
    controlwords, an SDO request to a node of the run); `reason` names which."""

    def __init__(self, message: str, node: int | None, cycle: int | None, reason: str) -> None:
        super().__init__(message, node, cycle)
        self.reason = reason
