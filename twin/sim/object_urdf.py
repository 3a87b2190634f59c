"""URDF text for the rocking object, generated from an ObjectPreset (pure: writes XML, imports no pybullet).

One rigid link, named "object", whose URDF link frame is the project's body frame (twin/model/geometry.py): origin at
the disk centre D, base in the x-y plane, B = (R, 0, 0), the rod from B along the rod direction.

Collision geometry (what touches the floor and the cage):
  * the rim: a thin cylinder of length `rim_tube_diameter`, to be loaded with URDF_USE_IMPLICIT_CYLINDER (a
    32-sided hull rolls badly: docs/sources.md s6), placed so that its rolling edge is the kinematic rim circle
    (radius R in the plane z = 0), not half a tube below it (docs/sources.md s10). PyBullet 3.2.7 rounds the implicit
    cylinder's edges with a radius of exactly IMPLICIT_CYLINDER_ROUNDING = 1 mm (measured: the engine's
    distance of a tilted cylinder whose sharp corner touches the floor is 1 mm x (sin t + cos t - 1) for every
    radius, length and tilt t tried; tests/sim/test_scene.py checks it). So the cylinder is written with radius
    R + 1 mm and its lower face at z = -1 mm: the rounded edge is then a torus of tube radius 1 mm about the
    kinematic rim circle, and a torus rolling on the floor moves exactly like its centre circle rolling on a
    plane 1 mm higher. The scene accounts for that 1 mm (twin.sim.scene: `Scene.rim_floor_offset`);
  * the rod: a cylinder (implicit, as the rim: a real rod is one) from `rod_clearance` above B to the rod's end
    (a rod shape starting at B would touch the floor at steep tilts);
  * two support rods: cylinders from the rim at +-`support_rim_angle` from B to the rod at `support_rod_height`
    above B, each starting `rod_clearance` above the rim. Their layout is not in the paper or the CAD data: it is
    a plausible guess that matters only if something hits them (the cage sits far above, near the apex).

Inertial: the preset's mass properties used as given (docs/sources.md s2: the CAD tensor about the centre of mass),
written in the principal frame (origin at the COM, rpy of a right-handed eigenvector frame, diagonal moments),
so PyBullet (load with URDF_USE_INERTIA_FROM_FILE) need not diagonalise it itself.

Contact parameters: restitution 0 (restitution can inject energy), rolling and spinning friction 0 (artificial;
losses are modelled by twin.sim.dissipation instead), lateral friction 0.6 by default: dry steel on concrete or on a
hard floor covering is 0.5-0.7 in handbook tables; the rolling rim never needs more than tan of the contact force
angle (< 0.3 in the rocking tests here), so the value only decides when a fast relocation makes the rim slip.
The scene's floor uses lateral friction 1.0 and PyBullet multiplies the two, so the object's value is the pair's.
"""
from __future__ import annotations

import contextlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator
from xml.sax.saxutils import escape

import numpy as np

from twin.model.geometry import ObjectPreset, load_preset
from twin.sim.scene_config import SceneConfig

#: Radius, m, with which PyBullet 3.2.7 rounds an implicit cylinder's edges (measured; see the module doc).
IMPLICIT_CYLINDER_ROUNDING = 0.001

#: Presets shipped as committed URDF files in urdf/ (file name -> preset name).
SHIPPED = {"object_cad_1p04kg.urdf": "cad_1p04kg", "object_paper_1p5kg.urdf": "paper_1p5kg"}
#: The caging end-effector with the default (SceneConfig) dimensions.
END_EFFECTOR_FILE = "end_effector.urdf"


