"""`RtdeRobot`: the Robot interface on a UR10 (or the emulator) over RTDE, driving rockwalk_servo.script.

    with RtdeRobot("127.0.0.2") as r:          # a non-loopback host needs armed=True
        st = r.sync()                          # blocks until the next data package (one period)
        r.servo_j(q)                           # through the safety filter, into the input registers
        r.move_j(goal)                         # twin.robot.streaming.StreamingRobot on top of sync/servo_j

Connection: bridge.rtde.client.RtdeClient (C1) on port 30004; output recipe OUTPUT_FIELDS at the controller
rate (125 Hz CB3 / 500 Hz e-Series, from the controller version unless `period` is given), input recipe
bridge.rtde.script.INPUT_NAMES; the program is rendered for that period and uploaded to port 30003.

Errors (all twin.robot.interfaces.RobotError): ProtectiveStop when the controller reports one (the controller has
stopped the arm; the host stops commanding), NotRunning when robot_mode is not RUNNING or runtime_state not
PLAYING (e.g. the program ended: `restart_program()`), LinkLost when the link drops (EOF/reset: at once) or
stalls (no package within the stall window: `stall_timeout` s or `stall_periods` periods; default max(2
periods, 0.25 s), bridge.rtde.client.stall_window -- the watchdogs below protect the arm meanwhile),
SafetyViolation when the filter refuses a command or the program reports a fault (stale counter, jump),
WatchdogTripped (a SafetyViolation) on the first servo_j after a host watchdog trip, ControllerRefused when the
controller refuses the RTDE set-up (protocol version, a recipe, the start), RobotClosed after close() (stop()
and close() then do nothing).

Watchdogs: the program arms the controller's rtde_set_watchdog on the counter register (stop the program
after 100 ms without a package; the program's STALE fault stops the arm after 40 ms in servo mode). On the
host, a small thread (`keepalive=True`) (a) polls the host watchdog (bridge.safety.HostWatchdog, the trip the
PyBullet backend shares), which sends STOP when servoing and no servo_j came for `watchdog_timeout` (50 ms) and
(b) while not servoing (IDLE/STOP) refreshes the registers every 20 ms so an idle host does not trip the
controller watchdog. If the host process dies, both stop and the controller's watchdog stops the arm.

Time: `clock` is a twin.robot.clock.WallClock (the UR10 runs on wall time); the watchdog, the keepalive and the
program start's deadline read it, and a controller given `robot.clock` paces on it. A test that ticks an
emulator in lockstep with the client passes `clock=` (the emulator's time) instead, so that the watchdogs and
the controller see the simulation's time, not the test's pauses.

Lockstep (`lockstep=True`, against an emulator built with UrEmulator(lockstep=True)): every data package the host
sends is one period's command and the emulator ticks once per package, so the host must send exactly one per
period. Here: sync() re-sends the last registers unchanged (the same counter: no new command, as the program
sees a host that sent nothing) when nothing was sent since the last package, and returns the package of that
very period (the one answering the last send, by the client's package count: never an older one still in
flight); `clock` is the controller's time as the packages carry it (their timestamp: the simulation's), no
keepalive thread runs, and the host watchdog is polled in sync() on that clock (as PyBulletRobot polls it).
Nothing reads the wall clock, so a controller over this path takes the decisions it takes over PyBulletRobot on
the same scene (tests/bridge/test_lockstep.py).

Holding while busy (`hold_grace`, default 0: off): a controller that holds the arm still (it sends the same
target again and again) and then spends a while computing (the rock-and-walk controller plans a relocation's
IK in tens of ms, on the wall clock) would otherwise trip the host watchdog (50 ms) and the program's STALE
fault (40 ms) although nothing moves. With hold_grace > 0 the keepalive thread re-sends that unchanged target
(a new counter, the same joints: the arm keeps holding) and feeds the host watchdog, for at most hold_grace s
after the last servo_j. A stream whose target was changing (the arm moving) is never continued: when it
stops, the watchdogs trip as before; and a host that is stopped or dead continues nothing (the keepalive is
one of its threads): the program's STALE fault and the controller watchdog stop the arm.
"""
from __future__ import annotations

