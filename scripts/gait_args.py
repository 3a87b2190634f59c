"""The gait flags shared by `rockwalk sim`, `rockwalk run` and `rockwalk emulate-ur --scene`: one definition, so
a dry run, a live run and the emulated bench it is rehearsed on read the same settings the same way.

    add_gait_arguments(parser)      --gait NAME|FILE.toml, --ab, --hee, --rock-deg, --steps, --heading-deg | --goal,
                                    --turn-deg, --start hand|swing-up, --start-xy X Y
    gait_from_args(args)            the twin.model.gait.GaitConfig they describe (a shipped preset or a TOML file,
                                    with the flags overriding its fields; --hee below --ab checked)
"""
from __future__ import annotations

import math

from scripts import validate as v


def add_gait_arguments(p) -> None:
    p.add_argument("--gait", default="default", metavar="NAME|FILE.toml",
                   help="a shipped gait (default, paper, ...: twin/presets/gaits) or a gait TOML file; the flags "
                        "below override its fields")
    p.add_argument("--ab", type=v.number(0.0, lo_open=True, unit="m"), default=None,
                   help="distance from B to the caged apex along the rod, m")
    p.add_argument("--hee", type=v.number(0.0, lo_open=True, unit="m", why="the apex stands above the floor"),
                   default=None, help="apex height above the floor, m (below AB)")
    p.add_argument("--rock-deg", type=v.angle_deg(0.0, 40.0, lo_open=True,
                                                  why="the commanded amplitude; beyond 40 deg the relocations the "
                                                      "regulator needs leave the UR10's speed caps"),
                   default=None, help="commanded amplitude: |phi| at each step's zero, deg (default 14)")
    p.add_argument("--steps", type=v.count(1, 2000), default=None, help="steps to walk (with --goal: the most allowed)")
    heading = p.add_mutually_exclusive_group()
    heading.add_argument("--heading-deg", type=v.heading_deg(), default=None,
                         help="walking direction from world +x, deg (default 0: across the robot's front)")
    heading.add_argument("--goal", type=v.number(-5.0, 5.0, unit="m"), nargs=2, default=None, metavar=("X", "Y"),
                         help="walk the apex foot A' to this floor point (world, m) and stop there")
    p.add_argument("--turn-deg", type=v.angle_deg(-10.0, 10.0, why="a turn makes the pair's relocations differ by "
                                                                    "it, which the amplitude feels"),
                   default=None, help="heading change per pair of steps, deg")
    p.add_argument("--start", choices=("hand", "swing-up"), default=None,
                   help="hand: released from rest at +rock by a person (the paper's); swing-up: from rest, the "
                        "arm pumps the object up")
    p.add_argument("--start-xy", type=v.number(-5.0, 5.0, unit="m"), nargs=2, default=None, metavar=("X", "Y"),
                   help="A' at the start (world, m; default: centred on the walk in front of the robot)")


def gait_from_args(args):
    from twin.model.gait import load_gait

    gait = load_gait(args.gait)
    changes = {}
    if args.ab is not None:
        changes["ab"] = args.ab
    if args.hee is not None:
        changes["hee"] = args.hee
    if args.rock_deg is not None:
        changes["rock"] = math.radians(args.rock_deg)
    if args.steps is not None:
        changes["steps"] = args.steps
    if args.heading_deg is not None:
        changes["heading"] = math.radians(args.heading_deg)
    if args.goal is not None:
        changes["goal"] = tuple(args.goal)
        if args.steps is None:
            changes["steps"] = 400
    if args.turn_deg is not None:
        changes["turn_per_pair"] = math.radians(args.turn_deg)
    if args.start is not None:
        changes["start"] = args.start
    hee = changes.get("hee", gait.hee)
    ab = changes.get("ab", gait.ab)
    v.require(hee < ab, "--hee", f"the apex height {hee:g} m must be below AB = {ab:g} m (the apex is on the rod)")
    return gait.with_(**changes) if changes else gait


__all__ = ["add_gait_arguments", "gait_from_args"]
