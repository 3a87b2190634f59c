"""The `rockwalk` command: one subcommand per module `scripts/cmd_<name>.py`.

Each subcommand module defines:
    NAME: str                       the subcommand ("plan", "period", "emulate-ur", ...)
    HELP: str                       one line for `rockwalk --help`
    add_arguments(parser) -> None   its flags (angles only in flags named ...-deg; validators: scripts.validate)
    run(args) -> int                the exit code
Modules are discovered, so adding a subcommand never edits this file.

One error path for all of them (scripts.cli): a known failure -- a bad value (ValueError, scripts.cli.UsageError,
twin.errors.MeasurementError), a missing file, a port in use, a refused connection, a closed stdout -- is one line
on stderr, `rockwalk CMD: error: ...`, and exit 2; anything else shows its traceback. `--debug` (before or after
the subcommand) shows the traceback of a known failure too. Abbreviated flags are refused (allow_abbrev=False).
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import signal
import sys
import traceback

import scripts
from scripts.cli import EXIT_USAGE, OneLineParser, ParseError, describe, silence_pybullet_banner


def _subcommand_modules():
    for info in sorted(pkgutil.iter_modules(scripts.__path__), key=lambda i: i.name):
        if info.name.startswith("cmd_"):
            yield importlib.import_module(f"scripts.{info.name}")


_DEBUG_HELP = "show the traceback of a known failure too (an unexpected one always shows it)"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="rockwalk",
        description="Rock-and-walk manipulation: plan a gait, run the PyBullet twin, bridge to a UR10.",
    )
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True
    for mod in _subcommand_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        # also after the subcommand; SUPPRESS keeps a --debug given before it
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG_HELP)
        p.set_defaults(_run=mod.run)
    return parser


def _fail(prog: str, exc: BaseException, line: str, debug: bool) -> int:
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    print(f"{prog}: error: {line}", file=sys.stderr, flush=True)
    return EXIT_USAGE


def _after_broken_pipe() -> None:
    # the reader is gone: point stdout at /dev/null so the interpreter's final flush does not fail again
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError):
        pass


def _interruptible() -> None:
    """Ctrl-C (SIGINT) raises KeyboardInterrupt even in a process started with SIGINT ignored: a non-interactive
    shell starts its background jobs so (`rockwalk run ... &` in a script, or a test suite run that way), Python
    then leaves it ignored, and a `kill -INT` -- the stop an operator's script sends -- would leave the arm
    walking. Every command here stops the arm / keeps its run folder on KeyboardInterrupt."""
    try:
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not the main thread (main() called from one): leave it
        pass


def main(argv: list[str] | None = None) -> int:
    silence_pybullet_banner()
    _interruptible()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    debug = "--debug" in argv
    try:
        args = parser.parse_args(argv)
    except ParseError as exc:
        return _fail(exc.prog, exc, exc.message, debug)
    except SystemExit as exc:  # --help / --version
        return int(exc.code or 0)
    prog = f"rockwalk {args.command}"
    try:
        rc = int(args._run(args) or 0)
        sys.stdout.flush()  # a reader that went away (`| head`) shows here, inside the error path
        return rc
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        line = describe(exc)
        if line is None:
            raise  # a bug: its traceback, exit 1
        if isinstance(exc, BrokenPipeError):
            _after_broken_pipe()
        return _fail(prog, exc, line, args.debug)


if __name__ == "__main__":
    sys.exit(main())
