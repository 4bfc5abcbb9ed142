"""``vitacbullet compare``: a paired comparison of two evaluations run on the same episode seeds."""
from __future__ import annotations

from vitacbullet.commands import input_path, positive_int
from vitacbullet.evaluation.results import compare_evals

HELP = ("paired comparison of two evaluations on the same seeds: the mean per-episode difference of a "
        "final ground-truth value (e.g. erased_fraction) with a 95-percent bootstrap interval")


def add_arguments(p):
    p.add_argument("a", type=input_path("evaluation"), help="eval folder (or its results.json): the method under test")
    p.add_argument("b", type=input_path("evaluation"), help="eval folder (or its results.json): the reference")
    p.add_argument("--key", default="erased_fraction",
                   help="per-episode final value to compare (default erased_fraction; see results.md)")
    p.add_argument("--resamples", type=positive_int, default=10_000, help="bootstrap resamples (default 10000)")


def run(args) -> int:
    r = compare_evals(args.a, args.b, args.key, n_resamples=args.resamples)
    lo, hi = r["ci95"]
    print(f"{args.key} over {r['episodes']} paired episodes: A {r['mean_a']:.3f}, B {r['mean_b']:.3f}, "
          f"A - B {r['diff']:+.3f} (95 % bootstrap interval {lo:+.3f} to {hi:+.3f})")
    return 0
