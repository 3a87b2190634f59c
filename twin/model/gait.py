"""The rock-and-walk gait rule the controller follows and the gait prediction simulates (pure math).

A *step* is one passive swing: the object leaves a turning point (rocking velocity zero) on one side and rocks
through phi = 0 to the turning point on the other side, while the arm holds the apex A still. At the zero that
ends a step, the arm *relocates* A: it turns A about the vertical through the current contact G by the
relocation angle Delta (the ICRA rule turns it by minus the step's swept angle; docs/sources.md s4), in the sense
that walks the object forward, with a minimum-jerk profile over `move.duration`, starting `move.timing` seconds
after the predicted zero.

Amplitude. During a relocation the object counter-rolls: its rim angle moves further out, by about 0.6 Delta
for a fast move (docs/sources.md s10), before it swings back. So on each side the object reaches the *arrival*
a (|phi| at the zero the relocation is aimed at) and, if the move pushes it further out, the counter-roll's
peak beyond it. The *amplitude* is the extreme of each side -- the largest |phi| between two sign changes of
phi --, the oscillation's amplitude in the usual sense and the paper's arc BX at release (the angle the next
passive swing starts from). For a slow move, or one that starts after the zero (the object already swinging
back), the extreme is the arrival itself.

Why the amplitude must be regulated. A relocation that walks forward pumps the rocking (the counter-roll lifts
the object further from phi = 0 while it is near rest), the damping takes energy out, and for a fixed Delta the
amplitude settles where the two balance. The regulator works on the arrivals, which the IMU reads with the
object at rest and the arm still: the arrival map of the 3D model with a moving apex (twin.model.prediction),
from the arrival a_k at zero k and the relocation Delta_k made there to the arrival at the next zero, is close
to linear over the useful range,

    a_{k+1} - a* = d (a_k - a*) + g (Delta_k - Delta*)     ((a*, Delta*): the steady gait whose extremes are A*)

It is inverted (deadbeat feedforward, a fraction k_db of it), and an integral term on the measured extremes
E_j (the amplitude itself) takes out what the model gets wrong:

    Delta_k = clip(Delta* - k_db d (a_k - a*) / g + k_i sum_j (A* - E_j), delta_min, delta_max).

Steering. Over a pair of steps the sideways motion cancels and the apex foot A' advances along the mean lean
direction; a turn per pair (as the planner's `turn_per_pair`: fixed, or proportional to the heading error
towards a goal and capped) is added half to the relocation that ends the pair and half to the next one, so that
each changes the pumping by half as much.

Imports nothing from sim/ (and no pybullet).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.model.dynamics import ApexTrajectory, ArcMove, LinearMove
from twin.model.kinematics import ConeKinematics

PATHS = ("arc", "chord")
STARTS = ("hand", "swing-up")
KINDS = ("regulated", "paper")
TRIGGERS = ("predicted", "threshold")


def _finite(name: str, v, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"gait {name} must be a finite number, got {v!r}")
    v = float(v)
    if lo is not None and (v < lo or (open_lo and v == lo)):
        raise ValueError(f"gait {name} must be {'>' if open_lo else '>='} {lo}, got {v!r}")
    if hi is not None and v > hi:
        raise ValueError(f"gait {name} must be <= {hi}, got {v!r}")
    return v


@dataclass(frozen=True)
class MoveConfig:
    """How the apex is relocated. Seconds and radians."""

    path: str = "arc"  # "arc": about the vertical through the contact; "chord": the straight line to the same end
    # s, minimum-jerk move. 0.8 s (measured in the twin at Table I row 1, docs/gait.md): a slower move pumps less
    # per degree of relocation, so the regulator holds the amplitude with larger relocations (longer steps),
    # and it keeps the joints under the default speed caps (a 0.4 s move with the relocation that holds 14 deg
    # needs twice them)
    duration: float = 0.8
    # s, when the arm starts moving the apex after the predicted zero (>= 0: a lead pumps more and was slower
    # in every measurement, and the step map is defined from the zero on). After the
    # zero, into the early return swing, the counter-roll lifts the object less: 0.15 s lets the relocation that
    # holds 14 deg grow from 10 to 16 deg (faster walking) at the cost of longer steps and higher joint speeds
    timing: float = 0.0
    # place the ring where the holding force presses the rod (twin.model.statics): the apex follows the path at
    # the rod; without it the rod crosses the hole during fast moves and slides along its axis (AB drifts)
    push_offset: bool = True
    push_mass: float = 0.3  # kg, the part of the object's mass the apex accelerates (measured in the twin)
    # how much of the relocation's turn the tool (the cage's ring) turns with, besides the steering turn: 0 keeps
    # the ring's orientation, 1 turns it with the object. The rod turns with the object, so a ring that stays
    # put is misaligned with it by up to the relocation angle after each move, and the tilted contact pushes
    # the rod along its axis: the rod slides through the ring and the object's tilt drifts (row 1, 40 steps:
    # 0 -> the caged point 37 mm further from B, tilt -4.8 deg; 1 -> 15 mm nearer, +1.6 deg; measured in the twin)
    tool_turn: float = 0.0
    # roll the cage about the rod with each move so that its bar (tool0 -> the hole) keeps pointing away from the
    # robot's base (twin.control.relocation.bar_roll): with the bar's direction fixed, a walk across the robot's
    # front turns the arm's plane about 80 deg under it, and past x = 0.3 m the wrist nears its singularity (wrist
    # 2 at -160 deg): wrist 1 then needs more than its cap, the moves get stretched and pump less, and the
    # amplitude collapses (docs/gait.md: the 100-step walk collapsed at step 88 without it, completes with it)
    bar_radial: bool = True

    def __post_init__(self):
        if not isinstance(self.bar_radial, bool):
            raise ValueError(f"gait move bar_radial must be true or false, got {self.bar_radial!r}")
        if self.path not in PATHS:
            raise ValueError(f"gait move path must be one of {PATHS}, got {self.path!r}")
        _finite("move duration (s)", self.duration, 0.05, 2.0)
        _finite("move timing (s)", self.timing, 0.0, 1.0)
        _finite("move push_mass (kg)", self.push_mass, 0.0, 10.0)
        _finite("move tool_turn", self.tool_turn, 0.0, 1.0)


@dataclass(frozen=True)
class RegulatorConfig:
    """Amplitude regulation: inversion of the model's step map plus integral action."""

    # fraction of the deadbeat feedback d/g the regulator applies (1: cancel an amplitude error in one step if
    # the model's map were exact; the twin's gain is 10-20 % off it, so less is more robust)
    deadbeat: float = 0.6
    integral: float = 0.3  # k_i, rad of relocation per rad of accumulated amplitude error
    delta_min: float = 0.0  # rad
    delta_max: float = math.radians(20.0)  # rad
    integral_limit: float = math.radians(6.0)  # |k_i sum e| is capped here (anti-windup), rad of relocation

    def __post_init__(self):
        _finite("regulator deadbeat", self.deadbeat, 0.0, 1.5)
        _finite("regulator integral", self.integral, 0.0, 5.0)
        _finite("regulator delta_min (rad)", self.delta_min, 0.0, math.radians(40))
        _finite("regulator delta_max (rad)", self.delta_max, self.delta_min, math.radians(40))
        _finite("regulator integral_limit (rad)", self.integral_limit, 0.0, math.radians(40))


