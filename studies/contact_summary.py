"""How evaluated whiteboard episodes met the board: never touched, pressed past the erasing window.

Reads evaluation ``results.json`` files (their per-episode ``final`` ground truth) and, with
``--board-heights``, re-creates each episode's board from its seed to report the heights of the
episodes that never touched it (does a stall depend on the board?). Only resets are run, no policy.

    python -m studies.contact_summary RESULTS.json [...] [--board-heights]
"""
from __future__ import annotations

import argparse

from vitacbullet.envs.base import VitacEnv
from vitacbullet.errors import run_script
from vitacbullet.evaluation.results import read_results
from vitacbullet.tasks.whiteboard_erasing import F_MAX

TOUCH_N = 0.6  # N: a peak board force below this counts as never touching (felt contact noise is below it)


def contact_summary(paths, board_heights: bool = False) -> list:
    rows, env = [], None
    try:
        for path in paths:
            r = read_results(path)
            eps = r["per_episode"]
            never = [e for e in eps if e["final"]["max_board_force"] < TOUCH_N]
            touched = [e for e in eps if e["final"]["max_board_force"] >= TOUCH_N]
            row = {"results": str(path), "policy": r.get("policy"), "episodes": len(eps), "never_touched": len(never),
                   "touched": len(touched), "touched_above_window": sum(e["final"]["max_board_force"] > F_MAX
                                                                        for e in touched),
                   "mean_erased_fraction": round(sum(e["final"]["erased_fraction"] for e in eps) / len(eps), 3)}
            if board_heights and never:
                if env is None:
                    env = VitacEnv(r["task"], camera_hw=(16, 16), tactile_hw=(18, 24))
                dz = []
                for e in never:
                    env.reset(seed=r["seeds"][e["episode"]])
                    dz.append(round(env.task.dz * 1000, 1))
                row["never_touched_board_dz_mm"] = sorted(dz)
            rows.append(row)
    finally:
        if env is not None:
            env.close()
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("results", nargs="+")
    p.add_argument("--board-heights", action="store_true")
    a = p.parse_args(argv)

    def report():
        for row in contact_summary(a.results, a.board_heights):
            print(row)

    return run_script(report, "contact_summary")


if __name__ == "__main__":
    raise SystemExit(main())
