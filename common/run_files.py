"""The files of one DAgger run: how a run starts, resumes and saves an iteration.

models_dir holds the manifest `run.json` (which iterations are complete and which is best),
`metrics.jsonl`, `model_N.pth`, `best.pth`, `optimizer.pth` and `learning_curve.png`; data_dir
holds one dataset shard per iteration. Everything of iteration i is on disk before the manifest
says that i is complete, so a run killed at any moment resumes from its last complete iteration.
"""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import torch
from torch import nn
from tqdm import tqdm

from common.checkpoint import load_checkpoint, save_checkpoint
from common.dataset import SHARD_GLOB, AggregatedDataset
from common.fileio import atomic_write_bytes
from common.task import TaskKwargs

METRICS_FILE = "metrics.jsonl"
MANIFEST_FILE = "run.json"
OPTIMIZER_FILE = "optimizer.pth"
BEST_FILE = "best.pth"
LEARNING_CURVE_FILE = "learning_curve.png"
# Settings a resumed run may change: they alter neither the data nor the weights.
RESUME_MAY_CHANGE = ("iterations", "resume", "overwrite", "progress", "device", "verbose")


class ResumeError(ValueError):
    """A run that cannot be resumed: nothing saved, or saved with other settings."""


def validation_score(row: dict[str, Any]) -> tuple[float, float]:
    """How an iteration ranks for best.pth: validation success first, then lower mean final error."""
    return row["val_success_rate"], -row["val_mean_final_error"]


class RunFiles:
    """Reads and writes one run's files.

    Args:
        task: the task's name, written into the manifest, checkpoints and shards.
        cfg: the run's settings (a DaggerConfig); its fields are saved in the manifest and
            compared on resume.
    """

    def __init__(self, task: str, cfg: Any) -> None:
        self.task = task
        self.cfg = cfg
        self.config = asdict(cfg)
        self.models_dir = Path(cfg.models_dir)
        self.data_dir = Path(cfg.data_dir)

    def model_path(self, iteration: int) -> Path:
        return self.models_dir / f"model_{iteration}.pth"

    def open(self) -> int:
        """Resume the saved run (cfg.resume) or start a new one; return the completed iterations."""
        if self.cfg.resume:
            done = self._check_resumable()
        else:
            self._start_fresh()
            self.models_dir.mkdir(parents=True, exist_ok=True)
            self.data_dir.mkdir(parents=True, exist_ok=True)
            self._write_manifest(0, 0)
            done = 0
        for stale in list(self.models_dir.glob(".*.tmp")) + list(self.data_dir.glob(".*.tmp")):
            stale.unlink()  # temporaries of writes that a killed run never finished
        return done

    def _start_fresh(self) -> None:
        """Check nothing would be overwritten (unless --overwrite), then clear the run's files."""
        models_dir, data_dir = self.models_dir, self.data_dir
        existing = [p for p in (models_dir / MANIFEST_FILE, models_dir / METRICS_FILE) if p.exists()]
        existing += sorted(data_dir.glob(SHARD_GLOB))[:1] + sorted(models_dir.glob("model_*.pth"))[:1]
        if existing and not self.cfg.overwrite:
            raise FileExistsError(
                f"a run already exists ({existing[0]}); pass --resume to continue it, --overwrite to replace it, "
                "or choose other --models-dir/--data-dir"
            )
        for path in list(data_dir.glob(SHARD_GLOB)) + list(models_dir.glob("model_*.pth")):
            path.unlink()
        for name in (MANIFEST_FILE, METRICS_FILE, OPTIMIZER_FILE, BEST_FILE, LEARNING_CURVE_FILE):
            (models_dir / name).unlink(missing_ok=True)

    def _check_resumable(self) -> int:
        """The saved run's completed iterations, once its config is shown to agree with cfg."""
        path = self.models_dir / MANIFEST_FILE
        try:
            manifest = json.loads(path.read_text())
            saved, done = manifest["config"], int(manifest["completed_iterations"])
        except FileNotFoundError:
            raise ResumeError(f"{path}: no run to resume (start one without --resume)") from None
        except (OSError, ValueError, KeyError, TypeError):
            raise ResumeError(f"{path}: unreadable run manifest") from None
        # A setting added after the run was saved is taken at its default, the value the run had.
        defaults = {f.name: f.default for f in fields(self.cfg)}
        for name, value in self.config.items():
            if name not in RESUME_MAY_CHANGE and saved.get(name, defaults[name]) != value:
                flag = "--" + name.replace("_", "-")
                raise ResumeError(
                    f"cannot resume: {flag} is {value!r} but the saved run used {saved.get(name, defaults[name])!r}"
                )
        if self.cfg.beta_schedule == "linear" and saved.get("iterations") != self.cfg.iterations:
            raise ResumeError("cannot resume: a linear beta schedule depends on --iterations, which differs")
        if done > self.cfg.iterations:
            raise ResumeError(f"cannot resume: the saved run completed {done} iterations, more than --iterations")
        return done

    def _write_manifest(self, done: int, best: int) -> None:
        manifest = {"task": self.task, "config": self.config, "completed_iterations": done, "best_iteration": best}
        atomic_write_bytes(self.models_dir / MANIFEST_FILE, json.dumps(manifest, indent=2).encode())

    def restore(
        self, done: int, policy: nn.Module, optimizer: torch.optim.Optimizer, dataset: AggregatedDataset
    ) -> tuple[list[dict[str, Any]], int]:
        """Load iterations 1..done into the dataset, the policy and the optimizer.

        Returns:
            (the metrics rows of those iterations, the best iteration among them).
        """
        dataset.load(done)
        policy.load_state_dict(load_checkpoint(self.model_path(done), self.task)["state_dict"])
        optimizer.load_state_dict(load_checkpoint(self.models_dir / OPTIMIZER_FILE, self.task)["optimizer"])
        rows = [json.loads(line) for line in (self.models_dir / METRICS_FILE).read_text().splitlines()[:done]]
        best = max(rows, key=validation_score)["iteration"]
        # A run killed between writing best.pth and its manifest left the best of an unfinished iteration.
        atomic_write_bytes(self.models_dir / BEST_FILE, self.model_path(best).read_bytes())
        tqdm.write(f"resuming after iteration {done} with {len(dataset)} samples")
        return rows, best

    def save_iteration(
        self,
        policy: nn.Module,
        optimizer: torch.optim.Optimizer,
        kwargs: TaskKwargs,
        rows: list[dict[str, Any]],
        best: int,
    ) -> int:
        """Write the checkpoint, best.pth, optimizer state and metrics of the iteration `rows[-1]`, then the manifest.

        Returns:
            The best iteration so far.
        """
        row = rows[-1]
        i = row["iteration"]
        state = {k: v.detach().cpu() for k, v in policy.state_dict().items()}
        data = save_checkpoint(
            self.model_path(i),
            task=self.task,
            env=kwargs.env,
            expert=kwargs.expert,
            policy=kwargs.policy,
            state_dict=state,
            config=self.config,
            iteration=i,
            metrics=row,
        )
        if not best or validation_score(row) > validation_score(rows[best - 1]):
            best = i
            atomic_write_bytes(self.models_dir / BEST_FILE, data)
        save_checkpoint(self.models_dir / OPTIMIZER_FILE, task=self.task, iteration=i, optimizer=optimizer.state_dict())
        atomic_write_bytes(self.models_dir / METRICS_FILE, "".join(json.dumps(r) + "\n" for r in rows).encode())
        self._write_manifest(i, best)
        return best
