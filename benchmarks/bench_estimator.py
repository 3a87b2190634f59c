"""Benchmark of the rocking-state estimator and the zero-velocity predictor on simulated data, effect by effect.

Truth: twin.model.dynamics.RockingModel (cad_1p04kg, AB 1.35 m, hee 1.26 m, apex fixed): a sustained rocking (damping 0,
from 16 deg) and a damped free rocking (damping 0.075 N m s/rad, from 18 deg) -> body-point motion -> twin.sim.imu
.SimImu fed at 1 kHz (tilted mount, sensor 0.5 m from the disk centre, 5 ms transport latency) in these variants:
  ideal      SimImuConfig.ideal(): exact orientation (quantised), no sample age, no gyro filter (the first version)
  +age       ideal + random sample age, uniform 0-10 ms per sample
  +lowpass   ideal + 32 Hz 2nd-order Butterworth gyro filter (7.0 ms group delay; the fusion integrates it)
  +fusion    ideal + complementary-filter fusion (tau 1 s) with the residual accel offset (~0.5 deg tilt)
  +gyro      ideal + scale-factor errors (+-1 %) and zero-rate offset drift
  realistic  all of them (the SimImuConfig defaults)
Estimators: "v1" = the first version's model (EstimatorConfig with sample_delay = 0, no age noise, no tilt-error
states); "v2" = the defaults (age noise, 2 tilt-error states) with sample_delay set to the variant's mean state
delay (mean age + gyro group delay: 12.0 ms realistic, 0 ideal), as one would configure it for a known sensor. The predictor's latency is the
transport latency. The gyro-threshold trigger is bias-corrected and tuned per variant on separate seeds.
Prints per case and variant: phi RMS error (at the instant each estimate describes, t > 1 s), zero-velocity timing
error (announced - true, zeros with amplitude >= 8 deg) mean and sd of predictor v1, v2 (lead 50 ms) and the
tuned threshold trigger, and the cost per sample of v2 (filter + predictor, median over runs).

    python benchmarks/bench_estimator.py [--seeds N] [--quick]
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from twin.model.dynamics import RockingModel
from twin.estimation.estimator import EstimatorConfig, RockingEstimator
from twin.sim.model_imu import simulate_run
from twin.model.geometry import load_preset
from twin.estimation.mount import MountConfig
from twin.sim.imu import SimImuConfig
from twin.estimation.zero_velocity import (ThresholdConfig, ZeroVelocityConfig, ZeroVelocityPredictor, run_predictor,
                                run_threshold, tune_threshold)

AB, HEE = 1.35, 1.26
MOUNT = MountConfig.from_rpy(0.1, -0.05, 1.5)
MOUNT_POS = (0.3, 0.0, 0.4)
ARM = math.radians(10.0)
MIN_AMP = math.radians(8.0)
V1 = dict(sample_delay=0.0, sample_age_sd=0.0, tilt_error_sd=0.0)
REAL = SimImuConfig()
VARIANTS = {
    "ideal": dict(),
    "+age": dict(sample_age_max=REAL.sample_age_max),
    "+lowpass": dict(gyro_bandwidth=REAL.gyro_bandwidth),
    "+fusion": dict(fusion_tau=REAL.fusion_tau, accel_offset_sd=REAL.accel_offset_sd),
    "+gyro": dict(gyro_scale_error=None, gyro_bias_walk=REAL.gyro_bias_walk),
    "realistic": None,
}


def imu_config(variant: str, seed: int) -> SimImuConfig:
    common = dict(seed=seed, mount_quat=MOUNT.quat, mount_position=MOUNT_POS)
    ch = VARIANTS[variant]
    return SimImuConfig(**common) if ch is None else SimImuConfig.ideal(**common, **ch)


def make_runs(damping, phi0_deg, duration, variant, seeds):
    model = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=damping)
    return [simulate_run(model, math.radians(phi0_deg), duration, imu_config=imu_config(variant, s)) for s in seeds]


def _match(times, run):
    out = []
    for z, a in zip(run.zero_times, run.zero_amplitudes):
        if a >= MIN_AMP and len(times):
            i = int(np.argmin(np.abs(times - z)))
            if abs(times[i] - z) <= 0.3:
                out.append(times[i] - z)
    return out


def predictor_errors(runs, est_cfg, delay_from_imu=False):
    errs, phi_err, costs, n_zeros = [], [], [], 0
    for run in runs:
        cfg = replace(est_cfg, sample_delay=run.state_delay) if delay_from_imu else est_cfg
        est = RockingEstimator(cfg, MOUNT)
        pr = ZeroVelocityPredictor.for_estimator(est, ZeroVelocityConfig(lead=0.05, latency=run.latency))
        t0 = time.perf_counter()
        ests, evs = run_predictor(run, est, pr)
        costs.append((time.perf_counter() - t0) / len(run.samples))
        ts = np.array([e.t_state for e in ests])
        k = ts > 1.0
        phi_err.append((np.array([e.phi for e in ests]) - np.interp(ts, run.t, run.phi))[k])
        errs += _match(np.array([e.t_zero_host for e in evs]), run)
        n_zeros += sum(1 for a in run.zero_amplitudes if a >= MIN_AMP)
    pe = np.concatenate(phi_err)
    return np.array(errs), math.degrees(float(np.sqrt(np.mean(pe ** 2)))), float(np.median(costs)), n_zeros - len(errs)


def threshold_errors(runs, tune):
    thr, _ = tune_threshold(tune, np.radians(np.arange(0.25, 9.01, 0.25)), arm=ARM, bias_of=lambda r: r.imu_bias,
                            min_amplitude=MIN_AMP)
    errs = []
    for run in runs:
        evs = run_threshold(run.samples, ThresholdConfig(threshold=thr, arm=ARM, bias=run.imu_bias))
        errs += _match(np.array([e.t_zero_host for e in evs]), run)
    return np.array(errs), thr


def ms(e):
    return f"{e.mean() * 1e3:+6.2f} / {e.std(ddof=1) * 1e3:4.2f}" if len(e) > 1 else "   n/a     "


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4, help="evaluation seeds per case (tuning uses other seeds)")
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    args = ap.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("--seeds must be >= 1")
    eval_seeds = list(range(100, 100 + args.seeds))
    tune_seeds = [900, 901]
    dur_s, dur_d = (8.0, 8.0) if args.quick else (20.0, 12.0)
    cases = [("sustained rocking, c = 0, from 16 deg", 0.0, 16.0, dur_s),
             ("damped free rocking, c = 0.075 N m s/rad, from 18 deg", 0.075, 18.0, dur_d)]
    print(f"object cad_1p04kg, AB {AB} m, hee {HEE} m; SimImu 100 Hz fed at 1 kHz, transport 5 ms; mount rpy "
          f"(0.1, -0.05, 1.5) rad at {MOUNT_POS} m; {args.seeds} eval seeds, threshold tuned on seeds {tune_seeds}; "
          f"zeros with amplitude >= 8 deg; timing = mean / sd in ms")
    for name, damping, phi0, dur in cases:
        print(f"\n== {name}, {dur:.0f} s per run")
        print(f"  {'IMU':10s} {'phi RMS v1':>10s} {'phi RMS v2':>10s}   {'predictor v1':>14s}   {'predictor v2':>14s}"
              f"   {'threshold (tuned)':>26s}   v2 cost  missed v1/v2")
        for variant in args.variants:
            runs = make_runs(damping, phi0, dur, variant, eval_seeds)
            tune = make_runs(damping, phi0, dur, variant, tune_seeds)
            e1, p1, _, m1 = predictor_errors(runs, EstimatorConfig(damping=damping, **V1))
            e2, p2, c2, m2 = predictor_errors(runs, EstimatorConfig(damping=damping), delay_from_imu=True)
            try:
                te, thr = threshold_errors(runs, tune)
                tstr = f"{ms(te)} ({math.degrees(thr):.2f} deg/s)"
            except ValueError:
                tstr = "no threshold catches all"
            print(f"  {variant:10s} {p1:8.3f} d {p2:8.3f} d   {ms(e1):>14s}   {ms(e2):>14s}   {tstr:>26s}   "
                  f"{c2 * 1e6:5.0f} us  {m1}/{m2}  (n={len(e2)})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
