"""A pure-Python RTDE client (no ur_rtde): handshake, recipes, a reader thread, stall/drop detection.

    with RtdeClient("127.0.0.1") as c:                       # connects, negotiates v2 (falls back to v1)
        out = c.send_output_setup(["timestamp", "actual_q"])  # frequency: 500 Hz e-Series, 125 Hz CB3
        inp = c.send_input_setup(["input_int_register_24"])
        c.start()
        pkg = c.receive()          # next data package, FIFO; pkg["actual_q"], pkg.recipe_id, pkg.t_host
        c.send(inp, {"input_int_register_24": 7})

Failures are typed: LinkLost (twin.robot.interfaces) when the stream stalls (no 'U' within the stall window, by
default max(2 periods, 0.25 s) of wall clock: see `stall_window`) or the link drops (EOF / reset: immediately); RecipeError (codec) when a recipe is refused, naming the
NOT_FOUND / IN_USE fields; RtdeError for protocol violations. `reconnect()` re-does the handshake, every recipe
and the start, in the same order. Every wait is bounded by `timeout`.
"""
from __future__ import annotations

import collections
import logging
import select
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

from bridge.rtde import codec
from bridge.rtde.codec import PacketType, Recipe, RtdeError, TextMessage
from twin.robot.interfaces import LinkLost

log = logging.getLogger(__name__)

DEFAULT_PORT = 30004
#: default stall window: max(DEFAULT_STALL_PERIODS periods, DEFAULT_STALL_MIN s). On this loaded 2-core VM a
#: 2-period window (4 ms at 500 Hz, 16 ms at 125 Hz) reported healthy links as lost, and so did 0.1 s now and
#: then: a bare Python 2 ms sleep loop here overslept by up to 157 ms, bench_rtde saw package gaps up to 185 ms. The arm does not depend on this window: the servo program's STALE fault (40 ms), the
#: host watchdog (50 ms) stop it first, and the controller's RTDE watchdog (100 ms) ends the program (docs/rtde.md).
DEFAULT_STALL_PERIODS = 2.0
DEFAULT_STALL_MIN = 0.25
#: a receive that finds the stall window already over (its caller was busy, or the whole host was frozen: SIGSTOP,
#: a VM pause) first gives the reader thread this long to queue what waits in the socket -- it was descheduled
#: too -- and, while bytes are still unread there, up to a whole stall window more, before declaring the stall
STALL_GRACE = 0.05


def stall_window(period: float, stall_periods: float | None = None, stall_timeout: float | None = None) -> float:
    """The stall window, s: `stall_timeout` if given, else `stall_periods` x period if given, else the default
    max(DEFAULT_STALL_PERIODS x period, DEFAULT_STALL_MIN)."""
    if stall_timeout is not None:
        return float(stall_timeout)
    if stall_periods is not None:
        return float(stall_periods) * period
    return max(DEFAULT_STALL_PERIODS * period, DEFAULT_STALL_MIN)


def check_stall_arguments(stall_periods: float | None, stall_timeout: float | None) -> None:
    """ValueError naming the parameter: each must be a finite number > 0 (or None), and not both given."""
    for name, v in (("stall_periods", stall_periods), ("stall_timeout", stall_timeout)):
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < float("inf")):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if stall_periods is not None and stall_timeout is not None:
        raise ValueError("give stall_periods (periods) or stall_timeout (s), not both")


@dataclass(frozen=True)
class DataPackage:
    """One received data package: the recipe's fields by name, plus where and when it arrived."""

    recipe_id: int
    values: Mapping[str, Any]
    t_host: float  # time.monotonic() at arrival
    seq: int = 0  # this client's running count of received packages (gaps = dropped by the queue)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def __contains__(self, name: str) -> bool:
        return name in self.values

    def get(self, name: str, default: Any = None) -> Any:
        return self.values.get(name, default)


@dataclass
class ClientStats:
    received: int = 0  # data packages decoded
    dropped: int = 0  # packages pushed out of the bounded queue unread
    messages: int = 0  # 'M' text messages received
    bytes_in: int = 0


