"""An emulated UR10 controller: RTDE (30004), dashboard (29999) and script upload (30003), backed by a
twin.robot.interfaces.SimulatedArm.

    with UrEmulator(Ur10Arm(...), host="127.0.0.2") as emu:       # serving from construction on
        ...  # ur_rtde or bridge.rtde.client talk to 127.0.0.2

`UrEmulator` is the composition: it owns one of each part, wires them, holds the one lock that serialises
the controller state, and runs the simulation loop. The parts, each testable alone (tests/bridge/rtde/):

    bridge.rtde.controller_state  ControllerState: power, brakes, protective/emergency stop, runtime state
    bridge.rtde.motion            MotionGenerator: the joint setpoint per period (movej, movel, servoj, ...)
    bridge.rtde.rtde_server       RtdeServer (sessions, recipes, packing) and RtdeFields (the input/output values)
    bridge.rtde.script_server     ScriptServer: uploads on the script port
    bridge.rtde.dashboard         the dashboard's wording; UrEmulator is its DashboardTarget (the db_* methods)
    bridge.rtde.protocols         RegisterProtocol (what an uploaded script plugs into), RtdeWatchdogs
    bridge.rtde.ur_rtde_protocol  UrRtdeControlProtocol: ur_rtde's control script

What stays here is what needs more than one part: a program's life (load_script: a protocol is chosen, started,
stopped, its failures turned into runtime exceptions), the faults a test injects (a protective or emergency
stop halts the motion and ends the program), the RTDE watchdogs' actions, and the loop.

Time: one thread steps the simulation in real time, one controller period at a time (500 Hz for controller
major >= 5, else 125 Hz): read the input registers, let the active register protocol (the emulated UR-side
script) turn them into motion, advance the joint setpoint generator by one period (its servoj is
twin.robot.servo_model.ServoJ, the same law bridge.pybullet_backend.PyBulletRobot runs), `arm.set_joint_targets`,
`arm.step(period)`, then publish one data package to every started client whose frequency divides the rate.
Every socket the emulator serves is non-blocking on the send side: a client that stops reading is dropped,
it never stalls the simulation.

Register protocols: the emulator picks the first class in `protocols` whose `matches(script)` is true, then
UrRtdeControlProtocol; the project's servo script (bridge.rtde.script.RockwalkScriptProtocol) plugs in the same
way: pass its class in `protocols=` (or `register_protocol()`).

Emulator-only dashboard commands (`add_dashboard_command(name, action)`): a line equal to `name` (any case)
calls `action()` and its return value is the reply; a real controller answers them "could not understand". The
twin-backed bench (bridge.emulated_bench) adds `emulator release`, `emulator protective stop`, `emulator imu
stop` / `emulator imu start`.

Faults for tests: inject_protective_stop(), inject_emergency_stop() (+ release_emergency_stop()),
drop_link() (reset every client socket), stall() / unstall() (stop / resume publishing, sockets stay open).
A protective stop is cleared via the dashboard ("unlock protective stop"), as on the robot.

Lockstep (`lockstep=True`, a deterministic twin for tests): the simulation advances one controller period per
input data package a client sends, and only then -- the package is that period's command. The packages queue in
arrival order; each tick takes the oldest, writes it into the input registers, and runs the period (watchdogs,
program, motion, arm step) and publishes that period's data package, exactly as the real-time loop does. No
wall clock is read: a client that answers every package with one command (bridge.rtde.backend.RtdeRobot with
lockstep=True) sees the same periods, the same states and the same simulated time whatever the machine's load,
and a controller over it takes the decisions it takes over bridge.pybullet_backend.PyBulletRobot on the same
scene (tests/bridge/test_lockstep.py). A controller that sends nothing gets no period: the simulation waits.

Kinematics and the joint speed limits are twin.model.ur10's (docs/sources.md s5).
"""
from __future__ import annotations

import collections
import logging
import queue
import threading
import time
from typing import Any, Mapping, Sequence

