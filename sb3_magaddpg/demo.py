"""``python train_cli.py demo``: the main job in miniature: train a default MA-GA-DDPG run, then evaluate it.

The run uses ``zoo_configs/stable.py`` (the settings that train, docs/algorithms.md) with the inspector on; the
evaluation (``train_cli.py evaluate``) runs the model as MA-GA-DDPG, with its game prior and inspector.

``--random`` instead prints the statistics of a random-policy rollout of the scenario.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sb3_magaddpg.envs import SCENARIOS, scenario_config
from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.zoo import CONFIG_DIR

STABLE_CONFIG = CONFIG_DIR / "stable.py"  # the source tree's zoo_configs/, or the installed copy


def random_rollout(env_id: str, episodes: int, seed: int) -> dict[str, float]:
    """Run ``episodes`` episodes with uniformly random actions; return success/collision/arrival rates."""
    env = make_parallel_env(**scenario_config(env_id))
    rng = np.random.default_rng(seed)
    success = crashed = arrived = steps = vehicles = 0
    for episode in tqdm(range(episodes), desc=f"random policy on {env_id}", unit="episode"):
        env.reset(seed=seed + episode)
        outcome: dict[str, dict] = {}
        while env.agents:
            actions = {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents}
            _, _, terms, truncs, infos = env.step(actions)
            steps += 1
            vehicles += len(env.unwrapped.road.vehicles)
            for agent, info in infos.items():
                if terms[agent] or truncs[agent]:
                    outcome[agent] = info
        success += all(info.get("success", False) for info in outcome.values())
        crashed += sum(info["crashed"] for info in outcome.values())
        arrived += sum(info["arrived"] for info in outcome.values())
    return {"episodes": episodes, "success_rate": success / episodes, "cav_collision_rate": crashed / (4 * episodes),
            "cav_arrival_rate": arrived / (4 * episodes), "mean_vehicles_on_road": vehicles / max(steps, 1),
            "mean_decisions_per_episode": steps / episodes}


def main(argv: list[str] | None = None) -> None:
    """Command line: ``demo [--env ID] [--timesteps N] [--episodes N] [--seed S] [--out DIR] [--random]``."""
    parser = argparse.ArgumentParser(prog="train_cli.py demo", description=__doc__)
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-CAVOnly-v2", choices=list(SCENARIOS))
    parser.add_argument("--timesteps", type=int, default=40_000, help="agent transitions to train for")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes (unseen seeds)")
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--out", default="runs/demo", help="run directory")
    parser.add_argument("--random", action="store_true", help="only a random-policy rollout of the scenario")
    args = parser.parse_args(argv)
    if args.random:
        for key, value in random_rollout(args.env, args.episodes, 10_000).items():
            print(f"{key:28s} {value:.3f}" if isinstance(value, float) else f"{key:28s} {value}")
        return
    from sb3_magaddpg.evaluation.cli import evaluate
    from sb3_magaddpg.zoo import train

    out = Path(args.out)
    train(["--algo", "magaddpg", "--env", args.env, "-n", str(args.timesteps), "--seed", str(args.seed),
           "-f", str(out), "--eval-freq", "-1", "--num-threads", "1", "--conf-file", str(STABLE_CONFIG)])
    runs = sorted((out / "magaddpg").glob(f"{args.env.replace('/', '-')}_*"), key=lambda p: p.stat().st_mtime)
    model = runs[-1] / f"{args.env.replace('/', '-')}.zip"
    # the archive loads as MAGADDPG and is evaluated with its game prior and inspector (the method)
    evaluate(["--model", str(model), "--env", args.env, "--episodes", str(args.episodes),
              "--out", str(runs[-1] / "evaluation")])
    print(f"model: {model}\nevaluation: {runs[-1] / 'evaluation'}")


if __name__ == "__main__":
    main()
