"""Gait prediction: the 3D model (twin.model.dynamics, apex on a prescribed trajectory) walked by the gait rule
of twin.model.gait, with the apex moving exactly as the controller commands -- the same path, profile, timing,
regulation and steering, counter-roll included -- so the prediction is of the gait the controller runs, not of
the teleported chord-rule plan (twin.model.planner).

The loop, per step: integrate the swing with the apex held until phi_dot = 0 on the far side (that zero ends the
step; |phi| there is the step's amplitude); choose the relocation angle (AmplitudeRegulator) and the pair's turn
(Steering) from the state at that zero, as the controller does from its estimate; start the relocation
`move.timing` after the zero (for a negative timing the swing is re-entered from its dense solution that far
before the zero: the apex was still then); integrate through the move; repeat. The controller sees the zero
through an estimator and a predictor (twin.estimation); the prediction assumes both exact, which is what the
comparison with the twin measures.

`fit_step_map` linearises the model's one-step map A_{k+1} = F(A_k, Delta) at the operating point (the
relocation Delta* that holds the commanded amplitude A*), by finite differences of one-step simulations; the
regulator uses it as its feedforward.

Imports nothing from sim/ (and no pybullet).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate

from twin.model.dynamics import ApexTrajectory, FixedApex, RockingModel
from twin.model.gait import (AmplitudeRegulator, GaitConfig, StepMap, Steering, forward_sense, lean_direction,
                             mean_direction, relocation_move)
from twin.model.geometry import ObjectPreset, load_preset

RTOL, ATOL = 1e-9, 1e-10
#: the step-map fit differentiates one-step maps by finite differences of 0.5 deg: 1e-8 keeps their error
#: below 1e-6 of the difference (checked against RTOL in tests/model/test_prediction.py) at a third of the cost
FIT_RTOL, FIT_ATOL = 1e-8, 1e-9


@dataclass(frozen=True)
class _Zero:
    t: float
    psi: float
    phi: float


class _Swing:
    """One integration segment of the moving-apex model with dense output."""

    def __init__(self, model: RockingModel, apex: ApexTrajectory, t0: float, y0, t1: float, *,
                 stop_side: float | None = None, rtol: float = RTOL, atol: float = ATOL):
        rhs = model.general_rhs(apex)
        events = None
        if stop_side is not None:
            # phi_dot = 0 with phi on `stop_side` (the far turning point): for phi < 0 phi_dot rises through 0
            def zero(t, y):
                return y[2]

            zero.terminal = True
            zero.direction = 1.0 if stop_side < 0 else -1.0
            events = [zero]
        self.sol = integrate.solve_ivp(rhs, (t0, t1), list(y0), method="DOP853", rtol=rtol, atol=atol,
                                       dense_output=True, events=events)
        if not self.sol.success:
            raise ArithmeticError(f"gait prediction: {self.sol.message}")
        self.t_end = float(self.sol.t[-1])
        self.stopped = bool(events) and len(self.sol.t_events[0]) > 0

    def y(self, t: float) -> np.ndarray:
        return self.sol.sol(t)


@dataclass(frozen=True)
class PredictedStep:
    index: int
    t_zero: float  # s, the zero ending the step
    amplitude: float  # rad, the extreme |phi| of the side the step left (its start: the release, or the arrival
    #                   before it or the counter-roll's peak beyond that)
    arrival: float  # rad, |phi| at the zero ending it
    delta: float  # rad, magnitude of the relocation that ends the step (0 for the last)
    turn: float  # rad, turn added to it
    apex: np.ndarray  # (3,) apex held during the step
    contact: np.ndarray  # (3,) contact at the zero
    centre: np.ndarray | None = None  # (3,) the disk centre at the zero


@dataclass(frozen=True)
class PredictedGait:
    gait: GaitConfig
    damping: float
    steps: tuple[PredictedStep, ...]
    step_map: StepMap
    t: np.ndarray  # dense trace: time, s
    phi: np.ndarray  # rad
    apex_trace: np.ndarray  # (n, 3)
    stopped_because: str
    centre0: np.ndarray | None = None  # (3,) the disk centre at the release
    psi: np.ndarray | None = None  # rad, the heading along the dense trace (t)

    @property
    def waypoints(self) -> np.ndarray:
        """Apex positions: held during step 1, then after each relocation."""
        return np.array([s.apex for s in self.steps])

    @property
    def displacement(self) -> float:
        """The disk centre's horizontal displacement from the release to the last step zero, m: what a dry run's
        `displacement_m` measures (twin.runs.summary), so the two compare the same thing. (The apex foot's,
        first waypoint to last, differs from it when the object's tilt changes during the walk: in the model it
        does not, and the two agree to a millimetre.)"""
        if len(self.steps) < 2 or self.centre0 is None or self.steps[-1].centre is None:
            return self.apex_displacement
        return float(np.linalg.norm(self.steps[-1].centre[:2] - self.centre0[:2]))

    @property
    def apex_displacement(self) -> float:
        """The apex foot's horizontal displacement, first waypoint to last, m."""
        w = self.waypoints
        return float(np.linalg.norm(w[-1, :2] - w[0, :2])) if len(w) > 1 else 0.0

    @property
    def duration(self) -> float:
        return self.steps[-1].t_zero if self.steps else 0.0

    @property
    def speed(self) -> float:
        return self.displacement / self.duration if self.duration > 0 else 0.0

    def amplitudes(self) -> np.ndarray:
        return np.array([s.amplitude for s in self.steps])

    def step_lengths(self) -> np.ndarray:
        """Apex foot displacement per relocation, m."""
        w = self.waypoints
        return np.linalg.norm(np.diff(w[:, :2], axis=0), axis=1)

    def summary(self) -> dict:
        a = self.amplitudes()
        late = a[3:] if len(a) > 3 else a
        return {"predicted_displacement_m": self.displacement, "predicted_duration_s": self.duration,
                "predicted_speed_cm_s": 100 * self.speed, "predicted_steps": len(self.steps),
                "predicted_amplitude_deg_mean": math.degrees(float(np.mean(late))) if len(late) else math.nan,
                "predicted_amplitude_deg_sd": math.degrees(float(np.std(late))) if len(late) else math.nan,
                "step_map": {"decay": self.step_map.decay, "gain": self.step_map.gain,
                             "amplitude_rad": self.step_map.amplitude, "arrival_rad": self.step_map.arrival,
                             "delta_rad": self.step_map.delta},
                "stopped_because": self.stopped_because}