@dataclass(frozen=True)
class SteeringConfig:
    """Heading hold / goal seeking, applied at the relocation ending each pair of steps."""

    gain: float = 0.5  # turn per radian of heading error (goal or heading mode)
    # rad per pair: a turn tau makes the pair's two relocations differ by tau, which moves the amplitudes of the
    # following steps by about +-gain_of_the_step_map tau / 2 (0.56 tau at row 1): 3 deg keeps them within 1 deg
    max_turn: float = math.radians(3.0)  # the correction's cap (a fixed turn_per_pair comes on top)
    goal_tolerance: float = 0.05  # m: stop when A' is this close to the goal (or would overshoot it)

    def __post_init__(self):
        _finite("steering gain", self.gain, 0.0, 5.0)
        _finite("steering max_turn (rad)", self.max_turn, 0.0, math.radians(45))
        _finite("steering goal_tolerance (m)", self.goal_tolerance, 0.0, 1.0, open_lo=True)


@dataclass(frozen=True)
class GaitConfig:
    """Everything that defines a gait (TOML: twin/presets/gaits/*.toml). SI units and radians."""

    name: str = "default"
    kind: str = "regulated"  # "regulated" (this project's) or "paper" (the authors' open-loop waypoints)
    ab: float = 1.35  # m, B to the caged apex along the rod (Table I row 1)
    hee: float = 1.26  # m, apex height
    rock: float = math.radians(14.0)  # rad, the commanded amplitude (|phi| at the zero ending each step)
    steps: int = 40
    heading: float = 0.0  # rad from world +x: the walking direction (the lean direction G -> A' at the start)
    turn_per_pair: float = 0.0  # rad, fixed turn at the relocation ending each pair (heading mode)
    goal: tuple[float, float] | None = None  # world (x, y) of A' to walk to (replaces steps as the end)
    #: world (x, y) of A' at the start, m (None: the dry run's default, bridge.dry_run.default_start: the walk
    #: centred in front of the robot for about 11 mm a step); a gait whose walk is longer carries its own
    start_xy: tuple[float, float] | None = None
    start: str = "hand"  # "hand" (released from rest at +rock by a person) or "swing-up" (from rest at phi = 0)
    trigger: str = "predicted"  # "predicted" (model-based zero forecast) or "threshold" (the authors' gyro rule)
    move: MoveConfig = field(default_factory=MoveConfig)
    regulator: RegulatorConfig = field(default_factory=RegulatorConfig)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    lookahead_time: float = 0.03  # s, servo_j lookahead while walking (0.03..0.2)
    servo_gain: float = 1000.0  # servo_j gain while walking (100..2000)
    # the speed caps the gait is planned for: the safety filter's (bridge.safety.SafetyConfig), a fraction of the
    # UR10's joint speed maxima and a TCP speed; a gait that needs more says so here, and a live run refuses it
    # unless the operator raises the robot's caps to match
    speed_fraction: float = 0.25
    tcp_speed_max: float = 0.5  # m/s

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"gait kind must be one of {KINDS}, got {self.kind!r}")
        if self.start not in STARTS:
            raise ValueError(f"gait start must be one of {STARTS}, got {self.start!r}")
        if self.trigger not in TRIGGERS:
            raise ValueError(f"gait trigger must be one of {TRIGGERS}, got {self.trigger!r}")
        _finite("ab (m)", self.ab, 0.0, 10.0, open_lo=True)
        _finite("hee (m)", self.hee, 0.0, self.ab, open_lo=True)
        if self.hee >= self.ab:
            raise ValueError(f"gait hee = {self.hee} m must be below ab = {self.ab} m")
        _finite("rock (rad)", self.rock, 0.0, math.radians(60), open_lo=True)
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or not 1 <= self.steps <= 100000:
            raise ValueError(f"gait steps must be a whole number >= 1, got {self.steps!r}")
        _finite("heading (rad)", self.heading, -4 * math.pi, 4 * math.pi)
        _finite("turn_per_pair (rad)", self.turn_per_pair, -math.pi / 4, math.pi / 4)
        if self.goal is not None:
            g = tuple(self.goal)
            if len(g) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in g):
                raise ValueError(f"gait goal must be two finite numbers (x, y) in m, got {self.goal!r}")
            object.__setattr__(self, "goal", (float(g[0]), float(g[1])))
        if self.start_xy is not None:
            g = tuple(self.start_xy)
            if len(g) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                      for v in g):
                raise ValueError(f"gait start_xy must be two finite numbers (x, y) in m, got {self.start_xy!r}")
            object.__setattr__(self, "start_xy", (float(g[0]), float(g[1])))
        _finite("lookahead_time (s)", self.lookahead_time, 0.03, 0.2)
        _finite("servo_gain", self.servo_gain, 100.0, 2000.0)
        _finite("speed_fraction", self.speed_fraction, 0.0, 1.0, open_lo=True)
        _finite("tcp_speed_max (m/s)", self.tcp_speed_max, 0.0, 3.0, open_lo=True)

    def with_(self, **changes) -> "GaitConfig":
        import dataclasses

        return dataclasses.replace(self, **changes)


