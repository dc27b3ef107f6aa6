"""Servo-lag compensation (compensate.py) against independent oracles: the
closed-form continuous step response (for the sampling zero), the steady ramp
lag of the servo, servo.py's simulation, and the firmware's own servo
(build/servo-replay); and the plans it makes through the command line."""

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cocontour.plan import compensate as C
from cocontour.core import contour as contours
from cocontour.cli import main
from cocontour.core.errors import InputError
from cocontour.core.metrics import contour_errors
from cocontour.files.planio import read_plan
from cocontour.core.servo import simulate

ROOT = Path(__file__).resolve().parents[1]
KP, KV, TS = 25.0, 150.0, 1e-3


def step_closed_form(t):
    """Unit step response of Kp Kv / (s^2 + Kv s + Kp Kv) from rest (distinct real poles)."""
    disc = KV**2 / 4 - KP * KV
    p1, p2 = -KV / 2 + math.sqrt(disc), -KV / 2 - math.sqrt(disc)
    return 1 - (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p2 - p1)


def test_sampling_zero_from_the_closed_form_step_response():
    # G(z) = (b1 z + b2) / (z^2 + a1 z + a2): the step response s(kTs) gives b1 = s(Ts),
    # b2 = s(2Ts) + a1 s(Ts) - b1, with a1 = -(e^{p1 Ts} + e^{p2 Ts})
    disc = KV**2 / 4 - KP * KV
    p1, p2 = -KV / 2 + math.sqrt(disc), -KV / 2 - math.sqrt(disc)
    a1 = -(math.exp(p1 * TS) + math.exp(p2 * TS))
    s1, s2 = step_closed_form(np.array([TS, 2 * TS]))
    b1, b2 = s1, s2 + a1 * s1 - s1
    z0 = C.sampling_zero(KP, KV, TS)
    assert z0 == pytest.approx(-b2 / b1, rel=1e-9)
    assert -0.96 < z0 < -0.95  # near -1, inside the unit circle: exact inversion is stable


def smooth_move(n_move, n_rest, amp=0.3):
    """A rest-to-rest move (cosine in acceleration), then rest: (n, 1) rad."""
    t = np.linspace(0, 1, n_move)
    q = amp * (t - np.sin(2 * np.pi * t) / (2 * np.pi))
    return np.r_[q, np.full(n_rest, q[-1])][:, None] + 0.1


def test_the_servo_reproduces_the_desired_joints_from_the_first_sample_to_the_last():
    qd = smooth_move(800, 50)
    comp = C.compensate(qd, KP, KV, TS)
    ys = simulate(comp.us, KP, KV, TS)
    assert np.max(np.abs(ys - comp.qds)) < 1e-13
    # the target: the first sample held once more, then the desired joints, then held
    np.testing.assert_array_equal(comp.qds[: len(qd) + 1], np.vstack([qd[:1], qd]))
    assert np.all(comp.qds[len(qd) + 1 :] == qd[-1])
    assert comp.us[0] == qd[0] and comp.us[-1] == qd[-1]  # starts and ends on the plan
    assert comp.pad_start == 1 and 0 < comp.pad_end < C.MAX_PAD
    # after the stream the servo holds the last setpoint: it stays at the end, moved by at
    # most the settled ringing velocity over the slower pole (1 / 31.7 s at these gains)
    tail = simulate(np.vstack([comp.us, np.repeat(comp.us[-1:], 2000, axis=0)]), KP, KV, TS)
    assert np.max(np.abs(tail[len(comp.us) :] - qd[-1])) < C.END_VEL_RAD_S / 30
    # uncompensated, the same servo lags the move by much more
    assert np.max(np.abs(simulate(qd, KP, KV, TS) - qd)) > 1e-3


def test_firmware_servo_reproduces_the_desired_joints():
    exe = ROOT / "build" / "servo-replay"
    assert exe.exists(), "build/servo-replay is missing: run `make firmware` (make test does)"
    qd = smooth_move(1500, 20)[:, 0]
    comp = C.compensate(qd[:, None], KP, KV, TS)
    out = subprocess.run([str(exe), "--kp", str(KP), "--kv", str(KV), "--ts-us", "1000"],
                         input="\n".join(repr(float(u)) for u in comp.us[:, 0]) + "\n",
                         capture_output=True, text=True, check=True)
    ys_c = np.array([float(x) for x in out.stdout.split()])
    assert len(ys_c) == len(comp.us)
    assert np.max(np.abs(ys_c - comp.qds[:, 0])) < 1e-9


def test_a_steady_ramp_leads_by_the_servo_lag():
    # servo.py's test: a ramp setpoint is followed with a lag v/Kp + v Ts/2; the
    # setpoints that make the joint move on a ramp must lead it by exactly that
    v = 0.1
    t = np.arange(3000) * TS
    qd = np.where(t < 0.5, 0.5 * (v / 0.5) * t**2, v * (t - 0.25))[:, None]  # accelerate, then a ramp
    comp = C.compensate(np.r_[qd, np.full((1, 1), qd[-1, 0])], KP, KV, TS)
    mid = slice(2000, 2900)
    lead = comp.us[mid, 0] - comp.qds[mid, 0]
    np.testing.assert_allclose(lead, v / KP + v * TS / 2, rtol=1e-7)  # test_servo: 1e-6


def test_a_joint_that_holds_still_gets_a_constant_setpoint():
    qd = np.hstack([smooth_move(300, 10), np.full((310, 1), 0.25)])
    comp = C.compensate(qd, KP, KV, TS)
    assert np.all(comp.us[:, 1] == 0.25) and np.ptp(comp.us[:, 0]) > 0.3


