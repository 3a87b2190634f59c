"""bridge.preflight: the live run's checks before any motion, on stand-ins for the robot and the IMU (no sockets,
no emulator: fast). Each refusal is a LiveRunRefused naming the flag; the boundaries are probed on both sides
(dyadic numbers, so "at the limit" is exactly the limit). The same checks over real sockets, against the emulated
bench, are tests/bridge/test_live_run.py's."""
from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from bridge import preflight as pf
from bridge.dry_run import default_start
from bridge.live_run import LiveRunConfig, controller_config, start_pose
from bridge.safety import SafetyConfig
from twin.robot.interfaces import RobotMode, RobotState, RuntimeState, SafetyMode

Q_REF = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
EPS = 2.0 ** -30


class FakeImu:
    """Hands out the given samples, one a read, then nothing (waiting a little); records the timeouts asked."""

    def __init__(self, samples):
        self.samples = list(samples)
        self.timeouts = []

    def read(self, timeout=None):
        self.timeouts.append(timeout)
        if self.samples:
            return self.samples.pop(0)
        time.sleep(min(timeout or 0.0, 0.002))
        return None


def _samples(n: int, span: float, calib: int = 0xFF, last_calib: int | None = None):
    """n samples over `span` s of device time (the rate the check computes is (n - 1) / span)."""
    out = [SimpleNamespace(t_device=10.0 + span * k / (n - 1), calib=calib) for k in range(n)]
    if last_calib is not None:
        out[-1] = SimpleNamespace(t_device=out[-1].t_device, calib=last_calib)
    return out


