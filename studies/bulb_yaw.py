"""Did an evaluated lightbulb policy turn the bulb to the socket? Turn needed against turn made.

The plug fits the socket's slot at one yaw (within about 5 degrees). Reads evaluation ``results.json``
files, re-creates each episode's initial scene from its seed (resets only, no policy) to get the
yaw error it started with (bulb key against socket slot), and compares it with the yaw error the
episode ended with: the turn the policy made is their difference. A policy that sees the key and the
slot turns by what each episode needs (circular correlation near 1, final errors near 0); one that
cannot see them makes about the same turn every episode (correlation near 0, final errors spread as
widely as the initial ones). The scenes must come from the task revision the evaluation ran
(``results.json``'s ``task_revision``).

``--frames OUT.png`` also draws what the cameras show of those cues: one expert episode's third and
wrist views at a few steps, at each ``--resolutions`` size (the ``cpu`` preset's cameras are 64 px).

``--trace RUN --episodes N`` re-runs a checkpoint's first N evaluation episodes (the same seeds and
policy noise as ``vitacbullet eval``, nominal conditions) and records the wrist joint: how far the
policy turned the wrist in each episode (in world yaw) against the turn needed. Unlike the bulb's final yaw, this
is the policy's own decision, free of the bulb slipping in the grasp; a policy blind to the cues
makes the same wrist turn every episode (a small spread across episodes). It also scores how the
policy's plugs met the socket, as ``--demos`` scores the expert's: the yaw at the first touch, the frames
blocked (pushed back above F_BACKOFF with the plug not in) and whether the policy backed off after its
first blocked frame (the plug free of the socket and at least LIFT_M higher: ``lifted_after_block``).

``--demos DEMOS`` reads a demo dataset instead: what the expert's episodes show at the socket. For each
demo, the yaw error the plug met the socket with, and how often the expert backed off and searched (the
socket pushing back above F_BACKOFF with the plug not in). A policy can only learn to recover from
arrivals its demos recover from: if nearly every demo lands within the 5-degree fit, the demos hold
almost no example of a yaw search.

    python -m studies.bulb_yaw RESULTS.json [...] [--frames OUT.png --seed S --steps 40 120]
    python -m studies.bulb_yaw --trace RUN --episodes 6
    python -m studies.bulb_yaw --demos DEMOS [--out OUT.json]
"""
from __future__ import annotations

import argparse
import tempfile
from collections import defaultdict

import numpy as np

from vitacbullet.data.dataset import load_dataset
from vitacbullet.diagnostics import print_json
from vitacbullet.diagnostics.angles import circular_correlation, wrap_deg
from vitacbullet.envs.base import VitacEnv
from vitacbullet.errors import VitacError, run_script
from vitacbullet.evaluation.results import read_results
from vitacbullet.evaluation.rollout import evaluate
from vitacbullet.tasks import check_task_revision
from vitacbullet.tasks.lightbulb_insertion import ALIGN_YAW_DEG, F_BACKOFF, NOT_IN
from vitacbullet.training.checkpoint import read_config, resolve_checkpoint


def initial_yaw_errors(task: str, seeds, lighting: str = "none", variation: str = "none") -> list:
    """The yaw error (degrees) each seed's scene starts with, from resets of the task's env."""
    env = VitacEnv(task, lighting=lighting, variation=variation, camera_hw=(16, 16), tactile_hw=(18, 24))
    try:
        return [float(np.degrees(env.reset(seed=int(s))[1]["privileged"]["yaw_error"])) for s in seeds]
    finally:
        env.close()


