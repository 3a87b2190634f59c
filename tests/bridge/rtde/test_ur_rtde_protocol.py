"""bridge.rtde.ur_rtde_protocol.UrRtdeControlProtocol: ur_rtde's control script through the registers, on an
emulator ticked by hand (KinematicArm: deterministic). Commands as ur_rtde's RTDEControlInterface writes them:
input_int_register_0 = command, input_double_register_0.. its arguments; output_int_register_0 answers."""
import logging

import numpy as np
import pytest

from bridge.rtde.emulator import UrEmulator
from bridge.rtde.motion import MotionMode
from bridge.rtde.ur_rtde_protocol import UrRtdeControlProtocol
from rtde_fixtures import UR10_HOME, KinematicArm, loopback_host
from twin.model import ur10
from twin.robot.interfaces import RuntimeState

SCRIPT = "def rtde_control():\n  global reg_offset_int = 0\n  rtde_cmd()\nend\n"
P = UrRtdeControlProtocol


@pytest.fixture
def emu():
    e = UrEmulator(KinematicArm(), host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0,
                   controller_version="3.15", start=False)
    e.load_script(SCRIPT)
    assert isinstance(e.script_protocol, UrRtdeControlProtocol) and e.runtime_state == RuntimeState.PLAYING
    yield e
    e.close()


def _command(e, cmd, doubles=(), ints=()):
    values = {"input_int_register_0": cmd}
    values.update({f"input_double_register_{j}": float(v) for j, v in enumerate(doubles)})
    values.update({f"input_int_register_{1 + j}": int(v) for j, v in enumerate(ints)})
    e.write_inputs(values)


def _answer(e):
    return e.read_output("output_int_register_0")


def _tick_until(e, pred, limit=2000):
    for n in range(1, limit + 1):
        e.tick()
        if pred():
            return n
    raise AssertionError("condition not reached")


def test_ur_rtde_protocol_register_offset_is_read_from_the_script():
    e = UrEmulator(KinematicArm(), host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0, start=False)
    try:
        assert UrRtdeControlProtocol(e, "global reg_offset_int = 24\n rtde_cmd()").off == 24
        assert UrRtdeControlProtocol(e, "rtde_cmd()").off == 0
        assert UrRtdeControlProtocol.matches("def rtde_control():\n rtde_cmd()\nend")
        assert not UrRtdeControlProtocol.matches("def other():\nend")
    finally:
        e.close()


def test_ready_at_start_then_a_blocking_movej_answers_done_when_settled(emu):
    emu.tick()
    assert _answer(emu) == P.READY
    goal = np.array(UR10_HOME) + [0.2, -0.1, 0.1, 0.0, 0.0, 0.0]
    _command(emu, P.MOVEJ, (*goal, 1.0, 2.0), ints=(0,))  # int 1 = 0: blocking (not async)
    emu.tick()
    assert emu.motion.mode is MotionMode.MOVEJ and emu.script_protocol.busy
    _tick_until(emu, lambda: _answer(emu) == P.DONE)
    # done only once the profile ended and the arm sits on it
    assert emu.motion.mode is MotionMode.HOLD and np.allclose(emu.motion.q, goal)
    assert np.max(np.abs(np.array(emu.actual_q) - goal)) <= P.SETTLE_TOL
    for _ in range(5):  # "done" until the client writes command 0
        emu.tick()
        assert _answer(emu) == P.DONE
    _command(emu, 0)
    emu.tick()
    assert _answer(emu) == P.READY and not emu.script_protocol.executing


def test_movel_fk_moves_the_tool_to_the_forward_kinematics_of_the_joints(emu):
    goal_q = np.array(UR10_HOME) + [0.1, 0.05, -0.05, 0.0, 0.0, 0.0]
    _command(emu, P.MOVEL_FK, (*goal_q, 0.2, 1.0), ints=(0,))
    emu.tick()
    assert emu.motion.mode is MotionMode.MOVEL
    _tick_until(emu, lambda: _answer(emu) == P.DONE)
    assert np.allclose(ur10.fk(emu.motion.q), ur10.fk(goal_q), atol=1e-9)


