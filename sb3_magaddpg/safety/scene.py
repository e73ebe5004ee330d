"""The inspector's scene: every vehicle on the road as arrays, and how to read it from the simulator.

A :class:`Scene` is all Algorithm 2 needs, with no simulator object in it (so the inspector is testable on
hand-made scenes): one row per vehicle (CAVs, HVs, crashed vehicles), its route ahead sampled every ``ds``
metres (the route geometry of :func:`sb3_magaddpg.envs.routes.route_points`), its speed and footprint, and
for the HVs what the simulator moves them by: the IDM parameters of their driver style, their leader
along the route (the road's connected-lane search), and the conflict area they are yielding before (the
road's yielding rule), if any. :func:`gather_scene` reads one from the env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_magaddpg.envs.conflicts import VEHICLE_LENGTH, VEHICLE_WIDTH, conflict_entries
from sb3_magaddpg.envs.routes import (
    RoutePath,
    box_exit,
    cut_paths,
    drives_on_from,
    path_distances,
    route_points,
    shares_lane_ahead,
)

POSE_SPEED = 2.0  # [m/s] from this speed on an HV's route is its lane's centre line (posed_route)
CAV, HV, STATIC = 0, 1, 2  # Scene.kind: a CAV (plans from the inspector), an HV (IDM), a crashed vehicle
BEHIND = 3.0  # [m] of route sampled behind each vehicle (its rear footprint circle; a whole number of samples)
# [m] grown on every side of a CAV's rectangle where the CAVs' conflict areas are looked for: the inspector's
# footprint, two circles of radius sqrt((L/4)^2 + (W/2)^2) that reach 0.6 m beyond a 5 m x 2 m car's sides, and
# half its 0.5 m margin. A CAV that stops before such an area is no conflict point for the others' plans.
ENTRY_MARGIN = math.hypot(VEHICLE_LENGTH / 4.0, VEHICLE_WIDTH / 2.0) - VEHICLE_WIDTH / 2.0 + 0.25


@dataclass
class Scene:
    """Every vehicle on the road now, one row each.

    :param distances: (P,) distances along the routes of the samples, uniform: ``distances[0] + k ds`` [m]
        (negative = behind the vehicle)
    :param path_xy: (N, P, 2) route points at ``distances`` from each vehicle's position [m]
    :param path_heading: (N, P) lane headings there [rad]
    :param speed: (N,) speeds [m/s]
    :param kind: (N,) :data:`CAV`, :data:`HV` or :data:`STATIC` (crashed: stays where it is)
    :param length: (N,) [m], default 5
    :param width: (N,) [m], default 2
    :param idm: (N, 5) HV rows: desired speed v0, a, b (> 0), T, d0 (centre to centre); other rows unused
    :param delta: (N,) IDM exponent (HV rows)
    :param accel_bound: (N,) HV rows: the bound on every command, the braking limit [m/s^2]
    :param leader: (N,) row of the vehicle ahead along the route (the road's leader search), -1 none
    :param leader_gap: (N,) centre-to-centre gap to it along the road [m] (``inf`` none)
    :param following: (N,) the row drives behind its leader on a lane of the leader's route, or on the lane the
        leader has just left for the junction (car following); ``False`` where the leader only stands on its lane
        while crossing it (default: every row with a leader)
    :param stop_gap: (N,) HV rows yielding: distance ahead of the virtual stopped car at their conflict area's
        entry [m] (``inf``: not yielding)
    :param stop_for: (N,) the row of the vehicle it yields to (-1 none)
    :param stop_clear: (N,) distance that vehicle has to travel to have cleared the area [m] (the yield ends)
    :param cav_rows: (N_cav,) the CAVs' rows
    :param cav_entries: (N_cav, N_cav) distance of CAV i to its conflict area with CAV j [m] (0 inside, ``inf``
        none or one follows the other on a shared lane), footprints grown by :data:`ENTRY_MARGIN`; default from
        the paths (no follower exclusion)
    :param hv_entries: (N_cav, N) distance of CAV i to its conflict area with row k where k is an HV *committed*
        to that area by the road's rule (it can no longer stop before it, or is inside) and CAV i is not [m]
        (``inf`` elsewhere; default ``inf``): the HV has the right of way there, and the CAV must not stand in it
    :param ids: (N,) vehicle identities (default ``arange(N)``)
    :param box_exit: (N_cav,) how far each CAV drives along its route until its footprint (grown by
        :data:`ENTRY_MARGIN`) has left the junction box [m] (<= 0: out; default 0): where a go plan may brake
    """

    distances: np.ndarray
    path_xy: np.ndarray
    path_heading: np.ndarray
    speed: np.ndarray
    kind: np.ndarray
    length: np.ndarray | None = None
    width: np.ndarray | None = None
    idm: np.ndarray | None = None
    delta: np.ndarray | None = None
    accel_bound: np.ndarray | None = None
    leader: np.ndarray | None = None
    leader_gap: np.ndarray | None = None
    following: np.ndarray | None = None
    stop_gap: np.ndarray | None = None
    stop_for: np.ndarray | None = None
    stop_clear: np.ndarray | None = None
    cav_rows: np.ndarray | None = None
    cav_entries: np.ndarray | None = None
    hv_entries: np.ndarray | None = None
    ids: np.ndarray | None = None
    box_exit: np.ndarray | None = None
    ds: float = field(init=False)
    origin: int = field(init=False)

    def __post_init__(self) -> None:
        self.distances = np.asarray(self.distances, dtype=float)
        self.path_xy = np.asarray(self.path_xy, dtype=float)
        self.path_heading = np.asarray(self.path_heading, dtype=float)
        self.speed = np.maximum(np.asarray(self.speed, dtype=float).reshape(-1), 0.0)
        n, p = self.speed.shape[0], self.distances.shape[0]
        if self.path_xy.shape != (n, p, 2) or self.path_heading.shape != (n, p):
            raise ValueError(f"Scene: path_xy must be (N={n}, P={p}, 2) and path_heading (N, P), got "
                             f"{self.path_xy.shape} and {self.path_heading.shape}")
        steps = np.diff(self.distances)
        if p < 2 or steps[0] <= 0 or np.abs(steps - steps[0]).max() > 1e-9 * steps[0]:
            raise ValueError("Scene.distances must be at least two uniformly spaced, increasing samples")
        self.ds = float(steps[0])
        self.origin = int(np.argmin(np.abs(self.distances)))  # the sample where each vehicle stands (distance 0)
        self.kind = np.asarray(self.kind, dtype=int).reshape(n)

        def column(x: Any, default: float, dtype: type = float) -> np.ndarray:
            return np.full(n, default, dtype=dtype) if x is None else np.asarray(x, dtype=dtype).reshape(n)

        self.length = column(self.length, VEHICLE_LENGTH)
        self.width = column(self.width, VEHICLE_WIDTH)
        self.idm = np.tile([9.0, 3.0, 5.0, 1.5, 10.0], (n, 1)) if self.idm is None else np.asarray(self.idm, float)
        self.delta = column(self.delta, 4.0)
        self.accel_bound = column(self.accel_bound, 6.0)
        self.leader = column(self.leader, -1, int)
        self.leader_gap = column(self.leader_gap, math.inf)
        self.following = self.leader >= 0 if self.following is None else column(self.following, False, bool)
        self.stop_gap = column(self.stop_gap, math.inf)
        self.stop_for = column(self.stop_for, -1, int)
        self.stop_clear = column(self.stop_clear, 0.0)
        self.cav_rows = np.flatnonzero(self.kind == CAV) if self.cav_rows is None else np.asarray(self.cav_rows, int)
        self.ids = np.arange(n) if self.ids is None else np.asarray(self.ids).reshape(n)
        if self.cav_entries is None:
            self.cav_entries = cav_conflict_entries(self, np.zeros((self.n_cav, self.n_cav), dtype=bool))
        self.hv_entries = np.full((self.n_cav, n), math.inf) if self.hv_entries is None else \
            np.asarray(self.hv_entries, dtype=float)
        self.box_exit = np.zeros(self.n_cav) if self.box_exit is None else \
            np.asarray(self.box_exit, dtype=float).reshape(self.n_cav)
        if self.hv_entries.shape != (self.n_cav, n):
            raise ValueError(f"Scene.hv_entries must be (N_cav={self.n_cav}, N={n}), got {self.hv_entries.shape}")

    @property
    def n_vehicles(self) -> int:
        """N, the number of vehicles."""
        return int(self.speed.shape[0])

    @property
    def n_cav(self) -> int:
        """N_cav, the number of CAVs."""
        return int(self.cav_rows.shape[0])

    def positions(self) -> np.ndarray:
        """(N, 2) where each vehicle stands: its route sample at distance 0."""
        return self.path_xy[:, self.origin]

    def queued_behind(self, row: int) -> np.ndarray:
        """(N,) bool: the rows queued behind ``row``, following it (``following``) or following one that does, and
        so on down the queue; ``row`` itself is not."""
        behind = np.zeros(self.n_vehicles, dtype=bool)
        front = np.zeros(self.n_vehicles, dtype=bool)
        front[row] = True
        while True:
            joined = self.following & (self.leader >= 0) & front[self.leader] & ~behind
            joined[row] = False  # (a ring of leaders back to row)
            if not joined.any():
                return behind
            behind |= joined
            front = joined

    def route_path(self, row: int, length: float = math.inf) -> RoutePath:
        """Row ``row``'s route over ``length`` metres ahead (default: all of it), as the road's conflict-area
        functions take it."""
        # the samples at distances in [0, length] (they increase)
        ahead = slice(int(np.searchsorted(self.distances, 0.0, side="left")),
                      int(np.searchsorted(self.distances, length + 1e-9, side="right")))
        return RoutePath(self.path_xy[row, ahead], self.path_heading[row, ahead], self.distances[ahead])


def cav_conflict_entries(scene: Scene, follows: np.ndarray) -> np.ndarray:
    """(N_cav, N_cav) distance of CAV i along its route to its conflict area with CAV j [m].

    The road's definition (:func:`~sb3_magaddpg.envs.conflicts.conflict_entries`) with the footprints grown by
    :data:`ENTRY_MARGIN`, over the whole route each scene row holds (what the horizon can reach). A shorter window
    on the other CAV's route cut its area short, and the area then grew towards the CAV as the other drove on:
    a CAV whose way out stopped one sample before the entry found the entry nearer than its braking at the next
    decision and slid into the area at full braking (docs/safety.md, 30000131). ``follows[i, j]``: one drives
    on a lane the other will drive (car following, no conflict area): ``inf``.
    """
    n_cav = scene.n_cav
    entries = np.full((n_cav, n_cav), math.inf)
    paths = [scene.route_path(int(row)) for row in scene.cav_rows]
    for i in range(n_cav):
        for j in range(i + 1, n_cav):
            if not follows[i, j]:
                entries[i, j], entries[j, i] = conflict_entries(paths[i], paths[j], ENTRY_MARGIN)
    return entries


def _reversed(path: RoutePath) -> RoutePath:
    return RoutePath(path.points[::-1], path.headings[::-1], path.distances[-1] - path.distances[::-1])


def conflict_exit(other: RoutePath, stretch: RoutePath) -> float:
    """How far ``other`` drives along its route until its footprint leaves ``stretch`` for good [m] (0: never on it).

    The last sample of ``other`` whose footprint overlaps ``stretch`` is the first of its reversed route that does
    (:func:`~sb3_magaddpg.envs.conflicts.conflict_entries`); the footprint has left at the next sample. (Where
    only the current position overlaps, that is one sample on, not 0: an HV waiting for a vehicle that has
    a metre left to clear its path was predicted released, and the vehicle waited for it in turn.)
    """
    entry = conflict_entries(_reversed(other), stretch)[0]
    if math.isinf(entry):
        return 0.0
    step = float(other.distances[1] - other.distances[0]) if other.distances.size > 1 else 0.0
    return float(other.distances[-1] - entry) + step


class OnTargetLane:
    """An HV changing lanes as seen on the lane it moves to: its route, leader and path from there.

    MOBIL moves an HV over in a few seconds; until it has, the scene holds it on both lanes (two rows with the
    same identity), so no CAV plans on the lane it is leaving or the one it is entering.
    """

    def __init__(self, vehicle: Any) -> None:
        self.lane_index = vehicle.target_lane_index
        self.lane = vehicle.road.network.get_lane(self.lane_index)
        self.route, self.road, self.position = vehicle.route, vehicle.road, vehicle.position


def posed_route(points: np.ndarray, headings: np.ndarray, distances: np.ndarray, position: np.ndarray,
                heading: np.ndarray | float, length: np.ndarray | float,
                speed: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Slow HVs' routes from where they really are, turned as they really are, joining their lanes' centre lines.

    The lane-following steering lags in the turns, and a vehicle that stops there keeps the heading it had: an
    HV stopped in the junction was turned 0.33 rad off its lane (10000086, heterogeneous), so its footprint
    circles on the centre line were still 0.28 m from the CAV's when the two rectangles touched, and the CAV
    crept into it. At rest, over the vehicle's own footprint (``|d| <= L/2``) the samples lie on the line
    through its position along its heading; over the next ``L`` metres they blend linearly into the centre
    line, which they follow from there on. The pose's weight falls linearly with the speed, to none from
    :data:`POSE_SPEED` on: a moving vehicle turns with its lane, and a straight line along its heading
    mispredicts it more than the centre line does (posed at every speed, two CAVs turning at 3-4 m/s met in
    CAV-only traffic without reservations, 30000009). :func:`gather_scene` poses the HVs only: posing the CAVs
    as well cost CAV-only traffic time-outs (docs/safety.md).

    One vehicle, or R at once (the leading dimension below):

    :param points: ([R,] P, 2) the routes' centre-line points at ``distances``
    :param headings: ([R,] P) the lane headings there [rad]
    :param distances: (P,) the samples' distances from the vehicle [m]
    :param position: ([R,] 2) where each vehicle is
    :param heading: ([R]) where it points [rad]
    :param length: ([R]) its length L [m]
    :param speed: ([R]) its speed [m/s]
    """
    heading, length = np.asarray(heading, dtype=float)[..., None], np.asarray(length, dtype=float)[..., None]
    at_rest = np.maximum(0.0, 1.0 - np.asarray(speed, dtype=float) / POSE_SPEED)[..., None]
    weight = np.clip(1.0 - (distances - length / 2.0) / length, 0.0, 1.0) * at_rest  # ([R,] P)
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)  # ([R,] 1, 2)
    line = np.asarray(position, dtype=float)[..., None, :] + distances[:, None] * direction
    turn = np.angle(np.exp(1j * (heading - headings)))  # the heading error, wrapped to (-pi, pi]
    return points + weight[..., None] * (line - points), headings + weight * turn


