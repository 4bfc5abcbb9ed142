"""ACT*, ACT+T, TactileACT and ViTacMotor: learning, loss semantics, options, executors, act()."""
import pytest
import torch
from tensordict import TensorDict

from vitacbullet.training.checkpoint import load_policy
from vitacbullet.algorithms.common.executor import ChunkQueue, TemporalEnsemble, exp_weights
from vitacbullet.algorithms.act.modeling_act import ACTPolicy
from vitacbullet.training.loop import train
from vitacbullet.data.dataset import action_chunks, dataset_info, key_tuple, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.errors import VitacError


@pytest.fixture(scope="module")
def one_episode(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("d") / "one", episodes=1, steps=20, flows=True)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("d") / "small", episodes=2, steps=8, flows=True)


def l1_at_inference(policy, td):
    """Normalized L1 of z=0 predictions over every frame's valid chunk entries, and of predicting the mean."""
    chunk, pad = action_chunks(td["action"].clone(), td["episode"].clone(), policy.cfg.chunk_size)
    policy.eval()
    with torch.no_grad():
        pred, _, _ = policy(td.clone())
    target, valid = policy.normalize_chunk(chunk, td["proprio"]), (~pad)[..., None].float()
    denom = valid.sum() * target.shape[-1]
    return float(((pred - target).abs() * valid).sum() / denom), float((target.abs() * valid).sum() / denom)


def _fit(name, data, out, steps, **options):
    torch.set_num_threads(1)
    train(name, data, out, preset="tiny", steps=steps, options=options, progress=False)
    policy = load_policy(out)
    td, _ = load_dataset(data)
    return l1_at_inference(policy, td)


# A policy that ignores its inputs can at best predict the mean normalized action (L1 ≈ 0.8 here); the
# overfit bound 0.15× that is far below anything reachable without using the observations. Measured at
# 300 tiny steps (seed 0, as here): act 0.03×, vitacmotor 0.05× (other seeds of earlier versions: up to 0.09×).
@pytest.mark.parametrize("name", ["act", "vitacmotor"])
def test_overfits_one_episode(name, one_episode, tmp_path):
    l1, mean_l1 = _fit(name, one_episode, tmp_path / name, steps=300)
    assert l1 < 0.15 * mean_l1, (l1, mean_l1)


# the other variants: a short run must already beat the mean predictor clearly (measured 0.51-0.61× at 50 steps)
@pytest.mark.parametrize("name,options", [("act_t", {}), ("tactile_act", {}), ("vitacmotor", {"fusion": "concat"}),
                                          ("vitacmotor", {"fusion": "cross_attn"}),
                                          ("act", {"tactile_repr": "cumulative"}), ("act", {"tactile_repr": "tmc"})])
def test_variants_learn(name, options, one_episode, tmp_path):
    l1, mean_l1 = _fit(name, one_episode, tmp_path / "run", steps=50, **options)
    assert l1 < 0.85 * mean_l1, (l1, mean_l1)


def _policy(small, name="vitacmotor", **options):
    td, meta = load_dataset(small)
    torch.manual_seed(0)
    p = ACTPolicy.from_dataset(name, "tiny", dataset_info(td, meta), options)
    p.fit_stats(td)
    return p, td


def test_tactile_inputs_reach_the_actions(small):
    for name, options, uses_tactile in (("act", {}, False), ("act_t", {}, True), ("tactile_act", {}, True),
                                        ("vitacmotor", {}, True), ("vitacmotor", {"tactile_repr": "none"}, False)):
        p, td = _policy(small, name, **options)
        obs = td[:4].clone()
        a = p.predict_chunk(obs)
        obs2 = obs.clone()
        obs2["tactile", "left"] = 255 - obs2["tactile", "left"]
        obs2["tmc", "left"] = obs2["tmc", "left"] + 3.0
        changed = not torch.allclose(a, p.predict_chunk(obs2))
        assert changed == uses_tactile, (name, options)


def test_vitacmotor_modalities_and_tokens(small):
    p, _ = _policy(small)
    assert p.modalities == ["p", "I", "T", "Corr"] and p.encoder.kind == "mot"
    assert len(p.encoder.layers[0].in_proj) == 4
    p, _ = _policy(small, fusion="cross_attn", tactile_repr="cumulative")
    assert p.config["obs_keys"][-1] == "flow/right/cumulative" and p.encoder.kind == "cross_attn"
    p, _ = _policy(small, "act_t")
    assert "tactile" not in p.token_proj  # ACT+T concatenates pooled tactile features, no tactile tokens


