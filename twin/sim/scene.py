"""The PyBullet twin: floor, a UR10 on a pedestal, the rocking object, and the cage (or an ideal pivot) on tool0.

`Scene(config)` owns ONE PyBullet client (p.DIRECT unless config.gui) and no module state; several scenes can
live side by side. Stepping the scene steps everything, in this order, once per physics step (1 kHz default):

    1. the dissipation torque -c (omega . a_hat) a_hat about the apex-contact axis (twin.sim.dissipation),
    2. the arm's servo (twin.sim.arm.Ur10Arm: position servo with effort and speed limits),
    3. p.stepSimulation(),
    4. the attached simulated IMU (twin.sim.imu.SimImu) with the new state of the object, every k-th step
       (SceneConfig.imu_feed_rate, 500 Hz: k = 2; samples still come out at the step their t_host falls in).

Speed (issue 3): the per-step work around p.stepSimulation is plain float arithmetic (numpy costs microseconds
on 3-vectors), and one state query after a step serves both the IMU feed and the next step's damper. The arm
links that can never reach the floor lose their floor pair (`floor_filtered_links`). The cage is by default a fixed
child link of tool0 in the arm's multibody (SceneConfig.cage_mount "link": p.stepSimulation ~48 us per step against
~83 us with the cage as its own body on a fixed constraint, whose cage losses are also unconverged in the solver).

`scene.arm` is a twin.robot.interfaces.SimulatedArm whose `step(duration)` steps the whole scene, so the bridge's
PyBullet backend and the RTDE emulator drive the arm without knowing about the object.

Settings per docs/sources.md s6/s10: linear/angular/joint damping 0, restitution 0, implicit cylinder, inertia from
file, rolling/spinning friction 0, contactERP 0 (a rigid pivot plus a non-slipping contact otherwise lets the
squeeze force grow without bound), deterministic overlapping pairs (same commands -> same trajectory). The rod-ring
pair of the cage has its own friction (0.8) and a stiff contact with ERP 0.2 (SceneConfig.cage_*): with
contactERP 0 the rolling rod-ring contact drifts and loses twice as much energy (measured: benchmarks/bench_twin.py
--cage-table).

Frames: the object's body frame is twin.model.geometry's (origin at the disk centre); PyBullet's base frame is the
centre-of-mass principal frame, converted here in both directions. The arm's IK is in the UR `base` frame; the
scene converts world poses with the arm's base pose.
"""
from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np
import pybullet as p

from twin.sim import object_urdf
from twin.sim.dissipation import AxisDamper, rim_lowest_point
from twin.model.geometry import load_preset
from twin.model.kinematics import ConeKinematics, Configuration, euler_from_rotation
from twin.sim.scene_config import SceneConfig
from twin.model.ur10 import ik_nearest


@dataclass(frozen=True)
class ObjectState:
    """The object's state at `time`. World frame, SI units; rotation is world-from-body (twin.model.geometry frame)."""

    time: float
    position: np.ndarray  # body-frame origin (disk centre), m
    rotation: np.ndarray  # 3x3 world-from-body
    com: np.ndarray  # centre of mass, m
    linear_velocity: np.ndarray  # of the centre of mass, m/s
    angular_velocity: np.ndarray  # rad/s
    psi: float
    theta: float
    phi: float
    apex: np.ndarray  # the grip point A on the rod, m
    contact: np.ndarray  # lowest point of the rim circle (the rolling contact when touching), m
    contact_gap: float  # its height above the plane it rolls on (z = rim_floor_offset), m (negative: sunk)
    slip_velocity: np.ndarray  # horizontal velocity of the object's material point at the contact, m/s
    in_contact: bool  # PyBullet reports at least one rim-floor contact point


def _quat_to_matrix(q) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)


