"""Mount calibration (TRIAD from rest gravity + small-rocking axis) against a simulated BNO055."""
import math

import numpy as np
import pytest

from twin.model.dynamics import RockingModel
from twin.estimation.estimator import EstimatorConfig, RockingEstimator
from twin.sim.model_imu import simulate_run
from twin.model.geometry import load_preset
from twin.model.kinematics import body_rotation
from twin.estimation.mount import (MountConfig, calibrate_mount, load_mount, matrix_quat, quat_matrix, rotation_angle,
                        save_mount, triad)
from twin.sim.imu import SimImuConfig

AB, HEE = 1.35, 1.26


def _random_rotation(rng):
    q = rng.normal(size=4)
    return quat_matrix(q / np.linalg.norm(q))


@pytest.fixture(scope="module")
def model():
    return RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.075)


def test_quaternion_round_trip_and_rpy():
    rng = np.random.default_rng(1)
    for _ in range(20):
        r = _random_rotation(rng)
        assert np.allclose(quat_matrix(matrix_quat(r)), r, atol=1e-12)
    m = MountConfig.from_rpy(0.0, 0.0, math.pi / 2).matrix
    assert np.allclose(m @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # sensor x along body y


def test_triad_exact_on_noise_free_vectors():
    rng = np.random.default_rng(2)
    r = _random_rotation(rng)
    v1, v2 = rng.normal(size=3), rng.normal(size=3)
    got = triad(v1, v2, r.T @ v1, r.T @ v2)
    assert rotation_angle(got, r) < 1e-9


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_calibration_recovers_random_mount(model, seed):
    rng = np.random.default_rng(seed)
    r_true = _random_rotation(rng)
    mq = MountConfig.from_matrix(r_true).quat
    imu = dict(latency=0.015, mount_quat=mq, mount_position=(0.25, 0.05, 0.3))
    rest = simulate_run(model, 0.0, 2.0, imu_config=SimImuConfig.ideal(seed=seed, **imu))
    rock = simulate_run(model, math.radians(3.0), 4.0, imu_config=SimImuConfig.ideal(seed=seed, **imu))
    cal = calibrate_mount(rest.samples, rock.samples, model.kin, HEE)
    err = rotation_angle(cal.mount.matrix, r_true)
    # an ideal BNO055 (exact orientation; noise, offset, quantisation): 10 other seeds measured 0.02-0.68 deg
    assert err < math.radians(0.8), math.degrees(err)
    # the rest recording also gives the gyro bias (same seed -> same drawn bias)
    assert np.max(np.abs(np.array(cal.mount.gyro_bias) - rest.imu_bias)) < math.radians(0.05)
    assert cal.axis_gravity_angle == pytest.approx(math.acos(HEE / AB), abs=1e-9)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_calibration_with_the_realistic_bno055(model, seed):
    """The default SimImu carries a residual accelerometer offset (0.085 m/s^2 per axis, i.e. ~0.5 deg of tilt
    per horizontal axis, twin.sim.imu) that the fused 'up' follows: no calibration can see it, so it shows up
    whole in the mount. Bound: 3 sd of a 2-axis tilt of 0.5 deg sd (1.7 deg) + the ideal case's 0.8 deg.
    Measured on 10 other seeds: 0.37-1.70 deg (gravity from the quaternion), 0.49-3.15 deg (from the accel)."""
    rng = np.random.default_rng(seed)
    r_true = _random_rotation(rng)
    imu = dict(latency=0.015, mount_quat=MountConfig.from_matrix(r_true).quat, mount_position=(0.25, 0.05, 0.3))
    rest = simulate_run(model, 0.0, 2.0, imu_config=SimImuConfig(seed=seed, **imu))
    rock = simulate_run(model, math.radians(3.0), 4.0, imu_config=SimImuConfig(seed=seed, **imu))
    cal = calibrate_mount(rest.samples, rock.samples, model.kin, HEE)
    err = rotation_angle(cal.mount.matrix, r_true)
    assert err < math.radians(2.5), math.degrees(err)


def test_calibration_with_accelerometer_gravity(model):
    r_true = _random_rotation(np.random.default_rng(5))
    imu = dict(latency=0.015, mount_quat=MountConfig.from_matrix(r_true).quat)
    rest = simulate_run(model, 0.0, 2.0, imu_config=SimImuConfig.ideal(seed=5, **imu))
    rock = simulate_run(model, math.radians(3.0), 4.0, imu_config=SimImuConfig.ideal(seed=5, **imu))
    cal = calibrate_mount(rest.samples, rock.samples, model.kin, HEE, gravity_source="accel")
    assert rotation_angle(cal.mount.matrix, r_true) < math.radians(0.5)


def test_calibration_refuses_bad_recordings(model):
    imu = SimImuConfig(seed=3, latency=0.015)
    rock = simulate_run(model, math.radians(3.0), 3.0, imu_config=imu)
    rest = simulate_run(model, 0.0, 1.0, imu_config=imu)
    with pytest.raises(ValueError, match="rest samples"):
        calibrate_mount(rock.samples, rock.samples, model.kin, HEE)  # "rest" that moves
    with pytest.raises(ValueError, match="rocking samples"):
        calibrate_mount(rest.samples, rest.samples, model.kin, HEE)  # no rocking
    with pytest.raises(ValueError, match="at least"):
        calibrate_mount(rest.samples[:5], rock.samples, model.kin, HEE)
    with pytest.raises(ValueError, match="hee"):
        calibrate_mount(rest.samples, rock.samples, model.kin, 2.0)


def test_mount_config_validation_and_toml(tmp_path):
    with pytest.raises(ValueError, match="unit quaternion"):
        MountConfig(quat=(1.0, 1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="gyro_bias"):
        MountConfig(gyro_bias=(0.0, 0.0))
    with pytest.raises(ValueError, match="roll"):
        MountConfig.from_rpy(float("nan"), 0.0, 0.0)
    m = MountConfig.from_rpy(0.1, -0.2, 0.3)
    m = MountConfig(quat=m.quat, gyro_bias=(0.001, -0.002, 0.0005))
    p = tmp_path / "mount.toml"
    save_mount(m, p)
    back = load_mount(p)
    assert rotation_angle(back.matrix, m.matrix) < 1e-9
    assert back.gyro_bias == pytest.approx(m.gyro_bias)
    p.write_text("[mount]\nquat = [1, 0, 0, 0]\ntypo = 3\n")
    with pytest.raises(ValueError, match="typo"):
        load_mount(p)
    with pytest.raises(ValueError, match="does not exist"):
        load_mount(tmp_path / "none.toml")


def test_estimator_with_calibrated_mount_tracks(model):
    r_true = _random_rotation(np.random.default_rng(21))
    imu = dict(latency=0.015, mount_quat=MountConfig.from_matrix(r_true).quat)
    rest = simulate_run(model, 0.0, 2.0, imu_config=SimImuConfig(seed=21, **imu))
    rock = simulate_run(model, math.radians(3.0), 4.0, imu_config=SimImuConfig(seed=21, **imu))
    cal = calibrate_mount(rest.samples, rock.samples, model.kin, HEE)
    run = simulate_run(model, math.radians(15.0), 5.0, imu_config=SimImuConfig(seed=21, **imu))
    est = RockingEstimator(EstimatorConfig(), cal.mount)
    out = [e for e in (est.update(s) for s in run.samples) if e is not None]
    te = np.array([e.t_device for e in out])
    err = np.array([e.phi for e in out]) - np.interp(te, run.t, run.phi)
    assert math.degrees(np.sqrt(np.mean(err[te > 1] ** 2))) < 0.3
    # the body-frame conventions agree with twin.model.kinematics: theta at rest = tilt(0, hee)
    assert abs(np.median([e.theta for e in out]) - model.kin.tilt(0.0, HEE)) < math.radians(2.0)
    assert body_rotation(0.0, 0.3, 0.0).shape == (3, 3)


def test_matrix_rpy_inverts_rpy_matrix():
    from twin.estimation.mount import matrix_rpy, rpy_matrix

    rng = np.random.default_rng(4)
    for _ in range(200):
        r, p, y = rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3), rng.uniform(-math.pi, math.pi)
        got = matrix_rpy(rpy_matrix(r, p, y))
        assert got == pytest.approx((r, p, y), abs=1e-9)
    # gimbal lock: roll folded into yaw, the rotation is still reproduced
    for p in (math.pi / 2, -math.pi / 2):
        m = rpy_matrix(0.3, p, -0.4)
        assert rotation_angle(rpy_matrix(*matrix_rpy(m)), m) < 1e-9
    assert MountConfig.from_rpy(0.1, -0.2, 0.3).rpy == pytest.approx((0.1, -0.2, 0.3), abs=1e-9)


# ---- `rockwalk calibrate-mount` end to end against `rockwalk imu-emulate --tcp` --------------------------------
def _emulator(*argv):
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    p = subprocess.Popen([sys.executable, "-m", "scripts.rockwalk", "imu-emulate", "--tcp", "0", *argv], cwd=root,
                         env=dict(os.environ, PYTHONPATH=root), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    first = p.stdout.readline()
    assert first.startswith("streaming $RWIMU"), (first, p.stderr.read() if p.poll() is not None else "")
    return p, first.split()[-1]


def _stop(p):
    if p.poll() is None:
        p.kill()
    p.wait(10)
    for f in (p.stdout, p.stderr):
        f.close()


@pytest.mark.parametrize("ideal, bound_deg", [
    (True, 0.8),  # as test_calibration_recovers_random_mount; measured 0.37 deg (seed 4)
    (False, 2.5),  # as test_calibration_with_the_realistic_bno055; measured 0.75 deg (seed 4)
])
def test_calibrate_mount_cli_recovers_the_emulated_mount(tmp_path, capsys, ideal, bound_deg):
    from scripts import rockwalk

    rpy_deg = (10.0, -20.0, 35.0)
    p, url = _emulator("--rest-s", "2.5", "--rock-deg", "3", "--mount-rpy-deg", *map(str, rpy_deg),
                       "--duration", "15", "--seed", "4", *(["--ideal-imu"] if ideal else []))
    out = tmp_path / "mount.toml"
    try:
        rc = rockwalk.main(["calibrate-mount", "--imu", url, "--ab", str(AB), "--hee", str(HEE), "--rest-s", "1.5",
                            "--rock-s", "4", "--out", str(out)])
    finally:
        _stop(p)
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "step 1/2" in text and "step 2/2" in text and "quality:" in text
    m = load_mount(out)  # the file `rockwalk estimate --mount` reads
    want = MountConfig.from_rpy(*(math.radians(v) for v in rpy_deg))
    err = math.degrees(rotation_angle(m.matrix, want.matrix))
    assert err < bound_deg, err
    printed = [float(text.split(f"{k} ")[1].split(" deg")[0]) for k in ("roll", "pitch", "yaw")]
    assert printed == pytest.approx([math.degrees(v) for v in m.rpy], abs=1e-3)
    assert m.gyro_bias is not None
    # and `rockwalk estimate` accepts it
    from scripts import cmd_estimate

    args = rockwalk.build_parser().parse_args(["estimate", "--imu", "loop://", "--mount", str(out)])
    est, _ = cmd_estimate.build(args)
    assert rotation_angle(est.mount.matrix, m.matrix) < 1e-9 and est.mount.gyro_bias == m.gyro_bias


def test_calibrate_mount_cli_refuses_bad_input_and_writes_nothing(tmp_path, capsys):
    from scripts import rockwalk

    out = tmp_path / "mount.toml"
    base = ["calibrate-mount", "--imu", "socket://127.0.0.1:9", "--ab", "1.35", "--hee", "1.26", "--out", str(out)]
    assert rockwalk.main(base[:6] + ["2.0", *base[7:]]) == 2
    assert "--hee" in capsys.readouterr().err
    assert rockwalk.main([*base, "--rest-s", "0.1"]) == 2
    assert "--rest-s" in capsys.readouterr().err
    assert rockwalk.main([*base, "--rock-s", "nan"]) == 2
    assert "--rock-s" in capsys.readouterr().err
    assert rockwalk.main(base) == 2  # nothing listens on port 9
    assert "--imu" in capsys.readouterr().err
    out.write_text("keep me\n")
    assert rockwalk.main(base) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "keep me\n"
    # the object never rocks: a clear error, the old file untouched, no temporary left behind
    p, url = _emulator("--rest-s", "30", "--duration", "6", "--seed", "1")
    try:
        rc = rockwalk.main(["calibrate-mount", "--imu", url, "--ab", "1.35", "--hee", "1.26", "--rest-s", "1",
                            "--motion-timeout", "1.5", "--out", str(out), "--force"])
    finally:
        _stop(p)
    assert rc == 2 and "no rocking seen" in capsys.readouterr().err
    assert out.read_text() == "keep me\n" and sorted(x.name for x in tmp_path.iterdir()) == ["mount.toml"]
