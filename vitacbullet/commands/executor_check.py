"""``vitacbullet executor-check``: each task's expert through the policies' executors, beside its direct success."""
from __future__ import annotations

from vitacbullet.algorithms.common.base import policy_names
from vitacbullet.commands import nonneg_int, output_file, positive_int
from vitacbullet.errors import VitacError
from vitacbullet.evaluation.executor_check import CHUNK_MODELS, CPU_ENV, executor_check, markdown, resolve_executors
from vitacbullet.io import read_json, write_json_atomic
from vitacbullet.tasks import task_class

HELP = ("run each task's expert through a policy family's executor (held or extrapolated chunks) and report "
        "its success next to the expert's direct success")


def add_arguments(p):
    p.add_argument("--task", nargs="+", required=True, metavar="T")
    p.add_argument("--episodes", type=positive_int, required=True, help="evaluation episodes per task (eval's seeds)")
    p.add_argument("--family", nargs="+", default=[], metavar="F",
                   help="check this policy family's default executor (act, dp, policy_consensus ...); "
                        "default: every family, unless --executor is given")
    p.add_argument("--executor", nargs="+", default=[], metavar="SPEC",
                   help="KIND:CHUNK[:X]: ensemble:25:0.01 (X the coefficient), queue:16:8 (X actions per chunk)")
    p.add_argument("--chunk-model", nargs="+", default=list(CHUNK_MODELS), choices=CHUNK_MODELS,
                   help="hold: the action held over the chunk; extrapolate: its last-step velocity carried on")
    p.add_argument("--seed", type=nonneg_int, default=0, help="selects eval's fixed list of episode seeds")
    p.add_argument("--max-steps", type=positive_int, default=None, help="episode length limit (default: the task's)")
    p.add_argument("--out", type=output_file("the executor check", ".json"), default=None,
                   help="JSON of every entry, written after each one")
    p.add_argument("--resume", action="store_true", help="keep the finished entries of an existing --out")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    for t in args.task:
        task_class(t)
    families = args.family or ([] if args.executor else list(policy_names()))
    specs = resolve_executors(families, args.executor)  # bad names and specs fail here, before any work
    env_kwargs = {**CPU_ENV, **({"max_steps": args.max_steps} if args.max_steps else {})}
    settings = {"episodes": args.episodes, "seed": args.seed, "max_steps": args.max_steps}
    report = {"settings": settings, "tasks": {}}
    if args.out is not None and args.out.exists():
        if not args.resume:
            raise VitacError(f"{args.out} exists; pass --resume to keep its finished entries or choose a new --out")
        old = read_json(args.out, "executor check")
        if old.get("settings") != settings:
            raise VitacError(f"--resume: {args.out} was made with {old.get('settings')}, not {settings}; "
                             "use the same --episodes, --seed and --max-steps or a new --out")
        report["tasks"] = dict(old.get("tasks", {}))

    def save(result):
        report["tasks"][result["task"]] = result
        if args.out is not None:
            write_json_atomic(args.out, report)

    results = [executor_check(t, args.episodes, specs, tuple(args.chunk_model), seed=args.seed,
                              env_kwargs=env_kwargs, progress=not args.no_progress, done=report["tasks"].get(t),
                              on_result=save) for t in args.task]
    print(markdown(results))
    if args.out is not None:
        print(f"wrote {args.out}")
    return 0
