"""The executor check: the expert through a real executor, on eval's episodes (short whiteboard episodes)."""
import math

import numpy as np
import pytest

from vitacbullet.benchmark.cells import DEMO_SETTINGS
from vitacbullet.cli import main
from vitacbullet.envs.torchrl_env import episode_seed
from vitacbullet.errors import VitacError
from vitacbullet.evaluation.executor_check import (CPU_ENV, executor_check, family_executor, markdown, parse_executor,
                                                   resolve_executors)
from vitacbullet.evaluation.rollout import EVAL_BASE
from vitacbullet.io import read_json, write_json_atomic

TINY = dict(camera_hw=(24, 24), tactile_hw=(18, 24), max_steps=40)
K, C = 4, 0.5  # a short ensemble with a strong weighting, so its mean is far from the newest action


@pytest.fixture(scope="module")
def check():
    log = {}

    def observe(entry, k, expert, executed):
        log.setdefault(entry, []).append((expert.copy(), np.asarray(executed).copy()))

    res = executor_check("whiteboard_erasing", 1, ["queue:1:1", f"ensemble:{K}:{C}", f"queue:{K}:{K}"], seed=3, env_kwargs=TINY,
                         progress=False, observe=observe)
    return res, log


def _run(res, name, model):
    return next(r for r in res["runs"] if (r["executor"], r["chunk_model"]) == (name, model))


def test_runs_on_the_evaluations_episodes(check):
    res, _ = check
    assert res["seeds"] == [episode_seed(EVAL_BASE + 3, 0)]
    assert res["direct"]["per_episode"][0]["seed"] == res["seeds"][0]
    assert {(r["executor"], r["chunk_model"]) for r in res["runs"]} == {
        (n, m) for n in ("queue:1:1", f"ensemble:{K}:{C}", f"queue:{K}:{K}") for m in ("hold", "extrapolate")}


def test_a_queue_of_one_action_per_chunk_is_the_direct_run(check):
    res, log = check
    direct, queued = log[("direct", None)], log[("queue:1:1", "hold")]
    assert len(direct) == len(queued) == TINY["max_steps"]
    for (a, x), (b, y) in zip(direct, queued):
        np.testing.assert_array_equal(a, b)  # the same states, so the same expert actions
        np.testing.assert_array_equal(x, y)  # and the same executed actions
    same = ("steps", "success", "failure", "stages")
    q = _run(res, "queue:1:1", "hold")
    assert [{k: e[k] for k in same} for e in q["per_episode"]] == \
        [{k: e[k] for k in same} for e in res["direct"]["per_episode"]]


def test_extrapolate_carries_the_last_velocity(check):
    """A queue of K runs one extrapolated chunk open-loop: entry j is a + j·(a − a_prev) of the step that
    predicted it (entry 0 the action itself; no velocity before the first step)."""
    _, log = check
    steps = log[(f"queue:{K}:{K}", "extrapolate")]
    for j in range(K):
        np.testing.assert_array_equal(steps[j][1], steps[0][0])  # the first chunk is held
    for t0 in (K, 2 * K):
        a, a_prev = steps[t0][0], steps[t0 - 1][0]
        assert np.abs(a - a_prev).max() > 0  # the expert moves here, so the test can tell
        for j in range(K):
            np.testing.assert_allclose(steps[t0 + j][1], a + j * (a - a_prev), atol=1e-6)


def test_an_ensemble_of_held_chunks_executes_the_weighted_mean_of_past_actions(check):
    _, log = check
    steps = log[(f"ensemble:{K}:{C}", "hold")]
    t = 10  # K chunks stored: the one from step t-j holds a_{t-j}; the oldest weighs 1, the newest exp(-C(K-1))
    w = [math.exp(-C * i) for i in range(K)]
    past = [steps[t - (K - 1) + i][0] for i in range(K)]  # oldest first
    want = sum(wi * p for wi, p in zip(w, past)) / sum(w)
    np.testing.assert_allclose(steps[t][1], want, atol=1e-6)
    assert np.abs(steps[t][1] - steps[t][0]).max() > 1e-3  # not the expert's own action: the executor ran
    early = [steps[i][0] for i in range(2)]  # at step 1 only two chunks exist
    np.testing.assert_allclose(steps[1][1], (early[0] + math.exp(-C) * early[1]) / (1 + math.exp(-C)), atol=1e-6)


def test_entries_report_success_ratio_and_table(check):
    res, _ = check
    for r in res["runs"]:
        assert r["episodes"] == 1 and set(r["stages"]) == {"grasp_eraser", "first_erase", "second_erase", "whole_task"}
        assert r["failures"] == {"timeout": 1}  # 40 steps do not finish the board
        assert r["ratio_to_direct"] is None and r["keeps_95"] is None  # the direct run failed too: nothing to keep
    table = markdown([res])
    assert "| whiteboard_erasing | `ensemble:4:0.5` |  | hold | 0/1 (0 %); timeout 1 | n/a | n/a |" in table


def test_the_default_env_is_the_cpu_presets_demo_env():
    assert CPU_ENV == DEMO_SETTINGS["cpu"]["env_kwargs"]


def test_family_defaults_come_from_the_config_classes():
    act, dp = family_executor("act"), family_executor("dp")
    assert (act.kind, act.chunk_size, act.param) == ("ensemble", 10, 0.01)
    assert (dp.kind, dp.chunk_size, dp.param) == ("queue", 16, 8)
    assert family_executor("policy_consensus").name == dp.name
    merged = resolve_executors(["act", "vitacmotor"], ["ensemble:10:0.01", "queue:25:4"])
    assert [(e.name, e.families) for e in merged] == [("ensemble:10:0.01", ("act", "vitacmotor")),
                                                      ("queue:25:4", ())]


