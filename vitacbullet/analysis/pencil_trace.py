"""Where does an evaluated pencil policy lose the pencil? Each episode's furthest stage, step by step.

Re-runs a pencil_sharpening checkpoint's first N evaluation episodes (``evaluate`` itself: the same
seeds and policy noise as ``vitacbullet eval``, nominal conditions) with a hook that records the
privileged state every step: the pads' contact, the pencil tip against the sharpener's hole, the
blade force and the sharpening progress. Each episode gets the furthest of these stages it reached,
in the task's order:

    no grasp          the pads never held the pencil lifted off the cup's floor
    not at the hole   held, but the tip never came within the mouth of the hole's chamfer
    not in the hole   over the hole, but the tip never went past the chamfer into the hole
    not on the blade  in the hole, but never pressed the blade (under 0.3 N)
    too light         pressed the blade, never with F_SHARP
    too hard          reached F_SHARP only above F_SHARP_MAX (the blade jams: no progress)
    in the window     pressed inside the window but was not sharpened (too short, or the walls' push)
    sharpened         sharpening done

    python -m vitacbullet.analysis.pencil_trace RUN [--episodes 15] [--out F.json]
"""
from __future__ import annotations

import argparse

import numpy as np

STAGES = ("no grasp", "not at the hole", "not in the hole", "not on the blade", "too light", "too hard",
          "in the window", "sharpened")


def tip_to_hole(tip, hole):
    """Per step: the tip's horizontal distance from the hole's centre and its depth below the hole's top."""
    tip, hole = np.asarray(tip, float), np.asarray(hole, float)
    return np.linalg.norm(tip[:, :2] - hole[:, :2], axis=1), hole[:, 2] - tip[:, 2]


def furthest_stage(contact, tip, hole, blade, progress) -> str:
    """The furthest stage of one episode from its per-step arrays: ``contact`` (both pads, bool),
    ``tip`` (T, 3) pencil tip, ``hole`` (T, 4) hole x, y, top height, yaw, ``blade`` (T,) N,
    ``progress`` (T,) in [0, 1]."""
    from vitacbullet.tasks.pencil_sharpening import F_SHARP, F_SHARP_MAX, FUNNEL, HOLE, PENCIL

    contact, tip, hole = np.asarray(contact, bool), np.asarray(tip, float), np.asarray(hole, float)
    blade, progress = np.asarray(blade, float), np.asarray(progress, float)
    if progress.max(initial=0.0) >= 1.0:
        return "sharpened"
    held = contact & (tip[:, 2] > 0.02)
    if not held.any():
        return "no grasp"
    off, depth = tip_to_hole(tip, hole)
    if not (held & (off < HOLE + FUNNEL - PENCIL["half"])).any():  # the whole tip within the chamfer's mouth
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


def pencil_trace(checkpoint, episodes: int = 15, max_steps: int | None = None) -> dict:
    import tempfile
    from collections import defaultdict

    from vitacbullet.algorithms.checkpoint import read_config, resolve_checkpoint
    from vitacbullet.algorithms.evaluation import evaluate
    from vitacbullet.errors import VitacError
    from vitacbullet.tasks.pencil_sharpening import HOLE

    task = read_config(resolve_checkpoint(checkpoint)).get("task")  # the config only: evaluate loads the policy
    if task != "pencil_sharpening":
        raise VitacError(f"{checkpoint} was trained on {task!r}; pencil_trace needs a pencil_sharpening checkpoint")
    keys = ("contact_left", "contact_right", "pencil_tip", "hole_pose", "blade_force", "sharpen_progress")
    trace = defaultdict(lambda: defaultdict(list))

    def observe(k, row):
        for key in keys:
            trace[k][key].append(np.asarray(row["privileged", key], dtype=float))

    with tempfile.TemporaryDirectory() as tmp:
        r = evaluate(checkpoint, episodes, tmp, max_steps=max_steps, progress=False, observe=observe)
    rows = []
    for e in r["per_episode"]:
        t = {key: np.array(v) for key, v in trace[e["episode"]].items()}
        contact = (t["contact_left"] > 0) & (t["contact_right"] > 0)
        stage = furthest_stage(contact, t["pencil_tip"], t["hole_pose"], t["blade_force"], t["sharpen_progress"])
        off, depth = tip_to_hole(t["pencil_tip"], t["hole_pose"])
        depth = np.where(off < HOLE, depth, -np.inf)  # over the hole only
        rows.append({"episode": e["episode"], "steps": int(len(contact)), "failure": e["failure"], "stage": stage,
                     "held_steps": int(contact.sum()), "closest_to_hole_mm": round(1000 * float(off.min()), 1),
                     "max_depth_in_hole_mm": round(1000 * float(depth.max()), 1) if np.isfinite(depth.max()) else None,
                     "max_blade_force": round(float(t["blade_force"].max()), 2),
                     "progress": round(float(t["sharpen_progress"].max()), 2)})
    counts = {s: sum(row["stage"] == s for row in rows) for s in STAGES}
    return {"checkpoint": str(checkpoint), "policy": r.get("policy"), "episodes": len(rows),
            "furthest_stage": counts, "per_episode": rows}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint", metavar="RUN")
    p.add_argument("--episodes", type=int, default=15)
    p.add_argument("--out", default=None, help="also write the result to this JSON file")
    a = p.parse_args(argv)
    from vitacbullet.analysis import print_json
    from vitacbullet.errors import run_script

    return run_script(lambda: print_json(pencil_trace(a.checkpoint, a.episodes), a.out), "pencil_trace")


if __name__ == "__main__":
    raise SystemExit(main())
