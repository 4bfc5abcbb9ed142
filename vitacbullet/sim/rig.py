"""The rig: a physics client, one or two arms with gel-pad grippers, RGB cameras and tactile sensors.

One control step = ``physics_hz / control_hz`` physics steps with the motors holding the action.
Naming: one arm gives cameras ``third``/``wrist`` and pads ``left``/``right`` (the two fingers). Two arms
(a 14-D action, as the paper's bimanual Agilex) give ``wrist_left``/``wrist_right`` and pads
``left_left``, ``left_right``, ``right_left``, ``right_right`` (arm side, then finger).
"""
from __future__ import annotations

import numpy as np

from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import ACTION_PER_ARM, CAMERA_HW, SENSOR_KINDS, TACTILE_HW
from vitacbullet.sim.camera import Camera
from vitacbullet.sim.client import close_client, make_client
from vitacbullet.sim.lighting import LightingState
from vitacbullet.sim.robot import Arm

THIRD_VIEW = dict(eye=(0.80, 0.36, 0.36), target=(0.36, -0.04, 0.04))
# bimanual arms face each other across the table centre line
ARM_BASES_2 = [((0.0, 0.35, 0.0), 0.0), ((0.0, -0.35, 0.0), 0.0)]


class Rig:
    def __init__(self, num_arms: int = 1, physics_hz: float = 240.0, control_hz: float = 20.0,
                 camera_hw=CAMERA_HW, tactile_hw=TACTILE_HW, sensor: str = "dense", third_view=None):
        check_choice("number of arms", num_arms, (1, 2))
        check_choice("sensor kind", sensor, SENSOR_KINDS)
        substeps = physics_hz / control_hz
        if control_hz <= 0 or physics_hz <= 0 or abs(substeps - round(substeps)) > 1e-9:
            raise VitacError(f"physics_hz ({physics_hz}) must be a positive multiple of control_hz ({control_hz})")
        from vitacbullet.tactile import GelSensor  # imported here: the sensor module is heavier than the rig

        self.physics_hz, self.control_hz, self.substeps = physics_hz, control_hz, int(round(substeps))
        self.dt = 1.0 / control_hz
        self.num_arms, self.camera_hw, self.tactile_hw, self.sensor = num_arms, camera_hw, tactile_hw, sensor
        self.third_view = dict(THIRD_VIEW, **(third_view or {}))
        self._GelSensor = GelSensor
        self.c = make_client(physics_hz)
        self.build()

    def build(self, loaders=()) -> None:
        """(Re)create the world from scratch, then run ``loaders`` (e.g. a task's ``load``).

        Resetting the whole simulation on every episode is what makes an episode depend only on its
        seed: restoreState() keeps contact caches and solver warm starts from earlier episodes, which
        made the first episode after construction differ from later ones with the same seed.
        """
        c = self.c
        c.resetSimulation()
        c.setTimeStep(1.0 / self.physics_hz)
        c.setGravity(0, 0, -9.81)
        c.setPhysicsEngineParameter(numSolverIterations=50, deterministicOverlappingPairs=1)
        self.table = self._make_table()
        bases = [((0.0, 0.0, 0.0), 0.0)] if self.num_arms == 1 else ARM_BASES_2
        self.arms = [Arm(c, pos, yaw) for pos, yaw in bases]
        sides = [""] if self.num_arms == 1 else ["left_", "right_"]
        tv = self.third_view
        self.cameras = {"third": Camera(c, self.camera_hw, fov=50.0, eye=tv["eye"], target=tv["target"])}
        old_sensors = getattr(self, "sensors", {})
        self.sensors = {}
        for side, arm in zip(sides, self.arms):
            wrist = "wrist" if self.num_arms == 1 else f"wrist_{side[:-1]}"
            self.cameras[wrist] = Camera(c, self.camera_hw, fov=75.0, near=0.01, body=arm.uid,
                                         link=arm.wrist_camera_link)
            for finger, link in arm.pad_links.items():
                name = f"{side}{finger}"
                s = old_sensors.get(name) or self._GelSensor(kind=self.sensor, hw=self.tactile_hw)
                s.attach(c, arm.uid, link)
                self.sensors[name] = s
        self.action_low = np.concatenate([a.action_low for a in self.arms])
        self.action_high = np.concatenate([a.action_high for a in self.arms])
        self.physics_hooks = []  # callables run after every physics step (task bookkeeping)
        for load in loaders:
            load(self)

    def _make_table(self) -> int:
        col = self.c.createCollisionShape(self.c.GEOM_BOX, halfExtents=[0.5, 0.6, 0.02])
        vis = self.c.createVisualShape(self.c.GEOM_BOX, halfExtents=[0.5, 0.6, 0.02], rgbaColor=[0.45, 0.33, 0.22, 1])
        return self.c.createMultiBody(0, col, vis, basePosition=[0.35, 0.0, -0.02])

    @property
    def action_dim(self) -> int:
        return ACTION_PER_ARM * len(self.arms)

    def check_action(self, action) -> np.ndarray:
        """Validate an action: wrong shape or NaN is an error; out-of-range values are clipped (documented)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.action_dim,):
            raise VitacError(f"action has shape {a.shape}; this rig expects ({self.action_dim},): "
                             f"{ACTION_PER_ARM} values per arm (6 joint targets in rad, gripper opening in m)")
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise VitacError(f"action contains NaN or inf at indices {bad}; check the policy's output")
        return np.clip(a, self.action_low, self.action_high)

    def reset_robot(self) -> None:
        for arm in self.arms:
            arm.reset()

    def reset_sensors(self, rng: np.random.Generator) -> None:
        for s in self.sensors.values():
            s.reset(rng)

    def step(self, action) -> None:
        a = self.check_action(action)
        for i, arm in enumerate(self.arms):
            arm.begin_action(a[i * ACTION_PER_ARM:(i + 1) * ACTION_PER_ARM])
        for k in range(self.substeps):
            for arm in self.arms:
                arm.apply_ramp((k + 1) / self.substeps)
            self.c.stepSimulation()
            for hook in self.physics_hooks:
                hook()
            for s in self.sensors.values():  # stick/slip memory follows the physics, not the frame rate
                s.update()

    def proprio(self) -> np.ndarray:
        return np.concatenate([a.proprio() for a in self.arms])

    def render(self, lighting: LightingState) -> dict:
        return {name: cam.render(lighting, name) for name, cam in self.cameras.items()}

    def read_tactile(self) -> dict:
        return {name: s.read() for name, s in self.sensors.items()}

    def close(self) -> None:
        close_client(self.c)
        self.c = None
