"""Conflict points, the conflict index CI and the safety enhancement degree SED (paper Algorithm 2, eq. SED).

Footprint: two circles per vehicle, centred on its route at ``s + L/4`` and ``s - L/4`` (so they follow the
lane's curvature), radius ``r = sqrt((L/4)^2 + (W/2)^2)``; together they cover the L x W rectangle. The other
vehicle's circle centres are swept along its route between them, and over every travel it may have at the
frame (an HV between its prediction and its hardest braking). Two vehicles are *in conflict* at a frame when
a circle centre of the CAV comes closer than ``r_a + r_b + margin`` to the other's swept centres: 3.70 m for
two 5 m x 2 m cars and the default 0.5 m margin, so cars side by side in adjacent lanes (centres 4 m apart)
are not, a car within ~1.2 m of the rear of the car ahead is.

A *conflict point* is a (vehicle pair, predicted decision step) with a conflict at any of that step's frames
(so two fast crossing vehicles cannot jump over each other between two decisions): :func:`separations` gives
the closest the two footprints come in each step, :func:`conflict_points` compares it with the conflict
distance. CI is the number of conflict points over the horizon.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sb3_magaddpg.safety.scene import Scene

DEFAULT_MARGIN = 0.5  # [m]


def circle_radius(length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Radius of the two covering circles of an L x W vehicle: ``sqrt((L/4)^2 + (W/2)^2)``."""
    return np.hypot(np.asarray(length, dtype=float) / 4.0, np.asarray(width, dtype=float) / 2.0)


def route_positions(scene: Scene, rows: np.ndarray, travel: np.ndarray) -> np.ndarray:
    """World positions (R, ..., 2) of the points ``travel`` (R, ...) metres along the routes of ``rows`` (R,).

    Linear between the scene's route samples; before the first and past the last sample the end segments are
    extended (:func:`_route_point`, compiled).
    """
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    travel = np.asarray(travel, dtype=float)
    flat = np.ascontiguousarray(travel.reshape(rows.size, -1))
    return _route_positions(scene.path_xy, rows, flat, float(scene.distances[0]), float(scene.ds)).reshape(
        *travel.shape, 2)


@njit(cache=True)
def _route_positions(path_xy: np.ndarray, rows: np.ndarray, travel: np.ndarray, d0: float, ds: float) -> np.ndarray:
    """:func:`_route_point` of route ``rows[r]`` at each ``travel[r, q]``: (R, Q, 2)."""
    out = np.empty((travel.shape[0], travel.shape[1], 2))
    for r in range(travel.shape[0]):
        for q in range(travel.shape[1]):
            out[r, q, 0], out[r, q, 1] = _route_point(path_xy[rows[r]], d0, ds, travel[r, q])
    return out


@njit(cache=True)
def _route_point(path: np.ndarray, d0: float, ds: float, s: float) -> tuple[float, float]:
    """The point ``s`` metres along a route sampled at ``d0 + i ds`` (linear; the end segments extended)."""
    x = (s - d0) / ds
    i = min(max(math.floor(x), 0), path.shape[0] - 2)
    f = x - i
    return (path[i, 0] + f * (path[i + 1, 0] - path[i, 0]), path[i, 1] + f * (path[i + 1, 1] - path[i, 1]))


