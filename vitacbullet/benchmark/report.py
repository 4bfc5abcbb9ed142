"""benchmark.json -> benchmark.md (the paper's tables) and bar-chart PNGs."""
from __future__ import annotations

from pathlib import Path

from vitacbullet.benchmark.tables import METHODS, NOMINAL, TABLES
from vitacbullet.evaluation.results import read_results
from vitacbullet.tasks import stage_label
from vitacbullet.viz import percent_with_ci

TITLES = {"table1": "Table 1: per-stage success of all methods",
          "table1_long": "Table 1, the claim's rows: 50 episodes for each of two training seeds",
          "table2": "Table 2: ablation of TMC and MoT (ViTacMotor)",
          "table3": "Table 3: tactile representations embedded in ACT and DP (whiteboard erasing)",
          "table4": "Table 4: fusion strategies (ViTacMotor with TMC)",
          "robustness": "Robustness: lighting and object variations (per-stage success)"}


def _pct(v) -> str:
    return f"{100 * v['success']:.1f} ({100 * v['ci95'][0]:.0f}–{100 * v['ci95'][1]:.0f})"


def markdown(report: dict) -> str:
    lines = [f"Preset `{report['preset']}`, {report['episodes_per_cell']} evaluation episodes per cell. "
             "Success rates in %, Wilson 95 % intervals in parentheses." + _training_caption(report), ""]
    for name in TITLES:
        rows = report.get(name)
        if not rows:
            continue
        lines += [f"### {TITLES[name]}", ""]
        # robustness: one row per method and condition, every stage (whole task alone is often 0)
        cond = name == "robustness"
        for task in dict.fromkeys(r["task"] for r in rows):
            trs = [r for r in rows if r["task"] == task]
            stages = list(trs[0]["stages"])
            lines += [f"**{task}** ({trs[0]['episodes']} episodes)", "",
                      "| method | " + ("condition | " if cond else "")
                      + " | ".join(stage_label(task, s) for s in stages) + " |",
                      "|---|" + ("---|" if cond else "") + "---|" * len(stages)]
            for r in trs:
                lines.append(f"| {r['label']} | " + (f"{_condition(r)} | " if cond else "")
                             + " | ".join(_pct(r["stages"][s]) for s in stages) + " |")
            lines.append("")
            lines += _seed_spread(trs, stages[-1])
    lines += _paired(report.get("paired") or [])
    if report.get("missing"):
        missing = (f"{t} {task} {m} {l}/{v}" + (f" ({', '.join(x)})" if x else "") for t, task, m, l, v, *x in report["missing"])
        lines += ["Cells not run (yet): " + ", ".join(missing), ""]
    return "\n".join(lines) + "\n"


def _seed_spread(rows: list, stage: str) -> list:
    """Under a table with training seeds: how far each method's seeds lie apart on ``stage``."""
    seeded = [r for r in rows if "train_seed" in r]
    methods = list(dict.fromkeys(r["method"] for r in seeded))
    parts = []
    for m in methods:
        rates = [(r["train_seed"], r["stages"][stage]["success"]) for r in seeded if r["method"] == m]
        if len(rates) > 1:
            vals = [100 * v for _, v in rates]
            label = seeded[[r["method"] for r in seeded].index(m)]["label"].split(",")[0]
            parts.append(f"{label} {' / '.join(f'{v:.0f}' for v in vals)} % (spread {max(vals) - min(vals):.0f} points)")
    return [f"Whole task by training seed: {'; '.join(parts)}.", ""] if parts else []


def _paired(pairs: list) -> list:
    """The paired comparisons (cells.paired_comparisons) as one table."""
    if not pairs:
        return []
    lines = ["### Paired comparisons on the same episodes (`vitacbullet compare A B`)", "",
             "Whole task: episodes only A / only B completed, exact sign test; stages reached and erased fraction: "
             "mean A − B with a 95 % bootstrap interval.", "",
             "| table | task | A | B | episodes | only A / only B (p) | stages reached A − B | erased fraction A − B |",
             "|---|---|---|---|---|---|---|---|"]
    for e in pairs:
        r, ef = e["stages_reached"], e.get("erased_fraction")
        erased = f"{ef['diff']:+.3f} ({ef['ci95'][0]:+.3f} to {ef['ci95'][1]:+.3f})" if ef else "–"
        lines.append(f"| {e['table']} | {e['task']} | {e['a']} | {e['b']} | {e['episodes']} | {e['a_only']} / "
                     f"{e['b_only']} ({e['sign_test_p']:.2g}) | {r['diff']:+.2f} ({r['ci95'][0]:+.2f} to "
                     f"{r['ci95'][1]:+.2f}) | {erased} |")
    return lines + [""]


