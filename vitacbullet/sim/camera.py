"""RGB cameras rendered by TinyRenderer (CPU, DIRECT mode)."""
from __future__ import annotations

import numpy as np

from vitacbullet.sim.lighting import LightingState


class Camera:
    """A pinhole camera. Fixed (``eye``/``target``) or attached to a link (looking along the link's +z)."""

    def __init__(self, client, hw=(128, 128), fov: float = 60.0, near: float = 0.02, far: float = 3.0,
                 eye=None, target=None, up=(0, 0, 1), body=None, link=None, shadow: bool = False):
        self.c, self.hw, self.shadow = client, tuple(hw), shadow
        self.body, self.link = body, link
        self.proj = client.computeProjectionMatrixFOV(fov, hw[1] / hw[0], near, far)
        self.view = None if eye is None else client.computeViewMatrix(eye, target, up)

    def _view_matrix(self):
        if self.view is not None:
            return self.view
        st = self.c.getLinkState(self.body, self.link, computeForwardKinematics=True)
        pos, quat = np.array(st[4]), st[5]
        rot = np.array(self.c.getMatrixFromQuaternion(quat)).reshape(3, 3)
        fwd, up = rot[:, 2], -rot[:, 0]
        return self.c.computeViewMatrix(pos, pos + fwd, up)

    def render(self, lighting: LightingState, name: str) -> np.ndarray:
        h, w = self.hw
        out = self.c.getCameraImage(w, h, viewMatrix=self._view_matrix(), projectionMatrix=self.proj,
                                    renderer=self.c.ER_TINY_RENDERER, shadow=int(self.shadow),
                                    flags=self.c.ER_NO_SEGMENTATION_MASK, **lighting.render_kwargs())
        rgb = np.asarray(out[2], dtype=np.uint8).reshape(h, w, 4)[..., :3]
        return lighting.apply_field(rgb, name)
