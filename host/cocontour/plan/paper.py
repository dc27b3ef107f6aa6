"""The paper's planner (Section 2.4, eqs. 9-15) and its mono-robot baseline.

The contour is segmented at T = segment_factor * Ts. One robot is *free*: its
joint velocities are the search's decision variables. The other is *derived*:
it makes up the rest of the relative motion (eq. 13) through inverse
kinematics (eq. 14).

- cooperative (the paper): robot A is free; at every knot t_i its joint
  velocities change by k T a_lim with k on an equispaced grid in [-1, 1]^2
  (eq. 10), its positions advance by Euler (eq. 11), its tool by forward
  kinematics (eq. 12); robot B's tool follows from eq. (13), its joints from
  eq. (14), and its accelerations from second differences (eq. 15).
- mono (the paper's comparison, "the velocities of one robot set to zero"):
  the same code with robot B free and its grid the single point k = (0, 0),
  so robot B holds still and robot A traces the contour alone.

A child is feasible when every joint acceleration of eq. (3) holds, both at
the knots (eq. 15, the paper's test) and on the stream sampled at Ts that the
servos will receive (see below), every joint velocity limit holds where one
is set, the derived robot can reach its point, and the free robot can still
come to rest by the last knot (the plan ends at rest). Feasible children are
ranked by H of eq. (9) (ties: the smaller |k1| + |k2|). The search expands
only the best child; a node with no feasible child is deleted and the search
folds back one level to its parent's next-best child (depth-first,
best-first). A budget of node expansions bounds the search.

The look-ahead: a child is kept only if both robots can still come to rest
by the end within their limits. The free robot: |v_i| <= (M - 1 - i) T a_lim
per joint (its velocity over the last segment must be 0). The derived
robot: the last step of its stream, d = q((i+1) N) - q((i+1) N - 1) per joint,
must satisfy |d| <= ((M - 1 - i) N + 1) Ts^2 a_lim, because the (M - 1 - i) N
+ 1 second differences of its stream still to be checked (the last one into
the rest held after the final sample) are each at most Ts^2 a_lim and add up
to -d. Both are implied by the limits on the rest of any complete plan, so a
child they remove has no feasible completion: the search finds the plan it
would find without them, with fewer fold-backs. (With an even grid there is
no k = 0, and after an odd number of segments A's velocity cannot be 0: such
a search is refused at once.)

Before the search, the cooperative method checks what its segment structure
asks of the derived robot alone (segment.py): a contour whose acceleration
changes too fast within one segment for robot B is refused there at once.

The order of the work, for speed, without changing the result: the knot tests
and H are computed for all children at once; the children are ranked lazily
(the best one, the full ranking only on a fold-back); the stream, most of the
work, is checked only for the child the search is about to expand (after a
failure, for a few of the next ones at a time), except that the derived
robot's look-ahead, which needs only the stream's last two samples, is applied
to all children at once where it may bind. The numbers are the same
floating-point operations as checking every child's stream, so the plans are
bit-for-bit the same.

The stream (what the servos receive, sampled at Ts): the free robot moves
with the piecewise-constant joint accelerations the search chose (k * a_lim
over each segment), starting at rest; the derived robot is computed from the
contour by inverse kinematics at every sample. So the free robot's sampled
accelerations are the chosen ones (the second difference across a knot is
the mean of the two neighbours), the derived robot's are checked sample by
sample, and the commanded contour is exact up to rounding. The free robot's
stream lags its Euler knots by T v / 2 (trapezoidal versus Euler
integration of the same velocities); the knots remain the paper's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Generator

import numpy as np

from ..core.cell import Arm, Cell
from ..core.contour import Contour
from ..core.errors import InfeasibleError, InputError, UnreachableError
from ..core.kinematics import BOUNDARY_TOL, Robot
from ..core.profile import KnotProfile, PiecewiseProfile, Trapezoid
from .segment import check_segments, contour_samples, segment_count

# Node expansions before the search gives up: the corpus's hardest plan that
# succeeds takes 15,455 (mixed.dxf, --profile adaptive); an exhausted budget
# takes about 10 s at the 1,700-2,000 expansions/s measured here.
DEFAULT_BUDGET = 20_000
# Relative slack on limit checks, for rounding only.
LIMIT_RTOL = 1e-9

# The derived robot's look-ahead is applied to all of a node's children at once (from the last two
# samples of their streams) when the node's own stream step is above this fraction of the bound for
# its children; otherwise only to each child as its stream is checked. Either way the same children
# go (only the cost differs).
EAGER_STOP_FROM = 0.5

# Where a child's stream broke the derived robot's acceleration limit, the search checks that sample
# first, for all the children of later nodes at the same segment: at most this many samples per
# segment (0: never). An infeasible stretch of contour is then refused from a few samples per child
# instead of whole streams. Again the same children go either way.
HOT_SAMPLES = 3


@dataclass
class PlannerOptions:
    grid: int = 11  # k1 x k2 grid points per axis, in [-1, 1]
    budget: int = DEFAULT_BUDGET  # node expansions before giving up
    mono: bool = False
    progress: Callable[[int, int, int], None] | None = None  # (depth, segments, expansions)


@dataclass
class Plan:
    """A planned motion: the stream at Ts and the search's knots at T."""

    cell: Cell
    contour: Contour
    profile: Trapezoid | KnotProfile | PiecewiseProfile  # each has duration_s and a vectorised s(t)
    method: str
    mono: bool
    ts: np.ndarray  # (n,) s, sample times k * Ts
    qs: np.ndarray  # (n, 4) rad, [alpha_A, beta_A, alpha_B, beta_B] at each sample
    knot_ts: np.ndarray  # (M+1,) s
    knot_qs: np.ndarray  # (M+1, 4) rad, the search's knots (eqs. 11, 14)
    ks: np.ndarray  # (M, 2) chosen k of the free robot per segment
    hs: np.ndarray  # (M,) H of eq. (9) per segment, from the knots
    stats: dict = field(default_factory=dict)


