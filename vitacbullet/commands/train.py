"""``vitacbullet train``: train a policy on a demo dataset into a checkpoint directory."""
from __future__ import annotations

import json

import torch

from vitacbullet.algorithms import policy_names
from vitacbullet.commands import input_path, nonneg_int, output_dir, positive_float, positive_int
from vitacbullet.errors import VitacError, check_choice
from vitacbullet.evaluation.during_training import TrainEval
from vitacbullet.schema import FUSIONS, TACTILE_REPRS
from vitacbullet.training.distributed import launch, strip_nproc
from vitacbullet.training.devices import add_device_argument, check_amp, resolve_device
from vitacbullet.training.loop import train

HELP = "train a policy (act, act_t, tactile_act, vitacmotor, dp, policy_consensus) on a demo dataset"


def add_arguments(p):
    p.add_argument("--policy", required=True, help=f"one of: {', '.join(policy_names())}")
    p.add_argument("--data", required=True, type=input_path("dataset", "folder"),
                   help="dataset directory (from `vitacbullet demos`, or its LeRobot export)")
    p.add_argument("--out", required=True, type=output_dir("a training"), help="run directory (checkpoints, logs)")
    p.add_argument("--preset", default="cpu", help="tiny | cpu | paper (default: cpu)")
    p.add_argument("--steps", type=positive_int, default=None, help="total optimizer steps (default: the preset's)")
    p.add_argument("--budget-minutes", type=positive_float, default=None, metavar="M",
                   help="instead of --steps: about M minutes of optimizer steps, the total set from the run's own "
                        "measured step time (recorded in config.json and train_summary.json)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out bit-exactly")
    p.add_argument("--fusion", default=None, help=f"vitacmotor fusion ablation: {' | '.join(FUSIONS)}")
    p.add_argument("--tactile-repr", default=None, help=f"tactile representation: {' | '.join(TACTILE_REPRS)}")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a preset entry, e.g. --set chunk_size=20 --set lr=3e-4 (repeatable)")
    p.add_argument("--seed", type=nonneg_int, default=0)
    add_device_argument(p)
    p.add_argument("--amp", default="none", help="mixed precision: none | bf16 (bf16 autocast of the loss; "
                                                 "recorded in config.json)")
    p.add_argument("--nproc", type=positive_int, default=None, metavar="N",
                   help="data-parallel training over N processes on this machine (torchrun, DDP: gloo on the "
                        "CPU, nccl on GPUs, one GPU per process); the global batch stays the preset's")
    p.add_argument("--threads", type=positive_int, default=1, metavar="N",
                   help="torch threads (default 1: on 2 idle cores 2 threads were 1.2x faster, but 80x slower "
                        "while anything else ran on the other core; docs/speed.md)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--eval-every", type=positive_int, default=None, metavar="K",
                   help="roll the policy out every K steps and at the end (with --eval-episodes): "
                        "OUT/train_eval.{json,png}, the best checkpoint by rollouts in OUT/best")
    p.add_argument("--eval-episodes", type=positive_int, default=None, metavar="M",
                   help="episodes per evaluation during training, on fixed seeds apart from `eval`'s")


def parse_sets(items) -> dict:
    out = {}
    for it in items:
        if "=" not in it:
            raise VitacError(f"--set {it!r} is not KEY=VALUE; write e.g. --set lr=3e-4")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip()] = v
    return out


def run(args) -> int:
    check_choice("policy", args.policy, policy_names())
    device = resolve_device(args.device)
    check_amp(args.amp)
    options = parse_sets(args.set)
    if args.fusion is not None:
        check_choice("fusion", args.fusion, FUSIONS)
        options["fusion"] = args.fusion
    if args.tactile_repr is not None:
        check_choice("tactile representation", args.tactile_repr, TACTILE_REPRS)
        options["tactile_repr"] = args.tactile_repr
    if (args.eval_every is None) != (args.eval_episodes is None):
        raise VitacError("--eval-every and --eval-episodes go together: give both (e.g. --eval-every 500 "
                         "--eval-episodes 10) or neither")
    if args.budget_minutes is not None and args.steps is not None:
        raise VitacError("--budget-minutes and --steps both set the run's length; give one of them")
    if args.nproc is not None and args.nproc > 1:
        return launch(strip_nproc(args._argv), args.nproc)
    torch.set_num_threads(args.threads)
    evaluator = TrainEval(args.eval_every, args.eval_episodes) if args.eval_every else None
    summary = train(args.policy, args.data, args.out, preset=args.preset, steps=args.steps, resume=args.resume,
                    options=options, seed=args.seed, device=device, amp=args.amp, progress=not args.no_progress,
                    evaluator=evaluator, budget_s=None if args.budget_minutes is None else 60 * args.budget_minutes)
    if not summary:
        return 0  # a torchrun rank > 0: rank 0 reports for the run
    tr, va = summary.get("train") or {}, summary.get("val") or {}
    print(f"trained {args.policy} for {summary['steps_done']}/{summary['total_steps']} steps in "
          f"{summary['seconds']:.0f} s: train loss {tr.get('loss', float('nan')):.4f}"
          + (f", val loss {va['loss']:.4f}" if va else "") + f"; checkpoint {summary['checkpoint']}")
    if evaluator is not None:
        print(f"closed-loop success during training: {summary['train_eval_plot']} ({summary['train_eval']}); "
              f"best step {summary['best_step']} (whole-task success {summary['best_success']:.0%}), "
              f"checkpoint {summary['best']}")
    return 0
