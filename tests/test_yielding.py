"""The HVs' yielding rule on hand-made conflicts, its vectorised constant-speed prediction, plausible HVs.

Priorities on the 1-lane junction: vertical road (arms 0, 2) 1, horizontal road (arms 1, 3) 3, left turns
one level below their road. A vehicle inside a conflict area, or unable to stop before it, has the right of
way; otherwise the route priority decides (``sb3_magaddpg/envs/conflicts.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from highway_env import utils
from highway_env.road.regulation import RegulatedRoad

from sb3_magaddpg.envs.conflicts import (
    FOOTPRINT_MARGIN,
    VEHICLE_LENGTH,
    VEHICLE_WIDTH,
    ConflictSide,
    conflict_entries,
    stopping_distance,
    yielding_side,
)
from sb3_magaddpg.envs.geometry import rotated_rectangles_overlap
from sb3_magaddpg.envs.road import ACCESS_LENGTH, box_half_size, make_intersection_network, route_lanes
from sb3_magaddpg.envs.routes import route_path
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


def _standing_in_turn(road: IntersectionRoad, arm: int, s: float) -> CAVehicle:
    """A CAV standing ``s`` metres into its left turn from arm ``arm`` (on the box lane)."""
    cav = _add(road, arm, "left", 0.0, 0.0, cav=True)
    turn = road.network.get_lane((f"ir{arm}", f"il{(arm + 1) % 4}", 0))
    cav.position[:] = turn.position(s, 0.0)
    cav.heading = turn.heading_at(s)
    cav.route = cav.route[1:]
    cav.on_state_update()
    road.invalidate()
    return cav


def _stock_pairs(road: IntersectionRoad) -> list[tuple[int, int]]:
    vehicles = road.vehicles
    return [(i, j) for i in range(len(vehicles)) for j in range(i + 1, len(vehicles))
            if RegulatedRoad.is_conflict_possible(vehicles[i], vehicles[j])]


def test_lower_priority_hv_yields_before_the_conflict_area(road: IntersectionRoad) -> None:
    vertical = _add(road, 0, "straight", 10.0, 8.0)  # priority 1
    horizontal = _add(road, 1, "straight", 10.0, 8.0)  # priority 3, reaches the crossing at the same time
    assert road.conflicting_pairs() == [(0, 1)] == _stock_pairs(road)
    road.enforce_road_rules()
    assert vertical.is_yielding and vertical.yield_to is horizontal
    assert vertical.target_speed == vertical.desired_speed  # it stops before the area, not wherever it is
    entry = vertical.yield_stop - vertical.distance_travelled
    assert 10.0 < entry < 10.0 + box_half_size(1)  # the area starts in the box, before the crossing lane's far side
    assert not horizontal.is_yielding


def test_the_yielding_hv_stops_short_of_the_area_and_goes_after(road: IntersectionRoad) -> None:
    vertical = _add(road, 0, "straight", 15.0, 8.0)
    _add(road, 1, "straight", 12.0, 8.0)
    for _ in range(120):
        road.act()
        road.step(0.1)
        assert vertical.speed >= 0.0
    assert not any(v.crashed for v in road.vehicles)
    assert vertical.lane_index[0].startswith(("ir", "il"))  # it went once the crossing was clear


def test_legacy_lane_priority_rule(road: IntersectionRoad) -> None:
    """``yield_rule="lane_priority"``: highway-env's rule, target speed 0 until the next check."""
    road.yield_rule = "lane_priority"
    vertical = _add(road, 0, "straight", 10.0, 8.0)
    horizontal = _add(road, 1, "straight", 10.0, 8.0)
    road.enforce_road_rules()
    assert vertical.is_yielding and vertical.target_speed == 0.0
    assert not horizontal.is_yielding
    road.vehicles.remove(horizontal)
    road.enforce_road_rules()
    assert not vertical.is_yielding and vertical.target_speed == vertical.desired_speed


def test_following_is_left_to_idm(road: IntersectionRoad) -> None:
    behind = _add(road, 0, "straight", 40.0, 9.0)
    _add(road, 0, "straight", 30.0, 2.0)  # same lane, the gap closes within the horizon
    assert road.conflicting_pairs() == [(0, 1)] == _stock_pairs(road)
    road.enforce_road_rules()
    assert not behind.is_yielding
    front, gap = road.front_vehicle(behind)
    assert front is road.vehicles[1] and gap == pytest.approx(10.0)


def test_no_conflict_no_yield(road: IntersectionRoad) -> None:
    _add(road, 0, "straight", 8.0, 8.0)
    _add(road, 1, "straight", 12.0, 8.0)  # crosses after the first one has gone
    _add(road, 2, "straight", 40.0, 8.0)  # opposite direction, still on its approach
    _add(road, 3, "right", 50.0, 8.0)  # far away
    assert road.conflicting_pairs() == [] == _stock_pairs(road)
    road.enforce_road_rules()
    assert not any(v.is_yielding for v in road.vehicles)
    assert all(v.target_speed == v.desired_speed for v in road.vehicles)


