"""The end effectors that hold the object's apex A on the arm's tool0: the cage and the ideal pivot.

The Scene (twin.sim.scene) asks its holder and never branches on SceneConfig.holder or cage_mount. A holder

- builds itself: `arm_urdf()` before the arm is loaded (the cage as a link of the arm is part of the arm's
  URDF), `attach(site)` once the arm and the object exist, `filter_collisions(pedestal)` with the scene's other
  filters;
- knows where tool0 must be for its centre to be at a point (`tool_pose_for`);
- places itself at a rest pose: `place_at_rest(conf, hold_at)` puts the arm where it holds the object at rest in
  configuration `conf` without a jolt (`hold_at(point)` is the scene's: the arm's joints at the IK solution with
  the holder's centre at `point`); it returns the rod-ring gap it leaves (NaN for the pivot);
- reports its centre (`centre_world`: the hole's centre, or the pivot point) and how far the rod axis is from it
  (`rod_offset`).

`make_holder(config)` picks the class for SceneConfig.holder.

Cage (docs/sources.md s2: a rigid plate with a 6 cm hole caging the rod). twin.sim.object_urdf.end_effector_urdf
generates its link: a bar cage_standoff long from the flange along tool z, a ring of cage_capsules cylinders
around the hole, the hole's axis along tool x. Two mounts (SceneConfig.cage_mount, CageMount):
  LINK (default): a fixed child link of tool0 in the arm's multibody (the arm's URDF with the cage appended):
    no extra body, no constraint; p.stepSimulation ~48 us per step against ~83 us for CONSTRAINT, and its
    losses do not depend on the solver's iterations (benchmarks/bench_twin.py --cage-table);
  CONSTRAINT: its own body held on tool0 by a fixed constraint: the same rigid attachment, but its rod-ring
    losses rise with the solver's iterations (unconverged).
The rod-ring pair has its own friction (SceneConfig.cage_friction; PyBullet multiplies the two bodies' values:
twin.sim.object_urdf.cage_lateral_friction), no rolling or spinning friction (they lock the rod), restitution
0 and a stiff contact (cage_contact_stiffness / damping: PyBullet turns them into the pair's ERP and CFM; the
floor keeps contact_erp).

Pivot: an ideal ball joint (a point-to-point constraint) between the point cage_standoff along tool z and A: the
loss-free reference the cage is checked against.
"""
from __future__ import annotations

import abc
import math
import re
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import pybullet as p

from twin.model.kinematics import Configuration
from twin.sim import object_urdf
from twin.sim.frames import (link_frame_world, link_orientation_in_com_frame, link_point_in_com_frame,
                             quat_to_matrix)
from twin.sim.scene_config import CageMount, HolderKind, SceneConfig

#: the name of the cage's link in the end-effector URDF (and in the arm's URDF with the cage appended)
CAGE_LINK = "cage"
#: force limit of the holders' constraints, N (far above any load here: the object weighs ~10-15 N)
CONSTRAINT_MAX_FORCE = 1e5


@dataclass(frozen=True)
class HolderSite:
    """What a holder is attached to: the scene's PyBullet client, the arm and its tool0 link, and the object
    (its body id, and what the holders need of it: A in PyBullet's centre-of-mass frame, the object's centre of
    mass in the body frame, its weight)."""

    client: int
    arm: Any  # twin.sim.arm.Ur10Arm (body, link_index)
    tool_link: int
    object: int
    apex_com: tuple[float, float, float]  # A in the object's centre-of-mass principal frame, m
    com_body: np.ndarray  # the object's centre of mass in its body frame (twin.model.geometry), m
    weight: float  # m g, N
    rod_direction: np.ndarray  # unit, body frame
    rod_diameter: float  # m


def cage_clearance(config: SceneConfig, rod_diameter: float) -> float:
    """How far the rod axis can move from the hole's centre: (hole - rod diameter) / 2, m."""
    return 0.5 * (config.cage_hole_diameter - rod_diameter)