class _Kin:
    """Eqs. (12) and (14) for one arm on flat coordinate arrays, for the
    search's inner loop: the very floating-point operations of kinematics.py
    (so the plans are those of its functions, bit for bit), without stacking,
    and without NaN for points out of reach (the caller masks with `ok`)."""

    def __init__(self, arm: Arm, x0: float | None, elbow: int):
        self.l2, self.l3, self.x0, self.elbow = arm.l2_m, arm.l3_m, x0, elbow
        self.l2sq, self.l3sq, self.den = arm.l2_m**2, arm.l3_m**2, 2.0 * arm.l2_m * arm.l3_m

    def fk(self, a, b):
        """Global tool (X, Y) at joints (a, b)."""
        ab = a + b
        x = self.l2 * np.sin(a) + self.l3 * np.sin(ab)
        y = self.l2 * np.cos(a) + self.l3 * np.cos(ab)
        return (x if self.x0 is None else self.x0 - x), y

    def fk_grid(self, a, b):
        """fk at every pair (a[i], b[j]), flat in the order i * len(b) + j, with the terms of a alone
        computed once per value of a (broadcast: the same operations on the same numbers as
        indexing a and b by the flat grid)."""
        n, m = len(a), len(b)
        ab = (a[:, None] + b).ravel()
        sab, cab = np.sin(ab), np.cos(ab)
        sab *= self.l3
        cab *= self.l3
        x = ((self.l2 * np.sin(a))[:, None] + sab.reshape(n, m)).ravel()
        y = ((self.l2 * np.cos(a))[:, None] + cab.reshape(n, m)).ravel()
        return (x if self.x0 is None else self.x0 - x), y

    def ik_beta(self, X, Y):
        """The first half of ik: (x in the arm's frame, beta, reachable)."""
        x = X if self.x0 is None else self.x0 - X
        c = (np.square(x) + np.square(Y) - self.l2sq - self.l3sq) / self.den
        ac = np.abs(c)
        ok = ac <= 1.0 + BOUNDARY_TOL
        if ac.flat[ac.argmax()] > 1.0:  # clipped as there (points out of reach get some angle)
            c = np.minimum(np.maximum(c, -1.0), 1.0)
        beta = np.arccos(c)
        return (x, beta, ok) if self.elbow > 0 else (x, -beta, ok)

    def ik_alpha(self, x, Y, beta):
        """The second half of ik: alpha, from ik_beta's x and beta."""
        return np.arctan2(x, Y) - np.arctan2(self.l3 * np.sin(beta), self.l2 + self.l3 * np.cos(beta))

    def ik(self, X, Y):
        """Joints (alpha, beta) of global tool points (X, Y), and whether each is in reach."""
        x, beta, ok = self.ik_beta(X, Y)
        return self.ik_alpha(x, Y, beta), beta, ok


