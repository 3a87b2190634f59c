"""Rocking-state estimator: an unscented Kalman filter (filterpy 2.0.0) on the BNO055's quaternion and gyro.

State (8): x = [phi, phi_dot, theta, theta_dot, psi_dot, b_x, b_y, b_z]
    phi, theta  rocking angle and tilt (twin.model.kinematics convention R = Rz(psi) Rz(pi/2) Ry(theta) Rz(phi))
    theta_dot, psi_dot  tilt and heading rates
    b           gyro zero-rate offset, sensor frame, rad/s

Process model (per sample interval dt from t_device deltas, in sub-steps of at most `max_substep`, explicit
midpoint rule):
    phi_ddot = -(0.5 M' phi_dot^2 + V' + c kd phi_dot) / M      the exact reduced fixed-apex dynamics of
               twin.model.dynamics.RockingModel at the apex height hee, tabulated on a fine phi grid at construction
               (linear interpolation; the tabulation error is checked in the tests),
    theta_dot = k_theta(phi, theta) phi_dot + e_theta,  psi_dot = k_psi(phi, theta) phi_dot + e_psi
               where k_theta = v sin(theta) / u and k_psi = h sin(theta) / u - cos(theta) are the rolling
               kinematics (twin.model.kinematics) written in (phi, theta) alone (u, v, h from phi and theta), so theta
               is free and follows the rolling coupling; e_theta, e_psi are first-order Gauss-Markov deviations
               (time constant `rate_dev_tau`, sd `rate_dev_sd`) that absorb apex motion and model error,
    b           random walk.
Measurements (one sample: z = [theta_m, phi_m, gyro_x, gyro_y, gyro_z]):
    quaternion -> gravity's direction in the sensor frame (third row of R_ws: independent of the quaternion's
               sign and of the IMUPLUS relative heading) -> body frame through the mount -> theta_m, phi_m from
               g_b = Rz(-phi) (-sin theta, 0, cos theta);
    gyro     = R_bs^T omega_b + b, with omega_b = R_wb^T angular_velocity_world(...) written out:
               omega_b = psi_dot (-s_th c_ph, s_th s_ph, c_th) + theta_dot (s_ph, c_ph, 0) + phi_dot (0, 0, 1)
               (never the body gyro components used as Euler rates).
Robustness: the angle pair and the gyro triple are gated separately on their normalised innovation squared
(chi-square thresholds `gate_angles`, `gate_gyro`); a rejected group is left out of that update and counted.
After `max_rejects` consecutive rejections of the angles the filter re-initialises from the measurement
(counted). Samples with non-finite fields, a non-increasing t_device, or a gap longer than `max_gap` are
handled (skipped, skipped, re-initialisation) and counted; missing samples (sequence gaps) simply lengthen dt.

Speed: filterpy's UnscentedKalmanFilter evaluates fx and hx one sigma point at a time in Python (~190 us per
predict+update even with trivial models on this machine); `_BatchUKF` keeps filterpy's predict, sigma-point
weights and unscented transform but evaluates the models on all sigma points at once (numpy) and does the
(gated) update in a few matrix products.

This module imports no pybullet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.linalg.lapack import dposv, dpotrf

from twin.config import load_toml
from twin.model.dynamics import RockingModel
from twin.model.geometry import load_preset
from twin.robot.interfaces import ImuSample
from twin.estimation.mount import MountConfig

NX = 8
NZ = 5
SEQ_MODULUS = 1 << 16


# ---- configuration -----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the rocking-state estimator. SI units and radians. TOML: an [estimator] table or top level."""

    preset: str = "cad_1p04kg"  # twin.model.geometry preset name or path
    ab: float = 1.35  # m, B to the caged apex along the rod
    hee: float = 1.26  # m, apex height
    damping: float = 0.075  # N m s/rad, viscous damper about A-G (to be calibrated on the real object)
    angle_noise: float = math.radians(0.25)  # rad, white sd of theta_m and phi_m from the fused quaternion
    sample_delay: float = 0.012  # s, mean age of a sample's state behind its t_device: BNO055 polled unsynchronised
    #                              (mean 5 ms of a uniform 0-10 ms) + the 32 Hz gyro filter's group delay (7.0 ms)
    sample_age_sd: float = 0.010 / math.sqrt(12.0)  # s, sd of the per-sample age (uniform over 10 ms): its
    #                              effect (rate x age) is added to the measurement noise
    tilt_error_sd: float = math.radians(2.0)  # rad, sd of a Gauss-Markov error of (theta_m, phi_m): the fused
    #                              quaternion's tilt error (accel mistaken for tilt, offsets); 0: off (8 states)
    tilt_error_tau: float = 1.0  # s, its correlation time (~ the fusion's accel correction time constant)
    gyro_noise: float = math.radians(0.11)  # rad/s, sd per axis (0.1 deg/s rms + 1/16 deg/s quantisation)
    accel_noise: float = 0.05  # rad/s^2/sqrt(Hz): white phi_ddot model error (continuous spectral density sqrt)
    tilt_noise: float = math.radians(0.2)  # rad/sqrt(s): random walk of theta off the rolling coupling
    rate_dev_sd: float = 0.002  # rad/s, steady-state sd of the theta_dot / psi_dot deviations (apex held)
    rate_dev_sd_moving: float = 0.5  # rad/s, the psi_dot deviation while the arm moves the apex (apex_moving())
    accel_noise_moving: float = 1.0  # rad/s^2/sqrt(Hz): phi_ddot model error while the apex moves (the counter-roll)
    angle_noise_moving: float = math.radians(2.0)  # rad, phi_m / theta_m sd while the apex accelerates (the
    #                              fusion takes the apex's acceleration for tilt: 3 deg seen on a 0.4 s, 10 cm move)
    rate_dev_tau: float = 0.3  # s, their correlation time
    bias_sd0: float = math.radians(1.0)  # rad/s, initial sd of each bias (BNO055 zero-rate offset, typical)
    bias_walk: float = math.radians(0.01)  # rad/s/sqrt(s)
    gate_angles: float = 18.4  # NIS threshold, 2 dof (chi-square, p = 1e-4)
    gate_gyro: float = 21.1  # NIS threshold, 3 dof (chi-square, p = 1e-4)
    max_rejects: int = 10  # consecutive angle rejections before re-initialising
    max_gap: float = 0.5  # s of t_device without samples before re-initialising
    max_substep: float = 0.01  # s, process-model sub-step
    table_step: float = 5e-4  # rad, phi grid of the tabulated dynamics
    table_range: float = math.radians(60.0)  # rad, |phi| covered by the table (clamped beyond)
    sigma_alpha: float = 1.0
    sigma_beta: float = 2.0
    sigma_kappa: float = 0.0

    def __post_init__(self):
        for name in ("ab", "hee", "angle_noise", "gyro_noise", "accel_noise", "rate_dev_tau", "bias_sd0", "tilt_error_tau",
                     "gate_angles", "gate_gyro", "max_gap", "max_substep", "table_step", "table_range",
                     "sigma_alpha"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"estimator {name} must be a positive number, got {v!r}")
        for name in ("damping", "tilt_noise", "rate_dev_sd", "rate_dev_sd_moving", "accel_noise_moving",
                     "angle_noise_moving", "bias_walk", "sigma_beta",
                     "sample_delay", "sample_age_sd", "tilt_error_sd"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"estimator {name} must be a non-negative number, got {v!r}")
        if not (isinstance(self.max_rejects, int) and self.max_rejects > 0):
            raise ValueError(f"estimator max_rejects must be a positive integer, got {self.max_rejects!r}")
        if self.hee >= self.ab:
            raise ValueError(f"estimator hee = {self.hee} m must be below ab = {self.ab} m")


