"""Evaluation metrics on hand-made trajectories, and a short evaluation run end to end."""

import json

import numpy as np
import pytest

from sb3_magaddpg.evaluation import EpisodeRecord, post_encroachment_time, random_policy, run_evaluation, summarize
from sb3_magaddpg.evaluation.metrics import write_outputs


def _straight(start, velocity, times):
    start, velocity = np.asarray(start, float), np.asarray(velocity, float)
    xy = start + times[:, None] * velocity
    return xy, np.full(times.size, np.arctan2(velocity[1], velocity[0]))


def test_pet_of_two_crossing_cars():
    t = np.arange(0.0, 10.0, 0.5)
    # A goes east along y = 0 at 10 m/s, centre at the origin at t = 2 s;
    # B goes north along x = 0 at 10 m/s, centre at the origin at t = 5 s.
    xy_a, h_a = _straight([-20.0, 0.0], [10.0, 0.0], t)
    xy_b, h_b = _straight([0.0, -50.0], [0.0, 10.0], t)
    pet = post_encroachment_time(t, xy_a, h_a, t, xy_b, h_b, radius=2.0)
    # the conflict area is the disc of radius 2 m around the origin: A leaves it at 2.2 s, B enters at 4.8 s
    assert pet == pytest.approx(2.6, abs=0.06)
    assert post_encroachment_time(t, xy_b, h_b, t, xy_a, h_a, radius=2.0) == pytest.approx(pet)


def test_pet_zero_when_both_occupy_the_area():
    t = np.arange(0.0, 6.0, 0.5)
    xy_a, h_a = _straight([-20.0, 0.0], [10.0, 0.0], t)
    xy_b, h_b = _straight([0.0, -20.0], [0.0, 10.0], t)
    assert post_encroachment_time(t, xy_a, h_a, t, xy_b, h_b) == 0.0


def test_no_pet_without_shared_conflict_area():
    t = np.arange(0.0, 6.0, 0.5)
    xy_a, h_a = _straight([-20.0, 0.0], [10.0, 0.0], t)
    parallel, h_p = _straight([-20.0, 4.0], [10.0, 0.0], t)  # the next lane
    follower, h_f = _straight([-40.0, 0.0], [10.0, 0.0], t)  # same lane, same direction
    assert post_encroachment_time(t, xy_a, h_a, t, parallel, h_p) is None
    assert post_encroachment_time(t, xy_a, h_a, t, follower, h_f) is None


def _record(success, crashed, partner=None):
    record = EpisodeRecord(episode=0, seed=5, success=success)
    record.crashed = {0: crashed, 1: False, 2: False, 3: False}
    if crashed:
        record.crash_partner_is_cav = {0: partner}
    record.arrival_time_s = {k: 10.0 for k in range(4) if not (crashed and k == 0)}
    record.cav_speeds = [6.0, 8.0]
    return record


def test_success_and_collision_rates():
    summary, rows = summarize([_record(True, False), _record(False, True, partner=True),
                               _record(False, True, partner=False), _record(True, False)])
    assert summary["episodes"] == 4
    assert summary["success_rate"] == 0.5
    assert summary["collision_rate"] == 0.5
    assert summary["cav_cav_collision_rate"] == 0.25
    assert summary["cav_hv_collision_rate"] == 0.25
    assert summary["mean_speed"] == 7.0
    assert [r["cavs_crashed"] for r in rows] == [0, 1, 1, 0]


def test_evaluation_run_writes_the_files(tmp_path):
    records = run_evaluation(random_policy(0), "sb3_magaddpg/Intersection-CAVOnly-v1", episodes=3, seed=123,
                             progress=False)
    assert [r.seed for r in records] == [123, 124, 125]
    summary = write_outputs(tmp_path, records, {"model": "random"})
    loaded = json.loads((tmp_path / "summary.json").read_text())
    assert loaded["episodes"] == 3 and loaded["model"] == "random"
    for key in ("success_rate", "collision_rate", "cav_cav_collision_rate", "cav_hv_collision_rate", "pet_mean_s",
                "pet", "mean_speed", "travel_time_mean_s", "corrections_per_episode"):
        assert key in loaded
    lines = (tmp_path / "trajectories.csv").read_text().splitlines()
    assert lines[0].split(",") == ["episode", "step", "time_s", "vehicle_id", "is_cav", "x", "y", "vx", "vy",
                                   "heading", "crashed", "arrived"]
    assert len(lines) > 4 * 3
    assert len((tmp_path / "episodes.csv").read_text().splitlines()) == 4
    assert summary["success_rate"] == sum(r.success for r in records) / 3


def test_evaluate_cli_rejects_a_corrupt_checkpoint(tmp_path):
    from train_cli import main

    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SystemExit, match="not a Stable-Baselines3 model archive"):
        main(["evaluate", "--model", str(bad), "--out", str(tmp_path / "out")])


def test_evaluate_cli_with_a_reference_policy(tmp_path):
    from train_cli import main

    main(["evaluate", "--policy", "random", "--env", "sb3_magaddpg/Intersection-CAVOnly-v1", "--episodes", "2",
          "--seed", "50", "--out", str(tmp_path), "--no-progress"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["seeds"] == [50, 51] and summary["env_config"]["traffic"] == "cav_only"


def test_training_refuses_evaluation_seeds():
    from train_cli import main

    with pytest.raises(SystemExit, match="--seed must be"):
        main(["--algo", "maddpg", "--env", "sb3_magaddpg/Intersection-CAVOnly-v1", "--seed", "10000000"])


def test_load_model_keeps_the_attention_for_the_prior(tmp_path):
    from sb3_magaddpg.evaluation.cli import load_model
    from sb3_magaddpg.maddpg import MADDPG, AttentionMADDPG
    from sb3_magaddpg.make_env import make_vec_env

    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v1", n_envs=1, seed=0)
    for cls, has_attention in ((MADDPG, False), (AttentionMADDPG, True)):
        cls("MlpPolicy", venv, seed=0).save(tmp_path / f"{cls.__name__}.zip")
        loaded = load_model(tmp_path / f"{cls.__name__}.zip")
        assert isinstance(loaded, cls) and hasattr(loaded, "attention_weights") == has_attention
