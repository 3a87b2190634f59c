"""twin.sim.holders alone: each end effector built into a bare world (a UR10 and the object, no Scene), placed at a
rest pose, and holding what it should."""
from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from twin.model.geometry import load_preset
from twin.model.kinematics import ConeKinematics
from twin.model.ur10 import ik_nearest
from twin.sim import object_urdf
from twin.sim.arm import Ur10Arm
from twin.sim.frames import matrix_to_quat, quat_to_matrix
from twin.sim.holders import Cage, HolderSite, Pivot, make_holder
from twin.sim.scene_config import CageMount, HolderKind, SceneConfig, load_scene_config

AB, HEE = 1.35, 1.26  # Table I row 1


class Rig:
    """A PyBullet world with gravity, the arm (with the holder's URDF) and the object, the holder attached: what
    a holder needs of a scene, and nothing else (no floor, no damper, no IMU)."""

    def __init__(self, holder, config: SceneConfig, floor: bool = True):
        self.holder, self.config = holder, config
        self.client = c = p.connect(p.DIRECT)
        p.setGravity(0, 0, -config.gravity, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=config.time_step, numSolverIterations=config.solver_iterations,
                                    contactERP=0.0, physicsClientId=c)
        if floor:
            p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
        base = config.arm_base_position
        text = holder.arm_urdf()
        if text is None:
            self.arm = Ur10Arm(c, base, config.arm_base_yaw, config.time_step)
        else:
            with object_urdf.urdf_file(text) as path:
                self.arm = Ur10Arm(c, base, config.arm_base_yaw, config.time_step, urdf_file=path)
        self.preset = load_preset(config.preset)
        self.kin = ConeKinematics(self.preset.geometry, config.ab)
        with object_urdf.urdf_file(object_urdf.object_urdf(self.preset)) as path:
            self.object = p.loadURDF(path, flags=p.URDF_USE_IMPLICIT_CYLINDER | p.URDF_USE_INERTIA_FROM_FILE,
                                     physicsClientId=c)
        info = p.getDynamicsInfo(self.object, -1, physicsClientId=c)
        self.mass, self.com_b, self.r_bi = info[0], np.array(info[3]), quat_to_matrix(info[4])
        g = self.preset.geometry
        self.site = HolderSite(client=c, arm=self.arm, tool_link=self.arm.link_index("tool0"), object=self.object,
                               apex_com=tuple(self.r_bi.T @ (self.kin.apex_body - self.com_b)), com_body=self.com_b,
                               weight=self.mass * config.gravity, rod_direction=g.rod_direction,
                               rod_diameter=g.rod_diameter)
        holder.attach(self.site)
        holder.filter_collisions(None)

    def place_object(self, conf) -> None:
        r = conf.rotation
        p.resetBasePositionAndOrientation(self.object, (conf.disk_centre + r @ self.com_b).tolist(),
                                          matrix_to_quat(r @ self.r_bi), physicsClientId=self.client)

    def hold_at(self, conf):
        """The scene's side of Holder.place_at_rest: the arm's joints at the IK pose with the centre at a point."""
        def hold(point):
            pose = self.holder.tool_pose_for(point, conf.rotation @ self.preset.geometry.rod_direction,
                                             self.config.arm_base_position)
            q = ik_nearest(np.linalg.inv(self.arm.base_to_world()) @ pose, np.array(self.arm.joint_positions()))
            self.arm.reset_joints(q)
            self.arm.set_joint_targets(q)
        return hold

    def body_pose(self):
        pos, q = p.getBasePositionAndOrientation(self.object, physicsClientId=self.client)
        r = quat_to_matrix(q) @ self.r_bi.T
        return np.array(pos) - r @ self.com_b, r

    def apex(self):
        pos, r = self.body_pose()
        return pos + r @ self.kin.apex_body

    def rod(self):
        """(B, rod direction), world."""
        pos, r = self.body_pose()
        g = self.preset.geometry
        return pos + r @ g.b_body, r @ g.rod_direction

    def close(self):
        p.disconnect(physicsClientId=self.client)


