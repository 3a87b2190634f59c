"""Rocking dynamics against analytic results: energy, periods, Newton-Euler, independent reduced form."""
import math

import numpy as np
import pytest
from scipy import integrate

from twin.model.dynamics import ArcMove, FixedApex, RockingModel, planar_period, planar_rocker_rhs
from twin.model.geometry import load_preset

AB, H = 1.35, 1.26


@pytest.fixture(scope="module")
def model():
    return RockingModel(load_preset(), AB, H)


def _oscillation_energy(model, e):
    return e - model.potential(0.0)


def test_energy_conserved_fixed_apex_general_model(model):
    T = model.linearised_period()
    tr = model.simulate(FixedApex((0.0, 0.0, H)), math.radians(14), 10 * T, t_eval=np.linspace(0, 10 * T, 400))
    e0 = _oscillation_energy(model, tr.energy[0])
    drift = np.max(np.abs(tr.energy - tr.energy[0])) / e0
    assert drift < 1e-6
    assert len(tr.events) >= 19  # it really rocked for 10 periods


def test_general_and_reduced_forms_agree(model):
    """Two independent derivations: Kane with complex-step accelerations vs the 1-DOF energy form."""
    t = np.linspace(0, 6, 121)
    a = model.simulate(FixedApex((0.2, -0.1, H)), math.radians(20), 6, t_eval=t, psi0=0.3)
    b = model.simulate_fixed(math.radians(20), 6, t_eval=t, psi0=0.3, apex=(0.2, -0.1, H))
    assert np.max(np.abs(a.phi - b.phi)) < 1e-8
    assert np.max(np.abs(a.psi - b.psi)) < 1e-8
    assert np.max(np.abs(a.theta - b.theta)) < 1e-9
    assert np.max(np.abs(a.dphi - b.dphi)) < 1e-8


def test_linearised_period_matches_small_amplitude_simulation(model):
    T = model.linearised_period()
    tr = model.simulate(FixedApex((0.0, 0.0, H)), math.radians(0.5), 6 * T, t_eval=np.linspace(0, 6 * T, 3000))
    ev = np.array(tr.events)
    assert len(ev) >= 10
    assert 2 * np.mean(np.diff(ev)) == pytest.approx(T, rel=5e-3)


@pytest.mark.parametrize("tilt_deg", [15, 30, 50, 70])
def test_linearised_period_other_tilts(tilt_deg):
    m = RockingModel(load_preset(), 1.5, 1.5 * math.cos(math.radians(tilt_deg)))
    T = m.linearised_period()
    tr = m.simulate_fixed(math.radians(0.3), 4 * T, t_eval=np.linspace(0, 4 * T, 4000))
    assert 2 * np.mean(np.diff(tr.events)) == pytest.approx(T, rel=5e-3)
    assert m.equilibrium_tilt() == pytest.approx(math.radians(tilt_deg), abs=1e-12)


def test_step_duration_equals_simulated_half_swing(model):
    rock = math.radians(14)
    tr = model.simulate_fixed(rock, 2.0, t_eval=np.linspace(0, 2, 2001))
    assert tr.events[0] == pytest.approx(model.step_duration(rock), abs=1e-6)
    assert tr.phi.min() == pytest.approx(-rock, abs=1e-6)  # loss-free: reaches -phi0


def test_planar_period_matches_planar_ode():
    alpha = math.radians(21)
    T = planar_period(alpha)
    assert T == pytest.approx(2 * math.pi * math.sqrt(0.2**2 / (0.15 * 9.81 * math.sin(alpha))))
    sol = integrate.solve_ivp(planar_rocker_rhs(alpha), (0, 5 * T), [1e-3, 0.0], rtol=1e-11, atol=1e-13,
                              dense_output=True, events=lambda t, y: y[1])
    ev = sol.t_events[0][1:]
    assert 2 * np.mean(np.diff(ev)) == pytest.approx(T, rel=1e-4)


