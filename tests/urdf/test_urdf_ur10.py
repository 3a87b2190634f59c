"""urdf/ur10.urdf: the kinematic tree (yourdfpy vs PyBullet vs the DH parameters), mass properties, provenance."""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest
import yourdfpy

import urdf
from twin.model import ur10
from twin.sim.arm import LINK_NAMES
from twin.model.ur10 import JOINT_NAMES, UR10

PATH = urdf.path("ur10.urdf")
# docs/sources.md s5 (ROS2 description physical_parameters.yaml), written out independently of the URDF
MASSES = {"shoulder_link": 7.1, "upper_arm_link": 12.7, "forearm_link": 4.27, "wrist_1_link": 2.0,
          "wrist_2_link": 2.0, "wrist_3_link": 0.365, "base_link_inertia": 4.0}
COMS = {"shoulder_link": (0.021, -0.027, 0.0), "upper_arm_link": (-0.232, 0.0, 0.158),
        "forearm_link": (-0.3323, 0.0, 0.068), "wrist_1_link": (0.0, -0.018, 0.007),
        "wrist_2_link": (0.0, 0.018, -0.007), "wrist_3_link": (0.0, 0.0, -0.026)}
CHAIN = ("base_link_inertia",) + LINK_NAMES[2:8]  # parents of the six revolute joints, then wrist_3_link


