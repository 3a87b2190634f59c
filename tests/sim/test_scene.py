"""twin.sim.scene: the PyBullet twin checked against analytic results (energy, rolling, rest pose, damper power)."""
from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pybullet as p
import pytest

import urdf

from twin.sim import object_urdf
from twin.sim.dissipation import AxisDamper, rim_lowest_point
from twin.model.dynamics import RockingModel
from twin.model.geometry import load_preset
from twin.robot.interfaces import SimulatedArm
from twin.model.kinematics import body_rotation
from twin.sim.scene import Scene
from twin.sim.scene_config import DEFAULT_SCENE_FILE, SceneConfig, load_scene_config
from twin.sim.imu import SimImu, SimImuConfig

AB, HEE = 1.35, 1.26  # Table I row 1
PHI0 = math.radians(3.0)


def _rest(scene: Scene, phi=PHI0, h=HEE, heading=0.0):
    return scene.reset_rest([0.0, 0.0, h + scene.rim_floor_offset], phi, heading)


def _equilibrium_energy(scene: Scene, h=HEE) -> float:
    """Potential energy at phi = 0 with the apex at the same point (kinematics, not the simulation)."""
    conf = scene.kin.rest_configuration([0.0, 0.0, h], 0.0, 0.0)
    com = conf.disk_centre + conf.rotation @ scene.preset.mass.com_vec
    return scene.mass * scene.config.gravity * (com[2] + scene.rim_floor_offset)


# ---- pure parts ------------------------------------------------------------------------------------------
def test_damper_torque_is_about_the_axis_only():
    d = AxisDamper(0.1)
    apex, contact = np.array([0.3, -0.2, 1.2]), np.array([-0.1, 0.1, 0.0])
    a = (apex - contact) / np.linalg.norm(apex - contact)
    w = np.array([0.4, -1.0, 0.7])
    tau = d.torque(w, apex, contact)
    np.testing.assert_allclose(tau, -0.1 * (w @ a) * a, atol=1e-15)
    assert np.linalg.norm(np.cross(tau, a)) < 1e-15
    assert d.power(w, apex, contact) == pytest.approx(0.1 * (w @ a) ** 2)
    assert np.all(AxisDamper(0.0).torque(w, apex, contact) == 0)
    with pytest.raises(ValueError, match="damping"):
        AxisDamper(-1.0)


def test_rim_lowest_point_is_the_kinematic_contact():
    r = 0.35
    for psi, theta, phi in [(0.3, 0.4, 0.2), (-1.0, 1.1, -0.5), (2.0, 0.2, 0.0)]:
        rot = body_rotation(psi, theta, phi)
        g = rim_lowest_point(np.zeros(3), rot, r)
        expected = rot @ np.array([r * math.cos(phi), -r * math.sin(phi), 0.0])  # twin.model.kinematics contact_body
        np.testing.assert_allclose(g, expected, atol=1e-12)


def test_config_file_is_the_default_and_bad_values_are_named():
    assert load_scene_config(DEFAULT_SCENE_FILE) == SceneConfig()
    for field, value in [("holder", "clamp"), ("time_step", 0.0), ("damping", -0.1), ("ab", float("nan")),
                         ("solver_iterations", 0), ("contact_erp", 2.0), ("cage_capsules", 3),
                         ("cage_friction", -0.5), ("cage_contact_stiffness", -1.0), ("cage_contact_damping", -1.0),
                         ("imu_feed_rate", 0.0), ("imu_feed_rate", 300.0), ("imu_feed_rate", 2000.0),
                         ("cage_mount", "weld")]:
        with pytest.raises(ValueError, match=field):
            SceneConfig(**{field: value})
    with pytest.raises(ValueError, match="cage_contact_stiffness"):
        SceneConfig(cage_contact_stiffness=0.0)  # without damping 0 too
    with pytest.raises(ValueError, match="ab"):
        Scene(SceneConfig(ab=1.6))


