"""Closed-loop evaluation during training: entries at every K steps, the PNG, RUN/best, seeds apart from
eval's and the demos', the training untouched by the rollouts, and --resume keeping earlier entries."""
import functools
import random

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from vitacbullet.cli import main
from vitacbullet.commands import train as train_cmd
from vitacbullet.envs.torchrl_env import episode_seed
from vitacbullet.errors import VitacError
from vitacbullet.evaluation.during_training import TrainEval, rank, untouched
from vitacbullet.evaluation.rollout import EVAL_BASE, TRAIN_EVAL_BASE
from vitacbullet.io import read_json
from vitacbullet.training import checkpoint as ckpt
from vitacbullet.training.loop import train

STEPS, EVERY, MAX_STEPS = 4, 2, 5


def _evaluator():
    return TrainEval(EVERY, 1, max_steps=MAX_STEPS)


def _weights(run):
    return load_file(str(ckpt.resolve_checkpoint(run) / "model.safetensors"))


@pytest.fixture(scope="module")
def runs(tiny_demos, tmp_path_factory):
    """The same ACT run trained with and without evaluation during training."""
    root = tmp_path_factory.mktemp("train_eval")
    data = tiny_demos[0]
    with_eval = train("act", data, root / "eval", preset="tiny", steps=STEPS, progress=False, evaluator=_evaluator())
    plain = train("act", data, root / "plain", preset="tiny", steps=STEPS, progress=False)
    return root, with_eval, plain