def _matrix_to_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    r = np.asarray(r, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (x / n, y / n, z / n, w / n)


def _write_temp(text: str) -> str:
    fd, path = tempfile.mkstemp(suffix=".urdf", prefix="rockwalk_")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    return path


def _arm_with_cage(cage_text: str, arm_file: str = "ur10.urdf") -> str:
    """The arm URDF with the cage end-effector's link appended as a fixed child of tool0 (identity origin: the
    cage link frame is tool0)."""
    import re

    import urdf

    with open(urdf.path(arm_file)) as fh:
        arm = fh.read()
    link = re.search(r"<link name=\"cage\">.*?</link>", cage_text, re.S)
    materials = re.findall(r"<material name=\"[^\"]+\"><color [^>]*/></material>", cage_text)
    if link is None or "</robot>" not in arm:
        raise RuntimeError("could not combine the arm and cage URDFs")
    joint = ('  <joint name="tool0-cage" type="fixed">\n    <parent link="tool0"/>\n    <child link="cage"/>\n'
             '    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n')
    extra = "".join("  " + m + "\n" for m in materials) + "  " + link.group(0) + "\n" + joint
    i = arm.rindex("</robot>")
    return arm[:i] + extra + arm[i:]


class _SceneArm:
    """The arm as a twin.robot.interfaces.SimulatedArm whose time advances with the whole scene."""

    def __init__(self, scene: "Scene", arm):
        self._scene = scene
        self._arm = arm
        self.time_step = scene.time_step

    @property
    def time(self) -> float:
        return self._scene.time

    def set_joint_targets(self, q, qd_max=None) -> None:
        self._arm.set_joint_targets(q, qd_max)

    def reset_joints(self, q) -> None:
        self._arm.reset_joints(q)

    def joint_positions(self) -> tuple[float, ...]:
        return self._arm.joint_positions()

    def joint_velocities(self) -> tuple[float, ...]:
        return self._arm.joint_velocities()

    def step(self, duration: float) -> None:
        self._scene.step_for(duration)

    def __getattr__(self, name):  # everything else (limits, body id, ...) from the underlying arm
        return getattr(self._arm, name)


class Scene:
    """The twin's world. See the module docstring. Use as a context manager or call close()."""

    def __init__(self, config: SceneConfig | None = None):
        from twin.sim.arm import Ur10Arm  # engineer A's arm

        self.config = cfg = config or SceneConfig()
        self.preset = load_preset(cfg.preset)
        self.geometry = self.preset.geometry
        self.kin = ConeKinematics(self.geometry, cfg.ab)
        self.time_step = cfg.time_step
        self._closed = True
        self.client = p.connect(p.GUI if cfg.gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("could not start a PyBullet client")
        self._closed = False
        try:
            self._build(Ur10Arm)
        except BaseException:
            self.close()
            raise

    # ---- construction ---------------------------------------------------------------------------------
    def _build(self, arm_cls) -> None:
        cfg, c = self.config, self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -cfg.gravity, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=cfg.time_step, numSolverIterations=cfg.solver_iterations,
                                    numSubSteps=0, contactERP=cfg.contact_erp, contactSlop=0.0, deterministicOverlappingPairs=1,
                                    physicsClientId=c)
        if cfg.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
        # floor: an infinite plane, z = 0
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.floor = p.createMultiBody(0, plane, physicsClientId=c)
        p.changeDynamics(self.floor, -1, lateralFriction=cfg.floor_friction, restitution=0.0, rollingFriction=0.0,
                         spinningFriction=0.0, physicsClientId=c)
        # pedestal under the arm
        bx, by, bz = (float(v) for v in cfg.arm_base_position)
        self.pedestal = None
        if cfg.pedestal and bz > 0.01:
            half = [0.15, 0.15, bz / 2]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.3, 0.3, 0.3, 1], physicsClientId=c)
            self.pedestal = p.createMultiBody(0, col, vis, basePosition=[bx, by, bz / 2], physicsClientId=c)
        # the arm
        self._arm_urdf = None
        if cfg.holder == "cage" and cfg.cage_mount == "link":
            # friction as written in the object URDF; set again from the engine's value once the object is loaded
            rod_friction = object_urdf.ObjectUrdfOptions().lateral_friction
            ring_friction = cfg.cage_friction / rod_friction if rod_friction > 0 else 0.0  # PyBullet multiplies
            cage_text = object_urdf.end_effector_urdf(
                cfg.cage_hole_diameter, cfg.cage_standoff, cfg.cage_capsules, cfg.cage_thickness, cfg.cage_mass,
                lateral_friction=ring_friction, contact_stiffness=cfg.cage_contact_stiffness,
                contact_damping=cfg.cage_contact_damping)
            self._arm_urdf = _write_temp(_arm_with_cage(cage_text))
        try:
            self._arm = arm_cls(c, (bx, by, bz), cfg.arm_base_yaw, cfg.time_step,
                                **({} if self._arm_urdf is None else {"urdf_file": self._arm_urdf}))
        finally:
            if self._arm_urdf is not None:
                os.unlink(self._arm_urdf)
        self.arm = _SceneArm(self, self._arm)
        self._tool_link = self._arm.link_index("tool0")
        if self.pedestal is not None:
            for link in range(-1, p.getNumJoints(self._arm.body, physicsClientId=c)):
                p.setCollisionFilterPair(self.pedestal, self._arm.body, -1, link, 0, physicsClientId=c)
        # the object
        path = _write_temp(object_urdf.object_urdf(self.preset))
        try:
            self.object = p.loadURDF(path, flags=p.URDF_USE_IMPLICIT_CYLINDER | p.URDF_USE_INERTIA_FROM_FILE,
                                     physicsClientId=c)
        finally:
            os.unlink(path)
        p.changeDynamics(self.object, -1, linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                         rollingFriction=0.0, spinningFriction=0.0, physicsClientId=c)
        info = p.getDynamicsInfo(self.object, -1, physicsClientId=c)
        self.mass = float(info[0])
        self._com_b = np.array(info[3], dtype=float)  # COM in the body frame
        self._r_bi = _quat_to_matrix(info[4])  # body-from-inertial rotation
        self._inertia_diag = np.array(info[2], dtype=float)
        self._apex_b = self.kin.apex_body
        #: the rim circle (body z = 0, radius R) rolls on this plane: PyBullet's rounded cylinder edge
        self.rim_floor_offset = object_urdf.IMPLICIT_CYLINDER_ROUNDING
        # the holder
        self.cage = None  # body id holding the cage: its own body ("constraint") or the arm ("link")
        self.cage_link = None  # the cage's link index in that body (-1: base)
        self.cage_constraint = None
        self.pivot = None
        self._standoff = cfg.cage_standoff
        if cfg.holder == "cage" and cfg.cage_mount == "link":
            # the cage is a fixed child link of tool0 inside the arm's multibody: no extra body, no constraint;
            # the arm does not collide with itself (no URDF_USE_SELF_COLLISION), the pedestal filter covers it
            self.cage = self._arm.body
            self.cage_link = self._arm.link_index("cage")
            rod_friction = float(p.getDynamicsInfo(self.object, -1, physicsClientId=c)[1])
            ring_friction = cfg.cage_friction / rod_friction if rod_friction > 0 else 0.0  # PyBullet multiplies
            p.changeDynamics(self.cage, self.cage_link, linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                             lateralFriction=ring_friction, rollingFriction=0.0, spinningFriction=0.0,
                             physicsClientId=c, **self._cage_stiffness())
        elif cfg.holder == "cage":
            rod_friction = float(p.getDynamicsInfo(self.object, -1, physicsClientId=c)[1])
            ring_friction = cfg.cage_friction / rod_friction if rod_friction > 0 else 0.0  # PyBullet multiplies
            path = _write_temp(object_urdf.end_effector_urdf(
                cfg.cage_hole_diameter, cfg.cage_standoff, cfg.cage_capsules, cfg.cage_thickness, cfg.cage_mass,
                lateral_friction=ring_friction, contact_stiffness=cfg.cage_contact_stiffness,
                contact_damping=cfg.cage_contact_damping))
            try:
                self.cage = p.loadURDF(path, flags=p.URDF_USE_IMPLICIT_CYLINDER | p.URDF_USE_INERTIA_FROM_FILE,
                                       physicsClientId=c)
            finally:
                os.unlink(path)
            self.cage_link = -1
            # the rod-ring pair: friction cfg.cage_friction, a stiff contact with its own ERP (the floor keeps
            # contact_erp), no rolling/spinning friction (they lock the rod: SceneConfig), restitution 0
            p.changeDynamics(self.cage, -1, linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                             lateralFriction=ring_friction, rollingFriction=0.0, spinningFriction=0.0,
                             physicsClientId=c, **self._cage_stiffness())
            cinfo = p.getDynamicsInfo(self.cage, -1, physicsClientId=c)
            self._cage_com = np.array(cinfo[3], dtype=float)
            for link in range(-1, p.getNumJoints(self._arm.body, physicsClientId=c)):
                p.setCollisionFilterPair(self.cage, self._arm.body, -1, link, 0, physicsClientId=c)
            if self.pedestal is not None:
                p.setCollisionFilterPair(self.cage, self.pedestal, -1, -1, 0, physicsClientId=c)
            self.cage_constraint = p.createConstraint(
                self._arm.body, self._tool_link, self.cage, -1, p.JOINT_FIXED, [0, 0, 0],
                parentFramePosition=self._tool_link_point_in_com_frame(np.zeros(3)),
                childFramePosition=(-self._cage_com).tolist(),
                parentFrameOrientation=self._tool_link_orientation_in_com_frame(),
                physicsClientId=c)
            p.changeConstraint(self.cage_constraint, maxForce=1e5, physicsClientId=c)
        else:
            self.pivot = p.createConstraint(
                self._arm.body, self._tool_link, self.object, -1, p.JOINT_POINT2POINT, [0, 0, 0],
                parentFramePosition=self._tool_link_point_in_com_frame(np.array([0.0, 0.0, cfg.cage_standoff])),
                childFramePosition=self._body_point_in_com_frame(self._apex_b).tolist(),
                physicsClientId=c)
            p.changeConstraint(self.pivot, maxForce=1e5, physicsClientId=c)
        self.floor_filtered_links = self._filter_unreachable_floor_pairs() if cfg.floor_filter else ()
        self.damper = AxisDamper(cfg.damping)
        self.rest_cage_gap = float("nan")  # rod-ring distance left by the last reset_rest (cage only), m
        self.imu = None
        self.imu_samples: list = []
        self.time = 0.0
        self._steps = 0
        self._prev_sensor_v = None  # (time, sensor-point velocity) of the last IMU feed
        # per-step math in plain floats, in PyBullet's base (centre-of-mass principal) frame: x_world = com +
        # R_wi x_i. Body-frame points and axes are converted once here.
        r_ib = self._r_bi.T  # inertial-from-body
        self._m_ib = r_ib.tolist()  # R_wb = R_wi @ r_ib
        self._apex_i = (r_ib @ (self._apex_b - self._com_b)).tolist()
        self._centre_i = (r_ib @ (-self._com_b)).tolist()  # the disk centre (body origin)
        self._n_i = r_ib[:, 2].tolist()  # body z (the base normal)
        self._x_i = r_ib[:, 0].tolist()  # body x
        self._state_step = -1  # self._steps at which _state was queried (-1: none valid)
        self._state = None
        self._imu_every = 1
        self._imu_next = 0

    def _cage_stiffness(self) -> dict:
        cfg = self.config
        if cfg.cage_contact_stiffness > 0:
            return dict(contactStiffness=cfg.cage_contact_stiffness, contactDamping=cfg.cage_contact_damping)
        return {}

    def _filter_unreachable_floor_pairs(self) -> tuple[str, ...]:
        """Switch off the arm-link / floor pairs that cannot touch whatever the joints do; returns those links.

        The floor is an infinite plane, so every arm link is a broadphase pair with it, checked each step. The
        base and shoulder axes of a UR arm meet at O, d1 above the base origin: every point of the links before
        the elbow keeps its distance from O in every configuration, so a link whose farthest AABB corner is
        closer to O than O's height above the floor (less 1 cm) never reaches it. Physics-neutral: those pairs
        never have contact points. (The solver orders its contact rows differently once the floor has a filter
        entry; the small-amplitude cage loss, which is not converged in the iterations, shifts with that order:
        benchmarks/bench_twin.py --cage-table.)"""
        c, arm = self.client, self._arm.body
        bx, by, bz = (float(v) for v in self.config.arm_base_position)
        o = np.array([bx, by, bz + self._arm.params.d1])
        out = []
        for name in ("base_link_inertia", "shoulder_link", "upper_arm_link"):
            link = self._arm.link_index(name)
            if not p.getCollisionShapeData(arm, link, physicsClientId=c):
                continue
            lo, hi = p.getAABB(arm, link, physicsClientId=c)
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            if float(np.max(np.linalg.norm(corners - o, axis=1))) < o[2] - 0.01:
                p.setCollisionFilterPair(arm, self.floor, link, -1, 0, physicsClientId=c)
                out.append(name)
        return tuple(out)

    def _tool_link_point_in_com_frame(self, point_link: np.ndarray) -> list[float]:
        """A point given in the tool0 link frame, expressed in that link's centre-of-mass frame (PyBullet's
        constraint frames are in the COM frame)."""
        info = p.getDynamicsInfo(self._arm.body, self._tool_link, physicsClientId=self.client)
        pos, r = np.array(info[3]), _quat_to_matrix(info[4])
        return (r.T @ (np.asarray(point_link) - pos)).tolist()

    def _tool_link_orientation_in_com_frame(self) -> tuple[float, ...]:
        info = p.getDynamicsInfo(self._arm.body, self._tool_link, physicsClientId=self.client)
        return _matrix_to_quat(_quat_to_matrix(info[4]).T)

    def _body_point_in_com_frame(self, point_body: np.ndarray) -> np.ndarray:
        return self._r_bi.T @ (np.asarray(point_body, dtype=float) - self._com_b)

    # ---- poses --------------------------------------------------------------------------------------------
    def tool_pose_for(self, apex_world, rotation) -> np.ndarray:
        """World pose (4x4) of tool0 that puts the hole centre at `apex_world` with the hole axis (tool x) along
        the rod, and tool z (the bar from the flange) perpendicular to the rod, pointing away from the arm."""
        a = np.asarray(apex_world, dtype=float)
        u = np.asarray(rotation, dtype=float) @ self.geometry.rod_direction
        base = np.asarray(self.config.arm_base_position, dtype=float)
        out = a - base
        out[2] = 0.0
        z = out - (out @ u) * u
        if np.linalg.norm(z) < 1e-6:
            raise ValueError("the rod points at the arm base: no tool orientation")
        z /= np.linalg.norm(z)
        y = np.cross(z, u)
        t = np.eye(4)
        t[:3, 0], t[:3, 1], t[:3, 2] = u, y, z
        t[:3, 3] = a - self._standoff * z
        return t

    def set_object_pose(self, rotation, position, linear_velocity=(0, 0, 0), angular_velocity=(0, 0, 0)) -> None:
        """Place the object's body frame (rotation world-from-body, origin `position`)."""
        r = np.asarray(rotation, dtype=float)
        com = np.asarray(position, dtype=float) + r @ self._com_b
        p.resetBasePositionAndOrientation(self.object, com.tolist(), _matrix_to_quat(r @ self._r_bi),
                                          physicsClientId=self.client)
        p.resetBaseVelocity(self.object, list(linear_velocity), list(angular_velocity), physicsClientId=self.client)
        self._prev_sensor_v = None
        self._state_step = -1

    def reset_rest(self, apex_world, phi: float = 0.0, heading: float = 0.0, *, q_ref=None) -> Configuration:
        """Object at rest at the configuration with the apex at `apex_world`, rocking angle phi and contact->apex
        heading (rad from +x), rim on the floor; the arm's joints at the IK solution holding the cage there."""
        apex = np.asarray(apex_world, dtype=float).reshape(3)
        up = np.array([0.0, 0.0, self.rim_floor_offset])
        conf = self.kin.rest_configuration(apex - up, phi, heading)  # the rim circle rolls on z = offset
        conf = dataclasses.replace(conf, disk_centre=conf.disk_centre + up, apex=conf.apex + up,
                                   contact=conf.contact + up)
        self.set_object_pose(conf.rotation, conf.disk_centre)
        if self.cage is None:
            q = self.ik_world(self.tool_pose_for(conf.apex, conf.rotation), q_ref)
            self._arm.reset_joints(q)
            self._arm.set_joint_targets(q)
        else:
            # the rod leans on the ring: put the ring's edge where the rod already presses it, so nothing drops.
            # The ring is a polygon of cylinders, so the edge's distance in that direction is measured (closest
            # points rod-cage) and corrected, a few times.
            f = self._holding_force_direction(conf)
            offset = self.cage_clearance
            for _ in range(4):
                q = self.ik_world(self.tool_pose_for(conf.apex + offset * f, conf.rotation), q_ref)
                self._arm.reset_joints(q)
                self._arm.set_joint_targets(q)
                if self.cage_constraint is not None:
                    self._place_cage()
                cps = p.getClosestPoints(self.object, self.cage, 0.01, linkIndexB=self.cage_link,
                                         physicsClientId=self.client)
                if not cps:
                    break
                gap = min(cp[8] for cp in cps)
                if abs(gap) < 1e-6:
                    break
                offset += gap
            self.rest_cage_gap = gap if cps else float("nan")
        # let the broadphase and narrowphase see the new contacts before the first step (otherwise the object
        # falls freely for 2 steps: 10 um of sink and a 10 mm/s slip spike, measured)
        p.performCollisionDetection(physicsClientId=self.client)
        return conf

    @property
    def cage_clearance(self) -> float:
        """How far the rod axis can move from the hole's centre: (hole - rod diameter) / 2, m."""
        return 0.5 * (self.config.cage_hole_diameter - self.geometry.rod_diameter)

    def _holding_force_direction(self, conf: Configuration) -> np.ndarray:
        """Unit direction of the force the holder must apply at A, perpendicular to the rod, for the object to
        be in static equilibrium with the floor contact at G (moments about G; least squares)."""
        u = conf.rotation @ self.geometry.rod_direction
        com = conf.disk_centre + conf.rotation @ self._com_b
        m_g = np.cross(com - conf.contact, np.array([0.0, 0.0, -self.mass * self.config.gravity]))
        e1 = np.cross(u, [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        r = conf.apex - conf.contact
        basis = np.column_stack([np.cross(r, e1), np.cross(r, e2)])
        coef, *_ = np.linalg.lstsq(basis, -m_g, rcond=None)
        f = coef[0] * e1 + coef[1] * e2
        n = float(np.linalg.norm(f))
        if n < 1e-12:
            return np.zeros(3)
        return f / n

    def ik_world(self, t_tool_world, q_ref=None) -> np.ndarray:
        """Joint angles putting tool0 at the world pose `t_tool_world` (4x4), the IK branch nearest q_ref
        (default: the arm's current joints). Raises ValueError if unreachable."""
        t_base = np.linalg.inv(self._arm.base_to_world()) @ np.asarray(t_tool_world, dtype=float)
        if q_ref is None:
            q_ref = self._arm.joint_positions()
        return ik_nearest(t_base, np.asarray(q_ref, dtype=float))

    def tool_pose_world(self) -> np.ndarray:
        ls = p.getLinkState(self._arm.body, self._tool_link, computeForwardKinematics=1,
                            physicsClientId=self.client)
        t = np.eye(4)
        t[:3, :3] = _quat_to_matrix(ls[5])
        t[:3, 3] = ls[4]
        return t

    def hole_centre_world(self) -> np.ndarray:
        """Centre of the cage's hole (or the pivot point), world."""
        t = self.tool_pose_world() if self.cage is None else self._cage_frame()
        return t[:3, 3] + self._standoff * t[:3, 2]

    def _place_cage(self) -> None:
        """Put the cage body where its constraint wants it (tool0 pose), at rest (cage_mount "constraint")."""
        ls = p.getLinkState(self._arm.body, self._tool_link, computeForwardKinematics=1,
                            physicsClientId=self.client)
        pos, r = np.array(ls[4]), _quat_to_matrix(ls[5])
        p.resetBasePositionAndOrientation(self.cage, (pos + r @ self._cage_com).tolist(), ls[5],
                                          physicsClientId=self.client)
        p.resetBaseVelocity(self.cage, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def _cage_frame(self) -> np.ndarray:
        """World pose (4x4) of the cage's frame (the end-effector URDF's link frame: tool0 when held rigidly)."""
        if self.cage_constraint is not None:
            pos, q = p.getBasePositionAndOrientation(self.cage, physicsClientId=self.client)
            r = _quat_to_matrix(q)
            t = np.eye(4)
            t[:3, :3] = r
            t[:3, 3] = np.array(pos) - r @ self._cage_com
            return t
        ls = p.getLinkState(self.cage, self.cage_link, computeForwardKinematics=1, physicsClientId=self.client)
        t = np.eye(4)
        t[:3, :3] = _quat_to_matrix(ls[5])
        t[:3, 3] = ls[4]
        return t

    def rod_offset_in_cage(self) -> float:
        """Distance of the rod axis from the hole centre, measured in the hole's plane, m. The rod is caged
        while this is <= (hole diameter - rod diameter) / 2."""
        t = self._cage_frame() if self.cage is not None else self.tool_pose_world()
        centre = t[:3, 3] + self._standoff * t[:3, 2]
        n = t[:3, 0]  # hole axis
        pos, r = self._body_pose()
        b = pos + r @ self.geometry.b_body
        u = r @ self.geometry.rod_direction
        denom = float(u @ n)
        if abs(denom) < 1e-9:
            return math.inf
        s = float((centre - b) @ n) / denom
        x = b + s * u
        return float(np.linalg.norm(x - centre))

    # ---- stepping -----------------------------------------------------------------------------------------
    def step(self) -> None:
        """One physics step (dissipation torque, arm servo, physics, IMU)."""
        if self._closed:
            raise RuntimeError("scene is closed")
        c = self.client
        if self.damper.c > 0.0:
            # the state after the last step is the state now, unless the object was placed since (the IMU feed
            # queried it then: one query serves both)
            st = self._state if self._state_step == self._steps else self._query_state()
            tau = self._damper_torque(st)
            if tau is not None:
                p.applyExternalTorque(self.object, -1, tau, p.WORLD_FRAME, physicsClientId=c)
        # the arm's motors are persistent POSITION_CONTROL commands (twin.sim.arm): nothing to do per step
        p.stepSimulation(physicsClientId=c)
        self._steps += 1
        self.time = self._steps * self.time_step
        imu = self.imu
        if imu is not None:
            if self._steps >= self._imu_next:
                self._imu_next = self._steps + self._imu_every
                self._update_imu()
            elif imu.next_delivery_time <= self.time + 1e-9 * max(1.0, self.time):
                self.imu_samples.extend(imu.deliver(self.time))

    def step_for(self, duration: float) -> None:
        if not (math.isfinite(duration) and duration >= 0):
            raise ValueError(f"duration must be a finite number >= 0 s, got {duration!r}")
        n = int(round(duration / self.time_step))
        for _ in range(n):
            self.step()

    def _query_state(self):
        """(com, R_wi rows, v, w) of the object now, plain floats; cached for this step count."""
        c = self.client
        com, (x, y, z, w) = p.getBasePositionAndOrientation(self.object, physicsClientId=c)
        v, om = p.getBaseVelocity(self.object, physicsClientId=c)
        xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
        rot = ((1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)),
               (2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)),
               (2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)))
        self._state = (com, rot, v, om)
        self._state_step = self._steps
        return self._state

    def _damper_torque(self, st):
        """twin.sim.dissipation.AxisDamper's torque -c (omega . a_hat) a_hat (world), in plain floats; the contact
        is dissipation.rim_lowest_point. None when the axis degenerates (the damper's zero torque)."""
        com, (r0, r1, r2), _, om = st
        ax, ay, az = self._apex_i
        cx, cy, cz = self._centre_i
        nx, ny, nz = self._n_i
        n_x = r0[0] * nx + r0[1] * ny + r0[2] * nz
        n_y = r1[0] * nx + r1[1] * ny + r1[2] * nz
        n_z = r2[0] * nx + r2[1] * ny + r2[2] * nz
        dx, dy, dz = n_z * n_x, n_z * n_y, -1.0 + n_z * n_z  # -e_z projected onto the base plane
        s = math.sqrt(dx * dx + dy * dy + dz * dz)
        if s < 1e-12:  # lying flat: body +x (as rim_lowest_point)
            ex, ey, ez = self._x_i
            dx, dy, dz = (r0[0] * ex + r0[1] * ey + r0[2] * ez, r1[0] * ex + r1[1] * ey + r1[2] * ez,
                          r2[0] * ex + r2[1] * ey + r2[2] * ez)
            s = 1.0
        k = self.geometry.rim_radius / s
        # apex - contact = R_wi (apex_i - centre_i) - R d / s
        px, py, pz = ax - cx, ay - cy, az - cz
        gx = r0[0] * px + r0[1] * py + r0[2] * pz - k * dx
        gy = r1[0] * px + r1[1] * py + r1[2] * pz - k * dy
        gz = r2[0] * px + r2[1] * py + r2[2] * pz - k * dz
        n = math.sqrt(gx * gx + gy * gy + gz * gz)
        if n < 1e-9:
            return None
        gx, gy, gz = gx / n, gy / n, gz / n
        f = -self.damper.c * (om[0] * gx + om[1] * gy + om[2] * gz)
        return (f * gx, f * gy, f * gz)

    # ---- IMU ----------------------------------------------------------------------------------------------
    def attach_imu(self, imu) -> None:
        """Feed `imu` (twin.sim.imu.SimImu) from now on at SceneConfig.imu_feed_rate (every k-th physics step;
        samples still come out at the physics step their t_host falls in); they gather in imu_samples."""
        self.imu = imu
        self._imu_arm_i = (self._r_bi.T @ (np.asarray(imu.config.mount_position, dtype=float)
                                           - self._com_b)).tolist()
        self._prev_sensor_v = None
        self._imu_every = self.config.imu_feed_steps
        self._imu_next = self._steps + self._imu_every
        self._update_imu()

    def _update_imu(self) -> None:
        com, (r0, r1, r2), v, w = self._query_state()
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = self._m_ib  # R_wb = R_wi @ m (unrolled)
        rows = [[r[0] * m00 + r[1] * m10 + r[2] * m20, r[0] * m01 + r[1] * m11 + r[2] * m21,
                 r[0] * m02 + r[1] * m12 + r[2] * m22] for r in (r0, r1, r2)]
        ax, ay, az = self._imu_arm_i
        dx = r0[0] * ax + r0[1] * ay + r0[2] * az  # sensor point minus COM, world
        dy = r1[0] * ax + r1[1] * ay + r1[2] * az
        dz = r2[0] * ax + r2[1] * ay + r2[2] * az
        vs = (v[0] + w[1] * dz - w[2] * dy, v[1] + w[2] * dx - w[0] * dz, v[2] + w[0] * dy - w[1] * dx)
        t = self.time
        prev = self._prev_sensor_v
        if prev is None or t <= prev[0]:
            acc = (0.0, 0.0, 0.0)
        else:  # mean acceleration of the sensor point since the last feed
            h = t - prev[0]
            pv = prev[1]
            acc = ((vs[0] - pv[0]) / h, (vs[1] - pv[1]) / h, (vs[2] - pv[2]) / h)
        self._prev_sensor_v = (t, vs)
        self.imu_samples.extend(self.imu.update_rows(t, rows, w, acc))

    # ---- state --------------------------------------------------------------------------------------------
    def _body_pose(self) -> tuple[np.ndarray, np.ndarray]:
        pos, q = p.getBasePositionAndOrientation(self.object, physicsClientId=self.client)
        r = _quat_to_matrix(q) @ self._r_bi.T
        return np.array(pos) - r @ self._com_b, r

    def euler(self) -> tuple[float, float, float]:
        """(psi, theta, phi) of the object now (cheaper than object_state: no contact query)."""
        return euler_from_rotation(self._body_pose()[1])

    def apex_world(self) -> np.ndarray:
        pos, r = self._body_pose()
        return pos + r @ self._apex_b

    def object_state(self) -> ObjectState:
        c = self.client
        pos, r = self._body_pose()
        v, w = p.getBaseVelocity(self.object, physicsClientId=c)
        v, w = np.array(v), np.array(w)
        com = pos + r @ self._com_b
        psi, theta, phi = euler_from_rotation(r)
        g = rim_lowest_point(pos, r, self.geometry.rim_radius)
        vg = v + np.cross(w, g - com)
        slip = np.array([vg[0], vg[1], 0.0])
        touching = len(p.getContactPoints(self.object, self.floor, physicsClientId=c)) > 0
        return ObjectState(time=self.time, position=pos, rotation=r, com=com, linear_velocity=v, angular_velocity=w,
                           psi=psi, theta=theta, phi=phi, apex=pos + r @ self._apex_b, contact=g,
                           contact_gap=float(g[2]) - self.rim_floor_offset, slip_velocity=slip,
                           in_contact=touching)

    def energy(self) -> float:
        """Kinetic + gravitational potential energy of the object (zero potential at the floor), J."""
        pos, q = p.getBasePositionAndOrientation(self.object, physicsClientId=self.client)
        v, w = p.getBaseVelocity(self.object, physicsClientId=self.client)
        v, w = np.array(v), np.array(w)
        ri = _quat_to_matrix(q)
        iw = ri @ np.diag(self._inertia_diag) @ ri.T
        return 0.5 * self.mass * float(v @ v) + 0.5 * float(w @ iw @ w) + self.mass * self.config.gravity * pos[2]

    def floor_contact_force(self) -> float:
        """Total normal force of the floor on the object, N."""
        return float(sum(cp[9] for cp in p.getContactPoints(self.object, self.floor, physicsClientId=self.client)))

    # ---- lifetime -----------------------------------------------------------------------------------------
    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                p.disconnect(physicsClientId=self.client)
            except p.error:
                pass

    def __enter__(self) -> "Scene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
