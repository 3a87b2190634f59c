"""The robot contract (twin.robot.interfaces.Robot), checked the same way on every backend.

`check_robot_contract(robot, faults)` provokes each documented failure in turn -- a safety violation, a move
that times out, a host watchdog trip, a protective stop, a lost link, a closed robot -- and checks that each
raises its documented RobotError subclass, and that nothing but RobotErrors comes out of the calls that fail.
`faults` is how the backend's test provokes the two failures a host cannot cause by itself:
`protective_stop()` and `cut_link()` (PyBulletRobot: its fault injection; RtdeRobot: the emulator child's
protective stop and killing the child). The last step closes the robot.

Used by tests/bridge/test_pybullet_backend.py and tests/bridge/rtde/test_backend.py.
"""
from __future__ import annotations

import inspect
import time
from typing import Callable, Protocol

import numpy as np
import pytest

from twin.robot.interfaces import (
    Clock,
    LinkLost,
    NotRunning,
    ProtectiveStop,
    Robot,
    RobotClosed,
    RobotError,
    RobotTimeout,
    SafetyViolation,
    WatchdogTripped,
)
from twin.robot.streaming import StreamingRobot


class Faults(Protocol):
    def protective_stop(self) -> None: ...

    def cut_link(self) -> None: ...


def failure(call: Callable, *args, **kw) -> RobotError:
    """The RobotError `call(*args, **kw)` raises; the test fails if it raises anything else, or nothing."""
    name = getattr(call, "__name__", repr(call))
    try:
        call(*args, **kw)
    except RobotError as exc:
        return exc
    except BaseException as exc:  # noqa: BLE001 - anything else breaks the contract
        pytest.fail(f"{name} raised {type(exc).__name__} ({exc}), which is not a RobotError")
    pytest.fail(f"{name} did not fail")


def expect(cls, call: Callable, *args, **kw) -> RobotError:
    exc = failure(call, *args, **kw)
    assert isinstance(exc, cls), f"{getattr(call, '__name__', call)} raised {type(exc).__name__} ({exc}), not {cls}"
    return exc


def _until_raises(call: Callable, seconds: float, periods: int) -> None:
    """Call `call()` (a sync) until it raises (the exception propagates): at most `periods` times, `seconds`."""
    deadline = time.monotonic() + seconds
    for _ in range(periods):
        call()
        if time.monotonic() > deadline:
            break
    pytest.fail(f"{call.__name__} never failed")


def check_signature(robot) -> None:
    """servo_j's defaults agree: None (keep the current lookahead_time / gain) in the protocol, the abstract
    base and the backend; the robot has a Clock."""
    assert isinstance(robot, Robot)
    assert isinstance(robot.clock, Clock)
    for fn in (Robot.servo_j, StreamingRobot.servo_j, type(robot).servo_j):
        params = inspect.signature(fn).parameters
        assert params["lookahead_time"].default is None and params["gain"].default is None, fn.__qualname__
        assert params["lookahead_time"].kind is inspect.Parameter.KEYWORD_ONLY


def _hold_stream(robot, periods: int) -> tuple[np.ndarray, float]:
    """Stream the current target for `periods` periods (the arm holds); returns it and the robot's time just
    before the last command. A late package may trip the watchdog on a loaded machine (a WatchdogTripped,
    reported by the next servo_j): then start again, bounded."""
    for _ in range(5):
        try:
            q = np.array(robot.sync().target_q)
            for _ in range(periods):
                t_cmd = robot.clock.now()
                robot.servo_j(q)
                robot.sync()
            return q, t_cmd
        except WatchdogTripped:
            continue
    pytest.fail("could not stream without a watchdog trip on this machine")


def check_robot_contract(robot, faults: Faults, *, seconds: float = 5.0) -> None:
    """Every documented failure raises its RobotError subclass (see the module docstring); closes `robot`."""
    check_signature(robot)
    timeout = robot.filter.config.watchdog_timeout
    bound = int(seconds / robot.period)

    # safety violation: the filter refuses, nothing is sent, the robot goes on
    st = robot.sync()
    q = np.array(st.target_q)
    expect(SafetyViolation, robot.servo_j, [float("nan")] * 6)
    jump = q.copy()
    jump[0] += 10 * robot.filter.max_step[0]
    expect(SafetyViolation, robot.servo_j, jump)
    expect(SafetyViolation, robot.move_j, q + np.array([100.0, 0, 0, 0, 0, 0]))  # beyond the joint limit
    assert robot.sync().can_move

    # a move that cannot finish in time (the arm is stopped)
    goal = q + np.array([0.05, 0, 0, 0, 0, 0])
    expect(RobotTimeout, robot.move_j, goal, timeout=3 * robot.period)

    # host watchdog: streaming, then silence for longer than watchdog_timeout; the next servo_j reports it once
    q, t_cmd = _hold_stream(robot, 10)
    trips = robot.watchdog_trips
    for _ in range(bound):
        robot.sync()
        if robot.watchdog_trips > trips:
            break
    assert robot.watchdog_trips == trips + 1
    assert robot.clock.now() - t_cmd > timeout  # timed on the robot's clock
    expect(WatchdogTripped, robot.servo_j, q)
    robot.servo_j(robot.sync().target_q)  # then it takes commands again

    # protective stop: sync raises it, and so does a command while it lasts
    faults.protective_stop()
    expect(ProtectiveStop, _until_raises, robot.sync, seconds, bound)
    expect((ProtectiveStop, NotRunning), robot.servo_j, q)

    # link lost
    faults.cut_link()
    expect(LinkLost, _until_raises, robot.sync, seconds, bound)
    expect(LinkLost, robot.servo_j, q)

    # closed: every call but stop() and close() raises RobotClosed
    robot.close()
    assert robot.closed
    for call, args in ((robot.sync, ()), (robot.servo_j, (q,)), (robot.move_j, (q,)),
                       (robot.move_l, (st.tcp_pose,))):
        expect(RobotClosed, call, *args)
    assert robot.stop() is None and robot.close() is None
