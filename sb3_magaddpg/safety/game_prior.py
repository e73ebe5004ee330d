"""Hierarchical (level-k) game prior from the CAVs' attention (paper Algorithm 1), pure numpy.

Array contract (N_cav CAVs, M observation rows per CAV, row 0 = the ego itself):

- ``attention (N_cav, M)``: CAV i's attention weight At_ij on its observation row j, already
  averaged over the heads (SPEC: the paper's sum over heads would not sum to 1).
- ``row_ids (N_cav, M)`` int: the identity of the vehicle in each row, -1 for an absent (padding)
  row. Identities must be the same across CAVs (the env's vehicle ids), unique within a CAV's rows.
- ``distances (N_cav, M)``: Euclidean distance of each row's vehicle to the ego [m].
- ``cav_ids (N_cav,)``: the identities of the CAVs, in the order of the rows above.

Step 1 (:func:`interaction_objects`): PO_inter^i = the rows j >= 1 with distance < dis_0 (the
paper's line 6 ">" is a typo, the text says "less than") and At_ij > delta_0, at most Q of them,
by descending attention (ties: lower row first).
Step 2 (:func:`global_attention`): BAt_j = sum over the CAVs i with j in PO_inter^i of At_ij,
vehicles matched by identity. :func:`level_rank`: CAVs sorted by descending BAt (the most
attended CAV has the right of way and is inspected first).

Stand-in prior (:func:`time_to_conflict_prior`), for a policy without attention (random or
scripted): first come, first served at the conflict zones of the CAVs' paths; the CAV that reaches
its first conflict zone with another CAV's path soonest gets the highest priority.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sb3_magaddpg.safety.prediction import path_points, uniform_step

SCALAR_LIMIT = 8  # up to this many CAVs, score_order and fcfs_score run on Python floats (numpy's per-call overhead)


class InteractionObjects(NamedTuple):
    """Each CAV's potential interaction objects PO_inter^i (paper Alg. 1, step 1).

    :param selected: (N_cav, M) bool, the selected observation rows
    :param ids: (N_cav, Q) identities of the objects by descending attention, -1 padding
    :param weights: (N_cav, Q) their attention weights At_ij, 0 padding
    """

    selected: np.ndarray
    ids: np.ndarray
    weights: np.ndarray


class PriorityScore(NamedTuple):
    """A score per vehicle identity; higher = higher priority (BAt, or the stand-in's score).

    :param ids: (K,) vehicle identities, ascending
    :param score: (K,) their scores
    """

    ids: np.ndarray
    score: np.ndarray

    def lookup(self, ids: np.ndarray, missing: float = 0.0) -> np.ndarray:
        """Scores of ``ids`` (``missing`` for identities without a score)."""
        ids = np.asarray(ids)
        if self.ids.size == 0:
            return np.full(ids.shape, missing, dtype=float)
        pos = np.clip(np.searchsorted(self.ids, ids), 0, self.ids.size - 1)
        return np.where(self.ids[pos] == ids, self.score[pos], missing)


class GamePrior(NamedTuple):
    """Output of Algorithm 1 for the CAVs.

    :param objects: the interaction objects of each CAV
    :param global_attention: BAt of every selected vehicle
    :param order: (N_cav,) CAV indices, highest priority first (the inspector's processing order)
    :param rank: (N_cav,) rank of each CAV, 0 = highest (the level prior k_i)
    """

    objects: InteractionObjects
    global_attention: PriorityScore
    order: np.ndarray
    rank: np.ndarray


def interaction_objects(
    attention: np.ndarray,
    row_ids: np.ndarray,
    distances: np.ndarray,
    dis_0: float = 40.0,
    delta_0: float = 0.05,
    q_max: int = 5,
) -> InteractionObjects:
    """Select each CAV's potential interaction objects PO_inter (paper Alg. 1, step 1).

    A row j >= 1 is eligible when its vehicle is present (id >= 0), Dis(i, j) < dis_0 and
    At_ij > delta_0; the q_max eligible rows of highest attention are kept (ties: lower row first).

    :param attention: (N_cav, M) head-averaged attention weights, row 0 = ego (never selected)
    :param row_ids: (N_cav, M) int vehicle identities, -1 = absent row
    :param distances: (N_cav, M) distances to the ego [m]
    :param dis_0: attention radius [m]
    :param delta_0: attention weight threshold (Table II: 0.05)
    :param q_max: Q, the interaction limit
    :return: the selected rows, and the objects' identities and weights by descending attention
    """
    attention = np.asarray(attention, dtype=float)
    row_ids = np.asarray(row_ids)
    distances = np.asarray(distances, dtype=float)
    if not attention.shape == row_ids.shape == distances.shape or attention.ndim != 2:
        raise ValueError("interaction_objects: attention, row_ids and distances must all be (N_cav, M)")
    n_cav = attention.shape[0]
    eligible = (row_ids >= 0) & (distances < dis_0) & (attention > delta_0)
    eligible[:, 0] = False
    key = np.where(eligible, attention, -np.inf)
    rows = np.argsort(-key, axis=1, kind="stable")[:, :q_max]  # (N_cav, min(Q, M))
    keep = np.take_along_axis(eligible, rows, axis=1)
    selected = np.zeros_like(eligible)
    np.put_along_axis(selected, rows, keep, axis=1)
    ids = np.full((n_cav, q_max), -1, dtype=np.int64)
    weights = np.zeros((n_cav, q_max))
    q = rows.shape[1]
    ids[:, :q] = np.where(keep, np.take_along_axis(row_ids, rows, axis=1), -1)
    weights[:, :q] = np.where(keep, np.take_along_axis(attention, rows, axis=1), 0.0)
    return InteractionObjects(selected, ids, weights)


def global_attention(objects: InteractionObjects, vehicle_ids: np.ndarray | None = None) -> PriorityScore:
    """BAt_j = sum over the CAVs i that selected j of At_ij (paper Alg. 1, step 2).

    :param objects: the CAVs' interaction objects
    :param vehicle_ids: identities to report (default: every selected vehicle); unselected ones get 0
    :return: BAt per vehicle identity
    """
    flat_ids = objects.ids.reshape(-1)
    flat_w = objects.weights.reshape(-1)
    present = flat_ids >= 0
    flat_ids, flat_w = flat_ids[present], flat_w[present]
    ids = np.unique(flat_ids) if vehicle_ids is None else np.unique(np.asarray(vehicle_ids))
    bat = np.zeros(ids.shape[0])
    if ids.size:
        pos = np.clip(np.searchsorted(ids, flat_ids), 0, ids.size - 1)
        known = ids[pos] == flat_ids
        np.add.at(bat, pos[known], flat_w[known])
    return PriorityScore(ids, bat)


def level_rank(
    cav_ids: np.ndarray, priority: PriorityScore, tie_break: np.ndarray | None = None
) -> np.ndarray:
    """Priority order of the CAVs: descending score (BAt), the highest is inspected first.

    Ties (common: CAVs nobody selected have BAt = 0) are broken by descending ``tie_break``
    (e.g. the stand-in prior's score), then by position in ``cav_ids``: deterministic.

    :param cav_ids: (N_cav,) CAV identities
    :param priority: scores per identity (:func:`global_attention` or :func:`time_to_conflict_prior`)
    :param tie_break: optional (N_cav,) secondary score, higher first
    :return: (N_cav,) indices into ``cav_ids``, highest priority first; ``rank[order] = arange(N_cav)``
    """
    return score_order(priority.lookup(np.asarray(cav_ids)), tie_break)


def score_order(score: np.ndarray, tie_break: np.ndarray | None = None) -> np.ndarray:
    """:func:`level_rank` on scores given per CAV: indices by descending ``score``, then ``tie_break``, then index.

    :param score: (N_cav,) the CAVs' scores (e.g. :func:`fcfs_score`)
    :param tie_break: optional (N_cav,) secondary score, higher first
    :return: (N_cav,) indices, highest priority first
    """
    score = np.asarray(score, dtype=float)
    if score.ndim == 1 and score.shape[0] <= SCALAR_LIMIT:  # a few CAVs: a stable sort of Python floats
        tie = None if tie_break is None else np.asarray(tie_break, dtype=float).reshape(-1).tolist()
        return np.array(order_floats(score.tolist(), tie), dtype=np.intp)
    if tie_break is None:
        return np.argsort(-score, kind="stable")
    return np.lexsort((np.arange(score.shape[0]), -np.asarray(tie_break, dtype=float), -score))


def order_floats(score: list[float], tie_break: list[float] | None = None) -> list[int]:
    """:func:`score_order` on Python floats (a stable sort): indices by descending score, tie_break, index."""
    keys = [-x for x in score]
    if tie_break is not None:
        keys = list(zip(keys, [-x for x in tie_break], strict=True))
    return sorted(range(len(keys)), key=keys.__getitem__)


def game_prior(
    attention: np.ndarray,
    row_ids: np.ndarray,
    distances: np.ndarray,
    cav_ids: np.ndarray,
    dis_0: float = 40.0,
    delta_0: float = 0.05,
    q_max: int = 5,
    tie_break: np.ndarray | None = None,
) -> GamePrior:
    """Algorithm 1 end to end: interaction objects, global attention and the CAVs' level rank."""
    objects = interaction_objects(attention, row_ids, distances, dis_0, delta_0, q_max)
    bat = global_attention(objects)
    order = level_rank(cav_ids, bat, tie_break)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return GamePrior(objects, bat, order, rank)


def conflict_zone_distance(
    path_xy: np.ndarray,
    path_s: np.ndarray,
    conflict_radius: float = 3.0,
    ds: float = 1.0,
    max_distance: float = 100.0,
) -> np.ndarray:
    """Arc length along each path to its first conflict zone with each other path.

    The paths are resampled every ``ds`` metres; the conflict zone of paths i and j starts at the
    first sample of i within ``conflict_radius`` of some sample of j (crossing or merging).

    :param path_xy: (N, P, 2) paths ahead
    :param path_s: (N, P) cumulative arc lengths
    :param conflict_radius: [m]; below the 4 m lane width so that parallel lanes do not conflict
    :param ds: resampling step [m]
    :param max_distance: look-ahead along the paths [m]; farther conflict zones are ignored
    :return: (N, N) ``d[i, j]`` = distance of i to its conflict zone with j, ``np.inf`` if none
        (and on the diagonal)
    """
    path_s = np.asarray(path_s, dtype=float)
    n = path_s.shape[0]
    step = uniform_step(path_s)
    if step is not None and abs(step - ds) <= 1e-9 and path_s[0, -1] <= max_distance:
        grid, pts = path_s[0], np.asarray(path_xy, dtype=float)  # the samples are the path's own points
        valid = None
    else:
        grid = np.arange(0.0, min(path_s[:, -1].max(), max_distance) + ds, ds)
        pts = path_points(path_xy, path_s, np.broadcast_to(grid, (n, grid.size)))  # (N, G, 2)
        valid = grid[None, :] <= path_s[:, -1:] + 1e-9  # (N, G)
    diff = pts[:, None, :, None, :] - pts[None, :, None, :, :]
    close = np.einsum("ijghk,ijghk->ijgh", diff, diff) < conflict_radius**2  # (N, N, G, G)
    if valid is not None:
        close &= valid[:, None, :, None] & valid[None, :, None, :]
    hit = close.any(axis=3)  # (N, N, G): sample of i near path j
    first = np.where(hit.any(axis=2), grid[np.argmax(hit, axis=2)], np.inf)
    np.fill_diagonal(first, np.inf)
    return first


def time_to_conflict_prior(
    cav_ids: np.ndarray,
    path_xy: np.ndarray,
    path_s: np.ndarray,
    speed: np.ndarray,
    conflict_radius: float = 3.0,
    speed_floor: float = 1.0,
    ds: float = 1.0,
) -> PriorityScore:
    """Stand-in prior without attention: first come, first served at the conflict zones.

    Time to conflict of CAV i: ``min_j d_ij / max(v_i, speed_floor)`` over the other CAVs j, with
    ``d_ij`` from :func:`conflict_zone_distance`. Score = ``1 / (1 + ttc)`` (in (0, 1], 0 when the
    CAV's path conflicts with no other CAV path): a CAV already in a conflict zone scores 1.

    :param cav_ids: (N_cav,) CAV identities
    :param path_xy: (N_cav, P, 2) the CAVs' paths ahead
    :param path_s: (N_cav, P) cumulative arc lengths
    :param speed: (N_cav,) speeds [m/s]
    :param conflict_radius: see :func:`conflict_zone_distance` [m]
    :param speed_floor: speed used for stopped CAVs [m/s]
    :param ds: resampling step of the paths [m] (<= ``conflict_radius / sqrt(2)`` so no crossing is missed)
    :return: score per CAV identity, for :func:`level_rank`
    """
    return first_come_first_served(cav_ids, conflict_zone_distance(path_xy, path_s, conflict_radius, ds), speed,
                                   speed_floor)


def first_come_first_served(
    cav_ids: np.ndarray, zone_distance: np.ndarray, speed: np.ndarray, speed_floor: float = 1.0
) -> PriorityScore:
    """The stand-in score ``1 / (1 + ttc)`` from the (N_cav, N_cav) distances to the conflict zones.

    ``ttc_i = min_j zone_distance[i, j] / max(v_i, speed_floor)``; 0 without conflict zone.
    """
    score = fcfs_score(zone_distance, speed, speed_floor)
    cav_ids = np.asarray(cav_ids)
    idx = np.argsort(cav_ids, kind="stable")
    return PriorityScore(cav_ids[idx], score[idx])


def fcfs_score(zone_distance: np.ndarray, speed: np.ndarray, speed_floor: float = 1.0) -> np.ndarray:
    """:func:`first_come_first_served`'s score ``1 / (1 + ttc)`` per CAV, in the order of ``speed`` (N_cav,).

    Up to :data:`SCALAR_LIMIT` CAVs on Python floats (the same operations; zone distances and speeds are
    never NaN, the speed floor is positive).
    """
    zone_distance = np.asarray(zone_distance, dtype=float)
    small = zone_distance.ndim == 2 and zone_distance.shape[0] <= SCALAR_LIMIT and zone_distance.shape[1] > 0
    if small and speed_floor > 0:
        return np.array(fcfs_floats(zone_distance.tolist(), np.asarray(speed, dtype=float).reshape(-1).tolist(),
                                    speed_floor), dtype=float)
    ttc = zone_distance.min(axis=1) / np.maximum(np.asarray(speed, dtype=float), speed_floor)
    return np.where(np.isfinite(ttc), 1.0 / (1.0 + ttc), 0.0)


def fcfs_floats(zone_distance: list[list[float]], speed: list[float], speed_floor: float = 1.0) -> list[float]:
    """:func:`fcfs_score` on Python floats: rows of zone distances (non-empty, never NaN), speeds, a positive floor."""
    out = []
    for row, v in zip(zone_distance, speed, strict=True):
        t = min(row) / max(v, speed_floor)
        out.append(1.0 / (1.0 + t) if math.isfinite(t) else 0.0)
    return out
