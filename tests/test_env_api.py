"""The intersection env's interfaces: PettingZoo API, gymnasium ids, VecEnv factory, errors."""

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import sb3_magaddpg  # noqa: F401  (registers the ids)
from sb3_magaddpg.envs import SCENARIOS
from sb3_magaddpg.envs.config import OBSERVATION_FEATURES, make_config
from sb3_magaddpg.envs.road import approach_arm, is_priority_arm, make_intersection_network
from sb3_magaddpg.make_env import make_parallel_env, make_vec_env


@pytest.mark.parametrize(("traffic", "lanes"), [("cav_only", 1), ("homogeneous", 1), ("heterogeneous", 1),
                                                ("heterogeneous", 2), ("heterogeneous", 3), ("homogeneous", 3)])
def test_parallel_api(traffic, lanes):
    parallel_api_test(make_parallel_env(traffic=traffic, lanes=lanes, seed=0), num_cycles=60)


def test_agents_and_spaces():
    env = make_parallel_env(seed=0)
    assert env.possible_agents == ["cav_0", "cav_1", "cav_2", "cav_3"]
    assert env.action_space("cav_0").shape == (1,)
    assert env.observation_space("cav_0").shape == (15, 8)
    unwrapped = env.unwrapped
    assert unwrapped.config["policy_frequency"] == 2
    assert len(unwrapped.controlled_vehicles) == 4
    assert all(cav in unwrapped.road.vehicles for cav in unwrapped.controlled_vehicles)


@pytest.mark.parametrize("env_id", list(SCENARIOS))
def test_gymnasium_ids(env_id):
    env = gymnasium.make(env_id)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4, 15, 8)
    obs, reward, terminated, truncated, info = env.step(np.zeros((4, 1), dtype=np.float32))
    assert env.observation_space.contains(obs)
    assert len(info["agents"]) == 4
    assert env.unwrapped.config["lanes"] == SCENARIOS[env_id]["lanes"]
    assert env.unwrapped.config["traffic"] == SCENARIOS[env_id]["traffic"]


def test_row_ids_identify_vehicles():
    env = make_parallel_env(seed=3, initial_hv_count=10)
    road_ids = {v.vehicle_id for v in env.unwrapped.road.vehicles}
    cav_ids = env.unwrapped.cav_ids
    for k, agent in enumerate(env.agents):
        ids = env.row_ids(agent)
        assert ids[0] == cav_ids[k]
        assert list(ids[1:4]) == [cav_ids[(k + j) % 4] for j in (1, 2, 3)]
        present = ids[ids >= 0]
        assert set(present.tolist()) <= road_ids
        obs = env.unwrapped.observe().matrices[k]
        np.testing.assert_array_equal(obs[:, 0] == 1.0, ids >= 0)


