"""The estimator when the object differs from its model (issue 11): online stiffness and damping, and theta held in
the README's hardware-free session. Checked against the simulated truth and the closed forms: a stiffness scale k
stretches the conservative dynamics' time by 1/sqrt(k), so k = (T_model / T_true)^2 of the linearised periods,
and the damping that gives the truth's decay in the model's equation is c_true M_model(0) / M_true(0) (phi_ddot =
-c kd/M phi_dot near phi = 0, kd the same in both)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from twin.estimation.estimator import EstimatorConfig, RockingEstimator
from twin.estimation.mount import MountConfig, calibrate_mount
from twin.estimation.zero_velocity import ZeroVelocityConfig, ZeroVelocityPredictor, run_predictor
from twin.model.dynamics import RockingModel
from twin.model.geometry import MassProperties, load_preset
from twin.sim.imu import SimImu, SimImuConfig
from twin.sim.model_imu import simulate_run

AB, HEE = 1.35, 1.26
MOUNT = MountConfig.from_rpy(0.1, -0.05, 1.5)
DAMPING = 0.075  # the estimator's (its default)


def _inertia_scaled(scale: float):
    pre = load_preset("cad_1p04kg")
    mp = pre.mass
    return dataclasses.replace(pre, mass=MassProperties(mass=mp.mass, com=mp.com,
                                                        inertia=tuple(scale * v for v in mp.inertia)))


@pytest.fixture(scope="module")
def slow_object():
    """The real object rocks ~8 % slower than the model (inertia about the centre of mass x 1.25) with half the
    model's damping: 14 s released from 20 deg, the realistic BNO055."""
    truth = RockingModel(_inertia_scaled(1.25), AB, HEE, damping=0.5 * DAMPING)
    run = simulate_run(truth, math.radians(20.0), 14.0,
                       imu_config=SimImuConfig(seed=11, mount_quat=MOUNT.quat, mount_position=(0.3, 0.0, 0.4)))
    return truth, run


def _timing(run, cfg):
    est = RockingEstimator(dataclasses.replace(cfg, sample_delay=run.state_delay), MOUNT)
    pred = ZeroVelocityPredictor.for_estimator(est, ZeroVelocityConfig(lead=0.05, latency=run.latency))
    ests, evs = run_predictor(run, est, pred)
    times = np.array([e.t_zero_host for e in evs])
    errs = []
    for z, a in zip(run.zero_times[3:], run.zero_amplitudes[3:]):  # after the first three rocks
        if a >= math.radians(5.0):
            i = int(np.argmin(np.abs(times - z)))
            assert abs(times[i] - z) < 0.1, "a zero without its event"
            errs.append(times[i] - z)
    ts = np.array([e.t_state for e in ests])
    k = ts > run.zero_times[2]
    phi_rms = math.degrees(float(np.sqrt(np.mean((np.array([e.phi for e in ests]) - np.interp(ts, run.t, run.phi))[k] ** 2))))
    return est, np.array(errs), phi_rms


def test_adaptive_learns_the_period_and_damping_and_keeps_the_timing(slow_object):
    truth, run = slow_object
    model = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=DAMPING)
    ratio = truth.linearised_period(HEE) / model.linearised_period(HEE)
    assert 1.06 < ratio < 1.10  # the model is wrong by the amounts
    est, errs, phi_rms = _timing(run, EstimatorConfig())
    assert est.stiffness == pytest.approx(1.0 / ratio ** 2, rel=0.015)
    assert est.period == pytest.approx(truth.linearised_period(HEE), rel=0.01)
    c_equiv = 0.5 * DAMPING * model.reduced_terms(0.0, HEE)[0] / truth.reduced_terms(0.0, HEE)[0]
    assert est.damping == pytest.approx(c_equiv, rel=0.1)  # measured +0.8..+3.4 % (seeds 11-13)
    # the zeros after the first three rocks (5 here; measured mean -1.4..+0.6 ms, sd 2.3..4.3 ms over seeds 11-13:
    # the sd target, <= 3 ms, is measured over many zeros by benchmarks/bench_estimator.py --part grid)
    assert len(errs) >= 4
    assert abs(errs.mean()) < 0.003 and errs.std(ddof=1) < 0.005
    assert phi_rms < 0.1  # measured 0.05-0.07 deg (the fixed model: 0.19-0.25)
    # the fixed model on the same stream: its forecasts run on the model's (shorter) period, 10-12 ms early
    _, errs_fixed, _ = _timing(run, EstimatorConfig(adapt=False))
    assert errs_fixed.mean() < -0.005


