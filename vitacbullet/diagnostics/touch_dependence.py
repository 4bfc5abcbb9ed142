"""Where does vision stop being enough? A task's success as one randomization of its scene widens.

At each value of a scene option (``Task.scene_options``; by default the whiteboard's board-height
spread ``board_height_mm`` at 0, 4 and 8 mm, 8 being the task's own) the expert, the touch-blind expert
and each given checkpoint run on the same evaluation episodes (``episode_seed(EVAL_BASE + seed, k)``, as
``vitacbullet eval --seed S``), so every point of the plot meets the same initial states but for the
one option. A vision-only policy that holds up while the spread is small and fails as it grows, beside
one with touch that does not, is touch taking over where vision stops.

    python -m vitacbullet.diagnostics.touch_dependence --out DIR [--task whiteboard_erasing]
        [--option board_height_mm] [--values 0 4 8] [--episodes 15] [--seed 0]
        [--checkpoint LABEL=RUN ...] [--workers W] [--max-steps N] [--resume]

Writes ``DIR/touch_dependence.json`` (every entry: agent, value, per-stage successes with Wilson
intervals, failures; rewritten as each entry finishes, so ``--resume`` keeps them),
``touch_dependence.md`` and ``touch_dependence.png``. Each checkpoint's evaluations are ordinary
``vitacbullet eval`` folders, ``DIR/<label>/<option>=<value>`` (the label with every character but
letters, digits, ``-`` and ``_`` as ``_``; ``--resume`` keeps their episodes).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from tqdm import tqdm

from vitacbullet.envs.base import VitacEnv, check_scene_options
from vitacbullet.envs.torchrl_env import episode_seed
from vitacbullet.errors import VitacError, run_script
from vitacbullet.evaluation.executor_check import CPU_ENV, expert_episode
from vitacbullet.evaluation.rollout import EVAL_BASE, evaluate, summarize
from vitacbullet.io import exclusive_dir, label_folder, labeled_runs, read_json, write_json_atomic
from vitacbullet.tasks import failure_counts, stage_label, task_class
from vitacbullet.viz import percent_with_ci

EXPERTS = {"expert": True, "touch-blind expert": "blind"}


def touch_dependence(out, task: str = "whiteboard_erasing", option: str = "board_height_mm", values=(0.0, 4.0, 8.0),
                     episodes: int = 15, seed: int = 0, checkpoints: dict | None = None, workers: int = 1,
                     resume: bool = False, progress: bool = True, max_steps: int | None = None) -> dict:
    """Run every (agent, value) entry not finished yet into ``out`` (module docstring); the result."""
    tcls = task_class(task)
    values = [float(v) for v in values]
    for v in values:
        check_scene_options(task, {option: v})
    if int(episodes) < 1:
        raise VitacError(f"--episodes must be at least 1, got {episodes}")
    checkpoints = dict(checkpoints or {})
    for label in checkpoints:
        if not label.strip() or label in EXPERTS:
            raise VitacError(f"--checkpoint label {label!r}: choose a name other than {', '.join(EXPERTS)}")
    out = Path(out)
    seeds = [episode_seed(EVAL_BASE + int(seed), k) for k in range(int(episodes))]
    head = {"task": task, "task_revision": tcls.revision, "option": option, "episodes": int(episodes),
            "seed": int(seed), "seeds": seeds, "max_steps": max_steps}
    path = out / "touch_dependence.json"
    result = {**head, "entries": []}
    if path.exists():
        if not resume:
            raise VitacError(f"{out} holds a touch-dependence study already; pass --resume or choose a new --out")
        old = read_json(path, "touch-dependence study")
        if {k: old.get(k) for k in head} != head:
            raise VitacError(f"--resume: {path} was run with other settings "
                             f"({ {k: old.get(k) for k in head if old.get(k) != head[k] and k != 'seeds'} }); "
                             "use the same --task/--option/--episodes/--seed or a new --out")
        result["entries"] = list(old.get("entries", []))
    out.mkdir(parents=True, exist_ok=True)
    with exclusive_dir(out, "a touch-dependence study"):
        done = {(e["agent"], e["value"]) for e in result["entries"]}
        for agent, mode in EXPERTS.items():
            for v in values:
                if (agent, v) in done:
                    continue
                env = VitacEnv(task, expert=mode, scene_options={option: v}, max_steps=max_steps, **CPU_ENV)
                try:
                    recs = [{"episode": k, **expert_episode(env, s)}
                            for k, s in enumerate(tqdm(seeds, desc=f"{agent} {option}={v:g}", unit="ep",
                                                       disable=not progress))]
                finally:
                    env.close()
                _add(result, path, agent, v, recs, tcls, None)
        for label, run in checkpoints.items():
            for v in values:
                if (label, v) in done:
                    continue
                d = out / label_folder(label) / f"{option}={v:g}"
                r = evaluate(run, int(episodes), d, seed=int(seed), workers=int(workers), resume=True,
                             progress=progress, task=task, scene={option: v}, max_steps=max_steps)
                _add(result, path, label, v, r["per_episode"], tcls, str(d))
    write_report(out, result)
    return result


def _add(result: dict, path: Path, agent: str, value: float, records: list, tcls, where) -> None:
    result["entries"].append({"agent": agent, "value": value, "stages": summarize(records, tcls.stages),
                              "failures": failure_counts(records), "eval_dir": where})
    write_json_atomic(path, result)


def write_report(out, result: dict) -> None:
    """``touch_dependence.md`` (a table: agents × values, whole-task success and its interval) and the plot."""
    out = Path(out)
    task, option = result["task"], result["option"]
    stages = task_class(task).stages
    agents = list(dict.fromkeys(e["agent"] for e in result["entries"]))
    values = sorted({e["value"] for e in result["entries"]})
    by = {(e["agent"], e["value"]): e for e in result["entries"]}
    lines = [f"{task} (revision {result['task_revision']}), {result['episodes']} evaluation episodes (seed "
             f"{result['seed']}) at each {option}; whole-task success, Wilson 95 % interval, and the stage "
             f"'{stage_label(task, stages[1])}':", "",
             "| agent | " + " | ".join(f"{option} = {v:g}" for v in values) + " |",
             "|---|" + "---|" * len(values)]
    for a in agents:
        cells = []
        for v in values:
            e = by.get((a, v))
            if e is None:
                cells.append("–")
                continue
            w, s1 = e["stages"][stages[-1]], e["stages"][stages[1]]
            cells.append(f"{w['successes']}/{result['episodes']} ({100 * w['ci95'][0]:.0f}–{100 * w['ci95'][1]:.0f} %); "
                         f"{s1['successes']}")
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    (out / "touch_dependence.md").write_text("\n".join(lines) + "\n")
    _plot(out / "touch_dependence.png", result, agents, values, by, stages)


def _plot(path: Path, result: dict, agents, values, by, stages) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    for ax, stage in zip(axes, (stages[-1], stages[1])):
        for j, a in enumerate(agents):
            pts = [(v, by[(a, v)]["stages"][stage]) for v in values if (a, v) in by]
            xs = [v + (j - (len(agents) - 1) / 2) * 0.12 for v, _ in pts]  # side by side, not on top
            ys, err = percent_with_ci([s for _, s in pts])
            ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, label=a, linestyle="--" if a in EXPERTS else "-")
        ax.set_xticks(values)
        ax.set_xlabel(f"{result['option']} (± spread)")
        ax.set_title(stage_label(result["task"], stage), fontsize=9)
        ax.set_ylim(-3, 103)
    axes[0].set_ylabel(f"success (%) of {result['episodes']} episodes, Wilson 95 % CI")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"{result['task']}: touch dependence", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--task", default="whiteboard_erasing")
    p.add_argument("--option", default="board_height_mm", help="the scene option to vary (Task.scene_options)")
    p.add_argument("--values", type=float, nargs="+", default=[0.0, 4.0, 8.0])
    p.add_argument("--episodes", type=int, default=15)
    p.add_argument("--seed", type=int, default=0, help="the evaluation's episode list, as `vitacbullet eval --seed`")
    p.add_argument("--checkpoint", action="append", default=[], metavar="LABEL=RUN",
                   help="a checkpoint to evaluate at every value, under LABEL (repeatable)")
    p.add_argument("--workers", type=int, default=1, help="processes for each checkpoint's evaluation")
    p.add_argument("--max-steps", type=int, default=None, help="episode length limit (default: the task's)")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    return run_script(lambda: _report(a), "touch_dependence")


def _report(a) -> None:
    checkpoints = labeled_runs(a.checkpoint)
    r = touch_dependence(a.out, a.task, a.option, a.values, a.episodes, a.seed, checkpoints, a.workers, a.resume,
                         not a.no_progress, a.max_steps)
    print((Path(a.out) / "touch_dependence.md").read_text())
    print(f"wrote {Path(a.out) / 'touch_dependence.json'} and {Path(a.out) / 'touch_dependence.png'} "
          f"({len(r['entries'])} entries)")


if __name__ == "__main__":
    raise SystemExit(main())
