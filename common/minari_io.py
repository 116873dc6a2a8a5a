"""A run's D as Minari episodes, and a Minari dataset as demonstrations: Farama's dataset standard, both ways.

Minari (`pip install -e '.[minari]'`) is imported only here, and only when a dataset is written or
read. Images stay exact: datasets are written without Minari's JPEG encoding. One Minari episode is
one segment of a shard's story (common/story.py): a collected episode, or its part in one
iteration. Its observations are the stored images and the observation after the segment's last
step; its actions are the labels, the expert's actions; the executed action, the actor, the
iteration and beta go into its infos. A segment that the collection cut before the episode ended
has its last step marked truncated.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from common.dataset import DatasetError, check_arrays, check_labels
from common.settings import MINARI_ID
from common.story import ACTORS, COLUMNS, UNKNOWN

ROOT_VARIABLE = "MINARI_DATASETS_PATH"  # where Minari keeps its datasets unless told otherwise
# What each step's infos carry besides the iteration and beta; a step's place in its episode, and the
# episode's outcome, are the episode's own. Each info is an HDF5 dataset per episode, whose overhead
# outweighs a short episode's few bytes of it.
INFO_COLUMNS = ("executed", "actor")


def minari() -> Any:
    """The minari module, or a one-line error saying how to install it."""
    try:
        import minari as module
    except ModuleNotFoundError:
        raise ValueError("Minari is not installed: pip install -e '.[minari]'") from None
    return module


@contextlib.contextmanager
def minari_root(root: str) -> Iterator[Path]:
    """Minari's datasets folder: `root`, or Minari's own (MINARI_DATASETS_PATH, else ~/.minari/datasets)."""
    saved = os.environ.get(ROOT_VARIABLE)
    if root:
        os.environ[ROOT_VARIABLE] = str(Path(root).resolve())
    try:
        yield Path(os.environ.get(ROOT_VARIABLE) or Path.home() / ".minari" / "datasets")
    finally:
        if saved is None:
            os.environ.pop(ROOT_VARIABLE, None)
        else:
            os.environ[ROOT_VARIABLE] = saved


def store_contiguously(data: Path) -> None:
    """Rewrite a Minari dataset's HDF5 files (in its `data` folder) with each array in one contiguous block.

    The same arrays, attributes and order of episodes. Minari stores every array of an episode
    chunked, so that the episode can grow, and each chunked array carries an index of its own; an
    exported dataset's episodes never grow (docs/studies/datasets.md).
    """
    import h5py  # Minari's HDF5 extra

    def copy(source: Any, target: Any) -> None:
        target.attrs.update(source.attrs)
        for name, item in source.items():
            if isinstance(item, h5py.Group):
                copy(item, target.create_group(name, track_order=True))
            else:
                target.create_dataset(name, data=item[()], dtype=item.dtype).attrs.update(item.attrs)

    for path in data.glob("*.hdf5"):
        rewritten = path.with_name(path.name + ".contiguous")
        with h5py.File(path, "r") as source, h5py.File(rewritten, "w", track_order=True) as target:
            copy(source, target)
        os.replace(rewritten, path)


def episode_buffers(shards: list[dict[str, Any]]) -> list[Any]:
    """The Minari episodes of a run's shards, in iteration order (see the module docstring)."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    buffers = []
    for shard in shards:
        story = shard["story"]
        if story is None:
            raise DatasetError(f"iteration {shard['iteration']}'s shard has no story (written before it was kept)")
        columns, segments = story["columns"], story["segments"]
        first = 0
        for last, after in zip(segments["last"].tolist(), segments["next_observation"], strict=True):
            rows = slice(first, last + 1)
            ended = bool(columns["terminated"][last] or columns["truncated"][last])
            truncations = columns["truncated"][rows].copy()
            truncations[-1] |= not ended  # the collection cut the episode here
            infos = {name: columns[name][rows] for name in INFO_COLUMNS}
            n = last + 1 - first
            infos |= {"iteration": np.full(n, shard["iteration"], np.int32), "beta": np.full(n, story["beta"])}
            buffers.append(
                EpisodeBuffer(
                    id=len(buffers),
                    seed=int(columns["episode"][first]),
                    observations=np.concatenate([shard["images"][rows], after[None]]),
                    actions=shard["actions"][rows],
                    rewards=columns["reward"][rows].astype(np.float64),
                    terminations=columns["terminated"][rows],
                    truncations=truncations,
                    infos=infos,
                )
            )
            first = last + 1
    return buffers


