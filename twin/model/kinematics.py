"""Exact contact kinematics of the rocking cone (paper Sec. IV-A).

Convention (docs/sources.md s3; body frame of twin.model.geometry):

    world-from-body rotation  R = Rz(psi) Rz(pi/2) Ry(theta) Rz(phi)
    psi   heading (precession), theta nutation (tilt of the base normal from vertical, 0 = lying flat),
    phi   spin = rocking angle; phi = 0 when B touches the floor, so arc BX = |phi| R.

The rim point in contact has body coordinates p(phi) = (R cos phi, -R sin phi, 0); the apex A has body
coordinates (d, 0, H) (d = R, H = AB for the paper's rod normal to the base). With A held at height h:

    h = H cos(theta) + (R - d cos phi) sin(theta)                (tilt closed form: `closed_form_tilt`)
    A - G = Rz(psi + pi/2) (u, v, h),  u = H sin(theta) - (R - d cos phi) cos(theta),  v = d sin(phi)
    rho(phi)^2 = u^2 + v^2 = |A - G|^2 - h^2,  |A - G|^2 = (R - d)^2 + H^2 + 2 R d (1 - cos phi)

Rolling without slipping with A fixed makes the angular velocity parallel to A - G (the rigid body turns about
the axis AG through the contact). Written out in the frame turned by psi + pi/2 this gives

    dpsi/dphi   = h sin(theta) / u - cos(theta)
    dtheta/dphi = v sin(theta) / u          (identical to differentiating the tilt closed form)
    omega       = phi_dot (sin(theta) / u) (A - G)

so a leaf of the foliation is phi -> G(phi) with psi(phi) from a one-dimensional quadrature (adaptive
Gauss-Kronrod, `scipy.integrate.quad`, tolerance stated per call). rho is even in phi and the polar angle of G
about A' is odd, and the ground arc length equals the rim arc length R |dphi| (checked in the tests).

This module imports no pybullet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate

from twin.model.geometry import ConeGeometry

#: default absolute tolerance of the heading quadrature, rad
QUAD_TOL = 1e-12


def closed_form_tilt(kin: "ConeKinematics", phi, h, lib=math):
    """The tilt theta with the apex held at height h and the contact at rim angle phi: the one closed form.

    h = H cos(theta) + c sin(theta) with c = R - d cos(phi) (module docstring) is h = r cos(theta - beta) with
    r = sqrt(H^2 + c^2) and beta = atan(c / H) (H > 0, so this is atan2(c, H)); the branch the object stands on
    (its base normal tilted beyond beta, u > 0) is

        theta = atan(c / H) + acos(h / sqrt(H^2 + c^2)).

    `lib` is the module whose cos, atan, acos and sqrt are used, the same operations for every caller:
    `math` for floats (ConeKinematics.tilt), `cmath` for complex arguments (twin.model.dynamics: each operation
    is complex-analytic, so complex-step derivatives through it are exact), `numpy` for arrays (numpy >= 2 has
    atan / acos; twin.sim.model_imu). h > r has no tilt: math.acos raises ValueError, numpy gives NaN.
    """
    c = kin.R - kin.d * lib.cos(phi)
    return lib.atan(c / kin.H) + lib.acos(h / lib.sqrt(kin.H * kin.H + c * c))


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def body_rotation(psi: float, theta: float, phi: float) -> np.ndarray:
    """World-from-body rotation R = Rz(psi) Rz(pi/2) Ry(theta) Rz(phi)."""
    return rot_z(psi + math.pi / 2) @ rot_y(theta) @ rot_z(phi)


def euler_from_rotation(r: np.ndarray) -> tuple[float, float, float]:
    """(psi, theta, phi) of a world-from-body rotation, inverse of `body_rotation` for 0 < theta < pi."""
    r = np.asarray(r, dtype=float)
    n = r[:, 2]  # base normal in the world = Rz(psi') Ry(theta) e_z = Rz(psi') (sin t, 0, cos t)
    theta = math.atan2(math.hypot(n[0], n[1]), n[2])
    psi_p = math.atan2(n[1], n[0])
    m = rot_y(-theta) @ rot_z(-psi_p) @ r  # = Rz(phi)
    phi = math.atan2(m[1, 0], m[0, 0])
    psi = (psi_p - math.pi / 2 + math.pi) % (2 * math.pi) - math.pi
    return psi, theta, phi


def angular_velocity_world(psi, theta, phi, dpsi, dtheta, dphi) -> np.ndarray:
    """World angular velocity of `body_rotation` for the given Euler rates."""
    psi_p = psi + math.pi / 2
    rz = rot_z(psi_p)
    n = rz @ np.array([math.sin(theta), 0.0, math.cos(theta)])
    ey = rz @ np.array([0.0, 1.0, 0.0])
    return dpsi * np.array([0.0, 0.0, 1.0]) + dtheta * ey + dphi * n


@dataclass(frozen=True)
class Configuration:
    """The object's full configuration: Euler angles, rotation and the three named points (world frame)."""

    psi: float
    theta: float
    phi: float
    rotation: np.ndarray  # 3x3 world-from-body
    disk_centre: np.ndarray
    apex: np.ndarray
    contact: np.ndarray

    @property
    def rocking_angle(self) -> float:
        return self.phi


