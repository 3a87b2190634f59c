"""Rocking-state UKF against simulated truth (RockingModel -> SimImu), plus its models checked analytically.

Most tests feed the ideal simulated IMU (SimImuConfig.ideal: exact orientation, no sample age, no gyro filter) to
the estimator with its delay / age / tilt-error models off (IDEAL_EST): the filter itself is checked, with the
bounds measured on that data. The realistic BNO055 (SimImuConfig defaults) is checked in its own tests below."""
import dataclasses
import math

import numpy as np
import pytest

from twin.model.dynamics import RockingModel
from twin.estimation.estimator import EstimatorConfig, ReducedTable, RockingEstimator, load_estimator_config
from twin.sim.model_imu import simulate_run
from twin.model.geometry import load_preset
from twin.robot.interfaces import ImuSample
from twin.model.kinematics import angular_velocity_world, body_rotation
from twin.estimation.mount import MountConfig, matrix_quat
from twin.sim.imu import SimImuConfig

AB, HEE = 1.35, 1.26
MOUNT = MountConfig.from_rpy(0.1, -0.05, 1.5)
IDEAL_EST = dict(sample_delay=0.0, sample_age_sd=0.0, tilt_error_sd=0.0)
# the first version's filter besides IDEAL_EST: fixed model, no fusion replica, free theta, no rate-proportional gyro noise
FIRST_MODEL = dict(adapt=False, fusion_model="markov", tilt_anchor_tau=0.0, gyro_scale_sd=0.0)


@pytest.fixture(scope="module")
def model():
    return RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.075)


@pytest.fixture(scope="module")
def run(model):
    cfg = SimImuConfig.ideal(latency=0.015, seed=4, mount_quat=MOUNT.quat, mount_position=(0.3, 0.0, 0.4))
    return simulate_run(model, math.radians(16.0), 8.0, imu_config=cfg)


def _track(est, samples):
    out = [e for e in (est.update(s) for s in samples) if e is not None]
    return out


def _rms_errors(out, run, t_min=1.0):
    te = np.array([e.t_device for e in out])
    k = te > t_min
    ephi = (np.array([e.phi for e in out]) - np.interp(te, run.t, run.phi))[k]
    ew = (np.array([e.phi_dot for e in out]) - np.interp(te, run.t, run.dphi))[k]
    return math.degrees(float(np.sqrt(np.mean(ephi ** 2)))), float(np.sqrt(np.mean(ew ** 2)))


def test_table_matches_reduced_dynamics(model):
    tab = ReducedTable(model, HEE)
    rng = np.random.default_rng(0)
    phi = rng.uniform(-0.9, 0.9, 50)
    w = rng.uniform(-1.5, 1.5, 50)
    exact = []
    for p, v in zip(phi, w):
        m, dm, _, dv, kd = model.reduced_terms(float(p), HEE)
        exact.append(-(0.5 * dm * v * v + dv + model.damping * kd * v) / m)
    exact = np.array(exact)
    assert np.max(np.abs(tab.accel(phi, w) - exact)) < 1e-5 * np.max(np.abs(exact))
    assert max(abs(tab.accel_scalar(float(p), float(v)) - x) for p, v, x in zip(phi, w, exact)) < 1e-5


def test_gyro_model_is_body_angular_velocity_not_euler_rates(model):
    """hx's gyro = R_bs^T R_wb^T angular_velocity_world(...) for arbitrary rates (the authors' bug excluded)."""
    est = RockingEstimator(EstimatorConfig(**IDEAL_EST), MOUNT, model=model)
    rng = np.random.default_rng(1)
    S = np.zeros((6, est.nx))  # the states after the 8 of the kinematics: fusion gain, ln k, c (see RockingEstimator)
    S[:, 0] = rng.uniform(-0.4, 0.4, 6)
    S[:, 1] = rng.uniform(-1, 1, 6)
    S[:, 2] = rng.uniform(0.2, 0.6, 6)
    S[:, 3] = rng.uniform(-0.3, 0.3, 6)
    S[:, 4] = rng.uniform(-0.3, 0.3, 6)
    S[:, 5:8] = rng.uniform(-0.02, 0.02, (6, 3))
    h = est._hx(S)
    for row, z in zip(S, h):
        psi = rng.uniform(-3, 3)
        r = body_rotation(psi, row[2], row[0])
        w = angular_velocity_world(psi, row[2], row[0], row[4], row[3], row[1])
        expect = MOUNT.matrix.T @ (r.T @ w) + row[5:8]
        assert np.allclose(z[2:], expect, atol=1e-12)
        assert z[0] == row[2] and z[1] == row[0]