@dataclass(frozen=True)
class ObjectUrdfOptions:
    """Choices the generator makes beyond the preset. Lengths in metres, angles in radians."""

    lateral_friction: float = 0.6
    rolling_friction: float = 0.0
    spinning_friction: float = 0.0
    restitution: float = 0.0
    rod_clearance: float = 0.03  # rod / support cylinders start this far from the rim (never touch the floor)
    support_rim_angle: float = math.pi / 2  # support rods leave the rim at +-this angle from B (assumed)
    support_rod_height: float = 0.5  # ... and meet the rod this far above B (assumed)
    support_diameter: float = 0.009  # assumed equal to the rod stock

    def __post_init__(self):
        for name in ("lateral_friction", "rolling_friction", "spinning_friction", "restitution"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
        for name in ("rod_clearance", "support_rod_height", "support_diameter"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive length in metres, got {v!r}")
        if not (0 < self.support_rim_angle < math.pi):
            raise ValueError(f"support_rim_angle must be in (0, pi) rad, got {self.support_rim_angle!r}")


def principal_frame(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (ascending) and a right-handed rotation whose columns are the principal axes.

    inertia = V @ diag(moments) @ V.T with det(V) = +1.
    """
    inertia = np.asarray(inertia, dtype=float)
    if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T, atol=1e-12):
        raise ValueError("inertia must be a symmetric 3x3 matrix")
    moments, vecs = np.linalg.eigh(inertia)
    # deterministic signs: the largest component of each axis positive; then fix handedness on the last axis
    for k in range(3):
        if vecs[np.argmax(np.abs(vecs[:, k])), k] < 0:
            vecs[:, k] = -vecs[:, k]
    if np.linalg.det(vecs) < 0:
        vecs[:, 2] = -vecs[:, 2]
    return moments, vecs


def matrix_to_rpy(rot: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy (fixed-axis X, then Y, then Z: R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    r = np.asarray(rot, dtype=float)
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    else:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


def rpy_to_matrix(rpy) -> np.ndarray:
    roll, pitch, yaw = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _rpy_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """rpy of a rotation taking +z to `direction` (unit), with no twist about it beyond what that needs."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(z @ d)
    if s < 1e-12:
        return (0.0, 0.0, 0.0) if c > 0 else (math.pi, 0.0, 0.0)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rot = np.eye(3) + s * kx + (1 - c) * (kx @ kx)
    return matrix_to_rpy(rot)


def _f(x: float) -> str:
    """Numbers as text: 12 significant digits, no '-0'."""
    s = f"{float(x):.12g}"
    return "0" if s in ("-0", "0") else s


def _comment_safe(text: str) -> str:
    """Text that can sit inside an XML comment (no '--', one line)."""
    text = " ".join(str(text).split())
    while "--" in text:
        text = text.replace("--", "- -")
    return text


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def _cylinder(name: str, start: np.ndarray, end: np.ndarray, radius: float, material: str = "steel") -> str:
    """A <collision> + <visual> cylinder whose axis runs from start to end (standard URDF; load with
    URDF_USE_IMPLICIT_CYLINDER so that PyBullet keeps it round)."""
    seg = end - start
    length = float(np.linalg.norm(seg))
    mid = 0.5 * (start + end)
    rpy = _rpy_z_to(seg)
    geom = f'<geometry><cylinder radius="{_f(radius)}" length="{_f(length)}"/></geometry>'
    origin = f'<origin xyz="{_vec(mid)}" rpy="{_vec(rpy)}"/>'
    return (
        f'    <collision name="{name}">\n      {origin}\n      {geom}\n    </collision>\n'
        f'    <visual name="{name}">\n      {origin}\n      {geom}\n      <material name="{material}"/>\n'
        f'    </visual>\n'
    )


def object_urdf(preset: ObjectPreset, options: ObjectUrdfOptions = ObjectUrdfOptions(), *,
                provenance: str | None = None) -> str:
    """The URDF text of `preset`'s object. `provenance` (default: generated from the preset's name and source)
    goes into a comment at the top."""
    g = preset.geometry
    m = preset.mass
    R = g.rim_radius
    b = g.b_body
    u = g.rod_direction
    rod_r = 0.5 * g.rod_diameter
    if options.rod_clearance >= g.rod_length:
        raise ValueError(f"rod_clearance ({options.rod_clearance} m) must be shorter than the rod ({g.rod_length} m)")
    if options.support_rod_height >= g.rod_length:
        raise ValueError("support_rod_height must be below the end of the rod")
    moments, axes = principal_frame(m.inertia_matrix)
    rpy_i = matrix_to_rpy(axes)

    if provenance is None:
        provenance = (f"Generated by twin/sim/object_urdf.py from preset '{preset.name}' ({preset.description}). "
                      f"Mass properties: {preset.source}.")
    lines = [
        '<?xml version="1.0"?>',
        "<!--",
        f"  {_comment_safe(provenance)}",
        "  Do not edit by hand: regenerate with",
        "    python -c \"import twin.sim.object_urdf as m; m.write_shipped()\"",
        "  Load with URDF_USE_IMPLICIT_CYLINDER | URDF_USE_INERTIA_FROM_FILE. The rim cylinder is 1 mm wider and",
        "  1 mm lower than the rim: PyBullet rounds its edge by 1 mm, so the rounded edge's centre is the rim.",
        "  Link frame = the project's body frame: origin at the disk centre, base in x-y, B = (R, 0, 0).",
        f"  Rim R = {_f(R)} m, rod {_f(g.rod_length)} m x {_f(g.rod_diameter)} m, rod tilt {_f(g.rod_tilt)} rad.",
        f"  Mass {_f(m.mass)} kg, COM {_vec(m.com)} m, inertia about the COM (Ixx Iyy Izz Ixy Ixz Iyz) "
        f"{_vec(m.inertia)} kg m^2,",
        "  written below in its principal frame (right-handed).",
        f"  Lateral friction {_f(options.lateral_friction)} (dry steel on a hard floor), rolling and spinning "
        f"friction {_f(options.rolling_friction)} / {_f(options.spinning_friction)}, restitution "
        f"{_f(options.restitution)}.",
        "  The support-rod layout is assumed (not in the paper or the CAD data).",
        "-->",
        f'<robot name="rockwalk_object_{escape(preset.name)}">',
        '  <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>',
        '  <link name="object">',
        "    <contact>",
        f'      <lateral_friction value="{_f(options.lateral_friction)}"/>',
        f'      <rolling_friction value="{_f(options.rolling_friction)}"/>',
        f'      <spinning_friction value="{_f(options.spinning_friction)}"/>',
        f'      <restitution value="{_f(options.restitution)}"/>',
        "    </contact>",
        "    <inertial>",
        f'      <origin xyz="{_vec(m.com)}" rpy="{_vec(rpy_i)}"/>',
        f'      <mass value="{_f(m.mass)}"/>',
        f'      <inertia ixx="{_f(moments[0])}" ixy="0" ixz="0" iyy="{_f(moments[1])}" iyz="0" '
        f'izz="{_f(moments[2])}"/>',
        "    </inertial>",
    ]
    t = g.rim_tube_diameter
    rr = IMPLICIT_CYLINDER_ROUNDING
    if t <= 2 * rr:
        raise ValueError(f"rim_tube_diameter must exceed {2 * rr} m (twice PyBullet's cylinder edge rounding)")
    rim_origin = f'<origin xyz="0 0 {_f(0.5 * t - rr)}" rpy="0 0 0"/>'
    rim_geom = f'<geometry><cylinder radius="{_f(R + rr)}" length="{_f(t)}"/></geometry>'
    body = [
        f'    <collision name="rim">\n      {rim_origin}\n      {rim_geom}\n    </collision>\n'
        f'    <visual name="rim">\n      {rim_origin}\n      {rim_geom}\n      <material name="steel"/>\n'
        f"    </visual>\n"
    ]
    rod_start = b + options.rod_clearance * u
    rod_end = b + g.rod_length * u
    body.append(_cylinder("rod", rod_start, rod_end, rod_r))
    sup_r = 0.5 * options.support_diameter
    top = b + options.support_rod_height * u
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        a = sgn * options.support_rim_angle
        rim_pt = np.array([R * math.cos(a), R * math.sin(a), 0.0])
        d = top - rim_pt
        start = rim_pt + options.rod_clearance * d / np.linalg.norm(d)
        body.append(_cylinder(f"support_{side}", start, top, sup_r))
    tail = ["  </link>", "</robot>", ""]
    return "\n".join(lines) + "\n" + "".join(body) + "\n".join(tail)


def cage_lateral_friction(pair_friction: float, rod_friction: float = ObjectUrdfOptions.lateral_friction) -> float:
    """The cage's own lateral friction that gives the rod-ring pair the friction `pair_friction`: PyBullet
    multiplies the two bodies' values (0 if the rod's is 0). The one place this formula is written: the shipped
    end-effector URDF, twin.sim.holders.Cage and its engine settings use it."""
    return pair_friction / rod_friction if rod_friction > 0 else 0.0


#: The shipped cage's own lateral friction: the pair's (SceneConfig's default cage_friction) over the rod's.
CAGE_LATERAL_FRICTION = cage_lateral_friction(SceneConfig.cage_friction)


def end_effector_urdf(hole_diameter: float = 0.06, standoff: float = 0.2, capsules: int = 32,
                      thickness: float = 0.01, mass: float = 0.3, *, lateral_friction: float = CAGE_LATERAL_FRICTION,
                      contact_stiffness: float = 1.0e6, contact_damping: float = 4.0e3) -> str:
    """URDF of the caging end-effector, one link whose frame is the UR10's tool0 flange frame.

    A bar leaves the flange along tool z; at its end a plate with a round hole of `hole_diameter` whose centre
    is at (0, 0, standoff) and whose axis is tool x: the rod passes through the hole along tool x, clear of the
    flange. The hole's edge is real collision geometry: a ring of `capsules` cylinders (diameter `thickness`;
    the argument keeps its first name) on the sides of a regular polygon whose inscribed circle is the hole
    (docs/sources.md s6 caged the rod with a capsule ring; capsules are a PyBullet extension that standard URDF
    parsers reject, and the ring's inner face, which the rod touches, is the same polygon either way: a
    capsule's end spheres lie behind the polygon's corners). Inertial: `mass` spread as a thin bar + ring
    (approximate; it only loads the arm's wrist). Contact: `lateral_friction` (the cage's own value; PyBullet multiplies it with the rod's),
    restitution, rolling and spinning friction 0, and a stiff contact (`contact_stiffness` N/m,
    `contact_damping` N s/m: PyBullet turns them into the pair's ERP and CFM; 0 and 0: not written, the pair
    uses the world's contactERP). twin.sim.holders.Cage sets the same values in the engine.
    """
    for name, v in (("hole_diameter", hole_diameter), ("standoff", standoff), ("thickness", thickness),
                    ("mass", mass)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"cage {name} must be positive, got {v!r}")
    for name, v in (("lateral_friction", lateral_friction), ("contact_stiffness", contact_stiffness),
                    ("contact_damping", contact_damping)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"cage {name} must be finite and >= 0, got {v!r}")
    if not (isinstance(capsules, int) and 6 <= capsules <= 64):
        raise ValueError(f"cage capsules must be an integer in 6..64, got {capsules!r}")
    r_hole = 0.5 * hole_diameter
    rc = 0.5 * thickness
    apothem = r_hole + rc  # cylinder axes lie this far from the hole axis: their surface is at r_hole
    side = 2 * apothem * math.tan(math.pi / capsules)
    bar_len = standoff - apothem - rc
    if bar_len <= 0.02:
        raise ValueError(f"cage standoff {standoff} m leaves no room for the bar (hole radius {r_hole} m)")
    centre = np.array([0.0, 0.0, standoff])
    bar_w = 0.03
    com = np.array([0.0, 0.0, 0.5 * bar_len])  # the bar dominates; ring mass put at its centre below
    m_bar, m_ring = 0.6 * mass, 0.4 * mass
    com = (m_bar * com + m_ring * centre) / mass
    # inertia about the COM: bar (box) + ring (thin hoop in the y-z plane), parallel axis
    ib = m_bar / 12 * np.diag([bar_w ** 2 + bar_len ** 2, thickness ** 2 + bar_len ** 2, bar_w ** 2 + thickness ** 2])
    ir = m_ring * apothem ** 2 * np.diag([1.0, 0.5, 0.5])
    tensor = np.zeros((3, 3))
    for m_, i_, p_ in ((m_bar, ib, np.array([0.0, 0.0, 0.5 * bar_len])), (m_ring, ir, centre)):
        d = p_ - com
        tensor += i_ + m_ * (d @ d * np.eye(3) - np.outer(d, d))
    lines = [
        '<?xml version="1.0"?>',
        "<!--",
        "  Caging end-effector for rock-and-walk (docs/sources.md s2: rigid plate, 6 cm hole around the 0.9 cm rod).",
        "  Generated by twin/sim/object_urdf.py end_effector_urdf(); do not edit by hand. Link frame = UR10 tool0.",
        "  Standard URDF; load with URDF_USE_IMPLICIT_CYLINDER | URDF_USE_INERTIA_FROM_FILE.",
        f"  Hole diameter {_f(hole_diameter)} m, centre (0, 0, {_f(standoff)}) m, axis tool x; ring of {capsules}"
        f" cylinders, diameter {_f(thickness)} m. Mass {_f(mass)} kg (assumed).",
        f"  Contact: lateral friction {_f(lateral_friction)} (x the rod's 0.6 = the pair's), stiffness "
        f"{_f(contact_stiffness)} N/m, damping {_f(contact_damping)} N s/m (the pair's ERP/CFM).",
        "-->",
        '<robot name="rockwalk_cage">',
        '  <material name="alu"><color rgba="0.8 0.5 0.2 1"/></material>',
        '  <link name="cage">',
        "    <contact>",
        f'      <lateral_friction value="{_f(lateral_friction)}"/>',
        '      <rolling_friction value="0"/>',
        '      <spinning_friction value="0"/>',
        '      <restitution value="0"/>',
    ] + ([f'      <stiffness value="{_f(contact_stiffness)}"/>', f'      <damping value="{_f(contact_damping)}"/>']
         if contact_stiffness > 0 and contact_damping > 0 else []) + [
        "    </contact>",
        "    <inertial>",
        f'      <origin xyz="{_vec(com)}" rpy="0 0 0"/>',
        f'      <mass value="{_f(mass)}"/>',
        f'      <inertia ixx="{_f(tensor[0, 0])}" ixy="{_f(tensor[0, 1])}" ixz="{_f(tensor[0, 2])}" '
        f'iyy="{_f(tensor[1, 1])}" iyz="{_f(tensor[1, 2])}" izz="{_f(tensor[2, 2])}"/>',
        "    </inertial>",
    ]
    bar_origin = f'<origin xyz="0 0 {_f(0.5 * bar_len)}" rpy="0 0 0"/>'
    bar_geom = f'<geometry><box size="{_vec([thickness, bar_w, bar_len])}"/></geometry>'
    body = [f'    <collision name="bar">\n      {bar_origin}\n      {bar_geom}\n    </collision>\n'
            f'    <visual name="bar">\n      {bar_origin}\n      {bar_geom}\n      <material name="alu"/>\n'
            f'    </visual>\n']
    for k in range(capsules):
        a = 2 * math.pi * k / capsules
        n = np.array([0.0, math.cos(a), math.sin(a)])  # outward normal of side k, in the y-z plane
        t = np.array([0.0, -math.sin(a), math.cos(a)])  # along side k
        mid = centre + apothem * n
        body.append(_cylinder(f"ring_{k}", mid - 0.5 * side * t, mid + 0.5 * side * t, rc, "alu"))
    return "\n".join(lines) + "\n" + "".join(body) + "  </link>\n</robot>\n"


@contextlib.contextmanager
def urdf_file(text: str) -> Iterator[str]:
    """A temporary .urdf file holding `text`, for p.loadURDF (which reads only files); removed on exit."""
    fd, path = tempfile.mkstemp(suffix=".urdf", prefix="rockwalk_")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        yield path
    finally:
        os.unlink(path)


def write_shipped(directory: str | Path | None = None) -> list[Path]:
    """(Re)write the URDF files of the shipped presets and the default end-effector; returns their paths."""
    if directory is None:
        import urdf

        directory = urdf.URDF_DIR
    out = []
    for fname, pname in SHIPPED.items():
        path = Path(directory) / fname
        path.write_text(object_urdf(load_preset(pname)))
        out.append(path)
    path = Path(directory) / END_EFFECTOR_FILE
    path.write_text(end_effector_urdf())
    out.append(path)
    return out


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="Generate the object URDF files for the shipped presets.")
    ap.add_argument("--write", action="store_true", help="write urdf/object_*.urdf (else print the default one)")
    args = ap.parse_args(argv)
    if args.write:
        for p in write_shipped():
            print(p)
    else:
        print(object_urdf(load_preset()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