@dataclass(frozen=True)
class Leaf:
    """A sampled leaf: G on the floor as phi runs over `phi` (apex fixed)."""

    phi: np.ndarray  # rocking angles, rad
    psi: np.ndarray  # heading along the leaf, rad
    theta: np.ndarray  # tilt along the leaf, rad
    contact: np.ndarray  # (n, 2) contact point on the floor, world
    apex_foot: np.ndarray  # (2,) A', the apex's foot on the floor
    rho: np.ndarray  # |G - A'|
    polar: np.ndarray  # polar angle of G about A' (unwrapped), rad


class ConeKinematics:
    """Exact kinematics of the object with its apex at distance `ab` from B along the rod."""

    def __init__(self, geometry: ConeGeometry, ab: float):
        geometry.check_ab(ab)
        self.geometry = geometry
        self.ab = float(ab)
        self.R = geometry.rim_radius
        a = geometry.apex_body(ab)
        self.apex_body = a
        self.d = float(a[0])
        self.H = float(a[2])
        if self.H <= 0:
            raise ValueError("the apex must lie above the base plane (H > 0)")
        if self.d <= 0:
            raise ValueError("rod_tilt too large: the apex's foot must lie on B's side of the disk centre (d > 0)")

    # ---- closed forms -----------------------------------------------------------------------------------
    def check_height(self, h: float) -> None:
        if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
            raise ValueError(f"hee (apex height) must be a positive length, got {h!r}")
        if h >= self.ab:
            raise ValueError(f"hee = {h} m must be below AB = {self.ab} m (the apex cannot be higher than the rod reach)")

    def separation2(self, phi: float) -> float:
        """|A - G|^2 for contact at rim angle phi."""
        return (self.R - self.d) ** 2 + self.H**2 + 2 * self.R * self.d * (1 - math.cos(phi))

    def tilt(self, phi: float, h: float) -> float:
        """theta with the apex at height h and the contact at rim angle phi (closed form: `closed_form_tilt`)."""
        try:
            return closed_form_tilt(self, phi, h)
        except ValueError:  # acos(h / r) with h > r
            raise ValueError(f"apex height {h} m unreachable at rocking angle {phi} rad") from None

    def uv(self, phi: float, theta: float) -> tuple[float, float]:
        """Horizontal components of A - G in the frame turned by psi + pi/2."""
        c = self.R - self.d * math.cos(phi)
        return self.H * math.sin(theta) - c * math.cos(theta), self.d * math.sin(phi)

    def rho(self, phi: float, h: float) -> float:
        """Distance from A' to G (closed form)."""
        return math.sqrt(max(self.separation2(phi) - h * h, 0.0))

    def annulus(self, h: float) -> tuple[float, float]:
        """(inner, outer) radii of the annulus of feasible contacts about A' (G at B, G at C)."""
        self.check_height(h)
        return self.rho(0.0, h), self.rho(math.pi, h)

    def max_rocking_angle(self, h: float) -> float:
        """Largest |phi| the leaf reaches before it becomes singular (u -> 0) or hits the outer circle (pi)."""
        self.check_height(h)
        if self.uv(math.pi, self.tilt(math.pi, h))[0] > 0:
            return math.pi
        lo, hi = 0.0, math.pi
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if self.uv(mid, self.tilt(mid, h))[0] > 0:
                lo = mid
            else:
                hi = mid
        return lo

    def check_rocking_angle(self, phi0: float, h: float) -> None:
        if not (isinstance(phi0, (int, float)) and math.isfinite(phi0) and phi0 > 0):
            raise ValueError(f"rock angle (arc BX) must be a positive angle, got {phi0!r}")
        lim = self.max_rocking_angle(h)
        if phi0 >= lim:
            raise ValueError(
                f"rock angle {math.degrees(phi0):.3f} deg is past the outer circle / singular leaf limit "
                f"{math.degrees(lim):.3f} deg for AB = {self.ab} m, hee = {h} m"
            )

    def dpsi_dphi(self, phi: float, h: float) -> float:
        th = self.tilt(phi, h)
        u, _ = self.uv(phi, th)
        return h * math.sin(th) / u - math.cos(th)

    def dtheta_dphi(self, phi: float, h: float) -> float:
        th = self.tilt(phi, h)
        u, v = self.uv(phi, th)
        return v * math.sin(th) / u

    def heading_change(self, phi_a: float, phi_b: float, h: float, tol: float = QUAD_TOL) -> float:
        """psi(phi_b) - psi(phi_a) along a leaf, by adaptive Gauss-Kronrod quadrature to `tol` (absolute)."""
        if phi_a == phi_b:
            return 0.0
        val, err = integrate.quad(self.dpsi_dphi, phi_a, phi_b, args=(h,), epsabs=tol, epsrel=0.0, limit=200)
        if err > 10 * tol + 1e-15:
            raise ArithmeticError(f"heading quadrature did not reach {tol} (estimated error {err})")
        return val

    def omega_per_phidot(self, phi: float, h: float) -> np.ndarray:
        """Body-frame angular velocity per unit phi_dot with the apex fixed: (sin theta / u) (A - G)_body."""
        th = self.tilt(phi, h)
        u, _ = self.uv(phi, th)
        r_b = self.apex_body - np.array([self.R * math.cos(phi), -self.R * math.sin(phi), 0.0])
        return (math.sin(th) / u) * r_b

    # ---- configurations -------------------------------------------------------------------------------
    def contact_body(self, phi: float) -> np.ndarray:
        return np.array([self.R * math.cos(phi), -self.R * math.sin(phi), 0.0])

    def configuration(self, apex_world, psi: float, phi: float) -> Configuration:
        """Full configuration with the apex at `apex_world`, heading psi and rocking angle phi."""
        apex = np.asarray(apex_world, dtype=float).reshape(3)
        self.check_height(float(apex[2]))
        theta = self.tilt(phi, float(apex[2]))
        rot = body_rotation(psi, theta, phi)
        centre = apex - rot @ self.apex_body
        contact = centre + rot @ self.contact_body(phi)
        return Configuration(psi=psi, theta=theta, phi=phi, rotation=rot, disk_centre=centre, apex=apex, contact=contact)

    def lean_offset_angle(self, phi: float, h: float) -> float:
        """Angle of (A - G)_xy relative to the direction psi + pi/2."""
        u, v = self.uv(phi, self.tilt(phi, h))
        return math.atan2(v, u)

    def psi_for_lean(self, phi: float, h: float, lean: float) -> float:
        """Heading psi that makes the horizontal direction from G to A' equal `lean` (radians from +x)."""
        return lean - math.pi / 2 - self.lean_offset_angle(phi, h)

    def rest_configuration(self, apex_world, phi: float, heading: float) -> Configuration:
        """Configuration at rocking angle phi whose contact-to-apex horizontal direction is `heading`."""
        apex = np.asarray(apex_world, dtype=float).reshape(3)
        self.check_height(float(apex[2]))
        return self.configuration(apex, self.psi_for_lean(phi, float(apex[2]), heading), phi)

    def polar_angle(self, phi: float, psi: float, h: float) -> float:
        """Polar angle of G about A' (unwrapped: continuous in psi and phi)."""
        return psi + math.pi / 2 + math.pi + self.lean_offset_angle(phi, h)

    def contact_xy(self, apex_foot, psi: float, phi: float, h: float) -> np.ndarray:
        th = self.tilt(phi, h)
        u, v = self.uv(phi, th)
        a = psi + math.pi / 2
        c, s = math.cos(a), math.sin(a)
        return np.asarray(apex_foot, dtype=float)[:2] - np.array([c * u - s * v, s * u + c * v])

    # ---- leaves ---------------------------------------------------------------------------------------
    def leaf(self, apex_world, psi_start: float, phi_start: float, phi_end: float, n: int = 201,
             tol: float = 1e-10) -> Leaf:
        """The leaf traced by G as phi goes from phi_start to phi_end with the apex fixed at `apex_world`.

        The heading along the leaf comes from an adaptive ODE solution of dpsi/dphi (DOP853, rtol = atol = tol),
        sampled at `n` rocking angles (dense output).
        """
        apex = np.asarray(apex_world, dtype=float).reshape(3)
        h = float(apex[2])
        self.check_height(h)
        lim = self.max_rocking_angle(h)
        if max(abs(phi_start), abs(phi_end)) >= lim:
            raise ValueError(f"leaf passes the singular rocking angle {math.degrees(lim):.3f} deg")
        phis = np.linspace(phi_start, phi_end, n)
        if phi_start == phi_end:
            psis = np.full(n, psi_start)
        else:
            sol = integrate.solve_ivp(lambda p, y: [self.dpsi_dphi(p, h)], (phi_start, phi_end), [psi_start],
                                      method="DOP853", rtol=tol, atol=tol, dense_output=True)
            psis = sol.sol(phis)[0]
        thetas = np.array([self.tilt(p, h) for p in phis])
        g = np.array([self.contact_xy(apex, ps, ph, h) for ps, ph in zip(psis, phis)])
        rel = g - apex[:2]
        rho = np.hypot(rel[:, 0], rel[:, 1])
        polar = np.array([self.polar_angle(ph, ps, h) for ps, ph in zip(psis, phis)])
        return Leaf(phi=phis, psi=psis, theta=thetas, contact=g, apex_foot=apex[:2].copy(), rho=rho, polar=polar)

    # ---- the velocity field of Eq. (1) ------------------------------------------------------------------
    def phi_from_rho(self, rho: float, h: float) -> float:
        """|phi| at which the contact lies at distance rho from A' (inverse of rho(phi), on [0, pi])."""
        c = ((self.R - self.d) ** 2 + self.H**2 + 2 * self.R * self.d - rho * rho - h * h) / (2 * self.R * self.d)
        if c > 1 + 1e-12 or c < -1 - 1e-12:
            lo, hi = self.annulus(h)
            raise ValueError(f"point at radius {rho} m is outside the annulus [{lo}, {hi}] m")
        return math.acos(min(1.0, max(-1.0, c)))

    def velocity_field(self, p_rel, h: float, sense: int = +1, inward: bool = True) -> np.ndarray:
        """Unit feasible velocity v(p) = b_s x g_s / |b_s x g_s| (Eq. 1) at the floor point p (relative to A').

        `sense` +1 orients it counter-clockwise about A' (polar angle increasing), -1 clockwise. At each
        point two configurations put G there (rocking angle +|phi| and -|phi|): `inward` picks the one whose
        motion in that sense approaches the inner circle (the paper's Fig. 3(c) field); the other recedes.
        """
        p = np.asarray(p_rel, dtype=float)[:2]
        rho = float(np.hypot(*p))
        mag = self.phi_from_rho(rho, h)
        best = None
        for phi in (mag, -mag):
            th = self.tilt(phi, h)
            lean = math.atan2(-p[1], -p[0])  # direction from G to A'
            psi = self.psi_for_lean(phi, h, lean)
            rot = body_rotation(psi, th, phi)
            b = rot[:, 2]
            v = np.cross(b, np.array([0.0, 0.0, 1.0]))
            v = v[:2] / np.linalg.norm(v[:2])
            tangential = p[0] * v[1] - p[1] * v[0]  # > 0: counter-clockwise
            if tangential * sense < 0:
                v = -v
            radial = float(p @ v)
            if (radial < 0) == inward:
                best = v
        if best is None:  # on the inner circle both coincide
            best = v
        return best


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
