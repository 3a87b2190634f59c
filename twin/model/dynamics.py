"""Rocking dynamics (paper Sec. IV-B): the planar rocker of Eq. (2) and a full 3D rigid-body model.

Planar rocker (paper Fig. 4): a point mass at distance a below the centre of curvature of a rocker of radius R,
under the gravity component g sin(alpha). From the paper's Lagrangian,

    (R^2 - 2 a R cos t + a^2) t'' + R a sin(t) t'^2 + a g sin(alpha) sin(t) = 0,
    T(alpha) = 2 pi sqrt((R - a)^2 / (a g sin alpha))        (small oscillations)

(the printed Eq. (2) shows "- a g sin(alpha) sin t"; the Lagrangian it is derived from gives "+", which is also
the sign its small-oscillation period T(alpha) needs).

3D model: the object's real inertia (twin.model.geometry.MassProperties), its apex pinned to a point A(t) that follows
a prescribed trajectory (A, A_dot, A_ddot), its rim rolling on the floor. Configuration (psi, phi); theta follows
from the apex height in closed form (twin.model.kinematics). Constraint: no slip of the contact across the line A'G
(the rolling direction). With A fixed, the slip along A'G is kinematically zero anyway (every material point of
a body turning about a fixed A moves perpendicular to its position from A), so for a fixed apex the model is
exact rolling without slipping; when A moves with a component towards or away from G, a rigid object pinned at A
must slide along A'G, and the model lets it (frictionless in that direction). The generalized speed is
u = phi_dot; the equation of motion is Kane's,

    sum over the body of (inertia force + applied force) . (partial velocity w.r.t. u) = 0,

where the accelerations' velocity-product and rheonomic terms are computed exactly by complex-step
differentiation of the (complex-analytic) velocity map along the motion. Contact and pivot forces do no virtual
work. Dissipation: a viscous damper about the apex-contact axis, torque -c (omega . a_hat) a_hat (one
parameter c, N m s/rad; 0 for loss-free checks).

With the apex fixed, a second, independent form is used for speed and as a cross-check: the system is one
degree of freedom with kinetic energy (1/2) M(phi) phi_dot^2, M = (sin theta / u)^2 (A-G)_b^T I_A (A-G)_b, and
potential m g z_com(phi); derivatives by complex step.

This module imports no pybullet.
"""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import integrate

from twin.model.geometry import ObjectPreset
from twin.errors import MeasurementError
from twin.model.kinematics import ConeKinematics, angular_velocity_world, body_rotation, closed_form_tilt

G = 9.81
_CS = 1e-30  # complex-step size


# ---- planar rocker ---------------------------------------------------------------------------------------
def planar_period(alpha: float, rim_radius: float = 0.35, a: float = 0.15, g: float = G) -> float:
    """Small-oscillation period of the paper's planar rocker, T(alpha) = 2 pi sqrt((R-a)^2 / (a g sin alpha))."""
    if not (0 < alpha < math.pi):
        raise ValueError(f"alpha must be in (0, pi) rad, got {alpha!r}")
    if not (0 < a < rim_radius):
        raise ValueError("need 0 < a < R (centre of mass below the centre of curvature)")
    return 2 * math.pi * math.sqrt((rim_radius - a) ** 2 / (a * g * math.sin(alpha)))


def planar_rocker_rhs(alpha: float, rim_radius: float = 0.35, a: float = 0.15, g: float = G):
    R = rim_radius

    def rhs(t, y):
        th, w = y
        m = R * R - 2 * a * R * math.cos(th) + a * a
        return [w, -(R * a * math.sin(th) * w * w + a * g * math.sin(alpha) * math.sin(th)) / m]

    return rhs


# ---- apex trajectories -----------------------------------------------------------------------------------
class ApexTrajectory:
    """A(t) with its first two derivatives. Subclasses implement `__call__(t) -> (A, A_dot, A_ddot)`."""

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def is_fixed(self) -> bool:
        return False


@dataclass(frozen=True)
class FixedApex(ApexTrajectory):
    position: tuple[float, float, float]

    def __call__(self, t):
        z = np.zeros(3)
        return np.array(self.position, dtype=float), z, z

    def is_fixed(self) -> bool:
        return True


