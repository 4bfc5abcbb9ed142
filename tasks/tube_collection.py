"""Tube collection (paper §4.1, dense sensor): take a thin, nearly transparent tube out of a bucket and
stand it in a rack through two aligned holes."""
from __future__ import annotations

import numpy as np

from vitacbullet.tasks.base import Task, register_task
from vitacbullet.tasks.expert_utils import TiltMover, quat_between, spiral_offsets, upright_offset, wrap_half_turn
from vitacbullet.tasks.scene_utils import (GraspHold, boxes_body, cup, cylinder_visual, env_contact_force, pad_contacts,
                                           plate_with_hole, segment_in_frame, set_third_view, yaw_quat)

F_BREAK = 6.0  # N, control-step mean contact force on the tube (pads excluded) that breaks it
F_SEARCH = 0.6  # N, the expert backs off and searches above this
TUBE = dict(radius=0.0065, length=0.12, mass=0.012, rgba=(0.80, 0.84, 0.86, 1.0))
CYLINDER = dict(radius=0.0085, length=0.12, mass=0.03, rgba=(0.85, 0.25, 0.15, 1.0))  # object variation
BUCKET_XY = (0.30, -0.17)
BUCKET_INNER = 0.011  # inner half width; the tube leans against its rim
BUCKET_H = 0.06
RACK_XY = (0.45, 0.0)
HOLE = 0.012  # hole half width (square): 5.5 mm clearance for the tube, 3.5 mm for the cylinder
PLATE_OUTER = 0.03
PLATE_T = 0.005
UPPER_Z, LOWER_Z = 0.075, 0.030  # plate mid-planes
RACK_RGBA = (0.78, 0.82, 0.85, 1.0)
BUCKET_RGBA = (0.55, 0.62, 0.70, 1.0)
# over-the-shoulder third view: the arm is between the camera and the rack during insertion
THIRD_VIEW = dict(eye=(-0.15, 0.0, 0.75), target=(0.40, -0.04, 0.03))


@register_task(env_id="vitacbullet/TubeCollection-v0", default_demos=35,
               stage_labels={"grasp_tube": "Grasp Tube", "insert_1st_hole": "Insert 1st Hole",
                             "insert_2nd_hole": "Insert 2nd Hole", "whole_task": "Whole Task"})
