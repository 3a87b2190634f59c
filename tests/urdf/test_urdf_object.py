"""The shipped URDFs through an independent parser (yourdfpy, from PyPI) and through PyBullet (issue 3): standard
URDF only (no PyBullet <capsule>), the same links, the same mass properties, and the inertia the presets give
(checked in the body frame)."""
import math

import numpy as np
import pybullet as p
import pytest
import yourdfpy

import urdf
from twin.model.geometry import load_preset

CASES = [("object_cad_1p04kg.urdf", "cad_1p04kg"), ("object_paper_1p5kg.urdf", "paper_1p5kg")]
FLAGS = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER  # as twin.sim.scene loads them
STANDARD_GEOMETRY = {"box", "cylinder", "sphere", "mesh"}  # the URDF specification's four


def _load(name):
    model = yourdfpy.URDF.load(urdf.path(name), build_scene_graph=True, load_meshes=False)
    assert model.validate(), name
    return model


def _geometry_kinds(model):
    kinds = set()
    for link in model.robot.links:
        for col in link.collisions:
            g = col.geometry
            kinds.update(k for k in STANDARD_GEOMETRY if getattr(g, k) is not None)
    return kinds


@pytest.mark.parametrize("name", [c[0] for c in CASES] + ["end_effector.urdf", "ur10.urdf"])
def test_yourdfpy_loads_every_shipped_urdf_as_standard_urdf(name):
    model = _load(name)
    assert _geometry_kinds(model) <= STANDARD_GEOMETRY - {"mesh"}  # primitives only, nothing to fetch
    assert "<capsule" not in open(urdf.path(name)).read()
    if name == "ur10.urdf":
        assert len(model.robot.joints) == 10 and model.base_link == "base_link"
        assert sum(1 for j in model.robot.joints if j.type == "revolute") == 6


@pytest.mark.parametrize("name,preset", CASES)
def test_object_urdf_inertia_matches_preset(name, preset):
    model = _load(name)
    assert len(model.robot.links) == 1
    inertial = model.robot.links[0].inertial
    mp = load_preset(preset).mass
    assert inertial.mass == pytest.approx(mp.mass)
    origin = np.asarray(inertial.origin)
    np.testing.assert_allclose(origin[:3, 3], mp.com_vec, atol=1e-9)
    # inertia expressed back in the body frame equals the preset's tensor
    i_local = np.asarray(inertial.inertia)
    rot = origin[:3, :3]
    np.testing.assert_allclose(rot @ i_local @ rot.T, mp.inertia_matrix, atol=1e-9)
    assert np.linalg.det(rot) == pytest.approx(1.0)  # right-handed principal frame
    assert {c.name for c in model.robot.links[0].collisions} == {"rim", "rod", "support_left", "support_right"}


@pytest.mark.parametrize("name", [c[0] for c in CASES] + ["end_effector.urdf"])
def test_pybullet_and_yourdfpy_agree(name):
    model = _load(name)
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(urdf.path(name), [0.0, 0.0, 0.5], flags=FLAGS, physicsClientId=cid)
        assert p.getNumJoints(body, physicsClientId=cid) == len(model.robot.joints) == 0
        assert p.getBodyInfo(body, physicsClientId=cid)[0].decode() == model.base_link
        info = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        inertial = model.robot.links[0].inertial
        origin = np.asarray(inertial.origin)
        assert info[0] == pytest.approx(inertial.mass)
        np.testing.assert_allclose(info[3], origin[:3, 3], atol=1e-9)  # COM in the link frame
        # the same tensor in the link frame (PyBullet: principal moments in its inertial frame info[4])
        r_pb = np.array(p.getMatrixFromQuaternion(info[4])).reshape(3, 3)
        np.testing.assert_allclose(r_pb @ np.diag(info[2]) @ r_pb.T,
                                   origin[:3, :3] @ np.asarray(inertial.inertia) @ origin[:3, :3].T, atol=1e-9)
        # every <collision> became one shape, and the cylinders stayed cylinders (implicit, not 32-sided hulls)
        shapes = p.getCollisionShapeData(body, -1, physicsClientId=cid)
        cols = model.robot.links[0].collisions
        assert len(shapes) == len(cols)
        n_cyl = sum(1 for c in cols if c.geometry.cylinder is not None)
        assert sum(1 for s in shapes if s[2] == p.GEOM_CYLINDER) == n_cyl > 0
        # dropped onto a floor from 0.5 m: 0.6 s, no NaN, it lands and does not sink through
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=0.001, physicsClientId=cid)
        floor = p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        for _ in range(600):
            p.stepSimulation(physicsClientId=cid)
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(orn))
        cps = p.getContactPoints(body, floor, physicsClientId=cid)
        assert cps and min(c[8] for c in cps) > -0.005  # touching, penetration below 5 mm
    finally:
        p.disconnect(cid)


def test_rod_is_an_implicit_cylinder_of_the_rod_radius():
    """The rod as a real rod is: a cylinder of the preset's diameter, from `rod_clearance` above B to the rod's
    end; PyBullet reports it as a cylinder of that radius and length."""
    g = load_preset().geometry
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(urdf.path("object_cad_1p04kg.urdf"), flags=FLAGS, physicsClientId=cid)
        shapes = p.getCollisionShapeData(body, -1, physicsClientId=cid)
        cyl = sorted((s for s in shapes if s[2] == p.GEOM_CYLINDER), key=lambda s: -s[3][0])  # longest first
        length, radius = cyl[0][3][0], cyl[0][3][1]
        assert radius == pytest.approx(0.5 * g.rod_diameter)
        assert length == pytest.approx(g.rod_length - 0.03)
        assert math.isclose(cyl[-1][3][1], g.rim_radius + 0.001)  # the rim (rounded edge compensated): shortest
    finally:
        p.disconnect(cid)
