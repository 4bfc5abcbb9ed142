"""Dataset loader, episode split, precomputed chunks and the replay-buffer sampler."""
import json
import os

import pytest
import torch

from vitacbullet.data.dataset import (BatchSpec, ChunkSampler, action_chunks, dataset_info, episode_bounds,
                                      fixed_batches, history_index, load_dataset, split_by_episode)
from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.errors import VitacError


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    # episode lengths 6, 7, 8 (vary_length)
    return write_synthetic_dataset(tmp_path_factory.mktemp("d") / "ds", episodes=3, steps=6, camera_hw=(16, 16),
                                   tactile_hw=(12, 16))


def test_synthetic_dataset_follows_the_contract(ds):
    td, meta = load_dataset(ds)
    assert td.batch_size[0] == meta["frames"] == 6 + 7 + 8
    assert td["pixels", "third"].dtype == torch.uint8 and td["pixels", "third"].shape[1:] == (16, 16, 3)
    assert td["tactile", "left"].shape[1:] == (12, 16, 3) and td["tmc", "right"].dtype == torch.float32
    assert td["proprio"].shape[1:] == (14,) and td["action"].shape[1:] == (7,)
    assert td["step"][:7].tolist() == [0, 1, 2, 3, 4, 5, 0]
    for k in ("task", "episodes", "frames", "seed", "sensor", "resolutions", "control_hz", "proprio_dim",
              "action_dim", "obs_keys", "versions", "expert_success_rate", "attempted"):
        assert k in meta
    info = dataset_info(td, meta)
    assert info["shapes"]["pixels/wrist"] == [16, 16, 3] and "episode" not in info["shapes"]


