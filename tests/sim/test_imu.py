"""twin.sim.imu against analytic cases: the ideal sensor (SimImuConfig.ideal) and each realistic effect alone."""
from __future__ import annotations

import math

import numpy as np
import pytest

from twin.robot.interfaces import ImuClosed
from twin.sim.imu import (DATASHEET_GYRO_NOISE_DENSITY, SimImu, SimImuConfig, heading, matrix_to_quat, quat_to_matrix,
                          rot_y, rot_z, sensor_point_motion)

QUIET = dict(gyro_noise_density=0.0, gyro_bias=(0.0, 0.0, 0.0), accel_noise_density=0.0)
G = 9.81


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def run(imu, motion, t_end, dt=0.001):
    """Feed the IMU at dt from t = 0 to t_end; returns (delivered samples, [time of the update delivering each])."""
    out, when = [], []
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        got = imu.update(t, *motion(t))
        out.extend(got)
        when.extend([t] * len(got))
    return out, when


def at_rest(r):
    return lambda t: (r, np.zeros(3), np.zeros(3))


def test_quaternion_helpers_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = -q if q[0] < 0 else q
        r = quat_to_matrix(q)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.linalg.det(r) == pytest.approx(1.0)
        assert np.allclose(matrix_to_quat(r), q, atol=1e-12)
    # a known one: 90 deg about z takes x to y
    assert np.allclose(quat_to_matrix((math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4))) @ [1, 0, 0], [0, 1, 0])
    assert heading(rot_z(0.7) @ rot_y(0.3)) == pytest.approx(0.7)


def test_at_rest_accel_reads_plus_g_up_and_quaternion_is_the_mount_with_heading_zeroed():
    mount = rot_x(math.radians(30))  # sensor tipped 30 deg about the body x axis
    cfg = SimImuConfig.ideal(mount_quat=SimImuConfig.mount_from_matrix(mount), quantize=False, **QUIET)
    imu = SimImu(cfg)
    body = rot_z(math.radians(50))  # the object points 50 deg away from world x: IMUPLUS does not know
    samples, _ = run(imu, at_rest(body), 0.2)
    c, s = math.cos(math.radians(15)), math.sin(math.radians(15))
    for smp in samples:
        assert smp.quat == pytest.approx((c, s, 0.0, 0.0), abs=1e-12)
        assert smp.accel == pytest.approx((0.0, G * 0.5, G * math.sqrt(3) / 2), abs=1e-12)
        assert smp.gyro == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)


def test_flat_at_rest_quantised_reads_exactly_the_grid():
    imu = SimImu(SimImuConfig.ideal(**QUIET))
    samples, _ = run(imu, at_rest(np.eye(3)), 0.05)
    assert all(s.accel == (0.0, 0.0, 9.81) and s.quat == (1.0, 0.0, 0.0, 0.0) for s in samples)


def test_heading_is_relative_to_the_first_sample():
    cfg = SimImuConfig.ideal(quantize=False, **QUIET)
    imu = SimImu(cfg)
    turn = math.radians(20)
    tilt = math.radians(10)

    def motion(t):
        psi = 1.2 + (turn if t >= 0.1 else 0.0)  # starts at heading 1.2 rad, later turned by 20 deg
        return rot_z(psi) @ rot_y(tilt), np.zeros(3), np.zeros(3)

    samples, _ = run(imu, motion, 0.2)
    first = samples[0]
    assert np.allclose(quat_to_matrix(first.quat), rot_y(tilt), atol=1e-12)
    last = samples[-1]
    assert np.allclose(quat_to_matrix(last.quat), rot_z(turn) @ rot_y(tilt), atol=1e-12)


def test_constant_rotation_rate_gyro_mean_is_rate_plus_bias():
    w = np.array([0.0, 0.0, 1.3])  # rad/s about world z
    mount = rot_y(math.radians(40))
    cfg = SimImuConfig.ideal(mount_quat=SimImuConfig.mount_from_matrix(mount), seed=5)
    imu = SimImu(cfg)
    assert np.all(np.abs(imu.gyro_bias) <= math.radians(1.0)) and np.any(imu.gyro_bias != 0)
    samples, _ = run(imu, lambda t: (rot_z(w[2] * t), w, np.zeros(3)), 20.0, dt=0.005)
    g = np.array([s.gyro for s in samples])
    want = mount.T @ w + imu.gyro_bias  # body rate is w; in the sensor frame M^T w
    n = len(g)
    sigma = math.sqrt(cfg.gyro_noise_rms**2 + cfg.gyro_lsb**2 / 12)
    assert n == 2000  # t = 0 .. 19.99 s; the one at 20.0 s is still in flight (latency)
    assert np.all(np.abs(g.mean(axis=0) - want) < 5 * sigma / math.sqrt(n))