import threading
import time
from typing import Sequence

from bridge.rtde import script as rs
from bridge.rtde.client import RtdeClient, check_stall_arguments
from bridge.rtde.codec import RtdeError
from bridge.safety import SafetyConfig, SafetyFilter, check_address_armed, check_state
from twin.robot.clock import WallClock
from twin.robot.interfaces import (
    CB3_PERIOD,
    E_SERIES_PERIOD,
    LinkLost,
    NotRunning,
    RobotError,
    RobotState,
    SafetyViolation,
    WatchdogTripped,
)
from twin.robot.streaming import StreamingRobot
from twin.robot.servo_model import check_servo_parameters

OUTPUT_FIELDS = (
    "timestamp",
    "actual_q",
    "actual_qd",
    "target_q",
    "actual_TCP_pose",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "safety_status_bits",
    *rs.OUTPUT_REGISTER_NAMES,
)
PROTECTIVE_STOP_BIT = 1 << 2
EMERGENCY_STOP_BIT = 1 << 7
KEEPALIVE_INTERVAL = 0.02  # s between register refreshes while not servoing
WATCHDOG_POLL = 0.005  # s


class ControllerRefused(RobotError):
    """The controller refused the RTDE set-up: no common protocol version, a recipe (NOT_FOUND / IN_USE fields),
    or the start of synchronisation. The RTDE client's error (bridge.rtde.codec.RtdeError) is its cause."""


def period_for_version(version: Sequence[int] | None) -> float:
    """0.008 s for controller major <= 3 (CB3), else 0.002 s."""
    major = version[0] if version else 5
    return CB3_PERIOD if major <= 3 else E_SERIES_PERIOD


class LinkTiming:
    """The servo stream's timing, host side (time.monotonic), while servoing:

    t_host / stamp  each package's arrival time and the controller's own timestamp in it (the controller's clock:
              an emulator's simulated time), which maps host times onto the controller's (`to_controller`)
    arrival   the packages' arrival intervals (the loop's period as the host sees it)
    response  from a package's arrival (sync() returned) to the servo_j answering it being sent
    late      the package of period n+1 carries in LAST_COUNTER the counter the program read in period n+1: the
              command answering package n if it came in time, else an older one (that command missed its
              period: the program re-used the previous target). `late` counts such packages; `late_run` is the
              longest run of them in a row (periods without a fresh command)
    """

    def __init__(self):
        self.t_host: list[float] = []
        self.stamp: list[float] = []
        self.response: list[float] = []
        self.late = 0
        self.on_time = 0
        self.late_run = 0
        self._run = 0
        self._t_pkg: float | None = None
        self._answer: int | None = None  # the counter of the command answering the previous package

    def on_package(self, t: float, timestamp: float, last_counter: int, servoing: bool) -> None:
        if servoing:
            self.t_host.append(t)
            self.stamp.append(timestamp)
            if self._answer is not None:
                if last_counter < self._answer:
                    self.late += 1
                    self._run += 1
                    self.late_run = max(self.late_run, self._run)
                else:
                    self.on_time += 1
                    self._run = 0
        self._t_pkg = t
        self._answer = None

    def on_servo(self, t: float, counter: int) -> None:
        if self._answer is None and self._t_pkg is not None:
            self.response.append(t - self._t_pkg)
        self._answer = counter

    def to_controller(self, t_host):
        """Host time(s) -> the controller's timestamp: interpolated between the packages', beyond them advancing
        as the host's clock (nan before any package)."""
        import numpy as np

        t = np.asarray(t_host, dtype=float)
        if len(self.t_host) < 2:
            return np.full(np.shape(t), np.nan)
        th, st = np.asarray(self.t_host), np.asarray(self.stamp)
        out = np.interp(t, th, st)
        out = np.where(t > th[-1], st[-1] + (t - th[-1]), out)
        return np.where(t < th[0], st[0] - (th[0] - t), out)

    def figures(self) -> dict:
        """p50 / p99 / max of the arrival interval, the controller's timestamp interval and the response, ms (the
        intervals of consecutive servoing packages only); the late commands' count and fraction."""
        import numpy as np

        th, st = np.asarray(self.t_host), np.asarray(self.stamp)
        dst = np.diff(st)
        keep = dst < 0.5  # not across a pause in servoing (a move_j between two servo streams)
        series = {"arrival": np.diff(th)[keep], "timestamp": dst[keep], "response": np.asarray(self.response)}
        out: dict = {"packages": len(self.t_host)}
        for name, a in series.items():
            a = np.asarray(a, dtype=float) * 1e3
            out[f"{name}_ms"] = ({"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
                                  "max": float(a.max())} if a.size else None)
        n = self.late + self.on_time
        out.update(late=self.late, late_fraction=self.late / n if n else None, late_run=self.late_run)
        return out


