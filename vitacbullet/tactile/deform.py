"""Gel surface displacement: dilation + shear with stick/slip memory + twist.

- Dilation: pressing pushes the gel sideways, away from the imprint. Modelled (after FOTS's radial model)
  as the convolution of the indentation with r·exp(-r²/2σ²), done separably.
- Shear with memory, per contact partner (a bristle / Dahl model; no public simulator has it): the gel
  under a partner is stuck to it, so the partner's motion relative to the pad since contact onset,
  measured at the contact centroid, shears the gel by δ. Where k_t|δ| exceeds μF_n the gel slips: δ is
  clamped and the anchor is dragged along. This gives stick (δ grows with motion), gross slip (δ
  saturates) and partial recovery when the motion reverses (δ shrinks from the saturated value).
  PyBullet's friction is itself compliant in stick (measured: the friction force grows ~7 N/mm of relative
  motion), so a static load on a held object shows up as relative motion too. PyBullet's friction force is
  not used for the field: it flips sign instantly on reversal, a real gel does not.
- Twist: relative yaw about the pad normal since onset, clamped with the same slip limit at the patch's
  mean radius.
The shear and twist are spread over the partner's contact patch blurred by the gel's spread length.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class PartnerState:
    """Stick/slip memory of one contact partner, pad frame, metres / radians."""
    T_prev: np.ndarray                  # partner pose in the pad frame at the last update (4x4)
    mu: float                           # combined friction coefficient (pad x partner)
    delta: np.ndarray = field(default_factory=lambda: np.zeros(2))   # bristle shear (m)
    theta: float = 0.0                  # bristle twist (rad)
    centroid: np.ndarray = field(default_factory=lambda: np.zeros(2))
    fn: float = 0.0
    radius: float = 0.0                 # mean patch radius (m), from the last rendered patch
    slipping: bool = False

    def limit(self, cfg) -> float:
        return self.mu * self.fn / cfg.shear_stiffness

    def advance(self, T_now: np.ndarray, centroid: np.ndarray, fn: float, cfg) -> None:
        """Integrate the relative motion since the last update at the contact centroid, then clamp."""
        rel = T_now @ np.linalg.inv(self.T_prev)
        c = np.array([centroid[0], centroid[1], 0.0, 1.0])
        moved = rel @ c
        self.delta = self.delta + (moved[:2] - c[:2])
        self.theta += float(np.arctan2(rel[1, 0], rel[0, 0]))
        self.T_prev, self.centroid, self.fn = T_now, np.asarray(centroid[:2], float), float(fn)
        lim = self.limit(cfg)
        a = cfg.twist_limit_scale * max(self.radius, 1e-4)
        total = np.linalg.norm(self.delta) + a * abs(self.theta)
        moved_any = bool(np.any(np.abs(rel[:3, 3]) > 1e-9) or abs(rel[1, 0]) > 1e-9)
        if moved_any:  # a repeated update without motion keeps the last verdict
            self.slipping = total > lim
        if total > lim:
            k = lim / total if total > 0 else 0.0
            self.delta = self.delta * k
            self.theta *= k


class DisplacementField:
    """Dilation and the patch spread are smooth on the scale of millimetres: they are computed at half
    resolution and upsampled."""

    def __init__(self, cfg):
        self.cfg = cfg
        px = cfg.px
        h, w = cfg.hw
        self._half = (w // 2, h // 2)
        s = cfg.dilation_sigma_m / (2 * px)             # in half-resolution pixels
        r = int(np.ceil(3 * s))
        t = np.arange(-r, r + 1, dtype=np.float32)
        g = np.exp(-t ** 2 / (2 * s * s)).astype(np.float32)
        # correlation kernel: dst(p) = sum_q src(p + q) k(q); the gel moves away from the imprint, so
        # a source at +q pushes p towards -q
        self._odd = (-t / s * g).astype(np.float32)
        self._even = g
        # gain ~ bulge displacement per unit depth; x2: the output is in full-resolution pixels
        self._norm = 2.0 * cfg.dilation_gain / (s * s)
        self._spread = cfg.shear_spread_m / (2 * px)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        self._x_m = (xx + 0.5 - w / 2) * px
        self._y_m = (yy + 0.5 - h / 2) * px

    def _up(self, a):
        return cv2.resize(a, (self.cfg.hw[1], self.cfg.hw[0]), interpolation=cv2.INTER_LINEAR)

    def dilation(self, indent_m: np.ndarray) -> np.ndarray:
        small = cv2.resize(indent_m, self._half, interpolation=cv2.INTER_AREA) * (self._norm / (2 * self.cfg.px))
        ux = cv2.sepFilter2D(small, cv2.CV_32F, self._odd, self._even, borderType=cv2.BORDER_CONSTANT)
        uy = cv2.sepFilter2D(small, cv2.CV_32F, self._even, self._odd, borderType=cv2.BORDER_CONSTANT)
        return self._up(cv2.merge([ux, uy]))

    def patch_weight(self, patch: np.ndarray) -> np.ndarray:
        """Blurred contact patch, 1 inside a large patch; how much the gel follows the stuck region."""
        small = cv2.resize(patch.astype(np.float32), self._half, interpolation=cv2.INTER_AREA)
        wgt = self._up(cv2.GaussianBlur(small, (0, 0), self._spread, borderType=cv2.BORDER_CONSTANT))
        m = float(wgt.max())
        return wgt / m if m > 0 else wgt

    def shear_twist(self, weight: np.ndarray, shear_m: np.ndarray, theta: float, centre_m) -> np.ndarray:
        """Pixels (h, w, 2): the stuck region translated by shear_m and rotated by theta about centre_m."""
        px = self.cfg.px
        dx = self._x_m - centre_m[0]
        dy = self._y_m - centre_m[1]
        c, s = np.cos(theta), np.sin(theta)
        ux = (shear_m[0] + (c - 1) * dx - s * dy) / px
        uy = (shear_m[1] + s * dx + (c - 1) * dy) / px
        return np.stack([ux * weight, uy * weight], -1).astype(np.float32)
