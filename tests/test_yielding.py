"""The yielding rule (highway-env's ``RegulatedRoad``) on hand-made conflicts, and its vectorised prediction.

Priorities on the 1-lane junction: vertical road (arms 0, 2) 1, horizontal road (arms 1, 3) 3, left turns
one level below their road.
"""

from __future__ import annotations

import numpy as np
import pytest
from highway_env import utils
from highway_env.road.regulation import RegulatedRoad

from sb3_magaddpg.envs.geometry import rotated_rectangles_overlap
from sb3_magaddpg.envs.road import ACCESS_LENGTH, make_intersection_network, route_lanes
from sb3_magaddpg.envs.traffic import IntersectionRoad
from sb3_magaddpg.envs.vehicles import CAVehicle, HumanVehicle

TIMES = np.arange(0.25, 3.0, 0.25)  # highway-env's is_conflict_possible: 0.25 s steps up to 3 s


@pytest.fixture
def road() -> IntersectionRoad:
    return IntersectionRoad(make_intersection_network(1), np.random.default_rng(0))


def _add(road: IntersectionRoad, arm: int, turn: str, distance: float, speed: float, cav: bool = False,
         lateral: float = 0.0) -> HumanVehicle | CAVehicle:
    """A vehicle ``distance`` metres before the junction box on arm ``arm``, on its route."""
    lane = road.network.get_lane((f"o{arm}", f"ir{arm}", 0))
    s = ACCESS_LENGTH - distance
    route = route_lanes(arm, turn, 0, 1)
    if cav:
        vehicle = CAVehicle(road, lane.position(s, lateral), lane.heading_at(s), speed, route=route)
    else:
        vehicle = HumanVehicle(road, lane.position(s, lateral), lane.heading_at(s), speed, route=route)
    road.vehicles.append(vehicle)
    return vehicle


def _stock_pairs(road: IntersectionRoad) -> list[tuple[int, int]]:
    vehicles = road.vehicles
    return [(i, j) for i in range(len(vehicles)) for j in range(i + 1, len(vehicles))
            if RegulatedRoad.is_conflict_possible(vehicles[i], vehicles[j])]


def test_lower_priority_hv_yields(road: IntersectionRoad) -> None:
    vertical = _add(road, 0, "straight", 10.0, 8.0)  # priority 1
    horizontal = _add(road, 1, "straight", 10.0, 8.0)  # priority 3, reaches the crossing at the same time
    assert road.conflicting_pairs() == [(0, 1)] == _stock_pairs(road)
    road.enforce_road_rules()
    assert vertical.is_yielding and vertical.target_speed == 0.0
    assert not horizontal.is_yielding and horizontal.target_speed == horizontal.desired_speed


def test_equal_priority_the_one_behind_yields(road: IntersectionRoad) -> None:
    behind = _add(road, 0, "straight", 40.0, 9.0)
    ahead = _add(road, 0, "straight", 30.0, 2.0)  # same lane, the gap closes within the horizon
    assert behind.lane.priority == ahead.lane.priority
    assert road.conflicting_pairs() == [(0, 1)] == _stock_pairs(road)
    road.enforce_road_rules()
    assert behind.is_yielding and behind.target_speed == 0.0
    assert not ahead.is_yielding


def test_no_conflict_no_yield(road: IntersectionRoad) -> None:
    _add(road, 0, "straight", 8.0, 8.0)
    _add(road, 1, "straight", 12.0, 8.0)  # crosses after the first one has gone
    _add(road, 2, "straight", 40.0, 8.0)  # opposite direction, still on its approach
    _add(road, 3, "right", 50.0, 8.0)  # far away
    assert road.conflicting_pairs() == [] == _stock_pairs(road)
    road.enforce_road_rules()
    assert not any(v.is_yielding for v in road.vehicles)
    assert all(v.target_speed == v.desired_speed for v in road.vehicles)


def test_cavs_never_yield(road: IntersectionRoad) -> None:
    cav = _add(road, 0, "straight", 10.0, 8.0, cav=True)  # lower priority than the HV
    hv = _add(road, 1, "straight", 10.0, 8.0)
    cav.acceleration_command = 1.5
    assert road.conflicting_pairs() == [(0, 1)]
    road.enforce_road_rules()
    assert not getattr(cav, "is_yielding", False) and cav.acceleration_command == 1.5
    assert not hv.is_yielding  # the HV has priority: nobody yields
    # the other way round, the HV of lower priority yields to the CAV
    road.vehicles.clear()
    hv = _add(road, 0, "straight", 10.0, 8.0)
    cav = _add(road, 1, "straight", 10.0, 8.0, cav=True)
    road.enforce_road_rules()
    assert hv.is_yielding and not getattr(cav, "is_yielding", False)


