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

    def __init__(self, arm, rng, speed: float = 0.2, noise: float = 0.0):
        self.arm, self.rng, self.speed, self.noise = arm, rng, speed, noise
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
        return self.arm.action_for(cmd, down_quat(yaw), opening)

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

    def press(self, start, yaw, force, f_target: float, descend: float = 0.03, max_steps: int = 160):
        """Descend from ``start`` until the measured force reaches the target, then settle on it."""
        self.target = np.asarray(start, dtype=np.float64).copy()
        self.target[2] += self.bias[2]
        self.pressing = True
        for _ in range(max_steps):
            f = force()
            if f >= 0.9 * f_target:
                break
            self.target[2] -= descend * DT if f < 0.2 else 0.004 * DT
            yield self._action(yaw, self.opening)
        for _ in range(6):
            self._regulate(force(), f_target)
            yield self._action(yaw, self.opening)

    def _regulate(self, f, f_target, gain: float = 0.00012):
        # integral force control: the board is ~0.7 mm/N, so 0.12 mm/N per step converges in a few steps
        self.target[2] += float(np.clip(gain * (f - f_target), -0.0008, 0.0008))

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