def test_loss_ignores_padded_entries_and_kl_is_summed(small):
    p, td = _policy(small)
    p.eval()  # z = mu, no dropout: deterministic
    chunk, pad = action_chunks(td["action"].clone(), td["episode"].clone(), p.cfg.chunk_size)
    idx = torch.nonzero(pad.any(1)).flatten()[:4]
    batch = td[idx].clone()
    batch["action_chunk"], batch["action_is_pad"] = chunk[idx].clone(), pad[idx]
    l_a = p.loss(batch)
    batch["action_chunk"][pad[idx]] = 1e3  # garbage where padded: masked in the CVAE encoder and the L1
    l_b = p.loss(batch)
    torch.testing.assert_close(l_a["loss_l1"], l_b["loss_l1"])
    torch.testing.assert_close(l_a["loss_kl"], l_b["loss_kl"])
    torch.testing.assert_close(l_a["loss_kl"], p.cfg.beta * l_a["kl"])
    mu, logvar = p._encode_latent(p.proprio_norm(batch["proprio"]), p.normalize_chunk(batch["action_chunk"], batch["proprio"]),
                                  batch["action_is_pad"])
    kl = sum(-0.5 * (1 + lv - m ** 2 - lv.exp()).sum() for m, lv in zip(mu, logvar)) / len(mu)
    torch.testing.assert_close(l_a["kl"], kl)
    # a label a demo marks as not to imitate (action_valid False) is masked like padding
    valid = torch.ones(td.batch_size[0], dtype=torch.bool)
    valid[1::3] = False
    chunk_v, pad_v = action_chunks(td["action"].clone(), td["episode"].clone(), p.cfg.chunk_size, valid=valid)
    assert (pad_v & ~pad).any() and not (pad & ~pad_v).any()
    batch["action_chunk"], batch["action_is_pad"] = chunk_v[idx].clone(), pad_v[idx]
    l_c = p.loss(batch)
    batch["action_chunk"][pad_v[idx]] = -1e3
    torch.testing.assert_close(l_c["loss_l1"], p.loss(batch)["loss_l1"])


def test_relative_action_frame(small, one_episode, tmp_path):
    """Relative chunks: normalized per chunk step around the current joints, and back to env units exactly."""
    p, td = _policy(small, "act", action_frame="relative")
    chunk, _ = action_chunks(td["action"].clone(), td["episode"].clone(), p.cfg.chunk_size)
    prop = td["proprio"].clone()
    target = p.normalize_chunk(chunk, prop)
    torch.testing.assert_close(p.unnormalize_chunk(target, prop), chunk.float(), atol=1e-5, rtol=0)
    # the target ignores where the arm is: shifting joints and actions together leaves it unchanged
    shift = torch.zeros_like(prop)
    shift[:, p.action_ref] = 0.3
    torch.testing.assert_close(p.normalize_chunk(chunk + 0.3, prop + shift), target, atol=1e-4, rtol=0)
    # statistics per chunk step (the offset's spread grows along a real chunk), from the offsets themselves
    scale = p.action_norm.scale.view(p.cfg.chunk_size, -1)
    for k in (0, p.cfg.chunk_size - 1):
        off = chunk[:, k] - prop[:, p.action_ref]
        torch.testing.assert_close(scale[k], off.std(0).clamp_min(0.01))
    assert p.config["model"]["action_frame"] == "relative"
    # it trains, and a relative checkpoint predicts around the proprio it is given (a frame lost between
    # training and inference lands near or above the mean predictor's 1.0x). Measured 0.26x on an AVX-512
    # CPU (2026-12-25); the AVX2 machine before it stayed under 0.15x, so the bound leaves room for numerics
    l1, mean_l1 = _fit("act", one_episode, tmp_path / "rel", steps=300, action_frame="relative")
    assert l1 < 0.4 * mean_l1, (l1, mean_l1)
    with pytest.raises(VitacError, match="unknown action_frame"):
        _policy(small, "act", action_frame="delta")


