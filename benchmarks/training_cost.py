"""MA-GA-DDPG's training wall time against Attention-MADDPG's on the same budget, side by side in one process.

Usage::

    python benchmarks/training_cost.py                  # 20k agent transitions per algorithm, turns of 1k
    python benchmarks/training_cost.py --transitions 8000 --env sb3_magaddpg/Intersection-CAVOnly-v2

Both algorithms train with ``zoo_configs/stable.py``'s hyperparameters (``learning_starts`` lowered to
``--learning-starts`` so that most of the run has gradient steps) on one env copy, one torch thread; MA-GA-DDPG
with its game prior (its own attention) and the safety inspector (``make_vec_env(..., safety=True)``), as
``train_cli.py --algo magaddpg`` trains it. The two take turns of ``--chunk`` transitions each (``learn``
continued, the order flipping every turn), so both see the same machine load at the same time; the totals are
reported, with MA-GA-DDPG's ratio to Attention-MADDPG (the inspector issue's budget: at most 1.5), the quartiles
of the per-turn ratios, and the inspector's share of MA-GA-DDPG's wall time (scene, prior and Algorithm 2, timed
around ``SafetyWrapper``'s inspection).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.noise import NormalActionNoise
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from env_speed import commit

from sb3_magaddpg import MAGADDPG, AttentionMADDPG, make_vec_env
from sb3_magaddpg.safety.wrapper import safety_wrappers
from zoo_configs.stable import STABLE

ALGOS = {"attention_maddpg": AttentionMADDPG, "magaddpg": MAGADDPG}


def build(name: str, env_id: str, learning_starts: int, seed: int) -> tuple[Any, list[float]]:
    """One algorithm's model on its own env copy, and the clock of its inspector (seconds, one cell)."""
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
    return ALGOS[name]("MlpPolicy", env, action_noise=noise, seed=seed, **kwargs), inspector


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v2")
    parser.add_argument("--transitions", type=int, default=20_000, help="agent transitions per run")
    parser.add_argument("--chunk", type=int, default=1_000, help="agent transitions per turn")
    parser.add_argument("--learning-starts", type=int, default=2_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.transitions <= 0 or args.chunk <= 0:
        parser.error("--transitions and --chunk must be positive")
    torch.set_num_threads(1)
    models = {name: build(name, args.env, args.learning_starts, args.seed) for name in ALGOS}
    walls = {name: [] for name in ALGOS}  # seconds per chunk
    print(f"commit {commit()}  env {args.env}  {args.transitions} transitions per algorithm, turns of {args.chunk}")
    done = 0
    for turn in tqdm(range(-(-args.transitions // args.chunk)), desc="turns", unit="turn"):
        chunk = min(args.chunk, args.transitions - done)
        names = list(ALGOS) if turn % 2 == 0 else list(ALGOS)[::-1]
        for name in names:
            model = models[name][0]
            start = time.perf_counter()
            model.learn(chunk, reset_num_timesteps=False)
            walls[name].append(time.perf_counter() - start)
        done += chunk
    total = {name: sum(w) for name, w in walls.items()}
    inspector = models["magaddpg"][1][0]
    ratios = sorted(m / a for m, a in zip(walls["magaddpg"], walls["attention_maddpg"], strict=True))
    low, high = ratios[len(ratios) // 4], ratios[(3 * len(ratios)) // 4]
    print("\n| | Attention-MADDPG | MA-GA-DDPG | ratio (quartiles over turns) | inspector share of MA-GA-DDPG |")
    print("|---|---:|---:|---:|---:|")
    print(f"| wall [s] | {total['attention_maddpg']:.1f} | {total['magaddpg']:.1f} | "
          f"{total['magaddpg'] / total['attention_maddpg']:.2f} ({low:.2f}-{high:.2f}) | "
          f"{inspector / total['magaddpg']:.0%} |")
    for model, _ in models.values():
        model.env.close()


if __name__ == "__main__":
    main()
