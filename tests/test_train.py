import numpy as np
import pytest
import torch

from common.dataset import AggregatedDataset
from common.model import ImagePolicy
from common.story import ACTORS
from common.train import _minibatch, cosine_lr, minibatch_groups, random_shift, train_policy, trainable


def test_random_shift_translates_each_image_by_at_most_pad_pixels_with_edges_repeated():
    images = torch.zeros(32, 1, 12, 12, dtype=torch.uint8)
    images[:, 0, 5, 6] = 255  # one bright pixel per image
    shifted = random_shift(images, 3, torch.Generator().manual_seed(0))
    assert shifted.shape == images.shape and shifted.dtype == torch.float32
    offsets = set()
    for image in shifted[:, 0]:
        (row,), (col,) = np.nonzero(image.numpy() == 255)
        assert abs(row - 5) <= 3 and abs(col - 6) <= 3
        assert image.sum() == 255
        offsets.add((row - 5, col - 6))
    assert len(offsets) > 10, "the offsets do not vary across the batch"
    ramp = torch.arange(1, 11, dtype=torch.uint8).repeat(16, 1, 10, 1)  # each row is 1..10
    out = random_shift(ramp, 2, torch.Generator().manual_seed(1))
    assert out.min() == 1 and out.max() == 10  # the edge columns repeat, no zeros padded in
    assert not torch.equal(out, ramp.float())
    assert torch.equal(random_shift(ramp, 2, torch.Generator().manual_seed(1)), out)


