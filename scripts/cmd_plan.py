"""`rockwalk plan`: an exact rock-and-walk gait plan (paper Sec. V-A), its figures and its JSON."""
from __future__ import annotations

import json
import math

from scripts import validate as v
from scripts.cli import UsageError

NAME = "plan"
HELP = "plan a rock-and-walk gait with the exact kinematics (ICRA relocation rule); JSON and Fig. 3/10 plots"


def add_arguments(p) -> None:
    p.add_argument("--ab", type=v.number(0.0, lo_open=True, unit="m"), required=True,
                   help="distance from B to the caged apex A along the rod, m (> 0, at most the rod length)")
    p.add_argument("--hee", type=v.number(0.0, lo_open=True, unit="m"), required=True,
                   help="apex (end-effector) height above the floor, m (> 0 and below --ab: the rod cannot reach higher)")
    p.add_argument("--rock-deg", type=v.angle_deg(0.0, 180.0, lo_open=True, hi_open=True,
                                                  why="arc BX / R: at 180 deg the contact reaches C, the rim point "
                                                      "opposite B"),
                   required=True,
                   help="rocking angle phi0 = arc BX / R, deg: in (0, 180) and below the leaf's limit for this AB and "
                        "hee (the contact reaches C, the rim point opposite B, or the leaf turns singular)")
    p.add_argument("--steps", type=v.count(1, 100000), default=None, help="number of steps, >= 1 (not with --goal)")
    p.add_argument("--heading-deg", type=v.heading_deg(), default=90.0,
                   help="lean of the first step pair (contact -> A' direction) from +x, deg, within +-360 (normalised "
                        "into (-180, 180]); walking straight it is the direction of travel (default 90)")
    p.add_argument("--turn-deg", type=v.angle_deg(-180.0, 180.0, lo_open=True, hi_open=True,
                                                  why="a larger turn is a smaller one the other way"),
                   default=0.0,
                   help="heading change per step pair, deg, in (-180, 180): the relocation ending each pair pivots "
                        "the object about its contact by it, so A' also jogs sideways (the plan prints by how much)")
    p.add_argument("--start", type=v.number(unit="m"), nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="A' before the first step, m")
    p.add_argument("--goal", type=v.number(unit="m"), nargs=2, default=None, metavar=("X", "Y"),
                   help="plan towards this floor point instead of a step count, m")
    p.add_argument("--base", type=v.number(unit="m"), nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="robot base position for --goal's workspace check, m")
    p.add_argument("--reach", type=v.number(0.0, lo_open=True, unit="m"), default=None,
                   help="workspace radius about --base at the apex height, m (> 0)")
    p.add_argument("--preset", default="cad_1p04kg", help="object preset (name or TOML path) for the step duration")
    p.add_argument("--tol", type=v.number(1e-14, 1e-3, unit="rad",
                                          why="the heading quadrature's absolute tolerance: below 1e-14 rad double "
                                              "precision cannot reach it, above 1e-3 rad the plan is not exact"),
                   default=1e-12, help="absolute tolerance of the heading quadrature, rad, in [1e-14, 1e-3] "
                                       "(default 1e-12)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", default=None, metavar="FILE.png", type=v.out_file(".png"),
                   help="write Fig. 3 / Fig. 10 style plots (overwritten; the folder must exist)")
    p.add_argument("--no-coarse", action="store_true", help="skip the re-run of the authors' coarse pipeline")
    p.add_argument("--predict", action="store_true",
                   help="also predict the gait the controller actually walks (the 3D model with the apex moved as "
                        "the default gait commands, counter-roll and regulation included; a few seconds)")
    p.add_argument("--gait", default="default", metavar="NAME|FILE.toml",
                   help="with --predict: the controller's gait (its move, regulator, steering)")
    p.add_argument("--damping", type=v.number(0.0, 1.0, unit="N m s/rad", why="a damper only removes energy"),
                   default=None, help="with --predict: the model's damper (default: the twin's calibrated 0.070)")


