"""Ready signals of the `rockwalk` servers (emulate-ur, imu-emulate), for people and for scripts.

Once a server listens it prints ONE line on stdout, flushed, starting with `ready:` (the addresses), and with
`--ready-file PATH` it writes PATH atomically (a temporary file in the same folder, then os.replace) as one JSON
object: {"command", "pid", "host", "ports": {name: port}, "urls"...}. The file is removed when the server stops,
so a file left by a killed server names a dead pid: `rockwalk wait-ready PATH` ignores such a file and waits for
the live one.
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path


def announce(command: str, host: str, ports: dict[str, int], ready_file: str | None, **extra) -> dict:
    """Print the ready line and write the ready file; returns the JSON object."""
    info = {"command": command, "pid": os.getpid(), "host": host, "ports": dict(ports), **extra}
    where = ", ".join(f"{name} {host}:{port}" for name, port in ports.items())
    print(f"ready: {command} listening on {where}", flush=True)
    if ready_file:
        write_atomically(ready_file, json.dumps(info) + "\n")
    return info


def write_atomically(path: str, text: str) -> None:
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=p.name + ".", suffix=".tmp", dir=str(p.parent.resolve()))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def withdraw(ready_file: str | None) -> None:
    """Remove the ready file if it is still ours (the server is stopping)."""
    if not ready_file:
        return
    try:
        info = json.loads(Path(ready_file).read_text())
        if info.get("pid") == os.getpid():
            os.unlink(ready_file)
    except (OSError, ValueError):
        pass


def read_live(path: str) -> dict | None:
    """The ready file's object if it exists, parses and names a live process; else None."""
    try:
        info = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    pid = info.get("pid") if isinstance(info, dict) else None
    if not isinstance(pid, int) or pid <= 0:
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        pass  # alive, another user's
    return info





@contextlib.contextmanager
def stop_on_sigterm():
    """Inside the block, SIGTERM (`kill PID`) stops a server like Ctrl-C (KeyboardInterrupt): its cleanup runs
    and its ready file is removed. The previous handler is restored afterwards."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _stop(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


__all__ = ["announce", "read_live", "stop_on_sigterm", "withdraw", "write_atomically"]