def _training_caption(report: dict) -> str:
    """How long the cells trained: an equal time budget (equal cost), or each preset's fixed step count."""
    trainings = report.get("trainings", {})
    cells = list(trainings.values())
    if not cells:
        return ""
    budgets = {c["budget_s"] for c in cells}
    sources = {c.get("from_benchmark") for c in cells}
    # a budgeted benchmark's own cells, beside any that a later --steps-from run (re)trained for another's steps
    own = [c for c in cells if not c.get("from_benchmark")]
    own_budgets = {c["budget_s"] for c in own}
    if len(sources) == 1 and None not in sources:
        text = (f" Trainings: each trains for the steps the same training of benchmark `{sources.pop()}` did "
                "(--steps-from; benchmark.json, `trainings`).")
    elif budgets == {None}:
        text = " Trainings: a fixed step count per method (the preset's or --steps), not an equal cost."
    elif len(own_budgets) == 1 and None not in own_budgets and len(sources - {None}) <= 1:
        text = (f" Trainings: an equal budget of {own_budgets.pop() / 60:g} min of optimizer steps per cell, each "
                "method's steps set from its measured step time (benchmark.json, `trainings`)")
        borrowed = sorted(k for k, c in trainings.items() if c.get("from_benchmark"))
        if borrowed:
            text += (f"; {', '.join(borrowed)} train for the steps the same training of benchmark "
                     f"`{(sources - {None}).pop()}` did (--steps-from), which its budget set")
        text += "."
        if any("steps_from" in c for c in own):
            text += " A second training seed trains for its first seed's steps."
    else:
        text = " Trainings: a mix of time budgets and fixed step counts (benchmark.json, `trainings`)."
    if any(c.get("best_step") is not None for c in cells):
        text += (" Each is evaluated at its best checkpoint by rollouts during training, on seeds apart from "
                 "the evaluation's (`trainings`: best_step).")
    return text


def _condition(row) -> str:

    if (row["lighting"], row["variation"]) == NOMINAL:
        return "nominal"
    return f"lighting {row['lighting']}" if row["variation"] == "none" else f"variation {row['variation']}"


def bar_charts(report: dict, out: Path) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for name in TITLES:
        rows = report.get(name)
        if not rows:
            continue
        tasks = list(dict.fromkeys(r["task"] for r in rows))
        fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)

        def label(r):
            return r["label"] if name != "robustness" else f"{r['label']}, {_condition(r)}"
        # one colour per row label in every panel, also where a task lacks some rows
        colours = {lab: f"C{k % 10}" for k, lab in enumerate(dict.fromkeys(label(r) for r in rows))}
        for ax, task in zip(axes[0], tasks):
            trs = [r for r in rows if r["task"] == task]
            labels = [label(r) for r in trs]
            # grouped bars: one group per stage, one bar per method (robustness: per method and condition)
            stages = list(trs[0]["stages"])
            width = 0.8 / len(trs)
            for j, (r, lab) in enumerate(zip(trs, labels)):
                ys, err = percent_with_ci([r["stages"][s] for s in stages])
                xs = [i + (j - (len(trs) - 1) / 2) * width for i in range(len(stages))]
                ax.bar(xs, ys, width=width * 0.95, yerr=err, capsize=2, label=lab, color=colours[lab])
            ax.set_xticks(range(len(stages)), [stage_label(task, s) for s in stages], fontsize=7)
            ax.set_ylim(0, 105)
            ax.set_ylabel("success (%), Wilson 95 % CI")
            ax.set_title(f"{task} ({trs[0]['episodes']} ep.)", fontsize=9)
            ax.legend(fontsize=6)
        fig.suptitle(TITLES[name], fontsize=10)
        fig.tight_layout()
        p = out / f"{name}.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")  # a one-task table's title is wider than its axes
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(out, report: dict) -> None:
    out = Path(out)
    md = markdown(report)
    recipes = sorted({r.get("recipe_revision", 1) for rows in report.values() if isinstance(rows, list)
                      for r in rows if isinstance(r, dict) and "stages" in r})
    if recipes:
        md += f"\nRecipe revision of these cells: {', '.join(map(str, recipes))} (docs/policies.md, recipe revisions).\n"
    if "wall_seconds_this_run" in report:
        md += f"\nCell wall time (sum over cells): {report['cell_seconds_total'] / 3600:.2f} h.\n"
    (out / "benchmark.md").write_text(md)
    bar_charts(report, out)


def report_from_evals(eval_dirs, table: str = "table1") -> dict:
    """A report (the benchmark.json layout) from separate ``vitacbullet eval`` output folders."""

    labels = {m: lab for lab, m in TABLES[table]["rows"].items()}
    rows, episodes = [], set()
    for d in eval_dirs:
        r = read_results(d)
        method = next((m for m, (p, o) in METHODS.items() if p == r["policy"] and o == {
            k: v for k, v in r.get("options", {}).items() if k in ("fusion", "tactile_repr")}), r["policy"])
        episodes.add(r["episodes"])
        rows.append({"task": r["task"], "method": method, "label": labels.get(method, method),
                     "episodes": r["episodes"], "failures": r["failures"],
                     "stages": {s: {"success": v["success"], "ci95": v["ci95"]} for s, v in r["stages"].items()}})
    return {"preset": "see each run's config.json", "episodes_per_cell": "/".join(map(str, sorted(episodes))),
            table: rows}


if __name__ == "__main__":  # python -m vitacbullet.benchmark.report OUT EVAL_DIR [EVAL_DIR ...]
    import json
    import sys

    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    rep = report_from_evals(sys.argv[2:])
    (out / "benchmark.json").write_text(json.dumps(rep, indent=2) + "\n")
    write_report(out, rep)
    print((out / "benchmark.md").read_text())
