"""Server side of the UR dashboard (port 29999) for the emulator, and the small TCP listener it shares.

One command per line, one reply line each, as Polyscope answers them (the replies ur_rtde's DashboardClient
and RTDEControlInterface parse). The commands act on a `DashboardTarget` (the emulator); this module keeps
the wording and the parsing, the target keeps the state.
"""
from __future__ import annotations

import logging
import select
import socket
import threading
from typing import Callable, Protocol

log = logging.getLogger(__name__)

GREETING = "Connected: Universal Robots Dashboard Server"
MAX_LINE = 4096


class DashboardTarget(Protocol):
    """What the dashboard drives (implemented by bridge.rtde.emulator.UrEmulator)."""

    def db_load(self, program: str) -> bool: ...  # False: file not found

    def db_play(self) -> bool: ...

    def db_stop(self) -> None: ...

    def db_pause(self) -> bool: ...

    def db_power(self, on: bool) -> None: ...

    def db_brake_release(self) -> None: ...

    def db_unlock_protective_stop(self) -> bool: ...

    def db_program_state(self) -> tuple[str, str]: ...  # ("PLAYING"/"PAUSED"/"STOPPED", loaded program)

    def db_robot_mode(self) -> str: ...

    def db_safety_mode(self) -> str: ...

    def db_running(self) -> bool: ...

    def db_polyscope_version(self) -> str: ...

    def db_loaded_program(self) -> str: ...


def handle_command(target: DashboardTarget, line: str) -> tuple[str, bool]:
    """The reply to one dashboard command line, and whether to close the connection afterwards."""
    cmd = line.strip()
    low = cmd.lower()
    if low == "quit":
        return "Disconnected", True
    if low.startswith("load "):
        prog = cmd[5:].strip()
        if target.db_load(prog):
            return f"Loading program: {prog}", False
        return f"File not found: {prog}", False
    if low == "play":
        return ("Starting program", False) if target.db_play() else ("Failed to execute: play", False)
    if low == "stop":
        target.db_stop()
        return "Stopped", False
    if low == "pause":
        return ("Pausing program", False) if target.db_pause() else ("Failed to execute: pause", False)
    if low == "power on":
        target.db_power(True)
        return "Powering on", False
    if low == "power off":
        target.db_power(False)
        return "Powering off", False
    if low == "brake release":
        target.db_brake_release()
        return "Brake releasing", False
    if low == "unlock protective stop":
        if target.db_unlock_protective_stop():
            return "Protective stop releasing", False
        return "Cannot unlock protective stop: the robot is not in a protective stop", False
    if low == "close safety popup":
        return "closing safety popup", False
    if low == "close popup":
        return "closing popup", False
    if low.startswith("popup "):
        return "showing popup", False
    if low == "programstate":
        state, prog = target.db_program_state()
        return f"{state} {prog or '<unnamed>'}", False
    if low == "robotmode":
        return f"Robotmode: {target.db_robot_mode()}", False
    if low == "safetystatus":
        return f"Safetystatus: {target.db_safety_mode()}", False
    if low == "safetymode":
        return f"Safetymode: {target.db_safety_mode()}", False
    if low == "running":
        return f"Program running: {'true' if target.db_running() else 'false'}", False
    if low == "is in remote control":
        return "true", False
    if low == "polyscopeversion":
        return target.db_polyscope_version(), False
    if low == "get loaded program":
        prog = target.db_loaded_program()
        return (f"Loaded program: {prog}", False) if prog else ("No program loaded", False)
    if low == "isprogramsaved":
        prog = target.db_loaded_program()
        return f"true {prog or '<unnamed>'}", False
    if low == "get robot model":
        return "UR10", False
    if low == "get serial number":
        return "20000000000", False
    if low == "restart safety":
        target.db_unlock_protective_stop()
        return "Restarting safety", False
    if low == "shutdown":
        return "Shutting down", False
    if low.startswith("addtolog "):
        return "Added log message", False
    if low in ("clear operational mode",):
        return "No longer controlling the operational mode. Current operational mode: 'AUTOMATIC'.", False
    if low.startswith("set operational mode"):
        return f"Operational mode '{cmd[21:].strip()}' is set", False
    if low == "get operational mode":
        return "AUTOMATIC", False
    extra = getattr(target, "db_extra", None)  # commands only an emulator knows (UrEmulator.add_dashboard_command)
    if extra is not None:
        reply = extra(cmd)
        if reply is not None:
            return reply, False
    return f"could not understand: '{cmd}'", False


