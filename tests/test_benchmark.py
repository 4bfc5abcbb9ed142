"""The benchmark orchestrator on the tiny preset: cells, tables, plots, resume."""
import json
import os

import pytest
import torch

import vitacbullet.benchmark.cells as bm
from vitacbullet.benchmark.cells import Benchmark
from vitacbullet.benchmark.tables import plan
from vitacbullet.errors import VitacError


def test_plan_covers_the_paper_tables():
    p = plan()
    assert {t for t, *_ in p["table1"]} == {"tube_collection", "lightbulb_insertion", "whiteboard_erasing",
                                            "pencil_sharpening"}
    assert len(p["table1"]) == 4 * 6 and len(p["table2"]) == 2 * 4 and len(p["table3"]) == 6
    assert len(p["table4"]) == 2 * 3 and len(p["robustness"]) == 2 * 2 * 5
    # the claim's rows: ViTacMotor, TactileACT, ACT* on whiteboard and tube, 50 episodes, two training seeds
    assert sorted({(c.task, c.method, c.seed, c.episodes) for c in p["table1_long"]}) == sorted(
        (t, m, s, 50) for t in ("whiteboard_erasing", "tube_collection") for m in ("act", "tactile_act", "vitacmotor")
        for s in (0, 1))
    with pytest.raises(VitacError, match="unknown method"):
        plan(methods=["gpt"])


def test_tiny_benchmark_runs_and_resumes(tmp_path, monkeypatch):
    kw = dict(preset="tiny", episodes=1, tasks=["whiteboard_erasing"], methods=["tactile_act"], demo_episodes=1,
              tables=["table1", "robustness"], steps=2, max_steps=3, progress=False)
    rep = Benchmark(tmp_path, **kw).run()
    assert [r["method"] for r in rep["table1"]] == ["tactile_act"]
    assert {(r["lighting"], r["variation"]) for r in rep["robustness"]} == {
        ("none", "none"), ("uniform", "none"), ("nonuniform", "none"), ("temporal", "none"), ("none", "object")}
    row = rep["table1"][0]
    assert set(row["stages"]) == {"grasp_eraser", "first_erase", "second_erase", "whole_task"}
    assert "ci95" in row["stages"]["whole_task"]
    for f in ("benchmark.json", "benchmark.md", "table1.png", "robustness.png"):
        assert (tmp_path / f).exists(), f
    assert "TactileACT" in (tmp_path / "benchmark.md").read_text()
    marker = tmp_path / "evals" / "whiteboard_erasing" / "tactile_act" / "none-none" / "cell.json"
    stamp = marker.stat().st_mtime_ns
    with pytest.raises(VitacError, match="--resume"):
        Benchmark(tmp_path, **kw)
    rep2 = Benchmark(tmp_path, resume=True, **kw).run()
    assert marker.stat().st_mtime_ns == stamp  # finished cells are not redone
    assert rep2["table1"] == rep["table1"]
    json.loads((tmp_path / "benchmark.json").read_text())
    md = (tmp_path / "benchmark.md").read_text()
    assert "| TactileACT | lighting temporal |" in md and "| TactileACT | nominal |" in md
    # the nominal robustness row is Table 1's cell, not a second evaluation
    nominal = next(r for r in rep["robustness"] if (r["lighting"], r["variation"]) == ("none", "none"))
    assert nominal["stages"] == row["stages"]
    # report only: tables from the finished cells; a cell never run is listed, not run
    rep3 = Benchmark(tmp_path, resume=True, **dict(kw, methods=["tactile_act", "vitacmotor"])).run(report_only=True)
    assert not (tmp_path / "runs" / "whiteboard_erasing" / "vitacmotor").exists()
    assert ["table1", "whiteboard_erasing", "vitacmotor", "none", "none"] in rep3["missing"]
    assert rep3["table1"] == rep["table1"] and "Cells not run" in (tmp_path / "benchmark.md").read_text()
    # the task's scene changes (a new revision): its finished cells are refused, not reported as results
    from vitacbullet.tasks.whiteboard_erasing import WhiteboardErasing

    assert json.loads(marker.read_text())["task_revision"] == WhiteboardErasing.revision
    monkeypatch.setattr(WhiteboardErasing, "revision", WhiteboardErasing.revision + 1)
    for report_only in (False, True):
        with pytest.raises(VitacError, match="benchmark cell .* was made with revision .*new --out"):
            Benchmark(tmp_path, resume=True, **kw).run(report_only=report_only)
    # a cell from before cell.json held the revision: read from what it made (its results.json)
    rec = json.loads(marker.read_text())
    rec.pop("task_revision")
    marker.write_text(json.dumps(rec))
    with pytest.raises(VitacError, match="was made with revision"):
        Benchmark(tmp_path, resume=True, **kw).run(report_only=True)
    monkeypatch.undo()
    assert Benchmark(tmp_path, resume=True, **kw).run(report_only=True)["table1"] == rep["table1"]
    # a cell of an older recipe (before cell.json held it: revision 1) is refused by a resumed run, and a
    # report names the recipe its cells were made with
    assert rec["recipe_revision"] == bm.RECIPE_REVISION == rep["table1"][0]["recipe_revision"]
    rec.pop("recipe_revision")
    marker.write_text(json.dumps(rec))
    with pytest.raises(VitacError, match="was made with recipe revision 1, .*new --out"):
        Benchmark(tmp_path, resume=True, **kw).run()
    old = Benchmark(tmp_path, resume=True, **kw).run(report_only=True)
    assert old["table1"][0]["recipe_revision"] == 1
    assert "Recipe revision of these cells: 1" in (tmp_path / "benchmark.md").read_text()


