"""Each speed path computes what the plain path it replaces computes (algorithms/common/fast.py)."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from vitacbullet.algorithms.common.encoders import resize, rgb_image
from vitacbullet.algorithms.common.fast import Dropout, is_plain, make_optimizer, plain
from vitacbullet.benchmarks.policies import loss_agreement
from vitacbullet.algorithms import policy_class
from vitacbullet.data.dataset import dataset_info, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset


def test_dropout_drops_p_scales_the_rest_and_passes_gradients_through_the_mask():
    d = Dropout(0.1).train()
    x = torch.ones(64, 100, 50, requires_grad=True)
    y = d(x)
    kept = y != 0
    assert abs(1 - kept.float().mean().item() - 0.1) < 0.005
    assert torch.allclose(y[kept], torch.full_like(y[kept], 65536 / (65536 - 6554)))
    y.sum().backward()
    assert torch.equal(x.grad, y.detach())  # d(x * mask)/dx = mask
    assert torch.equal(d.eval()(x), x)


def test_dropout_masks_follow_torchs_generator():
    d = Dropout(0.5).train()
    x = torch.ones(1000)
    torch.manual_seed(3)
    a, b = d(x), d(x)
    torch.manual_seed(3)
    assert torch.equal(d(x), a) and torch.equal(d(x), b)
    assert not torch.equal(a, b)  # each call its own mask


def test_dropout_under_plain_is_torchs_dropout():
    x = torch.randn(200, 30)
    torch.manual_seed(0)
    with plain():
        assert is_plain()
        a = Dropout(0.2).train()(x)
    assert not is_plain()
    torch.manual_seed(0)
    assert torch.equal(a, F.dropout(x, 0.2, True))


def test_fused_optimizer_takes_the_plain_optimizers_steps():
    torch.manual_seed(0)
    nets = [torch.nn.Sequential(torch.nn.Linear(8, 16), torch.nn.ReLU(), torch.nn.Linear(16, 3)) for _ in range(2)]
    nets[1].load_state_dict(nets[0].state_dict())
    opts = [make_optimizer(nets[0].parameters(), 1e-2, 1e-4)]
    with plain():
        opts.append(make_optimizer(nets[1].parameters(), 1e-2, 1e-4))
    assert opts[0].defaults["fused"] and opts[1].defaults["foreach"]
    x = torch.randn(32, 8)
    for _ in range(5):
        for net, opt in zip(nets, opts):
            opt.zero_grad()
            net(x).pow(2).mean().backward()
            opt.step()
    for a, b in zip(nets[0].parameters(), nets[1].parameters()):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_uint8_resize_equals_the_float_resize_to_its_rounding():
    g = np.random.default_rng(0)
    x = torch.from_numpy(g.integers(0, 256, (4, 120, 160, 3), dtype=np.uint8))
    fast = rgb_image(x, (48, 64))
    ref = resize(x.permute(0, 3, 1, 2).float() / 255.0, (48, 64))
    assert fast.shape == ref.shape == (4, 3, 48, 64)
    assert (fast - ref).abs().max() <= 1 / 255 + 1e-6
    assert (fast - ref).abs().mean() < 0.3 / 255


@pytest.mark.parametrize("name", ["vitacmotor", "dp"])
def test_the_fast_and_plain_paths_give_the_same_loss_on_a_fixed_batch(tmp_path, name):
    path = write_synthetic_dataset(tmp_path / "ds", episodes=2, steps=12, camera_hw=(64, 64),
                                   tactile_hw=(48, 64), flows=False)
    td, meta = load_dataset(path)
    torch.manual_seed(0)
    policy = policy_class(name).from_dataset(name, "tiny", dataset_info(td, meta), {})
    policy.fit_stats(td)
    r = loss_agreement(policy, td)
    assert r["relative_difference"] < 1e-3, r  # dp: the uint8 rounding only; ACT family: identical
    if name == "vitacmotor":
        assert r["relative_difference"] == 0.0
