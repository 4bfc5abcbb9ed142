"""Synthetic marker images whose motion is known exactly.

Used as ground truth for DIS accuracy tests, by the TMC benchmark and by the synthetic test env.
This is not a tactile simulator (that is ``vitacbullet.tactile``): it draws dots on a coloured gel
at displaced sub-pixel positions, optionally adds imprint-like coloured shading, and nothing else.

Displacements are in flow order ``(..., 2) = (dx, dy)`` in pixels, sampled on the reference
(undeformed) pixel grid, i.e. exactly what DIS(reference -> current) should return.
"""
from __future__ import annotations

import numpy as np

from vitacbullet.errors import check_choice

MARKER_KINDS = ("dense", "sparse")


def _grid(hw):
    h, w = hw
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    return xx, yy


def gaussian_shear(hw, amplitude, sigma, centre, angle=0.0) -> np.ndarray:
    """A translation that fades out as a Gaussian: peak ``amplitude`` px at ``centre`` (x, y)."""
    xx, yy = _grid(hw)
    g = amplitude * np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2.0 * sigma**2))
    return np.stack([np.cos(angle) * g, np.sin(angle) * g], -1).astype(np.float32)


def radial_dilation(hw, amplitude, sigma, centre) -> np.ndarray:
    """Outward motion of a press: |d| peaks at ``amplitude`` px at radius ``sigma`` from ``centre``."""
    xx, yy = _grid(hw)
    dx, dy = xx - centre[0], yy - centre[1]
    g = amplitude * np.exp(0.5) / sigma * np.exp(-(dx**2 + dy**2) / (2.0 * sigma**2))
    return np.stack([g * dx, g * dy], -1).astype(np.float32)


def imprint_height(hw, depth, sigma, centre) -> np.ndarray:
    """A Gaussian dent (px of 'height'); only used to make shading that breaks brightness constancy."""
    xx, yy = _grid(hw)
    return (depth * np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2.0 * sigma**2))).astype(np.float32)


def _bilinear(field, x, y):
    h, w = field.shape[:2]
    x = np.clip(x, 0, w - 1.001)
    y = np.clip(y, 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    f = field
    return ((1 - fx) * (1 - fy) * f[y0, x0] + fx * (1 - fy) * f[y0, x0 + 1]
            + (1 - fx) * fy * f[y0 + 1, x0] + fx * fy * f[y0 + 1, x0 + 1])


class MarkerPattern:
    """Dots on a gel: ``dense`` = random small dots (DM-Tac/InTac-like), ``sparse`` = a jittered grid (Xense-like).

    ``render(disp)`` moves every dot centre ``c`` to ``c + disp(c)`` and draws it anti-aliased, so the
    true flow from ``render()`` to ``render(disp)`` is ``disp`` wherever there is texture.
    """

    def __init__(self, kind: str, hw=(120, 160), rng: np.random.Generator | None = None,
                 spacing: float | None = None, radius: float | None = None,
                 background=(150, 170, 200), marker_rgb=(30, 30, 40)):
        check_choice("marker kind", kind, MARKER_KINDS)
        rng = np.random.default_rng(0) if rng is None else rng
        h, w = self.hw = tuple(int(v) for v in hw)
        margin = 6.0  # dots just outside the frame can move in
        if kind == "sparse":
            s = spacing or max(h, w) / 14.0
            ys, xs = np.mgrid[-margin:h + margin:s, -margin:w + margin:s]
            pts = np.stack([xs.ravel(), ys.ravel()], -1) + rng.uniform(0, s, 2)
            pts = pts + rng.normal(0, 0.05 * s, pts.shape)
            self.radius = radius or 0.22 * s
        else:
            density = 1.0 / (spacing or 4.5) ** 2
            n = int(density * (h + 2 * margin) * (w + 2 * margin))
            pts = rng.uniform([-margin, -margin], [w + margin, h + margin], (n, 2))
            self.radius = radius or 1.1
        self.centres = pts.astype(np.float32)
        self.kind = kind
        self.background = np.asarray(background, np.float32)
        self.marker_rgb = np.asarray(marker_rgb, np.float32)
        r = int(np.ceil(self.radius + 1.5))
        oy, ox = np.mgrid[-r:r + 1, -r:r + 1]
        self._off = np.stack([ox.ravel(), oy.ravel()], -1)  # (k, 2) window offsets

    def coverage(self, disp: np.ndarray | None = None) -> np.ndarray:
        """Marker coverage in [0, 1] (h, w), float32."""
        h, w = self.hw
        c = self.centres
        if disp is not None:
            c = c + _bilinear(np.asarray(disp, np.float32), c[:, 0], c[:, 1])
        base = np.floor(c).astype(int)
        px = base[:, None, :] + self._off[None]  # (n, k, 2)
        d = np.linalg.norm(px + 0.0 - c[:, None, :], axis=-1)
        alpha = np.clip(self.radius + 0.5 - d, 0.0, 1.0)
        ok = (px[..., 0] >= 0) & (px[..., 0] < w) & (px[..., 1] >= 0) & (px[..., 1] < h) & (alpha > 0)
        cov = np.zeros(h * w, np.float32)
        np.maximum.at(cov, (px[..., 1] * w + px[..., 0])[ok], alpha[ok].astype(np.float32))
        return cov.reshape(h, w)

    def render(self, disp: np.ndarray | None = None, height: np.ndarray | None = None,
               shading_gain: float = 40.0, noise: float = 0.0,
               rng: np.random.Generator | None = None) -> np.ndarray:
        """uint8 (h, w, 3) RGB. ``height`` adds coloured directional shading (three lights 120° apart)."""
        h, w = self.hw
        img = np.broadcast_to(self.background, (h, w, 3)).astype(np.float32)
        if height is not None:
            gy, gx = np.gradient(np.asarray(height, np.float32))
            angles = np.deg2rad([90.0, 210.0, 330.0])
            shade = np.stack([np.cos(a) * gx + np.sin(a) * gy for a in angles], -1)
            img = img + shading_gain * shade
        a = self.coverage(disp)[..., None]
        img = img * (1 - a) + self.marker_rgb * a
        if noise > 0:
            rng = np.random.default_rng(0) if rng is None else rng
            img = img + rng.normal(0, noise, img.shape)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)
