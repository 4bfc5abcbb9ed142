"""``vitacbullet eval``: closed-loop evaluation of a checkpoint with per-stage success and Wilson CIs."""
from __future__ import annotations

import json

from vitacbullet.commands import check_names, finite_float, input_path, name_values, nonneg_int, output_dir, positive_int
from vitacbullet.backends import add_backend_arguments
from vitacbullet.evaluation.rollout import evaluate
from vitacbullet.training.devices import add_device_argument

HELP = "evaluate a checkpoint in its task: results.json / results.md with per-stage success, MP4 videos"


def add_arguments(p):
    p.add_argument("--checkpoint", required=True, type=input_path("checkpoint", "folder"),
                   help="run or checkpoint directory (from `train`)")
    p.add_argument("--episodes", type=positive_int, default=15)
    p.add_argument("--out", required=True, type=output_dir("an evaluation"))
    p.add_argument("--lighting", default="none", help="none | uniform | nonuniform | temporal")
    p.add_argument("--variation", default="none", help="none | object")
    p.add_argument("--scene-option", action="append", default=[], metavar="NAME=VALUE",
                   help="a setting of the task's scene (repeatable; docs/tasks.md: e.g. board_height_mm=4 on "
                        "whiteboard_erasing, the board-height spread in ± mm)")
    p.add_argument("--video", type=nonneg_int, default=0, metavar="K", help="write MP4s of the first K episodes")
    p.add_argument("--workers", type=positive_int, default=1,
                   help="episodes run at once, each in its own one-env process (1: in this process)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="selects the fixed list of episode seeds")
    p.add_argument("--task", default=None, help="defaults to the checkpoint's task; another one is an error")
    p.add_argument("--max-steps", type=positive_int, default=None, help="episode length limit (default: the task's)")
    p.add_argument("--executor", default=None, choices=("queue", "ensemble"),
                   help="how chunks are executed: temporal ensembling, or a queue of --n-action-steps actions "
                        "(default: the checkpoint's config)")
    p.add_argument("--n-action-steps", type=positive_int, default=None, help="actions run from each chunk with --executor queue")
    p.add_argument("--ensemble-coeff", type=finite_float, default=None, metavar="C",
                   help="temporal ensemble weights exp(-C*i), i = 0 the oldest chunk (default: the checkpoint's, "
                        "ACT's 0.01, nearly a plain mean); a negative C favours the newest chunks")
    p.add_argument("--ensemble-scale", type=finite_float, default=None, metavar="S",
                   help="the temporal ensemble's bilateral scale (env units, rad for joints): a stored chunk's "
                        "prediction that differs from the newest chunk's by more than about S drops out of the "
                        "average (default: the checkpoint's, 0 = off)")
    add_device_argument(p)
    add_backend_arguments(p)
    p.add_argument("--resume", action="store_true", help="keep finished episodes in --out and run the rest")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    check_names(args)
    s = evaluate(args.checkpoint, args.episodes, args.out, lighting=args.lighting, variation=args.variation,
                 video=args.video, workers=args.workers, seed=args.seed, resume=args.resume,
                 progress=not args.no_progress, max_steps=args.max_steps, task=args.task,
                 executor=args.executor, n_action_steps=args.n_action_steps, ensemble_coeff=args.ensemble_coeff,
                 ensemble_scale=args.ensemble_scale,
                 device=args.device, backend=args.backend, address=args.address,
                 scene=name_values(args.scene_option, "--scene-option", "board_height_mm=4"))
    print((args.out / "results.md").read_text())
    print(json.dumps({k: v["success"] for k, v in s["stages"].items()}))
    print(f"wrote {args.out / 'results.json'}" + (f" and {len(s['videos'])} video(s) in {args.out / 'videos'}"
                                                   if s["videos"] else ""))
    return 0
