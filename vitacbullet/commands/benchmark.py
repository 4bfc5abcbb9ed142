"""``vitacbullet benchmark``: demos -> train every method -> evaluate; writes the paper's tables."""
from __future__ import annotations

from vitacbullet.backends import add_backend_arguments
from vitacbullet.benchmark.cells import Benchmark
from vitacbullet.training.devices import add_device_argument
from vitacbullet.commands import expert_options_help, nonneg_int, output_dir, positive_float, positive_int
from vitacbullet.commands.demos import parse_expert_options
from vitacbullet.errors import VitacError
from vitacbullet.tasks import task_names

HELP = "run the paper's tables end to end (demos, training, evaluation) with resumable cells"


def add_arguments(p):
    p.add_argument("--preset", default="cpu", help="tiny | cpu | paper")
    p.add_argument("--out", required=True, type=output_dir("a benchmark"))
    p.add_argument("--tasks", nargs="*", default=None, help=" ".join(task_names()) + " (default: each table's own)")
    p.add_argument("--methods", nargs="*", default=None, help="method names (see README: act, dp, vitacmotor_base, ...)")
    p.add_argument("--tables", nargs="*", default=None, help="table1 table2 table3 table4 robustness")
    p.add_argument("--episodes", type=positive_int, default=15, help="evaluation episodes per cell")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="training steps per method (default: the cpu preset's time budget, else the preset's steps)")
    p.add_argument("--budget-minutes", type=positive_float, default=None, metavar="M",
                   help="minutes of optimizer steps per training cell, each method's steps set from its own "
                        "measured step time (default: 30 at the cpu preset; none at tiny and paper)")
    p.add_argument("--demo-episodes", type=positive_int, default=None, help="demos per task (default: the paper's counts)")
    p.add_argument("--steps-from", default=None, metavar="BENCH",
                   help="each training trains for the steps the same training cell of benchmark BENCH did (equal "
                        "training to BENCH's on any machine, where a time budget buys other step counts); with --resume it "
                        "sets only the trainings still to run, and the benchmark keeps its own settings")
    p.add_argument("--max-steps", type=positive_int, default=None, help="evaluation episode length limit")
    p.add_argument("--workers", type=positive_int, default=1, help="env processes for demos (and, split over --jobs, evaluation)")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="training/evaluation cells run at once, each in its own process on cores/jobs threads "
                        "(2 on a 2-core machine: about twice the throughput; README)")
    p.add_argument("--select-every", type=positive_int, default=None, metavar="K",
                   help="roll each training out every K steps (with --select-episodes) on seeds apart from the "
                        "evaluation's, and evaluate its best checkpoint by those rollouts (RUN/best)")
    p.add_argument("--select-episodes", type=positive_int, default=None, metavar="M",
                   help="episodes per rollout of --select-every")
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--report-only", action="store_true",
                   help="only rebuild the tables from the finished cells in --out (implies --resume)")
    p.add_argument("--expert-option", action="append", default=[], metavar="NAME=VALUE",
                   help="a setting of the experts that record the demos, for each chosen task whose expert has it "
                        "(as for `vitacbullet demos`: " + expert_options_help() + ")")
    add_device_argument(p)
    add_backend_arguments(p)
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    if (args.select_every is None) != (args.select_episodes is None):
        raise VitacError("--select-every and --select-episodes go together: give both (e.g. --select-every 1000 "
                         "--select-episodes 5) or neither")
    select = None if args.select_every is None else (args.select_every, args.select_episodes)
    b = Benchmark(args.out, preset=args.preset, episodes=args.episodes, tasks=args.tasks, methods=args.methods,
                  tables=args.tables, resume=args.resume or args.report_only, steps=args.steps, workers=args.workers,
                  seed=args.seed, jobs=args.jobs, expert_options=parse_expert_options(args.expert_option),
                  progress=not args.no_progress, demo_episodes=args.demo_episodes, max_steps=args.max_steps,
                  budget_minutes=args.budget_minutes, steps_from=args.steps_from, report_only=args.report_only, select=select, device=args.device,
                  backend=args.backend, address=args.address)
    b.run()
    print((args.out / "benchmark.md").read_text())
    print(f"wrote {args.out / 'benchmark.json'}, {args.out / 'benchmark.md'} and bar charts in {args.out}")
    return 0
