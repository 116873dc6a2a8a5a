"""The aggregated DAgger dataset D: (image uint8, expert action float32) pairs.

D is stored as one pickle shard per iteration, ``<data_dir>/iter_NNN.pkl``, so adding an
iteration writes only its new samples. Shards are read back with a restricted unpickler that
rebuilds numpy arrays and plain containers and nothing else: a crafted file cannot run code.
"""

from __future__ import annotations

import hashlib
import io
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.fileio import atomic_write_bytes
from common.story import failed_episodes, takeover_samples

SHARD_FORMAT = "dagger-shard/3"  # /2 had no story; it still loads
READABLE_FORMATS = ("dagger-shard/2", SHARD_FORMAT)
ActionBounds = tuple[np.ndarray, np.ndarray]
"""The (low, high) of an action space: every expert label lies between them."""
SHARD_GLOB = "iter_*.pkl"
BOUND_TOLERANCE = 1e-4  # float32 labels of a clipped float64 action may pass the bound by rounding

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


def digest(data: bytes) -> str:
    """The SHA-256 of a file's bytes, as a run's manifest records it."""
    return hashlib.sha256(data).hexdigest()


def save_shard(
    path: str | Path,
    task: str,
    iteration: int,
    images: np.ndarray,
    actions: np.ndarray,
    run_id: str = "",
    story: dict[str, Any] | None = None,
) -> bytes:
    """Atomically write one iteration's samples.

    Args:
        path: destination file.
        task: task name stored with the samples, checked on load.
        iteration: DAgger iteration that collected them, checked on load.
        images: uint8 array (n, C, H, W).
        actions: float32 array (n, action_dim): the expert's labels.
        run_id: the digest of the settings of the run that collected them, checked on load.
        story: each sample's story (common/story.py), or None where none is known.

    Returns:
        The shard's bytes.
    """
    if images.dtype != np.uint8 or images.ndim != 4:
        raise ValueError(f"images must be uint8 (n, C, H, W), got {images.dtype} {images.shape}")
    if actions.ndim != 2 or len(actions) != len(images):
        raise ValueError(f"actions must be (n, action_dim) with n = {len(images)}, got {actions.shape}")
    payload = {
        "format": SHARD_FORMAT,
        "task": task,
        "iteration": int(iteration),
        "run": run_id,
        "images": np.ascontiguousarray(images),
        "actions": np.ascontiguousarray(actions, dtype=np.float32),
        "story": story,
    }
    data = pickle.dumps(payload, protocol=5)
    atomic_write_bytes(path, data)
    return data


def load_shard(
    path: str | Path,
    task: str,
    image_shape: tuple[int, ...],
    action_dim: int,
    *,
    expected: ShardIdentity | None = None,
    action_bounds: ActionBounds | None = None,
) -> dict:
    """Read and validate one shard.

    Args:
        path: shard file.
        task: expected task name.
        image_shape: expected (C, H, W) of every image.
        action_dim: expected action width.
        expected: the run, iteration and file digest the shard must have (a resume knows them).
        action_bounds: every label must be finite and lie within them.

    Returns:
        The shard's dict with "images", "actions", "iteration", "run".

    Raises:
        DatasetError: naming the file and what is wrong with it.
    """
    path = Path(path)
    shard = _unpickle(path, expected)
    if shard.get("task") != task:
        raise DatasetError(f"{path}: shard of task {shard.get('task')!r}, this run is {task!r}")
    check_arrays(path, shard.get("images"), shard.get("actions"), image_shape, action_dim)
    if expected is not None and (shard.get("run"), shard.get("iteration")) != (expected.run_id, expected.iteration):
        raise DatasetError(
            f"{path}: shard of iteration {shard.get('iteration')} of another run, expected iteration "
            f"{expected.iteration} of this one"
        )
    check_labels(path, shard["actions"], action_bounds)
    return shard


