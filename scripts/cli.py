"""The `rockwalk` command's one error path and its quiet start (shared by every subcommand).

Known failures -- a bad value, an address that cannot be bound or reached, a port in use, a refused connection,
a missing file or folder, a TOML that does not parse, no display for --gui, a closed stdout (broken pipe), a
measurement that cannot be made -- become ONE line on stderr, `rockwalk CMD: error: ...`, naming the flag or the
file, and exit status 2 (`describe`). Anything else is a bug: its traceback is shown (exit 1). The global
`--debug` shows the traceback of a known failure too.

Library code (twin/, bridge/) never imports this module: it raises ValueError (with twin.errors.MeasurementError
for a measurement that cannot be made) or OSError, and the dispatcher maps them here. Subcommands raise
`UsageError(flag, message)` when they know which flag is at fault.
"""
from __future__ import annotations

import argparse
import contextlib
import errno
import os
import sys

#: exit status of every known failure (argparse's own status for bad usage)
EXIT_USAGE = 2


class UsageError(ValueError):
    """A bad command-line value: `flag` (e.g. "--rock-deg", or a file name) and what is wrong, in the flag's units."""

    def __init__(self, flag: str | None, message: str):
        self.flag = flag
        self.message = message
        super().__init__(f"{flag}: {message}" if flag else message)


class OneLineParser(argparse.ArgumentParser):
    """argparse with abbreviations off and usage errors as a UsageError (one line via the dispatcher), not the
    usage text plus a line and SystemExit."""

    def __init__(self, *args, **kwargs):
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # argparse's hook for every parse error
        raise ParseError(self.prog, message)


class ParseError(UsageError):
    """A parse error from argparse (unknown flag, missing value, a validator's refusal); `prog` is the
    (sub)command it belongs to."""

    def __init__(self, prog: str, message: str):
        self.prog = prog
        super().__init__(None, f"{message} (see {prog} --help)")


_NET_ERRNOS = {errno.EADDRINUSE: "address in use", errno.EADDRNOTAVAIL: "address not available on this machine",
               errno.EACCES: "permission denied", errno.ECONNREFUSED: "connection refused",
               errno.EHOSTUNREACH: "host unreachable", errno.ENETUNREACH: "network unreachable",
               errno.ETIMEDOUT: "timed out", errno.ECONNRESET: "connection reset"}


def describe(exc: BaseException) -> str | None:
    """The one line for a known failure, or None for an unexpected exception (a bug: show its traceback)."""
    if isinstance(exc, BrokenPipeError):
        return "stdout: the reader closed the pipe (e.g. `| head`); output stopped"
    if isinstance(exc, ValueError):  # UsageError, MeasurementError, every library refusal of a value
        return _one_line(str(exc))
    if isinstance(exc, (FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError,
                        FileExistsError)):
        name = exc.filename if exc.filename is not None else ""
        return _one_line(f"{name}: {exc.strerror or exc}" if name else str(exc))
    if isinstance(exc, OSError) and exc.errno in _NET_ERRNOS:
        text = str(exc)
        if exc.strerror and exc.strerror not in text:
            text = f"{text}: {exc.strerror}"
        return _one_line(text)
    if isinstance(exc, (ConnectionError, TimeoutError)):
        return _one_line(str(exc) or type(exc).__name__)
    return None


def _one_line(text: str) -> str:
    return " ".join(text.split())


# ---- PyBullet's build-time banner ---------------------------------------------------------------------------
@contextlib.contextmanager
def c_output_silenced(fds=(1, 2)):
    """Redirect the C-level file descriptors `fds` to /dev/null inside the block (Python's own sys.stdout and
    sys.stderr are flushed first and keep working afterwards). PyBullet prints its build-time banner from C
    when the module is imported, where sys.stdout/sys.stderr redirection cannot reach."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    saved = []
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:
                continue  # not open (a daemon without stdout): nothing to silence
            os.dup2(devnull, fd)
        yield
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


class _QuietLoader:
    """Wraps pybullet's extension-module loader: creating (dlopen + PyInit) and executing it run silenced."""

    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        with c_output_silenced():
            return self._loader.create_module(spec)

    def exec_module(self, module):
        with c_output_silenced():
            self._loader.exec_module(module)

    def __getattr__(self, name):
        return getattr(self._loader, name)


class _QuietPybulletFinder:
    """A meta-path finder that only changes how `pybullet` is loaded (quietly); every other import is untouched,
    and commands that never import pybullet (plan, estimate, ...) do not pay for loading it."""

    def find_spec(self, name, path=None, target=None):
        if name != "pybullet":
            return None
        import importlib.machinery

        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and spec.loader is not None:
            spec.loader = _QuietLoader(spec.loader)
        return spec


def silence_pybullet_banner() -> None:
    """From now on, the first `import pybullet` (anywhere: twin.sim.scene, twin.sim.arm) prints no banner."""
    if not any(isinstance(f, _QuietPybulletFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietPybulletFinder())


__all__ = ["EXIT_USAGE", "OneLineParser", "ParseError", "UsageError", "c_output_silenced", "describe",
           "silence_pybullet_banner"]