def test_fixed_bias_and_drawn_bias_per_seed():
    assert np.array_equal(SimImu(SimImuConfig.ideal(gyro_bias=(0.01, -0.02, 0.0))).gyro_bias, [0.01, -0.02, 0.0])
    b1, b2, b1again = (SimImu(SimImuConfig.ideal(seed=s)).gyro_bias for s in (1, 2, 1))
    assert np.array_equal(b1, b1again) and not np.array_equal(b1, b2)


def test_noise_std_matches_config():
    cfg = SimImuConfig.ideal(quantize=False, gyro_bias=(0.0, 0.0, 0.0), seed=11)
    imu = SimImu(cfg)
    samples, _ = run(imu, at_rest(np.eye(3)), 40.0, dt=0.01)
    g = np.array([s.gyro for s in samples])
    a = np.array([s.accel for s in samples])
    n = len(g)
    assert n == 4000
    tol = 5 / math.sqrt(2 * (n - 1))  # 5 standard errors of a sample standard deviation (relative)
    # low-pass off: white over the 50 Hz output band at the datasheet density (0.1 deg/s rms at 47 Hz)
    assert cfg.gyro_noise_rms == pytest.approx(math.radians(0.1) * math.sqrt(50.0 / 47.0))
    assert np.all(np.abs(g.std(axis=0, ddof=1) / cfg.gyro_noise_rms - 1) < tol)
    want_a = 150e-6 * 9.80665 * math.sqrt(62.5)
    assert cfg.accel_noise_rms == pytest.approx(want_a)
    assert np.all(np.abs(a.std(axis=0, ddof=1) / want_a - 1) < tol)
    assert np.all(np.abs(a.mean(axis=0) - [0, 0, G]) < 5 * want_a / math.sqrt(n))


def test_quantisation_grid():
    imu = SimImu(SimImuConfig.ideal(seed=2))
    samples, _ = run(imu, lambda t: (rot_z(0.3 * t) @ rot_x(0.2), np.array([0, 0, 0.3]), np.zeros(3)), 0.5)
    for s in samples:
        for v, lsb in [(s.quat, 2.0**-14), (s.gyro, math.radians(1 / 16)), (s.accel, 0.01)]:
            k = np.array(v) / lsb
            assert np.allclose(k, np.round(k), atol=1e-9)


def test_latency_is_exact_and_samples_are_100hz():
    cfg = SimImuConfig.ideal(latency=0.0173, device_clock_offset=2.5, **QUIET)
    imu = SimImu(cfg)
    samples, when = run(imu, at_rest(np.eye(3)), 1.0)
    t_dev = np.array([s.t_device for s in samples]) - 2.5
    t_host = np.array([s.t_host for s in samples])
    assert np.allclose(np.diff(t_dev), 0.01, atol=1e-9)
    assert np.allclose(t_host - t_dev, 0.0173, atol=1e-12)
    # delivered by the first physics update at or after t_host, never before
    assert np.all(np.array(when) >= t_host - 1e-9) and np.all(np.array(when) - t_host < 0.001)
    assert [s.seq for s in samples] == list(range(len(samples)))
    assert samples[-1].t_host <= 1.0 and len(samples) == 99  # t = 0.00 .. 0.98 delivered by t = 1.0


def test_same_seed_identical_stream_other_seed_differs():
    def stream(seed):
        imu = SimImu(SimImuConfig.ideal(seed=seed))
        return run(imu, lambda t: (rot_z(t), np.array([0, 0, 1.0]), np.array([0.1, 0, 0])), 0.3)[0]

    assert stream(4) == stream(4)
    assert stream(4) != stream(5)


