"""Env throughput: WhiteboardErasing with its full observation (2 RGB cameras, 2 gel pads), expert actions.

``env_steps_per_s`` times the real ``env.step``; ``env_ms_breakdown`` repeats the same work piece by
piece (physics incl. tactile slip updates, each camera, each sensor, task bookkeeping) on a second
episode with the same seed so the two measurements see the same states.
"""
from __future__ import annotations

import time

from vitacbullet.envs.base import VitacEnv


def _episode_actions(env, seed, steps):
    obs, info = env.reset(seed=seed)
    acts = []
    for _ in range(steps):
        a = info["privileged"]["expert_action"]
        acts.append(a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    return acts


def run(quick: bool = False) -> dict:
    steps = 60 if quick else 240
    env = VitacEnv("whiteboard_erasing", expert=True)
    try:
        _episode_actions(env, 0, 5)  # warm-up
        t0 = time.perf_counter()
        acts = _episode_actions(env, 1, steps)
        sps = len(acts) / (time.perf_counter() - t0)

        env.reset(seed=1)
        rig, task = env.rig, env.task
        parts = {"physics": 0.0, "task": 0.0, **{f"camera_{k}": 0.0 for k in rig.cameras},
                 **{f"tactile_{k}": 0.0 for k in rig.sensors}}
        rendered = {k: 0 for k in rig.sensors}
        for i, a in enumerate(acts):
            t = time.perf_counter()
            rig.step(a)
            parts["physics"] += time.perf_counter() - t
            t = time.perf_counter()
            task.after_control_step()
            task.evaluate()
            parts["task"] += time.perf_counter() - t
            light = env.lighting.at(i * rig.dt)
            for k, cam in rig.cameras.items():
                t = time.perf_counter()
                cam.render(light, k)
                parts[f"camera_{k}"] += time.perf_counter() - t
            for k, s in rig.sensors.items():
                t = time.perf_counter()
                rendered[k] += bool(s.read().get("rendered", True))
                parts[f"tactile_{k}"] += time.perf_counter() - t
        n = len(acts)
        ms = {k: round(v / n * 1e3, 3) for k, v in parts.items()}
    finally:
        env.close()
    return {"env_steps_per_s": round(sps, 1), "env_ms_breakdown": ms,
            "env_tactile_contact_fraction": {k: round(v / n, 3) for k, v in rendered.items()},
            "env_bench_steps": n}
