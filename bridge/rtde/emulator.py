"""An emulated UR10 controller: RTDE (30004), dashboard (29999) and script upload (30003), backed by a
twin.robot.interfaces.SimulatedArm.

    with UrEmulator(Ur10Arm(...), host="127.0.0.2") as emu:       # serving from construction on
        ...  # ur_rtde or bridge.rtde.client talk to 127.0.0.2

Time: one thread steps the simulation in real time, one controller period at a time (500 Hz for controller
major >= 5, else 125 Hz): read the input registers, let the active register protocol (the emulated UR-side
script) turn them into motion, advance the joint setpoint generator by one period (`MotionGenerator`; its servoj
is twin.robot.servo_model.ServoJ, the same law bridge.pybullet_backend.PyBulletRobot runs), `arm.set_joint_targets`,
`arm.step(period)`, then publish one data package to every started client whose frequency divides the rate.
Every socket the emulator serves is non-blocking on the send side: a client that stops reading is dropped,
it never stalls the simulation.

Register protocols: a `RegisterProtocol` subclass (bridge.rtde.protocols, re-exported here) plays the script a
client uploads on port 30003. The emulator picks the first class in `protocols` whose `matches(script)` is true. `UrRtdeControlProtocol`
plays ur_rtde's RTDEControlInterface script; the project's own servo script (bridge/rtde/script.py, engineer
C2) plugs in the same way: pass its class in `protocols=` (or `register_protocol()`).

Faults for tests: inject_protective_stop(), inject_emergency_stop() (+ release_emergency_stop()),
drop_link() (reset every client socket), stall() / unstall() (stop / resume publishing, sockets stay open).
A protective stop is cleared via the dashboard ("unlock protective stop"), as on the robot.
"""
from __future__ import annotations

import collections
import importlib
import logging
import math
import re
import select
import socket
import threading
import time
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from bridge.rtde import codec, fields
from bridge.rtde.codec import PacketType, Recipe, TextMessage
from bridge.rtde.dashboard import TcpListener, serve_dashboard
from bridge.rtde.protocols import RegisterProtocol, RtdeWatchdog, WATCHDOG_ACTIONS  # noqa: F401 (re-exported)
from twin.robot.interfaces import RobotMode, RuntimeState, SafetyMode, SimulatedArm
from twin.robot.servo_model import (  # noqa: F401 (SERVO_ACCEL_MAX re-exported)
    GAIN_RANGE,
    LOOKAHEAD_RANGE,
    SERVO_ACCEL_MAX,
    UR10_JOINT_SPEED_MAX,
    ServoConfig,
    ServoJ,
)
from twin.robot.trajectory import JointTrajectory, LineTrajectory, joint_path_for_line

log = logging.getLogger(__name__)

# UR10 limits (docs/sources.md s5)
QD_MAX = np.array(UR10_JOINT_SPEED_MAX)
UR10_DH = {
    "d": (0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922),
    "a": (0.0, -0.612, -0.5723, 0.0, 0.0, 0.0),
    "alpha": (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0),
}
JOINT_MODE_RUNNING = 253
#: rad/s^2 for every program stop the controller makes by itself (dashboard stop/pause, stop script, RTDE
#: watchdog). The real controller's ramp is not published; this is the emulator's assumption.
PROGRAM_STOP_DECEL = 10.0
#: servoj parameter ranges (URScript manual) and the servo's acceleration cap: twin.robot.servo_model's (the one servo
#: law of the twin and the emulator; SERVO_ACCEL_MAX = 40 rad/s^2 is an assumption, see that module)
SERVO_LOOKAHEAD_RANGE = LOOKAHEAD_RANGE  # s
SERVO_GAIN_RANGE = GAIN_RANGE
SEND_BUFFER_LIMIT = 4 << 20  # bytes queued for one client before it is dropped as not reading


def parse_controller_version(v: str | Sequence[int]) -> tuple[int, int, int, int]:
    """"3.15" / "5.11.0" / (5, 11, 0, 0) -> 4 non-negative ints."""
    if isinstance(v, str):
        parts = v.strip().split(".")
        try:
            nums = [int(p) for p in parts if p != ""]
        except ValueError:
            raise ValueError(f"controller_version must look like X.Y[.Z[.B]], got {v!r}") from None
    else:
        nums = [int(p) for p in v]
    if not 1 <= len(nums) <= 4 or any(n < 0 for n in nums):
        raise ValueError(f"controller_version must have 1-4 non-negative parts, got {v!r}")
    nums += [0] * (4 - len(nums))
    return tuple(nums)  # type: ignore[return-value]