def gather_scene(env: Any, horizon: float, speed_max: float, ds: float = 1.0, hv_commitments: bool = True) -> Scene:
    """The :class:`Scene` of the env's current state, with routes long enough for ``horizon`` seconds.

    Rows: the road's vehicles in order, then one more row for each HV changing lanes (:class:`OnTargetLane`).

    :param env: the intersection env (``CAVIntersectionEnv``)
    :param horizon: the inspector's prediction horizon [s]
    :param speed_max: the CAVs' speed limit [m/s]
    :param ds: sampling step along the routes [m]
    :param hv_commitments: fill ``Scene.hv_entries`` (the road's reading of every (CAV, HV) pair); ``False`` leaves
        them ``inf``, for an inspector without ``hv_commitment``
    """
    road = env.road
    vehicles = list(road.vehicles)
    row_of = {id(v): k for k, v in enumerate(vehicles)}
    # an HV changing lanes is on both lanes until it has moved over: one more row, on its target lane
    changing = [v for v in vehicles if not v.is_cav and not v.crashed and v.target_lane_index != v.lane_index]
    movers = vehicles + [OnTargetLane(v) for v in changing]
    sources = vehicles + changing
    n = len(movers)
    speed = np.array([max(float(v.speed), 0.0) for v in sources])
    kind = np.array([STATIC if v.crashed else CAV if v.is_cav else HV for v in sources], dtype=int)
    fastest = max([speed_max, *speed.tolist(), *(getattr(v, "target_speed", 0.0) for v in vehicles)])
    distances = np.arange(-BEHIND, fastest * horizon + VEHICLE_LENGTH + ds, ds)
    # the route stretches the road's yielding rule looks at (committed_hv_entries: the CAVs' and the HVs' own
    # routes), sampled in the same walk along the routes as the scene's samples
    looked = [k for k in range(len(vehicles)) if kind[k] != STATIC] if hv_commitments else []
    lengths = [road.look_ahead(vehicles[k]) for k in looked]
    stretch = path_distances(lengths) if looked else np.zeros(0)
    samples = np.concatenate([distances, stretch])
    points, headings = route_points(movers, np.broadcast_to(samples, (n, samples.size)))
    path_xy, path_heading = points[:, : distances.size].copy(), headings[:, : distances.size].copy()
    paths = dict(zip((id(vehicles[k]) for k in looked), cut_paths(
        points[looked, distances.size :], headings[looked, distances.size :], stretch, lengths), strict=True))
    # the HVs where they really are when slow (the rows on a target lane stay on its centre line; crashed
    # vehicles get their own heading below)
    hvs = np.array([k for k, v in enumerate(vehicles) if not v.is_cav and not v.crashed], dtype=int)
    if hvs.size:
        path_xy[hvs], path_heading[hvs] = posed_route(
            path_xy[hvs], path_heading[hvs], distances, np.array([vehicles[k].position for k in hvs], dtype=float),
            np.array([vehicles[k].heading for k in hvs]), np.array([vehicles[k].LENGTH for k in hvs]), speed[hvs])
    ahead = int(np.searchsorted(distances, 0.0, side="left"))  # the samples from the vehicle's position on
    idm = np.zeros((n, 5))
    delta, accel_bound = np.full(n, 4.0), np.full(n, 6.0)
    leader, leader_gap, following = np.full(n, -1), np.full(n, math.inf), np.zeros(n, dtype=bool)
    stop_gap, stop_for, stop_clear = np.full(n, math.inf), np.full(n, -1), np.zeros(n)
    # every row's leader search in one compiled call (front_vehicle below reads them)
    road.search_neighbours([(vehicle, mover.lane_index) for vehicle, mover, kind_k in zip(sources, movers, kind,
                                                                                            strict=True)
                            if kind_k != STATIC and mover.lane_index])
    for k, (vehicle, mover) in enumerate(zip(sources, movers, strict=True)):
        if kind[k] == STATIC:  # where it stands, along its own heading (an impact may have moved it off the lane)
            direction = np.array([math.cos(vehicle.heading), math.sin(vehicle.heading)])
            path_xy[k] = np.asarray(vehicle.position, dtype=float) + distances[:, None] * direction
            path_heading[k] = vehicle.heading
            continue
        front, gap = road.front_vehicle(vehicle, mover.lane_index)
        if front is not None and id(front) in row_of:
            leader[k], leader_gap[k] = row_of[id(front)], gap
            # (else the leader crosses its lane in the box)
            following[k] = shares_lane_ahead(mover, front) or drives_on_from(mover, front)
        if kind[k] != HV:
            continue
        idm[k] = (vehicle.target_speed_of(vehicle), vehicle.COMFORT_ACC_MAX, -vehicle.COMFORT_ACC_MIN,
                  vehicle.TIME_WANTED, vehicle.DISTANCE_WANTED)
        delta[k], accel_bound[k] = vehicle.DELTA, vehicle.ACC_MAX
        other = getattr(vehicle, "yield_to", None)
        if getattr(vehicle, "yield_stop", None) is not None and id(other) in row_of:
            stop_gap[k] = vehicle.yield_stop - vehicle.distance_travelled + vehicle.LENGTH
            stop_for[k] = j = row_of[id(other)]
            # the road keeps the HV waiting while the other's footprint is on the stretch of route its rule looks
            # at (``look_ahead``), not only near its stop line
            looks = slice(ahead, int(np.searchsorted(distances, road.look_ahead(vehicle), side="right")))
            stretch_k = RoutePath(path_xy[k, looks], path_heading[k, looks], distances[looks])
            if stretch_k.distances.size:
                other_path = RoutePath(path_xy[j, ahead:], path_heading[j, ahead:], distances[ahead:])
                stop_clear[k] = conflict_exit(other_path, stretch_k)
    cav_rows = np.flatnonzero(np.array([v.is_cav for v in vehicles], dtype=bool))
    cav_rows = cav_rows[kind[cav_rows] == CAV]  # crashed CAVs are static obstacles, not inspected
    follows = np.array([[a is not b and shares_lane_ahead(vehicles[a], vehicles[b]) for b in cav_rows]
                        for a in cav_rows], dtype=bool).reshape(len(cav_rows), len(cav_rows))
    scene = Scene(distances, path_xy, path_heading, speed, kind,
                  length=[v.LENGTH for v in sources], width=[v.WIDTH for v in sources], idm=idm, delta=delta,
                  accel_bound=accel_bound, leader=leader, leader_gap=leader_gap, following=following,
                  stop_gap=stop_gap, stop_for=stop_for, stop_clear=stop_clear, cav_rows=cav_rows,
                  cav_entries=np.zeros((len(cav_rows), len(cav_rows))), ids=[v.vehicle_id for v in sources],
                  box_exit=[box_exit(vehicles[k]) + vehicles[k].LENGTH / 2.0 + ENTRY_MARGIN for k in cav_rows])
    scene.cav_entries = cav_conflict_entries(scene, follows)
    if hv_commitments:
        scene.hv_entries = committed_hv_entries(road, sources, kind, cav_rows, paths)
    return scene


