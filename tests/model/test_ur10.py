"""twin.model.ur10: DH forward kinematics, the 8 closed-form IK branches, branch choice, UR rotation vectors.

FK is checked against closed forms of the UR10 (zero pose, pure base rotations) and against an independent
product of elementary transforms; rotation vectors against scipy's implementation.
"""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twin.model import ur10
from twin.model.ur10 import UR10, UR10E, UrParams

RNG_SEED = 20190520


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _rx(t):
    c, s = math.cos(t), math.sin(t)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _tr(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _fk_elementary(q, P=UR10):
    """Independent FK: the DH chain written as a product of elementary rotations and translations."""
    a = (0.0, P.a2, P.a3, 0.0, 0.0, 0.0)
    d = (P.d1, 0.0, 0.0, P.d4, P.d5, P.d6)
    al = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
    T = np.eye(4)
    for i in range(6):
        T = T @ _rz(q[i]) @ _tr(0, 0, d[i]) @ _tr(a[i], 0, 0) @ _rx(al[i])
    return T


def _random_q(rng, n):
    lo, hi = np.array(UR10.q_min), np.array(UR10.q_max)
    return rng.uniform(lo, hi, size=(n, 6))


# ---- forward kinematics ------------------------------------------------------------------------------------
@pytest.mark.parametrize("P", [UR10, UR10E], ids=["ur10", "ur10e"])
def test_zero_pose_closed_form(P):
    # all joints at zero: arm stretched along -x, wrist offsets along -y, tool z along -y
    T = ur10.fk(np.zeros(6), P)
    np.testing.assert_allclose(T[:3, 3], [P.a2 + P.a3, -(P.d4 + P.d6), P.d1 - P.d5], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)


def test_ur10_zero_pose_numbers():
    # the UR10's well-known zero pose: x = -1.1843, y = -0.256141, z = 0.0116 m, rotation vector (pi/2, 0, 0)
    pose = ur10.tcp_pose(np.zeros(6))
    np.testing.assert_allclose(pose, [-1.1843, -0.256141, 0.0116, math.pi / 2, 0, 0], atol=1e-12)


def test_base_rotation_rotates_the_zero_pose():
    T0 = ur10.fk(np.zeros(6))
    for t in (0.3, -2.0, 3.0):
        np.testing.assert_allclose(ur10.fk([t, 0, 0, 0, 0, 0]), _rz(t) @ T0, atol=1e-14)


def test_fk_matches_elementary_product_and_batches():
    rng = np.random.default_rng(RNG_SEED)
    qs = _random_q(rng, 200)
    batch = ur10.fk(qs)
    assert batch.shape == (200, 4, 4)
    for q, T in zip(qs, batch):
        np.testing.assert_allclose(T, _fk_elementary(q), atol=1e-14)
        np.testing.assert_allclose(ur10.fk(q), T, atol=0)


def test_fk_is_2pi_periodic_per_joint():
    q = np.array([0.1, -1.1, 1.4, -0.7, 2.2, -0.4])
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = 2 * math.pi
        np.testing.assert_allclose(ur10.fk(q + dq), ur10.fk(q), atol=1e-14)


def test_fk_rejects_bad_input():
    with pytest.raises(ValueError, match="6 joint angles"):
        ur10.fk([0, 0, 0])
    with pytest.raises(ValueError, match="finite"):
        ur10.fk([0, 0, math.nan, 0, 0, 0])


# ---- inverse kinematics ------------------------------------------------------------------------------------
def test_ik_all_eight_branches_round_trip():
    rng = np.random.default_rng(RNG_SEED + 1)
    n_full = 0
    for q in _random_q(rng, 400):
        T = ur10.fk(q)
        Q, valid = ur10.ik(T)
        assert Q.shape == (8, 6) and valid.shape == (8,)
        assert np.isnan(Q[~valid]).all() and not np.isnan(Q[valid]).any()
        assert valid.sum() >= 1
        for row in Q[valid]:
            np.testing.assert_allclose(ur10.fk(row), T, atol=1e-9)
        if valid.all():
            n_full += 1
            # eight genuinely different configurations
            d = np.abs(ur10._wrap_pi(Q[:, None, :] - Q[None, :, :])).max(axis=2)
            assert (d[~np.eye(8, dtype=bool)] > 1e-6).all()
    assert n_full > 200  # most random poses of the UR10 have all eight branches


def test_ik_contains_the_generating_configuration():
    rng = np.random.default_rng(RNG_SEED + 2)
    for q in _random_q(rng, 300):
        Q, valid = ur10.ik(ur10.fk(q))
        err = np.abs(ur10._wrap_pi(Q[valid] - q)).max(axis=1)
        assert err.min() < 1e-8
        b = ur10.branch_of(q)
        assert valid[b] and np.abs(ur10._wrap_pi(Q[b] - q)).max() < 1e-8


def test_branch_bits_mean_shoulder_wrist_elbow():
    T = ur10.fk([0.3, -1.2, 1.5, -1.8, -1.5, 0.4])
    Q, valid = ur10.ik(T)
    assert valid.all()
    # elbow bit flips the sign of q3; wrist bit flips the sign of q5; shoulder bit changes q1
    for b in range(0, 8, 2):
        assert Q[b, 2] == pytest.approx(-Q[b + 1, 2])
    for b in (0, 1, 4, 5):
        assert Q[b, 4] == pytest.approx(-Q[b + 2, 4])
    assert abs(ur10._wrap_pi(Q[0, 0] - Q[4, 0])) > 0.1


def test_ik_ur10e_round_trip():
    rng = np.random.default_rng(RNG_SEED + 3)
    for q in _random_q(rng, 100):
        T = ur10.fk(q, UR10E)
        Q, valid = ur10.ik(T, UR10E)
        for row in Q[valid]:
            np.testing.assert_allclose(ur10.fk(row, UR10E), T, atol=1e-9)


def test_ik_wrist_singularity_uses_q6_des():
    q = np.array([0.4, -1.0, 1.3, -1.6, 0.0, 0.7])  # q5 = 0: joints 4 and 6 parallel
    T = ur10.fk(q)
    Q, valid = ur10.ik(T, q6_des=0.7)
    assert valid.any()
    for row in Q[valid]:
        np.testing.assert_allclose(ur10.fk(row), T, atol=1e-9)
    singular = valid & (np.abs(np.sin(Q[:, 4])) < 1e-7)
    assert singular.sum() >= 2  # the generating shoulder branch, both wrist signs meet at q5 = 0
    np.testing.assert_allclose(Q[singular][:, 5], 0.7)
    got = ur10.ik_nearest(T, q + 0.01)
    assert got[5] == pytest.approx(q[5] + 0.01)  # the seed's q6 is kept, q4 absorbs the rest
    np.testing.assert_allclose(ur10.fk(got), T, atol=1e-9)


def test_ik_unreachable_and_inside_base_cylinder():
    far = ur10.pose_to_matrix(2.0, 0.5, 0.3, 0, math.pi, 0)
    Q, valid = ur10.ik(far)
    assert not valid.any() and np.isnan(Q).all()
    with pytest.raises(ValueError, match="unreachable"):
        ur10.ik_nearest(far, np.zeros(6))
    # wrist centre 5 cm from the base axis: closer than d4, no branch exists
    near = ur10.pose_to_matrix(0.05, 0.0, 0.5 + UR10.d6, 0, 0, 0)
    assert not ur10.ik(near)[1].any()


def test_ik_rejects_a_non_rotation():
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(ValueError, match="rotation"):
        ur10.ik(T)
    with pytest.raises(ValueError, match="4x4"):
        ur10.ik(np.eye(3))


def test_ik_nearest_picks_the_seed_branch_and_2pi_representative():
    rng = np.random.default_rng(RNG_SEED + 4)
    n = 0
    for q in _random_q(rng, 300):
        T = ur10.fk(q)
        Q, valid = ur10.ik(T)
        others = [ur10.wrap_to_nearest(r, q) for r in Q[valid]]
        gaps = sorted(float(np.linalg.norm(o - q)) for o in others)
        if abs(math.sin(q[4])) < 0.05 or len(gaps) < 2 or gaps[1] < 0.3:
            continue  # near a singularity two branches meet and "the seed's branch" is not well defined
        seed = q + rng.normal(0, 0.02, 6)
        got = ur10.ik_nearest(T, seed)
        np.testing.assert_allclose(got, q, atol=1e-8)
        assert np.all(got >= np.array(UR10.q_min) - 1e-12) and np.all(got <= np.array(UR10.q_max) + 1e-12)
        n += 1
    assert n > 200


def test_ik_nearest_stays_within_limits_at_the_edge():
    q = np.array([6.2, -1.0, 1.2, -1.5, -1.4, -6.2])
    seed = np.array([6.28, -1.0, 1.2, -1.5, -1.4, -6.28])
    got = ur10.ik_nearest(ur10.fk(q), seed)
    np.testing.assert_allclose(got, q, atol=1e-9)
    # a seed just inside +2 pi for an angle whose nearest representative is beyond it
    q2 = np.array([0.05, -1.0, 1.2, -1.5, -1.4, 0.0])
    got2 = ur10.ik_nearest(ur10.fk(q2), np.array([6.27, -1.0, 1.2, -1.5, -1.4, 0.0]))
    assert got2[0] <= 2 * math.pi
    np.testing.assert_allclose(ur10.fk(got2), ur10.fk(q2), atol=1e-9)


def test_wrap_to_nearest():
    got = ur10.wrap_to_nearest([-0.1, 0, 0, 0, 0, 3.0], [6.0, 0, 0, 0, 0, -3.0])
    np.testing.assert_allclose(got, [-0.1 + 2 * math.pi, 0, 0, 0, 0, 3.0 - 2 * math.pi])
    # the nearest representative of 0.1 to 6.28 would be 6.38, beyond +2 pi: it stays 0.1
    got = ur10.wrap_to_nearest([0.1, 0, 0, 0, 0, 0], [6.28, 0, 0, 0, 0, 0])
    assert got[0] == pytest.approx(0.1)


# ---- rotation vectors --------------------------------------------------------------------------------------
def test_rotvec_matches_scipy_and_round_trips():
    rng = np.random.default_rng(RNG_SEED + 5)
    for _ in range(500):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0, math.pi * (1 - 1e-6))
        rv = axis * angle
        R = ur10.rotvec_to_matrix(rv)
        np.testing.assert_allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(ur10.matrix_to_rotvec(R), rv, atol=1e-9)


