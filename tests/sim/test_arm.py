"""twin.sim.arm.Ur10Arm: PyBullet UR10 vs the analytic model (FK, gravity torques, servo law), limits, hygiene."""
import math

import numpy as np
import pybullet as p
import pytest

from twin.model import ur10
from twin.sim.arm import Ur10Arm
from twin.robot.interfaces import SimulatedArm

G = 9.81
# docs/sources.md s5 (Universal_Robots_ROS2_Description physical_parameters.yaml): masses and centres of mass in
# the ROS link frames, shoulder .. wrist_3. Written out here, independently of urdf/ur10.urdf.
MASSES = (7.1, 12.7, 4.27, 2.0, 2.0, 0.365)
COMS = ((0.021, -0.027, 0.0), (-0.232, 0.0, 0.158), (-0.3323, 0.0, 0.068),
        (0.0, -0.018, 0.007), (0.0, 0.018, -0.007), (0.0, 0.0, -0.026))


@pytest.fixture(scope="module")
def pedestal_arm():
    """One client for the module: an arm on a 0.8 m pedestal, turned 40 deg, no floor (no contacts)."""
    arm = Ur10Arm.standalone(floor=False, base_position=(0.4, -0.3, 0.8), base_yaw=math.radians(40))
    yield arm
    arm.close()


def _link_frames(q):
    """World-free ROS link frames (shoulder..wrist_3) in `base`: link_i = DH_i inv(Tx(a_i) Rx(alpha_i))."""
    frames = ur10.fk_all(q)
    out = []
    for i in range(6):
        out.append(frames[i] @ np.linalg.inv(ur10.dh_transform(0.0, 0.0, ur10.UR10.a[i], ur10.UR10.alpha[i])))
    return out


def _gravity_torques(q, base_to_world):
    """Motor torques that hold the arm still against gravity: tau_j = -sum_k ((c_k - o_j) x m_k g) . z_j."""
    Tb = base_to_world
    links = [Tb @ T for T in _link_frames(q)]
    coms = [(L @ np.array([*c, 1.0]))[:3] for L, c in zip(links, COMS)]
    g = np.array([0.0, 0.0, -G])
    tau = np.zeros(6)
    for j in range(6):
        o, z = links[j][:3, 3], links[j][:3, 2]  # joint j turns link j about its own z through its origin
        tau[j] = -sum(np.cross(coms[k] - o, MASSES[k] * g) @ z for k in range(j, 6))
    return tau


def test_implements_the_protocol(pedestal_arm):
    assert isinstance(pedestal_arm, SimulatedArm)
    assert pedestal_arm.time_step == 1e-3