GAIT_DIR = Path(__file__).resolve().parents[1] / "presets" / "gaits"


def gait_names() -> list[str]:
    return sorted(p.stem for p in GAIT_DIR.glob("*.toml"))


def load_gait(name_or_path: str | Path) -> GaitConfig:
    """A shipped gait by name (twin/presets/gaits/NAME.toml) or a gait TOML file."""
    from twin.config import load_toml

    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = GAIT_DIR / f"{name_or_path}.toml"
        if not p.exists():
            raise ValueError(f"--gait {name_or_path!r}: no such gait; shipped gaits: {', '.join(gait_names())} "
                             f"(or give a .toml file)")
    elif not p.exists():
        raise ValueError(f"--gait {name_or_path}: file not found")
    return load_toml(GaitConfig, p)


ANGLE_FIELDS = {"rock", "heading", "turn_per_pair", "delta_min", "delta_max", "integral_limit", "max_turn"}


def dump_gait(gait: GaitConfig, header: str = "") -> str:
    """The gait as a TOML file that load_gait reads back to an equal GaitConfig (header: comment lines; angles
    in radians, each with its degrees in a comment)."""
    import dataclasses

    def value(name, v):
        if isinstance(v, bool):
            text = "true" if v else "false"
        elif isinstance(v, str):
            text = '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        elif isinstance(v, int):
            text = str(v)
        elif isinstance(v, float):
            text = repr(v)
        elif isinstance(v, tuple):
            text = "[" + ", ".join(repr(float(x)) for x in v) + "]"
        else:
            raise TypeError(f"gait field {name}: cannot write {v!r}")
        if name in ANGLE_FIELDS and isinstance(v, float):
            text += f"   # {math.degrees(v):.3f} deg"
        return f"{name} = {text}"

    lines = [f"# {ln}" if ln else "#" for ln in header.splitlines()]
    tables = []
    for f in dataclasses.fields(gait):
        v = getattr(gait, f.name)
        if dataclasses.is_dataclass(v):
            tables.append((f.name, v))
        elif v is not None:
            lines.append(value(f.name, v))
    for name, sub in tables:
        lines += ["", f"[{name}]"] + [value(g.name, getattr(sub, g.name)) for g in dataclasses.fields(sub)]
    return "\n".join(lines) + "\n"