@pytest.mark.parametrize("angle", [math.pi, math.pi - 1e-12, math.pi - 1e-7, 1e-10, 0.0])
def test_rotvec_edge_angles(angle):
    for axis in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [-0.2, 0.9, -0.4]):
        u = np.array(axis, dtype=float)
        u /= np.linalg.norm(u)
        R = Rotation.from_rotvec(u * angle).as_matrix()
        rv = ur10.matrix_to_rotvec(R)
        assert np.linalg.norm(rv) <= math.pi + 1e-12
        np.testing.assert_allclose(ur10.rotvec_to_matrix(rv), R, atol=1e-12)
        if angle < math.pi - 1e-9:
            np.testing.assert_allclose(rv, u * angle, atol=1e-9)


def test_pose_round_trip_and_tcp_pose():
    rng = np.random.default_rng(RNG_SEED + 6)
    for q in _random_q(rng, 100):
        T = ur10.fk(q)
        pose = ur10.tcp_pose(q)
        np.testing.assert_allclose(ur10.pose_to_matrix(*pose), T, atol=1e-12)
        np.testing.assert_allclose(pose[:3], T[:3, 3], atol=0)
    with pytest.raises(ValueError, match="pose"):
        ur10.pose_to_matrix(0, 0, math.nan, 0, 0, 0)


# ---- parameters --------------------------------------------------------------------------------------------
def test_default_params_are_the_reference_ur10():
    assert (UR10.d1, UR10.a2, UR10.a3, UR10.d4, UR10.d5, UR10.d6) == (0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922)
    np.testing.assert_allclose(UR10.qd_max, [2.094, 2.094, 3.14, 3.14, 3.14, 3.14], atol=2e-3)
    assert UR10.effort_max == (330.0, 330.0, 150.0, 56.0, 56.0, 56.0)
    assert UR10.q_max[2] == pytest.approx(math.pi) and UR10.q_max[0] == pytest.approx(2 * math.pi)
    assert (UR10E.d1, UR10E.a2, UR10E.a3, UR10E.d4, UR10E.d5, UR10E.d6) == (
        0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655)


def test_params_validation():
    with pytest.raises(ValueError, match="d4"):
        UrParams(d4=math.nan)
    with pytest.raises(ValueError, match="qd_max"):
        UrParams(qd_max=(1, 1, 1, 1, 1, 0))
    with pytest.raises(ValueError, match="2 pi"):
        UrParams(q_min=(-1,) * 6, q_max=(1,) * 6)
