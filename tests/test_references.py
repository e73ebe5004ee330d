"""Rule-based references (IDM, FCFS reservation): valid actions, success in CAV-only traffic, FCFS order."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sb3_magaddpg.evaluation import (
    fcfs_policy,
    full_throttle_policy,
    idm_policy,
    random_policy,
    run_evaluation,
    summarize,
)
from sb3_magaddpg.evaluation.references import box_paths, box_phase, conflict_matrix
from sb3_magaddpg.make_env import make_parallel_env

CAV_ONLY = "sb3_magaddpg/Intersection-CAVOnly-v2"


def _success(policy, episodes: int = 10) -> float:
    summary, _ = summarize(run_evaluation(policy, CAV_ONLY, episodes=episodes, progress=False))
    return summary["success_rate"]


@pytest.mark.parametrize("make", [idm_policy, fcfs_policy, full_throttle_policy])
def test_actions_are_valid_in_mixed_traffic(make) -> None:
    env = make_parallel_env(traffic="heterogeneous", lanes=2, seed=3)
    obs, _ = env.reset(seed=3)
    policy = make()
    for _ in range(20):
        if not env.agents:
            break
        actions = policy(obs, env)
        assert set(actions) == set(obs)
        for value in actions.values():
            assert value.shape == (1,) and value.dtype == np.float32
            assert np.isfinite(value).all() and -1.0 <= value[0] <= 1.0
        obs, *_ = env.step(actions)


def test_full_throttle_runs_behind_the_inspector_which_slows_it(tmp_path) -> None:
    from train_cli import main

    main(["evaluate", "--policy", "full", "--safety", "--env", CAV_ONLY, "--episodes", "2", "--out", str(tmp_path),
          "--no-progress"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["algorithm"] == "policy:full" and summary["safety"] is True
    assert summary["corrections_per_episode"] > 0  # every slowing down is the inspector's
    assert summary["collision_rate"] == 0.0


def test_fcfs_succeeds_in_cav_only_traffic() -> None:
    # measured: 10/10 on the first 10 evaluation seeds (and 1.0 on 50), random 0.1
    fcfs = _success(fcfs_policy())
    assert fcfs >= 0.8
    assert fcfs > _success(random_policy(0))


def test_idm_with_yielding_beats_nothing_in_cav_only_traffic() -> None:
    # measured with the HVs' rule exactly: 0.2 on these 10 seeds (0.3 on 50); with a 7 m/s release speed 0.7 on 50
    assert _success(idm_policy()) >= 0.1
    assert _success(idm_policy(release_speed=7.0)) >= 0.5


def test_cav_paths_conflict_with_the_adjacent_arms_only() -> None:
    env = make_parallel_env(traffic="cav_only", lanes=1, seed=0)
    env.reset(seed=0)
    conflicts = conflict_matrix(box_paths(env.unwrapped))
    expected = np.array([[abs(i - j) % 2 == 1 for j in range(4)] for i in range(4)])
    assert (conflicts == expected).all()


def _place(cav, s: float, speed: float) -> None:
    lane = cav.lane
    cav.position = np.array(lane.position(s, 0.0), dtype=float)
    cav.heading = lane.heading_at(s)
    cav.speed = speed


def test_fcfs_later_cav_waits_while_the_earlier_is_in_the_box() -> None:
    env = make_parallel_env(traffic="cav_only", lanes=1, seed=0)
    obs, _ = env.reset(seed=0)
    joint = env.unwrapped
    cavs = joint.controlled_vehicles
    _place(cavs[0], 99.0, 8.0)  # S: at the box entry, arrives first
    _place(cavs[1], 85.0, 8.0)  # W: 15 m out, arrives second, its left turn crosses S's
    _place(cavs[2], 10.0, 0.0)  # N, E: far back, stopped
    _place(cavs[3], 10.0, 0.0)
    joint.road.invalidate()
    joint._observations = None
    policy = fcfs_policy()
    phases = []
    while env.agents and joint.time < 20.0:
        actions = policy(obs, env)
        phases.append((box_phase(cavs[0], joint.road), box_phase(cavs[1], joint.road)))
        obs, *_ = env.step(actions)
    assert policy.order[:2] == [0, 1]
    assert ("box", "approach") in phases  # the earlier CAV crossed while the later one waited
    assert not any(p == ("box", "box") for p in phases)  # never both in the box
    assert phases[-1][1] == "left" and not cavs[1].crashed and not cavs[0].crashed  # the later one crossed too
    waiting = [k for k, p in enumerate(phases) if p == ("box", "approach")]
    assert len(waiting) >= 2
