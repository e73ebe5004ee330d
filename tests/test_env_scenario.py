"""The scenario's content: road layout, routes, driver styles, traffic modes, rewards, episode ends."""

import numpy as np
import pytest

from sb3_magaddpg.envs import DRIVER_STYLES
from sb3_magaddpg.envs.road import ROUTE_TURNS, allowed_start_lanes, make_intersection_network, route_lanes
from sb3_magaddpg.envs.vehicles import HumanVehicle
from sb3_magaddpg.make_env import make_parallel_env


@pytest.mark.parametrize("lanes", [1, 2, 3])
def test_network_lanes_and_turn_connections(lanes):
    net = make_intersection_network(lanes)
    for arm in range(4):
        assert len(net.graph[f"o{arm}"][f"ir{arm}"]) == lanes
        assert len(net.graph[f"il{arm}"][f"o{arm}"]) == lanes
        assert len(net.graph[f"ir{arm}"][f"il{(arm + 2) % 4}"]) == lanes  # straight from every lane
        assert len(net.graph[f"ir{arm}"][f"il{(arm + 1) % 4}"]) == 1  # one left-turn connection
        assert len(net.graph[f"ir{arm}"][f"il{(arm - 1) % 4}"]) == 1  # one right-turn connection
        # turns start where the proper lane ends and end on the proper exit lane
        left = net.get_lane((f"ir{arm}", f"il{(arm + 1) % 4}", 0))
        right = net.get_lane((f"ir{arm}", f"il{(arm - 1) % 4}", 0))
        approach = net.graph[f"o{arm}"][f"ir{arm}"]
        np.testing.assert_allclose(left.position(0, 0), approach[0].position(approach[0].length, 0), atol=1e-9)
        np.testing.assert_allclose(right.position(0, 0), approach[-1].position(approach[-1].length, 0), atol=1e-9)
        left_exit = net.get_lane((f"il{(arm + 1) % 4}", f"o{(arm + 1) % 4}", 0))
        right_exit = net.get_lane((f"il{(arm - 1) % 4}", f"o{(arm - 1) % 4}", lanes - 1))
        np.testing.assert_allclose(left.position(left.length, 0), left_exit.position(0, 0), atol=1e-9)
        np.testing.assert_allclose(right.position(right.length, 0), right_exit.position(0, 0), atol=1e-9)
    assert allowed_start_lanes("left", lanes) == [0]
    assert allowed_start_lanes("right", lanes) == [lanes - 1]
    assert allowed_start_lanes("straight", lanes) == list(range(lanes))


@pytest.mark.parametrize("lanes", [1, 2, 3])
def test_cavs_turn_left_from_every_arm(lanes):
    env = make_parallel_env(lanes=lanes, seed=0).unwrapped
    for arm, cav in enumerate(env.controlled_vehicles):
        assert cav.lane_index == (f"o{arm}", f"ir{arm}", 0)
        assert cav.route[-1][:2] == (f"il{(arm + 1) % 4}", f"o{(arm + 1) % 4}")
        assert cav.route == route_lanes(arm, "left", 0, lanes)


def test_cavs_arrive_by_the_left_exit():
    env = make_parallel_env(traffic="cav_only", seed=0, cav_spawn_distance=[20.0, 20.0], duration=200.0)
    u = env.unwrapped
    # CAVs one at a time: cav_k drives while the others wait, so nothing collides
    for k in range(4):
        cav = u.controlled_vehicles[k]
        for _ in range(60):
            if f"cav_{k}" not in env.agents:
                break
            actions = {a: np.array([0.5 if a == f"cav_{k}" else -1.0], dtype=np.float32) for a in env.agents}
            _, rewards, terms, _, infos = env.step(actions)
        assert infos[f"cav_{k}"]["arrived"] and not infos[f"cav_{k}"]["crashed"]
        assert rewards[f"cav_{k}"] >= 5.0
        assert cav.lane_index[:2] == (f"il{(k + 1) % 4}", f"o{(k + 1) % 4}")
    assert infos["cav_3"]["success"] is True


