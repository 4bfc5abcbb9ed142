"""Measure the scripted experts: per-stage and success rates over seeds, failure reasons, episode lengths.

    python -m vitacbullet.diagnostics.expert_check --tasks tube_collection lightbulb_insertion pencil_sharpening \
        --seeds 20 [--variation object] [--camera 128 128] [--tactile 120 160] [--out rates.json]

The physics does not depend on the image sizes, so small images give the same rates faster. For the
tube task it also measures how much of the rack the third view sees when the tube enters the first hole,
with the arm drawn and with the arm hidden (segmentation masks): the arm's occlusion of the rack.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from vitacbullet.envs.base import VitacEnv
from vitacbullet.io import write_json_atomic
from vitacbullet.tasks import failure_counts


def _visible_pixels(rig, body: int) -> int:
    cam = rig.cameras["third"]
    h, w = cam.hw
    out = rig.c.getCameraImage(w, h, viewMatrix=cam._view_matrix(), projectionMatrix=cam.proj,
                               renderer=rig.c.ER_TINY_RENDERER)
    return int((np.asarray(out[4]).reshape(h, w) == body).sum())


def rack_occlusion(env) -> float:
    """Fraction of the rack's third-view pixels that the arm hides right now."""
    rig, arm = env.rig, env.rig.arms[0]
    seen = _visible_pixels(rig, env.task.rack)
    saved = {s[1]: s[7] for s in rig.c.getVisualShapeData(arm.uid)}  # link -> rgba
    for link in saved:
        rig.c.changeVisualShape(arm.uid, link, rgbaColor=[1, 1, 1, 0])
    total = _visible_pixels(rig, env.task.rack)
    for link, rgba in saved.items():
        rig.c.changeVisualShape(arm.uid, link, rgbaColor=list(rgba))
    return 1.0 - seen / max(total, 1)


def run_expert(env, seed: int, measure_occlusion: bool = False) -> dict:
    obs, info = env.reset(seed=seed)
    steps, occlusion = 0, None
    while True:
        obs, _, term, trunc, info = env.step(info["privileged"]["expert_action"])
        steps += 1
        if measure_occlusion and occlusion is None and info["stage"].get("insert_1st_hole"):
            occlusion = rack_occlusion(env)
        if term or trunc:
            break
    return {"seed": seed, "steps": steps, "stage": dict(info["stage"]), "success": bool(info["success"]),
            "failure": info["failure"], "occlusion": occlusion}


def check(task: str, seeds, variation: str = "none", camera_hw=(128, 128), tactile_hw=(120, 160)) -> dict:
    env = VitacEnv(task, expert=True, variation=variation, camera_hw=tuple(camera_hw), tactile_hw=tuple(tactile_hw))
    t0 = time.time()
    try:
        runs = [run_expert(env, s, measure_occlusion=(task == "tube_collection")) for s in seeds]
    finally:
        env.close()
    stages = list(runs[0]["stage"])
    out = {"task": task, "variation": variation, "episodes": len(runs),
           "success_rate": float(np.mean([r["success"] for r in runs])),
           "stage_rates": {s: float(np.mean([r["stage"][s] for r in runs])) for s in stages},
           "failures": failure_counts(runs),
           "steps_mean": float(np.mean([r["steps"] for r in runs])),
           "steps_range": [int(min(r["steps"] for r in runs)), int(max(r["steps"] for r in runs))],
           "failed_seeds": [r["seed"] for r in runs if not r["success"]],
           "seconds": round(time.time() - t0, 1)}
    occ = [r["occlusion"] for r in runs if r["occlusion"] is not None]
    if occ:
        out["rack_hidden_by_arm_at_first_hole"] = {"mean": float(np.mean(occ)), "min": float(np.min(occ))}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=["tube_collection", "lightbulb_insertion", "pencil_sharpening"])
    p.add_argument("--seeds", type=int, default=20, help="episodes per task (seeds 0..N-1)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--variation", default="none", choices=["none", "object"])
    p.add_argument("--camera", type=int, nargs=2, default=[128, 128], metavar=("H", "W"))
    p.add_argument("--tactile", type=int, nargs=2, default=[120, 160], metavar=("H", "W"))
    p.add_argument("--out", default=None, help="write the results as JSON here")
    a = p.parse_args(argv)
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    results = []
    for task in a.tasks:
        r = check(task, seeds, a.variation, a.camera, a.tactile)
        results.append(r)
        stages = "  ".join(f"{k} {v:.0%}" for k, v in r["stage_rates"].items())
        print(f"{task:20s} {a.variation:6s} success {r['success_rate']:.0%} ({r['episodes']} seeds)  {stages}  "
              f"failures {r['failures']}  steps {r['steps_mean']:.0f} {r['steps_range']}  {r['seconds']} s", flush=True)
        if "rack_hidden_by_arm_at_first_hole" in r:
            print(f"{'':20s} rack hidden by the arm in the third view at the first hole: "
                  f"mean {r['rack_hidden_by_arm_at_first_hole']['mean']:.0%}, min {r['rack_hidden_by_arm_at_first_hole']['min']:.0%}")
    if a.out:
        write_json_atomic(a.out, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