def test_speedj_is_realtime_and_stopj_ramps_down(emu):
    _command(emu, P.SPEEDJ, (0.3, 0, 0, 0, 0, 0, 2.0))
    for _ in range(30):  # applied every period while the register says so, answering ready
        emu.tick()
        assert _answer(emu) == P.READY
    assert emu.motion.mode is MotionMode.SPEEDJ and emu.motion.qd[0] == pytest.approx(0.3)
    _command(emu, P.STOPJ, (3.0,))
    emu.tick()
    assert emu.motion.mode is MotionMode.STOP and _answer(emu) == P.DONE
    _tick_until(emu, lambda: emu.motion.mode is MotionMode.HOLD)
    assert np.all(emu.motion.qd == 0.0)


def test_servol_to_an_unreachable_pose_is_ignored_and_the_script_runs_on(emu, caplog):
    x, y, z, rx, ry, rz = ur10.tcp_pose(UR10_HOME)
    with caplog.at_level(logging.WARNING):
        _command(emu, P.SERVOL, (x, y, z + 5.0, rx, ry, rz, 0.0, 0.0, 0.008, 0.1, 300.0))
        emu.tick()
    assert "servoL target unreachable" in caplog.text
    assert emu.runtime_state == RuntimeState.PLAYING and emu.motion.mode is MotionMode.HOLD
    # a reachable one is servoed through ServoJ with the clamped lookahead / gain
    _command(emu, P.SERVOL, (x, y, z + 0.01, rx, ry, rz, 0.0, 0.0, 0.008, 0.5, 300.0))
    emu.tick()
    assert emu.motion.mode is MotionMode.SERVOJ and emu.motion.servo_params == (0.2, 300.0)


def test_a_failing_command_is_a_runtime_exception_that_ends_the_script(emu, caplog):
    x, y, z, rx, ry, rz = ur10.tcp_pose(UR10_HOME)
    with caplog.at_level(logging.ERROR):
        _command(emu, P.MOVEJ_IK, (x, y, z + 5.0, rx, ry, rz, 1.0, 1.0), ints=(0,))
        emu.tick()
    assert "moveJ_IK: no inverse kinematics solution" in caplog.text
    assert emu.runtime_state == RuntimeState.STOPPED and emu.script_protocol is None


def test_servoj_with_nan_is_a_runtime_exception_and_the_arm_stops(emu):
    _command(emu, P.SERVOJ, (*[float("nan")] * 6, 0.0, 0.0, 0.008, 0.1, 300.0))
    emu.tick()
    assert emu.runtime_state == RuntimeState.STOPPED and emu.script_protocol is None
    assert np.allclose(emu.motion.q, UR10_HOME)


def test_stop_script_ends_the_program_and_set_watchdog_arms_the_controllers(emu):
    _command(emu, P.SET_WATCHDOG, (20.0,))
    emu.tick()
    wd = emu.watchdogs["input_int_register_0"]
    assert wd.min_frequency == 20.0 and wd.action == "stop" and emu.script_protocol.watchdog_hz == 20.0
    _command(emu, 0)
    emu.tick()
    _command(emu, P.STOP_SCRIPT)
    emu.tick()
    assert emu.runtime_state == RuntimeState.STOPPED and emu.script_protocol is None and not emu.watchdogs


def test_a_command_that_is_not_emulated_answers_done_once_logged_once(emu, caplog):
    with caplog.at_level(logging.WARNING):
        for _ in range(3):
            _command(emu, 7)  # not a command the emulator implements
            emu.tick()
            assert _answer(emu) == P.DONE
            _command(emu, 0)
            emu.tick()
    assert caplog.text.count("ur_rtde command 7 is not emulated") == 1
    assert emu.runtime_state == RuntimeState.PLAYING and np.allclose(emu.motion.q, UR10_HOME)
