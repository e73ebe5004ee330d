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


def _rotate(vectors: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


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
    n_features = len(OBSERVATION_FEATURES)
    matrices = np.zeros((n_cav, rows, n_features), dtype=np.float32)
    row_ids = np.full((n_cav, rows), -1, dtype=np.int64)
    row_distances = np.full((n_cav, rows), np.inf)
    index = {int(vid): k for k, vid in enumerate(state.ids.tolist())}
    present = [a for a, ego_id in enumerate(cav_ids) if ego_id in index]
    if not present:
        return Observations(matrices, row_ids, row_distances)
    scale = np.array([features_range[key][1] for key in ("x", "y", "vx", "vy")], dtype=float)
    egos = np.array([index[cav_ids[a]] for a in present])
    # chosen[p, r]: the vehicle (row of ``state``) in observation row r of CAV present[p], -1 if none
    chosen = np.full((len(present), rows), -1, dtype=np.int64)
    for p, a in enumerate(present):
        chosen[p, :n_cav] = [index.get(cav_ids[(a + k) % n_cav], -1) for k in range(n_cav)]
    hv_rows = np.flatnonzero(~state.is_cav)
    n_hv_rows = min(rows - n_cav, hv_rows.size)
    if n_hv_rows > 0:
        gaps = np.linalg.norm(state.positions[hv_rows][None, :, :] - state.positions[egos][:, None, :], axis=-1)
        gaps = np.where(gaps <= perception_range, gaps, np.inf)
        nearest = np.argsort(gaps, axis=1, kind="stable")[:, :n_hv_rows]
        seen = np.isfinite(np.take_along_axis(gaps, nearest, axis=1))
        chosen[:, n_cav:n_cav + n_hv_rows] = np.where(seen, hv_rows[nearest], -1)
    valid = chosen >= 0
    take = np.where(valid, chosen, egos[:, None])
    angle = (-np.pi / 2 * np.array([cav_arms[a] for a in present], dtype=float) if frame == "approach"
             else np.zeros(len(present)))[:, None]
    pos = _rotate(state.positions[take], angle)
    vel = _rotate(state.velocities[take], angle)
    heading = state.headings[take] + angle
    pos[:, 1:] -= pos[:, :1]
    vel[:, 1:] -= vel[:, :1]
    features = np.empty((len(present), rows, n_features))
    features[..., 0] = 1.0
    features[..., 1:5] = np.clip(np.concatenate([pos, vel], axis=-1) / scale, -1.0, 1.0)
    features[..., 5] = np.cos(heading)
    features[..., 6] = np.sin(heading)
    features[..., 7] = state.priority_road[take]
    features[~valid] = 0.0
    matrices[present] = features
    row_ids[present] = np.where(valid, state.ids[take], -1)
    distances = np.linalg.norm(state.positions[take] - state.positions[egos][:, None, :], axis=-1)
    row_distances[present] = np.where(valid, distances, np.inf)
    return Observations(matrices, row_ids, row_distances)
