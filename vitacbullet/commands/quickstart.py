"""``vitacbullet quickstart``: the README's main job, a small end-to-end run on whiteboard erasing.

Records a few expert demos, trains ``vitacmotor`` and ``act`` at the ``cpu`` preset for a short
budget, evaluates each on the same 5 episode seeds, and prints the comparison table with the
paths of a video and a plot. It is the benchmark machinery (resumable cells) on a small plan.
"""
from __future__ import annotations

import time

from vitacbullet.benchmark.cells import Benchmark
from vitacbullet.training.devices import add_device_argument
from vitacbullet.commands import output_dir, positive_int

HELP = "small end-to-end run: demos -> train vitacmotor and act (cpu preset) -> evaluate -> table, video, plot"


def add_arguments(p):
    # a str default, so that argparse checks it like a given --out
    p.add_argument("--out", type=output_dir("the quickstart"), default="runs/quickstart")
    p.add_argument("--demos", type=positive_int, default=8, help="expert demonstrations to record")
    p.add_argument("--steps", type=positive_int, default=1000, help="training steps per policy")
    p.add_argument("--episodes", type=positive_int, default=5, help="evaluation episodes per policy")
    p.add_argument("--workers", type=positive_int, default=2, help="env processes for the demos")
    p.add_argument("--jobs", type=positive_int, default=2,
                   help="cells run side by side: both trainings, then each evaluation as its training ends (cores/jobs threads each)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted quickstart in --out")
    add_device_argument(p)
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    t = time.time()
    b = Benchmark(args.out, preset="cpu", episodes=args.episodes, tasks=["whiteboard_erasing"],
                  methods=["act", "vitacmotor"], tables=["table1"], resume=args.resume, steps=args.steps,
                  workers=args.workers, demo_episodes=args.demos, progress=not args.no_progress, jobs=args.jobs, device=args.device)
    b.run()
    print()
    print((args.out / "benchmark.md").read_text())
    vids = sorted((args.out / "evals").rglob("*.mp4"))
    print(f"finished in {(time.time() - t) / 60:.1f} min")
    if vids:
        print(f"video: {vids[0]}")
    print(f"plot:  {args.out / 'table1.png'}")
    print(f"JSON:  {args.out / 'benchmark.json'}")
    return 0
