"""Per-CAV observation matrices (paper section III-B), built from arrays in one compiled call.

Row 0 is the ego CAV, rows 1-3 the other CAVs in a fixed order (the CAV of the next arm
counter-clockwise first: they share their states by V2V, at any distance), then the HVs within the
perception range L, nearest first; rows of absent vehicles are zeros. Features are
``[presence, x, y, vx, vy, cos_h, sin_h, priority_road]``: the ego row in the junction's frame, the
other rows relative to the ego (position and velocity differences), all divided by
``features_range`` and clipped to [-1, 1]. With ``observation_frame = "approach"`` every CAV sees the
junction rotated so that its own arm is the south one: one shared policy then faces the same task
from every arm.

``priority_road`` (not in the paper's rows) is 1 for a vehicle that comes from an arm of the priority
road (west, east) and 0 for one from the minor road (south, north), in every frame and for every row
alike (not relative to the ego): the rotation alone would make a CAV on the priority road look like
one on the minor road, though their task differs (the HVs' right of way depends on the road).

Alongside each matrix the env keeps the identity of every row (``row_ids``, -1 for empty rows) and
the distance of every row's vehicle to the ego (``row_distances``): the game prior needs both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sb3_magaddpg.envs.config import OBSERVATION_FEATURES


@dataclass
class VehicleArrays:
    """The state of every vehicle on the road as arrays (one row per vehicle)."""

    ids: np.ndarray  # (N,) int
    positions: np.ndarray  # (N, 2)
    velocities: np.ndarray  # (N, 2)
    headings: np.ndarray  # (N,)
    is_cav: np.ndarray  # (N,) bool
    priority_road: np.ndarray  # (N,) bool: the vehicle's approach arm is on the priority road


@dataclass
class Observations:
    """Observation matrices of all CAVs with the identity and distance of every row."""

    matrices: np.ndarray  # (n_cav, rows, features) float32
    row_ids: np.ndarray  # (n_cav, rows) int, -1 for empty rows
    row_distances: np.ndarray  # (n_cav, rows) metres to the ego, inf for empty rows


def build_observations(state: VehicleArrays, cav_ids: list[int], cav_arms: list[int], rows: int,
                       perception_range: float, features_range: dict[str, list[float]],
                       frame: str = "approach") -> Observations:
    """The observation of every CAV in ``cav_ids`` (ids of CAVs no longer on the road give all-zero matrices).

    Compiled (:func:`_observe`, every CAV in one call).

    :param state: every vehicle on the road
    :param cav_ids: vehicle id of each agent's CAV, in agent order
    :param cav_arms: the arm (0 south, 1 west, 2 north, 3 east) each CAV comes from
    :param rows: rows per matrix (at least one per CAV)
    :param perception_range: L [m]; HVs farther from the ego are not observed
    :param features_range: normalisation ranges of x, y, vx, vy
    :param frame: ``"approach"`` (rotate each CAV's view so its arm is south) or ``"world"``
    """
    if rows < len(cav_ids):
        raise ValueError(f"an observation needs a row per CAV: {rows} rows for {len(cav_ids)} CAVs")
    index = {vid: k for k, vid in enumerate(state.ids.tolist())}
    cav_rows = np.array([index.get(vid, -1) for vid in cav_ids], dtype=np.int64)
    scales = np.array([features_range[key][1] for key in ("x", "y", "vx", "vy")], dtype=float)
    matrices, row_ids, row_distances = _observe(
        np.asarray(state.ids, dtype=np.int64), np.asarray(state.positions, dtype=float).reshape(-1, 2),
        np.asarray(state.velocities, dtype=float).reshape(-1, 2), np.asarray(state.headings, dtype=float),
        np.asarray(state.is_cav, dtype=np.bool_), np.asarray(state.priority_road, dtype=np.bool_), cav_rows,
        np.asarray(cav_arms, dtype=np.int64), rows, len(OBSERVATION_FEATURES), float(perception_range), scales,
        frame == "approach")
    return Observations(matrices.astype(np.float32), row_ids, row_distances)


@njit(cache=True)
def _observe(ids: np.ndarray, positions: np.ndarray, velocities: np.ndarray, headings: np.ndarray,
             is_cav: np.ndarray, priority_road: np.ndarray, cav_rows: np.ndarray, cav_arms: np.ndarray, rows: int,
             features: int, perception_range: float, scales: np.ndarray, rotate: bool,
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`build_observations` on arrays: ``cav_rows`` (n_cav,) each agent's CAV's row (-1: gone)."""
    n_cav, n = cav_rows.shape[0], positions.shape[0]
    matrices = np.zeros((n_cav, rows, features))
    row_ids = np.full((n_cav, rows), -1, dtype=np.int64)
    row_distances = np.full((n_cav, rows), np.inf)
    distances = np.empty(n)
    chosen = np.empty(n_cav + n, dtype=np.int64)
    for agent in range(n_cav):
        ego = cav_rows[agent]
        if ego < 0:
            continue
        ego_x, ego_y = positions[ego, 0], positions[ego, 1]
        for k in range(n):
            x, y = positions[k, 0], positions[k, 1]
            distances[k] = math.sqrt((x - ego_x) * (x - ego_x) + (y - ego_y) * (y - ego_y))
        # rows: the ego, the other CAVs from the next arm on, then the HVs within range, nearest first (ties: by row)
        for k in range(n_cav):
            chosen[k] = cav_rows[(agent + k) % n_cav]
        near = np.array([k for k in range(n) if not is_cav[k] and distances[k] <= perception_range], dtype=np.int64)
        order = near[np.argsort(distances[near], kind="mergesort")][:rows - n_cav]
        count = n_cav + order.shape[0]
        chosen[n_cav:count] = order
        angle = -math.pi / 2 * cav_arms[agent] if rotate else 0.0
        c, s = math.cos(angle), math.sin(angle)
        ego_x = ego_y = ego_vx = ego_vy = 0.0
        for row in range(count):
            k = chosen[row]
            if k < 0:  # a CAV no longer on the road: an empty row
                continue
            x, y, vx, vy = positions[k, 0], positions[k, 1], velocities[k, 0], velocities[k, 1]
            x, y, vx, vy = c * x - s * y, s * x + c * y, c * vx - s * vy, s * vx + c * vy
            if row == 0:  # the ego row in the (rotated) junction frame, the others relative to it
                ego_x, ego_y, ego_vx, ego_vy = x, y, vx, vy
            else:
                x, y, vx, vy = x - ego_x, y - ego_y, vx - ego_vx, vy - ego_vy
            heading = headings[k] + angle
            out = matrices[agent, row]
            out[0] = 1.0
            out[1], out[2] = _unit(x / scales[0]), _unit(y / scales[1])
            out[3], out[4] = _unit(vx / scales[2]), _unit(vy / scales[3])
            out[5], out[6], out[7] = math.cos(heading), math.sin(heading), 1.0 if priority_road[k] else 0.0
            row_ids[agent, row] = ids[k]
            row_distances[agent, row] = distances[k]
    return matrices, row_ids, row_distances


@njit(cache=True)
def _unit(value: float) -> float:
    """``value`` clipped to [-1, 1]."""
    return -1.0 if value < -1.0 else 1.0 if value > 1.0 else value