def minimum_jerk(s: float) -> tuple[float, float, float]:
    """Minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 on [0, 1] and its first two derivatives in s."""
    if s <= 0:
        return 0.0, 0.0, 0.0
    if s >= 1:
        return 1.0, 0.0, 0.0
    return (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4, 60 * s - 180 * s**2 + 120 * s**3)


@dataclass(frozen=True)
class ArcMove(ApexTrajectory):
    """The apex turns about the vertical through `pivot` (x, y) by `angle` over [t0, t0 + duration] with a
    minimum-jerk profile (a relocation about the contact); fixed before and after."""

    start: tuple[float, float, float]
    pivot: tuple[float, float]
    angle: float
    t0: float
    duration: float

    def __call__(self, t):
        s, ds, dds = minimum_jerk((t - self.t0) / self.duration)
        ang = self.angle * s
        w = self.angle * ds / self.duration
        al = self.angle * dds / self.duration**2
        px, py = self.pivot
        rx, ry = self.start[0] - px, self.start[1] - py
        c, sn = math.cos(ang), math.sin(ang)
        x, y = c * rx - sn * ry, sn * rx + c * ry
        pos = np.array([px + x, py + y, self.start[2]])
        vel = np.array([-w * y, w * x, 0.0])
        acc = np.array([-al * y - w * w * x, al * x - w * w * y, 0.0])
        return pos, vel, acc


