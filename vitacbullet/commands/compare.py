"""``vitacbullet compare``: a paired comparison of two evaluations run on the same episode seeds."""
from __future__ import annotations

from vitacbullet.commands import input_path, positive_int
from vitacbullet.evaluation.results import compare_outcomes

HELP = ("paired comparison of two evaluations on the same seeds: the episodes only one completed (exact sign "
        "test), and the mean per-episode difference of stages reached and of a final ground-truth value (e.g. "
        "erased_fraction) with 95-percent bootstrap intervals")


def add_arguments(p):
    p.add_argument("a", type=input_path("evaluation"), help="eval folder (or its results.json): the method under test")
    p.add_argument("b", type=input_path("evaluation"), help="eval folder (or its results.json): the reference")
    p.add_argument("--key", default=None,
                   help="per-episode final value to compare as well (e.g. erased_fraction, see results.md; "
                        "default: erased_fraction where both evaluations record it)")
    p.add_argument("--resamples", type=positive_int, default=10_000, help="bootstrap resamples (default 10000)")


def run(args) -> int:
    st = compare_outcomes(args.a, args.b, args.key, n_resamples=args.resamples)
    r = st["stages_reached"]
    print(f"{st['stage']} over {st['episodes']} paired episodes: only A {st['a_only']}, only B {st['b_only']} "
          f"(exact sign test p = {st['sign_test_p']:.3g}); stages reached A {r['mean_a']:.2f}, B {r['mean_b']:.2f}, "
          f"A - B {r['diff']:+.2f} (95 % bootstrap interval {r['ci95'][0]:+.2f} to {r['ci95'][1]:+.2f})")
    for key, r in st.items():
        if isinstance(r, dict) and r.get("key") == key:
            lo, hi = r["ci95"]
            print(f"{key} over {r['episodes']} paired episodes: A {r['mean_a']:.3f}, B {r['mean_b']:.3f}, "
                  f"A - B {r['diff']:+.3f} (95 % bootstrap interval {lo:+.3f} to {hi:+.3f})")
    return 0
