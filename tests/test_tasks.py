"""The tube, lightbulb and pencil tasks: env API, expert success, failure reasons, object variation."""
import numpy as np
import pytest
import torch

from vitacbullet.envs.base import VitacEnv
from vitacbullet.errors import VitacError

SMALL = dict(camera_hw=(32, 32), tactile_hw=(30, 40))
TASKS = ("tube_collection", "lightbulb_insertion", "pencil_sharpening")

torch.set_num_threads(1)


def run(env, seed, steps=None, before=None, options=None):
    """Step the env with its expert until the episode ends; ``before(env)`` runs after reset."""
    obs, info = env.reset(seed=seed, options=options)
    if before is not None:
        before(env)
    n = 0
    while True:
        obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
        n += 1
        if term or trunc or (steps is not None and n >= steps):
            return obs, info, n


@pytest.mark.parametrize("task", TASKS)
def test_gymnasium_checker_passes(task):
    from gymnasium.utils.env_checker import check_env

    env = VitacEnv(task, **SMALL)
    try:
        check_env(env, skip_render_check=False)
    finally:
        env.close()


@pytest.mark.parametrize("task", TASKS)
def test_torchrl_specs_and_task_keys(task):
    from torchrl.envs import check_env_specs

    from vitacbullet.envs import make_env

    env = make_env(task, tmc=False, expert=True, **SMALL)
    try:
        check_env_specs(env)
        td = env.reset()
        for stage in env.task.stages:
            assert ("stage", stage) in td.keys(True)
        assert env.failures[1:-1] == env.task.failures  # "" first, "timeout" last
        assert td["pixels", "third"].dtype == torch.uint8
    finally:
        env.close()


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_scene(task):
    env = VitacEnv(task, **SMALL)
    try:
        a, ia = env.reset(seed=3)
        env.reset(seed=4)
        b, ib = env.reset(seed=3)
        c, ic = env.reset(seed=4)
    finally:
        env.close()
    assert np.array_equal(a["pixels"]["wrist"], b["pixels"]["wrist"])
    for k, v in ia["privileged"].items():
        assert np.array_equal(np.asarray(v), np.asarray(ib["privileged"][k])), k
    assert any(not np.array_equal(np.asarray(v), np.asarray(ic["privileged"][k])) for k, v in ia["privileged"].items())


@pytest.mark.parametrize("task,seed", [("tube_collection", 1), ("lightbulb_insertion", 2), ("pencil_sharpening", 3)])
def test_expert_completes_the_task(task, seed):
    env = VitacEnv(task, expert=True, **SMALL)
    try:
        _, info, n = run(env, seed)
        assert info["failure"] == "" and info["success"], (info["failure"], info["stage"])
        assert all(info["stage"].values()), info["stage"]
        assert 150 <= n <= env.task.max_steps
        c, t = env.rig.c, env.task
        if task == "lightbulb_insertion":  # it lights: the cameras see the bulb turn yellow
            from vitacbullet.tasks.lightbulb_insertion import LIT_RGBA

            assert np.allclose(c.getVisualShapeData(t.bulb)[0][7], LIT_RGBA)
        if task == "pencil_sharpening":  # the tip darkened
            from vitacbullet.tasks.pencil_sharpening import GRAPHITE

            tip_rgba = [s[7] for s in c.getVisualShapeData(t.pencil) if s[1] == 0][0]
            assert np.allclose(tip_rgba, GRAPHITE, atol=0.02)
        if task == "tube_collection":  # released standing in the rack, both holes passed
            bottom, top = t.tube_ends()
            assert top[2] - bottom[2] > 0.95 * t.obj["length"]
    finally:
        env.close()


def test_tube_pushed_onto_the_plate_breaks(monkeypatch):
    """A policy that misjudges the tube's pose in the hand by 2 cm and does not back off on contact."""
    import vitacbullet.tasks.tube_collection as tube

    monkeypatch.setattr(tube, "F_SEARCH", 1e9)
    env = VitacEnv("tube_collection", expert=True, **SMALL)

    def misjudge(env):
        env._expert.est_noise = np.array([0.02, 0.0, 0.0])

    try:
        _, info, _ = run(env, 1, before=misjudge)
        assert info["failure"] == "tube broken", info["failure"]
        assert not info["stage"]["insert_1st_hole"] and env.task.max_force > tube.F_BREAK
    finally:
        env.close()


