"""Every entry script runs as a module, as a file from the repository root, and as a file from its own folder."""

import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # runs the entry points in subprocesses
ROOT = Path(__file__).resolve().parents[1]
TASK_SCRIPTS = [
    "path2d/dagger_path2d.py",
    "path2d/replay.py",
    "path2d/demo_expert.py",
    "franka_pick/dagger_franka.py",
    "franka_pick/replay.py",
    "franka_pick/demo_expert.py",
]
BENCH_SCRIPTS = sorted(
    str(p.relative_to(ROOT))
    for p in (ROOT / "bench").glob("*.py")
    if p.stem not in ("__init__",) and "def main" in p.read_text()
)


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    env.pop("PYTHONPATH", None)
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("script", TASK_SCRIPTS + BENCH_SCRIPTS)
def test_script_runs_as_a_file_from_the_root(script):
    out = _run([script, "--help"], ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: ")


def test_script_runs_as_a_file_from_its_folder(tmp_path):
    out = _run(["demo_expert.py", "--episodes", "2", "--json", str(tmp_path / "expert.json")], ROOT / "path2d")
    assert out.returncode == 0, out.stderr
    assert "APF expert (robust): 2/2 successes" in out.stdout and (tmp_path / "expert.json").is_file()


def test_script_runs_as_a_module(tmp_path):
    out = _run(["-m", "franka_pick.demo_expert", "--episodes", "1", "--json", str(tmp_path / "e.json")], ROOT)
    assert out.returncode == 0, out.stderr
    # PyBullet's start-up banner goes to stderr: stdout holds this project's lines only.
    assert out.stdout.splitlines() == [
        "episode seed 0: success, 12 steps, final error 0.036",
        "FSM expert: 1/1 successes, mean final error 0.036, outcomes {'success': 1}",
    ]


def _installed() -> bool:
    try:
        importlib.metadata.distribution("dagger-from-pixels")
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


@pytest.mark.skipif(not _installed(), reason="the project is not installed (pip install -e .)")
def test_installed_project_runs_from_any_folder(tmp_path):
    out = _run(["-m", "path2d.demo_expert", "--episodes", "1"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "1/1 successes" in out.stdout
