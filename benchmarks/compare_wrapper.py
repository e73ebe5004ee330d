"""The safety wrapper's own time per step: this checkout against an earlier commit, in one process.

The wrapper's share of an env step (``benchmarks/inspector.py``'s ``inspector`` column) moves by a few
points between runs as the VM's speed wanders. To compare two versions of the inspector, this script
imports the package of an earlier commit next to the checkout's (``git archive`` into a temporary
directory, the package renamed ``sb3_magaddpg_<commit>``), builds a monitoring ``SafetyWrapper`` from
each (``safety_inspector=False``: all the inspector's work, the policy's actions executed) and steps
both through the same random-policy heterogeneous states, alternating which goes first. Per state it
times each wrapper's step without its env step (and, of it, the scene's ``gather_scene`` and Algorithm 2's
``inspect``), checks that both decided the same (actions,
corrections, ranks, CI), and prints the medians and the median of the per-state ratios:

    python benchmarks/compare_wrapper.py 3318159 [--steps 3000] [--warmup 3000]
    python benchmarks/compare_wrapper.py 0aa8d68 --guarded --lanes 2 --actions full

``--guarded``: the wrappers correct the actions (the guarded env of MA-GA-DDPG's training; both take the same
corrections, so the states stay equal); ``--lanes``: lanes per direction; ``--actions full``: every CAV at full
throttle instead of seeded random actions (the inspector's busiest case).

The earlier commit must have the same env (its states are checked to be equal) and a ``SafetyWrapper``
with ``last_result``.
"""

from __future__ import annotations

import argparse
import importlib
import math
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

import sb3_magaddpg.make_env as current_envs

PARTS = ("gather_scene", "inspect")
FIELDS = ("actions", "corrected", "rank", "committed", "ci_before", "ci_after", "plans", "released")


def import_commit(commit: str, into: pathlib.Path) -> object:
    """The module holding ``make_parallel_env`` in the package at ``commit`` (``make_env``; ``envs`` before),
    imported as ``sb3_magaddpg_<commit>.<module>``."""
    root = pathlib.Path(__file__).resolve().parents[1]
    sha = subprocess.run(["git", "rev-parse", "--short", commit], cwd=root, check=True, capture_output=True,
                         text=True).stdout.strip()
    name = f"sb3_magaddpg_{sha}"
    archive = subprocess.run(["git", "archive", sha, "sb3_magaddpg"], cwd=root, check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    (into / "sb3_magaddpg").rename(into / name)
    for path in (into / name).rglob("*.py"):
        path.write_text(path.read_text(encoding="utf-8").replace("sb3_magaddpg", name), encoding="utf-8")
    sys.path.insert(0, str(into))
    module = "make_env" if (into / name / "make_env.py").exists() else "envs"
    return importlib.import_module(f"{name}.{module}")


def timed_inner_step(wrapper: object, timings: dict[str, float], key: str) -> None:
    """Make ``wrapper``'s env record how long its own step takes in ``timings[key]``."""
    step = wrapper.env.step

    def inner(actions: dict) -> tuple:
        start = time.perf_counter()
        out = step(actions)
        timings[key] = time.perf_counter() - start
        return out

    wrapper.env.step = inner


def timed_parts(wrapper: object, timings: dict[str, float]) -> None:
    """Make the module of ``wrapper``'s class record how long its ``gather_scene`` and ``inspect`` take (the
    scene and Algorithm 2) in ``timings``."""
    module = sys.modules[type(wrapper).__module__]
    for part in PARTS:
        function = getattr(module, part)

        def timed(*args: object, _function: object = function, _part: str = part, **kwargs: object) -> object:
            start = time.perf_counter()
            out = _function(*args, **kwargs)
            timings[_part] = time.perf_counter() - start
            return out

        setattr(module, part, timed)


def same_decisions(a: object, b: object) -> bool:
    """Whether two ``InspectionResult`` (or ``None``) are equal to the bit, the blockers included."""
    if a is None or b is None:
        return a is b
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS) and len(a.blockers) == len(
        b.blockers) and all(np.array_equal(x, y) for x, y in zip(a.blockers, b.blockers, strict=True))