def test_quaternion_measurement_ignores_sign_and_heading(model):
    est = RockingEstimator(EstimatorConfig(**IDEAL_EST), MOUNT, model=model)
    for psi, theta, phi in ((0.3, 0.37, 0.2), (-2.0, 0.4, -0.25), (3.0, 0.5, 0.0)):
        r_ws = body_rotation(psi, theta, phi) @ MOUNT.matrix
        q = np.array(matrix_quat(r_ws))
        for qq in (q, -q):
            s = ImuSample(seq=0, t_device=0.0, t_host=0.0, quat=tuple(qq), gyro=(0, 0, 0), accel=(0, 0, 9.8))
            z = est.measure(s)
            assert z[0] == pytest.approx(theta, abs=1e-9) and z[1] == pytest.approx(phi, abs=1e-9)


def test_tracks_phi_and_converges_bias(model, run):
    est = RockingEstimator(EstimatorConfig(**IDEAL_EST), MOUNT, model=model)
    out = _track(est, run.samples)
    phi_rms, w_rms = _rms_errors(out, run)
    assert phi_rms < 0.05, phi_rms  # deg (measured ~0.01)
    assert w_rms < 0.004, w_rms  # rad/s (measured ~0.0017)
    bias_err = np.abs(np.array(out[-1].gyro_bias) - run.imu_bias)
    assert np.all(bias_err < math.radians(0.05)), np.degrees(bias_err)  # from up to 1 deg/s unknown
    assert max(abs(b) for b in run.imu_bias) > math.radians(0.2)  # the bias was worth estimating
    assert est.stats.rejected_angles == 0 and est.stats.resets == 0


def test_undamped_truth_with_a_wrong_damping_parameter(model):
    truth = RockingModel(model.preset, AB, HEE, damping=0.0)
    run = simulate_run(truth, math.radians(15.0), 6.0, imu_config=SimImuConfig.ideal(latency=0.015, seed=8,
                                                                               mount_quat=MOUNT.quat))
    est = RockingEstimator(EstimatorConfig(damping=0.075, **IDEAL_EST), MOUNT)
    phi_rms, w_rms = _rms_errors(_track(est, run.samples), run)
    assert phi_rms < 0.1 and w_rms < 0.006


def test_missing_corrupted_and_irregular_samples(model):
    cfg = SimImuConfig.ideal(latency=0.015, seed=6, mount_quat=MOUNT.quat)
    run = simulate_run(model, math.radians(16.0), 8.0, imu_config=cfg, jitter=0.004)
    dts = np.diff([s.t_device for s in run.samples])
    assert dts.std() > 1e-3  # really irregular
    rng = np.random.default_rng(3)
    samples = list(run.samples)
    drop = set(rng.choice(len(samples), 40, replace=False).tolist()) | set(range(300, 312))
    kept = [s for i, s in enumerate(samples) if i not in drop]
    bad_idx = sorted(rng.choice(np.arange(150, len(kept)), 12, replace=False).tolist())
    corrupted = list(kept)
    for j, i in enumerate(bad_idx):
        s = corrupted[i]
        if j % 4 == 0:
            corrupted[i] = dataclasses.replace(s, gyro=(5.0, -4.0, 6.0))  # spike
        elif j % 4 == 1:
            corrupted[i] = dataclasses.replace(s, quat=(0.0, 1.0, 0.0, 0.0))  # garbage orientation
        elif j % 4 == 2:
            corrupted[i] = dataclasses.replace(s, gyro=(float("nan"), 0.0, 0.0))
        else:
            corrupted[i] = dataclasses.replace(s, quat=tuple(-x for x in s.quat))  # sign flip: valid
    corrupted.insert(200, dataclasses.replace(corrupted[199]))  # a duplicate (same t_device)
    est = RockingEstimator(EstimatorConfig(**IDEAL_EST), MOUNT, model=model)
    out = _track(est, corrupted)
    st = est.stats
    assert st.missing == len(drop)
    assert st.invalid == 3
    assert st.non_monotonic == 1
    assert st.rejected_gyro >= 3 and st.rejected_angles >= 3
    assert st.resets == 0
    phi_rms, w_rms = _rms_errors(out, run)
    assert phi_rms < 0.05 and w_rms < 0.005


