"""The reference servo model of eq. (8) against the closed-form continuous
response (a zero-order hold is exact for a step) and against the firmware's
own implementation of the same difference equation."""

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cocontour.core import servo

ROOT = Path(__file__).resolve().parents[1]


def step_closed_form(kp, kv, t):
    """Unit step response of Kp Kv / (s^2 + Kv s + Kp Kv) from rest."""
    w2 = kp * kv
    zeta_w = kv / 2
    disc = zeta_w**2 - w2
    if disc > 1e-9 * w2:  # distinct real poles
        p1, p2 = -zeta_w + math.sqrt(disc), -zeta_w - math.sqrt(disc)
        return 1 - (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p2 - p1)
    if disc < -1e-9 * w2:  # complex poles
        wd = math.sqrt(-disc)
        return 1 - np.exp(-zeta_w * t) * (np.cos(wd * t) + zeta_w / wd * np.sin(wd * t))
    return 1 - np.exp(-zeta_w * t) * (1 + zeta_w * t)  # repeated pole


@pytest.mark.parametrize(
    "kp, kv",
    [(25.0, 150.0), (37.5, 150.0), (100.0, 50.0)],  # overdamped (the paper), critical, underdamped
    ids=["overdamped", "critical", "underdamped"],
)
def test_step_response_matches_closed_form(kp, kv):
    ts = 1e-3
    n = 500
    us = np.r_[0.0, np.ones(n)]  # at rest at 0, then a unit step applied from sample 1
    ys = servo.simulate(us, kp, kv, ts)
    t = np.arange(n) * ts  # y[k+1] is the response k Ts after the step began
    np.testing.assert_allclose(ys[1:], step_closed_form(kp, kv, t), atol=1e-12)


def test_starts_at_rest_at_first_setpoint_and_unity_dc_gain():
    ys = servo.simulate(np.full(3000, 0.7), 25.0, 150.0, 1e-3)
    np.testing.assert_allclose(ys, 0.7, atol=1e-14)


def test_ramp_lag_is_one_over_kp_plus_half_a_sample():
    # the loop follows a ramp with a steady lag of v / Kp (lim (1 - G(s)) / s = 1 / Kp);
    # the zero-order hold adds its own Ts / 2
    ts, v = 1e-3, 0.1
    us = v * np.arange(4000) * ts
    ys = servo.simulate(us, 25.0, 150.0, ts)
    assert us[-1] - ys[-1] == pytest.approx(v / 25.0 + v * ts / 2, rel=1e-6)


def test_firmware_servo_matches_reference_to_1e_9():
    exe = ROOT / "build" / "servo-replay"
    assert exe.exists(), "build/servo-replay is missing: run `make firmware` (make test does)"
    rng = np.random.default_rng(7)
    us = np.cumsum(rng.normal(0, 1e-3, 5000)) + 0.4
    for kp, kv in [(25.0, 150.0), (100.0, 50.0)]:
        out = subprocess.run(
            [str(exe), "--kp", str(kp), "--kv", str(kv), "--ts-us", "1000"],
            input="\n".join(repr(float(u)) for u in us) + "\n",
            capture_output=True, text=True, check=True,
        )
        ys_c = np.array([float(x) for x in out.stdout.split()])
        ys_py = servo.simulate(us, kp, kv, 1e-3)
        assert len(ys_c) == len(us)
        assert np.max(np.abs(ys_c - ys_py)) < 1e-9


def test_blocked_recurrence_equals_the_plain_loop():
    # the servo of eq. (8) stepped one sample at a time, as the firmware does, against
    # servo.simulate's blocked evaluation, at lengths around the block size and beyond
    from cocontour.core.servo import BLOCK, simulate, zoh

    phi, gamma = zoh(25.0, 150.0, 1e-3)
    rng = np.random.default_rng(3)
    for n in (1, 2, BLOCK - 1, BLOCK, BLOCK + 1, 5 * BLOCK + 7, 20000):
        us = 0.8 + np.cumsum(rng.normal(scale=1e-3, size=(n, 3)), axis=0)
        pos, vel = us[0].copy(), np.zeros(3)
        ys = np.empty_like(us)
        for k in range(n):
            ys[k] = pos
            pos, vel = phi[0, 0] * pos + phi[0, 1] * vel + gamma[0] * us[k], phi[1, 0] * pos + phi[1, 1] * vel + gamma[1] * us[k]
        assert np.max(np.abs(simulate(us, 25.0, 150.0, 1e-3) - ys)) < 1e-13


def test_the_hosts_gains_check_decides_as_the_node_does():
    """core.servo.gains_problem against the node binary's own check (it refuses bad gains at
    start-up, before it opens a socket), on random gains and sample times around every bound:
    the same verdict and the same first clause of the reason, except within 1e-9 of a bound."""
    exe = ROOT / "build" / "cocontour-node"
    assert exe.exists(), "build/cocontour-node is missing: run `make firmware` (make test does)"
    rng = np.random.default_rng(15)
    agree = refused = 0
    for _ in range(150):
        kp = float(10 ** rng.uniform(-1, 4))
        kv = kp * float(10 ** rng.uniform(0, 2.0))        # zeta from 0.5 to 5
        ts_us = int(10 ** rng.uniform(1, 4.5))
        out = subprocess.run([str(exe), "--kp", repr(kp), "--kv", repr(kv), "--ts-us", str(ts_us),
                              "--channel", "cc-no-such0"], capture_output=True, text=True, timeout=10)
        node_refused = f": --kp {kp:g} --kv {kv:g} --ts-us {ts_us}: " in out.stderr
        assert out.returncode != 0 and (node_refused or "cc-no-such0" in out.stderr), out.stderr
        why = servo.gains_problem(kp, kv, ts_us * 1e-6)
        if (why is not None) != node_refused:
            nearby = {servo.gains_problem(kp * (1 + e), kv, ts_us * 1e-6) is None for e in (-1e-9, 1e-9)}
            assert len(nearby) == 2, (kp, kv, ts_us, why, out.stderr)
            continue
        agree += 1
        if why is not None:
            refused += 1
            assert why.split(":")[0] in out.stderr, (why, out.stderr)
    assert agree >= 145 and 30 <= refused <= 140, (agree, refused)
