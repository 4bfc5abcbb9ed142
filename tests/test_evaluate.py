"""Evaluation: fixed seeds, per-stage Wilson CIs, videos, every lighting/variation mode, resume, bad input."""
import json

import pytest

from vitacbullet.errors import VitacError
from vitacbullet.evaluation.rollout import evaluate, results_markdown
from vitacbullet.evaluation.stats import wilson_interval
from vitacbullet.io import read_json


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(7, 15)
    assert abs(lo - 0.2481) < 1e-3 and abs(hi - 0.6988) < 1e-3
    assert wilson_interval(0, 15)[0] == 0.0 and wilson_interval(15, 15)[1] == 1.0


def test_eval_writes_results_video_and_is_deterministic(tiny_checkpoint, tmp_path):
    a = evaluate(tiny_checkpoint, 3, tmp_path / "a", video=1, workers=2, max_steps=8, progress=False)
    b = evaluate(tiny_checkpoint, 3, tmp_path / "b", workers=1, max_steps=8, progress=False)
    assert a["episodes"] == 3 and set(a["stages"]) == {"grasp_eraser", "first_erase", "second_erase", "whole_task"}
    for s in a["stages"].values():
        assert 0.0 <= s["ci95"][0] <= s["success"] <= s["ci95"][1] <= 1.0
    # the limit ends every episode that no task failure ended first (this untrained policy can fling the
    # eraser onto the board: "excessive force")
    assert all(e["steps"] == 8 if e["failure"] == "timeout" else e["steps"] < 8 for e in a["per_episode"])
    assert sum(e["failure"] == "timeout" for e in a["per_episode"]) >= 2
    assert all({"erased_fraction", "max_board_force"} <= set(e["final"]) for e in a["per_episode"])
    # same seeds -> same outcomes, whatever the worker count
    assert [e["final_tcp"] for e in a["per_episode"]] == [e["final_tcp"] for e in b["per_episode"]]
    assert a["seeds"] == b["seeds"] and len(set(a["seeds"])) == 3
    assert (tmp_path / "a" / "videos" / "episode_000.mp4").stat().st_size > 1000
    md = (tmp_path / "a" / "results.md").read_text()
    assert "whole_task" in md and "| erased_fraction |" in md
    json.loads((tmp_path / "a" / "results.json").read_text())


def test_results_title_names_ablation_options():
    base = {"policy": "vitacmotor", "task": "whiteboard_erasing", "lighting": "none", "variation": "none",
            "episodes": 1, "seed": 0, "failures": {}, "per_episode": [],
            "stages": {"grasp_eraser": {"success": 1.0, "successes": 1, "ci95": [0.2, 1.0]}}}
    assert results_markdown(base).startswith("# vitacmotor on whiteboard_erasing\n")
    variant = dict(base, options={"tactile_repr": "tmc", "fusion": "concat"})
    assert results_markdown(variant).startswith("# vitacmotor (fusion=concat, tactile_repr=tmc) on whiteboard_erasing\n")


@pytest.mark.parametrize("lighting,variation", [("uniform", "none"), ("nonuniform", "none"),
                                                ("temporal", "none"), ("none", "object")])
def test_every_condition_runs(tiny_checkpoint, tmp_path, lighting, variation):
    r = evaluate(tiny_checkpoint, 1, tmp_path, lighting=lighting, variation=variation, max_steps=3, progress=False)
    assert r["lighting"] == lighting and r["variation"] == variation and r["episodes"] == 1


def test_resume_keeps_finished_episodes(tiny_checkpoint, tmp_path):
    evaluate(tiny_checkpoint, 2, tmp_path, max_steps=4, progress=False)
    first = (tmp_path / "episodes" / "0000.json").stat().st_mtime_ns
    with pytest.raises(VitacError, match="--resume"):
        evaluate(tiny_checkpoint, 3, tmp_path, max_steps=4, progress=False)
    r = evaluate(tiny_checkpoint, 3, tmp_path, max_steps=4, resume=True, progress=False)
    assert r["episodes"] == 3
    assert (tmp_path / "episodes" / "0000.json").stat().st_mtime_ns == first


