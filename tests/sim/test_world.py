"""The world file (twin.sim.world): a "real" world that differs from the twin in known ways, read from TOML and
applied to the twin's scene and IMU configurations -- and the scene built from it really is that world."""
from __future__ import annotations

import math

import numpy as np
import pytest

from twin.model.geometry import load_preset
from twin.sim.imu import SimImu, SimImuConfig, quat_to_matrix
from twin.sim.scene import Scene
from twin.sim.scene_config import SceneConfig
from twin.sim.world import WorldConfig, apply_world, load_world, world_from_dict, write_world

FULL = """
name = "gap"
[object]
ab_error = 0.05
mass_scale = 1.2
inertia_scale = 0.9
com_offset = [0.0, 0.01, -0.02]
[losses]
damping = 0.14
floor_friction = 0.5
cage_friction = 0.3
[imu]
latency_extra = 0.02
noise_scale = 2.0
gyro_bias = [0.01, -0.005, 0.002]
mount_rpy = [0.0, 0.05, 0.1]
accel_offset = [0.02, 0.0, 0.0]
"""


def test_an_empty_world_is_the_twin(tmp_path):
    f = tmp_path / "w.toml"
    f.write_text("")
    w = load_world(f)
    assert w == WorldConfig() and w.is_twin and w.differences() == {}
    scene, imu = SceneConfig(), SimImuConfig()
    assert apply_world(w, scene, imu) == (scene, imu)
    assert apply_world(None, scene, imu) == (scene, imu)


def test_every_field_reaches_the_scene_and_the_imu(tmp_path):
    f = tmp_path / "w.toml"
    f.write_text(FULL)
    w = load_world(f)
    assert not w.is_twin and w.name == "gap"
    assert set(w.differences()) == {"object.ab_error", "object.mass_scale", "object.inertia_scale",
                                    "object.com_offset", "losses.damping", "losses.floor_friction",
                                    "losses.cage_friction", "imu.latency_extra", "imu.noise_scale", "imu.gyro_bias",
                                    "imu.mount_rpy", "imu.accel_offset"}
    scene0, imu0 = SceneConfig(ab=1.30), SimImuConfig()
    scene, imu = apply_world(w, scene0, imu0)
    assert scene.ab == pytest.approx(1.35) and scene.mass_scale == 1.2 and scene.inertia_scale == 0.9
    assert scene.com_offset == (0.0, 0.01, -0.02)
    assert (scene.damping, scene.floor_friction, scene.cage_friction) == (0.14, 0.5, 0.3)
    assert imu.latency == pytest.approx(imu0.latency + 0.02)
    assert imu.gyro_noise_density == pytest.approx(2 * imu0.gyro_noise_density)
    assert imu.accel_noise_density == pytest.approx(2 * imu0.accel_noise_density)
    assert imu.gyro_bias == (0.01, -0.005, 0.002) and imu.accel_offset == (0.02, 0.0, 0.0)
    # the mounting error: the sensor's axes turned by Rz(0.1) Ry(0.05) in the body frame
    c, s = math.cos(0.1), math.sin(0.1)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    c, s = math.cos(0.05), math.sin(0.05)
    ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    assert np.allclose(quat_to_matrix(imu.mount_quat), rz @ ry, atol=1e-12)
    # round trip through a file and through a run folder's [world] table
    g = tmp_path / "copy.toml"
    write_world(w, g, header="a copy")
    assert load_world(g) == w and g.read_text().startswith("# a copy\n")
    assert world_from_dict(w.to_dict()) == w and world_from_dict(None) == WorldConfig()
    assert w.with_(**{"losses.damping": 0.2}).losses.damping == 0.2


@pytest.mark.parametrize("text,words", [
    ("[object]\nab_eror = 0.05\n", ["unknown key", "ab_eror"]),
    ("[object]\nmass_scale = 0\n", ["mass_scale"]),
    ("[losses]\ndamping = -0.1\n", ["losses.damping"]),
    ("[imu]\nlatency_extra = 1.0\n", ["latency_extra"]),
    ("[imu]\nmount_rpy = [0, 0]\n", ["mount_rpy"]),
    ("[floor]\nfriction = 1\n", ["unknown key", "floor"]),
])
def test_a_bad_world_is_refused_naming_the_field(tmp_path, text, words):
    f = tmp_path / "w.toml"
    f.write_text(text)
    with pytest.raises(ValueError) as e:
        load_world(f)
    for word in words:
        assert word in str(e.value)


def test_the_scene_of_a_world_simulates_that_object(tmp_path):
    """The engine's object has the world's mass, centre of mass and inertia, the cage holds it at the world's AB,
    and its damper is the world's."""
    w = WorldConfig().with_(**{"object.ab_error": 0.05, "object.mass_scale": 1.2, "object.inertia_scale": 0.9,
                               "object.com_offset": (0.0, 0.01, -0.02), "losses.damping": 0.14})
    model = SceneConfig()
    scene_cfg, _ = apply_world(w, model, None)
    m = load_preset(model.preset).mass
    with Scene(scene_cfg) as s:
        assert s.mass == pytest.approx(1.2 * m.mass, rel=1e-9)
        assert np.allclose(s._com_b, m.com_vec + np.array([0.0, 0.01, -0.02]), atol=1e-9)
        assert np.allclose(sorted(s._inertia_diag), sorted(1.2 * 0.9 * np.linalg.eigvalsh(m.inertia_matrix)),
                           rtol=1e-6)
        assert s.kin.apex_body[2] == pytest.approx(model.ab + 0.05)
        assert s.damper.c == 0.14


def test_the_imu_of_a_world_arrives_later_by_its_extra_latency():
    """Samples reach the host latency + latency_extra after their poll (t_host - t_device, no clock offset)."""
    w = WorldConfig().with_(**{"imu.latency_extra": 0.02})
    _, imu_cfg = apply_world(w, SceneConfig(), SimImuConfig(seed=1))
    with Scene(SceneConfig()) as s:
        s.reset_rest(np.array([0.0, 0.0, 1.26 + s.rim_floor_offset]), 0.0, 0.0)
        imu = s.attach_imu(SimImu(imu_cfg))
        s.step_for(0.5)
        lags = [x.t_host - x.t_device for x in imu.samples()]
    assert len(lags) >= 40
    assert np.allclose(lags, 0.005 + 0.02, atol=1e-9)


def test_the_emulated_bench_runs_in_the_world():
    """`rockwalk emulate-ur --scene --world` (bridge.emulated_bench): the bench's object is caged at the world's AB
    and its IMU is the world's, while the gait (what the host's controller models) keeps its AB."""
    from bridge.emulated_bench import EmulatedBench
    from bridge.imu_stream import TcpSink
    from twin.model.gait import GaitConfig

    w = WorldConfig(name="gap").with_(**{"object.ab_error": 0.05, "imu.latency_extra": 0.02})
    sink = TcpSink(0, "127.0.0.1")
    try:
        bench = EmulatedBench(GaitConfig(), hand=False, sink=sink, world=w)
        try:
            assert bench.scene.config.ab == pytest.approx(GaitConfig().ab + 0.05)
            assert bench.imu_config.latency == pytest.approx(SimImuConfig().latency + 0.02)
            assert "world: gap" in bench.description
        finally:
            bench.close()
    finally:
        sink.close()