@njit(cache=True)
def _segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from the point p to the segment ab."""
    ux, uy = bx - ax, by - ay
    length = ux * ux + uy * uy
    t = 0.0 if length == 0.0 else min(max(((px - ax) * ux + (py - ay) * uy) / length, 0.0), 1.0)
    dx, dy = px - ax - t * ux, py - ay - t * uy
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def _box_gap(x0: float, x1: float, y0: float, y1: float, u0: float, u1: float, v0: float, v1: float) -> float:
    """The distance between the boxes [x0, x1] x [y0, y1] and [u0, u1] x [v0, v1] (0 where they overlap)."""
    gap_x, gap_y = max(x0 - u1, u0 - x1, 0.0), max(y0 - v1, v0 - y1, 0.0)
    return math.sqrt(gap_x * gap_x + gap_y * gap_y)


@njit(cache=True)
def _stretch(path: np.ndarray, d0: float, ds: float, a: float, b: float) -> tuple[int, int, float, float, float,
                                                                                    float]:
    """The route samples strictly inside ``(a, b)`` (first, last) and the stretch's ends A and B."""
    samples = path.shape[0]
    first = min(max(math.floor((a - d0) / ds) + 1, 0), samples)
    last = min(max(math.ceil((b - d0) / ds) - 1, first - 1), samples - 1)
    ax, ay = _route_point(path, d0, ds, a)
    bx, by = _route_point(path, d0, ds, b)
    return first, last, ax, ay, bx, by


@njit(cache=True)
def separations(own_path: np.ndarray, own_travel: np.ndarray, own_reach: float, paths: np.ndarray,
                lower: np.ndarray, upper: np.ndarray, reach: np.ndarray, cutoff: np.ndarray, d0: float, ds: float,
                frames_per_step: int) -> np.ndarray:
    """The closest a CAV's plans come to other vehicles in each decision step: (C, M, T) [m].

    Each other vehicle m is, at frame k, anywhere between ``lower[m, k]`` and ``upper[m, k]`` metres along its
    route ``paths[m]`` (one trajectory: ``lower == upper``), so the centres of its footprint circles sweep the
    route from ``lower - reach`` to ``upper + reach``. The CAV's two circles are centred on its route at its
    travel ``+- own_reach``. The separation is the distance from the nearer of the CAV's two circle centres to
    that stretch of route, minimised over the step's frames. Where the bounding
    boxes of the CAV's circles and of the stretch over a step, or a circle centre and the stretch's box at a
    frame, are ``cutoff[m]`` or more apart, their gap (a lower bound, at least ``cutoff[m]``) stands in for the
    exact value: a separation below ``cutoff[m]`` is always exact. Compiled (numba): the inspector's hot
    loop, and its only implementation.

    :param own_path: (P, 2) the CAV's route, sampled at ``d0 + i ds`` [m]
    :param own_travel: (C, K) its travel under each of its C plans, per frame [m]
    :param own_reach: from its footprint's centre to its circles' centres (a quarter length) [m]
    :param paths: (M, P, 2) the other vehicles' routes, sampled at ``d0 + i ds`` [m]
    :param lower: (M, K) the least each has travelled at each frame [m]
    :param upper: (M, K) the most
    :param reach: (M,) from a footprint's centre to its circles' centres (a quarter length) [m]
    :param cutoff: (M,) the separations at least this large need not be exact (the largest conflict distance)
    :param frames_per_step: frames per decision step
    :return: (C, M, T), T = ceil(K / frames_per_step)
    """
    plans, frames = own_travel.shape[0], own_travel.shape[1]
    count = paths.shape[0]
    steps = (frames + frames_per_step - 1) // frames_per_step
    out = np.full((plans, count, steps), np.inf)
    own = np.empty((plans, frames, 2, 2))  # the CAV's circle centres (front, rear)
    for c in range(plans):
        for k in range(frames):
            own[c, k, 0, 0], own[c, k, 0, 1] = _route_point(own_path, d0, ds, own_travel[c, k] + own_reach)
            own[c, k, 1, 0], own[c, k, 1, 1] = _route_point(own_path, d0, ds, own_travel[c, k] - own_reach)
    box = np.full((steps, 4), np.inf)  # the CAV's circles per step: -x_min, x_max, -y_min, y_max
    box[:, 0] = box[:, 1] = box[:, 2] = box[:, 3] = -np.inf
    for k in range(frames):
        step = k // frames_per_step
        for c in range(plans):
            for p in range(2):
                x, y = own[c, k, p, 0], own[c, k, p, 1]
                box[step, 0], box[step, 1] = max(box[step, 0], -x), max(box[step, 1], x)
                box[step, 2], box[step, 3] = max(box[step, 2], -y), max(box[step, 3], y)
    frame_box = np.empty((frames, 4))  # the stretch's box at each frame: x_min, x_max, y_min, y_max
    for m in range(count):
        for step in range(steps):
            start, end = step * frames_per_step, min((step + 1) * frames_per_step, frames)
            for k in range(start, end):
                first, last, ax, ay, bx, by = _stretch(paths[m], d0, ds, lower[m, k] - reach[m],
                                                       upper[m, k] + reach[m])
                x0, x1, y0, y1 = min(ax, bx), max(ax, bx), min(ay, by), max(ay, by)
                for i in range(first, last + 1):
                    x0, x1 = min(x0, paths[m, i, 0]), max(x1, paths[m, i, 0])
                    y0, y1 = min(y0, paths[m, i, 1]), max(y1, paths[m, i, 1])
                frame_box[k, 0], frame_box[k, 1], frame_box[k, 2], frame_box[k, 3] = x0, x1, y0, y1
            x0, x1 = frame_box[start:end, 0].min(), frame_box[start:end, 1].max()  # the stretch's box over the step
            y0, y1 = frame_box[start:end, 2].min(), frame_box[start:end, 3].max()
            gap = _box_gap(x0, x1, y0, y1, -box[step, 0], box[step, 1], -box[step, 2], box[step, 3])
            if gap >= cutoff[m]:
                out[:, m, step] = gap
                continue
            for k in range(start, end):
                first, last, ax, ay, bx, by = _stretch(paths[m], d0, ds, lower[m, k] - reach[m],
                                                       upper[m, k] + reach[m])
                for c in range(plans):
                    for p in range(2):
                        px, py = own[c, k, p, 0], own[c, k, p, 1]
                        d = _box_gap(frame_box[k, 0], frame_box[k, 1], frame_box[k, 2], frame_box[k, 3], px, px,
                                     py, py)
                        if d < cutoff[m]:  # else the gap to the stretch's box stands in (a lower bound)
                            qx, qy = ax, ay
                            d = math.inf
                            for i in range(first, last + 1):
                                d = min(d, _segment_distance(px, py, qx, qy, paths[m, i, 0], paths[m, i, 1]))
                                qx, qy = paths[m, i, 0], paths[m, i, 1]
                            d = min(d, _segment_distance(px, py, qx, qy, bx, by))
                        if d < out[c, m, step]:
                            out[c, m, step] = d
    return out


