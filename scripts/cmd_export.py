"""`rockwalk export RUN_DIR --mcap FILE`: a run folder as an MCAP file for Foxglove (twin.runs.export: Foxglove's
FrameTransform, PoseInFrame, PosesInFrame and Log schemas in JSON, the signals as plottable messages), its topics
under a prefix so that two runs open side by side."""
from __future__ import annotations

import json

from scripts import validate as v

NAME = "export"
HELP = "export a run folder as MCAP for Foxglove (frames, object and arm poses, signals, events)"


def add_arguments(p) -> None:
    p.add_argument("run_dir", type=v.run_dir(), metavar="RUN_DIR", help="the run folder")
    p.add_argument("--mcap", type=v.out_file(".mcap"), required=True, metavar="FILE.mcap", help="the MCAP file to write")
    p.add_argument("--prefix", default=None, metavar="NAME",
                   help="topic and frame prefix (default: the run folder's name)")
    p.add_argument("--json", action="store_true", help="print {topic: message count}")


def run(args) -> int:
    from twin.runs.export import export_mcap

    counts = export_mcap(args.run_dir, args.mcap, prefix=args.prefix)
    if args.json:
        print(json.dumps(counts))
        return 0
    print(f"wrote {args.mcap}: {sum(counts.values())} messages")
    for topic, n in counts.items():
        print(f"  {topic}: {n}")
    return 0
