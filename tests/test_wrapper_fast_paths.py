"""The wrapper's cheaper scene gathering against the straightforward calls it replaces, on env states."""

from __future__ import annotations

import numpy as np

from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.safety.game_prior import fcfs_floats, fcfs_score, order_floats, score_order
from sb3_magaddpg.safety.scene import _vehicle_route, gather_routes, hv_model_table, vehicle_route
from tests.reference_roads import reference_neighbours


def random_states(steps: int, seed: int, lanes: int = 1, **config):
    """The wrapper (monitor mode) on ``steps`` states of a random-policy heterogeneous run."""
    env = make_parallel_env(traffic="heterogeneous", lanes=lanes, safety=True, safety_inspector=False, **config)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if not env.agents:
            env.reset()
        yield env
        env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})


def test_front_vehicle_is_the_leader_search_and_lane_distance() -> None:
    checked = 0
    for env in random_states(200, seed=5, lanes=2, hv_arrival_rate=1.0):
        road = env.unwrapped.road
        for vehicle in road.vehicles:
            front, gap = road.front_vehicle(vehicle)
            want = reference_neighbours(road, vehicle)[0]  # highway-env's connected-lane search on the route
            assert front is want
            assert gap == (np.inf if want is None else vehicle.lane_distance_to(want))  # the same floats
            checked += want is not None
    assert checked > 300


def test_route_scene_equals_gather_routes_and_hv_models() -> None:
    for env in random_states(120, seed=6):
        scene, raw = env.route_scene()
        want = gather_routes(env.unwrapped, scene.tables, models=True)
        for key in ("ids", "is_cav", "crashed", "route", "s", "speed"):
            np.testing.assert_array_equal(raw[key], want[key], err_msg=key)
            assert raw[key].dtype == want[key].dtype
        static = want["crashed"] & want["is_cav"]
        np.testing.assert_array_equal(scene.speed, np.where(static, 0.0, want["speed"]))
        hv = np.flatnonzero(~want["is_cav"])
        idm, gap, lead = scene.hv_model(hv)
        keys = ("v0", "a", "b", "time_headway", "d0", "delta")
        np.testing.assert_array_equal(np.stack(idm), np.stack([want[k] for k in keys]))
        np.testing.assert_array_equal(gap, want["leader_gap"])
        np.testing.assert_array_equal(lead, want["leader_speed"])
        np.testing.assert_array_equal(hv_model_table(env.unwrapped, hv.tolist()), hv_model_table(env.unwrapped, hv))


def test_vehicle_route_memo_equals_the_computation() -> None:
    for env in random_states(150, seed=7, lanes=2):
        tables = env.route_tables()
        for vehicle in env.unwrapped.road.vehicles:
            network = vehicle.road.network
            got = vehicle_route(vehicle, tables)
            assert got == _vehicle_route(vehicle, network, vehicle.lane_index, list(vehicle.route or []), tables)


def test_float_prior_helpers_equal_the_array_versions() -> None:
    rng = np.random.default_rng(0)
    for n in range(1, 6):
        for _ in range(50):
            zone = np.where(rng.random((n, n)) < 0.3, np.inf, rng.uniform(0, 40, (n, n)).round(1))
            speed = rng.choice([0.0, 0.5, 3.0, 8.0], n)
            score = fcfs_floats(zone.tolist(), speed.tolist())
            np.testing.assert_array_equal(score, fcfs_score(zone, speed))
            tie = rng.choice([0.0, 1.0], n).tolist()
            assert order_floats(score) == score_order(np.array(score)).tolist()
            assert order_floats(score, tie) == score_order(np.array(score), np.array(tie)).tolist()


def test_scene_from_lists_and_visible_lists_equal_the_arrays() -> None:
    from sb3_magaddpg.safety.prediction import rollout_idm_rows
    from sb3_magaddpg.safety.route_inspector import RouteScene, inspect_routes

    checked = 0
    for env in random_states(80, seed=8):
        scene, raw = env.route_scene()
        for key in ("route", "s", "speed", "ids"):
            np.testing.assert_array_equal(getattr(scene, key), raw[key] if key != "speed" else scene.speed)
        assert scene.n_vehicles == raw["ids"].size
        arrays = RouteScene(raw["route"], raw["s"], scene.speed, scene.tables, ids=raw["ids"], model=scene.model,
                            model_rows=scene.model_rows)
        n_cav = min(len(env.agents), scene.n_vehicles)
        if n_cav == 0:
            continue
        rng = np.random.default_rng(checked)
        visible = rng.random((n_cav, scene.n_vehicles)) < 0.7
        actions = rng.uniform(-1, 1, n_cav)
        order = rng.permutation(n_cav)
        cav = np.arange(n_cav)
        a = inspect_routes(actions, cav, order, scene, env.config, visible=visible.tolist())
        b = inspect_routes(actions, cav, order, arrays, env.config, visible=visible)
        for field in ("actions", "corrected", "rank", "ci_before", "ci_after", "plans"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
        checked += 1
    assert checked > 50
    speed = [3.0, 8.0]
    params = [(10.0, 3.0, 5.0, 1.5, 5.0, 4.0, np.inf, 0.0), (12.0, 2.0, 4.0, 1.0, 4.0, 4.0, 9.0, 6.0)]
    np.testing.assert_array_equal(rollout_idm_rows(speed, params, 0.1, 25, start=[10.0, -3.5]),
                                  np.array([[10.0], [-3.5]]) + rollout_idm_rows(speed, params, 0.1, 25))