# ---- the scene -------------------------------------------------------------------------------------------
def test_pybullet_rounds_implicit_cylinder_edges_by_1mm_and_rest_pose_touches():
    """The rest pose puts the rim on the floor: the engine's rim-floor distance is 0 within 1 um at every tilt
    (this also measures PyBullet's 1 mm edge rounding that the URDF compensates)."""
    with Scene(SceneConfig(holder="pivot")) as s:
        for h in (0.35, 0.8, 1.1, HEE, 1.33):
            for phi in (0.0, math.radians(14)):
                _rest(s, phi=phi, h=h)
                d = min(cp[8] for cp in p.getClosestPoints(s.object, s.floor, 0.01, physicsClientId=s.client))
                assert abs(d) < 1e-6, (h, phi, d)
                st = s.object_state()
                assert abs(st.contact_gap) < 1e-9
                assert math.isclose(st.phi, phi, abs_tol=1e-9)
                np.testing.assert_allclose(s.apex_world(), [0, 0, h + s.rim_floor_offset], atol=1e-9)
                np.testing.assert_allclose(s.hole_centre_world(), s.apex_world(), atol=2e-4)  # IK + arm FK


@pytest.mark.parametrize("holder,mount", [("pivot", "constraint"), ("cage", "constraint"), ("cage", "link")])
def test_loss_free_rocking_keeps_energy_and_rolls_without_slip(holder, mount):
    """Damping 0, 3 deg release, Table I row 1 hold. The rocking energy at release (above the equilibrium's,
    computed from the kinematics) equals 1/2 k phi0^2 of the 3D model; the contact slips < 5 mm/s; the rod stays
    in the cage.
    Energy over 3 periods: the ideal pivot loses <= 1 % (issue 3; measured 0.26 % at the end, 0.36 % at worst,
    most of it in the first quarter period while the arm's servo takes the load). The cage is not loss-free and
    is not checked against 1 %: the rod, pressed on the ring with ~0.6 N, rolls on the ring's cylinders, and
    that rolling contact loses energy steadily (0.4 % per period at 10-14 deg). At this 3 deg release the
    figure with the cage as a link of the arm (cage_mount "link", the default) is 0.30 % over 3 periods, the same
    at 100 iterations and without the floor filter (independent of the iterations and of the contact-row order),
    0.19 % at 2 kHz (benchmarks/bench_twin.py --cage-table). With the cage as its own body on a fixed constraint
    (cage_mount "constraint") it is not converged in the solver: 0.30 % at 50 iterations (0.52 % at worst),
    0.31 % at 100, 0.20 % at 2 kHz, and 1.38 % before the floor's collision filter changed the order of the
    solver's contact rows (0.35-1.83 % for either order at 50-400 iterations). All of that is < 2 % of what the
    default damper removes per period (~75 %). Checked for both mounts: it never gains energy and loses <= 2 %
    over 3 periods."""
    model = RockingModel(load_preset(), AB, HEE)
    period = model.linearised_period()
    with Scene(SceneConfig(holder=holder, damping=0.0, cage_mount=mount)) as s:
        _rest(s)
        e_eq = _equilibrium_energy(s)
        e0 = s.energy() - e_eq
        assert e0 == pytest.approx(0.5 * model.stiffness() * PHI0 ** 2, rel=0.02)
        worst_e, worst_slip, worst_rod, worst_gap, max_gain = 0.0, 0.0, 0.0, 0.0, 0.0
        for k in range(int(3 * period / s.time_step)):
            s.step()
            if k % 5 == 0:
                st = s.object_state()
                rel = (s.energy() - e_eq - e0) / e0
                worst_e, max_gain = max(worst_e, abs(rel)), max(max_gain, rel)
                worst_slip = max(worst_slip, float(np.linalg.norm(st.slip_velocity)))
                worst_gap = max(worst_gap, abs(st.contact_gap))
                worst_rod = max(worst_rod, s.rod_offset_in_cage())
                assert st.in_contact
        if holder == "pivot":
            assert worst_e <= 0.01
        else:
            assert worst_e <= 0.02
            assert max_gain <= 0.002
        assert worst_slip <= 0.005
        assert worst_gap <= 1e-4
        if holder == "cage":
            assert worst_rod <= s.cage_clearance + 5e-4  # rod axis inside the hole (ring penetration < 0.5 mm)
        else:
            assert worst_rod <= 1e-4


