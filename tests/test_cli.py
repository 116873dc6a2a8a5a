"""Bad input through the real entry points: one line on stderr, exit code 2, nothing changed."""

import os
from pathlib import Path

import pytest
from entry import run_main

from common.dataset import DatasetError, load_shard

pytestmark = pytest.mark.slow  # trains
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--iterations", "-1"], "--iterations must be in [1, 100000]"),
        (["--beta-base", "1.5"], "beta base must be in [0, 1]"),
        (["--mixing", "average"], "invalid choice"),
        (["--image-size", "8"], "--image-size must be in [16, 256]"),
        (["--lr", "abc"], "invalid float value"),
    ],
)
def test_bad_training_flags(tmp_path, args, message):
    out = run_main("path2d.dagger_path2d", "--models-dir", tmp_path / "m", "--data-dir", tmp_path / "d", *args)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and message in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "m").exists() and not (tmp_path / "d").exists()


def test_missing_and_corrupt_checkpoints(tmp_path):
    out = run_main("path2d.replay", str(tmp_path / "nope.pth"))
    assert out.returncode == 2 and "nope.pth: no such checkpoint file" in out.stderr
    junk = tmp_path / "junk.pth"
    junk.write_bytes(os.urandom(2048))
    out = run_main("path2d.replay", str(junk), "--episodes", "1")
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "junk.pth: not a readable checkpoint" in out.stderr
    assert "Traceback" not in out.stderr


def test_help_shows_every_flag_with_its_default():
    out = run_main("path2d.dagger_path2d", "--help")
    assert out.returncode == 0
    for flag in (
        "--iterations",
        "--steps-per-iter",
        "--beta-base",
        "--mixing",
        "--lr",
        "--seed",
        "--models-dir",
        "--data-dir",
        "--device",
    ):
        assert flag in out.stdout
    assert "(default: 0.9)" in out.stdout and "(default: models/path2d)" in out.stdout
    # Grouped by the class that declares each flag: the task's, the run's, the collection schemes'.
    sections = ["DAgger on path2d:", "Settings of a DAgger run that every task shares:", "The flags of the collection"]
    starts = [out.stdout.index(section) for section in sections]
    assert starts == sorted(starts)
    assert starts[0] < out.stdout.index("  --layout-mode") < starts[1] < out.stdout.index("  --models-dir") < starts[2]
    assert starts[2] < out.stdout.index("  --mixing") and starts[2] < out.stdout.index("  --gate-threshold")


def _one_line_error(out, *fragments):
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    for fragment in fragments:
        assert fragment in out.stderr, out.stderr


def test_checkpoints_of_another_task_truncated_or_mismatched(tmp_path):
    import torch

    from common.checkpoint import save_checkpoint

    pretrained = ROOT / "models" / "path2d" / "pretrained.pth"
    ckpt = torch.load(pretrained, weights_only=True)
    other = tmp_path / "franka.pth"
    save_checkpoint(other, **{k: v for k, v in ckpt.items() if k != "format"} | {"task": "franka_pick"})
    _one_line_error(run_main("path2d.replay", str(other)), "franka.pth", "task 'franka_pick', expected 'path2d'")
    cut = tmp_path / "cut.pth"
    cut.write_bytes(pretrained.read_bytes()[:50_000])
    _one_line_error(run_main("path2d.replay", str(cut)), "cut.pth: not a readable checkpoint")
    wrong = tmp_path / "wrong_size.pth"
    save_checkpoint(wrong, **{k: v for k, v in ckpt.items() if k != "format"} | {"policy": {"image_size": 32}})
    _one_line_error(run_main("path2d.replay", str(wrong)), "wrong_size.pth: weights do not fit")


def _tiny_run(tmp_path, *extra):
    return run_main(
        "path2d.dagger_path2d",
        "--iterations",
        "1",
        "--steps-per-iter",
        "20",
        "--train-steps",
        "5",
        "--val-episodes",
        "1",
        "--image-size",
        "32",
        "--models-dir",
        str(tmp_path / "m"),
        "--data-dir",
        str(tmp_path / "d"),
        *extra,
    )


def _snapshot(folder):
    """Every file of the run but its lock, whose content names the last process that held it."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file() and p.name != ".run.lock"}


def test_corrupt_or_crafted_shard_stops_a_resume_and_changes_nothing(tmp_path):
    assert _tiny_run(tmp_path).returncode == 0
    shard = tmp_path / "d" / "iter_001.pkl"
    shard.write_bytes(shard.read_bytes()[:3000])
    before = _snapshot(tmp_path / "m"), _snapshot(tmp_path / "d")
    _one_line_error(_tiny_run(tmp_path, "--iterations", "2", "--resume"), "iter_001.pkl: not the shard this run wrote")
    assert (_snapshot(tmp_path / "m"), _snapshot(tmp_path / "d")) == before

    marker = tmp_path / "ran.txt"
    crafted = b"cbuiltins\nexec\n(V" + f"open({str(marker)!r}, 'w').write('x')".encode() + b"\ntR."
    shard.write_bytes(crafted)
    _one_line_error(_tiny_run(tmp_path, "--iterations", "2", "--resume"), "iter_001.pkl: not the shard this run wrote")
    assert not marker.exists()
    with pytest.raises(DatasetError, match="not a safe dataset shard"):
        load_shard(shard, "path2d", (1, 32, 32), 2)
    assert not marker.exists()


def test_resume_without_a_run_and_resume_with_overwrite(tmp_path):
    _one_line_error(_tiny_run(tmp_path, "--resume"), "no run to resume")
    _one_line_error(_tiny_run(tmp_path, "--resume", "--overwrite"), "--resume and --overwrite exclude each other")
