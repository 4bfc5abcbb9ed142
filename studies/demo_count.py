"""The demo-count study: does a method gain from more demonstrations, or does the method limit it?

For each task (default whiteboard erasing and tube collection) and each multiple k of the paper's demo
count (the task's default; default k = 1, 2, 4), one benchmark folder ``OUT/<task>-x<k>`` holds k times
the demos and the Table 1 cells of the chosen methods (default ViTacMotor and ACT*), each training at the
preset's equal budget (30 minutes at ``cpu``), evaluated on the same 15 episodes:

    vitacbullet benchmark --preset cpu --out OUT/<task>-x<k> --tasks <task> --methods vitacmotor act
        --tables table1 --demo-episodes <k * count> --jobs 2 --resume

The demos of every k start from the same seed, so the k = 2 demos hold the k = 1 demos and as many
again. ``--base BENCH`` takes the k = 1 points from an existing benchmark of the default counts (Table
1's), which it reads and never runs; the other counts then train for the steps of BENCH's same cells
(``benchmark --steps-from BENCH``), so that the points differ in their demos alone even where this
machine's step time would buy other step counts from the same budget.

    python -m studies.demo_count --out results/demo_count [--tasks …] [--methods vitacmotor act]
        [--multiples 1 2 4] [--base BENCH] [--jobs 2] [--run]

``--run`` runs every benchmark not finished (each resumes its own cells; stop and rerun at will);
without it, only the report of the finished cells. Writes ``OUT/demo_count.json``, ``.md`` and ``.png``:
per task, method and count, whole-task and first-stage success with Wilson intervals, and the training's
steps (the same budget for every count, so more demos means fewer passes over each).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from vitacbullet.benchmark.cells import DEMO_SETTINGS, Benchmark
from vitacbullet.benchmark.tables import ABLATION_TASKS, METHODS, TABLES
from vitacbullet.data.demos import default_episodes
from vitacbullet.errors import VitacError, check_choice, run_script
from vitacbullet.evaluation.results import read_results
from vitacbullet.io import read_json, write_json_atomic
from vitacbullet.tasks import stage_label, task_class
from vitacbullet.viz import percent_with_ci

LABELS = {m: lab for lab, m in TABLES["table1"]["rows"].items()}


def folder(out: Path, task: str, k: int, base) -> Path:
    return Path(base) if base is not None and k == 1 else Path(out) / f"{task}-x{k}"


def demo_count(out, tasks=ABLATION_TASKS, methods=("vitacmotor", "act"), multiples=(1, 2, 4), base=None,
               run: bool = False, jobs: int = 1, preset: str = "cpu", steps: int | None = None, episodes: int = 15,
               max_steps: int | None = None, progress: bool = True) -> dict:
    out = Path(out)
    for m in methods:
        check_choice("method", m, LABELS)
    if not multiples or any(int(k) < 1 for k in multiples):
        raise VitacError(f"--multiples must be whole numbers >= 1, got {list(multiples)}")
    if base is not None and not (Path(base) / "settings.json").exists():
        raise VitacError(f"--base {base} holds no benchmark (no settings.json); give a `vitacbullet benchmark` --out")
    rows = []
    for task in tasks:
        count = DEMO_SETTINGS[preset]["episodes"] or default_episodes(task)
        for k in sorted({int(k) for k in multiples}):
            d = folder(out, task, k, base)
            n = count * k
            if run and not (base is not None and k == 1):
                Benchmark(d, preset=preset, episodes=episodes, tasks=[task], methods=list(methods), tables=["table1"],
                          resume=True, steps=steps, demo_episodes=None if k == 1 else n, max_steps=max_steps,
                          steps_from=base if base is not None and steps is None else None,
                          jobs=jobs, progress=progress).run()
            for m in methods:
                rows.append(_row(d, task, m, k, n))
    result = {"preset": preset, "multiples": sorted({int(k) for k in multiples}), "base": None if base is None else str(base),
              "rows": rows}
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "demo_count.json", result)
    (out / "demo_count.md").write_text(markdown(result))
    plot(result, out / "demo_count.png")
    return result


def _row(d: Path, task: str, method: str, k: int, n: int) -> dict:
    row = {"task": task, "method": method, "label": LABELS[method], "multiple": k, "demos": n, "folder": str(d)}
    ev = d / "evals" / task / method / "none-none"
    if not (ev / "cell.json").exists():
        return {**row, "finished": False}
    r = read_results(ev)
    stages = task_class(task).stages
    train = read_json(d / "runs" / task / method / "cell.json", "benchmark cell")["result"]
    meta = read_json(d / "demos" / task / "meta.json", "demo metadata")
    return {**row, "finished": True, "demos": meta["episodes"], "frames": meta["frames"], "episodes": r["episodes"],
            "steps": train.get("steps_done"),
            "stages": {s: {k2: r["stages"][s][k2] for k2 in ("successes", "success", "ci95")} for s in stages}}


def markdown(result: dict) -> str:
    lines = [f"Preset `{result['preset']}`; Table 1 cells at each demo count (equal training budget, 15 evaluation "
             "episodes on the same seeds); successes, Wilson 95 % intervals.", "",
             "| task | method | demos | frames | training steps | first stage after the grasp | whole task |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        if not r["finished"]:
            lines.append(f"| {r['task']} | {r['label']} | {r['demos']} | – | – | not run yet | not run yet |")
            continue
        st = list(r["stages"])
        cells = [f"{r['stages'][s]['successes']}/{r['episodes']} ({100 * r['stages'][s]['ci95'][0]:.0f}–"
                 f"{100 * r['stages'][s]['ci95'][1]:.0f} %)" for s in (st[1], st[-1])]
        lines.append(f"| {r['task']} | {r['label']} | {r['demos']} | {r['frames']} | {r['steps']} | "
                     f"{stage_label(r['task'], st[1])} {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in result["rows"]))
    # two rows: the first stage after the grasp, then the whole task (a row near 0 % still shows its trend)
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.6 * len(tasks), 6.4), squeeze=False)
    for col, task in enumerate(tasks):
        stages = task_class(task).stages
        counts = sorted({r["demos"] for r in result["rows"] if r["task"] == task})
        for ax, stage in zip(axes[:, col], (stages[1], stages[-1])):
            for method in dict.fromkeys(r["method"] for r in result["rows"]):
                pts = [r for r in result["rows"] if r["task"] == task and r["method"] == method and r["finished"]]
                if not pts:
                    continue
                xs = [r["demos"] for r in pts]
                ys, err = percent_with_ci([r["stages"][stage] for r in pts])
                ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, label=LABELS[method])
            ax.set_xscale("log", base=2)
            ax.set_xticks(counts, [str(c) for c in counts], minor=False)
            ax.set_xticks([], minor=True)
            ax.set_xlabel("demonstrations")
            ax.set_ylabel(f"{stage_label(task, stage)} (%), Wilson 95 % CI", fontsize=8)
            ax.set_ylim(-3, 103)
            ax.set_title(task, fontsize=9)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--tasks", nargs="+", default=list(ABLATION_TASKS))
    p.add_argument("--methods", nargs="+", default=["vitacmotor", "act"], help=f"of: {', '.join(METHODS)}")
    p.add_argument("--multiples", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--base", default=None, help="a benchmark of the default counts whose cells are the k = 1 points "
                   "(the other counts train for its cells' steps)")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--run", action="store_true", help="run the benchmarks not finished (else only report)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)

    def go():
        r = demo_count(a.out, a.tasks, a.methods, a.multiples, a.base, a.run, a.jobs, progress=not a.no_progress)
        print(markdown(r))
        print(f"wrote {Path(a.out) / 'demo_count.json'}, .md and .png")

    return run_script(go, "demo_count")


if __name__ == "__main__":
    raise SystemExit(main())