@pytest.mark.parametrize("mount", ["constraint", "link"])
def test_cage_loss_is_steady_at_walking_amplitude(mount):
    """14 deg release (the walking amplitude of Table I row 1), damping 0: the cage loses energy steadily, < 0.6 %
    in every period (measured with the default cage_mount "link": 0.21 / 0.16 / 0.16 %; "constraint": 0.43 / 0.42 /
    0.42 %, rising with the solver's iterations). With a rod-ring
    friction of 0.6 the rod slid round the ring at the first extreme and struck a corner of the ring's polygon: 7 %
    in one swing (measured)."""
    model = RockingModel(load_preset(), AB, HEE)
    period = model.linearised_period()
    with Scene(SceneConfig(damping=0.0, cage_mount=mount)) as s:
        _rest(s, phi=math.radians(14))
        e_eq = _equilibrium_energy(s)
        e0 = s.energy() - e_eq
        marks = [e0]
        for _ in range(3):
            s.step_for(period)
            marks.append(s.energy() - e_eq)
            assert s.rod_offset_in_cage() <= s.cage_clearance + 5e-4
    losses = [(a - b) / e0 for a, b in zip(marks[:-1], marks[1:])]
    assert all(0.0 <= x <= 0.006 for x in losses), losses


def test_damper_removes_the_energy_it_should():
    """With c > 0 the energy lost equals the integral of c (omega . a_hat)^2 (the damper's power)."""
    with Scene(SceneConfig(holder="pivot", damping=0.1)) as s:
        _rest(s, phi=math.radians(6))
        e_start = s.energy()
        dissipated = 0.0
        for _ in range(2000):
            st = s.object_state()
            before = s.damper.power(st.angular_velocity, st.apex, st.contact)
            s.step()
            st = s.object_state()
            after = s.damper.power(st.angular_velocity, st.apex, st.contact)
            dissipated += 0.5 * (before + after) * s.time_step
        lost = e_start - s.energy()
        assert dissipated > 0.2 * (e_start - _equilibrium_energy(s))  # a real test: most of the energy goes
        assert lost == pytest.approx(dissipated, rel=0.02)


def _noisy_run(seed: int, holder: str = "cage", preset: str = "cad_1p04kg", duration: float = 0.5):
    rng = np.random.default_rng(seed)
    with Scene(SceneConfig(holder=holder, preset=preset)) as s:
        _rest(s, phi=math.radians(10))
        imu = s.attach_imu(SimImu(SimImuConfig(seed=seed)))
        q0 = np.array(s.arm.joint_positions())
        traj, samples = [], []
        for k in range(int(round(duration / 0.01))):
            s.arm.set_joint_targets(q0 + rng.normal(0.0, 0.002, 6))
            s.arm.step(0.01)
            samples.extend(imu.samples())
            st = s.object_state()
            traj.append(np.concatenate([st.position, st.rotation.ravel(), st.linear_velocity, st.angular_velocity,
                                        s.arm.joint_positions()]))
        assert s.arm.time == pytest.approx(duration)
        return np.array(traj), [asdict(x) for x in samples]


def test_same_seed_gives_identical_trajectories():
    a, ia = _noisy_run(7)
    b, ib = _noisy_run(7)
    c, _ = _noisy_run(8)
    assert np.array_equal(a, b)
    assert ia == ib and len(ia) >= 45
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("preset,holder", [("cad_1p04kg", "cage"), ("paper_1p5kg", "cage"), ("cad_1p04kg", "pivot")])
def test_every_urdf_steps_a_second_under_noisy_commands(preset, holder, capfd):
    traj, samples = _noisy_run(3, holder=holder, preset=preset, duration=1.0)
    out = capfd.readouterr()
    assert np.all(np.isfinite(traj))
    assert len(samples) >= 95
    text = (out.out + out.err).lower()
    assert "warning" not in text and "error" not in text, text[-2000:]