def read_dataset(name: str, root: str = "") -> Any:
    """The Minari dataset `name`: a folder that holds one (its `data` folder, or that folder itself), or an id
    in the Minari root."""
    module = minari()
    path = Path(name)
    for data in (path / "data", path):
        if (data / "metadata.json").is_file():
            try:
                return module.MinariDataset(data)
            except (OSError, KeyError, ValueError) as e:
                raise DatasetError(f"{name}: unreadable Minari dataset ({e})") from None
    if not MINARI_ID.fullmatch(name):
        raise ValueError(f"--demos: {name} is no shard file, no Minari dataset folder and no dataset id")
    with minari_root(root) as folder:
        if not (folder / name / "data").is_dir():
            raise ValueError(f"--demos: no Minari dataset {name} in {folder}")
        try:
            return module.load_dataset(name)
        except (OSError, KeyError, ValueError) as e:
            raise DatasetError(f"{name}: unreadable Minari dataset ({e})") from None


def episodes_of(dataset: Any, name: str) -> Iterator[Any]:
    """The dataset's episodes; a file that cannot be read is a DatasetError naming the dataset."""
    try:
        yield from dataset.iterate_episodes()
    except (OSError, KeyError, ValueError, RuntimeError) as e:
        raise DatasetError(f"{name}: unreadable Minari dataset ({e})") from None


def decoded_digest(dataset: Any, name: str) -> str:
    """The SHA-256 of a Minari dataset's decoded observations and actions, episode by episode: its content,
    which its files' bytes do not fix."""
    h = hashlib.sha256()
    for episode in episodes_of(dataset, name):
        for array in (np.ascontiguousarray(episode.observations), np.ascontiguousarray(episode.actions)):
            h.update(json.dumps([str(array.dtype), array.shape]).encode())
            h.update(array.tobytes())
    return h.hexdigest()


def demonstrations_of(dataset: Any, name: str, env: gym.Env) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """A Minari dataset as one iteration's data: its images, its actions as labels, and their story.

    Raises:
        DatasetError: the dataset's spaces do not fit `env`'s, or its arrays or labels are not a task's.
    """
    obs_space, action_space = env.observation_space, env.action_space
    if dataset.observation_space != obs_space or dataset.action_space.shape != action_space.shape:
        raise DatasetError(
            f"{name}: a dataset of observations {dataset.observation_space} and actions {dataset.action_space}, "
            f"the task's are {obs_space} and {action_space}"
        )
    images, labels, parts = [], [], []
    for episode in episodes_of(dataset, name):
        n = len(episode.actions)
        images.append(np.asarray(episode.observations[:n]))
        labels.append(np.asarray(episode.actions, np.float32))
        parts.append(_story_rows(episode, n))
    images = np.concatenate(images) if images else np.empty((0, *obs_space.shape), np.uint8)
    labels = np.concatenate(labels) if labels else np.empty((0, *action_space.shape), np.float32)
    check_arrays(Path(name), images, labels, obs_space.shape, action_space.shape[0])
    check_labels(Path(name), labels, (action_space.low, action_space.high))
    return images, labels, _story(parts, dataset, action_space.shape[0])


def _story_rows(episode: Any, n: int) -> dict[str, np.ndarray]:
    """A story's columns for a Minari episode: from its infos where it was exported here, else what it shows."""
    infos = episode.infos if isinstance(episode.infos, dict) else {}
    known = {name: np.asarray(infos[name])[:n] for name in INFO_COLUMNS if name in infos}
    seed = UNKNOWN if getattr(episode, "seed", None) is None else int(episode.seed)
    return {
        "episode": np.full(n, seed),
        "step": known.get("step", np.arange(n)),
        "actor": known.get("actor", np.full(n, ACTORS.index("unknown"))),
        "executed": known.get("executed", np.asarray(episode.actions)),
        "weight": known.get("weight", np.full(n, np.nan)),
        "reward": np.asarray(episode.rewards),
        "terminated": np.asarray(episode.terminations),
        "truncated": np.asarray(episode.truncations),
        "takes_over": known.get("takes_over", np.zeros(n, bool)),
        "phase": np.full(n, UNKNOWN),  # phase names are the exporting run's, not kept
        "success": known.get("success", np.full(n, UNKNOWN)),
        "steps_left": known.get("steps_left", np.full(n, UNKNOWN)),
        "next_observation": np.asarray(episode.observations[n])[None],
    }


def _story(parts: list[dict[str, np.ndarray]], dataset: Any, width: int) -> dict[str, Any]:
    """The story of a Minari dataset's episodes, each one segment, as a shard keeps it."""
    columns = {}
    for name, dtype in COLUMNS.items():
        values = [p[name] for p in parts]
        columns[name] = (np.concatenate(values) if values else np.empty(0)).astype(dtype)
    columns["executed"] = columns["executed"].reshape(-1, width)
    lengths = np.array([len(p["step"]) for p in parts], np.int64)
    shape = dataset.observation_space.shape
    return {
        "columns": columns,
        "segments": {
            "last": np.cumsum(lengths) - 1,
            "next_observation": np.concatenate([p["next_observation"] for p in parts])
            if parts
            else np.empty((0, *shape), np.uint8),
        },
        "phases": (),
        "actors": ACTORS,
        "beta": 1.0,
        "skipped": {"steps": 0, "weight": 0.0, "takeovers": 0, "expert_steps": 0},
    }