def _expected_calib(c: int) -> dict:
    # the BNO055 datasheet's CALIB_STAT: bits 7-6 sys, 5-4 gyro, 3-2 accel, 1-0 mag
    return {"sys": c // 64, "gyro": (c // 16) % 4, "accel": (c // 4) % 4, "mag": c % 4}


def test_calib_fields_every_byte():
    for c in range(256):
        assert pf.calib_fields(c) == _expected_calib(c), c
    assert pf.calib_fields(0xE4) == {"sys": 3, "gyro": 2, "accel": 1, "mag": 0}


def test_live_run_refused_names_the_flag():
    e = pf.LiveRunRefused("--imu", "no samples")
    assert isinstance(e, ValueError)
    assert e.flag == "--imu"
    assert str(e) == "--imu: no samples"


# ---- the IMU ---------------------------------------------------------------------------------------------------
def test_imu_check_rate_calibration_and_count():
    imu = FakeImu(_samples(5, 0.0625, calib=0x00, last_calib=0xE4))
    got = pf.imu_check(imu, 0.03)
    assert got == {"samples": 5, "rate_hz": 64.0, "delivered_hz": 5 / 0.03, "calib": 0xE4,
                   "calib_fields": _expected_calib(0xE4)}
    # it read for the whole time, each wait within 0.1 s and within what was left
    assert len(imu.timeouts) > 5
    assert all(0.0 <= t <= 0.03 for t in imu.timeouts), imu.timeouts


def test_imu_check_waits_at_most_100_ms_at_a_time():
    imu = FakeImu([])
    with pytest.raises(pf.LiveRunRefused):
        pf.imu_check(imu, 0.15)
    assert max(imu.timeouts) == pytest.approx(0.1)
    assert min(imu.timeouts) >= 0.0


def test_imu_check_needs_three_samples():
    assert pf.imu_check(FakeImu(_samples(3, 0.02)), 0.01)["samples"] == 3
    with pytest.raises(pf.LiveRunRefused) as e:
        pf.imu_check(FakeImu(_samples(2, 0.02)), 0.01)
    assert e.value.flag == "--imu"
    assert str(e.value) == "--imu: 2 samples in 0.01 s: is the IMU streaming there?"


def test_imu_check_without_device_time_span_has_no_rate():
    same = [SimpleNamespace(t_device=1.0, calib=0xFF) for _ in range(4)]
    assert math.isnan(pf.imu_check(FakeImu(same), 0.01)["rate_hz"])


# ---- the robot, the caps, the whole check ----------------------------------------------------------------------
def _state(q, **kw) -> RobotState:
    z = (0.0,) * 6
    return RobotState(timestamp=0.0, q=tuple(q), qd=z, target_q=tuple(q), tcp_pose=z, **kw)


@pytest.fixture(scope="module")
def setup():
    cfg = LiveRunConfig(imu_check=0.01)
    ccfg = controller_config(cfg)
    q = start_pose(ccfg, default_start(cfg.gait), Q_REF)
    return cfg, ccfg, q


def _robot(q, version=(3, 15, 8), period=0.008, **state):
    return SimpleNamespace(last_state=_state(q, **state), client=SimpleNamespace(controller_version=version),
                           period=period, filter=SimpleNamespace(config=SafetyConfig(stop_decel=15.0)))


def _run(setup, *, robot=None, imu=None, mount=None, cfg=None, prediction=None, q_start=None, ccfg=None):
    cfg0, ccfg0, q = setup
    lines = []
    out = pf.premotion_checks(robot or _robot(q), imu or FakeImu(_samples(9, 0.078125)), ccfg or ccfg0, cfg or cfg0,
                              mount, lines.append, prediction, q_start)
    return out, lines


def test_premotion_checks_report_the_robot_and_the_filter(setup):
    out, lines = _run(setup, imu=FakeImu(_samples(9, 0.078125, calib=0xFF)))
    assert lines[0] == "robot 127.0.0.1: loopback (no arming needed)"
    assert lines[1] == ("  controller 3.15.8, 125 Hz (period 8 ms); robot mode RUNNING, safety mode NORMAL, program "
                        "PLAYING (rockwalk_servo running)")
    assert lines[2] == ("  safety filter: joints 0.25 of the maxima, TCP 0.5 m/s, stop 15 rad/s^2, host watchdog 50 ms; "
                        "the gait 'default' declares 0.25 and 0.5 m/s: ok")


def test_premotion_checks_accept_a_ready_robot_and_return_its_figures(setup):
    cfg, ccfg, q = setup
    out, lines = _run(setup, imu=FakeImu(_samples(9, 0.0625 * 1.25)))  # 8 / (0.078125 s) = 102.4 Hz
    assert out == {"robot": "127.0.0.1", "loopback": True, "armed": False, "controller_version": "3.15.8",
                   "rate_hz": 125.0, "robot_mode": "RUNNING", "safety_mode": "NORMAL", "runtime_state": "PLAYING",
                   "safety": {"speed_fraction": 0.25, "tcp_speed_max": 0.5, "gait_speed_fraction": 0.25,
                              "gait_tcp_speed_max": 0.5},
                   "imu": {"samples": 9, "rate_hz": 102.4, "delivered_hz": 900.0, "calib": 0xFF,
                           "calib_fields": _expected_calib(0xFF)},
                   "mount": None, "reachable": True}
    assert lines[3:] == [
        "IMU socket://127.0.0.1:5760: 102.4 Hz (9 samples in 0.01 s), calibration sys 3 gyro 3 accel 3 mag 3",
        "  mount: none given (sensor axes = object axes); calibrate with `rockwalk calibrate-mount`",
        f"apex reachable along the planned walk ({ccfg.gait.steps} steps, about {0.016 * ccfg.gait.steps:.2f} m): "
        f"yes (twin.control.workspace, zigzag band included)"]


@pytest.mark.parametrize("check_s, warned", [(0.08, False), (0.11, False), (0.115, True), (0.2, True)])
def test_premotion_checks_warn_when_the_stream_delivers_less_than_its_device_rate(setup, check_s, warned):
    """9 samples over 0.08 s of device time (100 Hz by the device's clock) arriving within `check_s` of wall
    clock: fewer than 0.8 of the device rate per second (9 / check_s under 80 Hz: check_s > 0.1125 s) is warned
    about."""
    cfg0, ccfg, q = setup
    cfg = LiveRunConfig(robot="127.0.0.1", imu_check=check_s)
    out, lines = _run(setup, imu=FakeImu(_samples(9, 0.08)), cfg=cfg)
    assert out["imu"]["rate_hz"] == pytest.approx(100.0)
    assert out["imu"]["delivered_hz"] == pytest.approx(9 / check_s)
    warning = [x for x in lines if "not keeping real time" in x]
    assert bool(warning) == warned, lines
    if warned:
        assert warning[0].startswith(f"  warning: only 9 samples arrived in {check_s:g} s of wall clock, while the "
                                     f"device's clock says 100 Hz")


def test_premotion_checks_name_a_robot_not_on_loopback_and_an_unknown_mode(setup):
    cfg, ccfg, q = setup
    far = LiveRunConfig(robot="10.0.0.5", armed=True, imu_check=0.01)
    out, lines = _run(setup, cfg=far, robot=_robot(q, version=(5, 11), period=0.002))
    assert out["robot"] == "10.0.0.5" and out["loopback"] is False and out["armed"] is True
    assert out["rate_hz"] == 500.0 and out["controller_version"] == "5.11"
    assert lines[0] == "robot 10.0.0.5: NOT loopback, armed with --arm: it will move"
    assert lines[1].startswith("  controller 5.11, 500 Hz (period 2 ms);")
    out, lines = _run(setup, robot=_robot(q, version=None))
    assert out["controller_version"] == ""
    assert lines[1].startswith("  controller ?, 125 Hz")
    robot = _robot(q, period=0.0025)  # 2.5 ms: rounded to even
    robot.filter.config = SafetyConfig(watchdog_timeout=0.0025)
    _, lines = _run(setup, robot=robot)
    assert lines[1].startswith("  controller 3.15.8, 400 Hz (period 2 ms);")
    assert "stop 4 rad/s^2, host watchdog 2 ms;" in lines[2]


@pytest.mark.parametrize("state, names", [
    ({"robot_mode": RobotMode.IDLE}, ("IDLE", "NORMAL", "PLAYING")),
    ({"safety_mode": SafetyMode.PROTECTIVE_STOP}, ("RUNNING", "PROTECTIVE_STOP", "PLAYING")),
    ({"runtime_state": RuntimeState.STOPPED}, ("RUNNING", "NORMAL", "STOPPED")),
    ({"robot_mode": 99}, ("99", "NORMAL", "PLAYING")),
    ({"protective_stop": True}, ("RUNNING", "NORMAL", "PLAYING")),
    ({"emergency_stop": True}, ("RUNNING", "NORMAL", "PLAYING")),
])
def test_premotion_checks_refuse_a_robot_that_cannot_move(setup, state, names):
    cfg, ccfg, q = setup
    imu = FakeImu(_samples(9, 0.0625))
    with pytest.raises(pf.LiveRunRefused) as e:
        _run(setup, robot=_robot(q, **state), imu=imu)
    assert e.value.flag == "--robot"
    assert str(e.value) == (f"--robot: the robot cannot take motion (robot mode {names[0]}, safety {names[1]}, "
                            f"program {names[2]})")
    assert imu.timeouts == []  # refused before the IMU is read


@pytest.mark.parametrize("n, span, ok", [
    (6, 0.0625, True),  # 80 Hz: the lower limit
    (6, 0.0625 + EPS, False),
    (16, 0.125, True),  # 120 Hz: the upper limit
    (16, 0.125 - EPS, False),
])
def test_premotion_checks_imu_rate_limits_both_sides(setup, n, span, ok):
    imu = FakeImu(_samples(n, span))
    if ok:
        assert _run(setup, imu=imu)[0]["reachable"] is True
    else:
        with pytest.raises(pf.LiveRunRefused) as e:
            _run(setup, imu=imu)
        rate = (n - 1) / span
        assert str(e.value) == f"--imu: the IMU streams at {rate:.1f} Hz; the estimator expects the BNO055's 100 Hz"


@pytest.mark.parametrize("calib, warned", [
    (0b11_11_01_00, False),  # gyro 3, accel 1: calibrated enough
    (0b00_11_01_00, False),  # sys and mag do not matter
    (0b11_10_11_11, True),  # gyro 2
    (0b11_11_00_11, True),  # accel 0
    (0b00_00_00_00, True),
])
def test_premotion_checks_warn_of_an_uncalibrated_imu(setup, calib, warned):
    _, lines = _run(setup, imu=FakeImu(_samples(9, 0.0625 * 1.25, calib=calib)))
    warning = "  warning: the BNO055 is not calibrated yet (gyro < 3 or accel < 1): keep it still a few seconds"
    assert (warning in lines) is warned


def test_premotion_checks_report_the_mount(setup):
    cfg, ccfg, q = setup
    mcfg = LiveRunConfig(imu_check=0.01, mount="mount.toml")
    mount = SimpleNamespace(rpy=(math.radians(1.234), math.radians(-2.5), math.radians(90.004)))
    out, lines = _run(setup, cfg=mcfg, mount=mount, imu=FakeImu(_samples(9, 0.078125)))
    assert out["mount"] == {"file": "mount.toml", "rpy_deg": [1.23, -2.5, 90.0]}
    assert "  mount: mount.toml (roll/pitch/yaw 1.23 -2.5 90.0 deg)" in lines


def test_premotion_checks_refuse_a_walk_out_of_reach_naming_the_flag(setup):
    cfg, ccfg, q = setup
    far = controller_config(LiveRunConfig(gait=cfg.gait.with_(steps=400)))
    with pytest.raises(pf.LiveRunRefused) as e:
        _run(setup, ccfg=far, q_start=q, imu=FakeImu(_samples(9, 0.078125)))
    assert e.value.flag == "--steps 400"
    assert str(e.value).startswith("--steps 400: the walk (about 6.40 m) leaves the arm's reach after about ")
    goal = controller_config(LiveRunConfig(gait=cfg.gait.with_(goal=(3.0, 0.0))))
    with pytest.raises(pf.LiveRunRefused) as e:
        _run(setup, ccfg=goal, q_start=q, imu=FakeImu(_samples(9, 0.078125)))
    assert e.value.flag == "--goal 3 0"
    assert str(e.value).startswith("--goal 3 0: out of the arm's reach: ")


def test_premotion_checks_start_from_the_start_pose_else_the_arm_s_joints(setup):
    cfg, ccfg, q = setup
    away = np.array(q)
    away[2] = 0.0  # the elbow straight: tool0 beyond the reach from the shoulder
    far = controller_config(LiveRunConfig(gait=cfg.gait.with_(goal=(0.1, 0.2))))
    out, lines = _run(setup, ccfg=far, robot=_robot(q), q_start=None, imu=FakeImu(_samples(9, 0.078125)))
    assert lines[-1] == "apex reachable along the goal (0.1, 0.2): yes (twin.control.workspace, zigzag band included)"
    assert _run(setup, ccfg=far, robot=_robot(away), q_start=q, imu=FakeImu(_samples(9, 0.078125)))[0]["reachable"]
    with pytest.raises(pf.LiveRunRefused):
        _run(setup, ccfg=far, robot=_robot(away), q_start=None, imu=FakeImu(_samples(9, 0.078125)))


def test_premotion_checks_with_a_prediction_report_its_length(setup):
    cfg, ccfg, q = setup
    pred = SimpleNamespace(displacement=0.375, waypoints=[[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0]])
    _, lines = _run(setup, prediction=pred, imu=FakeImu(_samples(9, 0.078125)))
    assert lines[-1] == (f"apex reachable along the planned walk ({ccfg.gait.steps} steps, about 0.38 m): yes "
                         f"(twin.control.workspace, zigzag band included)")


# ---- the caps --------------------------------------------------------------------------------------------------
def test_check_caps_both_sides():
    from twin.model.gait import load_gait

    g = load_gait("default").with_(speed_fraction=0.375, tcp_speed_max=0.75)
    pf.check_caps(g, 0.375, 0.75)  # at the caps: allowed
    pf.check_caps(g, 0.5, 1.0)
    with pytest.raises(pf.LiveRunRefused) as e:
        pf.check_caps(g, 0.375 - 1e-9, 0.75)
    assert e.value.flag == "--speed-fraction"
    assert "declares joint speeds up to 0.375 of the UR10's maxima; the safety filter allows 0.375" in str(e.value)
    assert "raise it with --speed-fraction 0.375" in str(e.value)
    with pytest.raises(pf.LiveRunRefused) as e:
        pf.check_caps(g, 0.375, 0.75 - 1e-9)
    assert e.value.flag == "--tcp-speed-max"
    assert "declares a TCP speed up to 0.75 m/s; the safety filter allows 0.75 m/s" in str(e.value)
    assert "raise it with --tcp-speed-max 0.75" in str(e.value)
    # a rounding error's worth over the cap is not a refusal (up to 1e-12, that included)
    pf.check_caps(g, 0.375 - 1e-13, 0.75 - 1e-13)
    assert (0.375 - 1e-12) + 1e-12 == 0.375 and (0.75 - 1e-12) + 1e-12 == 0.75
    pf.check_caps(g, 0.375 - 1e-12, 0.75 - 1e-12)


# ---- the reachability check ------------------------------------------------------------------------------------
def test_check_reachable_heading_walk_goal_and_prediction(setup):
    cfg, ccfg, q = setup
    pf.check_reachable(ccfg, q, cfg.gait, None)
    with pytest.raises(ValueError) as e:
        pf.check_reachable(ccfg, q, cfg.gait.with_(steps=400), None)
    msg = str(e.value)
    assert msg.startswith("--steps 400: the walk (about 6.40 m) leaves the arm's reach after about 1.08 m, at "
                          "(0.88, 0.07) m (tool0 1.20 m from the shoulder (reach 1.2 m)): walk fewer steps, turn "
                          "(--turn-deg) or give a --goal"), msg
    with pytest.raises(ValueError) as e:
        pf.check_reachable(ccfg, q, cfg.gait.with_(goal=(3.0, 0.0)), None)
    assert str(e.value) == ("--goal 3 0: out of the arm's reach: 1.09 m along the way the apex would be at (0.89, "
                            "0.07) m: tool0 1.21 m from the shoulder (reach 1.2 m)")
    pf.check_reachable(ccfg, q, cfg.gait.with_(goal=(0.1, 0.1)), None)
    # a prediction's path (its pairs' length) replaces the straight guess
    long = SimpleNamespace(waypoints=[[0.0, 0.0, 0.0], [0.5, 0.05, 0.0], [1.5, 0.0, 0.0]], displacement=1.5)
    with pytest.raises(ValueError) as e:
        pf.check_reachable(ccfg, q, cfg.gait, long)
    assert str(e.value).startswith(f"--steps {cfg.gait.steps}: the walk (about 1.50 m) leaves the arm's reach")
    short = SimpleNamespace(waypoints=[[0.0, 0.0, 0.0], [0.05, 0.01, 0.0], [0.1, 0.0, 0.0]], displacement=0.1)
    pf.check_reachable(ccfg, q, cfg.gait.with_(steps=400), short)  # the prediction, not the 400 steps, is walked
    one = SimpleNamespace(waypoints=[[5.0, 5.0, 0.0]], displacement=0.0)  # fewer than two: the straight guess
    pf.check_reachable(ccfg, q, cfg.gait, one)
    with pytest.raises(ValueError):
        pf.check_reachable(ccfg, q, cfg.gait.with_(steps=400), one)


# ---- after a fault ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("message, start, end", [
    ("ProtectiveStop: PROTECTIVE stop (safety mode 3)", "protective stop: find what the arm touched", "anew)"),
    ("the protective stop after the link was lost", "protective stop: ", "anew)"),
    ("Emergency stop pressed", "emergency stop: release the button", "again"),
    ("LinkLost: nothing for 0.1 s", "the RTDE link dropped", "again"),
    ("the Link is down", "the RTDE link dropped", "again"),
    ("no Package came", "the RTDE link dropped", "again"),
    ("the controller Closed The Connection", "the RTDE link dropped", "again"),
    ("NotRunning: the program stopped: Stale commands", "the servo program stopped the arm",
     "again on a less loaded machine"),
    ("program FAULT 3", "the servo program stopped the arm", "again on a less loaded machine"),
    ("WatchdogTripped: host watchdog", "the host watchdog stopped the arm", "again"),
    ("RobotTimeout: something else", "check the robot's state on the pendant", "again"),
])
def test_recovery_advice_for_each_fault(message, start, end):
    advice = pf.recovery_advice(message)
    assert advice.startswith(start), advice
    assert advice.endswith(end), advice
    assert "`rockwalk run`" in advice


