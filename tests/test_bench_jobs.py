"""bench.run --jobs: runs trained side by side, each its task's training command, equal those trained one by one."""

import io
import json
import shlex
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from same_runs import QuickBench, run_differences
from tiny_run import tiny_config

from bench import cache, compare, evaluation, jobs, run
from bench import settings as bench_settings
from common.checkpoint import CheckpointError
from common.cli import parse_config
from common.dagger import run_dagger
from common.task import load_task
from path2d.dagger_path2d import Config as Path2DConfig

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow  # trains the quick benchmark's runs


def compared(tmp_path: Path, name: str, *flags: str) -> tuple[dict, Path]:
    """A quick comparison of path2d runs into tmp_path/name: (its --json numbers of path2d, its work dir)."""
    work, numbers_file = tmp_path / name / "work", tmp_path / name / "compared.json"
    run.main(["--quick", "--tasks", "path2d", "--work-dir", str(work), "--json", str(numbers_file), *flags])
    return json.loads(numbers_file.read_text())["path2d"], work


def assert_same_runs(bench: QuickBench, compared_runs: dict, work: Path, runs: int) -> None:
    """The compared runs in `work` are the quick benchmark's of the same settings: same weights, shards, successes."""
    assert len(list((work / "path2d").glob("*/models/run.json"))) == runs
    assert len(list(work.rglob("model_*.pth"))) == 2 * runs and len(list(work.rglob("iter_*.pkl"))) == 2 * runs
    assert run_differences(bench.folder / "work", work, others_only=True) == []
    for method, tests in compared_runs.items():
        seeds = bench.entry["methods"][method]["seeds"]
        assert [r["successes"] for r in tests["unpushed"]] == [s["successes"] for s in seeds]


@pytest.mark.xdist_group("quick_bench")  # one worker trains the session's quick benchmark
def test_runs_trained_one_at_a_time_equal_those_trained_two_at_a_time(tmp_path, capsys, quick_bench):
    assert quick_bench.entry["config"]["jobs"] == 2
    one, one_work = compared(tmp_path, "jobs1", "--methods", "dagger_gated", "--jobs", "1")
    assert_same_runs(quick_bench, one["runs"], one_work, runs=2)
    printed = capsys.readouterr().out
    # Off a terminal: a line per start, iteration and end of each run, then the total.
    assert printed.count(": training ") == 2 and printed.count(": iteration 2/2") == 2
    assert printed.count(": done in ") == 2 and "2/2 runs done, 0 failed in " in printed
    assert "iter   1 |" not in printed  # a run's own output goes to its log
    logs = sorted((one_work / "path2d").glob(f"*/{cache.LOG_FILE}"))
    assert len(logs) == 2 and all("done: 2 iterations" in log.read_text() for log in logs)


def _two_jobs(tmp_path: Path) -> list[jobs.Job]:
    cfg = bench_settings.Config(quick=True, tasks="path2d", work_dir=str(tmp_path))
    return bench_settings.plan(load_task("path2d"), cfg).jobs("path2d")[:2]


def test_a_run_is_its_task_training_command_with_the_flags_that_differ_from_its_defaults(tmp_path):
    job = _two_jobs(tmp_path)[0]
    command = jobs.training_command(job)
    assert command[1:3] == ["-m", "path2d.dagger_path2d"] and "--overwrite" in command and "--resume" not in command
    assert "--beta-schedule=constant" in command and not any(f.startswith("--seed") for f in command)  # seed 0
    parsed = Path2DConfig(**{**vars(job.cfg), "overwrite": True})
    assert parse_config(Path2DConfig, "", command[3:]) == parsed
    assert shlex.join(command).count("--models-dir") == 1


