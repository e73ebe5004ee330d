"""Conflict points, the conflict index CI and the safety enhancement degree SED (paper eq. SED).

Vehicle footprint: two circles per vehicle, centred on its path at ``s + L/4`` and ``s - L/4``
(so they follow the lane's curvature), radius ``r = sqrt((L/4)^2 + (W/2)^2)``; together they cover
the L x W rectangle. Two vehicles are *in conflict* at a time sample when some circle of one and
some circle of the other are closer than ``r_a + r_b + margin``. For two 5 m x 2 m cars
(r = 1.60 m) and the default margin 0.5 m this is 3.70 m: cars side by side in adjacent lanes
(centres 4 m apart) are not in conflict, a car whose front bumper is within ~1.2 m of the rear of
the car ahead is. A plain centre distance test with d_safe >= 5 m would flag every pair of
neighbours in adjacent lanes, which is why it is not used.

Conflict point and CI: a *conflict point* is a (vehicle pair, predicted policy step) for which the
pair is in conflict at any sub-step sample of that policy step (sub-sampling keeps fast crossing
vehicles from passing through each other between two policy steps). CI is the number of conflict
points over the T predicted steps, of all pairs of the scene (``conflict_index``) or of the pairs
of one CAV (``pair_conflicts``, what changes with that CAV's action).
"""

from __future__ import annotations

import numpy as np

from sb3_magaddpg.safety.prediction import path_points

DEFAULT_LENGTH = 5.0
DEFAULT_WIDTH = 2.0
DEFAULT_MARGIN = 0.5


def circle_radius(length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Radius of the two covering circles of an L x W vehicle: ``sqrt((L/4)^2 + (W/2)^2)``."""
    return np.hypot(np.asarray(length, dtype=float) / 4.0, np.asarray(width, dtype=float) / 2.0)


def vehicle_circles(
    path_xy: np.ndarray, path_s: np.ndarray, s: np.ndarray, length: np.ndarray, step: float | None = None
) -> np.ndarray:
    """Centres of the two footprint circles at arc lengths ``s`` along each path.

    :param path_xy: (N, P, 2) paths
    :param path_s: (N, P) cumulative arc lengths
    :param s: (N, ...) arc lengths of the vehicle centres
    :param length: (N,) vehicle lengths [m]
    :param step: the paths' common sampling step if uniform (see ``path_points``)
    :return: (N, ..., 2, 2) centres, axis -2 = (front circle, rear circle)
    """
    s = np.asarray(s, dtype=float)
    quarter = (np.asarray(length, dtype=float) / 4.0).reshape(-1, *([1] * (s.ndim - 1)), 1)
    offsets = np.concatenate([quarter, -quarter], axis=-1)  # (N, 1.., 2)
    return path_points(path_xy, path_s, s[..., None] + offsets, step)


def _in_conflict(circ_a: np.ndarray, circ_b: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """(..., K) conflict flags from circles (..., K, 2, 2) and per-pair thresholds broadcast to (...)."""
    diff = circ_a[..., :, None, :] - circ_b[..., None, :, :]  # (..., K, 2, 2, 2)
    d2 = np.einsum("...i,...i->...", diff, diff).min(axis=(-1, -2))  # (..., K)
    return d2 < np.asarray(threshold)[..., None] ** 2


def _per_step(flags: np.ndarray, substeps: int) -> np.ndarray:
    """(..., T * substeps) sample flags -> (..., T) step flags (any sample of the step)."""
    return flags.reshape(*flags.shape[:-1], flags.shape[-1] // substeps, substeps).any(axis=-1)


def pair_conflicts(
    ego_circles: np.ndarray,
    ego_radius: float,
    other_circles: np.ndarray,
    other_radius: np.ndarray,
    substeps: int = 1,
    margin: float = DEFAULT_MARGIN,
) -> np.ndarray:
    """Conflict points between one CAV, under each of its candidate actions, and other vehicles.

    :param ego_circles: (C, K, 2, 2) the CAV's circles for C candidate actions, K = T * substeps samples
    :param ego_radius: the CAV's circle radius
    :param other_circles: (J, K, 2, 2) the other vehicles' circles
    :param other_radius: (J,) their radii
    :param substeps: samples per policy step
    :param margin: safety margin added to the sum of radii [m]
    :return: (C, J, T) bool, True where (candidate, other vehicle, step) is a conflict point
    """
    threshold = ego_radius + np.asarray(other_radius, dtype=float) + margin  # (J,)
    flags = _in_conflict(ego_circles[:, None], other_circles[None], threshold[None, :])
    return _per_step(flags, substeps)


def conflict_index(
    circles: np.ndarray,
    radius: np.ndarray,
    substeps: int = 1,
    margin: float = DEFAULT_MARGIN,
    pair_mask: np.ndarray | None = None,
) -> int:
    """CI of a whole scene: the number of (vehicle pair, predicted step) conflict points.

    :param circles: (N, K, 2, 2) every vehicle's predicted circles, K = T * substeps samples
    :param radius: (N,) circle radii
    :param substeps: samples per policy step
    :param margin: safety margin [m]
    :param pair_mask: optional (N, N) bool, the pairs to count (default: all); read above the diagonal
    :return: CI
    """
    radius = np.asarray(radius, dtype=float)
    n = radius.shape[0]
    threshold = radius[:, None] + radius[None, :] + margin
    flags = _per_step(_in_conflict(circles[:, None], circles[None, :], threshold), substeps)
    mask = np.triu(np.ones((n, n), dtype=bool), k=1)
    if pair_mask is not None:
        mask &= np.asarray(pair_mask, dtype=bool)
    return int(flags[mask].sum())


def safety_enhancement_degree(ci_action: np.ndarray, ci_candidates: np.ndarray) -> np.ndarray:
    """SED(a, a', Tra) = CI(a, Tra) - CI(a', Tra) (paper eq. SED): positive = the candidate is safer."""
    return np.asarray(ci_action) - np.asarray(ci_candidates)


def best_candidate(candidates: np.ndarray, sed: np.ndarray, policy_action: float) -> int:
    """a* = argmax SED (paper eq. action_correction), deterministic ties.

    Ties are broken by the candidate closest to the policy's action, then by the lower (more
    cautious) acceleration.

    :param candidates: (C,) candidate actions
    :param sed: (C,) their SED
    :param policy_action: the policy's action a
    :return: index of a* in ``candidates``
    """
    candidates = np.asarray(candidates, dtype=float)
    return int(np.lexsort((candidates, np.abs(candidates - policy_action), -np.asarray(sed)))[0])
