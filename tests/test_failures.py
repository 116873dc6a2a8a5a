"""What users get wrong, through the real entry points: one line, exit code 2, no earlier file changed, and the
corrected command or --resume then works. The scripts' main() runs in this process (tests/entry.py) but where
the process itself is tested: its environment, its log, a second process, a signal."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from entry import run_main
from tiny_run import TINY_FLAGS

from common.checkpoint import load_checkpoint, save_checkpoint
from common.dataset import DatasetError, ShardIdentity, digest, load_shard, save_shard

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
TINY = ["--train-steps", "5", *TINY_FLAGS]


def _env(**extra):
    return {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "OMP_NUM_THREADS": "1", **extra}


def _in_a_process(module, *args, env=None):
    """The entry point in a process of its own, for what depends on the process: its environment, its log."""
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        cwd=ROOT,
        env=env or _env(),
        capture_output=True,
        text=True,
        timeout=180,
    )


def _train_args(run_dir, *args, iterations=2):
    return ["--iterations", iterations, *TINY, "--models-dir", run_dir / "m", "--data-dir", run_dir / "d", *args]


def _train(run_dir, *args, iterations=2):
    return run_main("path2d.dagger_path2d", *_train_args(run_dir, *args, iterations=iterations))


def _refused(out, message):
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    assert message in out.stderr, out.stderr


def _files(run_dir):
    """Every file of the run but its lock, whose content names the last process that held it."""
    return {
        p.relative_to(run_dir): p.read_bytes()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file() and p.name != ".run.lock"
    }


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """Two finished 1-iteration runs of different seeds, and a 2-iteration one of seed 0 for reference."""
    base = tmp_path_factory.mktemp("runs")
    for name, args in (("a", ["--seed", "0"]), ("b", ["--seed", "1"])):
        assert _train(base / name, *args, iterations=1).returncode == 0
    assert _train(base / "full").returncode == 0
    return base


def _copy(finished, tmp_path, name="a"):
    shutil.copytree(finished / name, tmp_path / name)
    return tmp_path / name


# -- 1. A resume verifies every file it reuses ---------------------------------------------------


@pytest.mark.parametrize(
    ("replace", "message"),
    [
        ("d/iter_001.pkl", "iter_001.pkl: not the shard this run wrote"),
        ("m/model_1.pth", "model_1.pth: not the file this run wrote"),
        ("m/optimizer.pth", "optimizer.pth: not the file this run wrote"),
    ],
)
def test_a_file_of_another_run_is_refused_on_resume(finished, tmp_path, replace, message):
    run = _copy(finished, tmp_path)
    original = (run / replace).read_bytes()
    shutil.copy(finished / "b" / replace, run / replace)
    before = _files(run)
    _refused(_train(run, "--resume"), message)
    assert _files(run) == before
    (run / replace).write_bytes(original)
    assert _train(run, "--resume").returncode == 0


def test_a_shard_copied_over_another_iteration_or_a_lost_metrics_row_is_refused(finished, tmp_path):
    run = _copy(finished, tmp_path, "full")
    shard_2 = (run / "d/iter_002.pkl").read_bytes()
    shutil.copy(run / "d/iter_001.pkl", run / "d/iter_002.pkl")
    _refused(_train(run, "--resume", iterations=3), "iter_002.pkl: not the shard this run wrote for iteration 2")
    (run / "d/iter_002.pkl").write_bytes(shard_2)
    metrics = run / "m/metrics.jsonl"
    rows = metrics.read_text().splitlines(keepends=True)
    metrics.write_text(rows[0])
    _refused(_train(run, "--resume", iterations=3), "metrics.jsonl: 1 rows, but the run completed 2 iterations")
    metrics.write_text("".join(rows))
    assert _train(run, "--resume", iterations=3).returncode == 0


def test_a_shard_carries_its_run_and_iteration(tmp_path):
    images, labels = np.zeros((2, 1, 8, 8), np.uint8), np.zeros((2, 2), np.float32)
    data = save_shard(tmp_path / "iter_001.pkl", "path2d", 1, images, labels, run_id="run-a")
    for identity in (ShardIdentity("run-b", 1, digest(data)), ShardIdentity("run-a", 2, digest(data))):
        with pytest.raises(DatasetError, match="of another run"):
            load_shard(tmp_path / "iter_001.pkl", "path2d", (1, 8, 8), 2, expected=identity)
    load_shard(tmp_path / "iter_001.pkl", "path2d", (1, 8, 8), 2, expected=ShardIdentity("run-a", 1, digest(data)))


def test_a_moved_run_folder_resumes_where_it_now_is(finished, tmp_path):
    moved = tmp_path / "elsewhere" / "run"
    shutil.copytree(finished / "a", moved)
    assert _train(moved, "--resume").returncode == 0
    reference = load_checkpoint(finished / "full/m/model_2.pth", "path2d")["state_dict"]
    resumed = load_checkpoint(moved / "m/model_2.pth", "path2d")["state_dict"]
    assert all(torch.equal(reference[k], resumed[k]) for k in reference)
    # A relative path to the same folder is the same run.
    relative = os.path.relpath(moved, ROOT)
    out = run_main(
        "path2d.dagger_path2d",
        "--iterations",
        2,
        *TINY,
        "--models-dir",
        f"{relative}/m",
        "--data-dir",
        f"{relative}/d",
        "--resume",
    )
    assert out.returncode == 0, out.stderr


# -- 2. Every flag is checked before anything is written -----------------------------------------


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--seed", "-1"], "--seed must be in [0, 4.29497e+09]"),
        (["--seed", str(2**70)], "--seed must be in"),
        (["--kp1", "nan"], "--kp1 must be a finite number"),
        (["--lr", "1e30"], "--lr must be in (0, 1]"),
        (["--image-size", "100000"], "--image-size must be in [16, 256]"),
        (["--explore-noise", "nan"], "--explore-noise must be a finite number"),
        (["--d", "inf"], "--d must be a finite number"),
    ],
)
def test_bad_flags_are_refused_before_anything_is_written(tmp_path, flags, message):
    _refused(_train(tmp_path, *flags), message)
    assert not any(tmp_path.iterdir())


def test_the_corrected_command_runs_without_overwrite(tmp_path):
    _refused(_train(tmp_path, "--seed", "-1"), "--seed")
    assert _train(tmp_path, "--seed", "1", iterations=1).returncode == 0


# -- 3. An OS error is one line, exit 2, and nothing lost ----------------------------------------


def test_models_dir_that_is_a_file_leaves_no_folder_behind(tmp_path):
    (tmp_path / "m").write_text("a file")
    _refused(_train(tmp_path), f"{tmp_path / 'm'}: File exists")
    assert not (tmp_path / "d").exists() and (tmp_path / "m").read_text() == "a file"


def test_a_full_disk_during_a_save_keeps_every_file_and_resume_continues_exactly(finished, tmp_path, monkeypatch):
    """ENOSPC on the checkpoint of iteration 2, raised inside the real script's main()."""
    import common.run_files
    from path2d import dagger_path2d

    run = _copy(finished, tmp_path)
    real = common.run_files.save_checkpoint

    def full_disk(path, **content):
        if Path(path).name == "model_2.pth":
            raise OSError(28, "No space left on device", str(path))
        return real(path, **content)

    monkeypatch.setattr(common.run_files, "save_checkpoint", full_disk)
    args = ["dagger_path2d", "--iterations", "2", *TINY, "--models-dir", str(run / "m"), "--data-dir", str(run / "d")]
    monkeypatch.setattr(sys, "argv", [*args, "--resume"])
    with pytest.raises(SystemExit) as stop:
        dagger_path2d.main()
    assert stop.value.code == 2
    assert json.loads((run / "m/run.json").read_text())["completed_iterations"] == 1
    load_checkpoint(run / "m/model_1.pth", "path2d")
    monkeypatch.setattr(common.run_files, "save_checkpoint", real)
    assert _train(run, "--resume").returncode == 0
    reference = load_checkpoint(finished / "full/m/model_2.pth", "path2d")["state_dict"]
    resumed = load_checkpoint(run / "m/model_2.pth", "path2d")["state_dict"]
    assert all(torch.equal(reference[k], resumed[k]) for k in reference)


