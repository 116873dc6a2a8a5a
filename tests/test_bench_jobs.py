"""bench.run --jobs: runs trained side by side, each in its own process, are those trained one after another."""

import io
import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from bench import cache, evaluation, jobs, run
from bench.parallel_speed import numbers, run_differences
from common.checkpoint import CheckpointError

pytestmark = pytest.mark.slow  # trains the quick benchmark's runs


def quick(tmp_path: Path, name: str, *flags: str) -> tuple[dict, Path]:
    """bench.run --quick on path2d into tmp_path/name: (its results.json entry, its work dir)."""
    out, work = tmp_path / name / "out", tmp_path / name / "work"
    run.main(["--quick", "--tasks", "path2d", "--out", str(out), "--work-dir", str(work), *flags])
    return json.loads((out / "results.json").read_text())["tasks"]["path2d"], work


def assert_same_runs(work: Path, other: Path) -> None:
    """Both caches hold the same runs, with the same weights and the same dataset shards."""
    assert list(work.rglob("model_*.pth")) and list(work.rglob("iter_*.pkl"))
    assert run_differences(work, other) == []


def test_two_jobs_at_once_train_the_runs_of_one_at_a_time(tmp_path, capsys):
    one, one_work = quick(tmp_path, "jobs1", "--jobs", "1")
    capsys.readouterr()
    two, two_work = quick(tmp_path, "jobs2", "--jobs", "2")
    assert one["config"]["jobs"] == 1 and two["config"]["jobs"] == 2
    assert numbers(two) == numbers(one)
    assert_same_runs(one_work, two_work)
    printed = capsys.readouterr().out
    # Off a terminal: a line per start, iteration and end of each of the 13 runs, then the total.
    assert printed.count(": training ") == 13 and printed.count(": iteration 2/2") == 13
    assert printed.count(": done in ") == 13 and "13/13 runs done, 0 running, 0 failed" in printed
    assert "iter   1 |" not in printed  # a run's own output goes to its log
    logs = sorted((two_work / "path2d").glob(f"*/{cache.LOG_FILE}"))
    assert len(logs) == 13 and all("done: 2 iterations" in log.read_text() for log in logs)


def test_a_failed_run_is_reported_with_its_log_and_the_others_are_trained(tmp_path, capsys):
    cfg = run.Config(quick=True, tasks="path2d", work_dir=str(tmp_path))
    bad, good = run.plan(run.TASKS["path2d"], cfg).jobs("path2d")[:2]
    bad.folder.mkdir(parents=True)
    Path(bad.cfg.models_dir).write_text("a file where the run's models folder should be")
    with pytest.raises(jobs.TrainingError) as error:
        with jobs.Workers(2, threads=1) as workers:
            jobs.train_all([bad, good], workers.train)
    message = str(error.value)
    assert "\n" not in message and message.startswith("1 of 2 training runs failed: path2d bc seed 0 (")
    assert f"log {bad.log}" in message and "FileExistsError" in message
    assert cache.progress(good.cfg) == (True, good.cfg.iterations)
    assert "Traceback" in bad.log.read_text()
    printed = capsys.readouterr().out
    assert "path2d bc seed 0: FAILED (FileExistsError" in printed and f"its log: {bad.log}" in printed
    assert "path2d bc seed 1: done in " in printed


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_live_lines_are_redrawn_in_place(tmp_path):
    cfg = run.Config(quick=True, tasks="path2d", work_dir=str(tmp_path))
    first, second = run.plan(run.TASKS["path2d"], cfg).jobs("path2d")[:2]
    screen = _Terminal()
    board = jobs.Board([first, second], screen)
    board.start(first, 0)
    board.start(second, 0)
    board.advance(first, 1)
    board.end(first)
    board.end(second, "it broke")
    board.close()
    text = screen.getvalue()
    # Each redraw moves up over the lines drawn before (a line per running run, and the total) and clears them.
    assert [text.count(f"\x1b[{n}F\x1b[J") for n in (1, 2, 3)] == [1, 2, 2]
    assert "path2d bc seed 0: iteration 1/2, 0:00 elapsed, ETA 0:00\n" in text
    assert f"path2d bc seed 1: FAILED (it broke); its log: {second.log}\n" in text
    assert text.endswith("\x1b[1F\x1b[J1/2 runs done, 0 running, 1 failed; 0:00 elapsed, ETA 0:00\n")


