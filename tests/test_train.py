import numpy as np
import torch

from common.train import random_shift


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
