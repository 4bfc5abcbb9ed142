"""Diffusion Policy: noise schedule closed forms, samplers, EMA, multimodality, overfitting, act/reset."""
import math

import pytest
import torch
from tensordict import TensorDict

from vitacbullet.training import checkpoint
from vitacbullet.algorithms.diffusion.configuration_diffusion import DiffusionConfig
from vitacbullet.algorithms.common.ema import EMA, ema_decay
from vitacbullet.algorithms.diffusion.modeling_diffusion import DiffusionPolicy
from vitacbullet.algorithms.common.schedulers import NoiseSchedule
from vitacbullet.training.loop import train as train_loop
from vitacbullet.data.dataset import BatchSpec, ChunkSampler, dataset_info, fixed_batches, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.errors import VitacError


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# ---------------------------------------------------------------- schedules and samplers
def test_cosine_alphas_cumprod_matches_closed_form():
    s = NoiseSchedule(100, "squaredcos_cap_v2")
    f = lambda u: math.cos((u + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
    expect = torch.tensor([f((t + 1) / 100) / f(0) for t in range(100)], dtype=torch.float64)
    # every step but the last is uncapped, so ᾱ_t is exactly f((t+1)/T)/f(0)
    assert torch.allclose(s.alphas_cumprod[:-1], expect[:-1], rtol=1e-10)
    assert s.betas.max() <= 0.999 and s.betas[-1] == pytest.approx(0.999)
    assert torch.all(s.alphas_cumprod[1:] < s.alphas_cumprod[:-1])


@pytest.mark.parametrize("t", [0, 30, 70, 99])
def test_add_noise_has_the_moments_of_q_xt_given_x0(t):
    s = NoiseSchedule(100, "squaredcos_cap_v2")
    g = torch.Generator().manual_seed(0)
    n = 20000
    x0 = torch.tensor([0.8, -0.3, 0.0]).expand(n, 3)
    xt = s.add_noise(x0, torch.randn(n, 3, generator=g, dtype=torch.float64).float(), torch.full((n,), t))
    a = float(s.alphas_cumprod[t])
    sd_err = math.sqrt((1 - a) / n)
    assert torch.allclose(xt.mean(0), math.sqrt(a) * x0[0], atol=5 * sd_err)
    assert torch.allclose(xt.var(0), torch.full((3,), 1 - a), rtol=0.05)


def test_ddpm_posterior_is_the_gaussian_product():
    s = NoiseSchedule(100, "squaredcos_cap_v2")
    x0, xt = torch.tensor([0.5, -0.7]), torch.tensor([1.3, 0.2])
    for t in (1, 10, 50, 98):
        a_t, a_prev, beta, alpha = (float(s.alphas_cumprod[t]), float(s.alphas_cumprod[t - 1]), float(s.betas[t]),
                                    float(s.alphas[t]))
        # q(x_{t-1}|x_0) = N(√ᾱ_{t-1} x0, 1-ᾱ_{t-1}) times q(x_t|x_{t-1}) = N(√α_t x_{t-1}, β_t)
        prec = 1 / (1 - a_prev) + alpha / beta
        mean = (math.sqrt(a_prev) * x0 / (1 - a_prev) + math.sqrt(alpha) * xt / beta) / prec
        m, v = s.ddpm_posterior(x0, t, xt)
        assert torch.allclose(m, mean, atol=1e-6)
        assert v == pytest.approx(1 / prec, rel=1e-6)


def test_ddpm_step_samples_the_posterior_with_an_oracle_model():
    s = NoiseSchedule(100, "squaredcos_cap_v2", clip_sample=False)
    t, n = 40, 20000
    x0 = torch.full((n, 1), 0.4)
    xt = torch.full((n, 1), -0.6)
    a = float(s.alphas_cumprod[t])
    eps = (xt - math.sqrt(a) * x0) / math.sqrt(1 - a)  # ε that maps x_t back to x0 exactly
    out = s.ddpm_step(eps, t, xt, torch.Generator().manual_seed(1))
    m, v = s.ddpm_posterior(x0[:1], t, xt[:1])
    assert out.mean().item() == pytest.approx(m.item(), abs=5 * math.sqrt(v / n))
    assert out.var().item() == pytest.approx(v, rel=0.05)
    a0 = float(s.alphas_cumprod[0])
    eps0 = (xt - math.sqrt(a0) * x0) / math.sqrt(1 - a0)
    assert torch.allclose(s.ddpm_step(eps0, 0, xt), x0, atol=1e-5)  # last step: the mean, no noise


def test_ddim_with_an_oracle_lands_on_x0_and_eta0_is_deterministic():
    s = NoiseSchedule(100, "squaredcos_cap_v2")
    x0 = torch.tensor([[0.9, -0.2, 0.5]])

    def oracle(x_t, t):
        a = s.alphas_cumprod[t].float()[:, None]
        return (x_t - a.sqrt() * x0) / (1 - a).sqrt()

    assert s.ddim_timesteps(10) == [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]
    xT = torch.randn(1, 3, generator=torch.Generator().manual_seed(0))
    out = s.sample(oracle, xT, "ddim", 10, eta=0.0)
    assert torch.allclose(out, x0, atol=1e-5)

    def net(x_t, t):  # any fixed denoiser
        return torch.sin(3 * x_t) + 0.01 * t[:, None].float()

    a = s.sample(net, xT, "ddim", 10, eta=0.0, generator=torch.Generator().manual_seed(1))
    b = s.sample(net, xT, "ddim", 10, eta=0.0, generator=torch.Generator().manual_seed(2))
    c = s.sample(net, xT, "ddim", 10, eta=1.0, generator=torch.Generator().manual_seed(1))
    d = s.sample(net, xT, "ddim", 10, eta=1.0, generator=torch.Generator().manual_seed(2))
    assert torch.equal(a, b) and not torch.allclose(c, d)
    assert out.abs().max() <= 1.0 and c.abs().max() <= 1.0  # x̂0 clipped to ±1


# ---------------------------------------------------------------- EMA
def test_ema_decay_schedule_numbers():
    assert ema_decay(0) == 0.0 and ema_decay(1) == 0.0  # first two updates copy the weights
    assert ema_decay(2) == pytest.approx(1 - 2 ** -0.75)  # 0.4054
    assert ema_decay(100) == pytest.approx(1 - 100 ** -0.75)  # 0.9684
    assert ema_decay(10 ** 7) == 0.9999  # capped at max_decay
    assert ema_decay(5, update_after_step=10) == 0.0


def test_ema_update_follows_its_formula():
    lin = torch.nn.Linear(1, 1, bias=False)
    ema = EMA(lin)
    expect = float(lin.weight.detach())
    for i in range(6):
        with torch.no_grad():
            lin.weight.fill_(float(i + 1))
        d = ema_decay(i)
        assert ema.update(lin) == d
        expect = d * expect + (1 - d) * (i + 1)
        assert float(ema.averaged()["weight"]) == pytest.approx(expect)
    assert int(ema.step) == 6 and "weight" in ema.averaged()


# ---------------------------------------------------------------- policy helpers
def toy_policy(**kw):
    """Proprio-only dp with a 1-D action: the U-Net and sampler without image encoders."""
    base = dict(cameras=(), tactile_repr="none", proprio_dim=1, action_dim=1, n_obs_steps=1, horizon=4,
                n_action_steps=2, use_ema=False)
    base.update(kw)
    return DiffusionPolicy(DiffusionConfig.from_preset("tiny", **base))


def fit(policy, make_batch, steps, lr=3e-3, seed=0):
    """A minimal loop (the real one is tested below): batches from a seeded generator, noise from torch's."""
    torch.manual_seed(seed)
    opt = torch.optim.AdamW(policy.param_groups(), lr=lr)
    g = torch.Generator().manual_seed(seed)
    for step in range(steps):
        loss = policy.loss(make_batch(g))["loss_diffusion"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        policy.on_step_end(step + 1)
    return float(loss.detach())


def synthetic_policy(tmp_path, options=None, episodes=1, preset="tiny", **kw):
    torch.manual_seed(0)  # weight init
    path = write_synthetic_dataset(tmp_path / "data", episodes=episodes, **kw)
    td, meta = load_dataset(path)
    policy = DiffusionPolicy.from_dataset("dp", preset, dataset_info(td, meta), options or {})
    policy.fit_stats(td)
    return policy, td, path


def test_dp_reproduces_both_modes_where_a_regressor_averages():
    """Same observation, action chunk = +1 or −1 with equal probability."""
    torch.manual_seed(0)
    policy = toy_policy()
    policy.fit_stats(TensorDict({"action": torch.tensor([[-1.0], [1.0]]), "proprio": torch.zeros(2, 1)}, [2]))

    def batch(g, b=128):
        sign = torch.randint(0, 2, (b, 1, 1), generator=g).float() * 2 - 1
        return TensorDict({"proprio": torch.zeros(b, 1), "action_chunk": sign.expand(b, 4, 1).clone()}, [b])

    fit(policy, batch, 150)  # measured over seeds 0-2: modes 0.44-0.54 each, <= 1.3 % in between
    hist = TensorDict({"proprio": torch.zeros(400, 1, 1)}, [400, 1])
    chunk_mean = policy.sample(hist, torch.Generator().manual_seed(0)).mean((1, 2))
    plus, minus = (chunk_mean > 0.7).float().mean(), (chunk_mean < -0.7).float().mean()
    between = (chunk_mean.abs() < 0.5).float().mean()
    assert 0.25 < plus < 0.75 and 0.25 < minus < 0.75 and between < 0.05, (plus, minus, between)

    # A unimodal squared-error regressor on the same data predicts the average of the modes. (L1 has
    # no unique minimizer on an exact 50/50 split: any value in [-1, 1] is a median.)
    reg = torch.nn.Sequential(torch.nn.Linear(1, 16), torch.nn.ReLU(), torch.nn.Linear(16, 4))
    opt = torch.optim.Adam(reg.parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(1)
    for _ in range(150):
        bt = batch(g)
        loss = (reg(bt["proprio"]) - bt["action_chunk"][..., 0]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert reg(torch.zeros(1, 1)).abs().max() < 0.25


def test_dp_edge_pads_both_ends_with_the_nearest_valid_action():
    """A chunk padded before the episode's start (the past offset) or after its end trains on the nearest
    valid action there, whatever the padded slots hold."""
    policy = toy_policy(horizon=4)
    chunk = torch.tensor([[9.0, 0.1, 0.2, 0.3], [0.1, 0.2, 0.3, 9.0]])[..., None]
    pad = torch.tensor([[True, False, False, False], [False, False, False, True]])
    batch = TensorDict({"proprio": torch.zeros(2, 1, 1), "action_chunk": chunk, "action_is_pad": pad}, [2])
    filled = chunk.clone()
    filled[0, 0], filled[1, 3] = 0.1, 0.3
    losses = []
    for c, p in ((chunk, pad), (filled, torch.zeros_like(pad))):
        torch.manual_seed(0)
        losses.append(policy.loss(batch.clone().set("action_chunk", c).set("action_is_pad", p))["loss_diffusion"])
    torch.testing.assert_close(losses[0], losses[1])


def test_dp_overfits_one_synthetic_episode(tmp_path):
    """Two cameras + proprio, observation horizon 2, through the loader's sampler; DDIM-10 samples.

    x0-parameterized (prediction="sample"): it fits this 7-D toy in ~200 steps, where the ε default
    needs ~1400 (measured: sample error 0.11 at 1400 steps), too slow for a unit test. The ε path is
    exercised by the two-mode test and the training-loop test.
    """
    policy, td, _ = synthetic_policy(tmp_path, {"horizon": 8, "n_action_steps": 4, "image_size": 16, "crop_size": 0,
                                                "prediction": "sample"},
                                     steps=16, camera_hw=(16, 16), tactile_hw=(8, 8))
    spec = BatchSpec.from_config(policy.config)
    sampler = ChunkSampler(td, spec, 24, torch.Generator().manual_seed(0))
    first = float(policy.loss(sampler.sample())["loss_diffusion"].detach())
    last = fit(policy, lambda g: sampler.sample(), 200, lr=2e-3)
    policy.eval()
    (bt,) = list(fixed_batches(td, spec, 64, 1))
    assert bt["proprio"].shape[:2] == (16, 2)  # every frame, with its history
    target = policy.action_norm(bt["action_chunk"])  # in [-1, 1] units
    pred = policy.action_norm(policy.sample(policy.batch_history(bt), torch.Generator().manual_seed(0)))
    err = (pred - target).abs().mean()
    mean_baseline = (target - target.mean((0, 1))).abs().mean()  # ~0.6: predicting the average chunk
    assert last < first / 20, (first, last)
    assert err < 0.1 and err < 0.2 * mean_baseline, (float(err), float(mean_baseline))


# ---------------------------------------------------------------- act / reset / errors
def test_act_keeps_history_and_queue_per_env_and_reset_replans_only_those_rows():
    policy = toy_policy(n_obs_steps=2, n_action_steps=3, horizon=4)
    seen = []

    def fake_sample(hist, generator=None):
        seen.append(hist["proprio"][..., 0].clone())
        b = hist.batch_size[0]
        return torch.arange(4.0)[None, :, None].expand(b, 4, 1) + 10 * hist["proprio"][:, -1:, :]

    policy.sample = fake_sample
    obs = lambda v: TensorDict({"proprio": torch.tensor([[v], [v + 0.5]])}, [2])  # noqa: E731
    a0 = policy.act(obs(1.0))["action"]
    assert torch.equal(seen[0], torch.tensor([[1.0, 1.0], [1.5, 1.5]]))  # first frame repeated
    assert torch.allclose(a0[:, 0], torch.tensor([10.0, 15.0]))
    a1 = policy.act(obs(2.0))["action"]
    assert len(seen) == 1 and torch.allclose(a1[:, 0], torch.tensor([11.0, 16.0]))  # from the queue
    policy.reset([1])
    policy.act(obs(3.0))
    assert torch.equal(seen[1], torch.tensor([[3.5, 3.5]]))  # only env 1 replans, its history restarted
    policy.act(obs(4.0))
    assert torch.equal(seen[2], torch.tensor([[3.0, 4.0]]))  # env 0's queue ran out: history = (t-1, t)
    policy.reset(torch.tensor([True, False]))  # a mask works too
    policy.act(obs(5.0))
    assert torch.equal(seen[3], torch.tensor([[5.0, 5.0]]))
    single = policy.act(TensorDict({"proprio": torch.tensor([1.0])}, []))["action"]
    assert single.shape == (1,)


def test_same_seed_same_actions_and_ema_weights_are_used_for_inference(tmp_path):
    policy, td, _ = synthetic_policy(tmp_path)
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.01)
    policy.on_step_end(1)  # decay 0: copies
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(1.0)
    policy.on_step_end(2)  # decay 0 again: copies the moved weights
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(1.0)
    raw = dict(policy.model.named_parameters())
    for n, p in policy.inference_model().named_parameters():  # EMA = raw weights before the last +1
        assert torch.allclose(p, raw[n] - 1.0, atol=1e-5)
    obs = td[:2].clone()
    policy.seed(3)
    a = policy.act(obs.clone())["action"]
    policy.reset()
    policy.seed(3)
    assert torch.equal(policy.act(obs.clone())["action"], a)
    other = DiffusionPolicy.from_config(policy.config)  # state dict carries EMA and normalization
    other.load_state_dict(policy.state_dict())
    other.seed(3)
    assert torch.equal(other.act(obs.clone())["action"], a)


def test_nan_and_missing_inputs_raise_vitac_errors(tmp_path):
    policy, td, _ = synthetic_policy(tmp_path)
    (bt,) = list(fixed_batches(td, BatchSpec.from_config(policy.config), 4, 1))
    policy.loss(bt)  # the clean batch is fine
    bad = bt.clone()
    bad["action_chunk"][0, 3, 1] = float("nan")
    with pytest.raises(VitacError, match="action_chunk.*NaN"):
        policy.loss(bad)
    bad = bt.clone()
    bad["proprio"][1, 0, 0] = float("nan")
    with pytest.raises(VitacError, match="proprio.*NaN"):
        policy.loss(bad)
    obs = td[:2].clone()
    obs["proprio"][0, 0] = float("inf")
    with pytest.raises(VitacError, match="proprio"):
        policy.act(obs)
    flat = bt.clone()
    flat["proprio"] = bt["proprio"][:, -1]  # no history dim
    with pytest.raises(VitacError, match="n_obs=2"):
        policy.loss(flat)
    info = dataset_info(td, {})
    with pytest.raises(VitacError, match="--flows"):
        DiffusionPolicy.from_dataset("dp", "tiny", info, {"tactile_repr": "cumulative"})
    with pytest.raises(VitacError, match="divisible"):
        DiffusionPolicy.from_dataset("dp", "tiny", info, {"horizon": 6, "n_action_steps": 4,
                                                          "down_dims": [16, 32, 64]})
    with pytest.raises(VitacError, match="tactile_repr"):
        DiffusionPolicy.from_dataset("dp", "tiny", info, {"tactile_repr": "depth"})
    with pytest.raises(VitacError, match="unknown option 'horizn'"):
        DiffusionPolicy.from_dataset("dp", "tiny", info, {"horizn": 8})


@pytest.mark.parametrize("tactile_repr", ["raw", "tmc", "cumulative"])
def test_tactile_reprs_add_their_inputs(tmp_path, tactile_repr):
    policy, td, _ = synthetic_policy(tmp_path, {"tactile_repr": tactile_repr}, flows=True)
    kind = {"raw": "tactile", "tmc": "tmc", "cumulative": "flow"}[tactile_repr]
    assert any(k.startswith(kind + "/") for k in policy.config["obs_keys"])
    assert len(policy.model.encoders) == 4  # two cameras + two pads
    (bt,) = list(fixed_batches(td, BatchSpec.from_config(policy.config), 4, 1))
    assert torch.isfinite(policy.loss(bt)["loss_diffusion"])
    if tactile_repr != "raw":
        assert float(policy.tmc_scale if kind == "tmc" else policy.flow_scale) != 1.0  # fitted
    assert policy.act(td[:2].clone())["action"].shape == (2, 7)


def test_training_loop_checkpoint_round_trip_and_bit_exact_resume_with_ema(tmp_path):
    data = write_synthetic_dataset(tmp_path / "data", episodes=2, steps=12, camera_hw=(16, 16), tactile_hw=(8, 8))
    opts = {"horizon": 8, "n_action_steps": 4}
    train_loop("dp", data, tmp_path / "a", preset="tiny", steps=6, options=opts, progress=False)
    train_loop("dp", data, tmp_path / "b", preset="tiny", steps=6, options=opts, progress=False, stop_after=3)
    train_loop("dp", data, tmp_path / "b", preset="tiny", steps=6, options=opts, progress=False, resume=True)
    wa = checkpoint.load_weights(checkpoint.resolve_checkpoint(tmp_path / "a"))
    wb = checkpoint.load_weights(checkpoint.resolve_checkpoint(tmp_path / "b"))
    assert int(wa["ema.step"]) == 6 and any(k.startswith("ema.") and k != "ema.step" for k in wa)
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    policy = checkpoint.load_policy(tmp_path / "a")
    assert isinstance(policy, DiffusionPolicy) and int(policy.ema.step) == 6
    assert policy.config["obs_horizon"] == 2 and policy.config["chunk_size"] == 8
    state = checkpoint.load_train_state(checkpoint.resolve_checkpoint(tmp_path / "a"))
    assert tuple(state["optimizer"]["param_groups"][0]["betas"]) == (0.95, 0.999)  # param_groups() reached AdamW
    td, _ = load_dataset(data)
    assert policy.act(td[:3].clone())["action"].shape == (3, 7)


def test_image_encoder_features_all_carry_gradient():
    """Every output feature of the keypoint encoder reaches the backbone (robomimic's VisualCore has no
    activation after its projection; a ReLU there zeroed, and froze, about half the features)."""
    from vitacbullet.algorithms.diffusion.modeling_diffusion import ImageEncoder

    torch.manual_seed(0)
    enc = ImageEncoder(3, 8, 8, 16)
    feats = enc(torch.rand(4, 3, 96, 96))  # a 3×3 map, as at the cpu preset
    conv = enc.backbone.conv1.weight
    for j in range(feats.shape[1]):
        g, = torch.autograd.grad(feats[:, j].sum(), conv, retain_graph=True)
        assert g.abs().sum() > 0, f"feature {j} has no gradient"
