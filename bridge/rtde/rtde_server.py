"""The server side of RTDE (port 30004) for the emulated controller: sessions, recipes, input and output packing.

Why a module of its own: the RTDE protocol -- version negotiation, output and input recipes per connection,
start/pause, data packages in both directions, text messages -- is independent of what the controller does
with the values. `RtdeServer` speaks it over any connected socket; `RtdeFields` holds the controller's current
RTDE input and output values, the one table the protocol reads from and writes to. bridge.rtde.emulator.UrEmulator
fills the outputs each period, calls `packets(tick)` and sends them; tests drive a server over a socketpair.

Sending never blocks the caller (the simulation thread): a session queues what the socket does not take at
once and is dropped when more than SEND_BUFFER_LIMIT bytes wait (a client that stopped reading).
"""
from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from typing import Any, Callable, Mapping

from bridge.rtde import codec, fields
from bridge.rtde.codec import PacketType, Recipe, TextMessage

log = logging.getLogger(__name__)

SEND_BUFFER_LIMIT = 4 << 20  # bytes queued for one client before it is dropped as not reading
#: s a connection may sit on an incomplete packet before it is dropped (a client that died mid-packet)
PARTIAL_PACKET_TIMEOUT = 2.0
MAX_RECIPES = 255  # recipe ids are one byte


def zero_value(rtde_type: str) -> Any:
    """The value of an RTDE field of `rtde_type` before anything is written: 0, 0.0, False or a tuple of them."""
    code, n = codec.TYPES[rtde_type]
    v: Any = 0.0 if code == "d" else (False if code == "?" else 0)
    return v if n == 1 else (v,) * n


class RtdeFields:
    """The controller's current RTDE inputs (written by clients) and outputs (published to them).

    `write_inputs` is what one client data package does: it sets the values and marks each name *updated* for
    this period, even when a value repeats; `take_updated()` returns and clears that set once per period (the
    register protocols and the RTDE watchdogs see it). Inputs are also outputs of the same name (an RTDE client
    can read back the registers it wrote): `echo_inputs()` copies them over. Not thread-safe: the owner holds
    its lock around every call.
    """

    def __init__(self, output_defaults: Mapping[str, Any] | None = None):
        self.inputs: dict[str, Any] = {n: zero_value(t) for n, t in fields.INPUTS.items()}
        self.inputs["speed_slider_fraction"] = 1.0
        self.outputs: dict[str, Any] = {n: zero_value(t) for n, t in fields.OUTPUTS.items()}
        for name, value in (output_defaults or {}).items():
            self.write_output(name, value)
        self.updated: set[str] = set()  # input names some client package carried this period
        self._unechoed: set[str] = set(self.inputs)  # inputs written since the last echo_inputs()

    def write_inputs(self, values: Mapping[str, Any]) -> None:
        unknown = [n for n in values if n not in self.inputs]
        if unknown:
            raise ValueError(f"write_inputs: not RTDE inputs: {unknown}")
        self.inputs.update(values)
        self.updated.update(values)
        self._unechoed.update(values)

    def take_updated(self) -> frozenset[str]:
        updated = frozenset(self.updated)
        self.updated.clear()
        return updated

    def write_output(self, name: str, value: Any) -> None:
        if name not in self.outputs:
            raise ValueError(f"write_output: {name!r} is not an RTDE output")
        self.outputs[name] = value

    def echo_inputs(self) -> None:
        """Copy the inputs written since the last call to the outputs of the same name (only those: the others
        already hold their value; a period's few written registers, not all of them, at 500 Hz)."""
        o, i = self.outputs, self.inputs
        for n in self._unechoed:
            if n in o:
                o[n] = i[n]
        self._unechoed.clear()


