"""Small statistics for evaluation results: success-rate intervals and paired comparisons."""
from __future__ import annotations

import math


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score 95 % interval of a binomial proportion (well-behaved at 0 % and 100 %)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def paired_bootstrap(a, b, n_resamples: int = 10_000, seed: int = 0) -> dict:
    """Mean of ``a - b`` over paired episodes (the same seeds) with a percentile-bootstrap 95 % interval.

    Pairing matters here: every method meets the same initial states, so the episode-to-episode
    spread of the task cancels in the difference and the interval is much narrower than two
    independent ones.
    """
    import numpy as np

    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"paired_bootstrap needs two equal-length 1-d samples, got {a.shape} and {b.shape}")
    d = a - b
    idx = np.random.default_rng(seed).integers(0, d.size, (n_resamples, d.size))
    lo, hi = np.percentile(d[idx].mean(1), [2.5, 97.5])
    return {"mean_a": float(a.mean()), "mean_b": float(b.mean()), "diff": float(d.mean()),
            "ci95": [float(lo), float(hi)], "episodes": int(d.size)}


def compare_evals(a, b, key: str, n_resamples: int = 10_000, seed: int = 0) -> dict:
    """Paired comparison of two evaluations' per-episode ``final[key]`` (e.g. ``erased_fraction``):
    ``a`` and ``b`` are eval folders or their ``results.json``; they must share the episode seeds."""
    from vitacbullet.evaluation.rollout import read_results
    from vitacbullet.errors import VitacError

    runs = []
    for f in (a, b):
        res = read_results(f)
        eps = sorted(res["per_episode"], key=lambda e: e["episode"])
        if any(key not in e.get("final", {}) for e in eps):
            have = sorted(eps[0].get("final", {})) if eps else []
            raise VitacError(f"{f}: not every episode records final[{key!r}] (it has: {', '.join(have)})")
        runs.append((f, res["seeds"][:len(eps)], [e["final"][key] for e in eps]))
    (fa, sa, va), (fb, sb, vb) = runs
    if sa != sb:
        raise VitacError(f"{fa} and {fb} were run on different episode seeds, so they cannot be paired; "
                         "evaluate both with the same --seed and --episodes")
    return dict(paired_bootstrap(va, vb, n_resamples, seed), key=key)
