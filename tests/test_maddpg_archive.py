"""Model archives: atomic saves of model and replay buffer, the saved algorithm read back, clear load errors."""

from __future__ import annotations

import pickle
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from stable_baselines3 import DDPG, PPO

from sb3_magaddpg import MADDPG, MAGADDPG, AttentionMADDPG
from sb3_magaddpg.maddpg import archive
from sb3_magaddpg.maddpg.archive import atomic_file, check_archive, evaluation_copy, saved_algorithm
from tests.test_maddpg import ALGOS, small


def test_atomic_file_keeps_the_old_content_when_the_write_is_interrupted(tmp_path: Path) -> None:
    target = tmp_path / "buffer.pkl"
    with atomic_file(target, "pkl") as file:
        file.write(b"complete")
    with pytest.raises(KeyboardInterrupt), atomic_file(target, "pkl") as file:
        file.write(b"half of a new buf")
        raise KeyboardInterrupt
    assert target.read_bytes() == b"complete"
    assert [p.name for p in tmp_path.iterdir()] == ["buffer.pkl"]  # no temporary file left
    assert target.stat().st_mode & 0o777 != 0o600  # an ordinary file, not mkstemp's private mode


def test_a_signal_as_the_temporary_file_is_created_leaves_no_file(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    # the second Ctrl-C of tests/test_cli.py can arrive just as the file is created, before any write
    def open_then_interrupted(path, mode, *args, **kwargs):
        open(path, mode, *args, **kwargs).close()
        raise KeyboardInterrupt

    monkeypatch.setattr(archive, "open", open_then_interrupted, raising=False)
    with pytest.raises(KeyboardInterrupt), atomic_file(tmp_path / "buffer.pkl", "pkl"):
        pass
    assert list(tmp_path.iterdir()) == []


def test_interrupted_buffer_save_leaves_the_previous_buffer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    model = small(MADDPG)
    model.learn(64)
    model.save_replay_buffer(tmp_path / "replay_buffer")  # SB3 adds the .pkl suffix
    model.save(tmp_path / "model")  # ... and .zip
    saved = {name: (tmp_path / name).read_bytes() for name in ("replay_buffer.pkl", "model.zip")}
    model.learn(32, reset_num_timesteps=False)

    def dump_half(obj, file, *args, **kwargs) -> None:  # a second Ctrl-C in the middle of the write
        file.write(pickle.dumps(obj)[:1000])
        raise KeyboardInterrupt

    monkeypatch.setattr("stable_baselines3.common.save_util.pickle.dump", dump_half)
    monkeypatch.setattr("stable_baselines3.common.save_util.th.save", dump_half)
    with pytest.raises(KeyboardInterrupt):
        model.save_replay_buffer(tmp_path / "replay_buffer.pkl")
    with pytest.raises(KeyboardInterrupt):
        model.save(tmp_path / "model.zip")
    monkeypatch.undo()
    assert {name: (tmp_path / name).read_bytes() for name in saved} == saved
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(saved)  # no temporary file left
    model.load_replay_buffer(tmp_path / "replay_buffer.pkl")
    assert model.replay_buffer.size() > 0 and MADDPG.load(tmp_path / "model.zip").num_timesteps >= 64


@pytest.mark.parametrize("algo", ALGOS)
def test_saved_algorithm_is_read_from_the_archive(algo: type[MADDPG], tmp_path: Path) -> None:
    small(algo).save(tmp_path / "model")
    expected_policy = "MADDPGPolicy" if algo is MADDPG else "AttentionMADDPGPolicy"
    assert saved_algorithm(tmp_path / "model.zip") == (algo.__name__, expected_policy)
    assert isinstance(algo.load(tmp_path / "model.zip"), algo)


def test_load_refuses_other_archives_in_one_line(tmp_path: Path) -> None:
    DDPG("MlpPolicy", gymnasium.make("Pendulum-v1")).save(tmp_path / "ddpg.zip")
    PPO("MlpPolicy", gymnasium.make("CartPole-v1"), n_steps=64).save(tmp_path / "ppo.zip")
    small(MADDPG).save(tmp_path / "maddpg.zip")
    (tmp_path / "notes.zip").write_text("not an archive")
    cases = [
        (MADDPG, "ddpg.zip", r"ddpg.zip is not a model of sb3-magaddpg's algorithms \(its policy is TD3Policy"),
        (MAGADDPG, "ppo.zip", r"ppo.zip is not a model of .*its policy is ActorCriticPolicy"),
        (AttentionMADDPG, "maddpg.zip", r"maddpg.zip holds a MADDPG model; AttentionMADDPG cannot load it"),
        (MADDPG, "missing.zip", r"model file not found: .*missing.zip"),
        (MADDPG, "notes.zip", r"notes.zip is not a Stable-Baselines3 model archive"),
    ]
    for algo, name, message in cases:
        with pytest.raises(ValueError, match=message) as error:
            algo.load(tmp_path / name)
        assert "\n" not in str(error.value)


def test_attention_archives_load_as_either_attention_algorithm(tmp_path: Path) -> None:
    small(MAGADDPG).save(tmp_path / "magaddpg.zip")
    assert check_archive(tmp_path / "magaddpg.zip", "AttentionMADDPG") == "MAGADDPG"
    assert isinstance(AttentionMADDPG.load(tmp_path / "magaddpg.zip"), AttentionMADDPG)


@pytest.mark.parametrize("algo", ALGOS)
def test_the_evaluation_copy_acts_as_the_model_and_drops_the_optimizer_state(algo: type[MADDPG],
                                                                              tmp_path: Path) -> None:
    model = small(algo)
    model.learn(64)
    model.save(tmp_path / "model")
    evaluation_copy(tmp_path / "model.zip", tmp_path / "copy.zip")
    assert (tmp_path / "copy.zip").stat().st_size < (tmp_path / "model.zip").stat().st_size
    copy, full = algo.load(tmp_path / "copy.zip"), algo.load(tmp_path / "model.zip")
    assert full.actor.optimizer.state_dict()["state"] and not copy.actor.optimizer.state_dict()["state"]
    assert not copy.critic.optimizer.state_dict()["state"]
    weights, copied = full.policy.state_dict(), copy.policy.state_dict()
    assert weights.keys() == copied.keys() and all(bool((weights[k] == copied[k]).all()) for k in weights)
    obs = np.stack([full.observation_space.sample() for _ in range(8)])
    np.testing.assert_array_equal(full.predict(obs, deterministic=True)[0], copy.predict(obs, deterministic=True)[0])
    assert copy.num_timesteps == full.num_timesteps
    copy.set_env(model.get_env())
    copy.learn(32, reset_num_timesteps=False)  # training goes on from it, its optimizers started afresh
    assert copy.num_timesteps >= full.num_timesteps + 32


def test_the_evaluation_copy_refuses_a_file_that_is_no_model(tmp_path: Path) -> None:
    (tmp_path / "notes.zip").write_bytes(b"not an archive")
    with pytest.raises(ValueError, match="not a Stable-Baselines3 model archive"):
        evaluation_copy(tmp_path / "notes.zip", tmp_path / "copy.zip")
    assert not (tmp_path / "copy.zip").exists()
