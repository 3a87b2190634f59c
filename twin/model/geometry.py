"""Object geometry and mass presets.

The object is an oblique circular cone (paper Sec. III): a circular rim of radius R (the base), and a rod from the
rim point B to beyond the apex A, the point the robot cages. Positions are in the *body frame* used throughout the
project (the authors' later convention, docs/sources.md s3):

    origin at the disk centre D, base in the x-y plane, base normal +z on the rod's side,
    B = (R, 0, 0), the rod leaves B along  (-sin(rod_tilt), 0, cos(rod_tilt))  (rod_tilt = 0: normal to the base,
    the paper's object), the apex A at distance AB from B along the rod.

The authors' CAD frame has B at (0, -R, 0); `CAD_TO_BODY` (a +90 deg turn about z) maps it to the body frame.
SI units and radians throughout.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.config import from_dict, load_toml

PRESET_DIR = Path(__file__).resolve().parents[1] / "presets"

#: Rotation taking CAD-frame vectors (B at (0,-R,0)) to body-frame vectors (B at (R,0,0)): Rz(+pi/2).
CAD_TO_BODY = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class ConeGeometry:
    """Shape of the object. Lengths in metres, angles in radians."""

    rim_radius: float = 0.35
    rod_length: float = 1.5
    rod_diameter: float = 0.009
    rim_tube_diameter: float = 0.009
    rod_tilt: float = 0.0  # rod direction's tilt from the base normal, towards the disk centre

    def __post_init__(self):
        for name in ("rim_radius", "rod_length", "rod_diameter", "rim_tube_diameter"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite length in metres, got {v!r}")
        if not (math.isfinite(self.rod_tilt) and abs(self.rod_tilt) < math.pi / 2):
            raise ValueError(f"rod_tilt must be a finite angle with |rod_tilt| < pi/2 rad, got {self.rod_tilt!r}")

    @property
    def b_body(self) -> np.ndarray:
        """Rim point B (where the rod meets the rim), body frame."""
        return np.array([self.rim_radius, 0.0, 0.0])

    @property
    def rod_direction(self) -> np.ndarray:
        return np.array([-math.sin(self.rod_tilt), 0.0, math.cos(self.rod_tilt)])

    def check_ab(self, ab: float) -> None:
        if not (isinstance(ab, (int, float)) and math.isfinite(ab) and ab > 0):
            raise ValueError(f"ab (distance from B to the apex A along the rod) must be positive, got {ab!r}")
        if ab > self.rod_length:
            raise ValueError(f"ab = {ab} m is beyond the end of the rod (rod_length = {self.rod_length} m)")

    def apex_body(self, ab: float) -> np.ndarray:
        """Apex A on the rod at distance `ab` from B, body frame."""
        self.check_ab(ab)
        return self.b_body + ab * self.rod_direction


@dataclass(frozen=True)
class MassProperties:
    """Mass, centre of mass and inertia tensor about the centre of mass, all in the body frame."""

    mass: float
    com: tuple[float, float, float]
    # inertia tensor elements about the centre of mass: (Ixx, Iyy, Izz, Ixy, Ixz, Iyz), I = [[Ixx,Ixy,Ixz],...]
    inertia: tuple[float, float, float, float, float, float]

    def __post_init__(self):
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"mass must be positive, got {self.mass!r}")
        if len(self.com) != 3 or len(self.inertia) != 6:
            raise ValueError("com needs 3 numbers and inertia 6 (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)")
        ev = np.linalg.eigvalsh(self.inertia_matrix)
        if ev.min() <= 0 or ev[0] + ev[1] < ev[2] * (1 - 1e-9):
            raise ValueError(f"inertia is not physical (principal moments {ev})")

    @property
    def com_vec(self) -> np.ndarray:
        return np.array(self.com, dtype=float)

    @property
    def inertia_matrix(self) -> np.ndarray:
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)

    def inertia_about(self, point) -> np.ndarray:
        """Inertia tensor about `point` (body frame), by the parallel-axis theorem."""
        d = self.com_vec - np.asarray(point, dtype=float)
        return self.inertia_matrix + self.mass * (d @ d * np.eye(3) - np.outer(d, d))

    def scaled_to(self, mass: float) -> "MassProperties":
        """Same shape and density distribution, another total mass (inertia scales with mass)."""
        k = mass / self.mass
        return MassProperties(mass=mass, com=self.com, inertia=tuple(k * v for v in self.inertia))

    @staticmethod
    def from_cad(mass: float, com_cad, inertia_cad) -> "MassProperties":
        """From the CAD frame (B at (0,-R,0)) to the body frame."""
        com = CAD_TO_BODY @ np.asarray(com_cad, dtype=float)
        ixx, iyy, izz, ixy, ixz, iyz = inertia_cad
        icad = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)
        ib = CAD_TO_BODY @ icad @ CAD_TO_BODY.T
        return MassProperties(
            mass=mass,
            com=tuple(float(c) for c in com),
            inertia=tuple(float(v) for v in (ib[0, 0], ib[1, 1], ib[2, 2], ib[0, 1], ib[0, 2], ib[1, 2])),
        )


@dataclass(frozen=True)
class _MassTable:
    frame: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]
    scale_to_mass: float = 0.0


@dataclass(frozen=True)
class _PresetFile:
    name: str
    description: str
    source: str
    geometry: ConeGeometry
    mass: _MassTable


@dataclass(frozen=True)
class ObjectPreset:
    """A named object: its geometry and mass properties."""

    name: str
    description: str
    source: str
    geometry: ConeGeometry = field(default_factory=ConeGeometry)
    mass: MassProperties = None  # type: ignore[assignment]


def load_preset_file(path: str | Path) -> ObjectPreset:
    raw = load_toml(_PresetFile, path)
    m = raw.mass
    if m.frame == "cad":
        mp = MassProperties.from_cad(m.mass, m.com, m.inertia)
    elif m.frame == "body":
        mp = MassProperties(mass=m.mass, com=m.com, inertia=m.inertia)
    else:
        raise ValueError(f"{path}: mass.frame must be 'cad' or 'body', got {m.frame!r}")
    if m.scale_to_mass:
        mp = mp.scaled_to(m.scale_to_mass)
    return ObjectPreset(name=raw.name, description=raw.description, source=raw.source, geometry=raw.geometry, mass=mp)


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


DEFAULT_PRESET = "cad_1p04kg"


def load_preset(name: str = DEFAULT_PRESET) -> ObjectPreset:
    """Load a shipped preset by name, or any preset TOML by path."""
    p = Path(name)
    if p.suffix == ".toml" and p.exists():
        return load_preset_file(p)
    f = PRESET_DIR / f"{name}.toml"
    if not f.exists():
        raise ValueError(f"preset {name!r} not found; shipped presets: {preset_names()}")
    return load_preset_file(f)


__all__ = [
    "CAD_TO_BODY",
    "ConeGeometry",
    "MassProperties",
    "ObjectPreset",
    "load_preset",
    "load_preset_file",
    "preset_names",
    "DEFAULT_PRESET",
    "from_dict",
]
