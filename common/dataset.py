"""The aggregated DAgger dataset D: (image uint8, expert action float32) pairs.

D is stored as one pickle shard per iteration, ``<data_dir>/iter_NNN.pkl``, so adding an
iteration writes only its new samples. Shards are read back with a restricted unpickler that
rebuilds numpy arrays and plain containers and nothing else: a crafted file cannot run code.
"""

from __future__ import annotations

import io
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.fileio import atomic_write_bytes

SHARD_FORMAT = "dagger-shard/1"
SHARD_GLOB = "iter_*.pkl"

# The only globals that pickled numpy arrays reference (numpy 2 names and their numpy 1 aliases).
_ALLOWED_GLOBALS = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.numeric", "_frombuffer"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.numeric", "_frombuffer"),
    ("_codecs", "encode"),
}


class DatasetError(ValueError):
    """A shard that is missing, corrupt, unsafe or does not belong to this run."""


class _Refused(pickle.UnpicklingError):
    pass


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> object:
        if (module, name) not in _ALLOWED_GLOBALS:
            raise _Refused(f"refused to load global {module}.{name}")
        return super().find_class(module, name)


def shard_path(data_dir: str | Path, iteration: int) -> Path:
    """Path of the shard holding iteration `iteration`'s samples."""
    return Path(data_dir) / f"iter_{iteration:03d}.pkl"


def save_shard(path: str | Path, task: str, iteration: int, images: np.ndarray, actions: np.ndarray) -> int:
    """Atomically write one iteration's samples.

    Args:
        path: destination file.
        task: task name stored with the samples, checked on load.
        iteration: DAgger iteration that collected them.
        images: uint8 array (n, C, H, W).
        actions: float32 array (n, action_dim): the expert's labels.

    Returns:
        The shard's size in bytes.
    """
    if images.dtype != np.uint8 or images.ndim != 4:
        raise ValueError(f"images must be uint8 (n, C, H, W), got {images.dtype} {images.shape}")
    if actions.ndim != 2 or len(actions) != len(images):
        raise ValueError(f"actions must be (n, action_dim) with n = {len(images)}, got {actions.shape}")
    payload = {
        "format": SHARD_FORMAT,
        "task": task,
        "iteration": int(iteration),
        "images": np.ascontiguousarray(images),
        "actions": np.ascontiguousarray(actions, dtype=np.float32),
    }
    data = pickle.dumps(payload, protocol=5)
    atomic_write_bytes(path, data)
    return len(data)


def load_shard(path: str | Path, task: str, image_shape: tuple[int, ...], action_dim: int) -> dict:
    """Read and validate one shard.

    Args:
        path: shard file.
        task: expected task name.
        image_shape: expected (C, H, W) of every image.
        action_dim: expected action width.

    Returns:
        The shard's dict with "images", "actions", "iteration".

    Raises:
        DatasetError: naming the file and what is wrong with it.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read dataset shard ({e.strerror})") from None
    try:
        shard = _RestrictedUnpickler(io.BytesIO(raw)).load()
    except _Refused as e:
        raise DatasetError(f"{path}: not a safe dataset shard ({e})") from None
    except Exception as e:  # truncated or random bytes surface as many exception types
        raise DatasetError(f"{path}: corrupt dataset shard ({type(e).__name__})") from None
    if not isinstance(shard, dict) or shard.get("format") != SHARD_FORMAT:
        raise DatasetError(f"{path}: not a dataset shard (format {SHARD_FORMAT} expected)")
    if shard.get("task") != task:
        raise DatasetError(f"{path}: shard of task {shard.get('task')!r}, this run is {task!r}")
    images, actions = shard.get("images"), shard.get("actions")
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8 or images.shape[1:] != tuple(image_shape):
        got = getattr(images, "shape", None)
        raise DatasetError(f"{path}: images of shape {got}, expected (n, {', '.join(map(str, image_shape))})")
    if not isinstance(actions, np.ndarray) or actions.shape != (len(images), action_dim):
        got = getattr(actions, "shape", None)
        raise DatasetError(f"{path}: actions of shape {got}, expected ({len(images)}, {action_dim})")
    return shard


@dataclass
class AggregatedDataset:
    """D, kept in memory and mirrored on disk one shard per iteration.

    Attributes:
        data_dir: folder of the shards.
        task: task name written into and checked in every shard.
        image_shape: (C, H, W) of one observation.
        action_dim: width of one expert action.
    """

    data_dir: Path
    task: str
    image_shape: tuple[int, ...]
    action_dim: int
    nbytes: int = 0
    _images: list[np.ndarray] = field(default_factory=list, repr=False)
    _actions: list[np.ndarray] = field(default_factory=list, repr=False)
    _starts: list[int] = field(default_factory=list, repr=False)
    _size: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        self.data_dir = Path(self.data_dir)
        self.image_shape = tuple(self.image_shape)

    def __len__(self) -> int:
        return self._size

    def aggregate(self, iteration: int, images: np.ndarray, actions: np.ndarray) -> None:
        """D <- D u D_i: write iteration `iteration`'s shard and add its samples."""
        self.nbytes += save_shard(shard_path(self.data_dir, iteration), self.task, iteration, images, actions)
        self._append(images, actions)

    def load(self, iterations: int | None = None) -> None:
        """Read the shards iter_001 .. iter_<iterations> (all present ones when None)."""
        if iterations is None:
            paths = sorted(self.data_dir.glob(SHARD_GLOB))
        else:
            paths = [shard_path(self.data_dir, i) for i in range(1, iterations + 1)]
        for path in paths:
            shard = load_shard(path, self.task, self.image_shape, self.action_dim)
            self.nbytes += path.stat().st_size
            self._append(shard["images"], shard["actions"])

    def gather(self, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Samples `indices` of D, in that order, as (images uint8, actions float32).

        D is kept as one array per iteration and never concatenated, so it is held in memory
        once however large it grows; a minibatch is copied out of the arrays it spans.
        """
        indices = np.asarray(indices, dtype=np.int64)
        if len(indices) and (indices.min() < 0 or indices.max() >= self._size):
            raise IndexError(f"sample index out of range for a dataset of {self._size}")
        images = np.empty((len(indices), *self.image_shape), np.uint8)
        actions = np.empty((len(indices), self.action_dim), np.float32)
        chunk = np.searchsorted(self._starts, indices, side="right") - 1
        for c in np.unique(chunk):
            pick = chunk == c
            offset = indices[pick] - self._starts[c]
            images[pick], actions[pick] = self._images[c][offset], self._actions[c][offset]
        return images, actions

    def _append(self, images: np.ndarray, actions: np.ndarray) -> None:
        self._starts.append(self._size)
        self._images.append(np.asarray(images, np.uint8))
        self._actions.append(np.asarray(actions, np.float32))
        self._size += len(images)