class RtdeSession:
    """One RTDE client connection: its negotiated protocol version, its recipes, its send queue."""

    def __init__(self, sock: socket.socket, peer, logger: logging.Logger | None = None):
        self.sock = sock
        self.peer = peer
        self.log = logger or log
        self.protocol = codec.PROTOCOL_V1  # until negotiated
        self.outputs: dict[int, tuple[Recipe, int]] = {}  # recipe id -> (recipe, divisor of the controller rate)
        self.inputs: dict[int, Recipe] = {}
        # recipe ids are per connection, outputs and inputs counted apart, from 1 (ur_rtde relies on it)
        self.next_output_id = 1
        self.next_input_id = 1
        self.started = False
        self.closed = False
        self.sent = 0
        self._lock = threading.Lock()
        self._pending = bytearray()

    @property
    def pending(self) -> int:
        """Bytes queued, not yet taken by the socket."""
        return len(self._pending)

    def send(self, data: bytes) -> bool:
        """Queue `data` and send what the socket takes now; never blocks. False once the session is closed."""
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
                self.log.warning("RTDE client %s is not reading (%d bytes queued): dropped", self.peer, len(self._pending))
                self.closed = True
                try:
                    self.sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                return False
            return True

    def message(self, text: str, level: int = codec.MessageLevel.WARNING) -> None:
        self.send(codec.pack_text_message(TextMessage(text, "UrEmulator", level), self.protocol))


