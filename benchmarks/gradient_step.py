"""Cost of one gradient step (batch 128) of the three critics, side by side in one process.

MADDPG (MLP actor, flattening critic), Attention-MADDPG with the flattening critic (its default) and with the
attention critic (``critic_features="attention"``), each filled with the same number of transitions of the
CAV-only scenario, then timed in alternating rounds of ``--steps`` gradient steps with one torch thread;
medians of the rounds, and the ratios to MADDPG.

    python benchmarks/gradient_step.py            # 5 rounds of 20 gradient steps
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th

from sb3_magaddpg.maddpg import MADDPG, AttentionMADDPG
from sb3_magaddpg.make_env import make_vec_env

VARIANTS = {
    "MADDPG": (MADDPG, {}),
    "Attention-MADDPG, flattening critic": (AttentionMADDPG, {}),
    "Attention-MADDPG, attention critic": (AttentionMADDPG, {"critic_features": "attention"}),
}


def main(argv: list[str] | None = None) -> None:
    """Fill each variant's buffer, then time its gradient steps in alternating rounds."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20, help="gradient steps per round")
    parser.add_argument("--fill", type=int, default=2000, help="agent transitions collected first")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    models = {}
    for name, (algo, policy_kwargs) in VARIANTS.items():
        env = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v1", seed=0)
        model = algo("MlpPolicy", env, learning_starts=args.fill, batch_size=128, seed=0, device="cpu",
                     policy_kwargs=policy_kwargs)
        model.learn(args.fill)
        models[name] = model
    times: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(args.rounds):
        for name, model in models.items():
            start = time.perf_counter()
            model.train(args.steps, batch_size=128)
            times[name].append((time.perf_counter() - start) / args.steps)
    base = float(np.median(times["MADDPG"]))
    print(f"{'variant':40s} {'ms / gradient step':>18s} {'x MADDPG':>9s}")
    for name, values in times.items():
        median = float(np.median(values))
        print(f"{name:40s} {1000 * median:18.1f} {median / base:9.2f}")


if __name__ == "__main__":
    main()
