"""The process-level settings of a run: the training threads that make way for other busy processes."""

from __future__ import annotations

import pytest
import torch

from common import process


def _load(monkeypatch, readings):
    """An OtherLoad whose readings of (machine busy s, own busy s, wall s) come from `readings`."""
    it = iter(readings)
    monkeypatch.setattr(process, "_busy_seconds", lambda: next(it))
    return process.OtherLoad()


def test_other_load_is_the_machines_busy_time_less_the_own_per_wall_second(monkeypatch):
    load = _load(monkeypatch, [(10.0, 4.0, 100.0), (16.0, 8.0, 102.0), (18.0, 10.0, 103.0)])
    assert load.cores() == pytest.approx(1.0)  # 6 s busy, 4 of them its own, in 2 s
    assert load.cores() == pytest.approx(0.0)  # from the last reading on: 2 s busy, all its own


def test_without_proc_stat_no_load_is_seen(monkeypatch):
    load = _load(monkeypatch, [(None, 1.0, 1.0), (None, 2.0, 2.0)])
    assert load.cores() == 0.0


@pytest.mark.parametrize(("omp", "expected"), [(None, 1), ("2", 2)])
def test_training_threads_make_way_for_a_busy_process_unless_omp_num_threads_is_given(monkeypatch, omp, expected):
    if omp is None:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("OMP_NUM_THREADS", omp)
    load = _load(monkeypatch, [(0.0, 0.0, 0.0), (3.0, 2.0, 1.0)])  # another process kept one core busy
    saved = torch.get_num_threads()
    with process.training_threads(load, 2) as threads:
        assert threads == torch.get_num_threads() == expected
    assert torch.get_num_threads() == saved


def test_training_threads_never_fall_below_one(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    load = _load(monkeypatch, [(0.0, 0.0, 0.0), (5.0, 0.0, 1.0)])
    with process.training_threads(load, 2) as threads:
        assert threads == 1