def test_a_lower_priority_cav_that_can_still_stop_is_not_yielded_to(road: IntersectionRoad) -> None:
    cav = _add(road, 0, "straight", 10.0, 8.0, cav=True)  # minor road, 10 m out: can stop (8^2 / 6 < 10)
    hv = _add(road, 1, "straight", 10.0, 8.0)  # priority road
    cav.acceleration_command = 1.5
    assert road.conflicting_pairs() == [(0, 1)]
    road.enforce_road_rules()
    assert not getattr(cav, "is_yielding", False) and cav.acceleration_command == 1.5  # CAVs never yield
    assert not hv.is_yielding


def test_an_hv_yields_to_a_cav_that_can_no_longer_stop(road: IntersectionRoad) -> None:
    cav = _add(road, 0, "straight", 3.0, 8.0, cav=True)  # minor road, 3 m out at 8 m/s: cannot stop (8^2 / 6)
    hv = _add(road, 1, "straight", 8.0, 9.0)  # priority road, can still stop (9 * 0.5 + 9^2 / 12 < its entry)
    assert road.conflicting_pairs() == [(0, 1)]
    road.enforce_road_rules()
    assert hv.is_yielding and hv.yield_to is cav


def test_an_hv_yields_to_a_cav_inside_the_area_and_waits_until_it_clears(road: IntersectionRoad) -> None:
    cav = _standing_in_turn(road, 1, 10.0)  # priority road's left turn
    hv = _add(road, 2, "straight", 30.0, 9.0)  # minor road, crossing the turn
    for _ in range(80):
        road.act()
        road.step(0.1)
    assert not hv.crashed and hv.speed < 0.1 and hv.yield_to is cav  # still waiting after 8 s
    cav.acceleration_command = 2.0  # the CAV goes; the HV follows once the area is clear
    for _ in range(100):
        road.act()
        road.step(0.1)
    assert not hv.crashed and not cav.crashed and hv.lane_index[0].startswith(("ir", "il"))


def test_an_hv_brakes_for_a_leader_that_just_moved_onto_the_next_segment(road: IntersectionRoad) -> None:
    leader = _add(road, 0, "straight", 0.0, 0.0, cav=True)  # will be placed just past the stop line, standing
    follower = _add(road, 0, "straight", 12.0, 8.0)
    box = road.network.get_lane(("ir0", "il2", 0))
    leader.position[:] = box.position(6.0, 0.0)  # past the 5 m the own-lane search looks beyond the lane end
    leader.on_state_update()
    road.invalidate()
    assert leader.lane_index[:2] == ("ir0", "il2") and follower.lane_index[:2] == ("o0", "ir0")
    front, gap = road.front_vehicle(follower)
    assert front is leader and gap == pytest.approx(18.0)
    road.connected_lanes = False  # highway-env's default search: the leader on the next segment is invisible
    road._chains.clear()
    road.invalidate()
    assert road.front_vehicle(follower)[0] is None
    road.connected_lanes = True
    road._chains.clear()
    road.invalidate()
    follower.act()
    assert follower.action["acceleration"] < -follower.COMFORT_ACC_MAX  # it brakes for it, harder than comfortable
    for _ in range(60):
        road.act()
        road.step(0.1)
    assert not follower.crashed and follower.speed == pytest.approx(0.0, abs=1e-6)


def test_hv_speeds_never_go_negative(road: IntersectionRoad) -> None:
    hv = _add(road, 0, "straight", 30.0, 0.5)
    _add(road, 0, "straight", 24.5, 0.0)  # a standing leader closer than the jam distance: IDM brakes hard
    for _ in range(10):
        road.act()
        road.step(0.1)
        assert hv.speed >= 0.0
    assert hv.speed == 0.0


def test_a_crashed_vehicle_stays_where_it_is(road: IntersectionRoad) -> None:
    hv = _add(road, 0, "straight", 30.0, 8.0)
    hv.crashed = True
    position = hv.position.copy()
    for _ in range(20):
        road.act()
        road.step(0.1)
    assert hv.speed == 0.0 and np.array_equal(hv.position, position)


