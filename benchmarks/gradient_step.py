"""Cost of one gradient step (batch 128) of the three critics, side by side in one process, and its floor.

MADDPG (MLP actor, flattening critic), Attention-MADDPG with the flattening critic (its default) and with the
attention critic (``critic_features="attention"``), each filled with the same number of transitions of a scenario,
then timed in alternating rounds of ``--steps`` gradient steps with one torch thread; medians of the rounds, and the
ratios to MADDPG. With ``--baseline COMMIT`` each variant is also built from the package of an earlier commit
(``compare_wrapper.import_commit``) and timed in the same rounds: the speed-up is the median of the per-round
ratios.

The floor is the step's arithmetic: the matrix products' floating-point operations of one step (forward and
backward, ``torch.utils.flop_counter``) at the rate this machine's one thread reaches on a large matrix product;
the element-wise work (activations, softmax, Adam) is not in it.

    python benchmarks/gradient_step.py                          # 5 rounds of 20 gradient steps
    python benchmarks/gradient_step.py --baseline c5deb3e --env sb3_magaddpg/Intersection-Heterogeneous-v2
"""

from __future__ import annotations

import argparse
import importlib
import os
import pathlib
import sys
import tempfile
import time
from types import ModuleType
from typing import Any

import numpy as np
import torch as th
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from compare_wrapper import import_commit
from training_throughput import describe_checkout

import sb3_magaddpg

VARIANTS = {
    "MADDPG": ("MADDPG", {}),
    "Attention-MADDPG, flattening critic": ("AttentionMADDPG", {}),
    "Attention-MADDPG, attention critic": ("AttentionMADDPG", {"critic_features": "attention"}),
}


def build(package: ModuleType, variant: str, env_id: str, fill: int) -> Any:
    """A variant of ``package`` (``sb3_magaddpg`` or an earlier commit's copy) after ``fill`` transitions."""
    class_name, policy_kwargs = VARIANTS[variant]
    env_id = env_id.replace("sb3_magaddpg/", f"{package.__name__}/", 1)  # a copy's scenario ids are renamed too
    env = importlib.import_module(f"{package.__name__}.make_env").make_vec_env(env_id, seed=0)
    algo = getattr(importlib.import_module(f"{package.__name__}.maddpg"), class_name)
    model = algo("MlpPolicy", env, learning_starts=fill, batch_size=128, seed=0, device="cpu",
                 policy_kwargs=policy_kwargs)
    model.learn(fill)
    return model


def matmul_rate() -> float:
    """Floating-point operations per second of one thread on a large matrix product (the best of 20)."""
    a, b = th.randn(2048, 256), th.randn(256, 256)
    best = float("inf")
    for _ in range(20):
        start = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - start)
    return 2 * 2048 * 256 * 256 / best


def step_flops(model: Any) -> int:
    """Matrix-product floating-point operations of one gradient step (forward and backward)."""
    with FlopCounterMode(display=False) as counter:
        model.train(1, batch_size=128)
    return counter.get_total_flops()


def main(argv: list[str] | None = None) -> None:
    """Fill each variant's buffer, then time its gradient steps in alternating rounds."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20, help="gradient steps per round")
    parser.add_argument("--fill", type=int, default=2000, help="agent transitions collected first")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-CAVOnly-v2")
    parser.add_argument("--baseline", help="an earlier commit to time beside this checkout")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        versions = {"current": sb3_magaddpg}
        if args.baseline:
            versions[args.baseline] = importlib.import_module(
                import_commit(args.baseline, pathlib.Path(tmp)).__name__.rsplit(".", 1)[0])
        models = {(variant, version): build(package, variant, args.env, args.fill)
                  for variant in VARIANTS for version, package in versions.items()}
        times: dict[tuple[str, str], list[float]] = {key: [] for key in models}
        for n in range(args.rounds):
            for key in (list(models) if n % 2 == 0 else list(models)[::-1]):
                start = time.perf_counter()
                models[key].train(args.steps, batch_size=128)
                times[key].append((time.perf_counter() - start) / args.steps)
        rate = matmul_rate()
        floors = {variant: step_flops(models[(variant, "current")]) / rate for variant in VARIANTS}
    print(f"checkout {describe_checkout()}  env {args.env}  one thread; matrix products at "
          f"{rate / 1e9:.0f} GFLOP/s")
    base = float(np.median(times[("MADDPG", "current")]))
    header = f"{'variant':38s} {'ms / step':>9s} {'x MADDPG':>9s} {'floor ms':>9s} {'x floor':>8s}"
    print(header + (f" {args.baseline + ' ms':>12s} {'speed-up':>9s}" if args.baseline else ""))
    for variant in VARIANTS:
        median = float(np.median(times[(variant, "current")]))
        line = f"{variant:38s} {1e3 * median:9.2f} {median / base:9.2f} {1e3 * floors[variant]:9.2f} " \
               f"{median / floors[variant]:8.1f}"
        if args.baseline:
            old = times[(variant, args.baseline)]
            ratios = np.array(old) / np.array(times[(variant, "current")])
            line += f" {1e3 * float(np.median(old)):12.2f} {float(np.median(ratios)):9.2f}"
        print(line)


if __name__ == "__main__":
    main()