def test_centripetal_acceleration_at_an_offset_sensor():
    w, r_body = 2.0, np.array([0.5, 0.0, 0.0])
    cfg = SimImuConfig.ideal(mount_position=tuple(r_body), quantize=False, **QUIET)
    imu = SimImu(cfg)

    def motion(t):
        r = rot_z(w * t)
        om = np.array([0.0, 0.0, w])
        return r, om, sensor_point_motion(np.zeros(3), r, om, np.zeros(3), cfg.mount_position)

    samples, _ = run(imu, motion, 0.5)
    for s in samples:
        assert s.accel == pytest.approx((-w * w * 0.5, 0.0, G), abs=1e-12)  # towards the axis, sensor frame
        assert s.gyro == pytest.approx((0.0, 0.0, w), abs=1e-12)


def test_read_and_samples_follow_the_imu_protocol():
    imu = SimImu(SimImuConfig.ideal(**QUIET))
    assert imu.read() is None
    delivered, _ = run(imu, at_rest(np.eye(3)), 0.1)
    first = imu.read()
    rest = list(imu.samples())
    assert [first, *rest] == delivered
    imu.close()
    with pytest.raises(ImuClosed):
        imu.update(1.0, np.eye(3), np.zeros(3), np.zeros(3))


def test_bad_config_and_input_are_refused():
    for bad in (dict(rate=0), dict(latency=-1), dict(mount_quat=(1, 1, 0, 0)), dict(calib=300), dict(seed=-1),
                dict(gyro_bias=(0, 0)), dict(mount_position=(0, 0, float("nan"))), dict(sample_age_max=0.02),
                dict(read_jitter=0.01), dict(gyro_bandwidth=-1.0), dict(fusion_tau=float("inf")),
                dict(gyro_scale_error=(0.6, 0, 0)), dict(accel_offset_tau=0.0), dict(gyro_noise_density=-1e-3)):
        with pytest.raises(ValueError):
            SimImuConfig(**bad)
    with pytest.raises(ValueError):
        SimImuConfig.mount_from_matrix(np.diag([1.0, 1.0, -1.0]))
    imu = SimImu()
    imu.update(0.1, np.eye(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="backwards"):
        imu.update(0.05, np.eye(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError):
        imu.update(0.2, np.eye(2), np.zeros(3), np.zeros(3))


# ---- the realistic effects, one at a time -------------------------------------------------------------------
OFF = dict(quantize=False, **QUIET)


def test_defaults_are_the_realistic_bno055():
    cfg = SimImuConfig()
    assert cfg.sample_age_max == 0.010 and cfg.gyro_bandwidth == 32.0 and cfg.fusion_tau == 1.0
    assert cfg.gyro_noise_density == pytest.approx(math.radians(0.1) / math.sqrt(47.0))
    assert cfg.gyro_group_delay == pytest.approx(math.sqrt(2) / (2 * math.pi * 32.0))  # 7.03 ms
    assert cfg.mean_state_delay == pytest.approx(0.005 + cfg.gyro_group_delay)
    imu = SimImu(cfg)
    assert np.all(np.abs(imu.gyro_scale_error) <= 0.01) and np.any(imu.gyro_scale_error != 0)


def test_sample_age_is_uniform_0_to_10_ms_and_independent():
    """Rate ramp w = c t about z: an aged gyro reads c (t_poll - age), so age = t_poll - gyro / c exactly
    (the history is interpolated linearly, exact for a linear signal)."""
    c = 0.5
    cfg = SimImuConfig.ideal(sample_age_max=0.010, seed=3, **OFF)
    imu = SimImu(cfg)
    samples, _ = run(imu, lambda t: (rot_z(0.5 * c * t * t), np.array([0, 0, c * t]), np.zeros(3)), 40.0)
    t_dev = np.array([s.t_device for s in samples])
    assert np.allclose(np.diff(t_dev), 0.01, atol=1e-9)  # the polls stay on the 100 Hz schedule
    age = t_dev - np.array([s.gyro[2] for s in samples]) / c
    age = age[1:]  # the first poll has no history before it (held)
    n = len(age)
    assert np.all(age >= -1e-9) and np.all(age < 0.010 + 1e-9)
    assert abs(age.mean() - 0.005) < 5 * (0.01 / math.sqrt(12)) / math.sqrt(n)
    assert abs(age.std() / (0.01 / math.sqrt(12)) - 1) < 5 / math.sqrt(2 * n) * 1.12  # (uniform: kurtosis 1.8)
    hist, _ = np.histogram(age, bins=10, range=(0, 0.01))
    assert hist.min() > 0.8 * n / 10  # flat
    r1 = np.corrcoef(age[:-1], age[1:])[0, 1]
    assert abs(r1) < 5 / math.sqrt(n)  # independent per sample
    # and the quaternion is aged by the same amount (angle = c t^2 / 2 at t_poll - age)
    ang = np.array([2 * math.atan2(s.quat[3], s.quat[0]) for s in samples])[1:]
    want = 0.5 * c * (t_dev[1:] - age) ** 2 - 0.0  # first sample: heading zeroed at t = 0
    assert np.allclose(np.unwrap(ang), np.unwrap(want - want[0] + ang[0]), atol=2e-4)


def _butterworth_response(f, fc, dt):
    """Analytic response of the bilinear (pre-warped) 2nd-order Butterworth: the analog prototype at
    Omega = tan(pi f dt) / tan(pi fc dt)."""
    om = np.tan(np.pi * f * dt) / np.tan(np.pi * fc * dt)
    return 1.0 / (1.0 - om ** 2 + 1j * math.sqrt(2) * om)


@pytest.mark.parametrize("f", [1.0, 10.0])
def test_gyro_lowpass_matches_the_butterworth_response(f):
    amp, dt = 0.5, 0.001
    cfg = SimImuConfig.ideal(gyro_bandwidth=32.0, **OFF)
    imu = SimImu(cfg)
    wz = lambda t: amp * math.sin(2 * math.pi * f * t)  # noqa: E731
    samples, _ = run(imu, lambda t: (np.eye(3), np.array([0, 0, wz(t)]), np.zeros(3)), 3.0, dt=dt)
    t = np.array([s.t_device for s in samples])
    g = np.array([s.gyro[2] for s in samples])
    k = t > 0.5
    X = np.column_stack([np.sin(2 * np.pi * f * t[k]), np.cos(2 * np.pi * f * t[k])])
    (a, b), *_ = np.linalg.lstsq(X, g[k], rcond=None)
    got = (a + 1j * b) / amp  # a sin + b cos = Im(H e^{j w t}) amp, H = a + j b
    want = _butterworth_response(f, 32.0, dt)
    assert abs(got - want) < 1e-3
    if f == 1.0:  # the low-frequency group delay: sqrt(2) / (2 pi fc) = 7.03 ms
        delay = -np.angle(got) / (2 * np.pi * f)
        assert delay == pytest.approx(cfg.gyro_group_delay, rel=0.01)


def test_gyro_noise_density_through_the_lowpass():
    dt = 0.001
    cfg = SimImuConfig.ideal(gyro_bandwidth=32.0, gyro_noise_density=DATASHEET_GYRO_NOISE_DENSITY, quantize=False,
                             gyro_bias=(0.0, 0.0, 0.0), accel_noise_density=0.0, seed=4)
    imu = SimImu(cfg)
    samples, _ = run(imu, at_rest(np.eye(3)), 30.0, dt=dt)
    g = np.array([s.gyro for s in samples])[10:]
    # output variance = density^2 * (equivalent noise bandwidth of the filter), from its analytic response
    f = np.linspace(0.0, 0.5 / dt, 200001)
    enbw = np.trapezoid(np.abs(_butterworth_response(f[:-1], 32.0, dt)) ** 2, f[:-1])
    assert enbw == pytest.approx(math.pi / (2 * math.sqrt(2)) * 32.0, rel=0.01)  # ~ the analog 35.5 Hz
    want = DATASHEET_GYRO_NOISE_DENSITY * math.sqrt(enbw)
    assert cfg.gyro_noise_rms == pytest.approx(want, rel=0.01)
    n = len(g)
    # successive samples are correlated through the 32 Hz filter (lag-1 correlation ~0.3): effective n ~ n / 1.2
    tol = 5 * math.sqrt(1.2) / math.sqrt(2 * (n - 1))
    assert np.all(np.abs(g.std(axis=0, ddof=1) / want - 1) < tol), g.std(axis=0) / want


def test_scale_factor_error_on_a_constant_rate():
    w = 1.3
    cfg = SimImuConfig.ideal(gyro_scale_error=(0.0, 0.0, 0.008), **OFF)
    samples, _ = run(SimImu(cfg), lambda t: (rot_z(w * t), np.array([0, 0, w]), np.zeros(3)), 0.5)
    assert all(s.gyro[2] == pytest.approx(1.008 * w, abs=1e-12) for s in samples)
    drawn = np.array([SimImu(SimImuConfig(seed=s)).gyro_scale_error for s in range(200)])
    assert np.all(np.abs(drawn) <= 0.01) and abs(drawn.std() / (0.01 / math.sqrt(3)) - 1) < 0.15


def test_bias_walk_statistics_over_seeds():
    walk, T, dt = math.radians(0.004), 20.0, 0.05
    ends = []
    for seed in range(60):
        imu = SimImu(SimImuConfig.ideal(gyro_bias_walk=walk, seed=seed, rate=1.0, **OFF))  # few polls: fast
        for k in range(int(T / dt) + 1):
            imu.update(k * dt, np.eye(3), np.zeros(3), np.zeros(3))
        ends.append(imu.gyro_bias_now - imu.gyro_bias)
    e = np.array(ends).ravel()  # 180 independent N(0, walk^2 T)
    assert abs(e.std() / (walk * math.sqrt(T)) - 1) < 5 / math.sqrt(2 * len(e))
    assert abs(e.mean()) < 5 * walk * math.sqrt(T) / math.sqrt(len(e))


def test_fusion_mistakes_linear_acceleration_for_tilt_with_the_filter_time_constant():
    """Sensor level, gyro silent, accelerating at a along x: the fused 'up' turns towards the specific force
    direction f = (a, 0, g); the complementary filter's angle obeys alpha' = -sin(alpha) / tau, so
    tan(alpha / 2) = tan(alpha0 / 2) exp(-t / tau) with alpha0 = atan(a / g)."""
    a, tau = 2.0, 1.0
    cfg = SimImuConfig.ideal(fusion_tau=tau, **OFF)
    samples, _ = run(SimImu(cfg), lambda t: (np.eye(3), np.zeros(3), np.array([a, 0.0, 0.0])), 4.0)
    a0 = math.atan2(a, G)
    for s in samples[::20]:
        r = quat_to_matrix(s.quat)
        up = r[2]  # fused 'up' in the sensor frame
        tilt = math.atan2(up[0], up[2])  # towards +x: the fusion believes it is tipped
        alpha = 2 * math.atan(math.tan(a0 / 2) * math.exp(-s.t_device / tau))
        assert tilt == pytest.approx(a0 - alpha, abs=2e-4)
        assert abs(up[1]) < 1e-9
    assert math.atan2(*quat_to_matrix(samples[-1].quat)[2][[0, 2]]) > 0.95 * a0


def test_fusion_lags_a_rocking_with_the_gyro_filter():
    """Small rocking about the sensor's x axis through the sensor point (no linear acceleration, so the
    accelerometer's tilt is exact): the linearised complementary filter gives
    out = (j w tau H(w) + 1) / (j w tau + 1) x true, with H the gyro low-pass' response."""
    f, amp, tau, dt = 1.0, math.radians(1.0), 1.0, 0.001
    cfg = SimImuConfig.ideal(fusion_tau=tau, gyro_bandwidth=32.0, **OFF)
    w0 = 2 * math.pi * f

    def motion(t):
        ang = amp * math.sin(w0 * t)
        c, s_ = math.cos(ang), math.sin(ang)
        r = np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]])
        return r, np.array([amp * w0 * math.cos(w0 * t), 0, 0]), np.zeros(3)

    samples, _ = run(SimImu(cfg), motion, 8.0, dt=dt)
    t = np.array([s.t_device for s in samples])
    ang = np.array([math.atan2(*quat_to_matrix(s.quat)[[2, 2], [1, 2]]) for s in samples])
    k = t > 5.0  # after the filter's transient (5 tau)
    X = np.column_stack([np.sin(w0 * t[k]), np.cos(w0 * t[k]), np.ones(k.sum())])
    (p, q, _), *_ = np.linalg.lstsq(X, ang[k], rcond=None)
    got = (p + 1j * q) / amp
    jwt = 1j * w0 * tau
    want = (jwt * _butterworth_response(f, 32.0, dt) + 1) / (jwt + 1)
    assert abs(got - want) < 3e-3
    assert -np.angle(got) / w0 == pytest.approx(0.0068, abs=0.0003)  # ~0.97 of the 7.0 ms gyro delay


