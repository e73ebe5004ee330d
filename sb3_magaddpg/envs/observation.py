"""Per-CAV observation matrices (paper section III-B), built from arrays.

Row 0 is the ego CAV, rows 1-3 the other CAVs in a fixed order (the CAV of the next arm
counter-clockwise first: they share their states by V2V, at any distance), then the HVs within the
perception range L, nearest first; rows of absent vehicles are zeros. Features are
``[presence, x, y, vx, vy, cos_h, sin_h]``: the ego row in the junction's frame, the other rows
relative to the ego (position and velocity differences), all divided by ``features_range`` and
clipped to [-1, 1]. With ``observation_frame = "approach"`` every CAV sees the junction rotated so
that its own arm is the south one: one shared policy then faces the same task from every arm.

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
    matrices = np.zeros((n_cav, rows, len(OBSERVATION_FEATURES)), dtype=np.float32)
    row_ids = np.full((n_cav, rows), -1, dtype=np.int64)
    row_distances = np.full((n_cav, rows), np.inf)
    index = {int(vid): k for k, vid in enumerate(state.ids)}
    scale = np.array([features_range[key][1] for key in ("x", "y", "vx", "vy")], dtype=float)
    hv_rows = np.flatnonzero(~state.is_cav)
    for a, ego_id in enumerate(cav_ids):
        ego = index.get(ego_id)
        if ego is None:
            continue
        order = [index.get(cav_ids[(a + k) % n_cav]) for k in range(n_cav)]  # ego, then the others
        slots = [k for k, v in enumerate(order) if v is not None]
        members = [order[k] for k in slots]
        gaps = np.linalg.norm(state.positions[hv_rows] - state.positions[ego], axis=-1)
        seen = np.argsort(gaps[gaps <= perception_range], kind="stable")
        hvs = hv_rows[gaps <= perception_range][seen][: rows - n_cav]
        chosen = np.array(members + hvs.tolist(), dtype=np.int64)
        slot_of = np.array(slots + list(range(n_cav, n_cav + hvs.size)), dtype=np.int64)
        angle = -np.pi / 2 * cav_arms[a] if frame == "approach" else 0.0
        pos = _rotate(state.positions[chosen], angle)
        vel = _rotate(state.velocities[chosen], angle)
        heading = state.headings[chosen] + angle
        rel_pos, rel_vel = pos.copy(), vel.copy()
        rel_pos[1:] -= pos[0]
        rel_vel[1:] -= vel[0]
        features = np.concatenate([rel_pos, rel_vel], axis=-1) / scale
        m = matrices[a]
        m[slot_of, 0] = 1.0
        m[slot_of, 1:5] = np.clip(features, -1.0, 1.0)
        m[slot_of, 5] = np.cos(heading)
        m[slot_of, 6] = np.sin(heading)
        row_ids[a, slot_of] = state.ids[chosen]
        row_distances[a, slot_of] = np.linalg.norm(state.positions[chosen] - state.positions[ego], axis=-1)
    return Observations(matrices, row_ids, row_distances)
