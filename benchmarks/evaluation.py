"""Closed-loop evaluation throughput: one in-process env vs a 2-worker ``ParallelEnv`` vs two
one-env evaluations side by side (what ``benchmark --jobs 2`` does).

A ``cpu``-preset ViTacMotor (untrained: speed does not depend on the weights) on whiteboard erasing at
the ``cpu`` preset's resolutions, 2 episodes of at most ``max_steps`` per evaluation. Reported as
milliseconds of wall time per env step over all envs, so smaller is better and the three compare
directly. Why it exists: on a 2-core machine torchrl's parent spin-polls its workers and takes a core,
so two workers were no faster than one env (session 14); the benchmark's ``--jobs`` rests on this.
Unlike the other suites this one uses two processes for its third number.
"""
from __future__ import annotations

import multiprocessing as mp
import tempfile
import time
from pathlib import Path

from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.evaluation.rollout import evaluate
from vitacbullet.io import read_json, write_json_atomic
from vitacbullet.training.loop import train


def _checkpoint(tmp: Path) -> Path:
    data = write_synthetic_dataset(tmp / "ds", episodes=2, steps=20, camera_hw=(64, 64), tactile_hw=(120, 160))
    meta = read_json(data / "meta.json", "dataset metadata")
    write_json_atomic(data / "meta.json", dict(meta, task="whiteboard_erasing"))  # evaluate it on a real task
    train("vitacmotor", data, tmp / "run", preset="cpu", steps=1, progress=False)
    return tmp / "run"


def _evaluate(ckpt, out, workers: int, max_steps: int) -> tuple:
    """(env steps taken, start, end); module-level: the side-by-side case runs it in spawned
    processes, and its clock starts after the imports so that process start-up is not counted."""
    t0 = time.time()
    r = evaluate(ckpt, 2, out, workers=workers, max_steps=max_steps, progress=False)
    return sum(e["steps"] for e in r["per_episode"]), t0, time.time()


def run(quick: bool = False) -> dict:
    max_steps = 40 if quick else 120
    ms = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ckpt = _checkpoint(tmp)
        _evaluate(ckpt, tmp / "warm", 1, 5)
        for w in (1, 2):
            n, t0, t1 = _evaluate(ckpt, tmp / f"w{w}", w, max_steps)
            ms[f"one_eval_{w}_workers"] = round((t1 - t0) / n * 1e3, 1)
        with mp.get_context("spawn").Pool(2) as pool:
            runs = pool.starmap(_evaluate, [(ckpt, tmp / f"j{j}", 1, max_steps) for j in range(2)])
        wall = max(r[2] for r in runs) - min(r[1] for r in runs)
        ms["two_evals_side_by_side_1_worker"] = round(wall / sum(r[0] for r in runs) * 1e3, 1)
    return {"eval_ms_per_env_step": ms,
            "eval_two_workers_over_one": round(ms["one_eval_2_workers"] / ms["one_eval_1_workers"], 3),
            "eval_side_by_side_over_one": round(ms["two_evals_side_by_side_1_worker"] / ms["one_eval_1_workers"], 3)}
