"""Training throughput: agent transitions per wall-clock second of the three algorithms, this checkout against
an earlier commit, side by side in one process.

Usage::

    python benchmarks/training_throughput.py c5deb3e                     # 20k transitions per run, turns of 2k
    python benchmarks/training_throughput.py c5deb3e --transitions 8000 --env sb3_magaddpg/Intersection-CAVOnly-v2

The package of the earlier commit is imported beside the checkout's (``compare_wrapper.import_commit``:
``git archive``, renamed ``sb3_magaddpg_<commit>``). Each algorithm trains once with each version, with
``zoo_configs/stable.py``'s hyperparameters (``learning_starts`` lowered to ``--learning-starts`` so that most of
the run has gradient steps; ``--warmup`` transitions first, not timed: the simulator's compiled kernels),
one env copy, one torch thread, the same seed; MA-GA-DDPG with its game prior and
the safety inspector (``make_vec_env(..., safety=True)``), as ``train_cli.py`` trains it. The six runs take
turns of ``--chunk`` transitions (``learn`` continued, the order of the two versions flipping every turn), so
that both versions see the same machine load. Reported per algorithm: transitions per second of each version,
the speed-up (total, and the quartiles of the per-turn ratios), and where each version's wall time goes:

- gradient: ``train()`` (the gradient steps);
- predict: the policy's actions (``predict``);
- simulator: ``IntersectionParallelEnv.step`` (the highway-env simulation and the observations);
- inspector: the game prior and Algorithm 2 (``SafetyWrapper._inspect``, MA-GA-DDPG only);
- VecEnv: the rest of the VecEnv's ``step`` (SuperSuit layers, padding, monitor, the safety wrapper's own code);
- other: the rest of ``learn`` (SB3's rollout loop, the replay buffer's ``add``, callbacks).

``--n-envs K`` runs this checkout's side with K env copies in its VecEnv (one ``predict`` for all their CAVs,
``train_freq`` divided by K: one gradient step per 32 agent transitions still); the baseline keeps one.

``--learning-seeds N`` checks instead that the learning is unchanged: each algorithm trains ``--transitions`` with
each version for seeds 0..N-1 (one run at a time, no turns; ``--n-envs`` as above), and the success of every
episode is kept (``EpisodeStatsCallback``); reported: each run's success rate over its last quarter of episodes,
and the curve (success rate per fifth of the episodes) averaged over the seeds::

    python benchmarks/training_throughput.py c5deb3e --learning-seeds 3 --transitions 30000 \
        --env sb3_magaddpg/Intersection-CAVOnly-v2 --learning-starts 5000
"""

from __future__ import annotations

import argparse
import importlib
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from types import ModuleType
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.noise import NormalActionNoise

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from compare_wrapper import import_commit

import sb3_magaddpg
from zoo_configs.stable import STABLE

ALGOS = {"MADDPG": ("MADDPG", False), "Attention-MADDPG": ("AttentionMADDPG", False),
         "MA-GA-DDPG": ("MAGADDPG", True)}  # class, safety layer
PARTS = ("gradient", "predict", "simulator", "inspector", "VecEnv", "other")


def describe_checkout() -> str:
    """The checkout's short commit, with ``+changes`` when the package has uncommitted edits."""
    root = pathlib.Path(__file__).resolve().parents[1]
    run = lambda *cmd: subprocess.run(cmd, cwd=root, capture_output=True, text=True).stdout.strip()  # noqa: E731
    dirty = run("git", "status", "--porcelain", "--", "sb3_magaddpg")
    return run("git", "rev-parse", "--short", "HEAD") + ("+changes" if dirty else "")


def layers(obj: Any, depth: int = 0) -> Iterator[Any]:
    """Every layer of a VecEnv stack, down to the simulator (``venv``, SuperSuit's ``vec_envs`` / ``par_env``,
    wrappers' ``env``)."""
    if obj is None or depth > 12:
        return
    yield obj
    for name in ("venv", "par_env", "env"):
        yield from layers(vars(obj).get(name), depth + 1)
    for child in vars(obj).get("vec_envs", []):
        yield from layers(child, depth + 1)