def test_misaligned_bulb_jams(monkeypatch):
    """A policy that turns the bulb 25 degrees wrong and keeps pushing without a search."""
    import vitacbullet.tasks.lightbulb_insertion as bulb

    monkeypatch.setattr(bulb, "F_BACKOFF", 1e9)
    env = VitacEnv("lightbulb_insertion", expert=True, **SMALL)

    def misturn(env):
        env._expert.yaw_noise = np.radians(25)

    try:
        _, info, _ = run(env, 2, before=misturn)
        assert info["failure"] == "jammed", info["failure"]
        assert not info["stage"]["insert_light_on"] and not env.task.lit
        assert abs(env.task.yaw_error()) > np.radians(10)
    finally:
        env.close()


@pytest.mark.parametrize("shove,breaks", [(0.004, False), (0.02, True)])
def test_pencil_shoved_sideways(shove, breaks):
    """Once the tip is in the hole, a hand blind to the shear shoves sideways: 4 mm is taken up by the
    sharpener's spring mount (it yields, the lead holds); 20 mm drives it towards its stops and the lead
    snaps on the hole's wall."""
    from vitacbullet.tasks import pencil_sharpening as ps

    env = VitacEnv("pencil_sharpening", expert=True, **SMALL)
    try:
        obs, info = env.reset(seed=3)
        t = env.task
        while not (t.depth() > 0.012 and np.linalg.norm(t.ends()[0][:2] - t.hole_xy()) < 0.003):
            obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
            assert not (term or trunc)
        m = env._expert.mover
        m.pressing = True
        goal = m.target + np.array([shove, 0.0, -0.001])
        moved = 0.0
        for _ in range(40):
            m.target = goal
            obs, _, term, trunc, info = env.step(m._action(m.yaw, 0.0))
            moved = max(moved, float(np.linalg.norm(t.mount)))
            if term or trunc:
                break
        if breaks:
            assert info["failure"] == "pencil broken", info["failure"]
            assert np.linalg.norm(t.wall_vec[:2]) > ps.F_WALL_BREAK and moved > ps.MOUNT_TRAVEL / 2 and t.progress < 1.0
        else:
            assert not info["failure"], info["failure"]
            assert 0.001 < moved < ps.MOUNT_TRAVEL
    finally:
        env.close()


@pytest.mark.parametrize("seed", [1, 4])  # blades 3.1 mm above and 4.0 mm below their nominal height
def test_pencil_blade_height_needs_touch(seed):
    """The blade's height is hidden in the hole: the force-feedback expert sharpens on a blade far from
    its nominal height, the touch-blind expert (pressing to where the blade usually is) does not."""
    from vitacbullet.tasks import pencil_sharpening as ps

    outcomes = {}
    for expert in (True, "blind"):
        env = VitacEnv("pencil_sharpening", expert=expert, **SMALL)
        try:
            _, info, _ = run(env, seed)
            assert abs(env.task.blade_shift) > 0.6 * ps.BLADE_SPREAD
            outcomes[expert] = bool(info["stage"]["insert_sharpening"])
        finally:
            env.close()
    assert outcomes == {True: True, "blind": False}, outcomes


@pytest.mark.parametrize("seed", [0, 7])
def test_pencil_starts_in_the_hand_over_the_sharpener(seed):
    """Revision 3: the first frame has the pencil upright in both pads, its tip above the sharpener near
    the block's centre, and a hand that holds still keeps it there (friction carries it, not a pin)."""
    from vitacbullet.tasks import pencil_sharpening as ps

    env = VitacEnv("pencil_sharpening", **SMALL)
    try:
        obs, info = env.reset(seed=seed)
        t, c = env.task, env.rig.c
        p = info["privileged"]
        assert p["contact_left"] > 0 and p["contact_right"] > 0
        assert t.hold.cid is not None  # the orientation hold, made at reset
        pins = [i for i in (c.getConstraintUniqueId(k) for k in range(c.getNumConstraints()))
                if c.getConstraintInfo(i)[0] == t.pencil and c.getConstraintInfo(i)[2] == -1]
        assert not pins, "the pin that held the pencil while the pads closed must be gone"
        tip, top, _ = t.ends()
        lift = tip[2] - ps.SHARP_H
        assert 0.8 * ps.START_LIFT[0] < lift < ps.START_LIFT[1] + 0.005, lift
        assert np.all(np.abs(tip[:2] - t.sharp_xy) < ps.START_SPREAD + 0.002), tip[:2] - t.sharp_xy
        assert np.linalg.norm((top - tip)[:2]) < 0.1 * np.linalg.norm(top - tip)  # upright
        still = env.rig.arms[0].joint_positions().tolist() + [0.0]
        for _ in range(20):
            obs, _, term, trunc, info = env.step(np.asarray(still, np.float32))
        assert not (term or trunc) and not info["failure"]
        assert abs(t.ends()[0][2] - tip[2]) < 0.003  # not slipping down through the pads
    finally:
        env.close()


