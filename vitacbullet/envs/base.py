"""The gymnasium env: a task on the rig, with cameras, tactile pads and lighting randomization.

Observations follow the key schema (vitacbullet.schema) as a nested Dict:
``{"pixels": {cam: uint8 H×W×3}, "tactile": {pad: uint8 h×w×3}, "proprio": float32 P}``.
Ground truth goes to ``info`` only: ``info["stage"]``, ``info["success"]``, ``info["failure"]`` and
``info["privileged"]`` (forces, contact state, marker displacement, object poses and, with
``expert=True``, the scripted expert's next action as ``expert_action`` and whether it is a label to
imitate as ``expert_action_valid``).
"""
from __future__ import annotations

import inspect

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import (ACTION_PER_ARM, ARM_DOF, CAMERA_HW, LIGHTING_MODES, SENSOR_KINDS, TACTILE_HW,
                                VARIATIONS)
from vitacbullet.sim.lighting import sample_lighting
from vitacbullet.sim.rig import Rig
from vitacbullet.tasks import make_task, task_class

RESET_OPTIONS = ("lighting", "variation")


def check_action_noise(action_noise) -> float:
    """The DART noise std (rad) as a float; anything but a finite value >= 0 is a VitacError."""
    if not np.isfinite(action_noise) or action_noise < 0:
        raise VitacError(f"action_noise must be a finite std in rad >= 0, got {action_noise!r}")
    return float(action_noise)


def check_expert_options(task: str, options) -> dict:
    """A task's own expert settings (``vitacbullet demos --expert-option NAME=VALUE``): each must be one
    of the task's ``expert_options`` and a number in its range, else a clear error."""
    return _check_options(task, options, task_class(task).expert_options, "expert", "expert option")


def check_scene_options(task: str, options) -> dict:
    """A task's own scene settings (``vitacbullet eval --scene-option NAME=VALUE``), checked like the
    expert's options against the task's ``scene_options``."""
    return _check_options(task, options, task_class(task).scene_options, "scene", "scene option")


def _check_options(task: str, options, known: dict, owner: str, what: str) -> dict:
    options = dict(options or {})
    for name, value in options.items():
        if name not in known:
            raise VitacError(f"{task}'s {owner} has no option {name!r}; "
                             + (f"choose from {', '.join(known)}" if known else "it takes none"))
        lo, hi = known[name]
        whole = isinstance(lo, int) and isinstance(hi, int)  # a switch or a count
        if (isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi
                or (whole and value != int(value))):
            kind = "an integer" if whole else "a number"
            raise VitacError(f"{what} {name} must be {kind} in [{lo}, {hi}], got {value!r}")
    return {k: float(v) for k, v in options.items()}


class VitacEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, task: str = "whiteboard_erasing", lighting: str = "none", variation: str = "none",
                 camera_hw=CAMERA_HW, tactile_hw=TACTILE_HW, control_hz: float = 20.0, physics_hz: float = 240.0,
                 max_steps: int | None = None, sensor: str | None = None, expert: bool | str = False,
                 render_mode: str | None = "rgb_array", action_noise: float = 0.0,
                 expert_options: dict | None = None, after_success: int = 0, scene_options: dict | None = None):
        check_choice("lighting mode", lighting, LIGHTING_MODES)
        check_choice("variation", variation, VARIATIONS)
        if sensor is not None:
            check_choice("sensor kind", sensor, SENSOR_KINDS)
        if render_mode not in (None, "rgb_array"):
            raise VitacError(f"unknown render_mode {render_mode!r}; choose 'rgb_array' or None")
        self.task = make_task(task)
        if expert not in (True, False, "blind"):
            raise VitacError(f"expert must be True, False or 'blind', got {expert!r}")
        if expert == "blind" and "blind" not in inspect.signature(self.task.expert).parameters:
            raise VitacError(f"{task} has no touch-blind expert (its expert() takes no 'blind'); drop 'blind'")
        self.expert_options = check_expert_options(task, expert_options)
        self.scene_options = check_scene_options(task, scene_options)
        self.task.scene = dict(self.scene_options)
        self.lighting_mode, self.variation, self.expert_on = lighting, variation, expert
        self.render_mode = render_mode
        self.action_noise = check_action_noise(action_noise)
        # control steps an episode goes on once it has succeeded (demos: the task's demo_after_success, so
        # the demos do not end mid-motion); a failure in them still fails it, and evaluation keeps 0
        if isinstance(after_success, bool) or not isinstance(after_success, int) or after_success < 0:
            raise VitacError(f"after_success must be a whole number of control steps >= 0, got {after_success!r}")
        self.after_success = after_success
        self.max_steps = int(max_steps or self.task.max_steps)
        self.rig = Rig(num_arms=self.task.num_arms, physics_hz=physics_hz, control_hz=control_hz,
                       camera_hw=camera_hw, tactile_hw=tactile_hw, sensor=sensor or self.task.sensor)
        self.task.load(self.rig)
        h, w = camera_hw
        th, tw = tactile_hw
        self.observation_space = spaces.Dict({
            "pixels": spaces.Dict({cam: spaces.Box(0, 255, (h, w, 3), np.uint8) for cam in self.rig.cameras}),
            "tactile": spaces.Dict({pad: spaces.Box(0, 255, (th, tw, 3), np.uint8) for pad in self.rig.sensors}),
            "proprio": spaces.Box(-np.inf, np.inf, (len(self.rig.arms) * 14,), np.float32),
        })
        self.action_space = spaces.Box(self.rig.action_low, self.rig.action_high, dtype=np.float32)
        self._frame = None
        self._t = 0
        self._expert = None

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = dict(options or {})
        for k in options:
            check_choice("reset option", k, RESET_OPTIONS)
        lighting = options.get("lighting", self.lighting_mode)
        variation = options.get("variation", self.variation)
        check_choice("lighting mode", lighting, LIGHTING_MODES)
        check_choice("variation", variation, VARIATIONS)
        # independent streams per concern: the lighting mode must not change object placement or the
        # sensor's pattern, so every method and lighting condition sees the same initial states per seed
        rng_task, rng_light, rng_sensor, rng_expert = self.np_random.spawn(4)
        self.rig.build(loaders=(self.task.load,))
        self.rig.reset_robot()
        self.task.initialize_episode(rng_task, variation)
        for _ in range(int(0.25 * self.rig.physics_hz)):  # let objects settle before the first frame
            self.rig.c.stepSimulation()
        self.lighting = sample_lighting(lighting, rng_light, cameras=tuple(self.rig.cameras))
        self.rig.reset_sensors(rng_sensor)
        self._t = 0
        self._success_at = None
        blind = {"blind": True} if self.expert_on == "blind" else {}
        self._expert = self.task.expert(rng_expert, **blind, **self.expert_options) if self.expert_on else None
        if self.action_noise > 0:  # its own stream, spawned only when used: noise-free episodes are unchanged
            self._noise_rng, = self.np_random.spawn(1)
            self._noise = np.zeros(len(self.rig.arms) * ARM_DOF)
        obs, tactile = self._observe()
        return obs, self._info(self.task.evaluate(), tactile)

    def step(self, action):
        executed = getattr(self._expert, "executed", None)
        if executed is not None:  # an expert's own DART-style perturbation; the collector keeps the label
            action = executed(self.rig.check_action(action))
        if self.action_noise > 0:
            action = self._perturb(action)
        self.rig.step(action)
        self.task.after_control_step()
        self._t += 1
        obs, tactile = self._observe()
        ev = self.task.evaluate()
        reward = float(np.mean([ev["stages"][s] for s in self.task.stages]))
        if ev["success"] and self._success_at is None:
            self._success_at = self._t
        past = self._success_at is not None and (self._t - self._success_at >= self.after_success
                                                 or self._t >= self.max_steps)
        terminated = bool((ev["success"] and past) or ev["failure"] is not None)
        truncated = bool(not terminated and self._t >= self.max_steps)
        if truncated and ev["failure"] is None:
            ev = dict(ev, failure="timeout")
        return obs, reward, terminated, truncated, self._info(ev, tactile)

    # DART-style noise injection (Laskey et al. 2017) for recording demos: the executed joint targets
    # drift by temporally correlated noise (AR(1), correlation 0.9 per step, stationary std
    # ``action_noise`` rad; grippers untouched) while the dataset keeps the action that was asked for.
    # The expert plans from the perturbed state, so its next labels show how to recover: the states a
    # learned policy drifts into are then covered by the demonstrations.
    NOISE_RHO = 0.9

    def _perturb(self, action):
        rho = self.NOISE_RHO
        eps = self._noise_rng.normal(0.0, self.action_noise, self._noise.shape)
        self._noise = rho * self._noise + np.sqrt(1 - rho ** 2) * eps
        a = self.rig.check_action(action).copy()  # shape/NaN errors first, as without noise
        for i in range(len(self.rig.arms)):
            a[i * ACTION_PER_ARM:i * ACTION_PER_ARM + ARM_DOF] += self._noise[i * ARM_DOF:(i + 1) * ARM_DOF]
        return a

    def _observe(self):
        t = self._t * self.rig.dt
        pixels = self.rig.render(self.lighting.at(t))
        tactile = self.rig.read_tactile()
        self._frame = pixels["third"]
        obs = {"pixels": pixels, "tactile": {k: v["rgb"] for k, v in tactile.items()},
               "proprio": self.rig.proprio()}
        return obs, tactile

    def _info(self, ev, tactile) -> dict:
        priv = dict(self.task.privileged())
        for pad, out in tactile.items():
            priv[f"normal_force_{pad}"] = np.float32(out["normal_force"])
            priv[f"shear_force_{pad}"] = np.asarray(out["shear_force"], np.float32)
            priv[f"contact_{pad}"] = bool(out["contact"])
            priv[f"marker_disp_{pad}"] = np.asarray(out["marker_disp"], np.float32)
        if self._expert is not None:
            priv["expert_action"] = np.asarray(self._expert(), np.float32)
            # False where the expert stages an error for the demos to recover from: not a training label
            priv["expert_action_valid"] = bool(getattr(self._expert, "action_valid", True))
        return {"stage": dict(ev["stages"]), "success": bool(ev["success"]), "failure": ev["failure"] or "",
                "privileged": priv}

    def render(self):
        return None if self._frame is None else self._frame.copy()

    def close(self):
        if getattr(self, "rig", None) is not None:
            self.rig.close()
            self.rig = None