# ---- kinematics (twin.model.ur10 when present, else the DH model of docs/sources.md s5) ---------------------------------
def pose_to_matrix(pose: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = pose[:3]
    m[:3, :3] = Rotation.from_rotvec(np.asarray(pose[3:6], dtype=float)).as_matrix()
    return m


def matrix_to_pose(m: np.ndarray) -> tuple[float, ...]:
    rv = Rotation.from_matrix(m[:3, :3]).as_rotvec()
    return tuple(float(x) for x in (*m[:3, 3], *rv))


def _dh_fk(q: Sequence[float]) -> np.ndarray:
    t = np.eye(4)
    for qi, d, a, al in zip(q, UR10_DH["d"], UR10_DH["a"], UR10_DH["alpha"]):
        cq, sq, ca, sa = math.cos(qi), math.sin(qi), math.cos(al), math.sin(al)
        t = t @ np.array([[cq, -sq * ca, sq * sa, a * cq], [sq, cq * ca, -cq * sa, a * sq], [0, sa, ca, d], [0, 0, 0, 1]])
    return t


def _dls_ik(target: np.ndarray, q_ref: Sequence[float], fk=_dh_fk, iters: int = 100) -> np.ndarray | None:
    """Damped least squares from q_ref (a fallback for a continuous path, not a global solver)."""
    q = np.array(q_ref, dtype=float)
    for _ in range(iters):
        cur = fk(q)
        ep = target[:3, 3] - cur[:3, 3]
        er = Rotation.from_matrix(target[:3, :3] @ cur[:3, :3].T).as_rotvec()
        err = np.concatenate([ep, er])
        if np.linalg.norm(ep) < 1e-9 and np.linalg.norm(er) < 1e-9:
            return q
        jac = np.zeros((6, 6))
        h = 1e-7
        for j in range(6):
            dq = q.copy()
            dq[j] += h
            t2 = fk(dq)
            jac[:3, j] = (t2[:3, 3] - cur[:3, 3]) / h
            jac[3:, j] = Rotation.from_matrix(t2[:3, :3] @ cur[:3, :3].T).as_rotvec() / h
        lam = 1e-4
        q = q + jac.T @ np.linalg.solve(jac @ jac.T + lam * np.eye(6), err)
    cur = fk(q)
    if np.linalg.norm(target[:3, 3] - cur[:3, 3]) < 1e-6:
        return q
    return None


class Kinematics:
    """FK/IK for the emulated arm: twin.model.ur10 (forward kinematics and ik_nearest) if importable, else DH + DLS."""

    def __init__(self):
        self.source = "DH model (docs/sources.md s5) + damped least squares"
        self._fk = _dh_fk
        self._ik = lambda t, q_ref: _dls_ik(t, q_ref)
        try:
            ur10 = importlib.import_module("twin.model.ur10")
        except ImportError:
            return
        fk = next((getattr(ur10, n) for n in ("fk", "forward", "forward_kinematics") if hasattr(ur10, n)), None)
        ik = getattr(ur10, "ik_nearest", None)
        if fk is not None:
            self._fk = lambda q: np.asarray(fk(q), dtype=float)
        if ik is not None:
            self._ik = ik
        if fk is not None or ik is not None:
            self.source = "twin.model.ur10"

    def fk(self, q: Sequence[float]) -> np.ndarray:
        return self._fk(q)

    def ik_nearest(self, t: np.ndarray, q_ref: Sequence[float]):
        return self._ik(t, q_ref)


# ---- the controller's joint setpoint generator ----------------------------------------------------------------
class MotionGenerator:
    """What the UR controller does between the script and the joints: one setpoint per period.

    Modes: hold, movej / movel (trajectories of twin.robot.trajectory), servoj (track the streamed target through
    twin.robot.servo_model.ServoJ), speedj (ramp to a joint velocity with the given acceleration), stop (ramp the
    velocity to zero with the given deceleration: ServoJ.brake, then hold).

    servoj is twin.robot.servo_model's law (an approximation of UR's: a critically damped second-order filter per joint
    of lag lookahead_time + 1/gain, exact in discrete time, capped at the joint speed and `servo_accel_max`, a
    fixed target never passed; see that module). bridge.pybullet_backend.PyBulletRobot runs the same ServoJ, so
    a servo stream gives the same target_q sequence on the twin and on the emulator.

    The state `q`, `qd`, `qdd` (the setpoint, published as target_q / target_qd / target_qdd) is the ServoJ's
    state (`self.servo`), shared by every mode.
    """

    def __init__(self, q0: Sequence[float], period: float, kin: Kinematics, *,
                 servo_accel_max: float = SERVO_ACCEL_MAX):
        if not (isinstance(servo_accel_max, (int, float)) and math.isfinite(servo_accel_max) and servo_accel_max > 0):
            raise ValueError(f"servo_accel_max must be > 0 rad/s^2, got {servo_accel_max!r}")
        self.period = period
        self.servo_accel_max = float(servo_accel_max)
        self.kin = kin
        self.servo = ServoJ(ServoConfig(period=period, speed_caps=tuple(QD_MAX), accel_max=self.servo_accel_max), q0)
        self.mode = "hold"
        self._traj: JointTrajectory | None = None
        self._path: np.ndarray | None = None
        self._t = 0.0
        self._k = 0
        self._target = self.q.copy()
        self._speed = np.zeros(6)
        self._accel = 1.4
        self.goal: np.ndarray | None = None  # the final joint target of a movej/movel

    # the setpoint state is the servo's
    @property
    def q(self) -> np.ndarray:
        return self.servo.q

    @q.setter
    def q(self, v) -> None:
        self.servo.q = np.array(v, dtype=float)

    @property
    def qd(self) -> np.ndarray:
        return self.servo.qd

    @qd.setter
    def qd(self, v) -> None:
        self.servo.qd = np.array(v, dtype=float)

    @property
    def qdd(self) -> np.ndarray:
        return self.servo.qdd

    @qdd.setter
    def qdd(self, v) -> None:
        self.servo.qdd = np.array(v, dtype=float)

    @property
    def servo_params(self) -> tuple[float, float]:
        return self.servo.params

    @property
    def servo_lag(self) -> float:
        return self.servo.lag

    @property
    def moving_to_goal(self) -> bool:
        return self.mode in ("movej", "movel")

    def hold(self, q: Sequence[float] | None = None) -> None:
        if q is not None:
            self.q = np.array(q, dtype=float)
        self.qd[:] = 0.0
        self.qdd[:] = 0.0
        self.mode = "hold"
        self.goal = None

    def movej(self, q: Sequence[float], speed: float, accel: float) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"movej: target must be 6 finite joint angles, got {q!r}")
        if not (speed > 0 and accel > 0):
            raise ValueError(f"movej: speed and acceleration must be > 0, got {speed}, {accel}")
        self._traj = JointTrajectory(self.q, q, np.minimum(speed, QD_MAX), accel)
        self._t = 0.0
        self.goal = q.copy()
        self.mode = "movej"

    def movel(self, pose: Sequence[float], speed: float, accel: float) -> None:
        if not (speed > 0 and accel > 0):
            raise ValueError(f"movel: speed and acceleration must be > 0, got {speed}, {accel}")
        line = LineTrajectory(self.kin.fk(self.q), pose_to_matrix(pose), speed, accel)
        path = joint_path_for_line(line, self.period, self.q, self.kin.ik_nearest, max_step=QD_MAX * self.period)
        self._path = path
        self._k = 0
        self.goal = path[-1].copy()
        self.mode = "movel"

    def set_servo_parameters(self, lookahead_time: float, gain: float) -> None:
        """servoj's (lookahead_time, gain) from now on; ValueError outside the controller's ranges."""
        try:
            self.servo.set_parameters(lookahead_time, gain)
        except ValueError as exc:
            raise ValueError(f"servoj: {exc}") from None

    def servoj(self, q: Sequence[float], lookahead_time: float = 0.1, gain: float = 300.0) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"servoj: target must be 6 finite joint angles, got {q!r}")
        if (lookahead_time, gain) != self.servo.params:
            self.set_servo_parameters(lookahead_time, gain)
        self._target = q.copy()
        self.goal = None
        self.mode = "servoj"

    def speedj(self, qd: Sequence[float], accel: float) -> None:
        qd = np.asarray(qd, dtype=float)
        if qd.shape != (6,) or not np.all(np.isfinite(qd)):
            raise ValueError(f"speedj: velocity must be 6 finite joint speeds, got {qd!r}")
        self._speed = np.clip(qd, -QD_MAX, QD_MAX)
        self._accel = accel if accel > 0 else 1.4
        self.goal = None
        self.mode = "speedj"

    def stop(self, decel: float) -> None:
        """Ramp every joint's speed to zero at `decel` rad/s^2 (ServoJ.brake), then hold."""
        self._accel = decel if decel > 0 else 10.0
        self._speed = np.zeros(6)
        self.goal = None
        self.mode = "stop" if np.any(self.qd != 0.0) else "hold"

    def step(self) -> None:
        T = self.period
        q_prev, qd_prev = self.q.copy(), self.qd.copy()
        if self.mode == "movej":
            self._t += T
            q, qd, qdd = self._traj.at(self._t)
            self.q, self.qd, self.qdd = q, qd, qdd
            if self._t >= self._traj.duration:
                self.q = self._traj.q1.copy()
                self.qd[:] = 0.0
                self.qdd[:] = 0.0
                self.mode = "hold"
            return
        if self.mode == "movel":
            if self._k < len(self._path):
                self.q = self._path[self._k].copy()
                self._k += 1
            if self._k >= len(self._path):
                self.mode = "hold"
                self.qd[:] = 0.0
                self.qdd[:] = 0.0
                return
        elif self.mode == "servoj":
            self.servo.update(self._target, T)
            return
        elif self.mode == "stop":
            self.servo.brake(self._accel, T)
            if self.servo.at_rest:
                self.mode = "hold"
            return
        elif self.mode == "speedj":
            dv = np.clip(self._speed - self.qd, -self._accel * T, self._accel * T)
            self.qd = self.qd + dv
            self.q = self.q + self.qd * T
            self.qdd = dv / T
            return
        self.qd = (self.q - q_prev) / T
        self.qdd = (self.qd - qd_prev) / T