def test_checkpoint_from_another_task_is_refused(tiny_checkpoint, tmp_path):
    with pytest.raises(VitacError, match="trained on 'whiteboard_erasing'"):
        evaluate(tiny_checkpoint, 1, tmp_path, task="tube_collection", progress=False)


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(VitacError):
        evaluate(tmp_path / "nope", 1, tmp_path / "out", progress=False)


def test_executor_override_is_recorded_and_checked(tiny_checkpoint, tmp_path):
    r = evaluate(tiny_checkpoint, 1, tmp_path / "q", max_steps=3, progress=False, executor="queue", n_action_steps=2)
    assert r["executor"] == "queue" and r["n_action_steps"] == 2
    with pytest.raises(VitacError, match="unknown executor"):
        evaluate(tiny_checkpoint, 1, tmp_path / "bad", max_steps=3, progress=False, executor="greedy")
    r = evaluate(tiny_checkpoint, 1, tmp_path / "e", max_steps=3, progress=False, executor="ensemble", ensemble_coeff=-0.5)
    assert r["executor"] == "ensemble" and r["ensemble_coeff"] == -0.5
    assert read_json(tmp_path / "e" / "settings.json")["ensemble_coeff"] == -0.5
    with pytest.raises(VitacError, match="ensemble_coeff must be a finite number"):
        evaluate(tiny_checkpoint, 1, tmp_path / "nan", max_steps=3, progress=False, ensemble_coeff=float("nan"))
    with pytest.raises(VitacError, match="ensemble_coeff weights the temporal ensemble"):  # a queue has no weights
        evaluate(tiny_checkpoint, 1, tmp_path / "qc", max_steps=3, progress=False, executor="queue", ensemble_coeff=-0.3)


def test_dp_outcomes_do_not_depend_on_the_worker_count(tiny_demos, tmp_path):
    """Each episode samples its diffusion noise from its own seeded generator (not one shared by the batch)."""
    from vitacbullet.training.loop import train

    ckpt = tmp_path / "dp"
    train("dp", tiny_demos[0], ckpt, preset="tiny", steps=2, progress=False)
    a = evaluate(ckpt, 3, tmp_path / "a", workers=2, max_steps=10, progress=False)
    b = evaluate(ckpt, 3, tmp_path / "b", workers=1, max_steps=10, progress=False)
    assert [e["final_tcp"] for e in a["per_episode"]] == [e["final_tcp"] for e in b["per_episode"]]


def test_touch_sensitivity_sees_touch_only_where_a_policy_reads_it(tiny_demos, tiny_checkpoint, tmp_path):
    from vitacbullet.diagnostics.touch_sensitivity import touch_sensitivity
    from vitacbullet.training.loop import train

    run = tmp_path / "vm"
    train("vitacmotor", tiny_demos[0], run, preset="tiny", steps=2, progress=False)
    r = touch_sensitivity(run, tiny_demos[0], val_fraction=0.5)
    assert r["episodes"] == 1 and r["mean_abs_delta_joints"] > 0 and "tmc/left" in r["touch_keys"]
    # keys may be given as paths, so tasks without a grasp stage can name a contact flag instead
    assert touch_sensitivity(run, tiny_demos[0], "privileged/board_force", "stage/grasp_eraser", val_fraction=0.5) == r
    with pytest.raises(VitacError, match="no privileged/nope .--grasp-stage"):
        touch_sensitivity(run, tiny_demos[0], grasp_stage="privileged/nope", val_fraction=0.5)
    with pytest.raises(VitacError, match="reads no tactile input"):
        touch_sensitivity(tiny_checkpoint, tiny_demos[0])


def test_eval_env_layout_comes_from_the_checkpoint():
    """The env is made at the resolutions the policy was trained on, whichever tactile key it reads:
    a flows-only policy (the cumulative representation) too, and from the dataset's record when no
    tactile key fixes it."""
    from vitacbullet.evaluation.rollout import env_kwargs_for

    flows_only = {"obs_shapes": {"pixels/third": [24, 24, 3], "flow/left/cumulative": [18, 24, 2]}}
    assert env_kwargs_for(flows_only) == {"camera_hw": (24, 24), "tactile_hw": (18, 24)}
    assert env_kwargs_for({"obs_shapes": {"tmc/left": [18, 24]}})["tactile_hw"] == (18, 24)
    vision_only = {"obs_shapes": {"pixels/third": [24, 24, 3]},
                   "data": {"resolutions": {"camera": [24, 24], "tactile": [18, 24]}}}
    assert env_kwargs_for(vision_only) == {"camera_hw": (24, 24), "tactile_hw": (18, 24)}


