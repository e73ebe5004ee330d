"""Evaluation metrics on hand-made trajectories, and a short evaluation run end to end."""

import json

import numpy as np
import pytest
import torch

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
    records = run_evaluation(random_policy(0), "sb3_magaddpg/Intersection-CAVOnly-v2", episodes=3, seed=123,
                             progress=False)
    assert [r.seed for r in records] == [123, 124, 125]
    summary = write_outputs(tmp_path, records, {"model": "random"})
    loaded = json.loads((tmp_path / "summary.json").read_text())
    assert loaded["episodes"] == 3 and loaded["model"] == "random"
    for key in ("success_rate", "collision_rate", "cav_cav_collision_rate", "cav_hv_collision_rate", "pet_mean_s",
                "pet", "mean_speed", "travel_time_mean_s", "corrections_per_episode"):
        assert key in loaded
    lines = (tmp_path / "trajectories.csv").read_text().splitlines()
    assert lines[0].split(",") == ["episode", "frame", "time_s", "vehicle_id", "is_cav", "x", "y", "vx", "vy",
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

    torch.set_num_threads(2)
    main(["evaluate", "--policy", "random", "--env", "sb3_magaddpg/Intersection-CAVOnly-v2", "--episodes", "2",
          "--seed", "50", "--out", str(tmp_path), "--no-progress"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["seeds"] == [50, 51] and summary["env_config"]["traffic"] == "cav_only"
    assert torch.get_num_threads() == 1  # --num-threads' default


def test_training_refuses_evaluation_seeds():
    from train_cli import main

    with pytest.raises(SystemExit, match="--seed must be"):
        main(["--algo", "maddpg", "--env", "sb3_magaddpg/Intersection-CAVOnly-v2", "--seed", "10000000"])


def test_load_model_loads_each_algorithm_as_its_own_class(tmp_path):
    from sb3_magaddpg.evaluation.models import archive_algorithm, load_model
    from sb3_magaddpg.maddpg import MADDPG, MAGADDPG, AttentionMADDPG
    from sb3_magaddpg.make_env import make_vec_env

    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v2", n_envs=1, seed=0)
    for cls, name, has_attention in ((MADDPG, "maddpg", False), (AttentionMADDPG, "attention_maddpg", True),
                                     (MAGADDPG, "magaddpg", True)):
        cls("MlpPolicy", venv, seed=0, buffer_size=1_000).save(tmp_path / f"{name}.zip")
        assert archive_algorithm(tmp_path / f"{name}.zip") == name
        loaded = load_model(tmp_path / f"{name}.zip")
        assert type(loaded) is cls and hasattr(loaded, "attention_weights") == has_attention


def test_safety_setup_is_the_method_for_magaddpg_only():
    from sb3_magaddpg.evaluation.models import SafetySetup, safety_setup

    assert safety_setup("magaddpg", None, True) == SafetySetup(True, "attention", True)
    assert safety_setup("magaddpg", False, True) == SafetySetup(False, None, False)  # --no-safety: the ablation
    assert safety_setup("attention_maddpg", None, True) == SafetySetup(False, None, False)
    assert safety_setup("attention_maddpg", True, True) == SafetySetup(True, "attention", True)
    assert safety_setup("maddpg", True, False) == SafetySetup(True, "stand_in", True)
    assert safety_setup(None, True, False) == SafetySetup(True, "stand_in", True)  # a reference with --safety


def test_another_algorithms_archive_is_a_clear_error(tmp_path):
    from stable_baselines3 import DDPG

    from sb3_magaddpg.evaluation.models import load_model

    DDPG("MlpPolicy", "Pendulum-v1", buffer_size=100).save(tmp_path / "ddpg.zip")
    with pytest.raises(ValueError, match="not a model of maddpg, attention_maddpg or magaddpg"):
        load_model(tmp_path / "ddpg.zip")


def test_training_time_evaluation_of_magaddpg_runs_its_prior():
    """The env of rl-zoo3's EvalCallback (--eval-freq) is built before the model: the callback attaches it."""
    from stable_baselines3.common.callbacks import EvalCallback

    from sb3_magaddpg.callbacks import AttentionSourceCallback
    from sb3_magaddpg.maddpg import MAGADDPG
    from sb3_magaddpg.make_env import make_vec_env

    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v2", n_envs=1, seed=0, safety=True)
    eval_env = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v2", n_envs=1, seed=1_000_000, safety=True)
    evaluation = EvalCallback(eval_env, eval_freq=10**9, n_eval_episodes=1)
    attach = AttentionSourceCallback([evaluation])
    model = MAGADDPG("MlpPolicy", venv, buffer_size=1_000, learning_starts=1_000, seed=0, device="cpu")
    model.learn(8, callback=[evaluation, attach])
    assert attach.n_attached == 1
    obs = eval_env.reset()
    _, _, _, infos = eval_env.step(model.predict(obs, deterministic=True)[0])
    assert {info["safety"]["prior"] for info in infos} == {"attention"}


def test_trajectories_hold_every_frame_and_the_arrivals():
    """Rows at the simulation frequency; each arriving CAV's arrival step has its row with arrived=True, so the
    success of an episode can be recomputed from the trajectories alone."""
    from sb3_magaddpg.evaluation import fcfs_policy

    records = run_evaluation(fcfs_policy(), "sb3_magaddpg/Intersection-CAVOnly-v2", episodes=2, seed=3,
                             progress=False)
    for record in records:
        frames = sorted({row[1] for row in record.rows})
        assert frames == list(range(len(frames)))  # every frame, 10 Hz
        times = sorted({row[2] for row in record.rows})
        assert np.allclose(np.diff(times), 0.1)
        arrivals = {row[3]: row for row in record.rows if row[4] and row[11]}
        assert set(arrivals) == set(record.arrival_time_s)  # one arrival row per arrived CAV
        for vid, row in arrivals.items():
            assert row[2] == pytest.approx(record.arrival_time_s[vid])
            assert max(r[1] for r in record.rows if r[3] == vid) == row[1]  # its last row
        cavs = {row[3] for row in record.rows if row[4]}
        crashed = {row[3] for row in record.rows if row[4] and row[10]}
        assert record.success == (set(arrivals) == cavs and not crashed)
    assert any(record.success for record in records)