def _fit_brightness(tmp_path, precision, steps=300, channels_last=False):
    """Train on labels that the images predict (their brightness); returns the held-out loss before and after."""
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (300, 1, 16, 16), dtype=np.uint8)
    images[: len(images) // 2] //= 4  # half dark, half bright
    labels = np.stack([images.mean(axis=(1, 2, 3)) / 128 - 1, np.zeros(len(images))], axis=1).astype(np.float32)
    dataset = AggregatedDataset(tmp_path / precision, "path2d", (1, 16, 16), 2)
    dataset.aggregate(1, images, labels)
    torch.manual_seed(0)
    model = ImagePolicy(1, 16, 2)
    optimizer = trainable(model, torch.device("cpu"), 1e-3, precision, channels_last)
    fit = train_policy(
        model,
        optimizer,
        dataset,
        steps=steps,
        batch_size=32,
        generator=torch.Generator().manual_seed(0),
        device=torch.device("cpu"),
        progress=False,
        precision=precision,
        channels_last=channels_last,
    )
    return fit["val_loss"], model, optimizer, labels[::10].var(axis=0).mean()


@pytest.mark.slow  # bfloat16 is emulated, several times slower, on a CPU without its instructions
def test_bf16_training_fits_as_well_as_fp32_repeats_exactly_and_is_a_different_run(tmp_path):
    fp32_loss, fp32_model, fp32_optimizer, label_variance = _fit_brightness(tmp_path, "fp32")
    bf16_loss, bf16_model, bf16_optimizer, _ = _fit_brightness(tmp_path, "bf16")
    assert fp32_loss < 0.2 * label_variance and bf16_loss < 0.2 * label_variance
    assert bf16_loss < 2 * fp32_loss
    assert bf16_model.features[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert bf16_optimizer.defaults["fused"] and not fp32_optimizer.defaults["fused"]
    again = _fit_brightness(tmp_path / "again", "bf16")[1]
    assert all(
        torch.equal(a, b) for a, b in zip(bf16_model.state_dict().values(), again.state_dict().values(), strict=True)
    )
    assert not torch.equal(bf16_model.features[0].weight, fp32_model.features[0].weight)


def test_channels_last_training_fits_as_well_as_contiguous_and_repeats_exactly(tmp_path):
    contiguous_loss, contiguous_model, _, label_variance = _fit_brightness(tmp_path / "c", "fp32", steps=150)
    loss, model, _, _ = _fit_brightness(tmp_path / "l", "fp32", steps=150, channels_last=True)
    assert model.features[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert not contiguous_model.features[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert loss < 0.2 * label_variance and loss < 2 * contiguous_loss
    again = _fit_brightness(tmp_path / "again", "fp32", steps=150, channels_last=True)[1]
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), again.state_dict().values(), strict=True))


def test_an_unknown_precision_is_refused(tmp_path):
    with pytest.raises(ValueError, match="precision must be one of"):
        _fit_brightness(tmp_path, "fp16", steps=1)


def test_cosine_lr_warms_up_to_the_peak_then_decays_towards_zero():
    lr_at = cosine_lr(1e-3, 100, 0.1)
    lrs = [lr_at(step) for step in range(1, 101)]
    assert lrs[:10] == pytest.approx([1e-4 * k for k in range(1, 11)])
    assert lrs[10] == pytest.approx(1e-3)
    assert all(a > b for a, b in zip(lrs[10:], lrs[11:], strict=False))
    assert 0 < lrs[-1] < 1e-5
    assert cosine_lr(1e-3, 10, 0.0)(1) == pytest.approx(1e-3)


def test_an_lr_schedule_sets_every_steps_lr_and_leaves_the_optimizer_at_its_peak(tmp_path):
    dataset = AggregatedDataset(tmp_path, "path2d", (1, 16, 16), 2)
    dataset.aggregate(1, np.zeros((20, 1, 16, 16), np.uint8), np.zeros((20, 2), np.float32))
    model = ImagePolicy(1, 16, 2)
    optimizer = trainable(model, torch.device("cpu"), 1e-3, "fp32")
    seen = []

    def lr_at(step):
        seen.append((step, optimizer.param_groups[0]["lr"]))
        return step * 1e-4

    kwargs = {"batch_size": 4, "device": torch.device("cpu"), "progress": False}
    train_policy(model, optimizer, dataset, steps=5, generator=torch.Generator(), lr_at=lr_at, **kwargs)
    assert [step for step, _ in seen] == [1, 2, 3, 4, 5]
    assert [lr for _, lr in seen[1:]] == pytest.approx([1e-4, 2e-4, 3e-4, 4e-4])  # the lr each step ran at
    assert optimizer.param_groups[0]["lr"] == 1e-3


def _story(actors, beta):
    """The parts of a shard's story that say who drove each sample (common/story.py)."""
    actor = np.array([ACTORS.index(a) for a in actors], np.uint8)
    return {"beta": beta, "columns": {"actor": actor, "success": np.full(len(actors), -1, np.int8)}}


def test_the_expert_s_takeovers_are_its_steps_alone_beside_the_student_and_weighting_draws_their_share(tmp_path):
    dataset = AggregatedDataset(tmp_path, "path2d", (1, 4, 4), 2)
    index_images = np.arange(40, dtype=np.uint8).reshape(40, 1, 1, 1).repeat(4, 2).repeat(4, 3)  # pixel = index
    # Iteration 1 at beta 1: every step the expert's, none a takeover. Iteration 2: it takes over at 4 of 20.
    first, second = np.zeros(20, bool), np.isin(np.arange(20), [3, 4, 11, 17])
    dataset._append(index_images[:20], np.zeros((20, 2), np.float32), _story(["expert"] * 20, 1.0))
    actors = ["expert" if t else "student" for t in second]
    dataset._append(index_images[20:], np.zeros((20, 2), np.float32), _story(actors, 0.3))
    np.testing.assert_array_equal(dataset.takeovers(), np.concatenate([first, second]))

    train_idx = np.arange(1, 40)
    assert minibatch_groups(train_idx, dataset.takeovers(), 8, 0.0) == [(train_idx, 8)]  # uniform: DAgger's
    (takeovers, k), (others, rest) = minibatch_groups(train_idx, dataset.takeovers(), 8, 0.5)
    np.testing.assert_array_equal(takeovers, [23, 24, 31, 37])
    assert (k, rest) == (4, 4) and len(others) == 35
    generator = torch.Generator().manual_seed(0)
    for _ in range(20):
        images, _, _ = _minibatch(dataset, [(takeovers, k), (others, rest)], 0, generator)
        drawn = images[:, 0, 0, 0].tolist()
        assert set(drawn[:4]) <= {23, 24, 31, 37} and not set(drawn[4:]) & {0, 23, 24, 31, 37}
    # With no takeover in D, or nothing else, the weighting draws uniformly.
    assert minibatch_groups(train_idx, np.zeros(40, bool), 8, 0.5) == [(train_idx, 8)]
    assert minibatch_groups(train_idx, np.ones(40, bool), 8, 0.5) == [(train_idx, 8)]


def test_uniform_minibatches_draw_exactly_as_before_the_weighting_existed(tmp_path):
    dataset = AggregatedDataset(tmp_path, "path2d", (1, 4, 4), 2)
    dataset.aggregate(
        1, np.arange(30, dtype=np.uint8).reshape(30, 1, 1, 1).repeat(4, 2).repeat(4, 3), np.zeros((30, 2))
    )
    train_idx = np.arange(2, 30)
    ours, before = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    groups = minibatch_groups(train_idx, dataset.takeovers(), 16, 0.0)
    for _ in range(5):
        images, _, _ = _minibatch(dataset, groups, 0, ours)
        pick = torch.randint(len(train_idx), (16,), generator=before)  # the draw of every run before
        np.testing.assert_array_equal(images.numpy(), dataset.gather(train_idx[pick.numpy()])[0])