def test_a_failed_run_is_reported_with_its_log_and_the_others_are_trained(tmp_path, capsys):
    bad, good = _two_jobs(tmp_path)
    bad.folder.mkdir(parents=True)
    Path(bad.cfg.models_dir).write_text("a file where the run's models folder should be")
    with pytest.raises(jobs.TrainingError) as error:
        jobs.train_all([bad, good], lambda todo, progress: jobs.train_locally(todo, progress, 2, 1))
    message = str(error.value)
    assert "\n" not in message and message.startswith("1 of 2 training runs failed: path2d bc seed 0 (exit code 2: ")
    assert f"log {bad.log}" in message and "File exists" in message
    assert cache.progress(good.cfg) == (True, good.cfg.iterations)
    assert "error: " in bad.log.read_text()
    printed = capsys.readouterr().out
    assert "path2d bc seed 0: FAILED (exit code 2: " in printed and f"its log: {bad.log}" in printed
    assert "path2d bc seed 1: done in " in printed and "1/2 runs done, 1 failed in " in printed


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_iterations_are_a_bar_and_the_starts_and_ends_lines(tmp_path):
    first, second = _two_jobs(tmp_path)
    screen = _Terminal()
    progress = jobs.Progress([first, second], screen)
    progress.start(first, 0)
    progress.start(second, 0)
    progress.advance(first, 1)
    progress.end(first)
    progress.end(second, "it broke")
    progress.close()
    text = screen.getvalue()
    assert "iterations:" in text and "1/4" in text and ": iteration 1/2" not in text
    assert "path2d bc seed 0: training " in text and "path2d bc seed 0: done in 0:00; 1/2 runs done" in text
    assert f"path2d bc seed 1: FAILED (it broke); its log: {second.log}\n" in text
    assert text.endswith("1/2 runs done, 1 failed in 0:00\n")


def test_quick_sets_what_the_command_line_leaves_at_its_default():
    assert bench_settings.Config(quick=True).train_seeds == bench_settings.QUICK_BENCH["train_seeds"]
    assert bench_settings.Config(quick=True, train_seeds=1, test_episodes=20).test_episodes == 20
    assert bench_settings.Config(quick=True, train_seeds=1).train_seeds == 1


def test_jobs_default_to_the_cores_over_the_threads_per_run(monkeypatch):
    monkeypatch.setattr(bench_settings, "usable_cores", lambda: 8)
    assert bench_settings.Config().jobs == 8 and bench_settings.Config(threads_per_run=3).jobs == 2
    assert bench_settings.Config(threads_per_run=16).jobs == 1 and bench_settings.Config(jobs=5).jobs == 5
    with pytest.raises(ValueError, match="--jobs is for this machine"):
        bench_settings.Config(jobs=2, ray="auto")


def test_an_evaluation_measures_the_same_in_any_process_after_any_other():
    # franka_pick keeps PyBullet solver state across resets: each evaluation's fresh env keeps it its own.
    def franka(seeds):
        return evaluation.Evaluation("franka_pick", {"image_size": 32}, {}, "", seeds)

    alone = evaluation.play(franka((3, 4)))
    for processes in (1, 2):  # after another evaluation in the same process, and in a process of its own
        before, after = evaluation.play_all([franka((0, 1, 2)), franka((3, 4))], processes, threads=1)
        assert [e.seed for e in after.episodes] == [3, 4] and len(before.episodes) == 3
        for ours, theirs in zip(after.episodes, alone.episodes, strict=True):
            assert (ours.success, ours.final_error, ours.length) == (theirs.success, theirs.final_error, theirs.length)
        assert after.mse == alone.mse and after.mse == 0.0  # the expert drives: its actions are its labels


def test_evaluations_in_processes_measure_what_they_measure_here_and_pass_on_their_errors(tmp_path):
    trained = [tiny_config(tmp_path / f"seed{seed}", iterations=1, seed=seed) for seed in (0, 1)]
    for cfg in trained:
        run_dagger(load_task("path2d"), cfg)
    env, expert_kwargs = trained[0].task_kwargs()[:2]
    expert = evaluation.Evaluation("path2d", env, expert_kwargs, "", (0, 1))
    models = [replace(expert, model=str(Path(cfg.models_dir) / "best.pth")) for cfg in trained]
    played = list(evaluation.play_all([*models, expert], 2, threads=1))
    here = list(evaluation.play_all(models, 1, threads=1))  # in this process
    assert [p.mse for p in played] == [p.mse for p in here] + [0.0] and here[0].mse > 0
    missing = replace(expert, model=str(tmp_path / "missing.pth"))
    with pytest.raises(CheckpointError, match="missing.pth: no such checkpoint file"):
        list(evaluation.play_all([expert, missing], 2, threads=1))


