"""Benchmark: does `rockwalk compare` find a reality gap put in on purpose, and does `rockwalk calibrate` recover
it? (issue 12's "must show").

    python benchmarks/bench_reality_gap.py [--steps 12] [--dir DIR] [--calibrate] [--worlds damping_2x ...]

For each world file of twin/presets/worlds (damping_2x, ab_5cm, latency_20ms by default): a dry run in that
world (the "real" run: the controller, its estimator and its prediction keep the twin's model), compared with a
dry run of the twin itself (`compare REAL TWIN`: the figures the gap should move), and with its own replay
through the twin (`compare REAL REPLAY`, same clock: the lag of the run's estimate behind the replay's). With
--calibrate, `calibrate REAL --params damping,ab,latency` and the injected value against the fitted one, with the
replayed prediction's displacement error before and after. Run folders are kept in --dir (default: a temporary
folder) and reused when they exist. Nothing is asserted: the figures are for the README.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROOT = Path(__file__).resolve().parents[1]
WORLDS = ROOT / "twin" / "presets" / "worlds"
#: the injected value of each preset, as the calibration names it
INJECTED = {"damping_2x": ("damping", 0.14), "ab_5cm": ("ab", 0.05), "latency_20ms": ("latency", 0.02)}


def _dry(out: Path, steps: int, world, seed: int) -> Path:
    from bridge.dry_run import DryRunConfig, run_dry
    from twin.model.gait import GaitConfig

    if not (out / "summary.json").exists():
        run_dry(DryRunConfig(gait=GaitConfig(steps=steps), predict=False, seed=seed, world=world), out,
                progress=False, plots=False)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--dir", default=None)
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--worlds", nargs="+", default=list(INJECTED))
    a = ap.parse_args()
    from twin.experiments.calibrate import CalibrateConfig, calibrate
    from twin.experiments.replay import ReplayConfig, replay
    from twin.runs.compare import CompareConfig, compare_runs, jsonable
    from twin.sim.world import load_world

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(a.dir) if a.dir else Path(tmp)
        d.mkdir(exist_ok=True)
        twin = _dry(d / "twin", a.steps, None, 0)
        for name in a.worlds:
            real = _dry(d / name, a.steps, load_world(WORLDS / f"{name}.toml"), 1)
            o = jsonable(compare_runs(real, twin, CompareConfig(source="true")))["overall"]
            print(f"{name}: compare REAL TWIN (truth), REAL / TWIN: period {o['period_s_a']:.3f} / "
                  f"{o['period_s_b']:.3f} s, decay {o['decay_a']:.3f} / {o['decay_b']:.3f}, arrival "
                  f"{o['arrival_deg_a']:.2f} / {o['arrival_deg_b']:.2f} deg, relocation {o['relocation_deg_a']:.2f} / "
                  f"{o['relocation_deg_b']:.2f} deg, apex step {o['apex_step_mm_a']:.1f} / {o['apex_step_mm_b']:.1f} "
                  f"mm, step length {o['step_length_mm_a']:.1f} / {o['step_length_mm_b']:.1f} mm, step zero after "
                  f"the turning point {o['event_lag_ms_a']:.1f} / {o['event_lag_ms_b']:.1f} ms")
            rep = d / f"{name}-replay"
            if not (rep / "summary.json").exists():
                replay(real, rep, ReplayConfig(seed=101))
            o = jsonable(compare_runs(real, rep, CompareConfig(source="est", align="clock")))["overall"]
            lag = "none fits the walk" if o["lag_ms"] is None else f"{o['lag_ms']:+.1f} ms"
            print(f"{name}: compare REAL REPLAY (estimates, same clock): lag of the replay's estimate {lag}, step "
                  f"timing {o['step_timing_diff_ms_mean']:+.1f} ms, phi rms {o['phi_rms_diff_deg']:.2f} deg")
            if a.calibrate:
                res = calibrate(real, CalibrateConfig(params=("damping", "ab", "latency")))
                par = ", ".join(f"{k} {p['value']:.4g} +- {p['sd']:.2g} {p['unit']}" for k, p in res.params.items())
                key, inj = INJECTED.get(name, (None, None))
                b, f = res.error_before["true"], res.error_after["true"]
                print(f"{name}: calibrate ({res.evals} replays, {res.wall_s:.0f} s): {par}; injected {key} = {inj}; "
                      f"displacement error {b['final_position_diff_m']:.4f} -> {f['final_position_diff_m']:.4f} m, "
                      f"phi rms {b['phi_rms_diff_deg']:.2f} -> {f['phi_rms_diff_deg']:.2f} deg (truth)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
