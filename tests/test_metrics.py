"""core/metrics.py: SegmentH, H of eq. (9) over a motion that comes in blocks."""

from __future__ import annotations

import numpy as np
import pytest

from cocontour.core.metrics import SegmentH, h_per_segment


@pytest.mark.parametrize("block", [1, 7, 49, 50, 51, 1000, 5000])
def test_segment_h_in_blocks_is_h_per_segment_of_the_whole(block):
    rng = np.random.default_rng(block)
    qs = np.cumsum(rng.normal(0, 1e-4, (3_001, 4)), axis=0)
    qs[[120, 121, 1_700]] = np.nan     # lost cycles; 1,700 is a knot: the two segments there drop out
    whole = h_per_segment(qs, 1e-3, 50)
    whole = whole[np.isfinite(whole)]
    h = SegmentH(50, 1e-3)
    for i in range(0, len(qs), block):
        h.add(qs[i : i + block])
    assert h.rows == len(qs) and h.count == whole.size == 60 - 2
    assert h.max == whole.max()
    assert h.mean == pytest.approx(whole.mean(), rel=1e-14)
