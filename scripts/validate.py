"""Validators for the `rockwalk` flags, shared by every subcommand.

Each factory returns an argparse `type=` callable: a refused value becomes argparse's
`argument --FLAG: <why>` and, through scripts.cli, one line and exit 2. Values stay in the flag's own units
(degrees for ...-deg flags: converted to radians by the command, after validation), so a message always speaks
the user's units. Checks that need two flags or the object's geometry raise scripts.cli.UsageError from the
command (`check_display`, `require`).

- `number(lo, hi, ...)`: a finite float in a range; `angle_deg(...)` the same in degrees; `heading_deg()` any
  direction within +-360 deg, normalised into (-180, 180];
- `count(lo, hi)`: a whole number in a range (`--twin-every 0` is refused, not a ZeroDivisionError);
- `port(allow_zero)`: a TCP port;
- `in_file(what)`: a file that must exist; `out_file(suffix)`: a file to write whose folder must exist (it is
  not created: a mistyped folder should not silently scatter run outputs) and which is not a folder itself.
"""
from __future__ import annotations

import argparse
import re
import math
import os
import sys
from pathlib import Path

from scripts.cli import UsageError


def _fmt(v: float) -> str:
    return f"{v:g}"


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
           unit: str = "", why: str = ""):
    """A finite number in [lo, hi] (an end is excluded with lo_open/hi_open; None: unbounded)."""
    u = f" {unit}" if unit else ""

    def _range() -> str:
        if lo is not None and hi is not None:
            return f"in {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}{u}"
        if lo is not None:
            return f"{'>' if lo_open else '>='} {_fmt(lo)}{u}"
        if hi is not None:
            return f"{'<' if hi_open else '<='} {_fmt(hi)}{u}"
        return "finite"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        bad = not math.isfinite(v)
        if not bad and lo is not None:
            bad = v <= lo if lo_open else v < lo
        if not bad and hi is not None:
            bad = v >= hi if hi_open else v > hi
        if bad:
            reason = f" ({why})" if why else ""
            raise argparse.ArgumentTypeError(f"must be a finite number {_range()}{reason}, got {text}{u}")
        return v

    parse.__name__ = "number"
    return parse


def angle_deg(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
              why: str = ""):
    """An angle in degrees in a range; returned in degrees (the command converts)."""
    return number(lo, hi, lo_open=lo_open, hi_open=hi_open, unit="deg", why=why)


def normalise_deg(v: float) -> float:
    """An angle in degrees brought into (-180, 180]."""
    r = math.fmod(v, 360.0)
    if r <= -180.0:
        r += 360.0
    elif r > 180.0:
        r -= 360.0
    return r


def heading_deg():
    """A direction in degrees within +-360 (larger values have lost their degrees to rounding or are typos),
    normalised into (-180, 180]."""
    inner = number(-360.0, 360.0, unit="deg", why="a direction; larger magnitudes are refused, not wrapped")

    def parse(text: str) -> float:
        return normalise_deg(inner(text))

    parse.__name__ = "heading"
    return parse


