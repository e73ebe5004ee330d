"""A random-policy rollout of a scenario that prints its statistics (``python -m sb3_magaddpg.demo``)."""

from __future__ import annotations

import argparse

import numpy as np
from tqdm import tqdm

from sb3_magaddpg.envs import SCENARIOS, make_parallel_env, scenario_config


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
    """Command line: ``python -m sb3_magaddpg.demo [--env ID] [--episodes N] [--seed S]``."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v0", choices=list(SCENARIOS))
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=10_000)
    args = parser.parse_args(argv)
    for key, value in random_rollout(args.env, args.episodes, args.seed).items():
        print(f"{key:28s} {value:.3f}" if isinstance(value, float) else f"{key:28s} {value}")


if __name__ == "__main__":
    main()