def test_damping_dissipates_at_the_damper_rate():
    m = RockingModel(load_preset(), AB, H, damping=0.075)
    tr = m.simulate_fixed(math.radians(14), 6.0, t_eval=np.linspace(0, 6, 6001))
    assert np.all(np.diff(tr.energy) <= 1e-12)
    # dE/dt = -c |omega|^2 (the damper's axis is omega's axis when the apex is fixed)
    i = 1500
    dedt = (tr.energy[i + 1] - tr.energy[i - 1]) / (tr.t[i + 1] - tr.t[i - 1])
    w = np.linalg.norm(m.kin.omega_per_phidot(tr.phi[i], H)) * tr.dphi[i]
    assert dedt == pytest.approx(-0.075 * w * w, rel=1e-4)
    g = m.simulate(FixedApex((0, 0, H)), math.radians(14), 6.0, t_eval=tr.t[::100])
    assert np.max(np.abs(g.phi - tr.phi[::100])) < 1e-7


def test_moving_apex_newton_euler_and_power_balance():
    """Moving apex: Kane's u_dot equals the full Newton-Euler solution (6 equations, unknowns: pivot force,
    normal and lateral contact forces, u_dot), and dE/dt equals the pivot force's power."""
    pre = load_preset()
    m = RockingModel(pre, AB, H)
    kin = m.kin
    traj = ArcMove(start=(0.0, 0.0, H), pivot=(0.05, -0.48), angle=math.radians(-15), t0=0.2, duration=0.4)
    rhs = m.general_rhs(traj)
    y = np.array([0.1, math.radians(9), -0.4])
    for t in (0.3, 0.4, 0.5):
        dpsi, udot, th, dth, w, wu, alpha_b, slip, vc = rhs.accel(t, y)
        A, Ad, Add = traj(t)
        conf = kin.configuration(A, y[0], y[1])
        G = conf.contact
        c = conf.disk_centre + conf.rotation @ pre.mass.com_vec
        Iw = conf.rotation @ pre.mass.inertia_matrix @ conf.rotation.T
        # bias accelerations from a second call with u_dot-free parts: a = acc_bias + v_u u_dot
        w0, v0, *_ = m._velocities(y[0], y[1], 0.0, A, Ad)
        w1, v1, *_ = m._velocities(y[0], y[1], 1.0, A, Ad)
        vu = np.array([(v1[i] - v0[i]).real for i in range(3)])
        e = 1e-30
        wc, vcc, *_ = m._velocities(y[0] + 1j * e * dpsi, y[1] + 1j * e * y[2], y[2],
                                    [A[i] + 1j * e * Ad[i] for i in range(3)],
                                    [Ad[i] + 1j * e * Add[i] for i in range(3)])
        acc_b = np.array([vcc[i].imag / e for i in range(3)])
        rxy = (A - G)[:2]
        tl = np.array([-rxy[1], rxy[0], 0.0]) / np.linalg.norm(rxy)
        ez = np.array([0.0, 0.0, 1.0])
        # unknowns x = (FAx, FAy, FAz, N, Fl, udot)
        Mx = np.zeros((6, 6))
        b = np.zeros(6)
        Mx[0:3, 0:3] = np.eye(3)
        Mx[0:3, 3] = ez
        Mx[0:3, 4] = tl
        Mx[0:3, 5] = -pre.mass.mass * vu
        b[0:3] = pre.mass.mass * (acc_b - np.array([0, 0, -9.81]))

        def cross_mat(v):
            return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

        Mx[3:6, 0:3] = cross_mat(A - c)
        Mx[3:6, 3] = np.cross(G - c, ez)
        Mx[3:6, 4] = np.cross(G - c, tl)
        Mx[3:6, 5] = -Iw @ wu
        b[3:6] = Iw @ alpha_b + np.cross(w, Iw @ w)
        x = np.linalg.solve(Mx, b)
        assert x[5] == pytest.approx(udot, rel=1e-9, abs=1e-9)
        assert x[3] > 0  # the floor pushes up
        # power balance: dE/dt = F_A . v_A
        h = 1e-5
        integrate.solve_ivp(m.general_rhs(traj), (t - h, t + h), [0, 0, 0], max_step=1)  # warm the cache
        y_p = y + h * np.array([dpsi, y[2], udot])
        y_m = y - h * np.array([dpsi, y[2], udot])
        dedt = (m.energy(t + h, y_p, traj) - m.energy(t - h, y_m, traj)) / (2 * h)
        assert dedt == pytest.approx(x[0:3] @ Ad, rel=1e-5, abs=1e-7)