from bridge.rtde import codec, fields
from bridge.rtde.codec import TextMessage
from bridge.rtde.controller_state import JOINT_MODE_RUNNING, ControllerState
from bridge.rtde.dashboard import TcpListener, serve_dashboard
from bridge.rtde.motion import PROGRAM_STOP_DECEL, QD_MAX, MotionGenerator
from bridge.rtde.protocols import (  # noqa: F401 (RegisterProtocol, WATCHDOG_ACTIONS re-exported)
    WATCHDOG_ACTIONS,
    RegisterProtocol,
    RtdeWatchdog,
    RtdeWatchdogs,
    WatchdogAction,
)
from bridge.rtde.rtde_server import RtdeFields, RtdeServer
from bridge.rtde.script_server import ScriptServer, is_program, is_stop_command
from bridge.rtde.ur_rtde_protocol import UrRtdeControlProtocol
from twin.model import ur10_fast
from twin.robot.interfaces import RobotMode, RuntimeState, SafetyMode, SimulatedArm

log = logging.getLogger(__name__)

#: Hz above which a sender thread takes the data packages (UrEmulator(sender_thread=True)): at 500 Hz it let the
#: emulated bench's clock keep 0.93-0.97 of real time instead of 0.87-0.91 on the 2-core machine (2026-12-22); at
#: 125 Hz the simulation keeps time without it and the packages came more evenly inline (interval max 25-31 against
#: 43-49 ms in two runs each, benchmarks/bench_live.py)
SENDER_MIN_HZ = 250.0

#: the arm's servo caps, one tuple passed every period (twin.sim.arm.Ur10Arm checks a repeated tuple once)
_QD_CAPS = tuple(float(x) for x in QD_MAX)

