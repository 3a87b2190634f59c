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
from twin.model import ur10, ur10_fast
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


# ---- boundaries, both sides of every limit (issue 15: pinned by mutation testing) ---------------------------
def _raises_exactly(exc, msg, fn, *args, **kw):
    """fn(*args) raises `exc` with exactly the message `msg` (a whole-message check, not a substring)."""
    with pytest.raises(exc) as e:
        fn(*args, **kw)
    assert str(e.value) == msg
    return e.value


def _fk_xyz(q):
    """A stand-in FK whose TCP position is (q0, q1, q2): workspace limits probed to the last bit."""
    t = np.eye(4)
    t[:3, 3] = q[:3]
    return t


WIDE = dict(joint_min=(-7.0,) * 6, joint_max=(7.0,) * 6, joint_margin=0.0)


def xyz_filter(**cfg):
    return SafetyFilter(SafetyConfig(**{**WIDE, **cfg}), PERIOD, fk=_fk_xyz)


@pytest.mark.parametrize("name", ["joint_min", "joint_max", "joint_speed_max"])
@pytest.mark.parametrize("bad", [(1.0,) * 5, (1.0,) * 7, (1.0,) * 5 + (float("nan"),), (1.0,) * 5 + (float("inf"),),
                                 (1.0,) * 5 + ("1",)])
def test_config_joint_tuples_need_six_finite_numbers(name, bad):
    kw = {name: bad}
    if name == "joint_min":
        kw["joint_max"] = (9.0,) * 6
    with pytest.raises(ValueError, match=f"^{name} must be 6 finite numbers, got "):
        SafetyConfig(**kw)


def test_config_joint_margin_must_leave_room():
    lo, hi = (-1.0,) * 6, (1.0,) * 6
    SafetyConfig(joint_min=lo, joint_max=hi, joint_margin=0.999)  # 2 x 0.999 < 2: fine
    for m in (1.0, 1.5):  # exactly no room, and less than none
        _raises_exactly(ValueError, "joint_min + 2 joint_margin must be below joint_max for every joint",
                        SafetyConfig, joint_min=lo, joint_max=hi, joint_margin=m)
    # one joint alone without room is enough
    _raises_exactly(ValueError, "joint_min + 2 joint_margin must be below joint_max for every joint",
                    SafetyConfig, joint_min=lo, joint_max=(1.0,) * 5 + (-1.0,), joint_margin=0.0)


@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_config_joint_speed_max_positive(bad):
    with pytest.raises(ValueError, match=r"^joint_speed_max must be positive, got \("):
        SafetyConfig(joint_speed_max=(2.0,) * 5 + (bad,))


def test_config_speed_fraction_range():
    assert SafetyConfig(speed_fraction=1.0).speed_fraction == 1.0  # the upper end is allowed
    assert SafetyConfig(speed_fraction=1e-6).speed_fraction == 1e-6
    for bad in (0.0, -0.1, 1.0000001, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"^speed_fraction must be in \(0, 1\], got "):
            SafetyConfig(speed_fraction=bad)


@pytest.mark.parametrize("name", ["tcp_speed_max", "workspace_radius", "watchdog_timeout", "stop_decel"])
def test_config_positive_fields(name):
    assert getattr(SafetyConfig(**{name: 1e-9}), name) == 1e-9
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        _raises_exactly(ValueError, f"{name} must be positive, got {bad!r}", SafetyConfig, **{name: bad})


@pytest.mark.parametrize("name", ["joint_margin", "floor_clearance"])
def test_config_non_negative_fields(name):
    assert getattr(SafetyConfig(**{name: 0.0}), name) == 0.0
    for bad in (-1e-9, float("inf"), float("nan")):
        _raises_exactly(ValueError, f"{name} must be >= 0, got {bad!r}", SafetyConfig, **{name: bad})


