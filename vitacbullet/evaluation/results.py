"""An evaluation's results.json: reading it back, and the paired comparison of two evaluations."""
from __future__ import annotations

from pathlib import Path

from vitacbullet.errors import VitacError
from vitacbullet.evaluation.stats import paired_bootstrap
from vitacbullet.io import read_json


def read_results(path) -> dict:
    """An evaluation's ``results.json`` (``path``: the eval folder or the file), checked to be one."""
    f = Path(path)
    f = f / "results.json" if f.is_dir() else f
    r = read_json(f, "evaluation results")
    if not isinstance(r, dict) or not all(k in r for k in ("task", "seeds", "per_episode")):
        raise VitacError(f"{f} is not an evaluation results.json (no task/seeds/per_episode); "
                         "pass the results.json that vitacbullet eval writes")
    return r


def compare_evals(a, b, key: str, n_resamples: int = 10_000, seed: int = 0) -> dict:
    """Paired comparison of two evaluations' per-episode ``final[key]`` (e.g. ``erased_fraction``):
    ``a`` and ``b`` are eval folders or their ``results.json``; they must share the episode seeds."""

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
