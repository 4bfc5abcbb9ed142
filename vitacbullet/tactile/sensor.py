"""``GelSensor``: an optical tactile sensor inside a soft gel pad of a PyBullet body.

    s = GelSensor(kind="dense", hw=(120, 160), pad_size=(0.020, 0.015))
    s.attach(client, body_uid, link_index)   # sets the pad's contact stiffness/damping and friction
    s.reset(rng)                             # new episode: new marker pattern, background, noise
    ...each physics step: client.stepSimulation(); s.update()
    out = s.read()                           # once per control step

``update()`` (cheap: one contact query without contact) integrates the stick/slip memory at physics rate
and keeps the gel's total stiffness shape-independent (PyBullet's contact stiffness acts per contact
point, so the sensor divides it by the number of points). Without it, read() still works but
integrates slip at the frame rate and flat contacts sink up to 4x less.

Pad link frame: origin at the centre of the gel's outer surface, +z the outward normal; image columns
run along +x, rows along +y, pixel (r, c) <-> x = (c + 0.5 - w/2) px, y = (r + 0.5 - h/2) px.

``read()`` returns
  rgb           uint8 (h, w, 3)   shaded tactile image with markers and sensor noise
  indentation   float32 (h, w)    gel indentation (m, >= 0)
  marker_disp   float32 (h, w, 2) ground-truth gel displacement in pixels at rest positions, (dx, dy) =
                                  (column, row): the convention of an optical flow from the first frame
  markers       float32 (M, 2)    current marker centres (x = column, y = row), pixel-index coordinates
  markers_rest  float32 (M, 2)    their rest positions
  normal_force  float             N, sum of PyBullet's normal forces on the pad link
  shear_force   float32 (2,)      N, friction force the partners exert on the gel, pad frame (x, y)
  contact       bool              any contact point with positive normal force
  slipping      bool              a partner's shear is at its friction limit and it moved
  rendered      bool              False when the depth render was skipped (no contact)

Speed: without contact points on the pad link nothing is rendered: a pre-composed flat frame with fresh
noise comes back (~0.1 ms). With contact, only the contact partners are drawn by the depth camera (see
depth.py), at half resolution by default (``depth_downsample``).
"""
from __future__ import annotations

import time

import cv2
import numpy as np

from vitacbullet.errors import VitacError
from vitacbullet.tactile.config import SensorConfig
from vitacbullet.tactile.deform import DisplacementField, PartnerState
from vitacbullet.tactile.depth import DepthCamera, link_frame, seg_code
from vitacbullet.tactile.imprint import smooth_imprint
from vitacbullet.tactile.markers import MarkerPattern
from vitacbullet.tactile.optics import Optics