class PackageClock:
    """Lockstep time: the timestamp of the last data package the robot took (the controller's, i.e. the
    emulator's simulated time); sleep_until(t) syncs period by period until then (as PyBulletRobot's SimClock)."""

    def __init__(self, robot: "RtdeRobot"):
        self._robot = robot

    def now(self) -> float:
        st = getattr(self._robot, "_state", None)
        return float(st.timestamp) if st is not None else 0.0

    def sleep_until(self, t: float) -> None:
        from twin.robot.clock import TIME_EPS

        while self.now() < t - TIME_EPS:
            self._robot.sync()


class RtdeRobot(StreamingRobot):
    """The Robot interface over RTDE. See the module docstring."""

    def __init__(
        self,
        host: str,
        *,
        armed: bool = False,
        period: float | None = None,
        safety: SafetyConfig | SafetyFilter | None = None,
        rtde_port: int = 30004,
        script_port: int = rs.REALTIME_PORT,
        timeout: float = 2.0,
        stall_periods: float | None = None,
        stall_timeout: float | None = None,
        keepalive: bool = True,
        upload: bool = True,
        script_config=None,  # rs.ServoScriptConfig, or a function of the period returning one
        lookahead_time: float = 0.1,
        gain: float = 300.0,
        kinematics=None,
        clock=None,
        hold_grace: float = 0.0,
        lockstep: bool = False,
    ):
        check_address_armed(host, armed)  # before any connection attempt
        check_servo_parameters(lookahead_time, gain)
        check_stall_arguments(stall_periods, stall_timeout)
        if period is not None and period not in (CB3_PERIOD, E_SERIES_PERIOD):
            raise ValueError(f"period must be {CB3_PERIOD} (CB3) or {E_SERIES_PERIOD} (e-Series) s, got {period!r}")
        self.host = host
        self.armed = armed
        self.timeout = float(timeout)
        self.lookahead_time = float(lookahead_time)
        self.gain = float(gain)
        self._script_port = script_port
        if kinematics is not None:
            self.kinematics = kinematics
        self.lockstep = bool(lockstep)
        if self.lockstep:
            if clock is not None:
                raise ValueError("lockstep: the clock is the packages' (PackageClock); do not pass one")
            keepalive = False  # one command per period, from the controller only
            clock = PackageClock(self)
        self._sends = 0  # input packages sent (lockstep: the emulator's periods asked for)
        self._sent_since_package = False
        self._last_values: list | None = None
        self.clock = clock if clock is not None else WallClock()
        if not (isinstance(hold_grace, (int, float)) and 0.0 <= hold_grace <= 2.0):
            raise ValueError(f"hold_grace must be in [0, 2] s, got {hold_grace!r}")
        self.hold_grace = float(hold_grace)
        self._holding = False  # the last two servo_j targets were equal (the arm held still)
        self._last_servo_t = 0.0
        self.hold_refreshes = 0  # registers re-sent by the keepalive while the controller was busy holding
        self.timing = LinkTiming()
        self._lock = threading.Lock()
        self._counter = 0
        self._mode = rs.MODE_IDLE
        self._last_send_t = 0.0
        self._target: tuple[float, ...] = (0.0,) * 6
        self._closed = False
        self._thread: threading.Thread | None = None
        self._thread_stop = threading.Event()
        self.sent = 0
        self.faults_seen: list[str] = []

        try:
            self.client = RtdeClient(host, rtde_port, timeout, stall_periods=stall_periods,
                                     stall_timeout=stall_timeout)
        except RtdeError as exc:
            raise ControllerRefused(f"RTDE set-up with {host}:{rtde_port} refused: {exc}") from exc
        try:
            self.period = float(period or period_for_version(self.client.controller_version))
            self._setup_filter(safety)
            # the program's stopj decelerates as the safety config's stop() does (PyBulletRobot's ramp)
            if callable(script_config):  # a factory of the controller's period (known once connected)
                script_config = script_config(self.period)
            self.script_config = script_config or rs.ServoScriptConfig.for_period(
                self.period, stop_decel=float(self.filter.config.stop_decel))
            self.out_recipe = self.client.send_output_setup(list(OUTPUT_FIELDS), frequency=1.0 / self.period)
            self.in_recipe = self.client.send_input_setup(list(rs.INPUT_NAMES))
            self.client.start()
            if self.lockstep:  # the first period is asked for like every other one
                self._send(rs.MODE_IDLE, self._target)
            self._state = self._to_state(self._receive(self.timeout))
            self._target = tuple(self._state.q)
            self._send(rs.MODE_IDLE, self._target)
            if upload:
                self.start_program()
            if keepalive:
                self._thread = threading.Thread(target=self._keepalive, name=f"rtde-robot-{host}", daemon=True)
                self._thread.start()
        except RtdeError as exc:  # a recipe or the start refused (the client's own errors, not RobotErrors)
            self._shutdown_client()
            raise ControllerRefused(f"RTDE set-up with {host}:{rtde_port} refused: {exc}") from exc
        except BaseException:
            self._shutdown_client()
            raise

    @property
    def watchdog_trips(self) -> int:
        """Host watchdog trips so far (bridge.safety.HostWatchdog.trips)."""
        return self.filter.watchdog.trips

    @property
    def counter(self) -> int:
        """The command counter of the last package sent (the program's COUNTER register)."""
        return self._counter

    def _setup_filter(self, safety) -> None:
        if isinstance(safety, SafetyFilter):
            if abs(safety.period - self.period) > 1e-12:
                raise ValueError(f"safety filter period {safety.period} s differs from the robot's {self.period} s")
            self.filter = safety
        else:
            self.filter = SafetyFilter(safety or SafetyConfig(), self.period, fk=self.kinematics.fk)
        self.joint_speed_caps = tuple(float(v) for v in self.filter.config.speed_caps)
        self.tcp_speed_cap = float(self.filter.config.tcp_speed_max)

    # ---- program ----------------------------------------------------------------------------------------
    def start_program(self, wait: bool = True) -> None:
        """Upload the servo program to port 30003 and (by default) wait until it reports READY and PLAYING."""
        self.check_open("start_program")
        with self._lock:
            self._mode = rs.MODE_IDLE
        self.filter.reset()
        self._send(rs.MODE_IDLE, self._state.q)
        rs.upload_script(self.host, rs.render_script(self.script_config), port=self._script_port,
                         armed=self.armed, timeout=self.timeout)
        if not wait:
            return
        deadline = self.clock.now() + self.timeout
        while True:
            pkg = self._receive(self.timeout)
            st = self._to_state(pkg)
            self._state = st
            status = int(pkg[rs.OUT_STATUS_NAME])
            if st.can_move and status in (rs.STATUS_READY, rs.STATUS_SERVOING, rs.STATUS_STOPPED):
                self._target = tuple(st.target_q)
                return
            if self.clock.now() > deadline:
                check_state(st)
                raise NotRunning(f"the servo program did not report READY within {self.timeout} s "
                                 f"(status {rs.STATUS_NAMES.get(status, status)})")
            self._send(rs.MODE_IDLE, st.q)  # keep the counter moving while it starts

    restart_program = start_program

    # ---- registers --------------------------------------------------------------------------------------
    def _send(self, mode: int, q: Sequence[float]) -> None:
        with self._lock:
            self._send_locked(mode, q)

    def _send_locked(self, mode: int, q: Sequence[float]) -> None:
        self._counter = (self._counter + 1) % rs.COUNTER_WRAP
        values = [mode, self._counter, *[float(v) for v in q], self.period, self.lookahead_time, self.gain]
        self.client.send(self.in_recipe, values)
        self._sends += 1
        self._sent_since_package = True
        self._last_values = values
        self._mode = mode
        self._last_send_t = self.clock.now()
        self.sent += 1

    def _stop_locked(self) -> None:
        self._send_locked(rs.MODE_STOP, self._target)

    def _keepalive(self) -> None:
        while not self._thread_stop.wait(WATCHDOG_POLL):
            try:
                with self._lock:
                    now = self.clock.now()
                    if self._mode == rs.MODE_SERVO:
                        if (self._holding and now - self._last_servo_t <= self.hold_grace
                                and now - self._last_send_t > KEEPALIVE_INTERVAL):
                            self._send_locked(rs.MODE_SERVO, self._target)  # the same joints: still holding
                            self.filter.watchdog.feed(now)
                            self.hold_refreshes += 1
                        self.filter.watchdog.poll(now, self._stop_locked)
                    elif now - self._last_send_t > KEEPALIVE_INTERVAL:
                        self._send_locked(self._mode, self._target)
            except RobotError:
                return  # the link is gone: sync() reports it

    def _receive(self, timeout: float | None):
        """The next data package: the newest one; in lockstep the one answering the last send (see the module
        docstring), a period asked for first if nothing was sent since the last package."""
        if not self.lockstep:
            return self.client.receive_latest(timeout=timeout)
        with self._lock:
            if not self._sent_since_package and self._last_values is not None:
                self.client.send(self.in_recipe, self._last_values)  # no new command: the same registers
                self._sends += 1
            want = self._sends
        self.client.restart_stall_window()  # the window runs from the request
        while True:
            pkg = self.client.receive(timeout=timeout)
            if pkg.seq >= want:
                self._sent_since_package = False
                return pkg

    # ---- state ------------------------------------------------------------------------------------------
    @staticmethod
    def _to_state(pkg) -> RobotState:
        bits = int(pkg["safety_status_bits"])
        return RobotState(
            timestamp=float(pkg["timestamp"]),
            q=tuple(float(v) for v in pkg["actual_q"]),
            qd=tuple(float(v) for v in pkg["actual_qd"]),
            target_q=tuple(float(v) for v in pkg["target_q"]),
            tcp_pose=tuple(float(v) for v in pkg["actual_TCP_pose"]),
            robot_mode=int(pkg["robot_mode"]),
            safety_mode=int(pkg["safety_mode"]),
            runtime_state=int(pkg["runtime_state"]),
            protective_stop=bool(bits & PROTECTIVE_STOP_BIT),
            emergency_stop=bool(bits & EMERGENCY_STOP_BIT),
        )

    @property
    def last_state(self) -> RobotState:
        return self._state

    def _halt_commands(self) -> None:
        """The controller stopped (or cannot move): stop commanding, forget the command history."""
        with self._lock:
            if self._mode == rs.MODE_SERVO:
                try:
                    self._send_locked(rs.MODE_STOP, self._state.q)
                except RobotError:
                    self._mode = rs.MODE_STOP
        self.filter.reset()

    # ---- Robot ------------------------------------------------------------------------------------------
    def sync(self) -> RobotState:
        """Block until the next data package (one period); raise if the robot cannot take motion."""
        self.check_open("sync")
        try:
            pkg = self._receive(self.client.stall_timeout)
        except LinkLost:
            self._mode = rs.MODE_STOP
            raise
        st = self._to_state(pkg)
        self._state = st
        if self.lockstep and self._mode == rs.MODE_SERVO:  # no keepalive thread: the host watchdog polled here
            with self._lock:
                self.filter.watchdog.poll(self.clock.now(), self._stop_locked)
        self.timing.on_package(time.monotonic(), float(pkg["timestamp"]), int(pkg[rs.OUT_LAST_COUNTER_NAME]),
                               self._mode == rs.MODE_SERVO)
        try:
            check_state(st)
        except RobotError:
            self._halt_commands()
            raise
        status, fault = int(pkg[rs.OUT_STATUS_NAME]), int(pkg[rs.OUT_FAULT_NAME])
        if status == rs.STATUS_FAULT and self._mode == rs.MODE_SERVO:
            self.faults_seen.append(rs.FAULT_NAMES.get(fault, str(fault)))
            self._halt_commands()
            raise SafetyViolation(f"servo program fault on the controller: {rs.FAULT_NAMES.get(fault, fault)} "
                                  f"(the arm was stopped)")
        return st

    def servo_j(self, q: Sequence[float], *, lookahead_time: float | None = None, gain: float | None = None) -> None:
        """Joint target for the coming period, through the safety filter, into the registers.

        The first call after a host watchdog trip raises WatchdogTripped (the stream was broken; the arm
        stopped); the next one is measured from the controller's target again."""
        self.check_open("servo_j")
        if lookahead_time is not None or gain is not None:
            lt = self.lookahead_time if lookahead_time is None else lookahead_time
            g = self.gain if gain is None else gain
            check_servo_parameters(lt, g)
            self.lookahead_time, self.gain = float(lt), float(g)
        if not self.client.connected:  # dropped (not merely stalled): nothing can be sent
            raise LinkLost(f"servo_j: the RTDE link to {self.host} is down")
        try:
            with self._lock:
                self.filter.watchdog.raise_if_tripped()
        except WatchdogTripped:
            self.filter.reset()  # the next command is measured from the controller's target
            raise
        cmd = self.filter.filter(q, self._state)
        with self._lock:
            self._holding = self.hold_grace > 0 and self._mode == rs.MODE_SERVO and cmd == self._target
            self._send_locked(rs.MODE_SERVO, cmd)
            self.timing.on_servo(time.monotonic(), self._counter)
            self._target = cmd
            self._last_servo_t = self.clock.now()
            self.filter.watchdog.feed(self._last_servo_t)

    def check_target(self, q: Sequence[float]) -> None:
        self.filter.check_target(q)

    def stop(self) -> None:
        """stopj on the controller (the program's STOP mode); the arm decelerates and holds. Closed: nothing."""
        if self._closed:
            return
        with self._lock:
            self._send_locked(rs.MODE_STOP, self._state.q)
        self.filter.reset()

    def _shutdown_client(self) -> None:
        self._thread_stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        try:
            self.client.close()
        except Exception:  # closing must not raise over the original error
            pass

    def close(self) -> None:
        """Stop the arm, end the program, close the link."""
        if self._closed:
            return
        self._closed = True
        self._thread_stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        try:
            with self._lock:
                self._send_locked(rs.MODE_STOP, self._state.q)
                self._send_locked(rs.MODE_EXIT, self._state.q)
        except RobotError:
            pass
        self._shutdown_client()

    def __enter__(self) -> "RtdeRobot":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["ControllerRefused", "PackageClock", "RtdeRobot", "OUTPUT_FIELDS", "period_for_version"]
