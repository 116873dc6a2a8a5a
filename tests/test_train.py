import numpy as np
import pytest
import torch

from common.dataset import AggregatedDataset
from common.model import ImagePolicy
from common.train import random_shift, train_policy, trainable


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


def _fit_brightness(tmp_path, precision, steps=300):
    """Train on labels that the images predict (their brightness); returns the held-out loss before and after."""
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (300, 1, 16, 16), dtype=np.uint8)
    images[: len(images) // 2] //= 4  # half dark, half bright
    labels = np.stack([images.mean(axis=(1, 2, 3)) / 128 - 1, np.zeros(len(images))], axis=1).astype(np.float32)
    dataset = AggregatedDataset(tmp_path / precision, "path2d", (1, 16, 16), 2)
    dataset.aggregate(1, images, labels)
    torch.manual_seed(0)
    model = ImagePolicy(1, 16, 2)
    optimizer = trainable(model, torch.device("cpu"), 1e-3, precision)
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


def test_an_unknown_precision_is_refused(tmp_path):
    with pytest.raises(ValueError, match="precision must be one of"):
        _fit_brightness(tmp_path, "fp16", steps=1)
