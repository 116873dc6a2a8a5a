"""A training run killed with SIGKILL at any point loses at most the iteration in progress (and the one validating)."""

import json
import os
import signal
import subprocess
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import pytest
from entry import run_main
from tiny_run import TINY_FLAGS

from bench.cache import settings_key
from common.checkpoint import load_checkpoint
from common.dataset import load_shard
from common.identity import differing_setting, identifying_settings, run_identity
from path2d.dagger_path2d import Config as Path2DConfig

pytestmark = pytest.mark.slow  # trains, and kills runs in processes of their own
ROOT = Path(__file__).resolve().parents[1]
ITERATIONS = 4
FLAGS = ["--iterations", str(ITERATIONS), "--train-steps", "30", *TINY_FLAGS]


def _args(run_dir, *extra):
    return [*FLAGS, "--models-dir", str(run_dir / "models"), "--data-dir", str(run_dir / "data"), *extra]


def _run_to_end(run_dir, *extra):
    """The whole run, or the rest of it, through the script's main() in this process (tests/entry.py)."""
    out = run_main("path2d.dagger_path2d", *_args(run_dir, *extra))
    assert out.returncode == 0, out.stderr
    return out


def _kill_at(run_dir, marker, *extra):
    """Start a run in a process of its own and SIGKILL it as soon as it logs `marker`."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "path2d.dagger_path2d", *_args(run_dir, "--verbose", *extra)],
        cwd=ROOT,
        env={**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"},
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    for line in proc.stderr:
        if line.strip() == marker:
            proc.send_signal(signal.SIGKILL)
            break
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, f"the run ended before logging {marker!r}"


def _every_file_loads(run_dir):
    manifest = json.loads((run_dir / "models" / "run.json").read_text())
    done = manifest["completed_iterations"]
    for path in sorted((run_dir / "data").glob("iter_*.pkl")):
        load_shard(path, "path2d", (1, 32, 32), 2)
    for path in sorted((run_dir / "models").glob("*.pth")):
        load_checkpoint(path, "path2d")
    if done:
        lines = (run_dir / "models" / "metrics.jsonl").read_text().splitlines()
        assert [json.loads(line)["iteration"] for line in lines][:done] == list(range(1, done + 1))
    return done


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("uninterrupted")
    _run_to_end(run_dir)
    return run_dir


@pytest.mark.parametrize("iteration, phase", [(2, "collect"), (3, "train"), (2, "save"), (4, "evaluate")])
def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path, uninterrupted, iteration, phase):
    _kill_at(tmp_path, f"iteration {iteration}: {phase}")
    done = _every_file_loads(tmp_path)
    assert done >= iteration - 1  # at most the iteration in progress is lost
    out = _run_to_end(tmp_path, "--resume")
    assert f"resuming after iteration {done}" in out.stdout
    _assert_same_run(tmp_path, uninterrupted)


def test_a_run_killed_while_it_validates_in_env_processes_resumes_to_the_uninterrupted_result(tmp_path, uninterrupted):
    # Iteration 2 validates while 3 trains, and is saved after it: only iteration 1 is complete.
    _kill_at(tmp_path, "iteration 3: train", "--num-envs", "2")
    assert _every_file_loads(tmp_path) == 1
    _run_to_end(tmp_path, "--resume", "--num-envs", "2")
    _assert_same_run(tmp_path, uninterrupted)


@pytest.mark.parametrize(
    "settings",
    [
        # bf16 keeps its policy channels-last and Adam fused: a restored optimizer must fit them.
        ("--precision", "bf16"),
        # The gate's takeovers and the roll-in's lengths must restart with the iteration's streams.
        ("--gate-threshold", "0.3", "--gate-hold", "3", "--rollin-steps", "8", "--no-rollin-labels"),
        # Only the takeovers labelled: each iteration plays on for them, up to its play limit.
        ("--gate-threshold", "0.3", "--gate-hold", "3", "--labels", "expert"),
        # Minibatches weighted toward the takeovers, which a resumed run finds again in its shards' stories.
        ("--gate-threshold", "0.3", "--gate-hold", "3", "--takeover-share", "0.5"),
        # The robot asks for help: its thresholds restart with each collection, its heads are in the checkpoints,
        # its risk head learns from the outcomes in the shards' stories.
        ("--ask-rate", "0.2", "--policy-heads", "3", "--risk-head", "--labels", "expert"),
        # A scripted person who answers the robot's requests, in the window's headless driver.
        ("--expert", "scripted", "--beta-schedule", "constant", "--beta-base", "0", "--fps", "0")
        + ("--ask-rate", "0.2", "--policy-heads", "3"),
    ],
    ids=["bf16", "gated-rollin", "gated-takeovers-only", "gated-weighted", "robot-asks", "person-answers-robot"],
)
def test_a_killed_run_resumes_to_the_uninterrupted_result_in_other_settings(tmp_path, settings):
    uninterrupted, killed = tmp_path / "uninterrupted", tmp_path / "killed"
    _run_to_end(uninterrupted, *settings)
    _kill_at(killed, "iteration 3: train", *settings)
    assert _every_file_loads(killed) == 2
    _run_to_end(killed, *settings, "--resume")
    _assert_same_run(killed, uninterrupted)


def _assert_same_run(run_dir, reference_dir):
    """Byte-identical shards and equal final weights, every iteration complete."""
    for i in range(1, ITERATIONS + 1):
        name = f"iter_{i:03d}.pkl"
        assert (run_dir / "data" / name).read_bytes() == (reference_dir / "data" / name).read_bytes(), name
    final = load_checkpoint(run_dir / "models" / f"model_{ITERATIONS}.pth", "path2d")["state_dict"]
    reference = load_checkpoint(reference_dir / "models" / f"model_{ITERATIONS}.pth", "path2d")["state_dict"]
    assert all((final[k] == reference[k]).all() for k in reference)
    assert json.loads((run_dir / "models" / "run.json").read_text())["completed_iterations"] == ITERATIONS


def test_resume_with_contradicting_settings_names_the_field(tmp_path, uninterrupted):
    out = run_main("path2d.dagger_path2d", *_args(uninterrupted, "--resume", "--lr", "0.01"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "--lr is 0.01 but the saved run used 0.0001" in out.stderr


def test_starting_over_an_existing_run_is_refused_naming_resume_and_overwrite(uninterrupted):
    before = (uninterrupted / "data" / "iter_001.pkl").read_bytes()
    out = run_main("path2d.dagger_path2d", *_args(uninterrupted))
    assert out.returncode == 2 and "--resume" in out.stderr and "--overwrite" in out.stderr
    assert (uninterrupted / "data" / "iter_001.pkl").read_bytes() == before


def test_a_setting_at_its_default_is_left_out_of_the_identity_and_any_other_value_counts(tmp_path):
    @dataclass
    class WithAFlagAddedLater(Path2DConfig):
        added: int = 5

    default = Path2DConfig()
    assert identifying_settings(default) == {} and identifying_settings(WithAFlagAddedLater()) == {}
    assert identifying_settings(replace(default, seed=3, iterations=40, models_dir="x")) == {"seed": 3}
    assert run_identity(replace(default, seed=3)) != run_identity(default)
    assert run_identity(replace(default, iterations=40, num_envs=2)) == run_identity(default)
    assert settings_key(replace(default, iterations=40)) != settings_key(default), "the cache keys by length too"
    # A run saved before a default changed has the identity of the new default's run; its config tells them apart.
    saved = asdict(replace(default, lr=0.01))
    assert differing_setting(saved, default) == "lr" and differing_setting(asdict(default), default) is None
    assert differing_setting({k: v for k, v in saved.items() if k != "lr"}, default) is None, "absent: its default"
