"""The whiteboard ladder: one change to ViTacMotor's recipe per rung, each rung's evaluation beside the one below.

Every rung is a ``vitacbullet eval`` folder on the same episode seeds (``--seed 0 --episodes 15``). Per rung:
whole-task and per-stage success with Wilson 95 % intervals, the mean erased fraction, the episodes whose
board force went above the erasing window (F_MAX) and those that failed by excessive force, and the paired
difference in erased fraction against the rung below (the bootstrap of ``vitacbullet compare``).

    python -m studies.whiteboard_ladder --out results/whiteboard_ladder/ladder \\
        "today's recipe=results/evals/whiteboard_erasing/vitacmotor/none-none" "+ executor=E1" ...

writes OUT.json, OUT.md and OUT.png (erased fraction and stage success per rung).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vitacbullet.errors import VitacError, run_script
from vitacbullet.evaluation.results import compare_evals, read_results
from vitacbullet.io import write_json_atomic
from vitacbullet.tasks.whiteboard_erasing import F_MAX


def rung_row(label: str, path) -> dict:
    r = read_results(path)
    if r["task"] != "whiteboard_erasing":
        raise VitacError(f"{path} evaluates {r['task']}, not whiteboard_erasing")
    eps = r["per_episode"]
    erased = [e["final"]["erased_fraction"] for e in eps]
    return {"rung": label, "eval": str(path), "policy": r.get("policy"), "options": r.get("options", {}),
            "executor": r.get("executor"), "ensemble_coeff": r.get("ensemble_coeff"),
            "n_action_steps": r.get("n_action_steps"), "episodes": len(eps), "seeds": r["seeds"][:len(eps)],
            "stages": {s: {"successes": v["successes"], "ci95": v["ci95"]} for s, v in r["stages"].items()},
            "mean_erased_fraction": round(float(np.mean(erased)), 4),
            "above_window": sum(e["final"]["max_board_force"] > F_MAX for e in eps),
            "excessive_force": sum(e["failure"] == "excessive force" for e in eps),
            "failures": r["failures"]}


def ladder(rungs) -> list:
    """``rungs``: (label, eval folder) pairs, lowest rung first."""
    rows = []
    for k, (label, path) in enumerate(rungs):
        row = rung_row(label, path)
        if k:
            c = compare_evals(path, rungs[k - 1][1], "erased_fraction")
            row["vs_rung_below"] = {key: (round(v, 4) if isinstance(v, float) else v) for key, v in c.items()}
        rows.append(row)
    return rows


def markdown(rows) -> str:
    stages = list(rows[0]["stages"])
    head = ("| rung | " + " | ".join(stages) + " | erased fraction | Δ erased vs rung below (95 % CI) | "
            f"max force > {F_MAX:g} N | excessive force |")
    lines = [head, "|---" * (len(stages) + 5) + "|"]
    for r in rows:
        cells = [f"{v['successes']}/{r['episodes']} ({100 * v['ci95'][0]:.0f}–{100 * v['ci95'][1]:.0f})"
                 for v in r["stages"].values()]
        d = r.get("vs_rung_below")
        delta = "" if d is None else f"{d['diff']:+.3f} ({d['ci95'][0]:+.3f} to {d['ci95'][1]:+.3f})"
        lines.append(f"| {r['rung']} | " + " | ".join(cells) + f" | {r['mean_erased_fraction']:.3f} | {delta} | "
                     f"{r['above_window']} | {r['excessive_force']} |")
    return "\n".join(lines) + "\n"


def plot(rows, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = list(rows[0]["stages"])
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(1.6 * len(rows) + 3, 3.6))
    w = 0.8 / (len(stages) + 1)
    for i, s in enumerate(stages):
        ax.bar(x + i * w, [r["stages"][s]["successes"] / r["episodes"] for r in rows], w, label=s)
    ax.bar(x + len(stages) * w, [r["mean_erased_fraction"] for r in rows], w, color="k", label="erased fraction")
    ax.set_xticks(x + 0.4 - w / 2, [r["rung"] for r in rows], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("share of episodes / mean erased fraction")
    ax.legend(fontsize=7, ncol=3)
    ax.set_title("ViTacMotor on whiteboard erasing, one change per rung")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rungs", nargs="+", metavar="LABEL=EVAL_DIR")
    p.add_argument("--out", required=True, help="output prefix: OUT.json, OUT.md, OUT.png")
    a = p.parse_args(argv)

    def report():
        pairs = []
        for item in a.rungs:
            if "=" not in item:
                raise VitacError(f"rung {item!r} is not LABEL=EVAL_DIR; write e.g. \"+ executor=runs/e1\"")
            label, path = item.rsplit("=", 1)
            pairs.append((label, path))
        rows = ladder(pairs)
        out = Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out.with_suffix(".json"), {"rungs": rows})
        md = markdown(rows)
        out.with_suffix(".md").write_text(md)
        plot(rows, out.with_suffix(".png"))
        print(md)

    return run_script(report, "whiteboard_ladder")


if __name__ == "__main__":
    raise SystemExit(main())
