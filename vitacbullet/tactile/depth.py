"""Orthographic TinyRenderer depth camera behind the gel.

The camera sits behind the pad looking along the pad's +z; image column c / row r look at the pad-frame
point x = (c + 0.5 - w/2) px, y = (r + 0.5 - h/2) px. Only surfaces with z in [-depth_window, 0) are kept.

Two TinyRenderer details this relies on (pybullet 3.2.7, read from bullet3's TinyRenderer sources and
checked in tests/test_tactile.py):
- TinyRenderer derives its near/far clip planes from the projection matrix *assuming a perspective matrix*
  (near = P[14]/(P[10]-1), far = P[14]/(P[10]+1)) and discards fragments outside them. An orthographic
  matrix with the usual -2/(f-n) third row therefore clips the wrong slab. We give an orthographic x/y
  and w = 1 but the perspective third row; clip z is then linear in distance, the derived planes are the
  ones we want, and the returned depth decodes with the usual perspective formula.
- TinyRenderer samples pixel (i, j) at integer screen coordinates, not pixel centres, so the frustum is
  shifted by half a pixel.

Speed: TinyRenderer transforms every visual triangle of every body, even off-screen ones (a Panda arm costs
~15 ms at 160x120). Bodies other than the pad's contact partners are hidden with alpha = 0 for the render
(TinyRenderer skips zero-alpha shapes) and restored afterwards; a link whose visual shapes have different
colours cannot be restored exactly (pybullet applies one colour per link), so it stays visible and is
kept out of the image by the clip slab only.
"""
from __future__ import annotations

import numpy as np
import pybullet as p

# distance of the (orthographic) eye behind the gel's outer surface; any value > depth_window works
_EYE_BACK = 0.01
_FAR_EPS = 1e-5  # the pad's own outer face (z = 0) must fall outside the slab


def pose_matrix(pos, quat) -> np.ndarray:
    """4x4 homogeneous transform from a pybullet position and xyzw quaternion."""
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    T[:3, 3] = pos
    return T


def link_frame(client, body: int, link: int) -> np.ndarray:
    """World pose of a link's URDF frame (for the base: COM pose composed with the inverse inertial frame)."""
    if link >= 0:
        st = client.getLinkState(body, link, computeForwardKinematics=True)
        return pose_matrix(st[4], st[5])
    pos, quat = client.getBasePositionAndOrientation(body)
    dyn = client.getDynamicsInfo(body, -1)
    T_com = pose_matrix(pos, quat)
    T_inertial = pose_matrix(dyn[3], dyn[4])
    return T_com @ np.linalg.inv(T_inertial)


class DepthCamera:
    """Renders the partner surfaces inside the gel's slab as pad-frame z (NaN where nothing is)."""

    def __init__(self, hw, pad_size, depth_window: float):
        self.h, self.w = hw
        px = pad_size[0] / self.w
        half_w, half_h = pad_size[0] / 2, self.h * px / 2
        l, r = -half_w + px / 2, half_w + px / 2
        b, t = -half_h + px / 2, half_h + px / 2
        n, f = _EYE_BACK - depth_window, _EYE_BACK - _FAR_EPS
        self.near, self.far = n, f
        P = np.array([[2 / (r - l), 0, 0, -(r + l) / (r - l)],
                      [0, 2 / (t - b), 0, -(t + b) / (t - b)],
                      [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                      [0, 0, 0, 1.0]])
        self.projection = P.T.reshape(-1).tolist()  # pybullet wants column-major
        # eye axes in the pad frame: x_eye = x, y_eye = -y (row 0 at the top is -y), looking along +z
        T_pad_eye = np.eye(4)
        T_pad_eye[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T_pad_eye[2, 3] = -_EYE_BACK
        self._T_pad_eye = T_pad_eye

    def render(self, client, T_world_pad: np.ndarray, keep_links: set, pad_key=None):
        """Return (z, seg): pad-frame z of the nearest partner surface (float32, NaN = none) and the
        segmentation (body uid + ((link + 1) << 24), -1 = none). Only links in ``keep_links``
        ({(body, link)}) are drawn where they can be hidden; ``pad_key`` is never drawn."""
        hidden = _hide_others(client, keep_links)
        try:
            view = np.linalg.inv(T_world_pad @ self._T_pad_eye).T.reshape(-1).tolist()
            _, _, _, depth, seg = client.getCameraImage(
                self.w, self.h, viewMatrix=view, projectionMatrix=self.projection,
                renderer=p.ER_TINY_RENDERER, shadow=0,
                flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX)
        finally:
            for body, link, rgba in hidden:
                client.changeVisualShape(body, link, rgbaColor=rgba)
        depth = np.asarray(depth, dtype=np.float64).reshape(self.h, self.w)
        seg = np.asarray(seg, dtype=np.int64).reshape(self.h, self.w)
        n, f = self.near, self.far
        dist = f * n / (f - (f - n) * depth)
        z = (dist - _EYE_BACK).astype(np.float32)
        z[(depth >= 1.0) | (seg < 0)] = np.nan
        if pad_key is not None:
            z[seg == seg_code(*pad_key)] = np.nan
        return z, seg


def seg_code(body: int, link: int) -> int:
    return body + ((link + 1) << 24)


def _hide_others(client, keep_links: set):
    """Set alpha = 0 on every single-coloured visual link not in keep_links; return what to restore."""
    hidden = []
    for i in range(client.getNumBodies()):
        body = client.getBodyUniqueId(i)
        colours = {}
        for shape in client.getVisualShapeData(body):
            colours.setdefault(shape[1], set()).add(tuple(shape[7]))
        for link, cols in colours.items():
            if (body, link) in keep_links or len(cols) != 1:
                continue
            rgba = next(iter(cols))
            if rgba[3] == 0:
                continue
            client.changeVisualShape(body, link, rgbaColor=[rgba[0], rgba[1], rgba[2], 0.0])
            hidden.append((body, link, list(rgba)))
    return hidden