def test_config_floor_below_ceiling():
    SafetyConfig(floor_z=0.0, floor_clearance=0.5, z_max=0.5000001)
    msg = "floor_z + floor_clearance must be below z_max"
    for kw in (dict(floor_z=0.0, floor_clearance=0.5, z_max=0.5), dict(floor_z=1.0, floor_clearance=0.0, z_max=0.5),
               dict(floor_z=float("nan")), dict(z_max=float("inf")), dict(floor_z=-float("inf"))):
        _raises_exactly(ValueError, msg, SafetyConfig, **kw)


def test_config_jump_policy_names():
    assert SafetyConfig(jump_policy="scale").jump_policy == "scale"
    assert SafetyConfig().jump_policy == "reject"
    _raises_exactly(ValueError, "jump_policy must be one of ('reject', 'scale'), got 'Reject'", SafetyConfig,
                    jump_policy="Reject")


def test_config_derived_limits():
    c = SafetyConfig(joint_min=(-1.0, -2, -3, -4, -5, -6), joint_max=(1.0, 2, 3, 4, 5, 6), joint_margin=0.25,
                     joint_speed_max=(1.0, 2, 3, 4, 5, 6), speed_fraction=0.5)
    np.testing.assert_array_equal(c.q_low, [-0.75, -1.75, -2.75, -3.75, -4.75, -5.75])
    np.testing.assert_array_equal(c.q_high, [0.75, 1.75, 2.75, 3.75, 4.75, 5.75])
    np.testing.assert_array_equal(c.speed_caps, [0.5, 1, 1.5, 2, 2.5, 3])
    f = SafetyFilter(c, 0.01)
    np.testing.assert_allclose(f.max_step, [0.005, 0.01, 0.015, 0.02, 0.025, 0.03], rtol=1e-15)


def test_config_defaults_and_toml_whole_file(tmp_path):
    c = SafetyConfig()
    assert (c.joint_margin, c.speed_fraction, c.tcp_speed_max, c.floor_z, c.floor_clearance, c.z_max,
            c.workspace_radius, c.jump_policy, c.watchdog_timeout, c.stop_decel) == (
        0.05, 0.25, 0.5, 0.0, 0.05, 2.0, 1.5, "reject", 0.05, 4.0)
    p = tmp_path / "whole.toml"
    p.write_text("z_max = 1.5\n")
    assert SafetyConfig.from_toml(p, table=None).z_max == 1.5


@pytest.mark.parametrize("bad", [0.0, -0.008, float("inf"), float("nan")])
def test_filter_period_must_be_positive(bad):
    _raises_exactly(ValueError, f"period must be positive, got {bad!r}", SafetyFilter, SafetyConfig(), bad)


def test_filter_defaults():
    f = SafetyFilter()
    assert f.period == 0.008 and f.config == SafetyConfig() and f.watchdog.timeout == 0.05
    assert f.fk is ur10_fast.fk and (f.accepted, f.rejected, f.scaled, f.last) == (0, 0, 0, None)
    assert SafetyFilter(SafetyConfig(watchdog_timeout=0.2)).watchdog.timeout == 0.2


@pytest.mark.parametrize("bad", [0.0, -0.05, float("inf"), float("nan")])
def test_watchdog_timeout_must_be_positive(bad):
    _raises_exactly(ValueError, f"watchdog timeout must be positive, got {bad!r}", HostWatchdog, bad)


def test_watchdog_boundary_and_rearm():
    w = HostWatchdog(0.25)  # exact in binary: last + timeout is exact
    assert not w.armed and w.trips == 0 and w.tripped is False
    w.feed(2.0)
    assert w.armed and w.last == 2.0
    assert not w.expired(2.25)  # exactly the timeout: not yet
    assert not w.expired(2.25 + 0.5e-12)  # within the rounding allowance
    assert w.expired(2.25 + 1e-9)
    assert not w.armed
    w.feed(3)
    assert isinstance(w.last, float)
    w.feed(5.0)  # a later feed re-arms from the new time
    assert not w.expired(5.2) and w.expired(5.3) and w.trips == 2
    w.feed(6.0)
    w.disarm()
    assert not w.armed and not w.expired(100.0) and w.trips == 2


