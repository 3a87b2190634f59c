"""Exact contact kinematics against closed forms and identities (no pybullet)."""
import math

import numpy as np
import pytest
from scipy import integrate

from twin.model.geometry import ConeGeometry, load_preset
from twin.model.kinematics import (ConeKinematics, angular_velocity_world, body_rotation, closed_form_tilt,
                                   euler_from_rotation)

AB, H = 1.35, 1.26
GEOM = load_preset().geometry


@pytest.fixture(scope="module")
def kin():
    return ConeKinematics(GEOM, AB)


def test_annulus_radii_closed_form(kin):
    R = GEOM.rim_radius
    lo, hi = kin.annulus(H)
    assert lo == pytest.approx(math.sqrt(AB**2 - H**2), abs=1e-14)
    assert hi == pytest.approx(math.sqrt(AB**2 + 4 * R**2 - H**2), abs=1e-14)
    # and from full configurations: contact at B (phi = 0) and at C (phi = pi)
    apex = np.array([0.3, -0.2, H])
    for phi, r in ((0.0, lo), (math.pi, hi)):
        c = kin.configuration(apex, 0.7, phi)
        assert c.contact[2] == pytest.approx(0.0, abs=1e-14)
        assert np.hypot(*(c.contact[:2] - apex[:2])) == pytest.approx(r, abs=1e-13)


def test_closed_form_tilt_is_one_formula_for_floats_complex_and_arrays(kin):
    """The one closed form, with math, cmath and numpy: the apex height it implies is h, the three agree, and its
    complex-step derivative is the kinematic dtheta/dphi = v sin(theta) / u (module docstring) to rounding."""
    import cmath

    phis = np.linspace(-2.0, 2.0, 41)
    th_np = closed_form_tilt(kin, phis, H, np)
    for phi, th in zip(phis, th_np):
        th_m = closed_form_tilt(kin, float(phi), H)
        assert th_m == kin.tilt(float(phi), H)
        assert th == pytest.approx(th_m, abs=1e-15)
        c = kin.R - kin.d * math.cos(phi)
        assert kin.H * math.cos(th_m) + c * math.sin(th_m) == pytest.approx(H, abs=1e-14)
        step = 1e-30
        z = closed_form_tilt(kin, complex(float(phi), step), H, cmath)
        assert z.real == pytest.approx(th_m, abs=1e-15)
        u, v = kin.uv(float(phi), th_m)
        assert z.imag / step == pytest.approx(v * math.sin(th_m) / u, rel=1e-12, abs=1e-15)
    with pytest.raises(ValueError, match="unreachable"):
        kin.tilt(0.0, 10.0)


def test_configuration_consistency(kin):
    rng = np.random.default_rng(1)
    for _ in range(50):
        apex = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.6, 1.34)])
        psi, phi = rng.uniform(-3, 3), rng.uniform(-2.5, 2.5)
        if abs(phi) >= kin.max_rocking_angle(apex[2]):
            continue
        c = kin.configuration(apex, psi, phi)
        # the disk centre is R sin(theta) above the floor and the contact is the rim's lowest point
        assert c.disk_centre[2] == pytest.approx(GEOM.rim_radius * math.sin(c.theta), abs=1e-13)
        assert c.contact[2] == pytest.approx(0.0, abs=1e-13)
        rim = [c.disk_centre + c.rotation @ np.array([GEOM.rim_radius * math.cos(a), GEOM.rim_radius * math.sin(a), 0])
               for a in np.linspace(0, 2 * math.pi, 721)]
        assert min(p[2] for p in rim) >= -1e-12
        # apex recovered, Euler angles recovered
        assert np.allclose(c.disk_centre + c.rotation @ kin.apex_body, apex, atol=1e-13)
        e = euler_from_rotation(c.rotation)
        assert np.allclose(body_rotation(*e), c.rotation, atol=1e-12)
        assert math.hypot(c.apex[0] - c.contact[0], c.apex[1] - c.contact[1]) == pytest.approx(kin.rho(phi, apex[2]))


def test_leaf_symmetry(kin):
    phi0 = math.radians(40)
    apex = np.array([0.0, 0.0, H])
    leaf = kin.leaf(apex, 0.0, -phi0, phi0, n=401)
    mid = 200
    assert leaf.phi[mid] == pytest.approx(0.0, abs=1e-15)
    # rho even in phi, polar angle (relative to phi = 0) odd in phi, heading odd
    assert np.allclose(leaf.rho, leaf.rho[::-1], atol=1e-12)
    rel = leaf.polar - leaf.polar[mid]
    assert np.allclose(rel, -rel[::-1], atol=1e-9)
    dpsi = leaf.psi - leaf.psi[mid]
    assert np.allclose(dpsi, -dpsi[::-1], atol=1e-9)
    assert leaf.rho.min() == pytest.approx(kin.annulus(H)[0], abs=1e-12)