# ---- the relocation -------------------------------------------------------------------------------------------
def forward_sense(kin: ConeKinematics, phi_end: float, h: float) -> float:
    """Sign of the relocation angle (about +z) that walks forward after a step ending at rim angle phi_end.

    The ICRA rule turns A about G_end by minus the angle the contact swept about A' during the step. Along a leaf
    the polar angle of G about A' is monotonic in phi (lean offset plus the heading change, both odd in phi), so
    a step ending at phi_end swept in the direction sign(d polar/d phi) * sign(phi_end), and the forward
    relocation turns the other way."""
    e = 1e-4
    dpol = kin.polar_angle(e, 0.0, h) - kin.polar_angle(-e, 0.0, h) + kin.heading_change(-e, e, h)
    s = 1.0 if dpol > 0 else -1.0
    return -s if phi_end > 0 else s


def relocation_move(apex, contact_xy, angle: float, t0: float, move: MoveConfig) -> ApexTrajectory:
    """The apex trajectory of one relocation: turn `apex` about the vertical through `contact_xy` by `angle`
    (rad, about +z) over [t0, t0 + duration]; "chord" goes straight to the same end point."""
    a = tuple(float(v) for v in np.asarray(apex, dtype=float).reshape(3))
    g = (float(contact_xy[0]), float(contact_xy[1]))
    arc = ArcMove(a, g, float(angle), float(t0), move.duration)
    if move.path == "arc":
        return arc
    end = arc(t0 + move.duration)[0]
    return LinearMove(a, tuple(float(v) for v in end), float(t0), move.duration)


def rotate_about(p, centre, angle: float) -> np.ndarray:
    """Point p (x, y[, z]) turned about the vertical through centre (x, y) by angle."""
    p = np.asarray(p, dtype=float).copy()
    c, s = math.cos(angle), math.sin(angle)
    x, y = p[0] - centre[0], p[1] - centre[1]
    p[0], p[1] = centre[0] + c * x - s * y, centre[1] + s * x + c * y
    return p


