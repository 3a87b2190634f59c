"""The emulated controller's script port (30003): URScript arrives as raw text, one upload per burst.

Why a module of its own: how an upload is framed is a socket matter apart from what the controller does with
the program. URScript sent to port 30003 has no framing: the controller takes what arrives on a connection as
one program (or one line of commands). `ScriptServer.serve` (a bridge.rtde.dashboard.TcpListener serve
function) collects the bytes of a connection and hands each burst -- ended by UPLOAD_PAUSE s of silence or by
the client closing -- to `on_script(text)` (bridge.rtde.emulator.UrEmulator.load_script). `is_program(text)`
tells a program (`def name(): ... end`) from a one-line command, and `is_stop_command` the line commands the
emulator acts on (stopj / stopl).
"""
from __future__ import annotations

import logging
import re
import select
import socket
import threading
import time
from typing import Callable

log = logging.getLogger(__name__)

UPLOAD_PAUSE = 0.2  # s of silence that ends one upload on an open connection
MAX_UPLOAD = 4 << 20  # bytes without such a pause before the client is dropped
_STOP_LINE = re.compile(r"(stopj|stopl)\s*\(")


def is_program(text: str) -> bool:
    """A URScript program (a `def`), as opposed to a line of commands for the secondary/realtime interface."""
    return text.strip().startswith("def ") or "\ndef " in text


def is_stop_command(text: str) -> bool:
    """A one-line stopj(...) / stopl(...)."""
    return _STOP_LINE.match(text.strip()) is not None


class ScriptServer:
    """Collects URScript uploads and passes each one, decoded (UTF-8, bad bytes replaced), to `on_script`."""

    def __init__(self, on_script: Callable[[str], None], *, upload_pause: float = UPLOAD_PAUSE,
                 max_upload: int = MAX_UPLOAD, logger: logging.Logger | None = None):
        if not upload_pause > 0:
            raise ValueError(f"upload_pause must be > 0 s, got {upload_pause!r}")
        self.on_script = on_script
        self.upload_pause = float(upload_pause)
        self.max_upload = int(max_upload)
        self.log = logger or log
        self.uploads = 0  # uploads passed on
        self._stop = threading.Event()

    def stop(self) -> None:
        """Every connection loop ends within its poll interval (50 ms)."""
        self._stop.set()

    def serve(self, conn: socket.socket, stop: threading.Event) -> None:
        chunks: list[bytes] = []
        total = 0
        last = time.monotonic()
        while not stop.is_set() and not self._stop.is_set():
            try:
                r, _, _ = select.select([conn], [], [], 0.05)
            except (OSError, ValueError):
                break
            if not r:
                if chunks and time.monotonic() - last > self.upload_pause:
                    self._take(chunks)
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
            if total > self.max_upload:
                self.log.warning("script port: more than %d bytes without a pause; dropping the client", self.max_upload)
                return
        if chunks:
            self._take(chunks)

    def _take(self, chunks: list[bytes]) -> None:
        self.uploads += 1
        self.on_script(b"".join(chunks).decode("utf-8", errors="replace"))


__all__ = ["MAX_UPLOAD", "ScriptServer", "UPLOAD_PAUSE", "is_program", "is_stop_command"]
