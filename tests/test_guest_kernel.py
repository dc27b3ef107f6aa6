"""timer_stall_s() on heartbeat times whose lateness is known."""

from __future__ import annotations

import pytest

from guest_kernel import timer_stall_s


def test_a_timer_on_time_stalled_nothing():
    beats = [0.05 + 0.1 * i for i in range(10)]
    assert timer_stall_s(beats, 0.0, 0.95, 0.1) == pytest.approx(0.0, abs=1e-12)


def test_each_late_beat_counts_its_lateness_once():
    beats = [0.05, 0.15, 0.40, 0.50, 0.75]        # 0.15 late after 0.15, 0.15 late after 0.50
    assert timer_stall_s(beats, 0.0, 0.8, 0.1) == pytest.approx(0.30)


def test_a_gap_from_t0_to_the_first_beat_counts_and_beats_outside_do_not():
    beats = [-0.3, 0.35, 0.45, 2.0]                 # 0.25 late from t0; 2.0 is after t1
    assert timer_stall_s(beats, 0.0, 0.5, 0.1) == pytest.approx(0.25)
    assert timer_stall_s([], 0.0, 0.5, 0.1) == 0.0