def test_long_rows_train_a_second_seed_reuse_table1s_episodes_and_pair_every_row(tmp_path, monkeypatch):
    """Table 1's long rows: a second training seed on the same demos, each training evaluated on more
    episodes whose first ones are Table 1's cell's own (copied, and equal to what a fresh run gives), and
    the paired comparisons of ViTacMotor against each row, seed by seed."""
    from vitacbullet.benchmark.tables import TABLES
    from vitacbullet.training.checkpoint import load_weights, resolve_checkpoint

    monkeypatch.setitem(TABLES["table1_long"], "episodes", 3)
    kw = dict(preset="tiny", episodes=2, tasks=["whiteboard_erasing"], methods=["act", "vitacmotor"], demo_episodes=1,
              tables=["table1", "table1_long"], steps=2, max_steps=3, progress=False)
    rep = Benchmark(tmp_path, **kw).run()
    runs = tmp_path / "runs" / "whiteboard_erasing"
    assert sorted(p.name for p in runs.iterdir()) == ["act", "act-seed1", "vitacmotor", "vitacmotor-seed1"]
    a, b = load_weights(resolve_checkpoint(runs / "act")), load_weights(resolve_checkpoint(runs / "act-seed1"))
    assert any(not torch.equal(a[k], b[k]) for k in a)  # another training, not a copy
    evals = tmp_path / "evals" / "whiteboard_erasing"
    short, long = evals / "act" / "none-none", evals / "act" / "none-none-3ep"
    for k in (0, 1):
        assert (long / "episodes" / f"{k:04d}.json").read_bytes() == (short / "episodes" / f"{k:04d}.json").read_bytes()
    fresh = bm.evaluate(runs / "act", 3, tmp_path / "fresh", max_steps=3, progress=False)
    assert json.loads((long / "results.json").read_text())["per_episode"] == fresh["per_episode"]
    # a copy of the small files has no episodes/ folders: the records come from the short cell's results.json
    import shutil

    shutil.rmtree(short / "episodes")
    bm.Benchmark._reuse_episodes(short, tmp_path / "copy", 3)
    assert sorted(p.name for p in (tmp_path / "copy" / "episodes").iterdir()) == ["0000.json", "0001.json"]
    assert (tmp_path / "copy" / "episodes" / "0001.json").read_bytes() == (long / "episodes" / "0001.json").read_bytes()
    assert {(r["method"], r["train_seed"], r["episodes"]) for r in rep["table1_long"]} == {
        (m, s, 3) for m in ("act", "vitacmotor") for s in (0, 1)}
    assert {(e["table"], e["a"], e["b"]) for e in rep["paired"]} == {
        ("table1", "ViTacMotor", "ACT*"), ("table1_long", "ViTacMotor, training seed 0", "ACT*, training seed 0"),
        ("table1_long", "ViTacMotor, training seed 1", "ACT*, training seed 1")}
    assert all("erased_fraction" in e and e["episodes"] in (2, 3) for e in rep["paired"])
    md = (tmp_path / "benchmark.md").read_text()
    assert "Paired comparisons" in md and "Whole task by training seed: ACT*" in md
    assert "whiteboard_erasing/act-seed1" in rep["trainings"]


