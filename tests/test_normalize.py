"""Normalization statistics: standardize real dims, never amplify near-constant ones."""
import torch

from vitacbullet.algorithms.common.normalize import MIN_SCALE, Normalizer


def _proprio_like(n=500):
    g = torch.Generator().manual_seed(0)
    moving = torch.randn(n, 1, generator=g) * 0.3  # a joint that sweeps ±0.3 rad
    still = 1.0 + torch.randn(n, 1, generator=g) * 1e-5  # a quaternion entry that hardly moves
    return torch.cat([moving, still], 1)


def test_mean_std_standardizes_moving_dims_and_floors_still_ones():
    x = _proprio_like()
    norm = Normalizer(2, "mean_std").fit(x)
    y = norm(x)
    assert abs(float(y[:, 0].std()) - 1.0) < 1e-4 and abs(float(y[:, 0].mean())) < 1e-4
    # a 1e-3 closed-loop wobble of the still dim must stay a small input, not ~100 sigmas
    wobble = x[:1].clone()
    wobble[0, 1] += 1e-3
    assert float((norm(wobble) - norm(x[:1]))[0, 1].abs()) <= 1e-3 / MIN_SCALE * 1.01 <= 0.11
    assert torch.allclose(norm.inverse(y), x, atol=1e-6)


def test_min_max_maps_range_to_unit_interval_with_the_same_floor():
    x = _proprio_like()
    norm = Normalizer(2, "min_max").fit(x)
    y = norm(x)
    assert float(y[:, 0].min()) == -1.0 and abs(float(y[:, 0].max()) - 1.0) < 1e-6
    assert float(y[:, 1].abs().max()) < 0.01  # range 1e-4 / floor 1e-2
    assert torch.allclose(norm.inverse(y), x, atol=1e-6)