def test_long_gap_reinitialises(model, run):
    est = RockingEstimator(EstimatorConfig(**IDEAL_EST), MOUNT, model=model)
    samples = list(run.samples[:200]) + list(run.samples[300:])  # 1 s gap > max_gap
    out = _track(est, samples)
    assert est.stats.resets == 1
    assert any(e.reset for e in out)
    phi_rms, _ = _rms_errors(out, run, t_min=4.0)
    assert phi_rms < 0.05


def test_apex_moving_mode_opens_rate_covariance(model, run):
    est = RockingEstimator(EstimatorConfig(**IDEAL_EST), MOUNT, model=model)
    _track(est, run.samples[:50])
    p_before = est.ukf.P[4, 4]
    est.apex_moving(True)
    assert est.ukf.P[4, 4] > p_before + 0.2
    est.apex_moving(False)


def test_config_validation_and_toml(tmp_path):
    with pytest.raises(ValueError, match="gyro_noise"):
        EstimatorConfig(gyro_noise=-1.0)
    with pytest.raises(ValueError, match="hee"):
        EstimatorConfig(hee=1.5, ab=1.35)
    with pytest.raises(ValueError, match="max_rejects"):
        EstimatorConfig(max_rejects=0)
    p = tmp_path / "est.toml"
    p.write_text("[estimator]\nab = 1.2\nhee = 1.1\ndamping = 0\n")
    cfg = load_estimator_config(p)
    assert cfg.ab == 1.2 and cfg.hee == 1.1 and cfg.damping == 0.0
    p.write_text("[estimator]\nabb = 1.2\n")
    with pytest.raises(ValueError, match="abb"):
        load_estimator_config(p)


# ---- the `rockwalk estimate` command (scripts/cmd_estimate.py) over a loopback TCP stream ----------------------
def _serve_lines(lines, pace):
    import socket
    import threading
    import time

    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    srv.settimeout(5.0)

    def serve():
        try:
            conn, _ = srv.accept()
        except OSError:
            return
        with conn:
            for i in range(0, len(lines), 10):
                try:
                    conn.sendall(b"".join(lines[i:i + 10]))
                except OSError:
                    return
                time.sleep(pace)
            time.sleep(0.5)
        srv.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    return srv.getsockname()[1], th


def test_cli_estimate_streams_json_lines(model, tmp_path, capsys):
    import json

    from bridge.imu_protocol import format_line
    from scripts.rockwalk import main

    run = simulate_run(model, math.radians(16.0), 3.0,  # the realistic BNO055, as the command's defaults expect
                       imu_config=SimImuConfig(latency=0.015, seed=4, mount_quat=MOUNT.quat))
    lines = [format_line(s) for s in run.samples]
    lines.insert(50, b"$RWIMU,garbage*00\r\n")
    port, th = _serve_lines(lines, pace=0.02)
    log = tmp_path / "est.jsonl"
    mount = tmp_path / "mount.toml"
    # with the gyro's zero-rate offset a rest calibration gives (rockwalk calibrate-mount writes it): the adaptive
    # estimator's start-up without it is slower (0.35-0.45 deg rms over this window, against 0.1 with it)
    mount.write_text(dataclasses.replace(MOUNT, gyro_bias=run.imu_bias).to_toml())
    rc = main(["estimate", "--imu", f"socket://127.0.0.1:{port}", "--mount", str(mount), "--jsonl", str(log),
               "--duration", "1.5", "--quiet"])
    th.join(timeout=5)
    assert rc == 0
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    ests = [r for r in recs if r["type"] == "estimate"]
    assert len(ests) >= 100
    assert all(ests[-1][k] > 0 for k in ("stiffness", "damping", "period"))  # the online model in each line
    te = np.array([r["t_state"] for r in ests])  # the instant each estimate describes (t_device - sample_delay)
    err = np.array([r["phi"] for r in ests]) - np.interp(te, run.t, run.phi)
    assert math.degrees(np.sqrt(np.mean(err[te > 1.0] ** 2))) < 0.3  # realistic fusion tilt errors: ~0.1-0.2
    events = [r for r in recs if r["type"] == "event"]
    assert len(events) >= 1 and events[0]["kind"] == "predicted"
    assert "estimates" in capsys.readouterr().err