#: outputs a controller publishes that the emulator does not model: fixed, plausible values
STATIC_OUTPUTS: Mapping[str, Any] = {
    "speed_scaling": 1.0, "target_speed_fraction": 1.0, "actual_main_voltage": 48.0, "actual_robot_voltage": 48.0,
    "actual_joint_voltage": (48.0,) * 6, "joint_temperatures": (30.0,) * 6, "joint_mode": (JOINT_MODE_RUNNING,) * 6,
    "tool_temperature": 30.0, "analog_io_types": 0,
}
#: a controller publishing more than this many periods late restarts its clock (an "overrun", counted)
OVERRUN_PERIODS = 5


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
        lockstep: bool = False,
        start: bool = True,
        sender_thread: bool = False,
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
        #: the realtime loop hands its data packages to a sender thread (see _run), at rates above
        #: SENDER_MIN_HZ; for a process that owns the emulator and keeps its thread switch interval short
        #: (`rockwalk emulate-ur`: with Python's default 5 ms the sender waits for the interpreter while a late
        #: simulation thread holds it)
        self.sender_thread = bool(sender_thread) and self.frequency > SENDER_MIN_HZ
        for name, port in (("rtde_port", rtde_port), ("dashboard_port", dashboard_port), ("script_port", script_port)):
            if not (isinstance(port, int) and 0 <= port < 65536):
                raise ValueError(f"{name} must be 0..65535 (0 = any free port), got {port!r}")
        self.realtime = realtime
        self.lockstep = bool(lockstep)
        self._commands: collections.deque = collections.deque()  # lockstep: input packages not yet ticked
        self._command_cv = threading.Condition()
        self.log = logger or log
        self.protocol_classes: list[type[RegisterProtocol]] = list(protocols) + [UrRtdeControlProtocol]

        # one lock for the whole controller state: the simulation thread, the RTDE, dashboard and script
        # connections and the test's calls all go through it
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._stalled = threading.Event()
        # the parts
        self.state = ControllerState()
        q0 = tuple(float(x) for x in arm.joint_positions())
        self.motion = MotionGenerator(q0, self.period)
        self.rtde_fields = RtdeFields(STATIC_OUTPUTS)
        self.rtde_server = RtdeServer(self.frequency, self.controller_version, self.rtde_fields, lock=self._lock,
                                      logger=self.log)
        if self.lockstep:
            self.rtde_server.input_hook = self._queue_command
        self.script_server = ScriptServer(self.load_script, logger=self.log)
        self.rtde_watchdogs = RtdeWatchdogs()  # rtde_set_watchdog of the running program
        # the running program
        self.script_protocol: RegisterProtocol | None = None
        self.scripts_received = 0
        # the arm as last measured, and the TCP pose of the previous period (for actual_TCP_speed)
        self.actual_q = q0
        self._prev_tcp = None  # the last period's tool0 (R rows, p), for actual_TCP_speed
        # statistics
        self.ticks = 0
        self.overruns = 0
        self.packages_sent = 0
        self.max_lateness = 0.0
        self._update_outputs(publish_time=0.0)
        self._extra_commands: dict[str, Any] = {}

        self._listeners: list[TcpListener] = []
        self._sim_thread: threading.Thread | None = None
        self._outbox: queue.SimpleQueue | None = None  # the realtime loop's packages for its sender thread
        self.rtde: TcpListener | None = None
        self.dashboard: TcpListener | None = None
        self.script: TcpListener | None = None
        try:
            self.rtde = TcpListener(host, rtde_port, self.rtde_server.serve, "rtde")
            self._listeners.append(self.rtde)
            self.dashboard = TcpListener(host, dashboard_port, serve_dashboard(self), "dashboard")
            self._listeners.append(self.dashboard)
            self.script = TcpListener(host, script_port, self.script_server.serve, "script")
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
        with self._command_cv:
            self._command_cv.notify_all()
        self.rtde_server.stop()
        self.script_server.stop()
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

    # ---- the controller state, read-only views (ControllerState holds it) ----------------------------------
    @property
    def robot_mode(self) -> RobotMode:
        return self.state.robot_mode

    @property
    def safety_mode(self) -> SafetyMode:
        return self.state.safety_mode

    @property
    def runtime_state(self) -> RuntimeState:
        return self.state.runtime_state

    @property
    def protective_stop(self) -> bool:
        return self.state.protective_stop

    @property
    def emergency_stop(self) -> bool:
        return self.state.emergency_stop

    @property
    def loaded_program(self) -> str:
        return self.state.loaded_program

    @property
    def can_run(self) -> bool:
        return self.state.can_run

    @property
    def watchdogs(self) -> dict[str, RtdeWatchdog]:
        """The running program's RTDE watchdogs, by input name."""
        return self.rtde_watchdogs.active

    @property
    def watchdog_trips(self) -> collections.deque[tuple[float, str, WatchdogAction]]:
        """(controller time, variable, action) of each watchdog trip, newest last."""
        return self.rtde_watchdogs.trips

    @property
    def messages_received(self) -> list[TextMessage]:
        """Text messages the RTDE clients sent."""
        return self.rtde_server.messages_received

    @property
    def clients(self) -> int:
        """RTDE connections open now."""
        return self.rtde_server.session_count

    # ---- faults ----------------------------------------------------------------------------------------------
    def inject_protective_stop(self) -> None:
        with self._lock:
            self.state.trip_protective_stop()
            self._halt("protective stop")

    def inject_emergency_stop(self) -> None:
        with self._lock:
            self.state.press_emergency_stop()
            self._halt("emergency stop")

    def release_emergency_stop(self) -> None:
        """The e-stop button released: safety back to normal, the arm stays powered off until "power on"."""
        with self._lock:
            self.state.release_emergency_stop()

    def drop_link(self) -> None:
        """Reset every client connection (RTDE, dashboard, script) at once; listeners stay open."""
        self.rtde_server.close_sessions()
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

    # ---- what register protocols use -------------------------------------------------------------------------
    def write_output(self, name: str, value: Any) -> None:
        self.rtde_fields.write_output(name, value)

    def read_output(self, name: str) -> Any:
        with self._lock:
            return self.rtde_fields.outputs[name]

    def read_input(self, name: str) -> Any:
        with self._lock:
            return self.rtde_fields.inputs[name]

    def write_inputs(self, values: Mapping[str, Any]) -> None:
        """What one client data package does: set the inputs, and mark each of them *updated* this period
        (even when a value repeats); protocols see the names in on_period(inputs, updated), watchdogs count them."""
        with self._lock:
            self.rtde_fields.write_inputs(values)

    def set_watchdog(self, variable: str, min_frequency: float, action: str = WatchdogAction.PAUSE) -> None:
        """rtde_set_watchdog(variable_name, min_frequency, action), as the running script calls it.

        Replaces an earlier watchdog on the same variable; min_frequency 0 removes it (the emulator's reading of
        what some programs do to disable one). Removed with every other watchdog when the program stops."""
        if variable not in fields.INPUTS:
            raise ValueError(f"rtde_set_watchdog: {variable!r} is not an RTDE input")
        with self._lock:
            wd = self.rtde_watchdogs.set(variable, min_frequency, action)
            if wd is not None:
                self.log.info("emulator: RTDE watchdog on %s: %g Hz, %s", variable, wd.min_frequency, wd.action)

    def text_message(self, text: str, level: int = codec.MessageLevel.INFO) -> None:
        self.rtde_server.broadcast(text, level)

    def script_ended(self, reason: str) -> None:
        """Called by a protocol when its script returns."""
        self._end_script(reason)

    # ---- the program -----------------------------------------------------------------------------------------
    def _run_watchdogs(self, updated: frozenset[str]) -> None:
        wd = self.rtde_watchdogs.period(updated, self.period, now=self.arm.time)
        if wd is None:
            return
        stop = wd.action is WatchdogAction.STOP
        why = (f"RTDE watchdog: input {wd.variable} not updated for {wd.window:.3f} s "
               f"(min frequency {wd.min_frequency:g} Hz)")
        self.log.warning("emulator: %s: program %s", why, "stopped" if stop else "paused")
        self.text_message(f"{why}: program {'stopped' if stop else 'paused'}", codec.MessageLevel.ERROR)
        self.motion.stop(PROGRAM_STOP_DECEL)  # the arm decelerates to rest
        if stop:
            self._end_script(why)
        else:
            self.state.pause()

    def _runtime_exception(self, proto: RegisterProtocol, exc: Exception, when: str) -> None:
        """A script failed (e.g. servoj with a NaN argument, a bad rtde_set_watchdog): a runtime exception on the
        robot. The arm decelerates, the program ends."""
        self.log.error("emulator: script (%s) runtime exception %s: %s", proto.name, when, exc)
        self.text_message(f"runtime exception: {exc}", level=codec.MessageLevel.ERROR)
        self.motion.stop(PROGRAM_STOP_DECEL)
        self._end_script(f"runtime exception: {exc}")

    def _end_script(self, reason: str) -> None:
        proto = self.script_protocol
        self.script_protocol = None
        self.rtde_watchdogs.clear()  # "All watchdogs are removed on program stop"
        if proto is not None:
            self.log.info("emulator: script (%s) ended: %s", proto.name, reason)
            try:
                proto.on_stop()
            except Exception:
                self.log.exception("register protocol on_stop failed")
        self.state.stop_program()

    def load_script(self, script: str) -> None:
        """A URScript program arrived on the script port: it replaces the running one and starts (if it can)."""
        with self._lock:
            self.scripts_received += 1
            if not is_program(script):  # a one-line command sent to the secondary/realtime interface
                if is_stop_command(script):
                    self.motion.stop(PROGRAM_STOP_DECEL)
                self.log.info("emulator: script line %r", script.strip()[:80])
                return
            if self.script_protocol is not None:
                self._end_script("replaced by a new script")
            if not self.state.can_run:
                self.log.warning("emulator: script refused (robot not running / safety stop)")
                self.text_message("script not started: the robot cannot run", codec.MessageLevel.ERROR)
                return
            cls = next((c for c in self.protocol_classes if c.matches(script)), None)
            if cls is None:
                self.log.warning("emulator: no register protocol matches the uploaded script; it runs idle")
                self.state.start_program()
                return
            self.motion.hold(self.motion.q)
            proto = cls(self, script)
            self.script_protocol = proto
            self.state.start_program()
            try:
                proto.on_start()
            except ValueError as exc:
                self._runtime_exception(proto, exc, "at start")
                return
            self.log.info("emulator: script started (%s)", proto.name)

    # ---- DashboardTarget (bridge.rtde.dashboard) -------------------------------------------------------------
    def db_load(self, program: str) -> bool:
        with self._lock:
            return self.state.load_program(program)

    def db_play(self) -> bool:
        with self._lock:
            resuming = self.state.runtime_state is RuntimeState.PAUSED  # e.g. a script paused by its watchdog
            if not self.state.play():
                return False
            if resuming:
                self.rtde_watchdogs.reset()
            return True

    def db_stop(self) -> None:
        with self._lock:
            self.motion.stop(PROGRAM_STOP_DECEL)
            self._end_script("stopped from the dashboard")

    def db_pause(self) -> bool:
        with self._lock:
            if not self.state.pause():
                return False
            self.motion.stop(PROGRAM_STOP_DECEL)
            return True

    def db_power(self, on: bool) -> None:
        with self._lock:
            if on:
                self.state.power_on()
            else:
                self.state.power_off()
                self._halt("powered off")

    def db_brake_release(self) -> None:
        with self._lock:
            self.state.release_brakes()

    def db_unlock_protective_stop(self) -> bool:
        with self._lock:
            return self.state.unlock_protective_stop()

    def db_program_state(self) -> tuple[str, str]:
        with self._lock:
            prog = self.state.loaded_program or ("<rtde script>" if self.script_protocol else "")
            return self.state.program_state(), prog

    def db_robot_mode(self) -> str:
        return self.state.robot_mode.name

    def db_safety_mode(self) -> str:
        return self.state.safety_mode.name

    def db_running(self) -> bool:
        return self.state.playing

    def db_polyscope_version(self) -> str:
        v = ".".join(str(x) for x in self.controller_version)
        return f"URSoftware {v} (emulated)"

    def db_loaded_program(self) -> str:
        return self.state.loaded_program

    def add_dashboard_command(self, name: str, action) -> None:
        """An emulator-only dashboard command: the line `name` (case-insensitive) runs `action()`, which returns
        the reply line."""
        if not name.strip() or "\n" in name:
            raise ValueError(f"dashboard command must be one non-empty line, got {name!r}")
        self._extra_commands[" ".join(name.lower().split())] = action

    def db_extra(self, line: str) -> str | None:
        action = self._extra_commands.get(" ".join(line.lower().split()))
        return None if action is None else str(action())

    # ---- simulation loop -------------------------------------------------------------------------------------
    def _queue_command(self, values: Mapping[str, Any]) -> None:
        """Lockstep: a client's input package, the command of the next period (RtdeServer.input_hook)."""
        with self._command_cv:
            self._commands.append(dict(values))
            self._command_cv.notify()

    def _run_lockstep(self) -> None:
        while not self._stop.is_set():
            with self._command_cv:
                while not self._commands and not self._stop.is_set():
                    self._command_cv.wait(0.05)
                if self._stop.is_set():
                    return
                values = self._commands.popleft()
            self.write_inputs(values)
            try:
                self._tick()
            except Exception:
                self.log.exception("emulator: simulation tick failed; stopping the simulation loop")
                return

    def _run(self) -> None:
        if self.lockstep:
            self._run_lockstep()
            return
        if not self.sender_thread:
            self._run_realtime()
            return
        # the data packages leave from a thread of their own: a send to a loopback client costs 0.1-0.4 ms of
        # the kernel's time on this 2-core machine (its receive path runs in the sender's call), a fifth of a
        # 500 Hz period the simulation needs; the order of the packages is kept (one FIFO, one sender)
        self._outbox = queue.SimpleQueue()
        sender = threading.Thread(target=self._send_loop, args=(self._outbox,), name="ur-emulator-send", daemon=True)
        sender.start()
        try:
            self._run_realtime()
        finally:
            self._outbox.put(None)
            sender.join(timeout=5.0)
            self._outbox = None

    def _send_loop(self, outbox) -> None:
        while True:
            packets = outbox.get()
            if packets is None:
                return
            self._send(packets)

    def _send(self, packets) -> None:
        for s, pkt in packets:
            if s.send(pkt):
                self.packages_sent += 1

    def _run_realtime(self) -> None:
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
                if late > OVERRUN_PERIODS * T:
                    self.overruns += 1
                    next_t = time.monotonic()

    def tick(self) -> None:
        """One controller period by hand (for deterministic tests of an emulator built with start=False)."""
        if self._sim_thread is not None:
            raise RuntimeError("tick: the simulation thread is running (built with start=True)")
        self._tick()

    def _tick(self) -> None:
        with self._lock:
            inputs = self.rtde_fields.inputs
            updated = self.rtde_fields.take_updated()
            if self.state.playing:
                self._run_watchdogs(updated)
            proto = self.script_protocol
            if proto is not None and self.state.playing:
                try:
                    proto.on_period(inputs, updated)
                except ValueError as exc:
                    self._runtime_exception(proto, exc, "in its loop")
            if not self.state.can_run:
                self.motion.hold(self.actual_q)
            self.motion.step()
            q_set = self.motion.q.copy()
        try:
            self.arm.set_joint_targets(tuple(q_set), _QD_CAPS)
        except ValueError as exc:  # e.g. a target beyond a joint limit: the robot would protective-stop
            self.log.error("emulator: joint target refused by the arm (%s)", exc)
            self.inject_protective_stop()
            self.arm.set_joint_targets(self.actual_q, _QD_CAPS)
        self.arm.step(self.period)
        with self._lock:
            self.ticks += 1
            self.actual_q = tuple(float(x) for x in self.arm.joint_positions())
            self._update_outputs(publish_time=self.arm.time)
            if self._stalled.is_set():
                return
            packets = self.rtde_server.packets(self.ticks)
        outbox = self._outbox
        if outbox is not None:
            if packets:
                outbox.put(packets)
            return
        self._send(packets)

    def _update_outputs(self, publish_time: float) -> None:
        """The outputs of this period: the arm as measured, the motion's setpoint, the controller state."""
        o = self.rtde_fields.outputs
        q = self.actual_q
        m = self.motion
        # plain floats (twin.model.ur10_fast: = ur10.fk / matrix_to_rotvec to 1e-12, tests/model/test_ur10_fast.py):
        # at 500 Hz the numpy versions were a third of the emulated bench's period
        R, p = ur10_fast.fk_rows(q)
        prev = self._prev_tcp
        if prev is not None:
            (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = R
            (e0, e1, e2), (f0, f1, f2), (g0, g1, g2) = prev[0]
            inv = 1.0 / self.period
            # R @ R_prev.T, row by row
            dr = ur10_fast.rotvec_of_rows(
                (a0 * e0 + a1 * e1 + a2 * e2, a0 * f0 + a1 * f1 + a2 * f2, a0 * g0 + a1 * g1 + a2 * g2),
                (b0 * e0 + b1 * e1 + b2 * e2, b0 * f0 + b1 * f1 + b2 * f2, b0 * g0 + b1 * g1 + b2 * g2),
                (c0 * e0 + c1 * e1 + c2 * e2, c0 * f0 + c1 * f1 + c2 * f2, c0 * g0 + c1 * g1 + c2 * g2))
            pp = prev[1]
            o["actual_TCP_speed"] = ((p[0] - pp[0]) * inv, (p[1] - pp[1]) * inv, (p[2] - pp[2]) * inv,
                                     dr[0] * inv, dr[1] * inv, dr[2] * inv)
        self._prev_tcp = (R, p)
        o["timestamp"] = float(publish_time)
        o["actual_execution_time"] = 0.0
        o["actual_q"] = q
        o["actual_qd"] = tuple(float(x) for x in self.arm.joint_velocities())
        o["target_q"] = tuple(float(x) for x in m.q)
        o["target_qd"] = tuple(float(x) for x in m.qd)
        o["target_qdd"] = tuple(float(x) for x in m.qdd)
        o["actual_TCP_pose"] = (*p, *ur10_fast.rotvec_of_rows(*R))
        o["target_TCP_pose"] = ur10_fast.tcp_pose(m.q)
        o.update(self.state.status_outputs())
        self.rtde_fields.echo_inputs()


__all__ = [
    "MotionGenerator",
    "RegisterProtocol",
    "UrEmulator",
    "UrRtdeControlProtocol",
    "parse_controller_version",
]
