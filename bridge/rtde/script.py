"""The UR-side servo program: register map, script rendering, loading (dashboard / port 30003), and its Python
twin `RockwalkScriptProtocol` (the same semantics, for the RTDE emulator).

Register map (documented with a table in docs/rtde.md). Upper register range (24..47: CB3 >= 3.9, e-Series
>= 5.3) so the program never collides with ur_rtde's own script (registers 0..).

    host -> robot (RTDE inputs)                      robot -> host (RTDE outputs)
    input_int_register_24     MODE                   output_int_register_24  STATUS
    input_int_register_25     COUNTER                output_int_register_25  LAST_COUNTER (last counter seen)
    input_double_register_24..29  target q (rad)     output_int_register_26  FAULT
    input_double_register_30  servo time t (s)       output_int_register_27  HEARTBEAT (loop count)
    input_double_register_31  lookahead time (s)
    input_double_register_32  gain

MODE: 0 IDLE (hold, no motion command), 1 SERVO (servoj to the target each period), 2 STOP (stopj), 3 EXIT.
STATUS: 0 BOOTING, 1 READY, 2 SERVOING, 3 STOPPED, 4 FAULT, 5 EXITED.
FAULT: 0 none, 1 STALE (counter did not advance for STALE_LIMIT periods in servo mode), 2 JUMP (a target more
than MAX_STEP rad from the previous one), 3 BAD_MODE. A fault stops the arm (stopj) and latches until the host
sends IDLE or STOP. The controller watchdog (rtde_set_watchdog on the COUNTER register, "stop") ends the program
when no package carrying the counter register arrives for 1/watchdog_hz s (the controller does that, not the
program's loop: the emulator plays it in UrEmulator.set_watchdog).
"""
from __future__ import annotations

import math
import re
import socket
import string
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from bridge.rtde.protocols import RegisterProtocol
from bridge.safety import check_address_armed
from twin.model.ur10 import UR10
from twin.robot.interfaces import CB3_PERIOD, LinkLost, RobotError

SCRIPT_PATH = Path(__file__).resolve().parent / "rockwalk_servo.script"
PROGRAM_NAME = "rockwalk_servo"

# ---- register map ------------------------------------------------------------------------------------------
IN_MODE = 24
IN_COUNTER = 25
IN_Q0 = 24  # doubles 24..29
IN_SERVO_T = 30
IN_LOOKAHEAD = 31
IN_GAIN = 32

OUT_STATUS = 24
OUT_LAST_COUNTER = 25
OUT_FAULT = 26
OUT_HEARTBEAT = 27

MODE_IDLE, MODE_SERVO, MODE_STOP, MODE_EXIT = 0, 1, 2, 3
STATUS_BOOTING, STATUS_READY, STATUS_SERVOING, STATUS_STOPPED, STATUS_FAULT, STATUS_EXITED = 0, 1, 2, 3, 4, 5
FAULT_NONE, FAULT_STALE, FAULT_JUMP, FAULT_BAD_MODE = 0, 1, 2, 3

STATUS_NAMES = {0: "BOOTING", 1: "READY", 2: "SERVOING", 3: "STOPPED", 4: "FAULT", 5: "EXITED"}
FAULT_NAMES = {0: "none", 1: "STALE counter", 2: "target JUMP", 3: "BAD_MODE"}

COUNTER_WRAP = 2**31  # the counter is an INT32; the host wraps it to 0

IN_MODE_NAME = f"input_int_register_{IN_MODE}"
IN_COUNTER_NAME = f"input_int_register_{IN_COUNTER}"
IN_Q_NAMES = tuple(f"input_double_register_{IN_Q0 + j}" for j in range(6))
IN_SERVO_T_NAME = f"input_double_register_{IN_SERVO_T}"
IN_LOOKAHEAD_NAME = f"input_double_register_{IN_LOOKAHEAD}"
IN_GAIN_NAME = f"input_double_register_{IN_GAIN}"
OUT_STATUS_NAME = f"output_int_register_{OUT_STATUS}"
OUT_LAST_COUNTER_NAME = f"output_int_register_{OUT_LAST_COUNTER}"
OUT_FAULT_NAME = f"output_int_register_{OUT_FAULT}"
OUT_HEARTBEAT_NAME = f"output_int_register_{OUT_HEARTBEAT}"