def test_an_evaluation_plays_with_denormals_kept_whatever_training_set():
    # In a fresh interpreter: torch's worker threads keep the flush setting of the thread that
    # started them, so a process that trained a run itself (another test) cannot show it here.
    probe = """
import torch
from bench import evaluation
tiny = torch.tensor([1e-39])  # a denormal float32: flushed to zero where training's setting holds
torch.set_flush_denormal(True)  # as common/dagger.py leaves a process that trained
evaluation.play(evaluation.Evaluation("path2d", {}, {}, "", (0,)))
print((tiny * 1.0).item() > 0)
"""
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.split()[-1] == "True", out.stderr


def test_a_comparison_trains_each_method_with_and_without_the_flags_and_prints_cost_successes_and_drift(
    tmp_path, capsys
):
    flags = ["--quick", "--tasks", "path2d", "--train-seeds", "1", "--work-dir", str(tmp_path)]
    curves, numbers_file = tmp_path / "curves.png", tmp_path / "compared.json"
    run.main(
        [*flags, "--methods", "bc", "--compare", "--batch-size 8", "--curves", str(curves), "--json", str(numbers_file)]
    )
    printed = capsys.readouterr().out
    rows = [line.split() for line in printed.splitlines() if line.startswith("bc ") and "own" in line]
    assert [row[:2] for row in rows] == [["bc", "unpushed"], ["bc", "--batch-size"]]
    assert all(row.count("own") == 1 and any(w.endswith("/6") for w in row) for row in rows)
    assert [row[row.index("unpushed") + 2 :][:3] for row in rows] == [["60", "60", "0"]] * 2  # labels, drove, takeovers
    compared = json.loads(numbers_file.read_text())["path2d"]
    assert list(compared["runs"]) == ["bc", "bc --batch-size 8"] and compared["expert"]["bc"] == {"unpushed": 6}
    (seed0,) = compared["runs"]["bc"]["unpushed"]
    assert seed0["cpu_seconds"] > 0 and seed0["mse_own_states"] > 0 and seed0["mse_expert_states"] > 0
    # Behaviour cloning: the expert labels every step and drives each one alone, with no takeover.
    assert seed0["expert_labels"] == seed0["expert_steps"] == 60 and seed0["takeovers"] == 0
    assert [r["expert_labels"] for r in compared["curves"]["bc"]] == [30, 60] and curves.stat().st_size > 0
    folders = sorted(p.name for p in (tmp_path / "path2d").iterdir() if p.name != "expert_states")
    assert len(folders) == 2 and not (tmp_path / "quick" / "results.json").exists()  # it writes no results
    assert folders[0].startswith("constant1-blend-") and folders[1].startswith("constant1-blend-")


def test_a_pushed_franka_test_episode_plays_the_same_every_time_and_a_push_too_far_is_refused():
    kwargs = load_task("franka_pick").config()().task_kwargs()
    pushed = evaluation.Evaluation("franka_pick", kwargs.env | {"push": 0.1}, kwargs.expert, "", (0,), True)
    first, again = evaluation.play(pushed), evaluation.play(pushed)
    assert len(first.images) > 1 and np.array_equal(np.stack(first.images), np.stack(again.images))
    unpushed = evaluation.play(replace(pushed, env=kwargs.env))
    assert not np.array_equal(first.images[-1], unpushed.images[-1])
    with pytest.raises(ValueError, match=r"--push 0.5: franka_pick's env cannot push \(push must be in \[0, "):
        cfg = bench_settings.Config(tasks="franka_pick", methods="bc", push=0.5)
        compare.compared_settings(load_task("franka_pick"), cfg)