def test_missing_and_corrupt_files_name_the_file(ds, tmp_path):
    with pytest.raises(VitacError, match="does not exist"):
        load_dataset(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(VitacError, match="meta.json"):
        load_dataset(empty)
    (empty / "meta.json").write_text("{not json")
    with pytest.raises(VitacError, match="meta.json.*corrupt"):
        load_dataset(empty)
    (empty / "meta.json").write_text("{}")
    with pytest.raises(VitacError, match="data"):
        load_dataset(empty)


def test_truncated_memmap_is_reported_before_loading(tmp_path):
    p = write_synthetic_dataset(tmp_path / "t", episodes=2, steps=5, camera_hw=(16, 16), tactile_hw=(12, 16))
    f = p / "data" / "pixels" / "third.memmap"
    os.truncate(f, os.path.getsize(f) // 2)
    with pytest.raises(VitacError, match=r"pixels/third\.memmap.*truncated"):
        load_dataset(p)


def test_frame_count_mismatch_is_reported(tmp_path):
    p = write_synthetic_dataset(tmp_path / "m", episodes=2, steps=5, camera_hw=(16, 16), tactile_hw=(12, 16))
    meta = json.loads((p / "meta.json").read_text())
    meta["frames"] += 3
    (p / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(VitacError, match="incomplete"):
        load_dataset(p)


def test_chunks_pad_at_episode_ends_without_spilling():
    episode = torch.tensor([0, 0, 0, 1, 1, 1, 1])
    action = torch.arange(7.0)[:, None]  # action value = frame index
    chunk, is_pad = action_chunks(action, episode, chunk=3)
    assert chunk[1, :, 0].tolist() == [1, 2, 2] and is_pad[1].tolist() == [False, False, True]
    assert chunk[2, :, 0].tolist() == [2, 2, 2] and is_pad[2].tolist() == [False, True, True]
    assert chunk[3, :, 0].tolist() == [3, 4, 5] and not is_pad[3].any()
    assert is_pad[6].tolist() == [False, True, True]
    # past offset (Diffusion Policy style): pads at episode start, never reads the previous episode
    chunk, is_pad = action_chunks(action, episode, chunk=3, offset=-1)
    assert chunk[3, :, 0].tolist() == [3, 3, 4] and is_pad[3].tolist() == [True, False, False]
    assert history_index(episode, 2)[3].tolist() == [3, 3] and history_index(episode, 2)[4].tolist() == [3, 4]
    # action_valid: a step whose action is no label is masked wherever a chunk reaches it, value kept
    valid = torch.tensor([True, True, True, True, False, False, True])
    chunk, is_pad = action_chunks(action, episode, chunk=3, valid=valid)
    assert chunk[3, :, 0].tolist() == [3, 4, 5] and is_pad[3].tolist() == [False, True, True]
    assert is_pad[5].tolist() == [True, False, True] and is_pad[0].tolist() == [False, False, False]


def test_split_is_by_whole_episodes(ds):
    td, _ = load_dataset(ds)
    train, val = split_by_episode(td, 0.1)
    assert set(train["episode"].tolist()) == {0, 1} and set(val["episode"].tolist()) == {2}
    assert train.batch_size[0] + val.batch_size[0] == td.batch_size[0]
    single, none = split_by_episode(td[:6], 0.1)
    assert none is None and single.batch_size[0] == 6


def test_sampler_returns_matching_chunks_and_is_deterministic(ds):
    td, _ = load_dataset(ds)
    spec = BatchSpec([("pixels", "third"), "proprio"], chunk_size=4)
    s1 = ChunkSampler(td, spec, 16, torch.Generator().manual_seed(3))
    s2 = ChunkSampler(td, spec, 16, torch.Generator().manual_seed(3))
    b1, b2 = s1.sample(), s2.sample()
    assert torch.equal(b1["index"], b2["index"])
    chunk, is_pad = action_chunks(td["action"].clone(), td["episode"].clone(), 4)
    assert torch.equal(b1["action_chunk"], chunk[b1["index"]]) and torch.equal(b1["action_is_pad"], is_pad[b1["index"]])
    assert torch.equal(b1["pixels", "third"], td["pixels", "third"][b1["index"]])
    assert "tactile" not in b1.keys()  # only the keys the policy reads are loaded


def test_sampler_and_validation_batches_carry_each_episodes_first_frame(ds):
    td, _ = load_dataset(ds)
    key = ("tactile", "left")
    spec = BatchSpec([key, "proprio"], chunk_size=2, ref_keys=[key])
    b = ChunkSampler(td, spec, 32, torch.Generator().manual_seed(0)).sample()
    ep = td["episode"]
    first = torch.stack([torch.nonzero(ep == ep[i]).flatten()[0] for i in b["index"]])
    assert len(set(ep[b["index"]].tolist())) > 1 and bool((first != b["index"]).any())
    assert torch.equal(b["tactile_first", "left"], td["tactile", "left"][first])
    n = td.batch_size[0]
    v, idx = next(fixed_batches(td, spec, 8, 1)), torch.linspace(0, n - 1, 8).round().long()
    assert torch.equal(v["tactile_first", "left"], td["tactile", "left"][episode_bounds(ep)[0][idx]])


def test_sampler_history_and_missing_keys(ds):
    td, _ = load_dataset(ds)
    s = ChunkSampler(td, BatchSpec(["proprio"], 2, obs_horizon=2), 32, torch.Generator().manual_seed(0))
    b = s.sample()
    assert b["proprio"].shape == (32, 2, 14)
    prev = history_index(td["episode"].clone(), 2)[b["index"], 0]  # t-1, or t itself at an episode start
    assert torch.equal(b["proprio"][:, 1], td["proprio"][b["index"]])
    assert torch.equal(b["proprio"][:, 0], td["proprio"][prev])
    with pytest.raises(VitacError, match="flow/left/cumulative.*--flows"):
        ChunkSampler(td, BatchSpec([("flow", "left", "cumulative")], 2), 4, torch.Generator())


def test_cue_probe_reads_a_drawn_angle_and_not_a_shuffled_one(tmp_path, capsys):
    """The probe's verdict must follow the frames: the angle of the red square about the image centre is
    drawn in every third-view frame (readable), the same labels shuffled across episodes are not."""
    import numpy as np

    from vitacbullet.diagnostics.cue_probe import cue_probe, main
    from vitacbullet.io import read_json, write_json_atomic

    src = write_synthetic_dataset(tmp_path / "src", episodes=24, steps=20, camera_hw=(24, 24), vary_length=False)
    td = load_dataset(src)[0].to_tensordict()
    red = (td["pixels", "third"][..., 0] > 150).float()  # (N, h, w) the square's pixels
    yy, xx = torch.meshgrid(torch.arange(24.0), torch.arange(24.0), indexing="ij")
    cy, cx = (red * yy).sum((1, 2)) / red.sum((1, 2)), (red * xx).sum((1, 2)) / red.sum((1, 2))
    td.set(("privileged", "angle"), torch.atan2(cy - 11.5, cx - 11.5))
    noise = torch.rand(len(cx), generator=torch.Generator().manual_seed(0)) * 24  # in no frame
    td.set(("privileged", "centre"), torch.stack([cx, noise], 1))  # a vector quantity, probed by element
    path = tmp_path / "probe"
    td.memmap_(path / "data")
    write_json_atomic(path / "meta.json", read_json(src / "meta.json"))
    seen = cue_probe(path, "privileged/angle", ["pixels/third"], angle=True, epochs=6, early=5)
    blind = cue_probe(path, "privileged/angle", ["pixels/third"], angle=True, epochs=6, shuffle=True, early=5)
    assert seen["val_episodes"] == 5 and seen["circular_correlation"] > 0.8, seen
    assert seen["mae_deg"] < 0.5 * seen["baseline_mae_deg"] and "early_mae_deg" in seen
    # 5 held-out episodes give a wide chance range of correlation; the error is the firmer check
    assert blind["circular_correlation"] < seen["circular_correlation"] - 0.4, blind
    assert blind["mae_deg"] > 0.7 * blind["baseline_mae_deg"], blind
    # wrong names are one-line errors that list what the dataset has
    assert main([str(path), "--target", "privileged/nope", "--views", "pixels/third"]) == 2
    with pytest.raises(VitacError, match="has no 'privileged/nope'.*privileged/angle"):
        cue_probe(path, "privileged/nope", ["pixels/third"])
    with pytest.raises(VitacError, match="not a scalar"):
        cue_probe(path, "proprio", ["pixels/third"])
    assert np.isfinite(seen["early_circular_correlation"])
    first = cue_probe(path, "privileged/angle", ["pixels/third"], angle=True, epochs=1, first_steps=3)
    assert (first["train_frames"], first["val_frames"]) == (19 * 3, 5 * 3)
    # a vector quantity is probed one element at a time: the square's column (drawn), the noise (not)
    x = cue_probe(path, "privileged/centre", ["pixels/third"], epochs=6, index=0)
    assert x["index"] == 0 and x["pearson_r"] > 0.8 and x["mae"] < 0.5 * x["baseline_mae"], x
    res = cue_probe(path, "privileged/centre", ["pixels/third"], epochs=6, index=0, encoder="resnet18")
    assert res["encoder"] == "resnet18" and res["mae"] < 0.5 * res["baseline_mae"], res  # the policies' encoder
    with pytest.raises(VitacError, match="unknown --encoder 'vit'"):
        cue_probe(path, "privileged/centre", ["pixels/third"], index=0, encoder="vit")
    n = cue_probe(path, "privileged/centre", ["pixels/third"], epochs=6, index=1)
    assert n["mae"] > 0.9 * n["baseline_mae"], n
    with pytest.raises(VitacError, match="not a scalar.*--index"):
        cue_probe(path, "privileged/centre", ["pixels/third"])
    with pytest.raises(VitacError, match="--index 2 does not name an element"):
        cue_probe(path, "privileged/centre", ["pixels/third"], index=2)
    # a probe that scores like the mean says so only if it fitted its training frames: blank frames
    # cannot be fitted (train_loss stays at the mean's 1.0), and main warns that this says nothing
    assert seen["fitted"] and seen["train_loss"] < 0.5, seen
    blank = load_dataset(path)[0].to_tensordict()
    blank["pixels", "third"].zero_()
    blank.memmap_(tmp_path / "blank" / "data")
    write_json_atomic(tmp_path / "blank" / "meta.json", read_json(src / "meta.json"))
    flat = cue_probe(tmp_path / "blank", "privileged/angle", ["pixels/third"], angle=True, epochs=3)
    assert not flat["fitted"] and flat["train_loss"] > 0.95, flat
    assert main([str(tmp_path / "blank"), "--target", "privileged/angle", "--angle", "--views", "pixels/third",
                 "--epochs", "1"]) == 0
    assert "did not fit its training frames" in capsys.readouterr().err