def conflict_points(separation: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """Conflict points (C, M, T) from :func:`separations`: the steps a pair comes closer than its ``threshold`` (M,)."""
    return separation < np.asarray(threshold)[None, :, None]


def safety_enhancement_degree(ci_action: np.ndarray, ci_candidates: np.ndarray) -> np.ndarray:
    """SED(a, a', Tra) = CI(a, Tra) - CI(a', Tra) (paper eq. SED): positive = the candidate is safer."""
    return np.asarray(ci_action) - np.asarray(ci_candidates)


def best_candidate(candidates: np.ndarray, sed: np.ndarray, policy_action: float) -> int:
    """a* = argmax SED (paper eq. action_correction), deterministic ties.

    Ties are broken by the candidate closest to the policy's action, then by the lower (more cautious)
    acceleration.

    :param candidates: (C,) candidate actions
    :param sed: (C,) their SED
    :param policy_action: the policy's action a
    :return: index of a* in ``candidates``
    """
    candidates = np.asarray(candidates, dtype=float)
    return int(np.lexsort((candidates, np.abs(candidates - policy_action), -np.asarray(sed)))[0])


__all__ = ["DEFAULT_MARGIN", "best_candidate", "circle_radius", "conflict_points", "route_positions",
           "safety_enhancement_degree", "separations"]
