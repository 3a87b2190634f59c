"""ur_rtde's control script (RTDEControlInterface), as the emulated controller plays it through the registers.

Why a module of its own: it is one register protocol (bridge.rtde.protocols.RegisterProtocol) among others --
bridge.rtde.script.RockwalkScriptProtocol plays the project's own program the same way -- and it depends only on
the emulator's interface (motion, outputs, watchdogs, messages), not on its sockets. The emulator offers it last
in line (after the protocols passed to UrEmulator), so ur_rtde clients work against the emulator out of the box.

Kinematics for moveJ_IK / moveL_FK / servoL: twin.model.ur10 (docs/sources.md s5).
"""
from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from bridge.rtde import codec
from bridge.rtde.motion import PROGRAM_STOP_DECEL
from bridge.rtde.protocols import RegisterProtocol, WatchdogAction
from twin.model import ur10
from twin.robot.servo_model import GAIN_RANGE, LOOKAHEAD_RANGE

if TYPE_CHECKING:
    from bridge.rtde.emulator import UrEmulator


class UrRtdeControlProtocol(RegisterProtocol):
    """ur_rtde RTDEControlInterface's control script, as seen through the registers.

    input_int_register_<off+0> = command, input_double_register_<off+0..> its arguments; output_int_register_
    <off+0> = 1 ready / 2 done. Realtime commands (servoJ, speedJ, ...) are applied every period and answer
    "ready"; a regular command runs once (blocking moves until they finish) and answers "done" until the
    client writes command 0; STOP_SCRIPT (255) ends the script. off = 0, or 24 with use_upper_range_registers.
    """

    name = "ur_rtde RTDEControlInterface"
    MOVEJ, MOVEJ_IK, MOVEL, MOVEL_FK = 1, 2, 3, 4
    SPEEDJ, SPEEDL, SERVOJ = 9, 10, 11
    SPEED_STOP, SERVO_STOP, SERVOL = 15, 16, 24
    STOPL, STOPJ, SET_WATCHDOG = 33, 34, 35
    STOP_SCRIPT = 255
    REALTIME = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
    SETTLE_TOL = 1e-3  # rad: a blocking move is done when its profile ended and every joint is this close
    SETTLE_TIMEOUT = 1.0  # s after the profile, done regardless (reported in the log)
    READY, DONE = 1, 2  # output_int_register_<off+0>

    @classmethod
    def matches(cls, script: str) -> bool:
        return "rtde_cmd()" in script or "RTDE Control Script" in script

    def __init__(self, emu: "UrEmulator", script: str):
        super().__init__(emu, script)
        m = re.search(r"reg_offset_int\s*=\s*(\d+)", script)
        self.off = int(m.group(1)) if m else 0
        self.executing = False  # a regular command ran and answers "done" until the client writes command 0
        self.busy = False  # the script is blocked inside a movej/movel
        self._settle_t = 0.0  # s since a blocking move's profile ended
        self.watchdog_hz = 0.0  # the last setWatchdog frequency
        self._last_cmd: int | None = None  # the command register's previous value (logged on change)
        self._warned: set[int] = set()  # commands already reported as not emulated (each logged once)
        self._warned_servo = False  # servo lookahead/gain clamping already reported

    def _i(self, inputs, k: int) -> int:
        return int(inputs[f"input_int_register_{self.off + k}"])

    def _d(self, inputs, k: int) -> float:
        return float(inputs[f"input_double_register_{self.off + k}"])

    def _dv(self, inputs, k: int, n: int = 6) -> list[float]:
        return [self._d(inputs, k + j) for j in range(n)]

    def _signal(self, v: int) -> None:
        self.emu.write_output(f"output_int_register_{self.off}", v)

    def on_start(self) -> None:
        self._signal(self.READY)

    def on_period(self, inputs: Mapping[str, Any], updated: frozenset[str] = frozenset()) -> None:
        motion = self.emu.motion
        if self.busy:  # the script is blocked inside movej/movel
            if motion.moving_to_goal:
                return
            err = float(np.max(np.abs(np.asarray(self.emu.actual_q) - motion.q)))
            self._settle_t += self.emu.period
            if err > self.SETTLE_TOL and self._settle_t < self.SETTLE_TIMEOUT:
                return
            if err > self.SETTLE_TOL:
                self.emu.log.warning("move done with the arm still %.4f rad from its setpoint", err)
            self.busy = False
            self._signal(self.DONE)
            return
        cmd = self._i(inputs, 0)
        if cmd != self._last_cmd:
            self._last_cmd = cmd
            self.emu.log.debug("ur_rtde protocol: command register = %d", cmd)
        if cmd in self.REALTIME:
            self._realtime(cmd, inputs)
            self._signal(self.READY)
            return
        if cmd == 0:
            self.executing = False
            self._signal(self.READY)
            return
        if self.executing:
            return
        self.executing = True
        if cmd == self.STOP_SCRIPT:
            motion.stop(PROGRAM_STOP_DECEL)
            self.emu.script_ended("received stop script (255)")
            return
        try:
            blocking = self._regular(cmd, inputs)
        except ValueError as exc:  # e.g. an unreachable moveL: the robot would raise a runtime exception
            self.emu.log.error("ur_rtde command %d failed: %s; the script stops", cmd, exc)
            self.emu.text_message(f"runtime exception: {exc}", level=codec.MessageLevel.ERROR)
            self.emu.script_ended(f"command {cmd} failed")
            return
        if blocking:
            self.busy = True
            self._settle_t = 0.0
        else:
            self._signal(self.DONE)

    def _realtime(self, cmd: int, inputs) -> None:
        motion = self.emu.motion
        if cmd == self.SERVOJ:
            motion.servoj(self._dv(inputs, 0), *self._servo_args(inputs))
        elif cmd == self.SPEEDJ:
            motion.speedj(self._dv(inputs, 0), self._d(inputs, 6))
        elif cmd == self.SERVOL:
            try:
                q = ur10.ik_nearest(ur10.pose_to_matrix(*self._dv(inputs, 0)), motion.q)
            except ValueError:  # unreachable (or not a finite pose)
                self.emu.log.warning("servoL target unreachable: ignored")
                return
            motion.servoj(q, *self._servo_args(inputs))
        elif cmd not in self._warned:
            self._warned.add(cmd)
            self.emu.log.warning("ur_rtde realtime command %d is not emulated (ignored)", cmd)

    def _servo_args(self, inputs) -> tuple[float, float]:
        """(lookahead_time, gain) of a servoJ/servoL: input_double_register_<off+9>, <off+10> (8 is the time),
        clamped to the controller's ranges (ur_rtde checks them before sending)."""
        la, g = self._d(inputs, 9), self._d(inputs, 10)
        lo, hi = LOOKAHEAD_RANGE
        la_c = min(max(la, lo), hi) if math.isfinite(la) else 0.1
        lo, hi = GAIN_RANGE
        g_c = min(max(g, lo), hi) if math.isfinite(g) else 300.0
        if (la_c, g_c) != (la, g) and not self._warned_servo:
            self._warned_servo = True
            self.emu.log.warning("servo lookahead/gain %r/%r outside the controller's ranges: clamped", la, g)
        return la_c, g_c

    def _regular(self, cmd: int, inputs) -> bool:
        motion = self.emu.motion
        if cmd == self.MOVEJ:
            motion.movej(self._dv(inputs, 0), self._d(inputs, 6), self._d(inputs, 7))
            return not self._i(inputs, 1)
        if cmd == self.MOVEJ_IK:
            try:
                q = ur10.ik_nearest(ur10.pose_to_matrix(*self._dv(inputs, 0)), motion.q)
            except ValueError as exc:
                raise ValueError(f"moveJ_IK: no inverse kinematics solution ({exc})") from None
            motion.movej(q, self._d(inputs, 6), self._d(inputs, 7))
            return not self._i(inputs, 1)
        if cmd == self.MOVEL:
            motion.movel(self._dv(inputs, 0), self._d(inputs, 6), self._d(inputs, 7))
            return not self._i(inputs, 1)
        if cmd == self.MOVEL_FK:
            pose = ur10.tcp_pose(self._dv(inputs, 0))
            motion.movel(pose, self._d(inputs, 6), self._d(inputs, 7))
            return not self._i(inputs, 1)
        if cmd in (self.SPEED_STOP, self.SERVO_STOP, self.STOPJ, self.STOPL):
            decel = self._d(inputs, 0)
            motion.stop(decel if decel > 0 else PROGRAM_STOP_DECEL)
            return False
        if cmd == self.SET_WATCHDOG:
            # ur_rtde's script: rtde_set_watchdog("input_int_register_<off>", read_input_float_reg(0), "stop");
            # every ur_rtde input recipe carries that register, so any command or kickWatchdog() updates it
            self.watchdog_hz = self._d(inputs, 0)
            self.emu.set_watchdog(f"input_int_register_{self.off}", self.watchdog_hz, WatchdogAction.STOP)
            return False
        if cmd not in self._warned:
            self._warned.add(cmd)
            self.emu.log.warning("ur_rtde command %d is not emulated: answered done, nothing moved", cmd)
        return False


__all__ = ["UrRtdeControlProtocol"]
