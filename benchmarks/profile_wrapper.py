"""Where a wrapped step's time goes: a loop of ``SafetyWrapper`` steps to sample with py-spy, and its summary.

The loop steps a monitoring wrapper (``safety_inspector=False``: all the inspector's work, the policy's
actions executed) in heterogeneous traffic with a random policy, as ``benchmarks/inspector.py --part
overhead`` does. py-spy samples it without instrumenting the code (``pip install py-spy``; not a
project dependency):

    py-spy record -r 400 -f raw -o wrapper.txt -- python benchmarks/profile_wrapper.py --seconds 45
    python benchmarks/profile_wrapper.py --summarise wrapper.txt

The summary gives each function's inclusive share of the samples inside ``SafetyWrapper.step`` but
outside the env's own step (the wrapper's work), leaving out the one-off builds of route tables and
conflict grids (warm-up), then the env's share of the whole wrapped step.
"""

from __future__ import annotations

import argparse
import re
import time
from collections import Counter

import numpy as np

from sb3_magaddpg.make_env import make_parallel_env

ONE_OFF = ("_build_conflict", "_build_zone", "route_id")  # lazy table builds: warm-up, not per-step work


def loop(seconds: float, seed: int) -> int:
    """Step a monitoring wrapper for ``seconds``; return the number of steps."""
    env = make_parallel_env(traffic="heterogeneous", safety=True, safety_inspector=False)
    episode = seed
    env.reset(seed=episode)
    rng = np.random.default_rng(seed)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        if not env.agents:
            episode += 1
            env.reset(seed=episode)
        env.step({a: rng.uniform(-1.0, 1.0, 1).astype(np.float32) for a in env.agents})
        steps += 1
    return steps


def summarise(path: str, top: int = 30) -> None:
    """Print the wrapper's functions by inclusive share of a py-spy ``--format raw`` file."""
    inclusive: Counter[str] = Counter()
    wrapper = env = total = 0
    with open(path, encoding="utf-8") as handle:
        lines = handle.readlines()
    for line in lines:
        stack, _, count = line.rstrip("\n").rpartition(" ")
        frames = stack.split(";")
        if not any("SafetyWrapper.step" in frame for frame in frames):
            continue
        if any(name in frame for frame in frames for name in ONE_OFF):
            continue
        n = int(count)
        total += n
        if any("IntersectionParallelEnv.step" in frame for frame in frames):
            env += n
            continue
        wrapper += n
        for name in {re.sub(r":\d+\)$", ")", frame) for frame in frames}:
            inclusive[name] += n
    if not total:
        raise SystemExit(f"{path}: no samples inside SafetyWrapper.step")
    print(f"{total} samples in wrapped steps: env step {100 * env / total:.1f} %, "
          f"wrapper {100 * wrapper / total:.1f} % (= {100 * wrapper / max(env, 1):.0f} % of the env step)")
    print("the wrapper's work, inclusive shares:")
    for name, n in inclusive.most_common(top):
        print(f"  {100 * n / wrapper:5.1f} %  {name}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=45.0, help="how long to step")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--summarise", metavar="RAW", help="summarise a py-spy raw file instead of stepping")
    parser.add_argument("--top", type=int, default=30)
    args = parser.parse_args()
    if args.summarise:
        summarise(args.summarise, args.top)
    else:
        print(f"{loop(args.seconds, args.seed)} wrapped steps")


if __name__ == "__main__":
    main()