def holding_force_direction(conf: Configuration, rod_direction, com_body, weight: float) -> np.ndarray:
    """Unit direction of the force the holder must apply at A, perpendicular to the rod, for the object to be in
    static equilibrium with the floor contact at G (moments about G; least squares). Zero if none is needed."""
    u = conf.rotation @ rod_direction
    com = conf.disk_centre + conf.rotation @ com_body
    m_g = np.cross(com - conf.contact, np.array([0.0, 0.0, -weight]))
    e1 = np.cross(u, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    r = conf.apex - conf.contact
    basis = np.column_stack([np.cross(r, e1), np.cross(r, e2)])
    coef, *_ = np.linalg.lstsq(basis, -m_g, rcond=None)
    f = coef[0] * e1 + coef[1] * e2
    n = float(np.linalg.norm(f))
    if n < 1e-12:
        return np.zeros(3)
    return f / n


class Holder(abc.ABC):
    """An end effector on tool0 that holds the apex A. See the module docstring."""

    kind: HolderKind

    def __init__(self, config: SceneConfig):
        self.config = config
        #: the centre (hole centre or pivot point) lies this far from the tool0 flange along tool z, m
        self.standoff = config.cage_standoff
        #: the PyBullet body carrying the holder's own shape and its link index there (None, None: the pivot)
        self.body: int | None = None
        self.link: int | None = None
        #: the PyBullet constraint holding it (None: the cage as a link of the arm)
        self.constraint: int | None = None
        self._site: HolderSite | None = None

    def arm_urdf(self) -> str | None:
        """The arm's URDF text with the holder built in, or None: the stock arm (twin.sim.arm's default file)."""
        return None

    @abc.abstractmethod
    def attach(self, site: HolderSite) -> None:
        """Build the holder into the scene once the arm (from arm_urdf()) and the object are loaded."""

    def filter_collisions(self, pedestal: int | None) -> None:
        """Switch off the holder's collision pairs that must not touch (its own body against the arm and the
        pedestal under it). Nothing to do unless the holder is a body of its own."""

    @abc.abstractmethod
    def frame_world(self) -> np.ndarray:
        """World pose (4x4) of the holder's frame: the end-effector URDF's link frame, tool0 when held rigidly
        (tool z from the flange to the centre, tool x the hole's axis)."""

    def tool_pose_for(self, centre_world, rod_world, arm_base_world) -> np.ndarray:
        """World pose (4x4) of tool0 that puts the centre at `centre_world` with the hole's axis (tool x) along the
        rod direction `rod_world` (unit, world) and tool z (the bar from the flange) perpendicular to the rod,
        pointing away from the arm's base at `arm_base_world` (horizontally). ValueError if the rod points at
        the base."""
        a = np.asarray(centre_world, dtype=float)
        u = np.asarray(rod_world, dtype=float)
        out = a - np.asarray(arm_base_world, dtype=float)
        out[2] = 0.0
        z = out - (out @ u) * u
        if np.linalg.norm(z) < 1e-6:
            raise ValueError("the rod points at the arm base: no tool orientation")
        z /= np.linalg.norm(z)
        y = np.cross(z, u)
        t = np.eye(4)
        t[:3, 0], t[:3, 1], t[:3, 2] = u, y, z
        t[:3, 3] = a - self.standoff * z
        return t

    def centre_world(self) -> np.ndarray:
        """The hole's centre (cage) or the pivot point, world, m."""
        return self._centre_in(self.frame_world())

    def _centre_in(self, t: np.ndarray) -> np.ndarray:
        return t[:3, 3] + self.standoff * t[:3, 2]

    def rod_offset(self, b_world, u_world) -> float:
        """Distance of the rod axis (through B, direction u, world) from the centre, measured in the hole's plane,
        m (inf if the rod lies in that plane). The rod is caged while this is <= the cage's clearance."""
        t = self.frame_world()
        centre = self._centre_in(t)
        n = t[:3, 0]  # hole axis
        denom = float(u_world @ n)
        if abs(denom) < 1e-9:
            return math.inf
        s = float((centre - b_world) @ n) / denom
        x = b_world + s * u_world
        return float(np.linalg.norm(x - centre))

    @abc.abstractmethod
    def place_at_rest(self, conf: Configuration, hold_at: Callable[[np.ndarray], None]) -> float:
        """Put the arm (with `hold_at(point)`: its joints at the IK solution with the centre at `point`) where the
        holder holds the object, already placed at rest in `conf`, without a jolt. Returns the rod-ring distance
        left, m (NaN when there is no ring)."""

    def _bind(self, site: HolderSite) -> None:
        if self._site is not None:
            raise RuntimeError(f"{type(self).__name__} is already attached")
        self._site = site

    @property
    def site(self) -> HolderSite:
        """What the holder is attached to (RuntimeError before attach)."""
        if self._site is None:
            raise RuntimeError(f"{type(self).__name__} is not attached to a scene")
        return self._site


class Pivot(Holder):
    """An ideal ball joint between tool0's point (0, 0, standoff) and the apex A."""

    kind = HolderKind.PIVOT

    def attach(self, site: HolderSite) -> None:
        self._bind(site)
        arm_body, tool = site.arm.body, site.tool_link
        self.constraint = p.createConstraint(
            arm_body, tool, site.object, -1, p.JOINT_POINT2POINT, [0, 0, 0],
            parentFramePosition=link_point_in_com_frame(site.client, arm_body, tool,
                                                        np.array([0.0, 0.0, self.standoff])),
            childFramePosition=list(site.apex_com), physicsClientId=site.client)
        p.changeConstraint(self.constraint, maxForce=CONSTRAINT_MAX_FORCE, physicsClientId=site.client)

    def frame_world(self) -> np.ndarray:
        site = self.site
        return link_frame_world(site.client, site.arm.body, site.tool_link)

    def place_at_rest(self, conf: Configuration, hold_at: Callable[[np.ndarray], None]) -> float:
        hold_at(conf.apex)
        return float("nan")


class Cage(Holder):
    """The caging plate: a ring around the rod at the end of a bar from tool0; mounted as SceneConfig.cage_mount."""

    kind = HolderKind.CAGE

    def __init__(self, config: SceneConfig):
        super().__init__(config)
        self.mount: CageMount = config.cage_mount
        self._com_link = np.zeros(3)  # the cage body's centre of mass in its link frame (CONSTRAINT mount), m

    # ---- the ring and its contact ----------------------------------------------------------------------------
    @property
    def clearance(self) -> float:
        """How far the rod axis can move from the hole's centre, m (cage_clearance)."""
        return cage_clearance(self.config, self.site.rod_diameter)

    def ring_friction(self, rod_friction: float) -> float:
        """The cage's own lateral friction for the rod-ring pair to have SceneConfig.cage_friction."""
        return object_urdf.cage_lateral_friction(self.config.cage_friction, rod_friction)

    def _urdf(self, rod_friction: float) -> str:
        cfg = self.config
        return object_urdf.end_effector_urdf(
            cfg.cage_hole_diameter, cfg.cage_standoff, cfg.cage_capsules, cfg.cage_thickness, cfg.cage_mass,
            lateral_friction=self.ring_friction(rod_friction), contact_stiffness=cfg.cage_contact_stiffness,
            contact_damping=cfg.cage_contact_damping)

    def _set_contact(self, rod_friction: float) -> None:
        """The rod-ring pair's settings in the engine (the values the URDF was written with, set again from the
        engine's rod friction)."""
        cfg = self.config
        stiff = {}
        if cfg.cage_contact_stiffness > 0:  # else the pair uses the world's contactERP like the floor
            stiff = dict(contactStiffness=cfg.cage_contact_stiffness, contactDamping=cfg.cage_contact_damping)
        p.changeDynamics(self.body, self.link, linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                         lateralFriction=self.ring_friction(rod_friction), rollingFriction=0.0,
                         spinningFriction=0.0, physicsClientId=self.site.client, **stiff)

    # ---- building --------------------------------------------------------------------------------------------
    def arm_urdf(self) -> str | None:
        if self.mount is not CageMount.LINK:
            return None
        # the rod's friction as the object URDF writes it; set again from the engine's value in attach()
        return arm_with_cage(self._urdf(object_urdf.ObjectUrdfOptions().lateral_friction))

    def attach(self, site: HolderSite) -> None:
        self._bind(site)
        c = site.client
        rod_friction = float(p.getDynamicsInfo(site.object, -1, physicsClientId=c)[1])
        if self.mount is CageMount.LINK:
            # a fixed child link of tool0 inside the arm's multibody: no extra body, no constraint; the arm does
            # not collide with itself (no URDF_USE_SELF_COLLISION), the scene's pedestal filter covers it
            self.body, self.link = site.arm.body, site.arm.link_index(CAGE_LINK)
            self._set_contact(rod_friction)
            return
        with object_urdf.urdf_file(self._urdf(rod_friction)) as path:
            self.body = p.loadURDF(path, flags=p.URDF_USE_IMPLICIT_CYLINDER | p.URDF_USE_INERTIA_FROM_FILE,
                                   physicsClientId=c)
        self.link = -1
        self._set_contact(rod_friction)
        self._com_link = np.array(p.getDynamicsInfo(self.body, -1, physicsClientId=c)[3], dtype=float)
        arm_body, tool = site.arm.body, site.tool_link
        self.constraint = p.createConstraint(
            arm_body, tool, self.body, -1, p.JOINT_FIXED, [0, 0, 0],
            parentFramePosition=link_point_in_com_frame(c, arm_body, tool, np.zeros(3)),
            childFramePosition=(-self._com_link).tolist(),
            parentFrameOrientation=link_orientation_in_com_frame(c, arm_body, tool), physicsClientId=c)
        p.changeConstraint(self.constraint, maxForce=CONSTRAINT_MAX_FORCE, physicsClientId=c)

    def filter_collisions(self, pedestal: int | None) -> None:
        if self.mount is CageMount.LINK:
            return  # part of the arm: covered by the arm's own filters
        c, arm_body = self.site.client, self.site.arm.body
        for link in range(-1, p.getNumJoints(arm_body, physicsClientId=c)):
            p.setCollisionFilterPair(self.body, arm_body, -1, link, 0, physicsClientId=c)
        if pedestal is not None:
            p.setCollisionFilterPair(self.body, pedestal, -1, -1, 0, physicsClientId=c)

    # ---- where it is -----------------------------------------------------------------------------------------
    def frame_world(self) -> np.ndarray:
        c = self.site.client
        if self.mount is CageMount.LINK:
            return link_frame_world(c, self.body, self.link)
        pos, q = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        r = quat_to_matrix(q)
        t = np.eye(4)
        t[:3, :3] = r
        t[:3, 3] = np.array(pos) - r @ self._com_link
        return t

    def _follow_tool(self) -> None:
        """Put the cage body where its constraint wants it (tool0's pose), at rest (CONSTRAINT mount; a link of
        the arm follows by itself)."""
        if self.mount is CageMount.LINK:
            return
        site = self.site
        c = site.client
        ls = p.getLinkState(site.arm.body, site.tool_link, computeForwardKinematics=1, physicsClientId=c)
        pos, r = np.array(ls[4]), quat_to_matrix(ls[5])
        p.resetBasePositionAndOrientation(self.body, (pos + r @ self._com_link).tolist(), ls[5], physicsClientId=c)
        p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=c)

    # ---- rest pose -------------------------------------------------------------------------------------------
    def holding_direction(self, conf: Configuration) -> np.ndarray:
        """Unit direction in which the ring must push the rod at A to hold the object at rest in `conf`."""
        site = self.site
        return holding_force_direction(conf, site.rod_direction, site.com_body, site.weight)

    def place_at_rest(self, conf: Configuration, hold_at: Callable[[np.ndarray], None]) -> float:
        """The rod leans on the ring: put the ring's edge where the rod already presses it, so that nothing drops.
        The ring is a polygon of cylinders, so the edge's distance in that direction is measured (closest points
        rod-cage) and corrected, a few times."""
        site = self.site
        c = site.client
        f = self.holding_direction(conf)
        offset = self.clearance
        gap = float("nan")
        for _ in range(4):
            hold_at(conf.apex + offset * f)
            self._follow_tool()
            cps = p.getClosestPoints(site.object, self.body, 0.01, linkIndexB=self.link, physicsClientId=c)
            if not cps:
                return float("nan")
            gap = min(cp[8] for cp in cps)
            if abs(gap) < 1e-6:
                break
            offset += gap
        return gap