def model_for(gait: GaitConfig, preset: ObjectPreset | str | None = None, damping: float = 0.0) -> RockingModel:
    pre = preset if isinstance(preset, ObjectPreset) else load_preset(preset or "cad_1p04kg")
    return RockingModel(pre, gait.ab, gait.hee, damping=damping)


# ---- one step of the map ------------------------------------------------------------------------------------
def _one_step(model: RockingModel, gait: GaitConfig, arrival: float, delta: float, *, rtol: float = FIT_RTOL,
              atol: float = FIT_ATOL) -> tuple[float, float]:
    """From a zero at phi = -arrival (at rest), relocated by delta: (the extreme |phi| on this side -- the
    arrival or the counter-roll's peak beyond it --, |phi| at the zero on the far side)."""
    tol = {"rtol": rtol, "atol": atol}
    kin, h = model.kin, gait.hee
    apex = np.array([0.0, 0.0, h])
    phi = -arrival
    psi = kin.psi_for_lean(phi, h, 0.0)
    y_zero = np.array([psi, phi, 0.0])
    timing = gait.move.timing
    t_start, y_start = 0.0, y_zero
    if timing > 0:
        wait = _Swing(model, FixedApex(tuple(apex)), 0.0, y_zero, timing, **tol)
        t_start, y_start = timing, wait.y(timing)
    g = kin.configuration(apex, psi, phi).contact
    mv = relocation_move(apex, g[:2], forward_sense(kin, phi, h) * delta, t_start, gait.move)
    t_end = t_start + gait.move.duration
    seg = _Swing(model, mv, t_start, y_start, t_end, **tol)
    after = mv(t_end + 1.0)[0]
    rest = _Swing(model, FixedApex(tuple(after)), t_end, seg.y(t_end), t_end + 10.0, stop_side=-np.sign(phi), **tol)
    extreme = max(arrival, _side_peak(seg, t_start, t_end, phi), _side_peak(rest, t_end, rest.t_end, phi))
    return extreme, abs(float(rest.y(rest.t_end)[1]))


