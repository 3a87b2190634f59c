"""The world a "real" run happens in, against the twin the controller models: a reality gap on purpose.

A world file (`--world FILE.toml`, taken by `rockwalk sim`, by `rockwalk replay` and by the emulated live run)
says how the simulated world differs from the twin the controller and its models assume -- nothing in it
reaches the controller, the estimator or the gait prediction. Every field's default is "no difference", so an
empty file is the twin itself. SI units and radians:

    name = "damped floor"                 # optional
    description = "..."                   # optional

    [object]                              # the object the arm cages, against the modelled one
    ab_error = 0.05                       # m: the caged point's real AB minus the modelled AB (the gait's)
    mass_scale = 1.1                      # mass, and inertia about the centre of mass, x this
    inertia_scale = 1.0                   # inertia about the centre of mass x this, on top
    com_offset = [0.0, 0.0, 0.01]         # m, body frame: the real centre of mass minus the modelled one

    [losses]                              # what takes energy out (None / absent: the twin's)
    damping = 0.14                        # N m s/rad, the damper about the apex-contact axis (twin.sim.dissipation:
                                          # rolling resistance and the other losses of the rocking, in one number)
    floor_friction = 0.5                  # the floor's friction factor (x the rim's 0.6: the pair's coefficient)
    cage_friction = 0.3                   # Coulomb friction of the rod sliding in the cage's ring

    [imu]                                 # the sensor on the object, against the twin's realistic BNO055
    latency_extra = 0.02                  # s of transport latency added (the controller still assumes its own)
    noise_scale = 2.0                     # gyro and accelerometer white-noise densities x this
    gyro_bias = [0.01, -0.005, 0.0]       # rad/s, a fixed zero-rate offset (absent: drawn per seed, the twin's)
    mount_rpy = [0.0, 0.05, 0.0]          # rad, a mounting error: the sensor turned about body x, y, z (in that
                                          # order, extrinsic) from where the controller believes it is
    accel_offset = [0.0, 0.0, 0.0]        # m/s^2, sensor frame, a fixed accelerometer offset

`apply_world(world, scene, imu)` turns the twin's SceneConfig and SimImuConfig into the world's; the dry run
(bridge.dry_run), the replay (twin.experiments.replay) and the RTDE emulator's scene call it, so the file means
the same everywhere. `load_world(path)` reads a file (twin.config.load_toml: unknown keys are errors).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.config import finite_tuple, load_toml
from twin.model.kinematics import rot_y, rot_z
from twin.sim.imu import SimImuConfig, matrix_to_quat, quat_to_matrix
from twin.sim.scene_config import SceneConfig


def _number(where: str, v, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"world {where} must be a finite number, got {v!r}")
    if v < lo or v > hi or (lo_open and v == lo):
        raise ValueError(f"world {where} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {v!r}")
    return float(v)


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@dataclass(frozen=True)
class WorldObject:
    ab_error: float = 0.0  # m, real AB - modelled AB
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, body frame

    def __post_init__(self):
        _number("object.ab_error (m)", self.ab_error, -0.5, 0.5)
        _number("object.mass_scale", self.mass_scale, 0.0, 10.0, lo_open=True)
        _number("object.inertia_scale", self.inertia_scale, 0.0, 10.0, lo_open=True)
        c = finite_tuple(self.com_offset, 3, "world object.com_offset (m)")
        if max(abs(x) for x in c) > 0.2:
            raise ValueError(f"world object.com_offset must be within 0.2 m per axis, got {self.com_offset!r}")
        object.__setattr__(self, "com_offset", c)


@dataclass(frozen=True)
class WorldLosses:
    damping: float | None = None  # N m s/rad; None: the twin's
    floor_friction: float | None = None
    cage_friction: float | None = None

    def __post_init__(self):
        for name, hi in (("damping", 1.0), ("floor_friction", 5.0), ("cage_friction", 5.0)):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _number(f"losses.{name}", v, 0.0, hi))


@dataclass(frozen=True)
class WorldImu:
    latency_extra: float = 0.0  # s
    noise_scale: float = 1.0
    gyro_bias: tuple[float, float, float] | None = None  # rad/s; None: drawn per seed (the twin's)
    mount_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad
    accel_offset: tuple[float, float, float] | None = None  # m/s^2

    def __post_init__(self):
        _number("imu.latency_extra (s)", self.latency_extra, 0.0, 0.5)
        _number("imu.noise_scale", self.noise_scale, 0.0, 100.0)
        if self.gyro_bias is not None:
            object.__setattr__(self, "gyro_bias", finite_tuple(self.gyro_bias, 3, "world imu.gyro_bias (rad/s)"))
        r = finite_tuple(self.mount_rpy, 3, "world imu.mount_rpy (rad)")
        if max(abs(x) for x in r) > math.pi:
            raise ValueError(f"world imu.mount_rpy must be within pi rad per axis, got {self.mount_rpy!r}")
        object.__setattr__(self, "mount_rpy", r)
        if self.accel_offset is not None:
            object.__setattr__(self, "accel_offset",
                               finite_tuple(self.accel_offset, 3, "world imu.accel_offset (m/s^2)"))


@dataclass(frozen=True)
class WorldConfig:
    name: str = ""
    description: str = ""
    object: WorldObject = field(default_factory=WorldObject)
    losses: WorldLosses = field(default_factory=WorldLosses)
    imu: WorldImu = field(default_factory=WorldImu)

    def __post_init__(self):
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"world {name} must be a string, got {getattr(self, name)!r}")

    @property
    def is_twin(self) -> bool:
        """True when the world is the twin itself (no field differs)."""
        return dataclasses.replace(self, name="", description="") == WorldConfig()

    def differences(self) -> dict:
        """The fields that differ from the twin, as {"table.field": value}."""
        out = {}
        for table in ("object", "losses", "imu"):
            mine, base = getattr(self, table), getattr(WorldConfig(), table)
            for f in dataclasses.fields(mine):
                v = getattr(mine, f.name)
                if v != getattr(base, f.name):
                    out[f"{table}.{f.name}"] = list(v) if isinstance(v, tuple) else v
        return out

    def to_dict(self) -> dict:
        """The world as TOML tables (None fields left out: they mean "the twin's")."""
        out: dict = {}
        if self.name:
            out["name"] = self.name
        if self.description:
            out["description"] = self.description
        for table in ("object", "losses", "imu"):
            d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(getattr(self, table)).items()
                 if v is not None}
            out[table] = d
        return out

    def with_(self, **changes) -> "WorldConfig":
        """A copy with dotted fields changed: with_(**{"losses.damping": 0.1, "object.ab_error": 0.02})."""
        tables = {t: {} for t in ("object", "losses", "imu")}
        top = {}
        for key, v in changes.items():
            if "." in key:
                t, f = key.split(".", 1)
                if t not in tables:
                    raise ValueError(f"world has no table [{t}]")
                tables[t][f] = v
            else:
                top[key] = v
        parts = {t: dataclasses.replace(getattr(self, t), **c) for t, c in tables.items() if c}
        return dataclasses.replace(self, **top, **parts)


def load_world(path: str | Path) -> WorldConfig:
    """A world file (see the module docstring); a missing file is FileNotFoundError, a bad one ValueError."""
    return load_toml(WorldConfig, path)


def world_from_dict(data: dict | None) -> WorldConfig:
    """A world from its tables (a run folder's config.toml [world]); None or {}: the twin."""
    from twin.config import from_dict

    return from_dict(WorldConfig, data or {}, where="world")


def write_world(world: WorldConfig, path: str | Path, header: str = "") -> None:
    import tomli_w

    text = tomli_w.dumps(world.to_dict())
    if header:
        text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + text
    Path(path).write_text(text)


def mount_quat(world_imu: WorldImu, base=(1.0, 0.0, 0.0, 0.0)) -> tuple[float, float, float, float]:
    """The sensor-in-body rotation with the world's mounting error: base turned by Rz(y) Ry(p) Rx(r) in the body
    frame."""
    r, p, y = world_imu.mount_rpy
    err = rot_z(y) @ rot_y(p) @ _rot_x(r)
    return tuple(float(v) for v in matrix_to_quat(err @ quat_to_matrix(base)))  # type: ignore[return-value]


def apply_world(world: WorldConfig | None, scene: SceneConfig, imu: SimImuConfig | None = None):
    """(SceneConfig, SimImuConfig) of the world, from the twin's: the scene's AB, mass properties and losses, the
    IMU's latency, noise, offsets and mounting. world None (or the twin's): unchanged."""
    if world is None:
        return scene, imu
    o, loss = world.object, world.losses
    changes = {}
    if o.ab_error:
        changes["ab"] = scene.ab + o.ab_error
    if o.mass_scale != 1.0:
        changes["mass_scale"] = scene.mass_scale * o.mass_scale
    if o.inertia_scale != 1.0:
        changes["inertia_scale"] = scene.inertia_scale * o.inertia_scale
    if any(o.com_offset):
        changes["com_offset"] = tuple(a + b for a, b in zip(scene.com_offset, o.com_offset))
    if loss.damping is not None:
        changes["damping"] = loss.damping
    if loss.floor_friction is not None:
        changes["floor_friction"] = loss.floor_friction
    if loss.cage_friction is not None:
        changes["cage_friction"] = loss.cage_friction
    out_scene = dataclasses.replace(scene, **changes) if changes else scene
    if imu is None:
        return out_scene, None
    w = world.imu
    ic = {}
    if w.latency_extra:
        ic["latency"] = imu.latency + w.latency_extra
    if w.noise_scale != 1.0:
        ic["gyro_noise_density"] = imu.gyro_noise_density * w.noise_scale
        ic["accel_noise_density"] = imu.accel_noise_density * w.noise_scale
    if w.gyro_bias is not None:
        ic["gyro_bias"] = w.gyro_bias
    if any(w.mount_rpy):
        ic["mount_quat"] = mount_quat(w, imu.mount_quat)
    if w.accel_offset is not None:
        ic["accel_offset"] = w.accel_offset
    return out_scene, (dataclasses.replace(imu, **ic) if ic else imu)


__all__ = ["WorldConfig", "WorldImu", "WorldLosses", "WorldObject", "apply_world", "load_world", "mount_quat",
           "world_from_dict", "write_world"]