def _run(seed, steps=30):
    env = make_parallel_env(seed=seed)
    rng = np.random.default_rng(0)
    trace = []
    for _ in range(steps):
        if not env.agents:
            env.reset()
        actions = {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        trace.append((sorted(rewards.items()), [o.copy() for _, o in sorted(obs.items())]))
    return trace


def test_same_seed_same_episode():
    a, b, c = _run(7), _run(7), _run(8)
    for (ra, oa), (rb, ob) in zip(a, b, strict=True):
        assert ra == rb
        for x, y in zip(oa, ob, strict=True):
            np.testing.assert_array_equal(x, y)
    assert any(ra != rc for (ra, _), (rc, _) in zip(a, c, strict=True))


@pytest.mark.parametrize(("overrides", "word"), [
    ({"lanes": 4}, "lanes"),
    ({"traffic": "rush_hour"}, "traffic"),
    ({"hv_arrival_rate": -0.1}, "hv_arrival_rate"),
    ({"initial_hv_count": -2}, "initial_hv_count"),
    ({"no_such_key": 1}, "no_such_key"),
    ({"reward_weights": {"comfort": 1.0}}, "reward_weights.comfort"),
    ({"homogeneous_style": "sleepy"}, "homogeneous_style"),
    ({"duration": float("nan")}, "duration"),
])
def test_bad_config_names_the_key(overrides, word):
    kwargs = {"traffic": overrides.pop("traffic", "heterogeneous"), "lanes": overrides.pop("lanes", 1)}
    with pytest.raises(ValueError, match=word):
        make_parallel_env(**kwargs, **overrides)


FEATURES = {"x": [-100.0, 100.0], "y": [-100.0, 100.0], "vx": [-20.0, 20.0], "vy": [-20.0, 20.0]}


@pytest.mark.parametrize(("overrides", "message"), [
    ({"lanes": 2.0}, r"config\['lanes'\] must be one of \(1, 2, 3\), got 2.0"),
    ({"lanes": True}, r"config\['lanes'\] .* got True"),
    ({"hv_arrival_rate": 1e6}, r"config\['hv_arrival_rate'\] must be <= 10.0, got 1000000.0"),
    ({"hv_arrival_rate": 1e9}, r"config\['hv_arrival_rate'\] .* got 1000000000.0"),
    ({"features_range": {**FEATURES, "x": [-100.0, 0.0]}}, r"config\['features_range.x'\] .* upper bound > 0"),
    ({"features_range": {**FEATURES, "vy": [0.0, 0.0]}}, r"config\['features_range.vy'\] .* got \[0.0, 0.0\]"),
    ({"features_range": {"x": [-1.0, 1.0]}}, r"config\['features_range'\] must be a dict with the keys"),
    ({"controlled_vehicles": 4.0}, r"config\['controlled_vehicles'\] .* got 4.0"),
    ({"simulation_frequency": 10**6}, r"config\['simulation_frequency'\] must be an integer in \[1, 100\]"),
    ({"policy_frequency": 3}, r"config\['simulation_frequency'\] \(10\) must be a multiple .* got 3"),
    ({"yield_horizon": 1e4}, r"config\['yield_horizon'\] must be <= 10.0"),
    ({"initial_hv_count": 10**6}, r"config\['initial_hv_count'\] must be an integer in \[0, 40\], got 1000000"),
    ({"max_vehicles": 10**6}, r"config\['max_vehicles'\] .* got 1000000"),
    ({"vehicles_count": 10**5}, r"config\['vehicles_count'\] must be an integer in \[4, 64\]"),
    ({"cav_speed": [4.0, 50.0]}, r"config\['cav_speed'\] must be <= 30.0, got 50.0"),
    ({"cav_spawn_distance": [25.0, 99.0]}, r"config\['cav_spawn_distance'\] must be <= 95.0, got 99.0"),
    ({"perception_range": 0.0}, r"config\['perception_range'\] must be > 0.0, got 0.0"),
    ({"render_agent": 1}, r"config\['render_agent'\] must be True or False, got 1"),
    ({"scaling": -1.0}, r"config\['scaling'\] must be > 0.0, got -1.0"),
    ({"screen_width": 0}, r"config\['screen_width'\] must be an integer"),
    ({"reward_speed_range": [5.0, 5.0]}, r"config\['reward_speed_range'\] must have v_min < v_max, got \[5.0, 5.0\]"),
])
def test_config_bounds_name_the_key_and_the_value(overrides, message):
    with pytest.raises(ValueError, match=message):
        make_config(overrides)


def test_config_accepts_the_bounds_and_numpy_integers():
    config = make_config({"lanes": np.int64(3), "hv_arrival_rate": 10.0, "vehicles_count": 64, "max_vehicles": 200})
    assert config["lanes"] == 3 and config["hv_arrival_rate"] == 10.0
    env = make_parallel_env(traffic="heterogeneous", lanes=1, seed=0, hv_arrival_rate=10.0)
    for _ in range(3):  # the bound keeps a step fast: spawn attempts are capped by the rate
        env.step({a: np.zeros(1, dtype=np.float32) for a in env.agents})
    assert len(env.unwrapped.road.vehicles) <= env.unwrapped.config["max_vehicles"]


def test_bad_actions():
    env = gymnasium.make("sb3_magaddpg/Intersection-CAVOnly-v2")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([[np.nan], [0.0], [0.0], [0.0]]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((3, 1)))
    penv = make_parallel_env(seed=0)
    with pytest.raises(ValueError, match="shape"):
        penv.step({a: np.zeros(2, dtype=np.float32) for a in penv.agents})
    with pytest.raises(ValueError, match="unknown agents"):
        penv.step({"cav_9": np.zeros(1, dtype=np.float32)})


@pytest.mark.parametrize(("actions", "kind"), [([0.1, 0.1, 0.1, 0.1], "list"),
                                               (np.zeros(4, dtype=np.float32), "ndarray"), (None, "NoneType"),
                                               ((0.0,) * 4, "tuple")])
def test_step_with_something_else_than_a_dict_names_it(actions, kind):
    env = make_parallel_env(traffic="cav_only", seed=0)
    with pytest.raises(ValueError, match=rf"actions must be a dict \{{agent: action\}} .* got {kind}"):
        env.step(actions)
    with pytest.raises(ValueError, match="action of 'cav_0' must be a number, got 'fast'"):
        env.step({"cav_0": "fast", **{a: [0.0] for a in env.agents[1:]}})


def test_joint_action_is_the_checked_input_of_step():
    env = make_parallel_env(traffic="cav_only", seed=0)
    joint = env.joint_action({"cav_0": 0.5, "cav_1": [-1.0], "cav_2": np.float32(0.25), "cav_3": np.zeros(1)})
    assert joint.dtype == np.float32 and joint.tolist() == [[0.5], [-1.0], [0.25], [0.0]]
    with pytest.raises(ValueError, match="got list"):
        env.joint_action([0.0] * 4)


def test_step_before_reset_and_after_the_end_needs_a_reset():
    env = make_parallel_env(traffic="cav_only")  # no seed: not reset yet
    time = env.unwrapped.time
    with pytest.raises(gymnasium.error.ResetNeeded, match="reset"):
        env.step({a: np.zeros(1, dtype=np.float32) for a in env.possible_agents})
    assert env.unwrapped.time == time  # the simulation did not advance
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.ones(1, dtype=np.float32) for a in env.agents})
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step({})
    env.reset(seed=1)
    assert env.step({a: np.zeros(1, dtype=np.float32) for a in env.agents})[0]


