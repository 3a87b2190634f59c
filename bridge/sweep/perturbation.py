"""How the twin's world differs from the nominal object the controller and the prediction are told.

A `Perturbation` (neutral by default) turns a nominal SceneConfig into the world the dry run builds
(`bridge.dry_run.DryRunConfig.world_scene`): the damper scaled, the rod slid in the cage (AB off by `ab_offset`; the
rod slides in the cage's hole, docs/sources.md s2), and the object's mass properties changed (mass, inertia about
the centre of mass, the centre of mass moved along the rod). Mass changes need a preset file: `world_scene`
writes it into a folder the caller owns (the sweep worker's temporary folder).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: name -> (lowest, highest) accepted value
LIMITS = {"damping_scale": (0.0, 10.0), "ab_offset": (-0.3, 0.3), "mass_scale": (0.1, 10.0),
          "inertia_scale": (0.1, 10.0), "com_shift": (-0.3, 0.3)}


@dataclass(frozen=True)
class Perturbation:
    damping_scale: float = 1.0  # the world's damper = nominal x this
    ab_offset: float = 0.0  # m, the world's AB - the gait's
    mass_scale: float = 1.0  # the object's mass x this (the inertia with it: same shape, denser)
    inertia_scale: float = 1.0  # the inertia tensor about the centre of mass x this (on top of mass_scale)
    com_shift: float = 0.0  # m, the centre of mass moved along the rod (+: towards the apex)

    def __post_init__(self):
        for name, (lo, hi) in LIMITS.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"perturbation {name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
            object.__setattr__(self, name, float(v))

    @property
    def neutral(self) -> bool:
        return self == Perturbation()

    @property
    def changes_mass(self) -> bool:
        return self.mass_scale != 1.0 or self.inertia_scale != 1.0 or self.com_shift != 0.0


def perturbed_preset_toml(preset: str, p: Perturbation) -> str:
    """A preset TOML (twin.model.geometry's format, body frame) of `preset` with `p`'s mass changes."""
    from twin.model.geometry import load_preset

    pre = load_preset(preset)
    m, geo = pre.mass, pre.geometry
    com = m.com_vec + p.com_shift * geo.rod_direction
    inertia = np.array(m.inertia, dtype=float) * p.mass_scale * p.inertia_scale
    lines = [f'name = "{pre.name}-perturbed"',
             f'description = "{pre.name} with mass x{p.mass_scale:g}, inertia x{p.inertia_scale:g}, centre of mass '
             f'{p.com_shift:+g} m along the rod"', f'source = "bridge.sweep.perturbation from {pre.name}"', "",
             "[geometry]"]
    lines += [f"{f.name} = {float(getattr(geo, f.name))!r}" for f in dataclasses.fields(geo)]
    lines += ["", "[mass]", 'frame = "body"', f"mass = {float(m.mass) * p.mass_scale!r}",
              f"com = [{', '.join(repr(float(v)) for v in com)}]",
              f"inertia = [{', '.join(repr(float(v)) for v in inertia)}]", ""]
    return "\n".join(lines)


def world_scene(nominal, ab: float, p: Perturbation, folder: str | Path | None = None):
    """The SceneConfig the twin is built with: `nominal` (a SceneConfig) with `p` applied, AB = ab + offset; a
    mass change writes its preset into `folder` (which must then be given and outlive the run)."""
    world = dataclasses.replace(nominal, ab=ab + p.ab_offset, damping=nominal.damping * p.damping_scale)
    if p.changes_mass:
        if folder is None:
            raise ValueError("a mass perturbation needs a folder for its preset file")
        path = Path(folder) / "perturbed_object.toml"
        path.write_text(perturbed_preset_toml(nominal.preset, p))
        world = dataclasses.replace(world, preset=str(path))
    return world


__all__ = ["LIMITS", "Perturbation", "perturbed_preset_toml", "world_scene"]