def load_estimator_config(path: str | Path) -> EstimatorConfig:
    import tomllib

    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    return load_toml(EstimatorConfig, path, table="estimator" if "estimator" in data else None)


# ---- tabulated reduced dynamics ----------------------------------------------------------------------------------
class ReducedTable:
    """phi_ddot(phi, phi_dot) of RockingModel's reduced fixed-apex form at one apex height, tabulated.

    phi_ddot = -(a(phi) phi_dot^2 + b(phi) + damping * e(phi) phi_dot) with a = M'/(2M), b = V'/M, e = kd/M,
    linear interpolation on a uniform phi grid (clamped outside it). Also V(phi) and M(phi) for energies.
    """

    def __init__(self, model: RockingModel, h: float, step: float = 5e-4, span: float = math.radians(60.0),
                 damping: float | None = None):
        n = int(math.ceil(span / step))
        self.phi0 = -n * step
        self.step = step
        self.grid = np.arange(-n, n + 1) * step
        terms = np.array([model.reduced_terms(float(p), h) for p in self.grid])
        m, dm, v, dv, kd = terms.T
        self.a = 0.5 * dm / m
        self.b = dv / m
        self.e = kd / m
        self.m = m
        self.v = v
        self.damping = model.damping if damping is None else float(damping)
        self.h = h
        self._al, self._bl, self._el = self.a.tolist(), self.b.tolist(), self.e.tolist()
        self._n = len(self.grid)
        coef = np.vstack([self.a, self.b, self.damping * self.e])
        self._c0 = coef[:, :-1].copy()  # value at the left node of each cell
        self._c1 = np.diff(coef, axis=1)  # slope per cell

    def accel(self, phi: np.ndarray, w: np.ndarray) -> np.ndarray:
        """phi_ddot for arrays (linear interpolation, clamped at the table's ends)."""
        x = np.clip((phi - self.phi0) * (1.0 / self.step), 0.0, self._n - 1.000001)
        i = x.astype(np.intp)
        f = x - i
        a, b, e = self._c0[:, i] + f * self._c1[:, i]
        return -((a * w + e) * w + b)

    def accel_scalar(self, phi: float, w: float) -> float:
        x = (phi - self.phi0) / self.step
        i = int(x)
        if i < 0:
            i, f = 0, 0.0
        elif i >= self._n - 1:
            i, f = self._n - 2, 1.0
        else:
            f = x - i
        al, bl, el = self._al, self._bl, self._el
        a = al[i] + f * (al[i + 1] - al[i])
        b = bl[i] + f * (bl[i + 1] - bl[i])
        e = el[i] + f * (el[i + 1] - el[i])
        return -(a * w * w + b + self.damping * e * w)

    def energy(self, phi: float, w: float) -> float:
        return 0.5 * float(np.interp(phi, self.grid, self.m)) * w * w + float(np.interp(phi, self.grid, self.v))


