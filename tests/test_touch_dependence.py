"""The scene options (``Task.scene_options``) and the touch-dependence study built on them."""
import json

import numpy as np
import pytest

from vitacbullet.diagnostics.touch_dependence import touch_dependence
from vitacbullet.envs.base import VitacEnv
from vitacbullet.errors import VitacError
from vitacbullet.evaluation.rollout import evaluate

SMALL = dict(camera_hw=(24, 24), tactile_hw=(18, 24))


def _start(scene):
    env = VitacEnv("whiteboard_erasing", scene_options=scene, **SMALL)
    try:
        obs, _ = env.reset(seed=5)
        t = env.task
        return t.dz, np.array(t.tilt), np.array(env.rig.c.getBasePositionAndOrientation(t.eraser)[0]), obs["proprio"]
    finally:
        env.close()


def test_board_height_option_scales_only_the_height():
    default, zero, half, full = _start(None), _start({"board_height_mm": 0}), _start({"board_height_mm": 4}), \
        _start({"board_height_mm": 8})
    assert default[0] != 0 and zero[0] == 0.0
    assert full[0] == default[0]  # the task's own spread, to the bit
    assert half[0] == pytest.approx(default[0] / 2, rel=1e-9)
    for other in (zero, half, full):  # the same draws: tilt, eraser and robot start are untouched
        for a, b in zip(default[1:], other[1:]):
            np.testing.assert_array_equal(a, b)


def test_bad_scene_options_are_refused():
    with pytest.raises(VitacError, match="no option 'board_tilt'.*board_height_mm"):
        VitacEnv("whiteboard_erasing", scene_options={"board_tilt": 1}, **SMALL)
    with pytest.raises(VitacError, match=r"board_height_mm must be a number in \[0.0, 12.0\]"):
        VitacEnv("whiteboard_erasing", scene_options={"board_height_mm": 20}, **SMALL)
    with pytest.raises(VitacError, match="tube_collection's scene has no option.*it takes none"):
        VitacEnv("tube_collection", scene_options={"board_height_mm": 4}, **SMALL)


def test_eval_records_its_scene_and_refuses_another_on_resume(tiny_checkpoint, tmp_path):
    r = evaluate(tiny_checkpoint, 1, tmp_path, max_steps=3, progress=False, scene={"board_height_mm": 2})
    assert r["scene_options"] == {"board_height_mm": 2.0}
    assert json.loads((tmp_path / "settings.json").read_text())["scene_options"] == {"board_height_mm": 2.0}
    with pytest.raises(VitacError, match="another evaluation"):
        evaluate(tiny_checkpoint, 2, tmp_path, max_steps=3, progress=False, resume=True)


def test_touch_dependence_study_runs_every_agent_and_resumes(tiny_checkpoint, tmp_path):
    kw = dict(values=(0, 8), episodes=1, checkpoints={"ACT*": tiny_checkpoint}, max_steps=4, progress=False)
    r = touch_dependence(tmp_path, **kw)
    got = {(e["agent"], e["value"]) for e in r["entries"]}
    assert got == {(a, v) for a in ("expert", "touch-blind expert", "ACT*") for v in (0.0, 8.0)}
    act = json.loads((tmp_path / "ACT_" / "board_height_mm=0" / "results.json").read_text())
    assert act["scene_options"] == {"board_height_mm": 0.0} and act["seeds"] == r["seeds"]
    assert (tmp_path / "touch_dependence.png").stat().st_size > 5000
    md = (tmp_path / "touch_dependence.md").read_text()
    assert "| touch-blind expert |" in md and "board_height_mm = 8" in md
    with pytest.raises(VitacError, match="--resume"):
        touch_dependence(tmp_path, **kw)
    ep = tmp_path / "ACT_" / "board_height_mm=8" / "episodes" / "0000.json"
    before = ep.stat().st_mtime_ns
    again = touch_dependence(tmp_path, resume=True, **kw)
    assert len(again["entries"]) == 6 and ep.stat().st_mtime_ns == before  # nothing ran again
    with pytest.raises(VitacError, match="other settings"):
        touch_dependence(tmp_path, resume=True, **dict(kw, episodes=2))