def compare(commit: str, steps: int, warmup: int, seed: int, lanes: int = 1, guarded: bool = False,
            full: bool = False) -> None:
    """Step both wrappers on the same states and print their own times per step.

    :param lanes: lanes per direction
    :param guarded: the wrappers correct the actions (else they monitor)
    :param full: every CAV proposes full throttle (else seeded uniform random actions)
    """
    with tempfile.TemporaryDirectory() as tmp:
        old_envs = import_commit(commit, pathlib.Path(tmp))
        envs = {name: module.make_parallel_env(traffic="heterogeneous", lanes=lanes, safety=True,
                                               safety_inspector=guarded)
                for name, module in (("current", current_envs), (commit, old_envs))}
        inner: dict[str, float] = {}
        parts: dict[str, dict[str, float]] = {name: {} for name in envs}
        for name, env in envs.items():
            timed_inner_step(env, inner, name)
            timed_parts(env, parts[name])
        part_times: dict[str, dict[str, list[float]]] = {name: {part: [] for part in PARTS} for name in envs}
        episode = seed
        for env in envs.values():
            env.reset(seed=episode)
        rng = np.random.default_rng(seed)
        own: dict[str, list[float]] = {name: [] for name in envs}
        first = envs["current"]
        for n in range(steps + warmup):
            if not first.agents:
                episode += 1
                for env in envs.values():
                    env.reset(seed=episode)
            actions = {agent: np.ones(1, np.float32) if full else rng.uniform(-1.0, 1.0, 1).astype(np.float32)
                       for agent in first.agents}
            for name in (list(envs) if n % 2 else list(envs)[::-1]):
                start = time.perf_counter()
                envs[name].step(actions)
                if n >= warmup:
                    own[name].append(time.perf_counter() - start - inner[name])
                    for part in PARTS:
                        part_times[name][part].append(parts[name].pop(part, math.nan))
            if not same_decisions(*(env.last_result for env in envs.values())):
                raise RuntimeError(f"compare: the two inspectors decided differently at step {n}")
            positions = [[tuple(v.position) for v in env.unwrapped.road.vehicles] for env in envs.values()]
            if positions[0] != positions[1]:
                raise RuntimeError(f"compare: the two envs left each other's trajectory at step {n}")
    now, then = np.array(own["current"]), np.array(own[commit])
    print(f"wrapper's own time per step ({'guarded' if guarded else 'monitoring'}, {lanes} lane(s), "
          f"{'full throttle' if full else 'random actions'}) over {steps} states after {warmup} warm-up, the same "
          f"decisions: {commit} {1e3 * np.median(then):.3f} ms, this checkout {1e3 * np.median(now):.3f} ms; "
          f"median of the per-state ratios {np.median(now / then):.3f} (speed-up {np.median(then / now):.2f}x), "
          f"of the totals {now.sum() / then.sum():.3f} ({then.sum() / now.sum():.2f}x); {episode - seed + 1} episodes")
    for part in PARTS:  # (nan where a step inspected nothing)
        now, then = np.array(part_times["current"][part]), np.array(part_times[commit][part])
        print(f"  {part}: {commit} {1e3 * np.nanmedian(then):.3f} ms, this checkout {1e3 * np.nanmedian(now):.3f} ms;"
              f" speed-up: median of the per-state ratios {np.nanmedian(then / now):.2f}x, of the totals "
              f"{np.nansum(then) / np.nansum(now):.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("commit", help="the earlier commit to compare with")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--warmup", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--lanes", type=int, default=1, help="lanes per direction")
    parser.add_argument("--guarded", action="store_true", help="the wrappers correct the actions")
    parser.add_argument("--actions", choices=("random", "full"), default="random", help="the CAVs' proposals")
    args = parser.parse_args()
    compare(args.commit, args.steps, args.warmup, args.seed, args.lanes, args.guarded, args.actions == "full")


if __name__ == "__main__":
    main()
