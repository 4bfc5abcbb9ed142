"""The executor check: can a perfect policy succeed through the pipeline a learned one runs in?

Each task's scripted expert acts in the policy's place, on the evaluation's own episodes
(``episode_seed(EVAL_BASE + seed, k)``, as ``vitacbullet eval --seed S``). At every step its action ``a``
(closed loop, on the state the executed actions produced) becomes the chunk a policy without foresight
could predict, and that chunk goes through a real executor (``make_executor``), called as
``ChunkPolicy.act`` calls it; the executor's output is what the env runs. The two chunk models bracket
such a policy (K = the executor's chunk size):

- ``hold``: K copies of ``a``;
- ``extrapolate``: ``a + k·(a − a_prev)`` for k = 0..K−1 (entry k is the action for k steps ahead),
  the last step's velocity carried on (``a_prev = a`` at the first step, so the first chunk is held).

A perfect chunk is the same in env units whichever action frame (absolute or per-step relative) the
policy predicts in, so this check holds for both. Each (executor, chunk model) is reported next to the
expert acting directly (``direct``): success with a Wilson interval, per-stage successes, failure
counts, and the ratio to the direct success (``keeps_95``: the ratio is at least 0.95).
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import torch
from tqdm import tqdm

from vitacbullet.algorithms.common.base import policy_class
from vitacbullet.algorithms.common.executor import ENSEMBLE_COEFF, make_executor, predict_rows
from vitacbullet.envs.base import VitacEnv
from vitacbullet.envs.torchrl_env import episode_seed
from vitacbullet.errors import VitacError, check_choice
from vitacbullet.evaluation.rollout import EVAL_BASE, summarize
from vitacbullet.evaluation.stats import wilson_interval
from vitacbullet.tasks import failure_counts, task_class

CHUNK_MODELS = ("hold", "extrapolate")
EXECUTOR_KINDS = ("ensemble", "queue")
# the cpu preset's demo settings (benchmark/cells.py DEMO_SETTINGS["cpu"], equal by test), written out
# because evaluation must not import the benchmark, which imports it
CPU_ENV = {"camera_hw": (64, 64)}
KEEP = 0.95  # the share of the expert's direct success a default executor must keep (DESIGN.md)
SPEC_FORM = ("write KIND:CHUNK[:X[:S]], KIND ensemble or queue, e.g. ensemble:25:0.01 (X: the ensemble's "
             "coefficient; S: its bilateral scale, ensemble:10:0.01:0.01) or queue:16:8 (X: actions run per chunk)")


@dataclasses.dataclass(frozen=True)
class ExecutorSpec:
    """One executor: ``param`` is the ensemble's coefficient or the queue's actions per chunk, ``scale``
    the ensemble's bilateral scale (0: off); ``families`` are the policy families whose default it is."""

    kind: str
    chunk_size: int
    param: float
    families: tuple = ()
    scale: float = 0.0

    @property
    def name(self) -> str:
        return f"{self.kind}:{self.chunk_size}:{self.param:g}" + (f":{self.scale:g}" if self.scale else "")

    def make(self):
        if self.kind == "queue":
            return make_executor("queue", self.chunk_size, int(self.param))
        return make_executor("ensemble", self.chunk_size, coeff=self.param, scale=self.scale)


def parse_executor(text: str) -> ExecutorSpec:
    """``KIND:CHUNK[:X]`` (``SPEC_FORM``) as an ExecutorSpec; anything else is a one-line VitacError."""
    parts = str(text).split(":")
    if len(parts) not in (2, 3, 4) or parts[0] not in EXECUTOR_KINDS or (len(parts) == 4 and parts[0] == "queue"):
        raise VitacError(f"bad executor spec {text!r}; {SPEC_FORM}")
    try:
        k = int(parts[1])
        x = float(parts[2]) if len(parts) >= 3 else (k if parts[0] == "queue" else ENSEMBLE_COEFF)
        scale = float(parts[3]) if len(parts) == 4 else 0.0
    except ValueError:
        raise VitacError(f"bad executor spec {text!r}: CHUNK and X must be numbers; {SPEC_FORM}") from None
    if k < 1:
        raise VitacError(f"bad executor spec {text!r}: the chunk size must be at least 1; {SPEC_FORM}")
    if not math.isfinite(x):
        raise VitacError(f"bad executor spec {text!r}: X must be a finite number; {SPEC_FORM}")
    if not (math.isfinite(scale) and scale >= 0):
        raise VitacError(f"bad executor spec {text!r}: S must be a number >= 0; {SPEC_FORM}")
    if parts[0] == "queue" and (x != int(x) or not 1 <= x <= k):
        raise VitacError(f"bad executor spec {text!r}: a queue runs a whole number of actions per chunk, "
                         f"1..{k}; {SPEC_FORM}")
    return ExecutorSpec(parts[0], k, int(x) if parts[0] == "queue" else x, scale=scale)


