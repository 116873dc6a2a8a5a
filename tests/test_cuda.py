"""The CUDA path, exercised wherever a GPU is there: a tiny run trains, saves and resumes on it."""

from __future__ import annotations

import torch
from tiny_run import tiny_config

from common.dagger import run_dagger
from path2d.task import TASK

import pytest  # isort: skip

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")


def test_a_tiny_run_trains_on_cuda_and_resumes_there(tmp_path):
    cfg = tiny_config(tmp_path, device="cuda", iterations=1)
    run_dagger(TASK, cfg)
    resumed = tiny_config(tmp_path, device="cuda", iterations=2, resume=True)
    rows = run_dagger(TASK, resumed)
    assert [r["iteration"] for r in rows] == [1, 2]
    state = torch.load(tmp_path / "models" / "model_2.pth", weights_only=True)["state_dict"]
    assert all(t.device.type == "cpu" and torch.isfinite(t).all() for t in state.values() if t.is_floating_point())
