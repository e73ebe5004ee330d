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
        lane.__dict__["_scalar_frame"] = frame
    return frame


def wrap_to_pi(angle: float) -> float:
    """``highway_env.utils.wrap_to_pi`` on a float."""
    return ((angle + math.pi) % (2 * math.pi)) - math.pi


def local_xy(lane: AbstractLane, x: float, y: float) -> tuple[float, float]:
    """``lane.local_coordinates((x, y))`` as two floats."""
    f = lane_frame(lane)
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


def heading_at(lane: AbstractLane, s: float) -> float:
    """``lane.heading_at(s)`` as a float."""
    f = lane_frame(lane)
    if f[0] == _STRAIGHT:
        return f[5]
    if f[0] == _CIRCULAR:
        return f[4] * s / f[3] + f[5] + math.pi / 2 * f[4]
    return float(lane.heading_at(s))


def distance_with_heading(lane: AbstractLane, x: float, y: float, heading: float) -> float:
    """``lane.distance_with_heading((x, y), heading)`` (heading weight 1) as a float."""
    f = lane_frame(lane)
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
        return float(lane.distance_with_heading(np.array([x, y]), heading))
    length = f[6]
    return abs(r) + max(s - length, 0.0) + max(-s, 0.0) + abs(wrap_to_pi(heading - lane_heading))
