from functools import partial

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, ParallelEnv, TransformedEnv, check_env_specs

from synthetic_env import SyntheticTactileEnv, make_env, make_tmc_env
from vitacbullet.errors import VitacError
from vitacbullet.transforms import Resize, TactileMotionCorrelation

OUT_ROOTS = ("tmc", "flow")


def _without_outputs(td):
    drop = [k for k in td.keys(True, True) if isinstance(k, tuple)
            and (k[0] in OUT_ROOTS or (k[0] == "next" and k[1] in OUT_ROOTS))]
    return td.exclude(*drop).clone()


def assert_online_equals_offline(rollout, transform):
    offline = transform(_without_outputs(rollout))
    keys = [k for k in rollout.keys(True, True) if isinstance(k, tuple) and set(k) & set(OUT_ROOTS)]
    assert keys, "the rollout has no TMC outputs"
    assert any(k[0] == "next" for k in keys)
    for k in keys:
        assert torch.equal(rollout[k], offline[k]), k
    return keys


def test_spec_and_single_env_online_equals_offline():
    env = TransformedEnv(make_env(7), TactileMotionCorrelation(flows=True))
    check_env_specs(env)
    spec = env.observation_spec
    assert spec["tmc", "left"].shape == (48, 64) and spec["tmc", "left"].dtype == torch.float32
    assert spec["flow", "right", "transient"].shape == (48, 64, 2)
    r = env.rollout(20, break_when_any_done=False)  # 7-step episodes: resets at t = 7, 14
    keys = assert_online_equals_offline(r, TactileMotionCorrelation(flows=True))
    assert len(keys) == 2 * 3 * 2  # root + next, 2 pads, tmc + 2 flows
    # episode starts (t = 0, 7, 14) have zero TMC; pressing frames do not
    starts = torch.tensor([0, 7, 14])
    assert torch.all(r["tmc", "left"][starts] == 0)
    assert r["tmc", "left"][3].abs().sum() > 0


def test_tmc_sign_follows_the_press_cycle():
    env = TransformedEnv(make_env(12), TactileMotionCorrelation())
    r = env.rollout(12, break_when_any_done=False)
    for pad in ("left", "right"):
        s = r["next", "tmc", pad].sum((-1, -2))  # next at t is frame t+1 (synthetic_env.press_profile)
        assert torch.all(s[1:4] > 0), s  # frames 2-4: making contact
        assert torch.all(s[6:8] < 0), s  # frames 7-8: releasing (frame 9 is back at zero deformation)
        assert s[5].abs() < 0.05 * s[1:4].abs().min()  # frame 6: stable (no transient motion)


@pytest.mark.parametrize("where", ["outside", "inside"])
def test_parallel_env_partial_resets_online_equals_offline(where):
    lengths = [7, 10]  # different episode lengths -> partial resets
    if where == "outside":
        env = TransformedEnv(ParallelEnv(2, [partial(make_env, n) for n in lengths], mp_start_method="fork"),
                             TactileMotionCorrelation(flows=True))
    else:
        env = ParallelEnv(2, [partial(make_tmc_env, n) for n in lengths], mp_start_method="fork")
    try:
        r = env.rollout(25, break_when_any_done=False)
    finally:
        env.close()
    assert r.shape == (2, 25)
    assert r["next", "done"][0].sum() == 3 and r["next", "done"][1].sum() == 2
    assert_online_equals_offline(r, TactileMotionCorrelation(flows=True))


def test_collector_batches_concatenated_equal_offline_with_is_init():
    env_fn = partial(_tmc_env_with_init_tracker, 7)
    col = Collector(env_fn, None, frames_per_batch=9, total_frames=27)
    batches = [b.exclude("collector") for b in col]
    col.shutdown()
    data = torch.cat(batches, 0)
    assert data.shape == (27,) and data["is_init"].sum() == 4  # starts at 0, 7, 14, 21
    assert_online_equals_offline(data, TactileMotionCorrelation())


def _tmc_env_with_init_tracker(n):
    return TransformedEnv(SyntheticTactileEnv(n), Compose(InitTracker(), TactileMotionCorrelation()))


def test_missing_pad_is_a_clear_error():
    env = TransformedEnv(make_env(5), TactileMotionCorrelation(pads=("left", "middle")))
    with pytest.raises(VitacError, match="middle"):
        env.observation_spec
    with pytest.raises(VitacError, match="episode starts"):
        TactileMotionCorrelation()(env.base_env.rollout(3).exclude(("next", "done")))


def test_resize_channels_last_uint8_and_spec():
    env = TransformedEnv(make_env(5), Resize(24, 32, in_keys=[("tactile", "left")]))
    check_env_specs(env)
    r = env.rollout(3)
    x = r["tactile", "left"]
    assert x.shape == (3, 24, 32, 3) and x.dtype == torch.uint8
    assert r["tactile", "right"].shape == (3, 48, 64, 3)
    const = torch.full((1, 48, 64, 3), 77, dtype=torch.uint8)
    assert torch.all(Resize(24, 32)._apply_transform(const) == 77)