def bulb_yaw(paths) -> list:
    rows = []
    for path in paths:
        r = read_results(path)
        eps = r["per_episode"]
        if r["task"] != "lightbulb_insertion" or not all("yaw_error" in e.get("final", {}) for e in eps):
            raise VitacError(f"{path}: not a lightbulb_insertion evaluation with per-episode final yaw_error; "
                             "pass the results.json of a lightbulb evaluation")
        # the initial scenes are re-created from the seeds: only the task revision that ran them will do
        check_task_revision(r["task"], r.get("task_revision", 1), f"evaluation {path}",
                            "analyse it at the commit that made it (git checkout; the README names it)")
        start = initial_yaw_errors(r["task"], [r["seeds"][e["episode"]] for e in eps],
                                   r.get("lighting", "none"), r.get("variation", "none"))
        final = [float(np.degrees(e["final"]["yaw_error"])) for e in eps]
        needed, made = wrap_deg(-np.array(start)), wrap_deg(np.array(final) - np.array(start))
        rows.append({"results": str(path), "policy": r.get("policy"), "episodes": len(eps),
                     "mean_abs_initial_deg": round(float(np.abs(start).mean()), 1),
                     "mean_abs_final_deg": round(float(np.abs(final).mean()), 1),
                     "final_within_tolerance": int((np.abs(final) < ALIGN_YAW_DEG).sum()),
                     # a jam holds the plug where it met the socket: its final yaw is the arrival's
                     "jammed_abs_yaw_deg": sorted(round(abs(f), 1) for f, e in zip(final, eps)
                                                  if e.get("failure") == "jammed"),
                     "turn_correlation": round(circular_correlation(made, needed), 3),
                     "turn_needed_deg": [round(float(x)) for x in needed],
                     "turn_made_deg": [round(float(x)) for x in made]})
    return rows


TOUCH_N = 0.3  # N: the socket's push-back above this is a touch (the expert stops uprighting there)
LIFT_M = 0.001  # m: a plug this much higher than where it was blocked, and free of the socket, backed off


def socket_contacts(episode, socket_force, depth, yaw_error) -> dict:
    """Per episode: the yaw error (degrees) at the first touch of the socket, and the expert's back-offs
    (onsets of a push-back above F_BACKOFF with the plug less than 2 mm in, the expert's own search
    trigger). Arrays are per frame, frames in episode order (a demo dataset's privileged entries)."""
    n = len(episode)
    episode, f, d, y = (np.asarray(x, float).reshape(n, -1)[:, 0] for x in (episode, socket_force, depth, yaw_error))
    rows = []
    for e in np.unique(episode):
        m = episode == e
        blocked = (f[m] > F_BACKOFF) & (d[m] < NOT_IN)  # the expert's own search trigger
        touch = np.flatnonzero(f[m] > TOUCH_N)
        first = np.flatnonzero(blocked)
        # backed off: after its first blocked frame the plug came free of the socket at least LIFT_M higher
        # (what the expert does at once; a policy that keeps pressing jams instead)
        lifted = bool(len(first) and np.any((f[m][first[0]:] < TOUCH_N) & (d[m][first[0]:] <= d[m][first[0]] - LIFT_M)))
        rows.append({"episode": int(e), "frames": int(m.sum()),
                     "arrival_yaw_deg": round(float(np.degrees(y[m][touch[0]])), 1) if len(touch) else None,
                     "back_offs": int((blocked & ~np.r_[False, blocked[:-1]]).sum()), "blocked_frames": int(blocked.sum()),
                     "lifted_after_block": lifted})
    arrived = [abs(r["arrival_yaw_deg"]) for r in rows if r["arrival_yaw_deg"] is not None]
    return {"episodes": len(rows), "touched": len(arrived),
            "arrival_abs_yaw_deg_median": round(float(np.median(arrived)), 1) if arrived else None,
            "arrival_abs_yaw_deg_max": round(float(np.max(arrived)), 1) if arrived else None,
            "arrived_outside_fit": int(sum(a >= ALIGN_YAW_DEG for a in arrived)),
            "with_back_off": sum(r["back_offs"] > 0 for r in rows),
            "lifted_after_block": sum(r["lifted_after_block"] for r in rows),
            "blocked_fraction_of_frames": round(sum(r["blocked_frames"] for r in rows) / max(len(f), 1), 4),
            "per_episode": rows}


