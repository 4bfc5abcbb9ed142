"""Low-poly scene pieces built from boxes: compound static fixtures, plates with holes, cups.

Boxes only (exact in TinyRenderer and in the gel's depth camera, two triangles a face). A fixture is one
body with a compound collision shape and ONE colour: the gel sensor hides non-partner links by alpha and
can only restore single-coloured links.
"""
from __future__ import annotations

import numpy as np

from vitacbullet.sim.camera import Camera
from vitacbullet.tactile.shapes import cylinder_mesh
from vitacbullet.tasks.expert_utils import quat_mul


def box_shapes(c, boxes, rgba, collide: bool = True):
    """The collision and visual shape arrays of ``boxes = [(half_extents, local_pos[, local_quat]), ...]``
    (one colour); collision -1 when ``collide`` is false."""
    types = [c.GEOM_BOX] * len(boxes)
    halves = [list(map(float, b[0])) for b in boxes]
    frames = [list(map(float, b[1])) for b in boxes]
    turns = [list(map(float, b[2])) if len(b) > 2 else [0.0, 0.0, 0.0, 1.0] for b in boxes]
    vis = c.createVisualShapeArray(types, halfExtents=halves, visualFramePositions=frames,
                                   visualFrameOrientations=turns, rgbaColors=[list(rgba)] * len(boxes))
    col = c.createCollisionShapeArray(types, halfExtents=halves, collisionFramePositions=frames,
                                      collisionFrameOrientations=turns) if collide else -1
    return col, vis


def boxes_body(c, boxes, rgba, pos, quat=(0, 0, 0, 1), mass: float = 0.0, collide: bool = True) -> int:
    """One body made of boxes ``[(half_extents, local_pos), ...]`` (body frame), a single colour; a box
    may carry a third element, its orientation in the body frame (a quaternion)."""
    col, vis = box_shapes(c, boxes, rgba, collide)
    return c.createMultiBody(mass, col, vis, basePosition=list(pos), baseOrientation=list(quat))


def plate_with_hole(outer, gap, thickness: float, z: float = 0.0, gap_offset=(0.0, 0.0)):
    """Four boxes forming a plate of half size ``outer`` (x, y) around a rectangular hole of half size
    ``gap`` centred at ``gap_offset``; the plate's mid-plane at height ``z`` (body frame)."""
    ox, oy = outer
    gx, gy = gap
    cx, cy = gap_offset
    ht = thickness / 2
    x_lo, x_hi = cx - gx, cx + gx
    y_lo, y_hi = cy - gy, cy + gy
    out = []
    # two full-length strips along x (beyond the hole in y), two short ones beside the hole in x
    if y_hi < oy:
        out.append(((ox, (oy - y_hi) / 2, ht), (0.0, (oy + y_hi) / 2, z)))
    if y_lo > -oy:
        out.append(((ox, (y_lo + oy) / 2, ht), (0.0, (-oy + y_lo) / 2, z)))
    if x_hi < ox:
        out.append((((ox - x_hi) / 2, gy, ht), ((ox + x_hi) / 2, cy, z)))
    if x_lo > -ox:
        out.append((((x_lo + ox) / 2, gy, ht), ((-ox + x_lo) / 2, cy, z)))
    return out


def sprung_body(c, parts, pos, quat=(0, 0, 0, 1), mass: float = 0.4) -> int:
    """A fixture on a sideways spring mount: a fixed base with two prismatic joints (the body frame's x,
    then y; joint indices 0 and 1) carrying ``parts = [(boxes, rgba), ...]``, each one link of one colour
    (``boxes`` as for ``boxes_body``): the first on the y slider (link 1), the others fixed to it (links
    2, 3, ...). Its joint motors are off; ``spring_mount`` pulls it back to the rest pose."""
    made = [box_shapes(c, boxes, rgba) for boxes, rgba in parts]
    n = 1 + len(parts)
    uid = c.createMultiBody(0.0, -1, -1, basePosition=list(pos), baseOrientation=list(quat),
                            linkMasses=[0.05 * mass, mass] + [0.05 * mass] * (len(parts) - 1),
                            linkCollisionShapeIndices=[-1] + [m[0] for m in made],
                            linkVisualShapeIndices=[-1] + [m[1] for m in made],
                            linkPositions=[[0, 0, 0]] * n, linkOrientations=[[0, 0, 0, 1]] * n,
                            linkInertialFramePositions=[[0, 0, 0]] * n, linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
                            linkParentIndices=[0, 1] + [2] * (len(parts) - 1),
                            linkJointTypes=[c.JOINT_PRISMATIC, c.JOINT_PRISMATIC] + [c.JOINT_FIXED] * (len(parts) - 1),
                            linkJointAxis=[[1, 0, 0], [0, 1, 0]] + [[0, 0, 1]] * (len(parts) - 1))
    for j in (0, 1):
        c.setJointMotorControl2(uid, j, c.VELOCITY_CONTROL, force=0.0)
    return uid


