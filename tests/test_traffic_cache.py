"""The road's per-frame position cache follows the vehicles the env adds and removes between frames."""

from __future__ import annotations

import math

import numpy as np

from sb3_magaddpg.make_env import make_parallel_env
from tests.reference_roads import reference_neighbours


def test_leaders_between_steps_match_highway_env_after_spawns_and_removals() -> None:
    """After every env step (HVs spawned and removed, CAVs leaving), the leader search equals highway-env's.

    highway-env's connected-lane search on each vehicle's route (``tests/reference_roads.py``), 1 and 3 lanes;
    the leader's gap is ``lane_distance_to`` (the IDM's gap).
    """
    checked = 0
    for lanes in (1, 3):
        checked += _check(lanes)
    assert checked > 2000


def _check(lanes: int) -> int:
    env = make_parallel_env(traffic="heterogeneous", lanes=lanes, seed=3, hv_arrival_rate=1.0)
    rng = np.random.default_rng(0)
    checked = 0
    for episode in range(6):
        env.reset(seed=100 + episode)
        road = env.unwrapped.road
        while env.agents:
            env.step({a: rng.uniform(-1, 1, size=1).astype(np.float32) for a in env.agents})
            for vehicle in road.vehicles:
                if vehicle.lane_index:
                    reference = reference_neighbours(road, vehicle)
                    assert road.neighbour_vehicles(vehicle) == reference
                    front, gap = road.front_vehicle(vehicle)
                    assert front is reference[0]
                    # the search's gap is highway-env's lane_distance_to, the same floats
                    assert gap == (math.inf if front is None else vehicle.lane_distance_to(front))
                    checked += 1
    return checked
