"""Rocking-state estimator: an unscented Kalman filter (filterpy 2.0.0) on the BNO055's quaternion and gyro.

Why this file is long (about 800 lines): it is one filter, and its parts -- the process and measurement models,
the gated update, the fusion replica, the online stiffness and damping, the apex-moving mode and the
re-initialisation rules -- all read and write the same state and covariance; split, each part would reach into
the others' private state. The pieces that stand alone live beside it: the tabulated dynamics
(twin.estimation.reduced), the batched UKF (twin.estimation.batch_ukf), the mount (twin.estimation.mount), the
heading (twin.estimation.heading).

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
After `max_rejects` consecutive rejections of the angles, or of the gyro with a residual beyond `jump_rate` and
`jump_fraction` of the measured rate (the rates jumped: a push, a knock), the filter re-initialises from the
measurement (counted; the rates from that sample's gyro). Samples with non-finite fields, a non-increasing t_device, or a gap longer than `max_gap` are
handled (skipped, skipped, re-initialisation) and counted; missing samples (sequence gaps) simply lengthen dt.

Speed: filterpy's UnscentedKalmanFilter evaluates fx and hx one sigma point at a time in Python, which then
dominates the cost of a sample; `_BatchUKF` keeps filterpy's predict, sigma-point weights and unscented
transform but evaluates the models on all sigma points at once (numpy) and does the (gated) update in a few
matrix products (`python benchmarks/bench_estimator.py --part cost` prints the cost per sample).

This module imports no pybullet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg.lapack import dposv

from twin.config import finite_tuple, load_toml, read_toml
from twin.model.dynamics import RockingModel
from twin.model.geometry import load_preset
from twin.robot.interfaces import ImuSample
from twin.estimation.batch_ukf import BatchSigmaPoints as _BatchSigmaPoints
from twin.estimation.batch_ukf import BatchUKF as _BatchUKF
from twin.estimation.mount import MountConfig
from twin.estimation.reduced import ReducedTable  # noqa: F401 (re-exported: the predictor and tests use it here)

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
    fusion_model: str = "replica"  # "replica": the estimator re-runs the fusion's accelerometer correction on the
    #                              fused quaternion and the accelerometer of each sample (a first-order pull of the
    #                              fused 'up' towards the measured specific force with time constant `fusion_tau`)
    #                              to know the tilt error the sensor point's linear acceleration -- the rocking's,
    #                              the apex's -- has put into the fused quaternion, and takes it out; the
    #                              Gauss-Markov pair (tilt_error_sd) then models what remains. "markov": the
    #                              Gauss-Markov pair alone (the first model)
    fusion_tau: float = 1.0  # s, the fusion's accelerometer-correction time constant the replica assumes
    fusion_gain_sd0: float = 0.5  # prior sd of the replica's gain g (fused error = g x the replica's; prior 1: the
    #                              fusion as modelled; 0: an exact quaternion); estimated online (a state)
    fusion_gain_walk: float = 0.01  # 1/sqrt(s), random walk of g
    fusion_leak: float = 10.0  # s, the replica forgets its error with this time constant (its slow part -- the
    #                              accelerometer's offset -- stays with the Gauss-Markov pair and the mount)
    adapt: bool = True  # estimate the rocking stiffness scale and the damping online (False: the fixed model)
    stiffness_sd0: float = 0.2  # prior sd of ln k, k the stiffness scale (1 = the model's; period ~ T_model / sqrt(k))
    stiffness_walk: float = 0.002  # 1/sqrt(s), random walk of ln k
    damping_sd0: float = 0.05  # N m s/rad, prior sd of the damping (prior mean: `damping`)
    damping_walk: float = 0.0005  # N m s/rad/sqrt(s), random walk of the damping
    stiffness_bounds: tuple[float, float] = (0.5, 2.0)  # k is kept inside (a period within 0.71-1.41 x the model's)
    handover_sd: float = 0.01  # with adapt: until the learnt stiffness scale is known to this relative sd (about 2.2 s
    #                              of free rocking, less than a period), the estimates given out are the filter's state
    #                              conditioned on the model's stiffness and damping (the Gaussian conditional of the
    #                              joint posterior: x + P_x,kc P_kc,kc^-1 ((0, damping) - (ln k, c))), then its
    #                              marginal. Before it has seen a period the filter cannot tell a larger swing from a
    #                              stiffer object: its marginal phi then carries the stiffness's prior (the matched
    #                              case's phi RMS from 1 s: 0.144 deg, the conditioned one 0.085). Output only: the
    #                              filter runs as without it. 0: the marginal from the first sample
    handover_chi2: float = 20.0  # ... or as soon as the data contradict the model: the model's (ln k, c) = (0, damping)
    #                              that far from the learnt pair (squared Mahalanobis distance; 20: chi-square, 2
    #                              degrees of freedom, p = 5e-5). Conditioned on a wrong damping (0.075 against an
    #                              undamped object) to the end the estimate was 0.28 deg RMS off; with 20 the marginal
    #                              takes over after 0.34 s. 9.21 (p = 0.01) also let go of a right model on some seeds
    #                              (the realistic sensor's errors move the learnt pair): phi RMS from 1 s 0.145 -> 0.178
    handover_time: float = 2.5  # s of device time after the learning began after which the marginal is given out in
    #                              any case: in a walk the stiffness is learnt only while the apex is held (a few
    #                              tenths of a second a step) and its sd falls slowly; conditioned on the model to
    #                              the end, a walk would be estimated as the fixed model estimates it
    gyro_noise: float = math.radians(0.11)  # rad/s, sd per axis (0.1 deg/s rms + 1/16 deg/s quantisation)
    gyro_scale_sd: float = 0.02  # relative: gyro sd per axis that grows with the rate, gyro_scale_sd x |omega| (the
    #                              datasheet's +-1 % scale-factor tolerance and the mount calibration's error tilt
    #                              the measured axis by that much; not modelled, the filter would take them for tilt)
    accel_noise: float | None = None  # rad/s^2/sqrt(Hz): white phi_ddot model error (continuous spectral density
    #                              sqrt); None: 0.01 with `adapt`, 0.05 without. 0.05 (the first value) let phi_dot
    #                              follow the last few gyro samples, each read 0-10 ms late (the random age): the
    #                              zero-velocity timing scattered by 2-4 ms (issue 11's grid); with the stiffness and
    #                              damping learnt the model is good to well under 0.01; a fixed model is not
    tilt_noise: float = math.radians(0.2)  # rad/sqrt(s): random walk of theta off the rolling coupling
    tilt_anchor_tau: float = 10.0  # s: theta relaxes towards the closed-form tilt(phi, hee) with this time constant
    #                              (the rim on the floor, the apex held at hee: theta is a function of phi); 0: theta
    #                              is a free random walk of tilt_noise instead (the first model)
    tilt_dev_sd: float = math.radians(0.5)  # rad, stationary sd of theta - tilt(phi, hee) with the anchor (the cage's
    #                              play: the caged point's height is known to a few mm, 1 mm ~ 0.12 deg)
    rate_dev_sd: float = 0.002  # rad/s, steady-state sd of the theta_dot / psi_dot deviations (apex held)
    rate_dev_sd_moving: float = 0.5  # rad/s, the psi_dot deviation while the arm moves the apex (apex_moving())
    accel_noise_moving: float = 1.0  # rad/s^2/sqrt(Hz): phi_ddot model error while the apex moves (the counter-roll)
    move_settle: float = 0.1  # s of device time the moving mode outlasts apex_moving(False) (see apex_moving)
    learn_start: float = 0.0  # s of device time after the filter (re)starts before the stiffness and damping are learnt
    #                              (the state converges first: gyro biases, fused-tilt errors)
    learn_settle: float = 0.3  # s of device time after the moving mode before the stiffness and damping are learnt
    #                              again (the state is still settling from the move's unmodelled counter-roll)
    gyro_noise_moving: float = math.radians(1.0)  # rad/s, gyro sd per axis while the apex moves (the cage's knocks)
    angle_noise_moving: float = math.radians(2.0)  # rad, phi_m / theta_m sd while the apex accelerates (the
    #                              fusion takes the apex's acceleration for tilt: 3 deg seen on a 0.4 s, 10 cm move)
    rate_dev_tau: float = 0.3  # s, their correlation time
    bias_sd0: float = math.radians(1.0)  # rad/s, initial sd of each bias (BNO055 zero-rate offset, typical)
    bias_walk: float = math.radians(0.01)  # rad/s/sqrt(s)
    gate_angles: float = 18.4  # NIS threshold, 2 dof (chi-square, p = 1e-4)
    gate_gyro: float = 21.1  # NIS threshold, 3 dof (chi-square, p = 1e-4)
    max_rejects: int = 10  # consecutive angle rejections (or gyro jumps) before re-initialising
    jump_rate: float = math.radians(5.0)  # rad/s: a rejected gyro is a jump of the rates if its residual exceeds this
    jump_fraction: float = 0.25  # ... and this fraction of the measured rate
    # s of device time after an apex move (the moving mode's end) during which gyro jumps are not counted: a move
    # changes the rates beyond the free model, and the state it leaves behind takes a few samples to settle (a
    # 100-step dry run re-initialised three times 0.3-0.5 s after moves, and lost its steps after each)
    jump_guard: float = 0.6
    max_gap: float = 0.5  # s of t_device without samples before re-initialising
    max_substep: float = 0.01  # s, process-model sub-step
    table_step: float = 5e-4  # rad, phi grid of the tabulated dynamics
    table_range: float = math.radians(60.0)  # rad, |phi| covered by the table (clamped beyond)
    sigma_alpha: float = 1.0
    sigma_beta: float = 2.0
    sigma_kappa: float = 0.0

    def __post_init__(self):
        for name in ("ab", "hee", "angle_noise", "gyro_noise", "rate_dev_tau", "bias_sd0", "tilt_error_tau",
                     "fusion_tau", "fusion_leak",
                     "gate_angles", "gate_gyro", "max_gap", "max_substep", "table_step", "table_range",
                     "sigma_alpha"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"estimator {name} must be a positive number, got {v!r}")
        for name in ("damping", "tilt_noise", "rate_dev_sd", "rate_dev_sd_moving", "accel_noise_moving",
                     "angle_noise_moving", "bias_walk", "sigma_beta",
                     "sample_delay", "sample_age_sd", "tilt_error_sd", "stiffness_sd0", "jump_rate", "jump_fraction", "jump_guard", "tilt_anchor_tau", "tilt_dev_sd",
                     "move_settle", "gyro_noise_moving", "learn_settle",
                     "fusion_gain_sd0", "fusion_gain_walk", "gyro_scale_sd", "learn_start",
                     "stiffness_walk", "damping_sd0", "damping_walk", "handover_sd", "handover_time", "handover_chi2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"estimator {name} must be a non-negative number, got {v!r}")
        v = self.accel_noise
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"estimator accel_noise must be a positive number (or unset), got {v!r}")
        if not (isinstance(self.max_rejects, int) and self.max_rejects > 0):
            raise ValueError(f"estimator max_rejects must be a positive integer, got {self.max_rejects!r}")
        if self.hee >= self.ab:
            raise ValueError(f"estimator hee = {self.hee} m must be below ab = {self.ab} m")
        if self.fusion_model not in ("replica", "markov"):
            raise ValueError(f"estimator fusion_model must be 'replica' or 'markov', got {self.fusion_model!r}")
        if not isinstance(self.adapt, bool):
            raise ValueError(f"estimator adapt must be true or false, got {self.adapt!r}")
        lo, hi = finite_tuple(self.stiffness_bounds, 2, "estimator stiffness_bounds")
        if not (0 < lo < 1 < hi):
            raise ValueError(f"estimator stiffness_bounds must satisfy 0 < low < 1 < high, got {self.stiffness_bounds!r}")
        object.__setattr__(self, "stiffness_bounds", (lo, hi))


def load_estimator_config(path: str | Path) -> EstimatorConfig:
    data = read_toml(path)
    return load_toml(EstimatorConfig, path, table="estimator" if "estimator" in data else None)


# ---- tabulated reduced dynamics ----------------------------------------------------------------------------------
# ---- the filter ---------------------------------------------------------------------------------------------------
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
    stiffness: float = 1.0  # stiffness scale k the filter uses (1: the model's; adapted online unless fixed)
    damping: float | None = None  # N m s/rad, the damping it uses (None: the table's)
    stiffness_sd: float = 0.0
    damping_sd: float = 0.0
    period: float | None = None  # s, the linearised period of the rocking the filter now believes in
    fusion_error: tuple[float, float] = (0.0, 0.0)  # rad, the fused quaternion's estimated (theta, phi) error
    source: str = "adaptive"  # "adaptive" (the marginal of the adaptive filter), "conditioned" (its state given the
    #                           model's stiffness and damping: before they are learnt, EstimatorConfig.handover_sd) or
    #                           "fixed" (the fixed model: adapt off)

    def to_dict(self) -> dict:
        return {
            "t_device": self.t_device, "t_host": self.t_host, "phi": self.phi, "phi_dot": self.phi_dot,
            "theta": self.theta, "theta_dot": self.theta_dot, "psi_dot": self.psi_dot,
            "gyro_bias": list(self.gyro_bias), "phi_sd": self.phi_sd, "phi_dot_sd": self.phi_dot_sd,
            "used_angles": self.used_angles, "used_gyro": self.used_gyro, "reset": self.reset,
            "t_state": self.t_device if self.t_state is None else self.t_state,
            "stiffness": self.stiffness, "stiffness_sd": self.stiffness_sd, "damping": self.damping,
            "damping_sd": self.damping_sd, "period": self.period, "fusion_error": list(self.fusion_error),
            "source": self.source,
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
    no_accel: int = 0  # samples whose accelerometer the fusion replica could not use (|f| far from g)


def _nis2(S, y) -> float:
    """y[:2]^T S[:2, :2]^-1 y[:2] in closed form."""
    a, b, c = S[0, 0], S[0, 1], S[1, 1]
    y0, y1 = y[0], y[1]
    return float((c * y0 * y0 - 2 * b * y0 * y1 + a * y1 * y1) / (a * c - b * b))


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


GRAVITY = 9.81  # m/s^2: the specific force's magnitude at rest (checked loosely: |f| within 50 % of it)


class RockingEstimator:
    """Feeds on twin.robot.interfaces.ImuSample; `update(sample)` returns a RockingEstimate (or None if skipped).

    State layout: x[0:8] = phi, phi_dot, theta, theta_dot, psi_dot, gyro bias (3); then, if tilt_error_sd > 0, the
    fused quaternion's tilt error (2; `ie`); then, if config.adapt, the stiffness scale k and the damping c
    (`ik`, `ic`)."""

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
        self.model_period = model.linearised_period(cfg.hee)
        self.r_bs = self.mount.matrix
        self._rb = [float(v) for v in self.r_bs.ravel()]
        n = NX
        self.ie = None  # index of the tilt-error pair
        if cfg.tilt_error_sd > 0:
            self.ie, n = n, n + 2
        self.replica = cfg.fusion_model == "replica"
        self.ig = None  # index of the replica's gain
        if self.replica:
            self.ig, n = n, n + 1
        self.ik = self.ic = None  # indices of the log stiffness scale ln k and the damping
        self._log_bounds = tuple(math.log(b) for b in cfg.stiffness_bounds)
        if cfg.adapt:
            self.ik, self.ic, n = n, n + 1, n + 2
        self.nx = n
        # the phi_ddot model error: learnt stiffness and damping leave little (EstimatorConfig.accel_noise)
        self.accel_noise = cfg.accel_noise if cfg.accel_noise is not None else (0.01 if cfg.adapt else 0.05)
        pts = _BatchSigmaPoints(self.nx, cfg.sigma_alpha, cfg.sigma_beta, cfg.sigma_kappa)
        self.ukf = _BatchUKF(self.nx, NZ, 0.01, None, None, pts)
        self.ukf.fx_batch = self._fx
        self._Rm = np.diag([cfg.angle_noise ** 2] * 2 + [cfg.gyro_noise ** 2] * 3)
        self.stats = EstimatorStats()
        self._t: float | None = None
        self._seq: int | None = None
        self._rejects = 0
        self._gyro_rejects = 0
        self._jump = False
        self.last_nis = (0.0, 0.0)
        self._moving = False  # the moving mode (the controller's flag, extended by move_settle)
        self._apex_flag = False
        self._settle_until: float | None = None
        self._learn_from: float | None = None  # device time from which the parameters are learnt again
        self._jump_guard_until: float | None = None  # device time until which gyro jumps are not counted
        self._prior_pending = False  # the parameters' prior variance is still to be opened (at learn_start)
        self._learn_began: float | None = None  # device time the prior was opened (the learning began)
        self._handed_over = not (cfg.adapt and cfg.handover_sd > 0)  # the marginal is given out (handover_sd)
        self._held = False
        self.last_z: np.ndarray | None = None  # the last sample's measurement [theta_m, phi_m, gyro x y z]
        self._rho = [0.0, 0.0]  # the replica's fusion error: rotation vector (x, y) in the fusion's world frame, rad
        self._rep_c: tuple[float, float] | None = None  # its last correction rate (world x, y), rad/s
        self._rep_t: float | None = None
        self._rep_err = (0.0, 0.0)  # this sample's replica error of (theta_m, phi_m), rad
        self._gain: tuple[float, float] | None = None  # learnt (g, var g), kept across resets
        self._params: tuple[np.ndarray, np.ndarray] | None = None  # learned (x, P) of (k, c), kept across resets

    # -- the arm's and the hand's part -----------------------------------------------------------------------
    def apex_moving(self, moving: bool) -> None:
        """Tell the filter the arm is moving the apex horizontally (True) or holding it (False).

        A horizontal apex move keeps the apex height, so the tilt stays the closed-form function of phi and h
        (the rim on the floor, the apex h above it: theta = tilt(phi, h), whatever the apex's horizontal motion)
        and the theta_dot coupling holds; what no longer holds is the heading rate (the object yaws with the
        move: the psi_dot deviation gets `rate_dev_sd_moving`, its covariance opened up once) and the free
        rocking dynamics (the counter-roll: phi_ddot gets `accel_noise_moving`; the stiffness and damping are not
        learnt meanwhile); the fused angles carry the apex's acceleration (with fusion_model "replica" the
        estimator takes that error out through the accelerometer; with "markov" their noise becomes
        `angle_noise_moving`); the gyro is not gated.

        The mode ends `move_settle` s of device time after the sample seen last before apex_moving(False): the
        samples still in the pipeline describe states up to sample_delay + transport older than their arrival,
        and the move's last deceleration reaches the rocking through the servo lag. A caller that says True every
        period of the move and then simply stops calling (the move is over) gets the same: apex_moving(True) holds
        the mode for `move_settle` s of device time after the last sample seen before it, unless renewed.
        (Without that, a missing apex_moving(False) left the filter in the moving mode for good: the dry run's
        controller did so after its first relocation, and the stiffness and damping were never learnt.)"""
        moving = bool(moving)
        was, self._apex_flag = self._apex_flag, moving
        settle = self.config.move_settle
        if moving:
            self._set_mode(True)
            self._settle_until = None if (self._t is None or settle <= 0) else self._t + settle
        elif self._moving and (was or self._settle_until is None):
            if self._t is None or settle <= 0:
                self._set_mode(False)
            else:
                self._settle_until = self._t + settle

    def _set_mode(self, moving: bool) -> None:
        cfg = self.config
        if moving and not self._moving and self._t is not None:
            self.ukf.P[4, 4] += cfg.rate_dev_sd_moving ** 2
        if moving != self._moving:
            ang = cfg.angle_noise_moving if (moving and not self.replica) else cfg.angle_noise
            gyr = cfg.gyro_noise_moving if moving else cfg.gyro_noise
            self._Rm = np.diag([ang ** 2] * 2 + [gyr ** 2] * 3)
        if self._moving and not moving:
            self._learn_from = (self._t if self._t is not None else -math.inf) + cfg.learn_settle
            self._jump_guard_until = (self._t if self._t is not None else -math.inf) + cfg.jump_guard
        self._moving = moving
        if not moving:
            self._settle_until = None

    def held(self, held: bool) -> None:
        """Tell the filter something other than the rim and the apex holds the object (a hand before the
        release: True) or not (False). While held, the rocking dynamics is switched off in the process model
        (phi_ddot = 0, the accel_noise random walk only): otherwise gravity's pull in the model argues with a
        rest the sensor sees, and the filter drags phi towards 0 and pushes the difference into the gyro biases.
        The stiffness and damping are not learnt while held."""
        self._held = bool(held)

    @property
    def learning(self) -> bool:
        """True when the stiffness and damping are being adapted (adapt on, the apex held still, no hand)."""
        return (self.ik is not None and not self._moving and not self._held
                and (self._learn_from is None or (self._t is not None and self._t >= self._learn_from)))

    @property
    def stiffness(self) -> float:
        return math.exp(float(self.ukf.x[self.ik])) if self.ik is not None and self._t is not None else 1.0

    @property
    def damping(self) -> float:
        return float(self.ukf.x[self.ic]) if self.ic is not None and self._t is not None else self.config.damping

    @property
    def period(self) -> float:
        """Linearised period (s) of the model with the current stiffness scale (T_model / sqrt(k))."""
        return self.model_period / math.sqrt(self.stiffness)

    # -- models (vectorised over sigma points, rows of S) ----------------------------------------------------
    def _coupling(self, phi, th):
        R, d, H = self.R, self.d, self.H
        cph, sph = np.cos(phi), np.sin(phi)
        cth, sth = np.cos(th), np.sin(th)
        c = R - d * cph
        u = np.maximum(H * sth - c * cth, 1e-3)
        h = H * cth + c * sth
        return d * sph * sth / u, h * sth / u - cth

    def _tilt(self, phi):
        """theta = tilt(phi, hee) of twin.model.kinematics, vectorised (the rim on the floor, the apex at hee)."""
        c = self.R - self.d * np.cos(phi)
        return np.arctan2(c, self.H) + np.arccos(self.config.hee / np.hypot(self.H, c))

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
        if self.ik is not None:
            k = np.exp(np.clip(S[:, self.ik], *self._log_bounds))
            c = S[:, self.ic]
        else:
            k, c = 1.0, None
        anchor = 1.0 - math.exp(-hs / cfg.tilt_anchor_tau) if cfg.tilt_anchor_tau > 0 else 0.0
        for _ in range(n):
            # (phi, phi_dot): explicit midpoint rule; theta: Heun's rule on the rolling coupling
            a1 = 0.0 if held else tab.accel(phi, w, k, c)
            wm = w + 0.5 * hs * a1
            a2 = 0.0 if held else tab.accel(phi + 0.5 * hs * w, wm, k, c)
            thd0 = kth * w + eth
            phi = phi + hs * wm
            w = w + hs * a2
            eth1 = eth * decay
            kth, kps = self._coupling(phi, th + hs * thd0)
            th = th + 0.5 * hs * (thd0 + kth * w + eth1)
            if anchor:
                th = th - anchor * (th - self._tilt(phi))
            eth = eth1
            eps = eps * decay
        if self.ie is not None:
            S[:, self.ie:self.ie + 2] *= math.exp(-dt / cfg.tilt_error_tau)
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
        if self.ie is not None:
            out[:, 0] += S[:, self.ie]
            out[:, 1] += S[:, self.ie + 1]
        if self.ig is not None:  # the replica's error of this sample, times the gain g
            out[:, 0] += S[:, self.ig] * self._rep_err[0]
            out[:, 1] += S[:, self.ig] * self._rep_err[1]
        out[:, 2:] = wb @ self.r_bs + S[:, 5:8]
        return out

    def _Q(self, dt):
        cfg = self.config
        q = np.zeros((self.nx, self.nx))
        qa = (cfg.accel_noise_moving if self._moving else self.accel_noise) ** 2
        q[0, 0] = qa * dt ** 3 / 3
        q[0, 1] = q[1, 0] = qa * dt ** 2 / 2
        q[1, 1] = qa * dt
        if cfg.tilt_anchor_tau > 0:
            q[2, 2] = cfg.tilt_dev_sd ** 2 * (1 - math.exp(-2 * dt / cfg.tilt_anchor_tau))
        else:
            q[2, 2] = cfg.tilt_noise ** 2 * dt
        f = 1 - math.exp(-2 * dt / cfg.rate_dev_tau)
        q[3, 3] = cfg.rate_dev_sd ** 2 * f
        q[4, 4] = (cfg.rate_dev_sd_moving if self._moving else cfg.rate_dev_sd) ** 2 * f
        q[5, 5] = q[6, 6] = q[7, 7] = cfg.bias_walk ** 2 * dt
        if self.ie is not None:
            q[self.ie, self.ie] = q[self.ie + 1, self.ie + 1] = (cfg.tilt_error_sd ** 2
                                                                 * (1 - math.exp(-2 * dt / cfg.tilt_error_tau)))
        if self.ig is not None:
            q[self.ig, self.ig] = cfg.fusion_gain_walk ** 2 * dt
        if self.learning:
            q[self.ik, self.ik] = cfg.stiffness_walk ** 2 * dt
            q[self.ic, self.ic] = cfg.damping_walk ** 2 * dt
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
        if self.ik is not None:
            acc = self.table.accel_scalar(phi, w, math.exp(float(x[self.ik])), float(x[self.ic]))
        else:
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

    def _angles(self, ux: float, uy: float, uz: float) -> tuple[float, float]:
        """(theta_m, phi_m) of an 'up' direction in the sensor frame, through the mount."""
        r = self._rb
        bx = r[0] * ux + r[1] * uy + r[2] * uz
        by = r[3] * ux + r[4] * uy + r[5] * uz
        bz = r[6] * ux + r[7] * uy + r[8] * uz
        return math.atan2(math.hypot(bx, by), bz), math.atan2(by, -bx)

    def _replica(self, sample: ImuSample, t: float, z: np.ndarray) -> np.ndarray:
        """The fusion replica: z with the angles corrected for the fused quaternion's accelerometer-driven tilt error.

        The fusion (as twin.sim.imu models the BNO055's) turns its orientation R_wf by a correction rate
        c = (f_hat x u_f) / tau (sensor frame: f_hat the measured specific force's direction, u_f its own 'up'), on
        top of the gyro. Written as an error rotation on the world side, R_wf = E R_ws, that is E' = [R_wf c]x E:
        the error's rotation vector rho grows by R_wf c dt, all from the sample (quaternion and accelerometer),
        not from the filter's state. The true 'up' is R_wf^T E z ~ R_wf^T (z + rho x z). rho is integrated by the
        trapezoid rule over t_device and leaks with `fusion_leak` (its slow part -- the accelerometer's offset,
        the fusion's start -- belongs to the mount and the Gauss-Markov pair)."""
        cfg = self.config
        qw, qx, qy, qz = (float(v) for v in sample.quat)
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
        r00, r01, r02 = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)
        r10, r11, r12 = 2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)
        r20, r21, r22 = 2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)
        c = None
        try:
            ax, ay, az = (float(v) for v in sample.accel)
            na = math.sqrt(ax * ax + ay * ay + az * az)
        except (TypeError, ValueError):
            na = math.nan
        if math.isfinite(na) and 0.5 * GRAVITY < na < 1.5 * GRAVITY:
            k = 1.0 / (cfg.fusion_tau * na)
            fx, fy, fz = ax * k, ay * k, az * k
            cx, cy, cz = fy * r22 - fz * r21, fz * r20 - fx * r22, fx * r21 - fy * r20  # (f_hat x u) / tau
            c = (r00 * cx + r01 * cy + r02 * cz, r10 * cx + r11 * cy + r12 * cz)  # world x, y
        else:
            self.stats.no_accel += 1
        if self._rep_t is not None and 0.0 < t - self._rep_t <= cfg.max_gap:
            dt = t - self._rep_t
            c0 = self._rep_c if self._rep_c is not None else c
            c1 = c if c is not None else c0
            lk = math.exp(-dt / cfg.fusion_leak)
            if c0 is not None:
                self._rho = [lk * (self._rho[0] + 0.5 * dt * (c0[0] + c1[0])),
                             lk * (self._rho[1] + 0.5 * dt * (c0[1] + c1[1]))]
        if self._rep_t is None or t > self._rep_t:
            self._rep_t, self._rep_c = t, c
        px, py = self._rho
        ux, uy, uz = r00 * py - r10 * px + r20, r01 * py - r11 * px + r21, r02 * py - r12 * px + r22
        out = z.copy()
        out[0], out[1] = self._angles(ux, uy, uz)
        return out

    def _initialise(self, z: np.ndarray, t: float) -> None:
        cfg = self.config
        theta, phi = float(z[0]), float(z[1])
        if self.ig is not None:  # the angles less the replica's error (times the gain it has, or its prior 1)
            g0 = self._gain[0] if self._gain is not None else 1.0
            theta, phi = theta - g0 * self._rep_err[0], phi - g0 * self._rep_err[1]
        theta_m = theta
        anchor = cfg.tilt_anchor_tau > 0
        if anchor:  # theta is the rim-on-floor tilt at phi (within tilt_dev_sd); the rest is the fused tilt's error
            theta = float(self._tilt(np.array([phi]))[0])
        b0 = np.array(self.mount.gyro_bias) if self.mount.gyro_bias is not None else np.zeros(3)
        kth, kps = (float(v[0]) for v in self._coupling(np.array([phi]), np.array([theta])))
        sth, cth, sph, cph = math.sin(theta), math.cos(theta), math.sin(phi), math.cos(phi)
        col = np.array([-kps * sth * cph + kth * sph, kps * sth * sph + kth * cph, kps * cth + 1.0])
        col_s = self.r_bs.T @ col
        w = float(col_s @ (z[2:] - b0) / (col_s @ col_s))
        x = np.zeros(self.nx)
        x[:NX] = [phi, w, theta, kth * w, kps * w, *b0]
        bsd = cfg.bias_sd0 if self.mount.gyro_bias is None else min(cfg.bias_sd0, math.radians(0.05))
        ang2 = cfg.angle_noise ** 2 + cfg.tilt_error_sd ** 2
        P = np.zeros((self.nx, self.nx))
        P[:NX, :NX] = np.diag([ang2, (2 * bsd + cfg.gyro_noise) ** 2, cfg.tilt_dev_sd ** 2 if anchor else ang2,
                               cfg.rate_dev_sd ** 2 + (2 * bsd) ** 2, cfg.rate_dev_sd ** 2 + (2 * bsd) ** 2,
                               bsd ** 2, bsd ** 2, bsd ** 2])
        if self.ie is not None:
            P[self.ie, self.ie] = P[self.ie + 1, self.ie + 1] = cfg.tilt_error_sd ** 2
            if anchor:
                x[self.ie] = theta_m - theta
        if self.ig is not None:
            g, vg = self._gain if self._gain is not None else (1.0, cfg.fusion_gain_sd0 ** 2)
            x[self.ig], P[self.ig, self.ig] = g, vg
        if self.ik is not None:
            if self._params is None:  # the model's stiffness and the configured damping, held (no variance) until
                xp = np.array([0.0, cfg.damping])  # learn_start, when their prior variance is opened
                Pp = np.eye(2) * 1e-12
                self._prior_pending = True
            else:  # a re-initialisation keeps what was learnt
                xp, Pp = self._params
            x[self.ik:self.ic + 1] = xp
            P[self.ik:self.ic + 1, self.ik:self.ic + 1] = Pp
        self.ukf.x = x
        self.ukf.P = P
        self.ukf.sigmas_f = self.ukf.points_fn.sigma_points(x, P)
        self._t = t
        self._rejects = 0
        self._gyro_rejects = 0
        self._learn_from = t + cfg.learn_start

    def reset(self) -> None:
        """Forget the state: the next sample initialises the filter (the learnt stiffness and damping stay)."""
        self._t = None
        self._seq = None

    def _open_prior(self) -> None:
        """Learning starts: the stiffness and damping get their prior variance (until now they were the model's)."""
        cfg = self.config
        self._prior_pending = False
        self._learn_began = self._t
        self.ukf.P[self.ik, self.ik] += cfg.stiffness_sd0 ** 2
        self.ukf.P[self.ic, self.ic] += cfg.damping_sd0 ** 2

    def forget_parameters(self) -> None:
        """Back to the priors for the stiffness and damping at the next initialisation (and now, if running); the
        estimates are conditioned on the model again until they are learnt (handover_sd)."""
        self._params = None
        self._handed_over = not (self.config.adapt and self.config.handover_sd > 0)
        self._learn_began = self._t
        if self.ik is not None and self._t is not None:
            cfg = self.config
            P = self.ukf.P
            sl = slice(self.ik, self.ic + 1)
            P[sl, :] = 0.0
            P[:, sl] = 0.0
            P[sl, sl] = np.diag([cfg.stiffness_sd0 ** 2, cfg.damping_sd0 ** 2])
            self.ukf.x[sl] = [0.0, cfg.damping]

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
        if cfg.gyro_scale_sd > 0:
            om = zp[2:] - ukf.x[5:8]
            S[2:, 2:] += np.eye(3) * (cfg.gyro_scale_sd ** 2 * float(om @ om))
        Pxz = (dx.T * Wc) @ dz
        y = z - zp
        y[1] = wrap(y[1])
        nis_a = _nis2(S, y)
        yg = y[2:]
        _, sol, info = dposv(S[2:, 2:], yg)
        nis_g = float(yg @ sol) if info == 0 else math.inf
        self.last_nis = (nis_a, nis_g)
        use_a, use_g = nis_a <= cfg.gate_angles, (nis_g <= cfg.gate_gyro) or (self._moving and math.isfinite(nis_g))
        # a jump of the rates (a push, a knock): the gyro off the prediction by more than jump_fraction of the rate
        # it measures and jump_rate (a mount or scale error makes a residual proportional to the rate, a few %)
        om = z[2:] - ukf.x[5:8]
        self._jump = (not use_g) and float(yg @ yg) > max(cfg.jump_rate ** 2, cfg.jump_fraction ** 2 * float(om @ om))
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
        Pz = Pxz[:, idx]
        _, kt, info = dposv(Ss, Pz.T)
        if info != 0:
            return False, False
        K = kt.T
        hold_params = self.ik is not None and not self.learning
        if hold_params or self._moving:
            # states held (Schmidt's consider update): no gain for them, and the covariance updated for that
            # sub-optimal gain. The stiffness and damping while the apex moves or a hand holds the object; the gyro
            # biases and the fusion replica's gain while the apex moves (the cage's knocks and the counter-roll would
            # be taken for an offset and for the fusion's error)
            if hold_params:
                K[self.ik:self.ic + 1] = 0.0
            if self._moving:
                K[5:8] = 0.0
                if self.ig is not None:
                    K[self.ig] = 0.0
            KP = K @ Pz.T
            P = ukf.P - KP - KP.T + K @ Ss @ K.T
        else:
            P = ukf.P - K @ Ss @ K.T
        ukf.x = ukf.x + K @ y[idx]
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

    def _conditioned(self, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The state's mean and covariance given the model's stiffness scale (ln k = 0) and the configured damping:
        the Gaussian conditional of the filter's joint posterior (a copy; the filter is not changed); None when
        the learnt pair puts the model beyond `handover_chi2`."""
        th = [self.ik, self.ic]
        Ptt = P[np.ix_(th, th)]
        Pxt = P[:, th]
        d = np.array([0.0, self.config.damping]) - x[th]
        sol = np.linalg.solve(Ptt, np.column_stack([d, Pxt.T]))
        if float(d @ sol[:, 0]) > self.config.handover_chi2:
            return None
        G = sol[:, 1:].T  # P_x,kc P_kc,kc^-1
        return x + G @ d, P - G @ Pxt.T

    def _keep_parameters(self) -> None:
        x = self.ukf.x
        lo, hi = self._log_bounds
        x[self.ik] = min(max(x[self.ik], lo), hi)
        x[self.ic] = max(x[self.ic], 0.0)
        sl = slice(self.ik, self.ic + 1)
        self._params = (x[sl].copy(), self.ukf.P[sl, sl].copy())

    # -- public -----------------------------------------------------------------------------------------------------
    def update(self, sample: ImuSample) -> RockingEstimate | None:
        """One sample in, its estimate out (None if the sample was skipped)."""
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
        if self.replica:
            zc = self._replica(sample, t, z)
            self._rep_err = (float(z[0] - zc[0]), float(wrap(z[1] - zc[1])))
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
                if self._settle_until is not None and t > self._settle_until:
                    self._set_mode(False)
                if self._prior_pending and self.learning:
                    self._open_prior()
                self.ukf.Q = self._Q(dt)
                self.ukf.predict(dt=dt)
                self._t = t
                used = self._update(z)
                self._rejects = 0 if used[0] else self._rejects + 1
                guarded = self._moving or (self._jump_guard_until is not None and t < self._jump_guard_until)
                self._gyro_rejects = self._gyro_rejects + 1 if (self._jump and not guarded) else 0
                if self._rejects >= cfg.max_rejects or self._gyro_rejects >= cfg.max_rejects:
                    self._initialise(z, t)
                    st.resets += 1
                    reset = True
        st.updates += 1
        x, P = self.ukf.x, self.ukf.P
        source = "fixed"
        if self.ik is not None:
            self._keep_parameters()
            k, c = math.exp(float(x[self.ik])), float(x[self.ic])
            ksd, csd = k * math.sqrt(max(P[self.ik, self.ik], 0.0)), math.sqrt(max(P[self.ic, self.ic], 0.0))
            source = "adaptive"
        else:
            k, c, ksd, csd = 1.0, cfg.damping, 0.0, 0.0
        if self.ig is not None:
            self._gain = (min(max(float(x[self.ig]), 0.0), 2.0), float(P[self.ig, self.ig]))
            x[self.ig] = self._gain[0]
        if not self._handed_over and self._learn_began is not None and not self._prior_pending:
            cond = None
            if ksd >= cfg.handover_sd * k and t - self._learn_began < cfg.handover_time:
                cond = self._conditioned(x, P)
            if cond is None:
                self._handed_over = True  # learnt, or the model contradicted: the marginal from this sample on
            else:
                x, P = cond
                k, c, ksd, csd, source = 1.0, cfg.damping, 0.0, 0.0, "conditioned"
        fe = [0.0, 0.0]
        if self.ig is not None:
            g = float(x[self.ig])
            fe = [g * self._rep_err[0], g * self._rep_err[1]]
        if self.ie is not None:
            fe[0] += float(x[self.ie])
            fe[1] += float(x[self.ie + 1])
        return RockingEstimate(
            t_device=t, t_host=float(sample.t_host), phi=float(x[0]), phi_dot=float(x[1]), theta=float(x[2]),
            theta_dot=float(x[3]), psi_dot=float(x[4]), gyro_bias=(float(x[5]), float(x[6]), float(x[7])),
            phi_sd=math.sqrt(max(P[0, 0], 0.0)), phi_dot_sd=math.sqrt(max(P[1, 1], 0.0)),
            used_angles=bool(used[0]), used_gyro=bool(used[1]), reset=reset, t_state=t - cfg.sample_delay,
            stiffness=k, damping=c, stiffness_sd=ksd, damping_sd=csd, period=self.model_period / math.sqrt(k),
            fusion_error=(fe[0], fe[1]), source=source)


__all__ = ["EstimatorConfig", "EstimatorStats", "ReducedTable", "RockingEstimate", "RockingEstimator",
           "load_estimator_config"]