def test_cumulative_cells_get_their_own_flow_demos(tmp_path):
    """A benchmark first run without Table 3's cumulative rows has flow-less demos; resuming with them
    must record a flows copy (the same episodes) instead of failing on the finished flow-less one."""
    import torch

    from vitacbullet.data.dataset import load_dataset

    kw = dict(preset="tiny", episodes=1, tasks=["whiteboard_erasing"], demo_episodes=1, tables=["table3"],
              steps=2, max_steps=3, progress=False)
    Benchmark(tmp_path, methods=["act_raw"], **kw).run()
    assert not (tmp_path / "demos" / "whiteboard_erasing-flows").exists()
    rep = Benchmark(tmp_path, methods=["act_raw", "act_cumulative"], resume=True, **kw).run()
    assert [r["label"] for r in rep["table3"]] == ["ACT + raw", "ACT + cumulative"]
    plain, _ = load_dataset(tmp_path / "demos" / "whiteboard_erasing")
    flows, _ = load_dataset(tmp_path / "demos" / "whiteboard_erasing-flows")
    assert ("flow", "left", "cumulative") in flows.keys(include_nested=True)
    assert ("flow", "left", "cumulative") not in plain.keys(include_nested=True)
    assert torch.equal(plain["action"], flows["action"])


def test_parallel_jobs_repeat_the_sequential_run(tmp_path, monkeypatch):
    """``jobs=2`` runs cells in spawned processes; with the same torch thread count per training (the
    count changes numerics, so it is fixed per cell), every checkpoint and evaluation episode equals a
    one-job run's, each evaluation follows its own training, and the cells record their threads."""
    from vitacbullet.training.checkpoint import load_weights, resolve_checkpoint

    kw = dict(preset="tiny", episodes=2, tasks=["whiteboard_erasing"], methods=["act", "tactile_act"],
              demo_episodes=1, tables=["table1"], steps=3, max_steps=4, progress=False, workers=1)
    monkeypatch.setattr(bm, "usable_cores", lambda: 1)  # one job -> 1 thread
    bm.Benchmark(tmp_path / "seq", **kw).run()
    monkeypatch.setattr(bm, "usable_cores", lambda: 2)  # two jobs -> 1 thread each
    rep = bm.Benchmark(tmp_path / "par", jobs=2, **kw).run()
    assert [r["method"] for r in rep["table1"]] == ["act", "tactile_act"]
    for m in ("act", "tactile_act"):
        runs = [tmp_path / d / "runs" / "whiteboard_erasing" / m for d in ("seq", "par")]
        a, b = (load_weights(resolve_checkpoint(r)) for r in runs)
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
        assert json.loads((runs[1] / "cell.json").read_text())["result"]["threads"] == 1
        evals = [tmp_path / d / "evals" / "whiteboard_erasing" / m / "none-none" / "results.json" for d in ("seq", "par")]
        ea, eb = (json.loads(f.read_text())["per_episode"] for f in evals)
        assert ea == eb and len(ea) == 2
        # the evaluation started after its training had finished
        assert evals[1].parent.joinpath("settings.json").stat().st_mtime >= runs[1].joinpath("cell.json").stat().st_mtime


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="CPU affinity is Linux-only")
def test_a_pinned_benchmark_trains_on_the_cores_it_may_use(tmp_path):
    """Threads per cell come from the CPU affinity, not the machine's core count: ``taskset -c 0
    vitacbullet benchmark --jobs 1`` trains on one thread, so a second run can have the other core
    (with every core, two runs of ``--jobs 1`` would each start two threads that spin-wait on each other)."""
    everything = os.sched_getaffinity(0)
    kw = dict(preset="tiny", tasks=["whiteboard_erasing"], methods=["act"], tables=["table1"], steps=3, progress=False)
    try:
        os.sched_setaffinity(0, {min(everything)})
        assert Benchmark(tmp_path / "pinned", **kw).threads == 1
    finally:
        os.sched_setaffinity(0, everything)
    assert Benchmark(tmp_path / "free", **kw).threads == len(everything)


