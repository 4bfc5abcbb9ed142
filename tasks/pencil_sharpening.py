"""Pencil sharpening (paper §4.1, sparse sensor): take a pencil out of its cup, push it into a sharpener
and hold it there until it is sharpened, then put it into a pencil holder.

The sharpener's hole sits a few millimetres off the block's centre (a random offset per episode, below
what the 128x128 cameras resolve once the pencil hides the hole) and is 1.2 mm wider than the pencil on
each side. The blade at the hole's bottom is a compliant contact. Sharpening progresses only while the
pencil presses the blade with at least F_SHARP and rubs the hole's walls with less than F_WALL: then it
advances by 1/SHARP_STEPS per control step, and the tip darkens from wood to graphite. Pushing far too
hard (blade above F_BREAK, or the walls above F_WALL_BREAK) breaks the lead: failure "pencil broken".

What vision lacks, and touch gives: once the tip is in the hole, whether the pencil is pushed hard
enough and whether it is pressed against a wall (the shear the pads feel) is invisible. The expert finds
the hole with a spiral search when the tip lands on the block's top (force without progress), regulates
the blade force, and moves sideways along the walls' reaction force until the shear vanishes.
"""
from __future__ import annotations

import numpy as np

from vitacbullet.tasks.base import Task
from vitacbullet.tasks.expert_utils import TiltMover, spiral_offsets, upright_offset
from vitacbullet.tasks.scene_utils import (GraspHold, boxes_body, cup, cylinder_visual, pad_contacts, plate_with_hole,
                                           segment_in_frame, yaw_quat)

PENCIL = dict(half=0.0035, length=0.15, mass=0.008, rgba=(0.95, 0.78, 0.15, 1.0))  # half = radius
TIP = (PENCIL["half"], 0.006)  # the end that gets sharpened: radius, half length
WOOD, GRAPHITE = np.array([0.86, 0.70, 0.50, 1.0]), np.array([0.12, 0.12, 0.14, 1.0])
START_XY = (0.30, -0.18)
START_INNER, START_H = 0.0055, 0.05
SHARPENER_XY = (0.45, 0.0)
SHARP_OUTER, SHARP_H, HOLE_DEPTH = 0.025, 0.045, 0.022
HOLE = PENCIL["half"] + 0.0012  # hole half width
BLADE_K, BLADE_DAMP = 3000.0, 60.0
HOLDER_XY = (0.34, 0.17)
HOLDER_INNER, HOLDER_H = 0.016, 0.06
F_SHARP = 2.0  # N on the blade, at least
F_WALL = 0.6  # N on the walls, at most
SHARP_STEPS = 30  # qualifying control steps to sharpen (1.5 s at 20 Hz)
F_BREAK, F_WALL_BREAK = 12.0, 6.0
SHARPENER_RGBA = (0.72, 0.18, 0.2, 1.0)
BLADE_RGBA = (0.6, 0.62, 0.66, 1.0)
CUP_RGBA = (0.3, 0.5, 0.35, 1.0)
HOLDER_RGBA = (0.25, 0.35, 0.6, 1.0)


