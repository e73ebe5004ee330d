"""SafetyWrapper: the game prior and inspector wired into the real intersection env."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from sb3_magaddpg.envs.road import ACCESS_LENGTH
from sb3_magaddpg.make_env import make_parallel_env, make_vec_env
from sb3_magaddpg.safety.schedule import InspectorSchedule
from sb3_magaddpg.safety.wrapper import SafetyWrapper, attach_attention_source, safety_wrappers


def place(env, k: int, before: float, speed: float) -> None:
    """Put CAV k on its approach ``before`` metres before the junction box, at ``speed``."""
    u = env.unwrapped
    cav = u.controlled_vehicles[k]
    lane = u.road.network.get_lane((f"o{cav.arm}", f"ir{cav.arm}", 0))
    s = ACCESS_LENGTH - before
    cav.position, cav.heading, cav.speed = lane.position(s, 0.0), lane.heading_at(s), speed
    u._observations = None  # the state changed by hand


def collision_course(safety: bool, guard_probability: float = 1.0, **kwargs):
    """cav_0 (20 m out) and cav_1 (25 m out) at 8 m/s, both accelerating into the left-turn conflict."""
    env = make_parallel_env(traffic="cav_only", safety=safety, **kwargs)
    if safety:
        env.guard_probability = guard_probability
    env.reset(seed=0)
    for k, (before, speed) in enumerate([(20.0, 8.0), (25.0, 8.0), (90.0, 0.0), (90.0, 0.0)]):
        place(env, k, before, speed)
    return env


def full_throttle(env) -> dict:
    return {a: np.array([1.0 if a in ("cav_0", "cav_1") else -1.0], np.float32) for a in env.agents}


@pytest.mark.parametrize("traffic", ["cav_only", "heterogeneous"])
def test_parallel_api(traffic):
    parallel_api_test(make_parallel_env(traffic=traffic, seed=0, safety=True), num_cycles=30)


def test_without_inspector_the_course_crashes():
    env = collision_course(safety=False)
    crashed = False
    while env.agents and not crashed:
        _, _, _, _, infos = env.step(full_throttle(env))
        crashed = any(infos[a]["crashed"] for a in ("cav_0", "cav_1") if a in infos)
    assert crashed


@pytest.mark.parametrize("preset", ["default", "paper"])
@pytest.mark.parametrize("prior", ["stand_in", "attention"])
def test_lower_ranked_cav_is_corrected_and_nobody_crashes(prior, preset):
    # braking as the only way out (with go plans the lower-ranked CAV may take the crossing first: below)
    env = collision_course(safety=True, safety_prior=prior, safety_preset=preset,
                           safety_inspector_config={"go_plans": False})
    first = None
    for _ in range(40):
        if not env.agents:
            break
        _, _, _, _, infos = env.step(full_throttle(env))
        assert not any(info["crashed"] for info in infos.values())
        if first is None and any(infos[a]["safety"]["corrected"] for a in ("cav_0", "cav_1") if a in infos):
            first = infos  # (the parked CAVs' braking is released: they wait with their way free)
    assert first is not None
    high, low = sorted(("cav_0", "cav_1"), key=lambda a: first[a]["safety"]["rank"])
    assert not first[high]["safety"]["corrected"] and first[high]["executed_action"][0] == 1.0
    assert first[low]["safety"]["corrected"] and first[low]["executed_action"][0] < 1.0
    low_safety = first[low]["safety"]
    if preset == "paper":
        assert low_safety["ci_before"] > 0 and low_safety["ci_after"] < low_safety["ci_before"]
    else:  # a conflict point, or the reservation rule before there is one (cav_0 is in the box first)
        assert low_safety["ci_after"] == 0
    assert first[low]["safety"]["prior"] == "stand_in"  # no attention source attached
    assert env.episode_corrections >= 1
    if preset == "paper":  # (with reservations a correction needs no conflict point)
        assert env.episode_conflicts >= env.episode_corrections


def test_monitor_only_reports_but_does_not_correct():
    env = collision_course(safety=True, safety_inspector=False)
    _, _, _, _, infos = env.step(full_throttle(env))
    _, _, _, _, infos = env.step(full_throttle(env))
    assert any(info["safety"]["ci_before"] > 0 for info in infos.values())
    assert not any(info["safety"]["corrected"] for info in infos.values())
    assert infos["cav_1"]["executed_action"][0] == 1.0


def test_no_conflict_no_change_and_executed_is_what_the_vehicle_did():
    env = make_parallel_env(traffic="cav_only", safety=True)
    env.reset(seed=0)
    for k in range(4):
        place(env, k, 45.0, 8.0)  # (not waiting: at 2 m/s the release rule would make them go)
    actions = {a: np.array([0.3 - 0.2 * k], np.float32) for k, a in enumerate(env.agents)}
    _, _, _, _, infos = env.step(actions)
    a_max = env.unwrapped.config["cav_max_acceleration"]
    for k, agent in enumerate(env.possible_agents):
        info = infos[agent]
        assert info["safety"]["ci_before"] == 0 and not info["safety"]["corrected"]
        assert info["executed_action"].dtype == np.float32 and info["executed_action"].shape == (1,)
        np.testing.assert_allclose(info["executed_action"], actions[agent])
        assert env.unwrapped.controlled_vehicles[k].acceleration_command == pytest.approx(
            float(info["executed_action"][0]) * a_max)


def test_corrected_action_is_executed_by_the_vehicle():
    env = collision_course(safety=True)
    a_max = env.unwrapped.config["cav_max_acceleration"]
    for _ in range(10):
        _, _, _, _, infos = env.step(full_throttle(env))
        for k, agent in enumerate(env.possible_agents):
            if agent in infos:
                assert env.unwrapped.controlled_vehicles[k].acceleration_command == pytest.approx(
                    float(infos[agent]["executed_action"][0]) * a_max)


def test_attention_source_is_called_with_live_observations():
    env = collision_course(safety=True)
    calls = []

    def attention(obs):
        calls.append(obs.copy())
        weights = np.zeros(obs.shape[:2])
        weights[:, 1] = 1.0  # every CAV attends to its next CAV: ranks come from BAt
        return weights

    env.set_attention_source(attention)
    expected = env.unwrapped.observe().matrices.copy()
    _, _, _, _, infos = env.step(full_throttle(env))
    assert len(calls) == 1 and calls[0].shape == (4, 15, 8)
    np.testing.assert_array_equal(calls[0], expected)
    assert infos["cav_0"]["safety"]["prior"] == "attention"
    env.set_attention_source(None)
    _, _, _, _, infos = env.step(full_throttle(env))
    assert infos["cav_0"]["safety"]["prior"] == "stand_in"


def test_config_from_env_and_kwargs_through_make_vec_env():
    env = make_parallel_env(traffic="cav_only", safety=True, cav_max_acceleration=2.0,
                            safety_inspector_config={"horizon": 4.0})
    assert isinstance(env, SafetyWrapper)
    cfg = env.config
    assert cfg.acc_range == (-2.0, 2.0) and cfg.speed_max == 12.0 and cfg.horizon == 4.0
    assert cfg.dt == pytest.approx(0.5) and cfg.frame == pytest.approx(0.1) and cfg.frames_per_step == 5
    default = make_parallel_env(traffic="cav_only", safety=True, cav_max_acceleration=2.0).config
    assert default.horizon == pytest.approx(0.5 + 12.0 / 2.0 + 3.5)  # stop from the speed limit, clear an area
    with pytest.raises(ValueError, match="unknown inspector setting"):
        make_parallel_env(traffic="cav_only", safety=True, safety_inspector_config={"substeps": 5})
    with pytest.raises(ValueError, match="prior"):
        make_parallel_env(traffic="cav_only", safety=True, safety_prior="telepathy")
    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v2", n_envs=2, seed=0, safety=True)
    assert len(safety_wrappers(venv)) == 2
    assert attach_attention_source(venv, lambda obs: np.ones(obs.shape[:2]) / obs.shape[1]) == 2
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((8, 1), dtype=np.float32))
    assert all(info["safety"]["prior"] == "attention" for info in infos)
    venv.close()


@pytest.mark.parametrize("bad", [[1.0, 1.0, 1.0, 1.0], None, np.zeros(4), {"cav_0": [np.nan], "cav_1": [0.0],
                                                                          "cav_2": [0.0], "cav_3": [0.0]}])
def test_bad_actions_get_the_envs_one_line_errors_through_the_wrapper(bad):
    env = make_parallel_env(traffic="cav_only", safety=True, seed=0)
    with pytest.raises(ValueError, match=r"must be a dict|NaN"):
        env.step(bad)


def test_an_unguarded_episode_is_monitored_only():
    env = collision_course(safety=True, guard_probability=0.0)
    _, _, _, _, infos = env.step(full_throttle(env))
    _, _, _, _, infos = env.step(full_throttle(env))
    assert any(info["safety"]["ci_before"] > 0 for info in infos.values())
    assert not any(info["safety"]["corrected"] or info["safety"]["guarded"] for info in infos.values())
    assert infos["cav_1"]["executed_action"][0] == 1.0


def test_each_episode_draws_whether_it_is_guarded_from_its_seed():
    env = make_parallel_env(traffic="cav_only", safety=True)
    env.guard_probability = 0.5
    draws = []
    for seed in range(40):
        env.reset(seed=seed)
        draws.append(env.guarded)
    assert 8 <= sum(draws) <= 32
    env.reset(seed=3)
    assert env.guarded == draws[3]
    env.guard_probability = 1.0
    env.reset()
    assert env.guarded


def test_the_correction_penalty_is_taken_off_the_corrected_cavs_reward():
    plain, penalised = collision_course(safety=True), collision_course(safety=True, safety_correction_penalty=2.0)
    seen = 0
    for _ in range(12):
        if not plain.agents:
            break
        _, reward_plain, _, _, infos_plain = plain.step(full_throttle(plain))
        _, reward_penalised, _, _, infos = penalised.step(full_throttle(penalised))
        proposed = full_throttle(penalised)
        for agent, info in infos.items():
            assert info["executed_action"] == infos_plain[agent]["executed_action"]  # the same episode
            correction = abs(float(proposed.get(agent, [1.0])[0]) - float(info["executed_action"][0]))
            expected = 2.0 * correction if info["safety"]["corrected"] else 0.0
            assert info["safety"]["penalty"] == pytest.approx(expected)
            assert reward_penalised[agent] == pytest.approx(reward_plain[agent] - expected)
            seen += expected > 0
    assert seen >= 1
    with pytest.raises(ValueError, match="correction_penalty must be a finite number >= 0"):
        make_parallel_env(traffic="cav_only", safety=True, safety_correction_penalty=-1.0)


def test_the_inspector_schedule():
    assert InspectorSchedule.parse("always").value(0.7) == 1.0
    assert InspectorSchedule.parse("off").value(0.0) == 0.0
    fade = InspectorSchedule.parse("fade:0.2:0.6")
    assert [fade.value(p) for p in (0.0, 0.2, 0.4, 0.6, 0.9)] == pytest.approx([1.0, 1.0, 0.5, 0.0, 0.0])
    assert str(fade) == "fade:0.2:0.6" and InspectorSchedule.parse(str(fade)) == fade
    for bad, message in [("sometimes", "unknown kind 'sometimes'"), ("fade:0.6:0.2", "need 0 <= start <= end"),
                         ("fade:0.5", "two fractions of training"), ("off:1", "only 'fade' takes arguments")]:
        with pytest.raises(ValueError, match=message):
            InspectorSchedule.parse(bad)


def test_magaddpg_fades_the_inspector_out_over_training_and_logs_the_schedule(tmp_path):
    from stable_baselines3.common.logger import configure

    from sb3_magaddpg import MAGADDPG

    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v2", n_envs=1, seed=0, safety=True)
    model = MAGADDPG("MlpPolicy", venv, learning_starts=50, buffer_size=2_000, train_freq=8, seed=0,
                     inspector_schedule="fade:0.0:0.5")
    model.set_logger(configure(str(tmp_path), ["csv"]))
    guarded = []
    original = SafetyWrapper.reset

    def reset(self, seed=None, options=None):
        out = original(self, seed=seed, options=options)
        guarded.append((self.guard_probability, self.guarded))
        return out

    SafetyWrapper.reset = reset
    try:
        model.learn(600)
    finally:
        SafetyWrapper.reset = original
    (wrapper,) = safety_wrappers(venv)
    assert wrapper.guard_probability == 0.0  # past half of the budget
    assert guarded[0] == (1.0, True) and any(p == 0.0 and not g for p, g in guarded)
    logged = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert "safety/inspector_schedule" in logged
    with pytest.raises(ValueError, match="unknown kind"):
        MAGADDPG("MlpPolicy", venv, inspector_schedule="never")
    venv.close()


@pytest.mark.parametrize("seed", [30_000_003, 30_000_007, 30_000_009])
def test_full_throttle_cav_only_traffic_does_not_gridlock_with_reservations(seed):
    # every CAV proposes full throttle: with braking as the way out alone, the left-turners stop inside each
    # other's paths until the time limit; with the reservation rule all four arrive, and none crashes; with go
    # plans (the default) too
    outcomes = {}
    for reservation, go_plans in ((False, False), (True, False), (True, True)):
        env = make_parallel_env(traffic="cav_only", safety=True, safety_prior="stand_in",
                                safety_inspector_config={"reservation": reservation, "go_plans": go_plans})
        obs, _ = env.reset(seed=seed)
        arrived, crashed = set(), False
        while env.agents:
            obs, _, _, _, infos = env.step({agent: np.ones(1, np.float32) for agent in obs})
            arrived |= {agent for agent, info in infos.items() if info.get("arrived")}
            crashed |= any(v.crashed for v in env.unwrapped.road.vehicles)
        outcomes[reservation, go_plans] = (len(arrived), crashed)
        env.close()
    assert outcomes[False, False][0] < 4 and not outcomes[False, False][1]
    assert outcomes[True, False] == (4, False) and outcomes[True, True] == (4, False)


def test_a_policy_that_always_brakes_is_released_in_rank_order_and_crosses():
    # every CAV proposes full braking for good: without the release rule all four stand before the box until
    # the time limit; with it the waiting CAVs go when it is safe, one after the other, and none crashes
    outcomes = {}
    for release_speed in (0.0, 3.0):
        env = make_parallel_env(traffic="cav_only", safety=True, safety_prior="stand_in",
                                safety_inspector_config={"release_speed": release_speed})
        obs, _ = env.reset(seed=30_000_003)
        arrived, crashed, released = set(), False, 0
        while env.agents:
            obs, _, _, _, infos = env.step({agent: -np.ones(1, np.float32) for agent in obs})
            arrived |= {agent for agent, info in infos.items() if info.get("arrived")}
            crashed |= any(v.crashed for v in env.unwrapped.road.vehicles)
            released += sum(info["safety"]["released"] for info in infos.values() if "safety" in info)
        outcomes[release_speed] = (len(arrived), crashed)
        assert (released > 0) == (release_speed > 0)
        env.close()
    assert outcomes[0.0] == (0, False)
    assert outcomes[3.0][0] >= 2 and not outcomes[3.0][1]


def test_magaddpg_trains_by_the_pilots_defaults_and_algorithm_3_is_a_setting():
    from sb3_magaddpg import MAGADDPG

    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v2", n_envs=1, seed=0, safety=True)
    model = MAGADDPG("MlpPolicy", venv, learning_starts=50, buffer_size=2_000, seed=0)
    (wrapper,) = safety_wrappers(venv)
    assert str(model.inspector_schedule) == "fade:0.2:0.6" and wrapper.correction_penalty == 0.5
    literal = MAGADDPG("MlpPolicy", venv, buffer_size=2_000, inspector_schedule="always", correction_penalty=0.0)
    assert str(literal.inspector_schedule) == "always" and wrapper.correction_penalty == 0.0
    MAGADDPG("MlpPolicy", venv, buffer_size=2_000, correction_penalty=None)  # the env's own setting stays
    assert wrapper.correction_penalty == 0.0
    with pytest.raises(ValueError, match="correction_penalty must be a finite number >= 0 or None"):
        MAGADDPG("MlpPolicy", venv, buffer_size=2_000, correction_penalty=float("nan"))
    venv.close()


def test_go_plans_carry_the_going_cavs_to_the_next_decision_and_cross_without_a_crash():
    """With go plans, a CAV whose executed way out was a go plan is inspected first at the next decision (with
    the committed ones); an unguarded episode keeps no going CAVs; a reset forgets them."""
    env = make_parallel_env(traffic="heterogeneous", safety=True, safety_prior="stand_in",
                            safety_inspector_config={"go_plans": True})
    went = 0
    for seed in (3, 4):
        env.reset(seed=seed)
        assert env._going == {}
        previous: set[int] = set()
        while env.agents:
            _, _, _, _, infos = env.step({a: np.ones(1, np.float32) for a in env.agents})
            result, scene = env.last_result, env.last_scene
            ids = [int(scene.ids[row]) for row in scene.cav_rows]
            first = result.committed | np.isin(ids, list(previous))  # the group inspected before the others
            assert (result.rank[first] < first.sum()).all()
            previous = {vid for vid, going in zip(ids, result.going, strict=True) if going}
            went += len(previous)
            assert not any(info.get("crashed", False) for info in infos.values())
    assert went > 0
    env.guard_probability = 0.0
    env.reset(seed=5)
    env.step({a: np.ones(1, np.float32) for a in env.agents})
    assert not env.correcting and env._going == {}
