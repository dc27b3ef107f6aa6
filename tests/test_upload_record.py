"""upload/record.py: the achieved metrics, fed in chunks, equal metrics.motion_metrics."""

from __future__ import annotations

import numpy as np
import pytest

from cocontour.upload.record import AchievedMetrics, feedback_accel_stride


def test_achieved_metrics_in_chunks_equal_motion_metrics(cell, s_curve):
    from cocontour.core.metrics import motion_metrics

    rng = np.random.default_rng(3)
    n = 2345
    t = np.arange(n)[:, None] * cell.ts_s
    qs = np.array(cell.start_q_rad) + 1e-2 * np.sin(t * np.array([1.0, 2.0, 0.5, 1.5]))
    qs[rng.choice(n, 60, replace=False)] = np.nan             # lost cycles
    qs[rng.choice(n, 30, replace=False), 2:] = np.nan         # one node's feedback lost
    for stride in (1, feedback_accel_stride(cell.ts_s)):
        want = motion_metrics(cell, s_curve, qs, at_rest=False, accel_stride=stride)
        for chunk in (1, 7, 50, 1024, n):
            acc = AchievedMetrics(cell, s_curve, stride)
            for i in range(0, n, chunk):
                acc.update(qs[i:i + chunk])
            got = acc.result()
            assert got.keys() == want.keys()
            for key, v in want.items():
                if isinstance(v, dict):
                    assert got[key] == pytest.approx(v, rel=1e-12, abs=1e-18), (stride, chunk, key)
                else:
                    assert got[key] == pytest.approx(v, rel=1e-9), (stride, chunk, key)
    assert AchievedMetrics(cell, None).result() is None