# ---- register protocols (the UR-side script, emulated): base class in bridge.rtde.protocols -----------------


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

    @classmethod
    def matches(cls, script: str) -> bool:
        return "rtde_cmd()" in script or "RTDE Control Script" in script

    def __init__(self, emu: "UrEmulator", script: str):
        super().__init__(emu, script)
        m = re.search(r"reg_offset_int\s*=\s*(\d+)", script)
        self.off = int(m.group(1)) if m else 0
        self.executing = False
        self.busy = False
        self._settle_t = 0.0
        self.watchdog_hz = 0.0

    def _i(self, inputs, k: int) -> int:
        return int(inputs[f"input_int_register_{self.off + k}"])

    def _d(self, inputs, k: int) -> float:
        return float(inputs[f"input_double_register_{self.off + k}"])

    def _dv(self, inputs, k: int, n: int = 6) -> list[float]:
        return [self._d(inputs, k + j) for j in range(n)]

    def _signal(self, v: int) -> None:
        self.emu.write_output(f"output_int_register_{self.off}", v)

    def on_start(self) -> None:
        self._signal(1)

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
            self._signal(2)
            return
        cmd = self._i(inputs, 0)
        if cmd != getattr(self, "_last_cmd", None):
            self._last_cmd = cmd
            self.emu.log.debug("ur_rtde protocol: command register = %d", cmd)
        if cmd in self.REALTIME:
            self._realtime(cmd, inputs)
            self._signal(1)
            return
        if cmd == 0:
            self.executing = False
            self._signal(1)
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
            self._signal(2)

    def _realtime(self, cmd: int, inputs) -> None:
        motion = self.emu.motion
        if cmd == self.SERVOJ:
            motion.servoj(self._dv(inputs, 0), *self._servo_args(inputs))
        elif cmd == self.SPEEDJ:
            motion.speedj(self._dv(inputs, 0), self._d(inputs, 6))
        elif cmd == self.SERVOL:
            try:
                q = self.emu.kin.ik_nearest(pose_to_matrix(self._dv(inputs, 0)), motion.q)
            except ValueError:
                q = None
            if q is None:
                self.emu.log.warning("servoL target unreachable: ignored")
                return
            motion.servoj(q, *self._servo_args(inputs))
        else:
            if not getattr(self, "_warned_rt", set()).__contains__(cmd):
                self._warned_rt = getattr(self, "_warned_rt", set()) | {cmd}
                self.emu.log.warning("ur_rtde realtime command %d is not emulated (ignored)", cmd)

    def _servo_args(self, inputs) -> tuple[float, float]:
        """(lookahead_time, gain) of a servoJ/servoL: input_double_register_<off+9>, <off+10> (8 is the time),
        clamped to the controller's ranges (ur_rtde checks them before sending)."""
        la, g = self._d(inputs, 9), self._d(inputs, 10)
        lo, hi = SERVO_LOOKAHEAD_RANGE
        la_c = min(max(la, lo), hi) if math.isfinite(la) else 0.1
        lo, hi = SERVO_GAIN_RANGE
        g_c = min(max(g, lo), hi) if math.isfinite(g) else 300.0
        if (la_c, g_c) != (la, g) and not getattr(self, "_warned_servo", False):
            self._warned_servo = True
            self.emu.log.warning("servo lookahead/gain %r/%r outside the controller's ranges: clamped", la, g)
        return la_c, g_c

    def _regular(self, cmd: int, inputs) -> bool:
        motion = self.emu.motion
        if cmd == self.MOVEJ:
            motion.movej(self._dv(inputs, 0), self._d(inputs, 6), self._d(inputs, 7))
            return not self._i(inputs, 1)
        if cmd == self.MOVEJ_IK:
            q = self.emu.kin.ik_nearest(pose_to_matrix(self._dv(inputs, 0)), motion.q)
            if q is None:
                raise ValueError("moveJ_IK: no inverse kinematics solution")
            motion.movej(q, self._d(inputs, 6), self._d(inputs, 7))
            return not self._i(inputs, 1)
        if cmd == self.MOVEL:
            motion.movel(self._dv(inputs, 0), self._d(inputs, 6), self._d(inputs, 7))
            return not self._i(inputs, 1)
        if cmd == self.MOVEL_FK:
            pose = matrix_to_pose(self.emu.kin.fk(self._dv(inputs, 0)))
            motion.movel(pose, self._d(inputs, 6), self._d(inputs, 7))
            return not self._i(inputs, 1)
        if cmd in (self.SPEED_STOP, self.SERVO_STOP, self.STOPJ, self.STOPL):
            decel = self._d(inputs, 0)
            motion.stop(decel if decel > 0 else 10.0)
            return False
        if cmd == self.SET_WATCHDOG:
            # ur_rtde's script: rtde_set_watchdog("input_int_register_<off>", read_input_float_reg(0), "stop");
            # every ur_rtde input recipe carries that register, so any command or kickWatchdog() updates it
            self.watchdog_hz = self._d(inputs, 0)
            self.emu.set_watchdog(f"input_int_register_{self.off}", self.watchdog_hz, "stop")
            return False
        if not getattr(self, "_warned", set()).__contains__(cmd):
            self._warned = getattr(self, "_warned", set()) | {cmd}
            self.emu.log.warning("ur_rtde command %d is not emulated: answered done, nothing moved", cmd)
        return False