def test_estimates_are_conditioned_on_the_model_until_the_stiffness_is_learnt():
    """EstimatorConfig.handover_sd: until the adaptive filter knows the stiffness to 1 %, its estimates are its state
    given the model's stiffness and damping (the Gaussian conditional), then its marginal -- output only, the filter
    runs exactly as without it; on an object that matches the model the conditioned estimate is closer to the truth
    over the first swings than the marginal."""
    truth = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.0)
    run = simulate_run(truth, math.radians(16.0), 6.0,
                       imu_config=SimImuConfig(seed=101, mount_quat=MOUNT.quat, mount_position=(0.3, 0.0, 0.4)))
    cfg = EstimatorConfig(damping=0.0, sample_delay=run.state_delay)

    def estimates(c):
        est = RockingEstimator(c, MOUNT)
        return est, [e for e in map(est.update, run.samples) if e is not None]

    est, cond = estimates(cfg)
    alone_est, alone = estimates(dataclasses.replace(cfg, handover_sd=0.0))
    src = [e.source for e in cond]
    first = src.index("conditioned")  # the learning begins at the second sample (the first initialises the filter)
    n = src.index("adaptive", first)
    assert first == 1 and set(src[first:n]) == {"conditioned"} and set(src[n:]) == {"adaptive"}
    t_hand = cond[n].t_device - cond[0].t_device
    assert 0.5 < t_hand < truth.linearised_period(HEE)  # measured 2.2 s (the period 2.60 s)
    assert alone[n - 1].stiffness_sd >= 0.01 * alone[n - 1].stiffness and alone[n].stiffness_sd < 0.01 * alone[n].stiffness
    assert all(e.stiffness == 1.0 and e.damping == 0.0 and e.stiffness_sd == 0.0 for e in cond[first:n])
    assert cond[n:] == alone[n:]  # the marginal after the hand-over, the filter untouched by the conditioning
    assert np.array_equal(est.ukf.x, alone_est.ukf.x) and np.array_equal(est.ukf.P, alone_est.ukf.P)

    def rms(ests):
        ts = np.array([e.t_state for e in ests])
        err = np.array([e.phi for e in ests]) - np.interp(ts, run.t, run.phi)
        return math.degrees(float(np.sqrt(np.mean(err[ts > 1.0] ** 2))))
    assert rms(cond[:n]) < 0.8 * rms(alone[:n])  # measured 0.15 against 0.45 deg (seed 101; 102, 103: 0.24 / 0.78, 0.09 / 0.29)


def test_fixed_model_mode_keeps_the_model():
    from scripts import cmd_estimate, rockwalk

    est = RockingEstimator(EstimatorConfig(adapt=False), MOUNT)
    assert est.ik is None and est.stiffness == 1.0 and est.damping == DAMPING
    assert est.nx == RockingEstimator(EstimatorConfig(), MOUNT).nx - 2
    for flags, adapt in (([], True), (["--fixed-model"], False)):
        args = rockwalk.build_parser().parse_args(["estimate", "--imu", "loop://", *flags])
        assert cmd_estimate.build(args)[0].config.adapt is adapt


def test_readme_session_theta_holds_at_the_extremes():
    """imu-emulate --mount-rpy-deg 10 -20 35 --rest-s 6 (the model loss-free at 14 deg), calibrate-mount, estimate:
    each client gets the same stream (a fresh SimImu of the same seed, 6 s of rest, then the push). theta at the
    rocking extremes stays at tilt(14 deg, hee) within 0.3 deg over 30 s (the first model drifted by 1-3 deg)."""
    from bridge.imu_stream import RestThenRelease
    from twin.model.motion import default_row1_motion

    mount = MountConfig.from_rpy(*(math.radians(x) for x in (10.0, -20.0, 35.0)))
    cfg = SimImuConfig(seed=101, latency=0.010, mount_quat=mount.quat)
    motion = RestThenRelease(default_row1_motion(), 6.0)
    imu, samples = SimImu(cfg), []
    for k in range(int(36.0 * 200) + 1):  # imu-emulate's default feed, 200 Hz
        samples.extend(imu.update(k / 200.0, *motion(k / 200.0)))
    kin, hee = motion.motion.model.kin, motion.motion.model.hee
    cal = calibrate_mount([s for s in samples if s.t_device < 3.0], [s for s in samples if 6.0 <= s.t_device < 12.0],
                          kin, hee)
    est = RockingEstimator(EstimatorConfig(sample_delay=cfg.mean_state_delay), cal.mount)
    ests = [e for e in (est.update(s) for s in samples) if e is not None]
    assert est.stats.resets <= 1  # the push (the rates jump from rest)
    w = np.array([e.phi_dot for e in ests])
    ext = [i for i in range(1, len(ests)) if ests[i].t_state > 7.0 and w[i - 1] * w[i] < 0]
    assert len(ext) >= 18
    err = np.degrees(np.array([ests[i].theta for i in ext]) - kin.tilt(math.radians(14.0), hee))
    assert np.abs(err).max() < 0.3  # measured 0.11 deg over 60 s (the first model's filter: 3.2 deg, drifting)
    assert all(abs(abs(math.degrees(ests[i].phi)) - 14.0) < 0.6 for i in ext)
