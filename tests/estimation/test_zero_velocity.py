"""Zero-velocity predictor against exact phi_dot zero crossings; the tuned gyro-threshold baseline beside it.

The first tests use the ideal simulated IMU (SimImuConfig.ideal, 15 ms transport) and the estimator without its
delay models (IDEAL_EST); the realistic BNO055 is the last test."""
import math

import numpy as np
import pytest

from twin.model.dynamics import RockingModel
from twin.estimation.estimator import EstimatorConfig, RockingEstimate, RockingEstimator, ReducedTable
from twin.sim.model_imu import simulate_run
from twin.model.geometry import load_preset
from twin.robot.interfaces import ImuSample
from twin.estimation.mount import MountConfig
from twin.sim.imu import SimImuConfig
from twin.estimation.zero_velocity import (ThresholdConfig, ThresholdTrigger, ZeroVelocityConfig, ZeroVelocityPredictor,
                                run_predictor, run_threshold, timing_stats, tune_threshold)

AB, HEE = 1.35, 1.26
MOUNT = MountConfig.from_rpy(0.1, -0.05, 1.5)
ARM = math.radians(10.0)
MIN_AMP = math.radians(8.0)
IDEAL_EST = dict(sample_delay=0.0, sample_age_sd=0.0, tilt_error_sd=0.0)


@pytest.fixture(scope="module")
def sustained():
    model = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.0)
    runs = [simulate_run(model, math.radians(16.0), 10.0, seed=s,
                         imu_config=SimImuConfig.ideal(latency=0.015, seed=s, mount_quat=MOUNT.quat))
            for s in (31, 32)]
    return model, runs


def test_time_to_zero_matches_exact_crossings():
    model = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.075)
    tab = ReducedTable(model, HEE)
    pred = ZeroVelocityPredictor(tab)
    t = np.arange(0.0, 4.0, 0.001)
    tr = model.simulate_fixed(math.radians(17.0), 4.0, t_eval=t, outputs=False)
    z = tr.events[1]  # the second turning point
    for back in (0.6, 0.3, 0.1, 0.02):
        i = int(round((z - back) / 0.001))
        r = pred.time_to_zero(float(tr.phi[i]), float(tr.dphi[i]))
        assert r is not None
        assert t[i] + r[0] == pytest.approx(z, abs=2e-4)
        assert r[1] == pytest.approx(float(np.interp(z, t, tr.phi)), abs=1e-4)
    assert pred.time_to_zero(0.0, 1e-3) is not None  # tiny swing: still a turning point
    pred_short = ZeroVelocityPredictor(tab, ZeroVelocityConfig(horizon=0.1, lead=0.05))
    i = int(round((z - 0.5) / 0.001))
    assert pred_short.time_to_zero(float(tr.phi[i]), float(tr.dphi[i])) is None  # beyond the horizon


def test_predictor_beats_tuned_threshold_trigger(sustained):
    model, (tune_run, eval_run) = sustained
    thr, _ = tune_threshold([tune_run], np.radians(np.arange(0.25, 9.01, 0.25)), arm=ARM,
                            bias_of=lambda r: r.imu_bias, min_amplitude=MIN_AMP)
    tevs = run_threshold(eval_run.samples, ThresholdConfig(threshold=thr, arm=ARM, bias=eval_run.imu_bias))
    t_st = timing_stats(tevs, eval_run.zero_times, eval_run.zero_amplitudes, MIN_AMP)
    # the fixed model (the right one here) and no rate-proportional gyro noise (an ideal gyro has no scale error):
    # the lead check below is within one sample interval, i.e. no forecast may move earlier by more than the
    # slack between samples; the adaptive model's and the scale-noise model's forecasts jitter by 2-3 ms (their
    # timing is checked in test_adaptive.py)
    est = RockingEstimator(EstimatorConfig(damping=0.0, adapt=False, gyro_scale_sd=0.0, **IDEAL_EST), MOUNT)
    zv = ZeroVelocityConfig(lead=0.05, latency=0.015)
    pred = ZeroVelocityPredictor.for_estimator(est, zv)
    _, evs = run_predictor(eval_run, est, pred)
    p_st = timing_stats(evs, eval_run.zero_times, eval_run.zero_amplitudes, MIN_AMP)
    assert p_st.n >= 6 and p_st.missed == 0 and p_st.spurious == 0 and p_st.late == 0
    assert abs(p_st.mean) <= 0.005 and p_st.sd <= 0.003, p_st.summary("predictor")
    assert p_st.sd < t_st.sd, (p_st.summary("predictor"), t_st.summary("threshold"))
    # each event fires ahead of its zero by the lead, within one sample interval
    for e in evs:
        assert 0.05 - 0.0101 < e.t_zero_host - e.t_fire_host <= 0.05 + 1e-9
    # and says where the swing turns
    amps = sorted(abs(e.phi_at_zero) for e in evs)
    assert amps[0] == pytest.approx(math.radians(16.0), abs=math.radians(0.1))


