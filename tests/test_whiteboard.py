"""The whiteboard task's contact rules, the ramped joint targets and the touch-blind expert."""
import numpy as np
import pytest
import torch

from vitacbullet.envs.base import VitacEnv
from vitacbullet.errors import VitacError

SMALL = dict(camera_hw=(32, 32), tactile_hw=(30, 40))

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def env():
    e = VitacEnv("whiteboard_erasing", expert=True, **SMALL)
    yield e
    e.close()


def test_joint_targets_ramp_over_the_control_step(env, monkeypatch):
    """Each physics substep gets a target a further 1/substeps of the way; the last one is the action."""
    env.reset(seed=0)
    arm = env.rig.arms[0]
    q0 = arm.q_target.copy()
    sent = []
    monkeypatch.setattr(arm, "apply", lambda a: sent.append(np.array(a[:6], dtype=np.float64)))
    action = np.concatenate([q0 + 0.05, [0.02]]).astype(np.float32)
    env.rig.step(action)
    n = env.rig.substeps
    assert len(sent) == n
    for k, q in enumerate(sent, 1):
        np.testing.assert_allclose(q, q0 + (action[:6] - q0) * k / n, atol=1e-6)
    np.testing.assert_allclose(arm.q_target, action[:6], atol=1e-6)  # the next step ramps from here


def _control_step_with_force(task, newtons):
    task.force_sum, task.force_n = newtons * 12, 12
    task.after_control_step()


def test_force_window_and_damage_threshold(env, monkeypatch):
    import vitacbullet.tasks.whiteboard_erasing as wb

    env.reset(seed=0)
    task = env.task
    monkeypatch.setattr(task, "_cells_under_eraser", lambda: np.ones(len(task.cells), dtype=bool))
    for _ in range(wb.DWELL_STEPS):  # pressing too hard (above the window, below damage): no erasing, no failure
        _control_step_with_force(task, 0.5 * (wb.F_MAX + wb.F_DAMAGE))
    assert task.failure is None and not task.erased.any()
    for _ in range(wb.DWELL_STEPS):  # inside the window: the cells under the eraser go
        _control_step_with_force(task, 0.5 * (wb.F_MIN + wb.F_MAX))
    assert task.erased.all() and task.failure is None
    _control_step_with_force(task, wb.F_DAMAGE + 0.5)
    assert task.failure == "excessive force"


def test_erased_fraction_per_region(env, monkeypatch):
    """The privileged per-region fractions count the cells of their own region only."""
    import vitacbullet.tasks.whiteboard_erasing as wb

    env.reset(seed=0)
    task = env.task
    first = task.cell_region == 0
    monkeypatch.setattr(task, "_cells_under_eraser", lambda: first & (np.arange(len(task.cells)) % 3 == 0))
    for _ in range(wb.DWELL_STEPS):
        _control_step_with_force(task, 0.5 * (wb.F_MIN + wb.F_MAX))
    p = task.privileged()
    assert p["erased_region_1"] == pytest.approx(task.erased[first].mean()) and 0 < p["erased_region_1"] < 1
    assert p["erased_region_2"] == 0.0
    assert p["erased_fraction"] == pytest.approx((p["erased_region_1"] + p["erased_region_2"]) / 2)