# ---- one RTDE client connection --------------------------------------------------------------------------------
class _Session:
    def __init__(self, emu: "UrEmulator", sock: socket.socket, peer):
        self.emu = emu
        self.sock = sock
        self.peer = peer
        self.protocol = codec.PROTOCOL_V1  # until negotiated
        self.outputs: dict[int, tuple[Recipe, int]] = {}  # recipe id -> (recipe, divisor)
        self.inputs: dict[int, Recipe] = {}
        # recipe ids are per connection, outputs and inputs counted apart, from 1 (ur_rtde relies on it)
        self.next_output_id = 1
        self.next_input_id = 1
        self.started = False
        self.closed = False
        self._lock = threading.Lock()
        self._pending = bytearray()
        self.sent = 0

    # sending never blocks the caller (the simulation thread)
    def send(self, data: bytes) -> bool:
        with self._lock:
            if self.closed:
                return False
            self._pending += data
            if self._pending:
                try:
                    n = self.sock.send(self._pending, socket.MSG_DONTWAIT)
                    del self._pending[:n]
                except BlockingIOError:
                    pass
                except OSError:
                    self.closed = True
                    return False
            if len(self._pending) > SEND_BUFFER_LIMIT:
                self.emu.log.warning("RTDE client %s is not reading (%d bytes queued): dropped", self.peer, len(self._pending))
                self.closed = True
                try:
                    self.sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                return False
            return True

    def message(self, text: str, level: int = codec.MessageLevel.WARNING) -> None:
        self.send(codec.pack_text_message(TextMessage(text, "UrEmulator", level), self.protocol))