class RtdeServer:
    """RTDE for one controller: `serve(conn, stop)` runs one connection (a bridge.rtde.dashboard.TcpListener
    serve function); `packets(tick)` packs the outputs for every started session whose rate divides the tick.

    `frequency` is the controller rate (Hz; output recipes may ask for it or a divisor), `controller_version`
    what GET_URCONTROL_VERSION answers. `lock` guards the sessions and the field table; the emulator passes its
    own (one lock for the whole controller state), a test may leave the default.
    """

    def __init__(self, frequency: float, controller_version: tuple[int, int, int, int], rtde_fields: RtdeFields,
                 *, lock: threading.RLock | None = None, logger: logging.Logger | None = None):
        self.frequency = float(frequency)
        self.controller_version = controller_version
        self.rtde_fields = rtde_fields
        self.lock = lock if lock is not None else threading.RLock()
        self.log = logger or log
        self.sessions: set[RtdeSession] = set()
        self.input_owner: dict[str, RtdeSession] = {}  # an input field belongs to the one session that set it up
        self.messages_received: list[TextMessage] = []
        #: where a client's input data package goes (None: straight into the field table, rtde_fields.write_inputs);
        #: the emulator's lockstep mode queues each package as one period's command (UrEmulator(lockstep=True))
        self.input_hook: Callable[[Mapping[str, Any]], None] | None = None
        self._stop = threading.Event()

    # ---- life cycle ----------------------------------------------------------------------------------------
    @property
    def session_count(self) -> int:
        with self.lock:
            return len(self.sessions)

    def stop(self) -> None:
        """Every connection loop ends within its poll interval (50 ms)."""
        self._stop.set()

    def close_sessions(self) -> None:
        """Mark every session closed (nothing more is sent); the listener resets the sockets."""
        with self.lock:
            for s in self.sessions:
                s.closed = True

    def broadcast(self, text: str, level: int = codec.MessageLevel.INFO) -> None:
        """A text message to every connected client (errors of the running program, watchdog trips)."""
        for s in list(self.sessions):
            s.message(text, level)

    # ---- one connection ------------------------------------------------------------------------------------
    def serve(self, conn: socket.socket, stop: threading.Event) -> None:
        peer = conn.getpeername()
        sess = RtdeSession(conn, peer, self.log)
        conn.setblocking(False)
        with self.lock:
            self.sessions.add(sess)
        buf = codec.PacketBuffer()
        partial_since: float | None = None
        try:
            while not stop.is_set() and not self._stop.is_set() and not sess.closed:
                try:
                    r, _, _ = select.select([conn], [], [], 0.05)
                except (OSError, ValueError):
                    return
                if sess.pending:
                    sess.send(b"")
                if not r:
                    if partial_since is not None and time.monotonic() - partial_since > PARTIAL_PACKET_TIMEOUT:
                        self.log.warning("RTDE client %s: incomplete packet for %g s (%d bytes); dropped", peer,
                                         PARTIAL_PACKET_TIMEOUT, len(buf))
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
                        self.handle(sess, ptype, payload)
                except codec.MalformedPacket as exc:
                    self.log.warning("RTDE client %s sent a malformed packet (%s); dropped", peer, exc)
                    sess.message(f"malformed packet: {exc}", codec.MessageLevel.ERROR)
                    return
                partial_since = (partial_since or time.monotonic()) if len(buf) else None
        finally:
            with self.lock:
                sess.closed = True
                self.sessions.discard(sess)
                for name in [n for n, s in self.input_owner.items() if s is sess]:
                    del self.input_owner[name]

    def handle(self, s: RtdeSession, ptype: int, payload: bytes) -> None:
        """One packet from a client (codec.MalformedPacket: the connection is to be dropped)."""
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

    def _setup_outputs(self, s: RtdeSession, payload: bytes) -> None:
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
            with self.lock:
                rid = s.next_output_id if v2 else 1
                if v2:
                    if rid > MAX_RECIPES:
                        raise codec.MalformedPacket(f"more than {MAX_RECIPES} output recipes on one connection")
                    s.next_output_id += 1
                div = max(1, int(round(self.frequency / freq)))
                recipe = Recipe(rid, tuple(names), tuple(types), with_id=v2)
                if not v2:
                    s.outputs.clear()
                s.outputs[rid] = (recipe, div)
        s.send(codec.pack_setup_reply(PacketType.SETUP_OUTPUTS, rid if v2 else None, types))

    def _setup_inputs(self, s: RtdeSession, payload: bytes) -> None:
        names = codec.unpack_setup_inputs_request(payload)
        with self.lock:
            types = []
            for n in names:
                t = fields.input_type(n)
                owner = self.input_owner.get(n)
                if t != codec.NOT_FOUND and owner is not None and owner is not s and not owner.closed:
                    t = codec.IN_USE
                types.append(t)
            self.log.info("RTDE client %s: input setup %s -> %s", s.peer, ",".join(names), ",".join(types))
            if names and all(t in codec.TYPES for t in types):
                rid = s.next_input_id
                if rid > MAX_RECIPES:
                    raise codec.MalformedPacket(f"more than {MAX_RECIPES} input recipes on one connection")
                s.next_input_id += 1
                s.inputs[rid] = Recipe(rid, tuple(names), tuple(types))
                for n in names:
                    self.input_owner[n] = s
            else:
                rid = 0
                self.log.warning("RTDE client %s: input setup refused: %s", s.peer,
                                 [f"{n}={t}" for n, t in zip(names, types) if t not in codec.TYPES])
        s.send(codec.pack_setup_reply(PacketType.SETUP_INPUTS, rid, types))

    def _apply_inputs(self, s: RtdeSession, payload: bytes) -> None:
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
        if self.input_hook is not None:
            self.input_hook(values)
            return
        with self.lock:
            self.rtde_fields.write_inputs(values)

    # ---- publishing ----------------------------------------------------------------------------------------
    def packets(self, tick: int) -> list[tuple[RtdeSession, bytes]]:
        """The data packages due at controller period `tick`: every output recipe of every started session whose
        divisor divides `tick`, packed from the current outputs. Call with the lock held; send outside it."""
        out = self.rtde_fields.outputs
        packets = []
        for s in list(self.sessions):
            if not s.started or s.closed:
                continue
            for recipe, div in s.outputs.values():
                if tick % div == 0:
                    packets.append((s, recipe.pack([out[n] for n in recipe.names])))
        return packets


__all__ = ["PARTIAL_PACKET_TIMEOUT", "RtdeFields", "RtdeServer", "RtdeSession", "SEND_BUFFER_LIMIT", "zero_value"]