def test_limits_read_from_the_urdf_are_the_one_source(pedestal_arm):
    """The arm servos with the limits PyBullet reads from urdf/ur10.urdf; they are twin.model.ur10.UR10's."""
    arm = pedestal_arm
    np.testing.assert_allclose(arm.q_min, ur10.UR10.q_min, rtol=0, atol=1e-15)
    np.testing.assert_allclose(arm.q_max, ur10.UR10.q_max, rtol=0, atol=1e-15)
    np.testing.assert_allclose(arm.qd_max, ur10.UR10.qd_max, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(arm.effort_max, ur10.UR10.effort_max)


def test_pybullet_tool0_equals_analytic_fk_1000_configurations(pedestal_arm):
    arm = pedestal_arm
    rng = np.random.default_rng(7)
    qs = rng.uniform(arm.q_min, arm.q_max, size=(1000, 6))
    Tb = arm.base_to_world()
    np.testing.assert_allclose(arm.link_pose_world("base"), Tb, atol=1e-12)
    worst_p = worst_r = 0.0
    for q in qs:
        arm.reset_joints(q)
        T = arm.tool0_pose()
        F = ur10.fk(q)
        worst_p = max(worst_p, float(np.abs(T[:3, 3] - F[:3, 3]).max()))
        worst_r = max(worst_r, float(np.abs(T[:3, :3] - F[:3, :3]).max()))
    assert worst_p < 1e-6 and worst_r < 1e-6
    # and in the world: base_to_world @ fk
    np.testing.assert_allclose(arm.tool0_pose_world(), Tb @ ur10.fk(qs[-1]), atol=1e-9)


def test_holding_torques_equal_analytic_gravity_torques(pedestal_arm):
    arm = pedestal_arm
    for q in ([0.4, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0, -0.6, 1.1, -2.0, 1.2, 0.3], [-2.0, -2.2, -1.0, 0.5, -0.7, 2.0]):
        arm.reset_joints(q)
        arm.step(0.3)  # settle: the servo is a velocity loop, it holds with a tiny position sag
        tau = np.array(arm.joint_torques())
        expect = _gravity_torques(np.array(arm.joint_positions()), arm.base_to_world())
        assert np.all(np.abs(expect) < arm.effort_max)  # these poses are holdable
        np.testing.assert_allclose(tau, expect, atol=1e-3 + 1e-4 * np.abs(expect).max())
        assert np.abs(np.array(arm.joint_positions()) - q).max() < 1e-5


def test_servo_is_a_first_order_lag_of_the_documented_constant():
    # small steps, no gravity: speed kp * e / dt with kp = dt / tau, so e_n = e_0 (1 - kp)^n exactly
    with Ur10Arm.standalone(gravity=0.0, floor=False, servo_time_constant=0.02) as arm:
        q0 = np.array([0.3, -1.0, 1.2, -1.5, -1.4, 0.2])
        arm.reset_joints(q0)
        # wrists only: a step of the big joints is effort-limited (e.g. the elbow would need ~300 N m)
        e0 = np.array([0, 0, 0, 0.004, -0.004, 0.004])
        arm.set_joint_targets(q0 + e0)
        kp = arm.time_step / 0.02
        for n in range(1, 41):
            arm.step(arm.time_step)
            e = np.array(arm.joint_positions()) - (q0 + e0)
            # 1 % of the step: the motors are solved together by PyBullet's iterative solver, which leaves a
            # residual that does not scale with the step (measured 0.4-0.5 % on wrist 1 at 4 and 0.4 mrad,
            # 0.06 % on wrist 2, 0.002 % on wrist 3); a wrong gain (kp off by 10 %) misses by ~4 % here.
            np.testing.assert_allclose(e[3:], -e0[3:] * (1 - kp) ** n, atol=1e-2 * abs(e0).max())


def test_one_second_of_noisy_commands_is_clean_capped_and_deterministic(capfd):
    capfd.readouterr()  # drop anything printed before (pybullet's import banner)

    def run():
        rng = np.random.default_rng(11)
        arm = Ur10Arm.standalone(base_position=(0.0, 0.0, 0.9))
        q = np.array(arm.DEFAULT_Q0)
        lo, hi = arm.q_min + 0.2, arm.q_max - 0.2
        # one speed cap per run, two entries above the URDF limits (they must be clipped to them)
        caps = np.array([0.8, 3.0, 1.5, 5.0, 2.0, 2.5])
        cap = np.minimum(caps, arm.qd_max)
        trace, ratio_free, ratio_sat, torque_ratio, n_sat, n_near_cap = [], 0.0, 0.0, 0.0, 0, 0
        for k in range(125):  # 125 Hz commands for 1 s, 8 physics steps each
            cmd = np.clip(q + rng.normal(0.0, 0.3, 6), lo, hi)
            arm.set_joint_targets(cmd, caps)
            for _ in range(8):
                arm.step(arm.time_step)
                qd = np.array(arm.joint_velocities())
                tau = np.array(arm.joint_torques())
                r = np.abs(qd) / cap
                sat = np.abs(tau) >= arm.effort_max * (1 - 1e-9)
                if (~sat).any():
                    ratio_free = max(ratio_free, float(r[~sat].max()))
                if sat.any():
                    ratio_sat = max(ratio_sat, float(r[sat].max()))
                n_sat += int(sat.sum())
                n_near_cap += int(np.sum((r > 0.95) & ~sat))
                torque_ratio = max(torque_ratio, float(np.max(np.abs(tau) / arm.effort_max)))
                trace.append(np.concatenate([arm.joint_positions(), qd]))
        t = arm.time
        arm.close()
        return np.array(trace), ratio_free, ratio_sat, torque_ratio, n_sat, n_near_cap, t

    trace, ratio_free, ratio_sat, torque_ratio, n_sat, n_near_cap, t = run()
    assert t == pytest.approx(1.0)
    assert np.all(np.isfinite(trace))
    assert torque_ratio <= 1.0 + 1e-9  # the motor impulse is bounded by effort * dt: efforts are limited
    # The motor's speed target is clipped to the cap. A joint whose motor still has torque in hand keeps
    # within it up to the residual of the iterative multibody solve (measured 0.15 % with neighbours
    # saturated); 1 % leaves room and still catches a missing cap (the servo then asks for kp e / dt, up to
    # ~30 rad/s here). The check is not vacuous: many unsaturated samples run at > 95 % of the cap.
    assert ratio_free < 1.01 and n_near_cap > 50
    # A joint whose motor is at its effort limit cannot hold its cap against the coupling from the others
    # (the forearm is flung when the shoulder brakes at 330 N m): measured up to ~1.5 x the cap, physical, so
    # only recorded. That saturation really happens under these commands:
    assert n_sat > 0 and ratio_sat > 0
    trace2, *_ = run()
    assert np.array_equal(trace, trace2)  # deterministic, bit for bit
    out, err = capfd.readouterr()
    lines = [ln for ln in (out + err).splitlines() if ln.strip() and not ln.startswith("pybullet build time")]
    assert lines == []  # no b3Warning (e.g. missing inertia) and nothing else


def test_speed_cap_binds_on_a_long_move():
    with Ur10Arm.standalone(gravity=0.0, floor=False) as arm:
        q0 = np.array([0.0, -1.5, 1.0, -1.0, -1.5, 0.0])
        arm.reset_joints(q0)
        cap = np.array([0.5, 0.4, 0.8, 1.0, 1.2, 2.0])
        arm.set_joint_targets(q0 + 1.0, cap)
        peak = np.zeros(6)
        for _ in range(400):
            arm.step(arm.time_step)
            peak = np.maximum(peak, np.abs(arm.joint_velocities()))
        assert np.all(peak <= cap * (1 + 1e-3))
        assert np.all(peak >= cap * 0.99)  # the cap, not something else, limits the speed


def test_set_is_not_reset():
    with Ur10Arm.standalone(floor=False) as arm:
        q0 = np.array(arm.joint_positions())
        arm.set_joint_targets(q0 + 0.1)
        assert arm.joint_positions() == tuple(q0)  # a target moves nothing until stepped
        arm.step(0.002)
        assert np.abs(np.array(arm.joint_positions()) - q0).max() > 0
        q1 = q0 - 0.2
        arm.reset_joints(q1)
        np.testing.assert_allclose(arm.joint_positions(), q1, atol=1e-15)
        assert arm.joint_velocities() == (0.0,) * 6
        assert arm.joint_targets() == tuple(q1)  # and it is held there


def test_step_counts_steps_and_time():
    with Ur10Arm.standalone(floor=False, time_step=2e-3) as arm:
        arm.step(0.0104)  # round(5.2) = 5 steps
        assert arm.time == pytest.approx(0.010)
        arm.step(0.0)
        assert arm.time == pytest.approx(0.010)
        with pytest.raises(ValueError, match="duration"):
            arm.step(-1.0)


def test_given_client_is_used_not_created(monkeypatch):
    client = p.connect(p.DIRECT)
    try:
        def no_connect(*a, **k):
            raise AssertionError("Ur10Arm must not create a client when one is given")

        monkeypatch.setattr(p, "connect", no_connect)
        arm = Ur10Arm(client, base_position=(1.0, 2.0, 0.5), base_yaw=1.0)
        assert arm.client == client
        assert p.getNumBodies(physicsClientId=client) == 1
        arm.close()  # does not disconnect a client it does not own
        assert p.isConnected(physicsClientId=client)
        assert p.getPhysicsEngineParameters(physicsClientId=client)["fixedTimeStep"] == pytest.approx(1e-3)
    finally:
        p.disconnect(physicsClientId=client)


def test_link_index(pedestal_arm):
    assert pedestal_arm.link_index("base_link") == -1
    names = {p.getJointInfo(pedestal_arm.body, j, physicsClientId=pedestal_arm.client)[12].decode(): j
             for j in range(p.getNumJoints(pedestal_arm.body, physicsClientId=pedestal_arm.client))}
    for n in ("tool0", "wrist_3_link", "base", "flange"):
        assert pedestal_arm.link_index(n) == names[n]
    with pytest.raises(ValueError, match="no link named"):
        pedestal_arm.link_index("gripper")


def test_bad_input_is_refused_and_loses_nothing(pedestal_arm):
    arm = pedestal_arm
    arm.reset_joints(arm.DEFAULT_Q0)
    before = arm.joint_targets()
    with pytest.raises(ValueError, match="6 numbers"):
        arm.set_joint_targets([0, 0, 0])
    with pytest.raises(ValueError, match="finite"):
        arm.set_joint_targets([0, 0, math.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="elbow_joint"):
        arm.set_joint_targets([0, 0, 3.5, 0, 0, 0])
    with pytest.raises(ValueError, match="qd_max"):
        arm.set_joint_targets(arm.DEFAULT_Q0, [1, 1, 1, 1, 1, -1])
    with pytest.raises(ValueError, match="q"):
        arm.reset_joints([7.0, 0, 0, 0, 0, 0])
    assert arm.joint_targets() == before
    with pytest.raises(ValueError, match="client"):
        Ur10Arm(12345)
    with pytest.raises(ValueError, match="time_step"):
        Ur10Arm.standalone(time_step=0.0)
    with pytest.raises(ValueError, match="base_position"):
        Ur10Arm.standalone(base_position=(0, 0))