def test_no_slip_ground_arc_equals_rim_arc(kin):
    """|dG/dphi| = R everywhere on a leaf: the floor arc length equals the rim arc length."""
    apex = np.array([0.1, 0.2, H])
    for phi in np.linspace(-1.2, 1.2, 13):
        e = 1e-6
        psi = kin.heading_change(0.0, phi, H)
        gp = kin.contact_xy(apex, psi + kin.heading_change(phi, phi + e, H), phi + e, H)
        gm = kin.contact_xy(apex, psi + kin.heading_change(phi, phi - e, H), phi - e, H)
        assert np.linalg.norm(gp - gm) / (2 * e) == pytest.approx(GEOM.rim_radius, rel=1e-7)
    leaf = kin.leaf(apex, 0.0, math.radians(14), -math.radians(14), n=4001)
    ground = np.linalg.norm(np.diff(leaf.contact, axis=0), axis=1).sum()
    assert ground == pytest.approx(GEOM.rim_radius * 2 * math.radians(14), rel=1e-7)


def test_rolling_angular_velocity_is_along_apex_contact(kin):
    """With A fixed, the contact's material velocity vanishes and A stays put (rolling about AG)."""
    apex = np.array([0.0, 0.0, H])
    for phi in (-0.9, -0.2, 0.0, 0.3, 1.1):
        c = kin.configuration(apex, 0.4, phi)
        w = angular_velocity_world(c.psi, c.theta, phi, kin.dpsi_dphi(phi, H), kin.dtheta_dphi(phi, H), 1.0)
        # velocity of the material point at the contact, for a body turning about the fixed apex
        v = np.cross(w, c.contact - apex)
        assert np.linalg.norm(v) < 1e-12
        # the closed-form body angular velocity agrees
        assert np.allclose(c.rotation.T @ w, kin.omega_per_phidot(phi, H), atol=1e-12)


def test_dtheta_matches_closed_form_derivative(kin):
    for phi in (-1.0, -0.3, 0.2, 0.8):
        e = 1e-6
        num = (kin.tilt(phi + e, H) - kin.tilt(phi - e, H)) / (2 * e)
        assert kin.dtheta_dphi(phi, H) == pytest.approx(num, rel=1e-6, abs=1e-9)


def test_velocity_field_integral_curve_is_the_leaf(kin):
    """Integrating the field of Eq. (1) (adaptive RK) from the release point reproduces the exact leaf."""
    phi0 = math.radians(30)
    apex = np.array([0.0, 0.0, H])
    leaf = kin.leaf(apex, 0.0, phi0, 0.0, n=101)  # inward half
    start = leaf.contact[0]
    sense = 1 if (leaf.polar[-1] - leaf.polar[0]) > 0 else -1
    arc = GEOM.rim_radius * phi0 * (1 - 1e-3)  # stop just short of the tangency with the inner circle

    sol = integrate.solve_ivp(lambda s, p: kin.velocity_field(p, H, sense=sense, inward=True), (0, arc), start,
                              rtol=1e-10, atol=1e-12, dense_output=True)
    end = sol.y[:, -1]
    # the exact leaf point at the same arc length (arc = R (phi0 - phi))
    phi_end = phi0 - arc / GEOM.rim_radius
    psi_end = kin.heading_change(phi0, phi_end, H)
    exact = kin.contact_xy(apex, psi_end, phi_end, H)
    assert np.linalg.norm(end - exact) < 1e-6


def test_bad_inputs_name_the_parameter():
    with pytest.raises(ValueError, match="rim_radius"):
        ConeGeometry(rim_radius=-0.35)
    k = ConeKinematics(GEOM, AB)
    with pytest.raises(ValueError, match="hee"):
        k.annulus(1.40)
    with pytest.raises(ValueError, match="hee"):
        k.annulus(AB)
    with pytest.raises(ValueError, match="ab"):
        ConeKinematics(GEOM, 2.0)
    with pytest.raises(ValueError, match="rock angle"):
        k.check_rocking_angle(math.radians(185), H)
    with pytest.raises(ValueError, match="outside the annulus"):
        k.phi_from_rho(0.2, H)


@pytest.mark.parametrize("tilt", [0.15, -0.1])
def test_identities_hold_for_a_tilted_rod(tilt):
    """A general oblique cone (rod not normal to the base): annulus closed form, no-slip, symmetry."""
    g = ConeGeometry(rod_tilt=tilt)
    k = ConeKinematics(g, 1.2)
    h = 1.0
    lo, hi = k.annulus(h)
    assert lo**2 == pytest.approx((g.rim_radius - k.d) ** 2 + k.H**2 - h * h)
    assert hi**2 == pytest.approx((g.rim_radius + k.d) ** 2 + k.H**2 - h * h)
    apex = np.array([0.0, 0.0, h])
    leaf = k.leaf(apex, 0.0, -0.5, 0.5, n=3001)
    ground = np.linalg.norm(np.diff(leaf.contact, axis=0), axis=1).sum()
    assert ground == pytest.approx(g.rim_radius * 1.0, rel=1e-6)
    assert np.allclose(leaf.rho, leaf.rho[::-1], atol=1e-12)
    for phi in (-0.4, 0.1, 0.45):
        c = k.configuration(apex, 0.2, phi)
        w = angular_velocity_world(c.psi, c.theta, phi, k.dpsi_dphi(phi, h), k.dtheta_dphi(phi, h), 1.0)
        assert np.linalg.norm(np.cross(w, c.contact - apex)) < 1e-12
