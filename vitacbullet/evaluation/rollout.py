"""Closed-loop evaluation of a checkpoint: the same fixed episode seeds for every method.

``evaluate`` (a checkpoint) runs its episodes in this process with ``workers=1``, and as independent
one-env processes with ``workers=N`` or on Ray (vitacbullet/backends.py). ``evaluate_policy`` rolls
out a policy already in memory (evaluation during training), in a torchrl ``ParallelEnv`` of
``workers`` envs with the TMC transform inside each: the policy acts on the whole batch and its
executor is reset per env row when that row's episode ends. Episode k of an evaluation seeded S
always starts from ``episode_seed(EVAL_BASE + S, k)``, whichever method, worker count or resume, so
methods are compared on identical initial states.
Every finished episode is written at once (``OUT/episodes/0007.json``): ``--resume`` keeps them.
"""
from __future__ import annotations

import functools
from pathlib import Path

import cv2
import torch
from torchrl.envs import ParallelEnv, SerialEnv
from tqdm import tqdm

from vitacbullet.algorithms.common.executor import ENSEMBLE_COEFF
from vitacbullet.backends import check_backend, pool_for, run_all
from vitacbullet.envs import make_env
from vitacbullet.envs.base import check_scene_options
from vitacbullet.envs.torchrl_env import episode_seed
from vitacbullet.errors import VitacError, check_choice
from vitacbullet.evaluation.frames import compose_frame
from vitacbullet.evaluation.stats import wilson_interval
from vitacbullet.evaluation.video import write_mp4
from vitacbullet.io import holds_dir, read_json, write_json_atomic
from vitacbullet.schema import LIGHTING_MODES, VARIATIONS
from vitacbullet.tactile.config import check_sensor_revision
from vitacbullet.tasks import check_task_revision, failure_counts, failure_names, task_class
from vitacbullet.training.checkpoint import load_policy
from vitacbullet.training.devices import resolve_device

EVAL_BASE = 1_000_000  # keeps evaluation seeds apart from demonstration seeds
# evaluation during training (vitacbullet/evaluation/during_training.py) picks checkpoints on these: apart
# from the demos' seeds and from EVAL_BASE's, so the checkpoint it keeps is never chosen on the episodes
# `vitacbullet eval` reports (both bases leave room for a million run seeds)
TRAIN_EVAL_BASE = 2_000_000


def env_kwargs_for(config: dict) -> dict:
    """The env layout a checkpoint was trained on (its dataset's resolutions)."""
    kw = {}
    shapes = config.get("obs_shapes", {})
    if "pixels/third" in shapes:
        kw["camera_hw"] = tuple(shapes["pixels/third"][:2])
    # tactile (h, w, 3), TMC (h, w), flows (h, w, 2): whichever the policy reads fixes the gel camera's size
    for k in ("tactile/left", "tmc/left", "flow/left/cumulative", "flow/left/transient"):
        if k in shapes:
            kw["tactile_hw"] = tuple(shapes[k][-2:] if k.startswith("tmc") else shapes[k][-3:-1])
            break
    ds = config.get("data") or {}
    res = ds.get("resolutions") if isinstance(ds, dict) else None
    if res:
        kw.setdefault("camera_hw", tuple(res["camera"]))
        kw.setdefault("tactile_hw", tuple(res["tactile"]))
    return kw


def make_eval_env(task: str, schedule: dict, env_kwargs: dict, flows: bool):
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    return make_env(task, tmc=True, flows=flows, attempt_schedule=schedule, **env_kwargs)


def summarize(episodes: list, stages: tuple) -> dict:
    n = len(episodes)
    out = {}
    for s in stages:
        k = sum(bool(e["stages"][s]) for e in episodes)
        lo, hi = wilson_interval(k, n)
        out[s] = {"success": k / n if n else 0.0, "successes": k, "ci95": [round(lo, 4), round(hi, 4)]}
    return out