def test_latency_compensation_is_what_removes_the_bias(sustained):
    _, (_, run) = sustained
    means = []
    for latency in (0.015, 0.0):
        est = RockingEstimator(EstimatorConfig(damping=0.0, **IDEAL_EST), MOUNT)
        pred = ZeroVelocityPredictor.for_estimator(est, ZeroVelocityConfig(lead=0.05, latency=latency))
        _, evs = run_predictor(run, est, pred)
        means.append(timing_stats(evs, run.zero_times, run.zero_amplitudes, MIN_AMP).mean)
    # the events then fire from other samples, so the forecasts differ by their own error (~1 ms)
    assert means[1] - means[0] == pytest.approx(0.015, abs=0.002)
    assert abs(means[0]) < 0.003


def _est(t, phi, w, reset=False):
    return RockingEstimate(t_device=t, t_host=t + 0.015, phi=phi, phi_dot=w, theta=0.37, theta_dot=0.0,
                           psi_dot=0.0, gyro_bias=(0.0, 0.0, 0.0), phi_sd=0.0, phi_dot_sd=0.0, used_angles=True,
                           used_gyro=True, reset=reset)


def test_late_event_when_zero_passes_unseen():
    model = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.0)
    pred = ZeroVelocityPredictor(ReducedTable(model, HEE), ZeroVelocityConfig(lead=0.0, horizon=0.05, step=0.01, latency=0.015))
    assert pred.update(_est(0.0, -0.1, 0.5)) is None  # inward: arms, no forecast
    assert pred.update(_est(0.5, 0.2, 0.3)) is None  # outward, zero beyond the 50 ms horizon
    ev = pred.update(_est(0.6, 0.21, -0.1))  # the sign flipped between samples
    assert ev is not None and ev.late and ev.swing == 1
    assert ev.t_zero_host == pytest.approx(0.5 + 0.1 * 0.3 / 0.4, abs=1e-9)  # interpolated, host clock
    assert pred.late == 1


def test_threshold_trigger_state_machine():
    trig = ThresholdTrigger(ThresholdConfig(threshold=0.05, arm=0.2))
    def s(t, g):
        return ImuSample(seq=0, t_device=t, t_host=t + 0.01, quat=(1, 0, 0, 0), gyro=(0.0, 0.0, g), accel=(0, 0, 9.8))
    assert trig.update(s(0.0, 0.01)) is None  # not armed yet
    assert trig.update(s(0.1, 0.5)) is None  # armed
    ev = trig.update(s(0.2, 0.04))
    assert ev is not None and ev.t_zero_host == pytest.approx(0.21)
    assert trig.update(s(0.3, 0.01)) is None  # disarmed until the next swing
    assert trig.update(s(0.4, float("nan"))) is None


def test_config_validation():
    with pytest.raises(ValueError, match="lead"):
        ZeroVelocityConfig(lead=-0.01)
    with pytest.raises(ValueError, match="horizon"):
        ZeroVelocityConfig(lead=1.0, horizon=0.5)
    with pytest.raises(ValueError, match="arm"):
        ThresholdConfig(threshold=0.2, arm=0.1)
    with pytest.raises(ValueError, match="step"):
        ZeroVelocityConfig(step=0.0)