def test_zero_length_move_equals_fixed_apex(model):
    t = np.linspace(0, 3, 61)
    a = model.simulate(ArcMove(start=(0, 0, H), pivot=(0, -0.5), angle=0.0, t0=0.5, duration=0.4),
                       math.radians(12), 3, t_eval=t)
    b = model.simulate(FixedApex((0, 0, H)), math.radians(12), 3, t_eval=t)
    assert np.max(np.abs(a.phi - b.phi)) < 1e-9


def test_relocation_about_contact_keeps_lateral_no_slip_and_pumps(model):
    """An arc move about the contact: no radial slip needed (v_A is perpendicular to A'G at the start), and the
    yaw-roll coupling moves the rim angle outward (docs/sources.md s10): the next amplitude grows."""
    rock = math.radians(14)
    kin = model.kin
    conf = kin.rest_configuration(np.array([0.0, 0.0, H]), -rock, math.pi / 2)
    g = conf.contact
    move = ArcMove(start=(0.0, 0.0, H), pivot=(g[0], g[1]), angle=math.radians(20.0), t0=0.0, duration=0.4)
    tr = model.simulate(move, -rock, 3.0, psi0=conf.psi, t_eval=np.linspace(0, 3, 601))
    assert abs(tr.slip_radial[0]) < 1e-12
    amp_after = np.max(np.abs(tr.phi[tr.t > 0.5]))
    assert amp_after > rock * 1.05


def test_bad_inputs():
    pre = load_preset()
    with pytest.raises(ValueError, match="hee"):
        RockingModel(pre, AB, AB + 0.01)
    with pytest.raises(ValueError, match="damping"):
        RockingModel(pre, AB, H, damping=-1)
    with pytest.raises(ValueError, match="rock angle"):
        RockingModel(pre, AB, H).step_duration(math.radians(200))
    with pytest.raises(ValueError, match="alpha"):
        planar_period(0.0)


def test_general_and_reduced_agree_for_tilted_rod_and_heavier_preset():
    from dataclasses import replace

    from twin.model.geometry import ConeGeometry

    pre = load_preset("paper_1p5kg")
    pre = replace(pre, geometry=ConeGeometry(rod_tilt=0.12))
    m = RockingModel(pre, 1.3, 1.1)
    t = np.linspace(0, 4, 81)
    a = m.simulate(FixedApex((0.0, 0.0, 1.1)), 0.3, 4, t_eval=t)
    b = m.simulate_fixed(0.3, 4, t_eval=t)
    assert np.max(np.abs(a.phi - b.phi)) < 1e-8
    assert np.max(np.abs(a.energy - a.energy[0])) / (a.energy[0] - m.potential(0.0)) < 1e-7


def test_uniform_mass_scaling_leaves_the_period_unchanged():
    a = RockingModel(load_preset("cad_1p04kg"), AB, H).linearised_period()
    b = RockingModel(load_preset("paper_1p5kg"), AB, H).linearised_period()
    assert a == pytest.approx(b, rel=1e-12)


def test_linearised_damped_model_matches_simulation():
    m = RockingModel(load_preset(), AB, H, damping=0.07)
    lin = m.linearised_damped()
    tr = m.simulate_fixed(math.radians(0.5), 12.0, t_eval=np.linspace(0, 12, 12001))
    ev = np.array(tr.events)
    assert 2 * np.mean(np.diff(ev)) == pytest.approx(lin["damped_period"], rel=2e-3)
    ext = np.array([np.max(np.abs(tr.phi[(tr.t >= a) & (tr.t <= b)])) for a, b in zip(ev[:-1], ev[1:])])
    assert np.mean(ext[1:] / ext[:-1]) == pytest.approx(lin["decay_per_rock"], rel=2e-3)
    assert lin["damped_period"] > lin["period"]