@pytest.fixture
def rig(request):
    holder_cls, kwargs, floor = request.param
    cfg = SceneConfig(**kwargs)
    r = Rig(holder_cls(cfg), cfg, floor=floor)
    yield r
    r.close()


def test_make_holder_picks_the_configured_class():
    assert type(make_holder(SceneConfig())) is Cage and make_holder(SceneConfig()).mount is CageMount.LINK
    assert type(make_holder(SceneConfig(holder="pivot"))) is Pivot
    assert make_holder(SceneConfig(cage_mount="constraint")).mount is CageMount.CONSTRAINT
    assert SceneConfig(holder="pivot").holder is HolderKind.PIVOT and SceneConfig().holder == "cage"
    with pytest.raises(RuntimeError, match="not attached"):
        Pivot(SceneConfig(holder="pivot")).frame_world()
    # the TOML's strings become the enums
    shipped = load_scene_config()
    assert shipped.holder is HolderKind.CAGE and shipped.cage_mount is CageMount.LINK


def test_the_ring_friction_formula():
    """PyBullet multiplies the two bodies' lateral frictions: the cage's own is the pair's over the rod's."""
    assert object_urdf.cage_lateral_friction(0.8, 0.6) * 0.6 == pytest.approx(0.8)
    assert object_urdf.cage_lateral_friction(0.8, 0.0) == 0.0
    assert object_urdf.CAGE_LATERAL_FRICTION == object_urdf.cage_lateral_friction(SceneConfig().cage_friction)
    cage = Cage(SceneConfig(cage_friction=0.5))
    assert cage.ring_friction(0.6) == pytest.approx(0.5 / 0.6)


@pytest.mark.parametrize("rig", [(Cage, dict(cage_mount="link"), True), (Cage, dict(cage_mount="constraint"), True)],
                         indirect=True, ids=["link", "constraint"])
def test_cage_builds_with_its_mount_and_the_pair_friction(rig):
    cage, cfg, c = rig.holder, rig.config, rig.client
    if cage.mount is CageMount.LINK:  # a link of the arm, no body or constraint of its own
        assert cage.body == rig.arm.body and cage.link == rig.arm.link_index("cage") and cage.constraint is None
        assert p.getNumConstraints(physicsClientId=c) == 0
    else:
        assert cage.body not in (rig.arm.body, rig.object) and cage.link == -1
        info = p.getConstraintInfo(cage.constraint, physicsClientId=c)
        assert info[0] == rig.arm.body and info[1] == rig.arm.link_index("tool0") and info[2] == cage.body
        assert info[4] == p.JOINT_FIXED
    rod = p.getDynamicsInfo(rig.object, -1, physicsClientId=c)[1]
    ring = p.getDynamicsInfo(cage.body, cage.link, physicsClientId=c)
    assert rod * ring[1] == pytest.approx(cfg.cage_friction)  # PyBullet multiplies the pair's two values
    assert ring[9] == pytest.approx(cfg.cage_contact_stiffness) and ring[8] == pytest.approx(cfg.cage_contact_damping)
    assert cage.clearance == pytest.approx(0.5 * (0.06 - 0.009))  # docs/sources.md s2: 6 cm hole, 0.9 cm rod
    with pytest.raises(RuntimeError, match="already attached"):
        cage.attach(rig.site)
    # held rigidly: the cage's frame is tool0's (the constraint mount once placed there)
    conf = rig.kin.rest_configuration([0.0, 0.0, HEE], 0.0, 0.0)
    rig.place_object(conf)
    cage.place_at_rest(conf, rig.hold_at(conf))
    np.testing.assert_allclose(cage.frame_world(), rig.arm.tool0_pose_world(), atol=1e-6)
    np.testing.assert_allclose(cage.centre_world(), cage.frame_world()[:3, 3] + 0.2 * cage.frame_world()[:3, 2],
                               atol=1e-12)


