"""The whiteboard's wipe-force diagnostic: steps per region and force band, and the ways a region is lost."""
import json

from vitacbullet.diagnostics.wipe_forces import CENTRES, episode_summary, main


def test_regions_are_told_apart_by_force_band_and_by_whether_the_eraser_came_back():
    r1, r2 = CENTRES
    # region 1 wiped too lightly (0.5 N), then region 2 inside the window; region 1 keeps its ink
    force = [0.0, 0.5, 0.5, 0.5, 0.0, 2.0, 3.0, 7.0, 2.0]
    xy = [r1] * 5 + [r2] * 4
    erased = [[0, 0]] * 5 + [[0, 0.3], [0, 0.6], [0, 0.6], [0, 1.0]]
    s = episode_summary(force, xy, erased)
    a, b = s["regions"]
    assert a["contact_steps"] == {"below": 3, "window": 0, "above": 0} and a["only_below"] and a["left_unfinished"]
    assert b["contact_steps"] == {"below": 0, "window": 3, "above": 1} and not b["only_above"]
    assert not b["left_unfinished"] and b["final_erased"] == 1.0
    # back to region 1 at the end: not left for good; a region never touched says so
    assert not a["returned"] and not b["returned"]
    s = episode_summary(force + [2.0], xy + [r1], erased + [[0.2, 1.0]])
    assert not s["regions"][0]["left_unfinished"] and s["regions"][0]["returned"]
    s = episode_summary([2.0, 7.0], [r2, r2], [[0, 0.5], [0, 0.5]])
    assert s["regions"][0]["never_touched"] and s["regions"][1]["only_above"] is False


def test_demos_and_a_checkpoint_are_reported_side_by_side(tiny_demos, tiny_checkpoint, tmp_path, capsys):
    main(["--data", str(tiny_demos[0]), "--checkpoint", f"tiny ACT={tiny_checkpoint}", "--episodes", "1",
          "--max-steps", "4", "--out", str(tmp_path)])
    r = json.loads((tmp_path / "wipe_forces.json").read_text())
    assert list(r) == [f"demos {tiny_demos[0].name}", "tiny ACT"]
    assert r["tiny ACT"]["summary"]["episodes"] == 1 and (tmp_path / "tiny_ACT" / "results.json").exists()
    steps = r["tiny ACT"]["per_episode"][0]["steps"]
    assert steps == 5  # the 4 observations before each action and the final one
    assert "| tiny ACT | 1 |" in (tmp_path / "wipe_forces.md").read_text()
    assert r["tiny ACT"]["summary"]["episodes_returning_to_a_region"] == 0
    assert main(["--checkpoint", "no-label", "--out", str(tmp_path / "b")]) == 2  # one line, no traceback
    assert "write LABEL=RUN" in capsys.readouterr().err
    assert main(["--out", str(tmp_path / "c")]) == 2 and "give --data" in capsys.readouterr().err
