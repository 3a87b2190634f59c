"""The emulated UR controller's state machine: power and brakes, safety stops, and the program's runtime state.

Why a module of its own: which transitions a UR controller allows (power on -> IDLE, brake release -> RUNNING,
a protective stop cleared only by the dashboard's "unlock protective stop", an emergency stop that leaves the
arm powered off after its release, a program that only plays while the robot can run) is a contract the host
relies on, and it is pure logic: no sockets, no threads, no motion. bridge.rtde.emulator.UrEmulator holds one
`ControllerState`, serialises every call with its lock, and does what a transition implies for the rest of
the controller (stop the motion, end the script); the dashboard's replies and the RTDE status fields
(robot_mode, safety_mode, runtime_state and their bit fields) are read from here.

The modes are twin.robot.interfaces' enums (RobotMode, SafetyMode, RuntimeState: the values RTDE publishes).
"""
from __future__ import annotations

from twin.robot.interfaces import RobotMode, RuntimeState, SafetyMode

#: RTDE joint_mode of a joint that runs / is powered off (UR's JOINT_RUNNING_MODE / JOINT_POWER_OFF_MODE)
JOINT_MODE_RUNNING = 253
JOINT_MODE_POWER_OFF = 236

#: robot_status_bits: bit 0 power on, bit 1 program running
ROBOT_STATUS_POWER_ON = 1 << 0
ROBOT_STATUS_PROGRAM_RUNNING = 1 << 1
#: safety_status_bits: bit 0 normal mode, bit 2 protective stop, bits 6 / 7 emergency stop (system / robot)
SAFETY_STATUS_NORMAL = 1 << 0
SAFETY_STATUS_PROTECTIVE_STOP = 1 << 2
SAFETY_STATUS_EMERGENCY_STOP = (1 << 6) | (1 << 7)

_POWERED = frozenset({RobotMode.POWER_ON, RobotMode.IDLE, RobotMode.RUNNING, RobotMode.BACKDRIVE})


