"""benchmark.json -> benchmark.md (the paper's tables) and bar-chart PNGs."""
from __future__ import annotations

from pathlib import Path

STAGE_LABELS = {"grasp_tube": "Grasp Tube", "insert_1st_hole": "Insert 1st Hole", "insert_2nd_hole": "Insert 2nd Hole",
                "whole_task": "Whole Task", "align_with_socket": "Align with Socket",
                "insert_light_on": "Insert & Light on", "grasp_eraser": "Grasp Eraser", "first_erase": "First Erase",
                "second_erase": "Second Erase", "insert_sharpening": "Insert & Sharpening",
                "put_into_holder": "Put into Holder"}
TITLES = {"table1": "Table 1: per-stage success of all methods",
          "table2": "Table 2: ablation of TMC and MoT (ViTacMotor)",
          "table3": "Table 3: tactile representations embedded in ACT and DP (whiteboard erasing)",
          "table4": "Table 4: fusion strategies (ViTacMotor with TMC)",
          "robustness": "Robustness: lighting and object variations (whole-task success)"}


def _pct(v) -> str:
    return f"{100 * v['success']:.1f} ({100 * v['ci95'][0]:.0f}–{100 * v['ci95'][1]:.0f})"


def markdown(report: dict) -> str:
    lines = [f"Preset `{report['preset']}`, {report['episodes_per_cell']} evaluation episodes per cell. "
             "Success rates in %, Wilson 95 % intervals in parentheses.", ""]
    for name in ("table1", "table2", "table3", "table4", "robustness"):
        rows = report.get(name)
        if not rows:
            continue
        lines += [f"### {TITLES[name]}", ""]
        if name == "robustness":
            conds = sorted({(r["lighting"], r["variation"]) for r in rows})
            head = ["task", "method"] + [f"lighting {l}" if v == "none" else f"variation {v}" for l, v in conds]
            lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for task in dict.fromkeys(r["task"] for r in rows):
                for label in dict.fromkeys(r["label"] for r in rows if r["task"] == task):
                    cells = {(r["lighting"], r["variation"]): r for r in rows if r["task"] == task and r["label"] == label}
                    lines.append(f"| {task} | {label} | " + " | ".join(
                        _pct(cells[c]["stages"]["whole_task"]) if c in cells else "–" for c in conds) + " |")
            lines.append("")
            continue
        for task in dict.fromkeys(r["task"] for r in rows):
            trs = [r for r in rows if r["task"] == task]
            stages = list(trs[0]["stages"])
            lines += [f"**{task}** ({trs[0]['episodes']} episodes)", "",
                      "| method | " + " | ".join(STAGE_LABELS.get(s, s) for s in stages) + " |",
                      "|---|" + "---|" * len(stages)]
            for r in trs:
                lines.append(f"| {r['label']} | " + " | ".join(_pct(r["stages"][s]) for s in stages) + " |")
            lines.append("")
    return "\n".join(lines) + "\n"


def bar_charts(report: dict, out: Path) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for name in ("table1", "table2", "table3", "table4", "robustness"):
        rows = report.get(name)
        if not rows:
            continue
        tasks = list(dict.fromkeys(r["task"] for r in rows))
        fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
        for ax, task in zip(axes[0], tasks):
            trs = [r for r in rows if r["task"] == task]
            labels = [r["label"] if name != "robustness" else f"{r['label']}\n{r['lighting']}/{r['variation']}"
                      for r in trs]
            # grouped bars: one group per stage, one bar per method (robustness: whole task only)
            stages = ["whole_task"] if name == "robustness" else list(trs[0]["stages"])
            width = 0.8 / len(trs)
            for j, (r, lab) in enumerate(zip(trs, labels)):
                ys = [100 * r["stages"][s]["success"] for s in stages]
                err = [[100 * (r["stages"][s]["success"] - r["stages"][s]["ci95"][0]) for s in stages],
                       [100 * (r["stages"][s]["ci95"][1] - r["stages"][s]["success"]) for s in stages]]
                xs = [i + (j - (len(trs) - 1) / 2) * width for i in range(len(stages))]
                ax.bar(xs, ys, width=width * 0.95, yerr=err, capsize=2, label=lab)
            ax.set_xticks(range(len(stages)), [STAGE_LABELS.get(s, s) for s in stages], fontsize=7)
            ax.set_ylim(0, 105)
            ax.set_ylabel("success (%), Wilson 95 % CI")
            ax.set_title(f"{task} ({trs[0]['episodes']} ep.)", fontsize=9)
            ax.legend(fontsize=6)
        fig.suptitle(TITLES[name], fontsize=10)
        fig.tight_layout()
        p = out / f"{name}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(out, report: dict) -> None:
    out = Path(out)
    md = markdown(report)
    if "wall_seconds_this_run" in report:
        md += f"\nCell wall time (sum over cells): {report['cell_seconds_total'] / 3600:.2f} h.\n"
    (out / "benchmark.md").write_text(md)
    bar_charts(report, out)
