"""in_cycle_order() against logs whose order is known: in order, one feedback overtaken by
the next ones, and logs it must refuse (a cycle twice, a cycle missing)."""

from __future__ import annotations

import pytest

from log_order import in_cycle_order


def nibble(k: int) -> int:
    """proto/README.md: the feedback of cycle k carries SYNC counter (k mod 240) + 1, mod 16."""
    return (k % 240 + 1) % 16


def rows_of(order: list[int]) -> list[tuple[int, float, float]]:
    return [(nibble(k), float(k), -float(k)) for k in order]


def test_a_log_in_order_is_kept():
    order = list(range(600))
    assert in_cycle_order(rows_of(order), 1) == [(float(k), -float(k)) for k in order]


@pytest.mark.parametrize("late", [1, 7])
def test_a_feedback_overtaken_by_its_next_ones_goes_back_to_its_cycle(late):
    order = list(range(300))
    k = 236                                  # across the SYNC counter's wrap at 240
    order.remove(k)
    order.insert(k + late, k)
    assert in_cycle_order(rows_of(order), 2) == [(float(i), -float(i)) for i in range(300)]


def test_a_feedback_later_than_the_window_allows_is_refused():
    order = list(range(40))
    order.remove(10)
    order.insert(18, 10)                     # 8 places late: the window of 8 cannot give that
    # taken for cycle 26 (the next with its nibble), which the log then holds twice
    with pytest.raises(AssertionError, match="two feedbacks of cycle 26"):
        in_cycle_order(rows_of(order), 1)


def test_a_cycle_twice_or_missing_is_refused():
    with pytest.raises(AssertionError, match="two feedbacks of cycle 5"):
        in_cycle_order(rows_of([0, 1, 2, 3, 4, 5, 5, 6]), 1)
    with pytest.raises(AssertionError, match="missing"):
        in_cycle_order(rows_of([0, 1, 2, 4, 5, 6]), 1)


def test_a_window_the_nibble_cannot_place_is_refused():
    with pytest.raises(AssertionError, match="needs more than the nibble"):
        in_cycle_order(rows_of(list(range(20))), 1, window=9)
