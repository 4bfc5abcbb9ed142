"""Pencil sharpening (paper §4.1, sparse sensor): push the pencil held in the hand into a sharpener and
hold it there until it is sharpened, then put it into a pencil holder.

Why these numbers (``python -m vitacbullet.diagnostics.expert_tolerance``): with the compliant, randomly
placed blade, the chamfered hole and the sprung walls, the force-feedback expert succeeds at 4 and 6 mrad
of joint noise while the touch-blind expert (``--blind``), pressing to where the blade usually is, fails
on most blades. The episode starts with the pencil in the hand (revision 3), as the paper's task
statement reads ("insert a pencil into a sharpener ... then place it into a holder"; its Table 1 scores
no grasp), so that the episodes are decided at the blade, where touch matters.
"""
from __future__ import annotations

import numpy as np

from vitacbullet.tasks.base import Task, register_task
from vitacbullet.tasks.expert_utils import TiltMover, down_quat, spiral_offsets, upright_offset
from vitacbullet.tasks.scene_utils import (GraspHold, boxes_body, cup, cylinder_visual, funnel, pad_contacts,
                                           plate_with_hole, segment_in_frame, spring_mount, sprung_body, yaw_quat)

PENCIL = dict(half=0.0035, length=0.15, mass=0.008, rgba=(0.95, 0.78, 0.15, 1.0))  # half = radius
TIP = (PENCIL["half"], 0.006)  # the end that gets sharpened: radius, half length
WOOD, GRAPHITE = np.array([0.86, 0.70, 0.50, 1.0]), np.array([0.12, 0.12, 0.14, 1.0])
START_SPREAD = 0.005  # the held tip starts within 5 mm (per axis) of the block's centre,
START_LIFT = (0.015, 0.030)  # 15-30 mm above the sharpener's top,
START_GRIP = (0.015, 0.028)  # gripped 15-28 mm below the pencil's top end
SHARPENER_XY = (0.45, 0.0)
SHARP_OUTER, SHARP_H, HOLE_DEPTH = 0.025, 0.045, 0.022
HOLE = PENCIL["half"] + 0.0012  # hole half width
FUNNEL = 0.005  # the chamfered entrance: 5 mm deep, 5 mm wider than the hole on each side at the top
MOUNT_K, MOUNT_DAMP = 150.0, 10.0  # the sharpener's sideways spring mount: 0.15 N per mm it is pushed off,
MOUNT_TRAVEL = 0.010  # up to 10 mm, where it meets a stiff stop
BLADE_K, BLADE_DAMP = 1500.0, 30.0
BLADE_SPREAD = 0.005  # the blade sits up to 5 mm above or below its nominal height, hidden in the hole
HOLDER_XY = (0.34, 0.17)
HOLDER_INNER, HOLDER_H = 0.016, 0.06
F_SHARP, F_SHARP_MAX = 2.0, 6.0  # N on the blade: below, it does not cut; above, it jams (no progress)
F_WALL = 2.0  # N of lateral push on the walls, at most
# qualifying control steps to sharpen (1.5 s at 20 Hz); progress adds 1/SHARP_STEPS per step, whose 30th
# sum is 0.99999... in floating point, so a 31st step completes it (kept as is: revisions 2-3 were scored so)
SHARP_STEPS = 30
F_BREAK, F_WALL_BREAK = 25.0, 4.0
BLOCK, BLADE = 1, 2  # the sharpener's links (sprung_body)
SHARPENER_RGBA = (0.72, 0.18, 0.2, 1.0)
BLADE_RGBA = (0.6, 0.62, 0.66, 1.0)
HOLDER_RGBA = (0.25, 0.35, 0.6, 1.0)
# the progress cue (revision 4): shavings fall out beside the sharpener, one more of SHAVINGS patches per
# 1/SHAVINGS of progress, on the table on the third camera's side, so a policy that sees one frame can
# tell when sharpening is done (the darkening tip is hidden in the hole)
SHAVINGS = 6
SHAVING_HALF = (0.005, 0.006, 0.002)
SHAVINGS_AT = (0.0, 0.05)  # the strip's centre from the sharpener's rest centre (world x, y), m
SHAVING_RGBA = (0.97, 0.88, 0.62, 1.0)  # pale wood, against the brown table


@register_task(env_id="vitacbullet/PencilSharpening-v0", default_demos=40,
               stage_labels={"insert_sharpening": "Insert & Sharpening", "put_into_holder": "Put into Holder",
                             "whole_task": "Whole Task"})
