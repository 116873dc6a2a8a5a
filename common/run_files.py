"""The files of one DAgger run: how a run starts, resumes and saves an iteration.

models_dir holds the manifest `run.json` (which iterations are complete, which is best, and the
SHA-256 of every file each iteration wrote), `metrics.jsonl`, `model_N.pth`, `best.pth`,
`optimizer.pth` and `learning_curve.png`; data_dir holds one dataset shard per iteration.
Everything of iteration i is on disk before the manifest says that i is complete, so a run
killed at any moment resumes from its last complete iteration. A resume trusts only what the
run wrote: each file it reads must have the digest the manifest recorded, and each shard must
carry the run's identity (the digest of its settings: common/identity.py) and its iteration. Paths are not part of
a run's identity, so a run folder moved elsewhere as a whole resumes from its new place.

While a run proceeds it holds an advisory lock on both folders (`.run.lock`), so a second
process cannot resume, overwrite or start the same run beside it.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from torch import nn
from tqdm import tqdm

from common.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from common.dataset import SHARD_GLOB, AggregatedDataset, digest, shard_path
from common.fileio import atomic_write_bytes, missing_folders
from common.identity import PATH_SETTINGS, added_default, differing_setting, run_identity
from common.settings import RECIPES, TaskKwargs

METRICS_FILE = "metrics.jsonl"
MANIFEST_FILE = "run.json"
OPTIMIZER_FILE = "optimizer.pth"
BEST_FILE = "best.pth"
LEARNING_CURVE_FILE = "learning_curve.png"
LOCK_FILE = ".run.lock"
MANIFEST_FORMAT = "dagger-run/3"


class ResumeError(ValueError):
    """A run that cannot be resumed: nothing saved, saved with other settings, or files it did not write."""


class RunLockedError(RuntimeError):
    """Another process is running the same run."""


def validation_score(row: dict[str, Any]) -> tuple[float, float]:
    """How an iteration ranks for best.pth: validation success first, then lower mean final error; one not
    validated (--val-every) below all."""
    if row["val_success_rate"] is None:
        return -math.inf, -math.inf
    return row["val_success_rate"], -row["val_mean_final_error"]


def read_manifest(models_dir: Path, task: str | None = None) -> dict[str, Any] | None:
    """The manifest in `models_dir`, once its structure is shown to be the one this code writes.

    Args:
        models_dir: the run's models folder.
        task: when given, the task the run must be of.

    Returns:
        The manifest; None where there is none, or one of another format.

    Raises:
        ResumeError: naming the file, when it is not JSON, or not a manifest (of `task`) of any format.
    """
    path = models_dir / MANIFEST_FILE
    try:
        manifest = json.loads(path.read_text())
    except (FileNotFoundError, NotADirectoryError):  # no run there; one that starts will say why it cannot
        return None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ResumeError(f"{path}: unreadable run manifest ({type(e).__name__})") from None
    malformed = ResumeError(f"{path}: malformed run manifest (wrong task, types or keys)")
    # What every format has written: a manifest without it is no run's, one with it may be an older run's.
    if not (
        isinstance(manifest, dict)
        and isinstance(manifest.get("config"), dict)
        and isinstance(manifest.get("run_id"), str)
        and isinstance(manifest.get("completed_iterations"), int)
    ):
        raise malformed
    if manifest.get("format") != MANIFEST_FORMAT:
        return None
    done, best, files = manifest["completed_iterations"], manifest.get("best_iteration"), manifest.get("files")
    well_formed = (
        isinstance(manifest.get("task"), str)
        and task in (None, manifest["task"])
        and isinstance(best, int)
        and 0 <= best <= done
        and isinstance(files, dict)
        and sorted(files, key=int) == [str(i) for i in range(1, done + 1)]
        and all(isinstance(f, dict) and all(isinstance(v, str) for v in f.values()) for f in files.values())
        and isinstance(manifest.get("optimizer"), str)
    )
    if not well_formed:
        raise malformed
    return manifest


def moved_manifest(manifest: bytes, cfg: Any) -> bytes:
    """A manifest (its bytes) with the run's folders set to `cfg`'s: for a run whose files were copied elsewhere."""
    content = json.loads(manifest)
    content["config"] |= {name: getattr(cfg, name) for name in PATH_SETTINGS}
    return _manifest_bytes(content)


def _manifest_bytes(manifest: dict[str, Any]) -> bytes:
    return json.dumps(manifest, indent=2).encode()


def saved_rows(models_dir: Path) -> list[dict[str, Any]]:
    """The metrics rows of the run in `models_dir`, one per complete iteration."""
    return [json.loads(line) for line in (models_dir / METRICS_FILE).read_text().splitlines()]


def resume_reads(models_dir: Path, data_dir: Path) -> list[Path]:
    """The files that resuming the run in these folders reads, for a runner that ships a run elsewhere.

    Nothing where there is no manifest of this format; else the manifest and, once an iteration is
    complete, the metrics, the optimizer state, the last and the best model and every dataset shard.

    Raises:
        ResumeError: the manifest is unreadable or malformed.
    """
    manifest = read_manifest(models_dir)
    if manifest is None:
        return []
    done, best = manifest["completed_iterations"], manifest["best_iteration"]
    names = [MANIFEST_FILE]
    if done:
        names += [METRICS_FILE, OPTIMIZER_FILE, f"model_{done}.pth", f"model_{best}.pth"]
    shards = [shard_path(data_dir, i) for i in range(1, done + 1)]
    return list(dict.fromkeys([*(models_dir / name for name in names), *shards]))


def _metrics_line(row: dict[str, Any]) -> str:
    return json.dumps(row) + "\n"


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
        self.run_id = run_identity(cfg)
        self.models_dir = Path(cfg.models_dir)
        self.data_dir = Path(cfg.data_dir)
        self._locks: list[int] = []
        self._digests: dict[str, dict[str, str]] = {}  # iteration -> file name -> digest
        self._optimizer_digest = ""

    def model_path(self, iteration: int) -> Path:
        return self.models_dir / f"model_{iteration}.pth"

    def open(self) -> int:
        """Lock the run, then resume it (cfg.resume) or start it anew; return the completed iterations.

        A command that fails here leaves no folder behind that it created.
        """
        created = missing_folders(self.models_dir, self.data_dir)
        try:
            for folder in (self.models_dir, self.data_dir):
                folder.mkdir(parents=True, exist_ok=True)
            self._lock()
            if self.cfg.resume:
                done = self._check_resumable()
            else:
                self._start_fresh()
                self._write_manifest(0, 0)
                done = 0
        except BaseException:
            self.close()
            for folder in reversed(created):
                (folder / LOCK_FILE).unlink(missing_ok=True)
                if folder.is_dir() and not any(folder.iterdir()):
                    folder.rmdir()
            raise
        for stale in list(self.models_dir.glob(".*.tmp")) + list(self.data_dir.glob(".*.tmp")):
            stale.unlink()  # temporaries of writes that a killed run never finished
        return done

    def close(self) -> None:
        """Release the run's locks."""
        for fd in self._locks:
            os.close(fd)
        self._locks = []

    def _lock(self) -> None:
        for folder in dict.fromkeys((self.models_dir.resolve(), self.data_dir.resolve())):
            path = folder / LOCK_FILE
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise RunLockedError(f"{path}: process {holder} is running this run; wait for it to end") from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            self._locks.append(fd)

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

    def _read_manifest(self) -> dict[str, Any]:
        """The saved manifest, once its structure is shown to be the one this code writes."""
        manifest = read_manifest(self.models_dir, self.task)
        if manifest is None:
            path = self.models_dir / MANIFEST_FILE
            if path.exists():
                raise ResumeError(f"{path}: not a run manifest of this version (format {MANIFEST_FORMAT} expected)")
            raise ResumeError(f"{path}: no run to resume (start one without --resume)")
        return manifest

    def _check_resumable(self) -> int:
        """The saved run's completed iterations, once its settings are shown to agree with cfg."""
        manifest = self._read_manifest()
        saved, done = manifest["config"], manifest["completed_iterations"]
        name = differing_setting(saved, self.cfg)
        if name is not None:
            flag = "--" + name.replace("_", "-")
            used = saved.get(name, added_default(type(self.cfg), name))
            hint = " (--recipe report sets the report's training settings)" if name in RECIPES["report"] else ""
            raise ResumeError(f"cannot resume: {flag} is {self.config[name]!r} but the saved run used {used!r}{hint}")
        if manifest["run_id"] != self.run_id:  # every setting agrees: the demonstrations, or a default moved
            why = "another --demos shard?" if self.cfg.demos else "saved before a default it holds changed"
            raise ResumeError(
                f"{self.models_dir / MANIFEST_FILE}: the manifest's run identity does not match its settings ({why}); "
                "start it anew with --overwrite"
            )
        if self.cfg.beta_schedule == "linear" and saved.get("iterations") != self.cfg.iterations:
            raise ResumeError("cannot resume: a linear beta schedule depends on --iterations, which differs")
        if done > self.cfg.iterations:
            raise ResumeError(f"cannot resume: the saved run completed {done} iterations, more than --iterations")
        self._digests = manifest["files"]
        self._optimizer_digest = manifest["optimizer"]
        return done

    def _write_manifest(self, done: int, best: int) -> None:
        manifest = {
            "format": MANIFEST_FORMAT,
            "task": self.task,
            "config": self.config,
            "run_id": self.run_id,
            "completed_iterations": done,
            "best_iteration": best,
            "files": self._digests,
            "optimizer": self._optimizer_digest,
        }
        atomic_write_bytes(self.models_dir / MANIFEST_FILE, _manifest_bytes(manifest))

    def _verified_bytes(self, path: Path, expected: str) -> bytes:
        """The file's bytes, once they are shown to be those the run wrote."""
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise ResumeError(f"{path}: missing; the run wrote it and cannot resume without it") from None
        if digest(data) != expected:
            raise ResumeError(f"{path}: not the file this run wrote (content differs)")
        return data

    def _verified_checkpoint(self, path: Path, expected: str) -> dict[str, Any]:
        self._verified_bytes(path, expected)
        return load_checkpoint(path, self.task)

    def restore(
        self, done: int, policy: nn.Module, optimizer: torch.optim.Optimizer, dataset: AggregatedDataset
    ) -> tuple[list[dict[str, Any]], int]:
        """Load iterations 1..done into the dataset, the policy and the optimizer, verifying every file.

        Returns:
            (the metrics rows of those iterations, the best iteration among them).

        Raises:
            ResumeError, DatasetError, CheckpointError: naming the file that is not what the run wrote.
        """
        metrics_path = self.models_dir / METRICS_FILE
        lines = self._verified_lines(metrics_path, done)
        rows = [json.loads(line) for line in lines]
        dataset.load([self._digests[str(i)]["shard"] for i in range(1, done + 1)])
        model_path, optimizer_path = self.model_path(done), self.models_dir / OPTIMIZER_FILE
        model = self._verified_checkpoint(model_path, self._digests[str(done)]["model"])
        saved_optimizer = self._verified_checkpoint(optimizer_path, self._optimizer_digest)
        try:
            policy.load_state_dict(model["state_dict"])
        except (KeyError, TypeError, ValueError, RuntimeError):
            raise CheckpointError(f"{model_path}: its weights do not fit this run's policy") from None
        try:
            optimizer.load_state_dict(saved_optimizer["optimizer"])
        except (KeyError, TypeError, ValueError, RuntimeError):
            raise CheckpointError(f"{optimizer_path}: its optimizer state does not fit this run's policy") from None
        best = max(rows, key=validation_score)["iteration"]
        # A run killed between writing best.pth and its manifest left the best of an unfinished iteration.
        data = self._verified_bytes(self.model_path(best), self._digests[str(best)]["model"])
        atomic_write_bytes(self.models_dir / BEST_FILE, data)
        tqdm.write(f"resuming after iteration {done} with {len(dataset)} samples")
        return rows, best

    def _verified_lines(self, path: Path, done: int) -> list[str]:
        """The first `done` lines of metrics.jsonl, each shown to be the row the run wrote."""
        try:
            lines = path.read_text().splitlines(keepends=True)
        except FileNotFoundError:
            raise ResumeError(f"{path}: missing; the run wrote it and cannot resume without it") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ResumeError(f"{path}: unreadable ({type(e).__name__})") from None
        if len(lines) < done:
            raise ResumeError(f"{path}: {len(lines)} rows, but the run completed {done} iterations")
        for i, line in enumerate(lines[:done], start=1):
            if digest(line.encode()) != self._digests[str(i)]["metrics"]:
                raise ResumeError(f"{path}: row {i} is not the one this run wrote")
        return lines[:done]

    def save_iteration(
        self,
        state: dict[str, torch.Tensor],
        optimizer_state: dict[str, Any],
        kwargs: TaskKwargs,
        rows: list[dict[str, Any]],
        best: int,
        shard_digest: str,
    ) -> int:
        """Write the checkpoint, best.pth, optimizer state and metrics of the iteration `rows[-1]`, then the manifest;
        return the best iteration so far.

        Args:
            state: the policy's weights after the iteration, on the CPU.
            optimizer_state: the optimizer's state_dict after the iteration.
            shard_digest: the digest of the iteration's shard, already written.

        Raises:
            FloatingPointError: the weights hold NaN or infinity; nothing of this iteration is saved.
        """
        row = rows[-1]
        i = row["iteration"]
        _check_finite(state, row)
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
        optimizer_data = save_checkpoint(
            self.models_dir / OPTIMIZER_FILE, task=self.task, iteration=i, optimizer=optimizer_state
        )
        atomic_write_bytes(self.models_dir / METRICS_FILE, "".join(map(_metrics_line, rows)).encode())
        self._digests[str(i)] = {
            "shard": shard_digest,
            "model": digest(data),
            "metrics": digest(_metrics_line(row).encode()),
        }
        self._optimizer_digest = digest(optimizer_data)
        self._write_manifest(i, best)
        return best


def _check_finite(state: dict[str, torch.Tensor], row: dict[str, Any]) -> None:
    """Raise FloatingPointError when an iteration's weights or losses hold NaN or infinity."""
    i = row["iteration"]
    if not all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point()):
        raise FloatingPointError(f"iteration {i}: the trained weights are not finite; nothing of it was saved")
    if not all(math.isfinite(row[k]) for k in ("train_loss", "val_loss")):
        raise FloatingPointError(f"iteration {i}: the training loss is not finite; nothing of it was saved")