class TubeCollection(Task):
    """**Description**: take a thin, nearly transparent tube out of a bucket and push it down through the
    two aligned holes of a rack (upper plate, then lower plate), then let go so it stands in the rack.
    What vision lacks, and touch gives:

    - The tube is pale and thin ("transparent": TinyRenderer ignores alpha, so it is drawn in a colour
      close to the rack's and the bucket's). The gripper takes it at a random height, so the tube's pose
      in the hand (tilt about the closing axis, length below the fingers) changes every episode. The tilt
      is the angle of the line the tube presses into the gel; the expert reads it as privileged state and
      tilts the tool to hold the tube upright (scene_utils.GraspHold keeps the tube from swinging in the
      soft grasp).
    - The third-view camera looks over the robot's shoulder: while the gripper is above the rack the arm
      hides the rack's holes (measured with the segmentation mask), and the upper plate hides the lower
      hole.
    - A misaligned push onto a plate breaks the tube; the closed-loop expert backs off at a small force
      (F_SEARCH) and searches in a spiral.

    **Randomizations**:
    - the bucket's yaw (±45°), position (±10 mm) and floor height (4-16 mm: how deep the tube sits);
    - the tube's lean: 1-8 degrees towards a random bucket wall, its bottom at a random offset;
    - the rack's position (±15 mm) and yaw (±0.3 rad);
    - variation "object": an opaque red cylinder (CYLINDER) in place of the tube.

    **Success**: the tube through both holes, released and at rest, its bottom below the lower plate, with
    no failure ("whole_task"). Stages, in order: "grasp_tube" (both pads on it, lifted 3 cm),
    "insert_1st_hole", "insert_2nd_hole". Failures: "tube broken" (a control step's mean contact force
    on the tube from anything but the pads above F_BREAK), "dropped tube" (after the grasp, let go lying
    down or on the table outside the rack).
    """

    name = "tube_collection"
    sensor = "dense"
    stages = ("grasp_tube", "insert_1st_hole", "insert_2nd_hole", "whole_task")
    failures = ("tube broken", "dropped tube")
    max_steps = 400
    demo_action_noise = 0.004  # the expert's 17 / 20 at 0, 18 / 20 at 2 and 17 / 20 at 4 mrad (docs/tasks.md)

    recovery_kind = "met the rack off the hole (above F_SEARCH after the grasp): backed off and searched"

    @classmethod
    def recovery_frames(cls, privileged: dict, stages: dict):
        return (privileged["tube_force"] > F_SEARCH) & stages["grasp_tube"]

    def load(self, rig) -> None:
        self.rig, c = rig, rig.c
        self.arm = rig.arms[0]
        set_third_view(rig, **THIRD_VIEW)
        self.bucket = -1
        self.rack = -1
        self.tube = -1
        rig.physics_hooks.append(self.after_physics_step)

    # ---- episode ---------------------------------------------------------------------------
    def initialize_episode(self, rng, variation: str) -> None:
        c = self.rig.c
        # the object depends on the variation, so it is made here (the world is rebuilt every reset)
        self.obj = dict(CYLINDER if variation == "object" else TUBE)
        r, L = self.obj["radius"], self.obj["length"]
        # bucket: random yaw, random floor height (how deep the tube sits: the grasp height varies)
        self.bucket_yaw = float(rng.uniform(-np.pi / 4, np.pi / 4))
        self.floor_z = float(rng.uniform(0.004, 0.016))
        bq = yaw_quat(c, self.bucket_yaw)
        self.bucket_xy = np.array(BUCKET_XY) + rng.uniform(-0.01, 0.01, 2)
        inner = BUCKET_INNER + r - TUBE["radius"]  # the same gap, so the same range of lean angles
        self.bucket = boxes_body(c, cup((inner, inner), BUCKET_H, floor=self.floor_z), BUCKET_RGBA,
                                 (*self.bucket_xy, 0.0), bq)
        # rack: random position (a few cm) and yaw
        self.rack_xy = np.array(RACK_XY) + rng.uniform(-0.015, 0.015, 2)
        self.rack_yaw = float(rng.uniform(-0.3, 0.3))
        self.rack_quat = np.array(yaw_quat(c, self.rack_yaw))
        boxes = [((PLATE_OUTER, PLATE_OUTER, 0.002), (0.0, 0.0, 0.002))]  # base
        boxes += plate_with_hole((PLATE_OUTER, PLATE_OUTER), (HOLE, HOLE), PLATE_T, UPPER_Z)
        boxes += plate_with_hole((PLATE_OUTER, PLATE_OUTER), (HOLE, HOLE), PLATE_T, LOWER_Z)
        post_h = UPPER_Z / 2
        for sx in (-1, 1):  # two back posts (far side from the robot) hold the plates
            boxes.append(((0.003, 0.003, post_h), (sx * (PLATE_OUTER - 0.003), PLATE_OUTER - 0.003, post_h)))
            boxes.append(((0.003, 0.003, post_h), (sx * (PLATE_OUTER - 0.003), -PLATE_OUTER + 0.003, post_h)))
        self.rack = boxes_body(c, boxes, RACK_RGBA, (*self.rack_xy, 0.0), self.rack_quat)
        # the tube leans towards one bucket wall; where its bottom sits sets the lean angle
        side = int(rng.integers(4))
        self.lean_dir = self.bucket_yaw + side * np.pi / 2
        u = np.array([np.cos(self.lean_dir), np.sin(self.lean_dir), 0.0])
        s = float(rng.uniform(-(inner - r) + 0.0005, (inner - r) - 0.001))  # bottom offset along u
        h_rim = BUCKET_H - self.floor_z
        lean = float(np.arctan2(inner - r - s, h_rim))
        axis = np.array([np.sin(lean) * u[0], np.sin(lean) * u[1], np.cos(lean)])
        bottom = np.array([*self.bucket_xy, self.floor_z]) + s * u
        # the cylinder's lowest rim must not cut the floor: lift the bottom by r·sin(lean)
        centre = bottom + axis * L / 2 + np.array([0, 0, r * np.sin(lean) + 0.0005])
        q = quat_between([0, 0, 1], axis)
        col = c.createCollisionShape(c.GEOM_CYLINDER, radius=r, height=L)
        vis = cylinder_visual(c, r, L, self.obj["rgba"])
        self.tube = c.createMultiBody(self.obj["mass"], col, vis, basePosition=centre.tolist(), baseOrientation=q.tolist())
        c.changeDynamics(self.tube, -1, lateralFriction=0.8, spinningFriction=0.05, rollingFriction=0.0)
        # settle against the rim before the first frame (the env settles again; harmless)
        for _ in range(60):
            c.stepSimulation()
        self.start_bottom_z = float(self.tube_ends()[0][2])
        self.hold = GraspHold(c, self.arm, self.tube)
        self.force_sum, self.force_n, self.force, self.max_force = 0.0, 0, 0.0, 0.0
        self.force_vec_sum, self.force_vec = np.zeros(3), np.zeros(3)
        self.failure = None
        self._stage_state = {}

    # ---- geometry ----------------------------------------------------------------------------
    def tube_ends(self):
        """World positions of the tube's bottom and top centres."""
        c = self.rig.c
        pos, quat = c.getBasePositionAndOrientation(self.tube)
        rot = np.array(c.getMatrixFromQuaternion(quat)).reshape(3, 3)
        half = rot[:, 2] * self.obj["length"] / 2
        if half[2] < 0:  # the cylinder is symmetric: call the lower end the bottom
            half = -half
        return np.array(pos) - half, np.array(pos) + half

    def in_rack(self, p) -> np.ndarray:
        """A world point in the rack frame."""
        d = np.asarray(p, float) - np.array([*self.rack_xy, 0.0])
        cs, sn = np.cos(-self.rack_yaw), np.sin(-self.rack_yaw)
        return np.array([cs * d[0] - sn * d[1], sn * d[0] + cs * d[1], d[2]])

    def _through(self, plate_z: float) -> bool:
        """The tube passes through the hole of the plate at mid-height plate_z (axis inside the hole
        at the plate, bottom below the plate)."""
        bottom, top = self.tube_ends()
        if bottom[2] > plate_z - PLATE_T / 2 or top[2] < plate_z:
            return False
        t = (plate_z - bottom[2]) / max(top[2] - bottom[2], 1e-9)
        p = self.in_rack(bottom + t * (top - bottom))
        return bool(abs(p[0]) < HOLE and abs(p[1]) < HOLE)

    # ---- physics bookkeeping ----------------------------------------------------------------
    def after_physics_step(self) -> None:
        f, vec = env_contact_force(self.rig.c, self.tube, exclude=self.arm.uid)
        self.force_sum += f
        self.force_vec_sum += vec
        self.force_n += 1

    def after_control_step(self) -> None:
        self.hold.update()
        self.force = self.force_sum / max(self.force_n, 1)
        self.force_vec = self.force_vec_sum / max(self.force_n, 1)
        self.force_sum, self.force_vec_sum, self.force_n = 0.0, np.zeros(3), 0
        self.max_force = max(self.max_force, self.force)
        if self.failure is None and self.force > F_BREAK:
            self.failure = "tube broken"
        if self.failure is None and self._stage_state.get("grasp_tube") and self._dropped():
            self.failure = "dropped tube"

    def _dropped(self) -> bool:
        bottom, top = self.tube_ends()
        held = any(pad_contacts(self.rig.c, self.arm, self.tube).values())
        lying = top[2] - bottom[2] < 0.7 * self.obj["length"]  # tilted by more than ~45 degrees
        return not held and (lying or bottom[2] < 0.02 and not self._through(LOWER_Z))

    # ---- evaluation ------------------------------------------------------------------------
    def evaluate(self) -> dict:
        c = self.rig.c
        pads = pad_contacts(c, self.arm, self.tube)
        bottom, top = self.tube_ends()
        flags = {
            "grasp_tube": all(pads.values()) and bottom[2] > self.start_bottom_z + 0.03,
            "insert_1st_hole": self._through(UPPER_Z),
            "insert_2nd_hole": self._through(LOWER_Z) and self._through(UPPER_Z),
        }
        stages = self._latch(flags)
        vel = np.linalg.norm(c.getBaseVelocity(self.tube)[0])
        standing = (flags["insert_2nd_hole"] and not any(pads.values()) and vel < 0.05
                    and bottom[2] < LOWER_Z - PLATE_T / 2)
        stages["whole_task"] = bool(stages["insert_2nd_hole"] and standing and self.failure is None)
        return {"stages": stages, "success": stages["whole_task"], "failure": self.failure}

    def in_hand_pose(self):
        """The tube's pose in the TCP frame: (position of its bottom, direction bottom->top)."""
        return segment_in_frame(self.rig.c, *self.arm.tcp_pose(), *self.tube_ends())

    def privileged(self) -> dict:
        c = self.rig.c
        pos, quat = c.getBasePositionAndOrientation(self.tube)
        b, a = self.in_hand_pose()
        return {"tube_force": np.float32(self.force), "tube_pose": np.array([*pos, *quat], np.float32),
                "tube_in_hand": np.concatenate([b, a]).astype(np.float32),
                "rack_pose": np.array([*self.rack_xy, 0.0, *self.rack_quat], np.float32)}

    # ---- scripted expert ---------------------------------------------------------------------
    def expert(self, rng, blind: bool = False):
        """The demonstrator; ``blind=True`` is the touch-blind probe (``expert_tolerance --blind``)."""
        return _TubeExpert(self, rng, blind)