def test_watchdog_poll_returns_and_latches():
    w = HostWatchdog(0.1)
    calls = []
    w.feed(0.0)
    assert w.poll(0.05, lambda: calls.append(1)) is False and not w.tripped and calls == []
    assert w.poll(0.5, lambda: calls.append(1)) is True and w.tripped and calls == [1]
    _raises_exactly(WatchdogTripped, "host watchdog: no command for more than 0.1 s, the arm was stopped; restart the "
                    "stream from the current state", w.raise_if_tripped)
    assert not w.tripped


# ---- check_state: every stop and mode named ------------------------------------------------------------------
@pytest.mark.parametrize("kw, exc, msg", [
    ({"safety_mode": SafetyMode.PROTECTIVE_STOP}, ProtectiveStop,
     "protective stop (safety_mode PROTECTIVE_STOP (3)): clear it via the dashboard"),
    ({"protective_stop": True}, ProtectiveStop, "protective stop (safety_mode NORMAL (1)): clear it via the dashboard"),
    ({"emergency_stop": True}, ProtectiveStop, "emergency stop (safety_mode NORMAL (1))"),
    ({"safety_mode": SafetyMode.SYSTEM_EMERGENCY_STOP}, ProtectiveStop,
     "emergency stop (safety_mode SYSTEM_EMERGENCY_STOP (6))"),
    ({"safety_mode": SafetyMode.ROBOT_EMERGENCY_STOP}, ProtectiveStop,
     "emergency stop (safety_mode ROBOT_EMERGENCY_STOP (7))"),
    ({"safety_mode": SafetyMode.REDUCED}, NotRunning, "safety_mode is REDUCED (2), not NORMAL"),
    ({"safety_mode": 42}, NotRunning, "safety_mode is 42, not NORMAL"),
    ({"robot_mode": RobotMode.POWER_ON}, NotRunning, "robot_mode is POWER_ON (4), not RUNNING"),
    ({"runtime_state": RuntimeState.STOPPED}, NotRunning,
     "runtime_state is STOPPED (1), not PLAYING (control script not running)"),
])
def test_check_state_messages(kw, exc, msg):
    from bridge.safety import check_state
    _raises_exactly(exc, msg, check_state, state(**kw))
    check_state(state())  # RUNNING + NORMAL + PLAYING passes


# ---- joint limits, jump and TCP speed: both sides of the line ------------------------------------------------
def test_joint_limits_both_ends_both_sides():
    cfg = dict(joint_min=(-1.0,) * 6, joint_max=(1.0,) * 6, joint_margin=0.25)
    for j in range(6):
        for edge, inside, outside in ((0.75, 0.75, 0.7500001), (-0.75, -0.75, -0.7500001)):
            f = SafetyFilter(SafetyConfig(**cfg), PERIOD, fk=lambda q: _fk_xyz([0.5, 0.0, 0.5]))
            q = [0.0] * 6
            q[j] = inside
            assert f.check_target(q)[j] == edge  # the margin's edge itself is allowed
            q[j] = outside
            lo, hi = "-0.7500", "0.7500"
            _raises_exactly(SafetyViolation, f"joint limit: joint {j} target {outside:.4f} rad outside [{lo}, {hi}] "
                            f"(limits with margin 0.25 rad)", f.check_target, q)
            assert f.rejected == 1


def test_joint_limit_checked_in_filter_not_only_check_target():
    f = make(joint_min=(-1.0,) * 6, joint_max=(1.0,) * 6, joint_margin=0.1, speed_fraction=1.0)
    q = np.array([0.0, -0.5, 0.5, -0.5, -0.5, 0.0])
    f.last = q.copy()
    q2 = q.copy()
    q2[5] = 0.0 - 1e-4
    f.filter(q2, state(q))
    f2 = make(joint_min=(-1.0,) * 6, joint_max=(0.9,) + (1.0,) * 5, joint_margin=0.1, speed_fraction=1.0)
    q3 = np.array([0.8 + 1e-3, -0.5, 0.5, -0.5, -0.5, 0.0])
    with pytest.raises(SafetyViolation, match="^joint limit: joint 0 "):
        f2.filter(q3, state(q3))


