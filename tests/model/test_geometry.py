"""Geometry and mass presets: frames, TOML loading, physical checks."""
import math

import numpy as np
import pytest

from twin.model.geometry import CAD_TO_BODY, ConeGeometry, MassProperties, load_preset, load_preset_file, preset_names


def test_presets_ship_and_load():
    assert {"cad_1p04kg", "paper_1p5kg"} <= set(preset_names())
    cad = load_preset("cad_1p04kg")
    paper = load_preset("paper_1p5kg")
    assert cad.mass.mass == 1.04 and paper.mass.mass == 1.5
    assert cad.geometry.rim_radius == 0.35 and cad.geometry.rod_length == 1.5
    # same distribution: inertia scales with mass, COM unchanged
    assert np.allclose(paper.mass.inertia_matrix, cad.mass.inertia_matrix * 1.5 / 1.04)
    assert paper.mass.com == cad.mass.com


def test_cad_frame_maps_b_to_body_x():
    assert np.allclose(CAD_TO_BODY @ np.array([0.0, -0.35, 0.0]), [0.35, 0.0, 0.0])
    cad = load_preset()
    assert np.allclose(cad.mass.com, (0.15, 0.0, 0.29))
    I = cad.mass.inertia_matrix
    # CAD Ixx/Iyy swap; the CAD product Pyz = -0.05 becomes the body tensor element Ixz = -0.05
    assert I[0, 0] == pytest.approx(0.20) and I[1, 1] == pytest.approx(0.21) and I[2, 2] == pytest.approx(0.09)
    assert I[0, 2] == pytest.approx(-0.05) and I[0, 1] == 0 and I[1, 2] == 0


def test_lumped_model_sign_of_product_of_inertia():
    """A lumped steel rod on B plus a ring gives the same sign of Ixz as the preset (rod high on +x side)."""
    pts, masses = [], []
    for z in np.linspace(0, 1.5, 301):  # rod at x = R
        pts.append((0.35, 0.0, z)); masses.append(0.45 / 301)
    for a in np.linspace(0, 2 * math.pi, 360, endpoint=False):
        pts.append((0.35 * math.cos(a), 0.35 * math.sin(a), 0.0)); masses.append(0.6 / 360)
    p, m = np.array(pts), np.array(masses)
    c = (m[:, None] * p).sum(0) / m.sum()
    d = p - c
    ixz = -(m * d[:, 0] * d[:, 2]).sum()
    assert ixz < 0 and load_preset().mass.inertia_matrix[0, 2] < 0


def test_parallel_axis():
    mp = load_preset().mass
    a = np.array([0.35, 0.0, 1.35])
    ia = mp.inertia_about(a)
    d = mp.com_vec - a
    assert ia[2, 2] == pytest.approx(mp.inertia_matrix[2, 2] + mp.mass * (d[0] ** 2 + d[1] ** 2))
    assert np.all(np.linalg.eigvalsh(ia) > 0)


def test_apex_on_tilted_rod():
    g = ConeGeometry(rod_tilt=0.1)
    a = g.apex_body(1.0)
    assert np.linalg.norm(a - g.b_body) == pytest.approx(1.0)
    assert a[0] < g.rim_radius


def test_bad_values(tmp_path):
    with pytest.raises(ValueError, match="rim_radius"):
        ConeGeometry(rim_radius=0.0)
    with pytest.raises(ValueError, match="rod_length"):
        ConeGeometry(rod_length=float("nan"))
    with pytest.raises(ValueError, match="ab"):
        ConeGeometry().apex_body(-1.0)
    with pytest.raises(ValueError, match="mass"):
        MassProperties(mass=-1.0, com=(0, 0, 0), inertia=(1, 1, 1, 0, 0, 0))
    with pytest.raises(ValueError, match="not physical"):
        MassProperties(mass=1.0, com=(0, 0, 0), inertia=(0.1, 0.1, 0.5, 0, 0, 0))
    f = tmp_path / "typo.toml"
    f.write_text('name="x"\ndescription="x"\nsource="x"\n[geometry]\nrim_radiuss = 0.3\n'
                 '[mass]\nframe="body"\nmass=1.0\ncom=[0,0,0]\ninertia=[1,1,1,0,0,0]\n')
    with pytest.raises(ValueError, match="rim_radiuss"):
        load_preset_file(f)
    with pytest.raises(ValueError, match="not found"):
        load_preset("no_such_preset")
