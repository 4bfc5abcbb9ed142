"""TMC speed, one thread: a TMC frame = preprocess the new frame + DIS(T0->Tt) + DIS(Tt-1->Tt) + dot product,
for one 120×160 pad (first and previous frames are cached preprocessed, as the online tracker does).

``dis_1024x436_fps`` is one DIS flow at the paper's quoted size (600 Hz on one core) with the paper's
Table 5 settings, on a synthetic dense-marker image pair; the paper's figure came from other hardware
(and, in Kroeger et al., from their fastest operating point). Rates are the best of three rounds.
"""
from __future__ import annotations

import time

import cv2
import numpy as np

from vitacbullet.tactile.synthetic import MarkerPattern, imprint_height, radial_dilation
from vitacbullet.tmc import DEFAULT_DIS, PAPER_DIS, TMC, FlowEstimator, Preprocess


def _rate(fn, min_time: float, min_reps: int = 20) -> float:
    """Calls per second, best of 3 rounds (the machine is shared: the best round is the least disturbed)."""
    fn()
    best = 0.0
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while n < min_reps or time.perf_counter() - t0 < min_time:
            fn()
            n += 1
        best = max(best, n / (time.perf_counter() - t0))
    return best


def _frames(hw, rng):
    pat = MarkerPattern("dense", hw, rng)
    c = (hw[1] / 2, hw[0] / 2)
    s = 0.12 * max(hw)
    return [pat.render(radial_dilation(hw, a, s, c), imprint_height(hw, 2 * a, s, c), shading_gain=300)
            for a in (0.0, 1.0, 1.4)]


def run(quick: bool = False) -> dict:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        t = 0.2 if quick else 1.0
        rng = np.random.default_rng(0)
        out = {}
        t0, t1, t2 = _frames((120, 160), rng)
        for name, dis in (("default", DEFAULT_DIS), ("paper", PAPER_DIS)):
            tmc = TMC(dis=dis)
            first, prev = tmc.preprocess(t0), tmc.preprocess(t1)
            fps = _rate(lambda: tmc.from_preprocessed(first, prev, tmc.preprocess(t2)), t)
            out["tmc_fps" if name == "default" else "tmc_fps_paper_dis"] = round(fps, 1)
            est = FlowEstimator(dis)
            cur = tmc.preprocess(t2)
            out[f"dis_120x160_ms_{name}"] = round(1e3 / _rate(lambda: est.flow(first, cur), t), 4)
        pre = Preprocess()
        out["preprocess_120x160_ms"] = round(1e3 / _rate(lambda: pre(t2), t), 4)
        out["tmc_fps_finest_scale"] = {"default": DEFAULT_DIS.finest_scale, "paper": PAPER_DIS.finest_scale}
        b0, _, b2 = _frames((436, 1024), rng)
        g0, g2 = pre(b0), pre(b2)
        paper, default = FlowEstimator(PAPER_DIS), FlowEstimator(DEFAULT_DIS)
        out["dis_1024x436_fps"] = round(_rate(lambda: paper.flow(g0, g2), t), 1)
        out["dis_1024x436_fps_default_dis"] = round(_rate(lambda: default.flow(g0, g2), t), 1)
        # OpenCV's fastest preset (finest scale 2, stride 4, 12 iterations, no variational refinement),
        # to show how much of the gap to the paper's 600 Hz is the refinement stage
        fast = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
        out["dis_1024x436_fps_opencv_ultrafast"] = round(_rate(lambda: fast.calc(g0, g2, None), t), 1)
        return out
    finally:
        cv2.setNumThreads(threads)