def test_bad_input_is_refused():
    with pytest.raises(InputError, match="finite"):
        C.compensate(np.array([[0.0], [np.nan]]), KP, KV, TS)
    with pytest.raises(InputError, match=r"shaped \(n, joints\)"):
        C.compensate(np.zeros(5), KP, KV, TS)
    # a sampling zero too close to -1 (a very short Ts): refused with what to do
    with pytest.raises(InputError, match="--no-compensation"):
        C.compensate(np.zeros((5, 1)), KP, KV, 1e-6)


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    d = tmp_path_factory.mktemp("plans")
    for name, argv in [("paper", []), ("mono", ["--mono"]), ("balanced", ["--method", "balanced"])]:
        assert main(["plan", *argv, "-o", str(d / f"{name}.csv")]) == 0
        assert main(["plan", *argv, "--no-compensation", "-o", str(d / f"{name}-u.csv")]) == 0
        for v in ("", "-u"):
            assert main(["simulate", str(d / f"{name}{v}.csv"), "-o", str(d / f"{name}{v}-run.csv")]) == 0
    return d


def achieved_error(d, name):
    plan = read_plan(d / f"{name}.csv")
    run = json.loads((d / f"{name}-run.json").read_text())
    return plan, run["metrics"]["contour_error_max_m"]


@pytest.mark.parametrize("name", ["paper", "mono", "balanced"])
def test_compensated_plans_reach_1_um_in_simulate(plans, name):
    plan, err = achieved_error(plans, name)
    planu, erru = achieved_error(plans, f"{name}-u")
    assert plan.compensated and not planu.compensated
    assert plan.meta["compensation"]["method"] == "exact-inversion"
    assert planu.meta["compensation"] == {"method": "none"}
    assert err <= 1e-6  # the goal; in fact about 1e-16 m
    assert 20e-6 < erru < 25e-6  # the servo's lag
    # the run's joints are the desired joints (the servo model of the setpoints)
    run = np.loadtxt(plans / f"{name}-run.csv", delimiter=",", skiprows=1)
    assert np.max(np.abs(run[:, 2:6] - plan.desired)) < 1e-12
    # the desired joints are the plan's joint motion: the uncompensated stream, one sample later
    np.testing.assert_array_equal(plan.desired[1 : len(planu.qs) + 1], planu.qs)
    # and the motion keeps the joint limits: second differences of the response at Ts
    acc = np.abs(np.diff(run[:, 2:6], 2, axis=0)) / 1e-6
    assert np.all(acc.max(axis=0) <= np.array(plan.cell.accel_limits) * (1 + 1e-6))
    # setpoint steps within the firmware's allowance for a lost frame (node.h: 1 mrad)
    assert plan.meta["compensation"]["max_step_rad"] < 1e-3
    ce = contour_errors(plan.cell, contours.from_spec(plan.meta["contour"]), plan.desired)
    assert np.max(ce) < 1e-12


def test_old_uncompensated_plans_still_read(plans, tmp_path):
    # a plan written before compensation existed: no 'compensation' key in PLAN.json
    src = plans / "paper-u.csv"
    meta = json.loads(src.with_suffix(".json").read_text())
    del meta["compensation"]
    (tmp_path / "old.csv").write_text(src.read_text())
    (tmp_path / "old.json").write_text(json.dumps(meta))
    p = read_plan(tmp_path / "old.csv")
    assert not p.compensated and p.desired is p.qs
    assert main(["simulate", str(tmp_path / "old.csv"), "-o", str(tmp_path / "run.csv")]) == 0


def test_files_that_do_not_belong_together_are_refused(plans, tmp_path, capsys):
    src = plans / "paper.csv"
    meta = json.loads(src.with_suffix(".json").read_text())
    meta["compensation"] = {"method": "none"}
    (tmp_path / "p.csv").write_text(src.read_text())
    (tmp_path / "p.json").write_text(json.dumps(meta))
    assert main(["simulate", str(tmp_path / "p.csv"), "-o", str(tmp_path / "r.csv")]) == 1
    assert "do not belong together" in capsys.readouterr().err
    meta["compensation"] = {"method": "magic"}
    (tmp_path / "p.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="method must be none or exact-inversion"):
        read_plan(tmp_path / "p.csv")
    assert not (tmp_path / "r.csv").exists()


def test_the_end_pad_settles_above_the_inversions_rounding_floor():
    # Far from zero the inversion's velocity cannot decay below ~2 eps |q| / Ts: a
    # 1e-12 rad/s settling test never passed there (grid 21 of the paper's case,
    # beta_A at 1.1 rad). The bound holds in floating point and the pad ends.
    for offset in (0.1, 1.1, 3.0, 100.0):
        qd = smooth_move(400, 10) + offset
        comp = C.compensate(qd, KP, KV, TS)
        assert comp.pad_end < C.MAX_PAD
        ys = simulate(comp.us, KP, KV, TS)
        # fed the end position from the pad's end on, the servo stays within the response tolerance
        assert np.max(np.abs(ys - comp.qds)) < C.RESPONSE_TOL_RAD
        assert C.settle_bound(qd, TS) >= 2 * np.finfo(float).eps * np.max(np.abs(qd)) / TS * 10


@pytest.mark.parametrize("grid", [7, 9, 21])
def test_paper_plans_at_other_grids_compensate(grid):
    from cocontour.files.cell_file import load_cell
    from cocontour.plan.paper import PlannerOptions, plan_paper
    from cocontour.core.profile import Trapezoid

    cell = load_cell(None)
    c = contours.s_curve(0.01)
    plan = plan_paper(cell, c, Trapezoid(c.length, 0.02, 0.02), PlannerOptions(grid=grid))
    comp = C.compensate_plan(cell, plan.qs)
    assert comp.response_error <= C.RESPONSE_TOL_RAD
    assert 0 < comp.pad_end < C.MAX_PAD