def test_residual_accel_offset_tilts_the_fusion_and_is_stationary():
    sd = 0.085
    r0 = np.array([SimImu(SimImuConfig(seed=s)).accel_residual for s in range(300)]).ravel()
    assert abs(r0.std() / sd - 1) < 5 / math.sqrt(2 * len(r0)) and abs(r0.mean()) < 5 * sd / math.sqrt(len(r0))
    cfg = SimImuConfig.ideal(fusion_tau=0.5, accel_offset_sd=sd, accel_offset_tau=1e6, seed=7, **OFF)
    imu = SimImu(cfg)
    off = imu.accel_residual.copy()
    samples, _ = run(imu, at_rest(np.eye(3)), 5.0)  # 10 fusion time constants
    assert np.allclose(imu.accel_residual, off, atol=1e-3)  # tau 1e6 s: it barely moves in 5 s
    f = imu.accel_residual + [0, 0, G]
    up = quat_to_matrix(samples[-1].quat)[2]
    assert np.allclose(up, f / np.linalg.norm(f), atol=1e-4)  # the fusion's 'up' is the offset accelerometer's
    assert np.allclose(samples[-1].accel, f, atol=1e-4)  # the last poll is 10 ms old: OU drift sd 1.2e-5
    tilt = math.degrees(math.acos(up[2]))
    assert 0.0 < tilt < 3.0


