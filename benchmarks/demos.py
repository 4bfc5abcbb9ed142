"""Demo recording throughput (frames/s) with 1 and 2 workers, whiteboard erasing, default resolutions.

``--workers 1`` records in this process (a torchrl Collector); ``--workers 2`` in two one-env processes
(vitacbullet/backends.py), each single-threaded. The ratio workers_2 / workers_1 tells whether
collection parallelises (goal ≥ 1.5× on 2 cores). Includes process start-up and TMC post-processing.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from vitacbullet.data.demos import DemoRecorder


def run(quick: bool = False) -> dict:
    episodes = 2 if quick else 6
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for w in (1, 2):
            t = time.perf_counter()
            meta = DemoRecorder("whiteboard_erasing", episodes, Path(d) / f"w{w}", seed=0, workers=w,
                                progress=False).run()
            out[f"workers_{w}"] = round(meta["frames"] / (time.perf_counter() - t), 1)
    out["speedup_2_over_1"] = round(out["workers_2"] / out["workers_1"], 2)
    return {"demo_frames_per_s": out}