def test_a_file_deleted_from_under_the_run_is_named(finished, tmp_path):
    run = _copy(finished, tmp_path)
    (run / "d/iter_001.pkl").unlink()
    _refused(_train(run, "--resume"), "iter_001.pkl: cannot read dataset shard (No such file or directory)")


# -- 4. Garbage data cannot become the best model ------------------------------------------------


def test_non_finite_or_out_of_bounds_labels_are_refused_naming_the_shard(tmp_path):
    images = np.zeros((3, 1, 32, 32), np.uint8)
    for labels, message in (
        (np.full((3, 2), np.nan, np.float32), "not finite"),
        (np.full((3, 2), 1e6, np.float32), "outside the action bounds"),
    ):
        path = tmp_path / "iter_001.pkl"
        save_shard(path, "path2d", 1, images, labels)
        bounds = (np.full(2, -4.0), np.full(2, 4.0))
        with pytest.raises(DatasetError, match=f"iter_001.pkl: labels .*{message}"):
            load_shard(path, "path2d", (1, 32, 32), 2, action_bounds=bounds)


def test_a_non_finite_loss_stops_the_run_and_saves_nothing(tmp_path, monkeypatch):
    import common.train
    from path2d import dagger_path2d

    def nan_loss(prediction, target):
        return (prediction - target).pow(2).mean() * float("nan")

    monkeypatch.setattr(common.train.nn.functional, "mse_loss", nan_loss)
    args = ["dagger_path2d", "--iterations", "1", *TINY, "--models-dir", str(tmp_path / "m")]
    monkeypatch.setattr(sys, "argv", [*args, "--data-dir", str(tmp_path / "d")])
    with pytest.raises(SystemExit) as stop:
        dagger_path2d.main()
    assert stop.value.code == 2
    assert not (tmp_path / "m/model_1.pth").exists() and not (tmp_path / "m/best.pth").exists()


