"""The conflict-area search (``envs.conflicts._first_overlaps``) finds what testing every pair of samples finds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_magaddpg.envs.conflicts import FOOTPRINT_MARGIN, VEHICLE_LENGTH, VEHICLE_WIDTH, _first_overlaps
from sb3_magaddpg.envs.geometry import rectangles_overlap


def every_pair(a_xy: np.ndarray, a_heading: np.ndarray, b_xy: np.ndarray, b_heading: np.ndarray, length: float,
               width: float) -> tuple[int, int]:
    """The reference: every pair of samples tested in order (the first of ``a``, then the first of ``b``)."""
    reach2 = length * length + width * width

    def overlaps(i: int, j: int) -> bool:
        dx, dy = a_xy[i, 0] - b_xy[j, 0], a_xy[i, 1] - b_xy[j, 1]
        return dx * dx + dy * dy <= reach2 and rectangles_overlap(a_xy[i, 0], a_xy[i, 1], a_heading[i], b_xy[j, 0],
                                                                   b_xy[j, 1], b_heading[j], length, width)

    first_a = next((i for i in range(len(a_xy)) if any(overlaps(i, j) for j in range(len(b_xy)))), -1)
    if first_a < 0:
        return -1, -1
    return first_a, next(j for j in range(len(b_xy)) if any(overlaps(i, j) for i in range(first_a, len(a_xy))))


def random_path(rng: np.random.Generator, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """A route-like path: 1 m steps (sometimes uneven, sometimes a jump) along a slowly turning heading."""
    turn = rng.choice([0.0, rng.uniform(-0.15, 0.15)])
    headings = rng.uniform(-math.pi, math.pi) + turn * np.arange(samples)
    steps = np.where(rng.random(samples) < 0.05, rng.uniform(0.0, 8.0, samples), rng.uniform(0.5, 1.5, samples))
    xy = rng.uniform(-20.0, 20.0, 2) + np.cumsum(steps[:, None] * np.stack([np.cos(headings), np.sin(headings)], 1), 0)
    return xy, headings + rng.normal(0.0, 0.2, samples)


@pytest.mark.parametrize("seed", range(4))
def test_first_overlaps_as_every_pair(seed: int) -> None:
    rng = np.random.default_rng(seed)
    length, width = VEHICLE_LENGTH + 2 * FOOTPRINT_MARGIN, VEHICLE_WIDTH + 2 * FOOTPRINT_MARGIN
    found = 0
    for _ in range(300):
        a_xy, a_heading = random_path(rng, int(rng.integers(1, 60)))
        b_xy, b_heading = random_path(rng, int(rng.integers(1, 60)))
        if rng.random() < 0.1:
            b_xy[:] = b_xy[0]  # standing: every sample in one place
        expected = every_pair(a_xy, a_heading, b_xy, b_heading, length, width)
        assert _first_overlaps(a_xy, a_heading, b_xy, b_heading, length, width) == expected
        found += expected[0] >= 0
    assert 30 < found < 270  # both outcomes are tested
