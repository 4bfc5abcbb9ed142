"""``vitacbullet view``: one expert episode as an MP4 (third view | wrist | tactile | TMC, side by side)."""
from __future__ import annotations

import torch
from tqdm import tqdm

from vitacbullet.commands import check_names, nonneg_int, output_file, positive_int
from vitacbullet.envs import make_env
from vitacbullet.envs.expert import ExpertPolicy
from vitacbullet.evaluation.frames import compose_frame
from vitacbullet.evaluation.video import write_mp4
from vitacbullet.io import write_png_atomic
from vitacbullet.tasks import failure_names, task_names

HELP = "render one scripted-expert episode to MP4: cameras, both tactile images and both TMC maps"


def add_arguments(p):
    p.add_argument("--task", required=True, help=" | ".join(task_names()))
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--out", required=True, type=output_file("the episode video", ".mp4"), help="FILE.mp4")
    p.add_argument("--lighting", default="none")
    p.add_argument("--variation", default="none")
    p.add_argument("--max-steps", type=positive_int, default=None)
    p.add_argument("--png", type=output_file("the frame", ".png", flag="--png"), default=None,
                   help="also save a mid-episode frame as PNG")


def run(args) -> int:
    check_names(args)
    env = make_env(args.task, tmc=True, expert=True, lighting=args.lighting, variation=args.variation,
                   max_steps=args.max_steps)
    names = failure_names(args.task)
    try:
        env.set_seed(args.seed)
        td = env.reset()
        policy, frames = ExpertPolicy(), []
        with torch.no_grad(), tqdm(total=env.base_env.gym_env.max_steps, desc=f"view {args.task}", unit="step") as bar:
            while True:
                frames.append(compose_frame(td, caption=f"{args.task} seed {args.seed} step {len(frames)}"))
                td = env.step(policy(td))["next"]
                bar.update(1)
                if bool(td["done"]):
                    reason = names[int(td["failure"])] or "success"
                    frames.append(compose_frame(td, caption=f"{args.task} seed {args.seed}: {reason}"))
                    break
    finally:
        env.close()
    write_mp4(args.out, frames)
    if args.png:
        write_png_atomic(args.png, frames[len(frames) // 2])
    stages = {k: bool(v) for k, v in td["stage"].items()}
    print(f"{args.task} seed {args.seed}: {len(frames) - 1} steps, {reason}, stages {stages}")
    print(f"wrote {args.out}" + (f" and {args.png}" if args.png else ""))
    return 0
