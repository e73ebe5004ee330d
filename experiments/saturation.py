"""How far a trained actor sits on its tanh bounds: ``a = tanh(u)``, the statistics of ``|u|``.

Runs each model deterministically on a few scenarios and reports, over the observations it met, the mean of
``|u|``, the spread of ``u``, the share of actions within 0.01 of a bound and the mean action. An actor whose
``|u|`` is large *and* nearly constant across observations has locked at one action (full throttle or a standstill): its
gradient through the tanh is ``1 - tanh(u)^2 ~ 4 exp(-2|u|)``, zero for practical purposes past ``|u| ~ 5``.

    python experiments/saturation.py models/maddpg_cavonly_seed2.zip --env sb3_magaddpg/Intersection-CAVOnly-v2
"""

from __future__ import annotations

import argparse

import numpy as np
import torch as th

from sb3_magaddpg.envs import SCENARIOS
from sb3_magaddpg.evaluation.cli import load_model
from sb3_magaddpg.evaluation.rollout import EVALUATION_SEED
from sb3_magaddpg.make_env import make_vec_env


def pre_activations(model, env_id: str, episodes: int, seed: int) -> np.ndarray:
    """``u`` of every observation the model meets in ``episodes`` scenarios (one VecEnv copy, 4 CAV slots)."""
    values = []
    for episode in range(episodes):
        env = make_vec_env(env_id, n_envs=1, seed=seed + episode)
        obs = env.reset()
        for _ in range(60):  # one episode: 30 s at 2 Hz
            with th.no_grad():
                values.append(model.pre_activation(th.as_tensor(obs, device=model.device)).cpu().numpy().ravel())
            action, _ = model.predict(obs, deterministic=True)
            obs, _, dones, _ = env.step(action)
            if dones.all():
                break
        env.close()
    return np.concatenate(values)


def main(argv: list[str] | None = None) -> None:
    """Print the ``|u|`` statistics of each model given."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("models", nargs="+")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-CAVOnly-v2", choices=SCENARIOS)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED)
    args = parser.parse_args(argv)
    print(f"{'model':60s} {'mean |u|':>9s} {'std u':>7s} {'at a bound':>10s} {'mean a':>7s}")
    for path in args.models:
        u = pre_activations(load_model(path), args.env, args.episodes, args.seed)
        at_bound = np.mean(np.abs(np.tanh(u)) > 0.99)
        print(f"{path:60s} {np.mean(np.abs(u)):9.2f} {np.std(u):7.2f} {at_bound:10.2f} {np.mean(np.tanh(u)):7.2f}")


if __name__ == "__main__":
    main()