def test_each_effect_has_its_own_random_stream():
    """Switching the sample age off changes no other random number: at rest, with the low-pass and the slowly
    varying offsets off (an older state would differ by their drift), the gyro and accel noise are identical."""
    def stream(**kw):
        cfg = SimImuConfig(seed=12, gyro_bandwidth=0.0, fusion_tau=0.0, accel_offset_sd=0.0, gyro_bias_walk=0.0, **kw)
        return run(SimImu(cfg), at_rest(np.eye(3)), 0.5)[0]

    a, b = stream(), stream(sample_age_max=0.0)
    assert [s.gyro for s in a] == [s.gyro for s in b] and [s.accel for s in a] == [s.accel for s in b]
    assert stream() == stream()


def test_read_jitter_makes_irregular_polls_stamped_at_the_poll():
    cfg = SimImuConfig.ideal(read_jitter=0.004, seed=2, **OFF)
    samples, _ = run(SimImu(cfg), at_rest(np.eye(3)), 2.0)
    t = np.array([s.t_device for s in samples])
    late = t - np.round(t / 0.01) * 0.01
    assert np.all(late >= -1e-12) and np.all(late < 0.004) and late.std() > 1e-3
    assert np.allclose([s.t_host for s in samples], t + cfg.latency)


def _rock_and_turn(t):
    """A walking-like motion: rocking (0.25 rad, 2.4 rad/s) about the tilted base normal, and a 20 deg
    minimum-jerk turn about the vertical over 0.4 s (a relocation); exact body rate."""
    phi, dphi = 0.25 * math.sin(2.4 * t), 0.25 * 2.4 * math.cos(2.4 * t)
    u = min(max((t - 1.0) / 0.4, 0.0), 1.0)
    psi = math.radians(20) * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5)
    dpsi = math.radians(20) / 0.4 * (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4)
    tilt = rot_z(psi) @ rot_y(0.5)
    w = np.array([0.0, 0.0, dpsi]) + tilt @ np.array([0.0, 0.0, dphi])
    return tilt @ rot_z(phi), w, np.array([0.5 * math.sin(3 * t), 0.3 * math.cos(5 * t), 0.2 * math.sin(7 * t)])


