"""The benchmark's cache of training runs: one folder per run, named by a hash of its settings.

A run whose manifest says it completed with those settings is reused; an unfinished one is
resumed; anything else in its folder is replaced. WORK_DIR/TASK/NAME/ holds the run's models/
and data/ (as the training script writes them), train.log (what its training printed) and
timing.json, the training time of the call that finished it (bench/jobs.py, bench/ray_runs.py).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from common.dagger import run_dagger
from common.fileio import atomic_write_bytes
from common.identity import PATH_SETTINGS, RESUME_MAY_CHANGE, run_identity, same_run
from common.run_files import read_manifest, saved_rows
from common.settings import DaggerConfig
from common.task import Task

# Config fields that neither the data nor the weights depend on, nor the run's length: results.json leaves them out.
NOT_SETTINGS = (set(RESUME_MAY_CHANGE) - {"iterations"}) | set(PATH_SETTINGS)
LOG_FILE = "train.log"
TIMING_FILE = "timing.json"


def settings_key(cfg: DaggerConfig) -> str:
    """A short hash of the run's identity and length: what a run's cache folder is named by."""
    return hashlib.sha256(f"{run_identity(cfg)}:{cfg.iterations}".encode()).hexdigest()[:12]


def _read_json(path: Path) -> Any:
    """The file's JSON, or None when it does not exist.

    Raises:
        ValueError: naming the file, when it is not JSON.
    """
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{path}: unreadable ({type(e).__name__}); delete its run folder to train it again") from None


def place(task: str, cfg: DaggerConfig, work_dir: Path) -> DaggerConfig:
    """`cfg` with its models_dir and data_dir in the run's cache folder, WORK_DIR/TASK/NAME.

    Args:
        task: the task's name.
        cfg: the run's settings.
        work_dir: the cache, one folder per task.
    """
    training = f"retrain{cfg.retrain_epochs}" if cfg.retrain_epochs else f"warm{cfg.train_steps}"
    name = f"{cfg.beta_schedule}{cfg.beta_base:g}-{cfg.mixing}-{training}-seed{cfg.seed}-{settings_key(cfg)}"
    folder = work_dir / task / name
    return replace(cfg, models_dir=str(folder / "models"), data_dir=str(folder / "data"))


def folder(cfg: DaggerConfig) -> Path:
    """The cache folder of a config that `place` returned."""
    return Path(cfg.models_dir).parent


def progress(cfg: DaggerConfig) -> tuple[bool, int]:
    """Whether the run's cache folder holds a run with these settings, and how many iterations it completed.

    Args:
        cfg: a config that `place` returned.

    Returns:
        (same settings, completed iterations): (False, 0) for an empty folder or another run's files.
    """
    try:
        manifest = read_manifest(Path(cfg.models_dir))
    except ValueError as e:
        raise ValueError(f"{e}; delete its run folder to train it again") from None
    if manifest is None or not same_run(manifest, cfg):
        return False, 0
    return True, manifest["completed_iterations"]


def write_timing(cfg: DaggerConfig, seconds: float, resumed_after: int) -> None:
    """Record the training time of the call that finished the run, and the iterations done before that call."""
    timing = {"wall_seconds": seconds, "resumed_after_iteration": resumed_after}
    atomic_write_bytes(folder(cfg) / TIMING_FILE, json.dumps(timing).encode())


def train(task: Task, cfg: DaggerConfig, stop_after: int | None = None) -> None:
    """Train `cfg`'s run in its cache folder, in this process, resuming it or replacing another run's files.

    Args:
        task: the task to train on.
        cfg: a config that `place` returned.
        stop_after: stop once this iteration is complete (default: the last).
    """
    same, done = progress(cfg)
    resuming = f", resuming after iteration {done}" if done else ""
    print(f"{task.name}: training {folder(cfg).name}{resuming}", flush=True)
    run_dagger(task, replace(cfg, resume=same, overwrite=not same), stop_after)


@dataclass
class Run:
    """A complete training run in the cache.

    Attributes:
        cfg: its config, pointing at its models and data folders.
        rows: its metrics, one per iteration.
        wall_seconds: training time of the call that finished it; None if that was not recorded.
        resumed_after: iterations that an earlier, interrupted call had done (not in wall_seconds).
    """

    cfg: DaggerConfig
    rows: list[dict[str, Any]]
    wall_seconds: float | None
    resumed_after: int | None

    @property
    def models_dir(self) -> Path:
        """Where its model_N.pth, best.pth and metrics are."""
        return Path(self.cfg.models_dir)

    @property
    def name(self) -> str:
        """Its cache folder's name."""
        return self.models_dir.parent.name


def load(cfg: DaggerConfig) -> Run:
    """The complete run of a config that `place` returned.

    Raises:
        ValueError: the cache holds no complete run with these settings.
    """
    same, done = progress(cfg)
    if not same or done < cfg.iterations:
        raise ValueError(f"{folder(cfg)}: no complete run with these settings in the cache")
    timing = _read_json(folder(cfg) / TIMING_FILE) or {}
    rows = saved_rows(Path(cfg.models_dir))
    return Run(cfg, rows, timing.get("wall_seconds"), timing.get("resumed_after_iteration"))
