"""An evaluation's results.json: reading it back, and the paired comparison of two evaluations."""
from __future__ import annotations

from pathlib import Path

from vitacbullet.errors import VitacError
from vitacbullet.evaluation.stats import paired_bootstrap, sign_test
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


def _paired_episodes(a, b, need=None) -> tuple:
    """The per-episode records of evaluations ``a`` and ``b`` (folders or results.json), episode-sorted and
    checked to share their seeds; ``need(f, episodes)`` may refuse one first."""
    runs = []
    for f in (a, b):
        res = read_results(f)
        eps = sorted(res["per_episode"], key=lambda e: e["episode"])
        if need is not None:
            need(f, eps)
        runs.append((f, res["seeds"][:len(eps)], eps))
    (fa, sa, ea), (fb, sb, eb) = runs
    if sa != sb:
        raise VitacError(f"{fa} and {fb} were run on different episode seeds, so they cannot be paired; "
                         "evaluate both with the same --seed and --episodes")
    return ea, eb


def compare_evals(a, b, key: str, n_resamples: int = 10_000, seed: int = 0) -> dict:
    """Paired comparison of two evaluations' per-episode ``final[key]`` (e.g. ``erased_fraction``):
    ``a`` and ``b`` are eval folders or their ``results.json``; they must share the episode seeds."""

    def need(f, eps):
        if any(key not in e.get("final", {}) for e in eps):
            have = sorted(eps[0].get("final", {})) if eps else []
            raise VitacError(f"{f}: not every episode records final[{key!r}] (it has: {', '.join(have)})")

    ea, eb = _paired_episodes(a, b, need)
    return dict(paired_bootstrap([e["final"][key] for e in ea], [e["final"][key] for e in eb], n_resamples, seed),
                key=key)


def compare_stages(a, b, n_resamples: int = 10_000, seed: int = 0) -> dict:
    """Paired comparison of two evaluations' outcomes, for any task: whole-task success as the episodes
    only A and only B completed with the exact sign test, and the stages reached per episode (a count,
    0 to the number of stages) as a mean difference with its bootstrap interval."""
    ea, eb = _paired_episodes(a, b)
    stage = list(ea[0]["stages"])[-1] if ea else "whole_task"
    a_only = sum(bool(x["stages"][stage]) and not y["stages"][stage] for x, y in zip(ea, eb))
    b_only = sum(bool(y["stages"][stage]) and not x["stages"][stage] for x, y in zip(ea, eb))
    reached = paired_bootstrap([sum(map(bool, e["stages"].values())) for e in ea],
                               [sum(map(bool, e["stages"].values())) for e in eb], n_resamples, seed)
    return {"episodes": len(ea), "stage": stage, "a_only": a_only, "b_only": b_only,
            "sign_test_p": sign_test(a_only, b_only), "stages_reached": reached}


def compare_outcomes(a, b, key: str | None = None, n_resamples: int = 10_000, seed: int = 0) -> dict:
    """``compare_stages`` and, under ``key``, ``compare_evals`` of ``final[key]``; ``key`` None: the erased
    fraction where every episode of both evaluations records it (the whiteboard), else no value."""
    out = compare_stages(a, b, n_resamples, seed)
    if key is None:
        ea, eb = _paired_episodes(a, b)
        key = "erased_fraction" if all("erased_fraction" in e.get("final", {}) for e in ea + eb) else None
    if key is not None:
        out[key] = compare_evals(a, b, key, n_resamples, seed)
    return out