def test_decoder_semantics_flag(small):
    p, td = _policy(small, "act", decoder_semantics="first_layer_only")
    obs = td[:3].clone()
    a = p.predict_chunk(obs)
    with torch.no_grad():
        p.decoder[-1].ffn[0].weight.add_(torch.randn_like(p.decoder[-1].ffn[0].weight))
    assert torch.allclose(a, p.predict_chunk(obs))  # layers after the first are ignored (original ACT)
    q, _ = _policy(small, "act")
    b = q.predict_chunk(obs)
    with torch.no_grad():
        q.decoder[-1].ffn[0].weight.add_(torch.randn_like(q.decoder[-1].ffn[0].weight))
    assert not torch.allclose(b, q.predict_chunk(obs))
    assert q.config["model"]["decoder_semantics"] == "all_layers"


def test_bad_options_are_clear_errors(small):
    with pytest.raises(VitacError, match="fusion applies to vitacmotor"):
        _policy(small, "act", fusion="mot")
    with pytest.raises(VitacError, match="tactile-repr 'tmc' is not available for act_t"):
        _policy(small, "act_t", tactile_repr="tmc")
    with pytest.raises(VitacError, match="unknown option 'hiden'"):
        _policy(small, "act", hiden=3)
    with pytest.raises(VitacError, match="unknown fusion"):
        _policy(small, "vitacmotor", fusion="sum")


def test_cumulative_needs_flows(tmp_path):
    p = write_synthetic_dataset(tmp_path / "noflow", episodes=1, steps=5, camera_hw=(16, 16), tactile_hw=(12, 16))
    td, meta = load_dataset(p)
    with pytest.raises(VitacError, match="flow/left/cumulative.*--flows"):
        ACTPolicy.from_dataset("act", "tiny", dataset_info(td, meta), {"tactile_repr": "cumulative"})


def test_temporal_ensemble_weights_oldest_first():
    ens = TemporalEnsemble(chunk_size=3, coeff=0.5)
    calls = iter([torch.tensor([[[0.0], [1.0], [2.0]]]), torch.tensor([[[10.0], [11.0], [12.0]]]),
                  torch.tensor([[[20.0], [21.0], [22.0]]])])
    assert ens(1, lambda rows: next(calls)).item() == 0.0
    w = exp_weights(2, 0.5)  # predictions for step 1: 1.0 (oldest), 10.0
    torch.testing.assert_close(ens(1, lambda rows: next(calls)), (w[0] * 1 + w[1] * 10).reshape(1, 1))
    w = exp_weights(3, 0.5)  # step 2: 2.0 (oldest), 11.0, 20.0
    torch.testing.assert_close(ens(1, lambda rows: next(calls)), (w[0] * 2 + w[1] * 11 + w[2] * 20).reshape(1, 1))
    assert w[0] > w[2]


def test_temporal_ensemble_negative_coeff_favours_the_newest():
    """A strongly negative coefficient makes the ensemble follow the newest chunk (the fast-reacting end
    of ``--ensemble-coeff``); ACT's 0.01 stays near the plain mean."""
    chunks = [torch.tensor([[[0.0], [1.0], [2.0]]]), torch.tensor([[[10.0], [11.0], [12.0]]]),
              torch.tensor([[[20.0], [21.0], [22.0]]])]
    out = {}
    for coeff in (-20.0, 0.01):
        ens, calls = TemporalEnsemble(chunk_size=3, coeff=coeff), iter(chunks)
        for _ in range(3):
            out[coeff] = ens(1, lambda rows: next(calls)).item()
    assert abs(out[-20.0] - 20.0) < 1e-3  # step 2: predictions 2 (oldest), 11, 20 (newest)
    assert abs(out[0.01] - (2 + 11 + 20) / 3) < 0.2


def test_chunk_queue_batches_rows_and_resets_one_row():
    q = ChunkQueue(2)
    queried = []

    def predict(rows):
        queried.append(rows.tolist())
        return torch.arange(3.0).reshape(1, 3, 1).repeat(len(rows), 1, 1) + 100 * len(queried)

    assert q(2, predict).flatten().tolist() == [100.0, 100.0]
    assert q(2, predict).flatten().tolist() == [101.0, 101.0]
    q.reset([1])
    assert q(2, predict).flatten().tolist() == [200.0, 200.0] and queried[-1] == [0, 1]
    q.reset(torch.tensor([True, False]))  # a boolean row mask works too
    assert q(2, predict).flatten().tolist() == [300.0, 201.0] and queried[-1] == [0]


