"""core/acceptance.py: the verdict on a recorded run (servo band, joint limits, contour error).

Oracles: a plain loop of the zero-order-hold recurrence for the chunked
reference; runs built from the reference with one known fault added.
"""

from __future__ import annotations

import numpy as np
import pytest

from cocontour.core.acceptance import Acceptance, ServoReference, motion_verdict
from cocontour.core.metrics import JOINTS
from cocontour.core.servo import simulate, zoh

KP, KV, TS = 25.0, 150.0, 1e-3
Q = 5e-7


def plan(n: int = 700) -> np.ndarray:
    k = np.arange(n)[:, None]
    return 0.3 + 2e-5 * np.sin(k / 40.0 * np.array([1, 2, 3, 4]))


def loop_reference(us: np.ndarray) -> np.ndarray:
    phi, gamma = zoh(KP, KV, TS)
    x = np.stack([us[0], np.zeros(us.shape[1])])
    ys = []
    for u in us:
        ys.append(x[0].copy())
        x = phi @ x + gamma[:, None] * u[None, :]
    return np.array(ys)


@pytest.mark.parametrize("chunk", [1, 7, 1024])
def test_the_reference_in_chunks_is_the_recurrence_step_by_step(chunk):
    us = plan()
    ref = ServoReference(KP, KV, TS)
    got = np.vstack([ref.outputs(us[i:i + chunk]) for i in range(0, len(us), chunk)])
    np.testing.assert_allclose(got, loop_reference(us), rtol=0, atol=1e-15)
    np.testing.assert_allclose(got, simulate(us, KP, KV, TS), rtol=0, atol=1e-15)


def judge(achieved: np.ndarray, us: np.ndarray, band: float | None = Q, chunk: int = 100, **kw):
    """The verdict on a run of the plan us, sent rounded to the quantum; band None: the joint
    limits and the contour error alone (motion_verdict, as simulate judges)."""
    peaks = np.max(np.abs(np.diff(achieved, 2, axis=0)), axis=0) / TS**2
    metrics = {"peak_acc_rad_s2": dict(zip(JOINTS, peaks)), "accel_stride": 1, "contour_error_max_m": 1e-6}
    contour_max = kw.pop("contour_max", 1e-4)
    if band is None:
        return motion_verdict(metrics, np.full(4, 0.63), contour_max, TS, **kw)
    acc = Acceptance(np.rint(us / Q) * Q, KP, KV, TS, band)
    for i in range(0, len(achieved), chunk):
        acc.update(i, achieved[i:i + chunk])
    return acc.verdict(metrics, np.full(4, 0.63), contour_max, **kw)


def test_the_firmware_like_run_is_accepted_and_one_quantum_off_at_one_cycle_is_not():
    us = plan()
    run = np.rint(simulate(np.rint(us / Q) * Q, KP, KV, TS) / Q) * Q        # what the nodes report
    v = judge(run, us)
    assert v["accepted"], v
    assert v["checks"]["servo_band"]["cycles_judged"] == len(us)
    assert v["checks"]["servo_band"]["deviation_max_rad"] <= Q / 2 + 1e-12
    bad = run.copy()
    bad[333, 2] += 2 * Q
    v = judge(bad, us)
    assert not v["accepted"]
    assert v["checks"]["servo_band"]["worst_cycle"] == 333
    assert "alpha_B" in v["reasons"][0] and "cycle 333" in v["reasons"][0]


def test_an_ideal_servo_run_and_other_gains_leave_the_band():
    us = plan()
    assert not judge(us.copy(), us)["accepted"]                               # y = u: no lag
    other = simulate(us, KP * 1.2, KV, TS)
    v = judge(other, us)
    assert not v["accepted"] and "band" in v["reasons"][0]


def test_lost_cycles_are_not_judged_but_a_run_with_none_recorded_is_refused():
    us = plan()
    run = simulate(np.rint(us / Q) * Q, KP, KV, TS)                          # the setpoints as sent
    run[100:150] = np.nan
    v = judge(run, us, band=1e-9)
    assert v["checks"]["servo_band"]["cycles_judged"] == len(us) - 50
    assert v["checks"]["servo_band"]["deviation_max_rad"] < 1e-12
    acc = Acceptance(us, KP, KV, TS, Q)
    acc.update(0, np.full((10, 4), np.nan))
    assert any("no cycle" in r for r in acc.verdict(None, np.full(4, 0.63), 1e-4, has_contour=False)["reasons"])


def test_limits_contour_and_completeness_each_give_their_reason():
    us = plan()
    run = simulate(us, KP, KV, TS)
    assert judge(run, us, band=None)["accepted"]
    fast = plan() * 1.0
    fast[:, 1] += 1e-3 * np.sin(np.arange(len(us)) / 5.0)                   # 1e-3 * 200^2 = 40 rad/s^2
    v = judge(fast, fast, band=None)
    assert not v["accepted"] and len(v["reasons"]) == 1 and v["reasons"][0].startswith("beta_A accelerated")
    v = judge(run, us, band=None, contour_max=1e-7)
    assert not v["accepted"] and "contour error reached 1 um" in v["reasons"][0]
    v = judge(run, us, incomplete="node_lost")                              # within the band
    assert not v["accepted"] and v["reasons"] == ["the run is incomplete (node_lost)"]
    # the feedback's rounding: a quantum's noise on the second difference is not over the limit
    noisy = run + Q * (np.arange(len(us)) % 2)[:, None]                       # 2 q / Ts^2 = 1 rad/s^2
    assert not judge(noisy, us, band=None)["accepted"]
    assert judge(noisy, us, band=None, quantum_rad=Q)["accepted"]


def test_chunks_must_be_consecutive():
    acc = Acceptance(plan(), KP, KV, TS, Q)
    acc.update(0, np.zeros((5, 4)))
    with pytest.raises(ValueError, match="consecutive"):
        acc.update(7, np.zeros((5, 4)))
