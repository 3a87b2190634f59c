"""The model-driven motion source: its sensor acceleration is the second derivative of the sensor's position,
its angular velocity the derivative of its rotation."""
import math

import numpy as np

from twin.model.dynamics import FixedApex
from twin.model.motion import default_row1_motion


def test_accel_and_omega_are_derivatives_of_pose():
    m = default_row1_motion(rock=math.radians(14))
    model, sensor = m.model, m.sensor_body
    h = 1e-3
    ts = [0.3 - h, 0.3, 0.3 + h]
    poses = []
    for t in ts:
        rot, w, acc = m(t)
        _, phi, dphi, psi = m.state()
        _, _, pos, _ = model.point_kinematics(FixedApex((0, 0, model.hee)), t, (psi, phi, dphi), sensor)
        poses.append((rot, w, acc, pos))
    num_acc = (poses[2][3] - 2 * poses[1][3] + poses[0][3]) / h**2
    assert np.allclose(num_acc, poses[1][2], atol=2e-5)
    # omega from the rotation's derivative: skew(w) = R_dot R^T
    rdot = (poses[2][0] - poses[0][0]) / (2 * h)
    skew = rdot @ poses[1][0].T
    w_num = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    assert np.allclose(w_num, poses[1][1], atol=1e-5)
    assert np.linalg.norm(poses[1][1]) > 0.1  # it is moving
