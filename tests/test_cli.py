"""Bad input through the real entry points: one line on stderr, exit code 2, nothing changed."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args, cwd=ROOT):
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--iterations", "-1"], "--iterations must be >= 1"),
        (["--beta-base", "1.5"], "beta base must be in [0, 1]"),
        (["--mixing", "average"], "invalid choice"),
        (["--image-size", "8"], "--image-size must be >= 16"),
        (["--lr", "abc"], "invalid float value"),
    ],
)
def test_bad_training_flags(tmp_path, args, message):
    out = _run("path2d.dagger_path2d", "--models-dir", str(tmp_path / "m"), "--data-dir", str(tmp_path / "d"), *args)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and message in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "m").exists() and not (tmp_path / "d").exists()


def test_missing_and_corrupt_checkpoints(tmp_path):
    out = _run("path2d.replay", str(tmp_path / "nope.pth"))
    assert out.returncode == 2 and "nope.pth: no such checkpoint file" in out.stderr
    junk = tmp_path / "junk.pth"
    junk.write_bytes(os.urandom(2048))
    out = _run("path2d.replay", str(junk), "--episodes", "1")
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "junk.pth: not a readable checkpoint" in out.stderr
    assert "Traceback" not in out.stderr


def test_help_shows_every_flag_with_its_default():
    out = _run("path2d.dagger_path2d", "--help")
    assert out.returncode == 0
    for flag in ("--iterations", "--steps-per-iter", "--beta-base", "--mixing", "--lr", "--seed",
                 "--models-dir", "--data-dir", "--device"):
        assert flag in out.stdout
    assert "(default: 0.9)" in out.stdout and "(default: models/path2d)" in out.stdout