def test_a_newest_weighted_ensemble_keeps_up_with_the_expert_where_acts_lags():
    """The failure the check was made for: ACT's own ensemble (c = 0.01, nearly a plain mean of 25 stale
    chunks, the ACT family's default before recipe revision 4) lags the expert. On revision 1 of the whiteboard it pressed
    through the board at the first press; on revision 2's gentler press it does not any more, but on the
    tube it has not grasped by step 150, where the expert acting directly, a newest-weighted ensemble
    (c = -1) and a queue of one action per chunk have (results/executor_check/)."""
    env = dict(TINY, max_steps=150)
    specs = resolve_executors([], ["ensemble:25:0.01", "ensemble:25:-1", "queue:16:1"])
    res = executor_check("tube_collection", 1, specs, chunk_models=("hold",), env_kwargs=env, progress=False)
    grasped = {r["executor"]: r["per_episode"][0]["stages"]["grasp_tube"] for r in res["runs"]}
    assert grasped == {"ensemble:25:0.01": False, "ensemble:25:-1": True, "queue:16:1": True}
    assert res["direct"]["per_episode"][0]["stages"]["grasp_tube"]
    assert {r["per_episode"][0]["failure"] for r in res["runs"]} == {"timeout"}  # cut at max_steps, nothing broken


@pytest.mark.parametrize("spec", ["ensemble", "stack:25:1", "ensemble:0:0.1", "ensemble:25:inf", "queue:4:5",
                                  "queue:4:2.5", "ensemble:x:1", "queue:4:1:1",
                                  "ensemble:10:0.01:-1", "ensemble:10:0.01:nan", "ensemble:10:0.01:1:2"])
def test_bad_specs_are_refused(spec):
    with pytest.raises(VitacError, match="bad executor spec .*KIND:CHUNK"):
        parse_executor(spec)


def test_resume_keeps_finished_entries(tmp_path, capsys):
    out = tmp_path / "check.json"
    argv = ["executor-check", "--task", "whiteboard_erasing", "--episodes", "1", "--executor", "queue:2:1",
            "--chunk-model", "hold", "--max-steps", "3", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    first = read_json(out)
    assert [r["executor"] for r in first["tasks"]["whiteboard_erasing"]["runs"]] == ["queue:2:1"]
    assert "| whiteboard_erasing | `queue:2:1` |" in capsys.readouterr().out
    assert main(argv) == 2  # an existing --out without --resume
    assert "pass --resume" in capsys.readouterr().err
    marked = dict(first)
    marked["tasks"]["whiteboard_erasing"]["runs"][0]["seconds"] = -1.0  # a kept entry is not run again
    write_json_atomic(out, marked)
    assert main(argv[:6] + ["queue:2:1", "queue:2:2"] + argv[7:] + ["--resume"]) == 0
    runs = read_json(out)["tasks"]["whiteboard_erasing"]["runs"]
    assert [(r["executor"], r["seconds"] == -1.0) for r in runs] == [("queue:2:1", True), ("queue:2:2", False)]


GOOD = ["executor-check", "--task", "whiteboard_erasing", "--episodes", "1"]


@pytest.mark.parametrize("argv, says", [
    (GOOD + ["--executor", "ensemble:twenty"], "bad executor spec 'ensemble:twenty'"),
    (GOOD + ["--executor", "queue:8:9"], "1..8"),
    (GOOD + ["--family", "gpt"], "unknown policy 'gpt'"),
    (["executor-check", "--task", "juggling", "--episodes", "1"], "unknown task 'juggling'"),
    (GOOD + ["--chunk-model", "spline"], "invalid choice: 'spline'"),
], ids=["spec", "queue-too-long", "family", "task", "chunk-model"])
def test_bad_input_is_one_line(argv, says, capsys):
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vitacbullet executor-check: error: ") and says in lines[0], lines


def test_a_bilateral_ensemble_averages_agreeing_chunks_and_drops_stale_ones():
    """``ensemble:K:C:S``: stored predictions within about S of the newest chunk's are averaged as ACT's
    ensemble averages them; one that differs by many S (a held, stale chunk at a step change) drops out."""
    import torch

    from vitacbullet.algorithms.common.executor import TemporalEnsemble
    spec = parse_executor("ensemble:4:0.01:0.01")
    assert (spec.name, spec.scale) == ("ensemble:4:0.01:0.01", 0.01)
    plain, bil = TemporalEnsemble(4, 0.01), spec.make()
    noisy = [0.200, 0.204, 0.197, 0.201]  # a policy's noise around 0.2, well within S
    for x in noisy:
        a, b = (e(1, lambda rows, x=x: torch.full((1, 4, 1), x)) for e in (plain, bil))
    assert abs(float(b) - float(a)) < 2e-4 and abs(float(b) - 0.2005) < 1e-3  # about the plain mean
    jumped = float(bil(1, lambda rows: torch.full((1, 4, 1), 0.5)))  # the newest chunk jumps by 30 S
    assert abs(jumped - 0.5) < 1e-6
    assert abs(float(plain(1, lambda rows: torch.full((1, 4, 1), 0.5))) - 0.5) > 0.2  # ACT's lags
    # each dimension on its own: a jump in one does not drop the other's agreeing history
    e = TemporalEnsemble(3, 0.01, scale=0.01)
    for x in (0.0, 0.004, 0.5):
        out = e(1, lambda rows, x=x: torch.tensor([[[x, 0.3 + x / 100]] * 3]))
    assert abs(float(out[0, 0]) - 0.5) < 1e-6  # dim 0 jumped by 50 S: the newest alone
    assert 0.301 < float(out[0, 1]) < 0.303  # dim 1 moved by S/2: still averaged (newest alone: 0.305)
