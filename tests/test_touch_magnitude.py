"""Touch encoders carry magnitude (issue #29): tripling a tactile or TMC input moves that branch's output,
the trained policy's actions respond to it, cameras stay scale-invariant, and touch_magnitude=False
rebuilds the scale-invariant networks of before (the defect, pinned so these tests can fail)."""
import pytest
import torch

from vitacbullet.algorithms import policy_class
from vitacbullet.algorithms.common.encoders import ResNet18
from vitacbullet.algorithms.common.magnitude import MAGNITUDE_EPS, TouchMagnitude, magnitude_stats
from vitacbullet.algorithms.consensus.modeling_consensus import PolicyConsensus
from vitacbullet.data.dataset import BatchSpec, dataset_info, fixed_batches, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.errors import VitacError
from vitacbullet.training.checkpoint import load_policy
from vitacbullet.training.loop import train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Synthetic episodes with flows (the contact blob grows, then shrinks); one thread while the module runs."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    path = write_synthetic_dataset(tmp_path_factory.mktemp("tm") / "data", episodes=2, steps=12, flows=True)
    td, meta = load_dataset(path)
    yield path, td, dataset_info(td, meta)
    torch.set_num_threads(threads)


def build(data, name, **options):
    _, td, info = data
    torch.manual_seed(0)
    p = policy_class(name).from_dataset(name, "tiny", info, options)
    p.fit_stats(td)
    return p.eval()


def contact_batch(policy, td, n=4):
    """A batch of frames in contact (the synthetic blob is largest mid-episode), with first frames."""
    (bt,) = list(fixed_batches(td, BatchSpec.from_config(policy.config), len(td), 1))
    return bt[torch.tensor([3, 4, 5, 16])[:n]]


def rel_change(a, b) -> float:
    return float((a - b).norm() / a.norm())


def act_branches(policy, obs, touch: bool):
    """{group name: (output, output with the input tripled)} of the ACT family's touch (or camera) groups."""
    out = {}
    with torch.no_grad():
        for g in policy.groups:
            if (g["modality"] in ("T", "Corr")) != touch:
                continue
            imgs = torch.cat([policy._backbone_input(obs, g, k) for k in g["keys"]], 0)
            bsz = obs.batch_size[0]
            out[g["name"]] = (policy.encode_group(g, imgs, bsz), policy.encode_group(g, 3 * imgs, bsz))
    return out


def dp_branches(policy, bt, touch: bool):
    """{encoder name: (feature, feature with the input tripled)} of a diffusion policy's pad (or camera) encoders."""
    hist = policy.batch_history(bt)
    nets = policy.model.experts if isinstance(policy, PolicyConsensus) else [policy.model]
    out = {}
    with torch.no_grad():
        for i, net in enumerate(nets):
            for name, keys in net.groups.items():
                if (keys[0][0] != "pixels") != touch:
                    continue
                x = torch.cat([policy._preprocess(k, hist.get(k), False).flatten(0, 1) for k in keys])
                enc = net.encoders[name]
                out[f"{i}/{name}"] = (enc(x), enc(3 * x))
    return out


ACT_TOUCH = [("act", {"tactile_repr": "tmc"}), ("act", {"tactile_repr": "cumulative"}),
             ("act", {"tactile_repr": "raw"}), ("act", {"tactile_repr": "raw", "tactile_ref": "first"}),
             ("act_t", {}), ("act_t", {"tactile_ref": "first"}), ("tactile_act", {}),
             ("vitacmotor", {}), ("vitacmotor", {"tactile_ref": "first"}), ("vitacmotor", {"fusion": "concat"}),
             ("vitacmotor", {"tactile_repr": "cumulative"}), ("vitacmotor", {"tactile_repr": "raw"})]
DP_TOUCH = [("dp", {"tactile_repr": "tmc"}), ("dp", {"tactile_repr": "raw"}), ("dp", {"tactile_repr": "cumulative"}),
            ("dp", {"tactile_repr": "tmc", "share_pad_encoder": True}),
            ("policy_consensus", {}), ("policy_consensus", {"tactile_repr": "tmc"})]


def branches(policy, td, touch):
    bt = contact_batch(policy, td)
    return act_branches(policy, bt, touch) if hasattr(policy, "groups") else dp_branches(policy, bt, touch)


@pytest.mark.parametrize("name,options", ACT_TOUCH + DP_TOUCH)
def test_tripling_a_touch_input_moves_its_branch(data, name, options):
    on = branches(build(data, name, **options), data[1], touch=True)
    assert on
    if name == "vitacmotor" and options.get("tactile_repr", "tmc") == "tmc":
        assert set(on) == {"tactile", "tmc"}  # T and Corr: each must respond
    for g, (a, b) in on.items():
        assert rel_change(a, b) >= 0.10, (name, options, g, rel_change(a, b))
    off = branches(build(data, name, touch_magnitude=False, **options), data[1], touch=True)
    assert off.keys() == on.keys()
    for g, (a, b) in off.items():
        assert rel_change(a, b) < 1e-3, (name, options, g, rel_change(a, b))