def _all(a: np.ndarray) -> bool:
    """a.all() for a non-empty boolean array, at a fraction of its call overhead."""
    a = a.ravel()
    return bool(a[a.argmin()])


@dataclass(eq=False, slots=True)
class _Level:
    """The knot-feasible children of one expanded node.

    The children are the points of the k1 x k2 grid (flat index = k1 index *
    n + k2 index) that pass the knot tests: `idx` their flat indices, `h` their
    H, `kc` their |k1| + |k2|. They are ranked lazily: the best one first, the
    whole ranking once the search needs a second. Their sampled streams are
    checked lazily too, one by one in rank order, when the search reaches
    them: `good[p]` for the first `len(good)` rank positions, `windows` the
    stream of the good ones.
    """

    i: int  # the children cover segment i, t_i .. t_{i+1}
    parent: tuple  # (qf, vf, pf, pd, qd, qd_prev, (stream sample before last, last stream sample))
    vf: tuple  # ((n,), (n,)) free robot joint velocities over segment i, by k1 and by k2 (eq. 10)
    qf: tuple  # ((n,), (n,)) free robot knot at t_{i+1}, by k1 and by k2 (eq. 11)
    pf: tuple  # (X, Y) each (n*n,): free robot tool at t_{i+1} (eq. 12)
    pd: tuple  # (X, Y) derived robot tool at t_{i+1} (eq. 13)
    qd: tuple  # (alpha, beta) derived robot knot at t_{i+1} (eq. 14)
    idx: np.ndarray
    h: np.ndarray
    kc: np.ndarray
    best: int = 0  # position in idx of the best child
    order: np.ndarray | None = None  # rank -> position in idx, once ranked in full
    ptr: int = 0  # rank of the child on the search's path
    good: list = field(default_factory=list)
    windows: dict = field(default_factory=dict)  # rank -> (N + 2 [+ 1], 4): the two samples before, the stream (, hold)
    base: tuple | None = None  # the free robot's stream over segment i before its acceleration, per joint
    batch: int = 1  # streams checked at a time; grows while they fail
    seen: bool = False  # its best feasible child is in the statistics

    @property
    def count(self) -> int:
        return len(self.idx)

    def at(self, p: int) -> int:
        """Position in idx of the child of rank p."""
        if self.order is None:
            if p == 0:
                return self.best
            self.order = np.lexsort((self.kc, self.h))  # eq. (9), ties to the smaller |k|
        return int(self.order[p])


def k_grid(n: int) -> np.ndarray:
    """The equispaced k1 x k2 grid of eq. (10), (n*n, 2), in [-1, 1]."""
    if n < 2:
        raise InputError(f"--grid must be at least 2 points per axis, got {n}")
    k = np.linspace(-1.0, 1.0, n)
    k1, k2 = np.meshgrid(k, k, indexing="ij")
    return np.stack([k1.ravel(), k2.ravel()], axis=1)


def derived_stop_bounds(n_seg: int, n_sub: int, ts: float, alim_d: np.ndarray) -> np.ndarray:
    """(n_seg, 2) the look-ahead bound on the derived robot's stream, per joint.

    After segment i, the last step of its stream d = q[(i+1) N] - q[(i+1) N - 1]
    must satisfy |d| <= ((n_seg - 1 - i) N + 1) Ts^2 a_lim: the second
    differences still to be checked, at samples (i+1) N .. n_seg N (the last
    one into the rest held after the final sample), are each at most
    Ts^2 a_lim and add up to -d. Widened by a relative 1e-9 beyond the stream
    check's own slack, for rounding.
    """
    steps = (n_seg - 1 - np.arange(n_seg)) * n_sub + 1
    return steps[:, None] * (ts**2 * alim_d * (1 + LIMIT_RTOL) * (1 + 1e-9))[None, :]


def plan_paper(cell: Cell, contour: Contour, profile, opts: PlannerOptions | None = None) -> Plan:
    """Run the paper's tree search (or its mono baseline with opts.mono).

    profile: any speed profile with `duration_s` and a vectorised `s(t)`."""
    search = paper_search(cell, contour, profile, opts)
    while True:
        try:
            next(search)
        except StopIteration as done:
            return done.value


