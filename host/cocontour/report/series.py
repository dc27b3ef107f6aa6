"""Series of a report taken in blocks, in bounded memory: differences (`Diffs`) and what a figure
draws of a long series (`Envelope`).

    d = Diffs(width, fn, pad)      d.feed(rows) -> (j0, out) | None; d.finish() -> (j0, out) | None
    e = Envelope(columns)          e.add(k0, values [, payload]); e.points(col) -> (idx, vals [, payload])
    b = ByPosition(length, P)      b.add(x, y, payload); b.curves() -> the min and the max of y per stretch of x

`Diffs` gives fn over the rows of a stream fed in blocks, as if fn saw the whole stream at once:
fn(e) must give one row per window of `width` consecutive rows of e (a difference: np.diff,
the strided second difference of metrics.accelerations), and the last width - 1 rows are
carried over, so that every window is taken once and the values are those of the whole-array
call, bit for bit. pad > 0 repeats the first row pad times before the stream and the last one
after it (a commanded stream at rest before and after, metrics._extend). j0 is the index of
out's first row in the output of the whole stream.

`Envelope` keeps a series y[k, c] (k = 0, 1, ... given in blocks of any size) as at most
2 * max_bins bins of w consecutive samples, w = 1, 2, 4, ... doubled (neighbouring bins merged)
whenever there would be more: each bin keeps, per column, its smallest and its largest finite
value with their sample index (and a payload row: values that go with that sample). Drawn in
sample order, those two points per bin trace the series' min/max envelope, so a peak or a spike
of a long run shows as it would with every sample. While w is 1 every sample is kept: a series
of up to 2 * max_bins samples is drawn exactly as before; a longer one is drawn (`drawn`) as
DRAW_BINS..2 * DRAW_BINS bins, a few per pixel column of a panel. Non-finite values are left out; a bin
with no finite value is drawn as one NaN (a gap). Memory: O(max_bins) per column, whatever the
length of the run.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

MAX_BINS = 4096   # a series of up to 2 * MAX_BINS samples is kept (and drawn) sample for sample
DRAW_BINS = 1024  # a longer one is drawn as 1,024..2,048 bins of its min and max


class Diffs:
    """fn over the windows of `width` rows of a stream given in blocks (module docstring)."""

    def __init__(self, width: int, fn: Callable[[np.ndarray], np.ndarray], pad: int = 0) -> None:
        self.width, self.fn, self.pad = int(width), fn, int(pad)
        self._tail: np.ndarray | None = None
        self._last: np.ndarray | None = None
        self._j = 0  # output rows given so far

    def feed(self, rows: np.ndarray) -> tuple[int, np.ndarray] | None:
        if len(rows) == 0:
            return None
        if self._tail is None:
            self._tail = np.repeat(rows[:1], self.pad, axis=0)
        self._last = rows[-1:]
        return self._take(np.vstack([self._tail, rows]))

    def finish(self) -> tuple[int, np.ndarray] | None:
        """The windows that take the padding after the last row (None without padding)."""
        if self.pad == 0 or self._last is None or self._tail is None:
            return None
        return self._take(np.vstack([self._tail, np.repeat(self._last, self.pad, axis=0)]))

    def _take(self, ext: np.ndarray) -> tuple[int, np.ndarray] | None:
        keep = self.width - 1
        self._tail = ext[max(0, len(ext) - keep):] if keep else ext[:0]
        if len(ext) < self.width:
            return None
        out = self.fn(ext)
        j0 = self._j
        self._j += len(out)
        return j0, out


def _reduce(v: np.ndarray, idx: np.ndarray, p: np.ndarray | None):
    """Per bin and column of v (bins, L, C): min and max over the finite values, their sample index
    (idx (bins, L)) and payload rows (p (bins, L, P)); +inf / -inf and index -1 where none is finite."""
    fin = np.isfinite(v)
    lo = np.where(fin, v, np.inf)
    hi = np.where(fin, v, -np.inf)
    ilo, ihi = np.argmin(lo, axis=1), np.argmax(hi, axis=1)  # (bins, C)
    vlo = np.take_along_axis(lo, ilo[:, None, :], axis=1)[:, 0, :]
    vhi = np.take_along_axis(hi, ihi[:, None, :], axis=1)[:, 0, :]
    klo = np.where(np.isfinite(vlo), np.take_along_axis(idx, ilo, axis=1), -1)
    khi = np.where(np.isfinite(vhi), np.take_along_axis(idx, ihi, axis=1), -1)
    plo = phi = None
    if p is not None:
        plo = np.take_along_axis(p, ilo[:, :, None], axis=1)  # (bins, C, P)
        phi = np.take_along_axis(p, ihi[:, :, None], axis=1)
    return vlo, klo, vhi, khi, plo, phi


class Envelope:
    """The min/max envelope of a series in at most 2 * max_bins bins (module docstring)."""

    def __init__(self, columns: int, payload: int = 0, max_bins: int = MAX_BINS) -> None:
        self.columns, self.payload, self.max_bins = int(columns), int(payload), int(max_bins)
        self.w = 1          # samples per bin
        self.n = 0          # samples seen
        c, p = self.columns, self.payload
        self._lo, self._hi = np.empty((0, c)), np.empty((0, c))
        self._klo, self._khi = np.empty((0, c), dtype=np.int64), np.empty((0, c), dtype=np.int64)
        self._plo, self._phi = np.empty((0, c, p)), np.empty((0, c, p))

    def add(self, k0: int, values: np.ndarray, payload: np.ndarray | None = None) -> None:
        """Samples k0 .. k0 + n - 1 (values (n, C), or (n,) for one column; payload (n, P)), in order."""
        v = np.asarray(values, dtype=float).reshape(len(values), self.columns)
        n = len(v)
        if n == 0:
            return
        if k0 != self.n:
            raise ValueError(f"samples must come in order: got {k0}, expected {self.n}")
        p = None if self.payload == 0 else np.asarray(payload, dtype=float).reshape(n, self.payload)
        w = self.w
        head = min(n, (-k0) % w)             # rows that complete the last bin
        body = head + (n - head) // w * w    # then whole bins, then a partial one
        parts = [(0, head), (head, body), (body, n)]
        for a, b in parts:
            if b > a:
                L = w if (a, b) == (head, body) else b - a
                nb = (b - a) // L
                idx = np.arange(k0 + a, k0 + b, dtype=np.int64).reshape(nb, L)
                pp = None if p is None else p[a:b].reshape(nb, L, self.payload)
                self._append((k0 + a) // w, _reduce(v[a:b].reshape(nb, L, self.columns), idx, pp))
        self.n += n
        while len(self._lo) > 2 * self.max_bins:
            self._coarsen()

    def _append(self, first_bin: int, r) -> None:
        vlo, klo, vhi, khi, plo, phi = r
        if plo is None:
            plo = phi = np.empty((len(vlo), self.columns, 0))
        if first_bin == len(self._lo) - 1:   # continues the last bin: merge with it
            m = _merge((self._lo[-1:], self._klo[-1:], self._hi[-1:], self._khi[-1:], self._plo[-1:], self._phi[-1:]),
                       (vlo[:1], klo[:1], vhi[:1], khi[:1], plo[:1], phi[:1]))
            self._set(tuple(np.concatenate([a[:-1], b, c[1:]]) for a, b, c in
                            zip(self._all(), m, (vlo, klo, vhi, khi, plo, phi))))
        else:
            self._set(tuple(np.concatenate([a, b]) for a, b in zip(self._all(), (vlo, klo, vhi, khi, plo, phi))))

    def _all(self):
        return self._lo, self._klo, self._hi, self._khi, self._plo, self._phi

    def _set(self, t) -> None:
        self._lo, self._klo, self._hi, self._khi, self._plo, self._phi = t

    def _coarsen(self) -> None:
        """w -> 2 w: bins 2i and 2i + 1 become bin i."""
        arrs = self._all()
        even = tuple(a[0::2] for a in arrs)
        odd = tuple(a[1::2] for a in arrs)
        k = len(odd[0])
        merged = _merge(tuple(a[:k] for a in even), odd)
        self._set(tuple(np.concatenate([m, e[k:]]) for m, e in zip(merged, even)))
        self.w *= 2

    @property
    def decimated(self) -> bool:
        return self.w > 1

    @property
    def bins(self) -> int:
        return len(self._lo)

    def drawn(self) -> Envelope:
        """What a figure draws: this envelope itself while every sample is kept (w = 1), else a copy
        coarsened to at most 2 * DRAW_BINS bins (a few per pixel column of a panel: more would only
        cost rasterising, the envelope of a bin being drawn as one vertical stroke)."""
        if self.w == 1 or self.bins <= 2 * DRAW_BINS:
            return self
        out = Envelope(self.columns, self.payload, DRAW_BINS)
        out.w, out.n = self.w, self.n
        out._set(self._all())
        while out.bins > 2 * DRAW_BINS:
            out._coarsen()
        return out

    def maxima(self, col: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(centre, max) of each drawn bin of column col: centre in samples, max NaN where none is finite."""
        e = self.drawn()
        hi = e._hi[:, col]
        centre = np.arange(len(hi)) * e.w + (e.w - 1) / 2
        return centre, np.where(np.isfinite(hi), hi, np.nan)

    def points(self, col: int = 0):
        """(idx, vals, payload) of column col in sample order, as drawn (`drawn`): a bin's min and max
        (one point when they are the same sample; one NaN at the bin's first sample when it has no
        finite value)."""
        e = self.drawn()
        lo, hi = e._lo[:, col], e._hi[:, col]
        klo, khi = e._klo[:, col], e._khi[:, col]
        plo, phi = e._plo[:, col, :], e._phi[:, col, :]
        nb = len(lo)
        empty = klo < 0
        first_lo = klo <= khi
        k1 = np.where(first_lo, klo, khi)
        k2 = np.where(first_lo, khi, klo)
        v1, v2 = np.where(first_lo, lo, hi), np.where(first_lo, hi, lo)
        p1 = np.where(first_lo[:, None], plo, phi)
        p2 = np.where(first_lo[:, None], phi, plo)
        k1 = np.where(empty, np.arange(nb, dtype=np.int64) * e.w, k1)
        v1 = np.where(empty, np.nan, v1)
        p1 = np.where(empty[:, None], np.nan, p1)
        two = ~empty & (k2 != k1)
        idx = np.stack([k1, k2], axis=1)
        vals = np.stack([v1, v2], axis=1)
        pay = np.stack([p1, p2], axis=1)
        keep = np.stack([np.ones(nb, dtype=bool), two], axis=1)
        return idx[keep], vals[keep], pay[keep]