def test_jump_cap_exact_boundary_each_joint_both_signs():
    caps = 0.25 * QD_MAX * PERIOD
    for j in range(6):
        for sign in (1.0, -1.0):
            f = xyz_filter(tcp_speed_max=1e9, workspace_radius=100.0, z_max=50.0, floor_z=-50.0)
            q0 = np.array([0.5, 0.0, 0.5, 0.0, 0.0, 0.0])
            ok = q0.copy()
            ok[j] += sign * caps[j]  # exactly the cap (up to rounding of the addition)
            assert f.filter(ok, state(q0)) == tuple(ok)
            over = q0.copy()
            over[j] += sign * caps[j] * (1 + 3e-9)  # 3 ppb over: rejected (the tolerance is 1e-9)
            g = xyz_filter(tcp_speed_max=1e9, workspace_radius=100.0, z_max=50.0, floor_z=-50.0)
            with pytest.raises(SafetyViolation, match=f"^jump: joint {j} would move "):
                g.filter(over, state(q0))
            assert g.last is None and g.rejected == 1


def test_jump_message_names_the_cap():
    f = xyz_filter(tcp_speed_max=1e9, workspace_radius=100.0, z_max=50.0, floor_z=-50.0, speed_fraction=0.5,
                   joint_speed_max=(1.0,) * 6)
    q0 = np.array([0.5, 0.0, 0.5, 0.0, 0.0, 0.0])
    q = q0.copy()
    q[3] += 0.01  # cap 0.5 rad/s x 8 ms = 0.004 rad
    q[4] -= 0.002
    _raises_exactly(SafetyViolation, "jump: joint 3 would move 0.01000 rad in one period, limit 0.00400 rad "
                    "(speed cap 0.500 rad/s x period 0.008 s)", f.filter, q, state(q0))
    assert f.rejected == 1 and f.accepted == 0 and f.last is None


def test_jump_reference_first_target_q_then_last_command_never_q():
    cap = 0.25 * QD_MAX[0] * PERIOD
    q_actual = np.array(Q0)
    target = q_actual.copy()
    target[0] += 0.9 * cap  # the controller's target leads the actual position
    f = make()
    st = RobotState(0.0, tuple(q_actual), (0.0,) * 6, tuple(target), (0.0,) * 6)
    cmd = target.copy()
    cmd[0] += 0.9 * cap  # 0.9 cap from target_q, 1.8 cap from q: accepted (measured from target_q)
    f.filter(cmd, st)
    # from now on the reference is the last command, whatever the state says
    cmd2 = cmd.copy()
    cmd2[0] += 0.9 * cap
    f.filter(cmd2, state(q_actual))  # 2.7 cap from q, 0.9 from the last command
    far = np.array(Q0)
    far[0] += 5 * cap
    with pytest.raises(SafetyViolation, match="^jump"):  # within cap of the state's q and target_q, not of the last
        f.filter(cmd2 + np.array([1.5 * cap, 0, 0, 0, 0, 0]), state(cmd2 + np.array([1.5 * cap, 0, 0, 0, 0, 0])))
    # without a usable target_q (NaN) the first jump is measured from q
    g = make()
    nan_target = RobotState(0.0, tuple(q_actual), (0.0,) * 6, (float("nan"),) * 6, (0.0,) * 6)
    small = q_actual.copy()
    small[0] += 0.9 * cap
    assert g.filter(small, nan_target) == tuple(small)
    short_target = RobotState(0.0, tuple(q_actual), (0.0,) * 6, (0.0,) * 5, (0.0,) * 6)
    assert make().filter(small, short_target) == tuple(small)
    with pytest.raises(SafetyViolation, match="^jump"):
        make().filter(small + np.array([0.2 * cap, 0, 0, 0, 0, 0]), nan_target)