def test_training_cells_get_an_equal_time_budget(tmp_path):
    """The cpu preset's trainings run for TRAIN_BUDGET_S of optimizer steps each, their totals set from
    their own measured step time and recorded in the cell; --steps turns the budget off."""
    assert Benchmark(tmp_path / "a", preset="cpu", tasks=["whiteboard_erasing"], methods=["act"]).budget_s == \
        bm.TRAIN_BUDGET_S["cpu"] == 1800
    assert json.loads((tmp_path / "a" / "settings.json").read_text())["train_budget_s"] == 1800
    assert Benchmark(tmp_path / "b", preset="cpu", steps=10, tasks=["whiteboard_erasing"]).budget_s is None
    with pytest.raises(VitacError, match="--steps, --budget-minutes and --steps-from"):
        Benchmark(tmp_path / "c", preset="cpu", steps=10, budget_minutes=5)
    kw = dict(preset="tiny", episodes=1, tasks=["whiteboard_erasing"], methods=["act"], demo_episodes=1,
              tables=["table1"], max_steps=3, progress=False)
    Benchmark(tmp_path / "d", budget_minutes=0.01, **kw).run()
    cell = json.loads((tmp_path / "d" / "runs" / "whiteboard_erasing" / "act" / "cell.json").read_text())["result"]
    b = cell["budget"]
    assert b["seconds"] == 0.6 and cell["steps_done"] == max(10, round(0.6 / b["step_seconds"] / 10) * 10)
    assert "an equal budget of 0.01 min of optimizer steps per cell" in (tmp_path / "d" / "benchmark.md").read_text()
    Benchmark(tmp_path / "e", steps=2, **kw).run()
    assert "fixed step count" in (tmp_path / "e" / "benchmark.md").read_text()


def test_selection_by_rollouts_evaluates_each_trainings_best_checkpoint(tmp_path):
    """--select-every K --select-episodes M: each training cell rolls its policy out during training (on
    seeds apart from the evaluation's) and the evaluation cell evaluates RUN/best, the best of them."""
    kw = dict(preset="tiny", episodes=1, tasks=["whiteboard_erasing"], methods=["act"], demo_episodes=1,
              tables=["table1"], max_steps=3, progress=False, steps=4)
    rep = Benchmark(tmp_path, select=(2, 1), **kw).run()
    run = tmp_path / "runs" / "whiteboard_erasing" / "act"
    train_eval = json.loads((run / "train_eval.json").read_text())
    assert [e["step"] for e in train_eval["evaluations"]] == [2, 4] and (run / "best").is_dir()
    ev = next((tmp_path / "evals").rglob("settings.json"))
    assert json.loads(ev.read_text())["checkpoint"] == str((run / "best").resolve())
    assert rep["trainings"]["whiteboard_erasing/act"]["best_step"] == train_eval["best_step"]
    assert "best checkpoint by rollouts" in (tmp_path / "benchmark.md").read_text()
    assert json.loads((tmp_path / "settings.json").read_text())["select"] == {"every": 2, "episodes": 1}
    with pytest.raises(VitacError, match="--resume"):  # another selection is another benchmark
        Benchmark(tmp_path, resume=True, **kw)
    with pytest.raises(VitacError, match="at least 1"):
        Benchmark(tmp_path / "b", select=(0, 1), **kw)


