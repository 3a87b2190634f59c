"""The simulated UR10 in PyBullet: `Ur10Arm` implements twin.robot.interfaces.SimulatedArm.

The scene owns the PyBullet client; `Ur10Arm(client, ...)` loads urdf/ur10.urdf into it. `Ur10Arm.standalone()`
makes its own DIRECT client with gravity and a floor (tests, benchmarks) and closes it in `close()`.

Servo: every joint is always under POSITION_CONTROL with its URDF effort limit as the force and a speed cap as
`maxVelocity` (docs/sources.md s6: without them PyBullet applied 528 N m and 6.25 rad/s on a UR joint). PyBullet's
position motor is a velocity servo: each step it asks for the joint speed
    v = clip(kp * (q_target - q) / time_step + kd * (0 - qd) + qd, -qd_max, qd_max)      (kd = 1: v = kp e / dt)
and pushes towards it with at most effort * time_step of impulse. kp = time_step / servo_time_constant, so the
loop behaves the same at any time step: a first-order lag of `servo_time_constant` (10 ms by default) until
the speed cap or the effort limit binds.

Frames: the base pose given to the constructor is the pose of the UR controller's `base` frame (DH frame 0,
the frame of tcp_pose and of twin.model.ur10.fk) in the world: its origin (the mounting-flange centre) and its yaw.
The URDF root `base_link` is that frame turned by pi about z (ROS convention).

Time: `time` counts this arm's `step` calls (steps * time_step). `step` calls p.stepSimulation on the client,
which advances everything in that world; a scene that steps its client by other means must account for it.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pybullet as p

import urdf
from twin.model.ur10 import JOINT_NAMES, UR10, UrParams

#: Link names of urdf/ur10.urdf, root first (the root, base_link, has PyBullet index -1).
LINK_NAMES = (
    "base_link",
    "base_link_inertia",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "flange",
    "tool0",
    "base",
)


def _quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def _pose_matrix(pos, orn) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    T[:3, 3] = pos
    return T


def _inverse(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _check_finite_vec(v, n: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be {n} numbers, got {v!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{where} must be {n} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where} must be finite, got {v!r}")
    return arr


class Ur10Arm:
    """A PyBullet UR10 (CB3) servoed in joint space. Implements twin.robot.interfaces.SimulatedArm."""

    #: The UR10 home-ish posture ur_description starts in (upper arm up, wrist level).
    DEFAULT_Q0 = (0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0)

    def __init__(
        self,
        client: int,
        base_position: Sequence[float] = (0.0, 0.0, 0.0),
        base_yaw: float = 0.0,
        time_step: float = 1e-3,
        *,
        q0: Sequence[float] = DEFAULT_Q0,
        servo_time_constant: float = 0.01,
        params: UrParams = UR10,
        urdf_file: str = "ur10.urdf",
        set_time_step: bool = True,
    ):
        """Load the UR10 into the existing client `client`.

        base_position, base_yaw: the UR `base` frame in the world (m, rad). time_step: physics step (s); the
        client's time step is set to it unless set_time_step=False (then the scene must have set the same).
        q0: initial joint positions, also the initial servo target. servo_time_constant: see module doc (s).
        """
        if not isinstance(client, int) or client < 0 or not p.isConnected(physicsClientId=client):
            raise ValueError(f"client must be the id of a connected PyBullet client, got {client!r}")
        self._client = client
        self._owns_client = False
        if not (isinstance(time_step, (int, float)) and math.isfinite(time_step) and 0 < time_step <= 0.01):
            raise ValueError(f"time_step must be in (0, 0.01] s, got {time_step!r}")
        if not (math.isfinite(servo_time_constant) and servo_time_constant >= time_step):
            raise ValueError(
                f"servo_time_constant must be at least time_step ({time_step} s), got {servo_time_constant!r}"
            )
        if not (isinstance(base_yaw, (int, float)) and math.isfinite(base_yaw)):
            raise ValueError(f"base_yaw must be a finite angle in rad, got {base_yaw!r}")
        base_position = _check_finite_vec(base_position, 3, "base_position")
        self.time_step = float(time_step)
        self.params = params
        self.servo_time_constant = float(servo_time_constant)
        self._kp = self.time_step / self.servo_time_constant
        self._steps = 0
        self.base_position = tuple(float(v) for v in base_position)
        self.base_yaw = float(base_yaw)
        if set_time_step:
            p.setTimeStep(self.time_step, physicsClientId=client)

        # base_link = base turned by pi about z; both share the origin
        self.body = p.loadURDF(
            urdf.path(urdf_file),
            basePosition=self.base_position,
            baseOrientation=_quat_yaw(self.base_yaw + math.pi),
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER,
            physicsClientId=client,
        )
        self._link_index = {"base_link": -1}
        joint_by_name = {}
        for j in range(p.getNumJoints(self.body, physicsClientId=client)):
            info = p.getJointInfo(self.body, j, physicsClientId=client)
            self._link_index[info[12].decode()] = j
            joint_by_name[info[1].decode()] = info
        missing = [n for n in JOINT_NAMES if n not in joint_by_name]
        if missing:
            raise ValueError(f"{urdf_file}: joints {missing} not found")
        self.joint_indices = tuple(int(joint_by_name[n][0]) for n in JOINT_NAMES)
        # limits as the URDF states them (the servo uses these)
        self.q_min = np.array([joint_by_name[n][8] for n in JOINT_NAMES])
        self.q_max = np.array([joint_by_name[n][9] for n in JOINT_NAMES])
        self.effort_max = np.array([joint_by_name[n][10] for n in JOINT_NAMES])
        self.qd_max = np.array([joint_by_name[n][11] for n in JOINT_NAMES])

        # docs/sources.md s6: bodies start with linear/angular damping 0.04; joint damping must be 0 too
        for link in range(-1, p.getNumJoints(self.body, physicsClientId=client)):
            p.changeDynamics(
                self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=client
            )
        self._target = np.zeros(6)
        self._qd_cap = self.qd_max.copy()
        self._cap_memo: tuple | None = None  # (qd_max tuple given, self.qd_max then, the cap computed from them)
        self.reset_joints(q0)

    # ---- construction helpers ------------------------------------------------------------------------------
    @classmethod
    def standalone(cls, gravity: float = 9.81, floor: bool = True, **kwargs) -> "Ur10Arm":
        """An arm in its own new DIRECT client with gravity -z and (by default) a floor plane at z = 0."""
        client = p.connect(p.DIRECT)
        try:
            p.setGravity(0.0, 0.0, -gravity, physicsClientId=client)
            if floor:
                plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
                p.createMultiBody(0.0, plane, physicsClientId=client)
            arm = cls(client, **kwargs)
        except BaseException:
            p.disconnect(physicsClientId=client)
            raise
        arm._owns_client = True
        return arm

    @property
    def client(self) -> int:
        return self._client

    def close(self) -> None:
        """Disconnect the client if this arm created it (standalone); otherwise do nothing."""
        if self._owns_client and p.isConnected(physicsClientId=self._client):
            p.disconnect(physicsClientId=self._client)
        self._owns_client = False

    def __enter__(self) -> "Ur10Arm":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- SimulatedArm --------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._steps * self.time_step

    def _check_q(self, q, where: str) -> np.ndarray:
        q = _check_finite_vec(q, 6, where)
        lo, hi, ql = self.q_min.tolist(), self.q_max.tolist(), q.tolist()  # plain floats: the same comparisons
        for i, name in enumerate(JOINT_NAMES):
            if not (lo[i] - 1e-9 <= ql[i] <= hi[i] + 1e-9):
                raise ValueError(
                    f"{where}[{i}] ({name}) = {q[i]:.6g} rad is outside its limits "
                    f"[{self.q_min[i]:.6g}, {self.q_max[i]:.6g}] rad"
                )
        return np.clip(q, self.q_min, self.q_max)

    def _apply_motors(self) -> None:
        # setJointMotorControlArray has no maxVelocity argument: set each joint (6 calls)
        target, effort, cap = self._target.tolist(), self.effort_max.tolist(), self._qd_cap.tolist()
        body, mode, kp, client, set_motor = self.body, p.POSITION_CONTROL, self._kp, self._client, p.setJointMotorControl2
        for k, j in enumerate(self.joint_indices):
            set_motor(body, j, mode, targetPosition=target[k], targetVelocity=0.0, force=effort[k], positionGain=kp,
                      velocityGain=1.0, maxVelocity=cap[k], physicsClientId=client)

    def set_joint_targets(self, q: Sequence[float], qd_max: Sequence[float] | None = None) -> None:
        """Set the servo target (rad) and optionally a per-joint speed cap (rad/s, clipped to the URDF limits).

        The state is not touched: the joints move there under the servo when the physics is stepped.
        """
        target = self._check_q(q, "q")
        if qd_max is None:
            cap = self.qd_max.copy()
        elif self._cap_memo is not None and qd_max is self._cap_memo[0] and self.qd_max is self._cap_memo[1]:
            cap = self._cap_memo[2]  # the same caps (an immutable tuple) as last time: checked and clipped then
        else:
            cap = _check_finite_vec(qd_max, 6, "qd_max")
            if np.any(cap <= 0):
                raise ValueError(f"qd_max must be positive rad/s, got {list(cap)}")
            cap = np.minimum(cap, self.qd_max)
            # a backend passes the same tuple every period (PyBulletRobot's servo caps): remember it
            self._cap_memo = (qd_max, self.qd_max, cap) if type(qd_max) is tuple else None
        self._target = target
        self._qd_cap = cap
        self._apply_motors()

    def reset_joints(self, q: Sequence[float]) -> None:
        """Teleport the joints to q (rad) at rest, and hold them there (the servo target becomes q)."""
        q = self._check_q(q, "q")
        for k, j in enumerate(self.joint_indices):
            p.resetJointState(self.body, j, float(q[k]), 0.0, physicsClientId=self._client)
        self._target = q
        self._apply_motors()

    def joint_positions(self) -> tuple[float, ...]:
        states = p.getJointStates(self.body, list(self.joint_indices), physicsClientId=self._client)
        return tuple(float(s[0]) for s in states)

    def joint_velocities(self) -> tuple[float, ...]:
        states = p.getJointStates(self.body, list(self.joint_indices), physicsClientId=self._client)
        return tuple(float(s[1]) for s in states)

    def joint_state(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(joint_positions(), joint_velocities()) from one query."""
        states = p.getJointStates(self.body, list(self.joint_indices), physicsClientId=self._client)
        return tuple(float(s[0]) for s in states), tuple(float(s[1]) for s in states)

    def joint_torques(self) -> tuple[float, ...]:
        """Motor torques applied during the last step (N m)."""
        states = p.getJointStates(self.body, list(self.joint_indices), physicsClientId=self._client)
        return tuple(float(s[3]) for s in states)

    def joint_targets(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self._target)

    def step(self, duration: float) -> None:
        """Advance the physics by round(duration / time_step) steps (at least 0)."""
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration >= 0):
            raise ValueError(f"duration must be a non-negative number of seconds, got {duration!r}")
        n = int(round(duration / self.time_step))
        for _ in range(n):
            p.stepSimulation(physicsClientId=self._client)
        self._steps += n

    # ---- frames --------------------------------------------------------------------------------------------
    def link_index(self, name: str) -> int:
        """PyBullet link index of a URDF link (the root base_link is -1)."""
        try:
            return self._link_index[name]
        except KeyError:
            raise ValueError(f"no link named {name!r}; links: {sorted(self._link_index)}") from None

    def link_pose_world(self, name: str) -> np.ndarray:
        """4x4 pose of a URDF link's frame (not its inertial frame) in the world."""
        idx = self.link_index(name)
        if idx == -1:
            pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self._client)
            # base_link has a zero-offset inertial frame, so this is the link frame
            return _pose_matrix(pos, orn)
        st = p.getLinkState(self.body, idx, computeForwardKinematics=True, physicsClientId=self._client)
        # st[4:6] (worldLinkFrame) is rounded to float32 by PyBullet 3.2.7 (errors ~5e-8 m); compose it in double
        # from the centre-of-mass frame st[0:2] and the local inertial frame st[2:4] instead.
        T_com = _pose_matrix(st[0], st[1])
        T_inertial = _pose_matrix(st[2], st[3])
        return T_com @ _inverse(T_inertial)

    def base_to_world(self) -> np.ndarray:
        """4x4 pose of the UR `base` frame in the world (from the constructor's base pose)."""
        T = np.eye(4)
        c, s = math.cos(self.base_yaw), math.sin(self.base_yaw)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = self.base_position
        return T

    def tool0_pose_world(self) -> np.ndarray:
        return self.link_pose_world("tool0")

    def tool0_pose(self) -> np.ndarray:
        """4x4 pose of tool0 in the UR `base` frame, as PyBullet computes it (compare with twin.model.ur10.fk)."""
        Tb = self.link_pose_world("base")
        Tt = self.link_pose_world("tool0")
        return _inverse(Tb) @ Tt


__all__ = ["Ur10Arm", "LINK_NAMES"]