def test_recovery_advice_protective_stop_says_how_to_release_it():
    advice = pf.recovery_advice("ProtectiveStop: the arm touched something")
    assert ("find what the arm touched, clear the cell, then on the teach pendant (or the dashboard: `unlock "
            "protective stop`) release the stop; start `rockwalk run` again (it uploads its program anew)") in advice


def test_premotion_checks_walk_the_prediction_s_path(setup):
    # the prediction's path, not the straight guess from the step count, is checked: one out of reach is refused
    # although the gait's 40 steps straight ahead would fit
    cfg, ccfg, q = setup
    long = SimpleNamespace(waypoints=[[0.0, 0.0, 0.0], [0.5, 0.05, 0.0], [1.5, 0.0, 0.0]], displacement=1.5)
    with pytest.raises(pf.LiveRunRefused) as e:
        _run(setup, prediction=long, q_start=q)
    assert e.value.flag == f"--steps {ccfg.gait.steps}"
    assert "the walk (about 1.50 m) leaves the arm's reach" in str(e.value)


@pytest.mark.parametrize("message, flag, why", [
    ("boom", "--steps", "boom"),  # another ValueError of the check: under --steps, its whole message
    ("bad value: 3", "--steps", "3"),
    ("--goal 1 2: out of reach", "--goal 1 2", "out of reach"),
])
def test_premotion_checks_name_the_flag_of_a_reachability_error(setup, monkeypatch, message, flag, why):
    def refuse(*args):
        raise ValueError(message)

    monkeypatch.setattr(pf, "check_reachable", refuse)
    with pytest.raises(pf.LiveRunRefused) as e:
        _run(setup)
    assert e.value.flag == flag and str(e.value) == f"{flag}: {why}"


