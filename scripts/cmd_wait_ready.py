"""`rockwalk wait-ready FILE...`: wait until every server named has written its ready file (--ready-file).

For scripts and pasted sessions: `rockwalk imu-emulate ... --ready-file imu.ready &` then
`rockwalk wait-ready imu.ready` returns once the stream listens (a file left by a server that was killed names a
dead pid and is ignored). Prints each file's JSON object on stdout; exit 2 with one line if the time runs out.
"""
from __future__ import annotations

import json
import time

from scripts import validate as v
from scripts.cli import UsageError

NAME = "wait-ready"
HELP = "wait until servers started with --ready-file FILE listen (for scripts and pasted sessions)"


def add_arguments(p) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="ready files the servers write (--ready-file)")
    p.add_argument("--timeout", type=v.number(0.0, 3600.0, lo_open=True, unit="s"), default=60.0,
                   help="give up after this long, s, in (0, 3600] (default 60)")


def run(args) -> int:
    from scripts.ready import read_live

    deadline = time.monotonic() + args.timeout
    pending = list(args.files)
    found = {}
    while True:
        for f in list(pending):
            info = read_live(f)
            if info is not None:
                found[f] = info
                pending.remove(f)
        if not pending:
            break
        if time.monotonic() >= deadline:
            raise UsageError(pending[0], f"no live server wrote this ready file within --timeout {args.timeout:g} s "
                                         "(did it fail to start? see its output)")
        time.sleep(0.05)
    for f in args.files:
        print(json.dumps(found[f]), flush=True)
    return 0