@holds_dir("out", "an evaluation")
def evaluate(checkpoint, episodes: int, out, lighting: str = "none", variation: str = "none", video: int = 0,
             workers: int = 1, seed: int = 0, resume: bool = False, progress: bool = True,
             max_steps: int | None = None, task: str | None = None, executor: str | None = None,
             n_action_steps: int | None = None, position: int | None = None, observe=None,
             ensemble_coeff: float | None = None, ensemble_scale: float | None = None, device: str = "cpu",
             backend: str = "local", address: str | None = None, scene: dict | None = None) -> dict:
    """Evaluate ``checkpoint`` on ``episodes`` fixed-seed episodes into ``out`` (module docstring).

    ``observe(k, row)``: called at every step with episode k's row: the observation and the ``action``
    the policy chose for it, for analyses that record what a policy did step by step (``bulb_yaw
    --trace``, ``pencil_trace``).

    ``workers`` > 1 or ``backend="ray"``: each episode is a task of a local process pool or of Ray
    (vitacbullet/backends.py, ``workers`` at a time; Ray at ``address`` or a local instance), with the
    same outcome as in this process, episode for episode.

    ``device``: where the policy runs (the env stays on the CPU); outcomes on a GPU can differ from the
    CPU's, because contact amplifies the last bits of a float, so compare runs on one device.

    ``scene``: the task's scene options ({name: number}, ``Task.scene_options``; e.g. the whiteboard's
    ``board_height_mm``), recorded in settings.json and results.json; None: the task's own scene.
    """
    check_choice("lighting mode", lighting, LIGHTING_MODES)
    check_choice("variation", variation, VARIATIONS)
    if episodes < 1 or workers < 1:
        raise VitacError("--episodes and --workers must be at least 1")
    check_backend(backend)
    torch.set_num_threads(1)
    execution = (executor, n_action_steps, ensemble_coeff, ensemble_scale)
    policy = _load(checkpoint, resolve_device(device), execution)
    cfg = policy.config
    ckpt_task = cfg.get("task")
    if task is not None and ckpt_task is not None and task != ckpt_task:
        raise VitacError(f"checkpoint {checkpoint} was trained on {ckpt_task!r}, not {task!r}; "
                         "evaluate it on its own task or train one for this task")
    task = task or ckpt_task
    if task is None:
        raise VitacError(f"checkpoint {checkpoint} does not record its task; pass --task")
    tcls = task_class(task)
    scene = check_scene_options(task, scene)
    check_task_revision(task, cfg.get("data", {}).get("task_revision", 1), f"checkpoint {checkpoint}",
                        "train it again on demos of this version")
    check_sensor_revision(cfg.get("data", {}).get("sensor_revision"), f"checkpoint {checkpoint}",
                          "train it again on demos of this version")
    out = Path(out)
    settings = {"checkpoint": str(Path(checkpoint).resolve()), "task": task, "lighting": lighting,
                "variation": variation, "seed": seed, "policy": cfg["policy"], "episodes": episodes,
                "executor": cfg.get("executor"), "n_action_steps": cfg.get("n_action_steps"),
                **_ensemble_setting(cfg), **({"device": str(policy.device)} if policy.device.type != "cpu" else {}),
                **({"scene_options": scene} if scene else {})}  # only when set: older settings still resume
    ep_dir = out / "episodes"
    if ep_dir.exists() and any(ep_dir.iterdir()) and not resume:
        raise VitacError(f"{out} already holds evaluation episodes; pass --resume or choose a new --out")
    if resume and (out / "settings.json").exists():
        old = read_json(out / "settings.json", "evaluation settings")
        keys = (set(old) | set(settings)) - {"episodes"}  # a key only one side has (scene_options) differs too
        if {k: old.get(k) for k in keys} != {k: settings.get(k) for k in keys}:
            raise VitacError(f"--resume: {out / 'settings.json'} describes another evaluation ({old}); "
                             "use the same arguments or a new --out")
    ep_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "settings.json", settings)
    done = {}
    for f in ep_dir.glob("*.json"):
        r = read_json(f, "episode result")
        done[int(r["episode"])] = r
    if observe is not None and backend == "ray":
        raise VitacError("a step-by-step trace (observe) runs in this process; drop --backend ray")
    # a trace watches every step here, so its workers stay envs of this process (ParallelEnv)
    pool = None
    if observe is None and (backend == "ray" or workers > 1) and len(done) < episodes:
        check_layout(policy, task, lighting, variation, max_steps, scene)
        pool = pool_for(backend, workers, address)
    if pool is not None:
        jobs = [(str(checkpoint), str(policy.device), execution, task, EVAL_BASE + int(seed), str(out), k, lighting,
                 variation, video, max_steps, scene) for k in range(episodes) if k not in done]
        bar = tqdm(total=len(jobs), desc=f"eval {cfg['policy']} ({workers} workers)", unit="ep",
                   disable=not progress, position=position)

        def finished(job, rec):
            done[rec["episode"]] = rec
            bar.update(1)

        try:
            run_all(pool, eval_episode, jobs, finished, limit=workers)
        finally:
            bar.close()
        results = [done[k] for k in sorted(done) if k < episodes]
    else:
        results = evaluate_policy(policy, task, episodes, EVAL_BASE + int(seed), out, done=done, lighting=lighting,
                                  variation=variation, video=video, workers=workers, max_steps=max_steps,
                                  progress=progress, position=position, observe=observe, scene=scene)
    summary = {"task": task, "task_revision": tcls.revision, "policy": cfg["policy"], "options": cfg.get("options", {}),
               "executor": cfg.get("executor"), "n_action_steps": cfg.get("n_action_steps"), **_ensemble_setting(cfg),
               "checkpoint": str(checkpoint), "lighting": lighting, "variation": variation, "scene_options": scene,
               "seed": seed,
               "episodes": len(results), "stages": summarize(results, tcls.stages),
               "failures": failure_counts(results), "per_episode": results,
               "seeds": [episode_seed(EVAL_BASE + int(seed), k) for k in range(episodes)],
               "videos": sorted(str(p) for p in out.glob("videos/*.mp4"))}
    write_json_atomic(out / "results.json", summary)
    (out / "results.md").write_text(results_markdown(summary))
    return summary


