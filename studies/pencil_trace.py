"""Where does an evaluated pencil policy lose the pencil? Each episode's furthest stage, step by step.

Re-runs a pencil_sharpening checkpoint's first N evaluation episodes (``evaluate`` itself: the same
seeds and policy noise as ``vitacbullet eval``, nominal conditions) with a hook that records the
privileged state every step: the pads' contact, the pencil tip against the sharpener's hole, the
blade force and the sharpening progress. Each episode gets the furthest of these stages it reached,
in the task's order:

    no grasp          the pads never held the pencil with its tip 2 cm above the table (revision 3
                      starts with it held, so there only a pencil let go at the first step)
    not at the hole   held, but the tip never came within the mouth of the hole's chamfer
    not in the hole   over the hole, but the tip never went past the chamfer into the hole
    not on the blade  in the hole, but never pressed the blade (under 0.3 N)
    too light         pressed the blade, never with F_SHARP
    too hard          reached F_SHARP only above F_SHARP_MAX (the blade jams: no progress)
    in the window     pressed inside the window but was not sharpened (too short, or the walls' push)
    sharpened         sharpening done

Does the policy aim at the hole it sees? Each episode also records the hole's position and the
policy's ``aim``: where the held tip went lowest within ``AIM_RADIUS`` of the hole, its attempt to
go in. ``aim_follows_hole`` regresses the aims on the holes across episodes, per axis: a slope near 1
means the policy places the pencil where this episode's hole is; near 0, at one place whatever the
scene (as the bulb policies made one turn in every episode), so the frames' cue is not being used.
``aim_follows_start`` regresses them on where the held tip started (revision 3 starts it over the
sharpener): slope 1 is going straight down, 0 is going to one place whatever the start; its
``straight_down_error_mm`` is the aim error going straight down would have had.

``--demos`` scores a demo dataset's expert the same way (its reference: a slope of 1).

Does the policy keep its grip? ``release_commands``: the steps, while both pads hold the pencil and before
it is sharpened, at which the gripper command (a target opening) is wider than the fingers' opening on the
pencil, so the fingers are told to let go of it. The demos' expert commands 0 mm (closed) until it puts
the pencil away, so a demo dataset counts none; every such step of a policy's is a chance to drop it.

    python -m studies.pencil_trace RUN [--episodes 15] [--out F.json]
    python -m studies.pencil_trace DATA --demos [--out F.json]
"""
from __future__ import annotations

import argparse
import tempfile
from collections import defaultdict

import numpy as np

from vitacbullet.data.dataset import load_dataset
from vitacbullet.diagnostics import print_json
from vitacbullet.errors import VitacError, run_script
from vitacbullet.evaluation.rollout import evaluate
from vitacbullet.schema import ARM_DOF
from vitacbullet.tasks.pencil_sharpening import F_SHARP, F_SHARP_MAX, FUNNEL, HOLE, PENCIL
from vitacbullet.training.checkpoint import read_config, resolve_checkpoint

AIM_RADIUS = 0.03  # m: how near the hole a held tip counts as going for it
GRIPPER = ARM_DOF  # the gripper's index in the action (its target opening) and in the proprio (its opening)
STAGES = ("no grasp", "not at the hole", "not in the hole", "not on the blade", "too light", "too hard",
          "in the window", "sharpened")


def release_commands(contact, commanded, opening, progress) -> np.ndarray:
    """Per step: both pads hold the pencil (``contact``), it is not sharpened yet (``progress`` < 1), and
    the gripper's ``commanded`` opening is wider than its ``opening`` on the pencil (both in m): the
    command lets go of an unsharpened pencil."""
    return (np.asarray(contact, bool) & (np.asarray(progress, float) < 1.0)
            & (np.asarray(commanded, float) > np.asarray(opening, float)))


def grip_summary(contact, commanded, opening, progress) -> dict:
    """One episode's ``release_commands`` (count, first step) and its widest command while held, in mm."""
    held = np.asarray(contact, bool)
    steps = np.flatnonzero(release_commands(contact, commanded, opening, progress))
    return {"release_commands": int(len(steps)), "first_release_step": int(steps[0]) if len(steps) else None,
            "max_command_while_held_mm": round(1000 * float(np.asarray(commanded)[held].max()), 2) if held.any() else None}


def tip_to_hole(tip, hole):
    """Per step: the tip's horizontal distance from the hole's centre and its depth below the hole's top."""
    tip, hole = np.asarray(tip, float), np.asarray(hole, float)
    return np.linalg.norm(tip[:, :2] - hole[:, :2], axis=1), hole[:, 2] - tip[:, 2]


def both_pads(record) -> np.ndarray:
    """Per step: both pads touch the pencil, from a record holding ``contact_left`` and ``contact_right``."""
    return (np.asarray(record["contact_left"]) > 0) & (np.asarray(record["contact_right"]) > 0)