def test_jobs_default_to_the_cores_over_the_threads_per_run(monkeypatch):
    monkeypatch.setattr(run, "usable_cores", lambda: 8)
    assert run.Config().jobs == 8 and run.Config(threads_per_run=3).jobs == 2
    assert run.Config(threads_per_run=16).jobs == 1 and run.Config(jobs=5).jobs == 5
    with pytest.raises(ValueError, match="--jobs is for this machine"):
        run.Config(jobs=2, ray="auto")


def test_an_evaluation_measures_the_same_in_any_process_after_any_other():
    # franka_pick keeps PyBullet solver state across resets: each evaluation's fresh env keeps it its own.
    def franka(seeds):
        return evaluation.Evaluation("franka_pick", {"image_size": 32}, {}, "", seeds)

    alone = evaluation.play(franka((3, 4)))
    for processes in (1, 2):  # after another evaluation in the same process, and in a process of its own
        with jobs.Workers(processes, threads=1) as workers:
            before, after = evaluation.play_all([franka((0, 1, 2)), franka((3, 4))], workers)
        assert [e.seed for e in after.episodes] == [3, 4] and len(before.episodes) == 3
        for ours, theirs in zip(after.episodes, alone.episodes, strict=True):
            assert (ours.success, ours.final_error, ours.length) == (theirs.success, theirs.final_error, theirs.length)
        assert after.mse == alone.mse and after.mse == 0.0  # the expert drives: its actions are its labels


def test_the_processes_that_trained_play_the_evaluations_and_pass_on_their_errors(tmp_path):
    cfg = run.Config(quick=True, tasks="path2d", work_dir=str(tmp_path))
    trained = run.plan(run.TASKS["path2d"], cfg).jobs("path2d")[:2]
    env, expert_kwargs = trained[0].cfg.task_kwargs()[:2]
    expert = evaluation.Evaluation("path2d", env, expert_kwargs, "", (0, 1))
    models = [replace(expert, model=str(Path(job.cfg.models_dir) / "best.pth")) for job in trained]
    with jobs.Workers(2, threads=1) as workers:
        assert workers.train(trained, jobs.Board(trained, io.StringIO())) == []
        pids = [w.process.pid for w in workers._workers]
        played = list(evaluation.play_all([*models, expert], workers))
        assert [w.process.pid for w in workers._workers] == pids  # no process was started for them
        here = list(evaluation.play_all(models, jobs.Workers(1, threads=1)))  # in this process
        assert [p.mse for p in played] == [p.mse for p in here] + [0.0] and here[0].mse > 0
        missing = replace(expert, model=str(tmp_path / "missing.pth"))
        with pytest.raises(CheckpointError, match="missing.pth: no such checkpoint file"):
            list(evaluation.play_all([expert, missing], workers))
        again = list(evaluation.play_all([expert, expert], workers))  # fresh processes replace those ended
        assert [len(p.episodes) for p in again] == [2, 2] and len(workers._workers) == 2
        killed = workers._workers[0].process
        killed.kill()  # as the OOM killer would
        killed.wait()
        with pytest.raises(jobs.WorkerDied, match=r"its process died \(signal 9\)"):
            list(evaluation.play_all([expert, expert], workers))
        assert killed.pid not in [w.process.pid for w in workers._workers]


def test_an_evaluation_plays_with_denormals_kept_whatever_training_set():
    tiny = torch.tensor([1e-39])  # a denormal float32: flushed to zero where training's setting holds
    torch.set_flush_denormal(True)  # as common/dagger.py leaves a process that trained
    try:
        evaluation.play(evaluation.Evaluation("path2d", {}, {}, "", (0,)))
        assert (tiny * 1.0).item() > 0
    finally:
        torch.set_flush_denormal(False)