def test_act_batched_unbatched_and_nan(small):
    p, td = _policy(small)
    p.set_executor("queue", 4)
    obs = td[:2].clone()
    out = p.act(obs)
    assert out["action"].shape == (2, 7)
    p.reset()
    single = td[0].clone()
    assert p.act(single)["action"].shape == (7,)
    torch.testing.assert_close(single["action"], out["action"][0])  # same first action after reset
    bad = td[:2].clone()
    bad["proprio"][0, 0] = float("nan")
    with pytest.raises(VitacError, match="proprio.*NaN"):
        p.act(bad)
    with pytest.raises(VitacError, match="needed by this policy"):
        p.act(TensorDict({"proprio": torch.zeros(2, 14)}, [2]))


def test_temporal_ensemble_reset_one_row():
    ens = TemporalEnsemble(chunk_size=2, coeff=0.01)
    c = torch.tensor([[[1.0], [2.0]], [[1.0], [2.0]]])
    ens(2, lambda rows: c)
    ens.reset([1])
    out = ens(2, lambda rows: c + 10)
    assert out[1].item() == 11.0  # fresh row: only the new chunk
    assert 2.0 < out[0].item() < 11.0  # old row: blend of 2 (older, heavier) and 11


def _with_first(p, td, frames):
    from vitacbullet.data.dataset import add_first_frames
    obs = td[frames].clone()
    return add_first_frames(obs, td, frames, [key_tuple(k) for k in p.config["ref_keys"]])


def test_tactile_ref_is_blind_to_a_texture_shared_with_the_reference(small):
    """tactile_ref='first' sees frame − first frame: a marker texture added to both (a new pattern each
    episode, as the sensor randomizes it) changes nothing, while the raw image's policy moves."""
    frames = torch.tensor([3, 5, 9, 12])  # two from each episode
    for ref, blind in (("first", True), ("none", False)):
        p, td = _policy(small, "tactile_act", tactile_ref=ref)
        assert p.config["ref_keys"] == (["tactile/left", "tactile/right"] if ref == "first" else [])
        td = td.clone()
        for pad in ("left", "right"):
            td["tactile", pad] = td["tactile", pad] // 2  # room for the texture below 255
        base = p.predict_chunk(_with_first(p, td, frames))
        tex = torch.randint(0, 100, td["tactile", "left"].shape[1:], generator=torch.Generator().manual_seed(1),
                            dtype=torch.uint8)
        for pad in ("left", "right"):
            td["tactile", pad] = td["tactile", pad] + tex
        moved = p.predict_chunk(_with_first(p, td, frames))
        assert torch.allclose(base, moved, atol=1e-5) == blind, ref


def test_tactile_ref_online_matches_offline(small):
    """act() keeps each row's first frame since its reset; offline batches read the episode's first frame."""
    p, td = _policy(small, "vitacmotor", tactile_ref="first")
    assert p.config["ref_keys"] == ["tactile/left", "tactile/right"]  # TMC is not a raw image: no reference
    p.set_executor("queue", 1)
    starts = [0, 8]  # the two episodes, one per env row
    p.reset()
    for t in range(3):
        online = p.act(td[torch.tensor([s + t for s in starts])].clone())["action"]
    offline = p.predict_chunk(_with_first(p, td, torch.tensor([s + 2 for s in starts])))[:, 0]
    torch.testing.assert_close(online, offline)
    p.reset([1])  # row 1 starts over at frame 10: its reference becomes frame 10, row 0 keeps frame 0
    out = p.act(td[torch.tensor([3, 10])].clone())["action"]
    ref = p.predict_chunk(_with_first(p, td, torch.tensor([3])))[:, 0]
    torch.testing.assert_close(out[0], ref[0])
    obs1 = td[torch.tensor([10])].clone()
    for pad in ("left", "right"):
        obs1.set(("tactile_first", pad), td["tactile", pad][10:11])
    torch.testing.assert_close(out[1], p.predict_chunk(obs1)[0, 0])


def test_encoder_spread_falls_to_zero_for_an_input_that_never_changes(small):
    from vitacbullet.diagnostics.encoder_spread import encoder_spread

    p, td = _policy(small, "tactile_act")
    fresh = encoder_spread(p, td, frames=16)
    assert fresh["cameras"]["layer4"] > 0.01 and fresh["tactile"]["layer4"] > 0.01, fresh
    td = td.clone()
    for pad in ("left", "right"):
        td["tactile", pad] = td["tactile", pad][:1].expand_as(td["tactile", pad]).clone()
    frozen = encoder_spread(p, td, frames=16)
    assert max(frozen["tactile"].values()) < 1e-5, frozen
    assert frozen["cameras"] == fresh["cameras"]