def _feed(cfg, every, t_end=3.0, dt=0.001):
    """Feed every `every`-th step of a 1 ms clock (deliver() in between, as twin.sim.scene does); returns the samples
    and the step index at which each came out."""
    imu, out, when = SimImu(cfg), [], []
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        if k % every == 0:
            got = imu.update_rows(t, *(x.tolist() for x in _rock_and_turn(t)))
        elif imu.next_delivery_time <= t + 1e-12:
            got = imu.deliver(t)
        else:
            got = []
        out.extend(got)
        when.extend([k] * len(got))
    return out, when


def test_a_500_hz_feed_reads_like_a_1_khz_feed_within_the_noise():
    """The realistic sensor (sample age, 32 Hz gyro filter designed for the update rate, fusion) fed at 500 Hz
    instead of 1 kHz, with every random effect that is drawn per update switched off (white noise, drift,
    residual accel offset; the sample ages have their own stream and are the same): the same samples, delivered
    at the same 1 ms step, and the outputs differ by far less than the sensor's noise (measured: gyro <= 0.045
    deg/s vs 0.087 deg/s rms noise, quaternion <= 0.0085 deg, accel 5.5e-4 m/s^2 through its 62.5 Hz filter). At 250 Hz the pre-warped
    filter's delay falls to 6.65 ms (7.01 ms at 1 kHz) and the gyro is 0.23 deg/s off during the turn: checked
    too, so that this test can tell."""
    cfg = SimImuConfig(seed=3, gyro_noise_density=0.0, accel_noise_density=0.0, gyro_bias_walk=0.0,
                       accel_offset_sd=0.0, quantize=False)
    ref, when_ref = _feed(cfg, 1)
    fast, when = _feed(cfg, 2)
    assert len(ref) == len(fast) >= 300 and when == when_ref
    assert [(s.seq, s.t_host, s.t_device) for s in fast] == [(s.seq, s.t_host, s.t_device) for s in ref]

    def diffs(a, b):
        g = np.abs(np.array([s.gyro for s in a]) - np.array([s.gyro for s in b])).max()
        acc = np.abs(np.array([s.accel for s in a]) - np.array([s.accel for s in b])).max()
        dots = np.abs((np.array([s.quat for s in a]) * np.array([s.quat for s in b])).sum(axis=1))
        return g, acc, float(2 * np.arccos(np.clip(dots, 0.0, 1.0)).max())

    noisy = SimImuConfig()
    g, acc, ang = diffs(fast, ref)
    assert g < 0.6 * noisy.gyro_noise_rms, math.degrees(g)
    # accel: with the 62.5 Hz low-pass (designed for the feed rate) the pre-warped filter's delay is 3.41 ms at
    # 500 Hz vs 3.56 ms at 1 kHz: 0.14 ms x the motion's ~4 m/s^3 of jerk ~ 5.5e-4 m/s^2 (measured), 0.05 of
    # the noise rms (without the filter it was ~1e-5, bound 0.01)
    assert acc < 0.1 * noisy.accel_noise_rms, acc
    assert ang < 2 * 2 * noisy.quat_lsb, math.degrees(ang)  # two LSBs of the quaternion output
    slow, _ = _feed(cfg, 4)
    assert diffs(slow, ref)[0] > 2 * noisy.gyro_noise_rms