def count(lo: int = 1, hi: int | None = None, *, why: str = ""):
    """A whole number in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if v < lo or (hi is not None and v > hi):
            rng = f"in {lo}..{hi}" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"must be a whole number {rng}{f' ({why})' if why else ''}, got {v}")
        return v

    parse.__name__ = "count"
    return parse


def port(allow_zero: bool = False):
    """A TCP port, 1..65535 (0 too with allow_zero: any free port)."""
    return count(0 if allow_zero else 1, 65535, why="a TCP port" + ("; 0 picks a free one" if allow_zero else ""))


_HOSTNAME = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")


def host_address(what: str = "address"):
    """An IP address (v4 or v6) or a host name -- without a port or a URL scheme (the ports have flags of their
    own). No name lookup is made."""

    def parse(text: str) -> str:
        import ipaddress

        h = text.strip()
        try:
            ipaddress.ip_address(h.strip("[]"))
            return h
        except ValueError:
            pass
        if "://" in h:
            raise argparse.ArgumentTypeError(f"must be the {what} only (an IP address or a host name), not a URL: "
                                             f"got {text!r}")
        if h.count(":") == 1 and h.rsplit(":", 1)[1].isdigit():
            raise argparse.ArgumentTypeError(f"must be the {what} only, without a port (the ports are fixed: RTDE "
                                             f"30004, script 30003, dashboard 29999): got {text!r}")
        if not _HOSTNAME.match(h):
            raise argparse.ArgumentTypeError(f"must be an IP address or a host name, got {text!r}")
        return h

    parse.__name__ = "host"
    return parse


def serial_url(what: str = "an IMU"):
    """A pyserial port name or URL (a device, socket://HOST:PORT, loop://, a pty path): the URL's scheme checked
    here, before anything connects; whether the port opens is the command's (one line naming the flag)."""

    def parse(text: str) -> str:
        import serial

        try:
            serial.serial_for_url(text, do_not_open=True)
        except (ValueError, serial.SerialException) as exc:
            raise argparse.ArgumentTypeError(f"not a {what} port or URL pyserial can open: {exc}") from None
        return text

    parse.__name__ = "url"
    return parse


def in_file(what: str = "input"):
    """A file that must exist."""

    def parse(text: str) -> str:
        p = Path(text)
        if not p.exists():
            raise argparse.ArgumentTypeError(f"{what} file {text!r} does not exist")
        if not p.is_file():
            raise argparse.ArgumentTypeError(f"{what} file {text!r} is not a regular file")
        return text

    parse.__name__ = "file"
    return parse


def world_file():
    """A world file (twin.sim.world: the reality gap of a "real" run against the twin), loaded: a
    twin.sim.world.WorldConfig. A missing file, a TOML that does not parse or a bad field names the flag."""
    exists = in_file("world")

    def parse(text: str):
        exists(text)
        from twin.sim.world import load_world

        try:
            return load_world(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = "world file"
    return parse


def run_dir(what: str = "run"):
    """A run folder to read (twin.runs.folder): it must exist and hold config.toml, signals.csv, events.jsonl."""

    def parse(text: str) -> str:
        p = Path(text)
        if not p.exists():
            raise argparse.ArgumentTypeError(f"{what} folder {text!r} does not exist")
        if not p.is_dir():
            raise argparse.ArgumentTypeError(f"{what} folder {text!r} is not a folder")
        missing = [n for n in ("config.toml", "signals.csv", "events.jsonl") if not (p / n).is_file()]
        if missing:
            raise argparse.ArgumentTypeError(f"{text!r} is not a run folder (no {', '.join(missing)})")
        return text

    parse.__name__ = "run folder"
    return parse


def out_dir():
    """A folder to write into: it may exist (its files are replaced); its parent must exist."""

    def parse(text: str) -> str:
        if not text:
            raise argparse.ArgumentTypeError("needs a folder name")
        p = Path(text)
        if p.exists() and not p.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} exists and is not a folder")
        parent = p.parent if str(p.parent) else Path(".")
        if not parent.is_dir():
            raise argparse.ArgumentTypeError(f"folder {str(parent)!r} does not exist (create it first)")
        if not os.access(parent, os.W_OK):
            raise argparse.ArgumentTypeError(f"folder {str(parent)!r} is not writable")
        return text

    parse.__name__ = "folder"
    return parse


def out_file(suffix: str | None = None):
    """A file to write: its folder must exist (it is not created) and it must not be a folder; with `suffix`
    (".png"), the name must end with it."""

    def parse(text: str) -> str:
        if not text:
            raise argparse.ArgumentTypeError("needs a file name")
        p = Path(text)
        if p.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file")
        parent = p.parent if str(p.parent) else Path(".")
        if not parent.is_dir():
            raise argparse.ArgumentTypeError(f"folder {str(parent)!r} does not exist (create it first)")
        if not os.access(parent, os.W_OK):
            raise argparse.ArgumentTypeError(f"folder {str(parent)!r} is not writable")
        if suffix and p.suffix.lower() != suffix:
            raise argparse.ArgumentTypeError(f"{text!r}: the file name must end with {suffix}")
        return text

    parse.__name__ = "file"
    return parse


def open_output(path: str, append: bool, *, flag: str, buffering: int = -1):
    """Open an output text file: overwrite by default, append with --append."""
    try:
        return open(path, "a" if append else "w", buffering=buffering, encoding="utf-8")
    except OSError as exc:
        raise UsageError(flag, f"cannot write {path!r}: {exc.strerror or exc}") from None


def check_display(flag: str = "--gui") -> None:
    """PyBullet's GUI needs an X display on Linux (it exits the process from C when it cannot open one)."""
    if not sys.platform.startswith("linux"):
        return
    display = os.environ.get("DISPLAY", "")
    if not display:
        raise UsageError(flag, "needs a display (DISPLAY is not set; PyBullet's GUI uses X11); run without "
                               f"{flag} to stay headless")
    if not _x_display_opens(display):
        raise UsageError(flag, f"needs a display: DISPLAY={display} is set but no X server answers there")


def _x_display_opens(display: str) -> bool:
    """Whether Xlib can open `display` (True when libX11 is not installed: PyBullet will say more)."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("X11")
    if not name:
        return True
    try:
        x11 = ctypes.CDLL(name)
    except OSError:
        return True
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = x11.XOpenDisplay(display.encode())
    if not handle:
        return False
    x11.XCloseDisplay(handle)
    return True


def require(condition: bool, flag: str, message: str) -> None:
    """A check across flags: UsageError(flag, message) unless `condition`."""
    if not condition:
        raise UsageError(flag, message)


__all__ = ["angle_deg", "check_display", "count", "heading_deg", "in_file", "normalise_deg", "number",
           "open_output", "out_dir", "out_file", "port", "require", "run_dir", "world_file"]
