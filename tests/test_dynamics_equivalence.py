"""Our fast vehicle update against highway-env's own, on a scenario that needs no yielding.

The same initial state is driven twice for 10 s at 10 Hz:

- fast path: our ``IntersectionRoad`` (array neighbour search, collision pre-check, yielding check
  every 0.5 s) with ``HumanVehicle`` / ``CAVehicle`` (float fast paths, lane tracked along the route);
- reference: highway-env's plain ``Road`` (its ``act`` / ``step``, collision checks, ``neighbour_vehicles``
  across connected lanes on each vehicle's route) with stock ``IDMVehicle`` (same per-vehicle IDM parameters
  as instance attributes) and a ``ControlledVehicle`` taking the scripted acceleration and steering with highway-env's
  ``steering_control``; every vehicle's lane comes from ``get_closest_lane_index`` over the whole network.

HVs: a following pair going straight S -> N (IDM car following), one straight N -> S, one right turn
from W; CAVs: E and S turning left with scripted accelerations, timed so that nobody has to yield
(checked). Positions, headings and speeds must agree to TOLERANCE at every frame, lanes exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle

from sb3_magaddpg.envs.road import ACCESS_LENGTH, make_intersection_network, route_lanes
from sb3_magaddpg.envs.traffic import IntersectionRoad
from sb3_magaddpg.envs.vehicles import CAVehicle, HumanVehicle
from tests.reference_roads import RouteConnectedRoad

TOLERANCE = 1e-6  # [m], [rad], [m/s]: the two paths compute the same formulas (float vs numpy rounding)
DT = 0.1  # [s] 10 Hz, the env's simulation frequency
FRAMES = 100  # 10 s

# (arm, turn, distance before the box [m], speed [m/s], style, delta)
HVS = [(0, "straight", 30.0, 8.0, "aggressive", 3.7), (0, "straight", 45.0, 9.0, "timid", 4.2),
       (2, "straight", 60.0, 7.0, "normal", 4.0), (1, "right", 40.0, 6.0, "normal", 3.9)]
# (arm, distance before the box [m], speed [m/s], acceleration per 0.5 s decision [m/s^2])
CAVS = [(3, 55.0, 4.0, [1.0, 1.0, 0.5, 0.0, -0.5, 0.0, 1.5, 1.5, 0.0, 0.0] * 2),
        (0, 50.0, 5.0, [0.0, -1.0, -1.0, 0.0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.0] * 2)]


class ReferenceCAV(ControlledVehicle):
    """highway-env only: the scripted acceleration, ``steering_control`` along the route, ``Vehicle.step``."""

    acceleration_command = 0.0

    def act(self, action: dict | None = None) -> None:
        self.follow_road()
        steering = float(np.clip(self.steering_control(self.target_lane_index),
                                 -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
        Vehicle.act(self, {"steering": steering, "acceleration": self.acceleration_command})


def _place(road: Road, arm: int, distance: float) -> tuple[np.ndarray, float]:
    lane = road.network.get_lane((f"o{arm}", f"ir{arm}", 0))
    s = ACCESS_LENGTH - distance
    return lane.position(s, 0.0), lane.heading_at(s)


def _build(fast: bool) -> tuple[Road, list[Vehicle], list[Vehicle]]:
    network = make_intersection_network(1)
    rng = np.random.default_rng(0)
    road = IntersectionRoad(network, rng) if fast else RouteConnectedRoad(network=network, vehicles=[], np_random=rng)
    hvs, cavs = [], []
    for arm, turn, distance, speed, style, delta in HVS:
        position, heading = _place(road, arm, distance)
        route = route_lanes(arm, turn, 0, 1)
        if fast:
            hv = HumanVehicle(road, position, heading, speed, style=style, desired_speed=9.0, route=route)
        else:
            hv = IDMVehicle(road, position, heading, speed, target_speed=9.0, route=route)
            reference_style = HumanVehicle(road, position, heading, speed, style=style)
            for key in ("TIME_WANTED", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN", "DISTANCE_WANTED"):
                setattr(hv, key, getattr(reference_style, key))
        hv.DELTA = delta
        hvs.append(hv)
    for arm, distance, speed, _ in CAVS:
        position, heading = _place(road, arm, distance)
        route = route_lanes(arm, "left", 0, 1)
        cav_class = CAVehicle if fast else ReferenceCAV
        cavs.append(cav_class(road, position, heading, speed, route=route))
    road.vehicles.extend(hvs + cavs)
    return road, hvs, cavs


def _run(fast: bool) -> tuple[np.ndarray, list[list], bool]:
    road, hvs, cavs = _build(fast)
    vehicles = hvs + cavs
    states, lanes, yielded = [], [], False
    for frame in range(FRAMES):
        if frame % 5 == 0:
            for cav, (_, _, _, accelerations) in zip(cavs, CAVS, strict=True):
                cav.acceleration_command = accelerations[frame // 5]
        road.act()
        road.step(DT)
        yielded |= any(getattr(v, "is_yielding", False) for v in vehicles)
        states.append([[*v.position, v.heading, v.speed] for v in vehicles])
        lanes.append([v.lane_index for v in vehicles])
    assert not any(v.crashed for v in vehicles)
    return np.array(states), lanes, yielded


@pytest.fixture(scope="module")
def runs() -> dict[str, tuple]:
    return {"fast": _run(fast=True), "reference": _run(fast=False)}


def test_scenario_needs_no_yielding(runs: dict[str, tuple]) -> None:
    assert not runs["fast"][2]


def test_trajectories_agree(runs: dict[str, tuple]) -> None:
    fast, reference = runs["fast"][0], runs["reference"][0]
    assert fast.shape == (FRAMES, len(HVS) + len(CAVS), 4)
    np.testing.assert_allclose(fast, reference, rtol=0.0, atol=TOLERANCE)


def test_lanes_agree(runs: dict[str, tuple]) -> None:
    """Same lane at every frame, except where highway-env's search leaves the route on a near tie.

    Where a right-turn lane and the straight lane leave the same point, ``get_closest_lane_index``
    (searching the whole network) can score the straight lane a few millimetres better for a frame and
    put the turning vehicle off its route; route tracking keeps the route's lane. Allowed only then:
    highway-env's lane off the route, ours on it, scores within 1 cm, at most 2 vehicle-frames.
    """
    states, fast_lanes, _ = runs["fast"]
    network = make_intersection_network(1)
    mismatches = 0
    for frame, (ours, theirs) in enumerate(zip(fast_lanes, runs["reference"][1], strict=True)):
        for k, (a, b) in enumerate(zip(ours, theirs, strict=True)):
            if a == b:
                continue
            mismatches += 1
            x, y, heading, _ = states[frame, k]
            scores = [network.get_lane(index).distance_with_heading(np.array([x, y]), heading) for index in (a, b)]
            route = [index[:2] for index in route_lanes(*_origin_and_turn(k), 0, 1)]
            assert a[:2] in route and b[:2] not in route
            assert scores[0] == pytest.approx(scores[1], abs=0.01)
    assert mismatches <= 2


def _origin_and_turn(k: int) -> tuple[int, str]:
    return (HVS[k][0], HVS[k][1]) if k < len(HVS) else (CAVS[k - len(HVS)][0], "left")


def test_scenario_exercises_the_models(runs: dict[str, tuple]) -> None:
    states, lanes, _ = runs["fast"]
    # every vehicle leaves its approach lane (turns and straights through the box are covered)
    for k in range(len(HVS) + len(CAVS)):
        assert lanes[-1][k][0].startswith(("ir", "il"))
    # the follower of the S -> N pair brakes behind its leader (IDM interaction, not free driving)
    follower_speed = states[:, 1, 3]
    assert follower_speed.min() < 9.0 - 0.5
    # the CAVs' speeds follow their scripted accelerations
    assert not np.allclose(states[:, 4, 3], states[0, 4, 3])


def test_collision_check_equals_highway_env() -> None:
    """Our float separating-axes check gives highway-env's (intersecting, will intersect, impact) on close pairs."""
    rng = np.random.default_rng(1)
    road = IntersectionRoad(make_intersection_network(1), rng)
    outcomes = set()
    for _ in range(300):
        a, b = (HumanVehicle(road, rng.uniform(-4, 4, size=2), rng.uniform(-np.pi, np.pi), rng.uniform(0, 10))
                for _ in range(2))
        ours = a._is_colliding(b, DT)
        theirs = Vehicle._is_colliding(a, b, DT)
        assert ours[:2] == theirs[:2]
        if theirs[2] is None:
            assert ours[2] is None
        else:
            np.testing.assert_allclose(ours[2], theirs[2], atol=1e-9)
        outcomes.add(ours[:2])
    assert {(True, True), (False, False), (False, True)} <= outcomes
