"""Building blocks for scripted experts: a speed-limited TCP target, force-regulated pressing and wiping.

Experts are generators that yield one action per control step, so a plan reads top to bottom.
"""
from __future__ import annotations

import numpy as np

DT = 0.05  # s per control step at the default 20 Hz


def down_quat(yaw: float) -> np.ndarray:
    """Tool pointing down (π about y), then yaw about world z: the fingers close along the yawed y axis."""
    return _mul(np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]), np.array([0.0, 1.0, 0.0, 0.0]))


def _mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


class Mover:
    """Moves a commanded TCP target toward waypoints at a bounded speed and turns it into joint actions."""

    def __init__(self, arm, rng, speed: float = 0.2, noise: float = 0.0, force_gain: float = 0.00012):
        self.arm, self.rng, self.speed, self.noise = arm, rng, speed, noise
        self.force_gain = force_gain  # m of height per N of force error per control step (integral force control)
        self.target, _ = arm.tcp_pose()
        self.target = np.array(self.target)
        self.yaw = 0.0
        self.opening = arm.opening()
        # integral correction of the tracking error (IK residual, gravity sag, load): the arm is
        # position-controlled, so a steady offset would otherwise shift every waypoint by millimetres
        self.bias = np.zeros(3)
        self.pressing = False

    def _action(self, yaw, opening):
        self.yaw, self.opening = yaw, opening
        err = self.target - self.arm.tcp_pose()[0]
        self.bias = np.clip(self.bias + 0.15 * err, -0.03, 0.03)
        jitter = self.rng.normal(0, self.noise, 3) if self.noise > 0 else 0.0
        cmd = self.target + self.bias + jitter
        if self.pressing:
            cmd[2] = self.target[2]  # height is force-controlled while pressing: no position integral in z
        self.cmd = cmd  # the last commanded TCP position (a DART-style expert labels a shifted copy of it)
        return self.arm.action_for(cmd, self.tool_quat(yaw), opening)

    def tool_quat(self, yaw):
        return down_quat(yaw)

    def go(self, pos, yaw, opening, tol: float = 0.004, settle_max: int = 20, speed: float | None = None):
        if self.pressing:  # leaving a force-controlled phase: hand the height back to position control
            self.pressing = False
            self.target[2] -= self.bias[2]
        pos = np.asarray(pos, dtype=np.float64)
        step = (speed or self.speed) * DT
        n_yaw = int(np.ceil(abs(yaw - self.yaw) / 0.08))
        yaw0 = self.yaw
        while True:
            d = pos - self.target
            dist = np.linalg.norm(d)
            if dist <= step:
                self.target = pos.copy()
                break
            self.target = self.target + d / dist * step
            y = yaw if n_yaw == 0 else yaw0 + (yaw - yaw0) * min(1.0, 1.0 / max(n_yaw, 1))
            n_yaw = max(n_yaw - 1, 0)
            yaw0 = y
            yield self._action(y, opening)
        for _ in range(settle_max):
            yield self._action(yaw, opening)
            if np.linalg.norm(self.arm.tcp_pose()[0] - pos) < tol:
                break

    def hold(self, pos, yaw, opening, steps: int):
        self.target = np.asarray(pos, dtype=np.float64).copy()
        for _ in range(steps):
            yield self._action(yaw, opening)

    def press(self, start, yaw, force, f_target: float, descend: float = 0.03, max_steps: int = 160,
              fast: float | None = None, slow: float = 0.012):
        """Descend from ``start`` until the measured force reaches 90 % of the target, then return at once.

        No dwell at the target: the caller's next phase (the wipe) regulates the force while moving, and
        a dwell would be a pause the observation cannot time (whiteboard expert's docstring).

        ``fast`` (m): descend at ``descend`` for this far below ``start``, then at ``slow`` m/s until
        touch, so contact is made gently (at 3 cm/s the contact damping alone would exceed a few
        newtons). The switch hangs on the commanded height alone, which proprio shows, never on the
        hidden surface. None: ``descend`` until touch.
        """
        self.target = np.asarray(start, dtype=np.float64).copy()
        self.target[2] += self.bias[2]
        z0 = self.target[2]
        self.pressing = True
        for _ in range(max_steps):
            f = force()
            if f >= 0.9 * f_target:
                break
            if f >= 0.2:
                v = 0.004
            elif fast is not None and z0 - self.target[2] >= fast:
                v = slow
            else:
                v = descend
            self.target[2] -= v * DT
            yield self._action(yaw, self.opening)

    def _regulate(self, f, f_target):
        # integral force control: with a surface of c m/N, the error shrinks by force_gain / c per step
        self.target[2] += float(np.clip(self.force_gain * (f - f_target), -0.0008, 0.0008))

    def wipe(self, end, yaw, force, f_target: float, speed: float = 0.04):
        end = np.asarray(end, dtype=np.float64)
        step = speed * DT
        while True:
            d = end[:2] - self.target[:2]
            dist = np.linalg.norm(d)
            if dist <= step:
                break
            self.target[:2] += d / dist * step
            # the board's tilt is followed by force feedback alone, as a person would
            self._regulate(force(), f_target)
            yield self._action(yaw, self.opening)