def test_check_reachable_starts_from_the_workcell_arm_s_forward_kinematics(setup):
    import dataclasses

    from twin.control.workspace import first_unreachable
    from twin.model import ur10, ur10_fast

    cfg, ccfg, q = setup
    gait = cfg.gait.with_(goal=(3.0, 0.0))
    got = {}
    for arm, params in (("ur10", ur10.UR10), ("ur10e", ur10.UR10E)):
        c = dataclasses.replace(ccfg, workcell=dataclasses.replace(ccfg.workcell, arm=arm))
        with pytest.raises(ValueError) as e:
            pf.check_reachable(c, q, gait, None)
        # the same check by hand: the apex where this arm's FK puts the cage at q
        tool = ur10_fast.fk(q, params)
        t_wb = c.workcell.world_from_base()
        apex = t_wb[:3, :3] @ (tool[:3, :3] @ np.asarray(c.workcell.tcp_offset) + tool[:3, 3]) + t_wb[:3, 3]
        s, at, why = first_unreachable(c.workcell, tool, q, apex, np.array(gait.goal))
        assert str(e.value) == (f"--goal 3 0: out of the arm's reach: {s:.2f} m along the way the apex would be at "
                                f"({at[0]:.2f}, {at[1]:.2f}) m: {why}"), arm
        got[arm] = str(e.value)
    assert got["ur10"] != got["ur10e"]


