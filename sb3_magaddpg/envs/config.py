"""The intersection scenario's configuration: defaults, the paper's driver styles, validation.

Every value the paper leaves open is chosen here and documented in ``docs/environment.md``.
Overrides are merged recursively into the defaults and validated once; an unknown key or a bad
value raises a ``ValueError`` that names it.
"""

from __future__ import annotations

import copy
import math
import numbers
from typing import Any

TRAFFIC_MODES = ("cav_only", "homogeneous", "heterogeneous")

# Paper Table I (Zhang et al. 2021). The jam distance d0 is a bumper-to-bumper gap; highway-env's
# IDM measures the gap centre to centre, so DISTANCE_WANTED = d0 + vehicle length.
DRIVER_STYLES: dict[str, dict[str, float]] = {
    "aggressive": {"jam_distance": 3.38, "time_headway": 0.86, "max_acceleration": 1.35, "max_deceleration": 2.07},
    "normal": {"jam_distance": 3.67, "time_headway": 1.14, "max_acceleration": 1.34, "max_deceleration": 2.06},
    "timid": {"jam_distance": 3.69, "time_headway": 1.27, "max_acceleration": 1.36, "max_deceleration": 1.99},
}

OBSERVATION_FEATURES = ("presence", "x", "y", "vx", "vy", "cos_h", "sin_h", "priority_road")


def default_config() -> dict[str, Any]:
    """The scenario defaults (highway-env keys where highway-env has one)."""
    return {
        # highway-env keys
        "simulation_frequency": 10,  # [Hz] (highway-env: 15; 10 keeps whole frames per 0.5 s decision)
        "policy_frequency": 2,  # [Hz] one decision every 0.5 s
        "duration": 30.0,  # [s] time limit (truncation)
        "controlled_vehicles": 4,  # one CAV per approach S, W, N, E
        "screen_width": 600,
        "screen_height": 600,
        "centering_position": [0.5, 0.5],
        "scaling": 4.0,
        "show_trajectories": False,
        "render_agent": True,
        "offscreen_rendering": True,
        "manual_control": False,
        "real_time_rendering": False,
        "neighbour_vehicles_connected_lanes": True,  # HVs' leaders on the next lane segment too (highway-env PR #667)
        # scenario
        "lanes": 1,  # lanes per direction on every arm: 1, 2 or 3
        "traffic": "heterogeneous",  # cav_only | homogeneous | heterogeneous
        "homogeneous_style": "normal",  # the single HV style of homogeneous traffic
        "style_probabilities": [1 / 3, 1 / 3, 1 / 3],  # aggressive, normal, timid (heterogeneous)
        "initial_hv_count": 6,  # HVs placed on the approaches at reset (not in cav_only)
        "hv_arrival_rate": 0.25,  # [veh/s] Poisson arrivals of new HVs over the whole junction
        "hv_route_probabilities": [0.5, 0.25, 0.25],  # straight, left, right
        "hv_speed": [6.0, 9.0],  # [m/s] initial speed range of HVs
        "hv_desired_speed": 9.0,  # [m/s] IDM desired speed v0
        "yield_horizon": 3.0,  # [s] T_h: HVs predict others at constant speed this far ahead
        "hv_yield_rule": "committed",  # committed (v1) | lane_priority (highway-env's rule, the v0 world)
        "max_vehicles": 40,  # no new HV arrives while this many vehicles are on the road
        # CAVs
        "cav_spawn_distance": [25.0, 50.0],  # [m] distance before the junction box at reset
        "cav_speed": [4.0, 8.0],  # [m/s] initial speed range
        "cav_max_acceleration": 3.0,  # [m/s^2] a_max: action +-1 maps to +-a_max
        "cav_max_speed": 12.0,  # [m/s]
        "arrival_distance": 25.0,  # [m] along the exit lane: the CAV has arrived
        # observation
        "perception_range": 60.0,  # [m] L: HVs farther than this from the ego are not observed
        "vehicles_count": 15,  # observation rows: ego, the 3 other CAVs, up to 11 HVs
        "observation_frame": "approach",  # approach: every CAV sees the junction as if coming from S
        "features_range": {"x": [-100.0, 100.0], "y": [-100.0, 100.0], "vx": [-20.0, 20.0], "vy": [-20.0, 20.0]},
        # reward (paper section III-B, Table II)
        "collision_reward": -10.0,  # r_c
        "arrived_reward": 5.0,  # r_a
        "efficiency_reward": 0.5,  # C_e: r_e = C_e * clip((v - v_min) / (v_max - v_min), 0, 1)
        "reward_speed_range": [3.0, 9.0],  # [v_min, v_max]
        "reward_weights": {"collision": 1.0, "efficiency": 1.0, "arrival": 1.0},  # w_c, w_e, w_a
    }


