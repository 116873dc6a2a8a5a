import pickle

import numpy as np
import pytest

from common.dataset import AggregatedDataset, DatasetError, load_shard, save_shard, shard_path

SHAPE = (1, 64, 64)


def _samples(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (n, *SHAPE), dtype=np.uint8), rng.normal(size=(n, 2)).astype(np.float32)


def test_round_trip_concatenates_shards_in_order(tmp_path):
    d = AggregatedDataset(tmp_path, "path2d", SHAPE, 2)
    parts = [_samples(30, 1), _samples(20, 2)]
    for i, (x, y) in enumerate(parts, start=1):
        d.aggregate(i, x, y)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["iter_001.pkl", "iter_002.pkl"]
    fresh = AggregatedDataset(tmp_path, "path2d", SHAPE, 2)
    fresh.load()
    images, actions = fresh.gather(np.arange(50))
    assert len(fresh) == 50 and fresh.nbytes == d.nbytes
    np.testing.assert_array_equal(images, np.concatenate([parts[0][0], parts[1][0]]))
    np.testing.assert_array_equal(actions, np.concatenate([parts[0][1], parts[1][1]]))
    assert images.dtype == np.uint8 and actions.dtype == np.float32


def test_storage_is_at_most_5_kb_per_sample(tmp_path):
    x, y = _samples(100)
    nbytes = len(save_shard(tmp_path / "s.pkl", "path2d", 1, x, y))
    assert nbytes / 100 <= 5000


class _Exploit:
    def __reduce__(self):
        return (exec, (f"open({str(_Exploit.marker)!r}, 'w').write('pwned')",))


def test_crafted_pickle_is_refused_and_runs_nothing(tmp_path):
    _Exploit.marker = tmp_path / "side_effect.txt"
    path = shard_path(tmp_path, 1)
    path.write_bytes(pickle.dumps({"format": "dagger-shard/1", "payload": _Exploit()}))
    with pytest.raises(DatasetError, match="not a safe dataset shard"):
        load_shard(path, "path2d", SHAPE, 2)
    assert not _Exploit.marker.exists()


def test_truncated_and_random_shards_name_the_file(tmp_path):
    x, y = _samples(10)
    path = tmp_path / "iter_001.pkl"
    save_shard(path, "path2d", 1, x, y)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(DatasetError, match="iter_001.pkl"):
        load_shard(path, "path2d", SHAPE, 2)
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(DatasetError, match="iter_001.pkl"):
        load_shard(path, "path2d", SHAPE, 2)


def test_shard_of_another_task_or_image_size_is_refused(tmp_path):
    x, y = _samples(5)
    path = tmp_path / "iter_001.pkl"
    save_shard(path, "franka_pick", 1, x, y)
    with pytest.raises(DatasetError, match="task 'franka_pick'"):
        load_shard(path, "path2d", SHAPE, 2)
    save_shard(path, "path2d", 1, x, y)
    with pytest.raises(DatasetError, match="images of shape"):
        load_shard(path, "path2d", (1, 32, 32), 2)


def test_gather_returns_samples_in_the_order_asked_across_shards(tmp_path):
    d = AggregatedDataset(tmp_path, "path2d", SHAPE, 2)
    parts = [_samples(7, 1), _samples(5, 2), _samples(9, 3)]
    for i, (x, y) in enumerate(parts, start=1):
        d.aggregate(i, x, y)
    every_x = np.concatenate([p[0] for p in parts])
    every_y = np.concatenate([p[1] for p in parts])
    order = np.array([20, 0, 7, 6, 12, 11, 3, 7])
    images, actions = d.gather(order)
    np.testing.assert_array_equal(images, every_x[order])
    np.testing.assert_array_equal(actions, every_y[order])
    with pytest.raises(IndexError):
        d.gather(np.array([21]))