def test_check_reachable_a_prediction_path_anchored_at_the_apex(setup):
    # the prediction's waypoints are moved so that its first one is the arm's apex: where they were computed
    # does not matter, the walk from the apex does (the start apex is at x = -0.22 m, the edge along +x near 0.88)
    cfg, ccfg, q = setup
    far_away = SimpleNamespace(waypoints=[[5.0, 5.0, 1.26], [5.45, 5.0, 1.26], [5.9, 5.0, 1.26]], displacement=0.9)
    pf.check_reachable(ccfg, q, cfg.gait, far_away)  # ends at x = 0.68: inside
    farther = SimpleNamespace(waypoints=[[5.0, 5.0, 1.26], [5.6, 5.0, 1.26], [6.2, 5.0, 1.26]], displacement=1.2)
    with pytest.raises(ValueError, match=r"^--steps 40: the walk \(about 1.20 m\)"):
        pf.check_reachable(ccfg, q, cfg.gait, farther)  # ends at x = 0.98: outside
    # two waypoints are a path already
    two = SimpleNamespace(waypoints=[[0.0, 0.0, 0.0], [1.2, 0.0, 0.0]], displacement=1.2)
    with pytest.raises(ValueError, match=r"^--steps 40: the walk .* leaves the arm's reach after about 1.20 m"):
        pf.check_reachable(ccfg, q, cfg.gait, two)