class PencilSharpening(Task):
    name = "pencil_sharpening"
    sensor = "sparse"
    stages = ("insert_sharpening", "put_into_holder", "whole_task")
    failures = ("pencil broken", "dropped pencil")
    max_steps = 450

    def load(self, rig) -> None:
        self.rig = rig
        self.arm = rig.arms[0]
        self.pencil = self.sharpener = self.blade = self.holder = self.start_cup = -1
        rig.physics_hooks.append(self.after_physics_step)

    # ---- episode ---------------------------------------------------------------------------
    def initialize_episode(self, rng, variation: str) -> None:
        c = self.rig.c
        self.obj = dict(PENCIL)
        if variation == "object":  # the paper's: pencil colour and length change
            self.obj.update(length=float(rng.uniform(0.12, 0.17)), rgba=(*rng.uniform(0.1, 0.95, 3), 1.0))
        # sharpener: a block with a square hole off its centre, a compliant blade at the hole's bottom
        self.sharp_xy = np.array(SHARPENER_XY) + rng.uniform(-0.015, 0.015, 2)
        self.sharp_yaw = float(rng.uniform(-np.pi / 4, np.pi / 4))
        self.hole_offset = rng.uniform(-0.0035, 0.0035, 2)
        q = yaw_quat(c, self.sharp_yaw)
        floor_top = SHARP_H - HOLE_DEPTH
        boxes = [((SHARP_OUTER, SHARP_OUTER, floor_top / 2), (0.0, 0.0, floor_top / 2))]
        boxes += plate_with_hole((SHARP_OUTER, SHARP_OUTER), (HOLE, HOLE), HOLE_DEPTH, SHARP_H - HOLE_DEPTH / 2,
                                 gap_offset=tuple(self.hole_offset))
        self.sharpener = boxes_body(c, boxes, SHARPENER_RGBA, (*self.sharp_xy, 0.0), q)
        blade = [((HOLE, HOLE, 0.001), (*self.hole_offset, floor_top + 0.001))]
        self.blade = boxes_body(c, blade, BLADE_RGBA, (*self.sharp_xy, 0.0), q)
        c.changeDynamics(self.blade, -1, contactStiffness=BLADE_K, contactDamping=BLADE_DAMP, lateralFriction=0.2)
        c.changeDynamics(self.sharpener, -1, lateralFriction=0.3)
        self.blade_top = floor_top + 0.002
        # the start cup and the pencil holder
        self.start_xy = np.array(START_XY) + rng.uniform(-0.01, 0.01, 2)
        self.start_cup = boxes_body(c, cup((START_INNER, START_INNER), START_H), CUP_RGBA, (*self.start_xy, 0.0))
        self.holder_xy = np.array(HOLDER_XY) + rng.uniform(-0.015, 0.015, 2)
        self.holder = boxes_body(c, cup((HOLDER_INNER, HOLDER_INNER), HOLDER_H), HOLDER_RGBA, (*self.holder_xy, 0.0))
        self.pencil = self._make_pencil(c)
        for _ in range(40):
            c.stepSimulation()
        self.hold = GraspHold(c, self.arm, self.pencil, settle_steps=6, follow=True)
        self.blade_sum, self.wall_sum, self.wall_vec_sum, self.n = 0.0, 0.0, np.zeros(3), 0
        self.blade_force, self.wall_force, self.wall_vec = 0.0, 0.0, np.zeros(3)
        self.progress = 0.0
        self.failure = None
        self._stage_state = {}

    def _make_pencil(self, c) -> int:
        h, L = self.obj["half"], self.obj["length"]
        body_len = L - 2 * TIP[1]
        # round in collision (its spin in the grasp does not matter), 12-sided to the cameras and the gel
        col = c.createCollisionShape(c.GEOM_CYLINDER, radius=h, height=body_len)
        vis = cylinder_visual(c, h, body_len, self.obj["rgba"], segments=12)
        tip_col = c.createCollisionShape(c.GEOM_CYLINDER, radius=TIP[0], height=2 * TIP[1])
        tip_vis = cylinder_visual(c, TIP[0], 2 * TIP[1], WOOD, segments=12)
        z = 0.004 + L / 2 + 0.001 + TIP[1]  # start cup floor + half length (body centre sits above the tip)
        pos = [*self.start_xy, z]
        return c.createMultiBody(self.obj["mass"], col, vis, basePosition=pos, baseOrientation=[0, 0, 0, 1],
                                 linkMasses=[0.001], linkCollisionShapeIndices=[tip_col], linkVisualShapeIndices=[tip_vis],
                                 linkPositions=[[0, 0, -(body_len / 2 + TIP[1])]], linkOrientations=[[0, 0, 0, 1]],
                                 linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
                                 linkParentIndices=[0], linkJointTypes=[c.JOINT_FIXED], linkJointAxis=[[0, 0, 1]])

    # ---- geometry ----------------------------------------------------------------------------
    def ends(self):
        """World positions of the pencil's tip end and its top end, and its yaw."""
        c = self.rig.c
        pos, quat = c.getBasePositionAndOrientation(self.pencil)
        rot = np.array(c.getMatrixFromQuaternion(quat)).reshape(3, 3)
        body_len = self.obj["length"] - 2 * TIP[1]
        top = np.array(pos) + rot[:, 2] * body_len / 2
        tip = np.array(pos) - rot[:, 2] * (body_len / 2 + 2 * TIP[1])
        return tip, top, float(np.arctan2(rot[1, 0], rot[0, 0]))

    def hole_xy(self) -> np.ndarray:
        cs, sn = np.cos(self.sharp_yaw), np.sin(self.sharp_yaw)
        o = self.hole_offset
        return self.sharp_xy + np.array([cs * o[0] - sn * o[1], sn * o[0] + cs * o[1]])

    def depth(self) -> float:
        """How far the tip is below the sharpener's top (m)."""
        return float(SHARP_H - self.ends()[0][2])

    def in_holder(self) -> bool:
        tip, top, _ = self.ends()
        d = tip[:2] - self.holder_xy
        return bool(np.all(np.abs(d) < HOLDER_INNER) and tip[2] < HOLDER_H)

    # ---- physics bookkeeping ----------------------------------------------------------------
    def after_physics_step(self) -> None:
        c = self.rig.c
        self.blade_sum += sum(cp[9] for cp in c.getContactPoints(self.pencil, self.blade))
        wall, vec = 0.0, np.zeros(3)
        for cp in c.getContactPoints(self.pencil, self.sharpener):
            wall += cp[9]
            vec += np.asarray(cp[7]) * cp[9]  # on the pencil, pointing away from the wall
        self.wall_sum += wall
        self.wall_vec_sum += vec
        self.n += 1

    def after_control_step(self) -> None:
        self.hold.update()
        n = max(self.n, 1)
        self.blade_force, self.wall_force = self.blade_sum / n, self.wall_sum / n
        self.wall_vec = self.wall_vec_sum / n
        self.blade_sum, self.wall_sum, self.wall_vec_sum, self.n = 0.0, 0.0, np.zeros(3), 0
        lateral = float(np.linalg.norm(self.wall_vec[:2]))
        if self.progress < 1.0 and self.blade_force >= F_SHARP and lateral < F_WALL:
            self.progress = min(1.0, self.progress + 1.0 / SHARP_STEPS)
            colour = WOOD + (GRAPHITE - WOOD) * self.progress
            self.rig.c.changeVisualShape(self.pencil, 0, rgbaColor=colour.tolist())
        if self.failure is None and (self.blade_force > F_BREAK or lateral > F_WALL_BREAK):
            self.failure = "pencil broken"
        if self.failure is None and self._stage_state.get("grasped") and self._dropped():
            self.failure = "dropped pencil"

    def _dropped(self) -> bool:
        """Let go outside the holder: on the table, or fallen over."""
        c = self.rig.c
        if any(pad_contacts(c, self.arm, self.pencil).values()) or self.in_holder():
            return False
        tip, top, _ = self.ends()
        on_table = len(c.getContactPoints(self.pencil, self.rig.table)) > 0
        return on_table or top[2] - tip[2] < 0.5 * self.obj["length"]

    # ---- evaluation ------------------------------------------------------------------------
    def evaluate(self) -> dict:
        c = self.rig.c
        pads = pad_contacts(c, self.arm, self.pencil)
        tip, top, _ = self.ends()
        released = not any(pads.values())
        settled = np.linalg.norm(c.getBaseVelocity(self.pencil)[0]) < 0.05
        flags = {
            "grasped": all(pads.values()) and tip[2] > 0.02,
            "insert_sharpening": self.progress >= 1.0,
            "put_into_holder": self.progress >= 1.0 and self.in_holder() and released and settled,
        }
        stages = self._latch(flags)
        stages = {k: stages[k] for k in ("insert_sharpening", "put_into_holder")}
        stages["whole_task"] = bool(stages["put_into_holder"] and self.failure is None)
        return {"stages": stages, "success": stages["whole_task"], "failure": self.failure}

    def in_hand(self):
        """The tip in the TCP frame and the pencil's axis (tip -> top) in the TCP frame."""
        tip, top, _ = self.ends()
        return segment_in_frame(self.rig.c, *self.arm.tcp_pose(), tip, top)

    def privileged(self) -> dict:
        c = self.rig.c
        pos, quat = c.getBasePositionAndOrientation(self.pencil)
        tip, _, _ = self.ends()
        return {"blade_force": np.float32(self.blade_force), "wall_force": self.wall_vec[:2].astype(np.float32),
                "sharpen_progress": np.float32(self.progress), "pencil_pose": np.array([*pos, *quat], np.float32),
                "pencil_tip": tip.astype(np.float32),
                "hole_pose": np.array([*self.hole_xy(), SHARP_H, self.sharp_yaw], np.float32),
                "holder_xy": self.holder_xy.astype(np.float32)}

    # ---- scripted expert ---------------------------------------------------------------------
    def expert(self, rng):
        return _PencilExpert(self, rng)