def demo_contacts(data) -> dict:
    """``socket_contacts`` of a lightbulb demo dataset's privileged entries."""
    td, meta = load_dataset(data)
    need = ("socket_force", "insertion_depth", "yaw_error")
    if meta.get("task") != "lightbulb_insertion" or any(("privileged", k) not in td.keys(True) for k in need):
        raise VitacError(f"{data} is not a lightbulb_insertion demo dataset with privileged "
                         f"{', '.join(need)}; pass the --out of `vitacbullet demos --task lightbulb_insertion`")
    p = td["privileged"]
    out = socket_contacts(td["episode"].numpy(), *(p[k].numpy() for k in need))
    return {"data": str(data), "task_revision": meta.get("task_revision"), **out}


WRIST_JOINT = 5  # the last arm joint turns the tool about its axis: the bulb's yaw while held
# that axis points down, so a positive joint turn is a negative turn in world yaw (the sense of the turn
# needed); until session 17 the trace compared the joint's own angle, so a policy turning exactly as
# needed scored a correlation near -1, and sessions 12-13's negative correlations were turns partly
# following the need
WRIST_YAW_SIGN = -1.0


def tool_yaw_turn_deg(wrist_joint_rad) -> np.ndarray:
    """The tool's turn in world yaw (degrees) since the first of a series of wrist-joint angles."""
    w = np.asarray(wrist_joint_rad, float)
    return WRIST_YAW_SIGN * np.degrees(w - w[0])


def wrist_trace(checkpoint, episodes: int = 6, every: int = 20, max_steps: int | None = None,
                executor: str | None = None, n_action_steps: int | None = None,
                ensemble_coeff: float | None = None) -> dict:
    """Closed-loop wrist turns of a lightbulb checkpoint over its first ``episodes`` evaluation episodes:
    ``evaluate`` itself (same seeds, policy noise and checks; ``executor``/``n_action_steps``/
    ``ensemble_coeff`` as in ``vitacbullet eval``), with a hook that records the wrist and the socket's
    push-back."""
    task = read_config(resolve_checkpoint(checkpoint)).get("task")  # the config only: evaluate loads the policy
    if task != "lightbulb_insertion":
        raise VitacError(f"{checkpoint} was trained on {task!r}; --trace needs a lightbulb_insertion checkpoint")
    wrist, yaw0, felt = defaultdict(list), {}, defaultdict(list)

    def observe(k, row):
        wrist[k].append(float(row["proprio"][WRIST_JOINT]))
        yaw0.setdefault(k, float(row["privileged", "yaw_error"]))
        felt[k].append([float(row["privileged", key]) for key in ("socket_force", "insertion_depth", "yaw_error")])

    with tempfile.TemporaryDirectory() as tmp:
        r = evaluate(checkpoint, episodes, tmp, max_steps=max_steps, progress=False, observe=observe,
                     executor=executor, n_action_steps=n_action_steps, ensemble_coeff=ensemble_coeff)
    rows = []
    for e in r["per_episode"]:
        k = e["episode"]
        w = tool_yaw_turn_deg(wrist[k])
        rows.append({"episode": k, "steps": len(w), "turn_needed_deg": round(-float(np.degrees(yaw0[k])), 1),
                     "wrist_turn_deg": round(float(w[-1]), 1),
                     "final_yaw_error_deg": round(float(np.degrees(e["final"]["yaw_error"])), 1),
                     f"wrist_deg_every_{every}": [round(float(x)) for x in w[::every]]})
    need = np.array([r["turn_needed_deg"] for r in rows])
    made = np.array([r["wrist_turn_deg"] for r in rows])
    # how the policy's plugs met the socket, scored as the demos are (``--demos``): did it back off?
    keys = sorted(felt)  # episodes with at least one recorded step
    ep = np.concatenate([[k] * len(felt[k]) for k in keys]) if keys else np.zeros(0)
    frd = np.concatenate([felt[k] for k in keys]) if keys else np.zeros((0, 3))
    contacts = socket_contacts(ep, frd[:, 0], frd[:, 1], frd[:, 2])
    by_ep = {c["episode"]: c for c in contacts.pop("per_episode")}
    for row in rows:
        c = by_ep.get(row["episode"], {})
        row.update({k: c.get(k) for k in ("arrival_yaw_deg", "blocked_frames", "lifted_after_block")})
    return {"checkpoint": str(checkpoint), "policy": r.get("policy"), "episodes": len(rows),
            "executor": r.get("executor"), "n_action_steps": r.get("n_action_steps"),
            **({"ensemble_coeff": r["ensemble_coeff"]} if "ensemble_coeff" in r else {}),
            "stages": {k: v["successes"] for k, v in r["stages"].items()}, "failures": r["failures"], "contacts": contacts,
            "wrist_turn_correlation": round(circular_correlation(made, need), 3),
            "wrist_turn_spread_deg": round(float(made.std()), 1), "turn_needed_spread_deg": round(float(need.std()), 1),
            "per_episode": rows}


