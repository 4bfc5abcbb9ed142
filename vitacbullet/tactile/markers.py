"""Marker patterns printed on the gel and their motion.

Each episode draws a new pattern (interval +-5 %, rotation, offset, jitter, dropout): ``grid`` is a
regular dot grid (Xense-like sparse sensor), ``random`` a jittered lattice of small dots (InTac/DM-Tac-like
dense sensor). The pattern is rendered once per episode as an anti-aliased mask at rest; each frame warps
it by the displacement field u (pixels, defined at rest positions) with ``cv2.remap``. remap needs the
inverse map (rest position of each output pixel), x = y - u(x), solved by fixed-point iteration.
"""
from __future__ import annotations

import cv2
import numpy as np

_SUPERSAMPLE = 4
_INVERSE_ITERS = 3


class MarkerPattern:
    def __init__(self, cfg):
        self.cfg = cfg
        self.h, self.w = cfg.hw
        yy, xx = np.mgrid[0:self.h, 0:self.w].astype(np.float32)
        self._grid_x, self._grid_y = xx, yy

    def reset(self, rng: np.random.Generator) -> None:
        cfg, px = self.cfg, self.cfg.px
        scale = 1.0 + rng.uniform(-cfg.spacing_jitter, cfg.spacing_jitter)
        if cfg.marker_kind == "grid":
            rows, cols = cfg.marker_grid
            # spacing fitted so that the grid fills the pad with a half-interval margin
            sp = min(self.w / cols, self.h / rows) * scale
            gy, gx = np.mgrid[0:rows, 0:cols].astype(np.float64)
            pts = np.stack([(gx - (cols - 1) / 2) * sp, (gy - (rows - 1) / 2) * sp], -1).reshape(-1, 2)
            rot = np.deg2rad(rng.uniform(-3.0, 3.0))
            offset = rng.uniform(-0.15, 0.15, size=2) * sp
            radii = np.full(len(pts), cfg.marker_radius_m / px)
        else:
            sp = cfg.marker_spacing_m / px * scale
            diag = np.hypot(self.h, self.w)  # the rotated lattice must still cover the corners
            n_r, n_c = int(diag / (sp * 0.866)) + 4, int(diag / sp) + 4
            gy, gx = np.mgrid[0:n_r, 0:n_c].astype(np.float64)
            gx = gx + 0.5 * (gy % 2)                      # hexagonal lattice
            pts = np.stack([(gx - n_c / 2) * sp, (gy - n_r / 2) * sp * 0.866], -1).reshape(-1, 2)
            rot = rng.uniform(0, np.pi)
            offset = rng.uniform(-0.5, 0.5, size=2) * sp
            radii = cfg.marker_radius_m / px * rng.uniform(0.8, 1.25, size=len(pts))
        pts = pts + rng.normal(0.0, cfg.marker_jitter * sp, size=pts.shape)
        c, s = np.cos(rot), np.sin(rot)
        pts = pts @ np.array([[c, s], [-s, c]]) + offset + np.array([self.w / 2, self.h / 2])
        keep = rng.random(len(pts)) >= cfg.marker_dropout
        inside = (pts[:, 0] > -2) & (pts[:, 0] < self.w + 2) & (pts[:, 1] > -2) & (pts[:, 1] < self.h + 2)
        keep &= inside
        # rest centres in pixel coordinates: (x = column, y = row), pixel centres at integers
        self.rest = (pts[keep] - 0.5).astype(np.float32)
        self.radii = radii[keep].astype(np.float32)
        self.rest_mask = self._draw(self.rest, self.radii)

    def _draw(self, centres, radii) -> np.ndarray:
        ss = _SUPERSAMPLE
        canvas = np.zeros((self.h * ss, self.w * ss), np.uint8)
        shift = 4
        for (x, y), r in zip(centres, radii):
            # supersampled pixel i covers [i/ss - 0.5, ...): its centre maps to (i + 0.5) / ss - 0.5
            cx, cy = ((x + 0.5) * ss - 0.5) * (1 << shift), ((y + 0.5) * ss - 0.5) * (1 << shift)
            cv2.circle(canvas, (int(round(cx)), int(round(cy))), int(round(r * ss * (1 << shift))), 255,
                       thickness=-1, lineType=cv2.LINE_AA, shift=shift)
        mask = cv2.resize(canvas.astype(np.float32) / 255.0, (self.w, self.h), interpolation=cv2.INTER_AREA)
        return mask

    def warp(self, disp: np.ndarray) -> np.ndarray:
        """Marker mask after the gel moved by ``disp`` (h, w, 2) pixels, (dx, dy) at rest positions."""
        if not disp.any():
            return self.rest_mask
        gx, gy = self._grid_x, self._grid_y
        mx, my = gx - disp[..., 0], gy - disp[..., 1]
        for _ in range(_INVERSE_ITERS - 1):
            u = cv2.remap(disp, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            mx, my = gx - u[..., 0], gy - u[..., 1]
        return cv2.remap(self.rest_mask, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def positions(self, disp: np.ndarray) -> np.ndarray:
        """Current marker centres (M, 2) px (x, y): rest + disp sampled bilinearly at rest."""
        if len(self.rest) == 0:
            return self.rest.copy()
        x = self.rest[:, 0].reshape(1, -1)
        y = self.rest[:, 1].reshape(1, -1)
        u = cv2.remap(disp, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        return self.rest + u