def build(args):
    from twin.model.coarse_pipeline import coarse_displacement
    from twin.model.dynamics import RockingModel
    from twin.model.geometry import load_preset
    from twin.model.planner import GaitPlanner, GaitSpec

    try:
        preset = load_preset(args.preset)
    except (ValueError, OSError) as exc:
        raise UsageError("--preset", str(exc)) from None
    try:
        preset.geometry.check_ab(args.ab)
    except ValueError as exc:
        raise UsageError("--ab", str(exc)) from None
    v.require(args.hee < args.ab, "--hee", f"{args.hee:g} m must be below --ab {args.ab:g} m (the apex cannot be "
                                           "higher than its distance from B along the rod)")
    planner = GaitPlanner(preset.geometry)
    kin = planner.kinematics(args.ab)
    limit = math.degrees(kin.max_rocking_angle(args.hee))
    v.require(args.rock_deg < limit, "--rock-deg",
              f"{args.rock_deg:g} deg is at or past the limit {limit:.3f} deg for AB {args.ab:g} m, hee {args.hee:g} m "
              "(the contact would pass C, the rim point opposite B, or the leaf turns singular)")
    rock = math.radians(args.rock_deg)
    goal_info = None
    if args.goal is not None:
        if args.steps is not None:
            raise UsageError("--steps/--goal", "give either --steps or --goal, not both")
        if args.reach is None:
            raise UsageError("--goal", "needs --reach (the workspace radius about --base)")
        try:
            gp = planner.plan_to_goal(ab=args.ab, hee=args.hee, rock=rock, start=args.start, goal=args.goal,
                                      base_xy=args.base, reach=args.reach,
                                      turn_per_pair=math.radians(args.turn_deg), tol=args.tol)
        except ValueError as exc:
            raise UsageError("--goal/--start/--reach", str(exc)) from None
        plan = gp.plan
        goal_info = {"goal": list(args.goal), "steps_fit": gp.steps_fit, "fits_workspace": gp.fits,
                     "miss_m": gp.miss}
    else:
        if args.steps is None:
            raise UsageError("--steps", "is required (or --goal)")
        plan = planner.plan(GaitSpec(ab=args.ab, hee=args.hee, rock=rock, steps=args.steps,
                                     heading=math.radians(args.heading_deg), turn_per_pair=math.radians(args.turn_deg),
                                     start=tuple(args.start)), tol=args.tol)
    model = RockingModel(preset, args.ab, args.hee)
    duration = model.step_duration(rock)
    n = len(plan.steps)
    out = {
        "ab_m": args.ab,
        "hee_m": args.hee,
        "rock_deg": args.rock_deg,
        "steps": n,
        "displacement_m": plan.displacement,
        "step_forward_m": plan.step_forward,
        "sweep_deg": math.degrees(plan.sweep),
        "rho_inner_m": plan.rho_inner,
        "rho_outer_m": plan.rho_outer,
        "rho_release_m": plan.rho_start,
        "tilt_deg": math.degrees(model.equilibrium_tilt()),
        "step_duration_s": duration,
        "duration_s": duration * n,
        "predicted_speed_cm_s": 100 * plan.displacement / (duration * n),
        "preset": preset.name,
        "step_duration_model": "3D rigid body, apex fixed, loss-free, released at rest",
        "quadrature_tol_rad": plan.tol,
        "sideways_swing_m": plan.sideways_swing,
        "heading_deg": args.heading_deg,
        "turn_per_pair_deg": args.turn_deg,
        "turn_jog_m": plan.turn_jog,
        "first_pair_direction_deg": math.degrees(plan.first_pair_direction) if n >= 2 else None,
        "final_heading_deg": math.degrees(plan.final_heading),
        "offset_from_start_line_m": plan.offset_from_start_line,
        "waypoints": [[float(v) for v in w] for w in plan.waypoints],
    }
    if goal_info:
        out.update(goal_info)
    if getattr(args, "predict", False):
        out["predicted"] = predicted_gait(args, preset, rock, n)
    if not args.no_coarse and args.turn_deg == 0.0:
        c = coarse_displacement(kin, args.hee, rock, n)
        if c.completed:
            out["coarse_pipeline_displacement_m"] = c.displacement
            out["coarse_pipeline_sweep_deg"] = math.degrees(c.sweep)
        else:  # its trace left the sampled grid before turning back: no figure, and say so
            out["coarse_pipeline_displacement_m"] = None
            out["coarse_pipeline_note"] = (f"the coarse pipeline's trace left its sampled grid after "
                                           f"{c.euler_steps} Euler steps (release radius too close to the outer "
                                           "circle): no figure")
    return plan, kin, out