def test_both_experts_plan_on_the_nominal_board_and_only_the_sighted_one_feels(monkeypatch):
    """The board's true height and tilt are hidden from a policy (below what the cameras resolve), so
    the sighted expert plans on the nominal board too and finds the surface by touch alone."""
    import vitacbullet.tasks.whiteboard_erasing as wb

    blind = VitacEnv("whiteboard_erasing", expert="blind", **SMALL)
    try:
        blind.reset(seed=4)
        ex, task = blind._expert, blind.task
        assert abs(task.dz) > 1e-3, "seed 4 should move the board off its nominal height"
        nominal_top = 2 * wb.BOARD_HALF[2]
        sighted = task.expert(np.random.default_rng(0))
        for e in (ex, sighted):
            assert e._board_point((0.0, 0.0), 0.0)[2] == pytest.approx(nominal_top)
        # the press slows above the highest randomized surface, at a height proprio shows
        top = nominal_top + task.dz + np.sin(np.abs(task.tilt)).sum() * 0.105
        assert top < nominal_top + wb.SURFACE_RISE < nominal_top + wb.APPROACH
        # the blind one "feels" only its own depth below the nominal surface, never the board's force
        task.force = 99.0
        assert sighted._force() == 99.0
        z = task.rig.c.getBasePositionAndOrientation(task.eraser)[0][2]
        depth = nominal_top - (z - wb.ERASER_HALF[2])
        assert ex._force() == pytest.approx(wb.FELT_CONTACT_POINTS * wb.BOARD_K * max(0.0, depth))
        monkeypatch.setattr(wb, "BOARD_K", 2 * wb.BOARD_K)  # as expert_tolerance --constant does
        assert ex._force() == pytest.approx(wb.FELT_CONTACT_POINTS * wb.BOARD_K * max(0.0, depth))
    finally:
        blind.close()
    import inspect

    from vitacbullet.tasks import task_class
    from vitacbullet.tasks.tube_collection import TubeCollection

    for name in ("whiteboard_erasing", "tube_collection", "lightbulb_insertion", "pencil_sharpening"):
        assert "blind" in inspect.signature(task_class(name).expert).parameters, name
    monkeypatch.setattr(TubeCollection, "expert", lambda self, rng: None)  # a task without one
    with pytest.raises(VitacError, match="no touch-blind expert"):
        VitacEnv("tube_collection", expert="blind", **SMALL)
    with pytest.raises(VitacError, match="True, False or 'blind'"):
        VitacEnv("whiteboard_erasing", expert="yes", **SMALL)


def test_the_expert_wipes_again_where_ink_is_left_and_the_demo_goes_on_past_success():
    """A cell the planned strokes miss is wiped again (its ink is what the cameras show), and a demo
    episode ends the task's demo_after_success steps after success, not mid-stroke."""
    import vitacbullet.tasks.whiteboard_erasing as wb

    after = wb.WhiteboardErasing.demo_after_success
    assert after > 0
    e = VitacEnv("whiteboard_erasing", expert=True, after_success=after, **SMALL)
    try:
        obs, info = e.reset(seed=3)
        task, presses = e.task, []
        press, under = e._expert.mover.press, task._cells_under_eraser
        stubborn = int(np.flatnonzero(task.cell_region == 0)[0])

        def counting_press(*a, **k):
            presses.append(task._eraser_pose_in_board()[0][:2].copy())
            return press(*a, **k)

        def missed_by_the_planned_strokes():
            u = under()
            u[stubborn] &= len(presses) > 2  # region 0's two planned strokes leave this cell's ink
            return u
        e._expert.mover.press, task._cells_under_eraser = counting_press, missed_by_the_planned_strokes
        success_at = None
        for t in range(e.max_steps):
            obs, _, term, trunc, info = e.step(info["privileged"]["expert_action"])
            if info["success"] and success_at is None:
                success_at = t
            if term or trunc:
                break
        assert info["success"], f"the expert failed seed 3 ({info.get('failure')})"
        assert len(presses) >= 5, "region 0 needs a third stroke, region 1 its two"
        assert abs(presses[2][1] - task.cell_local[stubborn][1]) < wb.CELL / 2, "the re-wipe is on the cell's row"
        assert t - success_at == after
    finally:
        e.close()
    with pytest.raises(VitacError, match="after_success"):
        VitacEnv("whiteboard_erasing", after_success=-1, **SMALL)