class RtdeClient:
    """RTDE client. Thread-safe for one consumer (receive) and any number of senders."""

    def __init__(
        self,
        host: str,
        port: int = DEFAULT_PORT,
        timeout: float = 2.0,
        *,
        stall_periods: float | None = None,
        stall_timeout: float | None = None,
        queue_size: int = 2048,
        protocol: int = codec.PROTOCOL_V2,
        connect: bool = True,
    ):
        if not (isinstance(port, int) and 0 < port < 65536):
            raise ValueError(f"port must be 1..65535, got {port!r}")
        if not (timeout > 0):
            raise ValueError(f"timeout must be > 0 s, got {timeout!r}")
        check_stall_arguments(stall_periods, stall_timeout)
        if protocol not in (codec.PROTOCOL_V1, codec.PROTOCOL_V2):
            raise ValueError(f"protocol must be 1 or 2, got {protocol!r}")
        self.host = host
        self.port = port
        self.timeout = float(timeout)
        self.stall_periods = None if stall_periods is None else float(stall_periods)
        self._stall_timeout = None if stall_timeout is None else float(stall_timeout)
        self.queue_size = int(queue_size)
        self.requested_protocol = protocol
        self.protocol: int | None = None
        self.controller_version: tuple[int, int, int, int] | None = None
        self.stats = ClientStats()

        self._sock: socket.socket | None = None
        self._reader_thread: threading.Thread | None = None
        self._send_lock = threading.Lock()
        self._req_lock = threading.Lock()
        self._cv = threading.Condition()
        self._queue: collections.deque[DataPackage] = collections.deque()
        self._messages: collections.deque[TextMessage] = collections.deque(maxlen=256)
        self._reply: tuple[int, bytes] | None = None
        self._waiting_for: int | None = None
        self._link_error: str | None = None
        self._closing = False
        self._started = False
        self._last_data_t = 0.0
        # what reconnect() replays: ("O", names, frequency) / ("I", names), in order
        self._setup_log: list[tuple] = []
        self._output_recipes: dict[int, Recipe] = {}
        self._v1_output: Recipe | None = None
        self._input_by_names: dict[tuple[str, ...], Recipe] = {}
        self.frequency: float | None = None
        if connect:
            self.connect()

    # ---- connection --------------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open TCP (TCP_NODELAY), negotiate the protocol (v2, else v1), read the controller version."""
        if self._sock is not None:
            return
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        except OSError as exc:
            raise LinkLost(f"RTDE: cannot connect to {self.host}:{self.port}: {exc}") from exc
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._link_error = None
        self._closing = False
        self._started = False
        self._reply = None
        self._queue.clear()
        self._output_recipes.clear()
        self._v1_output = None
        self._input_by_names.clear()
        self._reader_thread = threading.Thread(
            target=self._reader, args=(sock,), name=f"rtde-client-{self.host}:{self.port}", daemon=True
        )
        self._reader_thread.start()
        try:
            self._negotiate()
            self.controller_version = self.get_controller_version()
        except BaseException:
            self._teardown()
            raise

    def _negotiate(self) -> None:
        versions = [codec.PROTOCOL_V2, codec.PROTOCOL_V1] if self.requested_protocol == 2 else [codec.PROTOCOL_V1]
        for v in versions:
            payload = self._request(codec.pack_protocol_request(v), PacketType.REQUEST_PROTOCOL_VERSION)
            if codec.unpack_success("'V' reply", payload):
                self.protocol = v
                return
        raise RtdeError(f"RTDE: the controller at {self.host}:{self.port} accepted none of protocols {versions}")

    def get_controller_version(self) -> tuple[int, int, int, int]:
        payload = self._request(codec.pack_version_request(), PacketType.GET_URCONTROL_VERSION)
        return codec.unpack_version_reply(payload)

    @property
    def default_frequency(self) -> float:
        major = self.controller_version[0] if self.controller_version else 5
        return 125.0 if major <= 3 else 500.0

    @property
    def connected(self) -> bool:
        return self._sock is not None and self._link_error is None

    @property
    def started(self) -> bool:
        return self._started

    # ---- recipes -----------------------------------------------------------------------------------------
    def send_output_setup(self, names: Sequence[str], frequency: float | None = None) -> Recipe:
        """Set up an output recipe. Raises RecipeError naming NOT_FOUND fields."""
        names = self._check_names(names, "names")
        if frequency is None:
            frequency = self.default_frequency
        if not (isinstance(frequency, (int, float)) and 0 < frequency <= 500):
            raise ValueError(f"frequency must be in (0, 500] Hz, got {frequency!r}")
        recipe = self._setup_outputs(names, float(frequency))
        self._setup_log.append(("O", names, float(frequency)))
        return recipe

    def _setup_outputs(self, names: tuple[str, ...], frequency: float) -> Recipe:
        pkt = codec.pack_setup_outputs_request(names, frequency, self.protocol)
        payload = self._request(pkt, PacketType.SETUP_OUTPUTS)
        v2 = self.protocol == codec.PROTOCOL_V2
        rid, types = codec.unpack_setup_reply(payload, with_id=v2)
        recipe = codec.recipe_from_reply(names, rid, types, "output setup")
        if v2:
            self._output_recipes[recipe.recipe_id] = recipe
        else:
            self._v1_output = recipe
        self.frequency = frequency if v2 else self.default_frequency
        return recipe

    def send_input_setup(self, names: Sequence[str]) -> Recipe:
        """Set up an input recipe. Raises RecipeError naming NOT_FOUND / IN_USE fields."""
        names = self._check_names(names, "names")
        recipe = self._setup_inputs(names)
        self._setup_log.append(("I", names))
        return recipe

    def _setup_inputs(self, names: tuple[str, ...]) -> Recipe:
        payload = self._request(codec.pack_setup_inputs_request(names), PacketType.SETUP_INPUTS)
        rid, types = codec.unpack_setup_reply(payload, with_id=True)
        recipe = codec.recipe_from_reply(names, rid, types, "input setup")
        self._input_by_names[recipe.names] = recipe
        return recipe

    @staticmethod
    def _check_names(names: Iterable[str], what: str) -> tuple[str, ...]:
        if isinstance(names, str):
            raise ValueError(f"{what} must be a list of field names, not one string")
        names = tuple(names)
        if not names:
            raise ValueError(f"{what} must name at least one field")
        for n in names:
            if not isinstance(n, str) or not n or "," in n or not n.isascii():
                raise ValueError(f"{what}: bad field name {n!r}")
        return names

    # ---- synchronisation ---------------------------------------------------------------------------------
    def start(self) -> None:
        if not (self._output_recipes or self._v1_output or self._input_by_names):
            raise RtdeError("RTDE start: set up at least one recipe first")
        with self._cv:
            self._last_data_t = time.monotonic()
        self._request_start("")
        self._setup_log.append(("S",))

    def _request_start(self, when: str) -> None:
        payload = self._request(codec.pack_empty_request(PacketType.START), PacketType.START)
        if not codec.unpack_success("'S' reply", payload):
            raise RtdeError(f"RTDE: the controller refused to start synchronisation{when}")
        with self._cv:
            self._started = True
            self._last_data_t = time.monotonic()

    def pause(self) -> None:
        payload = self._request(codec.pack_empty_request(PacketType.PAUSE), PacketType.PAUSE)
        if not codec.unpack_success("'P' reply", payload):
            raise RtdeError("RTDE: the controller refused to pause")
        with self._cv:
            self._started = False
            self._queue.clear()
        self._setup_log.append(("P",))

    def send(self, recipe: Recipe | int, values: Mapping[str, Any] | Sequence[Any]) -> None:
        """Write an input recipe's values (a mapping by name, or a sequence in recipe order)."""
        if isinstance(recipe, int):
            matches = [r for r in self._input_by_names.values() if r.recipe_id == recipe]
            if not matches:
                raise ValueError(f"recipe: no input recipe with id {recipe}")
            rec = matches[0]
        else:
            rec = self._input_by_names.get(recipe.names)
            if rec is None:
                raise ValueError(f"recipe: {list(recipe.names)} is not an input recipe of this connection")
        self._send_bytes(rec.pack(values))

    def send_message(self, message: str, source: str = "rockwalk", level: int = codec.MessageLevel.INFO) -> None:
        self._send_bytes(codec.pack_text_message(TextMessage(message, source, level), self.protocol or 2))

    def messages(self) -> list[TextMessage]:
        """Drain the text messages received so far."""
        with self._cv:
            out = list(self._messages)
            self._messages.clear()
        return out

    # ---- receiving ---------------------------------------------------------------------------------------
    @property
    def stall_timeout(self) -> float:
        """The stall window in s (see `stall_window`), at the output frequency set up (else the default rate)."""
        return stall_window(1.0 / (self.frequency or self.default_frequency), self.stall_periods, self._stall_timeout)

    def receive(self, timeout: float | None = None) -> DataPackage:
        """The oldest unread data package. LinkLost if the link drops or no package arrives within the stall
        window (`stall_timeout` s since the last package) or `timeout`, whichever is shorter."""
        return self._take(timeout, latest=False)

    def receive_latest(self, timeout: float | None = None) -> DataPackage:
        """The newest data package (older unread ones are discarded); waits like receive() when none is queued."""
        return self._take(timeout, latest=True)

    def pending(self) -> int:
        with self._cv:
            return len(self._queue)

    def restart_stall_window(self) -> None:
        """Count the stall window from now (a client that asks for each package, bridge.rtde.backend's lockstep:
        the window runs from the request, not from a package that came before the caller was busy)."""
        with self._cv:
            self._last_data_t = time.monotonic()

    def _unread_bytes(self) -> bool:
        """True when the socket holds bytes the reader thread has not taken yet."""
        sock = self._sock
        if sock is None:
            return False
        try:
            r, _, _ = select.select([sock], [], [], 0)
        except (OSError, ValueError):
            return False
        return bool(r)

    def _take(self, timeout: float | None, latest: bool) -> DataPackage:
        if not self._started:
            raise RtdeError("RTDE receive: synchronisation not started (call start())")
        t_call = time.monotonic()
        with self._cv:
            # the stall window may be over already when the call starts (a busy caller, a frozen host): give the
            # reader a moment first (STALL_GRACE), longer while the socket still holds unread bytes
            stall_floor = t_call + STALL_GRACE
            extended = False
            while True:
                if self._queue:
                    if latest:
                        pkg = self._queue[-1]
                        self._queue.clear()
                        return pkg
                    return self._queue.popleft()
                if self._link_error is not None:
                    raise LinkLost(self._link_error)
                now = time.monotonic()
                stall_deadline = max(self._last_data_t + self.stall_timeout, stall_floor)
                if now >= stall_deadline and not extended and self._unread_bytes():
                    extended = True  # packages wait in the socket: the reader is behind, not the stream
                    stall_floor = now + self.stall_timeout
                    stall_deadline = stall_floor
                deadline = stall_deadline if timeout is None else min(stall_deadline, t_call + timeout)
                if now >= deadline:
                    if now >= stall_deadline:
                        silent = now - self._last_data_t
                        self._last_data_t = now  # the next call waits a whole stall window again
                        raise LinkLost(
                            f"RTDE stream stalled: no data package for {silent:.3f} s (stall window "
                            f"{self.stall_timeout:.3f} s at {self.frequency or self.default_frequency:g} Hz)"
                        )
                    raise LinkLost(f"RTDE: no data package within {timeout:.3f} s")
                self._cv.wait(deadline - now)

    # ---- internals ---------------------------------------------------------------------------------------
    def _send_bytes(self, data: bytes) -> None:
        sock = self._sock
        if sock is None:
            raise LinkLost("RTDE: not connected")
        if self._link_error is not None:
            raise LinkLost(self._link_error)
        try:
            with self._send_lock:
                sock.sendall(data)
        except OSError as exc:
            self._fail(f"RTDE link lost while sending: {exc}")
            raise LinkLost(self._link_error) from exc

    def _request(self, packet: bytes, reply_type: int) -> bytes:
        with self._req_lock:
            with self._cv:
                self._reply = None
                self._waiting_for = int(reply_type)
            self._send_bytes(packet)
            deadline = time.monotonic() + self.timeout
            with self._cv:
                while self._reply is None:
                    if self._link_error is not None:
                        raise LinkLost(self._link_error)
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        self._waiting_for = None
                        raise LinkLost(
                            f"RTDE: no reply to {chr(reply_type)!r} from {self.host}:{self.port} within {self.timeout} s"
                        )
                    self._cv.wait(remaining)
                ptype, payload = self._reply
                self._reply = None
                self._waiting_for = None
            return payload

    def _fail(self, reason: str) -> None:
        with self._cv:
            if self._link_error is None and not self._closing:
                self._link_error = reason
                log.warning("%s", reason)
            elif self._link_error is None:
                self._link_error = reason
            self._cv.notify_all()

    def _reader(self, sock: socket.socket) -> None:
        reader = codec.PacketReader(sock)
        while True:
            try:
                ptype, payload = reader.read(0.25)
            except codec.PacketTimeout:
                if self._closing:
                    return
                continue
            except codec.ConnectionClosed:
                self._fail(f"RTDE link lost: {self.host}:{self.port} closed the connection")
                return
            except codec.MalformedPacket as exc:
                self._fail_and_close(sock, f"RTDE link unusable: malformed packet from {self.host}:{self.port}: {exc}")
                return
            except OSError as exc:
                self._fail(f"RTDE link lost: {exc}")
                return
            try:
                self._dispatch(ptype, payload)
            except codec.MalformedPacket as exc:
                self._fail_and_close(sock, f"RTDE link unusable: {exc}")
                return

    def _fail_and_close(self, sock, message: str) -> None:
        """A malformed stream cannot be resynchronised: report the failure and drop the socket."""
        self._fail(message)
        try:
            sock.close()
        except OSError:
            pass

    def _dispatch(self, ptype: int, payload: bytes) -> None:
        if ptype == PacketType.DATA_PACKAGE:
            if self.protocol == codec.PROTOCOL_V1 and self._v1_output is not None:
                recipe = self._v1_output
            else:
                rid = codec.data_recipe_id(payload)
                recipe = self._output_recipes.get(rid)
                if recipe is None:
                    raise codec.MalformedPacket(f"'U' with recipe id {rid}, which was never set up")
            values = recipe.unpack(payload)
            now = time.monotonic()
            with self._cv:
                self.stats.received += 1
                pkg = DataPackage(recipe.recipe_id, values, now, self.stats.received)
                if len(self._queue) >= self.queue_size:
                    self._queue.popleft()
                    self.stats.dropped += 1
                self._queue.append(pkg)
                self._last_data_t = now
                self._cv.notify_all()
            return
        if ptype == PacketType.TEXT_MESSAGE:
            msg = codec.unpack_text_message(payload, self.protocol or codec.PROTOCOL_V2)
            with self._cv:
                self._messages.append(msg)
                self.stats.messages += 1
            log.info("RTDE message from controller [%s] %s: %s", msg.level, msg.source, msg.message)
            return
        with self._cv:
            if self._waiting_for == ptype and self._reply is None:
                self._reply = (ptype, payload)
                self._cv.notify_all()
            else:
                log.warning("RTDE: unexpected %r reply (%d bytes) ignored", chr(ptype), len(payload))

    def _teardown(self) -> None:
        sock = self._sock
        self._sock = None
        with self._cv:
            self._closing = True
            self._started = False
            self._cv.notify_all()
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        t = self._reader_thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=2.0)
        self._reader_thread = None

    def reconnect(self) -> None:
        """Drop the link (if any) and redo connect, every recipe and start/pause, in the original order."""
        replay = list(self._setup_log)
        self._teardown()
        self.connect()
        for step in replay:
            if step[0] == "O":
                self._setup_outputs(step[1], step[2])
            elif step[0] == "I":
                self._setup_inputs(step[1])
        if replay and any(s[0] == "S" for s in replay):
            last = [s for s in replay if s[0] in ("S", "P")][-1]
            if last[0] == "S":
                self._request_start(" after reconnect")
        self._setup_log = replay

    def close(self) -> None:
        if self._sock is not None and self._started and self._link_error is None:
            try:
                self._request(codec.pack_empty_request(PacketType.PAUSE), PacketType.PAUSE)
            except (RtdeError, LinkLost):
                pass
        self._teardown()

    def __enter__(self) -> "RtdeClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
