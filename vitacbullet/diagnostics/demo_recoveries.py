"""How many demos show a recovery? Imitation can only learn the corrections its demonstrations show.

Each task defines, from the ground truth its demos record, the frames at which the expert is in an
error of the kind the policies make and recovers from it (``Task.recovery_frames``, described by
``Task.recovery_kind``): the whiteboard pressed above the erasing window, the tube meeting the rack off
the hole, the plug pushed on the socket without going in, the pencil pressed too hard on the blade.
Every kept demo succeeded, so an episode with such frames shows the error and the way out of it.

    python -m vitacbullet.diagnostics.demo_recoveries DATA [DATA ...] [--out FILE.json]

Per dataset: its task, revision and DART noise (``meta.json``), how many episodes show a recovery,
the recovery events (maximal runs of such frames) and frames in all.
"""
from __future__ import annotations

import argparse

import numpy as np

from vitacbullet.data.dataset import load_dataset
from vitacbullet.errors import VitacError, run_script
from vitacbullet.io import write_json_atomic
from vitacbullet.tasks import task_class


def demo_recoveries(data) -> dict:
    td, meta = load_dataset(data)
    task = meta.get("task")
    try:
        tcls = task_class(task)
    except VitacError:
        raise VitacError(f"{data} holds demos of {task!r}, not of a task of this package; "
                         "recoveries are defined per task (Task.recovery_frames)") from None
    priv = {k: td["privileged", k].numpy() for k in td["privileged"].keys() if td["privileged", k][0].numel() == 1}
    stages = {k: td["stage", k].numpy().astype(bool) for k in td["stage"].keys()}
    episode = td["episode"].numpy()
    rows = []
    for e in np.unique(episode):
        m = episode == e
        mask = tcls.recovery_frames({k: v[m].reshape(-1) for k, v in priv.items()},
                                    {k: v[m].reshape(-1) for k, v in stages.items()})
        if mask is None:
            raise VitacError(f"{task} defines no recovery (Task.recovery_frames); nothing to count")
        mask = np.asarray(mask, bool)
        events = int((mask & ~np.r_[False, mask[:-1]]).sum())
        rows.append({"episode": int(e), "frames": int(m.sum()), "recovery_frames": int(mask.sum()), "events": events})
    return {"data": str(data), "task": task, "task_revision": meta.get("task_revision", 1),
            "action_noise": meta.get("action_noise", 0.0), "kind": tcls.recovery_kind, "episodes": len(rows),
            "with_recovery": sum(r["events"] > 0 for r in rows), "events": sum(r["events"] for r in rows),
            "recovery_frames": sum(r["recovery_frames"] for r in rows), "per_episode": rows}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("data", nargs="+", help="demo dataset folder(s) from `vitacbullet demos`")
    p.add_argument("--out", default=None, help="write the results JSON here")
    a = p.parse_args(argv)
    return run_script(lambda: _report(a), "demo_recoveries")


def _report(a) -> None:
    out = [demo_recoveries(d) for d in a.data]
    for r in out:
        print(f"{r['task']} (revision {r['task_revision']}, DART {1000 * r['action_noise']:g} mrad): "
              f"{r['with_recovery']} of {r['episodes']} demos show a recovery ({r['kind']}); {r['events']} events, "
              f"{r['recovery_frames']} frames")
    if a.out:
        write_json_atomic(a.out, out)
        print(f"wrote {a.out}")


if __name__ == "__main__":
    raise SystemExit(main())