def test_the_rule_on_pairs() -> None:
    """:func:`yielding_side` case by case: inside, committed, both committed, priority."""
    def side(entry: float, speed: float, priority: int = 1, room: float = math.inf) -> ConflictSide:
        return ConflictSide(entry=entry, speed=speed, braking=6.0, response_time=0.5, priority=priority, room=room)

    assert yielding_side(side(0.0, 0.0), side(20.0, 9.0, priority=3)) == 1  # inside beats priority
    assert yielding_side(side(20.0, 9.0, priority=3), side(0.0, 0.0)) == 0
    assert yielding_side(side(3.0, 9.0), side(30.0, 9.0, priority=3)) == 1  # cannot stop (4.5 + 6.75 > 3)
    assert yielding_side(side(30.0, 9.0), side(25.0, 9.0, priority=3)) == 0  # both can stop: priority
    assert yielding_side(side(5.0, 9.0), side(8.0, 9.0)) == 1  # both committed: the later arrival yields
    assert yielding_side(side(0.0, 2.0, room=3.0), side(0.0, 2.0)) == 0  # both inside: the one whose way is blocked
    assert yielding_side(side(0.0, 2.0, room=6.0), side(0.0, 2.0, room=2.0)) == 1
    assert yielding_side(side(math.inf, 9.0), side(0.0, 0.0)) is None
    # one inside, the other committed (it cannot stop before the area, so it will be inside): the room decides
    assert yielding_side(side(0.0, 0.0, room=4.0), side(3.0, 9.0)) == 0  # the committed one's way is free
    assert yielding_side(side(0.0, 0.0), side(3.0, 9.0, room=4.0)) == 1  # it is not: it yields
    assert yielding_side(side(0.0, 0.0, room=4.0), side(3.0, 9.0, room=9.0)) == 1  # neither is: the one outside
    assert yielding_side(side(0.0, 0.0), side(0.0, 3.0)) == 0  # both ways free: the slower one waits
    assert yielding_side(side(0.0, 3.0), side(0.0, 0.0)) == 1
    assert stopping_distance(9.0, 6.0, 0.5) == pytest.approx(4.5 + 6.75)
    assert side(11.0, 9.0).committed and not side(11.5, 9.0).committed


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


def test_conflict_entries_equal_every_pair_of_samples(road: IntersectionRoad) -> None:
    """The compiled search against the footprint test on every pair of samples of the two paths."""
    vehicles = [_add(road, arm, turn, distance, 8.0) for arm, turn, distance in
                [(0, "left", 6.0), (1, "straight", 12.0), (2, "left", 20.0), (3, "right", 3.0), (1, "left", 40.0)]]
    length, width = VEHICLE_LENGTH + 2 * FOOTPRINT_MARGIN, VEHICLE_WIDTH + 2 * FOOTPRINT_MARGIN
    met = 0
    for a in vehicles:
        for b in vehicles:
            if a is b:
                continue
            path_a, path_b = route_path(a, 45.0, 0.5), route_path(b, 45.0, 0.5)
            for other in (path_b, path_b.start()):
                ia, ib = np.meshgrid(np.arange(path_a.distances.size), np.arange(other.distances.size), indexing="ij")
                hit = rotated_rectangles_overlap(path_a.points[ia.ravel()], path_a.headings[ia.ravel()],
                                                 other.points[ib.ravel()], other.headings[ib.ravel()], length,
                                                 width).reshape(ia.shape)
                expected = ((path_a.distances[hit.any(axis=1).argmax()], other.distances[hit.any(axis=0).argmax()])
                            if hit.any() else (math.inf, math.inf))
                assert conflict_entries(path_a, other) == expected
                met += hit.any()
    assert met >= 8  # crossing pairs, and pairs already overlapping where they stand


def test_the_keeper_whose_way_is_not_free_holds_short_of_the_other(road: IntersectionRoad,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Rule 1 with neither way free: the one with less room yields, the other drives on only up to its room."""
    a, b = _add(road, 0, "straight", 1.0, 2.0), _add(road, 1, "left", 1.0, 2.0)

    def sides(room_a: float, room_b: float) -> tuple[ConflictSide, ConflictSide]:
        return (ConflictSide(0.0, 2.0, 6.0, 0.5, 1, room=room_a), ConflictSide(0.0, 2.0, 6.0, 0.5, 3, room=room_b))

    monkeypatch.setattr(road, "pair_sides", lambda *args: sides(2.0, 5.0))
    assert road._pair_decisions(a, b) == [(a, b, 0.0), (b, a, 5.0)]  # b drives on 5 m at most
    assert road.yield_decision(a, b) == (a, b, 0.0)
    monkeypatch.setattr(road, "pair_sides", lambda *args: sides(2.0, math.inf))
    assert road._pair_decisions(a, b) == [(a, b, 0.0)]  # b's way is free: it drives on and clears the area


def test_an_hv_that_cannot_stop_before_a_standing_cav_drives_past_it_if_its_way_is_free(
        road: IntersectionRoad) -> None:
    """Rule 1: the HV would stop inside the area, across the path of the CAV waiting in it; it drives past."""
    cav = _standing_in_turn(road, 1, 3.5)
    hv = _add(road, 3, "straight", 2.0, 8.0)  # the opposite approach, 2 m out: it cannot stop (4 + 5.3 m)
    sides = road.pair_sides(hv, cav)
    assert sides is not None and sides[0].committed and not sides[0].inside and sides[1].inside
    assert math.isinf(sides[0].room) and yielding_side(*sides) == 1  # its way is free of the CAV's body
    for _ in range(30):
        road.act()
        road.step(0.1)
        assert not hv.is_yielding
    assert not hv.crashed and not cav.crashed and hv.speed > 5.0 and hv.lane_index[0] == "il1"