def test_reset_measures_from_the_state_again_and_disarms():
    cap = 0.25 * QD_MAX[0] * PERIOD
    f = make()
    q = np.array(Q0)
    q1 = q.copy()
    q1[0] += 0.9 * cap
    f.filter(q1, state(q))
    f.watchdog.feed(1.0)
    f.reset()
    assert f.last is None and not f.watchdog.armed
    # after the reset the jump is measured from the state's target again: q1 + 0.9 cap is 1.8 cap from Q0
    with pytest.raises(SafetyViolation, match="^jump"):
        f.filter(q1 + np.array([0.9 * cap, 0, 0, 0, 0, 0]), state(q))
    # and the TCP speed from the state's FK, not from the last accepted command's TCP
    g = xyz_filter(tcp_speed_max=0.5, speed_fraction=1.0)
    a = np.array([0.5, 0.0, 0.5, 0, 0, 0])
    b = a + np.array([0.003, 0, 0, 0, 0, 0])  # 0.375 m/s
    g.filter(b, state(a))
    g.filter(b + np.array([0.002, 0, 0, 0, 0, 0]), state(a))  # 0.25 m/s from the last command
    g.reset()
    with pytest.raises(SafetyViolation, match="^TCP speed: 0.6250 m/s"):
        g.filter(b + np.array([0.002, 0, 0, 0, 0, 0]), state(a))  # measured from a again


def test_scale_policy_lands_on_the_cap_and_is_rechecked():
    caps = 0.25 * QD_MAX * PERIOD
    f = xyz_filter(jump_policy="scale", tcp_speed_max=1e9, workspace_radius=100.0, z_max=50.0, floor_z=-50.0)
    q0 = np.array([0.5, 0.0, 0.5, 0.0, 0.0, 0.0])
    d = np.array([0.0, 0.0, 0.0, 4 * caps[3], -2 * caps[4], 0.0])
    out = np.array(f.filter(q0 + d, state(q0)))
    np.testing.assert_allclose(out - q0, d / 4 * (1 - 1e-12), rtol=0, atol=1e-15)
    assert abs(out[3] - q0[3]) <= caps[3] and f.scaled == 1 and f.accepted == 1
    assert np.array_equal(f.last, out)
    # a step within the cap is not scaled
    q1 = out.copy()
    q1[0] += 0.5 * caps[0]
    assert f.filter(q1, state(out)) == tuple(q1) and f.scaled == 1
    # the shortened target still meets the joint limits: pulled back toward ref it can still be outside them
    g = xyz_filter(jump_policy="scale", tcp_speed_max=1e9, workspace_radius=100.0, z_max=50.0, floor_z=-50.0,
                   joint_min=(-1.0,) * 6, joint_max=(1.0,) * 6)
    g.last = np.array([0.5, 0.0, 0.5, 0.0, 0.0, 1.2])  # a reference already past the limit
    with pytest.raises(SafetyViolation, match="^joint limit: joint 5 target 1.1"):
        g.filter([0.5, 0.0, 0.5, 0.0, 0.0, 0.95], state(q0))
    assert g.scaled == 1


def test_workspace_floor_ceiling_radius_exact_edges():
    f = xyz_filter(floor_z=-0.25, floor_clearance=0.125, z_max=1.5, workspace_radius=1.75)
    f.check_target([0.0, 0.0, -0.125, 0, 0, 0])  # exactly floor_z + floor_clearance
    f.check_target([0.0, 0.0, 1.5, 0, 0, 0])  # exactly z_max
    f.check_target([1.75, 0.0, 0.0, 0, 0, 0])  # exactly the radius
    f.check_target([0.0, -1.75, 0.0, 0, 0, 0])
    _raises_exactly(SafetyViolation, "workspace: TCP z -0.1251 m below the floor limit -0.1250 m (floor_z + "
                    "floor_clearance)", f.check_target, [0.0, 0.0, -0.1251, 0, 0, 0])
    _raises_exactly(SafetyViolation, "workspace: TCP z 1.5001 m above z_max 1.5000 m", f.check_target,
                    [0.0, 0.0, 1.5001, 0, 0, 0])
    _raises_exactly(SafetyViolation, "workspace: TCP 1.7501 m from the base, beyond workspace_radius 1.7500 m",
                    f.check_target, [0.0, 1.7501, 0.0, 0, 0, 0])
    with pytest.raises(SafetyViolation, match="workspace_radius"):  # the radius is 3D: z counts
        f.check_target([1.1, 1.1, 1.0, 0, 0, 0])
    assert f.rejected == 3 + 1


