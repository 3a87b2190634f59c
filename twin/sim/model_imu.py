"""The 3D model's rocking, fed to the simulated BNO055: IMU samples with their truth, for tests and benchmarks.

`simulate_run(model, phi0, duration)` integrates twin.model.dynamics' fixed-apex rocking on a fine grid, feeds
each instant's orientation, angular velocity and sensor acceleration to twin.sim.imu.SimImu, and returns the
samples with the exact zero-velocity times. It lived in the estimator until the estimator was kept to live data
(twin.estimation imports nothing from sim/).

Pure: imports no pybullet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from twin.model.dynamics import FixedApex, RockingModel
from twin.model.kinematics import closed_form_tilt
from twin.robot.interfaces import ImuSample
from twin.sim.imu import SimImu, SimImuConfig


@dataclass(frozen=True)
class SimulatedRun:
    """Truth and IMU samples of a simulated fixed-apex rocking."""

    t: np.ndarray  # truth times (fine grid), s, physics time = host clock in the simulation
    phi: np.ndarray
    dphi: np.ndarray
    theta: np.ndarray
    zero_times: tuple[float, ...]  # exact phi_dot zero crossings (physics time)
    zero_amplitudes: tuple[float, ...]  # |phi| at each zero
    samples: tuple[ImuSample, ...]
    imu_bias: tuple[float, float, float]  # the simulated gyro's zero-rate offset at the start
    latency: float  # the simulated IMU's transport latency, s
    state_delay: float = 0.0  # its mean state age behind t_device (mean sample age + gyro group delay), s


def fixed_apex_motion(model: RockingModel, t: np.ndarray, psi: np.ndarray, phi: np.ndarray, dphi: np.ndarray,
                      point_body) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R_world_body (n, 3, 3), omega_world (n, 3), acceleration of the body point (n, 3)) on a uniform grid,
    apex fixed at (0, 0, hee): closed-form tilt and rolling rates (twin.model.kinematics, vectorised), the point's
    acceleration by central second differences of its position (O(dt^2); exact point_kinematics at both ends)."""
    kin, h = model.kin, model.hee
    R, d, H = kin.R, kin.d, kin.H
    c = R - d * np.cos(phi)
    th = closed_form_tilt(kin, phi, h, np)
    sth, cth = np.sin(th), np.cos(th)
    u = H * sth - c * cth
    dth = d * np.sin(phi) * sth / u * dphi
    dps = (h * sth / u - cth) * dphi
    pp = psi + math.pi / 2
    cp, sp = np.cos(pp), np.sin(pp)
    cf, sf = np.cos(phi), np.sin(phi)
    n = len(t)
    rz = np.zeros((n, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cp, -sp, sp, cp, 1.0
    ry = np.zeros((n, 3, 3))
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 1, 1], ry[:, 2, 0], ry[:, 2, 2] = cth, sth, 1.0, -sth, cth
    rf = np.zeros((n, 3, 3))
    rf[:, 0, 0], rf[:, 0, 1], rf[:, 1, 0], rf[:, 1, 1], rf[:, 2, 2] = cf, -sf, sf, cf, 1.0
    rot = rz @ ry @ rf
    nrm = np.column_stack([cp * sth, sp * sth, cth])
    ey = np.column_stack([-sp, cp, np.zeros(n)])
    omega = dps[:, None] * np.array([0.0, 0.0, 1.0]) + dth[:, None] * ey + dphi[:, None] * nrm
    r_pt = np.asarray(point_body, dtype=float) - model.a_b
    pos = rot @ r_pt
    acc = np.empty((n, 3))
    hstep = t[1] - t[0]
    acc[1:-1] = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) / hstep ** 2
    apex = FixedApex((0.0, 0.0, h))
    for i in (0, n - 1):
        acc[i] = model.point_kinematics(apex, float(t[i]), (float(psi[i]), float(phi[i]), float(dphi[i])),
                                        point_body)[3]
    return rot, omega, acc


def simulate_run(model: RockingModel, phi0: float, duration: float, *, imu_config=None, jitter: float = 0.0,
                 seed: int = 0, fine_step: float = 1e-3) -> SimulatedRun:
    """Rocking truth from `model` (apex fixed at its hee), fed to twin.sim.imu.SimImu at every `fine_step`
    (the sensor's filters run at that rate; default imu_config: the realistic SimImuConfig(seed=seed)).

    `jitter` (s): the polls are late by a uniform [0, jitter) each (SimImuConfig.read_jitter): irregular
    t_device intervals. Samples polled before `duration` are kept."""
    cfg = imu_config or SimImuConfig(seed=seed)
    period = 1.0 / cfg.rate
    if not (0.0 <= jitter < period):
        raise ValueError(f"jitter must be in [0, {period}) s, got {jitter!r}")
    if jitter > 0:
        cfg = replace(cfg, read_jitter=jitter)
    imu = SimImu(cfg)
    h = model.hee
    t_end = duration + cfg.latency + 2 * period
    tf = np.arange(0.0, t_end + 1e-12, fine_step)
    tr = model.simulate_fixed(phi0, float(tf[-1]), t_eval=tf, outputs=False)
    rot, omega, acc = fixed_apex_motion(model, tf, tr.psi, tr.phi, tr.dphi, cfg.mount_position)
    out: list[ImuSample] = []
    for i in range(len(tf)):
        out.extend(imu.update(float(tf[i]), rot[i], omega[i], acc[i]))
    n_keep = int(duration * cfg.rate - 1e-9) + 1
    out = [s for s in out if s.seq < n_keep and s.t_device - cfg.device_clock_offset < duration]
    k = tf <= duration + 1e-12
    ev = tuple(e for e in tr.events if e < duration - 0.05)
    amps = tuple(float(abs(np.interp(e, tf, tr.phi))) for e in ev)
    theta = np.array([model.kin.tilt(float(p), h) for p in tr.phi[k]])
    return SimulatedRun(t=tf[k], phi=tr.phi[k], dphi=tr.dphi[k], theta=theta, zero_times=ev, zero_amplitudes=amps,
                        samples=tuple(out), imu_bias=tuple(float(b) for b in imu.gyro_bias), latency=cfg.latency,
                        state_delay=cfg.mean_state_delay)


__all__ = ["SimulatedRun", "fixed_apex_motion", "simulate_run"]