@pytest.mark.parametrize(
    ("manifest", "message"),
    [
        ("[1, 2]", "malformed run manifest"),
        (
            '{"format": "dagger-run/2", "config": {}, "run_id": "a", "completed_iterations": 1}',
            "not a run manifest of this version",
        ),
        ('{"format": "dagger-run/3", "task": "path2d", "completed_iterations": "one"}', "malformed run manifest"),
    ],
)
def test_a_malformed_manifest_is_refused_naming_it(finished, tmp_path, manifest, message):
    run = _copy(finished, tmp_path)
    (run / "m/run.json").write_text(manifest)
    _refused(_train(run, "--resume"), f"run.json: {message}")


def test_checkpoints_with_nan_weights_or_env_settings_that_do_not_fit_are_refused(finished, tmp_path):
    ckpt = load_checkpoint(finished / "a/m/model_1.pth", "path2d")
    nan = {
        **ckpt,
        "state_dict": {k: v * float("nan") if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()},
    }
    save_checkpoint(tmp_path / "nan.pth", **{k: v for k, v in nan.items() if k != "format"})
    _refused(run_main("path2d.replay", tmp_path / "nan.pth", "--episodes", 1), "nan.pth: weights that are not finite")
    wrong = {**ckpt, "env": {**ckpt["env"], "image_size": 64}}
    save_checkpoint(tmp_path / "wrong.pth", **{k: v for k, v in wrong.items() if k != "format"})
    _refused(run_main("path2d.replay", tmp_path / "wrong.pth", "--episodes", 1), "which its weights do not take")
    alien = {**ckpt, "env": {**ckpt["env"], "gravity": 9.8}}
    save_checkpoint(tmp_path / "alien.pth", **{k: v for k, v in alien.items() if k != "format"})
    _refused(run_main("path2d.replay", tmp_path / "alien.pth", "--episodes", 1), "do not fit path2d's env")


# -- 5. One run per folder at a time -------------------------------------------------------------


def test_a_second_process_on_a_live_run_is_refused_and_the_first_finishes(tmp_path):
    dirs = ["--models-dir", tmp_path / "m", "--data-dir", tmp_path / "d"]
    first = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "path2d.dagger_path2d",
            "--iterations",
            "3",
            *TINY,
            *map(str, dirs),
            "--train-steps",
            "300",
        ],
        cwd=ROOT,
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "m/run.json").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        for extra in (["--overwrite"], ["--resume"]):
            _refused(_train(tmp_path, *extra, iterations=3), f"process {first.pid} is running this run")
        assert first.wait(timeout=180) == 0
    finally:
        first.kill()
    assert json.loads((tmp_path / "m/run.json").read_text())["completed_iterations"] == 3


# -- 6. Replay and demo fail before they play ----------------------------------------------------


def test_bad_output_paths_fail_before_the_first_episode(tmp_path):
    (tmp_path / "file").write_text("")
    video = tmp_path / "file/v.gif"
    out = run_main("path2d.demo_expert", "--episodes", 2, "--json", tmp_path / "r.json", "--video", video)
    _refused(out, "--video")
    assert "episode seed" not in out.stdout and not (tmp_path / "r.json").exists()


def test_human_render_without_a_reachable_display_fails_at_once(tmp_path):
    start = time.monotonic()
    out = _in_a_process("franka_pick.demo_expert", "--render", "human", "--episodes", 1, env=_env(DISPLAY=":97"))
    _refused(out, "cannot be reached")
    assert time.monotonic() - start < 30
    _refused(run_main("path2d.demo_expert", "--render", "human", "--video", tmp_path / "v.gif"), "choose one")


def test_demos_do_not_offer_a_device():
    out = run_main("path2d.demo_expert", "--help")
    assert out.returncode == 0 and "--device" not in out.stdout


# -- 7. Small ones users hit ---------------------------------------------------------------------


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_the_run_with_one_line(tmp_path, signum):
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "path2d.dagger_path2d",
            "--iterations",
            "5",
            *TINY,
            "--models-dir",
            str(tmp_path / "m"),
            "--data-dir",
            str(tmp_path / "d"),
            "--verbose",
        ],
        cwd=ROOT,
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    for line in proc.stderr:
        if line.startswith("iteration 1: train"):
            proc.send_signal(signum)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=60) == 2
    assert rest.strip().splitlines()[-1].endswith(f"error: stopped by {signal.Signals(signum).name}")
    assert "Traceback" not in rest


def test_verbose_shows_only_this_projects_log(tmp_path):
    out = _in_a_process("path2d.dagger_path2d", *_train_args(tmp_path, "--verbose", iterations=1))
    assert out.returncode == 0
    assert "iteration 1: collect" in out.stderr
    assert "matplotlib" not in out.stderr and "PIL" not in out.stderr


def test_json_onto_a_symlink_writes_where_it_points(tmp_path):
    target = tmp_path / "target.json"
    target.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert run_main("path2d.demo_expert", "--episodes", 1, "--json", link).returncode == 0
    assert link.is_symlink() and json.loads(target.read_text())["episodes"] == 1