def test_out_of_range_actions_are_clipped():
    env = make_parallel_env(traffic="cav_only", seed=0)
    speeds = [cav.speed for cav in env.unwrapped.controlled_vehicles]
    _, _, _, _, infos = env.step({a: np.array([5.0], dtype=np.float32) for a in env.agents})
    for k, agent in enumerate(env.possible_agents):
        assert infos[agent]["executed_action"][0] == 1.0
        # full throttle for 0.5 s at a_max = 3 m/s^2 (capped by the max speed)
        assert infos[agent]["speed"] == pytest.approx(min(speeds[k] + 1.5, 12.0), abs=1e-6)


def test_no_reversing():
    env = make_parallel_env(traffic="cav_only", seed=0)
    for _ in range(8):
        _, _, _, _, infos = env.step({a: np.array([-1.0], dtype=np.float32) for a in env.agents})
    assert all(info["speed"] == pytest.approx(0.0, abs=1e-9) for info in infos.values())


def test_vec_env_slots_seeding_and_episode_ends():
    def rollout(seed):
        venv = make_vec_env("sb3_magaddpg/Intersection-Heterogeneous-v2", n_envs=2, seed=seed)
        assert venv.num_envs == 8
        obs = venv.reset()
        rng = np.random.default_rng(1)
        first = obs.copy()
        ends = np.zeros(8, dtype=int)
        done_this_episode = np.zeros(8, dtype=bool)
        episodes = 0
        for _ in range(150):
            obs, _, dones, infos = venv.step(rng.uniform(-0.2, 1, (8, 1)).astype(np.float32))
            ends += dones
            for i, (done, info) in enumerate(zip(dones, infos, strict=True)):
                if done:
                    assert info["active"] and "episode" in info
                    assert info["crashed"] or info["arrived"] or info["TimeLimit.truncated"]
                    assert not done_this_episode[i], "an agent reported two episode ends in one episode"
                    done_this_episode[i] = True
                elif not info["active"] and "success" not in info:
                    assert done_this_episode[i] and not obs[i].any()  # padding after the agent finished
            for copy_ in range(2):
                block = slice(4 * copy_, 4 * copy_ + 4)
                if "success" in infos[4 * copy_]:
                    assert all("success" in info for info in infos[block])
                    assert done_this_episode[block].all()
                    done_this_episode[block] = False
                    episodes += 1
        assert episodes >= 4
        return first, ends

    first, ends = rollout(11)
    first_again, ends_again = rollout(11)
    np.testing.assert_array_equal(first, first_again)
    np.testing.assert_array_equal(ends, ends_again)
    assert not np.array_equal(first[:4], first[4:])  # copies are seeded apart


def test_render_rgb_array_headless():
    env = make_parallel_env(seed=0, render_mode="rgb_array")
    frame = env.render()
    assert frame.shape == (600, 600, 3)
    assert frame.std() > 5  # not a blank frame