def test_check_reachable_reports_the_walk_s_length_along_its_pairs(setup):
    # a zigzag: the length is counted from pair to pair (waypoints 0, 2, 4), not along the zigzag
    cfg, ccfg, q = setup
    zigzag = SimpleNamespace(waypoints=[[0.0, 0.0, 0.0], [0.5, 0.05, 0.0], [1.0, 0.0, 0.0], [1.5, 0.05, 0.0],
                                        [2.0, 0.0, 0.0]], displacement=2.0)
    with pytest.raises(ValueError, match=r"^--steps 40: the walk \(about 2.00 m\) leaves the arm's reach"):
        pf.check_reachable(ccfg, q, cfg.gait, zigzag)
    # and where it leaves the reach along the pairs too (it said 5.48 m into a 1.56 m walk, along the zigzag): the
    # path from the apex at x = -0.20 m, the edge near x = 0.88 m: the first point out is waypoint 3 (x = 1.30 m),
    # the pair point before it waypoint 2 (x = 0.80 m), 1.00 m along the pairs, and 0.50 m on to it (along the
    # zigzag: 1.51 m)
    with pytest.raises(ValueError) as e:
        pf.check_reachable(ccfg, q, cfg.gait, zigzag)
    assert "leaves the arm's reach after about 1.50 m, at (1.30, 0.04) m" in str(e.value), str(e.value)


