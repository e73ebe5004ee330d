"""The inspector's fast paths give the same results as the full computation.

Fast paths: the ``may_conflict`` cull (``InspectorConfig.cull``), interpolation on uniformly sampled
paths (``Scene.step``), the IDM loop on Python floats, the stand-in prior on the path's own samples
and the vectorised scene gathering (``gather_paths`` vs the env's ``vehicle_paths``).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

import sb3_magaddpg.safety.prediction as prediction
from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.safety import IDMParams, InspectorConfig, Scene, inspect, path_points, rollout_idm
from sb3_magaddpg.safety.game_prior import conflict_zone_distance
from sb3_magaddpg.safety.prediction import uniform_step
from sb3_magaddpg.safety.scene import gather_paths

game_prior_module = sys.modules["sb3_magaddpg.safety.game_prior"]  # the package re-exports game_prior()


def random_scene(rng: np.random.Generator, n: int, points: int = 21, length: float = 40.0) -> Scene:
    """Vehicles around a junction on straight or curved paths aimed near the centre, some with leaders."""
    s = np.linspace(0.0, length, points)
    xy = np.empty((n, points, 2))
    for k in range(n):
        angle = rng.uniform(0, 2 * np.pi)
        start = rng.uniform(8.0, 30.0) * np.array([np.cos(angle), np.sin(angle)])
        heading = angle + np.pi + rng.normal(0.0, 0.3)
        curvature = rng.choice([0.0, 1 / 13, -1 / 8])
        phi = heading + curvature * s
        step = np.stack([np.cos(phi[:-1]), np.sin(phi[:-1])], axis=1) * np.diff(s)[:, None]
        xy[k] = start + np.concatenate([[[0.0, 0.0]], np.cumsum(step, axis=0)])
    gap = np.where(rng.random(n) < 0.4, rng.uniform(6.0, 30.0, n), np.inf)
    idm = IDMParams(rng.uniform(8, 10, n), rng.uniform(1.2, 1.5, n), rng.uniform(1.9, 2.1, n),
                    rng.uniform(0.8, 1.3, n), rng.uniform(8.0, 9.0, n), np.full(n, 4.0))
    return Scene(xy, np.broadcast_to(s, (n, points)), rng.uniform(0.0, 10.0, n), idm=idm, leader_gap=gap,
                 leader_speed=rng.uniform(0.0, 10.0, n))


def assert_same(fast, full) -> None:
    np.testing.assert_array_equal(fast.actions, full.actions)
    np.testing.assert_array_equal(fast.corrected, full.corrected)
    np.testing.assert_array_equal(fast.ci_before, full.ci_before)
    np.testing.assert_array_equal(fast.ci_after, full.ci_after)
    np.testing.assert_allclose(fast.plans, full.plans, atol=1e-9)


@pytest.mark.parametrize("lower_ranked", ["yield", "proposed", "ignore"])
def test_fast_paths_give_the_full_computation_on_random_scenes(lower_ranked):
    rng = np.random.default_rng(5)
    config = InspectorConfig(lower_ranked=lower_ranked, acc_range=(-3.0, 3.0), speed_max=12.0)
    full_config = dataclasses.replace(config, cull=False)
    corrected = skipped = 0
    for _ in range(150):
        n = int(rng.integers(2, 11))
        scene = random_scene(rng, n)
        n_cav = int(rng.integers(1, min(n, 4) + 1))
        cav_index = rng.choice(n, n_cav, replace=False)
        actions = rng.uniform(-1.0, 1.0, n_cav)
        order = rng.permutation(n_cav)
        visible = rng.random((n_cav, n)) < 0.8
        fast = inspect(actions, cav_index, order, scene, config, visible)
        slow_scene = dataclasses.replace(scene)
        slow_scene.step = None  # the general interpolation (segment search)
        full = inspect(actions, cav_index, order, slow_scene, full_config, visible)
        assert_same(fast, full)
        corrected += int(full.corrected.any())
        skipped += int(full.ci_before.max() == 0)
    assert corrected > 20 and skipped > 20  # both kinds of scenes were exercised


@pytest.mark.parametrize("lanes, config, steps", [(1, {}, 40), (1, {"hv_arrival_rate": 1.0}, 150),
                                                   (2, {"hv_arrival_rate": 1.0}, 150)])
def test_fast_paths_on_env_states(lanes, config, steps):
    # dense traffic on one and two lanes: many HVs on the CAVs' lanes, whose grids are the bands the cull's
    # offset test drops
    env = make_parallel_env(traffic="heterogeneous", lanes=lanes, safety=True, safety_inspector=False, **config)
    env.reset(seed=11 + lanes)
    rng = np.random.default_rng(lanes)
    full_config = dataclasses.replace(env.config, cull=False)
    conflicts = 0
    for _ in range(steps):
        if not env.agents:
            env.reset()
        live = list(env.agents)
        actions = rng.uniform(-1.0, 1.0, len(live))
        fast, _ = env._inspect(live, actions)
        env.config, fast_config = full_config, env.config
        full, _ = env._inspect(live, actions)
        env.config = fast_config
        assert_same(fast, full)
        conflicts += int(full.ci_before.max() > 0)
        env.step({a: np.array([actions[k]], dtype=np.float32) for k, a in enumerate(live)})
    assert conflicts > 0


def test_uniform_interpolation_equals_the_segment_search():
    rng = np.random.default_rng(1)
    scene = random_scene(rng, 6)
    assert uniform_step(scene.path_s) == pytest.approx(2.0)
    assert uniform_step(np.array([[0.0, 1.0, 3.0]])) is None
    s = rng.uniform(-5.0, 60.0, (6, 30))
    np.testing.assert_allclose(path_points(scene.path_xy, scene.path_s, s, 2.0),
                               path_points(scene.path_xy, scene.path_s, s), atol=1e-9)


def test_idm_on_floats_equals_the_array_loop(monkeypatch):
    rng = np.random.default_rng(2)
    n = 7
    idm = IDMParams(rng.uniform(8, 10, n), rng.uniform(1, 2, n), rng.uniform(1.5, 2.5, n),
                    rng.uniform(0.8, 1.3, n), rng.uniform(8, 9, n), np.full(n, 4.0))
    args = (rng.uniform(0, 12, n), idm, np.where(rng.random(n) < 0.5, rng.uniform(2, 30, n), np.inf),
            rng.uniform(0, 10, n), 0.5, 5, 5, 12.0, 6.0)
    floats = rollout_idm(*args)
    monkeypatch.setattr(prediction, "SCALAR_IDM_LIMIT", 0)
    np.testing.assert_allclose(floats, rollout_idm(*args), rtol=0, atol=1e-12)


def test_stand_in_prior_on_path_samples_equals_resampling(monkeypatch):
    rng = np.random.default_rng(3)
    scene = random_scene(rng, 4)
    fast = conflict_zone_distance(scene.path_xy, scene.path_s, ds=2.0)
    monkeypatch.setattr(game_prior_module, "uniform_step", lambda path_s: None)
    np.testing.assert_allclose(fast, conflict_zone_distance(scene.path_xy, scene.path_s, ds=2.0))
    assert np.isfinite(fast).any()


def test_gather_paths_equals_vehicle_paths():
    env = make_parallel_env(traffic="heterogeneous")
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(30):
        if not env.agents:
            env.reset()
        want = env.unwrapped.vehicle_paths(40.0, 21)
        got = gather_paths(env.unwrapped, 40.0, 21)
        assert want.keys() == got.keys()
        for key in want:
            np.testing.assert_allclose(got[key], want[key], atol=1e-9, err_msg=key)
        env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