def test_pencil_sharpening_needs_force_and_alignment():
    """Touching the blade lightly does not sharpen: progress needs at least F_SHARP (a rare spike of the
    light press above it counts one step of the 30, hence the margin)."""
    from vitacbullet.tasks import pencil_sharpening as ps

    env = VitacEnv("pencil_sharpening", expert=True, **SMALL)

    def push_light(env):
        env._expert.f_target = 0.6 * ps.F_SHARP

    try:
        _, info, _ = run(env, 3, steps=120, before=push_light)
        assert env.task.blade_force > 0.3, "the expert should be pressing the blade by now"
        assert env.task.progress < 0.25 and not info["stage"]["insert_sharpening"]
    finally:
        env.close()


def test_pencil_progress_shows_as_shavings_and_the_expert_leaves_only_when_all_are_out():
    """Revision 4: the hidden sharpening progress shows to the cameras as shavings beside the sharpener,
    one patch per 1/SHAVINGS; the expert pulls out only once the last one is out, a cue a policy sees."""
    from vitacbullet.tasks import pencil_sharpening as ps

    env = VitacEnv("pencil_sharpening", expert=True, **SMALL)
    try:
        obs, info = env.reset(seed=3)
        t, c, seen, left_at = env.task, env.task.rig.c, [], None
        for n in range(env.max_steps):
            obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
            out = sum(c.getBasePositionAndOrientation(b)[0][2] > 0 for b in t.shavings)
            assert out == t.shavings_shown() == (ps.SHAVINGS if t.progress >= 1 else int(t.progress * ps.SHAVINGS + 1e-9))
            seen.append(out)
            if left_at is None and t.progress > 0 and t.depth() < 0:  # the tip came back out of the hole
                left_at = n
            if term or trunc:
                break
        assert info["success"], info["failure"]
        assert seen == sorted(seen) and seen[-1] == ps.SHAVINGS
        assert seen[left_at] == ps.SHAVINGS, "the expert left before the last shavings were out"
    finally:
        env.close()


@pytest.mark.parametrize("task,body", [("tube_collection", "tube"), ("lightbulb_insertion", "bulb"),
                                       ("pencil_sharpening", "pencil")])
def test_object_variation_changes_the_object(task, body):
    env = VitacEnv(task, **SMALL)
    try:
        obs0, _ = env.reset(seed=5, options={"variation": "none"})
        t = env.task
        base = dict(t.obj)
        rgba0 = env.rig.c.getVisualShapeData(getattr(t, body))[0][7]
        obs1, _ = env.reset(seed=5, options={"variation": "object"})
        rgba1 = env.rig.c.getVisualShapeData(getattr(t, body))[0][7]
    finally:
        env.close()
    assert not np.allclose(rgba0, rgba1), "the object's colour should change"
    size_keys = [k for k in ("radius", "height", "length") if k in base]
    assert any(abs(base[k] - t.obj[k]) > 1e-4 for k in size_keys), "its size should change too"
    assert not np.array_equal(obs0["pixels"]["wrist"], obs1["pixels"]["wrist"]) or \
        not np.array_equal(obs0["pixels"]["third"], obs1["pixels"]["third"])


def test_tube_is_pale_and_cylinder_variation_opaque():
    from vitacbullet.tasks.tube_collection import CYLINDER, RACK_RGBA, TUBE

    # "transparent": TinyRenderer ignores alpha, so the tube is drawn nearly in the rack's colour
    assert np.abs(np.array(TUBE["rgba"][:3]) - RACK_RGBA[:3]).max() < 0.1
    assert np.abs(np.array(CYLINDER["rgba"][:3]) - RACK_RGBA[:3]).max() > 0.4
    assert CYLINDER["radius"] > TUBE["radius"]


