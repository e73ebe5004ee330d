"""Where a vehicle's route takes it: the lanes ahead, points along them, the priority of its way through the box.

Every vehicle on the junction follows a planned route of three lanes (approach, connection through the
junction box, exit; ``road.route_lanes``). These functions read the part of it still ahead of the
vehicle, as highway-env's ``position_heading_along_route`` does: past the route's end the last lane is
extended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.road.road import LaneIndex
from highway_env.vehicle.kinematics import Vehicle
from numba import njit

from sb3_magaddpg.envs.geometry import CIRCULAR, STRAIGHT, lane_frame, local_xy


def route_ahead(vehicle: Vehicle) -> list[LaneIndex]:
    """The lanes a vehicle will drive, starting with its current lane, with every lane id resolved."""
    return list(_route_ahead(vehicle))


def _route_ahead(vehicle: Vehicle) -> tuple[LaneIndex, ...]:
    """:func:`route_ahead`, cached on the vehicle while its lane and route stay (highway-env pops driven lanes)."""
    route = getattr(vehicle, "route", None)
    current = vehicle.lane_index
    cached = vehicle.__dict__.get("_route_ahead")
    if cached is not None and cached[0] == current and cached[1] is route and cached[2] == len(route or ()):
        return cached[3]
    graph = vehicle.road.network.graph
    path = [current]
    lanes = list(route or [])
    start = next((k + 1 for k, index in enumerate(lanes) if index[:2] == current[:2]), 0)
    lane_id = current[2]
    for _from, _to, _id in lanes[start:]:
        if _from != path[-1][1]:
            break
        n = len(graph[_from][_to])
        if _id is None:
            _id = lane_id if lane_id < n else 0
        path.append((_from, _to, _id))
        lane_id = _id
    ahead = tuple(path)
    vehicle.__dict__["_route_ahead"] = (current, route, len(route or ()), ahead)
    return ahead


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


def _route_frames(vehicle: Vehicle) -> tuple[AbstractLane, np.ndarray]:
    """The first lane of the route ahead and the ``lane_frame`` of every lane on it (M, 7), cached on the vehicle.

    The last lane's length is ``inf``: past the route's end the last lane is extended. The cache key is the
    current lane and the route (its identity and length: highway-env pops driven lanes).
    """
    route = getattr(vehicle, "route", None)
    key = (vehicle.lane_index, id(route), len(route or ()))
    cached = vehicle.__dict__.get("_route_frames")
    if cached is not None and cached[0] == key:
        return cached[1]
    network = vehicle.road.network
    lanes = [network.get_lane(index) for index in _route_ahead(vehicle)]
    if any(lane_frame(lane)[0] not in (STRAIGHT, CIRCULAR) for lane in lanes):
        raise ValueError(f"route points need straight or circular lanes, got {[type(x).__name__ for x in lanes]}")
    frames = np.array([lane_frame(lane) for lane in lanes], dtype=float)
    frames[-1, 6] = np.inf
    value = (lanes[0], frames)
    vehicle.__dict__["_route_frames"] = (key, value)
    return value


def route_points(vehicles: list[Vehicle], distances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions (N, K, 2) and headings (N, K) at ``distances`` (N, K) metres ahead along each route.

    Each vehicle's route ahead (:func:`route_ahead`) is walked from its coordinate on its current lane: a
    distance falls on the first lane whose end it does not pass, and past the route's end the last lane is
    extended, as highway-env's ``position_heading_along_route`` does. The lanes are straight or circular (the
    junction's); their points are highway-env's ``lane.position(s, 0)`` and ``lane.heading_at(s)``.
    """
    distances = np.asarray(distances, dtype=float).reshape(len(vehicles), -1)
    routes, firsts, starts, rows = [], [], [], 0
    for vehicle in vehicles:
        first, frames = _route_frames(vehicle)
        routes.append(frames)
        firsts.append(rows)
        rows += len(frames)
        if first is vehicle.lane and hasattr(vehicle, "lane_coordinate"):
            starts.append(vehicle.lane_coordinate())  # kept from its last lane choice: the same float
        else:
            starts.append(local_xy(first, float(vehicle.position[0]), float(vehicle.position[1]))[0])
    table = np.concatenate(routes) if routes else np.zeros((0, 7))
    return _walk_routes(table, np.array(firsts, dtype=np.int64), np.array(starts, dtype=float),
                        np.ascontiguousarray(distances))


