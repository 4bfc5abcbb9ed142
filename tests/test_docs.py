"""The README's Python API tour is real code: run it (env -> TMC -> demos -> train -> eval) at tiny sizes."""
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# The tour as a user runs it, made small: each edit must find its text, so a tour that changes its
# calls fails here until this list follows it.
TINY = [
    ('dict(camera_hw=(64, 64), tactile_hw=(120, 160))', 'dict(camera_hw=(24, 24), tactile_hw=(18, 24))'),
    ('preset="tiny", steps=200)', 'preset="tiny", steps=10)'),
    ('evaluate("tour/run", episodes=2, out="tour/eval", lighting="uniform")',
     'evaluate("tour/run", episodes=1, out="tour/eval", lighting="uniform", max_steps=30)'),
]


def readme_tour() -> str:
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.DOTALL)
    assert len(blocks) == 1, "the README has one Python block: the API tour"
    return blocks[0]


def tiny(code: str) -> str:
    for old, new in TINY:
        assert code.count(old) == 1, f"the README's tour no longer has {old!r}; update tests/test_docs.py"
        code = code.replace(old, new)
    return code


def test_tiny_refuses_a_tour_that_changed():
    with pytest.raises(AssertionError, match="no longer has"):
        tiny(readme_tour().replace("steps=200", "steps=300"))


def test_the_readme_api_tour_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(os.environ, "OMP_NUM_THREADS", "1")
    ns = {"__name__": "readme_tour"}
    exec(compile(tiny(readme_tour()), "README.md (API tour)", "exec"), ns)
    td, out, meta, summary, results = (ns[k] for k in ("td", "out", "meta", "summary", "results"))
    assert td["next", "tmc", "left"].shape == (10, 18, 24)
    assert out.tmc.shape == (10, 18, 24) and out.cumulative.shape == (10, 18, 24, 2)
    assert meta["task"] == "whiteboard_erasing" and meta["kept"] == 2
    assert (tmp_path / "tour" / "demos" / "data").is_dir()
    assert Path(summary["checkpoint"]).is_dir()
    assert set(results["stages"]) == {"grasp_eraser", "first_erase", "second_erase", "whole_task"}
    assert results["lighting"] == "uniform" and len(results["per_episode"]) == 1
    assert (tmp_path / "tour" / "eval" / "results.json").is_file()
    printed = capsys.readouterr().out
    assert "grasp_eraser" in printed
