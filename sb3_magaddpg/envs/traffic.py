"""The junction's road: highway-env's ``Road`` with its per-frame work done once per frame, and the HVs' rules.

- **Leaders across connected lanes** (``neighbour_vehicles``, ``front_vehicle``): a vehicle's lane, chained with
  the lanes of its route just after and just before it; the leader is the nearest vehicle ahead in that chain,
  whatever segment it is on, searched for every HV of a frame in one compiled pass
  (:mod:`sb3_magaddpg.envs.leaders`) and kept until the vehicles move. This is highway-env's
  ``Road.neighbour_vehicles`` with ``neighbour_vehicles_connected_lanes`` (its PR #667) restricted to the route:
  highway-env chains every lane leaving the end node, and on this junction the lane leaving an exit lane's end
  is the same arm's approach lane, in the other direction, so oncoming HVs became leaders at a zero gap.
  ``connected_lanes=False`` searches the vehicle's own lane only (highway-env's default).
- **Collisions** are pre-checked on centre distances, the exact polygon test runs on close pairs only.
- **Yielding** (``enforce_road_rules``), twice a second: every vehicle is predicted along its route at
  constant speed for ``yield_horizon`` seconds (highway-env's ``RegulatedRoad`` prediction, with lane geometry
  instead of deep copies of the road); for each pair whose predictions overlap, the rule of
  :mod:`sb3_magaddpg.envs.conflicts` decides who yields: a vehicle inside the pair's conflict area, or one
  that can no longer stop before it, has the right of way whatever the lane priorities; between vehicles that
  can both still stop the route priority decides. A yielding HV drives its IDM towards a virtual stopped
  vehicle at the entry of the conflict area and keeps yielding to a committed vehicle until it has cleared.
  CAVs never yield: their agent decides. ``yield_rule="lane_priority"`` is highway-env's rule instead (the
  lane priority the vehicles are on now decides; the HV's target speed becomes 0 until the next check).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle
from numba import njit

from sb3_magaddpg.envs.conflicts import (
    FOOTPRINT_MARGIN,
    ROOM_MARGIN,
    ConflictSide,
    conflict_entries,
    conflict_entries_of_pairs,
    room_decides,
    yielding_side,
)
from sb3_magaddpg.envs.geometry import JunctionNetwork, lane_table, rectangles_overlap
from sb3_magaddpg.envs.leaders import chain_neighbours
from sb3_magaddpg.envs.routes import (
    RoutePath,
    connected_on_route,
    route_path,
    route_paths,
    route_points,
    route_priority,
    shares_lane_ahead,
)
from sb3_magaddpg.envs.vehicles import advance

YIELD_RULES = ("committed", "lane_priority")
CHAIN_LENGTH = 3  # a neighbour search chains the lane and at most the route's next and previous lanes
MIN_LOOK_AHEAD = 15.0  # [m] the shortest route stretch the yielding rule looks at, even at a standstill


@njit(cache=True)
def _overlapping_pairs(positions: np.ndarray, headings: np.ndarray, reach2: float, length: float, width: float,
                       ) -> np.ndarray:
    """The pairs (i < j, in order) whose predictions (N, K, 2) and (N, K) overlap at some step (P, 2).

    At a step the centres are within ``sqrt(reach2)`` and the ``length`` x ``width`` rectangles overlap
    (:func:`~sb3_magaddpg.envs.geometry.rectangles_overlap`).
    """
    n, count = positions.shape[0], positions.shape[1]
    pairs = np.empty((max(n * (n - 1) // 2, 0), 2), dtype=np.int64)
    found = 0
    for i in range(n - 1):
        for j in range(i + 1, n):
            for k in range(count):
                dx, dy = positions[i, k, 0] - positions[j, k, 0], positions[i, k, 1] - positions[j, k, 1]
                if dx * dx + dy * dy <= reach2 and rectangles_overlap(
                        positions[i, k, 0], positions[i, k, 1], headings[i, k], positions[j, k, 0], positions[j, k, 1],
                        headings[j, k], length, width):
                    pairs[found, 0], pairs[found, 1] = i, j
                    found += 1
                    break
    return pairs[:found]


@njit(cache=True)
def _close_pairs(positions: np.ndarray, diagonals: np.ndarray, speeds: np.ndarray, dt: float) -> np.ndarray:
    """The pairs (i < j, in order) whose centres are at most ``(d_i + d_j) / 2 + |v_i| dt + 1e-9`` apart (P, 2)."""
    n = positions.shape[0]
    pairs = np.empty((max(n * (n - 1) // 2, 0), 2), dtype=np.int64)
    count = 0
    for i in range(n - 1):
        reach = diagonals[i] / 2 + abs(speeds[i]) * dt + 1e-9
        for j in range(i + 1, n):
            if math.hypot(positions[j, 0] - positions[i, 0], positions[j, 1] - positions[i, 1]) <= reach + \
                    diagonals[j] / 2:
                pairs[count, 0], pairs[count, 1] = i, j
                count += 1
    return pairs[:count]


class IntersectionRoad(Road):
    """The junction's road: cached neighbour search across connected lanes, collision pre-check, yielding rule.

    :param network: the road network (the road's ``network`` is a
        :class:`~sb3_magaddpg.envs.geometry.JunctionNetwork`, this one or one on its lanes: the vehicles placed on
        it find their lane in one compiled call)
    :param np_random: the env's random generator
    :param record_history: keep past states for rendering trajectories
    :param yield_horizon: T_h, how far ahead [s] HVs predict the others at constant speed
    :param regulation_frequency: how often [Hz] the yielding rule runs (highway-env: 2 Hz); its period is the
        HVs' response time
    :param connected_lanes: search leaders on the connected lanes too (highway-env's
        ``neighbour_vehicles_connected_lanes``)
    :param yield_rule: ``"committed"`` (see the module doc) or ``"lane_priority"`` (highway-env's rule)
    """

    PREDICTION_STEP = 0.25  # [s] as highway-env's RegulatedRoad.is_conflict_possible

    def __init__(self, network: RoadNetwork, np_random: np.random.Generator, record_history: bool = False,
                 yield_horizon: float = 3.0, regulation_frequency: int = 2, connected_lanes: bool = True,
                 yield_rule: str = "committed") -> None:
        super().__init__(network=network if isinstance(network, JunctionNetwork) else JunctionNetwork(network),
                         vehicles=[], np_random=np_random, record_history=record_history,
                         neighbour_vehicles_connected_lanes=connected_lanes)
        if yield_rule not in YIELD_RULES:
            raise ValueError(f"yield_rule must be one of {YIELD_RULES}, got {yield_rule!r}")
        self.yield_horizon = yield_horizon
        self.regulation_frequency = regulation_frequency
        self.connected_lanes = connected_lanes
        self.yield_rule = yield_rule
        self.steps = 0
        self._positions_list: list[list[float]] | None = None
        self._positions: np.ndarray | None = None
        self._index: dict[int, int] = {}
        self._neighbour_rows: dict[tuple, tuple[int, int, float]] = {}
        self._hvs_searched = False
        self._hv_queries: tuple | None = None
        self._chains: dict[tuple, tuple[float, ...]] = {}

    # -- per-frame cache of positions ------------------------------------------------------------
    def invalidate(self) -> None:
        """Drop the cached positions and neighbour searches: call it after adding, removing or moving vehicles."""
        self._positions_list = None
        self._positions = None
        self._neighbour_rows = {}
        self._hvs_searched = False

    def _ensure_positions(self) -> list[list[float]]:
        if self._positions_list is None or len(self._positions_list) != len(self.vehicles):
            self._positions_list = [v.position.tolist() for v in self.vehicles]
            self._positions = None
            self._index = {id(v): k for k, v in enumerate(self.vehicles)}
            self._neighbour_rows = {}
            self._hvs_searched = False
        return self._positions_list

    def _position_array(self) -> np.ndarray:
        """Every vehicle's position (N, 2), kept with the cached positions."""
        positions = self._ensure_positions()
        if self._positions is None:
            self._positions = np.array(positions, dtype=float).reshape(-1, 2)
        return self._positions

    def _chain(self, lane_index: LaneIndex, vehicle: Vehicle) -> tuple[float, ...]:
        """The lanes (rows of the network's lane table) searched for neighbours on ``lane_index``, then their offsets.

        highway-env's order and offsets: the lane itself; then, with connected lanes, the route's next lane at
        offset ``+length`` and the route's previous lane at offset ``-(its length)``. Three lanes (the missing
        ones as row -1), then their three offsets.
        """
        route = vehicle.route
        # the vehicle's chains per lane, valid for this road and route; highway-env pops the driven lanes off
        # the route list itself, so its length is kept beside it
        valid_for = (self, route, len(route or ()), self.connected_lanes)
        cached = vehicle.__dict__.get("_neighbour_chains")
        if cached is None or cached[0] != valid_for:
            cached = vehicle.__dict__["_neighbour_chains"] = (valid_for, {})
        chain = cached[1].get(lane_index)
        if chain is not None:
            return chain
        following, preceding = connected_on_route(vehicle, lane_index) if self.connected_lanes else (None, None)
        key = (lane_index, following, preceding)
        chain = self._chains.get(key)
        if chain is None:
            rows = lane_table(self.network).rows
            lane = self.network.get_lane(lane_index)
            lanes, offsets = [rows[id(lane)]], [0.0]
            if following is not None:
                lanes.append(rows[id(self.network.get_lane(following))])
                offsets.append(lane.length)
            if preceding is not None:
                before = self.network.get_lane(preceding)
                lanes.append(rows[id(before)])
                offsets.append(-before.length)
            missing = CHAIN_LENGTH - len(lanes)
            chain = self._chains[key] = tuple(lanes) + (-1,) * missing + tuple(offsets) + (0.0,) * missing
        cached[1][lane_index] = chain
        return chain

    def validate(self) -> None:
        """Drop the caches if the vehicle list changed or a vehicle moved since they were built.

        ``step`` drops them after moving the vehicles, so within a frame loop they stay valid; the env
        calls this once per decision, before its first frame, for whatever ran in between (the caches
        built there for the same state, the safety inspector's leader searches, are then reused).
        """
        if self._positions_list is None:
            return
        vehicles, cached, index = self.vehicles, self._positions_list, self._index
        if len(cached) != len(vehicles) or any(
                index.get(id(vehicle)) != k or cached[k] != vehicle.position.tolist()
                for k, vehicle in enumerate(vehicles)):
            self.invalidate()

    def act(self) -> None:
        for vehicle in self.vehicles:
            vehicle.act()

    def _neighbours(self, vehicle: Vehicle, lane_index: LaneIndex) -> tuple[int, int, float]:
        """Rows (into ``vehicles``) of the vehicle's front and rear neighbours on the lane's chain (-1: none), and
        the front's distance along the lane (``inf``: none).

        The first search of a frame runs the search of every HV on its own lane first (the HVs' IDM needs their
        leaders at every frame), all in one compiled pass (:func:`sb3_magaddpg.envs.leaders.chain_neighbours`);
        the results are kept until the vehicles move.
        """
        self._ensure_positions()
        if not self._hvs_searched:
            self._search_hvs()
        key = (id(vehicle), lane_index)
        found = self._neighbour_rows.get(key)
        if found is None:
            self.search_neighbours([(vehicle, lane_index)])
            found = self._neighbour_rows[key]
        return found

    def search_neighbours(self, queries: list[tuple[Vehicle, LaneIndex]]) -> None:
        """Run the searches ``(vehicle, lane index)`` not kept yet in one compiled call, into the kept results
        (:meth:`front_vehicle` and :meth:`neighbour_vehicles` then read them while the vehicles stay)."""
        self._ensure_positions()
        if not self._hvs_searched:
            self._search_hvs()
        missing = list({(id(vehicle), lane_index): (vehicle, lane_index) for vehicle, lane_index in queries
                        if (id(vehicle), lane_index) not in self._neighbour_rows}.values())
        if missing:
            found = zip(*self._search(missing), strict=True)
            self._neighbour_rows.update(zip(((id(vehicle), lane_index) for vehicle, lane_index in missing), found,
                                            strict=True))

    def _search_hvs(self) -> None:
        """Every HV's search on its own lane, in one compiled call, into the kept results.

        The queries' arrays are kept while the vehicles, their rows, lanes and routes and the search setting stay (a
        route is only ever shortened, by highway-env's ``next_lane``, so its length tells whether it changed).
        """
        self._hvs_searched = True
        state = [self.connected_lanes] + [(k, vehicle, vehicle.lane_index, vehicle.route, len(vehicle.route or ()))
                 for k, vehicle in enumerate(self.vehicles)
                 if not getattr(vehicle, "is_cav", False) and vehicle.lane_index]
        if len(state) == 1:
            return
        cached = self._hv_queries
        if cached is None or cached[0] != state:
            hvs = state[1:]
            chains = np.array([self._chain(lane_index, vehicle) for _, vehicle, lane_index, _, _ in hvs], dtype=float)
            count = len(hvs)
            cached = self._hv_queries = (
                state, [(id(vehicle), lane_index) for _, vehicle, lane_index, _, _ in hvs],
                chains[:, :CHAIN_LENGTH].astype(np.int64), np.ascontiguousarray(chains[:, CHAIN_LENGTH:]),
                np.array([k for k, *_ in hvs], dtype=np.int64), np.zeros((count, 2)),  # (every HV on the road)
                np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64), np.empty(count))  # the results
        _, keys, lanes, offsets, rows, own_positions, fronts, rears, gaps = cached
        chain_neighbours(lane_table(self.network), self._position_array(), lanes, offsets, rows, own_positions,
                         fronts, rears, gaps)
        self._neighbour_rows.update(zip(keys, zip(fronts.tolist(), rears.tolist(), gaps.tolist(), strict=True),
                                        strict=True))

    def _search(self, queries: list[tuple[Vehicle, LaneIndex]]) -> tuple[list[int], list[int], list[float]]:
        """The front and rear rows and the front gap of each ``(vehicle, lane index)`` search along its chain."""
        vehicles, index = self.vehicles, self._index
        chains = np.array([self._chain(lane_index, vehicle) for vehicle, lane_index in queries], dtype=float)
        own_rows = [k if k >= 0 and vehicles[k] is vehicle else -1
                    for k, vehicle in ((index.get(id(vehicle), -1), vehicle) for vehicle, _ in queries)]
        own_positions = [query[0].position.tolist() if k < 0 else (0.0, 0.0)  # (on the road: its row's)
                         for k, query in zip(own_rows, queries, strict=True)]
        count = len(queries)
        fronts, rears, gaps = np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64), np.empty(count)
        chain_neighbours(lane_table(self.network), self._position_array(), chains[:, :CHAIN_LENGTH].astype(np.int64),
                         np.ascontiguousarray(chains[:, CHAIN_LENGTH:]), np.array(own_rows, dtype=np.int64),
                         np.array(own_positions, dtype=float).reshape(-1, 2), fronts, rears, gaps)
        return fronts.tolist(), rears.tolist(), gaps.tolist()

    def neighbour_vehicles(
        self, vehicle: Vehicle, lane_index: LaneIndex = None
    ) -> tuple[Vehicle | None, Vehicle | None]:
        """The vehicles just ahead of and just behind ``vehicle``, projected on ``lane_index`` (its lane by default).

        Same result as highway-env's ``Road.neighbour_vehicles`` (with the same ``connected_lanes`` setting) on the
        lanes of the vehicle's route: among the vehicles on the lane or its connected lanes (1 m lateral margin),
        the nearest with a coordinate >= the vehicle's, and the nearest with a smaller one.
        """
        lane_index = lane_index or vehicle.lane_index
        if not lane_index or vehicle is None:
            return None, None
        front, rear, _ = self._neighbours(vehicle, lane_index)
        return (self.vehicles[front] if front >= 0 else None, self.vehicles[rear] if rear >= 0 else None)

    def front_vehicle(self, vehicle: Vehicle, lane_index: LaneIndex = None) -> tuple[Vehicle | None, float]:
        """The leader on ``lane_index`` (own lane by default, connected lanes included) and the gap, ``inf`` if none.

        The HVs' IDM inputs: ``neighbour_vehicles(vehicle, lane_index)[0]`` and ``vehicle.lane_distance_to(leader)``,
        the gap centre to centre along the vehicle's own lane (extended past its end for a leader on the next
        segment), as highway-env's IDM measures it.
        """
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, math.inf
        row, _, gap = self._neighbours(vehicle, lane_index)
        if row < 0:
            return None, math.inf
        front = self.vehicles[row]
        # the search measured the gap along the lane searched: the vehicle's own lane, unless another was asked for
        return front, gap if lane_index == vehicle.lane_index else vehicle.lane_distance_to(front)

    def step(self, dt: float) -> None:
        self.steps += 1
        if self.regulation_frequency and self.steps % max(1, int(1 / dt / self.regulation_frequency)) == 0:
            self.enforce_road_rules()
        positions = advance(self.vehicles, dt)
        self.invalidate()
        self._positions_list, self._positions = positions.tolist(), positions
        self._index = {id(v): k for k, v in enumerate(self.vehicles)}
        self._handle_collisions(dt)

    def _handle_collisions(self, dt: float) -> None:
        """highway-env's pairwise ``handle_collisions`` (i < j), run only on the pairs passing its own pre-check.

        The pre-check (:func:`_close_pairs`, compiled): centres no farther apart than the two half diagonals plus
        the first vehicle's travel in ``dt``, with 1e-9 m of slack, so that no pair highway-env's
        ``_is_colliding`` would test is left out (a pair it would not test it leaves alone). The collisions move
        no vehicle, so the pairs are all found first.
        """
        vehicles = self.vehicles
        if len(vehicles) < 2:
            return
        pairs = _close_pairs(self._position_array(), np.array([v.diagonal for v in vehicles], dtype=float),
                             np.array([v.speed for v in vehicles], dtype=float), dt)
        for i, j in pairs.tolist():
            vehicles[i].handle_collisions(vehicles[j], dt)

    # -- yielding ---------------------------------------------------------------------------------
    def predict_constant_speed(self, times: np.ndarray, speeds: dict[int, float] | None = None,
                               ) -> tuple[np.ndarray, np.ndarray]:
        """Every vehicle's positions (N, K, 2) and headings (N, K) at ``times`` along its route, at constant speed.

        :param times: prediction times [s]
        :param speeds: Python id of a vehicle -> the speed its prediction uses (default: its own speed)
        """
        speeds = speeds or {}
        rates = np.array([max(speeds.get(id(v), v.speed), 0.0) for v in self.vehicles], dtype=float)
        return route_points(self.vehicles, rates[:, None] * np.asarray(times, dtype=float)[None, :])

    def conflicting_pairs(self, speeds: dict[int, float] | None = None) -> list[tuple[int, int]]:
        """Pairs (i < j) of vehicles whose constant-speed predictions overlap within the yield horizon.

        highway-env's ``RegulatedRoad`` test (predictions every 0.25 s up to ``yield_horizon``, centres within a
        vehicle length and 1.5 L x 0.9 W rectangles overlapping) for the ``lane_priority`` rule. The
        ``committed`` rule tests the vehicles' footprints (their rectangles grown by ``FOOTPRINT_MARGIN``) from
        the current positions on: highway-env's narrow rectangles miss a vehicle that turns beside the lane, or
        stands across it, and brushes the passing one. ``speeds`` overrides some vehicles' prediction speeds
        (:meth:`predict_constant_speed`).
        """
        n = len(self.vehicles)
        if n < 2:
            return []
        if self.yield_rule == "lane_priority":
            start, length, width = self.PREDICTION_STEP, 1.5 * Vehicle.LENGTH, 0.9 * Vehicle.WIDTH
            reach = Vehicle.LENGTH
        else:
            start = 0.0
            length, width = Vehicle.LENGTH + 2 * FOOTPRINT_MARGIN, Vehicle.WIDTH + 2 * FOOTPRINT_MARGIN
            reach = math.hypot(length, width)
        times = np.arange(start, self.yield_horizon, self.PREDICTION_STEP)
        if times.size == 0:
            return []
        positions, headings = self.predict_constant_speed(times, speeds)
        return [(i, j) for i, j in _overlapping_pairs(positions, headings, reach ** 2, length, width).tolist()]

    @staticmethod
    def lane_priority_yielder(v1: Vehicle, v2: Vehicle) -> Vehicle:
        """highway-env's rule: the lower priority of the current lanes yields; at equal priority the one behind."""
        if v1.lane.priority > v2.lane.priority:
            return v2
        if v1.lane.priority < v2.lane.priority:
            return v1
        return v1 if v1.front_distance_to(v2) > v2.front_distance_to(v1) else v2

    def look_ahead(self, vehicle: Vehicle) -> float:
        """The stretch of route [m] the yielding rule looks at: the distance covered in the horizon, plus a length."""
        return max(max(vehicle.speed, 0.0) * self.yield_horizon, MIN_LOOK_AHEAD) + Vehicle.LENGTH

    def conflict_side(self, vehicle: Vehicle, entry: float, other: Vehicle, room: float = math.inf) -> ConflictSide:
        """``vehicle`` as the yielding rule sees it beside ``other``, ``entry`` metres from their conflict area.

        Braking limit: a CAV's ``max_braking``, an HV's ``ACC_MAX`` (the bound on every IDM command). Response
        time: an HV's is the rule's period (it acts at the next check), a CAV's 0 (its inspector acts at once).
        ``room``: how far it can drive before touching ``other`` where that one would stand if it braked now.
        """
        is_cav = getattr(vehicle, "is_cav", False)
        braking = float(getattr(vehicle, "max_braking", 0.0) or getattr(vehicle, "ACC_MAX", 6.0))
        response = 0.0 if is_cav else 1.0 / self.regulation_frequency
        return ConflictSide(entry=entry, speed=max(float(vehicle.speed), 0.0), braking=braking,
                            response_time=response, priority=route_priority(vehicle), room=room)

    def _path(self, vehicle: Vehicle, paths: dict[int, RoutePath]) -> RoutePath:
        path = paths.get(id(vehicle))
        if path is None:
            path = paths[id(vehicle)] = route_path(vehicle, self.look_ahead(vehicle))
        return path

    def fill_paths(self, vehicles: list[Vehicle], paths: dict[int, RoutePath]) -> None:
        """The route stretches of ``vehicles`` missing from ``paths`` (the cache of :meth:`pair_sides`), in one pass."""
        missing = list({id(v): v for v in vehicles if id(v) not in paths}.values())
        for vehicle, path in zip(missing, route_paths(missing, [self.look_ahead(v) for v in missing]), strict=True):
            paths[id(vehicle)] = path

    def pair_entries(self, firsts: list[Vehicle], seconds: list[Vehicle], paths: dict[int, RoutePath]) -> np.ndarray:
        """(A, B, 2) the entry distances :meth:`pair_sides` reads for each pair ``(firsts[a], seconds[b])`` (the
        ``conflict_entries`` of their route stretches; ``inf``: the routes do not meet within them), all pairs in
        one compiled call.

        ``paths`` is :meth:`pair_sides`'s cache of the stretches; the missing ones are sampled (:meth:`fill_paths`).
        """
        self.fill_paths(firsts + seconds, paths)
        pairs = [(a, len(firsts) + b) for a in range(len(firsts)) for b in range(len(seconds))]
        entries = conflict_entries_of_pairs([paths[id(vehicle)] for vehicle in firsts + seconds], pairs)
        return entries.reshape(len(firsts), len(seconds), 2)

    def pair_sides(self, a: Vehicle, b: Vehicle, paths: dict[int, RoutePath] | None = None,
                   ) -> tuple[ConflictSide, ConflictSide] | None:
        """The pair ``(a, b)`` as the yielding rule sees it, ``None`` when one follows the other on a shared lane.

        ``paths`` caches the vehicles' route stretches for one check. Where rule 1 of
        :func:`~sb3_magaddpg.envs.conflicts.yielding_side` applies (one inside, the other inside or committed),
        each side's ``room`` is filled in: the distance it can drive before its body touches the other's (grown
        by ``ROOM_MARGIN``) where that one would stand if it braked now.
        """
        if shares_lane_ahead(a, b):
            return None
        paths = {} if paths is None else paths
        path_a, path_b = self._path(a, paths), self._path(b, paths)
        entry_a, entry_b = conflict_entries(path_a, path_b)
        side_a, side_b = self.conflict_side(a, entry_a, b), self.conflict_side(b, entry_b, a)
        if room_decides(side_a, side_b):
            # where the other would stand if it yielded (braking now), with a smaller margin than the area's (that
            # is the buffer for entering it; inside, what counts is whether a vehicle gets out)
            side_a = replace(side_a, room=conflict_entries(path_a, path_b.at(side_b.stop), ROOM_MARGIN)[0])
            side_b = replace(side_b, room=conflict_entries(path_b, path_a.at(side_a.stop), ROOM_MARGIN)[0])
        return side_a, side_b

    def yield_decision(self, a: Vehicle, b: Vehicle, paths: dict[int, RoutePath] | None = None,
                       ) -> tuple[Vehicle, Vehicle, float] | None:
        """Who yields in the pair ``(a, b)`` by the committed rule: ``(yielding, other, entry distance)`` or ``None``.

        ``None`` when one follows the other on a shared lane (car following is IDM's job) or their routes do not
        meet within the looked-at stretches.
        """
        decisions = self._pair_decisions(a, b, paths)
        return decisions[0] if decisions else None

    def _pair_decisions(self, a: Vehicle, b: Vehicle, paths: dict[int, RoutePath] | None = None,
                        ) -> list[tuple[Vehicle, Vehicle, float]]:
        """The pair's yield decision and, where both are inside and the one with the right of way has no free way
        either (rule 1, its ``room`` finite), its hold: it drives on only up to where it would touch the yielding
        one. (Not where the yielding one is still outside: the one inside drives on and clears the area.)"""
        sides = self.pair_sides(a, b, paths)
        side = None if sides is None else yielding_side(*sides)
        if side is None:
            return []
        (yielder, yielding), (keeper, keeping) = ((a, sides[0]), (b, sides[1])) if side == 0 else \
            ((b, sides[1]), (a, sides[0]))
        decisions = [(yielder, keeper, yielding.entry)]
        if keeping.inside and yielding.inside and math.isfinite(keeping.room):
            decisions.append((keeper, yielder, keeping.room))
        return decisions

    def yield_decisions(self, pairs: list[tuple[int, int]] | None = None, paths: dict[int, RoutePath] | None = None,
                        ) -> list[tuple[Vehicle, Vehicle, float]]:
        """The committed rule on the conflicting pairs (``conflicting_pairs()`` by default), CAVs included.

        Each decision is ``(yielding vehicle, the vehicle it yields to, the distance it may still drive)``: to
        their conflict area, or for a hold (both inside, neither way free: rule 1) to where it would touch the
        other.
        """
        vehicles = self.vehicles
        paths = {} if paths is None else paths
        pairs = self.conflicting_pairs() if pairs is None else pairs
        self.fill_paths([vehicles[k] for pair in pairs for k in pair], paths)
        decisions = []
        for i, j in pairs:
            decisions += self._pair_decisions(vehicles[i], vehicles[j], paths)
        return decisions

    def _still_blocked(self, vehicle: Vehicle, other: Any, paths: dict[int, RoutePath]) -> float | None:
        """The entry distance if ``vehicle`` must keep yielding to ``other`` (on the road, committed), else None."""
        sides = self.pair_sides(vehicle, other, paths)
        if sides is None or not sides[1].committed or yielding_side(*sides) != 0:
            return None
        return sides[0].entry

    def enforce_road_rules(self) -> None:
        """Release the HVs that yielded at the last check, then make the HVs in conflicts yield (see the module doc)."""
        yielded = {}
        for vehicle in self.vehicles:
            if getattr(vehicle, "is_yielding", False):
                yielded[id(vehicle)] = getattr(vehicle, "yield_to", None)
                vehicle.release()
        if self.yield_rule == "lane_priority":
            for i, j in self.conflicting_pairs():
                yielding = self.lane_priority_yielder(self.vehicles[i], self.vehicles[j])
                if getattr(yielding, "YIELDS", False) and not yielding.crashed:
                    yielding.yield_target_speed()
            return
        vehicles = self.vehicles
        pairs = [(i, j) for i, j in self.conflicting_pairs()  # only pairs where an HV may have to yield
                 if any(getattr(vehicles[k], "YIELDS", False) and not vehicles[k].crashed for k in (i, j))]
        present = {id(v) for v in vehicles}
        last = [(vehicle, yielded[id(vehicle)]) for vehicle in vehicles  # last check's yields to vehicles still here
                if id(yielded.get(id(vehicle))) in present and not vehicle.crashed]
        paths: dict[int, RoutePath] = {}  # each vehicle's route stretch, sampled once per check
        self.fill_paths([vehicles[k] for pair in pairs for k in pair] + [v for pair in last for v in pair], paths)
        for yielding, other, entry in self.yield_decisions(pairs, paths=paths):
            if getattr(yielding, "YIELDS", False) and not yielding.crashed:
                yielding.yield_before(entry, other)
        kept = [(vehicle, other) for vehicle, other in last if getattr(vehicle, "yield_to", None) is not other]
        for vehicle, other in kept:  # keep waiting for a committed vehicle until it has cleared the area
            entry = self._still_blocked(vehicle, other, paths)
            if entry is not None:
                vehicle.yield_before(entry, other)