def arm_with_cage(cage_text: str, arm_file: str = "ur10.urdf") -> str:
    """The arm URDF with the cage end-effector's link appended as a fixed child of tool0 (identity origin: the
    cage link frame is tool0)."""
    import urdf

    with open(urdf.path(arm_file)) as fh:
        arm = fh.read()
    link = re.search(rf"<link name=\"{CAGE_LINK}\">.*?</link>", cage_text, re.S)
    materials = re.findall(r"<material name=\"[^\"]+\"><color [^>]*/></material>", cage_text)
    if link is None or "</robot>" not in arm:
        raise RuntimeError("could not combine the arm and cage URDFs")
    joint = (f'  <joint name="tool0-{CAGE_LINK}" type="fixed">\n    <parent link="tool0"/>\n'
             f'    <child link="{CAGE_LINK}"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n')
    extra = "".join("  " + m + "\n" for m in materials) + "  " + link.group(0) + "\n" + joint
    i = arm.rindex("</robot>")
    return arm[:i] + extra + arm[i:]


def make_holder(config: SceneConfig) -> Holder:
    """The holder SceneConfig.holder names, unattached."""
    return {HolderKind.CAGE: Cage, HolderKind.PIVOT: Pivot}[config.holder](config)


__all__ = ["CAGE_LINK", "Cage", "Holder", "HolderSite", "Pivot", "arm_with_cage", "cage_clearance",
           "holding_force_direction", "make_holder"]