class _TubeExpert:
    """Grasp the leaning tube, lift, tilt the tool so the tube is upright, then lower it through both holes
    with force feedback (back off and spiral on contact), and let go above the rack's base.

    ``blind``: the same plan without force feedback: it never feels a wall (no yielding, no search on
    the plate). It keeps the in-hand pose estimate, which a real robot reads partly from touch, so it
    is a generous touch-blind baseline.
    """

    def __init__(self, task: TubeCollection, rng, blind: bool = False):
        self.t, self.rng, self.blind = task, rng, blind
        self.speed = float(rng.uniform(0.8, 1.2))
        self.mover = TiltMover(task.arm, rng, speed=0.22 * self.speed)
        self.est_noise = rng.normal(0, 0.0008, 3)  # error of the in-hand pose estimate (m)
        self.tilt_noise = rng.normal(0, np.radians(0.8), 2)
        self.plan = self._plan()

    def _plan(self):
        t, m, rng = self.t, self.mover, self.rng
        # fingers close across the lean, so the tilt stays in the hand's x-z plane
        yaw = wrap_half_turn(t.lean_dir) + rng.normal(0, 0.03)
        bottom, top = t.tube_ends()
        # hold the tube 15-24 mm below its top: more above the pads lets it rock in the soft gel until
        # it touches a finger and is levered out (the palm sits 45 mm above the pad centres)
        grasp_z = top[2] - rng.uniform(0.015, 0.024)
        k = (grasp_z - bottom[2]) / (top[2] - bottom[2])
        grasp = bottom + k * (top - bottom)
        yield from m.go(np.array([grasp[0], grasp[1], top[2] + 0.04]), yaw, 0.07)
        yield from m.go(grasp, yaw, 0.07, speed=0.12 * self.speed)
        yield from m.hold(grasp, yaw, 0.0, steps=10)
        yield from m.glide(grasp + np.array([0, 0, 0.16]), yaw, 0.0, speed=0.15 * self.speed)
        self.yaw = wrap_half_turn(t.rack_yaw + rng.normal(0, 0.05))
        self.hole = np.array([*t.rack_xy, 0.0])
        hover = self.hole + np.array([0, 0, UPPER_Z + 0.035])
        yield from m.glide(self._tcp_for_bottom(hover) + np.array([0, 0, 0.02]), self.yaw, 0.0)
        yield from m.glide(self._tcp_for_bottom(hover), self.yaw, 0.0, speed=0.08 * self.speed)
        # read the tube's pose in the hand just before inserting (it may have moved on the way) and
        # tilt the tool over 16 steps so that the tube is upright
        yield from m.hold(m.target, self.yaw, 0.0, steps=4)
        for _ in range(16):
            self._upright(0.25)
            m.target = self._tcp_for_bottom(hover)
            yield m._action(self.yaw, 0.0)
        yield from self._insert(hover)
        yield from m.hold(m.target, self.yaw, 0.0, steps=3)
        yield from m.hold(m.target, self.yaw, 0.07, steps=10)
        yield from m.go(m.target + np.array([0, 0, 0.08]), self.yaw, 0.07)
        while True:
            yield from m.hold(m.target, self.yaw, 0.07, steps=1)

    def _in_hand(self):
        b, a = self.t.in_hand_pose()
        a = a + np.array([*self.tilt_noise, 0.0])
        return b + self.est_noise, a / np.linalg.norm(a)

    def _upright(self, gain: float) -> None:
        """Turn the tool part of the way towards holding the tube vertical (the tube creeps and snaps
        in the soft grasp, so this runs every step)."""
        m = self.mover
        m.offset = upright_offset(self.t.arm.tcp_pose()[1], self._in_hand()[1], self.yaw, m.offset, gain)

    def _tcp_for_bottom(self, p):
        rot = np.array(self.t.rig.c.getMatrixFromQuaternion(self.mover.tool_quat(self.yaw).tolist())).reshape(3, 3)
        return np.asarray(p, float) - rot @ self._in_hand()[0]

    def _insert(self, hover):
        """Lower the tube's bottom through both holes, servoing on its in-hand position. A light wall
        contact pushes the tube sideways: yield to it (admittance). A firm contact on the upper plate
        (the hole missed): back off and try the next point of a spiral; inside the first hole: back off
        a little and keep yielding. Let go with the bottom 8 mm above the rack's base."""
        t, m = self.t, self.mover
        spiral = iter(spiral_offsets(0.0015, turns=6))
        search, comply = np.zeros(2), np.zeros(2)
        z = hover[2]
        while z > 0.012:
            near_plate = min(abs(z - UPPER_Z - PLATE_T / 2), abs(z - LOWER_Z - PLATE_T / 2)) < 0.008
            force, lateral = (0.0, np.zeros(2)) if self.blind else (t.force, t.force_vec[:2])
            comply += np.clip(0.001 * lateral, -0.0004, 0.0004)
            if force > F_SEARCH:
                if t.tube_ends()[0][2] > UPPER_Z - PLATE_T / 2:  # still above the first hole
                    z += 0.004
                    search = next(spiral, np.zeros(2))
                else:
                    z += 0.002
                for _ in range(3):
                    m.target = self._tcp_for_bottom(self.hole + np.array([*(search + comply), z]))
                    yield m._action(self.yaw, 0.0)
                continue
            z -= (0.008 if near_plate else 0.03) * self.speed * 0.05
            if force < 0.3:  # no wall contact: keep the tube upright
                self._upright(0.2)
            m.target = self._tcp_for_bottom(self.hole + np.array([*(search + comply), z]))
            yield m._action(self.yaw, 0.0)

    def __call__(self) -> np.ndarray:
        return next(self.plan)