def test_expert_tolerance_probe_restores_constants():
    from vitacbullet.diagnostics.expert_tolerance import expert_tolerance
    from vitacbullet.errors import VitacError
    import vitacbullet.tasks.whiteboard_erasing as wb

    k0 = wb.BOARD_K
    out = expert_tolerance("whiteboard_erasing", [0.0, 0.01], episodes=1, constants={"BOARD_K": 500}, max_steps=8)
    assert [r["noise_rad"] for r in out["results"]] == [0.0, 0.01]
    assert all(r["episodes"] == 1 and r["successes"] + sum(r["failures"].values()) == 1 for r in out["results"])
    assert out["results"][0]["failures"] == {"timeout": 1}  # 8 steps end in a timeout, whatever the noise
    assert wb.BOARD_K == k0  # the override is undone
    assert out["results"][0]["stages"] == {"grasp_eraser": 0, "first_erase": 0, "second_erase": 0, "whole_task": 0}
    blind = expert_tolerance("whiteboard_erasing", [0.0], episodes=1, max_steps=8, blind=True)
    assert blind["blind"] and not out["blind"] and blind["results"][0]["episodes"] == 1
    with pytest.raises(VitacError, match="no constant 'BOARD_Q'"):
        expert_tolerance("whiteboard_erasing", [0.0], episodes=1, constants={"BOARD_Q": 1})
    with pytest.raises(VitacError, match="not a number"):
        expert_tolerance("whiteboard_erasing", [0.0], episodes=1, constants={"REGIONS": 1})


def test_failure_counts_tallies_reasons_only():
    from vitacbullet.tasks import failure_counts, failure_names

    recs = [{"failure": f} for f in ("", "timeout", "dropped eraser", "timeout", "")]
    assert failure_counts(recs) == {"timeout": 2, "dropped eraser": 1}
    assert failure_counts(iter(recs)) == failure_counts(recs)  # generators too (demo recording passes one)
    assert failure_names("whiteboard_erasing") == ("", "excessive force", "dropped eraser", "timeout")


def test_bulb_and_socket_yaws_stay_in_range_and_the_key_stripes_are_visual_only():
    """The socket's yaw within YAW_RANGE (the turn never wraps around), the bulb's within BULB_YAW_RANGE
    (revision 4: the turn is the socket's yaw alone), and the socket's key stripe and tongue have no
    collision shape, so touch senses what it did before they were added."""
    import vitacbullet.tasks.lightbulb_insertion as bulb

    env = VitacEnv("lightbulb_insertion", camera_hw=(16, 16), tactile_hw=(18, 24))
    try:
        turns = []
        for seed in range(8):
            _, info = env.reset(seed=seed)
            t = env.task
            assert abs(t.socket_yaw) <= bulb.YAW_RANGE and abs(t.plug_pose()[1]) <= bulb.BULB_YAW_RANGE + 0.02
            turns.append(float(info["privileged"]["yaw_error"]))
            assert np.isclose(turns[-1], t.plug_pose()[1] - t.socket_yaw, atol=1e-5)  # the socket decides it
            for body in (t.socket_key, t.tongue):
                assert env.rig.c.getCollisionShapeData(body, -1) == ()
        assert max(abs(x) for x in turns) <= 2 * bulb.YAW_RANGE + 0.02 and np.std(turns) > np.radians(10)
    finally:
        env.close()


def test_wrist_trace_turns_in_the_sense_of_the_turn_needed():
    """The wrist trace reads the last joint; its turn in world yaw must be the bulb's, so that a policy
    turning as needed scores +1 (until session 17 the joint's own sign was compared: the expert scored -1)."""
    from studies.bulb_yaw import WRIST_JOINT, tool_yaw_turn_deg

    env = VitacEnv("lightbulb_insertion", expert=True, **SMALL)
    start = {}

    def note(env):
        start.update(yaw=env.task.plug_pose()[1], turn=-env.task.yaw_error(),
                     wrist=float(env.task.arm.joint_positions()[WRIST_JOINT]))

    try:
        obs, info, _ = run(env, 2, before=note)
        made = tool_yaw_turn_deg([start["wrist"], float(obs["proprio"][WRIST_JOINT])])[-1]
        bulb = np.degrees(env.task.plug_pose()[1] - start["yaw"])
    finally:
        env.close()
    assert info["success"] and abs(np.degrees(start["turn"])) > 5, start
    assert abs(made - bulb) < 5 and np.sign(made) == np.sign(start["turn"]), (made, bulb, start)