# ---- the filter ---------------------------------------------------------------------------------------------------
class _BatchSigmaPoints(MerweScaledSigmaPoints):
    """Van der Merwe's scaled sigma points (filterpy's weights), built without a Python loop."""

    def sigma_points(self, x, P):
        lam = self.alpha ** 2 * (self.n + self.kappa) - self.n
        U, info = dpotrf((lam + self.n) * P, lower=0, clean=1)
        if info != 0:  # not positive definite (round-off): symmetrise and regularise
            Ps = 0.5 * (P + P.T) + 1e-12 * np.eye(self.n)
            U, info = dpotrf((lam + self.n) * Ps, lower=0, clean=1)
            if info != 0:
                raise np.linalg.LinAlgError("state covariance is not positive definite")
        x = np.asarray(x, dtype=float)
        return np.vstack([x, x + U, x - U])  # rows of U: U^T U = (lam + n) P


class _BatchUKF(UnscentedKalmanFilter):
    """filterpy's UKF with the process model applied to all sigma points at once."""

    fx_batch = None  # set by RockingEstimator

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = self.fx_batch(sigmas, dt)


@dataclass(frozen=True)
class RockingEstimate:
    """The filter's state after one sample (time stamps of that sample)."""

    t_device: float
    t_host: float
    phi: float
    phi_dot: float
    theta: float
    theta_dot: float
    psi_dot: float
    gyro_bias: tuple[float, float, float]
    phi_sd: float
    phi_dot_sd: float
    used_angles: bool
    used_gyro: bool
    reset: bool = False
    t_state: float | None = None  # device-clock instant the state describes: t_device - sample_delay (None: t_device)

    def to_dict(self) -> dict:
        return {
            "t_device": self.t_device, "t_host": self.t_host, "phi": self.phi, "phi_dot": self.phi_dot,
            "theta": self.theta, "theta_dot": self.theta_dot, "psi_dot": self.psi_dot,
            "gyro_bias": list(self.gyro_bias), "phi_sd": self.phi_sd, "phi_dot_sd": self.phi_dot_sd,
            "used_angles": self.used_angles, "used_gyro": self.used_gyro, "reset": self.reset,
            "t_state": self.t_device if self.t_state is None else self.t_state,
        }