def predicted_gait(args, preset, rock: float, steps: int) -> dict:
    """The controller's gait in the 3D model (twin.model.prediction), at the plan's geometry and step count."""
    from twin.model.gait import load_gait
    from twin.model.prediction import predict
    from twin.sim.dissipation import DEFAULT_DAMPING

    gait = load_gait(args.gait).with_(ab=args.ab, hee=args.hee, rock=rock, steps=steps,
                                      heading=math.radians(args.heading_deg),
                                      turn_per_pair=math.radians(args.turn_deg))
    damping = DEFAULT_DAMPING if args.damping is None else args.damping
    p = predict(gait, preset=preset, damping=damping, start_xy=tuple(args.start))
    s = p.summary()
    s["damping_Nms_per_rad"] = damping
    s["gait"] = gait.name
    s["amplitudes_deg"] = [round(math.degrees(a), 3) for a in p.amplitudes()]
    s["step_length_mm"] = [round(1e3 * float(x), 2) for x in p.step_lengths()]
    return s


def report(args, out) -> list[str]:
    """The plan's text report, line by line (what `rockwalk plan` prints without --json)."""
    lines = [f"rock-and-walk plan: AB {args.ab} m, hee {args.hee} m, rock {args.rock_deg} deg, {out['steps']} steps",
             f"  tilt at rest           {out['tilt_deg']:.3f} deg",
             f"  annulus                {out['rho_inner_m']:.4f} .. {out['rho_outer_m']:.4f} m",
             f"  sweep per step         {out['sweep_deg']:.4f} deg",
             f"  displacement (exact)   {out['displacement_m']:.4f} m ({out['step_forward_m'] * 1000:.2f} mm/step)"]
    if out.get("coarse_pipeline_displacement_m") is not None:
        lines.append(f"  authors' coarse pipeline re-run: {out['coarse_pipeline_displacement_m']:.3f} m")
    elif "coarse_pipeline_note" in out:
        lines.append(f"  authors' coarse pipeline re-run: none ({out['coarse_pipeline_note']})")
    lines.append(f"  sideways swing of A'   {out['sideways_swing_m']:.4f} m (zig-zag of the apex across each step "
                 "pair's line)")
    if args.turn_deg != 0.0:
        lines.append(f"  turn                   {args.turn_deg:g} deg per step pair, pivoting the object about its "
                     f"contact G_end: A' jogs {1000 * out['turn_jog_m']:.1f} mm sideways at each turn")
        if out["first_pair_direction_deg"] is not None:
            lines.append(f"    first pair A'_1 -> A'_3 heads {out['first_pair_direction_deg']:.2f} deg (lean "
                         f"{args.heading_deg:g} deg + the jog); final lean {out['final_heading_deg']:.2f} deg")
        lines.append(f"    largest offset of A' from the start line {out['offset_from_start_line_m']:.4f} m "
                     "(the path curves)")
    lines.append(f"  step duration (3D)     {out['step_duration_s']:.4f} s -> {out['predicted_speed_cm_s']:.3f} cm/s")
    if "steps_fit" in out:
        lines.append(f"  steps inside workspace {out['steps_fit']} of {out['steps']}; miss {out['miss_m']:.3f} m")
    if "predicted" in out:
        pr = out["predicted"]
        lines.append(f"  predicted, the controller's gait '{pr['gait']}' (3D model, real apex moves, damper "
                     f"{pr['damping_Nms_per_rad']:.3f} N m s/rad):")
        lines.append(f"    {pr['predicted_displacement_m']:.4f} m in {pr['predicted_duration_s']:.1f} s "
                     f"({pr['predicted_speed_cm_s']:.3f} cm/s), amplitude {pr['predicted_amplitude_deg_mean']:.2f} +- "
                     f"{pr['predicted_amplitude_deg_sd']:.2f} deg, beside the ideal (teleported) "
                     f"{out['displacement_m']:.4f} m")
    if args.plot:
        lines.append(f"  plots: {args.plot}")
    return lines


def plot(args, plan, kin, path=None) -> None:
    from twin.plotting import plan_figure

    plan_figure(plan, kin, path or args.plot, title=f"AB {args.ab} m, hee {args.hee} m, arc BX {args.rock_deg} deg: "
                                                     f"{len(plan.steps)} steps")


def run(args) -> int:
    plan, kin, out = build(args)
    if args.plot:
        plot(args, plan, kin)
    if args.json:
        print(json.dumps(out))
    else:
        print("\n".join(report(args, out)))
    return 0
