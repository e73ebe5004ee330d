"""Conflict points, the conflict index CI and the safety enhancement degree SED (paper Algorithm 2, eq. SED).

Footprint: two circles per vehicle, centred on its route at ``s + L/4`` and ``s - L/4`` (so they follow the
lane's curvature), radius ``r = sqrt((L/4)^2 + (W/2)^2)``; together they cover the L x W rectangle. Two
vehicles are *in conflict* at a frame when a circle of one and a circle of the other are closer than
``r_a + r_b + margin``: 3.70 m for two 5 m x 2 m cars and the default 0.5 m margin, so cars side by side in
adjacent lanes (centres 4 m apart) are not, a car within ~1.2 m of the rear of the car ahead is.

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
    extended.
    """
    rows = np.asarray(rows, dtype=int)
    travel = np.asarray(travel, dtype=float)
    index = (travel - scene.distances[0]) / scene.ds
    lower = np.clip(np.floor(index).astype(int), 0, scene.distances.size - 2)
    frac = (index - lower)[..., None]
    path = scene.path_xy[rows]  # (R, P, 2)
    flat = lower.reshape(rows.size, math.prod(lower.shape[1:]))
    r = np.arange(rows.size)[:, None]
    start, end = path[r, flat].reshape(*lower.shape, 2), path[r, flat + 1].reshape(*lower.shape, 2)
    return start + frac * (end - start)


def footprint_circles(scene: Scene, rows: np.ndarray, travel: np.ndarray) -> np.ndarray:
    """Centres (R, ..., 2, 2) of the two footprint circles (front, rear) of ``rows`` at ``travel`` (R, ...) metres."""
    travel = np.asarray(travel, dtype=float)
    quarter = (scene.length[rows] / 4.0).reshape(-1, *([1] * (travel.ndim - 1)))
    return np.stack([route_positions(scene, rows, travel + quarter), route_positions(scene, rows, travel - quarter)],
                    axis=-2)


@njit(cache=True)
def separations(own: np.ndarray, others: np.ndarray, frames_per_step: int) -> np.ndarray:
    """The closest two footprints come in each decision step: (C, M, T) [m], a CAV's plans against other vehicles.

    The distance between the nearest circle of each, minimised over the step's frames. Compiled (numba): the
    inspector's hot loop, and its only implementation.

    :param own: (C, K, 2, 2) the CAV's footprint circles (front, rear) under each of its C plans, per frame
    :param others: (M, K, 2, 2) the other vehicles' circles over the same K frames
    :param frames_per_step: frames per decision step
    :return: (C, M, T), T = ceil(K / frames_per_step)
    """
    plans, frames = own.shape[0], own.shape[1]
    count = others.shape[0]
    steps = (frames + frames_per_step - 1) // frames_per_step
    out = np.full((plans, count, steps), np.inf)
    for c in range(plans):
        for m in range(count):
            for k in range(frames):
                step = k // frames_per_step
                for p in range(2):
                    for q in range(2):
                        dx = own[c, k, p, 0] - others[m, k, q, 0]
                        dy = own[c, k, p, 1] - others[m, k, q, 1]
                        d = math.sqrt(dx * dx + dy * dy)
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


__all__ = ["DEFAULT_MARGIN", "best_candidate", "circle_radius", "conflict_points", "footprint_circles",
           "route_positions", "safety_enhancement_degree", "separations"]
