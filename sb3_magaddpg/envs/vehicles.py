"""The two kinds of vehicle on the junction: CAVs driven by the agents, HVs driven by IDM/MOBIL.

Both keep highway-env's models: the kinematic bicycle model of ``Vehicle.step`` (paper eq. 3) and
the lane-following steering of ``ControlledVehicle.steering_control`` (eqs. 1-2). HVs are
``IDMVehicle`` (eqs. 4-5, MOBIL lane changes) with per-vehicle IDM parameters from the paper's
Table I. What changes is bookkeeping: the current lane is tracked along the route (the current
road and the next one) instead of searched over the whole network at every frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from highway_env.road.road import LaneIndex, Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle

from sb3_magaddpg.envs.config import DRIVER_STYLES


class RouteTrackingMixin:
    """Track the current lane among the lanes of the current road and of the next road on the route."""

    vehicle_id: int = -1

    def on_state_update(self) -> None:
        road = self.road
        if not road:
            return
        graph = road.network.graph
        candidates: list[LaneIndex] = []
        _from, _to, _ = self.lane_index
        candidates += [(_from, _to, i) for i in range(len(graph[_from][_to]))]
        for index in self.route or ():
            if index[0] == _to and index[1] in graph.get(_to, {}):
                candidates += [(_to, index[1], i) for i in range(len(graph[_to][index[1]]))]
                break
        if self.target_lane_index[:2] != (_from, _to) and self.target_lane_index not in candidates:
            candidates.append(self.target_lane_index)
        best, best_distance = self.lane_index, np.inf
        for index in candidates:
            distance = graph[index[0]][index[1]][index[2]].distance_with_heading(self.position, self.heading)
            if distance < best_distance:
                best, best_distance = index, distance
        self.lane_index = best
        self.lane = graph[best[0]][best[1]][best[2]]
        if road.record_history:
            self.history.appendleft(self.create_from(self))


class CAVehicle(RouteTrackingMixin, ControlledVehicle):
    """A connected automated vehicle: the agent sets the longitudinal acceleration, steering follows the route.

    The acceleration command (m/s^2) is held between decisions; the speed stays in
    ``[0, max_speed]`` (no reversing): the command is cut so that one integration step cannot leave
    that range.
    """

    is_cav = True

    def __init__(self, road: Road, position: np.ndarray, heading: float = 0, speed: float = 0,
                 route: list[LaneIndex] | None = None, max_speed: float = 12.0) -> None:
        super().__init__(road, position, heading, speed, route=route)
        self.max_speed = max_speed
        self.acceleration_command = 0.0
        self.arrived = False

    def act(self, action: Any = None) -> None:
        if action is not None:
            self.acceleration_command = float(action)
        self.follow_road()
        steering = float(np.clip(self.steering_control(self.target_lane_index),
                                 -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
        Vehicle.act(self, {"steering": steering, "acceleration": self.acceleration_command})

    def step(self, dt: float) -> None:
        self._dt = dt
        super().step(dt)

    def clip_actions(self) -> None:
        super().clip_actions()
        dt = getattr(self, "_dt", None)
        if dt:
            low, high = -self.speed / dt, (self.max_speed - self.speed) / dt
            self.action["acceleration"] = float(np.clip(self.action["acceleration"], low, high))


class HumanVehicle(RouteTrackingMixin, IDMVehicle):
    """A human-driven vehicle: IDM longitudinal control with one of the paper's driver styles, MOBIL lane changes.

    The style's parameters are instance attributes, read by highway-env's IDM from ``self``:
    ``TIME_WANTED`` = T, ``COMFORT_ACC_MAX`` = a, ``COMFORT_ACC_MIN`` = -b and
    ``DISTANCE_WANTED`` = d0 + vehicle length (Table I's d0 is a bumper gap, highway-env's a centre gap).
    HVs yield (target speed 0) when the road's constant-speed prediction finds a conflict with a
    vehicle of higher priority.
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