def test_shipped_urdfs_load_without_warnings(capfd):
    cid = p.connect(p.DIRECT)
    try:
        for name in list(object_urdf.SHIPPED) + [object_urdf.END_EFFECTOR_FILE]:
            body = p.loadURDF(urdf.path(name),
                              flags=p.URDF_USE_IMPLICIT_CYLINDER | p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
            assert body >= 0
    finally:
        p.disconnect(cid)
    out = capfd.readouterr()
    assert "warning" not in (out.out + out.err).lower()


def test_scene_arm_is_a_simulated_arm_that_steps_the_scene():
    with Scene(SceneConfig(holder="pivot")) as s:
        assert isinstance(s.arm, SimulatedArm)
        _rest(s)
        s.arm.step(0.05)
        assert s.time == pytest.approx(0.05) and s.arm.time == pytest.approx(0.05)
        s.step_for(0.02)
        assert s.arm.time == pytest.approx(0.07)
        with pytest.raises(ValueError, match="duration"):
            s.step_for(-1.0)


def test_two_scenes_are_independent():
    with Scene(SceneConfig(holder="pivot", damping=0.0)) as a, Scene(SceneConfig(holder="pivot", damping=0.0)) as b:
        assert a.client != b.client
        _rest(a)
        _rest(b, phi=-PHI0)
        a.step_for(0.3)
        b.step_for(0.3)
        assert a.object_state().phi == pytest.approx(-b.object_state().phi, abs=1e-4)


def test_default_base_pose_reaches_a_long_straight_walk():
    """Table I row 1 (apex 1.26 m high, 14 deg rock): the cage pose is reachable by IK for apex positions along a
    1.8 m straight walk (x from -0.9 to 0.9 m) with +-0.25 m of sideways swing."""
    with Scene(SceneConfig()) as s:
        q = s.arm.joint_positions()
        for y in (-0.25, 0.0, 0.25):
            for x in np.linspace(-0.9, 0.9, 10):
                for phi in (-math.radians(14), math.radians(14)):
                    conf = s.kin.rest_configuration([x, y, HEE], phi, 0.0)
                    hole = conf.apex + s.cage_clearance * s.holder.holding_direction(conf)
                    q = s.ik_world(s.tool_pose_for(hole, conf.rotation), q)
                    assert np.all(np.isfinite(q))


@pytest.mark.parametrize("mount", ["constraint", "link"])
def test_cage_contact_settings_reach_the_engine(mount):
    """The rod-ring pair gets SceneConfig's friction (PyBullet multiplies the two bodies' values), stiffness and
    damping; the floor keeps the object's own friction."""
    cfg = SceneConfig(cage_mount=mount)
    with Scene(cfg) as s:
        rod = p.getDynamicsInfo(s.object, -1, physicsClientId=s.client)
        cage = p.getDynamicsInfo(s.holder.body, s.holder.link, physicsClientId=s.client)
        assert rod[1] * cage[1] == pytest.approx(cfg.cage_friction)
        assert cage[6] == 0.0 and cage[7] == 0.0 and cage[5] == 0.0  # rolling, spinning, restitution
        assert cage[9] == pytest.approx(cfg.cage_contact_stiffness) and cage[8] == pytest.approx(cfg.cage_contact_damping)
        assert rod[1] == pytest.approx(object_urdf.ObjectUrdfOptions().lateral_friction)


def test_default_base_pose_keeps_arm_and_pedestal_clear_of_the_object():
    """Rest poses over the row-1 walking range (apex 1.26 m high, x -0.9..0.9 m, sideways +-0.25 m, rocking
    -14/0/+14 deg), arm at the IK solution holding the cage: every arm link and the pedestal stay > 5 cm from the
    object (getClosestPoints; measured minimum: arm 17 cm, pedestal 9 cm; with the old base y = -0.75 m the disk
    cut 6 cm into the pedestal at apex y = -0.25 m, x >= 0.5 m)."""
    with Scene(SceneConfig()) as s:
        q = s.arm.joint_positions()
        links = [k for k in range(-1, p.getNumJoints(s.arm.body, physicsClientId=s.client))
                 if not (s.holder.body == s.arm.body and k == s.holder.link)]  # the arm's links, not a cage on it
        worst_arm, worst_ped = math.inf, math.inf
        for y in (-0.25, 0.0, 0.25):
            for x in np.linspace(-0.9, 0.9, 7):
                for phi in (-math.radians(14), 0.0, math.radians(14)):
                    conf = s.kin.rest_configuration([x, y, HEE], phi, 0.0)
                    s.set_object_pose(conf.rotation, conf.disk_centre)
                    hole = conf.apex + s.cage_clearance * s.holder.holding_direction(conf)
                    q = s.ik_world(s.tool_pose_for(hole, conf.rotation), q)
                    s.arm.reset_joints(q)
                    for link in links:
                        cps = p.getClosestPoints(s.arm.body, s.object, 0.5, linkIndexA=link,
                                                 physicsClientId=s.client)
                        worst_arm = min([worst_arm] + [c[8] for c in cps])
                    cps = p.getClosestPoints(s.pedestal, s.object, 0.5, physicsClientId=s.client)
                    worst_ped = min([worst_ped] + [c[8] for c in cps])
        assert worst_arm > 0.05 and worst_ped > 0.05, (worst_arm, worst_ped)


def _feed_run(rate: float, seconds: float = 1.5):
    """Row 1 hold, 14 deg release, a 6 deg minimum-jerk turn of the arm's base joint over 0.4 s (a relocation),
    the realistic IMU with the per-update random effects off; the state and the sample count at every step."""
    cfg = SimImuConfig(seed=3, gyro_noise_density=0.0, accel_noise_density=0.0, gyro_bias_walk=0.0,
                       accel_offset_sd=0.0, quantize=False)
    with Scene(SceneConfig(imu_feed_rate=rate)) as s:
        _rest(s, phi=math.radians(14))
        imu = s.attach_imu(SimImu(cfg))
        q0 = np.array(s.arm.joint_positions())
        states, counts, samples = [], [], []
        for k in range(int(round(seconds / s.time_step))):
            u = min(max((k * s.time_step - 0.5) / 0.4, 0.0), 1.0)
            turn = math.radians(6) * (10 * u**3 - 15 * u**4 + 6 * u**5)
            s.arm.set_joint_targets(q0 + np.array([turn, 0.0, 0.0, 0.0, 0.0, 0.0]))
            s.step()
            samples.extend(imu.samples())
            counts.append(len(samples))
            pos, q = p.getBasePositionAndOrientation(s.object, physicsClientId=s.client)
            states.append(pos + q + p.getBaseVelocity(s.object, physicsClientId=s.client)[1])
        return np.array(states), counts, samples


def test_imu_fed_every_second_step_reads_like_every_step():
    """SceneConfig.imu_feed_rate 500 Hz vs 1 kHz: the physics is the same to the bit (the IMU is passive and the
    damper's state query is shared, not changed), every sample comes out at the same physics step, and the
    outputs differ by far less than the sensor's noise (measured with the default cage_mount "link": gyro <=
    0.020 deg/s, quaternion <= 0.0065 deg, accel 0.0011 m/s^2 rms, 0.0077 m/s^2 at worst). The rod passing a
    corner of the ring polygon gives a 2-step, 4 m/s^2 jolt here; the accelerometer's 62.5 Hz low-pass
    (twin.sim.imu, the BNO055's fusion-mode bandwidth) makes the two feeds read it alike. Without that filter the
    jolt is sampled differently: 0.059 m/s^2 rms, 1.24 m/s^2 at worst (measured), and this test fails."""
    st_a, n_a, smp_a = _feed_run(1000.0)
    st_b, n_b, smp_b = _feed_run(500.0)
    assert np.array_equal(st_a, st_b)
    assert n_a == n_b and len(smp_a) >= 140
    assert [x.t_host for x in smp_a] == [x.t_host for x in smp_b]
    noisy = SimImuConfig()
    g = np.abs(np.array([x.gyro for x in smp_a]) - np.array([x.gyro for x in smp_b])).max()
    acc = np.abs(np.array([x.accel for x in smp_a]) - np.array([x.accel for x in smp_b]))
    dots = np.abs((np.array([x.quat for x in smp_a]) * np.array([x.quat for x in smp_b])).sum(axis=1))
    assert g < 0.25 * noisy.gyro_noise_rms, math.degrees(g)
    assert float(np.sqrt((acc ** 2).mean())) < 0.5 * noisy.accel_noise_rms, acc.max()
    assert 2 * np.arccos(np.clip(dots, 0, 1)).max() < 2 * 2 * noisy.quat_lsb


def test_link_mount_is_one_rigid_multibody_with_the_end_effector():
    """cage_mount "link": the cage is a fixed child of tool0 in the arm's multibody (no cage body, no
    constraint): its frame is tool0 to rounding, its inertial is the end-effector URDF's, the arm does not collide
    with it, and the scene has one body fewer than with the constraint mount."""
    with Scene(SceneConfig(cage_mount="constraint")) as a, Scene(SceneConfig(cage_mount="link")) as b:
        assert (b.holder.body == b.arm.body and b.holder.constraint is None
                and b.holder.link == b.arm.link_index("cage"))
        assert p.getNumBodies(physicsClientId=b.client) == p.getNumBodies(physicsClientId=a.client) - 1
        assert p.getNumConstraints(physicsClientId=b.client) == 0
        ia = p.getDynamicsInfo(a.holder.body, -1, physicsClientId=a.client)
        ib = p.getDynamicsInfo(b.holder.body, b.holder.link, physicsClientId=b.client)
        assert ib[0] == pytest.approx(ia[0]) and ib[0] == pytest.approx(SceneConfig().cage_mass)
        np.testing.assert_allclose(ib[2], ia[2], rtol=1e-9)
        np.testing.assert_allclose(ib[3], ia[3], atol=1e-12)  # COM in the link frame
        _rest(b, phi=math.radians(14))
        for _ in range(300):
            b.step()
        np.testing.assert_allclose(b.holder.frame_world(), b.tool_pose_world(), atol=1e-9)
        assert not p.getContactPoints(b.arm.body, b.arm.body, physicsClientId=b.client)
        assert b.rod_offset_in_cage() <= b.cage_clearance + 5e-4


def test_floor_filter_only_drops_pairs_that_cannot_touch():
    """The arm links whose floor pair is switched off stay above the floor in every joint configuration (their
    AABB, 400 random configurations within the joint limits); the forearm, which keeps its pair, can reach it."""
    with Scene(SceneConfig()) as s:
        assert s.floor_filtered_links == ("base_link_inertia", "shoulder_link", "upper_arm_link")
        rng = np.random.default_rng(0)
        lowest = {name: math.inf for name in s.floor_filtered_links + ("forearm_link",)}
        for _ in range(400):
            s.arm.reset_joints(rng.uniform(s.arm.q_min, s.arm.q_max))
            for name in lowest:
                lo, _ = p.getAABB(s.arm.body, s.arm.link_index(name), physicsClientId=s.client)
                lowest[name] = min(lowest[name], lo[2])
        assert all(lowest[n] > 0.05 for n in s.floor_filtered_links), lowest
        assert lowest["forearm_link"] < 0.1, lowest
    with Scene(SceneConfig(arm_base_position=(0.0, -0.9, 0.0), pedestal=False)) as s:
        assert s.floor_filtered_links == ()  # on the floor every link can touch it
