"""The benchmark orchestrator on the tiny preset: cells, tables, plots, resume."""
import json

import pytest

from vitacbullet.algorithms.benchmark import Benchmark, plan
from vitacbullet.errors import VitacError


def test_plan_covers_the_paper_tables():
    p = plan()
    assert {t for t, *_ in p["table1"]} == {"tube_collection", "lightbulb_insertion", "whiteboard_erasing",
                                            "pencil_sharpening"}
    assert len(p["table1"]) == 4 * 6 and len(p["table2"]) == 2 * 4 and len(p["table3"]) == 6
    assert len(p["table4"]) == 2 * 3 and len(p["robustness"]) == 2 * 2 * 5
    with pytest.raises(VitacError, match="unknown method"):
        plan(methods=["gpt"])


def test_tiny_benchmark_runs_and_resumes(tmp_path):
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
