"""The arm + gripper: joint-position control, IK for the experts, proprioception."""
from __future__ import annotations

import numpy as np

from vitacbullet.schema import ACTION_PER_ARM, ARM_DOF, PROPRIO_PER_ARM
from vitacbullet.sim.client import urdf_path

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, ARM_DOF + 1))
FINGER_JOINTS = ("finger_left_joint", "finger_right_joint")
PAD_LINKS = {"left": "pad_left", "right": "pad_right"}
MAX_OPENING = 0.08  # m, sum of both finger travels
# a ready pose: elbow up, tool pointing down over the table in front of the robot
HOME = np.array([0.0, 0.35, 1.75, 0.0, 1.05, 0.0])


class Arm:
    """One arm of the rig. ``action`` = 6 absolute joint targets (rad) + gripper target opening (m)."""

    def __init__(self, client, base_pos=(0.0, 0.0, 0.0), base_yaw: float = 0.0, grip_force: float = 8.0):
        self.c = client
        quat = client.getQuaternionFromEuler([0, 0, base_yaw])
        self.uid = client.loadURDF(urdf_path("vitac_arm.urdf"), base_pos, quat, useFixedBase=True,
                                   flags=client.URDF_USE_INERTIA_FROM_FILE)
        names = {client.getJointInfo(self.uid, j)[1].decode(): j for j in range(client.getNumJoints(self.uid))}
        links = {client.getJointInfo(self.uid, j)[12].decode(): j for j in range(client.getNumJoints(self.uid))}
        self.arm_joints = [names[n] for n in ARM_JOINTS]
        self.finger_joints = [names[n] for n in FINGER_JOINTS]
        self.pad_links = {pad: links[n] for pad, n in PAD_LINKS.items()}
        self.tcp_link = links["tcp"]
        self.wrist_camera_link = links["wrist_camera"]
        info = [client.getJointInfo(self.uid, j) for j in self.arm_joints]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])
        self.max_force = np.array([i[10] for i in info])
        # a parallel gripper's fingers are mechanically coupled: a gear constraint keeps them symmetric,
        # so a grasped object is centred between the pads as on the real gripper
        gear = client.createConstraint(self.uid, self.finger_joints[0], self.uid, self.finger_joints[1],
                                       client.JOINT_GEAR, [0, 1, 0], [0, 0, 0], [0, 0, 0])
        client.changeConstraint(gear, gearRatio=-1, erp=0.2, maxForce=100)
        # the grip force limit sets how hard the pads squeeze (1-10 N of indentation range)
        self.grip_force = grip_force
        self.action_low = np.concatenate([self.lower, [0.0]]).astype(np.float32)
        self.action_high = np.concatenate([self.upper, [MAX_OPENING]]).astype(np.float32)

    def reset(self, q=HOME, opening: float = MAX_OPENING) -> None:
        for j, v in zip(self.arm_joints, q):
            self.c.resetJointState(self.uid, j, float(v))
        for j in self.finger_joints:
            self.c.resetJointState(self.uid, j, opening / 2)
        self.q_target = np.asarray(q, dtype=np.float64).copy()
        self.apply(np.concatenate([q, [opening]]))

    def begin_action(self, action: np.ndarray) -> None:
        """Start moving to a new action: the joint targets are ramped over the control step by ``apply_ramp``."""
        self.q_from, self.q_to = self.q_target.copy(), np.asarray(action[:ARM_DOF], dtype=np.float64)
        self.opening_target = float(action[ARM_DOF])

    def apply_ramp(self, frac: float) -> None:
        """Joint targets a fraction ``frac`` of the way from the last action to the new one.

        Why: a real arm's controller interpolates between 20 Hz set-points at its servo rate; stepping
        the target once per control step instead moves the joints in a burst during the first few
        physics substeps, and a contact's damping turns that burst into force spikes of several newtons.
        """
        self.q_target = self.q_from + frac * (self.q_to - self.q_from)
        self.apply(np.concatenate([self.q_target, [self.opening_target]]))

    def apply(self, action: np.ndarray) -> None:
        """Send one arm's action (already validated and clipped) to the motors."""
        q, opening = action[:ARM_DOF], float(action[ARM_DOF])
        self.c.setJointMotorControlArray(self.uid, self.arm_joints, self.c.POSITION_CONTROL,
                                         targetPositions=q.tolist(), forces=self.max_force.tolist(),
                                         positionGains=[0.3] * ARM_DOF, velocityGains=[1.0] * ARM_DOF)
        self.c.setJointMotorControlArray(self.uid, self.finger_joints, self.c.POSITION_CONTROL,
                                         targetPositions=[opening / 2] * 2, forces=[self.grip_force] * 2,
                                         positionGains=[0.05] * 2, velocityGains=[1.0] * 2)

    def joint_positions(self) -> np.ndarray:
        return np.array([s[0] for s in self.c.getJointStates(self.uid, self.arm_joints)])

    def opening(self) -> float:
        return float(sum(s[0] for s in self.c.getJointStates(self.uid, self.finger_joints)))

    def tcp_pose(self):
        st = self.c.getLinkState(self.uid, self.tcp_link, computeForwardKinematics=True)
        return np.array(st[4]), np.array(st[5])

    def proprio(self) -> np.ndarray:
        pos, quat = self.tcp_pose()
        out = np.concatenate([self.joint_positions(), [self.opening()], pos, quat]).astype(np.float32)
        assert out.shape == (PROPRIO_PER_ARM,)
        return out

    def ik(self, pos, quat, rest=None, iters: int = 60) -> np.ndarray:
        """Joint targets that put the TCP at (pos, quat); seeded from the current joints."""
        rest = self.joint_positions() if rest is None else rest
        n = self.c.getNumJoints(self.uid)
        movable = [j for j in range(n) if self.c.getJointInfo(self.uid, j)[2] != self.c.JOINT_FIXED]
        ll, ul, jr, rp = [], [], [], []
        for j in movable:
            i = self.c.getJointInfo(self.uid, j)
            ll.append(i[8]); ul.append(i[9]); jr.append(i[9] - i[8])
            rp.append(float(rest[self.arm_joints.index(j)]) if j in self.arm_joints else 0.0)
        sol = self.c.calculateInverseKinematics(self.uid, self.tcp_link, list(pos), list(quat),
                                                lowerLimits=ll, upperLimits=ul, jointRanges=jr, restPoses=rp,
                                                maxNumIterations=iters, residualThreshold=1e-5)
        q = np.array([sol[movable.index(j)] for j in self.arm_joints])
        return np.clip(q, self.lower, self.upper)

    def action_for(self, pos, quat, opening: float) -> np.ndarray:
        return np.concatenate([self.ik(pos, quat), [opening]]).astype(np.float32)


assert ACTION_PER_ARM == ARM_DOF + 1