def paper_search(cell: Cell, contour: Contour, profile, opts: PlannerOptions | None = None
                 ) -> Generator[int, None, Plan]:
    """plan_paper as a generator: it yields the expansions so far after each node expansion
    (so a caller can run several searches in turn, plan/grids.py) and returns the Plan;
    InfeasibleError when its tree or its budget is exhausted."""
    opts = opts or PlannerOptions()
    t_start = time.perf_counter()
    q0 = np.array(cell.start_q_rad, dtype=float)
    elbow_a = 1 if q0[1] >= 0 else -1
    elbow_b = 1 if q0[3] >= 0 else -1
    rob_a, rob_b = Robot(cell.a, None, elbow_a), Robot(cell.b, cell.x_b0_m, elbow_b)
    n_seg, n_sub = segment_count(cell, profile), cell.segment_factor
    T, ts = cell.segment_s, cell.ts_s
    T2, ts2 = T**2, ts**2
    crel = contour_samples(cell, contour, profile, n_seg * n_sub + 1)

    alim, vlim = cell.accel_limits, cell.vel_limits
    if opts.mono:  # robot B free and still, robot A derived
        free, der, fi, di, sigma = rob_b, rob_a, (2, 3), (0, 1), -1.0
        kv = np.zeros(1)  # the grid is the single point k = (0, 0)
        _check_mono_reach(cell, rob_a, rob_b, q0, crel)
    else:  # the paper: robot A free, robot B derived
        free, der, fi, di, sigma = rob_a, rob_b, (0, 1), (2, 3), 1.0
        check_segments(cell, contour, profile, crel, n_seg)  # what robot B must follow alone within a segment
        k_grid(opts.grid)  # checks the size
        kv = np.linspace(-1.0, 1.0, opts.grid)  # the grid is kv x kv, as in k_grid
        if opts.grid % 2 == 0 and n_seg % 2 == 1:
            # every k is an odd multiple of 1 / (grid - 1), so after an odd number of segments a
            # joint velocity is an odd multiple of T a_lim / (grid - 1), never 0: no plan ends at rest
            raise InfeasibleError(
                f"no plan within the joint limits: with an even --grid ({opts.grid}, no k = 0) robot A's "
                f"joint velocities can only return to rest after an even number of segments, and this "
                f"contour takes {n_seg}; use an odd --grid"
            )
    n = kv.size
    M1, M2 = np.repeat(np.arange(n), n), np.tile(np.arange(n), n)  # flat grid index -> k1, k2 index
    kin_f, kin_d = _Kin(free.arm, free.x0, free.elbow), _Kin(der.arm, der.x0, der.elbow)
    fs, ds = slice(fi[0], fi[1] + 1), slice(di[0], di[1] + 1)
    alim_f, alim_d = alim[fs], alim[ds]
    vlim_f = None if vlim is None else vlim[fs] * (1 + LIMIT_RTOL)
    vlim_d = None if vlim is None else vlim[ds] * (1 + LIMIT_RTOL)
    akv = np.abs(kv)
    k_cost = akv[M1] + akv[M2]  # |k1| + |k2|
    dk0, dk1 = kv * (T * alim_f)[0], kv * (T * alim_f)[1]  # eq. (10)'s velocity steps
    dk_max = (float(np.abs(dk0).max()), float(np.abs(dk1).max()))
    half0, half1 = 0.5 * (kv * alim_f[0]), 0.5 * (kv * alim_f[1])  # half the stream's accelerations
    tau = ts * np.arange(1, n_sub + 1)  # (N,) sample offsets within a segment
    tau2 = np.square(tau)
    screl0, screl1 = np.ascontiguousarray(sigma * crel[:, 0]), np.ascontiguousarray(sigma * crel[:, 1])
    sdc = (sigma * (crel[n_sub::n_sub] - crel[:-1:n_sub])).tolist()  # the contour's segments, signed
    acc_lim_d = (alim_d * (1 + LIMIT_RTOL)).tolist()
    lim4 = np.empty(4)  # the stream's limits per joint, [alpha_A, beta_A, alpha_B, beta_B]
    lim4[fs], lim4[ds] = alim_f * (1 + LIMIT_RTOL) + 1e-9, alim_d * (1 + LIMIT_RTOL)
    stream_acc_lim = [np.tile(lim4, (n_sub + hold, 1)) for hold in (0, 1)]
    if vlim is not None:
        vel4 = np.empty(4)
        vel4[fs], vel4[ds] = vlim_f, vlim_d
        stream_vel_lim = [np.tile(vel4, (n_sub + hold, 1)) for hold in (0, 1)]
    # look-ahead: the free robot must be able to stop by the last knot, |v_i| <= (M - 1 - i) T a_lim,
    # and the derived robot's stream by the end of the stream (derived_stop_bounds)
    stop_f = ((n_seg - 1 - np.arange(n_seg))[:, None] * T * alim_f[None, :] * (1 + LIMIT_RTOL) + 1e-15).tolist()
    stop_d = derived_stop_bounds(n_seg, n_sub, ts, alim_d).tolist()

    stats: dict[str, int | float] = {"nodes_expanded": 0, "fold_backs": 0, "deepest_segment": 0,
                                     "best_h_at_deepest": math.inf}
    fail_reach = {"count": 0}
    hot: list[list[int]] = [[] for _ in range(n_seg)]  # per segment: where streams broke the derived robot's limit

    def expand(i: int, state: tuple) -> _Level:
        """Children of the node at knot t_i (the state after segment i-1): the knot tests, and H."""
        stats["nodes_expanded"] += 1
        qf, vf_prev, pf, pd, qd, qd_prev = state[:6]
        # eq. (10): new joint velocities of the free robot; eq. (11): Euler step (per joint, by k)
        vf0, vf1 = vf_prev[0] + dk0, vf_prev[1] + dk1
        qf0, qf1 = qf[0] + T * vf0, qf[1] + T * vf1
        X, Y = kin_f.fk_grid(qf0, qf1)  # eq. (12)
        # eq. (13): the derived robot makes up the rest of the relative motion
        Xd = pd[0] + (X - pf[0]) - sdc[i][0]
        Yd = pd[1] + (Y - pf[1]) - sdc[i][1]
        # eq. (14), beta first: eq. (15)'s test on beta leaves few children to find alpha for
        x_d, qd1, ok = kin_d.ik_beta(Xd, Yd)
        # eq. (15): derived robot's knot accelerations by second differences
        sub = (ok & (np.abs(qd1 - 2 * qd[1] + qd_prev[1]) / T2 <= acc_lim_d[1])).nonzero()[0]
        qd0 = np.empty(n * n)
        qd0[sub] = alpha = kin_d.ik_alpha(x_d[sub], Yd[sub], qd1[sub])
        feas = np.abs(alpha - 2 * qd[0] + qd_prev[0]) / T2 <= acc_lim_d[0]
        # the free robot must still be able to stop by the last knot
        avf0, avf1 = np.abs(vf0), np.abs(vf1)
        for j, (avf_j, M_j) in enumerate(((avf0, M1), (avf1, M2))):
            if vlim is None and (abs(vf_prev[j]) + dk_max[j]) * (1 + 1e-12) <= stop_f[i][j]:
                continue  # every |v| is below the bound, rounding included
            ok_j = avf_j <= stop_f[i][j]
            if vlim_f is not None:
                ok_j &= avf_j <= vlim_f[j]
            if not _all(ok_j):
                feas &= ok_j[M_j[sub]]
        if vlim_d is not None:
            feas &= np.abs((alpha - qd[0]) / T) <= vlim_d[0]
            feas &= np.abs((qd1[sub] - qd[1]) / T) <= vlim_d[1]
        idx = sub[feas]
        if not idx.size and not ok[ok.argmax()]:
            fail_reach["count"] += 1
        before, last = state[6]
        near = max(abs(last[di[0]] - before[di[0]]) / stop_d[i][0], abs(last[di[1]] - before[di[1]]) / stop_d[i][1])
        if near > EAGER_STOP_FROM and idx.size:  # the derived robot's stopping bound may bind: apply it to all at once
            idx = idx[tail_stop_ok(i, state, idx)]
        if hot[i] and idx.size:
            idx = idx[hot_ok(i, state, idx, hot[i])]
        # eq. (9), from the segment's joint velocities (A's from eq. 10, B's from its knots)
        avf = np.maximum(avf0[M1[idx]], avf1[M2[idx]])
        avd = np.maximum(np.abs((qd0[idx] - qd[0]) / T), np.abs((qd1[idx] - qd[1]) / T))
        h = np.abs(avf - avd) if sigma > 0 else np.abs(avd - avf)
        kc = k_cost[idx]
        lvl = _Level(i, state, (vf0, vf1), (qf0, qf1), (X, Y), (Xd, Yd), (qd0, qd1), idx, h, kc)
        if idx.size > 1:  # the best: the smallest H, then the smallest |k|, then the first in the grid
            b = int(h.argmin())
            ties = (h == h[b]).nonzero()[0]
            lvl.best = int(ties[kc[ties].argmin()]) if ties.size > 1 else b
        return lvl

    def samples(i: int, state: tuple, idx: np.ndarray, offsets: np.ndarray):
        """The derived robot's stream at the samples t_i + (offsets + 1) Ts of segment i, for the
        children idx (flat grid indices) of the node `state`: (alpha, beta, reachable), each
        (len(idx), len(offsets)); the same numbers as stream_check's at those samples."""
        last, vf_prev = state[6][1], state[1]
        t, t2 = tau[offsets], tau2[offsets]
        sf0 = (last[fi[0]] + vf_prev[0] * t) + half0[M1[idx]][:, None] * t2
        sf1 = (last[fi[1]] + vf_prev[1] * t) + half1[M2[idx]][:, None] * t2
        X, Y = kin_f.fk(sf0, sf1)
        rows = i * n_sub + 1 + offsets
        return kin_d.ik(X - screl0[rows], Y - screl1[rows])

    def tail_stop_ok(i: int, state: tuple, idx: np.ndarray) -> np.ndarray:
        """The derived robot's look-ahead on the last step of the streams of the children idx,
        from those two samples only (stream_check applies it again, to the same numbers)."""
        last = state[6][1]
        if n_sub == 1:  # the step into the segment's only sample, from the parent's last
            sd0, sd1, ok = samples(i, state, idx, np.array([0]))
            d0, d1, ok = sd0[:, 0] - last[di[0]], sd1[:, 0] - last[di[1]], ok[:, 0]
        else:
            sd0, sd1, ok = samples(i, state, idx, np.array([n_sub - 2, n_sub - 1]))
            d0, d1, ok = sd0[:, 1] - sd0[:, 0], sd1[:, 1] - sd1[:, 0], ok[:, 0] & ok[:, 1]
        return ok & (np.abs(d0) <= stop_d[i][0]) & (np.abs(d1) <= stop_d[i][1])

    def hot_ok(i: int, state: tuple, idx: np.ndarray, centres: list[int]) -> np.ndarray:
        """The derived robot's stream accelerations of the children idx at the samples of segment i
        where other children's streams broke them (stream_check's second differences there, the
        same numbers): a search that folds back over an infeasible stretch meets them again."""
        before, last = state[6]
        need = sorted({e for c in centres for e in (c, c + 1, c + 2) if 2 <= e <= n_sub + 1})  # ext rows
        sd0, sd1, ok = samples(i, state, idx, np.array(need) - 2)
        keep = ok.all(axis=1)
        cols = {e: j for j, e in enumerate(need)}
        for c in centres:
            for j, sd in enumerate((sd0, sd1)):
                x = [before[di[j]] if e == 0 else last[di[j]] if e == 1 else sd[:, cols[min(e, n_sub + 1)]]
                     for e in (c, c + 1, c + 2)]
                keep &= np.abs((x[2] - x[1]) - (x[1] - x[0])) / ts2 <= acc_lim_d[j]
        return keep

    def stream_check(lvl: _Level, lo: int, hi: int) -> None:
        """The streams at Ts over segment lvl.i of the children of rank lo .. hi-1: every limit, and
        the look-ahead. Appends their verdicts to lvl.good and keeps the good ones' streams."""
        i, b = lvl.i, hi - lo
        before, last = lvl.parent[6]
        if lvl.base is None:
            vf_prev = lvl.parent[1]
            lvl.base = (last[fi[0]] + vf_prev[0] * tau, last[fi[1]] + vf_prev[1] * tau)
        f = lvl.idx[[lvl.at(p) for p in range(lo, hi)]]
        if b == 1:  # one child: flat arrays, the common case
            h0, h1 = half0[f[0] // n], half1[f[0] % n]
        else:
            h0, h1 = half0[M1[f]][:, None], half1[M2[f]][:, None]
        # the free robot: constant acceleration k a_lim over the segment
        sf0, sf1 = lvl.base[0] + h0 * tau2, lvl.base[1] + h1 * tau2
        X, Y = kin_f.fk(sf0, sf1)
        rows = slice(i * n_sub + 1, (i + 1) * n_sub + 1)
        sd0, sd1, ok = kin_d.ik(X - screl0[rows], Y - screl1[rows])
        hold = 1 if i == n_seg - 1 else 0  # after the last sample the stream holds still
        ext = np.empty(sf0.shape[:-1] + (n_sub + 2 + hold, 4))
        ext[..., 0, :], ext[..., 1, :] = before, last
        ext[..., 2 : n_sub + 2, fi[0]], ext[..., 2 : n_sub + 2, fi[1]] = sf0, sf1
        ext[..., 2 : n_sub + 2, di[0]], ext[..., 2 : n_sub + 2, di[1]] = sd0, sd1
        if hold:
            ext[..., -1, :] = ext[..., -2, :]
        step = ext[..., 1:, :] - ext[..., :-1, :]
        acc_ok = np.abs(step[..., 1:, :] - step[..., :-1, :]) / ts2 <= stream_acc_lim[hold]
        vel_ok = None if vlim is None else np.abs(step[..., 1:, :]) / ts <= stream_vel_lim[hold]
        # look-ahead: the derived robot's stream must still be able to come to rest by the end
        if b == 1:
            stop_ok = abs(float(step[n_sub, di[0]])) <= stop_d[i][0] and abs(float(step[n_sub, di[1]])) <= stop_d[i][1]
            good = [stop_ok and _all(ok) and _all(acc_ok) and (vel_ok is None or _all(vel_ok))]
        else:
            stop_ok = (np.abs(step[:, n_sub, di[0]]) <= stop_d[i][0]) & (np.abs(step[:, n_sub, di[1]]) <= stop_d[i][1])
            g = ok.all(axis=1) & acc_ok.reshape(b, -1).all(axis=1) & stop_ok
            if vel_ok is not None:
                g &= vel_ok.reshape(b, -1).all(axis=1)
            good = g.tolist()
        for j, ok_j in enumerate(good):
            if ok_j:
                lvl.windows[lo + j] = ext if b == 1 else ext[j]
        lvl.good.extend(good)
        if HOT_SAMPLES and not all(good):  # remember where the derived robot's limit broke
            broke = ~acc_ok[..., list(di)].all(axis=-1)  # (N [+ 1],) or (b, N [+ 1]) by centre
            if b > 1:
                broke = broke.sum(axis=0)
            c = int(broke.argmax())
            if broke[c] and c not in hot[i]:
                hot[i] = ([c] + hot[i])[:HOT_SAMPLES]

    def settle(lvl: _Level) -> None:
        """Move lvl.ptr on to the next child in rank order whose stream is good (or to lvl.count)."""
        while lvl.ptr < lvl.count:
            if lvl.ptr == len(lvl.good):  # one child first, then more at a time while they fail
                stream_check(lvl, lvl.ptr, min(lvl.count, lvl.ptr + lvl.batch))
            if lvl.good[lvl.ptr]:
                break
            lvl.batch = min(4 * lvl.batch, 64)
            lvl.ptr += 1
        if lvl.ptr < lvl.count and not lvl.seen:  # statistics: the best feasible child of each expansion
            lvl.seen = True
            depth, h = lvl.i + 1, float(lvl.h[lvl.at(lvl.ptr)])
            if depth > stats["deepest_segment"]:
                stats["deepest_segment"], stats["best_h_at_deepest"] = depth, h
            elif depth == stats["deepest_segment"]:
                stats["best_h_at_deepest"] = min(stats["best_h_at_deepest"], h)

    def child(lvl: _Level, p: int) -> tuple[int, tuple]:
        """The child of rank p: its flat grid index, and its state as a parent."""
        f = int(lvl.idx[lvl.at(p)])
        a, b = divmod(f, n)
        ext = lvl.windows[p]
        state = (
            (lvl.qf[0][a], lvl.qf[1][b]),
            (lvl.vf[0][a], lvl.vf[1][b]),
            (lvl.pf[0][f], lvl.pf[1][f]),
            (lvl.pd[0][f], lvl.pd[1][f]),
            (lvl.qd[0][f], lvl.qd[1][f]),
            lvl.parent[4],
            (ext[n_sub], ext[n_sub + 1]),
        )
        return f, state

    p_a0 = rob_a.fk(q0[0:2])
    p_b0 = rob_b.fk(q0[2:4])
    pf0, pd0 = (p_a0, p_b0) if sigma > 0 else (p_b0, p_a0)
    qf0, qd0 = (q0[fi[0]], q0[fi[1]]), (q0[di[0]], q0[di[1]])
    root = (qf0, (0.0, 0.0), tuple(pf0), tuple(pd0), qd0, qd0, (q0, q0))
    levels = [expand(0, root)]
    report_every = max(1, opts.budget // 200)
    while True:
        lvl = levels[-1]
        settle(lvl)
        if lvl.ptr >= lvl.count:  # dead end: delete the node, fold back one level
            levels.pop()
            stats["fold_backs"] += 1
            if not levels:
                _raise_infeasible(stats, n_seg, T, fail_reach, opts)
            levels[-1].ptr += 1
            continue
        if len(levels) == n_seg:
            break
        if stats["nodes_expanded"] >= opts.budget:
            wall = time.perf_counter() - t_start
            raise InfeasibleError(
                f"the search budget of {opts.budget} node expansions ran out at segment "
                f"{len(levels)} of {n_seg} (deepest reached {stats['deepest_segment']}, best H there "
                f"{_h_text(stats)}, {stats['fold_backs']} fold-backs) after {wall:.1f} s, "
                f"{stats['nodes_expanded'] / max(wall, 1e-9):,.0f} expansions/s; "
                "raise --budget, change --grid, lower --speed/--accel, or plan with --profile adaptive (slows "
                "down where the contour is tight) or --method balanced"
            )
        levels.append(expand(len(levels), child(lvl, lvl.ptr)[1]))
        if opts.progress and stats["nodes_expanded"] % report_every == 0:
            opts.progress(len(levels), n_seg, int(stats["nodes_expanded"]))
        yield int(stats["nodes_expanded"])

    # the path: the chosen child at every level
    qs = np.empty((n_seg * n_sub + 1, 4))
    qs[0] = q0
    knot_qs = np.empty((n_seg + 1, 4))
    knot_qs[0] = q0
    ks_path, hs_path = np.empty((n_seg, 2)), np.empty(n_seg)
    for i, lvl in enumerate(levels):
        f, state = child(lvl, lvl.ptr)
        qs[i * n_sub + 1 : (i + 1) * n_sub + 1] = lvl.windows[lvl.ptr][2 : n_sub + 2]
        knot_qs[i + 1, fs], knot_qs[i + 1, ds] = state[0], state[4]
        ks_path[i] = kv[f // n], kv[f % n]
        hs_path[i] = lvl.h[lvl.at(lvl.ptr)]
    stats.update(
        wall_s=time.perf_counter() - t_start,
        segments=n_seg,
        grid=1 if opts.mono else opts.grid,
        budget=opts.budget,
    )
    if opts.progress:
        opts.progress(n_seg, n_seg, int(stats["nodes_expanded"]))
    return Plan(
        cell=cell,
        contour=contour,
        profile=profile,
        method="paper",
        mono=opts.mono,
        ts=np.arange(len(qs)) * ts,
        qs=qs,
        knot_ts=np.arange(n_seg + 1) * T,
        knot_qs=knot_qs,
        ks=ks_path,
        hs=hs_path,
        stats=stats,
    )


def _check_mono_reach(cell: Cell, rob_a: Robot, rob_b: Robot, q0: np.ndarray, crel: np.ndarray) -> None:
    """Mono: robot A alone must reach B's still tool plus every contour point."""
    pa = rob_b.fk(q0[2:4]) + crel
    _, ok = rob_a.ik(pa)
    if not np.all(ok):
        k = int(np.argmin(ok))
        r = float(np.hypot(*pa[k]))
        raise UnreachableError(
            f"mono plan: robot A cannot reach the contour point at t = {k * cell.ts_s:.3f} s: global "
            f"({pa[k][0]:.6g}, {pa[k][1]:.6g}) m is {r:.6g} m from its base, it reaches "
            f"{cell.a.inner_reach_m:.6g} .. {cell.a.reach_m:.6g} m; move the start (meeting_point_m) or shrink the contour"
        )


def _raise_infeasible(stats: dict, n_seg: int, T: float, fail_reach: dict, opts: PlannerOptions) -> None:
    seg = stats["deepest_segment"]
    msg = (
        f"no plan within the joint limits: the search reached segment {seg} of {n_seg} "
        f"(t = {seg * T:.2f} s) with best H {stats['best_h_at_deepest']:.4g} rad/s there, after "
        f"{stats['nodes_expanded']} node expansions and {stats['fold_backs']} fold-backs"
    )
    if fail_reach["count"]:
        msg += f"; {fail_reach['count']} expansions had every child out of the derived robot's reach"
    hint = "lower --speed/--accel or raise the joint acceleration limits"
    if not opts.mono:
        hint = "try a finer --grid, " + hint
    raise InfeasibleError(f"{msg}; {hint}")


def _h_text(stats: dict) -> str:
    h = stats["best_h_at_deepest"]
    return "none (no feasible child)" if not math.isfinite(h) else f"{h:.4g} rad/s"