def family_executor(family: str) -> ExecutorSpec:
    """The default executor of policy ``family`` at the ``cpu`` preset, read from its config class.

    A config without an ``executor`` field (the diffusion family) runs a queue of ``n_action_steps`` of
    its ``horizon``; the ACT family's ``n_action_steps`` 0 means the whole chunk."""
    cfg = policy_class(family).config_class.from_preset("cpu")
    chunk = int(cfg.chunk_size if hasattr(cfg, "chunk_size") else cfg.horizon)
    kind = getattr(cfg, "executor", "queue")
    if kind == "queue":
        return ExecutorSpec("queue", chunk, int(getattr(cfg, "n_action_steps", 0) or chunk), (family,))
    return ExecutorSpec(kind, chunk, float(getattr(cfg, "ensemble_coeff", ENSEMBLE_COEFF)), (family,),
                        float(getattr(cfg, "ensemble_scale", 0.0)))


def resolve_executors(families=(), specs=()) -> list:
    """The executors to check: each family's default and each spec (strings or ExecutorSpecs), one entry
    per distinct executor with the families it serves."""
    out: dict = {}
    for e in [family_executor(f) for f in families] + [parse_executor(s) if isinstance(s, str) else s
                                                      for s in specs]:
        key = (e.kind, e.chunk_size, e.param, e.scale)
        prev = out.get(key)
        fams = (prev.families if prev else ()) + tuple(f for f in e.families if not prev or f not in prev.families)
        out[key] = dataclasses.replace(e, families=fams)
    return list(out.values())


def no_foresight_chunk(a: torch.Tensor, a_prev: torch.Tensor, k: int, model: str) -> torch.Tensor:
    """The (K, A) chunk of chunk model ``model`` (module docstring) for this step's action ``a``."""
    if model == "hold":
        return a.expand(k, -1).clone()
    steps = torch.arange(k, dtype=a.dtype)[:, None]
    return a + steps * (a - a_prev)


def expert_episode(env, seed: int, executor=None, spec=None, model=None, observe=None) -> dict:
    """One episode of the expert of ``env`` (a VitacEnv with an expert), directly (``executor`` None) or
    through ``executor`` with ``spec``'s chunk size and chunk model ``model``."""
    _, info = env.reset(seed=seed)
    if executor is not None:
        executor.reset()
    a_prev, steps = None, 0
    while True:
        a_np = np.asarray(info["privileged"]["expert_action"], np.float32)
        if executor is None:
            act = a_np
        else:
            a = torch.from_numpy(a_np)
            chunk = no_foresight_chunk(a, a if a_prev is None else a_prev, spec.chunk_size, model)
            # the executor asks for chunks as in ChunkPolicy.act: one row at a time, by row index
            act = executor(1, lambda rows: predict_rows(lambda r: chunk[None], rows))[0].numpy()
            a_prev = a
        if observe is not None:
            observe(a_np, act)
        _, _, term, trunc, info = env.step(act)
        steps += 1
        if term or trunc:
            return {"seed": seed, "steps": steps, "success": bool(info["success"]), "failure": info["failure"],
                    "stages": {s: bool(v) for s, v in info["stage"].items()}}


def _entry(records: list, stages, direct: dict | None, **head) -> dict:
    n, k = len(records), sum(r["success"] for r in records)
    lo, hi = wilson_interval(k, n)
    out = {**head, "episodes": n, "successes": k, "success": k / n, "ci95": [round(lo, 4), round(hi, 4)],
           "stages": summarize(records, stages), "failures": failure_counts(records)}
    if direct is not None:
        # undefined where the expert itself never succeeds: nothing to keep
        ratio = out["success"] / direct["success"] if direct["success"] else None
        out.update(ratio_to_direct=None if ratio is None else round(ratio, 4),
                   keeps_95=None if ratio is None else ratio >= KEEP)
    return out


