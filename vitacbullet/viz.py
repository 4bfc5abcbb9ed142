"""Colour coding for tactile motion: flow as an HSV colour wheel or arrows, TMC as a diverging map.

All functions take numpy arrays and return uint8 RGB images of the same height and width, so panels
can be concatenated for videos (``vitacbullet tmc-video``) and figures (``vitacbullet tmc-analysis``).
"""
from __future__ import annotations

import cv2
import numpy as np

PANELS = ("raw", "cumulative", "transient", "tmc")


def robust_scale(values, percentile: float = 99.5, floor: float = 1e-6) -> float:
    """A colour-scale maximum that ignores a few outliers: the given percentile of |values|."""
    v = np.abs(np.asarray(values, np.float32)).ravel()
    return float(max(np.percentile(v, percentile), floor)) if v.size else floor


def flow_to_rgb(flow: np.ndarray, scale: float) -> np.ndarray:
    """(h, w, 2) flow -> RGB: hue = direction (Middlebury-like wheel), brightness = |flow| / scale."""
    fx, fy = flow[..., 0].astype(np.float32), flow[..., 1].astype(np.float32)
    mag, ang = cv2.cartToPolar(fx, fy, angleInDegrees=True)
    hsv = np.empty((*flow.shape[:2], 3), np.uint8)
    hsv[..., 0] = (ang / 2.0).astype(np.uint8)  # OpenCV hue is 0..179
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(255.0 * mag / max(scale, 1e-6), 0, 255).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def flow_arrows(flow: np.ndarray, scale: float, background: np.ndarray | None = None, step: int = 8,
                length_px: float | None = None) -> np.ndarray:
    """Arrows on a grid every ``step`` px; an arrow of |flow| = scale is ``length_px`` long (default: step)."""
    h, w = flow.shape[:2]
    img = np.full((h, w, 3), 255, np.uint8) if background is None else (0.5 * background + 127).astype(np.uint8)
    k = (length_px or step) / max(scale, 1e-6)
    for y in range(step // 2, h, step):
        for x in range(step // 2, w, step):
            dx, dy = flow[y, x]
            if dx * dx + dy * dy * 1.0 < (0.05 * scale) ** 2:
                continue
            cv2.arrowedLine(img, (x, y), (int(round(x + k * dx)), int(round(y + k * dy))), (200, 30, 30), 1,
                            cv2.LINE_AA, tipLength=0.3)
    return img


_DIVERGING = None


def _diverging_lut() -> np.ndarray:
    global _DIVERGING
    if _DIVERGING is None:
        from matplotlib import colormaps

        _DIVERGING = (colormaps["RdBu_r"](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)
    return _DIVERGING


def tmc_to_rgb(tmc: np.ndarray, scale: float) -> np.ndarray:
    """(h, w) TMC -> RGB: red positive (making contact), blue negative (releasing), white zero; ±scale saturate."""
    idx = np.clip(np.round(127.5 + 127.5 * tmc / max(scale, 1e-12)), 0, 255).astype(np.uint8)
    return _diverging_lut()[idx]


def label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    s = max(0.35, img.shape[0] / 400.0)
    cv2.putText(out, text, (4, int(14 * s / 0.35)), cv2.FONT_HERSHEY_SIMPLEX, s, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (4, int(14 * s / 0.35)), cv2.FONT_HERSHEY_SIMPLEX, s, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def panels(raw, cumulative, transient, tmc, cumulative_scale: float, transient_scale: float, tmc_scale: float,
           style: str = "hsv", upscale: int = 1, labels: bool = True) -> np.ndarray:
    """raw | cumulative | transient | TMC side by side (uint8 RGB). Each panel has its own colour scale
    because transient motion is typically several times smaller than cumulative motion."""
    def big(a, interp=cv2.INTER_NEAREST):
        return a if upscale == 1 else cv2.resize(a, None, fx=upscale, fy=upscale, interpolation=interp)

    raw_u = big(raw, cv2.INTER_LINEAR)
    if style == "arrows":
        flows = [flow_arrows(big(f, cv2.INTER_LINEAR) * upscale, s * upscale, raw_u, step=8 * upscale)
                 for f, s in ((cumulative, cumulative_scale), (transient, transient_scale))]
    else:
        flows = [big(flow_to_rgb(f, s)) for f, s in ((cumulative, cumulative_scale), (transient, transient_scale))]
    ims = [raw_u, *flows, big(tmc_to_rgb(tmc, tmc_scale))]
    if labels:
        ims = [label(a, t) for a, t in zip(ims, PANELS)]
    return np.concatenate(ims, axis=1)


def percent_with_ci(stats) -> tuple:
    """Success rates in % and their Wilson intervals as matplotlib's asymmetric ``yerr``, from stage
    records ({"success", "ci95"}, as evaluations write them)."""
    ys = [100 * s["success"] for s in stats]
    return ys, [[y - 100 * s["ci95"][0] for y, s in zip(ys, stats)], [100 * s["ci95"][1] - y for y, s in zip(ys, stats)]]
