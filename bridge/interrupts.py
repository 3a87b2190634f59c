"""SIGTERM handled as Ctrl-C while a run walks: a KeyboardInterrupt in the main thread, which the controller
turns into an arm stop and a completed run folder (twin.control.controller.RockWalkController.run). Shared by
the dry run and the live run."""
from __future__ import annotations

import contextlib
import signal


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block SIGTERM raises KeyboardInterrupt (main thread only; elsewhere nothing changes); the
    previous handler is restored after."""

    def _term(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, _term)
    except ValueError:  # not in the main thread
        previous = None
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


__all__ = ["sigterm_as_interrupt"]