def test_deliver_and_update_rows_check_their_input():
    imu = SimImu(SimImuConfig.ideal())
    imu.update_rows(0.0, np.eye(3).tolist(), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="backwards"):
        imu.deliver(-1.0)
    with pytest.raises(ValueError, match="non-finite"):
        imu.update_rows(0.01, np.eye(3).tolist(), [0.0, float("nan"), 0.0], [0.0, 0.0, 0.0])
    assert imu.next_delivery_time == math.inf or imu.next_delivery_time > 0.0
    imu.close()
    with pytest.raises(ImuClosed, match="closed"):
        imu.deliver(1.0)
    with pytest.raises(ImuClosed, match="closed"):
        imu.read()
    assert list(imu.samples()) == []


@pytest.mark.parametrize("dt", [0.001, 0.002])
def test_accel_lowpass_matches_the_butterworth_response_and_its_delay(dt):
    """A 62.5 Hz Butterworth designed for the feed rate: a sinusoidal linear acceleration (sensor level, no
    rotation) reads through the analytic response of the pre-warped bilinear filter (gain and phase), its
    low-frequency delay is sqrt(2) / (2 pi 62.5 Hz) = 3.60 ms, and a step settles with the analog overshoot."""
    cfg = SimImuConfig.ideal(accel_lowpass=True, **OFF)
    assert cfg.accel_group_delay == pytest.approx(math.sqrt(2) / (2 * math.pi * 62.5)) and cfg.accel_bandwidth == 62.5
    assert SimImuConfig.ideal().accel_group_delay == 0.0 and SimImuConfig().accel_lowpass
    for f, amp in ((2.0, 1.0), (30.0, 1.0)):
        accel = lambda t: np.array([amp * math.sin(2 * math.pi * f * t), 0.0, 0.0])  # noqa: E731
        samples, _ = run(SimImu(cfg), lambda t: (np.eye(3), np.zeros(3), accel(t)), 2.0, dt=dt)
        t = np.array([s.t_device for s in samples])
        a = np.array([s.accel[0] for s in samples])
        k = t > 0.2
        X = np.column_stack([np.sin(2 * np.pi * f * t[k]), np.cos(2 * np.pi * f * t[k])])
        (p, q), *_ = np.linalg.lstsq(X, a[k], rcond=None)
        got = (p + 1j * q) / amp
        assert abs(got - _butterworth_response(f, 62.5, dt)) < 1e-6
        if f == 2.0:  # low-frequency delay: the analog sqrt(2) / (2 pi fc') at the pre-warped prototype's
            # cutoff fc' = fc tan(pi fc dt) / (pi fc dt): 3.56 ms at 1 kHz, 3.41 ms at 500 Hz (analog 3.60 ms)
            x = math.pi * 62.5 * dt
            want_delay = math.sqrt(2) / (2 * math.pi * 62.5 * math.tan(x) / x)
            assert -np.angle(got) / (2 * np.pi * f) == pytest.approx(want_delay, rel=0.002)
            assert want_delay == pytest.approx(cfg.accel_group_delay, rel=0.06)
        else:  # 30 Hz: gain 1 / sqrt(1 + (30 / 62.5)^4) = 0.974 analog; the pre-warped one a little lower
            assert abs(got) == pytest.approx(1 / math.sqrt(1 + (30 / 62.5) ** 4), abs=0.01)
    # a 1 m/s^2 step along z at t = 0.1 s: 2nd-order Butterworth step overshoot exp(-pi) = 4.3 %
    imu = SimImu(cfg)
    ys = []
    for k in range(int(round(0.2 / dt)) + 1):
        t = k * dt
        imu.update(t, np.eye(3), np.zeros(3), np.array([0.0, 0.0, 1.0 if t >= 0.1 - 1e-12 else 0.0]))
        ys.append(imu._accel_lp._y[2] - G)
    ys = np.array(ys)
    # the same filter designed independently by scipy (butter with fs pre-warps the cutoff, then bilinear)
    from scipy.signal import butter, lfilter
    bz, az = butter(2, 62.5, fs=1.0 / dt)
    u = (np.arange(len(ys)) * dt >= 0.1 - 1e-12).astype(float)
    assert np.abs(ys - lfilter(bz, az, u)).max() < 1e-9
    assert 1.04 < ys.max() < 1.07  # overshoot: analog exp(-pi) = 4.3 %; the bilinear map adds ~1 %
    assert ys[-1] == pytest.approx(1.0, abs=1e-4)