def held(contact, tip):
    """Per step: the pads hold the pencil with its tip over 2 cm above the table."""
    return np.asarray(contact, bool) & (np.asarray(tip, float)[:, 2] > 0.02)


def furthest_stage(contact, tip, hole, blade, progress, sharpened: bool | None = None) -> str:
    """The furthest stage of one episode from its per-step arrays: ``contact`` (both pads, bool),
    ``tip`` (T, 3) pencil tip, ``hole`` (T, 4) hole x, y, top height, yaw, ``blade`` (T,) N,
    ``progress`` (T,) in [0, 1]. ``sharpened``: the episode's own insert_sharpening flag, where known; it
    decides, because the recorded progress is float32: the task's 30th step of 1/30 sums to 0.99999...,
    short of its 1.0 (a 31st qualifying step completes it), which float32 rounds up to 1.0."""
    contact, tip, hole = np.asarray(contact, bool), np.asarray(tip, float), np.asarray(hole, float)
    blade, progress = np.asarray(blade, float), np.asarray(progress, float)
    if (progress.max(initial=0.0) >= 1.0) if sharpened is None else sharpened:
        return "sharpened"
    lifted = held(contact, tip)
    if not lifted.any():
        return "no grasp"
    off, depth = tip_to_hole(tip, hole)
    if not (lifted & (off < HOLE + FUNNEL - PENCIL["half"])).any():  # the whole tip within the chamfer's mouth
        return "not at the hole"
    if not ((off < HOLE) & (depth > FUNNEL + 0.002)).any():  # past the chamfer, over the hole (not the cup)
        return "not in the hole"
    if blade.max(initial=0.0) < 0.3:
        return "not on the blade"
    if blade.max() < F_SHARP:
        return "too light"
    if not ((blade >= F_SHARP) & (blade <= F_SHARP_MAX)).any():
        return "too hard"
    return "in the window"


def aim(lifted, tip, hole):
    """The held tip's (x, y) at its lowest point within AIM_RADIUS of the hole, or None if it never came;
    ``lifted`` is ``held``'s per-step mask."""
    lifted, tip, hole = np.asarray(lifted, bool), np.asarray(tip, float), np.asarray(hole, float)
    near = lifted & (tip_to_hole(tip, hole)[0] < AIM_RADIUS)
    if not near.any():
        return None
    i = np.flatnonzero(near)[np.argmin(tip[near, 2])]
    return tip[i, :2]


def hole_and_aim(contact, tip, hole):
    """One episode's hole position at rest (its first step, before anything touches it) and its aim."""
    hole = np.asarray(hole, float)
    return hole[0, :2], aim(held(contact, tip), tip, hole)


def _aims_on(refs, aims, ref: str, error: str) -> dict:
    """Per axis, the least-squares slope and Pearson r of the aims on reference positions across episodes
    (None where fewer than 3 episodes aimed or the references do not vary), the references' spread and the
    mean |aim - reference| (under ``error``)."""
    pairs = [(h, a) for h, a in zip(refs, aims) if a is not None]
    out = {"episodes": len(pairs)}
    for i, axis in enumerate("xy"):
        h = np.array([p[0][i] for p in pairs], float)
        a = np.array([p[1][i] for p in pairs], float)
        ok = len(pairs) >= 3 and h.std() > 0
        slope = float(np.polyfit(h, a, 1)[0]) if ok else None
        r = float(np.corrcoef(h, a)[0, 1]) if ok and a.std() > 0 else None
        out[axis] = {"slope": None if slope is None else round(slope, 2), "r": None if r is None else round(r, 2),
                     f"{ref}_sd_mm": round(1000 * float(h.std()), 1) if len(h) else None,
                     error: round(1000 * float(np.abs(a - h).mean()), 1) if len(h) else None}
    return out


def aim_follows_hole(holes, aims) -> dict:
    """Per axis, the slope and r of the aims on the holes across episodes (slope 1: goes where this
    episode's hole is), the holes' spread and the mean aim error."""
    return _aims_on(holes, aims, "hole", "aim_error_mm")


def aim_follows_start(starts, aims, holes) -> dict:
    """Per axis, the slope and r of the aims on where the held tip started (revision 3 starts it over the
    sharpener: slope 1 is going straight down from there, 0 is going to one place whatever the start),
    the mean sideways move, and ``straight_down_error_mm``: the aim error that going straight down would
    have had (|start - hole|), to set against ``aim_follows_hole``'s."""
    out = _aims_on(starts, aims, "start", "moved_sideways_mm")
    pairs = [(s, h) for s, h, a in zip(starts, holes, aims) if a is not None]
    for i, axis in enumerate("xy"):
        d = [abs(s[i] - h[i]) for s, h in pairs]
        out[axis]["straight_down_error_mm"] = round(1000 * float(np.mean(d)), 1) if d else None
    return out