def _side_peak(seg: "_Swing", t0: float, t1: float, side: float, n: int = 80) -> float:
    """Largest |phi| on the side of `side` (same sign) over [t0, t1]."""
    if t1 <= t0:
        return 0.0
    ph = seg.sol.sol(np.linspace(t0, t1, n))[1]
    same = ph[np.sign(ph) == np.sign(side)]
    return float(np.max(np.abs(same))) if same.size else 0.0


def fit_step_map(model: RockingModel, gait: GaitConfig, *, d_amp: float = math.radians(0.5),
                 d_delta: float = math.radians(0.5)) -> StepMap:
    """The arrival map a' = F(a, Delta) linearised at the steady gait whose extremes are A* = gait.rock: the
    arrival a* and relocation Delta* with F(a*, Delta*) = a* and the side's extreme there A* (nested secants),
    then d = dF/da and g = dF/dDelta (central differences). Memoised: a pure function of the model's preset,
    AB and damping and of the gait's geometry, amplitude and move."""
    if model.hee is not None and abs(model.hee - gait.hee) > 1e-12:
        raise ValueError(f"the model's hee ({model.hee} m) is not the gait's ({gait.hee} m)")
    return _fit_cached(model.preset, float(model.ab), float(model.damping), float(model.g), gait.hee, gait.rock,
                       gait.move, d_amp, d_delta)


@functools.lru_cache(maxsize=64)
def _fit_cached(preset: ObjectPreset, ab: float, damping: float, g: float, hee: float, rock: float, move,
                d_amp: float, d_delta: float) -> StepMap:
    model = RockingModel(preset, ab, hee, damping=damping, g=g)
    gait = GaitConfig(ab=ab, hee=hee, rock=rock, move=move)
    return _fit_step_map(model, gait, d_amp, d_delta)


def _secant(f, x0: float, x1: float, lo: float, hi: float, tol: float = 1e-7, iters: int = 25) -> float:
    f0, f1 = f(x0), f(x1)
    for _ in range(iters):
        if abs(f1) < tol or f1 == f0:
            break
        x0, x1, f0 = x1, min(max(lo, x1 - f1 * (x1 - x0) / (f1 - f0)), hi), f1
        f1 = f(x1)
    return x1


def _fit_step_map(model: RockingModel, gait: GaitConfig, d_amp: float, d_delta: float) -> StepMap:
    target = gait.rock
    cache: dict = {}

    def steady_delta(a: float) -> float:  # the relocation that makes the arrival repeat
        if a not in cache:
            cache[a] = _secant(lambda d: _one_step(model, gait, a, d)[1] - a, math.radians(8.0),
                               math.radians(11.0), 0.0, math.radians(40.0))
        return cache[a]

    def extreme_error(a: float) -> float:
        return _one_step(model, gait, a, steady_delta(a))[0] - target

    arrival = _secant(extreme_error, target, 0.9 * target, 0.2 * target, 1.5 * target, tol=1e-6)
    delta = steady_delta(arrival)
    gain = (_one_step(model, gait, arrival, delta + d_delta)[1]
            - _one_step(model, gait, arrival, delta - d_delta)[1]) / (2 * d_delta)
    decay = (_one_step(model, gait, arrival + d_amp, delta)[1]
             - _one_step(model, gait, arrival - d_amp, delta)[1]) / (2 * d_amp)
    if not gain > 0:
        raise ValueError(f"the gait's relocation does not pump the rocking at {math.degrees(target):.1f} deg "
                         f"(step-map gain {gain:.3g}): no regulation possible with this move")
    return StepMap(decay=float(decay), gain=float(gain), amplitude=float(target), arrival=float(arrival),
                   delta=float(delta))


