"""Array versions of highway-env's lane geometry (StraightLane and CircularLane).

highway-env's lanes convert one point at a time; these functions take arrays of longitudinal
coordinates or of world positions and give the same numbers as the lane's own methods.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, StraightLane


def lane_positions(lane: AbstractLane, s: np.ndarray, lateral: float = 0.0) -> np.ndarray:
    """World positions (K, 2) of the points at longitudinal coordinates ``s`` (K,) on ``lane``."""
    s = np.asarray(s, dtype=float)
    if isinstance(lane, StraightLane):
        return lane.start + s[:, None] * lane.direction + lateral * lane.direction_lateral
    if isinstance(lane, CircularLane):
        phi = lane.direction * s / lane.radius + lane.start_phase
        radius = lane.radius - lateral * lane.direction
        return lane.center + radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    return np.array([lane.position(x, lateral) for x in s]).reshape(-1, 2)


def lane_headings(lane: AbstractLane, s: np.ndarray) -> np.ndarray:
    """Lane headings (K,) at longitudinal coordinates ``s`` (K,)."""
    s = np.asarray(s, dtype=float)
    if isinstance(lane, StraightLane):
        return np.full(s.shape, lane.heading, dtype=float)
    if isinstance(lane, CircularLane):
        return lane.direction * s / lane.radius + lane.start_phase + np.pi / 2 * lane.direction
    return np.array([lane.heading_at(x) for x in s], dtype=float)


def lane_local_coordinates(lane: AbstractLane, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Longitudinal and lateral coordinates, each (N,), of world positions (N, 2) on ``lane``."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    if isinstance(lane, StraightLane):
        delta = positions - lane.start
        return delta @ lane.direction, delta @ lane.direction_lateral
    if isinstance(lane, CircularLane):
        delta = positions - lane.center
        phi = np.arctan2(delta[:, 1], delta[:, 0])
        phi = lane.start_phase + ((phi - lane.start_phase + np.pi) % (2 * np.pi) - np.pi)
        r = np.hypot(delta[:, 0], delta[:, 1])
        return lane.direction * (phi - lane.start_phase) * lane.radius, lane.direction * (lane.radius - r)
    coords = np.array([lane.local_coordinates(p) for p in positions]).reshape(-1, 2)
    return coords[:, 0], coords[:, 1]


def on_lane_mask(lane: AbstractLane, s: np.ndarray, lateral: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """``lane.on_lane`` for arrays of local coordinates (constant-width lanes)."""
    return (np.abs(lateral) <= lane.width / 2 + margin) & (s >= -lane.VEHICLE_LENGTH) & (
        s < lane.length + lane.VEHICLE_LENGTH
    )


def polygons(positions: np.ndarray, headings: np.ndarray, length: float, width: float) -> np.ndarray:
    """Corner points (N, 4, 2) of rectangles centred at ``positions`` (N, 2) with ``headings`` (N,)."""
    local = np.array([[-length, -width], [-length, width], [length, width], [length, -width]]) / 2
    c, s = np.cos(headings), np.sin(headings)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2)
    return np.einsum("nij,kj->nki", rot, local) + positions[:, None, :]


def rectangles_intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test between pairs of convex quadrilaterals ``a`` and ``b``, each (P, 4, 2)."""
    hit = np.ones(a.shape[0], dtype=bool)
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=1) - poly
        axes = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)  # (P, 4, 2) edge normals
        proj_a = np.einsum("pkd,pjd->pkj", axes, a)
        proj_b = np.einsum("pkd,pjd->pkj", axes, b)
        separated = (proj_a.max(-1) < proj_b.min(-1)) | (proj_b.max(-1) < proj_a.min(-1))
        hit &= ~separated.any(-1)
    return hit


# -- scalar fast paths: one point, plain floats (numpy's per-call overhead dominates for 2-vectors) -------
_STRAIGHT, _CIRCULAR, _OTHER = 0, 1, 2


def lane_frame(lane: AbstractLane) -> tuple:
    """The lane's geometry as plain floats, cached on the lane (lanes are immutable once built)."""
    frame = lane.__dict__.get("_scalar_frame")
    if frame is None:
        if isinstance(lane, StraightLane):
            frame = (_STRAIGHT, float(lane.start[0]), float(lane.start[1]), float(lane.direction[0]),
                     float(lane.direction[1]), float(lane.heading), float(lane.length))
        elif isinstance(lane, CircularLane):
            frame = (_CIRCULAR, float(lane.center[0]), float(lane.center[1]), float(lane.radius),
                     float(lane.direction), float(lane.start_phase), float(lane.length))
        else:
            frame = (_OTHER,)
        lane._scalar_frame = frame
    return frame