# ---- helpers for the tube, bulb and pencil experts ------------------------------------------------
def quat_mul(a, b) -> np.ndarray:
    """Hamilton product of two xyzw quaternions (a then b in the body frame)."""
    return _mul(np.asarray(a, float), np.asarray(b, float))


def quat_between(u, v) -> np.ndarray:
    """The smallest rotation (xyzw) taking direction u onto direction v."""
    u = np.asarray(u, float) / np.linalg.norm(u)
    v = np.asarray(v, float) / np.linalg.norm(v)
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(np.dot(u, v))
    if s < 1e-9:
        return np.array([0.0, 0.0, 0.0, 1.0]) if c > 0 else np.array([1.0, 0.0, 0.0, 0.0])
    half = np.arctan2(s, c) / 2
    return np.concatenate([axis / s * np.sin(half), [np.cos(half)]])


def wrap_half_turn(angle: float) -> float:
    """An angle folded into (-π/2, π/2]: the gripper and a two-fold symmetric key look the same after π."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


def spiral_offsets(step: float, turns: int = 4, per_turn: int = 8):
    """xy offsets of an outward square-ish spiral (Archimedean, radius grows ``step`` per turn): the
    search pattern for a hole or a slot that the tool missed by less than a few millimetres."""
    out = []
    for k in range(1, turns * per_turn + 1):
        a = 2 * np.pi * k / per_turn
        r = step * k / per_turn
        out.append(np.array([r * np.cos(a), r * np.sin(a)]))
    return out


class TiltMover(Mover):
    """A Mover whose tool may be tilted away from straight down by a tool-frame rotation ``offset``
    (e.g. to hold a grasped object upright when it sits tilted in the hand)."""

    def __init__(self, arm, rng, speed: float = 0.2, noise: float = 0.0):
        super().__init__(arm, rng, speed, noise)
        self.offset = np.array([0.0, 0.0, 0.0, 1.0])

    def tool_quat(self, yaw):
        return _mul(down_quat(yaw), self.offset)

    def glide(self, pos, yaw, opening, speed: float | None = None, accel: float = 0.6, settle: int = 6):
        """Like go(), with a trapezoidal speed profile (accel in m/s²): a loosely held object does not
        swing in the grasp when the arm starts and stops. The yaw turns in proportion to the distance."""
        if self.pressing:
            self.pressing = False
            self.target[2] -= self.bias[2]
        pos = np.asarray(pos, dtype=np.float64)
        start, yaw0 = self.target.copy(), self.yaw
        dist = float(np.linalg.norm(pos - start))
        vmax = speed or self.speed
        s, v = 0.0, 0.0
        while s < dist - 1e-6:
            v = min(vmax, v + accel * DT, np.sqrt(max(2 * accel * (dist - s), 0.0)) + accel * DT / 2)
            s = min(dist, s + v * DT)
            self.target = start + (pos - start) * (s / dist)
            yield self._action(yaw0 + (yaw - yaw0) * (s / dist), opening)
        self.target = pos.copy()
        for _ in range(settle):
            yield self._action(yaw, opening)


def quat_slerp(q0, q1, t: float) -> np.ndarray:
    """Spherical interpolation between two xyzw quaternions (t in [0, 1])."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - t) * th) * q0 + np.sin(t * th) * q1) / np.sin(th)


def quat_conj(q) -> np.ndarray:
    """The inverse of a unit xyzw quaternion."""
    q = np.asarray(q, float)
    return np.array([-q[0], -q[1], -q[2], q[3]])


def quat_matrix(q) -> np.ndarray:
    """3x3 rotation matrix of a unit xyzw quaternion."""
    x, y, z, w = np.asarray(q, float)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def upright_offset(tcp_quat, axis_in_tcp, yaw: float, offset, gain: float, blocked: bool = False) -> np.ndarray:
    """A TiltMover offset that turns a held object's axis (measured in the TCP frame) to world +z,
    blended ``gain`` of the way from the current ``offset``. Run it every step: an object in a soft
    grasp creeps, and a one-off correction does not stay right.

    ``blocked``: the object is held by its surroundings (a pencil tip in a hole), so the tool may lag
    the command; then correct from the measured tool orientation (no wind-up), keeping the commanded yaw.
    """
    world_axis = quat_matrix(tcp_quat) @ np.asarray(axis_in_tcp, float)
    tilt_fix = quat_between(world_axis, [0.0, 0.0, 1.0])
    if blocked:
        measured = np.asarray(tcp_quat, float)
        y_axis = quat_matrix(measured)[:, 1]  # the tool's y axis is the yawed world y
        dyaw = yaw - (np.arctan2(y_axis[1], y_axis[0]) - np.pi / 2)
        unyaw = np.array([0.0, 0.0, np.sin(dyaw / 2), np.cos(dyaw / 2)])
        goal = _mul(quat_conj(down_quat(yaw)), _mul(unyaw, _mul(tilt_fix, measured)))
    else:
        # the smallest rotation to vertical turns about a horizontal axis: applied to the commanded (not
        # the measured) orientation, it corrects the tilt and leaves the yaw where it was commanded
        goal = _mul(quat_conj(down_quat(yaw)), _mul(tilt_fix, _mul(down_quat(yaw), offset)))
    return quat_slerp(offset, goal, gain)