def committed_hv_entries(road: Any, sources: list[Any], kind: np.ndarray, cav_rows: np.ndarray,
                         paths: dict[int, RoutePath] | None = None) -> np.ndarray:
    """``Scene.hv_entries`` by the road's own reading of each (CAV, HV) pair (``road.pair_sides``).

    :param road: the env's road (``IntersectionRoad``)
    :param sources: the simulator vehicle of each scene row
    :param kind: (N,) the rows' kinds
    :param cav_rows: (N_cav,) the CAVs' rows
    :param paths: the road's route stretches (``road.fill_paths``) already sampled, by ``id`` of the vehicle; the
        missing ones are sampled here
    """
    entries = np.full((len(cav_rows), len(sources)), math.inf)
    hvs = np.flatnonzero(kind == HV)
    paths = {} if paths is None else paths
    # the pairs whose routes meet (one compiled call for all); the others have no conflict area, no commitment
    meet = np.isfinite(road.pair_entries([sources[c] for c in cav_rows], [sources[k] for k in hvs], paths)[..., 0])
    for i, h in zip(*np.nonzero(meet), strict=True):
        c, k = cav_rows[i], hvs[h]
        sides = road.pair_sides(sources[c], sources[k], paths)
        if sides is not None and sides[1].committed and not sides[0].committed:
            entries[i, k] = sides[0].entry
    return entries


__all__ = ["BEHIND", "CAV", "ENTRY_MARGIN", "HV", "POSE_SPEED", "STATIC", "OnTargetLane", "Scene",
           "cav_conflict_entries", "committed_hv_entries", "conflict_exit", "gather_scene", "posed_route"]