def test_workspace_non_finite_tcp_rejected():
    for bad in (float("nan"), float("inf"), -float("inf")):
        for axis in range(3):
            p = [0.5, 0.0, 0.5]
            p[axis] = bad
            f = SafetyFilter(SafetyConfig(), PERIOD, fk=lambda q, p=p: _fk_xyz(p))
            _raises_exactly(SafetyViolation, "workspace: TCP position is not finite", f.check_target, Q0)


def test_workspace_checked_in_filter():
    f = xyz_filter(z_max=1.0, tcp_speed_max=1e9)
    q0 = np.array([0.5, 0.0, 0.999, 0, 0, 0])
    with pytest.raises(SafetyViolation, match="above z_max"):
        f.filter(q0 + np.array([0, 0, 0.002, 0, 0, 0]), state(q0))
    assert f.last is None


def test_tcp_speed_exact_boundary_and_message():
    f = xyz_filter(tcp_speed_max=0.5, speed_fraction=1.0)
    q0 = np.array([0.5, 0.0, 0.5, 0, 0, 0])
    q1 = q0 + np.array([0.004, 0, 0, 0, 0, 0])  # 4 mm in 8 ms = exactly 0.5 m/s
    f.filter(q1, state(q0))
    q2 = q1 + np.array([0.004 * (1 + 3e-9), 0, 0, 0, 0, 0])
    with pytest.raises(SafetyViolation, match=r"^TCP speed: 0.5000 m/s exceeds tcp_speed_max 0.5000 m/s$"):
        f.filter(q2, state(q1))
    # the speed is measured between the last accepted command and this one (the state is ignored)
    q3 = q1 + np.array([0.0, 0.003, 0, 0, 0, 0])
    f.filter(q3, state(q0))
    g = xyz_filter(tcp_speed_max=0.5, speed_fraction=1.0)
    _raises_exactly(SafetyViolation, "TCP speed: 0.7500 m/s exceeds tcp_speed_max 0.5000 m/s", g.filter,
                    q0 + np.array([0.0, 0.0, 0.006, 0, 0, 0]), state(q0))


def test_garbage_messages_exact():
    f = make()
    _raises_exactly(SafetyViolation, "joint command must have 6 values, got 7", f.filter, [0.0] * 7, state())
    _raises_exactly(SafetyViolation, "joint command is not numeric: 'abc'", f.check_target, "abc")
    _raises_exactly(SafetyViolation, "joint command is not numeric: ['x', 1]", f.check_target, ["x", 1])
    _raises_exactly(SafetyViolation, "joint command is not finite (NaN/inf): [0.0, 0.0, 0.0, 0.0, 0.0, nan]",
                    f.check_target, [0.0] * 5 + [float("nan")])
    assert f.rejected == 4
    assert f.check_target(np.array([Q0])).shape == (6,)  # a (1, 6) row is flattened
    assert f.accepted == 0 and f.last is None  # static checks accept nothing


def test_filter_returns_plain_floats_and_counts():
    f = make()
    q = np.array(Q0) + 1e-4
    out = f.filter(q, state())
    assert type(out) is tuple and all(type(x) is float for x in out)
    f.filter(q, state())
    assert f.accepted == 2 and f.rejected == 0
    np.testing.assert_allclose(f._last_p, ur10.fk(q)[:3, 3], atol=1e-12)