def _load(checkpoint, device: str, execution: tuple):
    """The checkpoint's policy on ``device``, with ``execution`` = (executor, n_action_steps,
    ensemble_coeff, ensemble_scale) where any is given (else the checkpoint's own)."""
    policy = load_policy(checkpoint, device)
    if any(x is not None for x in execution):
        policy.set_executor(*execution)
    return policy


def eval_episode(checkpoint: str, device: str, execution: tuple, task: str, base: int, out: str, k: int,
                 lighting: str, variation: str, video: int, max_steps: int | None, scene: dict | None = None) -> dict:
    """Episode ``k`` alone, written into ``out`` as ``evaluate`` writes it (a Ray task of ``eval --backend
    ray``); its record."""
    torch.set_num_threads(1)
    policy = _load(checkpoint, device, execution)
    return evaluate_policy(policy, task, k + 1, base, Path(out), lighting=lighting, variation=variation,
                           video=video, max_steps=max_steps, progress=False, todo=[k], scene=scene)[0]


def evaluate_policy(policy, task: str, episodes: int, base: int, out=None, done: dict | None = None,
                    lighting: str = "none", variation: str = "none", video: int = 0, workers: int = 1,
                    max_steps: int | None = None, progress: bool = True, position: int | None = None,
                    observe=None, todo: list | None = None, scene: dict | None = None) -> list:
    """Roll an in-memory ``policy`` out on episodes 0..episodes-1 of ``task``, episode k from
    ``episode_seed(base, k)``, in the env layout of its data (``env_kwargs_for``); returns their records.

    ``done``: records already finished (episode -> record, filled in place; those are not run again).
    ``out``: each record is written to ``out/episodes/0007.json`` as it ends, and the first ``video``
    episodes to ``out/videos``; None keeps the records in memory only (evaluation during training).
    ``todo``: run only these episodes (default: every one not in ``done``). ``scene``: the task's scene
    options (``evaluate``).
    """
    tcls = task_class(task)
    done = {} if done is None else done
    video = video if out is not None else 0
    cfg = policy.config
    todo = [k for k in range(episodes) if k not in done] if todo is None else sorted(todo)
    env_kwargs, flows = _env_layout(cfg, lighting, variation, max_steps, scene)
    names = failure_names(tcls)
    videos = {}
    if todo:
        w = min(workers, len(todo))
        skip = [k for k in range(episodes) if k not in todo]
        fns = [functools.partial(make_eval_env, task, {"seed": base, "first": i, "stride": w, "skip": skip},
                                 env_kwargs, flows) for i in range(w)]
        env = _batched_env(fns)
        try:
            policy.check_obs_keys(env.observation_spec[0] if env.batch_size else env.observation_spec)
            _rollout(env, policy, todo, episodes, done, names, out, video, videos, progress, tcls.stages, base,
                     position, observe)
        finally:
            env.close(raise_if_closed=False)  # a spec check may fail before the workers start
    return [done[k] for k in sorted(done) if k < episodes]


def _env_layout(cfg: dict, lighting: str, variation: str, max_steps: int | None, scene: dict | None = None) -> tuple:
    """(make_env keyword arguments, whether flows are needed) of an evaluation of a checkpoint ``cfg``."""
    env_kwargs = dict(env_kwargs_for(cfg), lighting=lighting, variation=variation)
    if max_steps:
        env_kwargs["max_steps"] = max_steps
    if scene:
        env_kwargs["scene_options"] = dict(scene)
    return env_kwargs, any(k.startswith("flow/") for k in cfg["obs_keys"])


def check_layout(policy, task: str, lighting: str, variation: str, max_steps: int | None,
                 scene: dict | None = None) -> None:
    """The layout error of ``check_obs_keys`` here, before any worker starts (a one-line error, not one per
    worker)."""
    env_kwargs, flows = _env_layout(policy.config, lighting, variation, max_steps, scene)
    env = make_eval_env(task, {"seed": 0, "first": 0, "stride": 1, "skip": []}, env_kwargs, flows)
    try:
        policy.check_obs_keys(env.observation_spec)
    finally:
        env.close()


