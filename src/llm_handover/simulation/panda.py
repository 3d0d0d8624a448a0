"""The Franka Panda in PyBullet: IK within joint limits, approach collision checks, joint/gripper control.

Gripper frame mapping (measured from ``pybullet_data/franka_panda/panda.urdf``, see docs/simulation.md):
the project's gripper frame (origin between the fingertip pads, +z approach, +y closing) *is* the
``panda_grasptarget`` link frame: that link sits 0.105 m along ``panda_hand``'s +z (approach), the
fingers slide along ``panda_hand``'s +-y, and the fingers' inner pad faces span z = 0.094-0.112 m of
the hand frame, so the pad midpoint lies 2 mm from the grasptarget origin. ``grasp2world`` is therefore
used unchanged as the ``panda_grasptarget`` pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from llm_handover.core.transforms import angle_between_deg
from llm_handover.errors import MotionPlanningError
from llm_handover.simulation.world import World, matrix_from_quat, pybullet, quat_from_matrix

ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS = (9, 10)
HAND_LINK = 8
FINGER_LINKS = (9, 10)
EE_LINK = 11  # panda_grasptarget
#: Joint limits of the seven arm joints (URDF), radians.
LOWER = np.array([-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671])
UPPER = np.array([2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671])
#: A comfortable "ready" configuration (gripper down, in front of the base).
READY = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: Rated joint velocities (rad/s) of the seven arm joints (Franka Emika Panda datasheet: 2.175 for A1-A4,
#: 2.61 for A5-A7); lifts and carries are time-scaled to them.
VELOCITY_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
#: Finger joint limits: each finger opens 0..0.04 m, jaw opening = 2 x joint value.
FINGER_MAX = 0.04


@dataclass(frozen=True)
class IKSolution:
    q: np.ndarray
    position_error_m: float
    rotation_error_deg: float


class Panda:
    """Kinematics and control of the Panda loaded in a :class:`World`."""

    def __init__(self, world: World):
        self.world = world
        self.pb = pybullet()
        self.client = world.client
        self.robot = world.robot_id
        self.config = world.config
        self._links_checked = (4, 5, 6, 7, HAND_LINK) + FINGER_LINKS
        for j in FINGER_JOINTS:
            self.pb.changeDynamics(
                self.robot, j, lateralFriction=self.config.finger_friction, spinningFriction=self.config.finger_spinning_friction,
                rollingFriction=self.config.finger_rolling_friction,
                physicsClientId=self.client,
            )
        # the Franka Hand's fingers are mechanically coupled: a gear constraint keeps them symmetric
        gear = self.pb.createConstraint(
            self.robot, FINGER_JOINTS[0], self.robot, FINGER_JOINTS[1], jointType=self.pb.JOINT_GEAR,
            jointAxis=[1, 0, 0], parentFramePosition=[0, 0, 0], childFramePosition=[0, 0, 0],
            physicsClientId=self.client,
        )
        self.pb.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50, physicsClientId=self.client)
        self.set_arm(READY)
        self.set_fingers(FINGER_MAX)

    # ------------------------------------------------------------------ state
    def set_arm(self, q: Sequence[float]) -> None:
        for j, v in zip(ARM_JOINTS, q):
            self.pb.resetJointState(self.robot, j, float(v), physicsClientId=self.client)

    def set_fingers(self, each_m: float) -> None:
        for j in FINGER_JOINTS:
            self.pb.resetJointState(self.robot, j, float(each_m), physicsClientId=self.client)

    def arm_q(self) -> np.ndarray:
        return np.array([s[0] for s in self.pb.getJointStates(self.robot, ARM_JOINTS, physicsClientId=self.client)])

    def finger_q(self) -> np.ndarray:
        return np.array([s[0] for s in self.pb.getJointStates(self.robot, FINGER_JOINTS, physicsClientId=self.client)])

    def ee_pose(self) -> np.ndarray:
        """``grasptarget2world`` (= the gripper frame) from forward kinematics of the current state."""
        s = self.pb.getLinkState(self.robot, EE_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = matrix_from_quat(s[5])
        T[:3, 3] = s[4]
        return T

    def link_pose(self, link: int) -> np.ndarray:
        s = self.pb.getLinkState(self.robot, link, computeForwardKinematics=True, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = matrix_from_quat(s[5])
        T[:3, 3] = s[4]
        return T

    # ------------------------------------------------------------------ IK
    def ik(self, gripper2world: np.ndarray, seed: Sequence[float] | None = None, what: str = "pose") -> IKSolution:
        """Joint angles within limits reaching ``gripper2world``; raises :class:`MotionPlanningError`.

        First PyBullet's own IK (null-space limits, re-seeded); if its answer violates a limit or misses,
        bounded nonlinear least squares (scipy ``trf``, joint limits as bounds) on position and rotation
        error with PyBullet's analytic Jacobian; restarts from the seed, the ready pose and seeded random
        configurations until forward kinematics confirms the pose within the configured tolerances.
        The robot's state is restored afterwards.
        """
        from scipy.optimize import least_squares
        from scipy.spatial.transform import Rotation

        saved_q, saved_f = self.arm_q(), self.finger_q()
        T_goal = np.asarray(gripper2world, float)
        target_p, target_R = T_goal[:3, 3], T_goal[:3, :3]
        w_rot = 0.1  # metres per radian: 1 deg of rotation error weighs like 1.7 mm
        zeros9 = [0.0] * 9

        def residual(q: np.ndarray) -> np.ndarray:
            self.set_arm(q)
            E = self.ee_pose()
            rv = Rotation.from_matrix(E[:3, :3] @ target_R.T).as_rotvec()
            return np.concatenate([E[:3, 3] - target_p, w_rot * rv])

        def jacobian(q: np.ndarray) -> np.ndarray:
            self.set_arm(q)
            lin, ang = self.pb.calculateJacobian(
                self.robot, EE_LINK, [0.0, 0.0, 0.0], list(q) + [FINGER_MAX, FINGER_MAX], zeros9, zeros9,
                physicsClientId=self.client,
            )
            return np.vstack([np.asarray(lin)[:, :7], w_rot * np.asarray(ang)[:, :7]])

        rng = np.random.default_rng(0)
        seeds = [np.asarray(seed, float)] if seed is not None else []
        seeds.append(READY)
        for _ in range(max(self.config.ik_restarts - 1, 0)):
            seeds.append(rng.uniform(LOWER * 0.9, UPPER * 0.9))
        eps = 1e-4
        best: IKSolution | None = None
        quat = quat_from_matrix(target_R)
        lower9 = list(LOWER) + [0.0, 0.0]
        upper9 = list(UPPER) + [FINGER_MAX, FINGER_MAX]
        ranges9 = [u - lo for u, lo in zip(upper9, lower9)]
        try:
            # fast path: PyBullet's damped least squares with null-space limits, re-seeded a few times
            q = np.clip(seeds[0], LOWER, UPPER)
            for _ in range(3):
                self.set_arm(q)
                sol = self.pb.calculateInverseKinematics(
                    self.robot, EE_LINK, target_p.tolist(), quat, lowerLimits=lower9, upperLimits=upper9,
                    jointRanges=ranges9, restPoses=list(q) + [FINGER_MAX, FINGER_MAX], maxNumIterations=60,
                    residualThreshold=1e-6, physicsClientId=self.client,
                )
                q = np.asarray(sol[:7], float)
            if np.all(q >= LOWER) and np.all(q <= UPPER):
                self.set_arm(q)
                T = self.ee_pose()
                perr = float(np.linalg.norm(T[:3, 3] - target_p))
                rerr = _rotation_error_deg(T[:3, :3], target_R)
                if perr <= self.config.ik_position_tol_m and rerr <= self.config.ik_rotation_tol_deg:
                    return IKSolution(q=q, position_error_m=perr, rotation_error_deg=rerr)
            # robust path: bounded least squares from several seeds
            for s0 in seeds:
                q0 = np.clip(s0, LOWER + eps, UPPER - eps)
                r = least_squares(residual, q0, jac=jacobian, bounds=(LOWER, UPPER), method="trf",
                                  xtol=1e-9, ftol=1e-9, max_nfev=120)
                q = np.clip(r.x, LOWER, UPPER)
                self.set_arm(q)
                T = self.ee_pose()
                perr = float(np.linalg.norm(T[:3, 3] - target_p))
                rerr = _rotation_error_deg(T[:3, :3], target_R)
                cand = IKSolution(q=q, position_error_m=perr, rotation_error_deg=rerr)
                if best is None or perr + rerr * 0.002 < best.position_error_m + best.rotation_error_deg * 0.002:
                    best = cand
                if perr <= self.config.ik_position_tol_m and rerr <= self.config.ik_rotation_tol_deg:
                    return cand
        finally:
            self.set_arm(saved_q)
            self.set_fingers(saved_f[0])
        assert best is not None
        raise MotionPlanningError(
            f"no joint configuration within the Panda's joint limits reaches the {what} at "
            f"{np.round(target_p, 3).tolist()} m (best IK misses by {best.position_error_m * 1000:.0f} mm, "
            f"{best.rotation_error_deg:.0f} deg); choose another grasp or move the object/handover location "
            f"into the workspace"
        )

    def reachable(self, gripper2world: np.ndarray) -> bool:
        try:
            self.ik(gripper2world)
            return True
        except MotionPlanningError:
            return False

    def quick_ik(self, gripper2world: np.ndarray, max_iterations: int = 40, damping: float = 0.05) -> IKSolution | None:
        """A joint configuration within limits that forward kinematics confirms reaches ``gripper2world``
        within the configured tolerances (as :meth:`ik` accepts), found cheaply -- or None, which proves
        nothing (ask :meth:`ik`). PyBullet's IK from the ready pose (the first step of :meth:`ik`); when its
        answer violates a joint limit or misses, damped least squares projected onto the joint limits
        (each step clipped), started from that answer clipped, for ``max_iterations`` steps. A few ms where
        :meth:`ik`'s bounded least-squares restarts take 20-500 ms; for the reachability check, where only
        whether a solution exists matters. The robot's state is restored."""
        from scipy.spatial.transform import Rotation

        T_goal = np.asarray(gripper2world, float)
        target_p, target_R = T_goal[:3, 3], T_goal[:3, :3]
        pos_tol, rot_tol = self.config.ik_position_tol_m, self.config.ik_rotation_tol_deg
        w_rot = 0.1  # metres per radian, as in ik()
        lower9, upper9 = list(LOWER) + [0.0, 0.0], list(UPPER) + [FINGER_MAX, FINGER_MAX]
        zeros9 = [0.0] * 9
        saved_q, saved_f = self.arm_q(), self.finger_q()

        def check(q: np.ndarray, scale: float = 1.0) -> IKSolution | None:
            self.set_arm(q)
            T = self.ee_pose()
            perr = float(np.linalg.norm(T[:3, 3] - target_p))
            rerr = _rotation_error_deg(T[:3, :3], target_R)
            ok = perr <= pos_tol * scale and rerr <= rot_tol * scale
            return IKSolution(q=q, position_error_m=perr, rotation_error_deg=rerr) if ok else None

        try:
            q = READY.copy()
            for _ in range(3):
                self.set_arm(q)
                sol = self.pb.calculateInverseKinematics(
                    self.robot, EE_LINK, target_p.tolist(), quat_from_matrix(target_R), lowerLimits=lower9,
                    upperLimits=upper9, jointRanges=[u - lo for u, lo in zip(upper9, lower9)],
                    restPoses=list(q) + [FINGER_MAX, FINGER_MAX], maxNumIterations=60, residualThreshold=1e-6,
                    physicsClientId=self.client,
                )
                q = np.asarray(sol[:7], float)
            if np.all(q >= LOWER) and np.all(q <= UPPER) and (found := check(q)) is not None:
                return found
            q = np.clip(q, LOWER, UPPER)
            best_err, since = np.inf, 0
            for _ in range(max_iterations):
                if (found := check(q, 0.5)) is not None:  # half the tolerance: stop well inside it
                    return found
                E = self.ee_pose()
                err = np.concatenate([target_p - E[:3, 3], w_rot * Rotation.from_matrix(target_R @ E[:3, :3].T).as_rotvec()])
                e = float(np.linalg.norm(err))
                best_err, since = (e, 0) if e < 0.99 * best_err else (best_err, since + 1)
                if since >= 5:  # stuck against the joint limits: leave it to ik()
                    break
                lin, ang = self.pb.calculateJacobian(self.robot, EE_LINK, [0.0, 0.0, 0.0], list(q) + [FINGER_MAX, FINGER_MAX],
                                                     zeros9, zeros9, physicsClientId=self.client)
                J = np.vstack([np.asarray(lin)[:, :7], w_rot * np.asarray(ang)[:, :7]])
                q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + damping ** 2 * np.eye(6), err), LOWER, UPPER)
            return check(q)
        finally:
            self.set_arm(saved_q)
            self.set_fingers(saved_f[0])

    # ------------------------------------------------------------------ collision checks
    def collisions(self, body_ids: Sequence[int], margin: float) -> list[tuple[int, int, float]]:
        """(link, body, distance) of every robot link 4..fingers that penetrates a body deeper than ``margin``."""
        self.pb.performCollisionDetection(physicsClientId=self.client)
        hits = []
        for b in body_ids:
            for link in self._links_checked:
                pts = self.pb.getClosestPoints(self.robot, b, distance=0.0, linkIndexA=link, physicsClientId=self.client)
                for pt in pts:
                    if pt[8] < -margin:
                        hits.append((link, b, float(pt[8])))
                        break
        return hits

    def check_path_free(
        self, qs: Sequence[np.ndarray], finger_each_m: float, bodies: dict[str, int], what: str
    ) -> None:
        """Kinematically sweep the configurations ``qs``; raise :class:`MotionPlanningError` on contact."""
        saved_q, saved_f = self.arm_q(), self.finger_q()
        try:
            self.set_fingers(finger_each_m)
            names = {v: k for k, v in bodies.items()}
            for i, q in enumerate(qs):
                self.set_arm(q)
                hits = self.collisions(list(bodies.values()), self.config.collision_margin_m)
                if hits:
                    link, b, d = hits[0]
                    link_name = self.pb.getJointInfo(self.robot, link, physicsClientId=self.client)[12].decode()
                    err = MotionPlanningError(
                        f"the {what} collides: {link_name} penetrates the {names[b]} by {-d * 1000:.0f} mm "
                        f"at waypoint {i + 1}/{len(qs)}; choose a grasp whose approach clears the {names[b]}"
                    )
                    err.link = link_name  # which robot link (the planner retries other arm configurations)
                    raise err
        finally:
            self.set_arm(saved_q)
            self.set_fingers(saved_f[0])

    # ------------------------------------------------------------------ control
    def command_arm(self, q: np.ndarray) -> None:
        self.pb.setJointMotorControlArray(
            self.robot, ARM_JOINTS, self.pb.POSITION_CONTROL, targetPositions=list(q),
            forces=list(ARM_FORCES), positionGains=[0.3] * 7, velocityGains=[1.0] * 7,
            physicsClientId=self.client,
        )

    def command_fingers_position(self, each_m: float) -> None:
        self.pb.setJointMotorControlArray(
            self.robot, FINGER_JOINTS, self.pb.POSITION_CONTROL, targetPositions=[each_m, each_m],
            forces=[self.config.finger_force_n] * 2, physicsClientId=self.client,
        )

    def command_grip(self, force_n: float | None = None) -> None:
        """Force-controlled closing: velocity control toward closed, motor force capped at the grasp force
        (``force_n``, default ``config.finger_force_n``)."""
        f = float(self.config.finger_force_n if force_n is None else force_n)
        self.pb.setJointMotorControlArray(
            self.robot, FINGER_JOINTS, self.pb.VELOCITY_CONTROL, targetVelocities=[-0.1, -0.1],
            forces=[f, f], physicsClientId=self.client,
        )

    def finger_contacts(self, body: int) -> tuple[int, int]:
        """Number of contact points of the (left, right) finger with ``body``."""
        out = []
        for link in FINGER_LINKS:
            out.append(len(self.pb.getContactPoints(self.robot, body, linkIndexA=link, physicsClientId=self.client)))
        return out[0], out[1]


def _rotation_error_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def approach_angle_deg(gripper2world: np.ndarray, direction: np.ndarray) -> float:
    return angle_between_deg(gripper2world[:3, 2], direction)
