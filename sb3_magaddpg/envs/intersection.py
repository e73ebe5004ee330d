"""The multi-agent intersection env: 4 CAVs on left-turn routes among HVs of three driver styles.

A highway-env ``AbstractEnv`` (its road network, vehicle classes and rendering), with its own
spawning, observation, reward and episode logic. The joint interface is gymnasium's: the action
is a ``(4, 1)`` array of normalised accelerations, the observation a ``(4, rows, 8)`` array, and
``info["agents"]`` holds one dict per CAV. :func:`sb3_magaddpg.make_parallel_env` turns it
into a PettingZoo parallel env.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import ActionType
from highway_env.envs.common.observation import ObservationType

from sb3_magaddpg.envs.config import DRIVER_STYLES, OBSERVATION_FEATURES, default_config, make_config, merge_config
from sb3_magaddpg.envs.geometry import JunctionNetwork
from sb3_magaddpg.envs.observation import Observations, VehicleArrays, build_observations
from sb3_magaddpg.envs.road import (
    ACCESS_LENGTH,
    ROUTE_TURNS,
    allowed_start_lanes,
    approach_arm,
    is_priority_arm,
    make_intersection_network,
    route_lanes,
)
from sb3_magaddpg.envs.traffic import IntersectionRoad
from sb3_magaddpg.envs.vehicles import CAVehicle, HumanVehicle

N_CAVS = 4
SPAWN_CLEARANCE = 15.0  # [m] no vehicle is placed closer than this to another one


class CAVAccelerationAction(ActionType):
    """Each CAV's normalised longitudinal acceleration in [-1, 1], times ``cav_max_acceleration``.

    Values outside [-1, 1] are clipped; NaN/inf or a wrong shape raise ``ValueError``.
    """

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(N_CAVS, 1), dtype=np.float32)

    @property
    def vehicle_class(self) -> type:
        return CAVehicle

    def validate(self, action: Any) -> np.ndarray:
        """The action as a clipped (4,) float array; raises ``ValueError`` on a bad one."""
        try:
            array = np.asarray(action, dtype=float)
        except (TypeError, ValueError) as error:
            raise ValueError(f"action must be numeric with shape (4, 1) or (4,), got {action!r}") from error
        if array.shape not in ((N_CAVS, 1), (N_CAVS,)):
            raise ValueError(f"action must have shape (4, 1) or (4,), got shape {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"action contains NaN or inf: {array.reshape(-1).tolist()}")
        return np.clip(array.reshape(N_CAVS), -1.0, 1.0)

    def act(self, action: np.ndarray) -> None:
        a_max = self.env.config["cav_max_acceleration"]
        for vehicle, value in zip(self.env.controlled_vehicles, action, strict=True):
            vehicle.acceleration_command = float(value) * a_max


class CAVMatrixObservation(ObservationType):
    """The observation matrices of the 4 CAVs, ``(4, vehicles_count, 8)``; see ``observation.py``."""

    def space(self) -> spaces.Box:
        rows = self.env.config["vehicles_count"]
        return spaces.Box(-1.0, 1.0, shape=(N_CAVS, rows, len(OBSERVATION_FEATURES)), dtype=np.float32)

    def observe(self) -> np.ndarray:
        return self.env.observe().matrices


class CAVIntersectionEnv(AbstractEnv):
    """Cross-shaped unsignalized intersection with 4 CAVs (one per arm, all turning left) and HVs.

    :param config: overrides of :func:`sb3_magaddpg.envs.config.default_config` (validated)
    :param render_mode: ``None`` or ``"rgb_array"`` (``"human"`` needs a display)
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    @classmethod
    def default_config(cls) -> dict:
        return default_config()

    def configure(self, config: dict | None) -> None:
        """Merge ``config`` into the current config (recursively) and validate it."""
        self.config = make_config(merge_config(self.config, config)) if config else make_config(self.config)

    def define_spaces(self) -> None:
        self.observation_type = CAVMatrixObservation(self)
        self.action_type = CAVAccelerationAction(self)
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    # -- scenario ---------------------------------------------------------------------------------
    def _reset(self) -> None:
        cfg = self.config
        self.road = IntersectionRoad(self._network(cfg["lanes"]), self.np_random,
                                     record_history=cfg["show_trajectories"], yield_horizon=cfg["yield_horizon"],
                                     connected_lanes=cfg["neighbour_vehicles_connected_lanes"],
                                     yield_rule=cfg["hv_yield_rule"])
        self._priority_arms = [is_priority_arm(self.road.network, arm) for arm in range(4)]
        self._next_id = 0
        self.controlled_vehicles = []
        for arm in range(N_CAVS):
            lane_index = (f"o{arm}", f"ir{arm}", 0)
            lane = self.road.network.get_lane(lane_index)
            s = ACCESS_LENGTH - self.np_random.uniform(*cfg["cav_spawn_distance"])
            cav = CAVehicle(self.road, lane.position(s, 0.0), lane.heading_at(s),
                            speed=self.np_random.uniform(*cfg["cav_speed"]),
                            route=route_lanes(arm, "left", 0, cfg["lanes"]), max_speed=cfg["cav_max_speed"],
                            max_braking=cfg["cav_max_acceleration"])
            cav.arm = arm
            self._register(cav)
            self.controlled_vehicles.append(cav)
        self.cav_ids = [cav.vehicle_id for cav in self.controlled_vehicles]
        self.finished = [False] * N_CAVS
        self.outcomes = [{"crashed": False, "arrived": False} for _ in range(N_CAVS)]
        if cfg["traffic"] != "cav_only":
            for _ in range(cfg["initial_hv_count"]):
                self._spawn_hv(initial=True)
        self._observations: Observations | None = None

    def _network(self, lanes: int) -> JunctionNetwork:
        """The junction's network with ``lanes`` lanes, built once per env and kept over the episodes.

        Its lanes never change; its tables (the lanes' frames, :func:`~sb3_magaddpg.envs.geometry.lane_table`) are
        then built once as well.
        """
        networks = self.__dict__.setdefault("_networks", {})
        if lanes not in networks:
            networks[lanes] = JunctionNetwork(make_intersection_network(lanes))
        return networks[lanes]

    def _register(self, vehicle: Any) -> None:
        vehicle.vehicle_id = self._next_id
        self._next_id += 1
        self.road.vehicles.append(vehicle)
        self.road.invalidate()

    def _hv_style(self) -> str:
        if self.config["traffic"] == "homogeneous":
            return self.config["homogeneous_style"]
        return str(self.np_random.choice(list(DRIVER_STYLES), p=self.config["style_probabilities"]))

    def _spawn_hv(self, initial: bool) -> HumanVehicle | None:
        """Place one HV on a random approach, lane and route; ``None`` if the spot is taken."""
        cfg = self.config
        if len(self.road.vehicles) >= cfg["max_vehicles"]:
            return None
        arm = int(self.np_random.integers(4))
        turn = ROUTE_TURNS[int(self.np_random.choice(3, p=cfg["hv_route_probabilities"]))]
        lane_id = int(self.np_random.choice(allowed_start_lanes(turn, cfg["lanes"])))
        lane = self.road.network.get_lane((f"o{arm}", f"ir{arm}", lane_id))
        s = self.np_random.uniform(0.0, ACCESS_LENGTH - 20.0) if initial else self.np_random.uniform(0.0, 5.0)
        position = lane.position(s, 0.0)
        if any(np.linalg.norm(v.position - position) < SPAWN_CLEARANCE for v in self.road.vehicles):
            return None
        hv = HumanVehicle(self.road, position, lane.heading_at(s), speed=self.np_random.uniform(*cfg["hv_speed"]),
                          style=self._hv_style(), desired_speed=cfg["hv_desired_speed"],
                          route=route_lanes(arm, turn, lane_id, cfg["lanes"]))
        hv.randomize_behavior()
        hv.turn = turn
        self._register(hv)
        return hv

    def _traffic_update(self) -> None:
        """HVs that left the junction are removed; new HVs arrive (Poisson, ``hv_arrival_rate``)."""
        self.road.vehicles = [v for v in self.road.vehicles if v.is_cav or not self._has_left(v)]
        self.road.invalidate()
        if self.config["traffic"] == "cav_only":
            return
        arrivals = self.np_random.poisson(self.config["hv_arrival_rate"] / self.config["policy_frequency"])
        for _ in range(int(arrivals)):
            self._spawn_hv(initial=False)

    @staticmethod
    def _has_left(vehicle: Any) -> bool:
        _from, _to, _ = vehicle.lane_index
        return _from.startswith("il") and vehicle.lane_coordinate() >= vehicle.lane.length - 4 * vehicle.LENGTH

    def has_arrived(self, vehicle: CAVehicle) -> bool:
        """On the exit lane and at least ``arrival_distance`` metres along it."""
        _from, _to, _ = vehicle.lane_index
        return (_from.startswith("il") and _to.startswith("o")
                and vehicle.lane_coordinate() >= self.config["arrival_distance"])

    # -- observation --------------------------------------------------------------------------------
    def vehicle_arrays(self) -> VehicleArrays:
        """Every vehicle on the road as arrays.

        ``priority_road``: whether the vehicle's approach arm is on the priority road (a CAV's ``arm``;
        an HV's from its lane and route turn, see :func:`sb3_magaddpg.envs.road.approach_arm`).
        """
        vehicles = self.road.vehicles
        priority_arms = self._priority_arms
        return VehicleArrays(
            ids=np.array([v.vehicle_id for v in vehicles], dtype=np.int64),
            positions=np.array([v.position.tolist() for v in vehicles], dtype=float).reshape(-1, 2),
            velocities=np.array([(v.speed * math.cos(v.heading), v.speed * math.sin(v.heading)) for v in vehicles],
                                dtype=float).reshape(-1, 2),  # highway-env's speed * direction
            headings=np.array([v.heading for v in vehicles], dtype=float),
            is_cav=np.array([v.is_cav for v in vehicles], dtype=bool),
            priority_road=np.array([priority_arms[v.arm if v.is_cav else approach_arm(v.lane_index, v.turn)]
                                    for v in vehicles], dtype=bool),
        )

    def observe(self) -> Observations:
        """The CAVs' observations of the current state (cached until the next step)."""
        if self._observations is None:
            cfg = self.config
            self._observations = build_observations(
                self.vehicle_arrays(), self.cav_ids, [cav.arm for cav in self.controlled_vehicles],
                cfg["vehicles_count"], cfg["perception_range"], cfg["features_range"], cfg["observation_frame"])
        return self._observations

    # -- step ----------------------------------------------------------------------------------------
    def agent_reward(self, speed: float, crashed: bool, arrived: bool) -> float:
        """w_c r_c + w_e r_e + w_a r_a (paper section III-B) for one CAV and one step."""
        cfg = self.config
        v_min, v_max = cfg["reward_speed_range"]
        r_c = cfg["collision_reward"] if crashed else 0.0
        r_e = cfg["efficiency_reward"] * min(max((speed - v_min) / (v_max - v_min), 0.0), 1.0)
        r_a = cfg["arrived_reward"] if arrived else 0.0
        w = cfg["reward_weights"]
        return w["collision"] * r_c + w["efficiency"] * r_e + w["arrival"] * r_a

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.road is None:
            raise RuntimeError("call reset() before step()")
        if all(self.finished):
            raise RuntimeError("the episode is over: call reset()")
        executed = self.action_type.validate(action)
        executed[np.array(self.finished)] = 0.0
        self.time += 1 / self.config["policy_frequency"]
        self._simulate(executed)
        rewards, agents = np.zeros(N_CAVS), []
        for k, cav in enumerate(self.controlled_vehicles):
            info = {"crashed": cav.crashed, "arrived": cav.arrived, "speed": float(cav.speed),
                    "executed_action": np.array([executed[k]], dtype=np.float32), "terminated": False}
            if not self.finished[k]:
                cav.arrived = not cav.crashed and self.has_arrived(cav)
                rewards[k] = self.agent_reward(cav.speed, cav.crashed, cav.arrived)
                info.update(crashed=cav.crashed, arrived=cav.arrived, terminated=cav.crashed or cav.arrived)
                self.finished[k] = info["terminated"]
                self.outcomes[k] = {"crashed": cav.crashed, "arrived": cav.arrived}
                if cav.arrived:
                    self.road.vehicles.remove(cav)  # it has left the junction
                    self.road.invalidate()
            agents.append(info)
        terminated = all(self.finished)
        truncated = not terminated and self.time >= self.config["duration"]
        if not terminated and not truncated:
            self._traffic_update()
        self._observations = None
        obs = self.observe().matrices
        info = self._episode_info(agents, terminated or truncated)
        info["agents_rewards"] = rewards.copy()
        if self.render_mode == "human":
            self.render()
        return obs, float(rewards.mean()), terminated, truncated, info

    def _simulate(self, action: np.ndarray | None = None) -> None:
        frames = self.config["simulation_frequency"] // self.config["policy_frequency"]
        if action is not None:
            self.action_type.act(action)
        self.road.validate()  # the caches of this state may have been built between two decisions
        for frame in range(frames):
            self.road.act()
            self.road.step(1 / self.config["simulation_frequency"])
            self.steps += 1
            if frame < frames - 1:
                self._automatic_rendering()
        self.enable_auto_render = False

    def _episode_info(self, agents: list[dict], done: bool) -> dict:
        info: dict[str, Any] = {"agents": agents, "time": self.time,
                                "n_vehicles": len(self.road.vehicles)}
        if done:
            success = all(o["arrived"] for o in self.outcomes) and not any(o["crashed"] for o in self.outcomes)
            info["success"] = success
            for agent in agents:
                agent["success"] = success
        return info

    def _info(self, obs: Any, action: Any = None) -> dict:
        # Reset infos stay empty per agent: SuperSuit merges them over the last step's infos on auto-reset.
        return self._episode_info([{} for _ in self.controlled_vehicles], done=False)