def test_return_share_demos_leave_the_first_region_with_ink_and_come_back_for_it():
    """expert option return_share=1: one stroke on region 0, both on region 1, then back to region 0's
    ink; the episode still succeeds. At 0 the expert draws nothing more (its demos are revision 2's)."""
    from vitacbullet.diagnostics.wipe_forces import episode_summary

    e = VitacEnv("whiteboard_erasing", expert=True, expert_options={"return_share": 1.0}, **SMALL)
    try:
        obs, info = e.reset(seed=3)
        assert e._expert.leave_first
        force, xy, erased, valid = [], [], [], [info["privileged"]["expert_action_valid"]]
        for _ in range(e.max_steps):
            obs, _, term, trunc, info = e.step(info["privileged"]["expert_action"])
            p = info["privileged"]
            force.append(p["board_force"]), xy.append(p["eraser_pose"][:2])
            erased.append([p["erased_region_1"], p["erased_region_2"]])
            valid.append(p["expert_action_valid"])  # of the action the next step takes
            if term or trunc:
                break
        assert info["success"], info.get("failure")
        first = episode_summary(force, xy, erased)["regions"][0]
        assert first["returned"] and first["final_erased"] == 1.0
        # the staged leaving is one unbroken run of steps, no label: it starts with region 0's ink still
        # there, with the eraser off the board, and ends before the first press on region 1
        staged = np.flatnonzero(~np.array(valid[:-1]))
        assert len(staged) > 5 and np.all(np.diff(staged) == 1), staged
        a, b = staged[0], staged[-1]
        erased = np.array(erased)
        assert erased[a - 1, 0] < 1.0 and erased[b, 1] == 0.0 and force[a - 1] == 0.0
        assert np.linalg.norm(np.asarray(xy)[b] - np.asarray(xy)[a - 1]) > 0.05, "it moves across to region 1"
    finally:
        e.close()
    plain = VitacEnv("whiteboard_erasing", expert=True, expert_options={"return_share": 0.0}, **SMALL)
    try:
        obs, info = plain.reset(seed=3)
        assert not plain._expert.leave_first
        for _ in range(120):  # at 0 every label is one to imitate
            assert info["privileged"]["expert_action_valid"]
            obs, _, term, trunc, info = plain.step(info["privileged"]["expert_action"])
    finally:
        plain.close()
    with pytest.raises(VitacError, match="return_share"):
        VitacEnv("whiteboard_erasing", expert=True, expert_options={"return_share": 2.0}, **SMALL)


def test_light_share_demos_run_one_stroke_too_lightly_label_it_deeper_and_wipe_its_ink_again():
    """expert option light_share=1, DART-style: one drawn stroke runs below the window while its labels
    press deeper; its row keeps its ink and the expert wipes it again before it leaves the region; the
    episode succeeds and every label is one to imitate. At 0 the expert draws nothing more."""
    from vitacbullet.tasks.whiteboard_erasing import F_MIN

    e = VitacEnv("whiteboard_erasing", expert=True, expert_options={"light_share": 1.0}, **SMALL)
    try:
        obs, info = e.reset(seed=1)
        region, stroke = e._expert.light
        assert (region, stroke) == (1, 0) and e._expert.f_light < F_MIN
        force, erased, light, gap = [], [], [], []
        for _ in range(e.max_steps):
            label = info["privileged"]["expert_action"]
            assert info["privileged"]["expert_action_valid"]
            run = e._expert._light_action  # what the env runs in place of this label, during the light stroke
            light.append(run is not None)
            gap.append(0.0 if run is None else float(np.abs(np.asarray(run) - label).max()))
            obs, _, term, trunc, info = e.step(label)
            p = info["privileged"]
            force.append(p["board_force"]), erased.append([p["erased_region_1"], p["erased_region_2"]])
            if term or trunc:
                break
        assert info["success"], info.get("failure")
        steps = np.flatnonzero(light)
        assert len(steps) > 10 and np.all(np.diff(steps) == 1), steps  # one press and wipe
        force, erased, gap = np.array(force), np.array(erased), np.array(gap)
        assert force[steps].max() < F_MIN and erased[steps[-1], region] == 0.0  # light: nothing erased
        assert (gap[steps] > 1e-3).mean() > 0.5  # once touching, the labels differ from what ran
        # the re-wipe: the region is finished after the light stroke, pressed inside the window
        done = int(np.argmax(erased[:, region] == 1.0))
        assert done > steps[-1] and force[steps[-1] + 1:done + 1].max() >= F_MIN
    finally:
        e.close()
    plain = VitacEnv("whiteboard_erasing", expert=True, expert_options={"light_share": 0.0}, **SMALL)
    try:
        plain.reset(seed=1)
        assert plain._expert.light is None and not hasattr(plain._expert, "executed")
    finally:
        plain.close()