def time_calls(obj: Any, method: str, clock: dict[str, float], part: str) -> None:
    """Add the time spent in ``obj.method`` to ``clock[part]`` (the method replaced on the instance)."""
    inner: Callable[..., Any] = getattr(obj, method)

    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            clock[part] += time.perf_counter() - start

    setattr(obj, method, timed)


def build(package: ModuleType, algo: str, env_id: str, learning_starts: int, seed: int,
          n_envs: int = 1) -> tuple[Any, dict]:
    """One algorithm of ``package`` (``sb3_magaddpg`` or an earlier commit's copy) on its own env, and its clock.

    ``n_envs`` env copies share one VecEnv (one batched ``predict``); ``train_freq`` is divided by it, so that a
    gradient step still comes every 32 agent transitions.
    """
    class_name, safety = ALGOS[algo]
    env_id = env_id.replace("sb3_magaddpg/", f"{package.__name__}/", 1)  # the copy's scenario ids are renamed too
    env = package.make_env.make_vec_env(env_id, n_envs=n_envs, seed=seed, safety=safety)
    kwargs = {k: v for k, v in STABLE.items() if k not in ("policy", "n_timesteps", "n_envs", "noise_type",
                                                            "noise_std")}
    kwargs["learning_starts"] = learning_starts
    kwargs["train_freq"] = STABLE["train_freq"] // n_envs
    noise = NormalActionNoise(np.zeros(1), STABLE["noise_std"] * np.ones(1))
    model = getattr(package.maddpg, class_name)("MlpPolicy", env, action_noise=noise, seed=seed, device="cpu",
                                               **kwargs)
    clock = dict.fromkeys(("wall", "env", *PARTS), 0.0)
    time_calls(model, "train", clock, "gradient")
    time_calls(model, "predict", clock, "predict")
    time_calls(env, "step", clock, "env")
    for layer in layers(env):
        if type(layer).__name__ == "IntersectionParallelEnv":
            time_calls(layer, "step", clock, "simulator")
        if type(layer).__name__ == "SafetyWrapper":
            time_calls(layer, "_inspect", clock, "inspector")
    return model, clock


def shares(clock: dict[str, float]) -> dict[str, float]:
    """Each part's share of the wall time (VecEnv and other are what the timed parts leave)."""
    parts = {part: clock[part] for part in ("gradient", "predict", "simulator", "inspector")}
    parts["VecEnv"] = clock["env"] - clock["simulator"] - clock["inspector"]
    parts["other"] = clock["wall"] - clock["env"] - clock["gradient"] - clock["predict"]
    return {part: value / clock["wall"] for part, value in parts.items()}


def check_learning(versions: dict[str, ModuleType], args: argparse.Namespace) -> None:
    """Train every algorithm with every version and seed; print the final success rates and the curves."""
    from sb3_magaddpg.callbacks import EpisodeStatsCallback

    success: dict[tuple[str, str], list[list[float]]] = {}
    for seed in range(args.learning_seeds):
        for algo in args.algos:
            for version, package in versions.items():
                model, _ = build(package, algo, args.env, args.learning_starts, seed,
                                 args.n_envs if version == "current" else 1)
                stats = EpisodeStatsCallback(n_agents=model.n_agents, window=10**9)
                start = time.perf_counter()
                model.learn(args.transitions, callback=stats)
                model.env.close()
                episodes = list(stats.stats["rollout/success_rate"])
                success.setdefault((algo, version), []).append(episodes)
                print(f"  seed {seed} {algo} {version}: {len(episodes)} episodes, final success "
                      f"{final_rate(episodes):.2f} ({time.perf_counter() - start:.0f} s)", flush=True)
    print("\n| algorithm | version | final success per seed | mean | curve (success per fifth of the episodes) |")
    print("|---|---|---|---:|---|")
    for (algo, version), runs in success.items():
        finals = [final_rate(episodes) for episodes in runs]
        curve = np.mean([[np.mean(part) for part in np.array_split(episodes, 5)] for episodes in runs], axis=0)
        print(f"| {algo} | {version} | {', '.join(f'{f:.2f}' for f in finals)} | {np.mean(finals):.2f} | "
              f"{' / '.join(f'{c:.2f}' for c in curve)} |")