def executor_check(task: str, episodes: int, executors, chunk_models=CHUNK_MODELS, seed: int = 0,
                   env_kwargs: dict | None = None, progress: bool = True, done: dict | None = None,
                   on_result=None, observe=None) -> dict:
    """Run ``task``'s expert directly and through each of ``executors`` (ExecutorSpecs or spec strings)
    with each chunk model, on ``episodes`` evaluation episodes (module docstring).

    ``env_kwargs`` go to ``VitacEnv`` (default: the ``cpu`` preset's demo settings; the physics does not
    depend on the image sizes). ``done``: an earlier result of this check with the same settings, whose
    entries are kept, not run again. ``on_result(result)`` is called after each entry (to save
    finished work). ``observe(entry, k, expert_action, executed_action)`` is called at every step, with
    ``entry`` ("direct", None) or (executor name, chunk model), for tests and analyses.
    """
    tcls = task_class(task)
    if int(episodes) < 1:
        raise VitacError(f"episodes must be at least 1, got {episodes}")
    if not chunk_models:
        raise VitacError(f"no chunk model to check; choose from: {', '.join(CHUNK_MODELS)}")
    for m in chunk_models:
        check_choice("chunk model", m, CHUNK_MODELS)
    specs = resolve_executors(specs=executors)
    if not specs:
        raise VitacError("no executor to check; name a --family or an --executor KIND:CHUNK[:X]")
    env_kwargs = dict(CPU_ENV if env_kwargs is None else env_kwargs)
    seeds = [episode_seed(EVAL_BASE + int(seed), k) for k in range(int(episodes))]
    result = {"task": task, "task_revision": tcls.revision, "episodes": int(episodes), "seed": int(seed),
              "seeds": seeds, "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in env_kwargs.items()},
              "direct": None, "runs": []}
    if done and done.get("task_revision") != tcls.revision:
        raise VitacError(f"the kept {task} entries were made with revision {done.get('task_revision')} of the task, "
                         f"this version's is {tcls.revision}; run the check again into a new --out")
    kept = {(r["executor"], r["chunk_model"]): r for r in (done or {}).get("runs", [])}
    plan = [(s, m) for s in specs for m in chunk_models if (s.name, m) not in kept]
    direct = (done or {}).get("direct")
    todo = len(plan) + (direct is None)
    bar = tqdm(total=todo * len(seeds), desc=f"executor-check {task}", unit="ep", disable=not progress)
    env = VitacEnv(task, expert=True, **env_kwargs) if todo else None
    try:
        def run(spec, model):
            key = ("direct", None) if spec is None else (spec.name, model)
            bar.set_postfix_str(key[0] if spec is None else f"{key[0]} {model}")
            t0, records = time.time(), []
            executor = None if spec is None else spec.make()  # one per entry, reset per episode as in eval
            for k, s in enumerate(seeds):
                obs = None if observe is None else (lambda a, x, k=k: observe(key, k, a, x))
                records.append({"episode": k, **expert_episode(env, s, executor, spec, model, obs)})
                bar.update(1)
            return records, round(time.time() - t0, 1)

        if direct is None:
            records, secs = run(None, None)
            direct = _entry(records, tcls.stages, None, executor="direct", families=[], chunk_model=None,
                            seconds=secs, per_episode=records)
        result["direct"] = direct
        if on_result is not None:
            on_result(result)
        for spec in specs:
            for m in chunk_models:
                if (spec.name, m) in kept:
                    entry = dict(kept[(spec.name, m)], families=list(spec.families))
                else:
                    records, secs = run(spec, m)
                    entry = _entry(records, tcls.stages, direct, executor=spec.name, families=list(spec.families),
                                   chunk_model=m, seconds=secs, per_episode=records)
                result["runs"].append(entry)
                if on_result is not None:
                    on_result(result)
    finally:
        bar.close()
        if env is not None:
            env.close()
    return result


def markdown(results: list) -> str:
    """The table of one or more ``executor_check`` results: each executor's success beside the direct one."""
    lines = ["| task | executor | families | chunk model | success | ratio to direct | keeps ≥ 95 % |",
             "|---|---|---|---|---|---|---|"]
    for res in results:
        d = res["direct"]
        lines.append(f"| {res['task']} | direct (the expert) | | | {_rate(d)} | 1 | |")
        for r in res["runs"]:
            ratio = "n/a" if r["ratio_to_direct"] is None else f"{r['ratio_to_direct']:.2f}"
            keeps = "n/a" if r["keeps_95"] is None else ("yes" if r["keeps_95"] else "**no**")
            lines.append(f"| {res['task']} | `{r['executor']}` | {', '.join(r['families'])} | {r['chunk_model']} | "
                         f"{_rate(r)} | {ratio} | {keeps} |")
    return "\n".join(lines) + "\n"


def _rate(e: dict) -> str:
    fails = ", ".join(f"{k} {v}" for k, v in e["failures"].items())
    return f"{e['successes']}/{e['episodes']} ({100 * e['success']:.0f} %)" + (f"; {fails}" if fails else "")
