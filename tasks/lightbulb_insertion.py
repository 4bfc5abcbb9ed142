"""Lightbulb insertion (paper §4.1, sparse sensor): pick a USB-type bulb out of its stand, turn it to the
socket's orientation, and push its keyed plug into the socket until the contacts engage; it then lights.

Why the cues look as they do (revision 4): the cue to the turn is one a from-scratch CNN can learn (a
probe trained on the frames before the turn fits it and reads the turn). The bulb waits in its holder at
the nominal yaw, so the turn to make is the socket's yaw alone; the socket shows it by a long pale tongue
on the table on its key side (TONGUE), and the expert carries the bulb over the socket first and turns
there, where the wrist camera sees the tongue's angle turn with it until it points ahead.
"""
from __future__ import annotations

import numpy as np

from vitacbullet.schema import ARM_DOF
from vitacbullet.tasks.base import Task, register_task
from vitacbullet.tasks.expert_utils import TiltMover, spiral_offsets, upright_offset
from vitacbullet.tasks.scene_utils import (GraspHold, boxes_body, cup, cylinder_visual, pad_contacts, plate_with_keyed_slot,
                                           yaw_quat)

PEG = (0.006, 0.00225)  # plug half size (x, y)
KEY = (0.0015, 0.00075)  # key half size, on the plug's +y side
PEG_L = 0.014  # plug length = slot depth
CLEAR = 0.0005  # side clearance of slot and notch
SOCKET_XY = (0.45, 0.06)
SOCKET_OUTER = 0.02
SOCKET_FLOOR = 0.004
SOCKET_TOP = SOCKET_FLOOR + PEG_L
# the slot's bottom is a spring contact, raised so that the plug's tip meets it 1.5 mm before the bulb's
# body meets the socket's top: pushing harder presses the plug deeper (stiffness CONTACT_K)
CONTACT_RISE = 0.0015
CONTACT_K, CONTACT_DAMP = 2500.0, 60.0
SEATED_DEPTH = PEG_L - CONTACT_RISE
STAND_XY = (0.32, -0.16)
STAND_INNER = 0.0085  # the plug turns freely in the stand's pocket
STAND_H = PEG_L + 0.005
BULB = dict(radius=0.012, height=0.045, mass=0.03, rgba=(0.86, 0.88, 0.84, 1.0))
LIT_RGBA = (1.0, 0.95, 0.35, 1.0)
PLUG_RGBA = (0.45, 0.47, 0.5, 1.0)
SOCKET_RGBA = (0.25, 0.27, 0.32, 1.0)
STAND_RGBA = (0.55, 0.45, 0.6, 1.0)
F_CLICK = 2.5  # N on the spring contacts, for CLICK_STEPS control steps, engages them
CLICK_STEPS = 3
F_JAM = 6.0  # N held for JAM_STEPS control steps with the plug not in: jammed
JAM_STEPS = 5
F_BACKOFF = 1.5  # N, the expert lifts and searches above this when the plug makes no progress
NOT_IN = 0.002  # m: a plug less than this below the socket's top is not in (for the jam and the back-off)
ALIGN_YAW_DEG = 5.0  # the plug fits the slot within this yaw error: the align_with_socket stage
YAW_RANGE = np.radians(45)  # the socket starts within this of yaw 0
BULB_YAW_RANGE = np.radians(3)  # the bulb waits in its holder within this of yaw 0 (revision 4)
# the socket's key side, for the cameras: a flat pale tongue on the table (half sizes, m), visual only;
# at 64 px the wrist camera sees it some 15 px long as the bulb hovers above the socket (revision 4)
TONGUE = (0.006, 0.03, 0.0005)
TONGUE_RGBA = (0.95, 0.85, 0.3, 1.0)
HOVER_TURN = 0.035  # the expert's turn rate over the socket (rad per control step)
# how far the expert's first turn is off in its off-fit demos (degrees, either sign): the range of the yaw
# errors the policies' plugs met the socket with when they jammed (5-30 degrees in 26 of 32 jams, measured
# on revision 4 before commit b88f9d8)
OFF_FIT_DEG = (6.0, 25.0)
KEY_RGBA = (0.12, 0.1, 0.1, 1.0)  # the key stripe on the (pale) bulb's top: dark
SOCKET_KEY_RGBA = (0.92, 0.92, 0.88, 1.0)  # the key stripe on the (dark) socket's top: pale


