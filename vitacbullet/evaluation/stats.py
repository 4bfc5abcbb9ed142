"""Small statistics for evaluation results: success-rate intervals and paired comparisons."""
from __future__ import annotations

import math

import numpy as np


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
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"paired_bootstrap needs two equal-length 1-d samples, got {a.shape} and {b.shape}")
    d = a - b
    idx = np.random.default_rng(seed).integers(0, d.size, (n_resamples, d.size))
    lo, hi = np.percentile(d[idx].mean(1), [2.5, 97.5])
    return {"mean_a": float(a.mean()), "mean_b": float(b.mean()), "diff": float(d.mean()),
            "ci95": [float(lo), float(hi)], "episodes": int(d.size)}


def sign_test(a_only: int, b_only: int) -> float:
    """Exact two-sided sign (McNemar) test of paired successes: ``a_only`` episodes only A completed,
    ``b_only`` only B; the probability of a split at least this uneven if either is equally likely."""
    n, k = int(a_only) + int(b_only), min(int(a_only), int(b_only))
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)
