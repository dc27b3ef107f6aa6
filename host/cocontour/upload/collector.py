"""What a run collects: every frame the host reads, sorted by kind and by cycle
(Collector), and the checks that stop a run on a node's FAULT or boot-up."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import numpy as np

from ..core.errors import InputError
from ..link import proto
from .stops import EMCY_MEANING, DuplicateNodeId, NodeFault, NodeReset, SecondMaster

ROBOTS = ("A", "B")
WINDOW = proto.CYCLE_MODULUS   # a feedback can only be matched to one of the last 16 cycles sent
CYCLE_LIST_MAX = 1000       # cycles listed per node and flag in RUN.json (the count stays exact)

FEEDBACK_LEN = 7             # bytes of a TPDO1 (proto/cocontour.dbc)
STANDARD_POSITIONS_LEN = 8   # --pdo standard: TPDO1 = 0x6064, 0x6864 (INTEGER32 each)
STANDARD_STATUS_LEN = 4      # --pdo standard: TPDO2 = 0x6041, 0x6841 (UNSIGNED16 each)
SW_STATE_MASK, SW_OPERATION_ENABLED = 0x6F, 0x27
SW_TARGET_FOLLOWED = 0x1000  # statusword bit 12 in CSP: the drive follows the target
FAULT_BIT = int(proto.StatusBit.FAULT)


def follows(statusword: int) -> bool:
    """A CSP axis that follows its targets: operation enabled and bit 12 set."""
    return statusword & SW_STATE_MASK == SW_OPERATION_ENABLED and bool(statusword & SW_TARGET_FOLLOWED)

NAN = float("nan")
RowSink = Callable[[int, list[float], list[int]], None]   # (cycle, joints (4), statuses (2))


class Collector:
    """Every frame the host reads during a run, sorted by kind and by cycle.

    sent is the number of cycles whose SYNC has gone out; a feedback frame is
    matched to the latest sent cycle whose SYNC counter has its nibble, so it
    can only land on one of the last WINDOW (16) cycles sent. The stream
    calls begin_cycles(k0, k1) before it sends cycles k0 .. k1-1: cycle k - 16 is then final
    and goes to sink(k, joints [4], statuses [2]) (lists the Collector no
    longer changes), in cycle order; finish() makes the rest final.

    keep_all=True (the default) keeps every cycle in qs (N, 4) and statuses
    (N, 2) as well, for tests and small runs; keep_all=False keeps only the
    window (what `cocontour upload` uses: memory does not grow with N).

    standard=True (--pdo standard): a node's feedback is two standard TPDOs,
    its position actual values (TPDO1, 0x180 + node: slot 0 or 1 of
    feedback_ids) and its statuswords (TPDO2, 0x280 + node: slot 2 or 3),
    both sent at every SYNC. They carry no cycle number: the i-th TPDO of
    each kind from a node is taken as the answer to the i-th SYNC sent (the
    node sends exactly one per SYNC, in bus order), which is exact on a bus
    that loses nothing; the stream keeps one cycle in flight so that a lost
    one stops the run (upload/run.py). The status nibble of a cycle is FAULT
    when either statusword is not "operation enabled, target followed",
    else 0; MISSED, REJECTED and LIMIT are not carried by standard objects.
    """

    def __init__(self, n_cycles: int, nodes: tuple[int, int], codec: proto.Codec,
                 sink: RowSink | None = None, keep_all: bool = True, standard: bool = False) -> None:
        self.n_cycles = n_cycles
        self.nodes = nodes
        self.codec = codec
        self.sink = sink
        self.keep_all = keep_all
        self.sent = 0
        self.streaming = False
        size = n_cycles if keep_all else min(WINDOW, max(n_cycles, 1))
        # Python lists, not arrays: a cycle costs a few list stores (the streaming loop's budget)
        self._q = [[NAN] * 4 for _ in range(size)]           # achieved joints, rad, NaN = not received
        self._st = [[-1, -1] for _ in range(size)]           # status nibble, -1 = not received
        self._have = [0] * size                              # bit slot set: that node's feedback came
        self._size = size
        self._final = 0                                      # cycles 0 .. _final-1 are final
        self._lost_final = 0
        self.received = [0, 0]                               # feedback cycles received per node
        self.flag_counts = np.zeros((2, 4), dtype=np.int64)  # feedbacks with MISSED/REJECTED/LIMIT/FAULT
        self.flagged: list[list[list[int]]] = [[[] for _ in range(4)] for _ in range(2)]  # first cycles per bit
        self.duplicates = [0, 0]                             # feedback for a cycle that already had one
        self.strays = 0                                      # feedback before any SYNC
        self.late = 0                                        # feedback for a cycle already final
        self.malformed = 0                                   # protocol COB-ID with the wrong length
        self.heartbeats: dict[int, int] = {}                 # node -> last NMT state
        self.boot_ups: set[int] = set()                      # nodes whose boot-up came since the last reset
        self.state_changes: list[tuple[int, int, int]] = []  # (cycles sent, node, state)
        self.status_frames: dict[int, proto.Status] = {}     # node -> last TPDO2
        self.emcys: list[tuple[int, proto.Emcy]] = []        # (cycles sent, frame)
        self.other_bits = 0           # TPDO2, EMCY and heartbeat bits seen while streaming
        self.other_frames = 0
        self.foreign_master = 0       # frames read on COB-IDs only this host sends: another master's
        self.master_ids = master_only_ids(nodes)
        self._slot = {nodes[0]: 0, nodes[1]: 1}
        self.feedback_ids = {proto.feedback_cob_id(nodes[0]): 0, proto.feedback_cob_id(nodes[1]): 1}
        self.standard = standard
        self._full = 3                                       # _have of a cycle with every feedback
        self._node_mask = (1, 2)                             # _have bits of each node's feedback
        if standard:
            self.feedback_ids |= {proto.status_cob_id(nodes[0]): 2, proto.status_cob_id(nodes[1]): 3}
            self._full = 15
            self._node_mask = (5, 10)
            self._seq = [0, 0, 0, 0]                         # TPDOs taken per feedback slot

    # the per-cycle record
    def _i(self, k: int) -> int:
        return k if self.keep_all else k % self._size

    @property
    def qs(self) -> np.ndarray:
        """(N, 4) achieved joints of every cycle (keep_all only)."""
        if not self.keep_all:
            raise AttributeError("this Collector keeps only a window of cycles (keep_all=False)")
        return np.array(self._q, dtype=float).reshape(-1, 4)

    @property
    def statuses(self) -> np.ndarray:
        """(N, 2) status nibbles of every cycle, -1 where the feedback never came (keep_all only)."""
        if not self.keep_all:
            raise AttributeError("this Collector keeps only a window of cycles (keep_all=False)")
        return np.array(self._st, dtype=np.int64).reshape(-1, 2)

    def slot(self, node: int) -> int:
        """0 for robot A's node, 1 for robot B's."""
        return self._slot[node]

    def has_cycle(self, k: int, slot: int) -> bool:
        m = self._node_mask[slot]
        return self._have[self._i(k)] & m == m

    def cycle_done(self, k: int) -> bool:
        return self._have[self._i(k)] == self._full

    def begin_cycles(self, k0: int, k1: int) -> None:
        """Cycles k0 .. k1-1 are about to be sent: every cycle k - WINDOW becomes final, and its
        slot is cleared (a burst's cycles at once: the streaming loop's budget)."""
        if k1 > WINDOW:
            self._finalise_to(k1 - WINDOW)
        if not self.keep_all:
            size, qs, sts, have = self._size, self._q, self._st, self._have
            for k in range(k0, k1):
                i = k % size
                qs[i] = [NAN] * 4            # new lists: the sink may still hold the old ones
                sts[i] = [-1, -1]
                have[i] = 0

    def finish(self) -> None:
        """Make every cycle sent final (the run is over)."""
        self._finalise_to(self.sent)

    def _finalise_to(self, end: int) -> None:
        have, sts, qs, sink, full = self._have, self._st, self._q, self.sink, self._full
        for k in range(self._final, end):
            i = k if self.keep_all else k % self._size
            h, st = have[i], sts[i]
            if h != full:
                self._lost_final += 1
            if h and (st[0] > 0 or st[1] > 0):
                for slot, status in enumerate(st):
                    if status > 0:
                        for bit in range(4):
                            if status >> bit & 1 and len(self.flagged[slot][bit]) < CYCLE_LIST_MAX:
                                self.flagged[slot][bit].append(k)
            if sink is not None:
                sink(k, qs[i], st)
        self._final = max(self._final, end)

    def on_frame(self, cob_id: int, data: bytes) -> Any:
        """Sort one received frame (the host's own echoes are ignored); return it decoded, or None."""
        if cob_id in self.master_ids:
            self.foreign_master += 1                 # the host's socket does not read its own frames
            return ForeignFrame(cob_id, bytes(data), *self.master_ids[cob_id])
        found = self.codec.classify(cob_id)
        if found is None:
            return None
        kind, node = found
        if self.standard and cob_id in self.feedback_ids:
            self.feedback(self.feedback_ids[cob_id], data)
            return None
        if kind is not proto.HostHeartbeat and node not in self._slot:
            return None                              # some other node
        try:
            frame = self.codec.decode(cob_id, data)
        except InputError:
            self.malformed += 1
            return None
        if isinstance(frame, proto.Feedback):
            self.feedback(self._slot[frame.node], data)
            return frame
        if self.streaming:
            self.other_frames += 1
            self.other_bits += proto.frame_bits(len(data))
        if isinstance(frame, proto.Heartbeat):
            if self.streaming and self.heartbeats.get(frame.node) != frame.state:
                self.state_changes.append((self.sent, frame.node, frame.state))
            self.heartbeats[frame.node] = frame.state
            if frame.state == proto.NmtState.BOOT_UP:
                self.boot_ups.add(frame.node)
        elif isinstance(frame, proto.Status):
            self.status_frames[frame.node] = frame
        elif isinstance(frame, proto.Emcy):
            self.emcys.append((self.sent, frame))
        return frame

    def feedback(self, slot: int, data: bytes) -> int:
        """Sort one feedback frame of the node in this slot, decoded here (the streaming loop's
        short path; on_frame() comes here too after its decode, and test_upload_collector checks
        the fields against that decode); its status nibble, or -1 when data is not 7 bytes
        (counted as malformed).

        standard: slot 0..3 of feedback_ids (see the class docstring); the
        status nibble of a statusword TPDO, else 0 (-1 when malformed)."""
        if self.standard:
            return self._standard(slot, data)
        if len(data) != FEEDBACK_LEN:
            self.malformed += 1
            return -1
        # this runs twice a cycle: both int24 from one read of bytes 0..5
        last = data[6]
        status = last >> 4
        sent = self.sent
        # cycle k carries nibble (k + 1) mod 16: the latest sent k with this nibble
        k = sent - 1 - (sent - (last & 0x0F)) % proto.CYCLE_MODULUS
        if sent == 0 or k < 0:
            self.strays += 1
            return status
        if k < self._final:
            self.late += 1
            return status
        i = k if self.keep_all else k % self._size
        have = self._have
        if have[i] >> slot & 1:
            self.duplicates[slot] += 1
            return status
        have[i] |= 1 << slot
        v = int.from_bytes(data[0:6], "little")
        j1, j2 = v & 0xFFFFFF, v >> 24
        q = self._q[i]
        q[2 * slot] = (j1 - ((j1 & 0x800000) << 1)) / proto.RAW_PER_RAD
        q[2 * slot + 1] = (j2 - ((j2 & 0x800000) << 1)) / proto.RAW_PER_RAD
        self._st[i][slot] = status
        self.received[slot] += 1
        if status:
            for bit in range(4):
                if status >> bit & 1:
                    self.flag_counts[slot, bit] += 1
        return status

    def _standard(self, slot: int, data: bytes) -> int:
        positions = slot < 2
        if len(data) != (STANDARD_POSITIONS_LEN if positions else STANDARD_STATUS_LEN):
            self.malformed += 1
            return -1
        k = self._seq[slot]
        if k >= self.sent:                 # more of these TPDOs than SYNCs sent: not an answer to ours
            self.strays += 1
            return 0
        self._seq[slot] = k + 1
        if k < self._final:
            self.late += 1
            return 0
        node = slot & 1
        i = self._i(k)
        self._have[i] |= 1 << slot
        if positions:
            q = self._q[i]
            q[2 * node] = int.from_bytes(data[0:4], "little", signed=True) / proto.RAW_PER_RAD
            q[2 * node + 1] = int.from_bytes(data[4:8], "little", signed=True) / proto.RAW_PER_RAD
            self.received[node] += 1
            return 0
        ok = follows(int.from_bytes(data[0:2], "little")) and follows(int.from_bytes(data[2:4], "little"))
        status = 0 if ok else FAULT_BIT
        self._st[i][node] = status
        if status:
            self.flag_counts[node, 3] += 1
        return status

    def lost(self) -> int:
        """Cycles sent for which at least one node's feedback never came (so far)."""
        pending = sum(1 for k in range(self._final, self.sent) if not self.cycle_done(k))
        return self._lost_final + pending

    def last_emcy(self, node: int) -> proto.Emcy | None:
        for _, e in reversed(self.emcys):
            if e.node == node:
                return e
        return None


class ForeignFrame(NamedTuple):
    """A frame read on a COB-ID that only this host may send: another master sent it."""

    cob_id: int
    data: bytes
    what: str        # "SYNC", "the setpoint (RPDO1) of node 1", ...
    reason: str      # RUN.json's reason if it stops the run


def master_only_ids(nodes: tuple[int, int]) -> dict[int, tuple[str, str]]:
    """{COB-ID: (what, reason)} of every frame only the host sends to these nodes: NMT, SYNC,
    and each node's setpoint (RPDO1), controlwords (RPDO2) and SDO requests."""
    ids = {proto.NMT_COB_ID: ("NMT", "foreign_nmt"), proto.SYNC_COB_ID: ("SYNC", "foreign_sync")}
    for n in nodes:
        ids[proto.setpoint_cob_id(n)] = (f"the setpoint (RPDO1) of node {n}", "foreign_setpoint")
        ids[0x300 + n] = (f"the controlwords (RPDO2) of node {n}", "foreign_controlwords")
        ids[0x600 + n] = (f"an SDO request to node {n}", "foreign_sdo")
    return ids


def node_label(node: int, slot: int) -> str:
    """How messages name a node: "node 2 (robot B)"."""
    return f"node {node} (robot {ROBOTS[slot]})"


def fault_error(col: Collector, node: int, k: int, channel: str) -> NodeFault:
    """The NodeFault of a node whose feedback said FAULT at cycle k (its last EMCY says why)."""
    slot = col.slot(node)
    e = col.last_emcy(node)
    why = f": {EMCY_MEANING.get(e.code, f'EMCY 0x{e.code:04X}')}" if e is not None else ""
    hint = {
        0x8130: "it stopped hearing the host heartbeat 0x77F; check the bus (candump) and the host's load",
        0x8250: "setpoints did not arrive valid for --max-missed SYNCs in a row; check the bus for lost "
                "or rejected frames (candump, the TPDO2 rejected count)",
    }.get(e.code if e is not None else -1, "see its EMCY and its stderr")
    what = "a statusword not following its targets" if col.standard else "FAULT"
    return NodeFault(
        f"{node_label(node, slot)} reported {what} (quick stop) after {col.sent} cycles sent on "
        f"{channel}{why}: it no longer follows setpoints, so the run stopped at cycle {k}; {hint}",
        node, k)


def check_frame(col: Collector, frame: Any, k: int, channel: str) -> None:
    """Stop the run on a node's FAULT feedback, a boot-up message or another master's frame
    while streaming."""
    if isinstance(frame, ForeignFrame):
        if col.streaming:
            raise SecondMaster(
                f"another master is on {channel}: it sent {frame.what} (0x{frame.cob_id:03X}#"
                f"{frame.data.hex().upper()}) after {col.sent} cycles sent, a frame only this host may "
                f"send, so the run stopped at cycle {k}: the nodes may have followed it. Find the sender "
                f"(candump {channel}) and stop it; one master per bus", None, k, frame.reason)
        return
    if isinstance(frame, proto.Feedback) and frame.status & proto.StatusBit.FAULT:
        raise fault_error(col, frame.node, k, channel)
    if isinstance(frame, proto.Heartbeat) and frame.state == proto.NmtState.BOOT_UP:
        slot = col.slot(frame.node)
        raise NodeReset(
            f"{node_label(frame.node, slot)} sent a boot-up message after {col.sent} cycles sent on "
            f"{channel}: it was reset or restarted mid-run, so the run stopped at cycle {k}; "
            "check its stderr and what else sends NMT on the bus", frame.node, k)
    if (isinstance(frame, proto.Heartbeat) and col.streaming and frame.state != proto.NmtState.OPERATIONAL
            and col.received[col.slot(frame.node)]):
        # A node leaves operational only by an NMT command, and another master's NMT stops the
        # run first (ForeignFrame); its heartbeats after its first feedback carry that state.
        raise duplicate_node_error(col, frame.node, k, channel,
                                   f"a heartbeat in NMT state {state_name(frame.state)} after its feedback "
                                   "showed it operational, with no NMT command read from anyone")


def state_name(state: int) -> str:
    try:
        return f"{proto.NmtState(state).name.lower().replace('_', '-')} (0x{state:02X})"
    except ValueError:
        return f"0x{state:02X} (no NMT state)"


def duplicate_node_error(col: Collector, node: int, k: int, channel: str, what: str) -> DuplicateNodeId:
    """The run stops on heartbeats of node that one node cannot send (`what` says which)."""
    return DuplicateNodeId(
        f"{node_label(node, col.slot(node))} sent {what}, after {col.sent} cycles sent on {channel}: "
        f"another device on the bus uses node id {node} (a duplicate node id), so the run stopped at "
        f"cycle {k}. Give every device on the bus its own node id (candump {channel} shows the heartbeats "
        f"0x{proto.heartbeat_cob_id(node):03X}); the run's ids come from the cell file's node_id, or "
        "--node-a/--node-b", node, k)
