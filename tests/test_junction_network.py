"""The road's compiled closest-lane search against highway-env's own on the junction's networks."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.road import RoadNetwork

from sb3_magaddpg.envs.geometry import JunctionNetwork
from sb3_magaddpg.envs.road import make_intersection_network
from sb3_magaddpg.envs.traffic import IntersectionRoad


@pytest.mark.parametrize("lanes", [1, 2, 3])
def test_closest_lane_index_is_highway_envs(lanes: int) -> None:
    """The same lane as ``RoadNetwork.get_closest_lane_index`` for random poses and poses on and beside every lane.

    On the lanes (their ends included: where a turn and the straight lane leave one point the distances tie) with
    the lane's heading and a perturbed one, and anywhere around the junction with any heading.
    """
    reference = make_intersection_network(lanes)
    compiled = JunctionNetwork(make_intersection_network(lanes))
    assert type(reference) is RoadNetwork
    rng = np.random.default_rng(lanes)
    poses = [(rng.uniform(-130.0, 130.0, 2), rng.uniform(-np.pi, np.pi)) for _ in range(300)]
    for lane in (lane for ends in reference.graph.values() for parallel in ends.values() for lane in parallel):
        for s in [0.0, lane.length, *rng.uniform(-5.0, lane.length + 5.0, 4)]:
            for r in (0.0, rng.uniform(-3.0, 3.0)):
                position = lane.position(s, r)
                poses += [(position, lane.heading_at(s)), (position, lane.heading_at(s) + rng.normal(0.0, 0.3))]
    for position, heading in poses:
        assert compiled.get_closest_lane_index(position, heading) == reference.get_closest_lane_index(position,
                                                                                                       heading)
    assert compiled.get_closest_lane_index(poses[0][0]) == reference.get_closest_lane_index(poses[0][0])


def test_the_road_shares_the_networks_lanes() -> None:
    network = make_intersection_network(2)
    road = IntersectionRoad(network, np.random.default_rng(0))
    assert isinstance(road.network, JunctionNetwork) and road.network.graph is network.graph