# ---- the emulator ----------------------------------------------------------------------------------------------
class UrEmulator:
    """Emulated UR10 controller serving RTDE, dashboard and script upload from a SimulatedArm (see module doc)."""

    def __init__(
        self,
        arm: SimulatedArm,
        host: str = "127.0.0.1",
        rtde_port: int = 30004,
        dashboard_port: int = 29999,
        script_port: int = 30003,
        frequency: float | None = None,
        controller_version: str | Sequence[int] = (5, 11, 0, 0),
        *,
        protocols: Sequence[type[RegisterProtocol]] = (),
        realtime: bool = True,
        start: bool = True,
        logger: logging.Logger | None = None,
    ):
        self.arm = arm
        self.host = host
        self.controller_version = parse_controller_version(controller_version)
        major = self.controller_version[0]
        if frequency is None:
            frequency = 500.0 if major >= 5 else 125.0
        if not (isinstance(frequency, (int, float)) and 0 < frequency <= 1000):
            raise ValueError(f"frequency must be in (0, 1000] Hz (125 CB3, 500 e-Series), got {frequency!r}")
        self.frequency = float(frequency)
        self.period = 1.0 / self.frequency
        for name, port in (("rtde_port", rtde_port), ("dashboard_port", dashboard_port), ("script_port", script_port)):
            if not (isinstance(port, int) and 0 <= port < 65536):
                raise ValueError(f"{name} must be 0..65535 (0 = any free port), got {port!r}")
        self.realtime = realtime
        self.log = logger or log
        self.kin = Kinematics()
        self.protocol_classes: list[type[RegisterProtocol]] = list(protocols) + [UrRtdeControlProtocol]

        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._stalled = threading.Event()
        self._sessions: set[_Session] = set()
        self._input_owner: dict[str, _Session] = {}
        # controller state
        self.robot_mode = int(RobotMode.RUNNING)
        self.safety_mode = int(SafetyMode.NORMAL)
        self.runtime_state = int(RuntimeState.STOPPED)
        self.protective_stop = False
        self.emergency_stop = False
        self.loaded_program = ""
        self.script_protocol: RegisterProtocol | None = None
        self.scripts_received = 0
        self.messages_received: list[TextMessage] = []
        # rtde_set_watchdog: input name -> watchdog; input names some client package updated this period
        self.watchdogs: dict[str, RtdeWatchdog] = {}
        self.watchdog_trips: collections.deque[tuple[float, str, str]] = collections.deque(maxlen=1000)
        #   ^ (controller time, variable, action) of each trip, newest last
        self._updated: set[str] = set()
        # statistics
        self.ticks = 0
        self.overruns = 0
        self.packages_sent = 0
        self.max_lateness = 0.0

        q0 = tuple(float(x) for x in arm.joint_positions())
        self.motion = MotionGenerator(q0, self.period, self.kin)
        self.actual_q = q0
        self._inputs: dict[str, Any] = {n: _zero(t) for n, t in fields.INPUTS.items()}
        self._inputs["speed_slider_fraction"] = 1.0
        self._out: dict[str, Any] = {n: _zero(t) for n, t in fields.OUTPUTS.items()}
        self._out.update(
            speed_scaling=1.0, target_speed_fraction=1.0, actual_main_voltage=48.0, actual_robot_voltage=48.0,
            actual_joint_voltage=(48.0,) * 6, joint_temperatures=(30.0,) * 6, joint_mode=(JOINT_MODE_RUNNING,) * 6,
            tool_temperature=30.0, analog_io_types=0,
        )
        self._prev_tcp = None
        self._update_outputs(publish_time=0.0)

        self._listeners: list[TcpListener] = []
        self._sim_thread: threading.Thread | None = None
        try:
            self.rtde = TcpListener(host, rtde_port, self._serve_rtde, "rtde")
            self._listeners.append(self.rtde)
            self.dashboard = TcpListener(host, dashboard_port, serve_dashboard(self), "dashboard")
            self._listeners.append(self.dashboard)
            self.script = TcpListener(host, script_port, self._serve_script, "script")
            self._listeners.append(self.script)
        except OSError:
            self.close()
            raise
        if start:
            self.start()

    # ---- life cycle ------------------------------------------------------------------------------------------
    def start(self) -> None:
        if self._sim_thread is None:
            self._sim_thread = threading.Thread(target=self._run, name="ur-emulator-sim", daemon=True)
            self._sim_thread.start()

    @property
    def ports(self) -> dict[str, int]:
        return {"rtde": self.rtde.port, "dashboard": self.dashboard.port, "script": self.script.port}

    def close(self) -> None:
        self._stop.set()
        if self._sim_thread is not None:
            self._sim_thread.join(timeout=5.0)
        for lst in self._listeners:
            lst.close()
        self._listeners.clear()

    def __enter__(self) -> "UrEmulator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def register_protocol(self, cls: type[RegisterProtocol]) -> None:
        """Put a register protocol first in line (checked before ur_rtde's)."""
        with self._lock:
            self.protocol_classes.insert(0, cls)

    # ---- faults ----------------------------------------------------------------------------------------------
    def inject_protective_stop(self) -> None:
        with self._lock:
            self.protective_stop = True
            self.safety_mode = int(SafetyMode.PROTECTIVE_STOP)
            self._halt("protective stop")

    def inject_emergency_stop(self) -> None:
        with self._lock:
            self.emergency_stop = True
            self.safety_mode = int(SafetyMode.ROBOT_EMERGENCY_STOP)
            self.robot_mode = int(RobotMode.POWER_OFF)
            self._halt("emergency stop")

    def release_emergency_stop(self) -> None:
        """The e-stop button released: safety back to normal, the arm stays powered off until "power on"."""
        with self._lock:
            self.emergency_stop = False
            if not self.protective_stop:
                self.safety_mode = int(SafetyMode.NORMAL)

    def drop_link(self) -> None:
        """Reset every client connection (RTDE, dashboard, script) at once; listeners stay open."""
        with self._lock:
            sessions = list(self._sessions)
            for s in sessions:
                s.closed = True
        for lst in self._listeners:
            lst.drop_all()

    def stall(self) -> None:
        """Stop publishing data packages (the simulation runs on, sockets stay open)."""
        self._stalled.set()

    def unstall(self) -> None:
        self._stalled.clear()

    def _halt(self, why: str) -> None:
        self.log.warning("emulator: %s", why)
        self.motion.hold(self.actual_q)
        self._end_script(why)

    # ---- controller state used by protocols, dashboard ---------------------------------------------------------
    def write_output(self, name: str, value: Any) -> None:
        if name not in self._out:
            raise ValueError(f"write_output: {name!r} is not an RTDE output")
        self._out[name] = value

    def read_input(self, name: str) -> Any:
        with self._lock:
            return self._inputs[name]

    def write_inputs(self, values: Mapping[str, Any]) -> None:
        """What one client data package does: set the inputs, and mark each of them *updated* this period
        (even when a value repeats); protocols see the names in on_period(inputs, updated), watchdogs count them."""
        unknown = [n for n in values if n not in self._inputs]
        if unknown:
            raise ValueError(f"write_inputs: not RTDE inputs: {unknown}")
        with self._lock:
            self._inputs.update(values)
            self._updated.update(values)

    def set_watchdog(self, variable: str, min_frequency: float, action: str = "pause") -> None:
        """rtde_set_watchdog(variable_name, min_frequency, action), as the running script calls it.

        Replaces an earlier watchdog on the same variable; min_frequency 0 removes it (the emulator's reading of
        what some programs do to disable one). Removed with every other watchdog when the program stops."""
        if variable not in fields.INPUTS:
            raise ValueError(f"rtde_set_watchdog: {variable!r} is not an RTDE input")
        with self._lock:
            if min_frequency == 0:
                self.watchdogs.pop(variable, None)
                return
            self.watchdogs[variable] = RtdeWatchdog(variable, min_frequency, action)
            self.log.info("emulator: RTDE watchdog on %s: %g Hz, %s", variable, min_frequency, action)

    def _run_watchdogs(self, updated: frozenset[str]) -> None:
        for wd in list(self.watchdogs.values()):
            if not wd.period(wd.variable in updated, self.period):
                continue
            self.watchdog_trips.append((float(self.arm.time), wd.variable, wd.action))
            if wd.action == "ignore":
                continue
            why = (f"RTDE watchdog: input {wd.variable} not updated for {wd.window:.3f} s "
                   f"(min frequency {wd.min_frequency:g} Hz)")
            self.log.warning("emulator: %s: program %s", why, "stopped" if wd.action == "stop" else "paused")
            self.text_message(f"{why}: program {'stopped' if wd.action == 'stop' else 'paused'}",
                              codec.MessageLevel.ERROR)
            self.motion.stop(PROGRAM_STOP_DECEL)  # the arm decelerates to rest
            if wd.action == "stop":
                self._end_script(why)
            else:
                self.runtime_state = int(RuntimeState.PAUSED)
            return

    def text_message(self, text: str, level: int = codec.MessageLevel.INFO) -> None:
        for s in list(self._sessions):
            s.message(text, level)

    def script_ended(self, reason: str) -> None:
        """Called by a protocol when its script returns."""
        self._end_script(reason)

    def _end_script(self, reason: str) -> None:
        proto = self.script_protocol
        self.script_protocol = None
        self.watchdogs.clear()  # "All watchdogs are removed on program stop"
        if proto is not None:
            self.log.info("emulator: script (%s) ended: %s", proto.name, reason)
            try:
                proto.on_stop()
            except Exception:
                self.log.exception("register protocol on_stop failed")
        self.runtime_state = int(RuntimeState.STOPPED)

    @property
    def can_run(self) -> bool:
        return self.robot_mode == RobotMode.RUNNING and not self.protective_stop and not self.emergency_stop

    def load_script(self, script: str) -> None:
        """A URScript program arrived on the script port: it replaces the running one and starts (if it can)."""
        with self._lock:
            self.scripts_received += 1
            stripped = script.strip()
            if not stripped.startswith("def ") and "\ndef " not in script:
                # a one-line command sent to the secondary/realtime interface
                if re.match(r"(stopj|stopl)\s*\(", stripped):
                    self.motion.stop(10.0)
                self.log.info("emulator: script line %r", stripped[:80])
                return
            if self.script_protocol is not None:
                self._end_script("replaced by a new script")
            if not self.can_run:
                self.log.warning("emulator: script refused (robot not running / safety stop)")
                self.text_message("script not started: the robot cannot run", codec.MessageLevel.ERROR)
                return
            cls = next((c for c in self.protocol_classes if c.matches(script)), None)
            if cls is None:
                self.log.warning("emulator: no register protocol matches the uploaded script; it runs idle")
                self.runtime_state = int(RuntimeState.PLAYING)
                return
            self.motion.hold(self.motion.q)
            proto = cls(self, script)
            self.script_protocol = proto
            self.runtime_state = int(RuntimeState.PLAYING)
            try:
                proto.on_start()
            except ValueError as exc:  # e.g. a bad rtde_set_watchdog argument: a runtime exception on the robot
                self.log.error("emulator: script (%s) failed at start: %s", proto.name, exc)
                self.text_message(f"runtime exception: {exc}", level=codec.MessageLevel.ERROR)
                self._end_script(f"runtime exception: {exc}")
                return
            self.log.info("emulator: script started (%s)", proto.name)

    # DashboardTarget
    def db_load(self, program: str) -> bool:
        if not program:
            return False
        with self._lock:
            self.loaded_program = program
        return True

    def db_play(self) -> bool:
        with self._lock:
            if not self.can_run:
                return False
            if self.runtime_state == RuntimeState.PAUSED:  # resume (a paused script, e.g. by its watchdog)
                for wd in self.watchdogs.values():
                    wd.reset()
                self.runtime_state = int(RuntimeState.PLAYING)
                return True
            if not self.loaded_program:
                return False
            self.runtime_state = int(RuntimeState.PLAYING)
            return True

    def db_stop(self) -> None:
        with self._lock:
            self.motion.stop(PROGRAM_STOP_DECEL)
            self._end_script("stopped from the dashboard")

    def db_pause(self) -> bool:
        with self._lock:
            if self.runtime_state != RuntimeState.PLAYING:
                return False
            self.motion.stop(PROGRAM_STOP_DECEL)
            self.runtime_state = int(RuntimeState.PAUSED)
            return True

    def db_power(self, on: bool) -> None:
        with self._lock:
            if on and not self.emergency_stop:
                if self.robot_mode in (RobotMode.POWER_OFF, RobotMode.POWER_ON):
                    self.robot_mode = int(RobotMode.IDLE)
            elif not on:
                self.robot_mode = int(RobotMode.POWER_OFF)
                self._halt("powered off")

    def db_brake_release(self) -> None:
        with self._lock:
            if self.robot_mode == RobotMode.IDLE and not self.emergency_stop:
                self.robot_mode = int(RobotMode.RUNNING)

    def db_unlock_protective_stop(self) -> bool:
        with self._lock:
            if not self.protective_stop:
                return False
            self.protective_stop = False
            if not self.emergency_stop:
                self.safety_mode = int(SafetyMode.NORMAL)
            return True

    def db_program_state(self) -> tuple[str, str]:
        with self._lock:
            st = {RuntimeState.PLAYING: "PLAYING", RuntimeState.PAUSED: "PAUSED"}.get(self.runtime_state, "STOPPED")
            prog = self.loaded_program or ("<rtde script>" if self.script_protocol else "")
            return st, prog

    def db_robot_mode(self) -> str:
        return RobotMode(self.robot_mode).name

    def db_safety_mode(self) -> str:
        m = SafetyMode(self.safety_mode)
        return "PROTECTIVE_STOP" if m == SafetyMode.PROTECTIVE_STOP else m.name

    def db_running(self) -> bool:
        return self.runtime_state == RuntimeState.PLAYING

    def db_polyscope_version(self) -> str:
        v = ".".join(str(x) for x in self.controller_version)
        return f"URSoftware {v} (emulated)"

    def db_loaded_program(self) -> str:
        return self.loaded_program

    # ---- simulation loop -------------------------------------------------------------------------------------
    def _run(self) -> None:
        T = self.period
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += T
            try:
                self._tick()
            except Exception:
                self.log.exception("emulator: simulation tick failed; stopping the simulation loop")
                return
            if not self.realtime:
                continue
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                late = -delay
                self.max_lateness = max(self.max_lateness, late)
                if late > 5 * T:
                    self.overruns += 1
                    next_t = time.monotonic()

    def tick(self) -> None:
        """One controller period by hand (for deterministic tests of an emulator built with start=False)."""
        if self._sim_thread is not None:
            raise RuntimeError("tick: the simulation thread is running (built with start=True)")
        self._tick()

    def _tick(self) -> None:
        with self._lock:
            inputs = self._inputs
            updated = frozenset(self._updated)
            self._updated.clear()
            if self.runtime_state == RuntimeState.PLAYING:
                self._run_watchdogs(updated)
            proto = self.script_protocol
            if proto is not None and self.runtime_state == RuntimeState.PLAYING:
                try:
                    proto.on_period(inputs, updated)
                except ValueError as exc:  # e.g. servoj with a NaN argument: a runtime exception on the robot
                    self.log.error("emulator: script (%s) runtime exception: %s", proto.name, exc)
                    self.text_message(f"runtime exception: {exc}", level=codec.MessageLevel.ERROR)
                    self.motion.stop(PROGRAM_STOP_DECEL)
                    self._end_script(f"runtime exception: {exc}")
            if not self.can_run:
                self.motion.hold(self.actual_q)
            self.motion.step()
            q_set = self.motion.q.copy()
        try:
            self.arm.set_joint_targets(tuple(q_set), tuple(QD_MAX))
        except ValueError as exc:  # e.g. a target beyond a joint limit: the robot would protective-stop
            self.log.error("emulator: joint target refused by the arm (%s)", exc)
            self.inject_protective_stop()
            self.arm.set_joint_targets(self.actual_q, tuple(QD_MAX))
        self.arm.step(self.period)
        with self._lock:
            self.ticks += 1
            self.actual_q = tuple(float(x) for x in self.arm.joint_positions())
            self._update_outputs(publish_time=self.arm.time)
            if self._stalled.is_set():
                return
            out = self._out
            packets = []
            for s in list(self._sessions):
                if not s.started or s.closed:
                    continue
                for recipe, div in s.outputs.values():
                    if self.ticks % div == 0:
                        packets.append((s, recipe.pack([out[n] for n in recipe.names])))
        for s, pkt in packets:
            if s.send(pkt):
                self.packages_sent += 1

    def _update_outputs(self, publish_time: float) -> None:
        o = self._out
        q = self.actual_q
        qd = tuple(float(x) for x in self.arm.joint_velocities())
        m = self.motion
        tcp = self.kin.fk(q)
        pose = matrix_to_pose(tcp)
        if self._prev_tcp is not None:
            dp = (tcp[:3, 3] - self._prev_tcp[:3, 3]) / self.period
            dr = Rotation.from_matrix(tcp[:3, :3] @ self._prev_tcp[:3, :3].T).as_rotvec() / self.period
            o["actual_TCP_speed"] = tuple(float(x) for x in (*dp, *dr))
        self._prev_tcp = tcp
        o["timestamp"] = float(publish_time)
        o["actual_execution_time"] = 0.0
        o["actual_q"] = q
        o["actual_qd"] = qd
        o["target_q"] = tuple(float(x) for x in m.q)
        o["target_qd"] = tuple(float(x) for x in m.qd)
        o["target_qdd"] = tuple(float(x) for x in m.qdd)
        o["actual_TCP_pose"] = pose
        o["target_TCP_pose"] = matrix_to_pose(self.kin.fk(m.q))
        o["robot_mode"] = self.robot_mode
        o["safety_mode"] = self.safety_mode
        o["safety_status"] = self.safety_mode
        o["runtime_state"] = self.runtime_state
        powered = self.robot_mode in (RobotMode.POWER_ON, RobotMode.IDLE, RobotMode.RUNNING, RobotMode.BACKDRIVE)
        o["robot_status_bits"] = (1 if powered else 0) | (2 if self.runtime_state == RuntimeState.PLAYING else 0)
        bits = 0
        if self.safety_mode == SafetyMode.NORMAL:
            bits |= 1 << 0
        if self.protective_stop:
            bits |= 1 << 2
        if self.emergency_stop:
            bits |= (1 << 6) | (1 << 7)
        o["safety_status_bits"] = bits
        o["joint_mode"] = (JOINT_MODE_RUNNING if powered else 236,) * 6  # 236 = JOINT_POWER_OFF_MODE
        o["speed_scaling"] = 1.0 if self.can_run else 0.0
        for n, v in self._inputs.items():
            if n in o:
                o[n] = v

    # ---- RTDE server -------------------------------------------------------------------------------------------
    def _serve_rtde(self, conn: socket.socket, stop: threading.Event) -> None:
        peer = conn.getpeername()
        sess = _Session(self, conn, peer)
        conn.setblocking(False)
        with self._lock:
            self._sessions.add(sess)
        buf = codec.PacketBuffer()
        partial_since: float | None = None
        try:
            while not stop.is_set() and not self._stop.is_set() and not sess.closed:
                try:
                    r, _, _ = select.select([conn], [], [], 0.05)
                except (OSError, ValueError):
                    return
                if sess._pending:
                    sess.send(b"")
                if not r:
                    if partial_since is not None and time.monotonic() - partial_since > 2.0:
                        self.log.warning("RTDE client %s: incomplete packet for 2 s (%d bytes); dropped", peer, len(buf))
                        sess.message("incomplete packet: connection dropped", codec.MessageLevel.ERROR)
                        return
                    continue
                try:
                    data = conn.recv(65536)
                except BlockingIOError:
                    continue
                except OSError:
                    return
                if not data:
                    return
                buf.feed(data)
                try:
                    for ptype, payload in buf.pop_all():
                        self._handle(sess, ptype, payload)
                except codec.MalformedPacket as exc:
                    self.log.warning("RTDE client %s sent a malformed packet (%s); dropped", peer, exc)
                    sess.message(f"malformed packet: {exc}", codec.MessageLevel.ERROR)
                    return
                partial_since = (partial_since or time.monotonic()) if len(buf) else None
        finally:
            with self._lock:
                sess.closed = True
                self._sessions.discard(sess)
                for name in [n for n, s in self._input_owner.items() if s is sess]:
                    del self._input_owner[name]

    def _handle(self, s: _Session, ptype: int, payload: bytes) -> None:
        if ptype == PacketType.REQUEST_PROTOCOL_VERSION:
            v = codec.unpack_protocol_request(payload)
            ok = v in (codec.PROTOCOL_V1, codec.PROTOCOL_V2)
            if ok:
                s.protocol = v
            s.send(codec.pack_success(PacketType.REQUEST_PROTOCOL_VERSION, ok))
        elif ptype == PacketType.GET_URCONTROL_VERSION:
            s.send(codec.pack_version_reply(self.controller_version))
        elif ptype == PacketType.TEXT_MESSAGE:
            msg = codec.unpack_text_message(payload, s.protocol)
            self.messages_received.append(msg)
            self.log.info("RTDE message from %s [%s] %s: %s", s.peer, msg.level, msg.source, msg.message)
        elif ptype == PacketType.SETUP_OUTPUTS:
            self._setup_outputs(s, payload)
        elif ptype == PacketType.SETUP_INPUTS:
            self._setup_inputs(s, payload)
        elif ptype == PacketType.START:
            ok = bool(s.outputs or s.inputs)
            if ok:
                s.started = True
            else:
                self.log.warning("RTDE client %s: start without any recipe refused", s.peer)
            s.send(codec.pack_success(PacketType.START, ok))
        elif ptype == PacketType.PAUSE:
            s.started = False
            s.send(codec.pack_success(PacketType.PAUSE, True))
        elif ptype == PacketType.DATA_PACKAGE:
            self._apply_inputs(s, payload)

    def _setup_outputs(self, s: _Session, payload: bytes) -> None:
        freq, names = codec.unpack_setup_outputs_request(payload, s.protocol)
        v2 = s.protocol == codec.PROTOCOL_V2
        if freq is None:
            freq = self.frequency
        types = [fields.output_type(n) for n in names]
        self.log.info("RTDE client %s: output setup, %d fields at %s Hz: %s", s.peer, len(names), freq, ",".join(names))
        if not names or not (math.isfinite(freq) and 0 < freq <= self.frequency + 1e-9):
            self.log.warning("RTDE client %s: output setup refused (frequency %r, %d names)", s.peer, freq, len(names))
            s.send(codec.pack_setup_reply(PacketType.SETUP_OUTPUTS, 0 if v2 else None, [] if v2 else types))
            return
        if codec.NOT_FOUND in types:
            rid = 0
            self.log.warning(
                "RTDE client %s: output setup NOT_FOUND: %s", s.peer, [n for n, t in zip(names, types) if t == codec.NOT_FOUND]
            )
        else:
            with self._lock:
                rid = s.next_output_id if v2 else 1
                if v2:
                    if rid > 255:
                        raise codec.MalformedPacket("more than 255 output recipes on one connection")
                    s.next_output_id += 1
                div = max(1, int(round(self.frequency / freq)))
                recipe = Recipe(rid, tuple(names), tuple(types), with_id=v2)
                if not v2:
                    s.outputs.clear()
                s.outputs[rid] = (recipe, div)
        s.send(codec.pack_setup_reply(PacketType.SETUP_OUTPUTS, rid if v2 else None, types))

    def _setup_inputs(self, s: _Session, payload: bytes) -> None:
        names = codec.unpack_setup_inputs_request(payload)
        with self._lock:
            types = []
            for n in names:
                t = fields.input_type(n)
                owner = self._input_owner.get(n)
                if t != codec.NOT_FOUND and owner is not None and owner is not s and not owner.closed:
                    t = codec.IN_USE
                types.append(t)
            self.log.info("RTDE client %s: input setup %s -> %s", s.peer, ",".join(names), ",".join(types))
            if names and all(t in codec.TYPES for t in types):
                rid = s.next_input_id
                if rid > 255:
                    raise codec.MalformedPacket("more than 255 input recipes on one connection")
                s.next_input_id += 1
                s.inputs[rid] = Recipe(rid, tuple(names), tuple(types))
                for n in names:
                    self._input_owner[n] = s
            else:
                rid = 0
                self.log.warning("RTDE client %s: input setup refused: %s", s.peer,
                                 [f"{n}={t}" for n, t in zip(names, types) if t not in codec.TYPES])
        s.send(codec.pack_setup_reply(PacketType.SETUP_INPUTS, rid, types))

    def _apply_inputs(self, s: _Session, payload: bytes) -> None:
        rid = codec.data_recipe_id(payload)
        recipe = s.inputs.get(rid)
        if recipe is None:
            s.message(f"data package for unknown input recipe {rid} ignored")
            self.log.warning("RTDE client %s: 'U' for unknown input recipe %d ignored", s.peer, rid)
            return
        try:
            values = recipe.unpack(payload)
        except codec.MalformedPacket as exc:
            s.message(f"bad data package ignored: {exc}")
            self.log.warning("RTDE client %s: %s", s.peer, exc)
            return
        self.write_inputs(values)

    # ---- script port -------------------------------------------------------------------------------------------
    def _serve_script(self, conn: socket.socket, stop: threading.Event) -> None:
        chunks: list[bytes] = []
        total = 0
        last = time.monotonic()
        while not stop.is_set() and not self._stop.is_set():
            try:
                r, _, _ = select.select([conn], [], [], 0.05)
            except (OSError, ValueError):
                break
            if not r:
                if chunks and time.monotonic() - last > 0.2:
                    self._take_script(chunks)
                    chunks, total = [], 0
                continue
            try:
                data = conn.recv(65536)
            except OSError:
                break
            if not data:
                break
            chunks.append(data)
            total += len(data)
            last = time.monotonic()
            if total > 4 << 20:
                self.log.warning("script port: more than 4 MB without a pause; dropping the client")
                return
        if chunks:
            self._take_script(chunks)

    def _take_script(self, chunks: list[bytes]) -> None:
        text = b"".join(chunks).decode("utf-8", errors="replace")
        self.load_script(text)


def _zero(rtde_type: str) -> Any:
    code, n = codec.TYPES[rtde_type]
    v: Any = 0.0 if code == "d" else (False if code == "?" else 0)
    return v if n == 1 else (v,) * n
