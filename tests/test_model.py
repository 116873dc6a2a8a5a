"""The CNN policies: shapes, batch norm in eval mode, and what FieldPolicy can and cannot see."""

import pytest
import torch

from common.checkpoint import load_policy, save_checkpoint
from common.model import FieldPolicy, ImagePolicy
from path2d.model import build_policy
from path2d.task import TASK


def _images(n: int, size: int = 64) -> torch.Tensor:
    return torch.randint(0, 256, (n, 1, size, size), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))


@pytest.mark.parametrize(
    "make",
    [lambda: ImagePolicy(1, 64, 2, 4.0, batch_norm=True), lambda: FieldPolicy(1, 2, 4.0)],
    ids=["ImagePolicy", "FieldPolicy"],
)
def test_in_eval_mode_each_image_gets_the_same_action_alone_or_in_a_batch(make):
    torch.manual_seed(0)
    policy = make()
    policy.train()
    policy(_images(16))  # move the batch norm statistics off their initial values
    policy.eval()
    batch = _images(8)
    with torch.no_grad():
        together = policy(batch)
        alone = torch.cat([policy(batch[i : i + 1]) for i in range(8)])
    assert together.shape == (8, 2) and torch.isfinite(together).all()
    torch.testing.assert_close(together, alone, rtol=1e-4, atol=1e-5)


def test_field_policy_reads_the_action_at_its_agent_softmax():
    torch.manual_seed(0)
    policy = FieldPolicy(1, 2, action_scale=1.0).eval()
    images = _images(2)
    with torch.no_grad():
        features = policy.trunk(images.float() / 255.0)
        logits = policy.locate(features)
        # A large logit at one cell of the agent's map puts all of its weight there.
        hot = torch.zeros_like(logits[:, 1:2])
        hot[:, :, 5, 9] = 1e4
        weights_target = torch.softmax(logits[:, 0].flatten(1), 1)
        cells = torch.stack(torch.meshgrid(torch.linspace(-1, 1, 16), torch.linspace(-1, 1, 16), indexing="xy"))
        target = weights_target @ cells.flatten(1).T
        offset = target[:, :, None, None] - cells
        expected = policy.field(torch.cat([features, offset], 1))[:, :, 5, 9]
        policy.locate.register_forward_hook(lambda _m, _i, out: torch.cat([out[:, :1], out[:, 1:2] + hot], 1))
        got = policy(images)
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5)


def test_field_policy_trunk_gets_no_pixel_coordinates():
    # ImagePolicy appends x and y channels, so a blank image already says where each feature is;
    # FieldPolicy's trunk sees only the image: on a blank one every interior cell is alike.
    policy = FieldPolicy(1, 2).eval()
    with torch.no_grad():
        features = policy.trunk(torch.full((1, 1, 128, 128), 0.5))
    interior = features[0, :, 10:-10, 10:-10].flatten(1)  # beyond the reach of the zero padding
    torch.testing.assert_close(interior, interior[:, :1].expand_as(interior))


def test_path2d_field_policy_is_rebuilt_from_its_checkpoint_alone(tmp_path):
    torch.manual_seed(0)
    policy = build_policy(image_size=64, field=True)
    policy(_images(16))  # train mode: moves the batch norm statistics, which the file must keep
    policy.eval()
    save_checkpoint(
        tmp_path / "m.pth",
        task="path2d",
        env={"image_size": 64, "layout_mode": "random"},
        expert={},
        policy={"image_size": 64, "field": True},
        state_dict=policy.state_dict(),
    )
    loaded, _ = load_policy(tmp_path / "m.pth", TASK)
    assert isinstance(loaded, FieldPolicy)
    with torch.no_grad():
        torch.testing.assert_close(loaded(_images(4)), policy(_images(4)))
