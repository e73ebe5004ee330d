"""HVs never drive into a CAV that stands still in the junction, wherever it stopped along its left turn.

Hand-made scenes: one CAV (of the minor road, and of the priority road) held at a standstill at a point of its
left turn, every metre from the stop line to the box exit; one HV at a time coming 40 m out at 9 m/s from each
approach, on each of its routes and start lanes; on the 1-, 2- and 3-lane junctions. The driver style rotates
with the point (aggressive, normal, timid, aggressive...), so every approach x route x start lane meets every
style, at neighbouring points. The CAV is committed to every conflict area it stands in, so by the yielding
rule the HV must stop before it (crossing) or behind it (its own approach), never hit it.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sb3_magaddpg.envs.config import DRIVER_STYLES
from sb3_magaddpg.envs.road import (
    ACCESS_LENGTH,
    ROUTE_TURNS,
    allowed_start_lanes,
    make_intersection_network,
    route_lanes,
)
from sb3_magaddpg.envs.traffic import IntersectionRoad
from sb3_magaddpg.envs.vehicles import CAVehicle, HumanVehicle

DT = 0.1  # [s] the env's simulation step
FRAMES = 150  # 15 s: every HV reaches the junction and passes or stops
HV_DISTANCE, HV_SPEED = 40.0, 9.0  # [m] before the box, [m/s]: the desired speed


def _scene(lanes: int, cav_arm: int, point: float, hv_arm: int, turn: str, hv_lane: int,
           style: str) -> tuple[IntersectionRoad, CAVehicle, HumanVehicle]:
    road = IntersectionRoad(make_intersection_network(lanes), np.random.default_rng(0))
    cav_route = route_lanes(cav_arm, "left", 0, lanes)
    turn_lane = road.network.get_lane(cav_route[1])
    cav = CAVehicle(road, turn_lane.position(point, 0.0), turn_lane.heading_at(point), 0.0, route=cav_route[1:])
    approach = road.network.get_lane((f"o{hv_arm}", f"ir{hv_arm}", hv_lane))
    s = ACCESS_LENGTH - HV_DISTANCE
    hv = HumanVehicle(road, approach.position(s, 0.0), approach.heading_at(s), HV_SPEED, style=style,
                      route=route_lanes(hv_arm, turn, hv_lane, lanes))
    hv.enable_lane_change = False  # the route's start lane is the case under test
    road.vehicles.extend([cav, hv])
    return road, cav, hv


def _turn_points(lanes: int, cav_arm: int) -> np.ndarray:
    network = make_intersection_network(lanes)
    length = network.get_lane(route_lanes(cav_arm, "left", 0, lanes)[1]).length
    return np.arange(0.0, length + 0.5, 1.0)


def _run(road: IntersectionRoad, cav: CAVehicle, hv: HumanVehicle) -> bool:
    """Simulate until the HV is past the junction or has stood still for 3 s; whether the CAV was hit."""
    still = 0
    for _ in range(FRAMES):
        road.act()
        road.step(DT)
        if cav.crashed:
            return True
        still = still + 1 if hv.speed < 1e-3 else 0
        if still >= 30 or (hv.lane_index[0].startswith("il") and hv.lane_coordinate() > 2 * hv.LENGTH):
            return False
    return False


CASES = [(lanes, hv_arm, turn, hv_lane) for lanes in (1, 2, 3) for hv_arm in range(4) for turn in ROUTE_TURNS
         for hv_lane in allowed_start_lanes(turn, lanes)]


@pytest.mark.parametrize("lanes", [1, 2, 3])
@pytest.mark.parametrize("cav_arm", [0, 1])  # a CAV of the minor road and one of the priority road
def test_a_cav_stopped_in_its_turn_is_never_hit(lanes: int, cav_arm: int) -> None:
    styles = itertools.cycle(DRIVER_STYLES)
    hits, runs = [], 0
    for _, hv_arm, turn, hv_lane in (case for case in CASES if case[0] == lanes):
        for point in _turn_points(lanes, cav_arm):
            style = next(styles)
            road, cav, hv = _scene(lanes, cav_arm, float(point), hv_arm, turn, hv_lane, style)
            if _run(road, cav, hv):
                hits.append((hv_arm, turn, hv_lane, float(point), style))
            assert cav.speed == 0.0 and hv.speed >= 0.0
            runs += 1
    assert runs > 100 and hits == []
