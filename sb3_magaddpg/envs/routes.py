"""Where a vehicle's route takes it: the lanes ahead, points along them, the priority of its way through the box.

Every vehicle on the junction follows a planned route of three lanes (approach, connection through the
junction box, exit; ``road.route_lanes``). These functions read the part of it still ahead of the
vehicle, as highway-env's ``position_heading_along_route`` does: past the route's end the last lane is
extended.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.road import LaneIndex
from highway_env.vehicle.kinematics import Vehicle

from sb3_magaddpg.envs.geometry import local_xy, point_at


def route_ahead(vehicle: Vehicle) -> list[LaneIndex]:
    """The lanes a vehicle will drive, starting with its current lane, with every lane id resolved."""
    graph = vehicle.road.network.graph
    current = vehicle.lane_index
    path = [current]
    route = list(getattr(vehicle, "route", None) or [])
    start = next((k + 1 for k, index in enumerate(route) if index[:2] == current[:2]), 0)
    lane_id = current[2]
    for _from, _to, _id in route[start:]:
        if _from != path[-1][1]:
            break
        n = len(graph[_from][_to])
        if _id is None:
            _id = lane_id if lane_id < n else 0
        path.append((_from, _to, _id))
        lane_id = _id
    return path


def _resolved(graph: dict, index: tuple, lane_id: int) -> LaneIndex:
    _from, _to, _id = index
    if _id is None:
        _id = lane_id if lane_id < len(graph[_from][_to]) else 0
    return (_from, _to, _id)


def connected_on_route(vehicle: Vehicle, lane_index: LaneIndex) -> tuple[LaneIndex | None, LaneIndex | None]:
    """The lanes of the vehicle's route just after and just before ``lane_index`` (``None`` where the route has none).

    Open lane ids on the route (``None``) resolve to ``lane_index``'s id, or lane 0 where the road has fewer
    lanes: the same choice as highway-env's connected-lane search.
    """
    graph = vehicle.road.network.graph
    _from, _to, _id = lane_index
    route = list(getattr(vehicle, "route", None) or [])
    following = next((_resolved(graph, index, _id) for index in route if index[0] == _to), None)
    preceding = next((_resolved(graph, index, _id) for index in route if index[1] == _from), None)
    return following, preceding


def positions_along_route(vehicle: Vehicle, distances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions (K, 2) and headings (K,) at ``distances`` (K,) metres ahead along the route.

    Past the end of the route the last lane is extended, as highway-env's
    ``position_heading_along_route`` does.
    """
    network = vehicle.road.network
    lanes = [network.get_lane(index) for index in route_ahead(vehicle)]
    s0 = local_xy(lanes[0], float(vehicle.position[0]), float(vehicle.position[1]))[0]
    last = len(lanes) - 1
    points = []
    for distance in np.asarray(distances, dtype=float).tolist():
        s, k = s0 + distance, 0
        while k < last and s > lanes[k].length:  # the route's next lane, as position_heading_along_route
            s -= lanes[k].length
            k += 1
        points.append(point_at(lanes[k], s))
    array = np.array(points, dtype=float).reshape(-1, 3)
    return array[:, :2], array[:, 2]


@dataclass(frozen=True)
class RoutePath:
    """A vehicle's route ahead sampled by distance: sample 0 is the vehicle's own position on its lane."""

    points: np.ndarray  # (K, 2) world positions
    headings: np.ndarray  # (K,) lane headings
    distances: np.ndarray  # (K,) metres ahead along the route, increasing from 0

    def start(self) -> RoutePath:
        """The path's first sample only: the vehicle where it stands."""
        return RoutePath(self.points[:1], self.headings[:1], self.distances[:1])


def route_path(vehicle: Vehicle, length: float, spacing: float = 1.0) -> RoutePath:
    """The route ahead of ``vehicle`` over ``length`` metres, one sample every ``spacing`` metres."""
    distances = np.arange(0.0, length + spacing / 2, spacing)
    points, headings = positions_along_route(vehicle, distances)
    return RoutePath(points, headings, distances)


def route_priority(vehicle: Vehicle) -> int:
    """The lane priority of the vehicle's way through the junction box (its current lane's once past the box).

    The priorities of highway-env's intersection: the horizontal road above the vertical one, a left turn one
    level below its road. The priority belongs to the route, not to the lane the vehicle is on now, so a
    vehicle keeps it from its approach to its exit.
    """
    network = vehicle.road.network
    for index in route_ahead(vehicle):
        if index[0].startswith("ir"):
            return int(network.get_lane(index).priority)
    return int(vehicle.lane.priority)


def shares_lane_ahead(a: Vehicle, b: Vehicle) -> bool:
    """Whether one vehicle drives on a lane the other one will drive: one follows the other (car following)."""
    return b.lane_index in route_ahead(a) or a.lane_index in route_ahead(b)
