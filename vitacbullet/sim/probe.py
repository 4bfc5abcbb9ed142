"""``ProbeRig``: a single fixed gel pad and a rigid indenter driven through scripted motions.

The rig owns its own pybullet DIRECT client (gravity off): a fixed base (the "finger", visual only below
the gel) with a pad link following the sensor's frame convention, carrying a ``GelSensor``, and a
dynamic indenter held by a fixed constraint whose target the rig moves. The indenter's depth is
force-controlled (feed-forward F/k plus an integral correction on the measured normal force) and its
x, y, yaw are position-controlled. Everything is deterministic given the seed.

Shapes: ``sphere`` (R 6 mm), ``cylinder`` (an edge: R 3 mm lying along y), ``box`` (flat 8 x 6 mm),
``ring`` (outer 4 mm, inner 2.5 mm).

Segments of a script (durations in s, forces N, distances m, angles rad)::

    ("press", force, duration)        approach from the start gap and ramp the normal force up to ``force``
    ("hold", duration)                keep the pose and force
    ("slide", dx, dy, duration)       move along the pad at constant speed, force held
    ("twist", angle, duration)        rotate about the pad normal, force held
    ("release", duration)             ramp the force down and lift back to the start gap
    ("wait", duration)                stay where it is (no contact if released)

Each frame (at ``control_hz``) is the sensor's ``read()`` dict plus ``state`` — the privileged contact
label, one of ``CONTACT_STATES`` — ``segment`` (index), ``time``, ``target_force`` and ``indenter_pose``
(x, y, z of the tip, yaw in the pad frame). Example::

    from vitacbullet.sim.probe import ProbeRig
    rig = ProbeRig(kind="dense", shape="sphere", seed=0)
    frames = rig.run([("wait", 0.1), ("press", 5.0, 0.5), ("hold", 0.3),
                      ("slide", 0.003, 0.0, 0.6), ("release", 0.4)])
    print([f["state"] for f in frames])
    rig.close()
"""
from __future__ import annotations

import numpy as np
import pybullet as p

from vitacbullet.errors import VitacError, check_choice
from vitacbullet.sim.client import connect
from vitacbullet.tactile.sensor import GelSensor
from vitacbullet.tactile.shapes import box_ring_mesh, cylinder_mesh, sphere_mesh

CONTACT_STATES = ("no_contact", "making", "stable", "releasing", "sliding")
SHAPES = ("sphere", "cylinder", "box", "ring")
PAD_THICKNESS = 0.004
_START_GAP = 0.0008          # tip height above the gel at the start (m)
_INDENTER_MASS = 0.5
_SEGMENT_ARGS = {"press": 2, "hold": 1, "slide": 3, "twist": 2, "release": 1, "wait": 1}