def spring_mount(c, uid, stiffness: float, damping: float, travel: float, stop_stiffness: float = 5000.0):
    """Apply a ``sprung_body``'s mount force for the next physics step (call after every step: Bullet
    clears joint torques after each): a spring and damper, and beyond ``travel`` (m) from rest a stop
    ``stop_stiffness`` N/m stiff. Returns the mount's displacement (x, y) in the body frame."""
    q = np.array([c.getJointState(uid, j)[0] for j in (0, 1)])
    v = np.array([c.getJointState(uid, j)[1] for j in (0, 1)])
    past = np.sign(q) * np.maximum(np.abs(q) - travel, 0.0)
    force = -stiffness * q - damping * v - stop_stiffness * past
    for j in (0, 1):
        c.setJointMotorControl2(uid, j, c.TORQUE_CONTROL, force=float(force[j]))
    return q


def funnel(gap: float, depth: float, top: float, offset=(0.0, 0.0), wall: float = 0.003):
    """Four 45-degree slabs (boxes with orientations, for ``boxes_body``) lining a square funnel that
    narrows from half width ``gap + depth`` at height ``top`` to ``gap`` at ``top - depth``, centred at
    ``offset`` (body frame): a chamfered hole entrance that guides a tip landing within ``depth`` of the
    hole into it. The slabs overlap at the corners, behind the funnel's surface."""
    s = np.sqrt(0.5)
    half = (depth / s / 2, gap + depth, wall / 2)  # along the slope, across it, thickness
    out = []
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            centre = np.array([offset[0], offset[1], top - depth / 2 - s * wall / 2])
            centre[axis] += sign * (gap + depth / 2 + s * wall / 2)
            if axis == 0:  # turn about y: the slab's local x runs up the slope, away from the hole
                q = (0.0, -sign * np.sin(np.pi / 8), 0.0, np.cos(np.pi / 8))
            else:  # the same slab turned a quarter about z first, then about x
                q = quat_mul((sign * np.sin(np.pi / 8), 0.0, 0.0, np.cos(np.pi / 8)),
                             (0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)))
            out.append((half, tuple(centre), tuple(q)))
    return out


def plate_with_keyed_slot(outer, gap, notch, thickness: float, z: float = 0.0):
    """A plate of half size ``outer`` around a rectangular slot of half size ``gap`` with a key notch on
    its +y side (half width ``notch[0]`` in x, depth ``notch[1]`` in y): a peg with a matching key fits
    in one yaw only."""
    ox, oy = outer
    gx, gy = gap
    nx, nd = notch
    ht = thickness / 2
    y_top = gy + nd

    def strip(x0, x1, y0, y1):
        return (((x1 - x0) / 2, (y1 - y0) / 2, ht), ((x0 + x1) / 2, (y0 + y1) / 2, z))

    return [strip(-ox, ox, y_top, oy), strip(-ox, ox, -oy, -gy),  # beyond the notch, below the slot
            strip(gx, ox, -gy, gy), strip(-ox, -gx, -gy, gy),  # beside the slot
            strip(nx, ox, gy, y_top), strip(-ox, -nx, gy, y_top)]  # beside the notch


def cup(inner, height: float, wall: float = 0.004, floor: float = 0.004):
    """An open box (floor + four walls) with inner half size ``inner`` (x, y); floor's underside at z = 0."""
    ix, iy = inner
    hw, hh = wall / 2, height / 2
    return [
        ((ix + wall, iy + wall, floor / 2), (0.0, 0.0, floor / 2)),
        ((hw, iy + wall, hh), (ix + hw, 0.0, hh)),
        ((hw, iy + wall, hh), (-ix - hw, 0.0, hh)),
        ((ix, hw, hh), (0.0, iy + hw, hh)),
        ((ix, hw, hh), (0.0, -iy - hw, hh)),
    ]


def cylinder_visual(c, radius: float, length: float, rgba, segments: int = 20, frame=(0, 0, 0)) -> int:
    """A low-poly cylinder visual (z axis) that the gel's depth camera renders at its true size
    (pybullet's own cylinder visuals are inflated by ~1 mm)."""
    return c.createVisualShape(c.GEOM_MESH, rgbaColor=list(rgba), visualFramePosition=list(frame),
                               **cylinder_mesh(radius, length, segments))


def yaw_quat(c, yaw: float):
    return c.getQuaternionFromEuler([0.0, 0.0, float(yaw)])


def world_point(c, pos, quat, local) -> np.ndarray:
    return np.array(c.multiplyTransforms(list(pos), list(quat), list(local), [0, 0, 0, 1])[0])


def pose_in_frame(c, frame_pos, frame_quat, pos, quat=(0, 0, 0, 1)):
    """A world pose expressed in another frame (e.g. a held object in the TCP frame): (pos, quat)."""
    inv_p, inv_q = c.invertTransform(list(frame_pos), list(frame_quat))
    p, q = c.multiplyTransforms(inv_p, inv_q, list(pos), list(quat))
    return np.array(p), np.array(q)