def cue_frames(out, seed: int = 0, steps=(40, 120), resolutions=(64, 224)) -> str:
    """One expert episode's third and wrist views at ``steps``, one row pair per resolution."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    shots = {}
    for px in resolutions:
        env = VitacEnv("lightbulb_insertion", expert=True, camera_hw=(px, px), tactile_hw=(18, 24))
        try:
            obs, info = env.reset(seed=seed)
            for t in range(max(steps) + 1):
                if t in steps:
                    shots[px, t] = (obs["pixels"]["third"].copy(), obs["pixels"]["wrist"].copy())
                obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
                if term or trunc:
                    break
        finally:
            env.close()
    cols = [(t, view) for t in steps for view in (0, 1)]
    fig, ax = plt.subplots(len(resolutions), len(cols), figsize=(2.3 * len(cols), 2.5 * len(resolutions)), squeeze=False)
    for i, px in enumerate(resolutions):
        for j, (t, view) in enumerate(cols):
            a = ax[i, j]
            a.axis("off")
            if (px, t) in shots:
                a.imshow(shots[px, t][view], interpolation="nearest")
            a.set_title(f"{('third', 'wrist')[view]}, {px} px, step {t}", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return str(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("results", nargs="*")
    p.add_argument("--frames", default=None, help="also write the cue frames PNG here")
    p.add_argument("--seed", type=int, default=0, help="the expert episode of --frames")
    p.add_argument("--steps", type=int, nargs="+", default=[40, 120])
    p.add_argument("--resolutions", type=int, nargs="+", default=[64, 224])
    p.add_argument("--trace", default=None, metavar="RUN", help="re-run this checkpoint and record its wrist turns")
    p.add_argument("--episodes", type=int, default=6, help="episodes of --trace")
    p.add_argument("--executor", default=None, choices=("queue", "ensemble"), help="--trace: as `vitacbullet eval --executor`")
    p.add_argument("--n-action-steps", type=int, default=None, help="--trace: as `vitacbullet eval --n-action-steps`")
    p.add_argument("--ensemble-coeff", type=float, default=None, help="--trace: as `vitacbullet eval --ensemble-coeff`")
    p.add_argument("--demos", default=None, metavar="DEMOS", help="report how the demos met the socket")
    p.add_argument("--out", default=None, help="write the --trace or --demos result to this JSON file")
    a = p.parse_args(argv)

    def report():
        if not a.results and not a.frames and not a.trace and not a.demos:
            raise VitacError("nothing to do: pass lightbulb results.json files, --frames OUT.png, --trace RUN "
                             "and/or --demos DEMOS")
        if a.trace and a.demos and a.out:
            raise VitacError("--out holds one result: run --trace and --demos separately")
        for row in bulb_yaw(a.results):
            print(row)
        if a.frames:
            print("wrote", cue_frames(a.frames, a.seed, tuple(a.steps), tuple(a.resolutions)))
        if a.trace:
            print_json(wrist_trace(a.trace, a.episodes, executor=a.executor, n_action_steps=a.n_action_steps,
                                   ensemble_coeff=a.ensemble_coeff), a.out)
        if a.demos:
            print_json(demo_contacts(a.demos), a.out)

    return run_script(report, "bulb_yaw")


if __name__ == "__main__":
    raise SystemExit(main())
