"""The search behind the exact distance of a point to a chain of primitives (`Contour.distance`, `Curve.distance`).

The primitives (lines, arc parts, curve parts, in contour order) each have a
bounding box and two anchor points on the contour; consecutive ones are
grouped into blocks of about sqrt(P). For each point: the lower bound of its
distance to every block's box; in the nearest box, the primitive of the
nearest anchor and its two neighbours give an upper bound (exact distances
to points of the contour); then only the primitives whose own box lies
within that bound, in blocks whose box does, are measured exactly. The exact
distance to one primitive is the caller's (`exact`): this module knows boxes
only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

# exact(q, qi, prim, d): d[qi] = min(d[qi], the exact distance of points q[qi] to primitives prim)
Exact = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]

_POINT_CHUNK = 2048  # points per step (keeps the (points, blocks) and (points, candidates) arrays small)


def box_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Distance of points p (..., 2) to the boxes [lo, hi] (..., 2), broadcast; 0 inside."""
    dx = np.maximum(np.maximum(lo[..., 0] - p[..., 0], p[..., 0] - hi[..., 0]), 0.0)
    dy = np.maximum(np.maximum(lo[..., 1] - p[..., 1], p[..., 1] - hi[..., 1]), 0.0)
    return np.hypot(dx, dy)


@dataclass(frozen=True)
class BoxIndex:
    """The primitives' boxes (padded), and their blocks' boxes and anchors."""

    lo: np.ndarray  # (P, 2)
    hi: np.ndarray  # (P, 2)
    block: int  # primitives per block
    blo: np.ndarray  # (B, 2) each block's box
    bhi: np.ndarray  # (B, 2)
    banc: np.ndarray  # (B, 2 block, 2) each block's anchors, two per primitive

    @classmethod
    def build(cls, lo: np.ndarray, hi: np.ndarray, anchors: np.ndarray) -> BoxIndex:
        """From the primitives' boxes lo, hi (P, 2) and anchors (P, 2, 2), in contour order."""
        pad = 1e-13 * max(1.0, float(np.max(np.abs(np.concatenate([lo, hi])))))
        P = len(lo)
        block = max(8, math.ceil(math.sqrt(P)))
        nb = math.ceil(P / block)
        plo = lo - pad
        phi = hi + pad
        blo = np.full((nb, 2), np.inf)
        bhi = np.full((nb, 2), -np.inf)
        bid = np.arange(P) // block
        np.minimum.at(blo, bid, plo)
        np.maximum.at(bhi, bid, phi)
        banc = np.full((nb, 2 * block, 2), np.nan)
        slot = np.arange(P) % block
        banc[bid, 2 * slot] = anchors[:, 0]
        banc[bid, 2 * slot + 1] = anchors[:, 1]
        # the last block's unused anchors repeat its first one (anchors must be on the contour)
        empty = np.isnan(banc[..., 0])
        banc[empty] = np.broadcast_to(banc[:, :1], banc.shape)[empty]
        return cls(plo, phi, block, blo, bhi, banc)

    def distance(self, pts: np.ndarray, exact: Exact) -> np.ndarray:
        """(N,) distance of points (N, 2) to the primitives; NaN for points that are not finite."""
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must be (N, 2), got shape {pts.shape}")
        out = np.full(len(pts), np.nan)
        ok = np.flatnonzero(np.all(np.isfinite(pts), axis=1))
        for lo in range(0, len(ok), _POINT_CHUNK):
            sel = ok[lo : lo + _POINT_CHUNK]
            out[sel] = self._chunk(pts[sel], exact)
        return out

    def _chunk(self, q: np.ndarray, exact: Exact) -> np.ndarray:
        n = len(q)
        block, P = self.block, len(self.lo)
        # 1. lower bounds to every block's box; in the nearest box, the nearest anchor's primitive
        #    and its neighbours give an upper bound (exact distances to points of the contour)
        lb_block = box_distance(q[:, None, :], self.blo[None], self.bhi[None])  # (n, B)
        best = np.argmin(lb_block, axis=1)
        near = np.argmin(np.sum((self.banc[best] - q[:, None, :]) ** 2, axis=2), axis=1)
        first = best * block + near // 2
        qi = np.repeat(np.arange(n), 3)
        prim = np.clip(np.repeat(first, 3) + np.tile([-1, 0, 1], n), 0, P - 1)
        d = np.full(n, np.inf)
        exact(q, qi, prim, d)
        slack = d * (1 + 1e-12) + 1e-15
        # 2. candidate blocks, then candidate primitives within them: exact distances
        qi, bi = np.nonzero(lb_block <= slack[:, None])
        prim = (bi[:, None] * block + np.arange(block)[None, :]).ravel()
        qi = np.repeat(qi, block)
        keep = prim < P
        qi, prim = qi[keep], prim[keep]
        keep = box_distance(q[qi], self.lo[prim], self.hi[prim]) <= slack[qi]
        exact(q, qi[keep], prim[keep], d)
        return d