def on_lane_bounds(lane: AbstractLane, margin: float = 1.0) -> tuple[float, float, float, float]:
    """An axis-aligned box (x_min, y_min, x_max, y_max) holding every point ``lane.on_lane(margin=margin)`` accepts.

    The centre line sampled every metre, grown by the half width plus ``margin`` and by one vehicle length (the
    lane counts that far beyond either end). Cached on the lane.
    """
    key = ("_on_lane_bounds", margin)
    bounds = lane.__dict__.get(key)
    if bounds is None:
        s = np.linspace(0.0, lane.length, max(2, math.ceil(lane.length) + 1))
        points = np.array([lane.position(x, 0.0) for x in s])
        grow = lane.width / 2 + margin + lane.VEHICLE_LENGTH + 0.5  # + half a sample's chord on arcs
        bounds = (float(points[:, 0].min() - grow), float(points[:, 1].min() - grow),
                  float(points[:, 0].max() + grow), float(points[:, 1].max() + grow))
        lane.__dict__[key] = bounds
    return bounds


def wrap_to_pi(angle: float) -> float:
    """``highway_env.utils.wrap_to_pi`` on a float."""
    return ((angle + math.pi) % (2 * math.pi)) - math.pi


def local_xy(lane: AbstractLane, x: float, y: float) -> tuple[float, float]:
    """``lane.local_coordinates((x, y))`` as two floats."""
    f = getattr(lane, "_scalar_frame", None) or lane_frame(lane)
    if f[0] == _STRAIGHT:
        dx, dy = x - f[1], y - f[2]
        return dx * f[3] + dy * f[4], dx * -f[4] + dy * f[3]
    if f[0] == _CIRCULAR:
        dx, dy = x - f[1], y - f[2]
        phi = math.atan2(dy, dx)
        phi = f[5] + wrap_to_pi(phi - f[5])
        r = math.sqrt(dx * dx + dy * dy)
        return f[4] * (phi - f[5]) * f[3], f[4] * (f[3] - r)
    s, r = lane.local_coordinates(np.array([x, y]))
    return float(s), float(r)


def local_xy_many(lane: AbstractLane, points: list[list[float]]) -> list[tuple[float, float]]:
    """``local_xy`` for a list of points (the same floats, one loop)."""
    f = getattr(lane, "_scalar_frame", None) or lane_frame(lane)
    if f[0] == _STRAIGHT:
        x0, y0, ux, uy = f[1], f[2], f[3], f[4]
        return [((x - x0) * ux + (y - y0) * uy, (x - x0) * -uy + (y - y0) * ux) for x, y in points]
    return [local_xy(lane, x, y) for x, y in points]


def heading_at(lane: AbstractLane, s: float) -> float:
    """``lane.heading_at(s)`` as a float."""
    f = getattr(lane, "_scalar_frame", None) or lane_frame(lane)
    if f[0] == _STRAIGHT:
        return f[5]
    if f[0] == _CIRCULAR:
        return f[4] * s / f[3] + f[5] + math.pi / 2 * f[4]
    return float(lane.heading_at(s))


def lane_fit(lane: AbstractLane, x: float, y: float, heading: float) -> tuple[float, float]:
    """``lane.distance_with_heading((x, y), heading)`` (heading weight 1) and the longitudinal coordinate s.

    s is ``local_xy(lane, x, y)[0]`` (the same floats): the current lane's choice yields it for free.
    """
    f = getattr(lane, "_scalar_frame", None) or lane_frame(lane)
    if f[0] == _STRAIGHT:
        dx, dy = x - f[1], y - f[2]
        s, r = dx * f[3] + dy * f[4], dx * -f[4] + dy * f[3]
        lane_heading = f[5]
    elif f[0] == _CIRCULAR:
        dx, dy = x - f[1], y - f[2]
        phi = f[5] + wrap_to_pi(math.atan2(dy, dx) - f[5])
        s, r = f[4] * (phi - f[5]) * f[3], f[4] * (f[3] - math.sqrt(dx * dx + dy * dy))
        lane_heading = f[4] * s / f[3] + f[5] + math.pi / 2 * f[4]
    else:
        point = np.array([x, y])
        return float(lane.distance_with_heading(point, heading)), float(lane.local_coordinates(point)[0])
    length = f[6]
    return abs(r) + max(s - length, 0.0) + max(-s, 0.0) + abs(wrap_to_pi(heading - lane_heading)), s


def distance_with_heading(lane: AbstractLane, x: float, y: float, heading: float) -> float:
    """``lane.distance_with_heading((x, y), heading)`` (heading weight 1) as a float."""
    return lane_fit(lane, x, y, heading)[0]


