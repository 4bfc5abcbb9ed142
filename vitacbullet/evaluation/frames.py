"""One video frame of an episode: third view | wrist | tactile left/right | TMC left/right."""
from __future__ import annotations

import cv2
import numpy as np

from vitacbullet.viz import label, tmc_to_rgb

TMC_SCALE = 0.5  # px², a fixed colour scale so frames and episodes compare


def _fit(img: np.ndarray, h: int) -> np.ndarray:
    w = int(round(img.shape[1] * h / img.shape[0]))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if img.shape[0] > h else cv2.INTER_NEAREST)


def compose_frame(step, height: int = 160, caption: str | None = None) -> np.ndarray:
    """``step``: a TensorDict (or dict) of one time step in the key schema; missing panels are skipped."""
    def get(*key):
        try:
            v = step[key]
        except KeyError:
            return None
        return np.asarray(v.numpy() if hasattr(v, "numpy") else v)

    tiles = []
    for cam in ("third", "wrist"):
        v = get("pixels", cam)
        if v is not None:
            tiles.append(label(_fit(v, height), cam))
    for pad in ("left", "right"):
        v = get("tactile", pad)
        if v is not None:
            tiles.append(label(_fit(v, height), f"tactile {pad}"))
    for pad in ("left", "right"):
        v = get("tmc", pad)
        if v is not None:
            tiles.append(label(_fit(tmc_to_rgb(v.reshape(v.shape[-2:]), TMC_SCALE), height), f"TMC {pad}"))
    frame = np.concatenate(tiles, 1)
    if caption:
        bar = np.full((22, frame.shape[1], 3), 30, np.uint8)
        cv2.putText(bar, caption, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        frame = np.concatenate([frame, bar], 0)
    return frame
