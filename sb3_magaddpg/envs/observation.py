"""Per-CAV observation matrices (paper section III-B), built from arrays.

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

    :param state: every vehicle on the road
    :param cav_ids: vehicle id of each agent's CAV, in agent order
    :param cav_arms: the arm (0 south, 1 west, 2 north, 3 east) each CAV comes from
    :param rows: rows per matrix
    :param perception_range: L [m]; HVs farther from the ego are not observed
    :param features_range: normalisation ranges of x, y, vx, vy
    :param frame: ``"approach"`` (rotate each CAV's view so its arm is south) or ``"world"``
    """
    n_cav = len(cav_ids)
    matrices = np.zeros((n_cav, rows, len(OBSERVATION_FEATURES)))
    row_ids = np.full((n_cav, rows), -1, dtype=np.int64)
    row_distances = np.full((n_cav, rows), np.inf)
    ids, positions, velocities = state.ids.tolist(), state.positions.tolist(), state.velocities.tolist()
    headings, priority_road = state.headings.tolist(), state.priority_road.tolist()
    index = {vid: k for k, vid in enumerate(ids)}
    hv_rows = [k for k, is_cav in enumerate(state.is_cav.tolist()) if not is_cav]
    scale_x, scale_y, scale_vx, scale_vy = (features_range[key][1] for key in ("x", "y", "vx", "vy"))
    for agent, ego_id in enumerate(cav_ids):
        ego = index.get(ego_id)
        if ego is None:
            continue
        ego_x, ego_y = positions[ego]
        distances = [math.sqrt((x - ego_x) * (x - ego_x) + (y - ego_y) * (y - ego_y)) for x, y in positions]
        # rows: the ego, the other CAVs from the next arm on, then the HVs within range, nearest first
        hvs = sorted((distances[k], k) for k in hv_rows if distances[k] <= perception_range)[:rows - n_cav]
        chosen = [index.get(cav_ids[(agent + k) % n_cav], -1) for k in range(n_cav)] + [k for _, k in hvs]
        angle = -math.pi / 2 * cav_arms[agent] if frame == "approach" else 0.0
        c, s = math.cos(angle), math.sin(angle)
        ego_frame = (0.0, 0.0, 0.0, 0.0)
        features, observed, gaps = [], [], []
        for row, k in enumerate(chosen):
            if k < 0:  # a CAV no longer on the road: an empty row
                features.append((0.0,) * len(OBSERVATION_FEATURES))
                observed.append(-1)
                gaps.append(math.inf)
                continue
            (x, y), (vx, vy) = positions[k], velocities[k]
            x, y, vx, vy = c * x - s * y, s * x + c * y, c * vx - s * vy, s * vx + c * vy
            if row == 0:
                ego_frame = (x, y, vx, vy)  # the ego row in the (rotated) junction frame, the others relative to it
            else:
                x, y, vx, vy = x - ego_frame[0], y - ego_frame[1], vx - ego_frame[2], vy - ego_frame[3]
            heading = headings[k] + angle
            features.append((1.0, _clip(x / scale_x), _clip(y / scale_y), _clip(vx / scale_vx), _clip(vy / scale_vy),
                             math.cos(heading), math.sin(heading), priority_road[k]))
            observed.append(ids[k])
            gaps.append(distances[k])
        matrices[agent, :len(chosen)] = features
        row_ids[agent, :len(chosen)] = observed
        row_distances[agent, :len(chosen)] = gaps
    return Observations(matrices.astype(np.float32), row_ids, row_distances)


def _clip(value: float) -> float:
    return -1.0 if value < -1.0 else 1.0 if value > 1.0 else value