def test_bulb_yaw_analysis_tells_a_turning_policy_from_a_blind_one(tmp_path):
    """Episodes that end aligned made exactly the turn each needed (correlation 1); a policy that turns
    every bulb by the same angle shows no correlation, whatever its initial errors."""
    import json

    from studies.bulb_yaw import bulb_yaw, circular_correlation, initial_yaw_errors, main
    from vitacbullet.tasks.lightbulb_insertion import LightbulbInsertion

    seeds = [11, 12, 13, 14]
    start = initial_yaw_errors("lightbulb_insertion", seeds)
    assert len(set(round(s) for s in start)) == 4  # the scenes differ: a real test of the turn

    def write(name, final_deg):
        eps = [{"episode": k, "final": {"yaw_error": float(np.radians(f))}, "failure": "jammed" if k == 3 else None}
               for k, f in enumerate(final_deg)]
        p = tmp_path / name
        p.write_text(json.dumps({"task": "lightbulb_insertion", "task_revision": LightbulbInsertion.revision,
                                 "policy": name, "seeds": seeds, "per_episode": eps}))
        return p

    aligned, = bulb_yaw([write("aligned.json", [0.0, 1.0, -1.0, 0.5])])
    assert aligned["final_within_tolerance"] == 4 and aligned["turn_correlation"] > 0.99
    same = [((s + 40.0 + 180.0) % 360.0) - 180.0 for s in start]  # every bulb turned by the same +40 deg
    blind, = bulb_yaw([write("blind.json", same)])
    assert blind["turn_made_deg"] == [40] * 4 and not blind["turn_correlation"] > 0.5
    assert aligned["jammed_abs_yaw_deg"] == [0.5] and blind["jammed_abs_yaw_deg"] == [round(abs(same[3]), 1)]
    a = np.random.default_rng(0).uniform(-180, 180, 50)
    assert circular_correlation(a, a + 25.0) > 0.999
    (tmp_path / "wb.json").write_text(json.dumps({"task": "whiteboard_erasing", "seeds": [1], "per_episode": [{"episode": 0, "final": {}}]}))
    assert main([str(tmp_path / "wb.json")]) == 2
    old = json.loads(write("old.json", [0.0] * 4).read_text())
    old.pop("task_revision")  # an evaluation of the first scene: its seeds make other scenes now
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert main([str(tmp_path / "old.json")]) == 2
    assert main([]) == 2


def test_off_fit_demos_meet_the_socket_off_the_fit_and_recover():
    """off_fit_share=1: the expert's first turn is 6-25 degrees off, so the plug lands on the socket's top
    outside the fit; it backs off, turns to its ordinary estimate and still lights the bulb. A share below 1
    leaves the episodes it does not pick exactly as the default expert plays them (no draw of theirs moved)."""
    from vitacbullet.tasks.lightbulb_insertion import ALIGN_YAW_DEG, OFF_FIT_DEG

    env = VitacEnv("lightbulb_insertion", expert=True, expert_options={"off_fit_share": 1.0}, **SMALL)
    obs, info = env.reset(seed=0)
    assert OFF_FIT_DEG[0] <= abs(np.degrees(env._expert.misjudge)) <= OFF_FIT_DEG[1]
    met = None
    for _ in range(env.max_steps):
        obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
        if met is None and env.task.force > 0.3:
            met = abs(np.degrees(env.task.yaw_error()))
        if term or trunc:
            break
    assert met is not None and met > ALIGN_YAW_DEG + 1  # it really arrived off the fit
    assert info["success"] and env._expert.misjudge == 0.0  # ... and recovered

    plain = VitacEnv("lightbulb_insertion", expert=True, **SMALL)
    half = VitacEnv("lightbulb_insertion", expert=True, expert_options={"off_fit_share": 0.5}, **SMALL)
    seed = next(s for s in range(20) if half.reset(seed=s) and half._expert.misjudge == 0.0)
    _, a = plain.reset(seed=seed)
    _, b = half.reset(seed=seed)
    for _ in range(60):
        assert np.array_equal(a["privileged"]["expert_action"], b["privileged"]["expert_action"])
        a = plain.step(a["privileged"]["expert_action"])[-1]
        b = half.step(b["privileged"]["expert_action"])[-1]


