"""rl-zoo3's -optimize with our algorithms: the Optuna samplers, their converters, a two-trial study via the CLI."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from rl_zoo3 import hyperparams_opt as zoo_opt
from stable_baselines3.common.noise import NormalActionNoise

from sb3_magaddpg.hyperparams_opt import CONVERTERS, SAMPLERS, register_samplers
from sb3_magaddpg.zoo import ALGORITHMS, register_algorithms
from tests.test_maddpg import vehicle_env

ROOT = Path(__file__).resolve().parent.parent


def test_samplers_are_registered_for_our_algorithms() -> None:
    register_algorithms()
    for algo in ALGORITHMS:
        assert zoo_opt.HYPERPARAMS_SAMPLER[algo] is SAMPLERS[algo]
        assert zoo_opt.HYPERPARAMS_CONVERTER[algo] is CONVERTERS[algo]


@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_sampled_hyperparameters_build_a_model_that_learns(algo: str) -> None:
    register_samplers()
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(3):
        trial = study.ask()
        params = SAMPLERS[algo](trial, 1, 1, {})
        assert 0.9 <= params["gamma"] <= 0.999  # the paper's 0.95 lies in the range, TD3's [0.97, 0.9999] not
        assert 1e-5 <= params["actor_reg"] <= 0.1
        assert params["gradient_steps"] == params["train_freq"]
        net_arch = params["policy_kwargs"]["net_arch"]
        if algo == "maddpg":
            assert net_arch in ([64, 64], [256, 256], [400, 300])
        else:  # the attention actor stays the paper's; the sampled size is the critic's
            assert net_arch["pi"] == [] and net_arch["qf"] in ([64, 64], [256, 256], [400, 300])
        noise = params["action_noise"]
        assert noise is None or noise._mu.shape == (1,)
        model = ALGORITHMS[algo]("MlpPolicy", vehicle_env(), learning_starts=8, buffer_size=200,
                                 **{**params, "batch_size": min(params["batch_size"], 16)})
        model.learn(32)
        assert model.gamma == params["gamma"] and model.actor_reg == params["actor_reg"]
        study.tell(trial, 0.0)


def test_a_stored_trial_converts_back_to_hyperparameters() -> None:
    params = {"one_minus_gamma": 0.05, "batch_size_pow": 7, "learning_rate": 1e-3, "train_freq": 4, "tau": 0.01,
              "actor_reg": 1e-3, "net_arch": "small", "noise_type": None, "noise_std": 0.3}
    hyperparams = CONVERTERS["magaddpg"](params)
    assert hyperparams["gamma"] == pytest.approx(0.95) and hyperparams["batch_size"] == 128
    assert hyperparams["policy_kwargs"]["net_arch"] == {"pi": [], "qf": [64, 64]}
    assert (hyperparams["noise_type"], hyperparams["noise_std"]) == ("normal", 0.0)  # rl-zoo3 builds it: no noise
    sampled = SAMPLERS["maddpg"](optuna.trial.FixedTrial({**params, "noise_type": "normal"}), 1, 1, {})
    assert isinstance(sampled["action_noise"], NormalActionNoise)


def test_optimize_runs_a_two_trial_study_from_the_cli(tmp_path: Path) -> None:
    command = [sys.executable, str(ROOT / "train_cli.py"), "--algo", "maddpg", "--env",
               "sb3_magaddpg/Intersection-CAVOnly-v2", "-optimize", "--n-trials", "2", "-n", "64",
               "--n-evaluations", "1", "--eval-episodes", "1", "--no-optim-plots", "--sampler", "random",
               "--pruner", "none", "--seed", "0", "--no-progress", "-f", str(tmp_path / "logs"),
               "-params", "learning_starts:16", "buffer_size:1000"]
    result = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, timeout=600,
                            env={**os.environ, "SDL_VIDEODRIVER": "offscreen"})
    assert result.returncode == 0, result.stderr[-3000:]
    (report,) = (tmp_path / "logs" / "maddpg").glob("report_*.csv")
    with report.open() as file:
        rows = list(csv.DictReader(file))
    assert [row["state"] for row in rows] == ["COMPLETE", "COMPLETE"]
    assert all(math.isfinite(float(row["value"])) for row in rows)  # each trial was evaluated
    assert all(0.9 <= float(row["user_attrs_gamma"]) <= 0.999 and float(row["params_actor_reg"]) > 0
               for row in rows)
