"""Speed of the PyBullet twin, and the calibration of its default dissipation.

    python benchmarks/bench_twin.py               real-time factor at 1 kHz: arm holding the object through the
                                                  cage (and through the ideal pivot), bare stepping and with
                                                  the simulated IMU attached (target >= 10x real time), the
                                                  cage as a link of the arm (SceneConfig.cage_mount, default)
                                                  and as its own body held by a constraint; also
                                                  the cost of p.stepSimulation alone and of a 1 kHz IMU feed.
                                                  Each figure is the median of --repeats interleaved runs.
    python benchmarks/bench_twin.py --calibrate   the damper c giving a decay of 0.70 per rock (|phi| of
                                                  successive extremes) for Table I row 1 (AB 1.35 m, hee 1.26 m),
                                                  caged, released from 10 deg; prints the decay for a few c too
    python benchmarks/bench_twin.py --cage-table  energy lost over 3 periods with the apex held still (damping 0)
                                                  for holder / cage / solver settings (issue 3), at 3, 10 and
                                                  14 deg, with the cost of Scene.step (us per physics step)

Run from the repository root (PYTHONPATH=.). Figures depend on the machine and on its load.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from twin.model.geometry import load_preset  # noqa: E402
from twin.sim.scene import Scene  # noqa: E402
from twin.sim.scene_config import HolderKind, SceneConfig  # noqa: E402
from twin.sim.imu import SimImu, SimImuConfig  # noqa: E402

AB, HEE = 1.35, 1.26


def real_time_factor(holder: str, mode: str, seconds: float, mount: str = SceneConfig().cage_mount) -> float:
    """Simulated / wall seconds of the scene at rest-released 10 deg rocking. mode: "raw" (p.stepSimulation only:
    the engine's share), "bare" (Scene.step), "imu" (Scene.step with the realistic SimImu at the configured
    feed rate), "imu1k" (the IMU fed every physics step)."""
    import pybullet as p

    cfg = SceneConfig(holder=holder, cage_mount=mount)
    if mode == "imu1k":
        cfg = cfg.with_(imu_feed_rate=1.0 / cfg.time_step)
    with Scene(cfg) as scene:
        scene.reset_rest([0.0, 0.0, HEE + scene.rim_floor_offset], math.radians(10), 0.0)
        if mode.startswith("imu"):
            scene.attach_imu(SimImu(SimImuConfig(seed=1)))
        scene.step_for(0.2)  # warm-up
        n = int(round(seconds / scene.time_step))
        t0 = time.perf_counter()
        if mode == "raw":
            for _ in range(n):
                p.stepSimulation(physicsClientId=scene.client)
        else:
            scene.step_for(seconds)
        wall = time.perf_counter() - t0
    return seconds / wall


def decay_per_rock(c: float, amplitude: float = math.radians(10), rocks: int = 4, holder: str = "cage") -> float:
    """Mean |phi_k+1| / |phi_k| over the first `rocks` half-period swings after the release."""
    with Scene(SceneConfig(holder=holder, damping=c)) as scene:
        scene.reset_rest([0.0, 0.0, HEE + scene.rim_floor_offset], amplitude, 0.0)
        phis = [amplitude]
        for _ in range(int(round(1.5 * (rocks + 1) / scene.time_step))):  # half-period ~1.3 s
            scene.step()
            phis.append(scene.object_state().phi)
    x = np.array(phis)
    s = np.signbit(x)
    cuts = np.nonzero(s[1:] != s[:-1])[0] + 1
    ext = np.array([seg.max() for seg in np.split(np.abs(x), cuts)[:-1]])
    if len(ext) < rocks + 1:
        raise RuntimeError(f"only {len(ext)} extremes observed")
    r = ext[1:rocks + 1] / ext[:rocks]
    return float(np.mean(r))


def _equilibrium_energy(scene: Scene) -> float:
    conf = scene.kin.rest_configuration([0.0, 0.0, HEE], 0.0, 0.0)
    com = conf.disk_centre + conf.rotation @ scene.preset.mass.com_vec
    return scene.mass * scene.config.gravity * (com[2] + scene.rim_floor_offset)


def energy_loss(cfg: SceneConfig, amplitude: float, periods: int = 3, engine: dict | None = None) -> dict:
    """Damping 0, released at rest from `amplitude`: fraction of the rocking energy lost after T/4 and after each
    period (T = twin.model.dynamics' linearised period), the period error, the largest rod offset in the hole, and the
    wall time of Scene.step per physics step. `engine`: extra p.setPhysicsEngineParameter settings."""
    import pybullet as p

    from twin.model.dynamics import RockingModel

    cfg = cfg.with_(damping=0.0)
    t_model = RockingModel(load_preset(cfg.preset), cfg.ab, HEE).linearised_period()
    with Scene(cfg) as scene:
        if engine:
            p.setPhysicsEngineParameter(physicsClientId=scene.client, **engine)
        scene.reset_rest([0.0, 0.0, HEE + scene.rim_floor_offset], amplitude, 0.0)
        e_eq = _equilibrium_energy(scene)
        e0 = scene.energy() - e_eq
        marks = {int(round(k * t_model / scene.time_step)): k for k in [0.25] + list(range(1, periods + 1))}
        n = max(marks)
        out, ts, phis, rod, wall = {}, [], [], 0.0, 0.0
        for i in range(1, n + 1):
            t0 = time.perf_counter()
            scene.step()
            wall += time.perf_counter() - t0
            ts.append(scene.time)
            phis.append(scene.euler()[2])
            if i % 10 == 0 and scene.holder.kind is HolderKind.CAGE:
                rod = max(rod, scene.rod_offset_in_cage())
            if i in marks:
                out[marks[i]] = 1.0 - (scene.energy() - e_eq) / e0
    from twin.analysis.oscillation import period_from_signal

    period, _ = period_from_signal(np.array(ts), np.array(phis), 2)
    return {"loss": out, "period_error": period / t_model - 1.0, "rod_offset": rod, "step_us": 1e6 * wall / n}


def cage_table() -> None:
    d = SceneConfig()  # cage_mount "link"
    c = d.with_(cage_mount="constraint")
    legacy = d.with_(cage_friction=0.6, cage_contact_stiffness=0.0, cage_contact_damping=0.0)
    rows = [
        ("ideal pivot (default)", d.with_(holder="pivot")),
        ("cage, default (link, mu 0.8, pair ERP 0.2, 50 it)", d),
        ("cage, default at 100 it", d.with_(solver_iterations=100)),
        ("cage, default at 2 kHz", d.with_(time_step=0.0005)),
        ("cage, default with 64 capsules", d.with_(cage_capsules=64)),
        ("cage, default with rod-ring mu 0.6", d.with_(cage_friction=0.6)),
        ("cage, default with rod-ring mu 1.0", d.with_(cage_friction=1.0)),
        ("cage, first wave (mu 0.6, pair ERP 0, 20 it)", legacy.with_(solver_iterations=20)),
        ("cage, first wave at 50 it", legacy),
        # issue 3 follow-up: cheaper solver settings (PyBullet's default residual threshold is 1e-7)
        ("cage, default without the floor filter", d.with_(floor_filter=False)),
        ("cage, default, solverResidualThreshold 1e-6", (d, dict(solverResidualThreshold=1e-6))),
        ("cage, default, solverResidualThreshold 1e-5", (d, dict(solverResidualThreshold=1e-5))),
        ("cage, default, solverResidualThreshold 1e-4", (d, dict(solverResidualThreshold=1e-4))),
        ("cage, default, 30 it", d.with_(solver_iterations=30)),
        ("cage, default, no cone friction", (d, dict(enableConeFriction=0))),
        ("cage, default, MLCP Dantzig solver", (d, dict(constraintSolverType=3))),
        # the cage as its own body held on tool0 by a fixed constraint (cage_mount "constraint", the old default)
        ("cage by constraint (cage_mount constraint)", c),
        ("cage by constraint, 100 it", c.with_(solver_iterations=100)),
        ("cage by constraint, 2 kHz", c.with_(time_step=0.0005)),
        ("cage by constraint, without the floor filter", c.with_(floor_filter=False)),
    ]
    print("energy lost over 3 periods, apex held still, damping 0, Table I row 1 hold (AB 1.35 m, hee 1.26 m)")
    print(f"{'configuration':48s} {'amp':>4s} {'T/4':>6s} {'1T':>6s} {'2T':>6s} {'3T':>6s}  {'period':>7s} "
          f"{'rod mm':>6s} {'us/step':>7s}")
    for name, row in rows:
        cfg, engine = row if isinstance(row, tuple) else (row, None)
        for amp in (3, 10, 14):
            r = energy_loss(cfg, math.radians(amp), engine=engine)
            loss = r["loss"]
            print(f"{name:48s} {amp:3d}d " + " ".join(f"{100 * loss[k]:5.2f}%" for k in (0.25, 1, 2, 3))
                  + f"  {100 * r['period_error']:+6.2f}% {1000 * r['rod_offset']:6.2f} {r['step_us']:7.1f}",
                  flush=True)
    print("(the cage's clearance is 25.50 mm; 'first wave' = rod-ring friction 0.6 and the pair at the world's "
          "contactERP 0; base pose as now)")


def calibrate(target: float = 0.70) -> float:
    for c in (0.05, 0.075, 0.1):
        print(f"  c = {c:.4f} N m s/rad: decay per rock {decay_per_rock(c):.4f}")
    lo, hi = 0.05, 0.12
    for _ in range(10):
        mid = 0.5 * (lo + hi)
        d = decay_per_rock(mid)
        if d > target:
            lo = mid
        else:
            hi = mid
    c = 0.5 * (lo + hi)
    print(f"calibrated c = {c:.4f} N m s/rad -> decay {decay_per_rock(c):.4f} per rock (target {target})")
    print(f"  same c, ideal pivot: decay {decay_per_rock(c, holder='pivot'):.4f}; "
          f"3 deg release (cage): {decay_per_rock(c, amplitude=math.radians(3)):.4f}")
    return c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--cage-table", action="store_true")
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per speed run")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved runs per figure (the median is printed)")
    args = ap.parse_args(argv)
    if args.calibrate:
        calibrate()
        print(f"  undamped cage (c = 0), 10 deg: decay {decay_per_rock(0.0):.4f} per rock (the cage's own loss)")
        return 0
    if args.cage_table:
        cage_table()
        return 0
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise SystemExit(f"--seconds must be > 0, got {args.seconds}")
    if not 1 <= args.repeats <= 20:
        raise SystemExit(f"--repeats must be in 1..20, got {args.repeats}")
    cfg = SceneConfig()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"PyBullet twin at {1 / cfg.time_step:g} Hz, {args.seconds:g} simulated s per run, median of "
          f"{args.repeats} interleaved runs, {os.cpu_count()} CPUs, load average {load:.2f}; IMU fed at "
          f"{cfg.imu_feed_rate:g} Hz")
    modes = [("raw", "p.stepSimulation only"), ("bare", "bare"), ("imu", "with IMU"), ("imu1k", "IMU fed at 1 kHz")]
    for holder, mount, name in (("cage", "link", "cage (arm link)"), ("cage", "constraint", "cage (constr.)"),
                                ("pivot", "link", "pivot")):
        runs: dict = {m: [] for m, _ in modes}
        for _ in range(args.repeats):
            for m, _ in modes:
                runs[m].append(real_time_factor(holder, m, args.seconds, mount))
        for m, label in modes:
            rtf = float(np.median(runs[m]))
            print(f"  {name:15s} {label:22s}: {rtf:6.1f}x real time ({1e6 * cfg.time_step / rtf:6.1f} us per step"
                  f", best {max(runs[m]):.1f}x){'' if rtf >= 10 or m != 'imu' else '  (below the 10x target)'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