class ProbeRig:
    def __init__(self, kind: str = "dense", shape: str = "sphere", seed: int = 0, hw=(120, 160),
                 pad_size=(0.020, 0.015), physics_hz: int = 240, control_hz: int = 20,
                 indenter_friction: float = 1.0, **sensor_overrides):
        check_choice("indenter shape", shape, SHAPES)
        if physics_hz % control_hz:
            raise VitacError(f"physics_hz={physics_hz} must be a multiple of control_hz={control_hz}")
        self.sensor = GelSensor(kind=kind, hw=hw, pad_size=pad_size, **sensor_overrides)
        self.shape = shape
        self.dt = 1.0 / physics_hz
        self.substeps = physics_hz // control_hz
        self.c = connect()
        self.c.setGravity(0, 0, 0)
        self.c.setTimeStep(self.dt)
        self.c.setPhysicsEngineParameter(numSolverIterations=50)
        self._build_pad(pad_size)
        self._build_indenter(shape, indenter_friction)
        self.sensor.attach(self.c, self.pad_body, self.pad_link)
        self.sensor.reset(np.random.default_rng(seed))
        self.time = 0.0

    # ------------------------------------------------------------------ scene
    def _build_pad(self, pad_size):
        c = self.c
        wx, hy = pad_size
        finger_vis = c.createVisualShape(p.GEOM_BOX, halfExtents=[wx / 2 + 0.002, hy / 2 + 0.002, 0.004],
                                         rgbaColor=[0.3, 0.3, 0.32, 1])
        pad_col = c.createCollisionShape(p.GEOM_BOX, halfExtents=[wx / 2, hy / 2, PAD_THICKNESS / 2],
                                         collisionFramePosition=[0, 0, -PAD_THICKNESS / 2])
        # base: the finger, its visual well below the gel (z < -0.004); link 0: the pad, frame at the
        # centre of the gel's outer surface, no visual shape
        self.pad_body = c.createMultiBody(
            baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=finger_vis,
            basePosition=[0, 0, -PAD_THICKNESS - 0.004],
            linkMasses=[0], linkCollisionShapeIndices=[pad_col], linkVisualShapeIndices=[-1],
            linkPositions=[[0, 0, PAD_THICKNESS + 0.004]], linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0], linkJointTypes=[p.JOINT_FIXED], linkJointAxis=[[0, 0, 1]])
        self.pad_link = 0

    def _build_indenter(self, shape, friction):
        c = self.c
        rgba = [0.75, 0.6, 0.3, 1]
        if shape == "sphere":
            r = 0.006
            col = c.createCollisionShape(p.GEOM_SPHERE, radius=r)
            vis = c.createVisualShape(p.GEOM_MESH, rgbaColor=rgba, **sphere_mesh(r, 40))
            self.tip_offset = r
        elif shape == "cylinder":
            r, length = 0.003, 0.03
            orn = p.getQuaternionFromEuler([np.pi / 2, 0, 0])  # axis along the pad's y
            col = c.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=length, collisionFrameOrientation=orn)
            vis = c.createVisualShape(p.GEOM_MESH, rgbaColor=rgba, visualFrameOrientation=orn,
                                      **cylinder_mesh(r, length, 64))
            self.tip_offset = r
        elif shape == "box":
            he = [0.004, 0.003, 0.004]
            col = c.createCollisionShape(p.GEOM_BOX, halfExtents=he)
            vis = c.createVisualShape(p.GEOM_BOX, halfExtents=he, rgbaColor=rgba)
            self.tip_offset = he[2]
        else:  # ring: collision as a compound of small boxes (a convex hull would fill the hole)
            ro, ri, hh = 0.004, 0.0025, 0.003
            n = 24
            ang = 2 * np.pi * np.arange(n) / n
            rm, seg_len = (ro + ri) / 2, 2 * np.pi * (ro + ri) / 2 / n * 1.05
            col = c.createCollisionShapeArray(
                [p.GEOM_BOX] * n, halfExtents=[[seg_len / 2, (ro - ri) / 2, hh]] * n,
                collisionFramePositions=[[rm * np.cos(a), rm * np.sin(a), 0] for a in ang],
                collisionFrameOrientations=[p.getQuaternionFromEuler([0, 0, a + np.pi / 2]) for a in ang])
            vis = c.createVisualShape(p.GEOM_MESH, rgbaColor=rgba, **box_ring_mesh(ro, ri, 2 * hh, 64))
            self.tip_offset = hh
        z0 = self.tip_offset + _START_GAP
        self.indenter = c.createMultiBody(baseMass=_INDENTER_MASS, baseCollisionShapeIndex=col,
                                          baseVisualShapeIndex=vis, basePosition=[0, 0, z0])
        # a huge rotational inertia: the indenter must not roll (a rolling sphere barely shears the gel)
        c.changeDynamics(self.indenter, -1, lateralFriction=friction, linearDamping=0, angularDamping=0,
                         localInertiaDiagonal=[10.0, 10.0, 10.0])
        self.cid = c.createConstraint(self.indenter, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, z0])
        self._max_force = 200.0
        self._target = np.array([0.0, 0.0, _START_GAP, 0.0])  # tip x, y, z, yaw (pad frame == world)
        self._force = 0.0        # normal force being held (N)
        self._force_corr = 0.0   # integral correction of the tip depth (m)

    # ------------------------------------------------------------------ control
    def _apply_target(self):
        x, y, z, yaw = self._target
        self.c.changeConstraint(self.cid, jointChildPivot=[x, y, z + self.tip_offset],
                                jointChildFrameOrientation=p.getQuaternionFromEuler([0, 0, yaw]),
                                maxForce=self._max_force, erp=0.9)

    def _normal_force(self) -> float:
        pts = self.c.getContactPoints(bodyA=self.pad_body, linkIndexA=self.pad_link)
        return float(sum(pt[9] for pt in pts))

    def _physics_step(self, force_target):
        """One physics step; with a force target the tip depth is F/k plus an integral correction."""
        if force_target is not None:
            k = self.sensor.cfg.contact_stiffness
            err = force_target - self._normal_force()
            self._force_corr = float(np.clip(self._force_corr + 10.0 * self.dt * err / k, -0.002, 0.002))
            self._target[2] = -(force_target / k) - self._force_corr
        self._apply_target()
        self.c.stepSimulation()
        self.sensor.update()
        self.time += self.dt

    def indenter_pose(self) -> np.ndarray:
        pos, quat = self.c.getBasePositionAndOrientation(self.indenter)
        yaw = p.getEulerFromQuaternion(quat)[2]
        return np.array([pos[0], pos[1], pos[2] - self.tip_offset, yaw], np.float32)

    def run(self, script) -> list:
        """Run a script (see the module docstring); returns one frame dict per control step. Successive
        calls continue from where the last one stopped."""
        segments = [_check_segment(seg) for seg in script]
        frames = []
        for i, (kind, args) in enumerate(segments):
            n = max(int(round(args[-1] / (self.dt * self.substeps))), 1)
            start, f0 = self._target.copy(), self._force
            for j in range(n):
                for s in range(self.substeps):
                    a = (j * self.substeps + s + 1) / (n * self.substeps)
                    self._physics_step(self._setpoint(kind, args, a, start, f0))
                out = self.sensor.read()
                label = "release" if kind == "press" and args[0] < f0 else kind   # pressing less = releasing
                out.update(state=_label(label, out["contact"]), segment=i, time=self.time,
                           target_force=self._force, indenter_pose=self.indenter_pose())
                frames.append(out)
        return frames

    def _setpoint(self, kind, args, a, start, f0):
        """Move the x/y/yaw target for progress ``a`` in (0, 1] of a segment; return the normal force to
        hold (None: the tip height is position-controlled)."""
        if kind == "press":
            approach = 0.3 if f0 == 0 else 0.0   # from no contact: reach the surface first
            if a < approach:
                self._target[2] = start[2] * (1 - a / approach)
                return None
            self._force = f0 + (args[0] - f0) * _smooth((a - approach) / (1 - approach))
        elif kind == "release":                  # ramp the force down, then lift back to the start gap
            if a < 0.6:
                self._force = f0 * (1 - _smooth(a / 0.6))
            else:
                self._force, self._force_corr = 0.0, 0.0
                self._target[2] = min(self._target[2] + (_START_GAP + 0.001) * self.dt * 60, _START_GAP)
        elif kind == "slide":
            self._target[0] = start[0] + args[0] * a
            self._target[1] = start[1] + args[1] * a
        elif kind == "twist":
            self._target[3] = start[3] + args[0] * a
        return self._force if self._force > 1e-3 else None

    def close(self):
        if self.c is not None:
            self.c.disconnect()
            self.c = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _check_segment(seg):
    kind = seg[0] if isinstance(seg, (tuple, list)) and seg else None
    check_choice("probe segment", kind, _SEGMENT_ARGS)
    if len(seg) != 1 + _SEGMENT_ARGS[kind]:
        raise VitacError(f"probe segment {tuple(seg)!r} needs {_SEGMENT_ARGS[kind]} numbers after {kind!r}")
    try:
        args = [float(v) for v in seg[1:]]
    except (TypeError, ValueError):
        raise VitacError(f"probe segment {tuple(seg)!r}: the values after {kind!r} must be numbers") from None
    if not args[-1] > 0:
        raise VitacError(f"probe segment {tuple(seg)!r}: the duration (last value) must be > 0 s")
    if kind == "press" and not 0 < args[0] <= 30:
        raise VitacError(f"probe segment {tuple(seg)!r}: the force must be in (0, 30] N")
    return kind, args


def _smooth(a: float) -> float:
    a = min(max(a, 0.0), 1.0)
    return a * a * (3 - 2 * a)


def _label(kind: str, contact: bool) -> str:
    if not contact:
        return "no_contact"
    return {"press": "making", "hold": "stable", "wait": "stable", "release": "releasing",
            "slide": "sliding", "twist": "sliding"}[kind]
