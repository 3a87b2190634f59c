"""twin.robot.servo_model: the modelled servoj against its closed forms (step response, impulse response, ramp lag V L,
continuous critically damped reference), its limits (speed, acceleration, no overshoot of a fixed target), the
stop ramp, parameters and configuration. (Moved here from the emulator's tests when the law left the emulator;
tests/bridge/test_pybullet_backend.py and tests/bridge/rtde/test_backend.py check that both backends produce its setpoints.)"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from twin.model.ur10 import UR10
from twin.robot.servo_model import (
    SERVO_ACCEL_MAX,
    ServoConfig,
    ServoJ,
    check_servo_parameters,
    servo_lag,
)

Q0 = (0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)
QD_MAX = np.array(UR10.qd_max)
REPO = Path(__file__).resolve().parents[2]


def _servo(T=0.002, lookahead=0.1, gain=300.0, q0=Q0, **kw) -> ServoJ:
    return ServoJ(ServoConfig(lookahead_time=lookahead, gain=gain, period=T, **kw), q0)


def _step_run(step, n, T=0.002, lookahead=0.1, gain=300.0, joint=0, q0=Q0):
    s = _servo(T, lookahead, gain, q0)
    target = np.array(q0, dtype=float)
    target[joint] += step
    qs, qds, qdds = [], [], []
    for _ in range(n):
        q = s.update(target)
        qs.append(q[joint] - q0[joint])
        qds.append(s.qd.copy())
        qdds.append(s.qdd.copy())
    return s, np.array(qs), np.array(qds), np.array(qdds)


def _p(la, g, T):
    L = la + 1.0 / g
    return L / (L + 2.0 * T)


# ---- the linear law ------------------------------------------------------------------------------------------
def test_small_step_is_the_critically_damped_discrete_response():
    # a step small enough that no limit binds: e_k = -step p^k (1 + k (1 - p)), p = L / (L + 2T),
    # L = lookahead + 1/gain: monotone, no overshoot at all
    T, la, g, step = 0.002, 0.1, 300.0, 0.005
    s, qs, qds, qdds = _step_run(step, 600, T, la, g)
    p = _p(la, g, T)
    k = np.arange(1, 601)
    expected = step * (1 - p ** k * (1 + k * (1 - p)))
    assert np.max(np.abs(qs - expected)) < 1e-12
    assert np.all(np.diff(qs) >= 0) and qs.max() <= step  # smooth approach from below
    assert np.max(np.abs(qdds)) < SERVO_ACCEL_MAX  # (did not bind)


def test_impulse_response_is_non_negative_with_unit_sum():
    """h_k = k (1 - p)^2 p^(k-1): the setpoint is a weighted mean of past targets, so two streams that differ by
    at most D give setpoints that differ by at most D (the bound tests/bridge/rtde/test_backend.py uses over TCP)."""
    T, la, g = 0.008, 0.1, 300.0
    p = _p(la, g, T)
    s = _servo(T, la, g, q0=(0.0,) * 6)
    eps = 1e-4  # one period of target eps on joint 0, then 0: y_k = eps h_k
    ys = [s.update([eps, 0, 0, 0, 0, 0])[0]]
    ys += [s.update([0.0] * 6)[0] for _ in range(799)]
    k = np.arange(1, 801)
    h = k * (1 - p) ** 2 * p ** (k - 1)
    np.testing.assert_allclose(np.array(ys) / eps, h, rtol=0, atol=1e-9)
    assert np.all(h >= 0) and h.sum() == pytest.approx(1.0, abs=1e-12)


def test_ramp_lag_is_lookahead_plus_one_over_gain():
    T = 0.008
    for la, g in ((0.03, 2000.0), (0.1, 300.0), (0.2, 100.0)):
        s = _servo(T, la, g)
        V = 0.2  # rad/s on the base
        tgt = np.array(Q0)
        for k in range(1, 1500):
            tgt[0] = Q0[0] + V * k * T
            s.update(tgt)
        assert tgt[0] - s.q[0] == pytest.approx(V * servo_lag(la, g), rel=1e-6)
        assert s.qd[0] == pytest.approx(V, rel=1e-6)
        assert s.lag == pytest.approx(la + 1 / g)


def _time_to(qs, frac, step, T):
    return (np.argmax(qs >= frac * step) + 1) * T


def test_step_faster_with_smaller_lookahead_and_higher_gain_no_overshoot():
    T, step = 0.008, 0.3
    t90 = {}
    for la in (0.03, 0.1, 0.2):
        _, qs, _, _ = _step_run(step, 400, T, la, 300.0)
        t90[la] = _time_to(qs, 0.9, step, T)
        assert qs.max() <= step + 1e-12  # stated bound: a fixed target is never passed (to rounding)
        assert qs[-1] == pytest.approx(step, abs=1e-6)
    assert t90[0.03] < t90[0.1] < t90[0.2]
    # gain: at lookahead 0.1 it changes L = 0.1 + 1/gain by 10 % at most; a 0.05 rad step at 2 ms (no cap binds)
    t90g = [_time_to(_step_run(0.05, 400, 0.002, 0.1, g)[1], 0.9, 0.05, 0.002) for g in (100.0, 300.0, 2000.0)]
    assert t90g[0] > t90g[1] > t90g[2]
    # continuous critically damped reference: t90 = x / omega with (1 + x) e^-x = 0.1 (x = 3.890), omega = 2/L,
    # where the acceleration cap does not bind (0.3 rad at lookahead 0.2: 0.3 omega^2 = 29 rad/s^2 < 40); the
    # discrete filter's pole p = L/(L + 2T) differs from exp(-omega T) by O((T/L)^2): within 2 periods here
    L = 0.2 + 1 / 300.0
    assert t90[0.2] == pytest.approx(3.8897 * L / 2, abs=2 * T)


# ---- limits ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("joint", [0, 3])
def test_large_step_respects_speed_and_acceleration_limits(joint):
    T, step = 0.002, 1.5
    s, qs, qds, qdds = _step_run(step, 2000, T, 0.03, 2000.0, joint=joint)
    assert np.max(np.abs(qds[:, joint])) <= QD_MAX[joint] + 1e-12
    assert np.max(np.abs(qds[:, joint])) == pytest.approx(QD_MAX[joint])  # the speed cap was reached
    assert np.max(np.abs(qdds[:, joint])) <= SERVO_ACCEL_MAX * (1 + 1e-9)
    assert np.max(np.abs(qdds[:, joint])) == pytest.approx(SERVO_ACCEL_MAX)  # and the acceleration cap
    assert qs.max() <= step + 1e-9  # braking at the cap: no overshoot either
    assert qs[-1] == pytest.approx(step, abs=1e-6) and abs(s.qd[joint]) < 1e-6
    others = [j for j in range(6) if j != joint]
    assert np.all(qds[:, others] == 0.0)


def test_configured_caps_are_the_ones_applied():
    s = ServoJ(ServoConfig(period=0.008, lookahead_time=0.03, gain=2000.0, speed_caps=(0.5,) * 6, accel_max=5.0), Q0)
    tgt = np.array(Q0) + 1.0
    qds, qdds = [], []
    for _ in range(500):
        s.update(tgt)
        qds.append(s.qd.copy())
        qdds.append(s.qdd.copy())
    qds, qdds = np.abs(np.array(qds)), np.abs(np.array(qdds))
    assert qds.max() == pytest.approx(0.5) and qds.max() <= 0.5 + 1e-12
    assert qdds.max() == pytest.approx(5.0) and qdds.max() <= 5.0 * (1 + 1e-9)
    np.testing.assert_allclose(s.q, tgt, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(step=st.floats(-3.0, 3.0).filter(lambda x: abs(x) > 1e-6), joint=st.integers(0, 5),
       lookahead=st.floats(0.03, 0.2), gain=st.floats(100.0, 2000.0), T=st.sampled_from([0.002, 0.008]))
def test_any_step_from_rest_limits_hold_and_never_passes_the_target(step, joint, lookahead, gain, T):
    n = int(4.0 / T)
    s, qs, qds, qdds = _step_run(step, n, T, lookahead, gain, joint=joint)
    assert np.max(np.abs(qds[:, joint])) <= QD_MAX[joint] * (1 + 1e-12)
    assert np.max(np.abs(qdds[:, joint])) <= SERVO_ACCEL_MAX * (1 + 1e-9)
    assert np.max(qs * np.sign(step)) <= abs(step) + 1e-9
    assert qs[-1] == pytest.approx(step, abs=1e-6)


def test_moving_target_keeps_the_limits():
    """A target jumping around (noisy stream) can be overshot (it reverses faster than braking allows), but
    speed and acceleration caps hold in every period."""
    rng = np.random.default_rng(3)
    s = _servo(0.002, 0.03, 2000.0)
    prev_qd = s.qd.copy()
    for _ in range(3000):
        s.update(np.array(Q0) + rng.normal(0, 0.3, 6))
        assert np.all(np.abs(s.qd) <= QD_MAX * (1 + 1e-12))
        assert np.all(np.abs(s.qd - prev_qd) <= SERVO_ACCEL_MAX * 0.002 * (1 + 1e-9))
        prev_qd = s.qd.copy()


# ---- stop ramp, state, parameters -----------------------------------------------------------------------------
def test_brake_ramps_the_speed_down_at_decel_then_rests():
    T, decel = 0.008, 4.0
    s = _servo(T)
    v0 = np.array([0.5, -0.3, 0.0, 0.1, 0.0, 0.0])
    s.reset(Q0, v0)
    n = 0
    q_start = s.q.copy()
    while not s.at_rest:
        s.brake(decel)
        n += 1
        assert n < 1000
    # the fastest joint: 0.5 rad/s at 4 rad/s^2 -> ceil(0.5 / 0.032) = 16 periods; distance sum_k max(v0 - k a T, 0) T
    assert n == math.ceil(0.5 / (decel * T))
    for j in range(6):
        m = math.ceil(abs(v0[j]) / (decel * T) - 1e-12)
        dist = sum(max(abs(v0[j]) - k * decel * T, 0.0) for k in range(1, m + 1)) * T
        assert s.q[j] - q_start[j] == pytest.approx(math.copysign(dist, v0[j]) if v0[j] else 0.0, abs=1e-12)
    assert np.all(s.qd == 0.0)
    q_rest = s.q.copy()
    s.brake(decel)  # at rest: stays
    np.testing.assert_array_equal(s.q, q_rest)


def test_parameters_change_mid_stream_keeps_the_state():
    s = _servo(0.008)
    tgt = np.array(Q0)
    for k in range(50):
        tgt[0] += 0.002
        s.update(tgt)
    q, qd = s.q.copy(), s.qd.copy()
    s.set_parameters(0.05, 1000.0)
    assert s.params == (0.05, 1000.0) and s.lag == pytest.approx(0.051)
    np.testing.assert_array_equal(s.q, q)
    np.testing.assert_array_equal(s.qd, qd)
    # the next update is the new filter from that state
    ref = ServoJ(ServoConfig(lookahead_time=0.05, gain=1000.0, period=0.008), q)
    ref.qd = qd.copy()
    np.testing.assert_array_equal(s.update(tgt), ref.update(tgt))


def test_dt_argument_is_the_filter_discretised_for_that_period():
    a = ServoJ(ServoConfig(period=0.008), Q0)
    b = ServoJ(ServoConfig(period=0.002), Q0)
    tgt = np.array(Q0) + 0.01
    for _ in range(100):
        np.testing.assert_array_equal(a.update(tgt, 0.002), b.update(tgt))
    with pytest.raises(ValueError, match="dt"):
        a.update(tgt, 0.0)


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="lookahead_time"):
        check_servo_parameters(0.5, 300.0)
    with pytest.raises(ValueError, match="lookahead_time"):
        check_servo_parameters(float("nan"), 300.0)
    with pytest.raises(ValueError, match="gain"):
        check_servo_parameters(0.1, 5000.0)
    with pytest.raises(ValueError, match="gain"):
        ServoConfig(gain=True)
    with pytest.raises(ValueError, match="period"):
        ServoConfig(period=-0.008)
    with pytest.raises(ValueError, match="accel_max"):
        ServoConfig(accel_max=float("inf"))
    with pytest.raises(ValueError, match="speed_caps"):
        ServoConfig(speed_caps=(1.0, 0.0))
    with pytest.raises(ValueError, match="speed_caps"):
        ServoConfig(speed_caps=3.0)
    s = ServoJ(ServoConfig(), Q0)
    with pytest.raises(ValueError, match="target"):
        s.update([0.0] * 5)
    with pytest.raises(ValueError, match="target"):
        s.update([float("nan")] * 6)
    with pytest.raises(ValueError, match="decel"):
        s.brake(0.0)
    before = s.q.copy()
    with pytest.raises(ValueError, match="lookahead_time"):
        s.set_parameters(1.0, 300.0)
    assert s.params == (0.1, 300.0)  # a refused change changes nothing
    np.testing.assert_array_equal(s.q, before)


def test_config_from_toml(tmp_path):
    f = tmp_path / "servo.toml"
    f.write_text("[servo]\nlookahead_time = 0.05\ngain = 1000\nperiod = 0.002\nspeed_caps = [1, 1, 2, 2, 3, 3]\n")
    c = ServoConfig.from_toml(f)
    assert c == ServoConfig(lookahead_time=0.05, gain=1000.0, period=0.002, speed_caps=(1, 1, 2, 2, 3, 3))
    assert c.lag == pytest.approx(0.051) and c.pole == pytest.approx(0.051 / 0.055)
    f.write_text("[servo]\nlookahed_time = 0.05\n")
    with pytest.raises(ValueError, match="unknown key"):
        ServoConfig.from_toml(f)


def test_module_is_pure():
    code = ("import sys, twin.robot.servo_model; bad = [m for m in sys.modules if m == 'pybullet' or m.startswith('bridge')];"
            " print(bad)")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60,
                         env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
