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

Stand-in prior (:func:`first_come_first_served`), for a policy without attention (random or
scripted): first come, first served at the CAVs' conflict areas with each other (the road's
definition, ``Scene.cav_entries``); the CAV that reaches its first conflict area soonest gets the
highest priority. :func:`cav_order` is the one place where the prior is chosen.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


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
    :param priority: scores per identity (:func:`global_attention` or :func:`first_come_first_served`)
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
    tie = np.zeros_like(score) if tie_break is None else np.asarray(tie_break, dtype=float)
    return np.lexsort((np.arange(score.shape[0]), -tie, -score))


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
    """:func:`first_come_first_served`'s score ``1 / (1 + ttc)`` per CAV, in the order of ``speed`` (N_cav,)."""
    zone_distance = np.asarray(zone_distance, dtype=float)
    if zone_distance.shape[1:] == (0,):
        return np.zeros(zone_distance.shape[0])
    ttc = zone_distance.min(axis=1) / np.maximum(np.asarray(speed, dtype=float), speed_floor)
    return np.where(np.isfinite(ttc), 1.0 / (1.0 + ttc), 0.0)


def cav_order(stand_in: np.ndarray, attention: np.ndarray | None = None, row_ids: np.ndarray | None = None,
              distances: np.ndarray | None = None, cav_ids: np.ndarray | None = None, dis_0: float = 40.0,
              delta_0: float = 0.05, q_max: int = 5) -> np.ndarray:
    """The prior's priority order of the CAVs (indices, highest first): the one choice of prior.

    With the CAVs' ``attention`` (and their observation ``row_ids``, row ``distances`` and ``cav_ids``),
    Algorithm 1 (:func:`game_prior`), ties broken by the stand-in score; without, the stand-in score
    ``stand_in`` (N_cav,) alone (:func:`fcfs_score`: first come, first served).
    """
    if attention is None:
        return score_order(stand_in)
    return game_prior(attention, row_ids, distances, cav_ids, dis_0, delta_0, q_max, tie_break=stand_in).order