def _unpickle(path: Path, expected: ShardIdentity | None) -> dict:
    """The dict a shard file holds, read with the restricted unpickler; the file's digest checked first."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read dataset shard ({e.strerror})") from None
    if expected is not None and digest(raw) != expected.digest:
        raise DatasetError(f"{path}: not the shard this run wrote for iteration {expected.iteration} (content differs)")
    try:
        shard = _RestrictedUnpickler(io.BytesIO(raw)).load()
    except _Refused as e:
        raise DatasetError(f"{path}: not a safe dataset shard ({e})") from None
    except Exception as e:  # truncated or random bytes surface as many exception types
        raise DatasetError(f"{path}: corrupt dataset shard ({type(e).__name__})") from None
    if not isinstance(shard, dict) or shard.get("format") not in READABLE_FORMATS:
        raise DatasetError(f"{path}: not a dataset shard (format {SHARD_FORMAT} expected)")
    shard.setdefault("story", None)
    return shard


def check_arrays(path: Path, images: Any, actions: Any, image_shape: tuple[int, ...], action_dim: int) -> None:
    """Raise DatasetError unless the images are uint8 of `image_shape` and the labels floats, one per image."""
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8 or images.shape[1:] != tuple(image_shape):
        got = getattr(images, "shape", None)
        raise DatasetError(f"{path}: images of shape {got}, expected (n, {', '.join(map(str, image_shape))})")
    if not isinstance(actions, np.ndarray) or actions.shape != (len(images), action_dim):
        got = getattr(actions, "shape", None)
        raise DatasetError(f"{path}: actions of shape {got}, expected ({len(images)}, {action_dim})")
    if not np.issubdtype(actions.dtype, np.floating):
        raise DatasetError(f"{path}: labels of type {actions.dtype}, expected floating-point numbers")


def check_labels(path: Path, actions: np.ndarray, action_bounds: ActionBounds | None) -> None:
    """Raise DatasetError unless every label is finite and, given bounds, within them."""
    if not np.all(np.isfinite(actions)):
        raise DatasetError(f"{path}: labels that are not finite")
    if action_bounds is not None:
        low, high = action_bounds
        if np.any(actions < low - BOUND_TOLERANCE) or np.any(actions > high + BOUND_TOLERANCE):
            raise DatasetError(f"{path}: labels outside the action bounds [{low.min():g}, {high.max():g}]")


@dataclass(frozen=True)
class ShardIdentity:
    """What a run knows of a shard it wrote: its settings' digest, the iteration and the file's digest."""

    run_id: str
    iteration: int
    digest: str


@dataclass
class AggregatedDataset:
    """D, kept in memory and mirrored on disk one shard per iteration.

    Attributes:
        data_dir: folder of the shards.
        task: task name written into and checked in every shard.
        image_shape: (C, H, W) of one observation.
        action_dim: width of one expert action.
        run_id: digest of the run's settings, written into every shard and checked on load.
        action_bounds: the action space's (low, high); loaded labels must lie within them.
    """

    data_dir: Path
    task: str
    image_shape: tuple[int, ...]
    action_dim: int
    run_id: str = ""
    action_bounds: ActionBounds | None = None
    nbytes: int = 0
    _images: list[np.ndarray] = field(default_factory=list, repr=False)
    _actions: list[np.ndarray] = field(default_factory=list, repr=False)
    _takeovers: list[np.ndarray] = field(default_factory=list, repr=False)
    _failed: list[np.ndarray] = field(default_factory=list, repr=False)
    _starts: list[int] = field(default_factory=list, repr=False)
    _size: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        self.data_dir = Path(self.data_dir)
        self.image_shape = tuple(self.image_shape)

    def __len__(self) -> int:
        return self._size

    def aggregate(
        self, iteration: int, images: np.ndarray, actions: np.ndarray, story: dict[str, Any] | None = None
    ) -> str:
        """D <- D u D_i: write iteration `iteration`'s shard, with its samples' story, and add its samples.

        Returns:
            The shard file's digest.
        """
        path = shard_path(self.data_dir, iteration)
        data = save_shard(path, self.task, iteration, images, actions, self.run_id, story)
        self.nbytes += len(data)
        self._append(images, actions, story)
        return digest(data)

    def load(self, digests: list[str] | None = None) -> None:
        """Read shards: iter_001 .. iter_<len(digests)>, each checked against its digest, or all present ones.

        Args:
            digests: the file digest of each iteration's shard, as the run's manifest records them.
        """
        if digests is None:
            paths = sorted(self.data_dir.glob(SHARD_GLOB))
            expected = [None] * len(paths)
        else:
            paths = [shard_path(self.data_dir, i) for i in range(1, len(digests) + 1)]
            expected = [ShardIdentity(self.run_id, i, d) for i, d in enumerate(digests, start=1)]
        for path, identity in zip(paths, expected, strict=True):
            shard = load_shard(
                path, self.task, self.image_shape, self.action_dim, expected=identity, action_bounds=self.action_bounds
            )
            self.nbytes += path.stat().st_size
            self._append(shard["images"], shard["actions"], shard["story"])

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

    def takeovers(self) -> np.ndarray:
        """Which samples of D are the expert's takeovers (story.takeover_samples), as one bool array."""
        return np.concatenate(self._takeovers) if self._takeovers else np.zeros(0, bool)

    def failed(self) -> np.ndarray:
        """Whether each sample of D is of an episode that failed (story.failed_episodes), as one int8 array."""
        return np.concatenate(self._failed) if self._failed else np.zeros(0, np.int8)

    def _append(self, images: np.ndarray, actions: np.ndarray, story: dict[str, Any] | None) -> None:
        self._starts.append(self._size)
        self._images.append(np.asarray(images, np.uint8))
        self._actions.append(np.asarray(actions, np.float32))
        self._takeovers.append(takeover_samples(story, len(images)))
        self._failed.append(failed_episodes(story, len(images)))
        self._size += len(images)
