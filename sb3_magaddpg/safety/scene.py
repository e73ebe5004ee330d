"""The inspector's scene gathered from the simulator in one vectorised pass (the wrapper's step 1).

:func:`gather_paths` returns what ``CAVIntersectionEnv.vehicle_paths`` returns (same keys, same
meaning) but evaluates the lane geometry of all vehicles and path points at once: per vehicle only
its route ahead, its lane coordinate and its leader are looked up in Python, the positions along the
routes are closed-form lane formulas on (N, P) arrays (``StraightLane``: ``start + s * direction``;
``CircularLane``: ``center + radius * (cos phi, sin phi)``, ``phi = direction * s / radius +
start_phase``, i.e. highway-env's ``lane.position(s, 0)``). Lanes of another type fall back to the
env's per-vehicle ``positions_along_route``. The result equals ``vehicle_paths`` to float rounding
(``tests/test_inspector_fast.py``).

:func:`gather_routes` (the table method's scene; :func:`route_rows`, the same as Python lists) reads
per vehicle its route id and offset (cached on the vehicle), its lane coordinate (kept by its last lane
choice) and speed; :func:`hv_model_table` the IDM parameters and leaders of the HVs the inspector
predicts only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, StraightLane

from sb3_magaddpg.envs.geometry import local_xy
from sb3_magaddpg.envs.routes import positions_along_route, route_ahead
from sb3_magaddpg.safety.routes import RouteTables

_STRAIGHT, _CIRCULAR = 0.0, 1.0
_MODEL_KEYS = ("v0", "a", "b", "time_headway", "d0", "delta", "leader_gap", "leader_speed")
_NO_MODEL = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.inf, 0.0)  # a CAV row of hv_models: zeros, no leader


def _lane_row(lane: AbstractLane) -> tuple[float, ...] | None:
    """(kind, x0 or cx, y0 or cy, ux or radius, uy or direction, start_phase, length), cached on the lane."""
    row = lane.__dict__.get("_inspector_row", False)
    if row is False:
        if type(lane) is StraightLane:
            row = (_STRAIGHT, *map(float, lane.start), *map(float, lane.direction), 0.0, float(lane.length))
        elif type(lane) is CircularLane:
            row = (_CIRCULAR, *map(float, lane.center), float(lane.radius), float(lane.direction),
                   float(lane.start_phase), float(lane.length))
        else:
            row = None
        lane._inspector_row = row
    return row


def route_positions(vehicles: list[Any], distances: np.ndarray) -> np.ndarray:
    """Positions (N, P, 2) at ``distances`` (P,) metres ahead along each vehicle's route.

    The same points as ``positions_along_route`` (the route's lanes in turn from the vehicle's
    longitudinal coordinate on its lane; past the route's end the last lane is extended).
    """
    distances = np.asarray(distances, dtype=float)
    n, p = len(vehicles), distances.shape[0]
    out = np.empty((n, p, 2))
    if n == 0:
        return out
    routes, starts, fallback = [], [], []
    for k, vehicle in enumerate(vehicles):
        network = vehicle.road.network
        rows = [_lane_row(network.get_lane(index)) for index in route_ahead(vehicle)]
        if any(row is None for row in rows):
            fallback.append(k)
            rows = [(_STRAIGHT, 0.0, 0.0, 1.0, 0.0, 0.0, np.inf)]
            starts.append(0.0)
        else:
            x, y = vehicle.position
            starts.append(local_xy(network.get_lane(vehicle.lane_index), float(x), float(y))[0])
        routes.append(rows)
    depth = max(len(rows) for rows in routes)
    table = np.zeros((n, depth, 7))
    table[:, :, 6] = np.inf  # padding lanes are never reached
    for k, rows in enumerate(routes):
        table[k, : len(rows)] = rows
        table[k, len(rows) - 1, 6] = np.inf  # the last lane is extended past its end
    s = np.asarray(starts)[:, None] + distances[None, :]  # (N, P) along the route
    ends = np.cumsum(table[:, :, 6], axis=1)  # (N, depth)
    lane = (s[:, :, None] > ends[:, None, :]).sum(axis=2)  # lanes passed: the first with s <= its end
    before = np.concatenate([np.zeros((n, 1)), ends[:, :-1]], axis=1)
    rows = np.arange(n)[:, None]
    local = s - np.where(lane > 0, before[rows, lane], 0.0)
    f = table[rows, lane]  # (N, P, 7)
    circular = f[..., 0] == _CIRCULAR
    phi = f[..., 4] * local / np.where(circular, f[..., 3], 1.0) + f[..., 5]
    out[..., 0] = np.where(circular, f[..., 1] + f[..., 3] * np.cos(phi), f[..., 1] + local * f[..., 3])
    out[..., 1] = np.where(circular, f[..., 2] + f[..., 3] * np.sin(phi), f[..., 2] + local * f[..., 4])
    for k in fallback:
        out[k] = positions_along_route(vehicles[k], distances)[0]
    return out


def gather_paths(env: Any, path_length: float = 40.0, points: int = 41) -> dict[str, np.ndarray]:
    """``env.vehicle_paths(path_length, points)`` computed in one vectorised pass (same keys and values).

    :param env: the ``CAVIntersectionEnv`` (unwrapped)
    :param path_length: metres of route ahead to sample
    :param points: samples along it (point 0 is the vehicle's own position on its lane)
    :return: ``ids, is_cav, path_xy (N, P, 2), path_s (N, P), speed, v0, a, b, time_headway, d0, delta,
        leader_gap, leader_speed`` (see ``vehicle_paths``)
    """
    vehicles = env.road.vehicles
    n = len(vehicles)
    distances = np.linspace(0.0, path_length, points)
    return {
        "ids": np.array([v.vehicle_id for v in vehicles], dtype=np.int64),
        "is_cav": np.array([v.is_cav for v in vehicles], dtype=bool),
        "path_xy": route_positions(vehicles, distances),
        "path_s": np.broadcast_to(distances, (n, points)).copy(),
        "speed": np.array([max(v.speed, 0.0) for v in vehicles], dtype=float),
        **hv_models(env, np.arange(n)),
    }


def vehicle_route(vehicle: Any, tables: RouteTables) -> tuple[int, float]:
    """The route id (in ``tables``) of a vehicle and the offset of its current lane along that route [m].

    The route is the lanes of ``vehicle.route`` before the current lane (ids left open resolved to the
    current lane id, as ``route_ahead`` does ahead), then ``route_ahead(vehicle)``: a straight-going
    HV changing lanes on the approach moves to the route of its new lane. Cached on the vehicle until
    its lane or route changes, and per network by lane and route. A route with lanes of another type than
    straight or circular: ``(-1, 0)``.
    """
    current, route_list = vehicle.lane_index, vehicle.route
    cached = vehicle.__dict__.get("_inspector_route")
    if (cached is not None and cached[1] is route_list and cached[0] == current
            and cached[2] == len(route_list or ()) and cached[3] == tables.uid):
        return cached[4], cached[5]
    network = vehicle.road.network
    route = list(route_list or [])
    # per network, the answers by (tables, lane, route): a vehicle's lane change or route step, seen before
    seen = network.__dict__.setdefault("_inspector_vehicle_routes", {})
    seen_key = (tables.uid, current, tuple(route))
    try:
        answer = seen.get(seen_key)
        if answer is None:
            answer = seen[seen_key] = _vehicle_route(vehicle, network, current, route, tables)
    except TypeError:  # a route of unhashable lane indices: not memoised
        answer = _vehicle_route(vehicle, network, current, route, tables)
    rid, offset = answer
    # the route list itself (not its id: a freed list's id can be reused by the next one)
    vehicle._inspector_route = (current, route_list, len(route), tables.uid, rid, offset)
    return rid, offset


def _vehicle_route(vehicle: Any, network: Any, current: tuple, route: list, tables: RouteTables) -> tuple[int, float]:
    """:func:`vehicle_route` computed (``route``: the vehicle's route as a list)."""
    start = next((k for k, index in enumerate(route) if index[:2] == current[:2]), 0)
    before = [(f, t, current[2] if i is None else i) for f, t, i in route[:start]]
    if any(i >= len(network.graph.get(f, {}).get(t, ())) for f, t, i in before) or (
            before and before[-1][1] != current[0]):
        before = []
    indices = tuple(before + route_ahead(vehicle))
    # per network, the registered routes by their lanes' indices (hashing the lanes' geometry costs more)
    known = network.__dict__.setdefault("_inspector_routes", {})
    entry = known.get((tables.uid, indices))
    if entry is None:
        lanes = [network.get_lane(index) for index in indices]
        rows = tuple(_lane_row(lane) for lane in lanes)
        if any(row is None for row in rows):
            entry = (-1, [0.0] * len(lanes))
        else:
            starts, total = [], 0.0
            for lane in lanes:
                starts.append(total)
                total += lane.length
            entry = (tables.route_id(rows), starts)
        known[(tables.uid, indices)] = entry
    return entry[0], (entry[1][len(before)] if entry[0] >= 0 else 0.0)


def route_rows(vehicles: list[Any], tables: RouteTables) -> tuple[list[int], list[int], list[float], list[float],
                                                                   list[int]] | None:
    """:func:`gather_routes` as Python lists: ``ids, route, s, speed`` per vehicle, and the rows of crashed CAVs.

    None if a route cannot be tabulated.
    """
    ids, route, s, speed, static = [], [], [], [], []
    tables_id = tables.uid
    for k, vehicle in enumerate(vehicles):
        # vehicle_route's cache test inlined (the common case), else vehicle_route itself
        cached, route_list = vehicle.__dict__.get("_inspector_route"), vehicle.route
        if (cached is not None and cached[1] is route_list and cached[0] == vehicle.lane_index
                and cached[2] == len(route_list or ()) and cached[3] == tables_id):
            rid, offset = cached[4], cached[5]
        else:
            rid, offset = vehicle_route(vehicle, tables)
        if rid < 0:
            return None
        ids.append(vehicle.vehicle_id)
        route.append(rid)
        s.append(offset + vehicle.lane_coordinate())
        speed.append(max(vehicle.speed, 0.0))
        if vehicle.crashed and vehicle.is_cav:
            static.append(k)
    return ids, route, s, speed, static


def gather_routes(env: Any, tables: RouteTables, models: bool = True) -> dict[str, np.ndarray] | None:
    """Every vehicle's route id and arc length along it, with the keys of :func:`gather_paths` but the paths.

    :param env: the ``CAVIntersectionEnv`` (unwrapped)
    :param tables: the route registry
    :param models: also gather the HVs' IDM parameters and leaders (else see :func:`hv_models`)
    :return: ``ids, is_cav, crashed, route (N,) int, s (N,)`` (arc length of the vehicle along its
        route, from its longitudinal coordinate on its lane), ``speed`` and, with ``models``, the IDM
        columns, ``leader_gap``, ``leader_speed``; None if a route cannot be tabulated (use
        :func:`gather_paths`)
    """
    vehicles = env.road.vehicles
    rows = route_rows(vehicles, tables)
    if rows is None:
        return None
    ids, route, s, speed, _ = rows
    out = {
        "ids": np.array(ids, dtype=np.int64), "is_cav": np.array([v.is_cav for v in vehicles], dtype=bool),
        "crashed": np.array([v.crashed for v in vehicles], dtype=bool), "route": np.array(route, dtype=np.int64),
        "s": np.array(s, dtype=float), "speed": np.array(speed, dtype=float),
    }
    if models:
        out.update(hv_models(env, np.flatnonzero(~out["is_cav"])))
    return out


def hv_models(env: Any, rows: np.ndarray) -> dict[str, np.ndarray]:
    """IDM parameters and leader (gap, speed) of the vehicles ``rows`` of ``env.road.vehicles``.

    As :func:`gather_paths` (zeros and no leader for CAV rows): ``v0, a, b, time_headway, d0, delta,
    leader_gap, leader_speed``, each (len(rows),).
    """
    return dict(zip(_MODEL_KEYS, hv_model_table(env, rows), strict=True))


def hv_model_table(env: Any, rows: np.ndarray | list[int]) -> np.ndarray:
    """:func:`hv_models` as one (8, len(rows)) array, its keys in order."""
    return np.array(hv_model_rows(env, rows), dtype=float).reshape(-1, 8).T


def hv_model_rows(env: Any, rows: np.ndarray | list[int]) -> list[tuple[float, ...]]:
    """:func:`hv_models` per vehicle: ``(v0, a, b, time_headway, d0, delta, leader_gap, leader_speed)`` floats.

    The leader is ``road.neighbour_vehicles(vehicle)[0]``, the gap ``vehicle.lane_distance_to(leader)``
    (with the env's road, both from its ``front_vehicle``: the same vehicle and floats).
    """
    road = env.road
    vehicles = road.vehicles
    front_vehicle = getattr(road, "front_vehicle", None)
    values = []
    for row in (rows if isinstance(rows, list) else np.asarray(rows, dtype=int).tolist()):
        vehicle = vehicles[row]
        if vehicle.is_cav:
            values.append(_NO_MODEL)
            continue
        if front_vehicle is not None:
            front, gap = front_vehicle(vehicle)
        else:
            front, _ = road.neighbour_vehicles(vehicle)
            gap = np.inf
            if front is not None:  # vehicle.lane_distance_to(front) (the same floats, without numpy's overhead)
                lane = vehicle.lane
                gap = local_xy(lane, *front.position.tolist())[0] - local_xy(lane, *vehicle.position.tolist())[0]
        values.append((vehicle.target_speed, vehicle.COMFORT_ACC_MAX, -vehicle.COMFORT_ACC_MIN, vehicle.TIME_WANTED,
                       vehicle.DISTANCE_WANTED, vehicle.DELTA, gap, 0.0 if front is None else front.speed))
    return values
