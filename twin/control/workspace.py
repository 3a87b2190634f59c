"""Is a walk reachable? Checked before any motion.

The walk's apex foot A' goes from the start along a line (the heading, or towards the goal) and swings sideways
by up to `swing` on either side (the zigzag: about 3 cm a side at Table I row 1, more while the regulator pumps);
every apex position on that band, at the gait's height, with the tool in its start orientation (the controller
keeps it, apart from the steering turns), must have an IK solution with tool0 within `reach` of the shoulder.
The controller checks each relocation again before it makes it (twin.control.controller).

The object must also keep clear of what the arm stands on (Workcell.pedestal_half_size: a box from the floor up,
centred under the base): its rim, a circle of radius R about the disk centre (twin.model.kinematics), sweeps the
floor a rim radius or more behind the apex foot, and in the twin a long walk's rim ran into the pedestal's corner
at the end of its way. `pedestal_clearance` is the object's (rim and rod) nearest approach to that box over a swing (the model's
configurations, exactly), which the controller checks at every zero and the pre-motion check
along the predicted walk.
"""
from __future__ import annotations

import math

import numpy as np

from twin.control.config import Workcell
from twin.model import ur10, ur10_fast


def _tool_for_apex(tool_start: np.ndarray, tcp: np.ndarray, apex_base: np.ndarray) -> np.ndarray:
    t = tool_start.copy()
    t[:3, 3] = apex_base - t[:3, :3] @ tcp
    return t


def expected_path(start_xy, heading: float, length: float, turn_per_pair: float = 0.0, pair_length: float = 0.03,
                  spacing: float = 0.02) -> np.ndarray:
    """The mean path of A' (no zigzag): straight along `heading`, or turning by `turn_per_pair` every
    `pair_length` of travel; points every `spacing` m, (n, 2)."""
    n = max(1, int(math.ceil(length / spacing)))
    pts = [np.asarray(start_xy, dtype=float)[:2]]
    h = heading
    for k in range(n):
        h += turn_per_pair * spacing / pair_length if pair_length > 0 else 0.0
        pts.append(pts[-1] + spacing * np.array([math.cos(h), math.sin(h)]))
    return np.array(pts)


def first_unreachable(workcell: Workcell, tool_start: np.ndarray, q_start, apex_start_world, path_xy, *,
                      swing: float = 0.08) -> tuple[float, np.ndarray, str] | None:
    """(distance along the path, the apex (world), why) of the first unreachable point, or None.

    `tool_start`: tool0 in the base frame at the start; `q_start`: the arm's joints there; `path_xy`: A' along
    the walk (world, (n, 2); a point or a goal is a path of one segment from the start)."""
    params = ur10.UR10 if workcell.arm == "ur10" else ur10.UR10E
    t_bw = np.linalg.inv(workcell.world_from_base())
    tcp = np.asarray(workcell.tcp_offset, dtype=float)
    a0 = np.asarray(apex_start_world, dtype=float)
    path = np.asarray(path_xy, dtype=float).reshape(-1, 2)
    if len(path) == 1:
        end = path[0]
        n = max(1, int(math.ceil(float(np.linalg.norm(end - a0[:2])) / 0.02)))
        path = a0[:2] + np.linspace(0.0, 1.0, n + 1)[:, None] * (end - a0[:2])
    shoulder = np.array([0.0, 0.0, params.d1])
    q = np.asarray(q_start, dtype=float)
    s = 0.0
    for k in range(len(path)):
        if k:
            s += float(np.linalg.norm(path[k] - path[k - 1]))
        d = path[min(k + 1, len(path) - 1)] - path[max(k - 1, 0)]
        u = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else np.array([1.0, 0.0])
        side = np.array([-u[1], u[0]])
        for off in (0.0, swing, -swing):
            xy = path[k] + off * side
            aw = np.array([xy[0], xy[1], a0[2]])
            ab = t_bw[:3, :3] @ aw + t_bw[:3, 3]
            tool = _tool_for_apex(tool_start, tcp, ab)
            dist = float(np.linalg.norm(tool[:3, 3] - shoulder))
            if dist > workcell.reach:
                return s, aw, f"tool0 {dist:.2f} m from the shoulder (reach {workcell.reach} m)"
            try:
                qn = ur10_fast.ik_nearest(tool, q, params)
            except ValueError:
                return s, aw, "no IK solution"
            if off == 0.0:
                q = qn
    return None


#: rim points sampled round the circle (a 0.35 m rim: 31 mm apart, the sagitta between two 0.3 mm)
RIM_SAMPLES = 72


