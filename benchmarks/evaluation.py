"""Closed-loop evaluation throughput: one in-process env, ``--workers 2`` (two one-env processes,
vitacbullet/backends.py), the torchrl ``ParallelEnv`` of 2 envs that ``--workers 2`` used before (still
the path of evaluation during training), and two one-env evaluations side by side (``benchmark --jobs 2``).

A ``cpu``-preset ViTacMotor (untrained: speed does not depend on the weights) on whiteboard erasing at
the ``cpu`` preset's resolutions, 4 episodes of at most ``max_steps`` per evaluation. Reported as
milliseconds of wall time per env step over all envs, start-up of the worker processes included, so
smaller is better and the four compare directly. Why it exists: on a 2-core machine torchrl's parent
spin-polls its workers and takes a core, so a 2-env ParallelEnv was no faster than one env.
"""
from __future__ import annotations

import multiprocessing as mp
import tempfile
import time
from pathlib import Path

from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.evaluation.rollout import evaluate, evaluate_policy
from vitacbullet.training.checkpoint import load_policy
from vitacbullet.io import read_json, write_json_atomic
from vitacbullet.tasks import task_class
from vitacbullet.training.loop import train


def _checkpoint(tmp: Path) -> Path:
    data = write_synthetic_dataset(tmp / "ds", episodes=2, steps=20, camera_hw=(64, 64), tactile_hw=(120, 160))
    meta = read_json(data / "meta.json", "dataset metadata")
    # evaluate it on a real task, at that task's current revision
    write_json_atomic(data / "meta.json", dict(meta, task="whiteboard_erasing",
                                               task_revision=task_class("whiteboard_erasing").revision))
    train("vitacmotor", data, tmp / "run", preset="cpu", steps=1, progress=False)
    return tmp / "run"


def _evaluate(ckpt, out, workers: int, max_steps: int, episodes: int) -> tuple:
    """(env steps taken, start, end); module-level: the side-by-side case runs it in spawned
    processes, and its clock starts after the imports so that process start-up is not counted."""
    t0 = time.time()
    r = evaluate(ckpt, episodes, out, workers=workers, max_steps=max_steps, progress=False)
    return sum(e["steps"] for e in r["per_episode"]), t0, time.time()


def _parallel_env(ckpt, workers: int, max_steps: int, episodes: int) -> tuple:
    policy = load_policy(ckpt)
    t0 = time.time()
    recs = evaluate_policy(policy, "whiteboard_erasing", episodes, 0, workers=workers, max_steps=max_steps,
                           progress=False)
    return sum(e["steps"] for e in recs), t0, time.time()


def run(quick: bool = False) -> dict:
    max_steps, episodes = (40, 2) if quick else (250, 4)
    ms = {}
    per_step = lambda n, t0, t1: round((t1 - t0) / n * 1e3, 1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ckpt = _checkpoint(tmp)
        _evaluate(ckpt, tmp / "warm", 1, 5, 1)
        for w in (1, 2):
            ms[f"one_eval_{w}_workers"] = per_step(*_evaluate(ckpt, tmp / f"w{w}", w, max_steps, episodes))
        ms["parallel_env_2_envs"] = per_step(*_parallel_env(ckpt, 2, max_steps, episodes))
        with mp.get_context("spawn").Pool(2) as pool:
            runs = pool.starmap(_evaluate, [(ckpt, tmp / f"j{j}", 1, max_steps, episodes // 2) for j in range(2)])
        wall = max(r[2] for r in runs) - min(r[1] for r in runs)
        ms["two_evals_side_by_side_1_worker"] = round(wall / sum(r[0] for r in runs) * 1e3, 1)
    one = ms["one_eval_1_workers"]
    return {"eval_ms_per_env_step": ms,
            "eval_speedup_2_workers": round(one / ms["one_eval_2_workers"], 3),
            "eval_speedup_parallel_env_2_envs": round(one / ms["parallel_env_2_envs"], 3),
            "eval_speedup_side_by_side": round(one / ms["two_evals_side_by_side_1_worker"], 3)}