def test_jobs_must_be_positive(tmp_path):
    with pytest.raises(VitacError, match="--jobs"):
        Benchmark(tmp_path, preset="tiny", jobs=0)


def test_expert_options_reach_only_the_tasks_whose_expert_has_them(tmp_path):
    """``--expert-option`` goes into the demos of each chosen task whose expert has it, is part of the
    settings a resume must match, and one that no chosen task's expert has is an error, not ignored."""
    kw = dict(preset="tiny", tasks=["whiteboard_erasing", "lightbulb_insertion"], tables=["table1"], methods=["act"])
    b = Benchmark(tmp_path, expert_options={"off_fit_share": 0.5}, **kw)
    assert b.demo_env_kwargs("lightbulb_insertion")["expert_options"] == {"off_fit_share": 0.5}
    assert "expert_options" not in b.demo_env_kwargs("whiteboard_erasing")
    assert json.loads((tmp_path / "settings.json").read_text())["expert_options"] == {"off_fit_share": 0.5}
    with pytest.raises(VitacError, match="--resume"):
        Benchmark(tmp_path, resume=True, **kw)  # the same run without the option is another run
    with pytest.raises(VitacError, match="no chosen task's expert has it"):
        Benchmark(tmp_path / "b", preset="tiny", tasks=["whiteboard_erasing"], expert_options={"off_fit_share": 0.5})
    with pytest.raises(VitacError, match=r"in \[0.0, 1.0\]"):
        Benchmark(tmp_path / "c", preset="tiny", tasks=["lightbulb_insertion"], expert_options={"off_fit_share": -1})


