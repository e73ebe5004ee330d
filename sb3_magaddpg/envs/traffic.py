"""The junction's road: highway-env's ``Road`` with cheaper code on the hot paths.

- ``neighbour_vehicles`` (IDM leader/follower search): all vehicles projected onto a lane once per frame,
  then a sorted search (plain floats for small counts, arrays above); ``front_vehicle``, the leader and the
  gap to it from the same projection (the safety inspector's HV models);
- collisions are pre-checked on centre distances, the exact polygon test runs on close pairs only;
- yielding (highway-env's ``RegulatedRoad`` rule) predicts every vehicle along its route at constant
  speed for ``yield_horizon`` seconds with lane geometry instead of deep copies of the road.

The yielding rule keeps its meaning: twice a second, for every pair of vehicles whose constant-speed
predictions come within a vehicle length and whose (1.5 L x 0.9 W) rectangles overlap at the same
time, the vehicle of lower lane priority (or, at equal priority, the one behind) yields: an HV's
target speed becomes 0 until the next check. CAVs never yield: their agent decides.
"""

from __future__ import annotations

import math
from bisect import bisect_left

import numpy as np
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

from sb3_magaddpg.envs.geometry import (
    lane_local_coordinates,
    local_xy,
    local_xy_many,
    on_lane_mask,
    point_at,
    rotated_rectangles_overlap,
)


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


