"""Write a DAgger run's aggregated dataset D as a Minari dataset, exactly, with every sample's story.

python -m common.export data/franka_pick --minari dagger/franka_pick-v0
python -m common.export data/path2d --minari dagger/path2d-v0 --minari-root datasets

Needs the extra: pip install -e '.[minari]'. The run's manifest (its models folder: found beside
the data folder as the training scripts and the benchmark's cache lay them out, or --models-dir)
vouches for every shard by its digest and gives the task and the settings. One Minari episode per
collected episode, or part of one per iteration (common/minari_io.py). The dataset's metadata names
the task, the run's settings and the manifest's SHA-256 (under "dagger_run"); its env spec is the
task's registered env with the run's settings, so `dataset.recover_environment()` builds it. The
dataset is written beside the Minari root's others and moved into place whole, so a killed export
leaves none half written.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import json
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass, fields, replace
from typing import Any

import gymnasium as gym

from common.cli import arg, run_script
from common.dataset import DatasetError, ShardIdentity, digest, load_shard, shard_path
from common.minari_io import episode_buffers, minari, minari_root, store_contiguously
from common.run_files import MANIFEST_FILE, read_manifest
from common.settings import TaskKwargs
from common.task import ROOT, Task, load_task

PROG = "python -m common.export"


@dataclass
class Config:
    """Write a run's D as a Minari dataset."""

    data_dir: str = arg("", "the run's data folder, of iter_NNN.pkl shards", positional=True)
    minari: str = arg("", "the dataset's id, (namespace/)name-vN, e.g. dagger/franka_pick-v0")
    minari_root: str = arg("", "Minari's datasets folder (empty: Minari's own, MINARI_DATASETS_PATH or ~/.minari)")
    models_dir: str = arg("", "the run's models folder, where its run.json is (empty: found beside --data-dir)")
    author: str = arg("", "the dataset's author, for its metadata")
    author_email: str = arg("", "the author's email, for its metadata")

    def __post_init__(self) -> None:
        if not self.minari:
            raise ValueError("--minari: give the dataset's id")
        minari().dataset.minari_dataset.parse_dataset_id(self.minari)  # one line naming the form an id must have
        if not Path(self.data_dir).is_dir():
            raise ValueError(f"{self.data_dir}: no such data folder")


def find_manifest(data_dir: Path, models_dir: str) -> tuple[Path, dict[str, Any]]:
    """The run's manifest: in `models_dir`, else beside `data_dir` (models/NAME for data/NAME, or ../models)."""
    candidates = [Path(models_dir)] if models_dir else [data_dir.parent.parent / "models" / data_dir.name]
    candidates += [] if models_dir else [data_dir.parent / "models"]
    for folder in candidates:
        manifest = read_manifest(folder)
        if manifest is not None:
            return folder, manifest
    raise ValueError(f"{data_dir}: no run manifest found in {', '.join(map(str, candidates))}; give --models-dir")


def run_kwargs(task: Task, saved: dict[str, Any]) -> TaskKwargs:
    """The builders' keyword arguments of a saved run's config (its files and demonstrations aside)."""
    config = task.config()
    known = {f.name for f in fields(config)}
    return config(**{k: v for k, v in saved.items() if k in known} | {"demos": "", "tensorboard": ""}).task_kwargs()


def read_run(
    data_dir: Path, models_dir: str
) -> tuple[Task, dict[str, Any], Path, list[dict[str, Any]], tuple[gym.Space, gym.Space]]:
    """The run's task, manifest, manifest path, shards (each checked against the manifest) and its env's
    observation and action spaces."""
    folder, manifest = find_manifest(data_dir, models_dir)
    task = load_task(manifest["task"])
    env = task.make_env(**run_kwargs(task, manifest["config"]).env)
    env.close()
    space = env.action_space
    shards = []
    for i in range(1, manifest["completed_iterations"] + 1):
        expected = ShardIdentity(manifest["run_id"], i, manifest["files"][str(i)]["shard"])
        shard = load_shard(
            shard_path(data_dir, i), task.name, env.observation_space.shape, space.shape[0], expected=expected
        )
        shards.append(shard)
    if not shards:
        raise ValueError(f"{folder / MANIFEST_FILE}: the run has no complete iteration to export")
    return task, manifest, folder / MANIFEST_FILE, shards, (env.observation_space, space)


def code_permalink() -> str | None:
    """The commit of this checkout, where it is one: the code that wrote the dataset."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"git commit {commit}"


def export(cfg: Config) -> None:
    """Write the dataset and print what it holds."""
    start = time.perf_counter()
    with minari_root(cfg.minari_root) as root:
        target = root / cfg.minari
        if target.exists():
            raise ValueError(f"--minari: {target} exists; choose another id or delete it")
        task, manifest, manifest_path, shards, (observations, actions) = read_run(Path(cfg.data_dir), cfg.models_dir)
        module, buffers = minari(), episode_buffers(shards)
        spec = replace(gym.spec(task.env_id), kwargs=run_kwargs(task, manifest["config"]).env) if task.env_id else None
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=root, prefix=".export-") as staging, minari_root(staging):
            with warnings.catch_warnings():  # Minari asks for an author, which is the user's to give
                warnings.filterwarnings("ignore", message="`author", category=UserWarning)
                module.create_dataset_from_buffers(
                    cfg.minari,
                    buffers,
                    env=spec,
                    eval_env=spec,
                    code_permalink=code_permalink(),
                    author=cfg.author or None,
                    author_email=cfg.author_email or None,
                    observation_space=observations,
                    action_space=actions,
                    algorithm_name="DAgger",
                    description=f"DAgger's aggregated dataset D of a {task.name} run, exported by {PROG}",
                    data_format="hdf5",
                    jpeg_encoding=False,
                )
            dataset = module.MinariDataset(Path(staging) / cfg.minari / "data")
            manifest_sha256 = digest(manifest_path.read_bytes())
            run = {"task": task.name, "settings": manifest["config"], "manifest_sha256": manifest_sha256}
            dataset.storage.update_metadata({"dagger_run": json.dumps(run, sort_keys=True)})
            store_contiguously(Path(staging) / cfg.minari / "data")
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(Path(staging) / cfg.minari), target)
    size = sum(p.stat().st_size for p in target.rglob("*") if p.is_file())
    shard_bytes = sum(shard_path(cfg.data_dir, s["iteration"]).stat().st_size for s in shards)
    steps = sum(len(s["images"]) for s in shards)
    print(
        f"wrote {cfg.minari} to {target}: {len(buffers)} episodes, {steps} steps, {size / 1e6:.1f} MB "
        f"(the shards: {shard_bytes / 1e6:.1f} MB), in {time.perf_counter() - start:.1f} s"
    )


def main() -> None:
    run_script(Config, __doc__.splitlines()[0], PROG, export, (ValueError, OSError, DatasetError))


if __name__ == "__main__":
    main()