_NUMBER = (int, float)

# Upper bounds that keep a step fast and the scene physical: the 1-lane junction holds about 28 vehicles (15 m
# spawn clearance), 3 lanes about 3x that; one spawn attempt scans every vehicle, so the arrival rate is capped
# above what the approaches can take (about 0.6 veh/s per lane at 9 m/s and 15 m gaps, 12 lanes at most).
MAX_ARRIVAL_RATE = 10.0  # [veh/s]
MAX_VEHICLES = 200
MAX_OBSERVED_VEHICLES = 64
MAX_SIMULATION_FREQUENCY = 100  # [Hz]
MAX_SPEED = 30.0  # [m/s]
MAX_YIELD_HORIZON = 10.0  # [s]
MAX_DURATION = 3600.0  # [s]
BOOLEAN_KEYS = ("show_trajectories", "render_agent", "offscreen_rendering", "manual_control", "real_time_rendering",
                "neighbour_vehicles_connected_lanes")


def _check_range(name: str, value: Any, low: float | None = None, high: float | None = None,
                 low_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, _NUMBER) or not math.isfinite(value):
        raise ValueError(f"config[{name!r}] must be a finite number, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"config[{name!r}] must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"config[{name!r}] must be <= {high}, got {value!r}")


def _is_integer(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _check_integer(name: str, value: Any, low: int, high: int) -> None:
    if not _is_integer(value) or not low <= value <= high:
        raise ValueError(f"config[{name!r}] must be an integer in [{low}, {high}], got {value!r}")


def _check_interval(name: str, value: Any, low: float = 0.0, high: float | None = None) -> None:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise ValueError(f"config[{name!r}] must be a pair [low, high], got {value!r}")
    for bound in value:
        _check_range(name, bound, low, high)
    if value[0] > value[1]:
        raise ValueError(f"config[{name!r}] must have low <= high, got {value!r}")


def _check_choice(name: str, value: Any, choices: tuple[Any, ...]) -> None:
    kind_ok = _is_integer(value) if _is_integer(choices[0]) else isinstance(value, type(choices[0]))
    if not kind_ok or value not in choices:
        raise ValueError(f"config[{name!r}] must be one of {choices}, got {value!r}")


def _check_probabilities(name: str, value: Any, size: int) -> None:
    if not isinstance(value, list | tuple) or len(value) != size:
        raise ValueError(f"config[{name!r}] must be a list of {size} probabilities, got {value!r}")
    for p in value:
        _check_range(name, p, 0.0)
    if abs(sum(value) - 1.0) > 1e-6:
        raise ValueError(f"config[{name!r}] must sum to 1, got {value!r}")


def merge_config(base: dict[str, Any], overrides: dict[str, Any] | None, path: str = "") -> dict[str, Any]:
    """Recursively merge ``overrides`` into a copy of ``base``; unknown keys raise ``ValueError``."""
    merged = copy.deepcopy(base)
    for key, value in (overrides or {}).items():
        name = f"{path}{key}"
        if key not in merged:
            known = ", ".join(sorted(merged))
            raise ValueError(f"unknown config key {name!r}; known keys: {known}")
        if isinstance(merged[key], dict) and key != "features_range":
            if not isinstance(value, dict):
                raise ValueError(f"config[{name!r}] must be a dict, got {value!r}")
            merged[key] = merge_config(merged[key], value, path=f"{name}.")
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def validate_config(config: dict[str, Any]) -> dict[str, Any]:
    """Check every value; return the config unchanged or raise ``ValueError`` naming the bad key and value."""
    _check_choice("lanes", config["lanes"], (1, 2, 3))
    _check_choice("traffic", config["traffic"], TRAFFIC_MODES)
    _check_choice("homogeneous_style", config["homogeneous_style"], tuple(DRIVER_STYLES))
    _check_choice("controlled_vehicles", config["controlled_vehicles"], (4,))  # one CAV per approach
    _check_choice("hv_yield_rule", config["hv_yield_rule"], ("committed", "lane_priority"))
    _check_choice("observation_frame", config["observation_frame"], ("approach", "world"))
    for key in BOOLEAN_KEYS:
        if not isinstance(config[key], bool):
            raise ValueError(f"config[{key!r}] must be True or False, got {config[key]!r}")
    _check_integer("simulation_frequency", config["simulation_frequency"], 1, MAX_SIMULATION_FREQUENCY)
    _check_integer("policy_frequency", config["policy_frequency"], 1, config["simulation_frequency"])
    if config["simulation_frequency"] % config["policy_frequency"]:
        raise ValueError(f"config['simulation_frequency'] ({config['simulation_frequency']!r}) must be a multiple of "
                         f"config['policy_frequency'], got {config['policy_frequency']!r}")
    _check_range("duration", config["duration"], 0.0, MAX_DURATION, low_open=True)
    _check_range("cav_max_acceleration", config["cav_max_acceleration"], 0.0, 10.0, low_open=True)
    for key in ("cav_max_speed", "hv_desired_speed"):
        _check_range(key, config[key], 0.0, MAX_SPEED, low_open=True)
    _check_range("perception_range", config["perception_range"], 0.0, 200.0, low_open=True)
    _check_range("hv_arrival_rate", config["hv_arrival_rate"], 0.0, MAX_ARRIVAL_RATE)
    _check_range("yield_horizon", config["yield_horizon"], 0.0, MAX_YIELD_HORIZON)
    _check_range("arrival_distance", config["arrival_distance"], 0.0, 95.0)  # exit lanes are 100 m
    for key in ("efficiency_reward", "arrived_reward"):
        _check_range(key, config[key], 0.0)
    _check_range("collision_reward", config["collision_reward"])
    _check_integer("max_vehicles", config["max_vehicles"], 0, MAX_VEHICLES)
    _check_integer("initial_hv_count", config["initial_hv_count"], 0, config["max_vehicles"])
    _check_integer("vehicles_count", config["vehicles_count"], config["controlled_vehicles"], MAX_OBSERVED_VEHICLES)
    for key in ("hv_speed", "cav_speed", "reward_speed_range"):
        _check_interval(key, config[key], 0.0, MAX_SPEED)
    if config["cav_speed"][1] > config["cav_max_speed"]:
        raise ValueError(f"config['cav_speed'] must not exceed config['cav_max_speed'] "
                         f"({config['cav_max_speed']!r}), got {config['cav_speed']!r}")
    _check_interval("cav_spawn_distance", config["cav_spawn_distance"], 0.0, 95.0)  # on the 100 m approach lanes
    if config["reward_speed_range"][0] >= config["reward_speed_range"][1]:
        raise ValueError(f"config['reward_speed_range'] must have v_min < v_max, got {config['reward_speed_range']!r}")
    _check_probabilities("style_probabilities", config["style_probabilities"], 3)
    _check_probabilities("hv_route_probabilities", config["hv_route_probabilities"], 3)
    for key in ("collision", "efficiency", "arrival"):
        _check_range(f"reward_weights.{key}", config["reward_weights"][key])
    for key in ("screen_width", "screen_height"):
        _check_integer(key, config[key], 1, 4096)
    _check_range("scaling", config["scaling"], 0.0, low_open=True)
    _check_interval("centering_position", config["centering_position"], -math.inf)
    ranges = config["features_range"]
    if not isinstance(ranges, dict) or set(ranges) != {"x", "y", "vx", "vy"}:
        raise ValueError(f"config['features_range'] must be a dict with the keys x, y, vx, vy, got {ranges!r}")
    for key in ("x", "y", "vx", "vy"):
        bounds = config["features_range"][key]
        _check_interval(f"features_range.{key}", bounds, low=-math.inf)
        if bounds[1] <= 0:  # the observation divides by the upper bound
            raise ValueError(f"config['features_range.{key}'] must have an upper bound > 0 (observations are "
                             f"divided by it), got {bounds!r}")
    return config


def make_config(overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Defaults merged with ``overrides`` and validated."""
    return validate_config(merge_config(default_config(), overrides))
