"""The benchmark's cache of training runs: one folder per run, named by a hash of its settings.

A run whose manifest says it completed with those settings is reused; an unfinished one is
resumed; anything else in its folder is replaced. WORK_DIR/TASK/NAME/ holds the run's models/
and data/ (as the training script writes them) and timing.json, the wall time of the call that
trained it.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from common.dagger import DaggerConfig, run_dagger
from common.fileio import atomic_write_bytes
from common.run_files import MANIFEST_FILE, METRICS_FILE, RESUME_MAY_CHANGE
from common.task import Task

# Config fields that neither the data nor the weights depend on; the cache key leaves them out.
NOT_SETTINGS = (set(RESUME_MAY_CHANGE) - {"iterations"}) | {"models_dir", "data_dir"}


def settings_key(config: dict[str, Any]) -> str:
    """Hash of the settings that a run's data and weights depend on.

    Args:
        config: a training config as a dict (dataclasses.asdict, or a manifest's "config").
    """
    kept = {k: v for k, v in config.items() if k not in NOT_SETTINGS}
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()[:12]


def _read_json(path: Path) -> Any:
    """The file's JSON, or None when it does not exist."""
    return json.loads(path.read_text()) if path.exists() else None


@dataclass
class Run:
    """A complete training run in the cache.

    Attributes:
        cfg: its config, pointing at its models and data folders.
        rows: its metrics, one per iteration.
        wall_seconds: wall time of the call that finished it; None if that was not recorded.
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


def train(task: Task, cfg: DaggerConfig, work_dir: Path) -> Run:
    """Train `cfg`'s run in its cache folder, unless a complete run with these settings is there.

    Args:
        task: the task to train on.
        cfg: the run's settings; its models_dir and data_dir are replaced by the cache folder's.
        work_dir: the cache, one folder per task.

    Returns:
        The complete run.
    """
    key = settings_key(asdict(cfg))
    training = f"retrain{cfg.retrain_epochs}" if cfg.retrain_epochs else f"warm{cfg.train_steps}"
    name = f"{cfg.beta_schedule}{cfg.beta_base:g}-{cfg.mixing}-{training}-seed{cfg.seed}-{key}"
    folder = work_dir / task.name / name
    cfg = replace(cfg, models_dir=str(folder / "models"), data_dir=str(folder / "data"))
    manifest = _read_json(folder / "models" / MANIFEST_FILE)
    same = manifest is not None and settings_key(manifest["config"]) == key
    done = manifest["completed_iterations"] if same else 0
    timing_path = folder / "timing.json"
    if done < cfg.iterations:
        resuming = f", resuming after iteration {done}" if done else ""
        print(f"{task.name}: training {folder.name}{resuming}", flush=True)
        start = time.perf_counter()
        run_dagger(task, replace(cfg, resume=same, overwrite=not same))
        timing = {"wall_seconds": time.perf_counter() - start, "resumed_after_iteration": done}
        atomic_write_bytes(timing_path, json.dumps(timing).encode())
    timing = _read_json(timing_path) or {}
    rows = [json.loads(line) for line in (folder / "models" / METRICS_FILE).read_text().splitlines()]
    return Run(cfg, rows, timing.get("wall_seconds"), timing.get("resumed_after_iteration"))