def test_cli_estimate_bad_input(tmp_path, capsys):
    from scripts.rockwalk import main

    assert main(["estimate", "--imu", "loop://", "--hee", "1.5", "--ab", "1.35", "--duration", "0.1"]) == 2
    assert "--hee" in capsys.readouterr().err
    assert main(["estimate", "--imu", "loop://", "--duration", "-1"]) == 2
    assert "--duration" in capsys.readouterr().err
    assert main(["estimate", "--imu", "loop://", "--mount", str(tmp_path / "nope.toml")]) == 2
    assert "mount file" in capsys.readouterr().err
    assert main(["estimate", "--imu", "loop://", "--lead", "5", "--duration", "0.1"]) == 2
    assert "--lead" in capsys.readouterr().err
    # a stream with nothing in it: runs for the duration, writes nothing, exits 0
    assert main(["estimate", "--imu", "loop://", "--duration", "0.2", "--quiet"]) == 0


# ---- the realistic BNO055 (sample age, 32 Hz gyro filter, fusion tilt errors, scale and offset drift) -----------
@pytest.fixture(scope="module")
def real_run(model):
    cfg = SimImuConfig(seed=4, mount_quat=MOUNT.quat, mount_position=(0.3, 0.0, 0.4))
    return simulate_run(model, math.radians(16.0), 8.0, imu_config=cfg)


def _rms_at_state(out, run, t_min=1.0):
    ts = np.array([e.t_state for e in out])
    k = ts > t_min
    ephi = (np.array([e.phi for e in out]) - np.interp(ts, run.t, run.phi))[k]
    return math.degrees(float(np.sqrt(np.mean(ephi ** 2))))


def test_realistic_imu_the_tilt_error_states_and_delay_are_what_make_it_track(model, real_run):
    assert real_run.state_delay == pytest.approx(0.005 + math.sqrt(2) / (2 * math.pi * 32.0))
    full = RockingEstimator(EstimatorConfig(), MOUNT, model=model)
    out = _track(full, real_run.samples)
    # 8 kinematic states + the 2 tilt-error states + the fusion replica's gain + the stiffness and damping
    assert full.ie == 8 and full.nx == 13 and all(e.t_state == pytest.approx(e.t_device - 0.012) for e in out)
    # measured 0.10-0.15 deg: the fused quaternion's dynamic tilt error (~2 deg) is estimated, not removed
    assert _rms_at_state(out, real_run) < 0.3
    # the fusion error is time-correlated: treated as white (the first version's filter) it is 1 deg rms
    naive = RockingEstimator(EstimatorConfig(**IDEAL_EST, **FIRST_MODEL), MOUNT, model=model)
    assert _rms_at_state(_track(naive, real_run.samples), real_run) > 0.6
    # the gyro bias is still found (the drifting part is small), the scale error is not modelled
    assert np.all(np.abs(np.array(out[-1].gyro_bias) - real_run.imu_bias) < math.radians(0.1))


def test_age_noise_grows_with_rate_and_acceleration(model):
    est = RockingEstimator(EstimatorConfig(), MOUNT, model=model)
    x = np.zeros(est.nx)
    x[0], x[1], x[2] = 0.0, 1.0, 0.4
    x[est.ik], x[est.ic] = 0.0, est.config.damping  # ln k = 0: the model's stiffness
    r_fast = est._age_noise(x)
    assert r_fast[1, 1] == pytest.approx((0.01 / math.sqrt(12)) ** 2)  # phi_dot 1 rad/s x age sd
    x[0], x[1] = 0.3, 0.0  # turning point: no rate, largest acceleration
    r_turn = est._age_noise(x)
    acc = est.table.accel_scalar(0.3, 0.0)
    assert r_turn[1, 1] == 0.0 and np.trace(r_turn[2:, 2:]) > 0
    assert math.sqrt(np.trace(r_turn[2:, 2:])) == pytest.approx(abs(acc) * 0.01 / math.sqrt(12), rel=0.05)
