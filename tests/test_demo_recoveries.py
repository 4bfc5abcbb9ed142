"""Counting the demos that show a recovery (Task.recovery_frames, diagnostics.demo_recoveries)."""
import numpy as np
import pytest

import vitacbullet.tasks.whiteboard_erasing as wb
from vitacbullet.data.dataset import load_dataset
from vitacbullet.diagnostics.demo_recoveries import demo_recoveries, main
from vitacbullet.tasks import task_class, task_names


def test_every_task_says_what_a_recovery_is():
    frames = {
        "whiteboard_erasing": ({"board_force": np.array([3.0, 6.5, 7.0, 4.0])}, {}, [0, 1, 1, 0]),
        "tube_collection": ({"tube_force": np.array([0.9, 0.9, 0.2, 0.9])},
                            {"grasp_tube": np.array([False, True, True, True])}, [0, 1, 0, 1]),
        "lightbulb_insertion": ({"socket_force": np.array([2.0, 2.0, 0.5, 2.0]),
                                 "insertion_depth": np.array([0.0, 0.001, 0.0, 0.01])}, {}, [1, 1, 0, 0]),
        "pencil_sharpening": ({"blade_force": np.array([7.0, 3.0, 2.0, 6.1])}, {}, [1, 0, 0, 1]),
    }
    assert set(frames) == set(task_names())
    for task, (priv, stages, want) in frames.items():
        cls = task_class(task)
        assert cls.recovery_kind
        np.testing.assert_array_equal(cls.recovery_frames(priv, stages), np.array(want, bool))


def test_demo_recoveries_counts_episodes_events_and_frames(tiny_demos, monkeypatch, tmp_path, capsys):
    data = tiny_demos[0]
    td, _ = load_dataset(data)
    force, episode = td["privileged", "board_force"].numpy().reshape(-1), td["episode"].numpy()
    monkeypatch.setattr(wb, "F_MAX", float(np.quantile(force[force > 0], 0.8)))  # some frames above it
    r = demo_recoveries(data)
    above = force > wb.F_MAX
    runs = above & ~np.r_[False, above[:-1]] | (above & np.r_[True, episode[1:] != episode[:-1]])
    assert r["episodes"] == 2 and r["recovery_frames"] == int(above.sum()) > 0
    assert r["events"] == int(runs.sum()) and r["with_recovery"] == len(set(episode[above]))
    monkeypatch.setattr(wb, "F_MAX", 1e9)
    assert demo_recoveries(data)["with_recovery"] == 0
    assert main([str(data), "--out", str(tmp_path / "r.json")]) == 0
    assert "0 of 2 demos show a recovery" in capsys.readouterr().out and (tmp_path / "r.json").exists()


def test_a_folder_without_demos_is_a_one_line_error(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "demo_recoveries" in err