def _rz(t):
    T = np.eye(4)
    T[:2, :2] = [[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]
    return T


def _rx(t):
    T = np.eye(4)
    T[1:3, 1:3] = [[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]
    return T


def _tr(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _pose(pos, orn):
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    T[:3, 3] = pos
    return T


def _link_frame(c, body, idx):
    """A link's frame in the world, in double precision (centre-of-mass frame times inverse local inertial)."""
    if idx == -1:
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=c)
        local = p.getDynamicsInfo(body, -1, physicsClientId=c)[3:5]
        return _pose(pos, orn) @ np.linalg.inv(_pose(*local))
    st = p.getLinkState(body, idx, computeForwardKinematics=True, physicsClientId=c)
    return _pose(st[0], st[1]) @ np.linalg.inv(_pose(st[2], st[3]))


@pytest.fixture(scope="module")
def model():
    return yourdfpy.URDF.load(PATH, build_scene_graph=True, load_meshes=False)


@pytest.fixture(scope="module")
def bullet():
    c = p.connect(p.DIRECT)
    body = p.loadURDF(PATH, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
    yield c, body
    p.disconnect(physicsClientId=c)


def test_names_and_tree(model):
    assert set(model.link_map) == set(LINK_NAMES)
    assert model.base_link == "base_link"
    assert tuple(model.actuated_joint_names) == JOINT_NAMES
    for i, name in enumerate(JOINT_NAMES):
        j = model.joint_map[name]
        assert j.type == "revolute"
        assert (j.parent, j.child) == (CHAIN[i], CHAIN[i + 1])
        np.testing.assert_array_equal(j.axis, [0, 0, 1])
    fixed = {n: (j.parent, j.child) for n, j in model.joint_map.items() if j.type == "fixed"}
    assert fixed == {
        "base_link-base_link_inertia": ("base_link", "base_link_inertia"),
        "base_link-base_fixed_joint": ("base_link", "base"),
        "wrist_3-flange": ("wrist_3_link", "flange"),
        "flange-tool0": ("flange", "tool0"),
    }


def test_joint_origins_are_the_dh_parameters_exactly(model):
    # joint i origin = Tx(a_{i-1}) Rx(alpha_{i-1}) Tz(d_i)  (ROS ur_macro grouping of the DH chain); the URDF keeps
    # its own numbers (it is data), this test holds them equal to the one source, twin.model.ur10.UR10
    a, d, al = UR10.a, UR10.d, UR10.alpha
    for i, name in enumerate(JOINT_NAMES):
        expect = _tr(0, 0, d[0]) if i == 0 else _tr(a[i - 1], 0, 0) @ _rx(al[i - 1]) @ _tr(0, 0, d[i])
        np.testing.assert_allclose(model.joint_map[name].origin, expect, atol=1e-15)
    # base and base_link_inertia are base_link turned by pi; flange -> tool0 undoes wrist_3 -> flange
    np.testing.assert_allclose(model.joint_map["base_link-base_fixed_joint"].origin, _rz(math.pi), atol=1e-15)
    np.testing.assert_allclose(model.joint_map["base_link-base_link_inertia"].origin, _rz(math.pi), atol=1e-15)
    np.testing.assert_allclose(
        model.joint_map["wrist_3-flange"].origin @ model.joint_map["flange-tool0"].origin, np.eye(4), atol=1e-15)


def test_limits_match_the_parameters(model):
    for i, name in enumerate(JOINT_NAMES):
        lim = model.joint_map[name].limit
        assert (lim.lower, lim.upper) == pytest.approx((UR10.q_min[i], UR10.q_max[i]), abs=1e-15)
        assert lim.velocity == pytest.approx(UR10.qd_max[i], abs=1e-15)
        assert lim.effort == UR10.effort_max[i]
    # docs/sources.md s5 in its own words: a deliberate independent copy of the documented figures (the efforts as
    # written there, the speeds rounded there to 2.094 / 3.14, hence atol 2e-3), a cross-check of the URDF and of
    # the one source against the document (tests/model/test_ur10.py checks UR10 against it the same way)
    assert [model.joint_map[n].limit.effort for n in JOINT_NAMES] == [330, 330, 150, 56, 56, 56]
    np.testing.assert_allclose([model.joint_map[n].limit.velocity for n in JOINT_NAMES],
                               [2.094, 2.094, 3.14, 3.14, 3.14, 3.14], atol=2e-3)


def test_yourdfpy_tool0_in_base_equals_analytic_fk(model):
    rng = np.random.default_rng(3)
    for q in rng.uniform(UR10.q_min, UR10.q_max, size=(50, 6)):
        model.update_cfg(q)
        np.testing.assert_allclose(model.get_transform("tool0", "base"), ur10.fk(q), atol=1e-12)


def test_pybullet_agrees_with_yourdfpy_on_the_tree(model, bullet):
    c, body = bullet
    names = {-1: "base_link"}
    infos = [p.getJointInfo(body, j, physicsClientId=c) for j in range(p.getNumJoints(body, physicsClientId=c))]
    for info in infos:
        if info[2] == p.JOINT_REVOLUTE:
            p.resetJointState(body, info[0], 0.0, physicsClientId=c)
    for info in infos:
        names[info[0]] = info[12].decode()
    assert set(names.values()) == set(LINK_NAMES)
    types = {p.JOINT_REVOLUTE: "revolute", p.JOINT_FIXED: "fixed"}
    for info in infos:
        jn = info[1].decode()
        j = model.joint_map[jn]
        assert types[info[2]] == j.type
        assert (names[info[16]], names[info[0]]) == (j.parent, j.child)
        # PyBullet gives the axis in the child's principal (centre-of-mass) frame: back to the link frame
        child_inertial = _pose(*p.getDynamicsInfo(body, info[0], physicsClientId=c)[3:5])
        axis = child_inertial[:3, :3] @ np.array(info[13])
        np.testing.assert_allclose(axis, j.axis if j.type == "revolute" else (0, 0, 0), atol=1e-12)
        if j.type == "revolute":
            assert (info[8], info[9], info[10], info[11]) == pytest.approx(
                (j.limit.lower, j.limit.upper, j.limit.effort, j.limit.velocity))
        # joint origin = parent link frame^-1 child link frame with every joint at 0 (PyBullet's own joint-frame
        # fields are relative to principal inertia frames; the link frames avoid those conventions)
        origin = np.linalg.inv(_link_frame(c, body, info[16])) @ _link_frame(c, body, info[0])
        np.testing.assert_allclose(origin, j.origin, atol=1e-12)


def test_pybullet_and_yourdfpy_tool0_agree(model, bullet):
    c, body = bullet
    idx = {p.getJointInfo(body, j, physicsClientId=c)[12].decode(): j
           for j in range(p.getNumJoints(body, physicsClientId=c))}
    revolute = [idx[n] for n in ("shoulder_link", "upper_arm_link", "forearm_link",
                                 "wrist_1_link", "wrist_2_link", "wrist_3_link")]
    rng = np.random.default_rng(4)
    for q in rng.uniform(UR10.q_min, UR10.q_max, size=(20, 6)):
        for k, j in enumerate(revolute):
            p.resetJointState(body, j, q[k], physicsClientId=c)
        model.update_cfg(q)
        poses = {}
        for n in ("base", "tool0"):
            st = p.getLinkState(body, idx[n], computeForwardKinematics=True, physicsClientId=c)
            poses[n] = _pose(st[0], st[1])  # zero-mass frames: centre-of-mass frame == link frame
        T = np.linalg.inv(poses["base"]) @ poses["tool0"]
        np.testing.assert_allclose(T, model.get_transform("tool0", "base"), atol=1e-9)
        np.testing.assert_allclose(poses["tool0"], model.get_transform("tool0", "base_link"), atol=1e-9)


def test_mass_properties(model, bullet):
    c, body = bullet
    for name, m in MASSES.items():
        assert model.link_map[name].inertial.mass == m
    for name, com in COMS.items():
        np.testing.assert_allclose(model.link_map[name].inertial.origin[:3, 3], com, atol=0)
    # inertial-frame rotations of docs/sources.md s5: shoulder roll pi/2, wrist_1 roll pi/2, wrist_2 roll -pi/2
    for name, roll in (("shoulder_link", math.pi / 2), ("wrist_1_link", math.pi / 2), ("wrist_2_link", -math.pi / 2),
                       ("upper_arm_link", 0.0), ("forearm_link", 0.0), ("wrist_3_link", 0.0)):
        np.testing.assert_allclose(model.link_map[name].inertial.origin[:3, :3], _rx(roll)[:3, :3], atol=1e-15)
    idx = {p.getJointInfo(body, j, physicsClientId=c)[12].decode(): j
           for j in range(p.getNumJoints(body, physicsClientId=c))}
    total = 0.0
    for name, j in idx.items():
        dyn = p.getDynamicsInfo(body, j, physicsClientId=c)
        inertial = model.link_map[name].inertial
        m = inertial.mass if inertial is not None else None
        assert m is not None, f"{name} has no <inertial>: PyBullet would give it 1 kg"
        assert dyn[0] == pytest.approx(m)
        total += dyn[0]
        if m > 0:
            # PyBullet diagonalises the tensor: its principal moments are the tensor's eigenvalues, and its
            # local inertial frame sits at the centre of mass
            ev = np.linalg.eigvalsh(inertial.inertia)
            np.testing.assert_allclose(sorted(dyn[2]), ev, rtol=1e-6)
            np.testing.assert_allclose(dyn[3], inertial.origin[:3, 3], atol=1e-7)
    assert total == pytest.approx(sum(MASSES.values()))  # no phantom 1 kg frames


def test_every_number_has_a_source_tag():
    tree = ET.parse(PATH, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    root = tree.getroot()
    with open(PATH) as fh:
        header = fh.read().split("<robot", 1)[0]
    for tag in ("[K]", "[I]", "[L]", "[G]", "[P]"):
        assert tag in header
    children = list(root)
    for k, el in enumerate(children):
        if el.tag == "joint" and el.get("type") == "revolute":
            prev = children[k - 1]
            assert prev.tag is ET.Comment and "[K]" in prev.text and "[L]" in prev.text, el.get("name")
        if el.tag == "link" and el.find("inertial") is not None:
            comments = [c.text for c in el if c.tag is ET.Comment]
            assert any("[I]" in t or "[P]" in t for t in comments), el.get("name")
            if el.find("collision") is not None:
                assert any("[G]" in t for t in comments), el.get("name")
