"""bridge.safety: each limit rejects with a message naming it; property tests: nothing that leaves the filter
ever breaks a limit, whatever the input sequence (both jump policies)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge.safety import (
    HostWatchdog,
    NotArmed,
    SafetyConfig,
    SafetyFilter,
    check_address_armed,
    is_loopback,
)
from twin.model import ur10
from twin.model.ur10 import UR10
from twin.robot.interfaces import (NotRunning, ProtectiveStop, RobotMode, RobotState, RuntimeState, SafetyMode,
                                   SafetyViolation, WatchdogTripped)

# The filter's kinematics are twin.model.ur10's (its default). A DH table was written out here once "so the filter
# is tested against an independent FK", but no test compared the two: the filter and the expectations both used
# the copy, so it checked nothing about the FK. FK itself is checked independently where it matters: against
# PyBullet's URDF chain (tests/sim/test_arm.py, tests/urdf/test_urdf_ur10.py) and the documented DH
# (tests/model/test_ur10.py).
QD_MAX = np.array(UR10.qd_max)  # the UR10's joint speed maxima, from their one source
Q0 = (0.0, -1.2, 1.5, -1.9, -1.5708, 0.0)
PERIOD = 0.008


def state(q=Q0, **kw):
    return RobotState(0.0, tuple(q), (0.0,) * 6, tuple(q), (0.0,) * 6, **kw)


def make(**cfg):
    return SafetyFilter(SafetyConfig(**cfg), PERIOD)  # the default fk: twin.model.ur10.fk


def test_q0_is_inside_the_workspace():
    p = ur10.fk(Q0)[:3, 3]
    assert 0.1 < p[2] < 2.0 and np.linalg.norm(p) < 1.3


def test_accepts_small_step():
    f = make()
    q = np.array(Q0) + 0.001
    assert f.filter(q, state()) == tuple(q)
    assert f.accepted == 1


@pytest.mark.parametrize(
    "bad, match",
    [
        ([float("nan")] * 6, "not finite"),
        ([0.0, -1.2, 1.5, -1.9, float("inf"), 0.0], "not finite"),
        ([0.0] * 5, "6 values"),
        ("abc", "not numeric"),
    ],
)
def test_rejects_garbage(bad, match):
    f = make()
    with pytest.raises(SafetyViolation, match=match):
        f.filter(bad, state())
    assert f.rejected == 1 and f.last is None


def test_joint_limit_with_margin():
    f = make(joint_min=(-1.0, -3.0, -3.0, -3.0, -3.0, -3.0), joint_max=(1.0, 3, 3, 3, 3, 3), joint_margin=0.1)
    q = list(Q0)
    q[0] = 0.95  # inside the hard limit, outside the margin
    with pytest.raises(SafetyViolation, match="joint limit: joint 0"):
        f.check_target(q)


def test_jump_rejected_with_cap_named():
    f = make()
    cap = 0.25 * QD_MAX[1] * PERIOD
    q = np.array(Q0)
    q[1] += cap * 0.999
    f.filter(q, state())
    q2 = q.copy()
    q2[1] += cap * 1.01
    with pytest.raises(SafetyViolation, match="jump: joint 1"):
        f.filter(q2, state())
    # the reference is the last accepted command, not the state
    assert np.array_equal(f.last, q)


def test_jump_scaled_keeps_direction_and_counts():
    f = make(jump_policy="scale", tcp_speed_max=2.0)
    q = np.array(Q0)
    d = np.array([0.1, 0.05, 0, 0, 0, 0])
    out = np.array(f.filter(q + d, state()))
    step = out - q
    cap = 0.25 * QD_MAX[0] * PERIOD
    assert abs(step[0]) == pytest.approx(cap, rel=1e-9)
    np.testing.assert_allclose(step / np.linalg.norm(step), d / np.linalg.norm(d), atol=1e-12)
    assert f.scaled == 1


def test_workspace_floor_and_radius():
    p = ur10.fk(Q0)[:3, 3]
    f2 = make(floor_z=p[2] - 0.01, floor_clearance=0.05)
    with pytest.raises(SafetyViolation, match="below the floor"):
        f2.check_target(Q0)
    f3 = make(workspace_radius=float(np.linalg.norm(p)) - 0.01)
    with pytest.raises(SafetyViolation, match="workspace_radius"):
        f3.check_target(Q0)


def test_tcp_speed_cap():
    f = make(tcp_speed_max=0.05, speed_fraction=1.0)
    q = np.array(Q0)
    q[0] += 0.01  # ~1 m lever, 0.01 rad in 8 ms -> ~1 m/s
    with pytest.raises(SafetyViolation, match="TCP speed"):
        f.filter(q, state())


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        ({"safety_mode": SafetyMode.PROTECTIVE_STOP}, ProtectiveStop, "protective"),
        ({"protective_stop": True}, ProtectiveStop, "protective"),
        ({"emergency_stop": True}, ProtectiveStop, "emergency"),
        ({"safety_mode": SafetyMode.SAFEGUARD_STOP}, NotRunning, "safety_mode"),
        ({"robot_mode": RobotMode.IDLE}, NotRunning, "robot_mode"),
        ({"runtime_state": RuntimeState.PAUSED}, NotRunning, "runtime_state"),
    ],
)
def test_sends_only_while_running(kw, exc, match):
    f = make()
    with pytest.raises(exc, match=match):
        f.filter(Q0, state(**kw))
    assert f.accepted == 0


def test_watchdog():
    w = HostWatchdog(0.05)
    assert not w.expired(10.0)  # not armed
    w.feed(1.0)
    assert not w.expired(1.05)
    assert w.expired(1.0501)
    assert not w.expired(2.0)  # fires once
    assert w.trips == 1


def test_watchdog_trip_stops_once_and_is_reported_once():
    w = HostWatchdog(0.05)
    stops = []
    w.raise_if_tripped()  # nothing tripped: nothing raised
    assert not w.poll(10.0, lambda: stops.append("x"))  # not armed
    w.feed(1.0)
    assert not w.poll(1.05, lambda: stops.append("x"))
    assert w.poll(1.0501, lambda: stops.append("stop"))
    assert stops == ["stop"] and w.trips == 1 and w.tripped and not w.armed
    assert not w.poll(2.0, lambda: stops.append("x"))  # stops the arm once
    w.disarm()  # a stop() after the trip does not hide it from the next command
    with pytest.raises(WatchdogTripped, match="host watchdog: no command for more than 0.05 s") as e:
        w.raise_if_tripped()
    assert isinstance(e.value, SafetyViolation)
    w.raise_if_tripped()  # reported once
    assert stops == ["stop"]


def test_default_limits_are_the_ur10s():
    c = SafetyConfig()
    assert c.joint_min == UR10.q_min and c.joint_max == UR10.q_max and c.joint_speed_max == UR10.qd_max


def test_config_validation_and_toml(tmp_path):
    with pytest.raises(ValueError, match="speed_fraction"):
        SafetyConfig(speed_fraction=1.5)
    with pytest.raises(ValueError, match="jump_policy"):
        SafetyConfig(jump_policy="clamp")
    p = tmp_path / "s.toml"
    p.write_text("[safety]\nspeed_fraction = 0.1\nfloor_z = -0.5\njump_policy = 'scale'\n")
    c = SafetyConfig.from_toml(p)
    assert c.speed_fraction == 0.1 and c.floor_z == -0.5 and c.jump_policy == "scale"
    np.testing.assert_allclose(c.speed_caps, 0.1 * QD_MAX)
    p.write_text("[safety]\nspeed_fractoin = 0.1\n")
    with pytest.raises(ValueError, match="unknown key"):
        SafetyConfig.from_toml(p)


def test_address_arming():
    for h in ("127.0.0.1", "127.0.0.42", "localhost", "::1"):
        assert is_loopback(h)
        check_address_armed(h, False)
    for h in ("192.168.1.10", "10.0.0.2", "ur10.lab", "0.0.0.0"):
        assert not is_loopback(h)
        with pytest.raises(NotArmed, match="armed=True"):
            check_address_armed(h, False)
        with pytest.raises(ValueError):  # a bad-input error for the CLI too
            check_address_armed(h, armed=False)
        check_address_armed(h, True)
    with pytest.raises(ValueError, match="host"):
        check_address_armed("", True)


# ---- property tests ---------------------------------------------------------------------------------------
_special = st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e9, -1e9])
_delta = st.floats(-0.05, 0.05, allow_nan=False)
_cmd = st.one_of(
    st.tuples(st.just("small"), st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)),  # x cap
    st.tuples(st.just("big"), st.lists(_delta, min_size=6, max_size=6)),
    st.tuples(st.just("abs"), st.lists(st.floats(-7.0, 7.0), min_size=6, max_size=6)),
    st.tuples(st.just("special"), st.lists(st.one_of(_delta, _special), min_size=6, max_size=6)),
)
_modes = st.sampled_from(["ok"] * 8 + ["pstop", "idle", "paused"])


def _check_sequence(cmds, modes, policy):
    cfg = SafetyConfig(jump_policy=policy, tcp_speed_max=0.5, floor_z=-0.2, floor_clearance=0.05)
    f = SafetyFilter(cfg, PERIOD, fk=ur10.fk)
    caps = cfg.speed_caps * PERIOD
    prev = np.array(Q0)
    accepted = 0
    for (kind, v), mode in zip(cmds, modes):
        v = np.array(v)
        if kind == "small":
            q = prev + v * caps * 1.2
        elif kind in ("big", "special"):
            q = prev + v
        else:
            q = v
        kw = {"ok": {}, "pstop": {"safety_mode": SafetyMode.PROTECTIVE_STOP}, "idle": {"robot_mode": RobotMode.IDLE},
              "paused": {"runtime_state": RuntimeState.PAUSED}}[mode]
        try:
            out = f.filter(q, state(prev, **kw))
        except (SafetyViolation, NotRunning, ProtectiveStop):
            continue
        assert mode == "ok"
        out = np.array(out)
        assert np.all(np.isfinite(out))
        assert np.all(out >= cfg.q_low) and np.all(out <= cfg.q_high)
        assert np.all(np.abs(out - prev) <= caps * (1 + 1e-9))
        p_prev, p = ur10.fk(prev)[:3, 3], ur10.fk(out)[:3, 3]
        assert p[2] >= cfg.floor_z + cfg.floor_clearance and p[2] <= cfg.z_max
        assert np.linalg.norm(p) <= cfg.workspace_radius
        assert np.linalg.norm(p - p_prev) / PERIOD <= cfg.tcp_speed_max * (1 + 1e-9)
        if policy == "reject":
            np.testing.assert_array_equal(out, q)  # never a different target than asked for
        prev = out
        accepted += 1
    return accepted


def test_property_generator_exercises_acceptance():
    # the sequences are not all rejections: a run of in-cap steps is accepted every time
    cmds = [("small", [0.5, -0.5, 0.3, 0.2, -0.1, 0.8])] * 30
    assert _check_sequence(cmds, ["ok"] * 30, "reject") == 30
    assert _check_sequence([("big", [0, 0, 0, 0, 0.0, 0.05])] * 10, ["ok"] * 10, "scale") == 10


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_cmd, min_size=1, max_size=40), st.lists(_modes, min_size=40, max_size=40))
def test_property_reject_policy(cmds, modes):
    _check_sequence(cmds, modes, "reject")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_cmd, min_size=1, max_size=40), st.lists(_modes, min_size=40, max_size=40))
def test_property_scale_policy(cmds, modes):
    _check_sequence(cmds, modes, "scale")