def test_is_loopback_forms():
    for h in ("LOCALHOST", " localhost ", "localhost.localdomain", "ip6-localhost", "[::1]", " 127.1.2.3 ",
              "127.255.255.254"):
        assert is_loopback(h), h
    for h in ("128.0.0.1", "::2", "localhost2", "", "[]"):
        assert not is_loopback(h), h


def test_address_arming_needs_exactly_true():
    for armed in (1, "yes", None, False):
        with pytest.raises(NotArmed) as e:
            check_address_armed("192.168.1.10", armed)
        assert str(e.value) == ("host '192.168.1.10' is not a loopback address: connecting to a real robot moves it; "
                                "pass armed=True (command line: --armed) after checking the cell is clear")
    for bad in (None, 12, "   "):
        _raises_exactly(ValueError, f"host must be a non-empty address, got {bad!r}", check_address_armed, bad, True)


def test_no_finite_reference_is_rejected_not_waved_through():
    """With target_q unusable and q NaN, the jump and TCP-speed checks compared against NaN and passed anything."""
    f = make()
    far = np.array(Q0)
    far[0] += 0.5  # 60 caps away from anything
    bad = RobotState(0.0, (float("nan"),) * 6, (0.0,) * 6, (float("nan"),) * 6, (0.0,) * 6)
    _raises_exactly(SafetyViolation, "jump: no finite reference position (the robot's target_q and q are not 6 finite "
                    "numbers: q = [nan, nan, nan, nan, nan, nan])", f.filter, far, bad)
    unknown = RobotState(0.0, (None,) * 6, (0.0,) * 6, (None,) * 6, (0.0,) * 6)  # a backend that knows nothing
    with pytest.raises(SafetyViolation, match="^jump: no finite reference position"):
        f.filter(far, unknown)
    short = RobotState(0.0, (0.0,) * 5, (0.0,) * 6, (0.0,) * 5, (0.0,) * 6)
    with pytest.raises(SafetyViolation, match="^jump: no finite reference position"):
        f.filter(far, short)
    assert f.rejected == 3 and f.last is None
    # an unknown target_q (None) with a good q: measured from q
    cap = 0.25 * QD_MAX[0] * PERIOD
    small = np.array(Q0)
    small[0] += 0.9 * cap
    half = RobotState(0.0, tuple(Q0), (0.0,) * 6, (None,) * 6, (0.0,) * 6)
    assert make().filter(small, half) == tuple(small)
    with pytest.raises(SafetyViolation, match="^jump"):
        make().filter(small + np.array([0.2 * cap, 0, 0, 0, 0, 0]), half)


def test_limits_at_exactly_the_rounding_allowance():
    """period 1 s and caps of 1 rad/s / 1 m/s: the allowance 1 + 1e-9 itself is accepted, exactly."""
    ws = dict(workspace_radius=100.0, z_max=50.0, floor_z=-50.0)
    f = SafetyFilter(SafetyConfig(**WIDE, **ws, speed_fraction=1.0, joint_speed_max=(1.0,) * 6,
                                  tcp_speed_max=10.0), 1.0, fk=_fk_xyz)
    q0 = np.zeros(6)
    edge = np.array([0, 0, 0, 1.0 + 1e-9, 0, 0])
    assert f.filter(edge, state(q0)) == tuple(edge)
    g = SafetyFilter(SafetyConfig(**WIDE, **ws, speed_fraction=1.0, joint_speed_max=(10.0,) * 6,
                                  tcp_speed_max=1.0), 1.0, fk=_fk_xyz)
    g.filter(np.array([1.0 + 1e-9, 0, 0, 0, 0, 0]), state(q0))  # TCP speed exactly 1 + 1e-9 m/s
    w = HostWatchdog(0.25)
    w.feed(0.0)
    assert not w.expired(0.25 + 1e-12)  # exactly timeout + the allowance: not yet


