"""Picture panels of gel sensor frames: the tactile image, the indentation, the marker field as arrows."""
from __future__ import annotations

import cv2
import numpy as np


def _label(img, text):
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def indentation_panel(indent_m: np.ndarray, scale: int, vmax_m: float = 0.002) -> np.ndarray:
    v = np.clip(indent_m / vmax_m, 0, 1)
    img = cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1]
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def arrows_panel(rgb: np.ndarray, disp: np.ndarray, scale: int, step: int = 8, gain: float = 3.0) -> np.ndarray:
    """The tactile image, dimmed, with the displacement (pixels) drawn every ``step`` pixels, ``gain``x."""
    base = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    img = (base.astype(np.float32) * 0.55).astype(np.uint8).copy()
    h, w = disp.shape[:2]
    for r in range(step // 2, h, step):
        for c in range(step // 2, w, step):
            dx, dy = disp[r, c]
            if dx * dx + dy * dy < 0.04:
                continue
            p0 = (int((c + 0.5) * scale), int((r + 0.5) * scale))
            p1 = (int(p0[0] + dx * gain * scale), int(p0[1] + dy * gain * scale))
            cv2.arrowedLine(img, p0, p1, (80, 255, 120), 1, cv2.LINE_AA, tipLength=0.3)
    return img


def tactile_panels(frames: dict, scale: int = 2, arrow_gain: float = 3.0) -> np.ndarray:
    """One row per sensor: rgb | indentation | marker field arrows. ``frames`` maps a title to a
    ``GelSensor.read()`` dict (needs rgb, indentation, marker_disp). Returns uint8 RGB (H, W, 3)."""
    rows = []
    for title, f in frames.items():
        rgb = cv2.resize(f["rgb"], None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
        ind = indentation_panel(f["indentation"], scale)
        arr = arrows_panel(f["rgb"], f["marker_disp"], scale, gain=arrow_gain)
        peak = float(np.linalg.norm(f["marker_disp"], axis=-1).max())
        _label(rgb, f"{title}: tactile image")
        _label(ind, f"indentation (max {f['indentation'].max() * 1e3:.2f} mm)")
        _label(arr, f"marker field x{arrow_gain:g} (max {peak:.1f} px)")
        gap = np.full((rgb.shape[0], 4, 3), 255, np.uint8)
        rows.append(np.concatenate([rgb, gap, ind, gap, arr], 1))
    sep = np.full((4, rows[0].shape[1], 3), 255, np.uint8)
    out = rows[0]
    for r in rows[1:]:
        out = np.concatenate([out, sep, r], 0)
    return out
