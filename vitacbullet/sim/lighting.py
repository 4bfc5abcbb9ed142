"""Lighting randomization for the RGB cameras (never for the enclosed tactile sensors).

TinyRenderer has one directional light (direction, colour, ambient/diffuse/specular coefficients), so
spatially non-uniform light is added in image space as a multiplicative field (a spot or a gradient).

Modes:
- ``none``: the fixed default light.
- ``uniform``: per episode, a global change of intensity, colour and direction.
- ``nonuniform``: ``uniform`` plus a per-camera spot or gradient.
- ``temporal``: ``nonuniform`` whose parameters drift during the episode (a slow sinusoid with random
  phase: a passing cloud, a flickering lamp).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vitacbullet.errors import check_choice
from vitacbullet.schema import LIGHTING_MODES

DEFAULT = dict(direction=np.array([0.4, -0.5, 1.0]), color=np.array([1.0, 1.0, 1.0]),
               ambient=0.6, diffuse=0.5, specular=0.05)


@dataclass
class LightingState:
    mode: str
    direction: np.ndarray = field(default_factory=lambda: DEFAULT["direction"].copy())
    color: np.ndarray = field(default_factory=lambda: DEFAULT["color"].copy())
    ambient: float = DEFAULT["ambient"]
    diffuse: float = DEFAULT["diffuse"]
    # image-space field per camera: kind ("spot"|"gradient"), centre/direction, gain
    fields: dict = field(default_factory=dict)
    # temporal drift: angular frequency (rad/s) and phase
    omega: float = 0.0
    phase: float = 0.0

    def at(self, t: float) -> "LightingState":
        """The lighting at time t (s) into the episode; only ``temporal`` changes with t."""
        if self.mode != "temporal":
            return self
        s = np.sin(self.omega * t + self.phase)
        out = LightingState(self.mode, self.direction.copy(), self.color.copy(), self.ambient, self.diffuse,
                            {}, self.omega, self.phase)
        out.ambient = float(np.clip(self.ambient * (1 + 0.35 * s), 0.15, 1.2))
        out.diffuse = float(np.clip(self.diffuse * (1 - 0.35 * s), 0.1, 1.2))
        ang = 0.8 * s
        c, sn = np.cos(ang), np.sin(ang)
        d = self.direction
        out.direction = np.array([c * d[0] - sn * d[1], sn * d[0] + c * d[1], d[2]])
        for cam, f in self.fields.items():
            g = dict(f)
            g["center"] = np.clip(np.asarray(f["center"]) + 0.25 * np.array([s, np.cos(self.omega * t)]), 0, 1)
            g["gain"] = f["gain"] * (0.5 + 0.5 * abs(s))
            out.fields[cam] = g
        return out

    def render_kwargs(self) -> dict:
        return dict(lightDirection=self.direction.tolist(), lightColor=self.color.tolist(),
                    lightAmbientCoeff=self.ambient, lightDiffuseCoeff=self.diffuse,
                    lightSpecularCoeff=DEFAULT["specular"])

    def apply_field(self, img: np.ndarray, cam: str) -> np.ndarray:
        f = self.fields.get(cam)
        if f is None:
            return img
        h, w = img.shape[:2]
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        yy, xx = yy / max(h - 1, 1), xx / max(w - 1, 1)
        if f["kind"] == "spot":
            r2 = (xx - f["center"][0]) ** 2 + (yy - f["center"][1]) ** 2
            m = 1.0 + f["gain"] * np.exp(-r2 / (2 * f["radius"] ** 2))
        else:
            d = np.asarray(f["dir"])
            m = 1.0 + f["gain"] * ((xx - 0.5) * d[0] + (yy - 0.5) * d[1])
        return np.clip(img.astype(np.float32) * m[..., None], 0, 255).astype(np.uint8)


def sample_lighting(mode: str, rng: np.random.Generator, cameras=("third", "wrist")) -> LightingState:
    """Draw one episode's lighting from the env's seeded generator."""
    check_choice("lighting mode", mode, LIGHTING_MODES)
    st = LightingState(mode)
    if mode == "none":
        return st
    az, el = rng.uniform(-np.pi, np.pi), rng.uniform(0.4, 1.3)
    st.direction = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
    st.color = rng.uniform(0.7, 1.0, size=3)
    st.ambient = float(rng.uniform(0.3, 0.9))
    st.diffuse = float(rng.uniform(0.2, 0.8))
    if mode in ("nonuniform", "temporal"):
        for cam in cameras:
            if rng.random() < 0.5:
                st.fields[cam] = dict(kind="spot", center=rng.uniform(0.1, 0.9, 2), radius=float(rng.uniform(0.15, 0.4)),
                                      gain=float(rng.choice([-1, 1]) * rng.uniform(0.3, 0.7)))
            else:
                a = rng.uniform(-np.pi, np.pi)
                st.fields[cam] = dict(kind="gradient", dir=[np.cos(a), np.sin(a)], center=[0.5, 0.5],
                                      gain=float(rng.uniform(0.4, 0.9)))
    if mode == "temporal":
        st.omega = float(rng.uniform(0.6, 2.0))
        st.phase = float(rng.uniform(0, 2 * np.pi))
    return st
