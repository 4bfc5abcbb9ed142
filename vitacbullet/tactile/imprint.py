"""Gel imprint: rigid penetration depth -> smooth gel surface (Taxim-style pyramid blur).

The gel surface cannot enter the object, so it is indented at least as much as the object penetrates
(indent >= raw); around the contact an elastomer cannot follow a step, so it sags smoothly. Blurring
coarse-to-fine and re-imposing the object (max with raw) after each level gives that skirt while the
contact region keeps the object's exact shape.
"""
from __future__ import annotations

import cv2
import numpy as np


def smooth_imprint(raw: np.ndarray, sigmas_px, final_sigma_px: float = 0.0) -> np.ndarray:
    """raw: float32 (h, w) indentation (m, >= 0). Returns the blurred gel indentation (same shape).
    ``final_sigma_px`` rounds off the kink where the gel leaves the object (it would show as a ring
    in the shading)."""
    out = raw
    for s in sigmas_px:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=float(s), borderType=cv2.BORDER_REPLICATE)
        out = np.maximum(out, raw)  # where the gel touches, it has the object's shape
    if final_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=float(final_sigma_px), borderType=cv2.BORDER_REPLICATE)
    return out.astype(np.float32, copy=False)