def _hv_styles(traffic, episodes=6, **config):
    styles = []
    env = make_parallel_env(traffic=traffic, seed=1, initial_hv_count=10, hv_arrival_rate=1.0, **config)
    for _ in range(episodes):
        for _ in range(4):
            if env.agents:
                env.step({a: np.zeros(1, dtype=np.float32) for a in env.agents})
        styles += [v for v in env.unwrapped.road.vehicles if isinstance(v, HumanVehicle)]
        env.reset()
    return styles


def test_driver_styles_follow_table_1():
    hvs = _hv_styles("heterogeneous")
    assert {v.style for v in hvs} == {"aggressive", "normal", "timid"}
    for v in hvs:
        params = DRIVER_STYLES[v.style]
        assert v.TIME_WANTED == params["time_headway"]
        assert v.COMFORT_ACC_MAX == params["max_acceleration"]
        assert v.COMFORT_ACC_MIN == -params["max_deceleration"]
        assert v.DISTANCE_WANTED == pytest.approx(params["jam_distance"] + 5.0)  # bumper gap + length
    assert DRIVER_STYLES["aggressive"]["time_headway"] == 0.86
    assert DRIVER_STYLES["timid"]["max_deceleration"] == 1.99


def test_traffic_modes():
    assert {v.style for v in _hv_styles("homogeneous")} == {"normal"}
    assert {v.style for v in _hv_styles("homogeneous", homogeneous_style="timid")} == {"timid"}
    assert _hv_styles("cav_only") == []


def test_hv_routes_start_from_proper_lanes():
    env = make_parallel_env(lanes=3, seed=2, initial_hv_count=20).unwrapped
    hvs = [v for v in env.road.vehicles if isinstance(v, HumanVehicle)]
    assert len(hvs) >= 8
    assert {v.turn for v in hvs} <= set(ROUTE_TURNS)
    for v in hvs:
        assert v.lane_index[2] in allowed_start_lanes(v.turn, 3)


def test_reward_terms():
    env = make_parallel_env(seed=0).unwrapped
    assert env.agent_reward(3.0, False, False) == pytest.approx(0.0)
    assert env.agent_reward(6.0, False, False) == pytest.approx(0.25)  # C_e * (6 - 3) / (9 - 3)
    assert env.agent_reward(12.0, False, False) == pytest.approx(0.5)  # clipped at v_max
    assert env.agent_reward(0.0, True, False) == pytest.approx(-10.0)
    assert env.agent_reward(9.0, False, True) == pytest.approx(5.5)
    weighted = make_parallel_env(seed=0, reward_weights={"collision": 0.5, "efficiency": 2.0, "arrival": 0.0})
    assert weighted.unwrapped.agent_reward(9.0, True, True) == pytest.approx(0.5 * -10 + 2.0 * 0.5)


def test_collision_ends_the_cav_with_the_penalty():
    env = make_parallel_env(traffic="cav_only", seed=0)
    u = env.unwrapped
    a, b = u.controlled_vehicles[0], u.controlled_vehicles[1]
    b.position = a.position + np.array([0.0, -3.0])  # b just ahead of a, overlapping
    b.heading = a.heading
    _, rewards, terms, _, infos = env.step({agent: np.zeros(1, dtype=np.float32) for agent in env.agents})
    for agent in ("cav_0", "cav_1"):
        assert infos[agent]["crashed"] and terms[agent]
        assert rewards[agent] < -9.0
    assert env.agents == ["cav_2", "cav_3"]
    assert not infos["cav_2"]["crashed"] and not terms["cav_2"]


def test_time_limit_truncates():
    env = make_parallel_env(traffic="cav_only", seed=0, duration=2.0)
    for _ in range(4):
        _, _, terms, truncs, _ = env.step({a: np.array([-1.0], dtype=np.float32) for a in env.agents})
    assert all(truncs.values()) and not any(terms.values())
    assert env.agents == []