@dataclass(frozen=True)
class LinearMove(ApexTrajectory):
    """Straight minimum-jerk move of the apex from `start` to `end` over [t0, t0 + duration]."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    t0: float
    duration: float

    def __call__(self, t):
        s, ds, dds = minimum_jerk((t - self.t0) / self.duration)
        a, b = np.array(self.start, dtype=float), np.array(self.end, dtype=float)
        return a + s * (b - a), (ds / self.duration) * (b - a), (dds / self.duration**2) * (b - a)


# ---- 3D model ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RockingState:
    t: float
    psi: float
    theta: float
    phi: float
    dpsi: float
    dtheta: float
    dphi: float
    apex: np.ndarray

    def rotation(self) -> np.ndarray:
        return body_rotation(self.psi, self.theta, self.phi)

    def omega_world(self) -> np.ndarray:
        return angular_velocity_world(self.psi, self.theta, self.phi, self.dpsi, self.dtheta, self.dphi)


@dataclass(frozen=True)
class RockingTrajectory:
    """A simulated motion: arrays over time (and the model, to rebuild poses and accelerations)."""

    t: np.ndarray
    psi: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    dpsi: np.ndarray
    dtheta: np.ndarray
    dphi: np.ndarray
    ddphi: np.ndarray
    apex: np.ndarray  # (n, 3)
    energy: np.ndarray
    slip_radial: np.ndarray  # m/s, contact slip along A'G (zero for a fixed apex)
    events: tuple[float, ...] = ()  # times where phi_dot crossed zero

    def state(self, i: int) -> RockingState:
        return RockingState(float(self.t[i]), float(self.psi[i]), float(self.theta[i]), float(self.phi[i]),
                            float(self.dpsi[i]), float(self.dtheta[i]), float(self.dphi[i]), self.apex[i])


class RockingModel:
    """The object (preset) caged at distance `ab` from B along its rod, apex nominally at height `hee`."""

    def __init__(self, preset: ObjectPreset, ab: float, hee: float | None = None, damping: float = 0.0,
                 g: float = G):
        self.preset = preset
        self.kin = ConeKinematics(preset.geometry, ab)
        self.ab = float(ab)
        self.hee = float(hee) if hee is not None else None
        if hee is not None:
            self.kin.check_height(self.hee)
        if not (math.isfinite(damping) and damping >= 0):
            raise ValueError(f"damping must be >= 0 N m s/rad, got {damping!r}")
        self.damping = float(damping)
        self.g = g
        mp = preset.mass
        self.m = mp.mass
        self.c_b = mp.com_vec
        self.I_c = mp.inertia_matrix
        self.a_b = self.kin.apex_body
        self.I_A = mp.inertia_about(self.a_b)
        self._d = self.c_b - self.a_b  # COM relative to apex, body
        self._ab0, self._ab1, self._ab2 = (float(x) for x in self.a_b)
        I = self.I_A
        self._IA = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])

    # -- helpers ------------------------------------------------------------------------------------------
    def _h(self, h):
        if h is None:
            if self.hee is None:
                raise ValueError("hee (apex height) is needed")
            return self.hee
        return h

    def equilibrium_tilt(self, h: float | None = None) -> float:
        return self.kin.tilt(0.0, self._h(h))

    # -- reduced (fixed apex) form -------------------------------------------------------------------------
    def _reduced(self, phi, h):
        """M(phi), z_com(phi) and the damping factor |omega|^2/phi_dot^2; complex-analytic in phi."""
        R, d, H = self.kin.R, self.kin.d, self.kin.H
        cphi, sphi = cmath.cos(phi), cmath.sin(phi)
        c = R - d * cphi
        th = closed_form_tilt(self.kin, phi, h, cmath)
        st, ct = cmath.sin(th), cmath.cos(th)
        u = H * st - c * ct
        r0, r1, r2_ = self._ab0 - R * cphi, self._ab1 + R * sphi, self._ab2
        i00, i11, i22, i01, i02, i12 = self._IA
        quad = (i00 * r0 * r0 + i11 * r1 * r1 + i22 * r2_ * r2_
                + 2 * (i01 * r0 * r1 + i02 * r0 * r2_ + i12 * r1 * r2_))
        rb = (r0, r1, r2_)
        k2 = (st / u) ** 2
        dx, dy, dz = self._d
        wx = cphi * dx - sphi * dy
        z = h + (-wx * st + dz * ct)
        r2 = rb[0] * rb[0] + rb[1] * rb[1] + rb[2] * rb[2]
        return k2 * quad, z, k2 * r2

    def reduced_terms(self, phi: float, h: float | None = None):
        """(M, dM/dphi, V, dV/dphi, damping factor) of the fixed-apex one-degree-of-freedom form."""
        h = self._h(h)
        M, z, kd = self._reduced(complex(phi, _CS), h)
        mg = self.m * self.g
        return M.real, M.imag / _CS, mg * z.real, mg * z.imag / _CS, kd.real

    def potential(self, phi: float, h: float | None = None) -> float:
        return self.m * self.g * self._reduced(complex(phi, 0.0), self._h(h))[1].real

    def linearised_period(self, h: float | None = None) -> float:
        """Small-oscillation period about phi = 0 with the apex fixed at height h (default hee)."""
        h = self._h(h)
        M0 = self.reduced_terms(0.0, h)[0]
        k = self.stiffness(h)
        if k <= 0:
            raise ValueError("phi = 0 is not a stable equilibrium at this height")
        return 2 * math.pi * math.sqrt(M0 / k)

    def linearised_damped(self, h: float | None = None) -> dict:
        """Small oscillations with the damper: M0 phi'' + c kd0 phi' + k phi = 0 about phi = 0.

        Returns the undamped period, the damped period 2 pi / sqrt(k/M0 - sigma^2), the decay rate
        sigma = c kd0 / (2 M0) and the amplitude ratio per rock (one half period, extreme to extreme),
        exp(-sigma T_damped / 2)."""
        h = self._h(h)
        M0, _, _, _, kd0 = self.reduced_terms(0.0, h)
        k = self.stiffness(h)
        wn2 = k / M0
        sigma = self.damping * kd0 / (2 * M0)
        if sigma * sigma >= wn2:
            critical = 2 * M0 * math.sqrt(wn2) / kd0
            raise MeasurementError(f"no oscillation: the damper {self.damping:g} N m s/rad is at or above critical "
                                   f"({critical:.4g} N m s/rad at this tilt); use less damping")
        td = 2 * math.pi / math.sqrt(wn2 - sigma * sigma)
        return {"period": 2 * math.pi / math.sqrt(wn2), "damped_period": td, "sigma": sigma,
                "decay_per_rock": math.exp(-sigma * td / 2)}

    def stiffness(self, h: float | None = None) -> float:
        """d2V/dphi2 at phi = 0 (Richardson-extrapolated central difference of the exact dV/dphi)."""
        h = self._h(h)

        def dv(p):
            return self.reduced_terms(p, h)[3]

        e = 1e-3
        d1 = (dv(e) - dv(-e)) / (2 * e)
        d2 = (dv(e / 2) - dv(-e / 2)) / e
        return (4 * d2 - d1) / 3

    def step_duration(self, rock: float, h: float | None = None, nodes: int = 64) -> float:
        """Time of one passive step (loss-free, apex fixed): released at rest at +rock, reaching -rock.

        t = 2 int_0^rock sqrt(M / (2 (V(rock) - V(phi)))) dphi, with phi = rock sin(s) removing the endpoint
        singularity; Gauss-Legendre with `nodes` nodes on the smooth integrand (64 and 128 nodes agree to
        ~1e-12 s for the paper's settings: see tests).
        """
        h = self._h(h)
        self.kin.check_rocking_angle(rock, h)
        v0 = self.potential(rock, h)
        x, w = np.polynomial.legendre.leggauss(nodes)
        s = (x + 1) * (math.pi / 4)
        total = 0.0
        for si, wi in zip(s, w):
            p = rock * math.sin(si)
            M = self.reduced_terms(p, h)[0]
            dv = v0 - self.potential(p, h)
            total += wi * rock * math.cos(si) * math.sqrt(M / (2 * dv))
        return 2 * total * (math.pi / 4)

    def _reduced_rhs(self, h):
        c = self.damping
        kin = self.kin

        def rhs(t, y):
            phi, w = y[0], y[1]
            M, dM, _, dV, kd = self.reduced_terms(phi, h)
            return [w, -(0.5 * dM * w * w + dV + c * kd * w) / M, kin.dpsi_dphi(phi, h) * w]

        return rhs

    def energy_reduced(self, phi, dphi, h=None):
        h = self._h(h)
        M, _, V, _, _ = self.reduced_terms(phi, h)
        return 0.5 * M * dphi * dphi + V

    def simulate_fixed(self, phi0: float, duration: float, *, dphi0: float = 0.0, psi0: float = 0.0,
                       apex=(0.0, 0.0, None), rtol: float = 1e-11, atol: float = 1e-12,
                       t_eval: Sequence[float] | None = None, outputs: bool = True) -> RockingTrajectory:
        """Rocking with the apex fixed (reduced form, state (phi, phi_dot, psi)), integrated with scipy's
        DOP853 (solve_ivp, dense output at t_eval). `outputs=False` skips the derived arrays (energy, tilt, rates)."""
        ax, ay, az = apex
        h = self._h(az)
        self.kin.check_rocking_angle(max(abs(phi0), 1e-9), h)
        if t_eval is None:
            t_eval = np.arange(0.0, duration + 1e-12, 0.01)
        t_eval = np.asarray(t_eval, dtype=float)
        rhs = self._reduced_rhs(h)
        sol = integrate.solve_ivp(rhs, (float(t_eval[0]), float(t_eval[-1])), [phi0, dphi0, psi0], method="DOP853",
                                  rtol=rtol, atol=atol, t_eval=t_eval)
        if not sol.success:
            raise ArithmeticError(sol.message)
        ys = sol.y.T
        phis, w, psis = ys[:, 0], ys[:, 1], ys[:, 2]
        n = len(t_eval)
        ev = tuple(float(t_eval[i] - w[i] * (t_eval[i + 1] - t_eval[i]) / (w[i + 1] - w[i]))
                   for i in range(n - 1) if w[i] != 0 and w[i] * w[i + 1] < 0)
        apexes = np.tile(np.array([ax, ay, h]), (n, 1))
        if not outputs:
            nan = np.full(n, np.nan)
            return RockingTrajectory(t=t_eval, psi=psis, theta=nan, phi=phis, dpsi=nan, dtheta=nan, dphi=w,
                                     ddphi=nan, apex=apexes, energy=nan, slip_radial=np.zeros(n), events=ev)
        thetas = np.array([self.kin.tilt(p, h) for p in phis])
        dpsi = np.array([self.kin.dpsi_dphi(p, h) for p in phis]) * w
        dth = np.array([self.kin.dtheta_dphi(p, h) for p in phis]) * w
        dd = np.array([rhs(0, y)[1] for y in ys])
        energy = np.array([self.energy_reduced(p, v, h) for p, v in zip(phis, w)])
        return RockingTrajectory(t=t_eval, psi=psis, theta=thetas, phi=phis, dpsi=dpsi, dtheta=dth, dphi=w,
                                 ddphi=dd, apex=apexes, energy=energy, slip_radial=np.zeros(n), events=ev)

    # -- general (moving apex) form -----------------------------------------------------------------------
    def _velocities(self, psi, phi, u, A, Ad):
        """Body angular velocity (world), COM velocity (world) and auxiliaries; complex-analytic."""
        R, d, H = self.kin.R, self.kin.d, self.kin.H
        h = A[2]
        cphi, sphi = cmath.cos(phi), cmath.sin(phi)
        c = R - d * cphi
        th = closed_form_tilt(self.kin, phi, h, cmath)
        st, ct = cmath.sin(th), cmath.cos(th)
        uu = H * st - c * ct
        vv = d * sphi
        pp = psi + math.pi / 2
        cp, sp = cmath.cos(pp), cmath.sin(pp)
        # apex velocity in the frame turned by psi + pi/2
        adx = cp * Ad[0] + sp * Ad[1]
        ady = -sp * Ad[0] + cp * Ad[1]
        dth = (vv * st * u - Ad[2]) / uu
        wx = u * st
        wy = dth
        rho2 = uu * uu + vv * vv
        wz = (adx * (-vv) + ady * uu + h * (uu * wx + vv * wy)) / rho2
        dpsi = wz - u * ct
        # world angular velocity
        w_world = (cp * wx - sp * wy, sp * wx + cp * wy, wz)
        # COM relative to apex, world: R_wb (c_b - a_b), R_wb = Rz(pp) Ry(th) Rz(phi)
        dx, dy, dz = self._d
        x1 = cphi * dx - sphi * dy
        y1 = sphi * dx + cphi * dy
        x2 = ct * x1 + st * dz
        z2 = -st * x1 + ct * dz
        rel = (cp * x2 - sp * y1, sp * x2 + cp * y1, z2)
        vc = (Ad[0] + w_world[1] * rel[2] - w_world[2] * rel[1],
              Ad[1] + w_world[2] * rel[0] - w_world[0] * rel[2],
              Ad[2] + w_world[0] * rel[1] - w_world[1] * rel[0])
        # radial slip of the contact: v_A . (A - G) / |A'G|  (A - G = Rz(pp)(uu, vv, h))
        slip = (adx * uu + ady * vv + Ad[2] * h) / cmath.sqrt(rho2)
        return w_world, vc, th, dpsi, dth, rel, slip, (uu, vv, h)

    def general_rhs(self, apex: ApexTrajectory):
        """Right-hand side of y = (psi, phi, phi_dot) for the moving-apex model."""
        Ib = self.I_c
        m, g, cdamp = self.m, self.g, self.damping

        def accel(t, y):
            psi, phi, u = y
            A, Ad, Add = apex(t)
            # partial velocities (linear in u)
            w0, v0, th, _, _, _, _, _ = self._velocities(psi, phi, 0.0, A, Ad)
            w1, v1, _, dpsi, dth, rel, _, r = self._velocities(psi, phi, 1.0, A, Ad)
            wu = np.array([w1[i].real - w0[i].real for i in range(3)])
            vu = np.array([v1[i].real - v0[i].real for i in range(3)])
            # actual rates
            wv, vc, th, dpsi, dth, rel, slip, r = self._velocities(psi, phi, u, A, Ad)
            dpsi_r = dpsi.real
            # velocity-product / rheonomic accelerations: complex step along (psi_dot, phi_dot, 1 in time)
            e = _CS
            Ac = [A[i] + 1j * e * Ad[i] for i in range(3)]
            Adc = [Ad[i] + 1j * e * Add[i] for i in range(3)]
            wc, vcc, _, _, _, _, _, _ = self._velocities(psi + 1j * e * dpsi_r, phi + 1j * e * u, u, Ac, Adc)
            alpha_b = np.array([wc[i].imag / e for i in range(3)])
            acc_b = np.array([vcc[i].imag / e for i in range(3)])
            w = np.array([x.real for x in wv])
            rot = body_rotation(psi, th.real, phi)
            Iw = rot @ Ib @ rot.T
            gen_mass = m * vu @ vu + wu @ Iw @ wu
            h = Iw @ w
            # w x (Iw w), written out (np.cross's own products and differences, ~10x cheaper on one 3-vector)
            gyro = np.array([w[1] * h[2] - w[2] * h[1], w[2] * h[0] - w[0] * h[2], w[0] * h[1] - w[1] * h[0]])
            force = m * (acc_b - np.array([0.0, 0.0, -g])) @ vu + (Iw @ alpha_b + gyro) @ wu
            if cdamp:
                rr = np.array([x.real for x in r])
                rw = np.array([[math.cos(psi + math.pi / 2), -math.sin(psi + math.pi / 2), 0],
                               [math.sin(psi + math.pi / 2), math.cos(psi + math.pi / 2), 0], [0, 0, 1]]) @ rr
                ah = rw / np.linalg.norm(rw)
                force += cdamp * (w @ ah) * (ah @ wu)
            udot = -force / gen_mass
            return dpsi_r, udot, th.real, dth.real, w, wu, alpha_b, slip.real, vc

        def rhs(t, y):
            dpsi, udot, *_ = accel(t, y)
            return [dpsi, y[2], udot]

        rhs.accel = accel
        return rhs

    def energy(self, t, y, apex: ApexTrajectory) -> float:
        psi, phi, u = y
        A, Ad, _ = apex(t)
        w, vc, th, *_ = self._velocities(psi, phi, u, A, Ad)
        wr = np.array([x.real for x in w])
        vr = np.array([x.real for x in vc])
        rot = body_rotation(psi, th.real, phi)
        Iw = rot @ self.I_c @ rot.T
        com_z = A[2] + (rot @ self._d)[2]
        return 0.5 * self.m * vr @ vr + 0.5 * wr @ Iw @ wr + self.m * self.g * com_z

    def simulate(self, apex: ApexTrajectory, phi0: float, duration: float, *, psi0: float = 0.0,
                 dphi0: float = 0.0, t0: float = 0.0, rtol: float = 1e-10, atol: float = 1e-11,
                 t_eval: Sequence[float] | None = None, stop_at_rest: bool = False) -> RockingTrajectory:
        """Integrate the general model (apex on a prescribed trajectory) with scipy's DOP853.

        `stop_at_rest`: end at the first instant after t0 where phi_dot crosses zero (the end of a step).
        """
        A0 = apex(t0)[0]
        self.kin.check_height(float(A0[2]))
        rhs = self.general_rhs(apex)
        if t_eval is None:
            t_eval = np.arange(t0, t0 + duration + 1e-12, 0.01)
        def rest(t, y):
            return y[2]

        rest.terminal = bool(stop_at_rest)
        sol = integrate.solve_ivp(rhs, (t0, t0 + duration), [psi0, phi0, dphi0], method="DOP853", rtol=rtol,
                                  atol=atol, t_eval=t_eval, events=[rest], dense_output=stop_at_rest)
        if not sol.success:
            raise ArithmeticError(sol.message)
        ts, ys = sol.t, sol.y
        ev = tuple(float(x) for x in sol.t_events[0] if x > t0 + 1e-9)
        if stop_at_rest and ev:
            te = ev[0]
            ev = (te,)
            ts = np.append(ts[ts < te], te)
            ys = np.column_stack([ys[:, : len(ts) - 1], sol.sol(te)])
        n = len(ts)
        out = {k: np.empty(n) for k in ("theta", "dpsi", "dtheta", "ddphi", "slip", "energy")}
        apexes = np.empty((n, 3))
        for i in range(n):
            y = ys[:, i]
            dpsi, udot, th, dth, _, _, _, slip, _ = rhs.accel(ts[i], y)
            out["theta"][i], out["dpsi"][i], out["dtheta"][i], out["ddphi"][i], out["slip"][i] = th, dpsi, dth, udot, slip
            out["energy"][i] = self.energy(ts[i], y, apex)
            apexes[i] = apex(ts[i])[0]
        return RockingTrajectory(t=ts, psi=ys[0], theta=out["theta"], phi=ys[1], dpsi=out["dpsi"],
                                 dtheta=out["dtheta"], dphi=ys[2], ddphi=out["ddphi"], apex=apexes,
                                 energy=out["energy"], slip_radial=out["slip"], events=ev)

    # -- body-point kinematics (for the simulated IMU) ---------------------------------------------------
    def point_kinematics(self, apex: ApexTrajectory, t: float, y, point_body) -> tuple[np.ndarray, np.ndarray,
                                                                                       np.ndarray, np.ndarray]:
        """(rotation, omega_world, position, acceleration) of a body point at time t, state y = (psi, phi, phi_dot)."""
        rhs = self.general_rhs(apex)
        dpsi, udot, th, dth, w, wu, alpha_b, _, _ = rhs.accel(t, y)
        alpha = alpha_b + wu * udot
        A, _, Add = apex(t)
        rot = body_rotation(y[0], th, y[1])
        r = rot @ (np.asarray(point_body, dtype=float) - self.a_b)
        acc = Add + np.cross(alpha, r) + np.cross(w, np.cross(w, r))
        return rot, w, A + r, acc
