"""Gel sensor speed: one 120x160 frame per sensor, one thread, with contact (the depth render runs) and
without (the render is skipped). The scene is the ProbeRig: a 6 mm sphere pressed at 5 N."""
from __future__ import annotations

import time

import numpy as np

from vitacbullet.schema import SENSOR_KINDS, TACTILE_HW
from vitacbullet.sim.probe import ProbeRig


def _time_reads(sensor, n):
    sensor.read()  # warm-up
    stages = {}
    t0 = time.perf_counter()
    for _ in range(n):
        sensor.read()
        for k, v in sensor.timings.items():
            stages[k] = stages.get(k, 0.0) + v
    dt = (time.perf_counter() - t0) / n
    return dt, {k: round(v / n, 3) for k, v in stages.items()}


def run(quick: bool = False) -> dict:
    n = 30 if quick else 300
    fps, breakdown, fps_flat = {}, {}, {}
    for kind in SENSOR_KINDS:
        rig = ProbeRig(kind=kind, shape="sphere", seed=0, hw=TACTILE_HW)
        try:
            rig.run([("wait", 0.05)])
            dt, _ = _time_reads(rig.sensor, n)
            fps_flat[kind] = round(1.0 / dt, 1)
            rig.run([("press", 5.0, 0.4), ("hold", 0.1)])
            assert rig.sensor.read()["rendered"]
            dt, stages = _time_reads(rig.sensor, n)
            fps[kind] = round(1.0 / dt, 1)
            stages["total"] = round(dt * 1e3, 3)
            breakdown[kind] = stages
        finally:
            rig.close()
    return {"tactile_fps": fps, "tactile_ms_breakdown": breakdown, "tactile_fps_no_contact": fps_flat,
            "tactile_frame": {"hw": list(TACTILE_HW), "scene": "ProbeRig sphere r=6 mm at 5 N",
                              "reads": n, "numpy": np.__version__}}
