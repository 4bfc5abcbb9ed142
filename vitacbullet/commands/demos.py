"""``vitacbullet demos``: record scripted-expert demonstrations into a memmap dataset."""
from __future__ import annotations

import json

from vitacbullet.backends import add_backend_arguments, check_backend
from vitacbullet.commands import (check_names, expert_options_help, name_values, nonneg_int, output_dir,
                                  positive_int)
from vitacbullet.data.demos import DemoRecorder, default_episodes
from vitacbullet.envs.base import check_action_noise, check_expert_options
from vitacbullet.tasks import task_names

HELP = "record expert demonstrations (torchrl collectors) into DIR/data + DIR/meta.json"


def add_arguments(p):
    p.add_argument("--task", required=True, help=" | ".join(task_names()))
    p.add_argument("--episodes", type=positive_int, default=None, help="successful episodes to keep (default: the paper's count)")
    p.add_argument("--out", required=True, type=output_dir("a demo recording"), help="dataset directory")
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--workers", type=positive_int, default=1,
                   help="attempts recorded at once, each in its own one-env process (1: in this process)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted recording in --out")
    p.add_argument("--flows", action="store_true", help="also store cumulative/transient flows (for the cumulative ablation)")
    p.add_argument("--camera-hw", type=positive_int, nargs=2, default=None, metavar=("H", "W"))
    p.add_argument("--tactile-hw", type=positive_int, nargs=2, default=None, metavar=("H", "W"))
    p.add_argument("--lighting", default="none", help="lighting randomization during recording")
    p.add_argument("--action-noise", type=float, default=None, metavar="RAD",
                   help="DART-style noise injection: perturb the executed joint targets by correlated noise of "
                        "this std (rad) while recording the expert's clean actions (default: the task's "
                        "demo_action_noise, a level its expert survives; 0: off)")
    p.add_argument("--expert-option", action="append", default=[], metavar="NAME=VALUE",
                   help="a setting of the task's own expert, repeatable (" + expert_options_help() + "; each off "
                        "by default; tasks/<task>.py's expert() says what each does)")
    add_backend_arguments(p)
    p.add_argument("--no-progress", action="store_true")


def env_kwargs_from(args) -> dict:
    kw = {}
    if args.camera_hw:
        kw["camera_hw"] = tuple(args.camera_hw)
    if args.tactile_hw:
        kw["tactile_hw"] = tuple(args.tactile_hw)
    if getattr(args, "lighting", "none") != "none":
        kw["lighting"] = args.lighting
    if getattr(args, "action_noise", None) is not None:
        kw["action_noise"] = check_action_noise(args.action_noise)  # before anything is written to --out
    if getattr(args, "expert_option", None):
        kw["expert_options"] = check_expert_options(args.task, parse_expert_options(args.expert_option))
    return kw


def parse_expert_options(items) -> dict:
    return name_values(items, "--expert-option", "off_fit_share=0.5")


def run(args) -> int:
    check_names(args)  # the lighting mode is otherwise first read by a worker, after --out is made
    check_backend(args.backend)
    n = default_episodes(args.task) if args.episodes is None else args.episodes
    rec = DemoRecorder(args.task, n, args.out, seed=args.seed, workers=args.workers, resume=args.resume,
                       flows=args.flows, env_kwargs=env_kwargs_from(args), progress=not args.no_progress,
                       backend=args.backend, address=args.address)
    meta = rec.run()
    summary = {k: meta[k] for k in ("task", "episodes", "frames", "expert_success_rate", "attempted")}
    print(json.dumps(summary))
    print(f"wrote {args.out / 'data'} and {args.out / 'meta.json'}")
    return 0