def test_episode_lengths_do_not_count_padding_steps():
    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v2", n_envs=1, seed=3)
    venv.reset()
    rng = np.random.default_rng(0)
    active_steps = np.zeros(4, dtype=int)
    checked = 0
    for _ in range(120):
        _, _, dones, infos = venv.step(rng.uniform(-0.2, 1, (4, 1)).astype(np.float32))
        for i, (done, info) in enumerate(zip(dones, infos, strict=True)):
            active_steps[i] += info["active"]
            if done:
                assert info["episode"]["l"] == active_steps[i]
                active_steps[i] = 0
                checked += 1
    assert checked >= 8


PRIORITY = OBSERVATION_FEATURES.index("priority_road")


@pytest.mark.parametrize("lanes", [1, 2, 3])
def test_priority_road_is_the_horizontal_one(lanes):
    network = make_intersection_network(lanes)
    assert [is_priority_arm(network, arm) for arm in range(4)] == [False, True, False, True]  # S, W, N, E


def test_approach_arm_on_approach_box_and_exit_lanes():
    assert approach_arm(("o3", "ir3", 1), "right") == 3
    assert approach_arm(("ir1", "il3", 0), "straight") == 1
    assert [approach_arm((f"il{d}", f"o{d}", 0), "left") for d in range(4)] == [3, 0, 1, 2]
    assert approach_arm(("il0", "o0", 0), "straight") == 2 and approach_arm(("il0", "o0", 0), "right") == 1


def _priority_rows_by_arm(env, policy) -> tuple[int, set[str]]:
    """Run one episode checking the priority_road column of every row; the HV rows seen and their roads."""
    u = env.unwrapped
    arm_of = {cav.vehicle_id: cav.arm for cav in u.controlled_vehicles}
    seen_lanes, hv_rows = set(), 0
    while env.agents:
        for v in u.road.vehicles:  # every HV enters on its approach lane o{c} -> ir{c}: note its arm there
            if v.vehicle_id not in arm_of:
                assert v.lane_index[0].startswith("o")
                arm_of[v.vehicle_id] = int(v.lane_index[0][1:])
        lane_of = {v.vehicle_id: v.lane_index[0].rstrip("0123") for v in u.road.vehicles}
        observations = u.observe()
        for k in range(4):
            ids, rows = observations.row_ids[k], observations.matrices[k]
            assert not rows[ids < 0].any()  # empty rows are zeros, the new column too
            if ids[0] >= 0:
                assert rows[0, PRIORITY] == (1.0 if k in (1, 3) else 0.0)  # cav_k comes from arm k
            for row, vid in enumerate(ids):
                if vid >= 0:
                    assert rows[row, PRIORITY] == (1.0 if arm_of[vid] in (1, 3) else 0.0), (k, row, vid)
                    if row >= 4:
                        hv_rows += 1
                        seen_lanes.add(lane_of[vid])
        env.step({a: policy() for a in env.agents})
    return hv_rows, seen_lanes


def test_priority_road_feature_by_approach_arm():
    """1 for vehicles from the west and east arms, 0 from the south and north ones, 0 on empty rows."""
    assert OBSERVATION_FEATURES[-1] == "priority_road"
    rng = np.random.default_rng(0)
    moving, _ = _priority_rows_by_arm(make_parallel_env(seed=3, initial_hv_count=10),
                                      lambda: rng.uniform(-0.2, 1.0, 1).astype(np.float32))
    # two lanes, the CAVs braking to a stop on lane 0: HVs pass them and cross, out to their exit lanes
    waiting, lanes = _priority_rows_by_arm(make_parallel_env(lanes=2, seed=3, initial_hv_count=10),
                                           lambda: np.array([-1.0], dtype=np.float32))
    assert moving > 50 and waiting > 100
    assert lanes == {"o", "ir", "il"}  # HVs on approaches, in the box and on exit lanes


def test_priority_road_feature_is_absolute():
    """Not relative to the ego and not rotated: the same in the "world" and "approach" frames."""
    approach = make_parallel_env(seed=5).unwrapped.observe()
    world = make_parallel_env(seed=5, observation_frame="world").unwrapped.observe()
    np.testing.assert_array_equal(approach.row_ids, world.row_ids)
    np.testing.assert_array_equal(approach.matrices[..., PRIORITY], world.matrices[..., PRIORITY])
    assert not np.allclose(approach.matrices[..., 1:5], world.matrices[..., 1:5])  # the frames do differ
    present = approach.row_ids >= 0
    values = approach.matrices[..., PRIORITY][present]
    assert set(values.tolist()) == {0.0, 1.0}  # both roads seen from every CAV's rows
