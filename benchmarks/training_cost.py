"""MA-GA-DDPG's training wall time against Attention-MADDPG's on the same budget, side by side in one process.

Usage::

    python benchmarks/training_cost.py                  # 3 rounds x 20k agent transitions per algorithm
    python benchmarks/training_cost.py --transitions 8000 --rounds 2 --env sb3_magaddpg/Intersection-CAVOnly-v1

Both algorithms train with ``zoo_configs/stable.py``'s hyperparameters (``learning_starts`` lowered to
``--learning-starts`` so that most of the run has gradient steps) on one env copy, one torch thread; MA-GA-DDPG
with its game prior (its own attention) and the safety inspector (``make_vec_env(..., safety=True)``), as
``train_cli.py --algo magaddpg`` trains it. The two alternate within each round (the order flips every round), so
both see the same machine load; the medians over the rounds are reported, with MA-GA-DDPG's ratio to
Attention-MADDPG (the inspector issue's budget: at most 1.5) and the inspector's share of MA-GA-DDPG's wall time
(scene, prior and Algorithm 2, timed around ``SafetyWrapper``'s inspection).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.noise import NormalActionNoise

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from env_speed import commit

from sb3_magaddpg import MAGADDPG, AttentionMADDPG, make_vec_env
from sb3_magaddpg.safety.wrapper import safety_wrappers
from zoo_configs.stable import STABLE

ALGOS = {"attention_maddpg": AttentionMADDPG, "magaddpg": MAGADDPG}


def train_once(name: str, env_id: str, transitions: int, learning_starts: int, seed: int) -> tuple[float, float]:
    """Wall time [s] of one training run and the time spent in the inspector [s]."""
    env = make_vec_env(env_id, n_envs=1, seed=seed, safety=name == "magaddpg")
    inspector = [0.0]
    for wrapper in safety_wrappers(env):
        inner = wrapper._inspect

        def timed(*args: Any, _inner: Any = inner) -> Any:
            start = time.perf_counter()
            out = _inner(*args)
            inspector[0] += time.perf_counter() - start
            return out

        wrapper._inspect = timed
    kwargs = {k: v for k, v in STABLE.items() if k not in ("policy", "n_timesteps", "n_envs", "noise_type",
                                                            "noise_std")}
    kwargs["learning_starts"] = learning_starts
    noise = NormalActionNoise(np.zeros(1), STABLE["noise_std"] * np.ones(1))
    model = ALGOS[name]("MlpPolicy", env, action_noise=noise, seed=seed, **kwargs)
    start = time.perf_counter()
    model.learn(transitions)
    wall = time.perf_counter() - start
    env.close()
    return wall, inspector[0]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v1")
    parser.add_argument("--transitions", type=int, default=20_000, help="agent transitions per run")
    parser.add_argument("--learning-starts", type=int, default=2_000)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    walls: dict[str, list[float]] = {name: [] for name in ALGOS}
    shares: list[float] = []
    print(f"commit {commit()}  env {args.env}  {args.transitions} transitions x {args.rounds} rounds")
    for r in range(args.rounds):
        names = list(ALGOS) if r % 2 == 0 else list(ALGOS)[::-1]
        for name in names:
            wall, inspector = train_once(name, args.env, args.transitions, args.learning_starts, seed=r)
            walls[name].append(wall)
            if name == "magaddpg":
                shares.append(inspector / wall)
            print(f"round {r}: {name:17s} {wall:7.1f} s" + (f"  inspector {inspector / wall:.0%}" if
                                                               name == "magaddpg" else ""))
    base, ours = statistics.median(walls["attention_maddpg"]), statistics.median(walls["magaddpg"])
    ratios = [m / a for m, a in zip(walls["magaddpg"], walls["attention_maddpg"], strict=True)]
    per_round = ", ".join(f"{x:.2f}" for x in ratios)
    print("\n| | Attention-MADDPG | MA-GA-DDPG | ratio (per round) | inspector share of MA-GA-DDPG |")
    print("|---|---:|---:|---:|---:|")
    print(f"| median wall [s] | {base:.1f} | {ours:.1f} | {ours / base:.2f} ({per_round}) | "
          f"{statistics.median(shares):.0%} |")


if __name__ == "__main__":
    main()
