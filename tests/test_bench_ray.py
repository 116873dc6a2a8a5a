"""bench.run --ray: the runs trained as Ray tasks, one iteration each, are those trained on one machine."""

import json
import os
from pathlib import Path

import pytest
import torch

from bench import cache
from bench import settings as bench_settings

# Before Ray is imported: the local instance listens on 127.0.0.1 only.
os.environ.setdefault(bench_settings.LOCAL_ONLY, "0")
pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[ray]')")

from test_bench_jobs import assert_same_runs, compared  # noqa: E402  (after the skip, like ray itself)

from common.run_files import MANIFEST_FILE  # noqa: E402
from common.task import load_task  # noqa: E402

pytestmark = pytest.mark.slow  # trains the quick benchmark's runs


@pytest.mark.xdist_group("quick_bench")  # one worker trains the session's quick benchmark
def test_runs_trained_on_local_ray_equal_those_trained_on_one_machine(tmp_path, capsys, quick_bench):
    # A run that an interrupted call left after its first iteration is resumed on Ray from there.
    cfg = bench_settings.Config(quick=True, tasks="path2d", work_dir=str(tmp_path / "ray" / "work"))
    started = bench_settings.plan(load_task("path2d"), cfg).methods["bc"][1]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as every runner trains: the weights depend on it
    try:
        cache.train(load_task("path2d"), started, stop_after=1)
    finally:
        torch.set_num_threads(threads)
    capsys.readouterr()

    on_ray, ray_work = compared(tmp_path, "ray", "--methods", "bc", "--ray", "local")
    printed = capsys.readouterr().out
    assert "path2d bc seed 1: training constant1-blend-warm10-seed1-" in printed
    assert ", resuming after iteration 1" in printed and "2/2 runs done, 0 failed in " in printed
    log = (cache.folder(started) / cache.LOG_FILE).read_text()
    assert "resuming after iteration 1 with 30 samples" in log and "done: 2 iterations" in log
    # Trained in a worker's temporary folder, the run's manifest names its folders in the cache.
    manifest = json.loads((Path(started.models_dir) / MANIFEST_FILE).read_text())
    assert (manifest["config"]["models_dir"], manifest["config"]["data_dir"]) == (started.models_dir, started.data_dir)
    assert_same_runs(quick_bench, on_ray["runs"], ray_work, runs=2)