@dataclass
class EstimatorStats:
    samples: int = 0
    updates: int = 0
    rejected_angles: int = 0
    rejected_gyro: int = 0
    missing: int = 0  # samples missing by the sequence counter
    invalid: int = 0  # non-finite fields or a zero quaternion
    non_monotonic: int = 0  # t_device not after the previous sample
    resets: int = 0  # re-initialisations (first sample not counted)


def _nis2(S, y) -> float:
    """y[:2]^T S[:2, :2]^-1 y[:2] in closed form."""
    a, b, c = S[0, 0], S[0, 1], S[1, 1]
    y0, y1 = y[0], y[1]
    return float((c * y0 * y0 - 2 * b * y0 * y1 + a * y1 * y1) / (a * c - b * b))


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class RockingEstimator:
    """Feeds on twin.robot.interfaces.ImuSample; `update(sample)` returns a RockingEstimate (or None if skipped)."""

    def __init__(self, config: EstimatorConfig | None = None, mount: MountConfig | None = None,
                 model: RockingModel | None = None):
        self.config = cfg = config or EstimatorConfig()
        self.mount = mount or MountConfig()
        if model is None:
            model = RockingModel(load_preset(cfg.preset), cfg.ab, cfg.hee, damping=cfg.damping)
        self.model = model
        kin = model.kin
        self.R, self.d, self.H = kin.R, kin.d, kin.H
        self.table = ReducedTable(model, cfg.hee, cfg.table_step, cfg.table_range, damping=cfg.damping)
        self.r_bs = self.mount.matrix
        self._rb = [float(v) for v in self.r_bs.ravel()]
        self.nx = NX + (2 if cfg.tilt_error_sd > 0 else 0)  # + (e_theta, e_phi) of the fused tilt
        pts = _BatchSigmaPoints(self.nx, cfg.sigma_alpha, cfg.sigma_beta, cfg.sigma_kappa)
        self.ukf = _BatchUKF(self.nx, NZ, 0.01, None, None, pts)
        self.ukf.fx_batch = self._fx
        self._Rm = np.diag([cfg.angle_noise ** 2] * 2 + [cfg.gyro_noise ** 2] * 3)
        self.stats = EstimatorStats()
        self._t: float | None = None
        self._seq: int | None = None
        self._rejects = 0
        self.last_nis = (0.0, 0.0)
        self._moving = False
        self._held = False
        self.last_z: np.ndarray | None = None  # the last sample's measurement [theta_m, phi_m, gyro x y z]

    def apex_moving(self, moving: bool) -> None:
        """Tell the filter the arm is moving the apex horizontally (True) or holding it (False).

        A horizontal apex move keeps the apex height, so the tilt stays the closed-form function of phi and h
        (the rim on the floor, the apex h above it: theta = tilt(phi, h), whatever the apex's horizontal motion)
        and the theta_dot coupling holds; what no longer holds is the heading rate (the object yaws with the
        move: the psi_dot deviation gets `rate_dev_sd_moving`, its covariance opened up once) and the free
        rocking dynamics (the counter-roll: phi_ddot gets `accel_noise_moving`); the fused angles carry the
        apex's acceleration (their noise becomes `angle_noise_moving`); the gyro is not gated."""
        moving = bool(moving)
        cfg = self.config
        if moving and not self._moving and self._t is not None:
            self.ukf.P[4, 4] += cfg.rate_dev_sd_moving ** 2
        if moving != self._moving:
            ang = cfg.angle_noise_moving if moving else cfg.angle_noise
            self._Rm = np.diag([ang ** 2] * 2 + [cfg.gyro_noise ** 2] * 3)
        self._moving = moving

    def held(self, held: bool) -> None:
        """Tell the filter something other than the rim and the apex holds the object (a hand before the
        release: True) or not (False). While held, the rocking dynamics is switched off in the process model
        (phi_ddot = 0, the accel_noise random walk only): otherwise gravity's pull in the model argues with a
        rest the sensor sees, and the filter drags phi towards 0 and pushes the difference into the gyro biases."""
        self._held = bool(held)

    # -- models (vectorised over sigma points, rows of S) ----------------------------------------------------
    def _coupling(self, phi, th):
        R, d, H = self.R, self.d, self.H
        cph, sph = np.cos(phi), np.sin(phi)
        cth, sth = np.cos(th), np.sin(th)
        c = R - d * cph
        u = np.maximum(H * sth - c * cth, 1e-3)
        h = H * cth + c * sth
        return d * sph * sth / u, h * sth / u - cth

    def _fx(self, S, dt):
        cfg = self.config
        S = np.array(S, dtype=float, copy=True)
        phi, w, th = S[:, 0], S[:, 1], S[:, 2]
        kth, kps = self._coupling(phi, th)
        eth = S[:, 3] - kth * w
        eps = S[:, 4] - kps * w
        n = max(1, int(math.ceil(dt / cfg.max_substep - 1e-9)))
        hs = dt / n
        decay = math.exp(-hs / cfg.rate_dev_tau)
        tab = self.table
        held = self._held
        for _ in range(n):
            # (phi, phi_dot): explicit midpoint rule; theta: Heun's rule on the rolling coupling
            a1 = 0.0 if held else tab.accel(phi, w)
            wm = w + 0.5 * hs * a1
            a2 = 0.0 if held else tab.accel(phi + 0.5 * hs * w, wm)
            thd0 = kth * w + eth
            phi = phi + hs * wm
            w = w + hs * a2
            eth1 = eth * decay
            kth, kps = self._coupling(phi, th + hs * thd0)
            th = th + 0.5 * hs * (thd0 + kth * w + eth1)
            eth = eth1
            eps = eps * decay
        if self.nx > NX:
            S[:, NX:] *= math.exp(-dt / cfg.tilt_error_tau)
        S[:, 0], S[:, 1], S[:, 2] = phi, w, th
        S[:, 3] = kth * w + eth
        S[:, 4] = kps * w + eps
        return S

    def _hx(self, S):
        phi, th, thd, psd, w = S[:, 0], S[:, 2], S[:, 3], S[:, 4], S[:, 1]
        cph, sph = np.cos(phi), np.sin(phi)
        cth, sth = np.cos(th), np.sin(th)
        a = psd * sth
        wb = np.empty((len(S), 3))
        wb[:, 0] = thd * sph - a * cph
        wb[:, 1] = a * sph + thd * cph
        wb[:, 2] = psd * cth + w
        out = np.empty((len(S), NZ))
        out[:, 0] = th
        out[:, 1] = phi
        if self.nx > NX:
            out[:, 0] += S[:, NX]
            out[:, 1] += S[:, NX + 1]
        out[:, 2:] = wb @ self.r_bs + S[:, 5:8]
        return out

    def _Q(self, dt):
        cfg = self.config
        q = np.zeros((self.nx, self.nx))
        qa = (cfg.accel_noise_moving if self._moving else cfg.accel_noise) ** 2
        q[0, 0] = qa * dt ** 3 / 3
        q[0, 1] = q[1, 0] = qa * dt ** 2 / 2
        q[1, 1] = qa * dt
        q[2, 2] = cfg.tilt_noise ** 2 * dt
        f = 1 - math.exp(-2 * dt / cfg.rate_dev_tau)
        q[3, 3] = cfg.rate_dev_sd ** 2 * f
        q[4, 4] = (cfg.rate_dev_sd_moving if self._moving else cfg.rate_dev_sd) ** 2 * f
        q[5, 5] = q[6, 6] = q[7, 7] = cfg.bias_walk ** 2 * dt
        if self.nx > NX:
            q[NX, NX] = q[NX + 1, NX + 1] = cfg.tilt_error_sd ** 2 * (1 - math.exp(-2 * dt / cfg.tilt_error_tau))
        return q

    def _age_noise(self, x) -> np.ndarray:
        """Measurement covariance of the random sample age (sd sigma_a): a state read dt_a late reads the rates'
        integrals and the gyro's derivative times dt_a: angles (theta_dot, phi_dot) sigma_a, gyro
        (d gyro / d phi_dot) phi_ddot sigma_a (the phi_dot direction in the sensor frame, from the coupling)."""
        sa2 = self.config.sample_age_sd ** 2
        phi, w, th = float(x[0]), float(x[1]), float(x[2])
        kth, kps = (float(v[0]) for v in self._coupling(np.array([phi]), np.array([th])))
        sth, cth, sph, cph = math.sin(th), math.cos(th), math.sin(phi), math.cos(phi)
        col = self.r_bs.T @ np.array([-kps * sth * cph + kth * sph, kps * sth * sph + kth * cph, kps * cth + 1.0])
        acc = self.table.accel_scalar(phi, w)
        out = np.zeros((NZ, NZ))
        out[0, 0] = sa2 * float(x[3]) ** 2
        out[1, 1] = sa2 * w * w
        out[2:, 2:] = (sa2 * acc * acc) * np.outer(col, col)
        return out

    # -- measurement ---------------------------------------------------------------------------------------------
    def measure(self, sample: ImuSample) -> np.ndarray:
        """z = [theta_m, phi_m, gyro] of a sample (raises ValueError on a degenerate quaternion)."""
        qw, qx, qy, qz = (float(v) for v in sample.quat)
        gx, gy, gz = (float(v) for v in sample.gyro)
        n = qw * qw + qx * qx + qy * qy + qz * qz
        if not (math.isfinite(n) and n > 0.25 and math.isfinite(gx + gy + gz)):
            raise ValueError("degenerate quaternion or non-finite gyro")
        # up (world +z) in the sensor frame: third row of R_ws (sign- and heading-free)
        ux, uy, uz = 2 * (qx * qz - qw * qy) / n, 2 * (qy * qz + qw * qx) / n, 1 - 2 * (qx * qx + qy * qy) / n
        r = self._rb
        bx = r[0] * ux + r[1] * uy + r[2] * uz
        by = r[3] * ux + r[4] * uy + r[5] * uz
        bz = r[6] * ux + r[7] * uy + r[8] * uz
        return np.array([math.atan2(math.hypot(bx, by), bz), math.atan2(by, -bx), gx, gy, gz])

    def _initialise(self, z: np.ndarray, t: float) -> None:
        cfg = self.config
        theta, phi = float(z[0]), float(z[1])
        b0 = np.array(self.mount.gyro_bias) if self.mount.gyro_bias is not None else np.zeros(3)
        kth, kps = (float(v[0]) for v in self._coupling(np.array([phi]), np.array([theta])))
        sth, cth, sph, cph = math.sin(theta), math.cos(theta), math.sin(phi), math.cos(phi)
        col = np.array([-kps * sth * cph + kth * sph, kps * sth * sph + kth * cph, kps * cth + 1.0])
        col_s = self.r_bs.T @ col
        w = float(col_s @ (z[2:] - b0) / (col_s @ col_s))
        x = np.array([phi, w, theta, kth * w, kps * w, *b0] + [0.0] * (self.nx - NX))
        bsd = cfg.bias_sd0 if self.mount.gyro_bias is None else min(cfg.bias_sd0, math.radians(0.05))
        ang2 = cfg.angle_noise ** 2 + cfg.tilt_error_sd ** 2
        P = np.diag([ang2, (2 * bsd + cfg.gyro_noise) ** 2, ang2,
                     cfg.rate_dev_sd ** 2 + (2 * bsd) ** 2, cfg.rate_dev_sd ** 2 + (2 * bsd) ** 2,
                     bsd ** 2, bsd ** 2, bsd ** 2] + [cfg.tilt_error_sd ** 2] * (self.nx - NX))
        self.ukf.x = x
        self.ukf.P = P
        self.ukf.sigmas_f = self.ukf.points_fn.sigma_points(x, P)
        self._t = t
        self._rejects = 0

    def reset(self) -> None:
        """Forget the state: the next sample initialises the filter."""
        self._t = None
        self._seq = None

    def _update(self, z: np.ndarray) -> tuple[bool, bool]:
        cfg = self.config
        ukf = self.ukf
        sig = ukf.sigmas_f
        hs = self._hx(sig)
        Wm, Wc = ukf.Wm, ukf.Wc
        zp = Wm @ hs
        dz = hs - zp
        dx = sig - ukf.x
        S = (dz.T * Wc) @ dz + self._Rm
        if cfg.sample_age_sd > 0:
            S += self._age_noise(ukf.x)
        Pxz = (dx.T * Wc) @ dz
        y = z - zp
        y[1] = wrap(y[1])
        nis_a = _nis2(S, y)
        yg = y[2:]
        _, sol, info = dposv(S[2:, 2:], yg)
        nis_g = float(yg @ sol) if info == 0 else math.inf
        self.last_nis = (nis_a, nis_g)
        use_a, use_g = nis_a <= cfg.gate_angles, (nis_g <= cfg.gate_gyro) or (self._moving and math.isfinite(nis_g))
        if not use_a:
            self.stats.rejected_angles += 1
        if not use_g:
            self.stats.rejected_gyro += 1
        if use_a and use_g:
            idx = slice(0, 5)
        elif use_a:
            idx = slice(0, 2)
        elif use_g:
            idx = slice(2, 5)
        else:
            return False, False
        Ss = S[idx, idx]
        _, kt, info = dposv(Ss, Pxz[:, idx].T)
        if info != 0:
            return False, False
        K = kt.T
        ukf.x = ukf.x + K @ y[idx]
        P = ukf.P - K @ Ss @ K.T
        ukf.P = 0.5 * (P + P.T)
        return use_a, use_g

    def _note_seq(self, sample: ImuSample) -> None:
        try:
            seq = int(sample.seq)
        except (TypeError, ValueError):
            return
        if self._seq is not None:
            gap = (seq - self._seq) % SEQ_MODULUS
            if 1 < gap < SEQ_MODULUS // 2:
                self.stats.missing += gap - 1
            elif gap == 0 or gap >= SEQ_MODULUS // 2:
                return  # duplicate or late: keep the newest
        self._seq = seq

    # -- public -----------------------------------------------------------------------------------------------------
    def update(self, sample: ImuSample) -> RockingEstimate | None:
        cfg = self.config
        st = self.stats
        st.samples += 1
        try:
            z = self.measure(sample)
            self.last_z = z
            t = float(sample.t_device)
            if not math.isfinite(t):
                raise ValueError("non-finite t_device")
        except (ValueError, TypeError):
            st.invalid += 1
            self._note_seq(sample)  # it arrived: not a missing sample
            return None
        self._note_seq(sample)
        reset = False
        if self._t is None:
            self._initialise(z, t)
            if st.updates:
                st.resets += 1
                reset = True
            used = (True, True)
        else:
            dt = t - self._t
            if dt <= 0 and dt > -cfg.max_gap:
                st.non_monotonic += 1
                return None
            if dt <= -cfg.max_gap or dt > cfg.max_gap:
                self._initialise(z, t)
                st.resets += 1
                reset = True
                used = (True, True)
            else:
                self.ukf.Q = self._Q(dt)
                self.ukf.predict(dt=dt)
                self._t = t
                used = self._update(z)
                if used[0]:
                    self._rejects = 0
                else:
                    self._rejects += 1
                    if self._rejects >= cfg.max_rejects:
                        self._initialise(z, t)
                        st.resets += 1
                        reset = True
        st.updates += 1
        x, P = self.ukf.x, self.ukf.P
        return RockingEstimate(
            t_device=t, t_host=float(sample.t_host), phi=float(x[0]), phi_dot=float(x[1]), theta=float(x[2]),
            theta_dot=float(x[3]), psi_dot=float(x[4]), gyro_bias=(float(x[5]), float(x[6]), float(x[7])),
            phi_sd=math.sqrt(max(P[0, 0], 0.0)), phi_dot_sd=math.sqrt(max(P[1, 1], 0.0)),
            used_angles=bool(used[0]), used_gyro=bool(used[1]), reset=reset, t_state=t - cfg.sample_delay)


__all__ = ["EstimatorConfig", "EstimatorStats", "ReducedTable", "RockingEstimate", "RockingEstimator",
           "load_estimator_config"]