class PencilSharpening(Task):
    """**Description**: push the pencil held in the hand into the sharpener's hole, hold it on the blade
    until it is sharpened, then put it into the pencil holder. The hole sits under a chamfered entrance
    (FUNNEL) and is 1.2 mm wider than the pencil on each side; the blade at its bottom is a compliant
    contact, hidden inside the hole. The block sits on a sideways spring mount (MOUNT_K, with stops at
    MOUNT_TRAVEL), so a hand that is off the hole pushes the sharpener aside instead of snapping the lead
    at once. Sharpening progresses only while the pencil presses the blade with between F_SHARP and
    F_SHARP_MAX (harder jams the blade) and pushes the walls sideways with less than F_WALL: then it
    advances by 1/SHARP_STEPS per control step, and the tip darkens from wood to graphite. What vision
    lacks, and touch gives: once the tip is in the hole, how hard it presses the blade (whose height the
    cameras cannot see) and whether it pushes against a wall (the shear the pads feel) are invisible. The
    expert finds the hole with a spiral search when the tip lands on the block's top (force without
    progress), regulates the blade force, and moves sideways along the walls' push until it fades.

    **Randomizations**:
    - the pencil, upright in the closed hand: its tip 15-30 mm above the sharpener's top (START_LIFT) and
      within START_SPREAD of the block's centre (so up to ~9 mm off the hole), at a random yaw (±0.4 rad)
      and grip height (START_GRIP);
    - the sharpener's position (±15 mm) and yaw (±45°), its hole's offset from the block's centre
      (±3.5 mm per axis) and the blade's height (±BLADE_SPREAD);
    - the holder's position (±15 mm);
    - variation "object": the pencil's length and colour.

    **Success**: the pencil sharpened and standing in the holder, with no failure ("whole_task"). Stages,
    in order: "insert_sharpening" (sharpening complete), "put_into_holder". Failures: "pencil broken"
    (pushing far too hard: the blade above F_BREAK, or the walls above F_WALL_BREAK, as at the mount's
    stops), "dropped pencil" (let go outside the holder: on the table, or fallen over).
    """

    name = "pencil_sharpening"
    sensor = "sparse"
    stages = ("insert_sharpening", "put_into_holder", "whole_task")
    failures = ("pencil broken", "dropped pencil")
    max_steps = 350
    # 3: the pencil starts in the hand (docs/results_log.md holds revisions 1-2); 4: shavings show the
    # sharpening progress to the cameras (docs/tasks.md)
    revision = 4
    demo_action_noise = 0.004  # 20 / 20 at 0, 2 and 4 mrad on revision 4 (docs/tasks.md)

    recovery_kind = "pressed the blade above the cutting window (F_SHARP_MAX): eased off"

    @classmethod
    def recovery_frames(cls, privileged: dict, stages: dict):
        return privileged["blade_force"] > F_SHARP_MAX

    def load(self, rig) -> None:
        self.rig = rig
        self.arm = rig.arms[0]
        self.pencil = self.sharpener = self.holder = -1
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
        self.blade_shift = float(rng.uniform(-BLADE_SPREAD, BLADE_SPREAD))
        q = yaw_quat(c, self.sharp_yaw)
        floor_top = SHARP_H - HOLE_DEPTH + self.blade_shift
        outer, off = (SHARP_OUTER, SHARP_OUTER), tuple(self.hole_offset)
        boxes = [((SHARP_OUTER, SHARP_OUTER, floor_top / 2), (0.0, 0.0, floor_top / 2))]
        straight = SHARP_H - FUNNEL - floor_top  # the hole's straight part, below the funnel
        boxes += plate_with_hole(outer, (HOLE, HOLE), straight, floor_top + straight / 2, gap_offset=off)
        boxes += plate_with_hole(outer, (HOLE + FUNNEL, HOLE + FUNNEL), FUNNEL, SHARP_H - FUNNEL / 2, gap_offset=off)
        boxes += funnel(HOLE, FUNNEL, SHARP_H, off)
        blade = [((HOLE, HOLE, 0.001), (*self.hole_offset, floor_top + 0.001))]
        # the block (link BLOCK) and its blade (link BLADE) slide together on the spring mount, clear of the table
        self.sharpener = sprung_body(c, [(boxes, SHARPENER_RGBA), (blade, BLADE_RGBA)], (*self.sharp_xy, 0.0), q)
        c.changeDynamics(self.sharpener, BLADE, contactStiffness=BLADE_K, contactDamping=BLADE_DAMP, lateralFriction=0.2)
        c.changeDynamics(self.sharpener, BLOCK, lateralFriction=0.3)
        for link in (BLOCK, BLADE):
            c.setCollisionFilterPair(self.sharpener, self.rig.table, link, -1, 0)
        self.mount = np.zeros(2)
        self.blade_top = floor_top + 0.002
        # the pencil holder, then the pencil in the closed hand above the sharpener
        self.holder_xy = np.array(HOLDER_XY) + rng.uniform(-0.015, 0.015, 2)
        self.holder = boxes_body(c, cup((HOLDER_INNER, HOLDER_INNER), HOLDER_H), HOLDER_RGBA, (*self.holder_xy, 0.0))
        self.hold = self._start_in_hand(c, rng)
        vis = c.createVisualShape(c.GEOM_BOX, halfExtents=SHAVING_HALF, rgbaColor=SHAVING_RGBA)
        self.shavings = [c.createMultiBody(0, -1, vis, basePosition=[0, 0, -1]) for _ in range(SHAVINGS)]
        self.blade_sum, self.wall_sum, self.wall_vec_sum, self.n = 0.0, 0.0, np.zeros(3), 0
        self.blade_force, self.wall_force, self.wall_vec = 0.0, 0.0, np.zeros(3)
        self.progress = 0.0
        self.failure = None
        self._stage_state = {}

    def _start_in_hand(self, c, rng) -> GraspHold:
        """Put the hand over the sharpener and the pencil upright in its closed pads; returns the grasp's
        hold, already made. The pencil is pinned in place while the pads close on it (else it would fall
        the ~1 cm the fingers take to close), then let go so that friction alone carries it."""
        self.start_yaw = float(rng.uniform(-0.4, 0.4))
        tip_xy = self.sharp_xy + rng.uniform(-START_SPREAD, START_SPREAD, 2)
        tip_z = SHARP_H + float(rng.uniform(*START_LIFT))
        grip = float(rng.uniform(*START_GRIP))
        body_len = self.obj["length"] - 2 * TIP[1]
        centre = np.array([*tip_xy, tip_z + 2 * TIP[1] + body_len / 2])
        tcp = centre + np.array([0.0, 0.0, body_len / 2 - grip])
        quat = down_quat(self.start_yaw)
        width = 2 * self.obj["half"]
        for _ in range(4):  # IK seeded from the last solution: converges to the pose within a fraction of a mm
            self.arm.reset(self.arm.ik(tcp, quat), opening=width + 0.004)
        tcp_now = self.arm.tcp_pose()[0]
        centre[:2] = tcp_now[:2]  # the pencil's axis through the pads' centre
        pencil = self._make_pencil(c, centre)
        pin = c.createConstraint(pencil, -1, -1, -1, c.JOINT_FIXED, [0, 0, 0], [0, 0, 0], centre.tolist())
        self.arm.apply(np.concatenate([self.arm.q_target, [0.0]]))  # squeeze
        hold = GraspHold(c, self.arm, pencil, settle_steps=6, follow=True)
        for _ in range(4 * self.rig.substeps):  # four control steps' time for the pads to close
            c.stepSimulation()
        c.removeConstraint(pin)
        for _ in range(10):  # ten control steps: the grip settles and the hold is made
            for _ in range(self.rig.substeps):
                c.stepSimulation()
            hold.update()
        self.pencil = pencil
        return hold

    def _make_pencil(self, c, centre) -> int:
        h, L = self.obj["half"], self.obj["length"]
        body_len = L - 2 * TIP[1]
        # round in collision (its spin in the grasp does not matter), 12-sided to the cameras and the gel
        col = c.createCollisionShape(c.GEOM_CYLINDER, radius=h, height=body_len)
        vis = cylinder_visual(c, h, body_len, self.obj["rgba"], segments=12)
        tip_col = c.createCollisionShape(c.GEOM_CYLINDER, radius=TIP[0], height=2 * TIP[1])
        tip_vis = cylinder_visual(c, TIP[0], 2 * TIP[1], WOOD, segments=12)
        return c.createMultiBody(self.obj["mass"], col, vis, basePosition=list(centre), baseOrientation=[0, 0, 0, 1],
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
        """Where the hole is now (its mount may be pushed off its rest pose)."""
        cs, sn = np.cos(self.sharp_yaw), np.sin(self.sharp_yaw)
        o = self.hole_offset + self.mount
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
        self.mount = spring_mount(c, self.sharpener, MOUNT_K, MOUNT_DAMP, MOUNT_TRAVEL)
        self.blade_sum += sum(cp[9] for cp in c.getContactPoints(self.pencil, self.sharpener, linkIndexB=BLADE))
        wall, vec = 0.0, np.zeros(3)
        for cp in c.getContactPoints(self.pencil, self.sharpener, linkIndexB=BLOCK):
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
        if self.progress < 1.0 and F_SHARP <= self.blade_force <= F_SHARP_MAX and lateral < F_WALL:
            self.progress = min(1.0, self.progress + 1.0 / SHARP_STEPS)
            colour = WOOD + (GRAPHITE - WOOD) * self.progress
            self.rig.c.changeVisualShape(self.pencil, 0, rgbaColor=colour.tolist())
            self._show_shavings()
        if self.failure is None and (self.blade_force > F_BREAK or lateral > F_WALL_BREAK):
            self.failure = "pencil broken"
        if self.failure is None and self._stage_state.get("grasped") and self._dropped():
            self.failure = "dropped pencil"

    def shavings_shown(self) -> int:
        """How many shavings patches are out: progress in steps of 1/SHAVINGS (all of them once done)."""
        return SHAVINGS if self.progress >= 1.0 else int(np.floor(self.progress * SHAVINGS + 1e-9))

    def _show_shavings(self) -> None:
        c = self.rig.c
        for k in range(self.shavings_shown()):
            x = self.sharp_xy[0] + SHAVINGS_AT[0] + (k - (SHAVINGS - 1) / 2) * 2.5 * SHAVING_HALF[0]
            pos = [x, self.sharp_xy[1] + SHAVINGS_AT[1], SHAVING_HALF[2] + 0.0005]
            c.resetBasePositionAndOrientation(self.shavings[k], pos, [0, 0, 0, 1])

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
    def expert(self, rng, blind: bool = False):
        """The demonstrator; ``blind=True`` is the touch-blind probe (``expert_tolerance --blind``)."""
        return _PencilExpert(self, rng, blind)


class _PencilExpert:
    """Carry the held pencil upright over the (estimated) hole, find the hole by a spiral
    when the tip lands on the block, press the blade with a target force while yielding to the walls'
    push, then lift it out and drop it into the holder.

    ``blind``: the same plan without touch. It cannot feel the blade or the walls: it regulates the blade
    force it imagines from the tip's depth below the nominal blade (a policy that saw many sharpeners but
    cannot feel presses to where the blade usually is) and never yields to a wall.
    """

    def __init__(self, task: PencilSharpening, rng, blind: bool = False):
        self.t, self.rng, self.blind = task, rng, blind
        self.speed = float(rng.uniform(0.8, 1.2))
        self.mover = TiltMover(task.arm, rng, speed=0.22 * self.speed)
        self.hole_noise = rng.normal(0, 0.001, 2)  # a visual estimate of where the hole is
        self.f_target = float(rng.uniform(3.0, 4.5))
        self.tip_local = None
        self.plan = self._plan()

    def _plan(self):
        t, m = self.t, self.mover
        self.yaw = m.yaw = t.start_yaw  # the pencil starts in the hand
        self.hole = np.array([*(t.hole_xy() + self.hole_noise), SHARP_H])
        hover = self.hole + np.array([0, 0, 0.01])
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

    # ---- what the expert feels (the blind one imagines the blade at its nominal height, no walls) ----
    def _blade_force(self) -> float:
        if not self.blind:
            return self.t.blade_force
        nominal_top = self.t.blade_top - self.t.blade_shift  # where the blade usually is
        return BLADE_K * max(0.0, nominal_top - self.t.ends()[0][2])

    def _wall_vec(self) -> np.ndarray:
        return np.zeros(3) if self.blind else self.t.wall_vec

    def _wall_force(self) -> float:
        return 0.0 if self.blind else self.t.wall_force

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
        """Lower the tip down the chamfer into the hole (spiral search while it lands on the block's top),
        then press the blade with the target force. Once on the blade the hand stays over where the hole
        was seen, moved along the walls' push (the sprung sharpener yields to a hand that is off), and
        turns the pencil upright, because a tilted pencil presses its tip into a wall (the shear)."""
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
            inside = t.depth() > FUNNEL + 0.002  # past the chamfer, in the hole's straight part
            wall_vec, wall_force = self._wall_vec()[:2], self._wall_force()
            if t.depth() > -0.001 and not pressing:  # down the funnel and the hole: yield to the walls' push
                comply = np.clip(comply + np.clip(0.0004 * wall_vec, -0.0002, 0.0002), -0.004, 0.004)
            if inside and (self._blade_force() > 0.3 or pressing):  # on the blade: regulate its force
                pressing += 1
                m.pressing = True
                z -= float(np.clip(0.0001 * (self.f_target - self._blade_force()), -0.0003, 0.0003))
                self._upright(0.15)
                # hold the hand over where the hole was seen, moved along the walls' push until the rub
                # fades (aiming at the tip instead would chase the sprung sharpener as it yields)
                comply = np.clip(comply + np.clip(0.0003 * wall_vec, -0.0003, 0.0003), -0.004, 0.004)
            elif wall_force > 4.0 or (t.depth() < 0.001 and wall_force > 1.0):  # caught, or on the block's top
                z = (t.ends()[0][2] + 0.002) if inside else SHARP_H + 0.001
                aim, comply = self.hole[:2] + next(spiral, np.zeros(2)), np.zeros(2)
                for _ in range(2):
                    m.target = self._tcp_for_tip(np.array([*aim, z]))
                    yield m._action(self.yaw, 0.0)
                continue
            else:
                z -= (0.015 if t.depth() > -0.003 else 0.025) * self.speed * 0.05
                if wall_force < 0.2:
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