def point_at(lane: AbstractLane, s: float) -> tuple[float, float, float]:
    """``lane.position(s, 0)`` and ``lane.heading_at(s)`` as three floats."""
    f = getattr(lane, "_scalar_frame", None) or lane_frame(lane)
    if f[0] == _STRAIGHT:
        return f[1] + s * f[3], f[2] + s * f[4], f[5]
    if f[0] == _CIRCULAR:
        phi = f[4] * s / f[3] + f[5]
        return f[1] + f[3] * math.cos(phi), f[2] + f[3] * math.sin(phi), phi + math.pi / 2 * f[4]
    x, y = lane.position(s, 0.0)
    return float(x), float(y), float(lane.heading_at(s))


def rectangle_corners(x: float, y: float, heading: float, length: float, width: float) -> list[tuple[float, float]]:
    """The corners of ``RoadObject.polygon()`` (same order, without the closing repeat) as floats."""
    c, s = math.cos(heading), math.sin(heading)
    half_l, half_w = length / 2, width / 2
    return [(c * lx - s * ly + x, s * lx + c * ly + y)
            for lx, ly in ((-half_l, -half_w), (-half_l, half_w), (half_l, half_w), (half_l, -half_w))]


def _project(polygon: list[tuple[float, float]], nx: float, ny: float) -> tuple[float, float]:
    values = [px * nx + py * ny for px, py in polygon]
    return min(values), max(values)


def _interval_distance(min_a: float, max_a: float, min_b: float, max_b: float) -> float:
    return min_b - max_a if min_a < min_b else min_a - max_b


def polygons_intersecting(a: list[tuple[float, float]], b: list[tuple[float, float]],
                          displacement_a: tuple[float, float], displacement_b: tuple[float, float],
                          ) -> tuple[bool, bool, np.ndarray | None]:
    """``highway_env.utils.are_polygons_intersecting`` (separating axes, with displacement) on float corners."""
    intersecting = will_intersect = True
    min_distance = math.inf
    axis_x = axis_y = 0.0
    dvx, dvy = displacement_a[0] - displacement_b[0], displacement_a[1] - displacement_b[1]
    centre_dx = sum(p[0] for p in a) / 4 - sum(p[0] for p in b) / 4
    centre_dy = sum(p[1] for p in a) / 4 - sum(p[1] for p in b) / 4
    for polygon in (a, b):
        for k in range(4):
            (x1, y1), (x2, y2) = polygon[k], polygon[(k + 1) % 4]
            nx, ny = -y2 + y1, x2 - x1
            norm = math.sqrt(nx * nx + ny * ny)
            nx, ny = nx / norm, ny / norm
            min_a, max_a = _project(a, nx, ny)
            min_b, max_b = _project(b, nx, ny)
            if _interval_distance(min_a, max_a, min_b, max_b) > 0:
                intersecting = False
            velocity_projection = nx * dvx + ny * dvy
            if velocity_projection < 0:
                min_a += velocity_projection
            else:
                max_a += velocity_projection
            distance = _interval_distance(min_a, max_a, min_b, max_b)
            if distance > 0:
                will_intersect = False
            if not intersecting and not will_intersect:
                break
            if abs(distance) < min_distance:
                min_distance = abs(distance)
                sign = 1.0 if centre_dx * nx + centre_dy * ny > 0 else -1.0
                axis_x, axis_y = sign * nx, sign * ny
    translation = np.array([min_distance * axis_x, min_distance * axis_y]) if will_intersect else None
    return intersecting, will_intersect, translation


def rotated_rectangles_overlap(centres_a: np.ndarray, headings_a: np.ndarray, centres_b: np.ndarray,
                               headings_b: np.ndarray, length: float, width: float) -> np.ndarray:
    """Separating-axis test between pairs of ``length`` x ``width`` rectangles, (P, 2) centres, (P,) headings.

    The same test as :func:`rectangles_intersect` on the rectangles' corners, written with the four
    edge directions directly: separated when, on one of them, the centre distance exceeds the sum of the
    two half-extents (touching counts as overlapping).
    """
    dx, dy = centres_b[:, 0] - centres_a[:, 0], centres_b[:, 1] - centres_a[:, 1]
    relative = headings_b - headings_a
    c, s = np.abs(np.cos(relative)), np.abs(np.sin(relative))
    half_l, half_w = length / 2, width / 2
    along, across = half_l * c + half_w * s, half_l * s + half_w * c  # other rectangle's half-extents
    overlap = np.ones(dx.shape, dtype=bool)
    for heading in (headings_a, headings_b):
        ux, uy = np.cos(heading), np.sin(heading)
        overlap &= np.abs(dx * ux + dy * uy) <= half_l + along
        overlap &= np.abs(-dx * uy + dy * ux) <= half_w + across
    return overlap
