"""The PyBullet twin: floor, a UR10 on a pedestal, the rocking object, and the cage (or an ideal pivot) on tool0.

`Scene(config)` owns ONE PyBullet client (p.DIRECT unless config.gui) and no module state; several scenes can
live side by side. It builds the world in named steps (engine settings, floor, pedestal, arm, object, holder,
collision filters), holds the apex with its holder, steps, damps and feeds the IMU; the parts with a job of
their own live beside it:

- twin.sim.holders: the end effector on tool0 (`Scene.holder`: a Cage, mounted as a link of the arm or as its
  own body on a constraint, or an ideal Pivot): builds itself, places itself at a rest pose, reports its centre
  and the rod's offset from it;
- twin.sim.scene_imu: the attached simulated IMU as a twin.robot.interfaces.Imu (`attach_imu` returns it).

Stepping the scene steps everything, in this order, once per physics step (1 kHz default):

    1. the dissipation torque -c (omega . a_hat) a_hat about the apex-contact axis (twin.sim.dissipation),
    2. the arm's servo (twin.sim.arm.Ur10Arm: position servo with effort and speed limits),
    3. p.stepSimulation(),
    4. the attached IMU (SceneImu) with the new state of the object, every k-th step (SceneConfig.imu_feed_rate,
       500 Hz: k = 2; samples still come out at the step their t_host falls in).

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
from dataclasses import dataclass

import numpy as np
import pybullet as p

from twin.model.geometry import MassProperties, load_preset
from twin.model.kinematics import ConeKinematics, Configuration, euler_from_rotation
from twin.model.ur10 import ik_nearest
from twin.sim import object_urdf
from twin.sim.dissipation import AxisDamper, rim_lowest_point
from twin.sim.frames import link_frame_world, matrix_to_quat, quat_to_matrix
from twin.sim.holders import Holder, HolderSite, cage_clearance, make_holder
from twin.sim.imu import SimImu
from twin.sim.scene_config import SceneConfig
from twin.sim.scene_imu import SceneImu


def _simulated_preset(preset, cfg: SceneConfig):
    """The preset with SceneConfig's mass-property changes (mass_scale, inertia_scale, com_offset): the object
    the twin simulates, which a world file (twin.sim.world) can make differ from the one the controller models."""
    if cfg.mass_scale == 1.0 and cfg.inertia_scale == 1.0 and not any(cfg.com_offset):
        return preset
    m = preset.mass
    mass = MassProperties(mass=m.mass * cfg.mass_scale,
                          com=tuple(float(c + d) for c, d in zip(m.com, cfg.com_offset)),
                          inertia=tuple(float(v * cfg.mass_scale * cfg.inertia_scale) for v in m.inertia))
    return dataclasses.replace(preset, mass=mass)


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
        from twin.sim.arm import Ur10Arm

        self.config = cfg = config or SceneConfig()
        self.preset = _simulated_preset(load_preset(cfg.preset), cfg)
        self.geometry = self.preset.geometry
        self.kin = ConeKinematics(self.geometry, cfg.ab)
        self.time_step = cfg.time_step
        #: what holds the apex A on tool0 (twin.sim.holders: a Cage or a Pivot); built with the scene
        self.holder: Holder = make_holder(cfg)
        self.damper = AxisDamper(cfg.damping)
        #: the rim circle (body z = 0, radius R) rolls on this plane: PyBullet's rounded cylinder edge
        self.rim_floor_offset = object_urdf.IMPLICIT_CYLINDER_ROUNDING
        # PyBullet body ids and the arm, set by _build
        self.floor: int = -1
        self.pedestal: int | None = None  # None: no pedestal (SceneConfig.pedestal, or the base on the floor)
        self.object: int = -1
        self._arm = None  # twin.sim.arm.Ur10Arm
        self.arm: _SceneArm | None = None  # the arm as a SimulatedArm that steps the whole scene
        self._tool_link = -1
        self.floor_filtered_links: tuple[str, ...] = ()  # arm links without a floor pair (_filter_collisions)
        # the object's mass properties as the engine holds them (set by _build_object)
        self.mass = math.nan
        self._com_b = np.zeros(3)  # centre of mass in the body frame
        self._r_bi = np.eye(3)  # body-from-inertial rotation
        self._inertia_diag = np.zeros(3)
        self._apex_b = self.kin.apex_body
        self.rest_cage_gap = float("nan")  # rod-ring distance left by the last reset_rest (cage only), m
        self.imu: SceneImu | None = None  # the attached IMU (attach_imu)
        self.time = 0.0
        self._steps = 0
        # per-step math in plain floats, in PyBullet's base (centre-of-mass principal) frame (_prepare_step_math)
        self._apex_i = self._centre_i = self._n_i = self._x_i = (0.0, 0.0, 0.0)
        self._state_step = -1  # self._steps at which _state was queried (-1: none valid)
        self._state = None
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
        self._set_up_engine()
        self._build_floor()
        self._build_pedestal()
        self._build_arm(arm_cls)
        self._build_object()
        self.holder.attach(HolderSite(
            client=self.client, arm=self._arm, tool_link=self._tool_link, object=self.object,
            apex_com=tuple(self._body_point_in_com_frame(self._apex_b).tolist()), com_body=self._com_b,
            weight=self.mass * self.config.gravity, rod_direction=self.geometry.rod_direction,
            rod_diameter=self.geometry.rod_diameter))
        self._filter_collisions()
        self._prepare_step_math()

    def _set_up_engine(self) -> None:
        cfg, c = self.config, self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -cfg.gravity, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=cfg.time_step, numSolverIterations=cfg.solver_iterations,
                                    numSubSteps=0, contactERP=cfg.contact_erp, contactSlop=0.0,
                                    deterministicOverlappingPairs=1, physicsClientId=c)
        if cfg.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)

    def _build_floor(self) -> None:
        """An infinite plane, z = 0."""
        cfg, c = self.config, self.client
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.floor = p.createMultiBody(0, plane, physicsClientId=c)
        p.changeDynamics(self.floor, -1, lateralFriction=cfg.floor_friction, restitution=0.0, rollingFriction=0.0,
                         spinningFriction=0.0, physicsClientId=c)

    def _build_pedestal(self) -> None:
        """A box under the arm's base, from the floor up (none if the base sits within 1 cm of the floor)."""
        cfg, c = self.config, self.client
        bx, by, bz = (float(v) for v in cfg.arm_base_position)
        if cfg.has_pedestal:
            hx, hy = (float(v) for v in cfg.pedestal_half_size)
            half = [hx, hy, bz / 2]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.3, 0.3, 0.3, 1], physicsClientId=c)
            self.pedestal = p.createMultiBody(0, col, vis, basePosition=[bx, by, bz / 2], physicsClientId=c)

    def _build_arm(self, arm_cls) -> None:
        """The UR10 at SceneConfig's base pose: the stock URDF, or the holder's (the cage as a link of tool0)."""
        cfg, c = self.config, self.client
        base = tuple(float(v) for v in cfg.arm_base_position)
        text = self.holder.arm_urdf()
        if text is None:
            self._arm = arm_cls(c, base, cfg.arm_base_yaw, cfg.time_step)
        else:
            with object_urdf.urdf_file(text) as path:
                self._arm = arm_cls(c, base, cfg.arm_base_yaw, cfg.time_step, urdf_file=path)
        self.arm = _SceneArm(self, self._arm)
        self._tool_link = self._arm.link_index("tool0")

    def _build_object(self) -> None:
        """The rocking object (twin.sim.object_urdf) and its mass properties as the engine holds them."""
        c = self.client
        with object_urdf.urdf_file(object_urdf.object_urdf(self.preset)) as path:
            self.object = p.loadURDF(path, flags=p.URDF_USE_IMPLICIT_CYLINDER | p.URDF_USE_INERTIA_FROM_FILE,
                                     physicsClientId=c)
        p.changeDynamics(self.object, -1, linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                         rollingFriction=0.0, spinningFriction=0.0, physicsClientId=c)
        info = p.getDynamicsInfo(self.object, -1, physicsClientId=c)
        self.mass = float(info[0])
        self._com_b = np.array(info[3], dtype=float)
        self._r_bi = quat_to_matrix(info[4])
        self._inertia_diag = np.array(info[2], dtype=float)

    def _filter_collisions(self) -> None:
        """The arm never touches the pedestal it stands on, the holder filters its own pairs, and the arm links
        that cannot reach the floor lose their floor pair (SceneConfig.floor_filter)."""
        c, arm = self.client, self._arm.body
        if self.pedestal is not None:
            for link in range(-1, p.getNumJoints(arm, physicsClientId=c)):
                p.setCollisionFilterPair(self.pedestal, arm, -1, link, 0, physicsClientId=c)
        self.holder.filter_collisions(self.pedestal)
        self.floor_filtered_links = self._filter_unreachable_floor_pairs() if self.config.floor_filter else ()

    def _prepare_step_math(self) -> None:
        """Body-frame points and axes the per-step damper needs, once, in PyBullet's base (centre-of-mass
        principal) frame: x_world = com + R_wi x_i."""
        r_ib = self._r_bi.T  # inertial-from-body
        self._apex_i = (r_ib @ (self._apex_b - self._com_b)).tolist()
        self._centre_i = (r_ib @ (-self._com_b)).tolist()  # the disk centre (body origin)
        self._n_i = r_ib[:, 2].tolist()  # body z (the base normal)
        self._x_i = r_ib[:, 0].tolist()  # body x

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

    def _body_point_in_com_frame(self, point_body: np.ndarray) -> np.ndarray:
        return self._r_bi.T @ (np.asarray(point_body, dtype=float) - self._com_b)

    # ---- poses --------------------------------------------------------------------------------------------
    def tool_pose_for(self, apex_world, rotation) -> np.ndarray:
        """World pose (4x4) of tool0 that puts the holder's centre (hole centre or pivot point) at `apex_world`
        for the object's orientation `rotation` (Holder.tool_pose_for: hole axis along the rod, the bar from the
        flange perpendicular to it, pointing away from the arm)."""
        u = np.asarray(rotation, dtype=float) @ self.geometry.rod_direction
        return self.holder.tool_pose_for(apex_world, u, self.config.arm_base_position)

    def set_object_pose(self, rotation, position, linear_velocity=(0, 0, 0), angular_velocity=(0, 0, 0)) -> None:
        """Place the object's body frame (rotation world-from-body, origin `position`)."""
        r = np.asarray(rotation, dtype=float)
        com = np.asarray(position, dtype=float) + r @ self._com_b
        p.resetBasePositionAndOrientation(self.object, com.tolist(), matrix_to_quat(r @ self._r_bi),
                                          physicsClientId=self.client)
        p.resetBaseVelocity(self.object, list(linear_velocity), list(angular_velocity), physicsClientId=self.client)
        if self.imu is not None:
            self.imu._restart_motion()
        self._state_step = -1

    def reset_rest(self, apex_world, phi: float = 0.0, heading: float = 0.0, *, q_ref=None) -> Configuration:
        """Object at rest at the configuration with the apex at `apex_world`, rocking angle phi and contact->apex
        heading (rad from +x), rim on the floor; the arm's joints at the IK solution (nearest q_ref, default the
        current joints) where the holder holds it there (Holder.place_at_rest; the cage's rod-ring gap it leaves
        in rest_cage_gap)."""
        apex = np.asarray(apex_world, dtype=float).reshape(3)
        up = np.array([0.0, 0.0, self.rim_floor_offset])
        conf = self.kin.rest_configuration(apex - up, phi, heading)  # the rim circle rolls on z = offset
        conf = dataclasses.replace(conf, disk_centre=conf.disk_centre + up, apex=conf.apex + up,
                                   contact=conf.contact + up)
        self.set_object_pose(conf.rotation, conf.disk_centre)

        def hold_at(point) -> None:  # the holder's centre at `point`, joints at rest there
            q = self.ik_world(self.tool_pose_for(point, conf.rotation), q_ref)
            self._arm.reset_joints(q)
            self._arm.set_joint_targets(q)

        self.rest_cage_gap = self.holder.place_at_rest(conf, hold_at)
        # let the broadphase and narrowphase see the new contacts before the first step (otherwise the object
        # falls freely for 2 steps: 10 um of sink and a 10 mm/s slip spike, measured)
        p.performCollisionDetection(physicsClientId=self.client)
        return conf

    @property
    def cage_clearance(self) -> float:
        """How far the rod axis can move from the hole's centre: (hole - rod diameter) / 2, m (SceneConfig's
        cage, whatever the holder)."""
        return cage_clearance(self.config, self.geometry.rod_diameter)

    def ik_world(self, t_tool_world, q_ref=None) -> np.ndarray:
        """Joint angles putting tool0 at the world pose `t_tool_world` (4x4), the IK branch nearest q_ref
        (default: the arm's current joints). Raises ValueError if unreachable."""
        t_base = np.linalg.inv(self._arm.base_to_world()) @ np.asarray(t_tool_world, dtype=float)
        if q_ref is None:
            q_ref = self._arm.joint_positions()
        return ik_nearest(t_base, np.asarray(q_ref, dtype=float))

    def tool_pose_world(self) -> np.ndarray:
        """World pose (4x4) of tool0."""
        return link_frame_world(self.client, self._arm.body, self._tool_link)

    def hole_centre_world(self) -> np.ndarray:
        """Centre of the cage's hole (or the pivot point), world."""
        return self.holder.centre_world()

    def rod_offset_in_cage(self) -> float:
        """Distance of the rod axis from the hole centre (or the pivot point), measured in the hole's plane, m.
        The rod is caged while this is <= cage_clearance."""
        pos, r = self._body_pose()
        return self.holder.rod_offset(pos + r @ self.geometry.b_body, r @ self.geometry.rod_direction)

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
            imu._on_step(self._steps, self.time)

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
    def attach_imu(self, sensor: SimImu) -> SceneImu:
        """Fix `sensor` to the object (at its SimImuConfig.mount_position, body frame) and feed it from now on at
        SceneConfig.imu_feed_rate; returns it as a SceneImu, the twin.robot.interfaces.Imu its samples are read
        from (twin.sim.scene_imu: ordering, delivery at the physics step their t_host falls in, read() None when
        nothing is delivered). A later attach_imu replaces it (the earlier one is no longer fed)."""
        if not isinstance(sensor, SimImu):
            raise TypeError(f"attach_imu takes a twin.sim.imu.SimImu, got {type(sensor).__name__}")
        if self._closed:
            raise RuntimeError("scene is closed")
        imu = SceneImu(sensor, feed_steps=self.config.imu_feed_steps, com_body=self._com_b,
                       r_body_inertial=self._r_bi, state=self._query_state)
        self.imu = imu
        imu._start(self._steps, self.time)
        return imu

    # ---- state --------------------------------------------------------------------------------------------
    def _body_pose(self) -> tuple[np.ndarray, np.ndarray]:
        pos, q = p.getBasePositionAndOrientation(self.object, physicsClientId=self.client)
        r = quat_to_matrix(q) @ self._r_bi.T
        return np.array(pos) - r @ self._com_b, r

    def body_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position of the body-frame origin -- the disk centre --, rotation world-from-body) now: the object's
        pose in twin.model.geometry's frame, without the contact and velocity queries of object_state()."""
        return self._body_pose()

    #: the truth columns of a run's signals (truth()): the twin's own state, which a real run does not have
    TRUTH_COLUMNS = ("true_phi", "true_theta", "true_psi", "true_apex_x", "true_apex_y", "true_apex_z",
                     "true_centre_x", "true_centre_y", "true_contact_x", "true_contact_y")

    def truth(self) -> dict:
        """The object's true state now, as the run folders' truth columns: the angles (psi, theta, phi), the
        nominal apex point (AB along the rod; its height above the floor), the disk centre and the rim's lowest
        point (the contact)."""
        # in plain floats (it runs every control period, and numpy is slow on 3-vectors): the formulas of
        # _body_pose, euler_from_rotation and rim_lowest_point, equal to them within round-off
        com, (x, y, z, w) = p.getBasePositionAndOrientation(self.object, physicsClientId=self.client)
        xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
        ri = ((1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)),
              (2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)),
              (2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)))
        m = self._r_bi.tolist()  # R_wb = R_wi R_bi^T
        rb = [[a[0] * b[0] + a[1] * b[1] + a[2] * b[2] for b in m] for a in ri]
        cb = self._com_b.tolist()
        pos = [com[i] - (rb[i][0] * cb[0] + rb[i][1] * cb[1] + rb[i][2] * cb[2]) for i in range(3)]
        n0, n1, n2 = rb[0][2], rb[1][2], rb[2][2]  # the base normal, world
        theta = math.atan2(math.hypot(n0, n1), n2)
        psi_p = math.atan2(n1, n0)
        cp, sp, ct, st = math.cos(psi_p), math.sin(psi_p), math.cos(theta), math.sin(theta)
        # Rz(phi) = Ry(-theta) Rz(-psi') R_wb: its first column's (x, y)
        phi = math.atan2(-sp * rb[0][0] + cp * rb[1][0], ct * cp * rb[0][0] + ct * sp * rb[1][0] - st * rb[2][0])
        psi = (psi_p - math.pi / 2 + math.pi) % (2 * math.pi) - math.pi
        ab = self.kin.apex_body.tolist()
        apex = [pos[i] + rb[i][0] * ab[0] + rb[i][1] * ab[1] + rb[i][2] * ab[2] for i in range(3)]
        dx, dy, dz = n2 * n0, n2 * n1, -1.0 + n2 * n2  # -e_z projected onto the base plane
        sn = math.sqrt(dx * dx + dy * dy + dz * dz)
        if sn < 1e-12:  # lying flat: the body +x direction (as rim_lowest_point)
            dx, dy, dz, sn = rb[0][0], rb[1][0], rb[2][0], 1.0
        rr = self.geometry.rim_radius
        return {"true_phi": phi, "true_theta": theta, "true_psi": psi, "true_apex_x": apex[0],
                "true_apex_y": apex[1], "true_apex_z": apex[2] - self.rim_floor_offset, "true_centre_x": pos[0],
                "true_centre_y": pos[1], "true_contact_x": pos[0] + rr * dx / sn,
                "true_contact_y": pos[1] + rr * dy / sn}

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
        ri = quat_to_matrix(q)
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
