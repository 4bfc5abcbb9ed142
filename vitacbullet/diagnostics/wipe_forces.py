"""Where a whiteboard episode is lost: how hard each region was wiped, and whether the eraser came back
to a region it left with ink on it.

An ink cell goes only under a force inside the erasing window [F_MIN, F_MAX] (tasks/whiteboard_erasing.py).
So each step with the eraser on the board (board force above CONTACT_N) is put in a band, below the
window, inside it or above it, and in the region whose centre is nearest the eraser. Per episode:
the steps per region and band, whether a region was wiped only below or only above the window,
whether a region was left unfinished (the eraser moved to the other region and never came back to it),
and whether the eraser came back to a region it had left with ink (what ``return_share`` demos show).

    python -m vitacbullet.diagnostics.wipe_forces --data DEMOS [--data …] \\
        [--checkpoint LABEL=RUN …] [--episodes 15] [--seed 0] [--max-steps N] --out DIR

Demos are read from their recorded ground truth; a checkpoint is rolled out on the evaluation's episode
seeds (``vitacbullet eval --seed``), its episodes in ``DIR/<label>/`` as an ordinary evaluation folder.
Writes ``DIR/wipe_forces.json`` and ``DIR/wipe_forces.md``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vitacbullet.data.dataset import load_dataset
from vitacbullet.errors import VitacError, run_script
from vitacbullet.io import label_folder, labeled_runs, write_json_atomic
from vitacbullet.tasks.whiteboard_erasing import BOARD_XY, CONTACT_N, F_MAX, F_MIN, REGIONS

BANDS = ("below", "window", "above")
CENTRES = np.array([[BOARD_XY[0] + x, BOARD_XY[1] + y] for x, y in REGIONS])


def episode_summary(force, eraser_xy, erased) -> dict:
    """One episode from per-step arrays: board force (T,), eraser xy (T, 2), erased fraction per region
    (T, R)."""
    force, eraser_xy, erased = np.asarray(force, float), np.asarray(eraser_xy, float), np.asarray(erased, float)
    region = np.argmin(((eraser_xy[:, None, :] - CENTRES[None]) ** 2).sum(-1), 1)
    band = np.where(force < F_MIN, 0, np.where(force <= F_MAX, 1, 2))
    on = force > CONTACT_N
    out = {"steps": int(len(force)), "regions": []}
    for r in range(len(CENTRES)):
        mine = on & (region == r)
        counts = {b: int((mine & (band == i)).sum()) for i, b in enumerate(BANDS)}
        here = np.nonzero(mine)[0]
        elsewhere = np.nonzero(on & (region != r))[0]
        final = float(erased[-1, r])
        # came back: wiped here, worked the other region while ink was left here, then wiped here again
        away = elsewhere[(elsewhere > here[0]) & (erased[elsewhere, r] < 1.0)] if len(here) else elsewhere[:0]
        returned = bool(len(away) and (here > away[0]).any())
        out["regions"].append({
            "contact_steps": counts, "final_erased": round(final, 4),
            "only_below": counts["below"] > 0 and counts["window"] == 0 and counts["above"] == 0,
            "only_above": counts["above"] > 0 and counts["window"] == 0,
            # left with ink on it: wiped, then the eraser worked the other region and never came back
            "left_unfinished": bool(final < 1.0 and len(here) and len(elsewhere) and elsewhere[-1] > here[-1]),
            "never_touched": int(mine.sum()) == 0,
            "returned": returned})
    return out


def from_demos(data) -> list:
    td, meta = load_dataset(data)
    if meta.get("task") != "whiteboard_erasing":
        raise VitacError(f"{data} holds demos of {meta.get('task')!r}; this diagnostic reads whiteboard_erasing demos")
    p = td["privileged"]
    force = p["board_force"].reshape(-1).numpy()
    xy = p["eraser_pose"][:, :2].numpy()
    erased = np.stack([p["erased_region_1"].reshape(-1).numpy(), p["erased_region_2"].reshape(-1).numpy()], 1)
    ep = td["episode"].numpy()
    rows = []
    for e in np.unique(ep):
        m = ep == e
        rows.append({"episode": int(e), "success": True, **episode_summary(force[m], xy[m], erased[m])})
    return rows


def from_checkpoint(run, episodes: int, out, seed: int = 0, max_steps: int | None = None,
                    progress: bool = True) -> list:
    from vitacbullet.evaluation.rollout import evaluate

    traces = {}

    def observe(k, row):
        p = row["privileged"]
        traces.setdefault(k, []).append((float(p["board_force"]), *[float(x) for x in p["eraser_pose"][:2]],
                                         float(p["erased_region_1"]), float(p["erased_region_2"])))

    res = evaluate(run, episodes, out, seed=seed, observe=observe, progress=progress, max_steps=max_steps)
    rows = []
    for rec in res["per_episode"]:
        t = np.array(traces[rec["episode"]])
        fin = rec["final"]  # the step that ended the episode (the trace holds the observations before each action)
        t = np.vstack([t, [fin["board_force"], t[-1, 1], t[-1, 2], fin["erased_region_1"], fin["erased_region_2"]]])
        rows.append({"episode": rec["episode"], "success": rec["success"], "failure": rec["failure"],
                     **episode_summary(t[:, 0], t[:, 1:3], t[:, 3:5])})
    return rows


def aggregate(rows: list) -> dict:
    n = len(rows)
    regs = [r for row in rows for r in row["regions"]]
    fails = [row for row in rows if not row["success"]]
    return {"episodes": n, "whole_task": sum(row["success"] for row in rows),
            "episodes_returning_to_a_region": sum(any(r["returned"] for r in row["regions"]) for row in rows),
            "contact_steps_per_episode": {b: round(sum(r["contact_steps"][b] for r in regs) / max(n, 1), 1)
                                          for b in BANDS},
            "failed_episodes_with_a_region": {
                k: sum(any(r[k] for r in row["regions"]) for row in fails)
                for k in ("only_below", "only_above", "left_unfinished", "never_touched")}}


def write_report(out: Path, results: dict) -> None:
    write_json_atomic(out / "wipe_forces.json", results)
    lines = ["# Whiteboard: how hard each region was wiped", "",
             f"Steps with the eraser on the board (> {CONTACT_N} N), per episode, below / inside / above the "
             f"erasing window [{F_MIN:g}, {F_MAX:g}] N; then, of the failed episodes, how many have a region "
             "wiped only below the window, only above it, left with ink when the eraser moved on for good, or "
             "never touched; and in how many episodes the eraser came back to a region it had left with ink.", "",
             "| source | episodes | whole task | below | window | above | failed: only below | only above | "
             "left unfinished | never touched | came back |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, r in results.items():
        a, c, f = r["summary"], r["summary"]["contact_steps_per_episode"], r["summary"]["failed_episodes_with_a_region"]
        lines.append(f"| {label} | {a['episodes']} | {a['whole_task']} | {c['below']} | {c['window']} | {c['above']} "
                     f"| {f['only_below']} | {f['only_above']} | {f['left_unfinished']} | {f['never_touched']} "
                     f"| {a['episodes_returning_to_a_region']} |")
    (out / "wipe_forces.md").write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", action="append", default=[], help="whiteboard demo folder (repeatable)")
    p.add_argument("--checkpoint", action="append", default=[], metavar="LABEL=RUN",
                   help="a whiteboard checkpoint to roll out (repeatable)")
    p.add_argument("--episodes", type=int, default=15)
    p.add_argument("--seed", type=int, default=0, help="the evaluation's episode-seed list")
    p.add_argument("--max-steps", type=int, default=None, help="episode length limit (default: the task's)")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    return run_script(lambda: _run(a), "wipe_forces")


def _run(a) -> None:
    if not a.data and not a.checkpoint:
        raise VitacError("give --data DEMOS and/or --checkpoint LABEL=RUN")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for d in a.data:
        rows = from_demos(d)
        results[f"demos {Path(d).name}"] = {"source": str(d), "summary": aggregate(rows), "per_episode": rows}
    for label, run in labeled_runs(a.checkpoint).items():
        rows = from_checkpoint(run, a.episodes, out / label_folder(label), a.seed, a.max_steps)
        results[label] = {"source": run, "episodes_seed": a.seed, "summary": aggregate(rows), "per_episode": rows}
    write_report(out, results)
    print((out / "wipe_forces.md").read_text())


if __name__ == "__main__":
    raise SystemExit(main())