def test_yield_is_released_at_the_next_check(road: IntersectionRoad) -> None:
    vertical = _add(road, 0, "straight", 10.0, 8.0)
    horizontal = _add(road, 1, "straight", 10.0, 8.0)
    road.enforce_road_rules()
    assert vertical.is_yielding
    road.vehicles.remove(horizontal)
    road.enforce_road_rules()
    assert not vertical.is_yielding and vertical.target_speed == vertical.desired_speed


def test_yielding_runs_at_the_regulation_frequency(road: IntersectionRoad) -> None:
    vertical = _add(road, 0, "straight", 10.0, 8.0)
    _add(road, 1, "straight", 10.0, 8.0)
    road.act()
    road.step(0.1)  # frame 1 of 5 at 10 Hz: no check yet (2 Hz)
    assert not vertical.is_yielding
    for _ in range(4):
        road.act()
        road.step(0.1)
    assert vertical.is_yielding


@pytest.mark.parametrize(("arm", "turn", "distance", "lateral"), [
    (0, "straight", 20.0, 0.0),  # approach -> straight through the box -> exit (lane ids None on the route)
    (1, "left", 5.0, 0.3),  # approach -> left turn (arc), off the lane centre
    (2, "right", 12.0, -0.2),  # approach -> right turn
    (3, "left", 60.0, 0.0),  # stays on the approach over the horizon
])
def test_prediction_equals_highway_env(road: IntersectionRoad, arm: int, turn: str, distance: float,
                                       lateral: float) -> None:
    vehicles = [_add(road, arm, turn, distance, 9.0, lateral=lateral), _add(road, (arm + 1) % 4, "left", 70.0, 5.0)]
    positions, headings = road.predict_constant_speed(TIMES)
    for k, vehicle in enumerate(vehicles):
        expected_positions, expected_headings = vehicle.predict_trajectory_constant_speed(TIMES)
        np.testing.assert_allclose(positions[k], np.array(expected_positions), atol=1e-9)
        np.testing.assert_allclose(headings[k], np.array(expected_headings), atol=1e-9)


def test_prediction_in_the_box_equals_highway_env(road: IntersectionRoad) -> None:
    vehicle = _add(road, 1, "left", 5.0, 8.0)
    for _ in range(12):  # drive into the left-turn arc (the route's first entry is dropped by follow_road)
        road.act()
        road.step(0.1)
    assert vehicle.lane_index[0] == "ir1"
    positions, headings = road.predict_constant_speed(TIMES)
    route = vehicle.route
    s = vehicle.lane.local_coordinates(vehicle.position)[0]
    expected = [road.network.position_heading_along_route(route, s + vehicle.speed * t, 0, vehicle.lane_index)
                for t in TIMES]
    np.testing.assert_allclose(positions[0], np.array([p for p, _ in expected]), atol=1e-9)
    np.testing.assert_allclose(headings[0], np.array([h for _, h in expected]), atol=1e-9)


def test_rectangle_overlap_equals_highway_env_separating_axes() -> None:
    rng = np.random.default_rng(2)
    centres_a, centres_b = rng.uniform(-6, 6, (300, 2)), rng.uniform(-6, 6, (300, 2))
    headings_a, headings_b = rng.uniform(-np.pi, np.pi, 300), rng.uniform(-np.pi, np.pi, 300)
    length, width = 1.5 * 5.0, 0.9 * 2.0
    ours = rotated_rectangles_overlap(centres_a, headings_a, centres_b, headings_b, length, width)
    zero = np.zeros(2)
    for k in range(300):
        a = _stock_polygon(centres_a[k], headings_a[k], length, width)
        b = _stock_polygon(centres_b[k], headings_b[k], length, width)
        assert ours[k] == utils.are_polygons_intersecting(a, b, zero, zero)[0]
    assert 0 < ours.sum() < 300


def _stock_polygon(centre: np.ndarray, heading: float, length: float, width: float) -> np.ndarray:
    corners = np.array([[-length, -width], [-length, width], [length, width], [length, -width]]) / 2
    rotation = np.array([[np.cos(heading), -np.sin(heading)], [np.sin(heading), np.cos(heading)]])
    points = corners @ rotation.T + centre
    return np.vstack([points, points[:1]])
