"""Whiteboard erasing (paper §4.1, dense sensor): grasp an eraser, then wipe two ink regions on a board.

Why these numbers (measured with ``python -m vitacbullet.diagnostics.expert_tolerance`` and the
touch-blind expert; docs/tasks.md "Why the whiteboard is as it is"): revision 2's force-feedback expert
completes 20 of 20 episodes at 0 and 4 mrad of joint noise (a learned policy's error is ~4 mrad), the
touch-blind expert 3 of 20, so erasing success is decided by sensing, not by luck.
"""
from __future__ import annotations

import numpy as np

from vitacbullet.tasks.base import Task, register_task
from vitacbullet.tasks.expert_utils import Mover
from vitacbullet.tasks.scene_utils import pose_in_frame

F_MIN, F_MAX = 1.0, 6.0  # N, the erasing window
F_DAMAGE = 10.0  # N: a control step's mean force above this fails the episode ("excessive force")
BOARD_HALF = (0.12, 0.16, 0.01)
BOARD_XY = (0.42, 0.03)
HEIGHT_RANGE, TILT_RANGE_DEG = 0.008, 2.5  # board height (± m) and tilt about x and y (± degrees) per episode
# contact stiffness N/m and damping N·s/m per contact point of the board ("felt"); a resting eraser has
# four contact points, so the felt gives ~1 N/mm, and damping that adds < 0.5 N at 1 cm/s
BOARD_K, BOARD_DAMP = 250.0, 12.5
FORCE_GAIN = 0.0004  # the expert's integral force-control gain, m per N per control step
ERASER_HALF = (0.035, 0.0175, 0.0175)
ERASER_XY = (0.30, -0.20)
CELL = 0.018  # ink cell size, m
REGIONS = ((-0.03, -0.07), (0.035, 0.075))  # region centres in the board frame
GRID = 3  # cells per side of a region
DWELL_STEPS = 2  # control steps a cell must spend under the eraser inside the window
INK = (0.08, 0.1, 0.45, 1.0)
BOARD_RGBA = (0.95, 0.95, 0.97, 1.0)


@register_task(env_id="vitacbullet/WhiteboardErasing-v0", default_demos=50,
               stage_labels={"grasp_eraser": "Grasp Eraser", "first_erase": "First Erase",
                             "second_erase": "Second Erase", "whole_task": "Whole Task"})