def test_dart_off_fit_demos_label_the_right_turn_while_executing_the_miss():
    """off_fit_dart=1: the plug still meets the socket off the fit, but the labelled wrist target is the
    expert's right turn; the executed wrist differs from it by the miss (the label is what the dataset
    keeps), until the expert backs off and the miss unwinds; the bulb is lit."""
    from studies.bulb_yaw import WRIST_JOINT
    from vitacbullet.tasks.lightbulb_insertion import ALIGN_YAW_DEG

    env = VitacEnv("lightbulb_insertion", expert=True, expert_options={"off_fit_share": 1.0, "off_fit_dart": 1}, **SMALL)
    obs, info = env.reset(seed=0)
    miss = env._expert.misjudge
    gap = None
    for _ in range(env.max_steps):
        label = info["privileged"]["expert_action"]
        obs, _, term, trunc, info = env.step(label)
        if gap is None and env.task.force > 0.3:
            met = abs(np.degrees(env.task.yaw_error()))
            gap = label[WRIST_JOINT] - obs["proprio"][WRIST_JOINT]  # label minus executed joint
        if term or trunc:
            break
    assert met > ALIGN_YAW_DEG + 1 and gap == pytest.approx(miss, abs=np.radians(2))  # world yaw = -joint
    assert info["success"] and env._expert.offset == 0.0
    with pytest.raises(VitacError, match="must be an integer in"):
        VitacEnv("lightbulb_insertion", expert=True, expert_options={"off_fit_dart": 0.5}, **SMALL)


def test_socket_contacts_counts_arrivals_and_back_offs(tiny_demos):
    """Episode 0 meets the socket 1 degree off and goes straight in; episode 1 lands 10 degrees off and
    is pushed back twice (force above F_BACKOFF, plug not in) before it goes in. A whiteboard dataset is
    refused by name."""
    from studies.bulb_yaw import demo_contacts, socket_contacts
    from vitacbullet.errors import VitacError

    episode = [0] * 6 + [1] * 8
    force = [0, 0, 0.5, 1.0, 1.0, 3.0] + [0, 0.5, 2.0, 0.2, 2.0, 2.0, 0.5, 3.0]
    depth = [-0.01, -0.005, 0.0, 0.004, 0.01, 0.012] + [-0.01, 0.0, 0.0, -0.001, 0.0, 0.0, 0.005, 0.012]
    yaw = np.radians([1.0] * 6 + [10.0] * 8)
    r = socket_contacts(episode, force, depth, yaw)
    a, b = r["per_episode"]
    assert (a["arrival_yaw_deg"], a["back_offs"], a["blocked_frames"]) == (1.0, 0, 0)
    assert (b["arrival_yaw_deg"], b["back_offs"], b["blocked_frames"]) == (10.0, 2, 3)
    assert r["arrived_outside_fit"] == 1 and r["with_back_off"] == 1 and r["blocked_fraction_of_frames"] == round(3 / 14, 4)
    assert (a["lifted_after_block"], b["lifted_after_block"], r["lifted_after_block"]) == (False, True, 1)
    # a policy's jam: blocked, then pressing on (or only easing off without coming free) never backs off
    jam = socket_contacts([0] * 5, [0.5, 2.0, 4.0, 6.5, 0.8], [0.0, 0.0005, 0.0005, 0.0006, -0.0008], np.radians([12.0] * 5))
    assert jam["per_episode"][0]["lifted_after_block"] is False and jam["with_back_off"] == 1
    with pytest.raises(VitacError, match="not a lightbulb_insertion demo dataset"):
        demo_contacts(tiny_demos[0])


