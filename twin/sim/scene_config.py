"""SceneConfig: every setting of the PyBullet twin's scene (frozen; load from TOML with `load_scene_config`).

SI units and radians. The shipped default is twin/presets/scene_default.toml (identical to SceneConfig()).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from pathlib import Path

from twin.config import finite_tuple, load_toml
from twin.sim.dissipation import DEFAULT_DAMPING

DEFAULT_SCENE_FILE = Path(__file__).resolve().parents[1] / "presets" / "scene_default.toml"


class HolderKind(enum.StrEnum):
    """What holds the apex A on tool0 (twin.sim.holders): the caging plate or an ideal ball joint."""

    CAGE = "cage"  # a plate with a hole around the rod (the paper's end effector, docs/sources.md s2)
    PIVOT = "pivot"  # an ideal ball joint between tool0 and A (a loss-free reference)


class CageMount(enum.StrEnum):
    """How the cage is held on tool0 (SceneConfig.cage_mount)."""

    LINK = "link"  # a fixed child link of tool0 in the arm's multibody
    CONSTRAINT = "constraint"  # its own body on a fixed constraint to tool0


@dataclass(frozen=True)
class SceneConfig:
    # the object and where it is held
    preset: str = "cad_1p04kg"  # twin.model.geometry preset name (or a preset TOML path)
    ab: float = 1.35  # grip point A: distance from B along the rod, m (Table I row 1)
    # the simulated object's mass properties against the preset's (a "real" object that differs from the model:
    # twin.sim.world): mass and inertia about the centre of mass times mass_scale, the inertia times
    # inertia_scale on top, the centre of mass moved by com_offset (body frame, m)
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # HolderKind (the TOML strings "cage" / "pivot" are converted): "cage": plate with a hole around the rod;
    # "pivot": ideal ball joint tool-A
    holder: HolderKind = HolderKind.CAGE
    damping: float = DEFAULT_DAMPING  # c of twin.sim.dissipation.AxisDamper, N m s/rad (0 = loss-free)
    # physics
    time_step: float = 0.001  # s (1 kHz)
    # 50: the caged rod's losses are converged (50 vs 100 iterations: 1.4 vs 1.5 % over 3 periods at 3 deg);
    # at 20 the first-wave ring contact was under-converged (0.9 % vs 2.9 % at 50: an artefact). Periods equal.
    solver_iterations: int = 50
    contact_erp: float = 0.0  # 0: no positional push-out of contacts (docs/sources.md s10: keeps squeeze physical)
    floor_friction: float = 1.0  # PyBullet multiplies it with the object's lateral friction (0.6 in its URDF)
    gravity: float = 9.81  # m/s^2
    # the arm: base on a pedestal, pose in the world (the floor is z = 0)
    # y = -0.9: the object clears the pedestal by >= 9 cm over the row-1 range (x -0.9..0.9 m, apex y +-0.25 m,
    # +-14 deg); at -0.75 the disk cut 6 cm into it at apex y = -0.25 m, x >= 0.5 m (tests/sim/test_scene.py)
    arm_base_position: tuple[float, float, float] = (0.0, -0.9, 1.0)
    arm_base_yaw: float = math.pi / 2  # rad; +pi/2 points the base x axis along world +y (towards the walk)
    pedestal: bool = True  # a box under the base, from the floor to arm_base_position z
    pedestal_half_size: tuple[float, float] = (0.15, 0.15)  # m, the box's half extents along world x and y
    # the cage (urdf/end_effector.urdf's geometry is generated from these numbers)
    cage_hole_diameter: float = 0.06  # m, docs/sources.md s2
    cage_standoff: float = 0.2  # m, hole centre distance from the tool0 flange along tool z
    cage_capsules: int = 32  # ring segments (implicit cylinders; capsules once): 12 let the rod slide to a corner
    cage_thickness: float = 0.01  # m, plate thickness = ring segment diameter
    cage_mass: float = 0.3  # kg
    # how the cage is held on tool0: "link" (default: a fixed child link of tool0 in the arm's multibody, the arm
    # URDF generated with the cage appended: one body and one constraint fewer, p.stepSimulation ~40 % cheaper;
    # its cage losses do not depend on the solver's iterations or contact-row order and sit closer to the 2 kHz
    # and ideal-pivot figures) or "constraint" (its own body, a fixed constraint to tool0: the same rigid
    # attachment, but its cage losses rise with the iterations: unconverged; benchmarks/bench_twin.py --cage-table)
    cage_mount: CageMount = CageMount.LINK  # CageMount; the TOML strings "link" / "constraint" are converted
    # the rod-ring contact pair (the floor keeps contact_erp): Coulomb friction of the pair (dry steel on steel,
    # static, handbook 0.5-0.8; with 0.6 the rod slides round the ring at the extremes and hits the polygon's
    # corners: 2-8 % lost in one swing), and a stiff contact (ERP 0.2, CFM 2e-4 at 1 kHz; 0.6 N -> 0.6 um) so
    # that the rolling rod-ring contact does not drift: it halves the ring's numerical loss (measured).
    cage_friction: float = 0.8
    cage_contact_stiffness: float = 1.0e6  # N/m; 0 (with damping 0): the pair uses contact_erp like the floor
    cage_contact_damping: float = 4.0e3  # N s/m
    # the attached simulated IMU (twin.sim.imu) is fed every k-th physics step, k = physics rate / this rate (an
    # integer); its 32 Hz gyro low-pass is designed for the feed rate. 500 Hz keeps the output within its noise
    # of a 1 kHz feed (tests/sim/test_imu.py, tests/sim/test_scene.py); 250 Hz does not for fast moves (the
    # pre-warped bilinear filter's delay drops from 7.01 to 6.65 ms: 0.23 deg/s on a 20 deg / 0.4 s turn).
    # Samples still come out at the physics step their t_host falls in while the feed interval (2 ms) is <= the
    # IMU's latency (5 ms).
    imu_feed_rate: float = 500.0  # Hz
    # switch off the floor pair of arm links that cannot reach the floor (twin.sim.scene; physics-neutral, but the
    # solver then orders its contact rows differently, which moves the unconverged 3 deg cage loss: 1.38 -> 0.30 %)
    floor_filter: bool = True
    gui: bool = False

    @property
    def imu_feed_steps(self) -> int:
        """Physics steps per IMU feed."""
        return int(round(1.0 / (self.imu_feed_rate * self.time_step)))

    def __post_init__(self):
        def pos(name):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")

        for name in ("ab", "time_step", "gravity", "cage_hole_diameter", "cage_standoff", "cage_thickness",
                     "cage_mass", "mass_scale", "inertia_scale"):
            pos(name)
        for name, kind in (("cage_mount", CageMount), ("holder", HolderKind)):
            try:  # the TOML's string -> the enum member (a frozen dataclass: set through object)
                object.__setattr__(self, name, kind(getattr(self, name)))
            except (ValueError, TypeError):
                raise ValueError(f"{name} must be one of {tuple(k.value for k in kind)}, "
                                 f"got {getattr(self, name)!r}") from None
        for name in ("damping", "contact_erp", "floor_friction", "cage_friction", "cage_contact_stiffness",
                     "cage_contact_damping"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if (self.cage_contact_stiffness > 0) != (self.cage_contact_damping > 0):
            raise ValueError("cage_contact_stiffness and cage_contact_damping must both be > 0 or both 0, got "
                             f"{self.cage_contact_stiffness!r}, {self.cage_contact_damping!r}")
        if self.contact_erp > 1:
            raise ValueError(f"contact_erp must be in [0, 1], got {self.contact_erp!r}")
        if self.time_step > 0.01:
            raise ValueError(f"time_step must be <= 0.01 s (the twin is checked at 1 ms), got {self.time_step!r}")
        if not isinstance(self.floor_filter, bool):
            raise ValueError(f"floor_filter must be true or false, got {self.floor_filter!r}")
        r = self.imu_feed_rate
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or r <= 0:
            raise ValueError(f"imu_feed_rate must be a positive number (Hz), got {r!r}")
        k = 1.0 / (r * self.time_step)
        if k < 1 - 1e-9 or abs(k - round(k)) > 1e-6 * k:
            raise ValueError(f"imu_feed_rate ({r!r} Hz) must be the physics rate ({1 / self.time_step:.6g} Hz) "
                             "divided by a whole number")
        if not isinstance(self.solver_iterations, int) or not (1 <= self.solver_iterations <= 1000):
            raise ValueError(f"solver_iterations must be an integer in 1..1000, got {self.solver_iterations!r}")
        if not isinstance(self.cage_capsules, int) or not (6 <= self.cage_capsules <= 64):
            raise ValueError(f"cage_capsules must be an integer in 6..64, got {self.cage_capsules!r}")
        object.__setattr__(self, "com_offset", finite_tuple(self.com_offset, 3, "com_offset (m)"))
        if len(self.arm_base_position) != 3 or not all(math.isfinite(float(v)) for v in self.arm_base_position):
            raise ValueError(f"arm_base_position must be 3 finite numbers (m), got {self.arm_base_position!r}")
        if self.arm_base_position[2] < 0:
            raise ValueError("arm_base_position z must be >= 0 (the floor is z = 0)")
        if not math.isfinite(self.arm_base_yaw):
            raise ValueError(f"arm_base_yaw must be finite (rad), got {self.arm_base_yaw!r}")
        hs = finite_tuple(self.pedestal_half_size, 2, "pedestal_half_size (m)")
        if min(hs) <= 0:
            raise ValueError(f"pedestal_half_size must be two positive half extents (m), got {self.pedestal_half_size!r}")
        object.__setattr__(self, "pedestal_half_size", hs)

    @property
    def has_pedestal(self) -> bool:
        """A pedestal box stands under the base (none when the base sits within 1 cm of the floor)."""
        return self.pedestal and self.arm_base_position[2] > 0.01

    def with_(self, **changes) -> "SceneConfig":
        return replace(self, **changes)


def load_scene_config(path: str | Path = DEFAULT_SCENE_FILE) -> SceneConfig:
    return load_toml(SceneConfig, path)