class ControllerState:
    """Robot mode, safety mode, runtime state and the two stop latches of one emulated controller.

    Starts RUNNING (powered, brakes released), safety NORMAL, no program playing: the state a host finds a
    controller in after the operator has started it. Not thread-safe: the owner serialises the calls.

    Transitions (each method returns whether it changed anything where a caller needs to know):
        power_on        POWER_OFF / POWER_ON -> IDLE (not while the emergency stop is pressed)
        power_off       -> POWER_OFF (the owner stops the program)
        release_brakes  IDLE -> RUNNING (not while the emergency stop is pressed)
        trip_protective_stop / unlock_protective_stop   the protective-stop latch, safety PROTECTIVE_STOP <-> NORMAL
        press_emergency_stop / release_emergency_stop   the e-stop latch; pressing powers the arm off, releasing
                                                        leaves it off (power_on + release_brakes again)
        start_program / play / pause / stop_program     runtime_state PLAYING / PAUSED / STOPPED
    """

    def __init__(self) -> None:
        self.robot_mode: RobotMode = RobotMode.RUNNING
        self.safety_mode: SafetyMode = SafetyMode.NORMAL
        self.runtime_state: RuntimeState = RuntimeState.STOPPED
        self.protective_stop = False
        self.emergency_stop = False
        self.loaded_program = ""  # the dashboard's "load <program>"

    # ---- what the state allows -----------------------------------------------------------------------------
    @property
    def can_run(self) -> bool:
        """The arm may move: RUNNING and no stop latched."""
        return self.robot_mode is RobotMode.RUNNING and not self.protective_stop and not self.emergency_stop

    @property
    def powered(self) -> bool:
        return self.robot_mode in _POWERED

    @property
    def playing(self) -> bool:
        return self.runtime_state is RuntimeState.PLAYING

    # ---- power and brakes ----------------------------------------------------------------------------------
    def power_on(self) -> bool:
        if self.emergency_stop or self.robot_mode not in (RobotMode.POWER_OFF, RobotMode.POWER_ON):
            return False
        self.robot_mode = RobotMode.IDLE
        return True

    def power_off(self) -> None:
        self.robot_mode = RobotMode.POWER_OFF

    def release_brakes(self) -> bool:
        if self.emergency_stop or self.robot_mode is not RobotMode.IDLE:
            return False
        self.robot_mode = RobotMode.RUNNING
        return True

    # ---- safety stops --------------------------------------------------------------------------------------
    def trip_protective_stop(self) -> None:
        self.protective_stop = True
        self.safety_mode = SafetyMode.PROTECTIVE_STOP

    def unlock_protective_stop(self) -> bool:
        """False when there is no protective stop to unlock."""
        if not self.protective_stop:
            return False
        self.protective_stop = False
        if not self.emergency_stop:
            self.safety_mode = SafetyMode.NORMAL
        return True

    def press_emergency_stop(self) -> None:
        self.emergency_stop = True
        self.safety_mode = SafetyMode.ROBOT_EMERGENCY_STOP
        self.robot_mode = RobotMode.POWER_OFF

    def release_emergency_stop(self) -> None:
        """The e-stop button released: safety back to NORMAL, or to PROTECTIVE_STOP while that is latched (it is
        still cleared only by unlock_protective_stop); the arm stays powered off until power_on."""
        self.emergency_stop = False
        self.safety_mode = SafetyMode.PROTECTIVE_STOP if self.protective_stop else SafetyMode.NORMAL

    # ---- the program ---------------------------------------------------------------------------------------
    def load_program(self, program: str) -> bool:
        if not program:
            return False
        self.loaded_program = program
        return True

    def start_program(self) -> bool:
        """A script starts playing (uploaded on the script port): only while the robot can run."""
        if not self.can_run:
            return False
        self.runtime_state = RuntimeState.PLAYING
        return True

    def play(self) -> bool:
        """The dashboard's play: resume a paused program, or start the loaded one; False if neither can run."""
        if not self.can_run:
            return False
        if self.runtime_state is RuntimeState.PAUSED:
            self.runtime_state = RuntimeState.PLAYING
            return True
        if not self.loaded_program:
            return False
        self.runtime_state = RuntimeState.PLAYING
        return True

    def pause(self) -> bool:
        """Pause a playing program (the dashboard's pause, an RTDE watchdog's "pause"); False if none plays."""
        if self.runtime_state is not RuntimeState.PLAYING:
            return False
        self.runtime_state = RuntimeState.PAUSED
        return True

    def stop_program(self) -> None:
        self.runtime_state = RuntimeState.STOPPED

    # ---- what the controller publishes ---------------------------------------------------------------------
    @property
    def robot_status_bits(self) -> int:
        return (ROBOT_STATUS_POWER_ON if self.powered else 0) | (ROBOT_STATUS_PROGRAM_RUNNING if self.playing else 0)

    @property
    def safety_status_bits(self) -> int:
        bits = SAFETY_STATUS_NORMAL if self.safety_mode is SafetyMode.NORMAL else 0
        if self.protective_stop:
            bits |= SAFETY_STATUS_PROTECTIVE_STOP
        if self.emergency_stop:
            bits |= SAFETY_STATUS_EMERGENCY_STOP
        return bits

    @property
    def joint_mode(self) -> int:
        return JOINT_MODE_RUNNING if self.powered else JOINT_MODE_POWER_OFF

    def status_outputs(self) -> dict[str, object]:
        """The RTDE output fields this state sets (ints, as RTDE packs them)."""
        return {
            "robot_mode": int(self.robot_mode),
            "safety_mode": int(self.safety_mode),
            "safety_status": int(self.safety_mode),
            "runtime_state": int(self.runtime_state),
            "robot_status_bits": self.robot_status_bits,
            "safety_status_bits": self.safety_status_bits,
            "joint_mode": (self.joint_mode,) * 6,
            "speed_scaling": 1.0 if self.can_run else 0.0,
        }

    def program_state(self) -> str:
        """The dashboard's programState word: PLAYING, PAUSED or STOPPED."""
        return {RuntimeState.PLAYING: "PLAYING", RuntimeState.PAUSED: "PAUSED"}.get(self.runtime_state, "STOPPED")


__all__ = [
    "ControllerState",
    "JOINT_MODE_POWER_OFF",
    "JOINT_MODE_RUNNING",
    "ROBOT_STATUS_POWER_ON",
    "ROBOT_STATUS_PROGRAM_RUNNING",
    "SAFETY_STATUS_EMERGENCY_STOP",
    "SAFETY_STATUS_NORMAL",
    "SAFETY_STATUS_PROTECTIVE_STOP",
]