def test_bulb_wrist_trace_replays_the_evaluation_episodes(tiny_demos, tiny_checkpoint, tmp_path):
    """--trace must re-run exactly the episodes `vitacbullet eval` ran (same seeds, same policy noise):
    its steps and final yaw errors equal the evaluation's. The policy is a two-step one trained on the
    tiny demos relabelled as lightbulb data (the observation layout is the same), enough to drive it."""
    import shutil

    from vitacbullet.evaluation.rollout import evaluate
    from vitacbullet.training.loop import train
    from studies.bulb_yaw import wrist_trace
    from vitacbullet.errors import VitacError
    from vitacbullet.io import read_json, write_json_atomic
    from vitacbullet.tasks.lightbulb_insertion import LightbulbInsertion

    data = tmp_path / "bulb_demos"
    shutil.copytree(tiny_demos[0], data)
    meta = read_json(data / "meta.json")
    meta.update(task="lightbulb_insertion", task_revision=LightbulbInsertion.revision)
    write_json_atomic(data / "meta.json", meta)
    run = tmp_path / "dp"
    train("dp", data, run, preset="tiny", steps=2, progress=False)  # DP: its noise is seeded per episode
    ev = evaluate(run, 3, tmp_path / "eval", max_steps=12, progress=False)
    tr = wrist_trace(run, 3, every=4, max_steps=12)
    # this untrained policy drops the bulb early in some episodes: the replay must end them there too
    steps = [e["steps"] for e in ev["per_episode"]]
    assert [e["steps"] for e in tr["per_episode"]] == steps and min(steps) < 12 == max(steps)
    for t, e in zip(tr["per_episode"], ev["per_episode"]):
        assert t["final_yaw_error_deg"] == pytest.approx(np.degrees(e["final"]["yaw_error"]), abs=0.06)
        assert len(t["wrist_deg_every_4"]) == -(-t["steps"] // 4) and t["wrist_deg_every_4"][0] == 0
        assert t["lifted_after_block"] is False and t["blocked_frames"] == 0  # 12 steps: nowhere near the socket
    assert tr["contacts"]["episodes"] == 3 and tr["contacts"]["touched"] == 0
    assert tr["failures"] == ev["failures"] and tr["stages"] == {k: v["successes"] for k, v in ev["stages"].items()}
    with pytest.raises(VitacError, match="needs a lightbulb_insertion checkpoint"):
        wrist_trace(tiny_checkpoint, 1)  # a whiteboard checkpoint


def test_funnel_slopes_into_the_hole():
    """Rays straight down hit the chamfer's 45-degree slope (height falls 1:1 towards the hole, on all
    four sides) and pass through the hole itself."""
    import pybullet as p
    from pybullet_utils import bullet_client

    from vitacbullet.tasks.scene_utils import boxes_body, funnel

    gap, depth, top = 0.005, 0.005, 0.04
    c = bullet_client.BulletClient(connection_mode=p.DIRECT)
    try:
        boxes_body(c, funnel(gap, depth, top, offset=(0.01, 0.0)), (1, 0, 0, 1), (0, 0, 0))
        # a quarter and half way up the slope (Bullet's ray cast against a thin tilted box is off by up
        # to 1.7 mm near the box's upper end, so the test stays below it)
        for u in (0.25, 0.5):
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                r = gap + u * depth
                hit = c.rayTest([0.01 + dx * r, dy * r, top + 0.01], [0.01 + dx * r, dy * r, 0.0])[0]
                assert hit[0] >= 0 and abs(hit[3][2] - (top - depth + u * depth)) < 2e-4, (u, dx, dy, hit)
        assert c.rayTest([0.01 + 0.8 * gap, 0.0, top + 0.01], [0.01 + 0.8 * gap, 0.0, 0.0])[0][0] == -1
    finally:
        c.disconnect()


def test_spring_mount_pulls_back_and_stops():
    """The sprung sharpener yields sideways like a spring (force = stiffness x displacement) up to its
    travel, where the stop takes over, and returns to rest when let go."""
    import pybullet as p
    from pybullet_utils import bullet_client

    from vitacbullet.tasks.scene_utils import spring_mount, sprung_body

    k, travel = 150.0, 0.01
    c = bullet_client.BulletClient(connection_mode=p.DIRECT)
    try:
        c.setTimeStep(1 / 240)
        uid = sprung_body(c, [([((0.02, 0.02, 0.02), (0, 0, 0.02))], (1, 0, 0, 1))], (0, 0, 0))

        def settle(push, steps=1200):
            for _ in range(steps):
                q = spring_mount(c, uid, k, 10.0, travel)
                c.applyExternalForce(uid, 1, [push, 0, 0], [0, 0, 0.02], c.LINK_FRAME)
                c.stepSimulation()
            return q
        assert abs(settle(0.75)[0] - 0.75 / k) < 3e-4  # 0.75 N: 5 mm
        assert travel < settle(5.0)[0] < travel + 0.002  # 5 N would be 33 mm: held at the stop
        assert abs(settle(0.0)[0]) < 3e-4
    finally:
        c.disconnect()


def test_pencil_trace_names_the_furthest_stage():
    """The pencil trace's stage of an episode is the furthest one its per-step record reached."""
    from studies.pencil_trace import furthest_stage

    T = 6
    hole = np.tile([0.45, 0.0, 0.045, 0.0], (T, 1))
    held, lifted = np.ones(T, bool), np.tile([0.30, -0.18, 0.1], (T, 1))

    def at(xy, z):
        return np.tile([*xy, z], (T, 1))

    zero = np.zeros(T)
    over, inside = at((0.452, 0.0), 0.05), at((0.451, 0.0), 0.03)
    assert furthest_stage(~held, lifted, hole, zero, zero) == "no grasp"
    assert furthest_stage(held, lifted, hole, zero, zero) == "not at the hole"
    assert furthest_stage(held, over, hole, zero, zero) == "not in the hole"
    assert furthest_stage(held, np.vstack([lifted[:1] * [1, 1, 0.05], over[1:]]), hole, zero, zero) == \
        "not in the hole"  # low in its cup at the start is not in the sharpener's hole
    assert furthest_stage(held, inside, hole, zero, zero) == "not on the blade"
    assert furthest_stage(held, inside, hole, np.full(T, 1.0), zero) == "too light"
    assert furthest_stage(held, inside, hole, np.full(T, 9.0), zero) == "too hard"
    assert furthest_stage(held, inside, hole, np.full(T, 3.0), np.full(T, 0.5)) == "in the window"
    assert furthest_stage(held, inside, hole, np.full(T, 3.0), np.linspace(0, 1, T)) == "sharpened"
    # the episode's own flag decides where it is known (float32 progress rounds 0.99999... up to 1.0)
    assert furthest_stage(held, inside, hole, np.full(T, 3.0), np.linspace(0, 1, T), sharpened=False) == "in the window"


def test_pencil_trace_aim_follows_the_hole_or_not(tmp_path):
    """The aim is the held tip's lowest point near the hole; its slope on the holes is 1 for a policy that
    goes where the hole is and 0 for one that goes to one place whatever the scene."""
    from studies.pencil_trace import aim, aim_follows_hole

    hole = np.tile([0.45, 0.01, 0.045, 0.0], (3, 1))
    tip = np.array([[0.30, -0.18, 0.10], [0.452, 0.012, 0.05], [0.46, 0.0, 0.08]])
    assert np.allclose(aim(np.ones(3, bool), tip, hole), [0.452, 0.012])  # the lowest of the near steps
    assert aim(np.array([True, False, False]), tip, hole) is None  # never near while held
    holes = [np.array([0.44 + 0.005 * i, -0.01 + 0.004 * ((i * 7) % 5)]) for i in range(6)]
    follows = aim_follows_hole(holes + [holes[0]], [h + 0.002 for h in holes] + [None])  # None: never aimed
    assert follows["episodes"] == 6 and follows["x"]["slope"] == 1.0 and follows["y"]["r"] == 1.0
    assert follows["x"]["aim_error_mm"] == 2.0
    blind = aim_follows_hole(holes, [np.array([0.45, 0.0]) + 0.0001 * (i % 2) for i in range(6)])
    assert abs(blind["x"]["slope"]) < 0.05 and blind["x"]["hole_sd_mm"] > 5
    assert aim_follows_hole(holes[:2], holes[:2])["x"]["slope"] is None  # too few episodes
    from studies.pencil_trace import aim_follows_start

    starts = [h + np.array([0.003, -0.002]) for h in holes]  # each start 3 / 2 mm off its hole
    down = aim_follows_start(starts, [st.copy() for st in starts], holes)  # straight down from the start
    assert down["x"]["slope"] == 1.0 and down["x"]["moved_sideways_mm"] == 0.0
    assert down["x"]["straight_down_error_mm"] == 3.0 and down["y"]["straight_down_error_mm"] == 2.0
    fixed = aim_follows_start(starts, [np.array([0.45, 0.0])] * 6, holes)  # one place whatever the start
    assert fixed["y"]["slope"] == 0.0 and fixed["y"]["moved_sideways_mm"] > 3
    from studies.pencil_trace import main
    from vitacbullet.data.synthetic import write_synthetic_dataset

    other = write_synthetic_dataset(tmp_path / "other", episodes=2, steps=4)  # not pencil demos: one-line error
    assert main([str(other), "--demos"]) == 2


def test_pencil_trace_counts_commands_that_let_go():
    """A release command is a held, unsharpened pencil whose gripper target is wider than the fingers'
    opening on it; a command inside the pencil's width, one while not held, or one after sharpening is not."""
    from studies.pencil_trace import grip_summary, release_commands

    contact = np.array([True, True, True, False, True])
    commanded = np.array([0.0, 0.004, 0.001, 0.01, 0.004])
    opening = np.full(5, 0.0027)
    progress = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    release = release_commands(contact, commanded, opening, progress)
    assert release.tolist() == [False, True, False, False, False]
    assert grip_summary(contact, commanded, opening, progress) == {"release_commands": 1, "first_release_step": 1,
                                                                   "max_command_while_held_mm": 4.0}
    assert grip_summary(contact, np.zeros(5), opening, progress)[
        "first_release_step"] is None  # the demos' expert: closed until it puts the pencil away
