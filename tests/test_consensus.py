"""Policy Consensus: router weights, gradients to every expert, Σ w·ε, fixed-weight composition."""
import pytest
import torch

from vitacbullet.training import checkpoint
from vitacbullet.algorithms.consensus.modeling_consensus import PolicyConsensus
from vitacbullet.algorithms.diffusion.modeling_diffusion import DiffusionPolicy
from vitacbullet.training.loop import train as train_loop
from vitacbullet.data.dataset import BatchSpec, dataset_info, fixed_batches, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.errors import VitacError


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    path = write_synthetic_dataset(tmp_path_factory.mktemp("pc") / "data", episodes=2, steps=12, camera_hw=(16, 16),
                                   tactile_hw=(12, 16))
    td, meta = load_dataset(path)
    return path, td, dataset_info(td, meta)


def build(cls, info, td, options=None):
    torch.manual_seed(0)
    pol = cls.from_dataset(cls.name, "tiny", info, {"horizon": 8, "n_action_steps": 4, **(options or {})})
    pol.fit_stats(td)
    return pol


def a_batch(policy, td, n=6):
    (bt,) = list(fixed_batches(td, BatchSpec.from_config(policy.config), n, 1))
    return bt


def test_experts_split_the_modalities(data):
    _, td, info = data
    pc = build(PolicyConsensus, info, td)
    vision, touch = pc.model.experts
    assert pc.model.modalities == ["vision", "touch"]
    assert vision.keys == [("pixels", "third"), ("pixels", "wrist"), "proprio"]
    assert touch.keys == [("tactile", "left"), ("tactile", "right"), "proprio"]
    assert set(pc.config["obs_keys"]) == {"pixels/third", "pixels/wrist", "tactile/left", "tactile/right", "proprio"}


def test_router_weights_sum_to_one_and_are_computed_once_per_observation(data):
    _, td, info = data
    pc = build(PolicyConsensus, info, td).eval()
    hist = pc.batch_history(a_batch(pc, td))
    w = pc.expert_weights(hist)
    assert w.shape == (hist.batch_size[0], 2)
    assert torch.allclose(w.sum(-1), torch.ones(w.shape[0])) and bool((w > 0).all())
    calls = []
    pc.model.router.register_forward_hook(lambda *a: calls.append(1))
    pc.sample(hist)  # 10 DDIM steps
    assert len(calls) == 1


def test_combined_noise_is_the_router_weighted_sum_of_expert_predictions(data):
    _, td, info = data
    pc = build(PolicyConsensus, info, td).eval()
    obs = pc._encoder_inputs(pc.batch_history(a_batch(pc, td)), "batch", train=False)
    with torch.no_grad():
        conds, w = pc.model.encode(obs)
        x, t = torch.randn(w.shape[0], 8, 7), torch.randint(0, 100, (w.shape[0],))
        eps = pc.model.denoise(x, t, (conds, w))
        manual = sum(w[:, i, None, None] * e.denoise(x, t, c) for i, (e, c) in enumerate(zip(pc.model.experts, conds)))
    assert torch.allclose(eps, manual, atol=1e-6)
    assert not torch.allclose(eps, pc.model.experts[0].denoise(x, t, conds[0]), atol=1e-3)


def test_one_backward_reaches_every_expert_and_the_router(data):
    _, td, info = data
    pc = build(PolicyConsensus, info, td)
    pc.loss(a_batch(pc, td))["loss_diffusion"].backward()

    def gnorm(module):
        return sum(float(p.grad.norm()) for p in module.parameters() if p.grad is not None)

    for expert in pc.model.experts:
        assert gnorm(expert.unet) > 0
        for enc in expert.encoders.values():
            assert gnorm(enc) > 0
    assert gnorm(pc.model.router) > 0


