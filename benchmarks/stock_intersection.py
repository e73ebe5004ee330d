"""Stock highway-env ``MultiAgentIntersectionEnv`` with 4 CAVs on left turns (the FIELD_NOTES minimal fix).

Stock ``ContinuousAction(longitudinal=True, lateral=False)`` drives a plain ``Vehicle`` with steering
fixed at 0, so the controlled cars never turn. The minimal fix used as the speed baseline:

- :class:`LeftTurnVehicle` takes the agent's acceleration and steers with highway-env's own
  ``ControlledVehicle.steering_control`` along its planned route;
- :class:`LeftTurnAction` is a ``ContinuousAction`` whose vehicle class is ``LeftTurnVehicle``;
- :class:`StockLeftTurnIntersectionEnv` overrides ``define_spaces`` to plug one such action per
  controlled vehicle (``action_factory`` only knows built-in types) and re-plans every controlled
  vehicle's route to its left exit ``o{(c + 1) % 4}``.

Everything else (``RegulatedRoad`` yielding, ``IDMVehicle`` traffic, Kinematics observation,
``get_closest_lane_index``) is stock highway-env. ``max_vehicles`` (not a stock key) caps spawning so
the benchmark can hold the vehicle count near a target.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from highway_env.envs.common.action import ActionType, ContinuousAction, MultiAgentAction
from highway_env.envs.common.observation import observation_factory
from highway_env.envs.intersection_env import MultiAgentIntersectionEnv
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle


class LeftTurnVehicle(ControlledVehicle):
    """A controlled vehicle: the agent's acceleration, held between decisions; stock lane-following steering."""

    acceleration_command = 0.0

    def act(self, action: dict | None = None) -> None:
        if isinstance(action, dict):
            self.acceleration_command = float(action["acceleration"])
        self.follow_road()
        steering = float(np.clip(self.steering_control(self.target_lane_index),
                                 -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))
        Vehicle.act(self, {"steering": steering, "acceleration": self.acceleration_command})


class LeftTurnAction(ContinuousAction):
    """Stock continuous longitudinal action on a :class:`LeftTurnVehicle`."""

    @property
    def vehicle_class(self) -> type:
        return LeftTurnVehicle


class MultiAgentLeftTurnAction(MultiAgentAction):
    """One :class:`LeftTurnAction` per controlled vehicle (stock ``MultiAgentAction`` asks ``action_factory``)."""

    def __init__(self, env: Any, action_config: dict, **kwargs: Any) -> None:
        ActionType.__init__(self, env)
        self.action_config = action_config
        self.agents_action_types = []
        for vehicle in env.controlled_vehicles:
            action_type = LeftTurnAction(env, **action_config)
            action_type.controlled_vehicle = vehicle
            self.agents_action_types.append(action_type)

    @property
    def vehicle_class(self) -> type:
        return LeftTurnVehicle


class StockLeftTurnIntersectionEnv(MultiAgentIntersectionEnv):
    """Stock multi-agent intersection, controlled vehicle ``c`` on approach ``c`` turning left to ``o{(c+1)%4}``."""

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({
            "controlled_vehicles": 4,
            "action": {"type": "MultiAgentAction",
                       "action_config": {"type": "ContinuousAction", "longitudinal": True, "lateral": False,
                                         "acceleration_range": [-3.0, 3.0], "speed_range": [0.0, 12.0]}},
            "max_vehicles": 1000,
        })
        return config

    def define_spaces(self) -> None:
        self.observation_type = observation_factory(self, self.config["observation"])
        self.action_type = MultiAgentLeftTurnAction(self, self.config["action"]["action_config"])
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    def _make_vehicles(self, n_vehicles: int = 10) -> None:
        super()._make_vehicles(n_vehicles)
        for c, vehicle in enumerate(self.controlled_vehicles):
            vehicle.plan_route_to(f"o{(c + 1) % 4}")

    def _spawn_vehicle(self, *args: Any, **kwargs: Any) -> Vehicle | None:
        if len(self.road.vehicles) >= self.config["max_vehicles"]:
            return None
        return super()._spawn_vehicle(*args, **kwargs)


def make_stock_env(simulation_frequency: int = 10, policy_frequency: int = 2, duration: float = 30.0,
                   **config: Any) -> StockLeftTurnIntersectionEnv:
    """The stock baseline at our frequencies; ``config`` overrides any other stock key."""
    return StockLeftTurnIntersectionEnv(config={"simulation_frequency": simulation_frequency,
                                                "policy_frequency": policy_frequency, "duration": duration,
                                                **config})