def rim_points(conf, rim_radius: float, n: int = RIM_SAMPLES) -> np.ndarray:
    """(n, 3) world points on the rim circle of a configuration (twin.model.kinematics.Configuration: the base
    circle of radius R about the disk centre, in the body's x-y plane)."""
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    body = np.stack([rim_radius * np.cos(a), rim_radius * np.sin(a), np.zeros(n)], axis=1)
    return body @ np.asarray(conf.rotation).T + np.asarray(conf.disk_centre)


def _segment_distances(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m, n) distances from points pts (m, 2) to the segments a[j] -> b[j] ((n, 2) each)."""
    d = b - a
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    rel = pts[:, None, :] - a[None, :, :]
    u = np.clip(np.einsum("mnj,nj->mn", rel, d) / dd, 0.0, 1.0)
    return np.linalg.norm(rel - u[..., None] * d[None, :, :], axis=2)


def _crossings(a, b, c, d) -> bool:
    """Does any segment a[i] -> b[i] cross any segment c[j] -> d[j] (2D, proper or touching)?"""
    def orient(p, q, r):  # sign of the turn p -> q -> r, broadcast to (i, j)
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    A, B, C, D = a[:, None, :], b[:, None, :], c[None, :, :], d[None, :, :]
    o1, o2 = orient(A, B, C), orient(A, B, D)
    o3, o4 = orient(C, D, A), orient(C, D, B)
    return bool(np.any((o1 * o2 <= 0) & (o3 * o4 <= 0) & ~((o1 == 0) & (o2 == 0))))


def box_distance(points, workcell: Workcell, *, closed: bool = True) -> float:
    """The horizontal distance between the pedestal box (Workcell.pedestal_half_size about the base's x-y, from
    the floor up to the base) and a flat shape: the convex region whose boundary is `points` ((n, 3), in order
    round it: world x, y and the height above the floor; the rim's disk), or with closed=False the polyline
    through them (the rod). Negative: they overlap, by about that much (0 where only edges cross). The box stands
    from the floor up, above any part of the object checked here, so this is the 3D distance too. inf without a
    pedestal or with the whole shape above the box."""
    hs = workcell.pedestal_half_size
    if hs is None:
        return math.inf
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    bx, by, bz = workcell.base_position
    if not np.any(pts[:, 2] < bz - workcell.floor_height):
        return math.inf
    xy = pts[:, :2] - np.array([bx, by])
    hx, hy = hs
    ex, ey = np.abs(xy[:, 0]) - hx, np.abs(xy[:, 1]) - hy  # > 0: outside the box along x / y
    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    a, b = (xy, np.roll(xy, -1, axis=0)) if closed else (xy[:-1], xy[1:])  # the shape's edges
    to_edges = _segment_distances(corners, a, b).min(axis=1)  # each corner's distance to the shape's boundary
    outside = np.hypot(np.maximum(ex, 0.0), np.maximum(ey, 0.0))  # the shape's points to the box
    if float(np.max(xy[:, 0])) < -hx or float(np.min(xy[:, 0])) > hx or float(np.max(xy[:, 1])) < -hy or \
            float(np.min(xy[:, 1])) > hy:  # the shape's bounding box clear of the box: they cannot overlap
        return float(min(outside.min(), to_edges.min()))
    corner_in = np.zeros(4, dtype=bool)
    if closed and len(xy) >= 3:  # a corner inside the convex shape: on the inner side of every edge
        cross = (b[:, 0] - a[:, 0])[None, :] * (corners[:, 1:2] - a[:, 1][None, :]) - \
            (b[:, 1] - a[:, 1])[None, :] * (corners[:, 0:1] - a[:, 0][None, :])
        corner_in = np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)
    point_in = (ex <= 0) & (ey <= 0)
    if point_in.any() or corner_in.any():
        depth_pts = -np.maximum(ex, ey)[point_in]  # how far inside the box the shape's boundary points are
        depth = max(float(depth_pts.max()) if depth_pts.size else 0.0,
                    float(to_edges[corner_in].max()) if corner_in.any() else 0.0)
        return -depth
    if _crossings(a, b, corners, np.roll(corners, -1, axis=0)):
        return 0.0  # edges cross with no vertex inside (a thin overlap)
    return float(min(outside.min(), to_edges.min()))


def _segment_box_distance(b, u, s0: float, s1: float, centre_xy, half, top: float) -> float:
    """The exact 3D distance from the segment b + s u, s in [s0, s1], to the box |x - cx| <= hx, |y - cy| <= hy,
    z <= top. The squared distance is a sum of squared hinges, one per axis, linear in s between their kinks: on
    each piece between the kinks it is a quadratic, minimised in closed form and clipped to the piece."""
    b = [float(v) for v in b]
    u = [float(v) for v in u]
    cx, cy = (float(v) for v in centre_xy)
    hx, hy = (float(v) for v in half)
    # each axis' hinge: (offset of b from the slab's near face side, direction, half width); z is one-sided
    axes = ((b[0] - cx, u[0], hx), (b[1] - cy, u[1], hy))
    kinks = [s0, s1]
    for q, v, h in axes:
        if v != 0.0:
            kinks += [(h - q) / v, (-h - q) / v]
    if u[2] != 0.0:
        kinks.append((top - b[2]) / u[2])
    kinks = sorted(k for k in kinks if s0 <= k <= s1)

    def terms(s):  # the active hinges at s as (alpha, beta): the hinge is alpha + beta s there
        out = []
        for q, v, h in axes:
            w = q + s * v
            if w > h:
                out.append((q - h, v))
            elif w < -h:
                out.append((-q - h, -v))
        if b[2] + s * u[2] > top:
            out.append((b[2] - top, u[2]))
        return out

    best = math.inf
    for lo, hi in zip(kinks[:-1], kinks[1:]):
        act = terms(0.5 * (lo + hi))
        den = sum(be * be for _, be in act)
        s = lo if den == 0.0 else min(max(-sum(al * be for al, be in act) / den, lo), hi)
        best = min(best, sum((al + be * s) ** 2 for al, be in act))
    return math.sqrt(best)  # (s0 and s1 are kinks: a zero-length segment is one piece of no length)


def object_distance(conf, geometry, workcell: Workcell, n: int = RIM_SAMPLES) -> float:
    """A lower bound on the object's distance from the pedestal box at a configuration
    (twin.model.kinematics.Configuration; its z the height above the floor): the distance of the convex hull of
    the rim and the rod from B up to the box's top, less the thicker of the rod and the rim tube. The object's
    other parts (the twin's two supports from the rim to the rod, twin/sim/object_urdf.py) lie inside that hull;
    so does the disk. Exact where the rim or the rod is nearest (the rim's 72 chords stand up to 0.3 mm inside it:
    their sagitta); under by at most the hull's thin wedges between the rod and the rim."""
    if workcell.pedestal_half_size is None:
        return math.inf
    from scipy.spatial import ConvexHull

    rot, centre = np.asarray(conf.rotation), np.asarray(conf.disk_centre)
    rim = rim_points(conf, geometry.rim_radius, n)
    b = centre + rot @ geometry.b_body
    u = rot @ geometry.rod_direction
    top = workcell.base_position[2] - workcell.floor_height
    length = geometry.rod_length
    if u[2] > 1e-9:
        length = min(length, max((top - b[2]) / u[2], 0.0))
    rod = b + np.linspace(0.0, length, 9)[:, None] * u
    pts = np.vstack([rim, rod])
    hull = ConvexHull(pts[:, :2]).vertices  # counter-clockwise
    thick = 0.5 * max(geometry.rim_tube_diameter, geometry.rod_diameter)
    d = box_distance(pts[hull], workcell) - thick
    if length < geometry.rod_length:  # the rod above the box's top: its points' 3D distance to the box
        hx, hy = workcell.pedestal_half_size
        bx, by = workcell.base_position[:2]
        d = min(d, _segment_box_distance(b, u, length, geometry.rod_length, (bx, by), (hx, hy), top)
                - 0.5 * geometry.rod_diameter)
    return d


def pedestal_clearance(kin, workcell: Workcell, apex_w, psi: float, phi_from: float, phi_to: float, *,
                       n_phi: int = 9) -> float:
    """The object's nearest approach to the pedestal box (object_distance) while it rolls with its apex held at
    `apex_w` (world x, y; z the apex height above the floor) from rocking angle phi_from (heading psi there) to
    phi_to: n_phi configurations along the leaf (psi from the rolling kinematics, ConeKinematics.heading_change)."""
    if workcell.pedestal_half_size is None:
        return math.inf
    apex = np.asarray(apex_w, dtype=float).reshape(3)
    h = float(apex[2])
    best = math.inf
    for phi in np.linspace(phi_from, phi_to, n_phi):
        psi_k = psi + kin.heading_change(phi_from, float(phi), h)
        best = min(best, object_distance(kin.configuration(apex, psi_k, float(phi)), kin.geometry, workcell))
    return best


__all__ = ["RIM_SAMPLES", "box_distance", "expected_path", "first_unreachable", "object_distance", "pedestal_clearance",
           "rim_points"]
