"""Checkpoint round trip, bit-exact --resume, clear errors for corrupt or mismatched checkpoints, the CLI."""
import json
import os

import pytest
import torch

from vitacbullet.training.checkpoint import (load_policy, load_train_state, load_weights, read_config,
                                          resolve_checkpoint, save_checkpoint)
from vitacbullet.algorithms.act.modeling_act import ACTPolicy
from vitacbullet.training.loop import train
from vitacbullet.data.dataset import dataset_info, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.errors import VitacError


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("d") / "ds", episodes=3, steps=8)


@pytest.fixture()
def saved(data, tmp_path):
    td, meta = load_dataset(data)
    torch.manual_seed(0)
    p = ACTPolicy.from_dataset("vitacmotor", "tiny", dataset_info(td, meta), {})
    p.fit_stats(td)
    with torch.no_grad():  # move weights off their init so a reload of fresh weights would differ
        for prm in p.parameters():
            prm.add_(0.01 * torch.randn_like(prm))
    save_checkpoint(tmp_path / "run", p, step=7)
    return p, td, tmp_path / "run"


def test_round_trip_gives_identical_actions(saved):
    p, td, run = saved
    q = load_policy(run)
    obs = td[:3].clone()
    assert torch.equal(p.predict_chunk(obs), q.predict_chunk(obs))
    for pol in (p, q):
        pol.set_executor("ensemble")
    a = [p.act(obs.clone())["action"] for _ in range(3)]
    b = [q.act(obs.clone())["action"] for _ in range(3)]
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    cfg = json.loads((resolve_checkpoint(run) / "config.json").read_text())
    assert cfg["policy"] == "vitacmotor" and cfg["model"]["decoder_semantics"] == "all_layers"
    assert cfg["obs_shapes"]["tactile/left"] == [24, 32, 3] and "versions" in cfg["checkpoint"]
    assert len(cfg["normalization"]["action"]["mean"]) == 7


