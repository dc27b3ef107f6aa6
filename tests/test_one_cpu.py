"""link/one_cpu.py: the calling thread is on one CPU inside the block, its own CPU set after."""

import os
import threading

import pytest

from cocontour.link import one_cpu as mod
from cocontour.link.one_cpu import one_cpu


def test_pins_to_one_allowed_cpu_and_restores_the_set():
    before = os.sched_getaffinity(0)
    with one_cpu() as cpu:
        inside = os.sched_getaffinity(0)
        assert inside == {cpu} and cpu in before
        assert mod._current_cpu() == cpu          # running there, not only allowed there
        seen = []
        t = threading.Thread(target=lambda: seen.append(os.sched_getaffinity(0)))
        t.start()
        t.join()
        assert seen == [{cpu}]                   # a thread started inside inherits it
    assert os.sched_getaffinity(0) == before


def test_restores_the_set_after_an_exception():
    before = os.sched_getaffinity(0)
    with pytest.raises(KeyError):
        with one_cpu():
            raise KeyError("x")
    assert os.sched_getaffinity(0) == before


def test_a_refusal_leaves_the_thread_as_it_was(monkeypatch):
    before = os.sched_getaffinity(0)

    def refuse(pid, cpus):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    with one_cpu() as cpu:
        assert cpu is None
        assert os.sched_getaffinity(0) == before


def test_a_cpu_outside_the_set_is_not_chosen(monkeypatch):
    """sched_getcpu saying a CPU the thread may not use (a stale answer): the lowest allowed."""
    before = os.sched_getaffinity(0)
    monkeypatch.setattr(mod, "_current_cpu", lambda: max(before) + 1000)
    with one_cpu() as cpu:
        assert cpu == min(before) and os.sched_getaffinity(0) == {cpu}
    assert os.sched_getaffinity(0) == before