#: the input recipe the host writes every period, in order
INPUT_NAMES = (IN_MODE_NAME, IN_COUNTER_NAME, *IN_Q_NAMES, IN_SERVO_T_NAME, IN_LOOKAHEAD_NAME, IN_GAIN_NAME)
#: the output registers the host reads
OUTPUT_REGISTER_NAMES = (OUT_STATUS_NAME, OUT_LAST_COUNTER_NAME, OUT_FAULT_NAME, OUT_HEARTBEAT_NAME)


@dataclass(frozen=True)
class ServoScriptConfig:
    """Parameters baked into the rendered program. Times in s, angles in rad."""

    period: float = CB3_PERIOD
    # controller watchdog: stop the program after 1/watchdog_hz s without a package. 10 Hz (100 ms), clearly
    # longer than the host watchdog's 50 ms: the host's STOP (program alive) must win; at 20 Hz the two raced
    # (both ~50 ms) and a busy host lost its program. The arm is stopped sooner anyway, by the STALE fault
    # (40 ms) in servo mode; this watchdog only ends the program of a host that is gone.
    watchdog_hz: float = 10.0
    stale_limit: int = 5  # servo-mode periods without a new counter before FAULT_STALE (< the watchdog's)
    max_step: float = max(UR10.qd_max) * CB3_PERIOD  # rad per command, script-side backstop (fastest joint x period)
    stop_decel: float = 4.0  # rad/s^2 for stopj

    def __post_init__(self):
        for name in ("period", "watchdog_hz", "max_step", "stop_decel"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        if not (isinstance(self.stale_limit, int) and self.stale_limit >= 1):
            raise ValueError(f"stale_limit must be an integer >= 1, got {self.stale_limit!r}")

    @staticmethod
    def for_period(period: float, **kw) -> "ServoScriptConfig":
        """Defaults scaled to a control period (0.008 CB3, 0.002 e-Series)."""
        kw.setdefault("max_step", max(UR10.qd_max) * period)
        # the stale fault (arm stopped, program alive) must come before the controller watchdog (program ends)
        kw.setdefault("stale_limit", max(1, int(0.04 / period + 1e-9)))
        return ServoScriptConfig(period=period, **kw)


def script_template() -> str:
    return SCRIPT_PATH.read_text()


def render_script(config: ServoScriptConfig | None = None) -> str:
    """The program text with every placeholder filled (raises KeyError on an unknown placeholder)."""
    c = config or ServoScriptConfig()
    values = {
        "IN_MODE": IN_MODE,
        "IN_COUNTER": IN_COUNTER,
        **{f"IN_Q{j}": IN_Q0 + j for j in range(6)},
        "IN_SERVO_T": IN_SERVO_T,
        "IN_LOOKAHEAD": IN_LOOKAHEAD,
        "IN_GAIN": IN_GAIN,
        "OUT_STATUS": OUT_STATUS,
        "OUT_LAST_COUNTER": OUT_LAST_COUNTER,
        "OUT_FAULT": OUT_FAULT,
        "OUT_HEARTBEAT": OUT_HEARTBEAT,
        "MODE_IDLE": MODE_IDLE,
        "MODE_SERVO": MODE_SERVO,
        "MODE_STOP": MODE_STOP,
        "MODE_EXIT": MODE_EXIT,
        "STATUS_BOOTING": STATUS_BOOTING,
        "STATUS_READY": STATUS_READY,
        "STATUS_SERVOING": STATUS_SERVOING,
        "STATUS_STOPPED": STATUS_STOPPED,
        "STATUS_FAULT": STATUS_FAULT,
        "STATUS_EXITED": STATUS_EXITED,
        "FAULT_NONE": FAULT_NONE,
        "FAULT_STALE": FAULT_STALE,
        "FAULT_JUMP": FAULT_JUMP,
        "FAULT_BAD_MODE": FAULT_BAD_MODE,
        "WATCHDOG_HZ": f"{c.watchdog_hz:.6g}",
        "STALE_LIMIT": c.stale_limit,
        "MAX_STEP": repr(float(c.max_step)),  # exactly (pi x period is not a short decimal): the text round-trips
        "STOP_DECEL": f"{c.stop_decel:.6g}",
        "SERVO_T_MIN": f"{c.period:.6g}",
    }
    return string.Template(script_template()).substitute(values)


# ---- the script's semantics in Python (for the emulator) ---------------------------------------------------
class RockwalkScriptLogic:
    """The program's semantics, one controller period at a time, line for line with rockwalk_servo.script.

    `motion` is the controller's joint setpoint generator as the emulator models it: an object with `q` (the
    current setpoint, what get_target_joint_positions() returns), `servoj(q)` and `stop(decel)`
    (bridge.rtde.motion.MotionGenerator). Pure Python: no sockets, no threads.

    The program's rtde_set_watchdog call is not part of this loop: it arms the controller's own watchdog, which
    the emulator runs (RockwalkScriptProtocol.on_start -> UrEmulator.set_watchdog); it counts *packages*, not
    counter changes. The STALE fault below is the program's own check, on the counter's value.
    """

    def __init__(self, config: ServoScriptConfig | None = None, period: float | None = None):
        self.config = config or ServoScriptConfig()
        self.period = float(period if period is not None else self.config.period)
        self.status = STATUS_BOOTING
        self.fault = FAULT_NONE
        self.last_counter = 0
        self.stale = 0
        self.beat = 0
        self.servoing = False
        self.running = False
        self.last_q: tuple[float, ...] | None = None
        self.end_reason = ""
        self.messages: list[str] = []

    def start(self, inputs: Mapping[str, Any]) -> dict[str, int]:
        self.status, self.fault = STATUS_READY, FAULT_NONE
        self.last_counter = int(inputs.get(IN_COUNTER_NAME, 0))
        self.stale = self.beat = 0
        self.servoing = False
        self.running = True
        self.end_reason = ""
        self.messages.append("rockwalk_servo: starting")
        return self.outputs()

    def outputs(self) -> dict[str, int]:
        return {
            OUT_STATUS_NAME: self.status,
            OUT_LAST_COUNTER_NAME: self.last_counter,
            OUT_FAULT_NAME: self.fault,
            OUT_HEARTBEAT_NAME: self.beat,
        }

    def _stopj(self, motion) -> None:
        motion.stop(self.config.stop_decel)
        self.servoing = False

    def _end(self, motion, reason: str) -> None:
        if self.servoing:
            self._stopj(motion)
        motion.stop(self.config.stop_decel)
        self.running = False
        self.status = STATUS_EXITED
        self.end_reason = reason
        self.messages.append(f"rockwalk_servo: {reason}")

    def period_step(self, inputs: Mapping[str, Any], motion) -> dict[str, int]:
        """One loop iteration of the program (one controller period)."""
        if not self.running:
            return self.outputs()
        c = self.config
        mode = int(inputs.get(IN_MODE_NAME, 0))
        counter = int(inputs.get(IN_COUNTER_NAME, 0))
        if counter != self.last_counter:
            self.last_counter = counter
            self.stale = 0
        else:
            self.stale += 1
        if mode == MODE_SERVO:
            if self.fault == FAULT_NONE:
                q = tuple(float(inputs.get(n, 0.0)) for n in IN_Q_NAMES)
                if not self.servoing or self.last_q is None:
                    self.last_q = tuple(float(v) for v in motion.q)
                max_step = max(abs(a - b) for a, b in zip(q, self.last_q))
                if self.stale > c.stale_limit:
                    self._stopj(motion)
                    self.fault, self.status = FAULT_STALE, STATUS_FAULT
                    self.messages.append("rockwalk_servo: command counter stale, stopped")
                elif not math.isfinite(max_step) or max_step > c.max_step:
                    self._stopj(motion)
                    self.fault, self.status = FAULT_JUMP, STATUS_FAULT
                    self.messages.append("rockwalk_servo: target jump too large, stopped")
                else:
                    # the program's clamps (rockwalk_servo.script), then servoj(q, 0, 0, t, lookahead, gain)
                    lookahead = min(max(float(inputs.get(IN_LOOKAHEAD_NAME, 0.1)), 0.03), 0.2)
                    gain = min(max(float(inputs.get(IN_GAIN_NAME, 300.0)), 100.0), 2000.0)
                    motion.servoj(q, lookahead, gain)
                    self.last_q = q
                    self.servoing = True
                    self.status = STATUS_SERVOING
        elif mode == MODE_STOP:
            if self.servoing:
                self._stopj(motion)
            self.fault, self.status = FAULT_NONE, STATUS_STOPPED
        elif mode == MODE_EXIT:
            self._end(motion, "exit requested by the host")
            return self.outputs()
        elif mode == MODE_IDLE:
            if self.servoing:
                self._stopj(motion)
            self.fault, self.status = FAULT_NONE, STATUS_READY
        else:
            if self.servoing:
                self._stopj(motion)
            self.fault, self.status = FAULT_BAD_MODE, STATUS_FAULT
        self.beat = 0 if self.beat >= 1_000_000_000 else self.beat + 1
        return self.outputs()


class RockwalkScriptProtocol(RegisterProtocol):
    """The emulator's register protocol for rockwalk_servo.script: RockwalkScriptLogic on the emulator.

    Plug in with UrEmulator(arm, protocols=[RockwalkScriptProtocol]) or emu.register_protocol(...). The
    program's parameters are read back from the uploaded text (watchdog frequency, stale limit, max step,
    deceleration), so the emulator runs exactly what was rendered and sent.
    """

    name = "rockwalk_servo"

    @classmethod
    def matches(cls, script: str) -> bool:
        return f"def {PROGRAM_NAME}(" in script

    def __init__(self, emu, script: str):
        super().__init__(emu, script)
        self.logic = RockwalkScriptLogic(parse_script_config(script, emu.period), period=emu.period)
        self.watchdog = parse_watchdog_call(script)  # (variable, min_frequency, action) or None

    def _write(self, outputs: Mapping[str, int]) -> None:
        for name, value in outputs.items():
            self.emu.write_output(name, int(value))
        for m in self.logic.messages:
            self.emu.log.info("%s", m)
            self.emu.text_message(m)
        self.logic.messages.clear()

    def on_start(self) -> None:
        self._write(self.logic.start({IN_COUNTER_NAME: self.emu.read_input(IN_COUNTER_NAME)}))
        if self.watchdog is not None:  # the program's rtde_set_watchdog(...) line, before its loop
            self.emu.set_watchdog(*self.watchdog)

    def on_period(self, inputs: Mapping[str, Any], updated: frozenset[str] = frozenset()) -> None:
        self._write(self.logic.period_step(inputs, self.emu.motion))
        if not self.logic.running:
            self.emu.script_ended(self.logic.end_reason)

    def on_stop(self) -> None:
        self.logic.running = False
        self.logic.status = STATUS_EXITED
        self._write(self.logic.outputs())


_WATCHDOG_CALL = re.compile(r'^\s*rtde_set_watchdog\(\s*"([A-Za-z_0-9]+)"\s*,\s*([0-9.eE+-]+)\s*(?:,\s*"([A-Za-z]+)"\s*)?\)',
                            re.MULTILINE)


def parse_watchdog_call(script: str) -> tuple[str, float, str] | None:
    """(variable, min_frequency, action) of the program's rtde_set_watchdog call (action defaults to "pause",
    as in the URScript manual), or None when it has none."""
    m = _WATCHDOG_CALL.search(script)
    if m is None:
        return None
    return m.group(1), float(m.group(2)), (m.group(3) or "pause").lower()


def parse_script_config(script: str, period: float) -> ServoScriptConfig:
    """The parameters of a rendered program, read back from its text."""
    def num(pattern: str, default: float) -> float:
        m = re.search(pattern, script)
        return float(m.group(1)) if m else default

    d = ServoScriptConfig.for_period(period)
    return ServoScriptConfig(
        period=num(r"servo_t < ([0-9.eE+-]+):", period),
        watchdog_hz=num(r'rtde_set_watchdog\("[a-z_0-9]+", ([0-9.eE+-]+), "stop"\)', d.watchdog_hz),
        stale_limit=int(num(r"if stale > ([0-9]+):", d.stale_limit)),
        max_step=num(r"elif max_step > ([0-9.eE+-]+):", d.max_step),
        stop_decel=num(r"stopj\(([0-9.eE+-]+)\)", d.stop_decel),
    )


# ---- loading: port 30003 and the dashboard server ---------------------------------------------------------
REALTIME_PORT = 30003
DASHBOARD_PORT = 29999


def upload_script(host: str, text: str, *, port: int = REALTIME_PORT, armed: bool = False, timeout: float = 2.0) -> None:
    """Send a program to the controller's realtime/secondary interface; it starts running at once."""
    check_address_armed(host, armed)
    if not text.strip().startswith("def "):
        raise ValueError("script text must be one URScript program starting with 'def name():'")
    data = (text if text.endswith("\n") else text + "\n").encode("ascii")
    try:
        with socket.create_connection((host, port), timeout=timeout) as s:
            s.sendall(data)
    except OSError as exc:
        raise LinkLost(f"script upload to {host}:{port} failed: {exc}") from exc


class DashboardError(RobotError):
    """The dashboard server refused a command (the reply is in the message)."""


class DashboardClient:
    """A small client of the UR dashboard server (port 29999): one line per command, one line per reply."""

    def __init__(self, host: str, port: int = DASHBOARD_PORT, *, armed: bool = False, timeout: float = 2.0):
        check_address_armed(host, armed)
        if not (timeout > 0):
            raise ValueError(f"timeout must be > 0 s, got {timeout!r}")
        self.host, self.port, self.timeout = host, port, float(timeout)
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as exc:
            raise LinkLost(f"dashboard: cannot connect to {host}:{port}: {exc}") from exc
        self._buf = b""
        self.greeting = self._readline()

    def _readline(self) -> str:
        deadline = time.monotonic() + self.timeout
        while b"\n" not in self._buf:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise LinkLost(f"dashboard {self.host}:{self.port}: no reply within {self.timeout} s")
            self._sock.settimeout(remaining)
            try:
                chunk = self._sock.recv(4096)
            except socket.timeout:
                continue
            except OSError as exc:
                raise LinkLost(f"dashboard {self.host}:{self.port}: {exc}") from exc
            if not chunk:
                raise LinkLost(f"dashboard {self.host}:{self.port} closed the connection")
            self._buf += chunk
            if len(self._buf) > 65536:
                raise LinkLost("dashboard: reply line too long")
        line, self._buf = self._buf.split(b"\n", 1)
        return line.decode("utf-8", "replace").strip()

    def command(self, cmd: str) -> str:
        """Send one command line, return the reply line."""
        if "\n" in cmd or not cmd.strip():
            raise ValueError(f"dashboard command must be one non-empty line, got {cmd!r}")
        try:
            self._sock.sendall((cmd.strip() + "\n").encode("utf-8"))
        except OSError as exc:
            raise LinkLost(f"dashboard {self.host}:{self.port}: {exc}") from exc
        return self._readline()

    def _expect(self, cmd: str, *ok_prefixes: str) -> str:
        reply = self.command(cmd)
        if not any(reply.lower().startswith(p.lower()) for p in ok_prefixes):
            raise DashboardError(f"dashboard {cmd!r} refused: {reply!r}")
        return reply

    def load(self, program: str) -> str:
        return self._expect(f"load {program}", "Loading program")

    def play(self) -> str:
        return self._expect("play", "Starting program")

    def stop(self) -> str:
        return self._expect("stop", "Stopped")

    def pause(self) -> str:
        return self._expect("pause", "Pausing program")

    def power_on(self) -> str:
        return self._expect("power on", "Powering on")

    def power_off(self) -> str:
        return self._expect("power off", "Powering off")

    def brake_release(self) -> str:
        return self._expect("brake release", "Brake releasing")

    def unlock_protective_stop(self) -> str:
        return self._expect("unlock protective stop", "Protective stop releasing")

    def close_safety_popup(self) -> str:
        return self.command("close safety popup")

    def robotmode(self) -> str:
        """'RUNNING', 'IDLE', 'POWER_OFF', ... (the word after 'Robotmode: ')."""
        return self.command("robotmode").split(":", 1)[-1].strip()

    def safetystatus(self) -> str:
        """'NORMAL', 'PROTECTIVE_STOP', ... (the word after 'Safetystatus: ')."""
        return self.command("safetystatus").split(":", 1)[-1].strip()

    def program_state(self) -> str:
        return self.command("programState")

    def close(self) -> None:
        try:
            self._sock.sendall(b"quit\n")
        except OSError:
            pass
        try:
            self._sock.close()
        except OSError:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


__all__ = [
    "SCRIPT_PATH",
    "PROGRAM_NAME",
    "INPUT_NAMES",
    "OUTPUT_REGISTER_NAMES",
    "ServoScriptConfig",
    "RockwalkScriptLogic",
    "RockwalkScriptProtocol",
    "parse_script_config",
    "parse_watchdog_call",
    "render_script",
    "upload_script",
    "DashboardClient",
    "DashboardError",
]