@njit(cache=True)
def _walk_routes(table: np.ndarray, firsts: np.ndarray, starts: np.ndarray, distances: np.ndarray,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`route_points` on the routes' lane frames, one route after the other (M, 7; each route's last lane
    infinite; route ``r`` from row ``firsts[r]``), from ``starts`` (N,)."""
    n, count = distances.shape
    positions, headings = np.empty((n, count, 2)), np.empty((n, count))
    for r in range(n):
        for q in range(count):
            s = starts[r] + distances[r, q]  # along the route
            lane, before, end = firsts[r], 0.0, table[firsts[r], 6]
            while s > end:  # the first lane whose end s does not pass
                lane += 1
                before, end = end, end + table[lane, 6]
            local = s - before
            kind, a, b, c, d, e = table[lane, 0], table[lane, 1], table[lane, 2], table[lane, 3], table[lane, 4], \
                table[lane, 5]
            if kind == CIRCULAR:  # a, b the centre, c the radius, d the direction, e the start phase
                phi = d * local / c + e
                positions[r, q, 0], positions[r, q, 1] = a + c * math.cos(phi), b + c * math.sin(phi)
                headings[r, q] = phi + math.pi / 2 * d
            else:  # a, b the start, c, d the direction, e the heading
                positions[r, q, 0], positions[r, q, 1] = a + local * c, b + local * d
                headings[r, q] = e
    return positions, headings


@dataclass(frozen=True)
class RoutePath:
    """A vehicle's route ahead sampled by distance: sample 0 is the vehicle's own position on its lane."""

    points: np.ndarray  # (K, 2) world positions
    headings: np.ndarray  # (K,) lane headings
    distances: np.ndarray  # (K,) metres ahead along the route, increasing from 0

    def start(self) -> RoutePath:
        """The path's first sample only: the vehicle where it stands."""
        return self.at(0.0)

    def at(self, distance: float) -> RoutePath:
        """One sample only: the first at least ``distance`` metres ahead (the last one if the path is shorter)."""
        k = min(int(np.searchsorted(self.distances, distance - 1e-9)), self.distances.size - 1)
        return RoutePath(self.points[k : k + 1], self.headings[k : k + 1], self.distances[k : k + 1])


def route_path(vehicle: Vehicle, length: float, spacing: float = 1.0) -> RoutePath:
    """The route ahead of ``vehicle`` over ``length`` metres, one sample every ``spacing`` metres."""
    return route_paths([vehicle], [length], spacing)[0]


def route_paths(vehicles: list[Vehicle], lengths: list[float], spacing: float = 1.0) -> list[RoutePath]:
    """:func:`route_path` of several vehicles at once (one :func:`route_points` call)."""
    if not vehicles:
        return []
    distances = path_distances(lengths, spacing)
    points, headings = route_points(vehicles, np.broadcast_to(distances, (len(vehicles), distances.size)))
    return cut_paths(points, headings, distances, lengths, spacing)


def path_distances(lengths: list[float], spacing: float = 1.0) -> np.ndarray:
    """The distances :func:`route_paths` samples the routes at: 0, ``spacing``, ... over the longest of ``lengths``."""
    return np.arange(0.0, max(lengths) + spacing / 2, spacing)


def cut_paths(points: np.ndarray, headings: np.ndarray, distances: np.ndarray, lengths: list[float],
              spacing: float = 1.0) -> list[RoutePath]:
    """:func:`route_paths` from the routes' points (R, K, 2) and headings (R, K) at ``path_distances(lengths,
    spacing)`` (K,): route ``k`` over ``lengths[k]`` metres."""
    out = []
    for k, length in enumerate(lengths):
        count = int(length / spacing + 0.5) + 1  # the samples of np.arange(0, length + spacing / 2, spacing)
        out.append(RoutePath(points[k, :count], headings[k, :count], distances[:count]))
    return out


def route_priority(vehicle: Vehicle) -> int:
    """The lane priority of the vehicle's way through the junction box (its current lane's once past the box).

    The priorities of highway-env's intersection: the horizontal road above the vertical one, a left turn one
    level below its road. The priority belongs to the route, not to the lane the vehicle is on now, so a
    vehicle keeps it from its approach to its exit. Cached on the vehicle while its route ahead stays.
    """
    ahead = _route_ahead(vehicle)
    cached = vehicle.__dict__.get("_route_priority")
    if cached is not None and cached[0] is ahead:
        return cached[1]
    network = vehicle.road.network
    priority = next((int(network.get_lane(index).priority) for index in ahead if index[0].startswith("ir")),
                    None)
    if priority is None:
        priority = int(vehicle.lane.priority)
    vehicle.__dict__["_route_priority"] = (ahead, priority)
    return priority


def box_exit(vehicle: Vehicle) -> float:
    """How far [m] the vehicle's centre is, along its route, from the end of the junction box (the start of its
    exit lane ``il{d} -> o{d}``); negative once on the exit lane, ``inf`` for a route that never leaves a box.

    The vehicle's coordinate on its lane is the one :func:`route_points` walks from.
    """
    ahead = _route_ahead(vehicle)
    network = vehicle.road.network
    lane = network.get_lane(ahead[0])
    if lane is vehicle.lane and hasattr(vehicle, "lane_coordinate"):
        along = vehicle.lane_coordinate()
    else:
        along = local_xy(lane, float(vehicle.position[0]), float(vehicle.position[1]))[0]
    distance = -along
    for index in ahead:
        if index[0].startswith("il"):
            return distance
        distance += network.get_lane(index).length
    return math.inf


def shares_lane_ahead(a: Vehicle, b: Vehicle) -> bool:
    """Whether one vehicle drives on a lane the other one will drive: one follows the other (car following)."""
    return b.lane_index in _route_ahead(a) or a.lane_index in _route_ahead(b)


def drives_on_from(a: Vehicle, b: Vehicle) -> bool:
    """Whether ``b`` drives on a lane that begins where ``a``'s lane ends: it has left ``a``'s lane ahead of it.

    Two vehicles on one approach that part at the junction (one turns, one goes straight) share no lane ahead,
    yet while ``b`` is still in front of ``a``, ``a`` follows it out of the lane ``b`` has just left.
    """
    return bool(a.lane_index) and bool(b.lane_index) and b.lane_index[0] == a.lane_index[1]
