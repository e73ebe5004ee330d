"""Simulator speed: vehicle-seconds simulated per wall-clock second, our env against stock highway-env.

Measure: the sum over policy steps of (vehicles on the road at the start of the step x seconds per
step), divided by the wall-clock time spent in ``env.step`` (resets are not timed: stock's reset
also simulates 3 s of warm-up traffic that would not be counted). Random actions, no rendering,
heterogeneous traffic at our default density, both envs at 10 Hz simulation / 2 Hz policy.
Stock is ``MultiAgentIntersectionEnv`` with 4 controlled vehicles on left-turn routes
(``benchmarks/stock_intersection.py``). The two envs run alternately in one process, several
rounds of a fixed wall-clock budget each; the medians are reported.

Usage::

    python benchmarks/env_speed.py            # 5 rounds x 6 s per env, growth table
    python benchmarks/env_speed.py --quick    # 3 rounds x 2 s, short growth table
    python benchmarks/env_speed.py --baseline 256b0fb [--steps 3000] [--lanes 2] [--vehicles 20]

``--baseline COMMIT`` compares our env with itself at an earlier commit instead, in one process (the commit's
package imported beside the checkout's, ``compare_wrapper.import_commit``): both envs are driven through the same
episodes (same seeds, the same random actions), every step timed in each, the order of the two flipping every
step; their vehicles must stay equal to the bit. Printed: the median step time of each, the median of the
per-step ratios and the ratio of the total times (after ``--warmup`` untimed steps: the compiled kernels); the
same for the resets at the episodes' ends, timed apart (in the same alternating order).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from stock_intersection import make_stock_env

from sb3_magaddpg.make_env import make_parallel_env

# Stock density tuned so that its mean vehicle count is at least ours (both printed).
STOCK_DENSITY = {"initial_vehicle_count": 10, "spawn_probability": 0.6}


class Runner:
    """Steps one env with random actions, resetting when an episode ends, and accumulates the measure."""

    def __init__(self, name: str, env: Any, sample: Callable[[np.random.Generator], Any],
                 done: Callable[[Any, Any, Any], bool], seed: int) -> None:
        self.name, self.env, self.sample, self.done = name, env, sample, done
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.dt = 1.0 / env.config["policy_frequency"]
        self.env.reset(seed=self.seed)

    def run(self, budget: float, max_steps: int | None = None) -> tuple[float, float, int]:
        """Step for ``budget`` seconds of step time (or ``max_steps``); (vehicle-seconds, step time, steps)."""
        vehicle_seconds, elapsed, steps = 0.0, 0.0, 0
        while elapsed < budget and (max_steps is None or steps < max_steps):
            action = self.sample(self.rng)
            n = len(self.env.road.vehicles)
            start = time.perf_counter()
            _, _, terminated, truncated, _ = self.env.step(action)
            elapsed += time.perf_counter() - start
            vehicle_seconds += n * self.dt
            steps += 1
            if self.done(self.env, terminated, truncated):
                self.seed += 1
                self.env.reset(seed=self.seed)
        return vehicle_seconds, elapsed, steps


def ours(seed: int, **config: Any) -> Runner:
    """Our env (the joint highway-env env under the PettingZoo view)."""
    env = make_parallel_env("heterogeneous", lanes=1, **config).unwrapped
    return Runner("ours", env, lambda rng: rng.uniform(-1.0, 1.0, size=(4, 1)),
                  lambda env, term, trunc: bool(term or trunc), seed)


def stock(seed: int, **config: Any) -> Runner:
    """Stock highway-env with the left-turn fix, at our frequencies."""
    env = make_stock_env(**{**STOCK_DENSITY, **config})

    def done(env: Any, term: Any, trunc: Any) -> bool:
        # our episode rule (all 4 finished, or the time limit) rather than stock's "any crash", so that
        # both envs see the same kind of traffic; resets are not timed either way
        finished = all(v.crashed or env.has_arrived(v) for v in env.controlled_vehicles)
        return bool(finished or trunc)

    return Runner("stock", env, lambda rng: tuple(rng.uniform(-1.0, 1.0, size=1) for _ in range(4)), done, seed)


def alternate(runners: list[Runner], rounds: int, budget: float, max_steps: int | None = None) -> dict[str, dict]:
    """Run the runners in turn, ``rounds`` times; per runner the median rate and the mean vehicle count."""
    rates: dict[str, list[float]] = {r.name: [] for r in runners}
    totals = {r.name: [0.0, 0] for r in runners}
    for _ in range(rounds):
        for runner in runners:
            vehicle_seconds, elapsed, steps = runner.run(budget, max_steps)
            rates[runner.name].append(vehicle_seconds / elapsed)
            totals[runner.name][0] += vehicle_seconds / runner.dt
            totals[runner.name][1] += steps
    return {name: {"rate": statistics.median(values), "rates": values,
                   "mean_vehicles": totals[name][0] / max(1, totals[name][1]), "steps": totals[name][1]}
            for name, values in rates.items()}


def growth_config(target: int) -> dict[str, Any]:
    """Our config holding about ``target`` vehicles (4 CAVs + HVs): full at reset, fast arrivals, capped."""
    # initial_hv_count is a number of placement attempts (a spot within 15 m of another vehicle is skipped), at most
    # max_vehicles; the fast arrivals fill the rest during the warm-up steps
    return {"initial_hv_count": target, "hv_arrival_rate": 4.0, "max_vehicles": target}


def stock_growth_config(target: int) -> dict[str, Any]:
    """Stock config holding about ``target`` vehicles: spawn every step up to the cap."""
    return {"initial_vehicle_count": target, "spawn_probability": 1.0, "max_vehicles": target}


def commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def against_commit(commit: str, steps: int, warmup: int, seed: int, **config: Any) -> dict[str, float]:
    """Our env at ``commit`` and in this checkout stepped side by side (see the module doc); the timings' summary."""
    import pathlib
    import tempfile

    from compare_wrapper import import_commit

    with tempfile.TemporaryDirectory() as tmp:
        old = import_commit(commit, pathlib.Path(tmp))
        envs = [module.make_parallel_env("heterogeneous", **config).unwrapped for module in (old, sys.modules[
            make_parallel_env.__module__])]
        rng = np.random.default_rng(seed)
        episode = seed
        for env in envs:
            env.reset(seed=episode)
        times: list[list[float]] = [[], []]
        reset_times: list[list[float]] = [[], []]
        for n in range(warmup + steps):
            action = rng.uniform(-1.0, 1.0, size=(4, 1))
            done = []
            for k in ((0, 1) if n % 2 else (1, 0)):
                start = time.perf_counter()
                _, _, terminated, truncated, _ = envs[k].step(action)
                elapsed = time.perf_counter() - start
                if n >= warmup:
                    times[k].append(elapsed)
                done.append(terminated or truncated)
            states = [[(v.vehicle_id, *v.position.tolist(), v.heading, v.speed, v.lane_index)
                       for v in env.road.vehicles] for env in envs]
            if states[0] != states[1] or done[0] != done[1]:
                raise RuntimeError(f"env_speed: the two envs left each other's trajectory at step {n}")
            if done[0]:
                episode += 1
                for k in ((0, 1) if episode % 2 else (1, 0)):
                    start = time.perf_counter()
                    envs[k].reset(seed=episode)
                    if n >= warmup:
                        reset_times[k].append(time.perf_counter() - start)
    then, now = np.array(times[0]), np.array(times[1])
    reset_then, reset_now = np.array(reset_times[0]), np.array(reset_times[1])
    return {"then_ms": 1e3 * float(np.median(then)), "now_ms": 1e3 * float(np.median(now)),
            "median_ratio": float(np.median(then / now)), "total_ratio": float(then.sum() / now.sum()),
            "episodes": episode - seed + 1, "resets": len(reset_now),
            "reset_then_ms": 1e3 * float(np.median(reset_then)), "reset_now_ms": 1e3 * float(np.median(reset_now)),
            "reset_median_ratio": float(np.median(reset_then / reset_now)),
            "reset_total_ratio": float(reset_then.sum() / reset_now.sum())}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short run (3 rounds x 2 s, growth 5/10/20/40 short)")
    parser.add_argument("--rounds", type=int, default=None)
    parser.add_argument("--budget", type=float, default=None, help="seconds of step time per env and round")
    parser.add_argument("--no-growth", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--baseline", metavar="COMMIT", help="compare with our env at this commit instead of stock")
    parser.add_argument("--steps", type=int, default=3000, help="--baseline: timed steps")
    parser.add_argument("--warmup", type=int, default=200, help="--baseline: untimed steps first")
    parser.add_argument("--lanes", type=int, default=1, help="--baseline: lanes per direction")
    parser.add_argument("--vehicles", type=int, default=None,
                        help="--baseline: about this many vehicles on the road (growth_config)")
    args = parser.parse_args(argv)
    if args.baseline:
        config = {"lanes": args.lanes, **(growth_config(args.vehicles) if args.vehicles else {})}
        r = against_commit(args.baseline, args.steps, args.warmup, args.seed, **config)
        print(f"commit {commit()} against {args.baseline}, {args.steps} steps ({r['episodes']} episodes, the same"
              f" states), {config}: {args.baseline} {r['then_ms']:.3f} ms/step, this checkout {r['now_ms']:.3f}"
              f" ms/step (medians); speed-up: median of the per-step ratios {r['median_ratio']:.2f}x, of the totals"
              f" {r['total_ratio']:.2f}x")
        if r["resets"]:
            print(f"resets ({r['resets']}): {args.baseline} {r['reset_then_ms']:.3f} ms, this checkout"
                  f" {r['reset_now_ms']:.3f} ms (medians); speed-up: median of the ratios"
                  f" {r['reset_median_ratio']:.2f}x,"
                  f" of the totals {r['reset_total_ratio']:.2f}x")
        return
    rounds = args.rounds or (3 if args.quick else 5)
    budget = args.budget or (2.0 if args.quick else 6.0)
    print(f"commit {commit()}  python {platform.python_version()}  rounds {rounds} x {budget:.1f} s per env")

    result = alternate([ours(args.seed), stock(args.seed)], rounds, budget)
    for name in ("ours", "stock"):
        r = result[name]
        print(f"{name:5s}: {r['rate']:8.1f} vehicle-s/s (median; rounds {', '.join(f'{x:.1f}' for x in r['rates'])}),"
              f" mean vehicles {r['mean_vehicles']:.1f}, {r['steps']} steps")
    per_round = [a / b for a, b in zip(result["ours"]["rates"], result["stock"]["rates"], strict=True)]
    print(f"ratio ours/stock: {result['ours']['rate'] / result['stock']['rate']:.1f}x (ratio of medians);"
          f" per round {', '.join(f'{x:.1f}' for x in per_round)}, median {statistics.median(per_round):.1f}x")

    if args.no_growth:
        return
    print("\ncost vs vehicles (vehicle-s/s; ms per policy step of 5 frames)")
    print(f"{'target':>6} | {'ours n':>6} {'veh-s/s':>8} {'ms/step':>8} | {'stock n':>7} {'veh-s/s':>8} {'ms/step':>8}")
    stock_budget = {5: 1.0, 10: 1.5, 20: 3.0, 40: 6.0} if args.quick else {5: 3.0, 10: 4.0, 20: 8.0, 40: 15.0}
    for target in (5, 10, 20, 40):
        runners = [ours(args.seed, **growth_config(target)), stock(args.seed, **stock_growth_config(target))]
        # warm-up steps fill the road towards the cap before measuring (fewer for slow stock)
        runners[0].run(budget=1e9, max_steps=20)
        runners[1].run(budget=1e9, max_steps=4)
        mine = alternate(runners[:1], 1, budget)["ours"]
        theirs = alternate(runners[1:], 1, stock_budget[target])["stock"]
        cells = []
        for r in (mine, theirs):
            ms = 1000 * 0.5 * r["mean_vehicles"] / r["rate"]
            cells.append((r["mean_vehicles"], r["rate"], ms))
        print(f"{target:>6} | {cells[0][0]:6.1f} {cells[0][1]:8.1f} {cells[0][2]:8.2f} |"
              f" {cells[1][0]:7.1f} {cells[1][1]:8.1f} {cells[1][2]:8.1f}")


if __name__ == "__main__":
    main()