def demo_aims(data) -> dict:
    """``aim_follows_hole`` of the expert's episodes in a pencil demo dataset."""
    td, meta = load_dataset(data)
    if meta.get("task") != "pencil_sharpening":
        raise VitacError(f"{data} holds {meta.get('task')!r} demos; --demos needs a pencil_sharpening dataset")
    p = {k: td.get(("privileged", k)).numpy()
         for k in ("contact_left", "contact_right", "pencil_tip", "hole_pose", "sharpen_progress")}
    contact, episode = both_pads(p), td["episode"].numpy()
    commanded, opening = td["action"][..., GRIPPER].numpy(), td["proprio"][..., GRIPPER].numpy()
    masks = [episode == e for e in np.unique(episode)]
    pairs = [hole_and_aim(contact[m], p["pencil_tip"][m], p["hole_pose"][m]) for m in masks]
    holes, aims = [h for h, _ in pairs], [a for _, a in pairs]
    grips = [grip_summary(contact[m], commanded[m], opening[m], p["sharpen_progress"][m]) for m in masks]
    return {"data": str(data), "episodes": len(holes), "aim_follows_hole": aim_follows_hole(holes, aims),
            **_grip_totals(grips)}


def _grip_totals(grips) -> dict:
    return {"episodes_with_release_commands": sum(g["release_commands"] > 0 for g in grips),
            "release_commands_per_episode": round(float(np.mean([g["release_commands"] for g in grips])), 2)
            if grips else None}


def pencil_trace(checkpoint, episodes: int = 15, max_steps: int | None = None) -> dict:
    task = read_config(resolve_checkpoint(checkpoint)).get("task")  # the config only: evaluate loads the policy
    if task != "pencil_sharpening":
        raise VitacError(f"{checkpoint} was trained on {task!r}; pencil_trace needs a pencil_sharpening checkpoint")
    keys = ("contact_left", "contact_right", "pencil_tip", "hole_pose", "blade_force", "sharpen_progress")
    trace = defaultdict(lambda: defaultdict(list))

    def observe(k, row):
        for key in keys:
            trace[k][key].append(np.asarray(row["privileged", key], dtype=float))
        trace[k]["commanded"].append(float(row["action"][GRIPPER]))
        trace[k]["opening"].append(float(row["proprio"][GRIPPER]))

    with tempfile.TemporaryDirectory() as tmp:
        r = evaluate(checkpoint, episodes, tmp, max_steps=max_steps, progress=False, observe=observe)
    rows, holes, aims, starts = [], [], [], []
    for e in r["per_episode"]:
        t = {key: np.array(v) for key, v in trace[e["episode"]].items()}
        contact = both_pads(t)
        stage = furthest_stage(contact, t["pencil_tip"], t["hole_pose"], t["blade_force"], t["sharpen_progress"],
                               sharpened=e["stages"]["insert_sharpening"])
        off, depth = tip_to_hole(t["pencil_tip"], t["hole_pose"])
        depth = np.where(off < HOLE, depth, -np.inf)  # over the hole only
        h, a = hole_and_aim(contact, t["pencil_tip"], t["hole_pose"])
        holes.append(h)
        aims.append(a)
        starts.append(t["pencil_tip"][0, :2])
        grip = grip_summary(contact, t["commanded"], t["opening"], t["sharpen_progress"])
        rows.append({"episode": e["episode"], "steps": int(len(contact)), "failure": e["failure"], "stage": stage,
                     "held_steps": int(contact.sum()), "closest_to_hole_mm": round(1000 * float(off.min()), 1),
                     "max_depth_in_hole_mm": round(1000 * float(depth.max()), 1) if np.isfinite(depth.max()) else None,
                     "max_blade_force": round(float(t["blade_force"].max()), 2),
                     "progress": round(float(t["sharpen_progress"].max()), 2),
                     "hole_xy_mm": [round(1000 * float(v), 1) for v in holes[-1]],
                     "start_xy_mm": [round(1000 * float(v), 1) for v in starts[-1]],
                     "aim_xy_mm": None if aims[-1] is None else [round(1000 * float(v), 1) for v in aims[-1]],
                     **grip})
    counts = {s: sum(row["stage"] == s for row in rows) for s in STAGES}
    return {"checkpoint": str(checkpoint), "policy": r.get("policy"), "episodes": len(rows),
            "furthest_stage": counts, "aim_follows_hole": aim_follows_hole(holes, aims),
            "aim_follows_start": aim_follows_start(starts, aims, holes), **_grip_totals(rows), "per_episode": rows}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint", metavar="RUN")
    p.add_argument("--episodes", type=int, default=15)
    p.add_argument("--demos", action="store_true", help="RUN is a demo dataset: score its expert's aims")
    p.add_argument("--out", default=None, help="also write the result to this JSON file")
    a = p.parse_args(argv)

    job = (lambda: demo_aims(a.checkpoint)) if a.demos else (lambda: pencil_trace(a.checkpoint, a.episodes))
    return run_script(lambda: print_json(job(), a.out), "pencil_trace")


if __name__ == "__main__":
    raise SystemExit(main())
