"""bridge.rtde.controller_state.ControllerState: the emulated controller's transitions, alone (no sockets, no arm)."""
import pytest

from bridge.rtde.controller_state import (
    JOINT_MODE_POWER_OFF,
    JOINT_MODE_RUNNING,
    SAFETY_STATUS_EMERGENCY_STOP,
    SAFETY_STATUS_NORMAL,
    SAFETY_STATUS_PROTECTIVE_STOP,
    ControllerState,
)
from twin.robot.interfaces import RobotMode, RuntimeState, SafetyMode


def _powered_off() -> ControllerState:
    s = ControllerState()
    s.power_off()
    return s


def test_starts_running_normal_stopped_with_enums():
    s = ControllerState()
    assert s.robot_mode is RobotMode.RUNNING and s.safety_mode is SafetyMode.NORMAL
    assert s.runtime_state is RuntimeState.STOPPED
    assert s.can_run and s.powered and not s.playing
    out = s.status_outputs()
    assert out["robot_mode"] == 7 and out["safety_mode"] == 1 and out["runtime_state"] == 1
    assert all(type(out[k]) is int for k in ("robot_mode", "safety_mode", "safety_status", "runtime_state"))
    assert out["robot_status_bits"] == 1 and out["safety_status_bits"] == SAFETY_STATUS_NORMAL
    assert out["joint_mode"] == (JOINT_MODE_RUNNING,) * 6 and out["speed_scaling"] == 1.0


def test_power_on_then_brake_release():
    s = _powered_off()
    assert s.robot_mode is RobotMode.POWER_OFF and not s.powered and not s.can_run
    assert s.status_outputs()["joint_mode"] == (JOINT_MODE_POWER_OFF,) * 6
    assert not s.release_brakes()  # brakes are released from IDLE only
    assert s.robot_mode is RobotMode.POWER_OFF
    assert s.power_on() and s.robot_mode is RobotMode.IDLE and s.powered and not s.can_run
    assert not s.power_on()  # already on: nothing changes
    assert s.robot_mode is RobotMode.IDLE
    assert s.release_brakes() and s.robot_mode is RobotMode.RUNNING and s.can_run
    assert not s.release_brakes() and s.robot_mode is RobotMode.RUNNING


def test_protective_stop_latches_until_the_dashboard_unlocks_it():
    s = ControllerState()
    assert not s.unlock_protective_stop()  # nothing to unlock
    s.trip_protective_stop()
    assert s.safety_mode is SafetyMode.PROTECTIVE_STOP and s.protective_stop and not s.can_run
    assert s.robot_mode is RobotMode.RUNNING  # a protective stop keeps the arm powered
    out = s.status_outputs()
    assert out["safety_status_bits"] == SAFETY_STATUS_PROTECTIVE_STOP and out["speed_scaling"] == 0.0
    assert not s.start_program() and s.runtime_state is RuntimeState.STOPPED
    assert s.unlock_protective_stop()
    assert s.safety_mode is SafetyMode.NORMAL and not s.protective_stop and s.can_run
    assert not s.unlock_protective_stop()


def test_emergency_stop_powers_off_and_release_leaves_it_off():
    s = ControllerState()
    s.press_emergency_stop()
    assert s.emergency_stop and s.safety_mode is SafetyMode.ROBOT_EMERGENCY_STOP
    assert s.robot_mode is RobotMode.POWER_OFF and not s.can_run
    assert s.status_outputs()["safety_status_bits"] == SAFETY_STATUS_EMERGENCY_STOP
    assert not s.power_on() and s.robot_mode is RobotMode.POWER_OFF  # refused while pressed
    s.release_emergency_stop()
    assert not s.emergency_stop and s.safety_mode is SafetyMode.NORMAL
    assert s.robot_mode is RobotMode.POWER_OFF and not s.can_run  # still off
    assert s.power_on() and s.release_brakes() and s.can_run


def test_emergency_stop_release_keeps_a_latched_protective_stop():
    s = ControllerState()
    s.trip_protective_stop()
    s.press_emergency_stop()
    assert s.status_outputs()["safety_status_bits"] == SAFETY_STATUS_PROTECTIVE_STOP | SAFETY_STATUS_EMERGENCY_STOP
    s.release_emergency_stop()
    assert s.safety_mode is SafetyMode.PROTECTIVE_STOP  # not NORMAL: the protective stop is still latched
    assert s.unlock_protective_stop() and s.safety_mode is SafetyMode.NORMAL
    # and the other order: unlocking while the e-stop is pressed keeps the e-stop's safety mode
    s.trip_protective_stop()
    s.press_emergency_stop()
    assert s.unlock_protective_stop() and s.safety_mode is SafetyMode.ROBOT_EMERGENCY_STOP


def test_script_start_pause_play_and_stop():
    s = ControllerState()
    assert s.start_program() and s.playing and s.runtime_state is RuntimeState.PLAYING
    assert s.status_outputs()["robot_status_bits"] == 0b11  # powered, program running
    assert s.program_state() == "PLAYING"
    assert s.pause() and s.runtime_state is RuntimeState.PAUSED and s.program_state() == "PAUSED"
    assert not s.pause()  # only a playing program pauses
    assert s.play() and s.runtime_state is RuntimeState.PLAYING  # resume needs no loaded program
    s.stop_program()
    assert s.runtime_state is RuntimeState.STOPPED and s.program_state() == "STOPPED"
    assert not s.play()  # nothing loaded, nothing paused
    assert not s.load_program("") and s.loaded_program == ""
    assert s.load_program("/programs/x.urp") and s.play() and s.playing


@pytest.mark.parametrize("stop", ["protective", "emergency", "power_off", "idle"])
def test_no_program_starts_or_resumes_unless_the_robot_can_run(stop):
    s = ControllerState()
    s.load_program("/programs/x.urp")
    assert s.start_program() and s.pause()
    if stop == "protective":
        s.trip_protective_stop()
    elif stop == "emergency":
        s.press_emergency_stop()
    elif stop == "power_off":
        s.power_off()
    else:
        s.power_off()
        s.power_on()  # IDLE: powered, brakes on
    assert not s.can_run
    assert not s.play() and s.runtime_state is RuntimeState.PAUSED
    s.stop_program()
    assert not s.start_program() and not s.play() and s.runtime_state is RuntimeState.STOPPED