def _merge(a, b):
    """Two bins per row merged: the smaller min (a's on a tie: it comes first) and the larger max."""
    alo, aklo, ahi, akhi, aplo, aphi = a
    blo, bklo, bhi, bkhi, bplo, bphi = b
    take_lo = blo < alo
    take_hi = bhi > ahi
    return (np.where(take_lo, blo, alo), np.where(take_lo, bklo, aklo),
            np.where(take_hi, bhi, ahi), np.where(take_hi, bkhi, akhi),
            np.where(take_lo[:, :, None], bplo, aplo), np.where(take_hi[:, :, None], bphi, aphi))


class ByPosition:
    """The smallest and largest y in each of `bins` equal bins of a coordinate x in [0, length]
    (x: arc length along the contour), each with a payload row: what Fig. 8 draws of a long run,
    whose passes over the same stretch of contour a min/max over time would join across it.
    Memory: O(bins), whatever the length of the run.
    """

    def __init__(self, length: float, payload: int, bins: int = 2048) -> None:
        self.length, self.bins = float(length), int(bins)
        self.lo, self.hi = np.full(self.bins, np.inf), np.full(self.bins, -np.inf)
        self.plo, self.phi = np.full((self.bins, payload), np.nan), np.full((self.bins, payload), np.nan)

    def add(self, x: np.ndarray, y: np.ndarray, payload: np.ndarray) -> None:
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.any():
            return
        x, y, payload = x[ok], y[ok], payload[ok]
        b = np.clip((x / max(self.length, 1e-300) * self.bins).astype(np.int64), 0, self.bins - 1)
        order = np.lexsort((y, b))                      # by bin, then y
        bs = b[order]
        first = np.flatnonzero(np.r_[True, bs[1:] != bs[:-1]])
        last = np.r_[first[1:] - 1, len(bs) - 1]
        ub, ilo, ihi = bs[first], order[first], order[last]
        lower = y[ilo] < self.lo[ub]
        self.lo[ub[lower]], self.plo[ub[lower]] = y[ilo][lower], payload[ilo][lower]
        higher = y[ihi] > self.hi[ub]
        self.hi[ub[higher]], self.phi[ub[higher]] = y[ihi][higher], payload[ihi][higher]

    def curves(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """((y, payload) of each bin's smallest y, the same of its largest), in x order; NaN where a
        bin was never reached."""
        lo = np.where(np.isfinite(self.lo), self.lo, np.nan)
        hi = np.where(np.isfinite(self.hi), self.hi, np.nan)
        return (lo, self.plo), (hi, self.phi)