def final_rate(episodes: list[float]) -> float:
    """Success rate over the last quarter of a run's episodes."""
    return float(np.mean(episodes[-max(len(episodes) // 4, 1):]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("baseline", help="the earlier commit to compare with")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v2")
    parser.add_argument("--transitions", type=int, default=20_000, help="agent transitions per run")
    parser.add_argument("--chunk", type=int, default=2_000, help="agent transitions per turn")
    parser.add_argument("--learning-starts", type=int, default=2_000)
    parser.add_argument("--warmup", type=int, default=1_000, help="agent transitions per run before the timed turns")
    parser.add_argument("--algos", nargs="+", choices=list(ALGOS), default=list(ALGOS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learning-seeds", type=int, default=0, help="check the learning on this many seeds")
    parser.add_argument("--n-envs", type=int, default=1, choices=(1, 2, 4, 8),
                        help="env copies of this checkout's runs (the baseline's keep one)")
    args = parser.parse_args(argv)
    if args.transitions <= 0 or args.chunk <= 0:
        parser.error("--transitions and --chunk must be positive")
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        old_envs = import_commit(args.baseline, pathlib.Path(tmp))
        old = importlib.import_module(old_envs.__name__.rsplit(".", 1)[0])
        for package in (old, sb3_magaddpg):
            for module in ("maddpg", "make_env"):
                importlib.import_module(f"{package.__name__}.{module}")
        versions = {args.baseline: old, "current": sb3_magaddpg}
        if args.learning_seeds > 0:
            print(f"checkout {describe_checkout()} against {args.baseline}  env {args.env}  {args.transitions} "
                  f"transitions per run, learning_starts {args.learning_starts}, current with {args.n_envs} env "
                  "copies", flush=True)
            check_learning(versions, args)
            return
        runs = {(algo, version): build(package, algo, args.env, args.learning_starts, args.seed,
                                       args.n_envs if version == "current" else 1)
                for algo in args.algos for version, package in versions.items()}
        for model, clock in runs.values():  # compiled kernels, caches: not timed
            model.learn(args.warmup, reset_num_timesteps=False)
            clock.update(dict.fromkeys(clock, 0.0))
        turns: dict[tuple[str, str], list[float]] = {key: [] for key in runs}
        print(f"checkout {describe_checkout()} against {args.baseline}  env {args.env}  {args.transitions} "
              f"transitions per run after {args.warmup} of warm-up, turns of {args.chunk}, learning_starts "
              f"{args.learning_starts}, current with {args.n_envs} env copies", flush=True)
        done, turn = 0, 0
        while done < args.transitions:
            chunk = min(args.chunk, args.transitions - done)
            for algo in args.algos:
                order = list(versions) if turn % 2 == 0 else list(versions)[::-1]
                for version in order:
                    model, clock = runs[(algo, version)]
                    start = time.perf_counter()
                    model.learn(chunk, reset_num_timesteps=False)
                    turns[(algo, version)].append(time.perf_counter() - start)
                    clock["wall"] += turns[(algo, version)][-1]
            done += chunk
            turn += 1
            print(f"  {done} transitions per run", flush=True)
        for model, _ in runs.values():
            model.env.close()
    print(f"\n| algorithm | {args.baseline} [transitions/s] | current [transitions/s] | speed-up (quartiles over "
          f"turns) | {args.baseline}: " + " / ".join(PARTS) + " | current: " + " / ".join(PARTS) + " |")
    print("|---|---:|---:|---:|---|---|")
    for algo in args.algos:
        (_, old_clock), (_, new_clock) = runs[(algo, args.baseline)], runs[(algo, "current")]
        ratios = sorted(o / n for o, n in zip(turns[(algo, args.baseline)], turns[(algo, "current")], strict=True))
        low, high = ratios[len(ratios) // 4], ratios[(3 * len(ratios)) // 4]
        split = [" / ".join(f"{100 * s[part]:.0f}" for part in PARTS) for s in (shares(old_clock), shares(new_clock))]
        print(f"| {algo} | {args.transitions / old_clock['wall']:.0f} | {args.transitions / new_clock['wall']:.0f} | "
              f"{old_clock['wall'] / new_clock['wall']:.2f} ({low:.2f}-{high:.2f}) | {split[0]} | {split[1]} |")
    print("\nshares in % of each run's wall time")


if __name__ == "__main__":
    main()
