"""Demo recording throughput (frames/s) with 1 and 2 collector workers, whiteboard erasing, default resolutions.

Note: each worker process runs single-threaded; the ratio workers_2 / workers_1 is what tells whether
collection parallelises (goal ≥ 1.7× on 2 cores). Includes process start-up and TMC post-processing.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from vitacbullet.data.demos import DemoRecorder


def run(quick: bool = False) -> dict:
    episodes = 2 if quick else 4
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for w in (1, 2):
            t = time.perf_counter()
            meta = DemoRecorder("whiteboard_erasing", episodes, Path(d) / f"w{w}", seed=0, workers=w,
                                progress=False).run()
            out[f"workers_{w}"] = round(meta["frames"] / (time.perf_counter() - t), 1)
    out["speedup_2_over_1"] = round(out["workers_2"] / out["workers_1"], 2)
    return {"demo_frames_per_s": out}