def test_accel_lowpass_filters_a_2_ms_jolt_alike_at_1_and_2_ms_feeds():
    """A 2 ms, 4 m/s^2 jolt (the rod passing a corner of the cage polygon) read at 100 Hz with the sample age on,
    the sensor fed every 1 ms or every 2 ms (deliver() in between). Unfiltered, the interpolated state at an aged
    poll depends on which updates caught the jolt (measured: 1.2 m/s^2 apart); through the 62.5 Hz filter (~13 ms
    of impulse response) the jolt's area is what counts and the two feeds read within 0.3 m/s^2 (measured 0.27;
    the 1 ms and 2 ms designs still differ in their first millisecond)."""
    def reads(cfg, every, lo):
        imu, out = SimImu(cfg), []
        for k in range(301):
            t = k * 0.001
            if k % every == 0:
                a = np.array([4.0 if lo <= t < lo + 0.002 else 0.0, 0.0, 0.0])
                out.extend(imu.update(t, np.eye(3), np.zeros(3), a))
            elif imu.next_delivery_time <= t + 1e-12:
                out.extend(imu.deliver(t))
        return np.array([s.accel[0] for s in out])

    worst = {}
    for lp in (False, True):
        cfg = SimImuConfig.ideal(accel_lowpass=lp, sample_age_max=0.004, seed=1, **OFF)
        d = []
        for lo in (0.1195, 0.1205, 0.1215, 0.1225):
            r1, r2 = reads(cfg, 1, lo), reads(cfg, 2, lo)
            assert len(r1) == len(r2) >= 29
            d.append(np.abs(r1 - r2).max())
        worst[lp] = max(d)
    assert worst[False] > 1.0 and worst[True] < 0.3, worst
