"""Post-encroachment time (PET) from recorded trajectories, pure numpy.

For two vehicles whose paths share a conflict area, PET is the time from the first one leaving that
area to the second one entering it (0 when both occupy it at once). Here:

- trajectories come at the simulation frequency (``trajectories.csv`` has every frame: 0.1 s at the default
  10 Hz, a car at 10 m/s moves 1 m between samples) and are resampled linearly every ``resolution`` seconds
  (0.05 s), so entry and exit times are read to a few centimetres of travel;
- the **conflict area** of the pair is where their paths cross or merge: the points of one path
  within ``radius`` of the other path, where the two headings differ by more than ``min_angle``
  (so two cars following each other in one lane share no conflict area, only the point where a
  turning car joins or crosses the other's lane);
- vehicle A *occupies* the area while its centre is within ``radius`` of a point of B's path in the
  area, and likewise for B; PET = (entry of the second) - (exit of the first), clipped at 0.

A pair whose paths share no conflict area, or where one vehicle never reaches it, has no PET (None).
"""

from __future__ import annotations

import numpy as np

DEFAULT_RADIUS = 2.0  # [m] half a lane width: paths closer than this share road space
DEFAULT_MIN_ANGLE = np.radians(20.0)


def resample(times: np.ndarray, positions: np.ndarray, headings: np.ndarray,
             resolution: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear resampling of a trajectory (times (K,), positions (K, 2), headings (K,)) every ``resolution`` s."""
    times = np.asarray(times, dtype=float)
    if times.size < 2:
        return times, np.asarray(positions, dtype=float).reshape(-1, 2), np.asarray(headings, dtype=float)
    grid = np.arange(times[0], times[-1] + 1e-9, resolution)
    xy = np.stack([np.interp(grid, times, positions[:, 0]), np.interp(grid, times, positions[:, 1])], axis=-1)
    unwrapped = np.unwrap(headings)
    return grid, xy, np.interp(grid, times, unwrapped)


def _angle_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def post_encroachment_time(times_a: np.ndarray, xy_a: np.ndarray, heading_a: np.ndarray,
                           times_b: np.ndarray, xy_b: np.ndarray, heading_b: np.ndarray,
                           radius: float = DEFAULT_RADIUS, min_angle: float = DEFAULT_MIN_ANGLE,
                           resolution: float = 0.05) -> float | None:
    """PET [s] of two vehicles from their trajectories, or ``None`` without a shared conflict area.

    :param times_a: sample times of vehicle A (K_a,), increasing
    :param xy_a: its positions (K_a, 2)
    :param heading_a: its headings (K_a,) [rad]
    :param times_b: same for vehicle B
    :param xy_b: its positions
    :param heading_b: its headings
    :param radius: paths closer than this share road space [m]
    :param min_angle: minimum heading difference for a crossing or merging conflict [rad]
    :param resolution: resampling step [s]
    """
    ta, pa, ha = resample(times_a, np.asarray(xy_a, dtype=float), np.asarray(heading_a, dtype=float), resolution)
    tb, pb, hb = resample(times_b, np.asarray(xy_b, dtype=float), np.asarray(heading_b, dtype=float), resolution)
    if ta.size == 0 or tb.size == 0:
        return None
    gap = np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=-1)  # (Ka, Kb)
    crossing = (gap < radius) & (_angle_gap(ha[:, None], hb[None, :]) > min_angle)
    if not crossing.any():
        return None
    in_a = crossing.any(axis=1)  # A's samples inside the conflict area
    in_b = crossing.any(axis=0)
    enter_a, exit_a = ta[in_a].min(), ta[in_a].max()
    enter_b, exit_b = tb[in_b].min(), tb[in_b].max()
    if exit_a <= enter_b:
        return float(enter_b - exit_a)
    if exit_b <= enter_a:
        return float(enter_a - exit_b)
    return 0.0