def test_contact_summary_counts_touching_and_overshoot(tmp_path):
    import json

    from studies.contact_summary import contact_summary, main

    eps = [{"episode": k, "final": {"max_board_force": f, "erased_fraction": e}}
           for k, (f, e) in enumerate([(0.0, 0.0), (0.59, 0.0), (3.0, 0.5), (7.5, 1.0)])]
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"task": "whiteboard_erasing", "policy": "x", "seeds": [1, 2, 3, 4], "per_episode": eps}))
    row, = contact_summary([path])
    assert (row["never_touched"], row["touched"], row["touched_above_window"]) == (2, 2, 1)
    assert row["mean_erased_fraction"] == 0.375
    assert main([str(tmp_path / "missing.json")]) == 2
    (tmp_path / "other.json").write_text("{}")
    assert main([str(tmp_path / "other.json")]) == 2


def test_expert_never_pauses_after_the_grasp(env):
    """From lift-off to success the expert's commanded TCP target moves every control step.

    A pause (settling at a waypoint, dwelling after the press) is a state whose next action the
    observation cannot tell, which is where imitators stalled above the board (README, whiteboard).
    """
    obs, info = env.reset(seed=3)
    z0 = env.task.rig.c.getBasePositionAndOrientation(env.task.eraser)[0][2]
    lifted, prev, still = False, None, []
    for t in range(env.max_steps):
        obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
        target = env._expert.mover.target.copy()
        lifted = lifted or env.task.rig.c.getBasePositionAndOrientation(env.task.eraser)[0][2] > z0 + 0.02
        if lifted and prev is not None and np.linalg.norm(target - prev) < 1e-6:
            still.append(t)
        prev = target
        if term or trunc:
            break
    assert info["success"], f"the expert failed seed 3 ({info.get('failure')})"
    assert still == [], f"the commanded target stood still at steps {still[:10]}"


def test_the_ladder_reports_each_rung_against_the_one_below(tmp_path):
    import json

    from studies.whiteboard_ladder import ladder, main

    def results(name, finals, failures):
        eps = [{"episode": k, "failure": fl, "final": {"max_board_force": f, "erased_fraction": e}}
               for k, ((f, e), fl) in enumerate(zip(finals, failures))]
        ok = sum(fl is None for fl in failures)
        stage = {"successes": ok, "ci95": [0.0, 1.0]}
        path = tmp_path / name / "results.json"
        path.parent.mkdir()
        path.write_text(json.dumps({"task": "whiteboard_erasing", "policy": "vitacmotor", "seeds": [1, 2, 3],
                                    "per_episode": eps, "stages": {"whole_task": stage}, "failures": {}}))
        return path.parent

    low = results("low", [(11.0, 0.2), (7.0, 0.4), (2.0, 0.6)], ["excessive force", "timeout", "timeout"])
    high = results("high", [(3.0, 1.0), (5.0, 1.0), (6.5, 0.9)], [None, None, "timeout"])
    rows = ladder([("base", low), ("+ x", high)])
    assert (rows[0]["above_window"], rows[0]["excessive_force"], rows[1]["above_window"]) == (2, 1, 1)
    assert rows[0]["mean_erased_fraction"] == 0.4 and "vs_rung_below" not in rows[0]
    assert rows[1]["vs_rung_below"]["diff"] == pytest.approx(0.5667, abs=1e-4)
    assert main(["--out", str(tmp_path / "out" / "ladder"), f"base={low}", f"+ x={high}"]) == 0
    assert "| + x | 2/3" in (tmp_path / "out" / "ladder.md").read_text()
    assert (tmp_path / "out" / "ladder.png").stat().st_size > 0
    assert main(["--out", str(tmp_path / "o2"), "no-equals-sign"]) == 2
