"""The sensor's own optics: background under its LEDs, shading of the imprint, sensor noise.

The sensor is enclosed: nothing of the scene's lighting enters, so the image depends only on the gel's
shape and markers. Shading adds the change of three coloured side lights (Lambertian, seen from inside)
relative to the flat gel to a per-episode background, the way real GelSight images look: a flat gel shows
the background, an imprint shows coloured slopes.
"""
from __future__ import annotations

import cv2
import numpy as np

_NOISE_BANK = 16  # pre-drawn noise frames per episode (drawing 57k normals per frame costs ~0.6 ms)


class Optics:
    def __init__(self, cfg):
        self.cfg = cfg
        h, w = cfg.hw
        self.h, self.w = h, w
        el = np.deg2rad(cfg.light_elevation_deg)
        self._flat = np.sin(el)
        self._light_xy = np.array([[np.cos(el) * np.cos(np.deg2rad(a)), np.cos(el) * np.sin(np.deg2rad(a))]
                                   for a in cfg.light_azimuths_deg], dtype=np.float32)
        self._light_rgb = np.asarray(cfg.light_colors, dtype=np.float32)

    def reset(self, rng: np.random.Generator) -> None:
        cfg, h, w = self.cfg, self.h, self.w
        base = np.asarray(cfg.background_rgb, np.float32) * rng.uniform(0.96, 1.04, size=3).astype(np.float32)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        u, v = (xx + 0.5) / w - 0.5, (yy + 0.5) / h - 0.5
        r2 = (u ** 2 + v ** 2) / 0.5
        bg = base[None, None, :] * (1.0 - cfg.vignette * r2)[..., None]
        # each LED brightens the gel on its own side: a gentle coloured gradient, as in real sensors
        for (lx, ly), rgb in zip(self._light_xy, self._light_rgb):
            side = (u * lx + v * ly) / np.hypot(lx, ly)
            bg = bg + (rng.uniform(6, 12) * side)[..., None] * rgb[None, None, :]
        tex = rng.normal(0.0, 1.0, size=(h, w)).astype(np.float32)
        tex = cv2.GaussianBlur(tex, (0, 0), 1.2)
        tex *= cfg.gel_texture / max(float(tex.std()), 1e-6)
        self.background = (bg + tex[..., None]).astype(np.float32)
        self.gain = cfg.light_gain * float(rng.uniform(0.92, 1.08))
        rgb = self.gain * self._light_rgb                       # (lights, 3)
        m = np.stack([self._flat * rgb.sum(0),                  # coefficient of (nz - 1)
                      -(self._light_xy[:, 0:1] * rgb).sum(0),   # of gx nz
                      -(self._light_xy[:, 1:2] * rgb).sum(0),   # of gy nz
                      np.full(3, cfg.contact_tint * 1000.0)], 1)  # of the depth (levels per m)
        self._shade_matrix = m.astype(np.float32)
        self.noise = rng.normal(0.0, cfg.noise_std, size=(_NOISE_BANK, h, w, 3)).astype(np.float32)
        self._noise_rng = np.random.default_rng(rng.integers(2 ** 63))

    def shade(self, height_m: np.ndarray, px: float) -> np.ndarray:
        """float32 (h, w, 3) image of a gel indented by ``height_m`` (m), before markers and noise."""
        gx = cv2.Sobel(height_m, cv2.CV_32F, 1, 0, ksize=3, scale=1.0 / (8.0 * px))
        gy = cv2.Sobel(height_m, cv2.CV_32F, 0, 1, ksize=3, scale=1.0 / (8.0 * px))
        nz = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
        # inside normal -(gx, gy, 1) nz against lights below the gel at (lx, ly, -sin el): the change of
        # n.L from the flat gel is linear in (nz - 1, gx nz, gy nz), so all lights and colours are one 3x4
        # colour transform of those maps and the depth (contact tint)
        feats = cv2.merge([nz - 1.0, gx * nz, gy * nz, height_m])
        return cv2.add(self.background, cv2.transform(feats, self._shade_matrix))

    def finish(self, img: np.ndarray, marker_mask: np.ndarray, noise: bool = True) -> np.ndarray:
        """Draw markers (mask in [0, 1]) and add sensor noise; returns uint8 (h, w, 3)."""
        a = (self.cfg.marker_darkness * marker_mask)[..., None]
        img = img * (1.0 - a) + a * np.asarray(self.cfg.marker_rgb, np.float32)
        if noise:
            img += self.noise[self._noise_rng.integers(_NOISE_BANK)]
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)

    def set_markers(self, rest_mask: np.ndarray) -> None:
        """Pre-compose the no-contact frames (reference + each noise frame of the bank) for this pattern."""
        self._reference = self.finish(self.background, rest_mask, noise=False)
        a = (self.cfg.marker_darkness * rest_mask)[..., None]
        flat = self.background * (1.0 - a) + a * np.asarray(self.cfg.marker_rgb, np.float32)
        self._flat_bank = np.clip(flat[None] + self.noise + 0.5, 0, 255).astype(np.uint8)

    def reference(self) -> np.ndarray:
        """The noise-free no-contact frame."""
        return self._reference.copy()

    def flat_frame(self) -> np.ndarray:
        """A no-contact frame with fresh sensor noise (from the pre-composed bank: no per-pixel work)."""
        return self._flat_bank[self._noise_rng.integers(_NOISE_BANK)].copy()
