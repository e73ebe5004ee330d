"""The two kinds of vehicle on the junction: CAVs driven by the agents, HVs driven by IDM/MOBIL.

Both keep highway-env's models: the kinematic bicycle model of ``Vehicle.step`` (paper eq. 3) and
the lane-following steering of ``ControlledVehicle.steering_control`` (eqs. 1-2). HVs are
``IDMVehicle`` (eqs. 4-5, MOBIL lane changes) with per-vehicle IDM parameters from the paper's
Table I. What changes is bookkeeping: the current lane is tracked along the route (the current
road and the next one) instead of searched over the whole network at every frame.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.road.road import LaneIndex, Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle
from numba import njit

from sb3_magaddpg.envs.config import DRIVER_STYLES
from sb3_magaddpg.envs.geometry import (
    _max,
    closest_lane,
    corners,
    frame_array,
    frame_heading,
    frame_xy,
    local_xy,
    separating_axes,
    wrap_to_pi,
)
from sb3_magaddpg.envs.idm import idm_acceleration, idm_desired_gap

VEHICLE_LENGTH = float(AbstractLane.VEHICLE_LENGTH)  # [m] follow_road switches lanes half of it before the end


class RouteTrackingMixin:
    """Track the current lane along the route; highway-env's per-frame vehicle updates on plain floats.

    ``step`` (the bicycle model and the action's limits, :func:`advance`), ``steering_control`` and
    ``follow_road`` compute exactly highway-env's formulas (``Vehicle.step``, ``clip_actions``,
    ``ControlledVehicle.steering_control``...) on floats instead of numpy on 2-vectors. The current lane is
    chosen among the lanes of the current road and of the next road on the route (highway-env's
    ``get_closest_lane_index`` criterion, ``distance_with_heading``) instead of among all lanes of the network.
    """

    vehicle_id: int = -1
    lane_position: tuple | None = None
    _candidates_key: tuple | None = None
    _candidates: tuple[list, np.ndarray] = ([], np.zeros((0, 7)))

    def _lane_candidates(self) -> tuple[list, np.ndarray]:
        """The candidate lanes ``[(index, lane)]`` and their :func:`~sb3_magaddpg.envs.geometry.frame_array` rows."""
        key = (self.lane_index, self.target_lane_index, len(self.route or ()))
        if key != self._candidates_key:
            graph = self.road.network.graph
            candidates: list[LaneIndex] = []
            _from, _to, _ = self.lane_index
            candidates += [(_from, _to, i) for i in range(len(graph[_from][_to]))]
            for index in self.route or ():
                if index[0] == _to and index[1] in graph.get(_to, {}):
                    candidates += [(_to, index[1], i) for i in range(len(graph[_to][index[1]]))]
                    break
            if self.target_lane_index[:2] != (_from, _to) and self.target_lane_index not in candidates:
                candidates.append(self.target_lane_index)
            lanes = [(index, graph[index[0]][index[1]][index[2]]) for index in candidates]
            self._candidates = (lanes, np.array([frame_array(lane) for _, lane in lanes]).reshape(-1, 7))
            self._candidates_key = key
        return self._candidates

    def on_state_update(self) -> None:
        road = self.road
        if not road:
            return
        x, y = self.position.tolist()
        lanes, frames = self._lane_candidates()
        k, s = closest_lane(frames, x, y, self.heading)
        if k >= 0:
            self.lane_index, self.lane = lanes[k]
            self.lane_position = (self.lane, x, y, s)  # s on the lane at (x, y), read by lane_coordinate
        else:
            self.lane_position = (self.lane, x, y, None)
        if road.record_history:
            self.history.appendleft(self.create_from(self))

    distance_travelled: float = 0.0  # [m] along the route since the vehicle was placed

    def step(self, dt: float) -> None:
        """``Vehicle.step`` for one time step (:func:`advance`, which the road calls for all its vehicles at once)."""
        advance([self], dt)

    def follow_road(self) -> None:
        """At the end of the target lane, switch to the next one (highway-env's ``follow_road``)."""
        if self._lane_steering(self.target_lane_index)[0]:
            self._next_target()

    def _next_target(self) -> None:
        """The target lane's successor on the route (highway-env's ``next_lane``, which pops the driven lanes)."""
        self.target_lane_index = self.road.network.next_lane(
            self.target_lane_index, route=self.route, position=self.position, np_random=self.road.np_random)

    def steering_control(self, target_lane_index: LaneIndex) -> float:
        """``ControlledVehicle.steering_control`` (paper eqs. 1-2), compiled (:func:`lane_steering`)."""
        return self._lane_steering(target_lane_index)[1]

    def _lane_steering(self, lane_index: LaneIndex) -> tuple[bool, float]:
        """Whether the vehicle has passed the end of the lane (``follow_road``'s test), and the steering towards it."""
        lane = self.road.network.graph[lane_index[0]][lane_index[1]][lane_index[2]]
        x, y = self.position.tolist()
        return lane_steering(frame_array(lane), x, y, self.speed, self.heading, self.TAU_PURSUIT, self.KP_LATERAL,
                             self.KP_HEADING, self.LENGTH, self.MAX_STEERING_ANGLE)

    def _steer(self, plan: bool) -> float:
        """``follow_road``, then (``plan``: an HV) MOBIL's lane decision, then the steering towards the target lane.

        The test of ``follow_road`` and the steering towards the lane it tested come from one compiled call; the
        steering is computed again only if the target lane changed.
        """
        index = self.target_lane_index
        passed, steering = self._lane_steering(index)
        if passed:
            self._next_target()
        if plan:
            self.change_lane_policy()
        if self.target_lane_index != index:
            steering = self.steering_control(self.target_lane_index)
        return steering

    def lane_coordinate(self) -> float:
        """The longitudinal coordinate on the current lane, ``local_xy(self.lane, *position)[0]``.

        Kept from the lane choice of the last state update while the vehicle is where it was then.
        """
        x, y = self.position.tolist()
        cached = self.lane_position
        if cached is not None and cached[0] is self.lane and cached[1] == x and cached[2] == y:
            s = cached[3]
            if s is not None:
                return s
        return local_xy(self.lane, x, y)[0]

    def lane_distance_to(self, other: Any, lane: Any = None) -> float:
        """Signed distance to ``other`` along ``lane`` (the own lane by default)."""
        if not other:
            return math.nan
        lane = lane or self.lane
        return (local_xy(lane, float(other.position[0]), float(other.position[1]))[0]
                - local_xy(lane, float(self.position[0]), float(self.position[1]))[0])

    def front_distance_to(self, other: Any) -> float:
        """Distance to ``other`` along the own heading."""
        return (math.cos(self.heading) * (other.position[0] - self.position[0])
                + math.sin(self.heading) * (other.position[1] - self.position[1]))

    def _is_colliding(self, other: Any, dt: float) -> tuple[bool, bool, np.ndarray | None]:
        """``RoadObject._is_colliding`` (pre-check, then separating axes with displacement) on floats."""
        sx, sy, ox, oy = float(self.position[0]), float(self.position[1]), float(other.position[0]), float(
            other.position[1])
        if math.hypot(ox - sx, oy - sy) > (self.diagonal + other.diagonal) / 2 + self.speed * dt:
            return False, False, np.zeros(2)
        intersecting, will_intersect, tx, ty = colliding(sx, sy, self.heading, self.LENGTH, self.WIDTH, self.speed, ox,
                                                         oy, other.heading, other.LENGTH, other.WIDTH, other.speed, dt)
        return intersecting, will_intersect, np.array([tx, ty]) if will_intersect else None


@njit(cache=True)
def colliding(ax: float, ay: float, a_heading: float, a_length: float, a_width: float, a_speed: float, bx: float,
              by: float, b_heading: float, b_length: float, b_width: float, b_speed: float, dt: float,
              ) -> tuple[bool, bool, float, float]:
    """The separating-axes test of two vehicles' rectangles, each displaced by its velocity over ``dt``.

    :return: whether they intersect now, whether they will after ``dt``, the translation that separates them
    """
    da_x, da_y = a_speed * math.cos(a_heading) * dt, a_speed * math.sin(a_heading) * dt
    db_x, db_y = b_speed * math.cos(b_heading) * dt, b_speed * math.sin(b_heading) * dt
    return separating_axes(corners(ax, ay, a_heading, a_length, a_width), corners(bx, by, b_heading, b_length,
                                                                                    b_width), da_x - db_x, da_y - db_y)


@njit(cache=True)
def lane_steering(frame: np.ndarray, x: float, y: float, speed: float, heading: float, tau_pursuit: float,
                  kp_lateral: float, kp_heading: float, length: float, max_steering: float) -> tuple[bool, float]:
    """``ControlledVehicle.steering_control`` (paper eqs. 1-2) towards the lane with the frame row ``frame``.

    The pure-pursuit heading at ``tau_pursuit`` seconds ahead on the lane, corrected by the lateral offset, turned
    into a heading rate and a steering angle, clipped to ``[-max_steering, max_steering]``. Also returned, first:
    whether the point is past the lane's end less half a vehicle length (``follow_road``'s test).
    """
    s, r = frame_xy(int(frame[0]), frame[1], frame[2], frame[3], frame[4], frame[5], x, y)
    passed = s > frame[6] - VEHICLE_LENGTH / 2  # follow_road's test: past the end of the lane
    future_heading = frame_heading(frame, s + speed * tau_pursuit)
    if not abs(speed) > 1e-2:  # highway_env.utils.not_zero
        speed = 1e-2 if speed >= 0 else -1e-2
    heading_command = math.asin(_bounded(-kp_lateral * r / speed, -1.0, 1.0))
    heading_ref = future_heading + _bounded(heading_command, -math.pi / 4, math.pi / 4)
    heading_rate = kp_heading * wrap_to_pi(heading_ref - heading)
    slip_angle = math.asin(_bounded(length / 2 / speed * heading_rate, -1.0, 1.0))
    steering = math.atan(2 * math.tan(slip_angle))
    return passed, _bounded(steering, -max_steering, max_steering)


@njit(cache=True)
def _bounded(x: float, low: float, high: float) -> float:
    """``x`` clipped to ``[low, high]`` (``x`` itself where it compares with neither, e.g. NaN)."""
    return low if x < low else high if x > high else x


def advance(vehicles: list[RouteTrackingMixin], dt: float) -> np.ndarray:
    """``Vehicle.step`` of every vehicle for one time step of ``dt`` seconds, in one compiled call (:func:`_advance`).

    highway-env's update of each vehicle: its action limited (``clip_actions``: a CAV's acceleration keeps its
    speed in ``[0, max_speed]``, an HV does not reverse), the kinematic bicycle model (paper eq. 3), a
    pending collision impact added to the position (the vehicle is crashed from then on; a crashed vehicle only
    takes its impact and stands), then its lane chosen among its candidates (``on_state_update``). An HV's
    lane-change timer advances by ``dt``.

    :return: the vehicles' new positions (N, 2)
    """
    if not vehicles:
        return np.zeros((0, 2))
    rows, candidates, frames = [], [], []
    for vehicle in vehicles:
        lanes, lane_frames = vehicle._lane_candidates()
        candidates.append(lanes)
        frames.append(lane_frames)
        action, impact = vehicle.action, vehicle.impact
        x, y = vehicle.position.tolist()
        ix, iy = (0.0, 0.0) if impact is None else impact.tolist()
        cav = vehicle.is_cav
        rows.append((x, y, vehicle.heading, vehicle.speed, action["steering"], action["acceleration"],
                     vehicle.crashed, impact is not None, ix, iy, vehicle.MAX_SPEED, vehicle.MIN_SPEED, cav,
                     vehicle.max_speed if cav else 0.0, vehicle.LENGTH, vehicle.distance_travelled, len(lane_frames)))
        if not cav:
            vehicle.timer += dt
    state = np.array(rows, dtype=float).reshape(-1, len(_STATE))
    out = _advance(state, np.concatenate(frames).reshape(-1, 7), dt)
    for vehicle, lanes, (x, y, heading, speed, travelled, steering, acceleration, k, s) in zip(
            vehicles, candidates, out.tolist(), strict=True):
        position = vehicle.position
        position[0], position[1] = x, y
        if vehicle.crashed:
            vehicle.speed = 0.0
        else:
            vehicle.action["steering"], vehicle.action["acceleration"] = steering, acceleration
            vehicle.heading, vehicle.speed, vehicle.distance_travelled = heading, speed, travelled
            if vehicle.impact is not None:
                vehicle.crashed = True
        vehicle.impact = None
        if k >= 0:
            vehicle.lane_index, vehicle.lane = lanes[int(k)]
        vehicle.lane_position = (vehicle.lane, x, y, s if k >= 0 else None)  # s at (x, y), read by lane_coordinate
        road = vehicle.road
        if road and road.record_history:
            vehicle.history.appendleft(vehicle.create_from(vehicle))
    return out[:, :2]


_STATE = ("x", "y", "heading", "speed", "steering", "acceleration", "crashed", "impact", "impact_x", "impact_y",
          "max_speed", "min_speed", "cav", "cav_max_speed", "length", "travelled", "candidates")


@njit(cache=True)
def _advance(state: np.ndarray, frames: np.ndarray, dt: float) -> np.ndarray:
    """:func:`advance` on the vehicles' rows of ``state`` (N, ``_STATE``) and their candidate lanes' frames.

    :param frames: the candidate lanes' frame rows of every vehicle, one after the other (``state``'s last column
        counts them)
    :return: per vehicle (N, 9): the new x, y, heading, speed, distance travelled, the executed steering and
        acceleration, the chosen candidate (-1: none, the lane stays) and the position's s on it
    """
    out = np.empty((state.shape[0], 9))
    first = 0
    for q in range(state.shape[0]):
        (x, y, heading, speed, steering, acceleration, crashed, has_impact, ix, iy, max_speed, min_speed, cav,
         cav_max_speed, length, travelled, count) = state[q]
        if crashed:  # after the collision's separating impact a crashed vehicle does not move again
            if has_impact:
                x, y = x + ix, y + iy
        else:  # clip_actions: highway-env's speed range, then a CAV's [0, max_speed], an HV's no reversing
            if speed > max_speed:
                acceleration = _smaller(acceleration, max_speed - speed)
            elif speed < min_speed:
                acceleration = _max(acceleration, min_speed - speed)
            if dt != 0.0:
                if cav:
                    acceleration = _bounded(acceleration, -speed / dt, (cav_max_speed - speed) / dt)
                elif speed + acceleration * dt < 0.0:
                    acceleration = -speed / dt
            beta = math.atan(0.5 * math.tan(steering))  # Vehicle.step, the kinematic bicycle model
            x = x + speed * math.cos(heading + beta) * dt
            y = y + speed * math.sin(heading + beta) * dt
            if has_impact:
                x, y = x + ix, y + iy
            heading = heading + speed * math.sin(beta) / (length / 2) * dt
            travelled = travelled + speed * dt
            speed = speed + acceleration * dt
        n = int(count)
        k, s = closest_lane(frames[first:first + n], x, y, heading)
        first += n
        out[q, 0], out[q, 1], out[q, 2], out[q, 3], out[q, 4] = x, y, heading, speed, travelled
        out[q, 5], out[q, 6], out[q, 7], out[q, 8] = steering, acceleration, k, s
    return out


@njit(cache=True)
def _smaller(a: float, b: float) -> float:
    """Python's ``min(a, b)`` (``b`` only when it is smaller) in compiled code."""
    return b if b < a else a


@njit(cache=True)
def approach_rate(speed: float, heading: float, front_speed: float, front_heading: float) -> float:
    """The closing speed on a leader projected on the follower's heading (highway-env's ``desired_gap``)."""
    c, s = math.cos(heading), math.sin(heading)
    return (speed * c - front_speed * math.cos(front_heading)) * c + (speed * s - front_speed * math.sin(
        front_heading)) * s


@njit(cache=True)
def hv_acceleration(speed: float, heading: float, target_speed: float, acc_max: float, comfort_braking: float,
                    time_headway: float, distance_wanted: float, delta: float, acc_limit: float,
                    gap: float, has_front: bool, front_speed: float, front_heading: float,
                    changing: bool, target_gap: float, has_target_front: bool, target_front_speed: float,
                    target_front_heading: float, yielding: bool, yield_gap: float) -> float:
    """An HV's IDM command (paper eq. 4, :func:`~sb3_magaddpg.envs.idm.idm_acceleration`), within ``acc_limit``.

    Behind the leader on its own lane (``gap``, ``inf`` without one); while ``changing`` lanes the smaller with the
    leader on the target lane (``target_gap``); while ``yielding`` the smaller with a virtual stopped vehicle
    ``yield_gap`` ahead (centre to centre). A leader's closing speed is :func:`approach_rate`, the stopped
    vehicle's the HV's speed.
    """
    rate = approach_rate(speed, heading, front_speed, front_heading) if has_front else 0.0
    acceleration = idm_acceleration(speed, target_speed, gap, rate, acc_max, comfort_braking, time_headway,
                                    distance_wanted, delta)
    if changing:  # changing lane: respect both lanes
        rate = approach_rate(speed, heading, target_front_speed, target_front_heading) if has_target_front else 0.0
        acceleration = _smaller(acceleration, idm_acceleration(speed, target_speed, target_gap, rate, acc_max,
                                                               comfort_braking, time_headway, distance_wanted, delta))
    if yielding:
        acceleration = _smaller(acceleration, idm_acceleration(speed, target_speed, yield_gap, speed, acc_max,
                                                               comfort_braking, time_headway, distance_wanted, delta))
    return _bounded(acceleration, -acc_limit, acc_limit)


class CAVehicle(RouteTrackingMixin, ControlledVehicle):
    """A connected automated vehicle: the agent sets the longitudinal acceleration, steering follows the route.

    The acceleration command (m/s^2) is held between decisions; the speed stays in
    ``[0, max_speed]`` (no reversing): the command is cut so that one integration step cannot leave
    that range.
    """

    is_cav = True

    def __init__(self, road: Road, position: np.ndarray, heading: float = 0, speed: float = 0,
                 route: list[LaneIndex] | None = None, max_speed: float = 12.0, max_braking: float = 3.0) -> None:
        super().__init__(road, position, heading, speed, route=route)
        self.max_speed = max_speed
        self.max_braking = max_braking  # [m/s^2] the braking limit (the action -1 times a_max)
        self.acceleration_command = 0.0
        self.arrived = False

    def act(self, action: Any = None) -> None:
        if action is not None:
            self.acceleration_command = float(action)
        self.action = {"steering": self._steer(plan=False), "acceleration": self.acceleration_command}


class HumanVehicle(RouteTrackingMixin, IDMVehicle):
    """A human-driven vehicle: IDM longitudinal control with one of the paper's driver styles, MOBIL lane changes.

    The style's parameters are instance attributes, read by highway-env's IDM from ``self``:
    ``TIME_WANTED`` = T, ``COMFORT_ACC_MAX`` = a, ``COMFORT_ACC_MIN`` = -b and
    ``DISTANCE_WANTED`` = d0 + vehicle length (Table I's d0 is a bumper gap, highway-env's a centre gap).
    The leader is the nearest vehicle ahead on the lane or the next segment (the road's connected-lane
    search), the gap measured along the road. When the road's yielding rule makes it yield before a conflict
    area (:meth:`yield_before`), its IDM also follows a virtual stopped vehicle whose rear is at the area's
    entry, so it stops ``d0`` short of it. Speeds stay >= 0; every command is bounded by ``ACC_MAX`` (6 m/s^2,
    its braking limit).
    """

    is_cav = False
    YIELDS = True

    def __init__(self, road: Road, position: np.ndarray, heading: float = 0, speed: float = 0,
                 style: str = "normal", desired_speed: float = 9.0, **kwargs: Any) -> None:
        super().__init__(road, position, heading, speed, **kwargs)
        self.set_style(style)
        self.desired_speed = desired_speed
        self.target_speed = desired_speed
        self.is_yielding = False
        self.yield_timer = 0
        self.yield_to: Any = None  # the vehicle it yields to
        self.yield_stop: float | None = None  # its distance_travelled at the conflict area's entry

    # -- yielding (set by the road's rule) -----------------------------------------------------------
    def yield_before(self, entry: float, other: Any) -> None:
        """Yield to ``other``: stop before the conflict area that starts ``entry`` metres ahead along the route."""
        stop = self.distance_travelled + max(entry, 0.0)
        if self.yield_stop is None or stop < self.yield_stop:
            self.yield_stop, self.yield_to = stop, other
        self.is_yielding = True

    def yield_target_speed(self) -> None:
        """highway-env's yield: target speed 0 until the next check (the ``lane_priority`` rule)."""
        self.target_speed = 0.0
        self.is_yielding = True
        self.yield_timer = 0

    def release(self) -> None:
        """End the yield of the last check."""
        self.target_speed = self.desired_speed
        self.is_yielding = False
        self.yield_to = None
        self.yield_stop = None

    def act(self, action: Any = None) -> None:
        """``IDMVehicle.act``: MOBIL lane decision, lane-following steering, IDM acceleration.

        The IDM follows the leader on the own lane, while changing lanes also the one on the target lane, and while
        yielding a virtual stopped vehicle with its rear at the conflict area's entry (the smallest command wins),
        all in one compiled call (:func:`hv_acceleration`).
        """
        if self.crashed:
            return
        steering = self._steer(plan=self.enable_lane_change)  # clipped to the steering limit
        road, lane_index, target_lane_index = self.road, self.lane_index, self.target_lane_index
        front, gap = road.front_vehicle(self, lane_index)
        changing = lane_index != target_lane_index
        target_front, target_gap = road.front_vehicle(self, target_lane_index) if changing else (None, math.inf)
        yielding = self.yield_stop is not None
        acceleration = hv_acceleration(
            self.speed, self.heading, float(self.target_speed_of(self)), self.COMFORT_ACC_MAX, -self.COMFORT_ACC_MIN,
            self.TIME_WANTED, self.DISTANCE_WANTED, float(self.DELTA), self.ACC_MAX,
            gap, front is not None, *((front.speed, front.heading) if front is not None else (0.0, 0.0)),
            changing, target_gap, target_front is not None,
            *((target_front.speed, target_front.heading) if target_front is not None else (0.0, 0.0)),
            yielding, self.yield_stop - self.distance_travelled + self.LENGTH if yielding else 0.0)
        self.action = {"steering": steering, "acceleration": acceleration}

    def idm_acceleration(self, speed: float, target_speed: float, gap: float, approach_rate: float) -> float:
        """IDM (paper eq. 4) with this HV's parameters (:func:`sb3_magaddpg.envs.idm.idm_acceleration`).

        :param speed: the follower's speed [m/s]
        :param target_speed: its desired speed v0 [m/s]
        :param gap: centre-to-centre distance to the leader [m] (``inf``: free road)
        :param approach_rate: the closing speed dv [m/s]
        """
        return idm_acceleration(float(speed), float(target_speed), float(gap), float(approach_rate),
                                self.COMFORT_ACC_MAX, -self.COMFORT_ACC_MIN, self.TIME_WANTED, self.DISTANCE_WANTED,
                                float(self.DELTA))

    def idm_desired_gap(self, speed: float, approach_rate: float) -> float:
        """IDM desired gap (paper eq. 5) d0 + v T + v dv / (2 sqrt(a b)), centre to centre."""
        return idm_desired_gap(float(speed), float(approach_rate), self.COMFORT_ACC_MAX, -self.COMFORT_ACC_MIN,
                               self.TIME_WANTED, self.DISTANCE_WANTED)

    @staticmethod
    def target_speed_of(vehicle: Any) -> float:
        """The vehicle's desired speed, capped by its lane's speed limit (highway-env's IDM)."""
        target_speed = getattr(vehicle, "target_speed", 0)
        lane = vehicle.lane
        if lane and lane.speed_limit is not None:
            target_speed = min(max(target_speed, 0), lane.speed_limit)
        return target_speed

    @staticmethod
    def approach_rate(ego: Any, front: Any) -> float:
        """The closing speed projected on the ego's heading (highway-env's ``desired_gap(projected=True)``)."""
        return approach_rate(ego.speed, ego.heading, front.speed, front.heading)

    def acceleration(self, ego_vehicle: Any, front_vehicle: Any = None, rear_vehicle: Any = None) -> float:
        """IDM acceleration of ``ego_vehicle`` behind ``front_vehicle`` with this HV's parameters (highway-env's API).

        Used by MOBIL; the gap is ``ego_vehicle.lane_distance_to(front_vehicle)``.
        """
        if not ego_vehicle or not isinstance(ego_vehicle, Vehicle):
            return 0
        gap, rate = math.inf, 0.0
        if front_vehicle:
            gap, rate = ego_vehicle.lane_distance_to(front_vehicle), self.approach_rate(ego_vehicle, front_vehicle)
        return self.idm_acceleration(ego_vehicle.speed, self.target_speed_of(ego_vehicle), gap, rate)

    def desired_gap(self, ego_vehicle: Any, front_vehicle: Any = None, projected: bool = True) -> float:
        """highway-env's ``desired_gap``: :meth:`idm_desired_gap` for ``ego_vehicle`` behind ``front_vehicle``."""
        speed = ego_vehicle.speed
        rate = self.approach_rate(ego_vehicle, front_vehicle) if projected else speed - front_vehicle.speed
        return self.idm_desired_gap(ego_vehicle.speed, rate)

    def set_style(self, style: str) -> None:
        """Apply a driver style of the paper's Table I."""
        if style not in DRIVER_STYLES:
            raise ValueError(f"unknown driver style {style!r}; known: {tuple(DRIVER_STYLES)}")
        params = DRIVER_STYLES[style]
        self.style = style
        self.TIME_WANTED = params["time_headway"]
        self.COMFORT_ACC_MAX = params["max_acceleration"]
        self.COMFORT_ACC_MIN = -params["max_deceleration"]
        self.DISTANCE_WANTED = params["jam_distance"] + self.LENGTH

    @classmethod
    def create_from(cls, vehicle: HumanVehicle) -> HumanVehicle:
        return cls(vehicle.road, vehicle.position, heading=vehicle.heading, speed=vehicle.speed,
                   style=getattr(vehicle, "style", "normal"), route=vehicle.route,
                   target_lane_index=vehicle.target_lane_index)