class _PencilExpert:
    """Grasp near the top, carry the pencil upright over the (estimated) hole, find the hole by a spiral
    when the tip lands on the block, press the blade with a target force while yielding to the walls'
    push, then lift it out and drop it into the holder."""

    def __init__(self, task: PencilSharpening, rng):
        self.t, self.rng = task, rng
        self.speed = float(rng.uniform(0.8, 1.2))
        self.mover = TiltMover(task.arm, rng, speed=0.22 * self.speed)
        self.hole_noise = rng.normal(0, 0.001, 2)  # a visual estimate of where the hole is
        self.f_target = float(rng.uniform(2.6, 3.6))
        self.tip_local = None
        self.plan = self._plan()

    def _plan(self):
        t, m, rng = self.t, self.mover, self.rng
        tip, top, _ = t.ends()
        yaw = float(rng.uniform(-0.4, 0.4))
        grasp = top - np.array([0, 0, rng.uniform(0.015, 0.028)])
        yield from m.go(top + np.array([0, 0, 0.04]), yaw, 0.05)
        yield from m.go(grasp, yaw, 0.05, speed=0.12 * self.speed)
        yield from m.hold(grasp, yaw, 0.0, steps=10)
        yield from m.glide(grasp + np.array([0, 0, 0.09]), yaw, 0.0, speed=0.15 * self.speed)
        self.yaw = yaw
        self.hole = np.array([*(t.hole_xy() + self.hole_noise), SHARP_H])
        hover = self.hole + np.array([0, 0, 0.01])
        yield from m.glide(self._tcp_for_tip(hover) + np.array([0, 0, 0.02]), self.yaw, 0.0)
        yield from m.glide(self._tcp_for_tip(hover), self.yaw, 0.0, speed=0.06 * self.speed)
        for _ in range(10):
            self._upright(0.3)
            m.target = self._tcp_for_tip(hover)
            yield m._action(self.yaw, 0.0)
        yield from self._insert_and_sharpen(hover)
        # out of the sharpener, over the holder, let go with the tip 15 mm above its floor
        m.pressing = False
        out = np.array([*self.hole[:2], SHARP_H + 0.02])
        yield from m.glide(self._tcp_for_tip(out), self.yaw, 0.0, speed=0.08 * self.speed)
        drop = np.array([*t.holder_xy, 0.004 + 0.015])
        yield from m.glide(self._tcp_for_tip(drop + np.array([0, 0, HOLDER_H + 0.01])), self.yaw, 0.0)
        yield from m.glide(self._tcp_for_tip(drop), self.yaw, 0.0, speed=0.08 * self.speed)
        yield from m.hold(m.target, self.yaw, 0.05, steps=8)
        yield from m.go(m.target + np.array([0, 0, 0.08]), self.yaw, 0.05)
        while True:
            yield from m.hold(m.target, self.yaw, 0.05, steps=1)

    def _upright(self, gain: float) -> None:
        m = self.mover
        m.offset = upright_offset(self.t.arm.tcp_pose()[1], self.t.in_hand()[1], self.yaw, m.offset, gain)

    def _tcp_for_tip(self, p, remeasure: bool = True):
        """The TCP position that puts the tip at p. While pressing (``remeasure=False``) the pencil slides
        up in the grasp: keep the last measured length below the fingers, or the push is cancelled out."""
        rot = np.array(self.t.rig.c.getMatrixFromQuaternion(self.mover.tool_quat(self.yaw).tolist())).reshape(3, 3)
        local = self.t.in_hand()[0]
        if not remeasure and self.tip_local is not None:
            local[2] = self.tip_local[2]
        self.tip_local = local
        return np.asarray(p, float) - rot @ self.tip_local

    def _insert_and_sharpen(self, hover):
        """Lower the tip into the hole (spiral search while it lands on the block's top), then press the
        blade with the target force. Once on the blade, the tip is held by the blade and the walls: the
        hand aims at where the tip is (it never drags the tip sideways through the grasp) and turns the
        pencil upright about it, because a tilted pencil presses its tip into a wall (the shear)."""
        t, m = self.t, self.mover
        spiral = iter(spiral_offsets(0.0015, turns=4, per_turn=6))
        aim, comply = self.hole[:2].copy(), np.zeros(2)
        z = hover[2]
        pressing = 0
        while t.progress < 1.0 and pressing < 160:
            if t.depth() > 0.004 and min(t.hold.pad_forces()) < 0.5:
                # it slid out of the fingers but stands in the hole: take it again, pull it out, start over
                yield from self._regrasp()
                tip = t.ends()[0]
                yield from m.glide(self._tcp_for_tip(np.array([*tip[:2], SHARP_H + 0.01])), self.yaw, 0.0, speed=0.03)
                for _ in range(10):
                    self._upright(0.3)
                    m.target = self._tcp_for_tip(hover)
                    yield m._action(self.yaw, 0.0)
                z, aim, comply, pressing = hover[2], self.hole[:2].copy(), np.zeros(2), 0
                continue
            inside = t.depth() > 0.004
            if inside and not pressing:  # sliding down the hole: yield to the walls' push (bounded)
                comply = np.clip(comply + np.clip(0.0004 * t.wall_vec[:2], -0.0002, 0.0002), -0.0015, 0.0015)
            if inside and (t.blade_force > 0.3 or pressing):  # on the blade: regulate its force
                pressing += 1
                m.pressing = True
                z -= float(np.clip(0.0001 * (self.f_target - t.blade_force), -0.0003, 0.0003))
                self._upright(0.15)
                aim, comply = t.ends()[0][:2].copy(), np.zeros(2)
            elif t.wall_force > (2.5 if inside else 1.0):  # on the block's top or caught on a rim: elsewhere
                z = (t.ends()[0][2] + 0.002) if inside else SHARP_H + 0.001
                aim, comply = self.hole[:2] + next(spiral, np.zeros(2)), np.zeros(2)
                for _ in range(2):
                    m.target = self._tcp_for_tip(np.array([*aim, z]))
                    yield m._action(self.yaw, 0.0)
                continue
            else:
                z -= (0.015 if t.depth() > -0.003 else 0.025) * self.speed * 0.05
                if t.wall_force < 0.2:
                    self._upright(0.2)
            m.target = self._tcp_for_tip(np.array([*(aim + comply), z]), remeasure=not pressing)
            yield m._action(self.yaw, 0.0)
        self.hole[:2] = aim + comply

    def _regrasp(self):
        t, m = self.t, self.mover
        m.pressing = False
        yield from m.hold(m.target, self.yaw, 0.05, steps=4)
        yield from m.go(m.target + np.array([0, 0, 0.03]), self.yaw, 0.05)
        m.offset = np.array([0.0, 0.0, 0.0, 1.0])
        _, top, _ = t.ends()
        grasp = top - np.array([0, 0, self.rng.uniform(0.015, 0.025)])
        yield from m.go(grasp + np.array([0, 0, 0.03]), self.yaw, 0.05)
        yield from m.go(grasp, self.yaw, 0.05, speed=0.08)
        yield from m.hold(grasp, self.yaw, 0.0, steps=10)
        self.tip_local = None

    def __call__(self) -> np.ndarray:
        return next(self.plan)