@register_task(env_id="vitacbullet/LightbulbInsertion-v0", default_demos=60,
               stage_labels={"align_with_socket": "Align with Socket", "insert_light_on": "Insert & Light on",
                             "whole_task": "Whole Task"})
class LightbulbInsertion(Task):
    """**Description**: pick the bulb out of its stand, turn it to the socket's yaw and push its keyed plug
    into the socket until the contacts engage and the bulb lights. The plug is a flat box (12 x 4.5 mm)
    with a key on one side; the socket's slot has the matching notch, so the plug goes in at one yaw only,
    within about ±ALIGN_YAW_DEG (5°), and with 0.5 mm of side clearance. What vision gives, roughly: the
    turn to make. The socket and the bulb each show their key side by a stripe (dark on the bulb's top,
    seen by the wrist camera as it comes down to grasp; pale on the socket's top, beside the bulb as it
    hovers), and the socket by its tongue, large enough for the `cpu` preset's 64 px cameras. What vision
    lacks, and touch gives: the bulb body is round and the plug under it is hidden by the fingers and the
    bulb, so whether the fit was met shows only as the force (the gel's normal and shear) rising with or
    without progress. The expert reads the in-hand yaw with a few degrees of error (a visual estimate)
    and, when the force rises without progress, searches in yaw and position. It grasps at the nominal
    yaw and turns only after the lift, so that nothing before the turn (the wrist angle, the wrist view's
    own rotation) tells its size.

    **Randomizations**:
    - the socket's position (±20 mm) and yaw (±YAW_RANGE, 45°);
    - the stand's position (±15 mm) and the bulb's yaw in it (±BULB_YAW_RANGE, 3°);
    - variation "object": the bulb's radius, height and colour.

    **Success**: the bulb lit, released and seated, with no failure ("whole_task"). Stages, in order:
    "align_with_socket" (the plug's tip over the slot, upright, at the socket's top, its yaw within
    ALIGN_YAW_DEG of the slot's), "insert_light_on" (fully in and pushed with at least F_CLICK for
    CLICK_STEPS control steps: the contacts engage and the bulb turns bright yellow, which the cameras
    see). Failures: "jammed" (pushed above F_JAM for JAM_STEPS control steps with the plug not in: at a
    wrong yaw or off the slot it rests on the socket's top and nothing moves), "dropped bulb" (let go
    off the socket and the stand, on the table or tipped over).
    """

    name = "lightbulb_insertion"
    sensor = "sparse"
    stages = ("align_with_socket", "insert_light_on", "whole_task")
    failures = ("jammed", "dropped bulb")
    max_steps = 400
    # 4: the bulb at the nominal yaw, the socket's tongue, the turn made over the socket (docs/results_log.md
    # holds revisions 1-3)
    revision = 4
    # these change the demos, not the scene, so the revision stays; off_fit_dart is a switch (0 or 1)
    expert_options = {"off_fit_share": (0.0, 1.0), "off_fit_dart": (0, 1)}

    recovery_kind = "pushed on the socket above F_BACKOFF with the plug not in: lifted and searched"

    @classmethod
    def recovery_frames(cls, privileged: dict, stages: dict):
        return (privileged["socket_force"] > F_BACKOFF) & (privileged["insertion_depth"] < NOT_IN)

    def load(self, rig) -> None:
        self.rig = rig
        self.arm = rig.arms[0]
        self.bulb = self.socket = self.stand = -1
        rig.physics_hooks.append(self.after_physics_step)

    # ---- episode ---------------------------------------------------------------------------
    def initialize_episode(self, rng, variation: str) -> None:
        c = self.rig.c
        self.obj = dict(BULB)
        if variation == "object":  # the paper's: bulb colour and size change
            self.obj.update(radius=float(rng.uniform(0.0105, 0.0135)), height=float(rng.uniform(0.038, 0.052)),
                            rgba=(*rng.uniform(0.3, 0.95, 3), 1.0))
        r, h = self.obj["radius"], self.obj["height"]
        # socket: a block with the keyed slot, random position and yaw
        self.socket_xy = np.array(SOCKET_XY) + rng.uniform(-0.02, 0.02, 2)
        self.socket_yaw = float(rng.uniform(-YAW_RANGE, YAW_RANGE))
        gap = (PEG[0] + CLEAR, PEG[1] + CLEAR)
        notch = (KEY[0] + CLEAR, 2 * KEY[1] + CLEAR)
        boxes = [((SOCKET_OUTER, SOCKET_OUTER, SOCKET_FLOOR / 2), (0.0, 0.0, SOCKET_FLOOR / 2))]
        boxes += plate_with_keyed_slot((SOCKET_OUTER, SOCKET_OUTER), gap, notch, PEG_L, SOCKET_FLOOR + PEG_L / 2)
        self.socket = boxes_body(c, boxes, SOCKET_RGBA, (*self.socket_xy, 0.0), yaw_quat(c, self.socket_yaw))
        spring = [((gap[0], gap[1] + notch[1] / 2, CONTACT_RISE / 2),
                   (0.0, notch[1] / 2, SOCKET_FLOOR + CONTACT_RISE / 2))]
        self.contacts = boxes_body(c, spring, (0.8, 0.65, 0.2, 1.0), (*self.socket_xy, 0.0), yaw_quat(c, self.socket_yaw))
        # the socket's key side: a stripe on its top between the notch and the edge, visual only
        key = [((0.008, 0.0025, 0.0003), (0.0, SOCKET_OUTER - 0.004, SOCKET_TOP + 0.0003))]
        self.socket_key = boxes_body(c, key, SOCKET_KEY_RGBA, (*self.socket_xy, 0.0), yaw_quat(c, self.socket_yaw), collide=False)
        tongue = [(TONGUE, (0.0, SOCKET_OUTER + TONGUE[1], TONGUE[2]))]
        self.tongue = boxes_body(c, tongue, TONGUE_RGBA, (*self.socket_xy, 0.0), yaw_quat(c, self.socket_yaw), collide=False)
        c.changeDynamics(self.contacts, -1, contactStiffness=CONTACT_K, contactDamping=CONTACT_DAMP)
        c.changeDynamics(self.socket, -1, lateralFriction=0.3)  # smooth plastic
        # stand: a cup whose pocket holds the plug loosely; the bulb rests on its rim
        self.stand_xy = np.array(STAND_XY) + rng.uniform(-0.015, 0.015, 2)
        self.stand = boxes_body(c, cup((STAND_INNER, STAND_INNER), STAND_H), STAND_RGBA, (*self.stand_xy, 0.0))
        self.bulb = self._make_bulb(c, r, h, self.obj["rgba"], float(rng.uniform(-BULB_YAW_RANGE, BULB_YAW_RANGE)))
        for _ in range(40):
            c.stepSimulation()
        self.hold = GraspHold(c, self.arm, self.bulb)
        self.force_sum, self.contact_sum, self.force_n = 0.0, 0.0, 0
        self.force, self.contact_force = 0.0, 0.0
        self.click, self.jam, self.lit = 0, 0, False
        self.failure = None
        self._stage_state = {}

    def _make_bulb(self, c, r, h, rgba, yaw) -> int:
        body_col = c.createCollisionShape(c.GEOM_CYLINDER, radius=r, height=h)
        body_vis = cylinder_visual(c, r, h, rgba)
        plug_z = -(h / 2 + PEG_L / 2)  # plug link frame (its centre) in the body frame
        boxes = [((*PEG, PEG_L / 2), (0.0, 0.0, 0.0)), ((*KEY, PEG_L / 2), (0.0, PEG[1] + KEY[1], 0.0))]
        col = c.createCollisionShapeArray([c.GEOM_BOX] * 2, halfExtents=[list(b[0]) for b in boxes],
                                          collisionFramePositions=[list(b[1]) for b in boxes])
        # a stripe on the bulb's top from its centre towards the key side: what a camera sees of the
        # plug's orientation (visual only, 0.6 mm proud of the top, which no finger touches)
        boxes.append(((0.002, r / 2, 0.0003), (0.0, r / 2 - 0.001, h + PEG_L / 2 + 0.0003)))
        vis = c.createVisualShapeArray([c.GEOM_BOX] * 3, halfExtents=[list(b[0]) for b in boxes],
                                       visualFramePositions=[list(b[1]) for b in boxes],
                                       rgbaColors=[PLUG_RGBA, PLUG_RGBA, KEY_RGBA])
        z = STAND_H + h / 2 + 0.0005
        return c.createMultiBody(self.obj["mass"], body_col, body_vis, basePosition=[*self.stand_xy, z],
                                 baseOrientation=yaw_quat(c, yaw), linkMasses=[0.004],
                                 linkCollisionShapeIndices=[col], linkVisualShapeIndices=[vis],
                                 linkPositions=[[0, 0, plug_z]], linkOrientations=[[0, 0, 0, 1]],
                                 linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
                                 linkParentIndices=[0], linkJointTypes=[c.JOINT_FIXED], linkJointAxis=[[0, 0, 1]])

    # ---- geometry ----------------------------------------------------------------------------
    def plug_pose(self):
        """World position of the plug's tip (its lowest face centre) and the bulb's yaw (key direction)."""
        c = self.rig.c
        st = c.getLinkState(self.bulb, 0, computeForwardKinematics=True)
        rot = np.array(c.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        tip = np.array(st[4]) - rot[:, 2] * PEG_L / 2
        return tip, float(np.arctan2(rot[1, 0], rot[0, 0])), rot[:, 2]

    def in_socket(self, p) -> np.ndarray:
        d = np.asarray(p, float) - np.array([*self.socket_xy, 0.0])
        cs, sn = np.cos(-self.socket_yaw), np.sin(-self.socket_yaw)
        return np.array([cs * d[0] - sn * d[1], sn * d[0] + cs * d[1], d[2]])

    def yaw_error(self) -> float:
        _, yaw, _ = self.plug_pose()
        return float((yaw - self.socket_yaw + np.pi) % (2 * np.pi) - np.pi)

    def depth(self) -> float:
        """How far the plug's tip is below the socket's top (m; negative above it)."""
        return float(SOCKET_TOP - self.plug_pose()[0][2])

    # ---- physics bookkeeping ----------------------------------------------------------------
    def after_physics_step(self) -> None:
        c = self.rig.c
        spring = sum(cp[9] for cp in c.getContactPoints(self.bulb, self.contacts))
        self.contact_sum += spring
        self.force_sum += spring + sum(cp[9] for cp in c.getContactPoints(self.bulb, self.socket))
        self.force_n += 1

    def after_control_step(self) -> None:
        self.hold.update()
        self.force = self.force_sum / max(self.force_n, 1)  # everything the socket pushes back with
        self.contact_force = self.contact_sum / max(self.force_n, 1)  # on the spring contacts only
        self.force_sum, self.contact_sum, self.force_n = 0.0, 0.0, 0
        self.click = self.click + 1 if self.contact_force >= F_CLICK else 0
        if not self.lit and self.click >= CLICK_STEPS:
            self.lit = True
            self.rig.c.changeVisualShape(self.bulb, -1, rgbaColor=list(LIT_RGBA))
        self.jam = self.jam + 1 if self.force > F_JAM and self.depth() < NOT_IN else 0
        if self.failure is None and self.jam >= JAM_STEPS:
            self.failure = "jammed"
        if self.failure is None and self._dropped():
            self.failure = "dropped bulb"

    def _dropped(self) -> bool:
        held = any(pad_contacts(self.rig.c, self.arm, self.bulb).values())
        tip, _, axis = self.plug_pose()
        on_socket = any(len(self.rig.c.getContactPoints(self.bulb, b)) > 0 for b in (self.socket, self.contacts))
        in_stand = len(self.rig.c.getContactPoints(self.bulb, self.stand)) > 0
        return not held and not on_socket and not in_stand and (tip[2] < 0.01 or axis[2] < 0.7)

    # ---- evaluation ------------------------------------------------------------------------
    def evaluate(self) -> dict:
        tip, _, axis = self.plug_pose()
        local = self.in_socket(tip)
        aligned = (np.hypot(local[0], local[1]) < 0.0015 and abs(self.yaw_error()) < np.radians(ALIGN_YAW_DEG)
                   and -0.015 < self.depth() < 0.001 and axis[2] > 0.995)
        flags = {"align_with_socket": bool(aligned), "insert_light_on": self.lit}
        stages = self._latch(flags)
        released = not any(pad_contacts(self.rig.c, self.arm, self.bulb).values())
        stages["whole_task"] = bool(self.lit and released and self.depth() > SEATED_DEPTH - 0.001
                                    and self.failure is None)
        return {"stages": stages, "success": stages["whole_task"], "failure": self.failure}

    def in_hand(self):
        """The plug tip in the TCP frame, the bulb's yaw relative to the tool, its axis in the TCP frame."""
        c = self.rig.c
        tp, tq = self.arm.tcp_pose()
        inv_p, inv_q = c.invertTransform(tp.tolist(), tq.tolist())
        tip, yaw, axis = self.plug_pose()
        local_tip = np.array(c.multiplyTransforms(inv_p, inv_q, tip.tolist(), [0, 0, 0, 1])[0])
        rot = np.array(c.getMatrixFromQuaternion(tq.tolist())).reshape(3, 3)
        # the tool points down; its y axis (the closing axis) is the world y turned by the tool's yaw
        tool_yaw = np.arctan2(rot[1, 1], rot[0, 1]) - np.pi / 2
        rel = float((yaw - tool_yaw + np.pi) % (2 * np.pi) - np.pi)
        return local_tip, rel, rot.T @ axis

    def privileged(self) -> dict:
        c = self.rig.c
        pos, quat = c.getBasePositionAndOrientation(self.bulb)
        tip, yaw, _ = self.plug_pose()
        return {"socket_force": np.float32(self.force), "contact_force": np.float32(self.contact_force),
                "bulb_pose": np.array([*pos, *quat], np.float32),
                "plug_tip": tip.astype(np.float32), "yaw_error": np.float32(self.yaw_error()),
                "insertion_depth": np.float32(self.depth()), "lit": bool(self.lit),
                "socket_pose": np.array([*self.socket_xy, self.socket_yaw], np.float32)}

    # ---- scripted expert ---------------------------------------------------------------------
    def expert(self, rng, off_fit_share: float = 0.0, off_fit_dart: float = 0, blind: bool = False):
        """The demonstrator. ``off_fit_share``: the share of episodes (drawn per episode) in which its first
        turn misses the socket's yaw by OFF_FIT_DEG, so that the plug meets the socket off the fit and the
        demo shows the recovery (back off, turn, retry) that the policies' jams need. Without
        ``off_fit_dart`` the expert misjudges the turn, so its labels carry the wrong turn too; with
        ``off_fit_dart=1`` (DART-style) it judges right and only the executed wrist is off: the labels keep
        the right turn while the states are those of a missed one. At 0 (the default) the expert and its
        random draws are those of revision 4. ``blind=True`` is the touch-blind probe (``expert_tolerance
        --blind``)."""
        return _BulbExpert(self, rng, off_fit_share, bool(off_fit_dart), blind)


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


class _BulbExpert:
    """Grasp the bulb at the nominal yaw, lift, carry it over the socket, turn it there (the wrist camera
    sees the socket's tongue), hold it upright, then lower the plug with force feedback: on a force rise
    without progress, lift a little and try the next yaw/position of a search; once in, push until the
    light comes on.

    ``blind``: the same plan without force feedback: it never feels the socket's push-back (no back-off,
    no search) and pushes the plug by position, as if the contacts gave no force; it still sees the
    light come on.
    """

    def __init__(self, task: LightbulbInsertion, rng, off_fit_share: float = 0.0, dart: bool = False,
                 blind: bool = False):
        self.t, self.rng, self.blind = task, rng, blind
        self.speed = float(rng.uniform(0.7, 1.0))
        self.mover = TiltMover(task.arm, rng, speed=0.22 * self.speed)
        self.yaw_noise = float(rng.normal(0, np.radians(2.5)))  # error of the in-hand yaw estimate
        self.xy_noise = rng.normal(0, 0.0004, 2)
        self.f_push = float(rng.uniform(3.2, 4.2))
        self.tip_local = None
        # the off-fit demos' extra error, from a child stream so that the draws above (and so every demo of
        # off_fit_share=0) stay those of revision 4; it lasts until the plug is felt resting on the socket
        self.misjudge, self.dart, self.offset = 0.0, dart, 0.0  # offset: executed tool yaw minus labelled (rad)
        if off_fit_share > 0:
            sub = rng.spawn(1)[0]
            off, sign, size = sub.random() < off_fit_share, sub.choice((-1.0, 1.0)), sub.uniform(*OFF_FIT_DEG)
            self.misjudge = float(sign * np.radians(size)) if off else 0.0
        self.plan = self._plan()

    def _estimate(self) -> float:
        """The tool yaw that puts the bulb's key on the socket's, as the expert judges it."""
        wrong = 0.0 if self.dart else self.misjudge
        return _wrap(self.t.socket_yaw - self.t.in_hand()[1] - self.yaw_noise - wrong)

    def _turn_steps(self, angle: float) -> int:
        """Control steps for a turn of ``angle`` (rad) at the hover's rate."""
        return max(int(np.ceil(abs(angle) / (HOVER_TURN * self.speed))), 1)

    def executed(self, action: np.ndarray) -> np.ndarray:
        """The action the env runs for the labelled one: the same, but with the wrist turned by ``offset``
        in the DART-style off-fit demos (the dataset keeps the label). The tool points down, so a world-yaw
        offset is the negative wrist-joint turn."""
        if not self.offset:
            return action
        a = np.array(action, copy=True)
        a[ARM_DOF - 1] -= self.offset
        return a

    def _plan(self):
        t, m, rng = self.t, self.mover, self.rng
        # Grasping at the nominal yaw keeps the decision visual until the turn after the lift: a grasp at
        # part of the turn would decide it at step 0 and let the wrist angle (proprio) and the wrist
        # view's rotation give the rest away, leaving too few frames to learn the start of the turn from.
        yaw = rng.normal(0, 0.1)
        bpos = np.array(t.rig.c.getBasePositionAndOrientation(t.bulb)[0])
        grasp = bpos + np.array([0, 0, rng.uniform(-0.004, 0.006)])
        yield from m.go(grasp + np.array([0, 0, 0.07]), yaw, 0.06)
        yield from m.go(grasp, yaw, 0.06, speed=0.12 * self.speed)
        yield from m.hold(grasp, yaw, 0.0, steps=10)
        yield from m.glide(grasp + np.array([0, 0, 0.07]), yaw, 0.0, speed=0.15 * self.speed)
        # over the socket at the grasp yaw, then turn there so that the (estimated) bulb yaw matches the
        # socket's: only there does the wrist camera see the socket's tongue
        self.socket = np.array([*t.socket_xy, SOCKET_TOP])
        hover = self.socket + np.array([0, 0, 0.012])
        self.yaw = yaw
        yield from m.glide(self._tcp_for_tip(hover) + np.array([0, 0, 0.02]), yaw, 0.0)
        self.yaw = self._estimate()
        miss = self.misjudge if self.dart else 0.0  # the DART-style demos execute the miss, not label it
        n = self._turn_steps(self.yaw + miss - yaw)
        for i in range(1, n + 1):
            self.offset = miss * i / n
            yield m._action(yaw + (self.yaw - yaw) * i / n, 0.0)
        yield from m.hold(m.target, self.yaw, 0.0, steps=4)
        yield from m.glide(self._tcp_for_tip(hover), self.yaw, 0.0, speed=0.06 * self.speed)
        # the bulb may have turned in the grasp on the way: measure again and correct, upright
        for _ in range(3):
            self.yaw = self._estimate()
            for _ in range(5):
                self._upright(0.3)
                m.target = self._tcp_for_tip(hover)
                yield m._action(self.yaw, 0.0)
        yield from self._insert(hover)
        yield from m.hold(m.target, self.yaw, 0.06, steps=8)
        yield from m.go(m.target + np.array([0, 0, 0.06]), self.yaw, 0.06)
        while True:
            yield from m.hold(m.target, self.yaw, 0.06, steps=1)

    def _upright(self, gain: float) -> None:
        m = self.mover
        m.offset = upright_offset(self.t.arm.tcp_pose()[1], self.t.in_hand()[2], self.yaw, m.offset, gain)

    def _tcp_for_tip(self, p, remeasure: bool = True):
        """The TCP position that puts the plug's tip at p. While pushing, the bulb slides in the grasp:
        then keep the last measured tip (``remeasure=False``) so the push is not cancelled out."""
        rot = np.array(self.t.rig.c.getMatrixFromQuaternion(self.mover.tool_quat(self.yaw).tolist())).reshape(3, 3)
        if remeasure or self.tip_local is None:
            self.tip_local = self.t.in_hand()[0]
        return np.asarray(p, float) - rot @ self.tip_local + np.array([*self.xy_noise, 0.0])

    def _search_points(self):
        """Where to try next after a jam: first a position spiral at the estimated yaw (the slot has
        0.5 mm of clearance), then the same spiral at yaw corrections of growing size."""
        xy = spiral_offsets(0.0004, turns=3, per_turn=6)
        for d in xy:
            yield 0.0, d
        for k in range(1, 5):
            for sign in (1, -1):
                for d in [np.zeros(2)] + xy[::2]:
                    yield sign * k * np.radians(2.5), d

    def _insert(self, hover):
        t, m = self.t, self.mover
        search = self._search_points()
        dyaw, dxy = 0.0, np.zeros(2)
        z = hover[2]
        pushing = 0
        while not t.lit:
            force, contact = (0.0, 0.0) if self.blind else (t.force, t.contact_force)
            if t.depth() > SEATED_DEPTH - 0.0005 and pushing < 30:  # in: push on the contacts until they engage
                pushing += 1
                m.pressing = True  # height is force-controlled now: no position integral in z
                z -= float(np.clip(0.0001 * (self.f_push - contact), -0.0003, 0.0003))
            elif pushing >= 30:  # wedged in the slot short of the contacts: out, measure again, retry
                pushing, m.pressing = 0, False
                z = SOCKET_TOP + 0.003
                for _ in range(8):
                    m.target = self._tcp_for_tip(np.array([*(self.socket[:2] + dxy), z]))
                    yield m._action(self.yaw + dyaw, 0.0)
                self.yaw, dyaw = self._estimate(), 0.0
                continue
            elif force > F_BACKOFF and t.depth() < NOT_IN and self.misjudge:  # off the fit: look again
                # an off-fit demo's recovery: lift clear of the socket's top, judge the turn again (now with
                # the ordinary error) and make it at the hover's rate, then lower again; the search restarts
                self.misjudge, dyaw, dxy, search = 0.0, 0.0, np.zeros(2), self._search_points()
                z = SOCKET_TOP + 0.003
                old, self.yaw, miss = self.yaw, self._estimate(), self.offset
                n = self._turn_steps(_wrap(self.yaw - old) - miss)
                for i in range(1, n + 5):
                    k = min(i / n, 1.0)
                    self.offset = miss * (1.0 - k)  # DART-style: the executed miss unwinds, the label holds
                    m.target = self._tcp_for_tip(np.array([*self.socket[:2], z]))
                    yield m._action(old + _wrap(self.yaw - old) * k, 0.0)
                continue
            elif force > F_BACKOFF and t.depth() < NOT_IN:  # on the socket's top: no progress
                z = SOCKET_TOP + 0.0015
                dyaw, dxy = next(search, (0.0, np.zeros(2)))
                # the bulb may have turned in the grasp when it landed: estimate its yaw again
                self.yaw = self._estimate()
                for _ in range(3):
                    m.target = self._tcp_for_tip(np.array([*(self.socket[:2] + dxy), z]))
                    yield m._action(self.yaw + dyaw, 0.0)
                continue
            else:
                d = t.depth()
                z -= (0.008 if -0.002 < d < 0.001 else 0.015) * self.speed * 0.05
                if force < 0.3:
                    self._upright(0.2)
            m.target = self._tcp_for_tip(np.array([*(self.socket[:2] + dxy), z]), remeasure=force < 0.3)
            yield m._action(self.yaw + dyaw, 0.0)
        self.yaw += dyaw
        m.pressing = False

    def __call__(self) -> np.ndarray:
        return next(self.plan)
