"""Benchmark of the rocking-state estimator and the zero-velocity predictor on simulated data.

Three parts (each selectable with --part):

`effects` (the first benchmark): the model right, the simulated BNO055's effects one by one.
Truth: twin.model.dynamics.RockingModel (cad_1p04kg, AB 1.35 m, hee 1.26 m, apex fixed): a sustained rocking (damping 0,
from 16 deg) and a damped free rocking (damping 0.075 N m s/rad, from 18 deg) -> body-point motion -> twin.sim.imu
.SimImu fed at 1 kHz (tilted mount, sensor 0.5 m from the disk centre, 5 ms transport latency) in these variants:
  ideal      SimImuConfig.ideal(): exact orientation (quantised), no sample age, no gyro filter (the first version)
  +age       ideal + random sample age, uniform 0-10 ms per sample
  +lowpass   ideal + 32 Hz 2nd-order Butterworth gyro filter (7.0 ms group delay; the fusion integrates it)
  +fusion    ideal + complementary-filter fusion (tau 1 s) with the residual accel offset (~0.5 deg tilt)
  +gyro      ideal + scale-factor errors (+-1 %) and zero-rate offset drift
  realistic  all of them (the SimImuConfig defaults)
Estimators: "v1" = the first version's model (sample_delay 0, no age noise, no tilt-error states, fixed model, no
fusion replica); "v2" = the second (delay, age noise, 2 Gauss-Markov tilt-error states, fixed model: adapt False,
fusion_model "markov", the first theta and gyro models); "v3" = the current defaults (adaptive stiffness and damping,
fusion replica, tilt anchor, rate-proportional gyro noise); v2 and v3 with sample_delay set to the variant's mean
state delay (mean age + gyro group delay: 12.0 ms realistic, 0 ideal), as one would configure it for a known
sensor. The predictor's latency is the transport latency. The gyro-threshold trigger is bias-corrected and tuned per
variant on separate seeds. Printed per case and variant: phi RMS error (at the instant each estimate describes,
t > 1 s, and after the first three rocks), zero-velocity timing error (announced - true, zeros with amplitude >= 8
deg) mean and sd of predictor v1, v2, v3 (lead 50 ms) and the tuned threshold trigger, and the CPU time per sample of
v2 and v3 (filter + predictor, median over runs, time.process_time: the machine is shared).

`grid` (issue 11): the model wrong. The simulated object's period is off by -10, -5, 0, +5, +10 % (the preset's
inertia tensor about the centre of mass scaled until the linearised period is off by that much; mass and centre of
mass kept) and its damping is 0.25, 0.5, 1, 2 x the estimator's (0.075 N m s/rad); realistic SimImu. Two
scenarios per cell, fixed model (adapt False) beside adaptive (the defaults):
  free   released from rest at 20 deg, apex held, 16 s: phi RMS after the first three rocks; zero timing over the
         zeros after the first three rocks with amplitude >= 5 deg (a heavily damped free rocking has few or none:
         the count is printed)
  walk   the 3D model walked by the gait rule (twin.model.gait: relocation about the contact at each zero, the
         amplitude regulated at 14 deg with the true model's step map, minimum-jerk 0.4 s arc moves) -- the moving-apex
         model, counter-roll included -- fed to SimImu; the estimator is told apex_moving() as the controller does
         (from the move's start to its end, each widened by the servo lag 31 ms). Zero timing and the error of the
         announced amplitude (phi at the zero) over the step zeros after the third; phi RMS with the apex held
         (from 0.2 s after each move to the next).

`cost`: CPU time per sample of the current estimator against the second version's configuration (v2, above), the
fixed model and the adaptive filter's marginal alone (handover_sd 0: its estimates not conditioned on the model over
the first 2-2.5 s of learning).

    python benchmarks/bench_estimator.py [--part effects grid cost] [--seeds N] [--quick]
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import time
from dataclasses import replace

import numpy as np
from scipy import integrate
from scipy.optimize import brentq

from twin.estimation.estimator import EstimatorConfig, RockingEstimator
from twin.estimation.mount import MountConfig
from twin.estimation.zero_velocity import (ThresholdConfig, ZeroVelocityConfig, ZeroVelocityPredictor, run_predictor,
                                           run_threshold, tune_threshold)
from twin.model.dynamics import FixedApex, RockingModel
from twin.model.gait import AmplitudeRegulator, GaitConfig, forward_sense, relocation_move
from twin.model.geometry import MassProperties, load_preset
from twin.model.prediction import fit_step_map
from twin.sim.imu import SimImu, SimImuConfig
from twin.sim.model_imu import simulate_run

AB, HEE = 1.35, 1.26
MOUNT = MountConfig.from_rpy(0.1, -0.05, 1.5)
MOUNT_POS = (0.3, 0.0, 0.4)
ARM = math.radians(10.0)
MIN_AMP = math.radians(8.0)
V1 = dict(sample_delay=0.0, sample_age_sd=0.0, tilt_error_sd=0.0, adapt=False, fusion_model="markov",
          tilt_anchor_tau=0.0, gyro_scale_sd=0.0)
V2 = dict(adapt=False, fusion_model="markov", tilt_anchor_tau=0.0, gyro_scale_sd=0.0)  # + sample_delay
REAL = SimImuConfig()
VARIANTS = {
    "ideal": dict(),
    "+age": dict(sample_age_max=REAL.sample_age_max),
    "+lowpass": dict(gyro_bandwidth=REAL.gyro_bandwidth),
    "+fusion": dict(fusion_tau=REAL.fusion_tau, accel_offset_sd=REAL.accel_offset_sd),
    "+gyro": dict(gyro_scale_error=None, gyro_bias_walk=REAL.gyro_bias_walk),
    "realistic": None,
}
GRID_PERIOD = (-0.10, -0.05, 0.0, 0.05, 0.10)
GRID_DAMPING = (0.25, 0.5, 1.0, 2.0)
MODEL_DAMPING = 0.075
SERVO_LAG = 0.031  # s: the controller's lag (lookahead 0.03 s + 1 / gain 1000)


def imu_config(variant: str, seed: int) -> SimImuConfig:
    common = dict(seed=seed, mount_quat=MOUNT.quat, mount_position=MOUNT_POS)
    ch = VARIANTS[variant]
    return SimImuConfig(**common) if ch is None else SimImuConfig.ideal(**common, **ch)


def make_runs(damping, phi0_deg, duration, variant, seeds, model=None):
    model = model or RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=damping)
    return [simulate_run(model, math.radians(phi0_deg), duration, imu_config=imu_config(variant, s)) for s in seeds]


def _match(times, zeros, amps, min_amp, after=0.0):
    out = []
    for z, a in zip(zeros, amps):
        if a >= min_amp and z > after and len(times):
            i = int(np.argmin(np.abs(times - z)))
            if abs(times[i] - z) <= 0.3:
                out.append(times[i] - z)
    return out


def _third_zero(run) -> float:
    """End of the first three rocks (the third zero), s."""
    return run.zero_times[2] if len(run.zero_times) > 2 else math.inf


def predictor_errors(runs, est_cfg, delay_from_imu=False, min_amp=MIN_AMP, skip_rocks=False):
    """(timing errors, phi RMS t > 1 s, phi RMS after three rocks, CPU s per sample, missed)."""
    errs, phi_err, phi_late, costs, n_zeros = [], [], [], [], 0
    for run in runs:
        cfg = replace(est_cfg, sample_delay=run.state_delay) if delay_from_imu else est_cfg
        est = RockingEstimator(cfg, MOUNT)
        pr = ZeroVelocityPredictor.for_estimator(est, ZeroVelocityConfig(lead=0.05, latency=run.latency))
        t0 = time.process_time()
        ests, evs = run_predictor(run, est, pr)
        costs.append((time.process_time() - t0) / len(run.samples))
        ts = np.array([e.t_state for e in ests])
        e = np.array([e.phi for e in ests]) - np.interp(ts, run.t, run.phi)
        phi_err.append(e[ts > 1.0])
        phi_late.append(e[ts > _third_zero(run)])
        after = _third_zero(run) + 1e-6 if skip_rocks else 0.0
        errs += _match(np.array([e.t_zero_host for e in evs]), run.zero_times, run.zero_amplitudes, min_amp, after)
        n_zeros += sum(1 for z, a in zip(run.zero_times, run.zero_amplitudes) if a >= min_amp and z > after)
    rms = lambda x: math.degrees(float(np.sqrt(np.mean(np.concatenate(x) ** 2))))  # noqa: E731
    return np.array(errs), rms(phi_err), rms(phi_late), float(np.median(costs)), n_zeros - len(errs)


def threshold_errors(runs, tune):
    thr, _ = tune_threshold(tune, np.radians(np.arange(0.25, 9.01, 0.25)), arm=ARM, bias_of=lambda r: r.imu_bias,
                            min_amplitude=MIN_AMP)
    errs = []
    for run in runs:
        evs = run_threshold(run.samples, ThresholdConfig(threshold=thr, arm=ARM, bias=run.imu_bias))
        errs += _match(np.array([e.t_zero_host for e in evs]), run.zero_times, run.zero_amplitudes, MIN_AMP)
    return np.array(errs), thr


def ms(e):
    return f"{e.mean() * 1e3:+6.2f} / {e.std(ddof=1) * 1e3:4.2f}" if len(e) > 1 else "   n/a       "


# ---- the model-error grid --------------------------------------------------------------------------------------
def preset_with_period(ratio: float):
    """cad_1p04kg with its inertia tensor (about the centre of mass) scaled so that the linearised period at (AB,
    HEE) is `ratio` times the unscaled one."""
    pre = load_preset("cad_1p04kg")
    t0 = RockingModel(pre, AB, HEE).linearised_period()

    def scaled(s):
        mp = pre.mass
        return dataclasses.replace(pre, mass=MassProperties(mass=mp.mass, com=mp.com,
                                                            inertia=tuple(s * v for v in mp.inertia)))

    if ratio == 1.0:
        return pre
    s = brentq(lambda s: RockingModel(scaled(s), AB, HEE).linearised_period() / t0 - ratio, 0.05, 5.0, xtol=1e-10)
    return scaled(s)


@dataclasses.dataclass(frozen=True)
class WalkRun:
    """Samples and truth of the 3D model walked by the gait rule (see the module doc, `grid`)."""

    samples: tuple
    t: np.ndarray
    phi: np.ndarray
    zero_times: tuple  # step zeros (phi_dot = 0 with the apex held), s
    zero_amplitudes: tuple  # |phi| there, rad
    moves: tuple  # (t_start, t_end) of each relocation, s
    latency: float
    state_delay: float


def walk_run(truth: RockingModel, steps: int, imu_cfg: SimImuConfig, *, feed: float = 2e-3) -> WalkRun:
    gait = GaitConfig(steps=steps, ab=AB, hee=HEE)
    kin, h = truth.kin, gait.hee
    reg = AmplitudeRegulator(gait.rock, fit_step_map(truth, gait), gait.regulator)
    apex = np.array([0.0, 0.0, h])
    y = np.array([kin.psi_for_lean(gait.rock, h, 0.0), gait.rock, 0.0])
    t = 0.0
    segs, zeros, amps, moves = [], [], [], []
    for _ in range(steps):
        held = FixedApex(tuple(apex))
        side = -1.0 if y[1] > 0 else 1.0

        def zero(tt, yy):
            return yy[2]

        zero.terminal = True
        zero.direction = 1.0 if side < 0 else -1.0
        sol = integrate.solve_ivp(truth.general_rhs(held), (t, t + 20.0), list(y), method="DOP853", rtol=1e-9,
                                  atol=1e-10, dense_output=True, events=[zero])
        tz = float(sol.t[-1])
        yz = sol.sol(tz)
        segs.append((tz, held, sol.sol))
        zeros.append(tz)
        amps.append(abs(float(yz[1])))
        conf = kin.configuration(apex, float(yz[0]), float(yz[1]))
        delta = reg.relocation(abs(float(yz[1])))
        mv = relocation_move(apex, conf.contact[:2], forward_sense(kin, float(yz[1]), h) * delta, tz, gait.move)
        t_end = tz + gait.move.duration
        sol2 = integrate.solve_ivp(truth.general_rhs(mv), (tz, t_end), list(yz), method="DOP853", rtol=1e-9,
                                   atol=1e-10, dense_output=True)
        segs.append((t_end, mv, sol2.sol))
        moves.append((tz, t_end))
        apex = np.array(mv(t_end + 1.0)[0])
        t, y = t_end, sol2.sol(t_end)
    imu = SimImu(imu_cfg)
    sensor = np.asarray(imu_cfg.mount_position, dtype=float)
    tf = np.arange(0.0, t, feed)
    out, ph = [], np.empty(len(tf))
    j = 0
    for i, ti in enumerate(tf):
        while segs[j][0] < ti:
            j += 1
        _, ap, sl = segs[j]
        yy = sl(ti)
        ph[i] = yy[1]
        rot, w, _, acc = truth.point_kinematics(ap, float(ti), yy, sensor)
        out.extend(imu.update(float(ti), rot, w, acc))
    return WalkRun(tuple(out), tf, ph, tuple(zeros), tuple(amps), tuple(moves), imu_cfg.latency,
                   imu_cfg.mean_state_delay)


def walk_errors(runs, est_cfg, skip: int = 3):
    """(timing errors s, amplitude errors rad, phi RMS deg with the apex held) over the runs' step zeros after
    `skip`; apex_moving() as the controller calls it."""
    terr, aerr, pe = [], [], []
    for run in runs:
        est = RockingEstimator(replace(est_cfg, sample_delay=run.state_delay), MOUNT)
        pred = ZeroVelocityPredictor.for_estimator(est, ZeroVelocityConfig(lead=0.05, latency=run.latency))
        ests, evs, mi = [], [], 0
        for s in run.samples:
            while mi < len(run.moves) and s.t_host > run.moves[mi][1] + SERVO_LAG:
                mi += 1
            est.apex_moving(mi < len(run.moves) and run.moves[mi][0] - SERVO_LAG <= s.t_host)
            e = est.update(s)
            if e is None:
                continue
            ests.append(e)
            ev = pred.update(e)
            if ev is not None:
                evs.append(ev)
        times = np.array([ev.t_zero_host for ev in evs])
        for z, a in zip(run.zero_times[skip:], run.zero_amplitudes[skip:]):
            i = int(np.argmin(np.abs(times - z)))
            if abs(times[i] - z) < 0.3 and a >= math.radians(5):
                terr.append(times[i] - z)
                aerr.append(abs(evs[i].phi_at_zero) - a)
        ts = np.array([e.t_state for e in ests])
        held = ts > run.zero_times[skip - 1]
        for a, b in run.moves:
            held &= ~((ts > a - 0.02) & (ts < b + 0.2))
        pe.append((np.array([e.phi for e in ests]) - np.interp(ts, run.t, run.phi))[held])
    return np.array(terr), np.array(aerr), math.degrees(float(np.sqrt(np.mean(np.concatenate(pe) ** 2))))


def grid(seeds, quick: bool, periods=GRID_PERIOD, dampings=GRID_DAMPING) -> None:
    fixed, adaptive = EstimatorConfig(adapt=False), EstimatorConfig()
    dur, steps = (12.0, 10) if quick else (16.0, 16)
    n_walk = max(1, len(seeds) // 2) if not quick else 1
    print(f"\n== model-error grid: truth period off via the inertia, damping x the model's {MODEL_DAMPING} N m s/rad; "
          f"free: from 20 deg, {dur:.0f} s, seeds {list(seeds)}; walk: {steps} steps, seeds {list(seeds[:n_walk])}")
    print(f"  {'period':>6s} {'damp':>5s} | {'free: phi RMS fixed/adapt':>26s}  {'timing fixed':>14s} {'timing adapt':>14s} "
          f"{'n':>3s} | {'walk: timing fixed':>18s} {'timing adapt':>14s} {'amp err fixed/adapt':>20s} {'held phi RMS':>13s}"
          f" {'n':>3s} | learnt k, c (walk)")
    worst = {"phi": 0.0, "mean": 0.0, "sd": 0.0, "wmean": 0.0, "wsd": 0.0, "amp": 0.0}
    for p in periods:
        pre = preset_with_period(1.0 + p)
        for cm in dampings:
            truth = RockingModel(pre, AB, HEE, damping=MODEL_DAMPING * cm)
            runs = [simulate_run(truth, math.radians(20.0), dur, imu_config=SimImuConfig(
                seed=s, mount_quat=MOUNT.quat, mount_position=MOUNT_POS)) for s in seeds]
            ef, _, pf, _, _ = predictor_errors(runs, fixed, True, math.radians(5), skip_rocks=True)
            ea, _, pa, _, _ = predictor_errors(runs, adaptive, True, math.radians(5), skip_rocks=True)
            walks = [walk_run(truth, steps, SimImuConfig(seed=s, mount_quat=MOUNT.quat, mount_position=MOUNT_POS))
                     for s in seeds[:n_walk]]
            wf, af, hf = walk_errors(walks, fixed)
            wa, aa, ha = walk_errors(walks, adaptive)
            k_c = _learnt(walks[-1], adaptive)
            print(f"  {100 * p:+5.0f}% {cm:5.2f} | {pf:11.3f} / {pa:.3f} deg  {ms(ef):>14s} {ms(ea):>14s} {len(ea):3d} | "
                  f"{ms(wf):>18s} {ms(wa):>14s} {math.degrees(af.mean()):+7.2f} / {math.degrees(aa.mean()):+.2f} deg "
                  f"{hf:5.3f}/{ha:5.3f} {len(wa):3d} | k {k_c[0]:.3f} (1/(1+p)^2 {1 / (1 + p) ** 2:.3f}), "
                  f"c {k_c[1]:.4f}", flush=True)
            worst["phi"] = max(worst["phi"], pa)
            if len(ea) > 1:
                worst["mean"] = max(worst["mean"], abs(ea.mean()) * 1e3)
                worst["sd"] = max(worst["sd"], ea.std(ddof=1) * 1e3)
            worst["wmean"] = max(worst["wmean"], abs(wa.mean()) * 1e3)
            worst["wsd"] = max(worst["wsd"], wa.std(ddof=1) * 1e3)
            worst["amp"] = max(worst["amp"], abs(math.degrees(aa.mean())))
    print(f"  adaptive, worst cell: free phi RMS {worst['phi']:.3f} deg, free timing |mean| {worst['mean']:.2f} ms, "
          f"sd {worst['sd']:.2f} ms; walk timing |mean| {worst['wmean']:.2f} ms, sd {worst['wsd']:.2f} ms, "
          f"|amplitude error| {worst['amp']:.2f} deg")


def _learnt(run: WalkRun, cfg: EstimatorConfig) -> tuple[float, float]:
    est = RockingEstimator(replace(cfg, sample_delay=run.state_delay), MOUNT)
    mi = 0
    for s in run.samples:
        while mi < len(run.moves) and s.t_host > run.moves[mi][1] + SERVO_LAG:
            mi += 1
        est.apex_moving(mi < len(run.moves) and run.moves[mi][0] - SERVO_LAG <= s.t_host)
        est.update(s)
    return est.stiffness, est.damping


def effects(seeds, quick: bool, variants) -> None:
    tune_seeds = [900, 901]
    dur_s, dur_d = (8.0, 8.0) if quick else (20.0, 12.0)
    cases = [("sustained rocking, c = 0, from 16 deg", 0.0, 16.0, dur_s),
             ("damped free rocking, c = 0.075 N m s/rad, from 18 deg", 0.075, 18.0, dur_d)]
    print(f"object cad_1p04kg, AB {AB} m, hee {HEE} m; SimImu 100 Hz fed at 1 kHz, transport 5 ms; mount rpy "
          f"(0.1, -0.05, 1.5) rad at {MOUNT_POS} m; {len(seeds)} eval seeds, threshold tuned on seeds {tune_seeds}; "
          f"zeros with amplitude >= 8 deg; timing = mean / sd in ms; phi RMS: t > 1 s (after three rocks)")
    for name, damping, phi0, dur in cases:
        print(f"\n== {name}, {dur:.0f} s per run")
        print(f"  {'IMU':10s} {'phi RMS v1':>10s} {'v2':>16s} {'v3':>16s}   {'predictor v1':>14s}   {'v2':>14s}   "
              f"{'v3':>14s}   {'threshold (tuned)':>26s}   cpu v2 / v3  missed v1/v2/v3")
        for variant in variants:
            runs = make_runs(damping, phi0, dur, variant, seeds)
            tune = make_runs(damping, phi0, dur, variant, tune_seeds)
            e1, p1, _, _, m1 = predictor_errors(runs, EstimatorConfig(damping=damping, **V1))
            e2, p2, q2, c2, m2 = predictor_errors(runs, EstimatorConfig(damping=damping, **V2), delay_from_imu=True)
            e3, p3, q3, c3, m3 = predictor_errors(runs, EstimatorConfig(damping=damping), delay_from_imu=True)
            try:
                te, thr = threshold_errors(runs, tune)
                tstr = f"{ms(te)} ({math.degrees(thr):.2f} deg/s)"
            except ValueError:
                tstr = "no threshold catches all"
            print(f"  {variant:10s} {p1:8.3f} d {p2:7.3f} ({q2:.3f}) {p3:7.3f} ({q3:.3f})   {ms(e1):>14s}   {ms(e2):>14s}   "
                  f"{ms(e3):>14s}   {tstr:>26s}   {c2 * 1e6:4.0f} / {c3 * 1e6:4.0f} us  {m1}/{m2}/{m3}  (n={len(e3)})",
                  flush=True)


def cost(seeds, quick: bool) -> None:
    model = RockingModel(load_preset("cad_1p04kg"), AB, HEE, damping=0.0)
    run = simulate_run(model, math.radians(16.0), 8.0 if quick else 20.0, imu_config=imu_config("realistic", seeds[0]))
    res: dict[str, list[float]] = {}
    cfgs = {"v2 (fixed, markov)": EstimatorConfig(damping=0.0, sample_delay=run.state_delay, **V2),
            "v3 fixed model": EstimatorConfig(damping=0.0, sample_delay=run.state_delay, adapt=False),
            "v3 adaptive alone": EstimatorConfig(damping=0.0, sample_delay=run.state_delay, handover_sd=0.0),
            "v3 (defaults)": EstimatorConfig(damping=0.0, sample_delay=run.state_delay)}
    for _ in range(3 if quick else 7):
        for name, cfg in cfgs.items():
            est = RockingEstimator(cfg, MOUNT)
            pr = ZeroVelocityPredictor.for_estimator(est, ZeroVelocityConfig(lead=0.05, latency=run.latency))
            t0 = time.process_time()
            run_predictor(run, est, pr)
            res.setdefault(name, []).append((time.process_time() - t0) / len(run.samples))
    base = float(np.median(res["v2 (fixed, markov)"]))
    print("\n== cost per sample (filter + predictor, CPU time, median of runs interleaved)")
    for name, v in res.items():
        print(f"  {name:20s} {np.median(v) * 1e6:6.0f} us  ({np.median(v) / base:.2f} x v2), states "
              f"{RockingEstimator(cfgs[name], MOUNT).nx}")


# ---- the README's hardware-free session ---------------------------------------------------------------------------
SESSION_MOUNT_RPY_DEG = (10.0, -20.0, 35.0)


def stream(motion, duration: float, imu_cfg: SimImuConfig, feed: float = 200.0):
    """(samples, truth t, truth phi) of `motion` fed to SimImu at `feed` Hz, offline (what `rockwalk imu-emulate`
    streams in real time; its default --feed-hz is 200)."""
    imu = SimImu(imu_cfg)
    out, ts, ph = [], [], []
    for k in range(int(duration * feed) + 1):
        t = k / feed
        out.extend(imu.update(t, *motion(t)))
        ts.append(t)
        ph.append(_motion_phi(motion))
    return out, np.array(ts), np.array(ph)


def _motion_phi(motion) -> float:
    """phi of a ModelMotion (or of the one a RestThenRelease wraps: at its zero crossing during the rest)."""
    return float(getattr(motion, "motion", motion).state()[1])


def session(seed: int, duration: float, cfg: EstimatorConfig, *, rest: float = 6.0):
    """The README session offline: imu-emulate --mount-rpy-deg 10 -20 35 --rest-s 6 (the model, loss-free at 14
    deg, the realistic SimImu, latency 10 ms), calibrate-mount (rest 3 s, then 6 s of rocking from the push), then
    estimate on a fresh stream for `duration` s of rocking. Returns (calibration, estimates, truth t, truth phi,
    truth theta at the extremes (rad), estimated theta at the estimated extremes (rad), their t_state)."""
    from bridge.imu_stream import RestThenRelease
    from twin.estimation.mount import calibrate_mount
    from twin.model.motion import default_row1_motion

    mount = MountConfig.from_rpy(*(math.radians(x) for x in SESSION_MOUNT_RPY_DEG))
    imu_cfg = SimImuConfig(seed=seed, latency=0.010, mount_quat=mount.quat)
    cal_samples, _, _ = stream(RestThenRelease(default_row1_motion(), rest), rest + 6.5, imu_cfg)
    still = [s for s in cal_samples if s.t_device < 3.0]
    rock = [s for s in cal_samples if rest <= s.t_device < rest + 6.0]
    motion = default_row1_motion()
    kin, hee = motion.model.kin, motion.model.hee
    cal = calibrate_mount(still, rock, kin, hee)
    # the same stream again: imu-emulate --tcp gives each client a fresh SimImu of the same seed (same offsets)
    samples, t, phi = stream(RestThenRelease(motion, rest), rest + duration, imu_cfg)
    t = t - rest  # the truth's phi is the motion's own (t0 + t - rest); before the release, 0
    est = RockingEstimator(replace(cfg, sample_delay=imu_cfg.mean_state_delay), cal.mount)
    ests = [e for e in (est.update(s) for s in samples) if e is not None]
    ts = np.array([e.t_state for e in ests])
    w = np.array([e.phi_dot for e in ests])
    ext = [i for i in range(1, len(ests)) if ts[i] > rest + 1.0 and w[i - 1] * w[i] < 0]
    th_est = np.array([ests[i].theta for i in ext])
    th_true = np.array([kin.tilt(math.copysign(math.radians(14.0), ests[i].phi), hee) for i in ext])
    return cal, ests, th_true, th_est, ts[ext]


def session_part(seeds, quick: bool) -> None:
    dur = 20.0 if quick else 60.0
    print(f"\n== README session offline (mount rpy {SESSION_MOUNT_RPY_DEG} deg, loss-free 14 deg, {dur:.0f} s of "
          f"rocking after calibrate-mount): theta at the estimated extremes, estimated - true (tilt(14 deg, hee)), "
          f"phi extremes")
    for name, cfg in (("v2 (fixed, markov)", EstimatorConfig(**V2)), ("v3 (defaults)", EstimatorConfig())):
        for seed in seeds:
            cal, ests, th_true, th_est, te = session(seed, dur, cfg)
            err = np.degrees(th_est - th_true)
            n = len(err)
            first, last = err[: max(1, n // 6)].mean(), err[-max(1, n // 6):].mean()
            slope = np.polyfit(te, err, 1)[0] * 60.0 if n > 2 else math.nan
            ph = np.array([e.phi for e in ests])
            print(f"  {name:20s} seed {seed}: mount error {math.degrees(cal.axis_residual):.2f} deg resid; theta err "
                  f"mean {err.mean():+.3f} max |{np.abs(err).max():.3f}| deg, first / last sixth {first:+.3f} / "
                  f"{last:+.3f}, drift {slope:+.3f} deg/min; phi extremes {math.degrees(ph.min()):+.2f} / "
                  f"{math.degrees(ph.max()):+.2f} deg (true +-14)", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4, help="evaluation seeds per case (tuning uses other seeds)")
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--part", nargs="*", default=["effects", "grid", "session", "cost"],
                    choices=["effects", "grid", "session", "cost"])
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--periods", nargs="*", type=float, default=list(GRID_PERIOD),
                    help="grid: the truth's period offsets (fractions, e.g. -0.1 0.05)")
    ap.add_argument("--dampings", nargs="*", type=float, default=list(GRID_DAMPING),
                    help="grid: the truth's damping as multiples of the model's")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("--seeds must be >= 1")
    seeds = list(range(100, 100 + args.seeds))
    if "effects" in args.part:
        effects(seeds, args.quick, args.variants)
    if "grid" in args.part:
        grid(seeds, args.quick, args.periods, args.dampings)
    if "session" in args.part:
        session_part(seeds[:2], args.quick)
    if "cost" in args.part:
        cost(seeds, args.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