@pytest.mark.parametrize("name,options", [("act", {}), ("vitacmotor", {}), ("act_t", {}), ("dp", {"tactile_repr": "tmc"}),
                                          ("policy_consensus", {})])
def test_cameras_stay_scale_invariant(data, name, options):
    cams = branches(build(data, name, **options), data[1], touch=False)
    assert cams
    for g, (a, b) in cams.items():
        assert rel_change(a, b) < 1e-3, (name, g, rel_change(a, b))


def test_magnitude_features_are_log_scale_with_a_floor():
    x = torch.zeros(2, 1, 6, 8)
    x[0, 0, 2:4, 3:5] = torch.tensor([[0.5, -1.0], [2.0, 1.5]])
    s, s3 = magnitude_stats(x, MAGNITUDE_EPS["tmc"]), magnitude_stats(3 * x, MAGNITUDE_EPS["tmc"])
    assert torch.equal(s[1], torch.zeros(2)) and torch.equal(s3[1], torch.zeros(2))  # no contact: the floor
    assert torch.allclose(s3[0] - s[0], torch.full((2,), 1.0986), atol=0.1)  # about log 3 in contact
    assert TouchMagnitude(2, "flow", 16)(torch.randn(5, 2, 4, 4)).shape == (5, 16)
    # the defect itself: a GroupNorm ResNet cannot tell the tripled map from the map
    net = ResNet18(1, 8, "group").eval()
    x = torch.rand(2, 1, 24, 32)
    with torch.no_grad():
        assert rel_change(net(x), net(3 * x)) < 1e-3


def test_off_rebuilds_the_old_network_and_old_checkpoints_load_as_off(data):
    for name, options in (("vitacmotor", {}), ("act_t", {}), ("dp", {"tactile_repr": "tmc"})):
        off = build(data, name, touch_magnitude=False, **options)
        on = build(data, name, **options)
        assert not any("magnitude" in k for k in off.state_dict()), name
        extra = set(on.state_dict()) - set(off.state_dict())
        if name != "dp":  # dp's magnitude statistics have no weights: they widen the keypoint projection
            assert extra and all(".magnitude." in f".{k}" for k in extra), (name, extra)
        # a config.json written before the option existed rebuilds the network without magnitude features
        saved = {**off.config, "model": {k: v for k, v in off.config["model"].items() if k != "touch_magnitude"}}
        again = type(off).from_config(saved)
        assert again.cfg.touch_magnitude is False
        assert {k: v.shape for k, v in again.state_dict().items()} == {k: v.shape for k, v in off.state_dict().items()}


def test_options_are_checked(data):
    with pytest.raises(VitacError, match="touch_magnitude must be true or false"):
        build(data, "vitacmotor", touch_magnitude="False")
    with pytest.raises(VitacError, match="touch_norm"):
        build(data, "dp", tactile_repr="tmc", touch_norm="layer")
    p = build(data, "vitacmotor", touch_norm="batch")
    assert isinstance(p.backbones["corr"].bn1, torch.nn.BatchNorm2d)
    assert isinstance(p.backbones["vision"].bn1, torch.nn.GroupNorm)  # cameras keep GroupNorm
    p = build(data, "act", tactile_repr="tmc", backbone_norm="batch")  # backbone_norm=batch: every backbone
    assert isinstance(p.backbones["corr"].bn1, torch.nn.BatchNorm2d)
    assert isinstance(p.backbones["vision"].bn1, torch.nn.BatchNorm2d)
    p = build(data, "dp", tactile_repr="tmc", touch_norm="batch")
    assert isinstance(p.model.encoders["tmc_left"].backbone.bn1, torch.nn.BatchNorm2d)
    assert isinstance(p.model.encoders["pixels_third"].backbone.bn1, torch.nn.GroupNorm)


def _chunk_change(policy, obs) -> float:
    """Max |Δ action| (env units, rad) of the predicted chunk when the TMC input is tripled."""
    tripled = obs.clone()
    for pad in ("left", "right"):
        tripled["tmc", pad] = 3 * tripled["tmc", pad]
    if hasattr(policy, "seed"):
        policy.seed(0)
    a = policy.predict_chunk(obs)
    if hasattr(policy, "seed"):
        policy.seed(0)
    return float((policy.predict_chunk(tripled) - a).abs().max())


@pytest.mark.parametrize("name,options,steps", [("vitacmotor", {}, 40), ("dp", {"tactile_repr": "tmc"}, 30)])
def test_a_trained_policys_action_responds_to_tmc_magnitude(data, tmp_path, name, options, steps):
    path, td, _ = data
    moved = {}
    for on in (True, False):
        out = tmp_path / f"{name}_{on}"
        train(name, path, out, preset="tiny", steps=steps, options={**options, "touch_magnitude": on}, progress=False)
        policy = load_policy(out).eval()
        bt = contact_batch(policy, td)
        obs = policy.batch_history(bt) if hasattr(policy, "batch_history") else bt
        moved[on] = _chunk_change(policy, obs)
    assert moved[True] > 1e-4, moved
    assert moved[False] < 1e-5, moved