class WhiteboardErasing(Task):
    """**Description**: pick up the eraser lying on the table and wipe both ink regions (GRID x GRID cells
    each) off a whiteboard. An ink cell is removed only while the eraser passes over it for DWELL_STEPS
    control steps with a normal force inside [F_MIN, F_MAX]. Why touch matters: the board's height and
    tilt vary below what the 64-px cpu-preset cameras resolve (a third-view pixel spans about 9 mm at the
    board), and the board is the soft side of the contact (the eraser's felt, about 1 mm per newton), so
    the erasing window is ~5 mm deep and a touch-blind press to the nominal height misses it on most boards.

    **Randomizations**:
    - the board's height by ±HEIGHT_RANGE (8 mm; scene option ``board_height_mm``) and its tilt about x and y by ±TILT_RANGE_DEG (2.5°);
    - the eraser's position by ±15 mm and its yaw by ±0.25 rad;
    - variation "object": the eraser's colour and the ink's colour.

    **Success**: both regions erased ("second_erase") with no failure ("whole_task"). Stages, in order:
    "grasp_eraser" (both pads on the eraser, lifted 2 cm), "first_erase", "second_erase".
    Failures: "excessive force" (a control step's mean board force above F_DAMAGE), "dropped eraser"
    (after the grasp, neither held nor on the board, back at table height).
    """

    name = "whiteboard_erasing"
    sensor = "dense"
    stages = ("grasp_eraser", "first_erase", "second_erase", "whole_task")
    failures = ("excessive force", "dropped eraser")
    max_steps = 480
    # 2: the expert's decisions became observable (nominal-board plan, a press that slows at a commanded
    # height, re-wipes over visible ink) and the demos go on past success
    revision = 2
    demo_after_success = 10
    demo_action_noise = 0.004  # 20 / 20 at 4 mrad (docs/tasks.md, revision 2)
    # the board-height spread (± mm) for the touch-dependence study (diagnostics.touch_dependence); unset:
    # HEIGHT_RANGE. The same random draws at every spread, so only the height's scale changes
    scene_options = {"board_height_mm": (0.0, 12.0)}
    # changes the demos, not the scene, so the revision stays; at 0 the expert is revision 2's, draw for draw
    expert_options = {"return_share": (0.0, 1.0), "light_share": (0.0, 1.0)}

    recovery_kind = "pressed above the erasing window (F_MAX) and came back into it"

    @classmethod
    def recovery_frames(cls, privileged: dict, stages: dict):
        return privileged["board_force"] > F_MAX

    def load(self, rig) -> None:
        self.rig, c = rig, rig.c
        self.arm = rig.arms[0]
        col = c.createCollisionShape(c.GEOM_BOX, halfExtents=BOARD_HALF)
        vis = c.createVisualShape(c.GEOM_BOX, halfExtents=BOARD_HALF, rgbaColor=BOARD_RGBA)
        self.board = c.createMultiBody(0, col, vis, basePosition=[*BOARD_XY, BOARD_HALF[2]])
        c.changeDynamics(self.board, -1, contactStiffness=BOARD_K, contactDamping=BOARD_DAMP, lateralFriction=0.4)
        col = c.createCollisionShape(c.GEOM_BOX, halfExtents=ERASER_HALF)
        self.eraser_vis = c.createVisualShape(c.GEOM_BOX, halfExtents=ERASER_HALF, rgbaColor=[0.1, 0.3, 0.8, 1])
        self.eraser = c.createMultiBody(0.06, col, self.eraser_vis, basePosition=[*ERASER_XY, ERASER_HALF[2]])
        c.changeDynamics(self.eraser, -1, lateralFriction=1.0)
        # ink cells: visual-only thin boxes, recoloured to the board colour when erased
        vis = c.createVisualShape(c.GEOM_BOX, halfExtents=[CELL / 2, CELL / 2, 0.0004], rgbaColor=INK)
        self.cells, self.cell_region, self.cell_local = [], [], []
        for r, (rx, ry) in enumerate(REGIONS):
            for i in range(GRID):
                for j in range(GRID):
                    local = np.array([rx + (i - (GRID - 1) / 2) * CELL, ry + (j - (GRID - 1) / 2) * CELL])
                    self.cells.append(c.createMultiBody(0, -1, vis, basePosition=[0, 0, -1]))
                    self.cell_region.append(r)
                    self.cell_local.append(local)
        self.cell_region = np.array(self.cell_region)
        self.cell_local = np.array(self.cell_local)
        rig.physics_hooks.append(self.after_physics_step)

    # ---- episode ---------------------------------------------------------------------------
    def initialize_episode(self, rng, variation: str) -> None:
        c = self.rig.c
        spread = self.scene["board_height_mm"] / 1000 if "board_height_mm" in self.scene else HEIGHT_RANGE
        self.dz = float(rng.uniform(-spread, spread))
        self.tilt = rng.uniform(-np.radians(TILT_RANGE_DEG), np.radians(TILT_RANGE_DEG), size=2)
        self.board_pos = np.array([*BOARD_XY, BOARD_HALF[2] + self.dz])
        self.board_quat = np.array(c.getQuaternionFromEuler([self.tilt[0], self.tilt[1], 0.0]))
        c.resetBasePositionAndOrientation(self.board, self.board_pos.tolist(), self.board_quat.tolist())
        exy = np.array(ERASER_XY) + rng.uniform(-0.015, 0.015, size=2)
        self.eraser_yaw = float(rng.uniform(-0.25, 0.25))
        c.resetBasePositionAndOrientation(self.eraser, [*exy, ERASER_HALF[2] + 1e-4],
                                          c.getQuaternionFromEuler([0, 0, self.eraser_yaw]))
        c.resetBaseVelocity(self.eraser, [0, 0, 0], [0, 0, 0])
        eraser_rgba, ink = [0.1, 0.3, 0.8, 1], INK
        if variation == "object":  # the paper's: eraser colour and ink appearance change
            eraser_rgba = [*rng.uniform(0.05, 0.95, 3), 1]
            ink = [*rng.uniform(0.0, 0.6, 3), 1]
        c.changeVisualShape(self.eraser, -1, rgbaColor=eraser_rgba)
        self.ink_rgba = ink
        rot = np.array(c.getMatrixFromQuaternion(self.board_quat.tolist())).reshape(3, 3)
        for body, local in zip(self.cells, self.cell_local):
            p = self.board_pos + rot @ np.array([local[0], local[1], BOARD_HALF[2] + 0.0005])
            c.resetBasePositionAndOrientation(body, p.tolist(), self.board_quat.tolist())
            c.changeVisualShape(body, -1, rgbaColor=ink)
        self.dwell = np.zeros(len(self.cells), dtype=np.int64)
        self.erased = np.zeros(len(self.cells), dtype=bool)
        self.force_sum, self.force_n, self.force = 0.0, 0, 0.0
        self.max_force = 0.0
        self.failure = None
        self._stage_state = {}

    # ---- physics bookkeeping ----------------------------------------------------------------
    def board_force(self) -> float:
        return float(sum(cp[9] for cp in self.rig.c.getContactPoints(self.eraser, self.board)))

    def after_physics_step(self) -> None:
        self.force_sum += self.board_force()
        self.force_n += 1

    def after_control_step(self) -> None:
        # the control-step mean force decides erasing and failure: robust to single-substep spikes
        self.force = self.force_sum / max(self.force_n, 1)
        self.force_sum, self.force_n = 0.0, 0
        self.max_force = max(self.max_force, self.force)
        if self.force > F_DAMAGE and self.failure is None:
            self.failure = "excessive force"
        if F_MIN <= self.force <= F_MAX:
            under = self._cells_under_eraser()
            self.dwell[under] += 1
            newly = under & ~self.erased & (self.dwell >= DWELL_STEPS)
            for k in np.flatnonzero(newly):
                self.rig.c.changeVisualShape(self.cells[k], -1, rgbaColor=BOARD_RGBA)
            self.erased |= newly
        if self.failure is None and self._stage_state.get("grasp_eraser") and self._eraser_dropped():
            self.failure = "dropped eraser"

    def _eraser_pose_in_board(self):
        c = self.rig.c
        lp, lq = pose_in_frame(c, self.board_pos, self.board_quat, *c.getBasePositionAndOrientation(self.eraser))
        return lp, c.getEulerFromQuaternion(lq.tolist())[2]

    def _cells_under_eraser(self) -> np.ndarray:
        lp, yaw = self._eraser_pose_in_board()
        d = self.cell_local - lp[:2]
        cs, sn = np.cos(-yaw), np.sin(-yaw)
        local = np.stack([cs * d[:, 0] - sn * d[:, 1], sn * d[:, 0] + cs * d[:, 1]], -1)
        margin = 0.002
        return (np.abs(local[:, 0]) <= ERASER_HALF[0] - margin) & (np.abs(local[:, 1]) <= ERASER_HALF[1] - margin)

    def _pad_contacts(self) -> dict:
        c, arm = self.rig.c, self.arm
        return {pad: len(c.getContactPoints(arm.uid, self.eraser, linkIndexA=link)) > 0
                for pad, link in arm.pad_links.items()}

    def _eraser_dropped(self) -> bool:
        z = self.rig.c.getBasePositionAndOrientation(self.eraser)[0][2]
        on_board = len(self.rig.c.getContactPoints(self.eraser, self.board)) > 0
        held = any(self._pad_contacts().values())
        return not held and not on_board and z < ERASER_HALF[2] + 0.005

    # ---- evaluation ------------------------------------------------------------------------
    def evaluate(self) -> dict:
        z = self.rig.c.getBasePositionAndOrientation(self.eraser)[0][2]
        pads = self._pad_contacts()
        done_regions = [bool(self.erased[self.cell_region == r].all()) for r in range(len(REGIONS))]
        flags = {
            "grasp_eraser": all(pads.values()) and z > ERASER_HALF[2] + 0.02,
            "first_erase": sum(done_regions) >= 1,
            "second_erase": sum(done_regions) >= 2,
        }
        stages = self._latch(flags)
        stages["whole_task"] = stages["second_erase"] and self.failure is None
        return {"stages": stages, "success": stages["whole_task"], "failure": self.failure}

    def privileged(self) -> dict:
        c = self.rig.c
        pos, quat = c.getBasePositionAndOrientation(self.eraser)
        return {"board_force": np.float32(self.force), "max_board_force": np.float32(self.max_force),
                "eraser_pose": np.array([*pos, *quat], np.float32),
                "board_pose": np.concatenate([self.board_pos, self.board_quat]).astype(np.float32),
                "erased_fraction": np.float32(self.erased.mean()),
                # per region (in REGIONS order, the expert's): does a failure leave a cell or a region?
                **{f"erased_region_{r + 1}": np.float32(self.erased[self.cell_region == r].mean())
                   for r in range(len(REGIONS))}}

    # ---- scripted expert ---------------------------------------------------------------------
    def expert(self, rng, return_share: float = 0.0, light_share: float = 0.0, blind: bool = False):
        """The demonstrator; ``blind=True`` is the touch-blind probe (``expert_tolerance --blind``).

        ``return_share``: the share of episodes (drawn per episode) in which the expert leaves the first
        region after one stroke, with a row of ink on it, wipes the second region, and then comes back to
        wipe what it sees left on the first. The policies' commonest loss is that state, a region left
        with ink (``diagnostics.wipe_forces``), which the default expert never reaches, so its demos never
        show the way back. The leaving itself is staged, not taught: its actions carry ``action_valid =
        False``, which the dataset keeps and training masks out of the loss, so the demos show the way back
        from that state without also showing the way into it as something to do.

        ``light_share``: the share of episodes (drawn per episode) in which one of the four strokes (drawn)
        presses too lightly, below F_MIN, so the row it wipes keeps its ink, and the expert wipes again
        what it sees left before it leaves the region. Pressing below the window is the policies' other
        loss (``diagnostics.wipe_forces``); the default demos never need a re-wipe. DART-style, the light
        press and wipe are what the env runs (``executed``), while their labels press deeper, by as much
        as the felt needs for the target force: the demos show the states of a light wipe labelled with
        the way out of it, and then the re-wipe of what it left."""
        return _EraserExpert(self, rng, blind, return_share, light_share)


