"""The road's per-frame position cache follows the vehicles the env adds and removes between frames."""

from __future__ import annotations

import numpy as np
from highway_env.road.road import Road

from sb3_magaddpg.envs import make_parallel_env


def test_leaders_between_steps_match_highway_env_after_spawns_and_removals() -> None:
    """After every env step (HVs spawned and removed, CAVs leaving), the leader search equals highway-env's."""
    env = make_parallel_env(traffic="heterogeneous", seed=3, hv_arrival_rate=1.0)
    rng = np.random.default_rng(0)
    checked = 0
    for episode in range(6):
        env.reset(seed=100 + episode)
        road = env.unwrapped.road
        while env.agents:
            env.step({a: rng.uniform(-1, 1, size=1).astype(np.float32) for a in env.agents})
            for vehicle in road.vehicles:
                if vehicle.lane_index:
                    assert road.neighbour_vehicles(vehicle) == Road.neighbour_vehicles(road, vehicle)
                    checked += 1
    assert checked > 1000