class TcpListener:
    """Accepts connections on (host, port) and runs `serve(conn, stop_event)` in a thread per connection.

    Bounded: every loop polls `stop` with a short timeout. `drop_all()` resets every open connection
    (SO_LINGER 0: the peer sees ECONNRESET), `close()` stops accepting and joins the threads.
    """

    def __init__(self, host: str, port: int, serve: Callable[[socket.socket, threading.Event], None], name: str):
        self.name = name
        self._serve = serve
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._conns: set[socket.socket] = set()
        self._threads: list[threading.Thread] = []
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            raise OSError(exc.errno, f"{name}: cannot bind {host}:{port}: {exc.strerror}") from None
        sock.listen(8)
        self.sock = sock
        self.address = sock.getsockname()
        self._accept_thread = threading.Thread(target=self._accept_loop, name=f"{name}-accept", daemon=True)
        self._accept_thread.start()

    @property
    def port(self) -> int:
        return self.address[1]

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                r, _, _ = select.select([self.sock], [], [], 0.1)
            except (OSError, ValueError):
                return
            if not r:
                continue
            try:
                conn, peer = self.sock.accept()
            except OSError:
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._conns.add(conn)
                self._threads = [t for t in self._threads if t.is_alive()]
                t = threading.Thread(target=self._run_one, args=(conn, peer), name=f"{self.name}-{peer[1]}", daemon=True)
                self._threads.append(t)
            t.start()

    def _run_one(self, conn: socket.socket, peer) -> None:
        try:
            self._serve(conn, self._stop)
        except Exception:  # a bug in one connection must not take the server down
            log.exception("%s: connection %s failed", self.name, peer)
        finally:
            with self._lock:
                self._conns.discard(conn)
            try:
                conn.close()
            except OSError:
                pass

    def connections(self) -> int:
        with self._lock:
            return len(self._conns)

    def drop_all(self) -> None:
        with self._lock:
            conns = list(self._conns)
        for c in conns:
            try:
                c.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            try:
                c.close()
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self._accept_thread.join(timeout=2.0)
        try:
            self.sock.close()
        except OSError:
            pass
        self.drop_all()
        with self._lock:
            threads = list(self._threads)
        for t in threads:
            t.join(timeout=2.0)


def serve_dashboard(target: DashboardTarget) -> Callable[[socket.socket, threading.Event], None]:
    """A TcpListener `serve` function speaking the dashboard protocol to `target`."""

    def serve(conn: socket.socket, stop: threading.Event) -> None:
        conn.sendall((GREETING + "\n").encode())
        buf = b""
        while not stop.is_set():
            try:
                r, _, _ = select.select([conn], [], [], 0.1)
                if not r:
                    continue
                data = conn.recv(4096)
            except (OSError, ValueError):
                return
            if not data:
                return
            buf += data
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode("utf-8", errors="replace").strip("\r ")
                if not line:
                    continue
                reply, close = handle_command(target, line)
                log.debug("dashboard: %r -> %r", line, reply)
                try:
                    conn.sendall((reply + "\n").encode())
                except OSError:
                    return
                if close:
                    return
            if len(buf) > MAX_LINE:
                log.warning("dashboard: a line longer than %d bytes; dropping the client", MAX_LINE)
                try:
                    conn.sendall(b"could not understand: line too long\n")
                except OSError:
                    pass
                return

    return serve