def test_entries_png_and_best_checkpoint(runs):
    root, summary, _ = runs
    rec = read_json(root / "eval" / "train_eval.json")
    entries = rec["evaluations"]
    assert [e["step"] for e in entries] == [2, 4]
    assert rec["settings"]["task"] == "whiteboard_erasing" and rec["settings"]["seed_base"] == TRAIN_EVAL_BASE
    for e in entries:
        assert e["episodes"] == 1 and set(e["stages"]) == {"grasp_eraser", "first_erase", "second_erase", "whole_task"}
        assert e["success"] == e["stages"]["whole_task"]["success"]
        for s in e["stages"].values():
            assert 0.0 <= s["ci95"][0] <= s["success"] <= s["ci95"][1] <= 1.0
        assert "erased_fraction" in e["final"] and e["failures"] == {"timeout": 1}  # 5-step episodes
        assert e["seconds"] > 0
    # every entry ties (nothing succeeds in 5 steps): the later step wins
    assert rec["best_step"] == 4 == summary["best_step"]
    png = (root / "eval" / "train_eval.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    assert summary["train_eval_plot"] == str(root / "eval" / "train_eval.png")
    best = ckpt.load_policy(root / "eval" / "best")
    assert best.config["checkpoint"]["step"] == rec["best_step"]
    assert ckpt.load_policy(root / "eval").config["checkpoint"]["step"] == STEPS  # RUN still loads the latest
    latest = _weights(root / "eval")
    assert all(torch.equal(v, latest[k]) for k, v in load_file(str(ckpt.resolve_checkpoint(root / "eval" / "best")
                                                                   / "model.safetensors")).items())


def test_evaluation_leaves_the_training_untouched(runs):
    root, _, _ = runs
    a, b = _weights(root / "eval"), _weights(root / "plain")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_untouched_restores_rng_threads_and_mode():
    net = torch.nn.Dropout(0.5).train()
    torch.manual_seed(5)
    np.random.seed(5)
    random.seed(5)
    want = (torch.rand(3), np.random.rand(), random.random())
    torch.manual_seed(5)
    np.random.seed(5)
    random.seed(5)
    threads = torch.get_num_threads()
    with untouched(net):
        net.eval()
        torch.rand(10), np.random.rand(4), random.random()
        torch.set_num_threads(threads + 1)
    assert net.training and torch.get_num_threads() == threads
    got = (torch.rand(3), np.random.rand(), random.random())
    assert torch.equal(got[0], want[0]) and got[1:] == want[1:]


def test_best_ranks_success_then_stages_then_later_step():
    e = lambda step, s, m: {"step": step, "success": s, "mean_stage": m}  # noqa: E731
    assert max([e(2, 0.5, 0.9), e(4, 0.6, 0.1), e(6, 0.5, 0.95)], key=rank)["step"] == 4
    assert max([e(2, 0.5, 0.9), e(6, 0.5, 0.95), e(8, 0.5, 0.2)], key=rank)["step"] == 6
    assert max([e(2, 0.5, 0.9), e(4, 0.5, 0.9)], key=rank)["step"] == 4


def test_seeds_are_apart_from_eval_and_demo_seeds():
    n = 3000
    train_eval = {episode_seed(TRAIN_EVAL_BASE + s, k) for s in range(2) for k in range(n)}
    evaluation = {episode_seed(EVAL_BASE + s, k) for s in range(2) for k in range(n)}
    demos = {episode_seed(s, k) for s in range(4) for k in range(n)}  # demo seeds are small run seeds
    assert len(train_eval) == 2 * n
    assert not train_eval & evaluation and not train_eval & demos


def test_resume_keeps_earlier_entries_and_continues(tiny_demos, runs, tmp_path):
    root, _, _ = runs
    run = tmp_path / "run"
    train("act", tiny_demos[0], run, preset="tiny", steps=STEPS, progress=False, stop_after=3, evaluator=_evaluator())
    first = read_json(run / "train_eval.json")["evaluations"]
    assert [e["step"] for e in first] == [2]
    with pytest.raises(VitacError, match="--eval-episodes"):
        train("act", tiny_demos[0], run, preset="tiny", steps=STEPS, progress=False, resume=True,
              evaluator=TrainEval(EVERY, 2, max_steps=MAX_STEPS))
    train("act", tiny_demos[0], run, preset="tiny", steps=STEPS, progress=False, resume=True, evaluator=_evaluator())
    entries = read_json(run / "train_eval.json")["evaluations"]
    assert [e["step"] for e in entries] == [2, 4] and entries[0] == first[0]  # kept as written, not redone
    a, b = _weights(run), _weights(root / "eval")
    assert all(torch.equal(a[k], b[k]) for k in a)  # killed, resumed and evaluated: still bit-exact
    # a finished run resumed again adds nothing
    train("act", tiny_demos[0], run, preset="tiny", steps=STEPS, progress=False, resume=True, evaluator=_evaluator())
    assert read_json(run / "train_eval.json")["evaluations"] == entries


@pytest.mark.parametrize("task,says", [(None, "records no task"), ("juggling", "unknown task 'juggling'")])
def test_a_dataset_without_a_registered_task_is_refused(tmp_path, task, says):
    with pytest.raises(VitacError, match=says):
        _evaluator().start(tmp_path, {"task": task}, resume=False)


@pytest.mark.parametrize("kw", [dict(every=0, episodes=1), dict(every=2, episodes=0), dict(every=2, episodes=1, seed=-1),
                                dict(every=2, episodes=1, max_steps=0), dict(every=1.5, episodes=1)])
def test_bad_settings_are_refused(kw):
    with pytest.raises(VitacError, match="must be a whole number"):
        TrainEval(**kw)


def test_cli_names_the_png_and_the_best_step(tiny_demos, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(train_cmd, "TrainEval", functools.partial(TrainEval, max_steps=MAX_STEPS))
    out = tmp_path / "run"
    rc = main(["train", "--policy", "act", "--data", str(tiny_demos[0]), "--out", str(out), "--preset", "tiny",
               "--steps", "2", "--eval-every", "1", "--eval-episodes", "1", "--no-progress"])
    assert rc == 0
    said = capsys.readouterr().out
    assert str(out / "train_eval.png") in said and "best step 2" in said and str(out / "best") in said