@pytest.mark.parametrize("workers", [1, 2])
def test_eval_refuses_another_layout_cleanly(tiny_checkpoint, tmp_path, monkeypatch, workers):
    """An env at other resolutions than the training data is refused with the layout error itself
    (the batched env is closed quietly even though its workers never started)."""
    from vitacbullet.evaluation import rollout as evaluation

    real = evaluation.env_kwargs_for
    monkeypatch.setattr(evaluation, "env_kwargs_for", lambda cfg: dict(real(cfg), camera_hw=(30, 40)))
    with pytest.raises(VitacError, match="'pixels/third' has shape"):
        evaluation.evaluate(tiny_checkpoint, 2, tmp_path, workers=workers, max_steps=3, progress=False)


def test_paired_comparison_of_two_evaluations(tmp_path):
    """A constant per-episode shift gives exactly that difference and interval; episode order in the
    files does not matter; evaluations on other seeds are refused; the CLI prints the difference."""
    from vitacbullet.cli import main
    from vitacbullet.evaluation.results import compare_evals, compare_stages
    from vitacbullet.evaluation.stats import paired_bootstrap

    base = [0.1, 0.5, 0.0, 0.9, 0.3]

    def write(name, values, seeds):
        eps = [{"episode": k, "final": {"erased_fraction": v}, "stages": {"first_erase": v > 0.2, "whole_task": v > 0.6}}
               for k, v in enumerate(values)][::-1]
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps({"task": "whiteboard_erasing", "per_episode": eps,
                                                                     "seeds": seeds}))
        return tmp_path / name

    a = write("a", [v + 0.25 for v in base], [1, 2, 3, 4, 5])
    b = write("b", base, [1, 2, 3, 4, 5])
    r = compare_evals(a, b, "erased_fraction")
    assert r["diff"] == pytest.approx(0.25) and r["ci95"] == pytest.approx([0.25, 0.25]) and r["episodes"] == 5
    noisy = paired_bootstrap([1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    assert noisy["ci95"][0] < noisy["diff"] == 0.5 < noisy["ci95"][1]
    with pytest.raises(VitacError, match="different episode seeds"):
        compare_evals(a, write("c", base, [9, 9, 9, 9, 9]), "erased_fraction")
    with pytest.raises(VitacError, match="final\\['force'\\]"):
        compare_evals(a, b, "force")
    (tmp_path / "bench.json").write_text(json.dumps({"table1": []}))
    with pytest.raises(VitacError, match="is not an evaluation results.json"):
        compare_evals(a, tmp_path / "bench.json", "erased_fraction")
    assert main(["compare", str(a), str(b)]) == 0
    # whole task: a completes episodes 1 (0.75) and 3 (1.15), b only 3 (0.9): one discordant pair
    st = compare_stages(a, b)
    assert (st["a_only"], st["b_only"], st["episodes"]) == (1, 0, 5) and st["sign_test_p"] == 1.0
    assert st["stages_reached"]["mean_a"] == pytest.approx(7 / 5) and st["stages_reached"]["mean_b"] == pytest.approx(4 / 5)


def test_sign_test_known_values():
    from vitacbullet.evaluation.stats import sign_test

    assert sign_test(12, 0) == pytest.approx(2 / 4096)  # every discordant pair one way
    assert sign_test(7, 2) == sign_test(2, 7) == pytest.approx(2 * (1 + 9 + 36) / 512)
    assert sign_test(3, 3) == 1.0 and sign_test(0, 0) == 1.0


def test_demos_and_checkpoints_of_an_older_task_revision_are_refused(tiny_demos, tiny_checkpoint, tmp_path, monkeypatch):
    """After a task's scene changes (its ``revision`` bumped), training on its old demos and evaluating
    a checkpoint trained on them are one-line errors that say what to redo."""
    from vitacbullet.tasks.whiteboard_erasing import WhiteboardErasing
    from vitacbullet.training.loop import train

    rev = WhiteboardErasing.revision
    assert tiny_demos[1]["task_revision"] == rev
    monkeypatch.setattr(WhiteboardErasing, "revision", rev + 1)
    with pytest.raises(VitacError, match=f"revision {rev} of task 'whiteboard_erasing'.*record the demos again"):
        train("act", tiny_demos[0], tmp_path / "run", preset="tiny", steps=1, progress=False)
    with pytest.raises(VitacError, match=f"revision {rev} of task 'whiteboard_erasing'.*train it again"):
        evaluate(tiny_checkpoint, 1, tmp_path / "eval", progress=False)
    assert not (tmp_path / "run").exists() and not (tmp_path / "eval" / "episodes").exists()


def test_action_fit_scores_a_perfect_and_a_motionless_policy(tmp_path, monkeypatch):
    """Stub policies pin down the bookkeeping: one that returns the expert's own future actions scores
    r = 1 and no error on every moving dimension; one that holds still misses by the expert's motion."""
    import torch

    import vitacbullet.diagnostics as diagnostics
    from vitacbullet.data.dataset import load_dataset
    from vitacbullet.data.synthetic import write_synthetic_dataset
    from vitacbullet.diagnostics.action_fit import action_fit
    from vitacbullet.schema import action_reference_index

    data = write_synthetic_dataset(tmp_path / "ds", episodes=10, steps=12, camera_hw=(8, 8), tactile_hw=(6, 8))
    td, _ = load_dataset(data)
    where = {(int(e), int(s)): i for i, (e, s) in enumerate(zip(td["episode"], td["step"]))}
    end = {e: i for (e, _), i in sorted(where.items(), key=lambda x: x[1])}  # each episode's last frame
    ref = action_reference_index(7)

    class Stub(torch.nn.Module):
        def __init__(self, perfect):
            super().__init__()
            self.perfect, self.config = perfect, {"obs_keys": ["proprio", "episode", "step"], "policy": "stub"}

        def predict_chunk(self, obs):
            rows = []
            for e, s, p in zip(obs["episode"].tolist(), obs["step"].tolist(), obs["proprio"]):
                if self.perfect:  # the expert's next 5 actions, held at the episode's end
                    rows.append(torch.stack([td["action"][where.get((e, s + k), end[e])] for k in range(5)]))
                else:
                    rows.append(p[ref].expand(5, 7))
            return torch.stack(rows)

    for perfect in (True, False):
        monkeypatch.setattr(diagnostics, "load_policy", lambda _run, p=perfect: Stub(p))
        for at_step in (None, 0):
            r = action_fit("stub", data, at_step=at_step, val_fraction=0.3)
            assert r["episodes"] == 3 and r["horizon"] == 5
            moving = [d for d in r["dims"] if d["expert_mean_abs"] > 1e-4]
            assert len(moving) >= 4
            for d in moving:
                if perfect:
                    assert d["mae"] < 1e-6 and (d["frames"] < 3 or d["pearson_r"] > 0.999 or d["pearson_r"] != d["pearson_r"])
                else:
                    assert abs(d["mae"] - d["expert_mean_abs"]) < 1e-5
    with pytest.raises(VitacError, match="--split"):
        action_fit("stub", data, split="test")


def test_a_shipped_checkpoint_evaluates_without_training(tmp_path):
    """The committed half-precision Table 1 checkpoint (results/checkpoints/, README) runs one episode here."""
    from pathlib import Path

    from vitacbullet.evaluation.rollout import evaluate

    shipped = Path(__file__).resolve().parent.parent / "results" / "checkpoints" / "whiteboard_erasing" / "vitacmotor"
    r = evaluate(shipped, 1, tmp_path / "e", max_steps=15, progress=False)
    assert r["policy"] == "vitacmotor" and r["task"] == "whiteboard_erasing"
    assert r["per_episode"][0]["steps"] == 15 and r["per_episode"][0]["failure"] == "timeout"