@pytest.mark.parametrize("rig", [(Cage, dict(cage_mount="link"), True), (Cage, dict(cage_mount="constraint"), True)],
                         indirect=True, ids=["link", "constraint"])
@pytest.mark.parametrize("phi_deg", [0.0, 14.0, -14.0])
def test_cage_rest_placement_leaves_the_rod_against_the_ring(rig, phi_deg):
    """After place_at_rest the ring touches the rod (engine distance within 1 um), on the side that pushes the
    rod the way the object's statics need (the hole's centre lies the clearance from the rod towards the holding
    force), and the rod axis is inside the hole."""
    cage = rig.holder
    conf = rig.kin.rest_configuration([0.1, -0.05, HEE], math.radians(phi_deg), 0.2)
    rig.place_object(conf)
    gap = cage.place_at_rest(conf, rig.hold_at(conf))
    assert abs(gap) < 1e-6
    d = min(cp[8] for cp in p.getClosestPoints(rig.object, cage.body, 0.01, linkIndexB=cage.link,
                                               physicsClientId=rig.client))
    assert d == pytest.approx(gap, abs=1e-12)
    b, u = rig.rod()
    offset = cage.rod_offset(b, u)
    # the ring is a 32-gon whose inscribed circle is the hole: the rod touches it within (sec(pi/32) - 1) r
    assert cage.clearance - 1e-6 <= offset <= cage.clearance + (1 / math.cos(math.pi / 32) - 1) * 0.03 + 1e-6
    f = cage.holding_direction(conf)
    assert abs(f @ u) < 1e-9 and np.linalg.norm(f) == pytest.approx(1.0)
    towards = cage.centre_world() - rig.apex()
    assert towards @ f / np.linalg.norm(towards) > 0.99, (towards, f)


@pytest.mark.parametrize("rig", [(Pivot, dict(holder="pivot"), False)], indirect=True, ids=["pivot"])
def test_pivot_builds_a_ball_joint_at_the_apex_and_holds_it(rig):
    """The pivot is a point-to-point constraint tool0 -> A. Hanging from it (no floor), released 30 deg off the
    rest pose, the object swings about A for 0.5 s while A stays at the pivot point (< 1 mm)."""
    pivot, c = rig.holder, rig.client
    assert pivot.body is None and pivot.link is None
    info = p.getConstraintInfo(pivot.constraint, physicsClientId=c)
    assert info[0] == rig.arm.body and info[1] == rig.arm.link_index("tool0") and info[2] == rig.object
    assert info[4] == p.JOINT_POINT2POINT
    conf = rig.kin.rest_configuration([0.0, 0.0, HEE], math.radians(30), 0.0)
    rig.place_object(conf)
    assert math.isnan(pivot.place_at_rest(conf, rig.hold_at(conf)))
    np.testing.assert_allclose(pivot.centre_world(), conf.apex, atol=2e-4)  # IK + the arm's FK
    np.testing.assert_allclose(pivot.frame_world(), rig.arm.tool0_pose_world(), atol=1e-6)
    b, u = rig.rod()
    assert pivot.rod_offset(b, u) < 1e-6  # the rod passes through A (PyBullet's link frames are float32: ~5e-8 m)
    worst, turned = 0.0, 0.0
    r0 = rig.body_pose()[1]
    for _ in range(500):
        p.stepSimulation(physicsClientId=c)
        worst = max(worst, float(np.linalg.norm(rig.apex() - pivot.centre_world())))
        r = rig.body_pose()[1]
        turned = max(turned, math.acos(min(1.0, (np.trace(r0.T @ r) - 1) / 2)))
    assert turned > math.radians(10), math.degrees(turned)  # it swings: a real test of holding
    assert worst < 1e-3, worst