def _ensemble_setting(cfg) -> dict:
    """The temporal ensemble's coefficient where it is not ACT's default (so settings written before the
    option existed still match on --resume)."""
    if cfg.get("executor") != "ensemble":
        return {}
    coeff, scale = cfg.get("ensemble_coeff", ENSEMBLE_COEFF), cfg.get("ensemble_scale", 0.0)
    return {**({"ensemble_coeff": coeff} if coeff != ENSEMBLE_COEFF else {}),
            **({"ensemble_scale": scale} if scale else {})}


def _batched_env(fns):
    if len(fns) == 1:
        return SerialEnv(1, fns)
    return ParallelEnv(len(fns), fns, mp_start_method="fork")


def _scalar_privileged(priv) -> dict:
    """The task's scalar ground truth at the episode's end (forces, progress fractions), for analysis."""
    return {k: round(float(v), 4) for k, v in priv.items() if v.numel() == 1 and k != "attempt"}


def _rollout(env, policy, todo, episodes, done, names, out, video, videos, progress, stages, base,
             position=None, observe=None):
    """Run episodes until every one in ``todo`` is written; ``base`` seeds each episode's policy noise."""
    bar = tqdm(total=len(todo), desc=f"eval {policy.config['policy']}", unit="ep", disable=not progress,
               position=position)
    remaining = set(todo)
    td = env.reset()
    policy.reset(seeds=[episode_seed(base, k) for k in td["privileged", "attempt"].tolist()])
    frames = {i: [] for i in range(env.batch_size[0])}
    steps = torch.zeros(env.batch_size[0], dtype=torch.long)
    try:
        while remaining:
            attempts = td["privileged", "attempt"].tolist()
            for i, k in enumerate(attempts):
                if k < video and k in remaining:
                    frames[i].append(compose_frame(td[i], caption=f"episode {k}  step {int(steps[i])}"))
            with torch.no_grad():
                td = policy.act(td)
            if observe is not None:
                for i, k in enumerate(attempts):
                    if k in remaining:
                        observe(k, td[i])
            td, td_next = env.step_and_maybe_reset(td)
            steps += 1
            nxt = td["next"]
            ended = nxt["done"].reshape(-1)
            for i in torch.nonzero(ended).flatten().tolist():
                k = attempts[i]
                if k in remaining:
                    rec = {"episode": k, "steps": int(steps[i]),
                           "stages": {s: bool(nxt["stage", s][i]) for s in stages},
                           "success": bool(nxt["success"][i]), "failure": names[int(nxt["failure"][i])],
                           "final_tcp": [round(float(x), 6) for x in nxt["proprio"][i, 7:10]],
                           "final": _scalar_privileged(nxt["privileged"][i])}
                    if out is not None:
                        write_json_atomic(out / "episodes" / f"{k:04d}.json", rec)
                    done[k] = rec
                    remaining.discard(k)
                    bar.update(1)
                    if k < video and frames[i]:
                        frames[i].append(compose_frame(nxt[i], caption=f"episode {k}: "
                                                       f"{'success' if rec['success'] else rec['failure']}"))
                        videos[k] = write_mp4(out / "videos" / f"episode_{k:03d}.mp4", frames[i])
                frames[i] = []
                steps[i] = 0
            if ended.any():
                rows = torch.nonzero(ended).flatten().tolist()
                policy.reset(rows, seeds=[episode_seed(base, int(td_next["privileged", "attempt"][i])) for i in rows])
            td = td_next
    finally:
        bar.close()


def results_markdown(summary: dict) -> str:
    st = summary["stages"]
    # an ablation variant is the policy plus its options; without them the title reads like the full method
    opts = ", ".join(f"{k}={v}" for k, v in sorted((summary.get("options") or {}).items()))
    title = f"{summary['policy']} ({opts})" if opts else summary["policy"]
    lines = [f"# {title} on {summary['task']}",
             "", f"lighting `{summary['lighting']}`, variation `{summary['variation']}`, "
             f"{summary['episodes']} episodes, seed {summary['seed']}", "",
             "| stage | success | 95 % CI (Wilson) |", "|---|---|---|"]
    for s, v in st.items():
        lines.append(f"| {s} | {100 * v['success']:.1f} % ({v['successes']}/{summary['episodes']}) | "
                     f"{100 * v['ci95'][0]:.1f}–{100 * v['ci95'][1]:.1f} % |")
    if summary["failures"]:
        lines += ["", "Failures: " + ", ".join(f"{k}: {v}" for k, v in summary["failures"].items())]
    finals = [e["final"] for e in summary["per_episode"] if e.get("final")]
    if finals:  # the task's ground truth at each episode's end: how close the failures came
        lines += ["", "| at episode end | mean | min | max |", "|---|---|---|---|"]
        for k in sorted(set().union(*finals)):
            v = [f[k] for f in finals if k in f]
            lines.append(f"| {k} | {sum(v) / len(v):.3g} | {min(v):.3g} | {max(v):.3g} |")
    return "\n".join(lines) + "\n"