def test_realistic_imu_meets_the_timing_targets_and_the_delay_model_is_what_removes_the_bias():
    model = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.0)
    cfgs = [SimImuConfig(seed=s, mount_quat=MOUNT.quat, mount_position=(0.3, 0.0, 0.4)) for s in (41, 42)]
    runs = [simulate_run(model, math.radians(16.0), 10.0, imu_config=c) for c in cfgs]
    thr, _ = tune_threshold([runs[0]], np.radians(np.arange(0.25, 9.01, 0.25)), arm=ARM,
                            bias_of=lambda r: r.imu_bias, min_amplitude=MIN_AMP)
    t_st = timing_stats(run_threshold(runs[1].samples, ThresholdConfig(threshold=thr, arm=ARM, bias=runs[1].imu_bias)),
                        runs[1].zero_times, runs[1].zero_amplitudes, MIN_AMP)
    means = []
    for delay in (0.012, 0.0):
        est = RockingEstimator(EstimatorConfig(damping=0.0, sample_delay=delay), MOUNT)
        pred = ZeroVelocityPredictor.for_estimator(est, ZeroVelocityConfig(lead=0.05, latency=cfgs[1].latency))
        _, evs = run_predictor(runs[1], est, pred)
        st = timing_stats(evs, runs[1].zero_times, runs[1].zero_amplitudes, MIN_AMP)
        assert st.n >= 6 and st.missed == 0 and st.spurious == 0
        means.append(st.mean)
        if delay:
            assert abs(st.mean) <= 0.005 and st.sd <= 0.003, st.summary("predictor")  # the targets
            assert st.sd < t_st.sd, (st.summary("predictor"), t_st.summary("threshold"))
    # without the sample-age + gyro-filter delay the zeros are announced late by about that delay (12 ms)
    assert means[1] - means[0] == pytest.approx(0.012, abs=0.002)


def _estimate(t, phi, w):
    return RockingEstimate(t_device=t, t_host=t, phi=phi, phi_dot=w, theta=0.37, theta_dot=0.0, psi_dot=0.0,
                           gyro_bias=(0.0, 0.0, 0.0), phi_sd=1e-3, phi_dot_sd=1e-3, used_angles=True, used_gyro=True)


def test_a_wobble_on_the_inward_half_neither_fires_nor_hides_the_next_zero():
    """The counter-roll of a relocation just after a zero can turn phi_dot through 0 twice while phi keeps its
    sign (a dip on the inward half). That is no turning point of the swing: the predictor must fire once per
    swing, on the swing's side, and still fire for the swing after the wobble."""
    model = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.02)
    pred = ZeroVelocityPredictor(ReducedTable(model, HEE), ZeroVelocityConfig(latency=0.0))
    dt = 0.005
    t = np.arange(0.0, 6.0, dt)
    tr = model.simulate_fixed(math.radians(14.0), 6.0, t_eval=t, outputs=False)
    zeros = [z for z in tr.events if 0.2 < z < 5.8]
    t_w = zeros[0] + 0.15  # a dip after the first zero, on the inward half: phi keeps its sign, phi_dot flips twice
    bump = 0.03 * np.exp(-((t - t_w) / 0.05) ** 2)
    sign0 = math.copysign(1.0, float(np.interp(zeros[0], t, tr.phi)))
    phi = tr.phi - sign0 * bump
    w = np.gradient(phi, dt)
    window = np.abs(t - t_w) < 0.12
    assert np.any(np.diff(np.sign(w[window])) != 0), "the wobble must turn phi_dot through zero"
    assert np.all(np.sign(phi[window]) == sign0)
    events = [e for e in (pred.update(_estimate(float(ti), float(p), float(v))) for ti, p, v in zip(t, phi, w))
              if e is not None]
    sides = [math.copysign(1.0, e.phi_at_zero) for e in events]
    want = [math.copysign(1.0, float(np.interp(z, t, tr.phi))) for z in zeros]
    assert sides[:len(want)] == want and len(events) in (len(want), len(want) + 1)
    for e, z in zip(events, zeros):
        assert abs(e.t_zero_host - z) < 0.02