def test_compose_fixed_weights_of_separately_trained_dp_experts(data, tmp_path):
    path, td, info = data
    vision = build(DiffusionPolicy, info, td)
    touch = build(DiffusionPolicy, info, td, {"cameras": [], "tactile_repr": "raw"})
    touch.on_step_end(1)  # give the touch expert EMA weights that differ from its raw ones
    with torch.no_grad():
        for p in touch.model.parameters():
            p.mul_(1.5)
    composed = PolicyConsensus.compose([vision, touch], [0.25, 0.75])
    assert composed.model.router is None
    composed.eval()
    hist = composed.batch_history(a_batch(composed, td))
    with torch.no_grad():
        x, t = torch.randn(hist.batch_size[0], 8, 7), torch.full((hist.batch_size[0],), 40)
        mix = composed.model.denoise(x, t, composed.model.encode(composed._encoder_inputs(hist, "b", False)))
        want = 0
        for wi, e in zip((0.25, 0.75), (vision, touch)):
            m = e.inference_model()  # the EMA weights for the touch expert
            want = want + wi * m.denoise(x, t, m.encode(e._encoder_inputs(hist, "b", False)))
    assert torch.allclose(mix, want, atol=1e-5)

    # round trip through the checkpoint format, and composing from checkpoint directories
    checkpoint.save_checkpoint(tmp_path / "pc", composed, 0)
    again = checkpoint.load_policy(tmp_path / "pc")
    assert isinstance(again, PolicyConsensus)
    composed.seed(1)
    again.seed(1)
    assert torch.equal(composed.sample(hist), again.sample(hist))
    checkpoint.save_checkpoint(tmp_path / "v", vision, 0)
    checkpoint.save_checkpoint(tmp_path / "t", touch, 0)
    from_dirs = PolicyConsensus.compose([tmp_path / "v", tmp_path / "t"], [0.25, 0.75])
    from_dirs.seed(1)
    again.seed(1)
    assert torch.allclose(from_dirs.sample(hist), again.sample(hist), atol=1e-5)

    other = build(DiffusionPolicy, info, td[:12])  # fitted on another split: another action normalization
    with pytest.raises(VitacError, match="normalization"):
        PolicyConsensus.compose([vision, other], [0.5, 0.5])
    with pytest.raises(VitacError, match="one weight per expert"):
        PolicyConsensus.compose([vision, touch], [1.0])


def test_consensus_trains_in_the_loop_and_acts(data, tmp_path):
    path, td, _ = data
    train_loop("policy_consensus", path, tmp_path / "run", preset="tiny", steps=3,
               options={"horizon": 8, "n_action_steps": 4}, progress=False)
    policy = checkpoint.load_policy(tmp_path / "run")
    assert isinstance(policy, PolicyConsensus) and int(policy.ema.step) == 3
    out = policy.act(td[:2].clone())
    assert out["action"].shape == (2, 7) and bool(torch.isfinite(out["action"]).all())
    with pytest.raises(VitacError, match="touch expert needs tactile"):
        PolicyConsensus.from_dataset("policy_consensus", "tiny", dataset_info(td, {}), {"tactile_repr": "none"})


def test_consensus_cpu_preset_uses_two_level_experts():
    """Two experts per denoising step: the cpu preset halves each U-Net's depth, not DP's (latency budget)."""
    from vitacbullet.algorithms.consensus.configuration_consensus import ConsensusConfig
    from vitacbullet.algorithms.diffusion.configuration_diffusion import DiffusionConfig

    dims = dict(action_dim=7, proprio_dim=14)
    assert ConsensusConfig.from_preset("cpu", **dims).down_dims == (32, 64)
    assert ConsensusConfig.from_preset("cpu", **dims).share_pad_encoder
    assert not DiffusionConfig.from_preset("cpu", **dims).share_pad_encoder
    assert DiffusionConfig.from_preset("cpu", **dims).down_dims == (32, 64, 128)
    assert ConsensusConfig.from_preset("cpu", down_dims=(32, 64, 128), **dims).down_dims == (32, 64, 128)
    assert ConsensusConfig.from_preset("paper", **dims).down_dims == DiffusionConfig.from_preset("paper", **dims).down_dims


def test_cpu_training_steps_dp_and_consensus(data):
    """DP's cpu preset trains 9000 steps (it grasped nothing at 4000); Policy Consensus keeps 4000 (its
    steps cost ~1.8x); an explicit option still wins."""
    _, _, info = data
    from vitacbullet.algorithms.consensus.configuration_consensus import ConsensusConfig
    from vitacbullet.algorithms.diffusion.configuration_diffusion import DiffusionConfig

    assert DiffusionConfig.from_dataset("dp", "cpu", info, {})[1]["steps"] == 9000
    assert ConsensusConfig.from_dataset("policy_consensus", "cpu", info, {})[1]["steps"] == 4000
    assert ConsensusConfig.from_dataset("policy_consensus", "cpu", info, {"steps": 7})[1]["steps"] == 7


def test_shared_pad_encoder_runs_both_pads_as_one_batch(data):
    """One encoder for both pads gives each pad exactly the features that encoder gives it alone."""
    _, td, info = data
    pc = build(PolicyConsensus, info, td, {"share_pad_encoder": True})
    touch = pc.model.experts[1]
    assert list(touch.encoders) == ["tactile_pads"]
    separate = build(PolicyConsensus, info, td)
    assert sorted(separate.model.experts[1].encoders) == ["tactile_left", "tactile_right"]
    bt = a_batch(pc, td)
    obs = pc._encoder_inputs(pc.batch_history(bt), "batch", train=False)
    touch.eval()
    with torch.no_grad():
        cond = touch.encode(obs)
        enc = touch.encoders["tactile_pads"]
        per_pad = [enc(obs[k].flatten(0, 1)).view(obs[k].shape[0], obs[k].shape[1], -1)
                   for k in (("tactile", "left"), ("tactile", "right"))]
    expected = torch.cat([*per_pad, obs["proprio"]], -1).flatten(1)
    assert torch.allclose(cond, expected, atol=1e-5)