def segment_in_frame(c, frame_pos, frame_quat, start, end):
    """Two world points (a held object's ends) in another frame: (start, unit direction start -> end)."""
    a = pose_in_frame(c, frame_pos, frame_quat, start)[0]
    b = pose_in_frame(c, frame_pos, frame_quat, end)[0]
    return a, (b - a) / np.linalg.norm(b - a)


def env_contact_force(c, body: int, exclude: int):
    """Contact forces on ``body`` from everything except body ``exclude`` (e.g. the robot): the summed
    normal force (N) and the summed normal force vector acting on ``body`` (world frame)."""
    total, vec = 0.0, np.zeros(3)
    for cp in c.getContactPoints(bodyA=body):
        if cp[2] != exclude:
            total += cp[9]
            vec += np.asarray(cp[7]) * cp[9]  # contactNormalOnB points from B towards A (our body)
    return total, vec


def pad_contacts(c, arm, body: int) -> dict:
    return {pad: len(c.getContactPoints(arm.uid, body, linkIndexA=link)) > 0 for pad, link in arm.pad_links.items()}


def set_third_view(rig, eye, target, fov: float = 50.0) -> None:
    """Give this task its own third-view placement. Called from a task's load(): the rig rebuilds its
    cameras on every reset before load() runs, so the replacement holds for every episode."""
    rig.third_view = dict(eye=tuple(eye), target=tuple(target))
    rig.cameras["third"] = Camera(rig.c, rig.camera_hw, fov=fov, eye=eye, target=target)


class GraspHold:
    """Stops a grasped object's slow rotation in the soft pads: a weak fixed constraint to the TCP link,
    made once both pads press the object and removed when the gripper lets go. Its force limit
    (``max_force``) is far below the grip's friction capacity, so friction still carries the load.

    ``follow=True`` re-anchors its position every control step: it then holds only the object's
    orientation in the hand, never its position (the fingers centre the object, and it slides in the
    grasp under a large force); ``settle_steps`` waits for the grasp to settle before making it.

    Why: Bullet's contacts between box pads and a cylinder give almost no torsional or rocking
    resistance; a held tube swings freely in the grasp (measured: 10-15 degrees while the arm moves,
    and runaway with a tool-tilt servo).
    """

    def __init__(self, client, arm, body: int, max_force: float = 2.0, on_force: float = 3.0, off_force: float = 1.0,
                 settle_steps: int = 1, follow: bool = False):
        self.c, self.arm, self.body = client, arm, body
        self.max_force, self.on_force, self.off_force = max_force, on_force, off_force
        self.settle_steps, self.follow = settle_steps, follow
        self.cid = None
        self._firm = 0

    def pad_forces(self):
        c, arm = self.c, self.arm
        return [sum(cp[9] for cp in c.getContactPoints(arm.uid, self.body, linkIndexA=link))
                for link in arm.pad_links.values()]

    def _relative(self):
        c = self.c
        tp, tq = self.arm.tcp_pose()
        bp, bq = c.getBasePositionAndOrientation(self.body)
        inv_p, inv_q = c.invertTransform(tp.tolist(), tq.tolist())
        return c.multiplyTransforms(inv_p, inv_q, bp, bq)

    def update(self) -> None:
        """Call once per control step."""
        f = min(self.pad_forces())
        self._firm = self._firm + 1 if f >= self.on_force else 0
        if self.cid is None and self._firm >= self.settle_steps:
            c = self.c
            rel_p, rel_q = self._relative()
            self.cid = c.createConstraint(self.arm.uid, self.arm.tcp_link, self.body, -1, c.JOINT_FIXED,
                                          [0, 0, 0], rel_p, [0, 0, 0], rel_q, [0, 0, 0, 1])
            c.changeConstraint(self.cid, maxForce=self.max_force)
            self._anchor = rel_p  # the parent pivot: where the object was in the TCP frame
        elif self.cid is not None and f < self.off_force:
            self.release()
        elif self.cid is not None and self.follow:
            self._follow()

    def _follow(self) -> None:
        """Move the child pivot so that the constraint's position error is zero now: it holds only the
        object's orientation in the hand, never its position."""
        c = self.c
        tp, tq = self.arm.tcp_pose()
        anchor = c.multiplyTransforms(tp.tolist(), tq.tolist(), list(self._anchor), [0, 0, 0, 1])[0]
        bp, bq = c.getBasePositionAndOrientation(self.body)
        inv_p, inv_q = c.invertTransform(bp, bq)
        child = c.multiplyTransforms(inv_p, inv_q, anchor, [0, 0, 0, 1])[0]
        c.changeConstraint(self.cid, jointChildPivot=list(child), maxForce=self.max_force)

    def release(self) -> None:
        if self.cid is not None:
            self.c.removeConstraint(self.cid)
            self.cid = None

    @property
    def active(self) -> bool:
        return self.cid is not None