def test_check_reachable_a_turning_walk_turns_once_a_pair(setup):
    # without a prediction: 16 mm a step, the gait's turn once every two steps' length
    from twin.control.workspace import expected_path, first_unreachable
    from twin.model import ur10, ur10_fast

    cfg, ccfg, q = setup
    gait = cfg.gait.with_(steps=200, turn_per_pair=0.05)
    with pytest.raises(ValueError) as e:
        pf.check_reachable(ccfg, q, gait, None)
    tool = ur10_fast.fk(q, ur10.UR10)
    w = ccfg.workcell
    t_wb = w.world_from_base()
    apex = t_wb[:3, :3] @ (tool[:3, :3] @ np.asarray(w.tcp_offset) + tool[:3, 3]) + t_wb[:3, 3]
    path = expected_path(apex[:2], gait.heading, 3.2, 0.05, 0.032)
    s, at, why = first_unreachable(w, tool, q, apex, path)
    assert str(e.value).startswith(f"--steps 200: the walk (about 3.20 m) leaves the arm's reach after about {s:.2f} m, "
                                   f"at ({at[0]:.2f}, {at[1]:.2f}) m ({why})")
    straight = expected_path(apex[:2], gait.heading, 3.2, 0.05, 0.03)  # the default pair length would differ
    assert first_unreachable(w, tool, q, apex, straight)[0] != s


def test_a_walk_predicted_to_reach_the_pedestal_is_refused_before_any_motion(tmp_path):
    """check_reachable along the prediction's trace (pedestal_conflict): the walk of
    tests/control/test_faults.py::test_walk_into_the_pedestal_stops_before_the_object_reaches_it is refused with one
    clear message and no run folder's signals; the same walk from further away is accepted."""
    from bridge.dry_run import DryRunConfig, run_dry
    from twin.model.gait import GaitConfig

    gait = GaitConfig(steps=10)
    with pytest.raises(ValueError, match="pedestal") as err:
        run_dry(DryRunConfig(gait=gait, start_xy=(0.3, -0.40)), tmp_path / "near", progress=False, plots=False)
    assert "--start-xy" in str(err.value)
    assert not (tmp_path / "near" / "signals.csv").exists()
    res = run_dry(DryRunConfig(gait=gait, start_xy=(0.3, -0.10), max_time=0.2), tmp_path / "far", progress=False,
                  plots=False)
    assert res.summary is not None
