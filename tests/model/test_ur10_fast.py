"""twin.model.ur10_fast against the reference twin.model.ur10: the same poses, branches and nearest choice."""
from __future__ import annotations

import math

import numpy as np
import pytest

from twin.model import ur10, ur10_fast


@pytest.mark.parametrize("params", [ur10.UR10, ur10.UR10E], ids=["ur10", "ur10e"])
def test_fk_equals_the_reference(params):
    rng = np.random.default_rng(1)
    for q in rng.uniform(-2 * math.pi, 2 * math.pi, (500, 6)):
        np.testing.assert_allclose(ur10_fast.fk(q, params), ur10.fk(q, params), atol=1e-13, rtol=0)


@pytest.mark.parametrize("params", [ur10.UR10, ur10.UR10E], ids=["ur10", "ur10e"])
def test_ik_branches_and_nearest_equal_the_reference(params):
    rng = np.random.default_rng(2)
    n_sing = 0
    for q in rng.uniform(-math.pi, math.pi, (400, 6)):
        if rng.random() < 0.05:
            q[4] = 0.0  # wrist singularity: q6 from the reference
            n_sing += 1
        T = ur10.fk(q, params)
        Q, valid = ur10.ik(T, params, q6_des=float(q[5]))
        fast = ur10_fast.ik_all(T, params, q6_des=float(q[5]))
        for b in range(8):
            assert (fast[b] is not None) == bool(valid[b])
            if valid[b]:
                np.testing.assert_allclose(fast[b], Q[b], atol=1e-9)
        ref = rng.uniform(-math.pi, math.pi, 6)
        np.testing.assert_allclose(ur10_fast.ik_nearest(T, ref, params), ur10.ik_nearest(T, ref, params), atol=1e-9)
    assert n_sing > 0


def test_unreachable_pose_raises():
    T = np.eye(4)
    T[:3, 3] = (3.0, 0.0, 0.5)
    with pytest.raises(ValueError, match="unreachable"):
        ur10_fast.ik_nearest(T, np.zeros(6))


def test_tcp_pose_and_matrix_to_pose_equal_the_reference():
    rng = np.random.default_rng(3)
    qs = list(rng.uniform(-math.pi, math.pi, (300, 6)))
    qs += [np.array([0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0]), np.zeros(6)]  # near-identity and pi cases
    for q in qs:
        ref = ur10.tcp_pose(q)
        np.testing.assert_allclose(ur10_fast.tcp_pose(q), ref, atol=1e-12)
        np.testing.assert_allclose(ur10_fast.matrix_to_pose(ur10.fk(q)), ref, atol=1e-12)


def test_rotvec_of_rows_equals_the_reference_for_small_relative_rotations():
    """The emulator's actual_TCP_speed: the rotation between two periods' tool0 (R @ R_prev.T), angles 1e-9..1 rad."""
    rng = np.random.default_rng(5)
    for q in rng.uniform(-math.pi, math.pi, (200, 6)):
        dq = rng.normal(size=6) * 10.0 ** rng.uniform(-9, 0)
        R1, R0 = ur10.fk(q + dq)[:3, :3], ur10.fk(q)[:3, :3]
        rel = R1 @ R0.T
        got = ur10_fast.rotvec_of_rows(*(tuple(float(v) for v in rel[i]) for i in range(3)))
        np.testing.assert_allclose(got, ur10.matrix_to_rotvec(rel), atol=1e-12)