def test_a_training_whose_checkpoint_is_gone_is_retrained_to_the_same_weights(tmp_path):
    """A benchmark folder without its checkpoints (deleted, or copied as its small files) resumes: a
    finished training cell is trained again for the steps its budget set, checked against its recorded
    validation loss, and its new evaluations are made with the same weights as the finished ones."""
    import shutil

    from vitacbullet.training.checkpoint import load_weights, resolve_checkpoint

    kw = dict(preset="tiny", episodes=1, tasks=["whiteboard_erasing"], methods=["act"], demo_episodes=2,
              tables=["table1"], max_steps=3, progress=False, budget_minutes=0.01)  # 2 demos: one to validate on
    rep = Benchmark(tmp_path, **kw).run()
    run = tmp_path / "runs" / "whiteboard_erasing" / "act"
    before = load_weights(resolve_checkpoint(run))
    rec = json.loads((run / "cell.json").read_text())
    assert rec["result"]["val"] and rec["result"]["budget"]
    shutil.rmtree(run / "checkpoints")
    demos = tmp_path / "demos" / "whiteboard_erasing"
    shutil.rmtree(demos / "data")  # the demos too: recorded again and checked against their cell.json
    ev = tmp_path / "evals" / "whiteboard_erasing" / "act" / "none-none"
    shutil.rmtree(ev)  # an evaluation still to run, as a longer row's would be
    rep2 = Benchmark(tmp_path, resume=True, **kw).run()
    after = load_weights(resolve_checkpoint(run))
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert rep2["table1"][0]["stages"] == rep["table1"][0]["stages"]
    rec2 = json.loads((run / "cell.json").read_text())
    assert rec2["result"] == rec["result"] and rec2["retrained"]["val"] == rec["result"]["val"]  # record kept
    assert not run.with_name("act.retrain").exists() and (demos / "data" / "meta.json").exists()
    # a record the retraining does not reproduce is refused, and the retrained run is left to look at
    shutil.rmtree(run / "checkpoints")
    rec["result"]["val"]["loss"] += 0.5
    (run / "cell.json").write_text(json.dumps(rec))
    with pytest.raises(VitacError, match="does not reproduce its recorded validation losses"):
        Benchmark(tmp_path, resume=True, **dict(kw, methods=["act"], tables=["table1"])).train("whiteboard_erasing", "act")
    assert not (run / "checkpoints").exists() and (run.with_name("act.retrain") / "checkpoints").exists()
    (run / "cell.json").unlink()  # the record lost, its evaluations kept: a new training would mix two policies
    with pytest.raises(VitacError, match="that training's cell.json is missing"):
        Benchmark(tmp_path, resume=True, **kw).train("whiteboard_erasing", "act")
    rec["result"].pop("val")
    (run / "cell.json").write_text(json.dumps(rec))
    with pytest.raises(VitacError, match="records no validation loss"):
        Benchmark(tmp_path, resume=True, **kw).train("whiteboard_erasing", "act")
    rec["result"].pop("steps_done")
    (run / "cell.json").write_text(json.dumps(rec))
    with pytest.raises(VitacError, match="records no steps_done"):
        Benchmark(tmp_path, resume=True, **kw).train("whiteboard_erasing", "act")


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_second_training_seed_trains_for_the_first_seeds_budgeted_steps(tmp_path, monkeypatch, jobs):
    """Under a time budget the second seed does not probe its own step time: it trains for the total the
    first seed's budget set (its spread is the seeds', not the load's), with --jobs 2 too, where the
    scheduler must run the first seed's training before the second."""
    from vitacbullet.benchmark.tables import TABLES

    monkeypatch.setitem(TABLES["table1_long"], "episodes", 1)
    kw = dict(preset="tiny", episodes=1, tasks=["whiteboard_erasing"], methods=["act"], demo_episodes=1,
              tables=["table1_long"], max_steps=2, progress=False, budget_minutes=0.01, jobs=jobs)
    rep = Benchmark(tmp_path, **kw).run()
    runs = tmp_path / "runs" / "whiteboard_erasing"
    first, second = (json.loads((runs / d / "cell.json").read_text())["result"] for d in ("act", "act-seed1"))
    assert "step_seconds" in first["budget"] and second["steps_done"] == first["steps_done"]
    assert second["budget"] == {"seconds": 0.6, "steps_from": "whiteboard_erasing/act"}
    assert rep["trainings"]["whiteboard_erasing/act-seed1"]["steps_from"] == "whiteboard_erasing/act"
    assert "A second training seed trains for its first seed's steps" in (tmp_path / "benchmark.md").read_text()


def test_steps_from_trains_each_cell_for_another_benchmarks_steps(tmp_path):
    """--steps-from BENCH: each training trains for the steps BENCH's same cell did (its budget's, here),
    not for a budget of its own; a cell BENCH lacks, a BENCH that is none and a second length are refused."""
    kw = dict(preset="tiny", episodes=1, tasks=["whiteboard_erasing"], methods=["act"], demo_episodes=2,
              tables=["table1"], max_steps=2, progress=False)
    Benchmark(tmp_path / "a", budget_minutes=0.01, **kw).run()
    want = json.loads((tmp_path / "a" / "runs" / "whiteboard_erasing" / "act" / "cell.json").read_text())["result"]
    rep = Benchmark(tmp_path / "b", steps_from=tmp_path / "a", **kw).run()
    got = json.loads((tmp_path / "b" / "runs" / "whiteboard_erasing" / "act" / "cell.json").read_text())["result"]
    assert got["steps_done"] == want["steps_done"] and "step_seconds" not in got["budget"]
    assert rep["trainings"]["whiteboard_erasing/act"]["from_benchmark"] == str(tmp_path / "a")
    assert f"the same training of benchmark `{tmp_path / 'a'}` did" in (tmp_path / "b" / "benchmark.md").read_text()
    with pytest.raises(VitacError, match="no finished training"):
        Benchmark(tmp_path / "c", steps_from=tmp_path / "a", **dict(kw, methods=["vitacmotor"])).run()
    with pytest.raises(VitacError, match="holds no benchmark"):
        Benchmark(tmp_path / "d", steps_from=tmp_path / "nothing", **kw)
    with pytest.raises(VitacError, match="give one of them"):
        Benchmark(tmp_path / "e", steps_from=tmp_path / "a", steps=3, **kw)