FELT_CONTACT_POINTS = 4  # a flat press of the eraser's box on the board; the blind expert assumes the
# nominal felt stiffness FELT_CONTACT_POINTS * BOARD_K, read when used so a --constant override applies
APPROACH = 0.04  # m: a press starts this far above the nominal board surface at the stroke's start
# m: the highest any stroke point of a randomized board can rise above the nominal surface (height, plus
# tilt about x and y over the strokes' farthest reach); the press slows this far (+2 mm) above nominal
SURFACE_RISE = HEIGHT_RANGE + np.sin(np.radians(TILT_RANGE_DEG)) * (0.08 + 0.105)
REWIPES = 3  # extra strokes per region while any of its ink is still visible
CONTACT_N = 0.05  # N: the eraser touches the board
LIGHT_LABEL_DEPTH = 0.003  # m: the most a light stroke's label presses deeper than its executed command


class _EraserExpert:
    """Grasp, lift, then for each region: press to a target force and wipe two strokes with force
    feedback, and wipe again over any ink still visible. Every decision hangs on what a policy observes:
    the plan's heights are the nominal board's (the true height and tilt are below what the cameras
    resolve), the press slows at a fixed commanded height (proprio) and stops at a force (touch), the
    tilt is followed by force feedback, and a re-wipe is made where ink is left (the cameras).

    ``blind``: the same plan without touch: it regulates a force it imagines from its depth below the
    nominal surface, as a policy that saw the nominal board in every demonstration but cannot feel would.
    """

    def __init__(self, task: WhiteboardErasing, rng, blind: bool = False, return_share: float = 0.0,
                 light_share: float = 0.0):
        self.t, self.rng, self.blind = task, rng, blind
        self.f_target = float(rng.uniform(2.6, 4.0))
        self.speed = float(rng.uniform(0.8, 1.2))
        self.mover = Mover(task.arm, rng, speed=0.22 * self.speed, force_gain=FORCE_GAIN)
        # drawn only when asked for, so that at 0 every later draw is revision 2's
        self.leave_first = return_share > 0 and float(rng.uniform()) < return_share
        self.light = None  # (region, stroke) pressed below the window, at force f_light
        if light_share > 0 and float(rng.uniform()) < light_share:
            self.light = (int(rng.integers(len(REGIONS))), int(rng.integers(2)))
            self.f_light = float(rng.uniform(0.25, 0.5))
            self.executed = self._executed  # only then: the env's default path stays as it was
        self._light_action = None  # while a light stroke runs: the action executed in place of the label
        self.action_valid = True  # False while the expert stages an error (the early leaving): not a label
        self.plan = self._plan()

    def _force(self) -> float:
        if not self.blind:
            return self.t.force
        z = self.t.rig.c.getBasePositionAndOrientation(self.t.eraser)[0][2]
        depth = 2 * BOARD_HALF[2] - (z - ERASER_HALF[2])  # below the nominal surface
        return FELT_CONTACT_POINTS * BOARD_K * max(0.0, depth)

    @staticmethod
    def _board_point(local_xy, height):
        """A point ``height`` above the nominal (untilted, unshifted) board surface."""
        return np.array([BOARD_XY[0] + local_xy[0], BOARD_XY[1] + local_xy[1], 2 * BOARD_HALF[2] + height])

    def _stroke(self, x0, x1, y, staged: bool = False, light: bool = False):
        """One pressed stroke; ``staged``: its approach is the early leaving (a staged error, see
        ``action_valid``); ``light``: its press and wipe run below the window, labelled deeper (``_dart``)."""
        above = self._board_point((x0, y), APPROACH)
        f = self.f_light if light else self.f_target
        self.action_valid = not staged
        yield from self.mover.go(above, 0.0, 0.0, settle_max=0)
        self.action_valid = True
        press = self.mover.press(above, 0.0, self._force, f, fast=APPROACH - SURFACE_RISE - 0.002)
        wipe = self.mover.wipe(self._board_point((x1, y), 0.0), 0.0, self._force, f, speed=0.06 * self.speed)
        for phase in (press, wipe):
            yield from (self._dart(phase) if light else phase)
        yield from self.mover.go(self.mover.target + np.array([0, 0, 0.04]), 0.0, 0.0, settle_max=0)

    def _dart(self, phase):
        """Run ``phase`` (a light press or wipe) as the executed actions; label each with the same command
        as much deeper as the felt needs for the target force (up to LIGHT_LABEL_DEPTH), once touching."""
        m = self.mover
        for action in phase:
            f = self._force()
            deeper = 0.0 if f < CONTACT_N else float(np.clip((self.f_target - f) / (FELT_CONTACT_POINTS * BOARD_K),
                                                             0.0, LIGHT_LABEL_DEPTH))
            self._light_action = action
            yield m.arm.action_for(m.cmd - np.array([0.0, 0.0, deeper]), m.tool_quat(m.yaw), m.opening)
        self._light_action = None

    def _executed(self, action: np.ndarray) -> np.ndarray:
        """The action the env runs for the labelled one: the light stroke's own while it runs."""
        return action if self._light_action is None else np.asarray(self._light_action, dtype=np.float64)

    def _ink_left(self, region: int) -> np.ndarray:
        """Board-frame centres of the region's cells whose ink is still there (what the cameras show)."""
        return self.t.cell_local[(self.t.cell_region == region) & ~self.t.erased]

    def _plan(self):
        """A generator of actions: grasp, lift, two strokes per region, re-wipes, then hold."""
        c, t = self.t.rig.c, self.t
        epos = np.array(c.getBasePositionAndOrientation(t.eraser)[0])
        yaw = t.eraser_yaw + self.rng.normal(0, 0.02)
        grasp_z = epos[2] + ERASER_HALF[2] - 0.011 + self.rng.normal(0, 0.001)
        above = epos + np.array([0, 0, 0.10])
        yield from self.mover.go(above, yaw, 0.065)
        yield from self.mover.go(np.array([epos[0], epos[1], grasp_z]), yaw, 0.065)
        yield from self.mover.hold(np.array([epos[0], epos[1], grasp_z]), yaw, 0.0, steps=12)
        # After the grasp the motion never pauses (no settling at waypoints, no dwell after the press):
        # a pause is a state whose next action the observation cannot tell (how long it has lasted),
        # and an imitator that averages "hold" with "go on" holds for ever at the pause.
        lift = self._board_point((0, -0.12), 0.09)
        yield from self.mover.go(np.array([epos[0], epos[1], lift[2]]), yaw, 0.0, settle_max=0)
        for r, (rx, ry) in enumerate(REGIONS):
            left_early = self.leave_first and r == 0  # one stroke, then on to the next region
            for k, dy in enumerate((-0.011, 0.011)):
                dy += self.rng.normal(0, 0.002)
                x0, x1 = (rx - 0.045, rx + 0.045) if k == 0 else (rx + 0.045, rx - 0.045)
                if not (left_early and k == 1):
                    yield from self._stroke(x0, x1, ry + dy, staged=self.leave_first and r == 1 and k == 0,
                                            light=self.light == (r, k))
            if not left_early:
                yield from self._rewipe(r)
        if self.leave_first:
            yield from self._rewipe(0)  # back to the region left with ink, as the cameras show it
        while True:
            yield from self.mover.hold(self.mover.target, 0.0, 0.0, steps=1)

    def _rewipe(self, region: int):
        """Up to REWIPES strokes over the region's first row with ink left, while any is left."""
        for _ in range(REWIPES):
            left = self._ink_left(region)
            if len(left) == 0:
                break
            row = left[np.abs(left[:, 1] - left[0, 1]) < CELL / 2]  # the first row with ink left
            yield from self._stroke(row[:, 0].min() - 0.03, row[:, 0].max() + 0.03, float(left[0, 1]))

    def __call__(self) -> np.ndarray:
        return next(self.plan)
