"""Angle statistics shared by diagnostics and studies: wrapping to (-180, 180] and circular correlation."""
from __future__ import annotations

import numpy as np


def wrap_deg(a):
    return (np.asarray(a, float) + 180.0) % 360.0 - 180.0


def circular_correlation(a_deg, b_deg) -> float:
    """Circular correlation coefficient of two angle samples (Jammalamadaka and SenGupta, 2001)."""
    a, b = np.radians(a_deg), np.radians(b_deg)
    sa = np.sin(a - np.angle(np.exp(1j * a).mean()))
    sb = np.sin(b - np.angle(np.exp(1j * b).mean()))
    den = np.sqrt((sa ** 2).sum() * (sb ** 2).sum())
    return float((sa * sb).sum() / den) if den > 0 else float("nan")
