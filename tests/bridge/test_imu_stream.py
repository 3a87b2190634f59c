"""The real-time IMU streamer (bridge.imu_stream), its motions and `rockwalk imu-emulate`, end to end over
loopback TCP and a pty through the real reader (bridge.serial_imu)."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from bridge.imu_stream import ImuStreamer, PtySink, RestThenRelease, RockingMotion, TcpSink, first_zero_time
from bridge.serial_imu import ImuLinkLost, SerialImu
from scripts import rockwalk
from twin.model.dynamics import RockingModel
from twin.model.geometry import load_preset
from twin.sim.imu import SimImuConfig, heading, quat_to_matrix, rot_z
from imu_helpers import collect, wait_for

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
AB, HEE = 1.35, 1.26


def emulator(*argv):
    """`rockwalk imu-emulate --tcp 0 ...` in a child process; returns (process, socket URL)."""
    env = dict(os.environ, PYTHONPATH=ROOT)
    p = subprocess.Popen([sys.executable, "-m", "scripts.rockwalk", "imu-emulate", "--tcp", "0", *argv],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = p.stdout.readline()
    if not first.startswith("streaming $RWIMU at 100 Hz on socket://127.0.0.1:"):
        p.kill()
        raise AssertionError(f"imu-emulate did not start: {first!r} {p.stderr.read()!r}")
    return p, first.split()[-1]


def record_all(url, proc, timeout=10.0):
    """Every sample until the emulator exits (and closes the connection)."""
    imu = SerialImu(url, reopen=False)
    got, deadline = [], time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            try:
                s = imu.read(0.2)
            except ImuLinkLost:  # the emulator finished and hung up; everything before was delivered
                break
            if s is not None:
                got.append(s)
            elif proc.poll() is not None:
                break
        st = imu.stats()
    finally:
        imu.close()
    return got, st


# ---- the analytic rocking motion ----------------------------------------------------------------------------
def skew_inv(m):
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def test_rocking_motion_derivatives_and_no_slip():
    m = RockingMotion(rock_amplitude=math.radians(14), tilt=math.radians(25), period=1.7, heading=0.4,
                      sensor_position=(0.1, -0.2, 0.3))
    h = 1e-5
    for t in (0.0, 0.23, 0.61, 1.3):
        r, om, acc = m(t)
        rp, _ = m.pose(t + h)
        rm, _ = m.pose(t - h)
        rdot = (rp - rm) / (2 * h)
        assert np.allclose(skew_inv(rdot @ r.T), om, atol=1e-7)  # omega_world from R-dot R^T
        h2 = 1e-4
        p2 = [m.sensor_position_world(t + k * h2) for k in (-1, 0, 1)]
        assert np.allclose((p2[2] - 2 * p2[1] + p2[0]) / h2**2, acc, atol=1e-5)
        # the rim point in contact has zero velocity (rolling without slipping), and is on the ground
        phi = m.angles(t)[0]
        _, d = m.pose(t)
        g_world = d + m.q_frame @ np.array([m.rim_radius, 0.0, 0.0])
        assert g_world[2] == pytest.approx(0.0, abs=1e-12)
        g_body = r.T @ (g_world - d)
        v = (m.pose(t + h)[0] @ g_body + m.pose(t + h)[1] - m.pose(t - h)[0] @ g_body - m.pose(t - h)[1]) / (2 * h)
        assert np.allclose(v, 0.0, atol=1e-8), phi
    # B is the contact at phi = 0 (t = period / 4)
    r, d = m.pose(m.period / 4)
    assert (d + r @ np.array([m.rim_radius, 0, 0]))[2] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="tilt"):
        RockingMotion(tilt=0.0)


# ---- the streamer, end to end --------------------------------------------------------------------------------
def test_streamer_over_tcp_matches_the_motion_and_survives_a_client_disconnect():
    motion = RockingMotion(period=1.0)
    cfg = SimImuConfig.ideal(seed=9)  # analytic comparison: no filter, sample age or fusion error
    sink = TcpSink(0)
    streamer = ImuStreamer(motion, sink, cfg, t_us_start=2**32 - 300_000)  # micros() wraps 0.3 s in
    th = threading.Thread(target=streamer.run, kwargs=dict(duration=30.0), daemon=True)
    th.start()
    try:
        imu = SerialImu(sink.where, reopen=False, wait_banner=True)
        got = collect(imu, 60)
        st1 = imu.stats()
        imu.close()
        assert len(got) == 60 and st1.bad == 0 and st1.dropped == 0 and st1.banners == 1
        r0 = motion.pose(0.0)[0]
        bias = streamer.imu.gyro_bias
        sig_g = 5 * math.sqrt(cfg.gyro_noise_rms**2 + cfg.gyro_lsb**2 / 12) + 1e-3  # + the 3-decimal wire
        sig_a = 5 * math.sqrt(cfg.accel_noise_rms**2 + cfg.accel_lsb**2 / 12) + 5e-3
        for s in got:
            t = s.seq * 0.01  # sample k is the state at t = k / 100 s
            r, om, acc = motion(t)
            assert np.all(np.abs(np.array(s.gyro) - (r.T @ om + bias)) < sig_g)
            assert np.all(np.abs(np.array(s.accel) - r.T @ (acc + [0, 0, 9.81])) < sig_a)
            want_q = rot_z(-heading(r0)) @ r
            assert np.allclose(quat_to_matrix(s.quat), want_q, atol=2e-4)
        # t_device is unwrapped across the micros() wrap
        assert np.allclose(np.diff([s.t_device for s in got]), 0.01, atol=2e-6)
        # a second client is accepted; the samples it missed show up as a sequence gap
        time.sleep(0.1)
        imu2 = SerialImu(sink.where, reopen=False)
        got2 = collect(imu2, 10)
        imu2.close()
        assert len(got2) == 10 and got2[0].seq > got[-1].seq
        assert wait_for(lambda: sink.disconnects >= 1) and sink.clients == 2
    finally:
        streamer.stop()
        th.join(5)
        sink.close()
    assert not th.is_alive()


def test_streamer_over_a_pty():
    sink = PtySink()
    streamer = ImuStreamer(RockingMotion(), sink, SimImuConfig.ideal(seed=1))
    th = threading.Thread(target=streamer.run, kwargs=dict(duration=1.0), daemon=True)
    th.start()
    try:
        imu = SerialImu(sink.where, reopen=False)
        got = collect(imu, 20)
        st = imu.stats()
        imu.close()
        assert len(got) == 20 and st.bad == 0
        assert all(b.seq == a.seq + 1 for a, b in zip(got, got[1:]))
    finally:
        th.join(5)
        sink.close()
    assert streamer.stats().lines_written == 100


# ---- the command ---------------------------------------------------------------------------------------------
def test_cli_streams_and_prints_where(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT)
    p = subprocess.Popen([sys.executable, "-m", "scripts.rockwalk", "imu-emulate", "--tcp", "0", "--duration", "1.5",
                          "--rock-deg", "10", "--tilt-deg", "30", "--seed", "3"],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = p.stdout.readline()
        assert first.startswith("streaming $RWIMU at 100 Hz on socket://127.0.0.1:")
        imu = SerialImu(first.split()[-1], reopen=False)
        got = collect(imu, 20)
        imu.close()
        assert len(got) == 20
        out, err = p.communicate(timeout=10)
        assert p.returncode == 0 and "done:" in err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.parametrize("argv, name", [
    (["--rock-deg", "95"], "--rock-deg"),
    (["--tilt-deg", "0"], "--tilt-deg"),
    (["--duration", "-1"], "--duration"),
    (["--tcp", "70000"], "--tcp"),
    (["--seed", "-2"], "--seed"),
])
def test_cli_bad_input_exits_2_naming_the_parameter(argv, name, capsys):
    assert rockwalk.main(["imu-emulate", *argv]) == 2
    assert name in capsys.readouterr().err




# ---- the exact 3D model through the command -------------------------------------------------------------------
def peak_rate_from_energy(rock, ab=AB, hee=HEE):
    """|omega| at phi = 0 of the loss-free object released at rest at phi = rock, by energy conservation: the
    body turns about the line A-G (A fixed), so (1/2) I_AG w^2 = V(rock) - V(0), I_AG = n^T I_A n."""
    pre = load_preset("cad_1p04kg")
    model = RockingModel(pre, ab, hee)
    n = model.kin.apex_body - model.kin.contact_body(0.0)
    n = n / np.linalg.norm(n)
    i_ag = float(n @ pre.mass.inertia_about(model.kin.apex_body) @ n)
    dv = model.potential(rock) - model.potential(0.0)
    return math.sqrt(2.0 * dv / i_ag), model


def mid_swings(samples):
    """Indices of the samples nearest the two mid-swings of opposite sense, and the peak rate there: the gyro is
    projected on its principal axis; the zero-rate offset shifts the projection but not where it peaks, and
    cancels in (max - min) / 2."""
    g = np.array([s.gyro for s in samples])
    _, _, vt = np.linalg.svd(g - g.mean(axis=0), full_matrices=False)
    proj = g @ vt[0]
    i, j = int(np.argmax(proj)), int(np.argmin(proj))
    return (i, j), 0.5 * (proj[i] - proj[j])


@pytest.mark.parametrize("ideal, tilt_bound_deg, rate_tol", [
    # --ideal-imu: exact orientation, so only the 2^-14 quantisation and phi within 5 ms of 0 remain (measured
    # 0.006 deg); noise + quantisation on the rate: < 0.5 %
    (True, 0.05, 0.005),
    # the default (realistic) BNO055: the fusion mistakes the sensor's acceleration for tilt and carries the
    # residual accelerometer offset (~0.5 deg per axis, twin.sim.imu); measured 0.42 deg for seed 0;
    # gyro scale errors up to 1 % per axis
    (False, 1.0, 0.02),
])
def test_imu_emulate_streams_the_exact_model_physically(ideal, tilt_bound_deg, rate_tol):
    p, url = emulator("--duration", "2", *(["--ideal-imu"] if ideal else []))
    try:
        got, st = record_all(url, p)
        out, err = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0 and "done:" in err
    assert len(got) >= 150 and st.bad == 0 and st.dropped == 0  # 2 s minus the 0.25 s boot at 100 Hz
    assert all(b.seq == a.seq + 1 for a, b in zip(got, got[1:]))
    w_peak, model = peak_rate_from_energy(math.radians(14.0))  # the defaults: 14 deg, AB 1.35 m, hee 1.26 m
    # rates: never above the energy bound (+ zero-rate offset up to 1 deg/s per axis, noise); and the two
    # mid-swings in the recording (t = T/4, 3T/4 with T = 2.6 s) reach it
    bound = w_peak * (1 + rate_tol) + math.sqrt(3) * math.radians(1.0) + 0.01
    assert max(np.linalg.norm(s.gyro) for s in got) < bound
    (i, j), w_mid = mid_swings(got)
    assert w_mid == pytest.approx(w_peak, rel=rate_tol), (w_mid, w_peak)
    # accel: gravity plus the sensor point's acceleration on a body turning at <= w_peak, angular acceleration
    # <= w_peak * 2 pi / T_lin (harmonic), at <= 1.6 m from the axis A-G; + noise
    alpha = w_peak * 2 * math.pi / model.linearised_period() * 1.2
    a_dev = 1.6 * (w_peak**2 + alpha) + 0.1
    assert all(abs(np.linalg.norm(s.accel) - 9.81) < a_dev for s in got)
    # tilt of the sensor z axis (= the rod, mount identity) from vertical at the mid-swings: phi = 0, where the
    # apex height fixes it: cos(theta) = hee / AB
    want = math.degrees(math.acos(HEE / AB))
    for k in (i, j):
        assert 0.1 < got[k].t_device and abs(got[k].t_device - got[i if k == j else j].t_device) > 1.0
        tilt = math.degrees(math.acos(quat_to_matrix(got[k].quat)[2, 2]))
        assert abs(tilt - want) < tilt_bound_deg, (tilt, want)


def test_rest_then_release_is_still_then_rocks_from_phi_zero():
    from twin.model.motion import default_row1_motion

    motion = default_row1_motion(rock=math.radians(3.0))
    m = RestThenRelease(motion, 1.0)
    w_peak, model = peak_rate_from_energy(math.radians(3.0))
    assert m.t0 == pytest.approx(model.step_duration(math.radians(3.0)) / 2, abs=2e-3)  # a quarter period
    r0, w0, a0 = m(0.0)
    assert np.all(w0 == 0) and np.all(a0 == 0)
    assert r0[2, 2] == pytest.approx(HEE / AB, abs=1e-5)  # the rod at the rest tilt
    assert np.array_equal(m(0.99)[0], r0)
    r1, w1, _ = m(1.0)
    assert np.allclose(r1, r0, atol=1e-12) and np.linalg.norm(w1) == pytest.approx(w_peak, rel=1e-3)
    with pytest.raises(ValueError, match="rest"):
        RestThenRelease(default_row1_motion(), -1.0)
    assert first_zero_time(RockingMotion(period=2.0)) == 0.5


def test_device_clock_drift_is_seen_and_compensated_by_the_reader():
    eps = 5e-3  # the device clock 0.5 % fast (a ceramic resonator)
    cfg = SimImuConfig.ideal(seed=2, latency=0.004)
    sink = TcpSink(0, boot_delay=0.05)
    streamer = ImuStreamer(RockingMotion(period=1.0), sink, cfg, device_rate_error=eps, t_us_start=1_000_000)
    th = threading.Thread(target=streamer.run, kwargs=dict(duration=20.0), daemon=True)
    th.start()
    try:
        imu = SerialImu(sink.where, reopen=False, drift_window=10.0, offset_window=5.0)
        got = collect(imu, 250, timeout=10.0)
        st = imu.stats()
        # host per device second: 1 / (1 + eps) - 1 = -4975 ppm
        want_ppm = (1 / (1 + eps) - 1) * 1e6
        assert st.clock_drift_ppm == pytest.approx(want_ppm, abs=300.0)
        # the fastest path: written at started_at + t + latency, t = sim time of the sample = seq / 100
        errs = [imu.device_to_host(s.t_device) - (streamer.started_at + s.seq / 100 + cfg.latency)
                for s in got[-50:]]
        assert -0.0005 < min(errs) and max(errs) < 0.003, (min(errs), max(errs))
        imu.close()
    finally:
        streamer.stop()
        th.join(5)
        sink.close()