def test_resume_is_bit_exact(data, tmp_path):
    torch.set_num_threads(1)
    opts = {"dropout": 0.1}  # dropout + CVAE noise + sampler: every RNG stream must be restored
    train("vitacmotor", data, tmp_path / "straight", preset="tiny", steps=12, options=opts, progress=False)
    train("vitacmotor", data, tmp_path / "split", preset="tiny", steps=12, options=opts, progress=False, stop_after=6)
    assert resolve_checkpoint(tmp_path / "split").name == "step_00000006"
    first = json.loads((tmp_path / "split" / "train_summary.json").read_text())
    s2 = train("vitacmotor", data, tmp_path / "split", preset="tiny", steps=12, options=opts, progress=False, resume=True)
    assert s2["steps_done"] == 12 and s2["seconds_total"] > first["seconds"]  # wall time adds up over the kill
    # a kill before any summary was written: the time up to the last checkpoint still counts
    train("vitacmotor", data, tmp_path / "killed", preset="tiny", steps=12, options=opts, progress=False, stop_after=6)
    (tmp_path / "killed" / "train_summary.json").unlink()
    at_ckpt = load_train_state(resolve_checkpoint(tmp_path / "killed"))["seconds_elapsed"]
    s3 = train("vitacmotor", data, tmp_path / "killed", preset="tiny", steps=12, options=opts, progress=False,
               resume=True)
    # exact, not a wall-time bound (those fail on a loaded machine): the total is this run plus the checkpoint's
    assert at_ckpt > 0 and s3["seconds_total"] == pytest.approx(s3["seconds"] + at_ckpt, rel=1e-6)
    # resuming a finished run trains nothing and keeps its record
    assert train("vitacmotor", data, tmp_path / "split", preset="tiny", steps=12, options=opts, progress=False,
                 resume=True)["seconds_total"] == s2["seconds_total"]
    a, b = load_weights(resolve_checkpoint(tmp_path / "straight")), load_weights(resolve_checkpoint(tmp_path / "split"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    c = load_weights(tmp_path / "split" / "checkpoints" / "step_00000006")
    assert not all(torch.equal(a[k], c[k]) for k in a)  # the second half did train
    with pytest.raises(VitacError, match="already holds a checkpoint.*--resume"):
        train("vitacmotor", data, tmp_path / "split", preset="tiny", steps=12, options=opts, progress=False)
    with pytest.raises(VitacError, match="trained with policy='vitacmotor'"):
        train("act", data, tmp_path / "split", preset="tiny", steps=12, options=opts, progress=False, resume=True)
    with pytest.raises(VitacError, match="no checkpoint to resume"):
        train("act", data, tmp_path / "fresh", preset="tiny", steps=2, progress=False, resume=True)


def test_weights_get_the_umask_mode_like_every_other_file(saved):
    """safetensors writes its file 0600: a colleague could read a checkpoint's config but not its weights."""
    ckpt = resolve_checkpoint(saved[2])
    mode = lambda f: (ckpt / f).stat().st_mode & 0o777
    mask = os.umask(0)
    os.umask(mask)
    assert mode("model.safetensors") == mode("config.json") == 0o666 & ~mask


def test_truncated_weights_are_a_clear_error(saved):
    _, _, run = saved
    f = resolve_checkpoint(run) / "model.safetensors"
    os.truncate(f, os.path.getsize(f) // 2)
    with pytest.raises(VitacError, match=r"model\.safetensors.*corrupt"):
        load_policy(run)
    f.unlink()
    with pytest.raises(VitacError, match=r"model\.safetensors.*missing"):
        load_policy(run)


def test_bad_config_json_is_a_clear_error(saved):
    _, _, run = saved
    f = resolve_checkpoint(run) / "config.json"
    f.write_text('{"policy": "vitacmotor", "hidden": ')
    with pytest.raises(VitacError, match=r"config\.json.*corrupt"):
        load_policy(run)
    f.write_text('{"hidden": 3}')
    with pytest.raises(VitacError, match="no 'policy' entry"):
        load_policy(run)


def test_weights_from_another_config_are_a_clear_error(saved):
    _, _, run = saved
    f = resolve_checkpoint(run) / "config.json"
    cfg = json.loads(f.read_text())
    cfg["model"]["enc_layers"] = 3
    f.write_text(json.dumps(cfg))
    with pytest.raises(VitacError, match="do not match config.json"):
        load_policy(run)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_missing_checkpoint_and_corrupt_train_state(saved, tmp_path):
    from vitacbullet.training.checkpoint import load_train_state

    with pytest.raises(VitacError, match="holds no checkpoint"):
        load_policy(tmp_path)
    with pytest.raises(VitacError, match="train_state.pt is missing"):
        load_train_state(resolve_checkpoint(saved[2]))
    (resolve_checkpoint(saved[2]) / "train_state.pt").write_bytes(b"\x80\x04garbage")
    with pytest.raises(VitacError, match="train_state.pt is corrupt"):
        load_train_state(resolve_checkpoint(saved[2]))


def test_obs_key_check_against_env(saved):
    _, td, run = saved
    q = load_policy(run)
    env = {k: tuple(td.get(k).shape[1:]) for k in td.keys(include_nested=True, leaves_only=True)}
    q.check_obs_keys(env)  # the dataset's own keys pass
    q.check_obs_keys(td[0])  # so does a TensorDict of one step
    no_tmc = {k: v for k, v in env.items() if k != ("tmc", "right")}
    with pytest.raises(VitacError, match="no observation 'tmc/right'"):
        q.check_obs_keys(no_tmc)
    other = dict(env)
    other[("pixels", "third")] = (64, 64, 3)
    with pytest.raises(VitacError, match=r"'pixels/third' has shape \(64, 64, 3\) in the env but \(32, 32, 3\)"):
        q.check_obs_keys(other)


def test_cli_train_and_one_line_error(data, tmp_path, capsys):
    from vitacbullet.cli import main

    args = ["train", "--policy", "act", "--data", str(data), "--out", str(tmp_path / "r"), "--preset", "tiny"]
    assert main(args + ["--steps", "3", "--set", "chunk_size=4", "--no-progress"]) == 0
    assert "trained act for 3/3 steps" in capsys.readouterr().out
    assert json.loads((resolve_checkpoint(tmp_path / "r") / "config.json").read_text())["chunk_size"] == 4
    assert (tmp_path / "r" / "logs" / "scalars" / "train" / "loss.csv").exists()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "already holds a checkpoint" in err and len(err.strip().splitlines()) == 1


def test_grad_clip_zero_means_no_clipping(data, tmp_path):
    from safetensors.torch import load_file

    from vitacbullet.training.checkpoint import resolve_checkpoint

    train("act", data, tmp_path / "a", preset="tiny", steps=1, options={"grad_clip": 0}, progress=False)
    train("act", data, tmp_path / "b", preset="tiny", steps=1, options={"grad_clip": 1e9}, progress=False)
    wa = load_file(str(resolve_checkpoint(tmp_path / "a") / "model.safetensors"))
    wb = load_file(str(resolve_checkpoint(tmp_path / "b") / "model.safetensors"))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)  # 0 = off, not "multiply every gradient by 0"


def test_a_time_budget_sets_the_total_and_trains_as_that_many_steps(tiny_demos, tmp_path):
    """``budget_s`` times steps inside the warm-up and sets the total from them; the weights then equal a
    plain run of that total (the warm-up's schedule does not depend on it), and a resumed run keeps it."""
    data = tiny_demos[0]
    torch.set_num_threads(1)
    s = train("act", data, tmp_path / "budget", preset="tiny", budget_s=0.8, progress=False, stop_after=14)
    b = s["budget"]
    total = s["total_steps"]
    assert b["seconds"] == 0.8 and b["probe_steps"] == [5, 10] and b["step_seconds"] > 0
    assert total == max(10, round(0.8 / b["step_seconds"] / 10) * 10) and total != 200  # not the preset's
    cfg = read_config(resolve_checkpoint(tmp_path / "budget"))
    assert cfg["train"]["steps"] == total and cfg["train"]["budget"] == b
    done = train("act", data, tmp_path / "budget", preset="tiny", progress=False, resume=True)
    assert done["steps_done"] == total == done["total_steps"]
    train("act", data, tmp_path / "plain", preset="tiny", steps=total, progress=False)
    a, c = load_weights(resolve_checkpoint(tmp_path / "budget")), load_weights(resolve_checkpoint(tmp_path / "plain"))
    assert all(torch.equal(a[k], c[k]) for k in a)
    with pytest.raises(VitacError, match="budget needs no --steps"):
        train("act", data, tmp_path / "both", preset="tiny", steps=5, budget_s=1.0, progress=False)


def test_the_budget_probe_counts_this_threads_work_not_waiting_for_a_core(tiny_demos, tmp_path, monkeypatch):
    """With one torch thread the probe times the step's CPU time: a step that also waits 0.1 s (as for a
    core another job holds) is timed at its work alone, so the cell trains as many steps as on an idle
    machine. A wall clock would time each step above 0.1 s."""
    import time

    plain = ACTPolicy.on_step_end

    def waiting(self, step=None):
        time.sleep(0.1)
        return plain(self, step)

    monkeypatch.setattr(ACTPolicy, "on_step_end", waiting)
    torch.set_num_threads(1)
    s = train("act", tiny_demos[0], tmp_path / "r", preset="tiny", budget_s=0.8, progress=False, stop_after=11)
    assert s["budget"]["probe_clock"] == "thread"
    assert 0 < s["budget"]["step_seconds"] < 0.1


def test_a_half_precision_export_evaluates_close_to_the_original(saved, tmp_path):
    """Large tensors in float16, the normalization statistics exact, float32 after loading, close actions,
    a smaller file, no training state (it does not resume), and the CLI's one line."""
    from safetensors.torch import load_file

    from vitacbullet.cli import main
    from vitacbullet.training.checkpoint import HALF_MIN_ELEMENTS

    p, td, run = saved
    assert main(["export", str(run), "--format", "half", "--out", str(tmp_path / "half")]) == 0
    stored = load_file(str(tmp_path / "half" / "model.safetensors"))
    big = [k for k, v in stored.items() if v.is_floating_point() and v.numel() >= HALF_MIN_ELEMENTS]
    assert big and all(stored[k].dtype == torch.float16 for k in big)
    assert stored["action_norm.shift"].dtype == torch.float32
    assert torch.equal(stored["action_norm.shift"], p.state_dict()["action_norm.shift"])
    q = load_policy(tmp_path / "half")
    assert all(prm.dtype == torch.float32 for prm in q.parameters())
    assert read_config(tmp_path / "half")["checkpoint"]["precision"] == "float16"
    obs = td[:3].clone()
    a, b = p.predict_chunk(obs), q.predict_chunk(obs)
    assert not torch.equal(a, b) and torch.allclose(a, b, atol=2e-2)  # rounded, but the same policy
    full = (resolve_checkpoint(run) / "model.safetensors").stat().st_size
    assert (tmp_path / "half" / "model.safetensors").stat().st_size < 0.7 * full
    assert not (tmp_path / "half" / "train_state.pt").exists()