def test_caption_of_budgeted_cells_beside_cells_retrained_for_another_benchmarks_steps():
    """A budgeted benchmark some of whose cells were (re)trained by a later --steps-from run says both:
    the equal budget and which cells took their steps from where, not "a mix"."""
    from vitacbullet.benchmark.report import _training_caption

    rep = {"trainings": {
        "tube_collection/act": {"steps": 5, "budget_s": None, "steps_from": "B/runs/tube_collection/act",
                                "from_benchmark": "B"},
        "whiteboard_erasing/act": {"steps": 7, "budget_s": 1800.0},
        "whiteboard_erasing/act-seed1": {"steps": 7, "budget_s": 1800.0, "steps_from": "whiteboard_erasing/act"}}}
    text = _training_caption(rep)
    assert "an equal budget of 30 min" in text and "mix" not in text
    assert "tube_collection/act train for the steps the same training of benchmark `B` did" in text
    assert "whiteboard_erasing/act," not in text and "A second training seed" in text
    rep["trainings"]["whiteboard_erasing/act"]["budget_s"] = None  # a fixed count beside: a mix again
    assert "a mix of time budgets" in _training_caption(rep)


def test_a_resume_with_steps_from_retrains_a_moved_cell_and_keeps_the_benchmarks_settings(tmp_path):
    """A training this machine cannot reproduce is moved away and trained anew by a --steps-from resume
    for the steps of the original's cell; the benchmark keeps its time-budget settings, so a plain
    --resume still matches; any other difference in the settings is still refused."""
    import shutil

    kw = dict(preset="tiny", episodes=1, tasks=["whiteboard_erasing"], methods=["act"], demo_episodes=2,
              tables=["table1"], max_steps=2, progress=False)
    Benchmark(tmp_path / "src", budget_minutes=0.01, **kw).run()
    Benchmark(tmp_path / "out", budget_minutes=0.01, **kw).run()
    settings = (tmp_path / "out" / "settings.json").read_text()
    for d in ("runs", "evals"):
        shutil.rmtree(tmp_path / "out" / d / "whiteboard_erasing" / "act")
    rep = Benchmark(tmp_path / "out", steps_from=tmp_path / "src", resume=True, **kw).run()
    want = json.loads((tmp_path / "src" / "runs" / "whiteboard_erasing" / "act" / "cell.json").read_text())["result"]
    got = json.loads((tmp_path / "out" / "runs" / "whiteboard_erasing" / "act" / "cell.json").read_text())["result"]
    assert got["steps_done"] == want["steps_done"] and got["budget"]["from_benchmark"] == str(tmp_path / "src")
    assert rep["trainings"]["whiteboard_erasing/act"]["from_benchmark"] == str(tmp_path / "src")
    assert (tmp_path / "out" / "settings.json").read_text() == settings
    Benchmark(tmp_path / "out", budget_minutes=0.01, resume=True, **kw).run()  # a plain resume matches
    with pytest.raises(VitacError, match="was run with"):
        Benchmark(tmp_path / "out", steps_from=tmp_path / "src", resume=True, **dict(kw, episodes=2))
