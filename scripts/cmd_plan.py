"""`rockwalk plan`: an exact rock-and-walk gait plan (paper Sec. V-A), its figures and its JSON."""
from __future__ import annotations

import json
import math

NAME = "plan"
HELP = "plan a rock-and-walk gait with the exact kinematics (ICRA relocation rule); JSON and Fig. 3/10 plots"


def add_arguments(p) -> None:
    p.add_argument("--ab", type=float, required=True, help="distance from B to the caged apex A along the rod, m")
    p.add_argument("--hee", type=float, required=True, help="apex (end-effector) height above the floor, m")
    p.add_argument("--rock-deg", type=float, required=True, help="rocking angle phi0 = arc BX, deg")
    p.add_argument("--steps", type=int, default=None, help="number of steps (not with --goal)")
    p.add_argument("--heading-deg", type=float, default=90.0, help="direction of travel from +x, deg (default 90)")
    p.add_argument("--turn-deg", type=float, default=0.0, help="heading change per step pair, deg")
    p.add_argument("--start", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="A' before the first step, m")
    p.add_argument("--goal", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="plan towards this floor point instead of a step count, m")
    p.add_argument("--base", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="robot base position for --goal's workspace check, m")
    p.add_argument("--reach", type=float, default=None, help="workspace radius about --base at the apex height, m")
    p.add_argument("--preset", default="cad_1p04kg", help="object preset (name or TOML path) for the step duration")
    p.add_argument("--tol", type=float, default=1e-12, help="absolute tolerance of the heading quadrature, rad")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="write Fig. 3 / Fig. 10 style plots")
    p.add_argument("--no-coarse", action="store_true", help="skip the re-run of the authors' coarse pipeline")


def build(args):
    from twin.model.coarse_pipeline import coarse_displacement
    from twin.model.dynamics import RockingModel
    from twin.model.geometry import load_preset
    from twin.model.planner import GaitPlanner, GaitSpec

    preset = load_preset(args.preset)
    planner = GaitPlanner(preset.geometry)
    rock = math.radians(args.rock_deg)
    goal_info = None
    if args.goal is not None:
        if args.steps is not None:
            raise ValueError("give either --steps or --goal, not both")
        if args.reach is None:
            raise ValueError("--goal needs --reach (the workspace radius about --base)")
        gp = planner.plan_to_goal(ab=args.ab, hee=args.hee, rock=rock, start=args.start, goal=args.goal,
                                  base_xy=args.base, reach=args.reach, turn_per_pair=math.radians(args.turn_deg),
                                  tol=args.tol)
        plan = gp.plan
        goal_info = {"goal": list(args.goal), "steps_fit": gp.steps_fit, "fits_workspace": gp.fits,
                     "miss_m": gp.miss}
    else:
        if args.steps is None:
            raise ValueError("--steps is required (or --goal)")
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
        "waypoints": [[float(v) for v in w] for w in plan.waypoints],
    }
    if goal_info:
        out.update(goal_info)
    if not args.no_coarse and args.turn_deg == 0.0:
        c = coarse_displacement(planner.kinematics(args.ab), args.hee, rock, n)
        out["coarse_pipeline_displacement_m"] = c.displacement
        out["coarse_pipeline_sweep_deg"] = math.degrees(c.sweep)
    return plan, planner.kinematics(args.ab), out


def run(args) -> int:
    plan, kin, out = build(args)
    if args.plot:
        from twin.plotting import plan_figure

        plan_figure(plan, kin, args.plot, title=f"AB {args.ab} m, hee {args.hee} m, arc BX {args.rock_deg} deg: "
                                               f"{len(plan.steps)} steps")
    if args.json:
        print(json.dumps(out))
    else:
        print(f"rock-and-walk plan: AB {args.ab} m, hee {args.hee} m, rock {args.rock_deg} deg, {out['steps']} steps")
        print(f"  tilt at rest           {out['tilt_deg']:.3f} deg")
        print(f"  annulus                {out['rho_inner_m']:.4f} .. {out['rho_outer_m']:.4f} m")
        print(f"  sweep per step         {out['sweep_deg']:.4f} deg")
        print(f"  displacement (exact)   {out['displacement_m']:.4f} m ({out['step_forward_m'] * 1000:.2f} mm/step)")
        if "coarse_pipeline_displacement_m" in out:
            print(f"  authors' coarse pipeline re-run: {out['coarse_pipeline_displacement_m']:.3f} m")
        print(f"  sideways swing of A'   {out['sideways_swing_m']:.4f} m")
        print(f"  step duration (3D)     {out['step_duration_s']:.4f} s -> {out['predicted_speed_cm_s']:.3f} cm/s")
        if "steps_fit" in out:
            print(f"  steps inside workspace {out['steps_fit']} of {out['steps']}; miss {out['miss_m']:.3f} m")
        if args.plot:
            print(f"  plots: {args.plot}")
    return 0