# ---- amplitude regulation ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepMap:
    """The arrival map linearised at the steady gait (radians): the arrival a' at the next zero from the arrival
    a at this one and the relocation Delta made here,

        a' = arrival + decay (a - arrival) + gain (Delta - delta),

    where (arrival, delta) is the steady gait whose extremes are `amplitude` (twin.model.prediction.fit_step_map;
    for a slow move the extreme is the arrival itself, for a fast one at the zero the counter-roll's peak)."""

    decay: float
    gain: float
    amplitude: float
    arrival: float
    delta: float

    def next_arrival(self, arrival: float, delta: float) -> float:
        return self.arrival + self.decay * (arrival - self.arrival) + self.gain * (delta - self.delta)

    def delta_for(self, arrival: float, next_arrival: float) -> float:
        """The relocation that makes the next arrival `next_arrival` from `arrival`."""
        return self.delta + (next_arrival - self.arrival - self.decay * (arrival - self.arrival)) / self.gain


class AmplitudeRegulator:
    """Chooses each relocation angle at a zero (see the module docstring): the arrival map inverted at the
    steady gait (deadbeat feedforward from the arrival measured at this zero, scaled by `deadbeat`) plus an
    integral of the error of the measured extremes (the amplitude itself, which the map's model may get wrong)."""

    def __init__(self, target: float, step_map: StepMap, config: RegulatorConfig | None = None):
        self.target = float(target)
        self.map = step_map
        self.config = config or RegulatorConfig()
        self.integral = 0.0  # k_i sum e, rad of relocation
        self.last_error = 0.0

    def relocation(self, arrival: float, amplitude: float | None = None) -> float:
        """Relocation angle magnitude (rad) at a zero with |phi| = arrival; `amplitude`: the measured extreme of
        the last completed side, for the integral (None: no update)."""
        cfg = self.config
        if amplitude is not None:
            e = self.target - float(amplitude)
            self.last_error = e
            self.integral = max(-cfg.integral_limit, min(cfg.integral_limit, self.integral + cfg.integral * e))
        m = self.map
        delta = m.delta + cfg.deadbeat * (m.delta_for(arrival, m.arrival) - m.delta)
        delta += self.integral
        return max(cfg.delta_min, min(cfg.delta_max, delta))


# ---- steering ------------------------------------------------------------------------------------------------
def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def lean_direction(contact, apex) -> float:
    """Horizontal direction from the contact G to the apex foot A', rad from +x."""
    return math.atan2(float(apex[1]) - float(contact[1]), float(apex[0]) - float(contact[0]))


def mean_direction(a: float, b: float) -> float:
    return math.atan2(math.sin(a) + math.sin(b), math.cos(a) + math.cos(b))


class Steering:
    """The turn added at the relocation ending each pair. Heading mode: hold `heading` (plus the fixed
    turn_per_pair, which moves the held heading by that much per pair); goal mode: aim A' at the goal."""

    def __init__(self, gait: GaitConfig):
        self.gait = gait
        self.heading = gait.heading
        self.config = gait.steering

    def turn(self, apex_foot, lean: float | None) -> float:
        """Turn (rad) for the coming pair-ending relocation, given A' now and the pair's mean lean direction
        (contact -> A', the circular mean over the pair's two zeros: the leans of a pair lie symmetrically about
        the direction the pair advances; None: no measurement, the fixed turn only)."""
        cfg = self.config
        fixed = self.gait.turn_per_pair if self.gait.goal is None else 0.0
        if self.gait.goal is None:
            self.heading += self.gait.turn_per_pair
            want = self.heading
        else:
            d = np.asarray(self.gait.goal, dtype=float) - np.asarray(apex_foot, dtype=float)[:2]
            want = math.atan2(d[1], d[0])
        if lean is None:
            return fixed
        err = wrap(want - lean)
        return fixed + max(-cfg.max_turn, min(cfg.max_turn, cfg.gain * err))

    def arrived(self, apex_foot, pair_length: float) -> bool:
        """Goal mode: A' within tolerance of the goal, or nearer than half a pair (the next pair would overshoot)."""
        if self.gait.goal is None:
            return False
        dist = float(np.linalg.norm(np.asarray(self.gait.goal, dtype=float) - np.asarray(apex_foot, dtype=float)[:2]))
        return dist <= max(self.config.goal_tolerance, 0.5 * pair_length)


__all__ = ["GAIT_DIR", "dump_gait", "gait_names", "load_gait", "AmplitudeRegulator", "GaitConfig", "MoveConfig", "RegulatorConfig", "Steering", "SteeringConfig",
           "StepMap", "forward_sense", "lean_direction", "mean_direction", "relocation_move", "rotate_about", "wrap"]