class IntersectionRoad(Road):
    """A road whose per-frame work (neighbour search, collisions, yielding) is done with arrays.

    :param network: the road network
    :param np_random: the env's random generator
    :param record_history: keep past states for rendering trajectories
    :param yield_horizon: T_h, how far ahead [s] HVs predict the others at constant speed
    :param regulation_frequency: how often [Hz] the yielding rule runs (highway-env: 2 Hz)
    """

    PREDICTION_STEP = 0.25  # [s] as highway-env's RegulatedRoad.is_conflict_possible
    SCALAR_LIMIT = 24  # up to this many vehicles, lane projections are computed on floats

    def __init__(self, network: RoadNetwork, np_random: np.random.Generator, record_history: bool = False,
                 yield_horizon: float = 3.0, regulation_frequency: int = 2) -> None:
        super().__init__(network=network, vehicles=[], np_random=np_random, record_history=record_history)
        self.yield_horizon = yield_horizon
        self.regulation_frequency = regulation_frequency
        self.steps = 0
        self._positions: np.ndarray | None = None
        self._positions_list: list[list[float]] = []
        self._projections: dict[LaneIndex, tuple[np.ndarray, list[float], list[int]]] = {}
        self._index: dict[int, int] = {}

    # -- per-frame cache of positions ------------------------------------------------------------
    def invalidate(self) -> None:
        """Drop the cached positions and lane projections: call it after adding, removing or moving vehicles."""
        self._positions = None
        self._projections = {}

    def _ensure_positions(self) -> np.ndarray:
        if self._positions is None or len(self._positions) != len(self.vehicles):
            self._positions = np.array([v.position for v in self.vehicles], dtype=float).reshape(-1, 2)
            self._positions_list = self._positions.tolist()
            self._index = {id(v): k for k, v in enumerate(self.vehicles)}
            self._projections = {}
        return self._positions

    def _projection(self, lane_index: LaneIndex) -> tuple[np.ndarray, list[float], list[int]]:
        """All vehicles' longitudinal coordinates on the lane, and the on-lane ones sorted by it (values, rows)."""
        projection = self._projections.get(lane_index)
        if projection is None:
            lane = self.network.get_lane(lane_index)
            positions = self._ensure_positions()
            if len(positions) > self.SCALAR_LIMIT:
                s, lat = lane_local_coordinates(lane, positions)
                on_lane = np.flatnonzero(on_lane_mask(lane, s, lat, margin=1.0))
                order = on_lane[np.argsort(s[on_lane], kind="stable")]
                projection = (s.tolist(), s[order].tolist(), order.tolist())
            else:  # a few vehicles: plain floats beat numpy's per-call overhead
                coordinates = local_xy_many(lane, self._positions_list)
                half_width, length = lane.width / 2 + 1.0, lane.length
                margin = lane.VEHICLE_LENGTH
                on_lane = sorted((c[0], k) for k, c in enumerate(coordinates)
                                 if abs(c[1]) <= half_width and -margin <= c[0] < length + margin)
                projection = ([c[0] for c in coordinates], [c[0] for c in on_lane], [c[1] for c in on_lane])
            self._projections[lane_index] = projection
        return projection

    def validate(self) -> None:
        """Drop the caches if the vehicle list changed or a vehicle moved since they were built.

        ``step`` drops them after moving the vehicles, so within a frame loop they stay valid; the env
        calls this once per decision, before its first frame, for whatever ran in between (the caches
        built there for the same state, the safety inspector's leader searches, are then reused).
        """
        if self._positions is None:
            return
        vehicles, cached, index = self.vehicles, self._positions_list, self._index
        if len(cached) != len(vehicles) or any(
                index.get(id(vehicle)) != k or cached[k] != vehicle.position.tolist()
                for k, vehicle in enumerate(vehicles)):
            self.invalidate()

    def act(self) -> None:
        for vehicle in self.vehicles:
            vehicle.act()

    def neighbour_vehicles(
        self, vehicle: Vehicle, lane_index: LaneIndex = None
    ) -> tuple[Vehicle | None, Vehicle | None]:
        """The vehicles just ahead of and just behind ``vehicle``, projected on ``lane_index`` (its lane by default).

        Same result as highway-env's ``Road.neighbour_vehicles``: among the vehicles on the lane (1 m lateral
        margin), the nearest with a longitudinal coordinate >= the vehicle's, and the nearest with a smaller one.
        """
        lane_index = lane_index or vehicle.lane_index
        if not lane_index or vehicle is None:
            return None, None
        s_all, s_sorted, rows = self._projection(lane_index)
        k = self._index.get(id(vehicle))
        if k is None or k >= len(self.vehicles) or self.vehicles[k] is not vehicle:
            k = -1
            s = self.network.get_lane(lane_index).local_coordinates(vehicle.position)[0]
        else:
            s = s_all[k]
        first = bisect_left(s_sorted, s)
        v_front = v_rear = None
        for position in range(first, len(rows)):
            if rows[position] != k:
                v_front = self.vehicles[rows[position]]
                break
        for position in range(first - 1, -1, -1):
            if rows[position] != k:
                v_rear = self.vehicles[rows[position]]
                break
        return v_front, v_rear

    def front_vehicle(self, vehicle: Vehicle) -> tuple[Vehicle | None, float]:
        """The vehicle just ahead of ``vehicle`` on its lane and the gap to it, ``inf`` if none.

        ``front = neighbour_vehicles(vehicle)[0]`` and ``gap = vehicle.lane_distance_to(front)``, the same
        floats: with the lane projection on floats (up to ``SCALAR_LIMIT`` vehicles), the gap is the
        difference of the two vehicles' coordinates in it.
        """
        lane_index = vehicle.lane_index
        if not lane_index:
            return None, math.inf
        s_all, s_sorted, rows = self._projection(lane_index)
        vehicles = self.vehicles
        k = self._index.get(id(vehicle))
        if k is None or k >= len(vehicles) or vehicles[k] is not vehicle:
            front, _ = self.neighbour_vehicles(vehicle)
            return front, (math.inf if front is None else vehicle.lane_distance_to(front))
        s = s_all[k]
        for position in range(bisect_left(s_sorted, s), len(rows)):
            row = rows[position]
            if row != k:
                front = vehicles[row]
                lane = vehicle.lane
                if len(vehicles) <= self.SCALAR_LIMIT and lane is self.network.get_lane(lane_index):
                    return front, s_all[row] - s  # = local_xy(lane, front) - local_xy(lane, vehicle)
                return front, vehicle.lane_distance_to(front)
        return None, math.inf

    def step(self, dt: float) -> None:
        self.steps += 1
        if self.regulation_frequency and self.steps % max(1, int(1 / dt / self.regulation_frequency)) == 0:
            self.enforce_road_rules()
        for vehicle in self.vehicles:
            vehicle.step(dt)
        self.invalidate()
        self._handle_collisions(dt)

    def _handle_collisions(self, dt: float) -> None:
        """highway-env's pairwise ``handle_collisions`` (i < j), run only on pairs passing its own pre-check."""
        vehicles = self.vehicles
        n = len(vehicles)
        if n < 2:
            return
        positions = self._ensure_positions()
        if n > self.SCALAR_LIMIT:
            diagonals = np.array([v.diagonal for v in vehicles])
            speeds = np.array([v.speed for v in vehicles])
            distance = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
            reach = (diagonals[:, None] + diagonals[None, :]) / 2 + speeds[:, None] * dt
            close_i, close_j = np.nonzero(np.triu(distance <= reach, k=1))
            pairs = zip(close_i.tolist(), close_j.tolist(), strict=True)
        else:
            points = self._positions_list
            half_diagonals = [v.diagonal / 2 for v in vehicles]
            pairs = [(i, j) for i in range(n - 1) for j in range(i + 1, n)
                     if math.hypot(points[j][0] - points[i][0], points[j][1] - points[i][1])
                     <= half_diagonals[i] + half_diagonals[j] + vehicles[i].speed * dt + 1e-9]
        for i, j in pairs:
            vehicles[i].handle_collisions(vehicles[j], dt)

    # -- yielding ---------------------------------------------------------------------------------
    def predict_constant_speed(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every vehicle's positions (N, K, 2) and headings (N, K) at ``times`` along its route, at constant speed."""
        n, k = len(self.vehicles), len(times)
        positions, headings = np.empty((n, k, 2)), np.empty((n, k))
        for i, vehicle in enumerate(self.vehicles):
            positions[i], headings[i] = positions_along_route(vehicle, vehicle.speed * times)
        return positions, headings

    def conflicting_pairs(self) -> list[tuple[int, int]]:
        """Pairs (i < j) of vehicles whose constant-speed predictions overlap within the yield horizon."""
        n = len(self.vehicles)
        if n < 2:
            return []
        times = np.arange(self.PREDICTION_STEP, self.yield_horizon, self.PREDICTION_STEP)
        if times.size == 0:
            return []
        positions, headings = self.predict_constant_speed(times)
        length = Vehicle.LENGTH
        first, second = np.triu_indices(n, k=1)
        delta = positions[first] - positions[second]  # (P, K, 2) for the pairs i < j
        pair, step = np.nonzero(delta[..., 0] ** 2 + delta[..., 1] ** 2 <= length ** 2)
        if pair.size == 0:
            return []
        cand_i, cand_j = first[pair], second[pair]
        hit = rotated_rectangles_overlap(positions[cand_i, step], headings[cand_i, step], positions[cand_j, step],
                                         headings[cand_j, step], 1.5 * length, 0.9 * Vehicle.WIDTH)
        return sorted({(int(i), int(j)) for i, j in zip(cand_i[hit], cand_j[hit], strict=True)})

    @staticmethod
    def yielding_vehicle(v1: Vehicle, v2: Vehicle) -> Vehicle:
        """Who yields: the lower lane priority, or at equal priority the vehicle behind (highway-env's rule)."""
        if v1.lane.priority > v2.lane.priority:
            return v2
        if v1.lane.priority < v2.lane.priority:
            return v1
        return v1 if v1.front_distance_to(v2) > v2.front_distance_to(v1) else v2

    def enforce_road_rules(self) -> None:
        """Release the HVs that yielded at the last check, then make the HVs in new conflicts yield."""
        for vehicle in self.vehicles:
            if getattr(vehicle, "is_yielding", False):
                vehicle.target_speed = vehicle.desired_speed
                vehicle.is_yielding = False
        for i, j in self.conflicting_pairs():
            yielding = self.yielding_vehicle(self.vehicles[i], self.vehicles[j])
            if getattr(yielding, "YIELDS", False) and not yielding.crashed:
                yielding.target_speed = 0.0
                yielding.is_yielding = True
                yielding.yield_timer = 0