class GelSensor:
    def __init__(self, kind: str = "dense", hw=(120, 160), pad_size=(0.020, 0.015), **overrides):
        self.cfg = SensorConfig.make(kind, hw, pad_size, **overrides)
        self.h, self.w = self.cfg.hw
        self.px = self.cfg.px
        d = self.cfg.depth_downsample
        self.camera = DepthCamera((self.h // d, self.w // d), self.cfg.pad_size, self.cfg.depth_window)
        self.optics = Optics(self.cfg)
        self.markers = MarkerPattern(self.cfg)
        self.field = DisplacementField(self.cfg)
        self._sigmas_px = [s / self.px for s in self.cfg.blur_sigmas_m]
        self.client = None
        self.body = self.link = None
        self.timings = {}       # ms per stage of the last read(), for benchmarks
        self.reset(np.random.default_rng(0))

    # ------------------------------------------------------------------ lifecycle
    def attach(self, client, body_uid: int, link_index: int) -> "GelSensor":
        """Bind to the pad link and give it the sensor's soft contact and friction."""
        bodies = {client.getBodyUniqueId(i) for i in range(client.getNumBodies())}
        if body_uid not in bodies:
            raise VitacError(f"GelSensor.attach: body {body_uid} does not exist in this client "
                             f"(bodies: {sorted(bodies)}); pass the uid returned by loadURDF/createMultiBody")
        n_links = client.getNumJoints(body_uid)
        if not -1 <= link_index < n_links:
            raise VitacError(f"GelSensor.attach: link {link_index} out of range for body {body_uid} "
                             f"(it has links -1..{n_links - 1})")
        cfg = self.cfg
        client.changeDynamics(body_uid, link_index, contactStiffness=cfg.contact_stiffness,
                              contactDamping=cfg.contact_damping, lateralFriction=cfg.lateral_friction)
        self.client, self.body, self.link = client, body_uid, link_index
        self._n_points_set = 1
        self._partners.clear()
        return self

    def reset(self, rng: np.random.Generator) -> None:
        """New episode: new marker pattern, background and noise; clear the stick/slip memory."""
        if not isinstance(rng, np.random.Generator):
            raise VitacError("GelSensor.reset needs a numpy Generator, e.g. np.random.default_rng(seed)")
        self.markers.reset(rng)
        self.optics.reset(rng)
        self.optics.set_markers(self.markers.rest_mask)
        self.reference_rgb = self.optics.reference()
        self._partners = {}
        self._zero_disp = np.zeros((self.h, self.w, 2), np.float32)
        self._zero_ind = np.zeros((self.h, self.w), np.float32)

    # ------------------------------------------------------------------ physics-rate state
    def _contacts(self):
        """Per partner (body, link): normal force, friction force on the gel (pad frame), centroid; the
        pad's pose (None without contact points) and the number of contact points."""
        c = self.client
        pts = [pt for pt in c.getContactPoints(bodyA=self.body, linkIndexA=self.link)
               if pt[1] == self.body and pt[3] == self.link]
        if not pts:
            return {}, None, 0
        T_wp = link_frame(c, self.body, self.link)
        R_pw = T_wp[:3, :3].T
        out = {}
        for pt in pts:
            key = (pt[2], pt[4])
            fn = pt[9]
            # friction on body A: pybullet reports two directions with signed magnitudes
            ft_w = pt[10] * np.asarray(pt[11]) + pt[12] * np.asarray(pt[13])
            pos = R_pw @ (np.asarray(pt[5]) - T_wp[:3, 3])
            e = out.setdefault(key, [0.0, np.zeros(3), np.zeros(3), 0, np.zeros(3)])
            e[0] += fn
            e[1] += ft_w
            e[2] += fn * pos
            e[3] += 1
            e[4] += pos
        res = {}
        for key, (fn, ft_w, wpos, n, pos) in out.items():
            ft = R_pw @ ft_w
            centroid = wpos / fn if fn > 1e-9 else pos / n
            res[key] = (fn, ft[:2], centroid[:2])
        return res, T_wp, len(pts)

    def _set_point_stiffness(self, n_points: int) -> None:
        """PyBullet's contact stiffness acts per contact point: a box face (4 points) would sink 4x less
        than a sphere (1 point) under the same force. Dividing the stiffness by the number of points makes
        the gel's total stiffness, and so indentation ~ F/k, independent of the contact's shape. The new
        value takes effect on the next physics step."""
        n = max(n_points, 1)
        if n != self._n_points_set:
            cfg = self.cfg
            self.client.changeDynamics(self.body, self.link, contactStiffness=cfg.contact_stiffness / n,
                                       contactDamping=cfg.contact_damping / n)
            self._n_points_set = n

    def update(self):
        """Integrate the stick/slip memory and keep the gel's stiffness shape-independent. Call it after
        every physics step (the env does); read() calls it too. Cheap without contact (one pybullet
        query). Returns the per-partner contact summary {(body, link): (F_n, F_t pad xy, centroid xy)}."""
        if self.client is None:
            raise VitacError("GelSensor is not attached; call attach(client, body_uid, link_index) first")
        contacts, T_wp, n_points = self._contacts()
        if self.cfg.shape_independent_stiffness:
            self._set_point_stiffness(n_points)
        alive = {}
        if contacts:
            T_pw = np.linalg.inv(T_wp)
            for key, (fn, ft, centroid) in contacts.items():
                if fn <= 0:
                    continue
                T_po = T_pw @ link_frame(self.client, key[0], key[1])
                st = self._partners.get(key)
                if st is None:
                    mu = self.cfg.lateral_friction * self.client.getDynamicsInfo(key[0], key[1])[1]
                    st = PartnerState(T_prev=T_po, mu=mu, centroid=np.asarray(centroid, float), fn=fn)
                st.advance(T_po, centroid, fn, self.cfg)
                alive[key] = st
        self._partners = alive   # partners that left lose their memory: the gel springs back
        self._last_contacts = contacts
        self._T_wp = T_wp
        return contacts

    # ------------------------------------------------------------------ frame
    def read(self) -> dict:
        t0 = time.perf_counter()
        contacts = self.update()
        fn_total = float(sum(v[0] for v in contacts.values()))
        ft_total = np.zeros(2, np.float32)
        for v in contacts.values():
            ft_total += v[1].astype(np.float32)
        t1 = time.perf_counter()
        self.timings = {"contacts": (t1 - t0) * 1e3}
        if not contacts:
            return self._flat_frame(fn_total, ft_total)

        keep = set(contacts)
        z, seg = self.camera.render(self.client, self._T_wp, keep, pad_key=(self.body, self.link))
        t2 = time.perf_counter()
        raw = np.nan_to_num(-z, nan=0.0)
        np.clip(raw, 0.0, self.cfg.max_indent, out=raw)
        if self.cfg.depth_downsample > 1:
            raw = cv2.resize(raw, (self.w, self.h), interpolation=cv2.INTER_LINEAR)
            seg = cv2.resize(seg.astype(np.int32), (self.w, self.h), interpolation=cv2.INTER_NEAREST)
        indent = smooth_imprint(raw, self._sigmas_px, self.cfg.blur_final_m / self.px)
        t3 = time.perf_counter()
        img = self.optics.shade(indent, self.px)
        t4 = time.perf_counter()
        disp = self.field.dilation(indent)
        for key, st in self._partners.items():
            patch = (seg == seg_code(*key)) & (raw > 0)
            area = float(patch.sum()) * self.px ** 2
            if area == 0:
                continue
            st.radius = (2.0 / 3.0) * np.sqrt(area / np.pi)   # mean radius of a uniform disc
            wgt = self.field.patch_weight(patch)
            disp += self.field.shear_twist(wgt, st.delta, st.theta, st.centroid)
        t5 = time.perf_counter()
        mask = self.markers.warp(disp)
        rgb = self.optics.finish(img, mask)
        t6 = time.perf_counter()
        self.timings.update(depth_render=(t2 - t1) * 1e3, imprint=(t3 - t2) * 1e3, shading=(t4 - t3) * 1e3,
                            displacement=(t5 - t4) * 1e3, markers=(t6 - t5) * 1e3)
        return {
            "rgb": rgb, "indentation": indent, "marker_disp": disp,
            "markers": self.markers.positions(disp), "markers_rest": self.markers.rest.copy(),
            "normal_force": fn_total, "shear_force": ft_total, "contact": fn_total > 0,
            "slipping": any(st.slipping for st in self._partners.values()), "rendered": True,
        }

    def _flat_frame(self, fn_total, ft_total) -> dict:
        rgb = self.optics.flat_frame()
        return {
            "rgb": rgb, "indentation": self._zero_ind.copy(), "marker_disp": self._zero_disp.copy(),
            "markers": self.markers.rest.copy(), "markers_rest": self.markers.rest.copy(),
            "normal_force": fn_total, "shear_force": ft_total, "contact": False, "slipping": False,
            "rendered": False,
        }