def test_jump_message_names_the_worst_ratio_not_the_largest_step():
    f = make(tcp_speed_max=10.0)
    caps = 0.25 * QD_MAX * PERIOD  # joint 0's cap (120 deg/s) is smaller than joint 3's (180 deg/s)
    q = np.array(Q0)
    q[0] += 1.5 * caps[0]
    q[3] += 1.2 * caps[3]  # a larger step, a smaller ratio
    with pytest.raises(SafetyViolation, match="^jump: joint 0 would move"):
        f.filter(q, state())


def test_scaled_counts_every_period_and_flags_reset():
    f = make(jump_policy="scale", tcp_speed_max=10.0)
    caps = 0.25 * QD_MAX * PERIOD
    q = np.array(Q0)
    for k in range(3):
        out = f.filter(q + np.array([3 * caps[0], 0, 0, 0, 0, 0]), state(q))
        q = np.array(out)
    assert f.scaled == 3 and f.accepted == 3
    w = HostWatchdog(0.1)
    w.feed(0.0)
    w.poll(1.0, lambda: None)
    with pytest.raises(WatchdogTripped):
        w.raise_if_tripped()
    assert w.tripped is False
    assert not is_loopback("localhostX") and not is_loopback("X127.0.0.1")


def test_scale_policy_shortens_a_step_to_the_tcp_cap_along_its_direction():
    """jump_policy "scale": a step within the joint caps that moves tool0 faster than tcp_speed_max (a host that
    missed a period, catching up) is shortened along the same joint-space direction until tool0 moves at the cap,
    counted once; "reject" refuses the same command."""
    q = np.array(Q0)
    d = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])  # ~1 m lever: ~1.2 m/s in 8 ms, within the full joint caps
    r = make(tcp_speed_max=0.5, speed_fraction=1.0)
    with pytest.raises(SafetyViolation, match="TCP speed"):
        r.filter(q + d, state())
    f = make(tcp_speed_max=0.5, speed_fraction=1.0, jump_policy="scale")
    out = np.array(f.filter(q + d, state()))
    v = np.linalg.norm(ur10.fk(out)[:3, 3] - ur10.fk(q)[:3, 3]) / PERIOD
    assert 0.5 * (1 - 1e-6) <= v <= 0.5 * (1 + 1e-9)
    step = out - q
    np.testing.assert_allclose(step / np.linalg.norm(step), d / np.linalg.norm(d), atol=1e-12)
    assert 0.3 < step[0] / d[0] < 0.6 and f.scaled == 1
    # a step over both caps: shortened to the joint cap first, then to tool0's; one scaled period
    g = make(tcp_speed_max=0.5, speed_fraction=0.25, jump_policy="scale")
    out = np.array(g.filter(q + 4 * d, state()))
    v = np.linalg.norm(ur10.fk(out)[:3, 3] - ur10.fk(q)[:3, 3]) / PERIOD
    assert v <= 0.5 * (1 + 1e-9) and g.scaled == 1
    assert abs(out[0] - q[0]) <= 0.25 * QD_MAX[0] * PERIOD * (1 + 1e-9)


def test_scale_policy_tcp_step_on_a_linear_tool_lands_on_the_cap():
    f = xyz_filter(jump_policy="scale", tcp_speed_max=1.0, workspace_radius=100.0, z_max=50.0, floor_z=-50.0,
                   speed_fraction=1.0)
    q0 = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0])
    f.filter(q0, state(q0))
    out = np.array(f.filter(q0 + np.array([0.006, 0.008, 0.0, 0.0, 0.0, 0.0]), state(q0)))  # 10 mm: 1.25 m/s
    assert np.linalg.norm(out[:3] - q0[:3]) / PERIOD == pytest.approx(1.0, rel=1e-8)
    np.testing.assert_allclose((out - q0)[:2] / np.linalg.norm((out - q0)[:2]), [0.6, 0.8], atol=1e-12)
    assert f.scaled == 1
