"""`rockwalk period`: free-rocking period of the twin, measured like the paper's Fig. 5 (arm holding still, IMU).

The arm holds the apex A still at the height that makes the dihedral angle at equilibrium equal --tilt-deg
(hee = AB cos(tilt), phi = 0), the object is released at rest from --amplitude-deg, and the period is measured
from the simulated IMU's quaternion: the rocking angle phi is recovered from each sample's orientation (the
IMUPLUS heading offset does not change phi) and the period is the mean spacing of its upward zero crossings
(linearly interpolated) over at least 3 full cycles. Compared with the paper's planar model (Eq. 2 linearised,
R = 0.35 m, a = 0.15 m, alpha = tilt) and with twin.model.dynamics' 3D model (linearised about phi = 0).
"""
from __future__ import annotations

import argparse
import json
import math

from scripts import validate as v
from scripts.cli import UsageError

NAME = "period"
HELP = "free-rocking period of the PyBullet twin with the apex held still (vs. the planar and 3D models)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--tilt-deg", type=v.angle_deg(5.0, 85.0, why="the dihedral angle at rest; outside 5..85 deg "
                                                                      "the hold or the floor contact degenerates"),
                        required=True,
                        help="dihedral angle at equilibrium, deg (apex height hee = AB cos(tilt)); 5..85")
    parser.add_argument("--ab", type=v.number(0.0, lo_open=True, unit="m"), default=1.35,
                        help="grip point A: distance from B along the rod, m (> 0, at most the rod length)")
    parser.add_argument("--amplitude-deg", type=v.angle_deg(0.2, 20.0, why="a small free swing: below 0.2 deg the "
                                                                           "IMU noise hides it, above 20 deg it is "
                                                                           "no longer small"),
                        default=3.0, help="release amplitude of phi, deg (0.2..20)")
    parser.add_argument("--damping", type=v.number(0.0, unit="N m s/rad", why="a damper only removes energy"),
                        default=None,
                        help="damper c about the apex-contact axis, N m s/rad, >= 0 (default: the scene's calibrated "
                             "value; 0 = loss-free; too much and the swing dies out before 3 cycles)")
    holder = parser.add_mutually_exclusive_group()
    holder.add_argument("--cage", dest="holder", action="store_const", const="cage",
                        help="hold the rod in the caging plate (default)")
    holder.add_argument("--pivot", dest="holder", action="store_const", const="pivot",
                        help="ideal ball joint between tool and A")
    parser.set_defaults(holder="cage")
    parser.add_argument("--cycles", type=v.count(3, 50), default=4, help="full cycles to measure, 3..50 (default 4)")
    parser.add_argument("--preset", default="cad_1p04kg", help="object preset (twin/presets)")
    parser.add_argument("--seed", type=v.count(0), default=0, help="simulated IMU seed, >= 0")
    parser.add_argument("--ideal-imu", action="store_true",
                        help="an ideal simulated IMU (no filter lag, fusion error or noise: SimImuConfig.ideal)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--gui", action="store_true", help="show the PyBullet GUI (needs a display)")


def run(args) -> int:
    from twin.errors import MeasurementError
    from twin.experiments.free_rocking import measure_period
    from twin.model.geometry import load_preset

    if args.gui:
        v.check_display("--gui")
    try:
        load_preset(args.preset).geometry.check_ab(args.ab)
    except ValueError as exc:
        raise UsageError("--preset" if "preset" in str(exc) else "--ab", str(exc)) from None
    try:
        res = measure_period(math.radians(args.tilt_deg), ab=args.ab, amplitude=math.radians(args.amplitude_deg),
                             damping=args.damping, holder=args.holder, cycles=args.cycles, preset=args.preset,
                             seed=args.seed, gui=args.gui, ideal_imu=args.ideal_imu)
    except MeasurementError as exc:
        raise UsageError("--damping", str(exc)) from None
    if args.json:
        print(json.dumps(res))
    else:
        print(f"tilt {res['tilt_deg']:.2f} deg, AB {res['ab_m']:.3f} m, hee {res['hee_m']:.4f} m, "
              f"{res['holder']}, damping {res['damping_Nms_per_rad']:.4g} N m s/rad")
        print(f"  twin period      {res['period_s']:.4f} s (damped-oscillation fit to {res['cycles']} cycles of "
              f"the simulated {'ideal' if res['ideal_imu'] else 'BNO055'} IMU quaternion; vs 3D model "
              f"{100 * res['period_error_vs_3d']:+.2f} %)")
        print(f"  twin, true state {res['state_period_s']:.4f} s  (zero crossings; vs 3D model "
              f"{100 * res['state_period_error_vs_3d']:+.2f} %)")
        print(f"  3D model         {res['model3d_damped_period_s']:.4f} s with the damper "
              f"({res['model3d_period_s']:.4f} s undamped), decay per rock {res['model3d_decay_per_rock']:.3f}")
        print(f"  planar Eq. 2     {res['planar_model_period_s']:.4f} s  (R 0.35 m, a 0.15 m, alpha = tilt)")
        print(f"  decay per rock   {res['fit_decay_per_rock']:.3f} from the fit, {res['decay_per_rock']:.3f} from "
              f"|phi| of successive extremes (first 4 swings)")
        if res["holder"] == "cage":
            print(f"  rod offset in the hole <= {1000 * res['max_rod_offset_m']:.2f} mm "
                  f"(clearance {1000 * res['cage_clearance_m']:.2f} mm)")
    return 0