# ---- the whole gait --------------------------------------------------------------------------------------------
def predict(gait: GaitConfig, *, preset: ObjectPreset | str | None = None, damping: float = 0.0,
            step_map: StepMap | None = None, start_xy=(0.0, 0.0), trace_dt: float = 0.01,
            max_steps: int | None = None) -> PredictedGait:
    """Walk the gait in the 3D model (hand start: released at rest at +rock; see the module docstring)."""
    model = model_for(gait, preset, damping)
    kin, h = model.kin, gait.hee
    smap = step_map or fit_step_map(model, gait)
    reg = AmplitudeRegulator(gait.rock, smap, gait.regulator)
    steer = Steering(gait)
    n_steps = gait.steps if max_steps is None else min(gait.steps, max_steps)
    apex = np.array([start_xy[0], start_xy[1], h], dtype=float)
    phi0 = gait.rock
    psi0 = kin.psi_for_lean(phi0, h, gait.heading)
    t = 0.0
    y = np.array([psi0, phi0, 0.0])
    centre0 = kin.configuration(apex, psi0, phi0).disk_centre
    traces_t, traces_phi, traces_apex, traces_psi = [], [], [], []

    def record(seg: _Swing, t_a: float, t_b: float, apex_fn):
        if t_b <= t_a:
            return
        ts = np.arange(t_a, t_b, trace_dt)
        ys = seg.sol.sol(ts)
        traces_t.append(ts)
        traces_phi.append(ys[1])
        traces_psi.append(ys[0])
        traces_apex.append(np.array([apex_fn(tt)[0] for tt in ts]))

    steps: list[PredictedStep] = []
    side_peak = abs(phi0)  # the extreme on the side the last zero was on (the release, for the first step)
    stopped = "steps"
    foot_history: list[np.ndarray] = []
    leans: list[float] = []
    pending = 0.0
    for k in range(n_steps):
        held = FixedApex(tuple(apex))
        side = -1.0 if y[1] > 0 else 1.0  # the step ends on the other side
        swing = _Swing(model, held, t, y, t + 20.0, stop_side=side)
        if not swing.stopped:
            stopped = "stall"
            break
        tz = swing.t_end
        yz = swing.y(tz)
        arrival = abs(float(yz[1]))
        # the extreme of the side just left (the arrival there or the counter-roll beyond it): step k's amplitude
        amp = max(side_peak, _side_peak(swing, t, tz, -side))
        conf = kin.configuration(apex, float(yz[0]), float(yz[1]))
        last = k == n_steps - 1
        foot_history.append(apex[:2].copy())
        turn = 0.0
        delta = 0.0 if last else reg.relocation(arrival, amp if k > 0 else None)
        leans.append(lean_direction(conf.contact, apex))
        if not last and k % 2 == 1:  # the pair's turn, spread over this relocation and the next (as the controller)
            tau = steer.turn(apex, mean_direction(leans[-1], leans[-2]))
            turn, pending = 0.5 * tau, 0.5 * tau
        elif not last and pending:
            turn, pending = pending, 0.0
        if gait.goal is not None and k % 2 == 1 and len(foot_history) >= 3:
            pair = float(np.linalg.norm(foot_history[-1] - foot_history[-3]))
            if steer.arrived(apex, pair):
                last = True
                stopped = "goal"
        steps.append(PredictedStep(index=k, t_zero=tz, amplitude=amp, arrival=arrival, delta=0.0 if last else delta,
                                   turn=0.0 if last else turn, apex=apex.copy(), contact=conf.contact,
                                   centre=conf.disk_centre))
        record(swing, t, tz, held)
        if last:
            break
        side_peak = arrival
        t_start = tz + gait.move.timing
        y_start = yz
        if t_start > tz:
            wait = _Swing(model, held, tz, yz, t_start)
            record(wait, tz, t_start, held)
            y_start = wait.y(t_start)
        sense = forward_sense(kin, float(yz[1]), h)
        mv = relocation_move(apex, conf.contact[:2], sense * delta + turn, t_start, gait.move)
        t_end = t_start + gait.move.duration
        seg = _Swing(model, mv, t_start, y_start, t_end)
        record(seg, t_start, t_end, mv)
        side_peak = max(side_peak, _side_peak(seg, t_start, t_end, yz[1]))
        apex = np.array(mv(t_end + 1.0)[0], dtype=float)
        t, y = t_end, seg.y(t_end)
        if not (abs(y[1]) < kin.max_rocking_angle(h) and math.isfinite(y[1])):
            stopped = "fall"
            break
    cat = (lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape))
    return PredictedGait(gait=gait, damping=damping, steps=tuple(steps), step_map=smap, t=cat(traces_t, (0,)),
                         phi=cat(traces_phi, (0,)), apex_trace=cat(traces_apex, (0, 3)), stopped_because=stopped,
                         centre0=centre0, psi=cat(traces_psi, (0,)))


__all__ = ["PredictedGait", "PredictedStep", "fit_step_map", "model_for", "predict"]
