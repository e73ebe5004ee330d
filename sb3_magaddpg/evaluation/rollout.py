"""Evaluation episodes: run a policy on fixed scenario seeds and record everything needed for the metrics.

Scenario ``k`` of an evaluation uses the env seed ``seed + k``, from :data:`EVALUATION_SEED` by default.
Training never resets with a seed that high: ``train_cli.py`` refuses a training ``--seed`` above
:data:`MAX_TRAINING_SEED` (and draws one below it when none is given); the training-time evaluation
copies use ``seed + 1_000_000``. So the default evaluation scenarios are unseen.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from sb3_magaddpg.envs import scenario_config
from sb3_magaddpg.make_env import make_parallel_env

EVALUATION_SEED = 10_000_000  # first evaluation scenario
MAX_TRAINING_SEED = 1_000_000  # training seeds stay below; their eval copies below 2_000_000

TRAJECTORY_COLUMNS = ("episode", "step", "time_s", "vehicle_id", "is_cav", "x", "y", "vx", "vy", "heading",
                      "crashed", "arrived")

Policy = Callable[[dict[str, np.ndarray], Any], dict[str, np.ndarray]]


@dataclass
class EpisodeRecord:
    """One evaluation episode: outcome per CAV and every vehicle's trajectory."""

    episode: int
    seed: int
    success: bool = False
    duration_s: float = 0.0
    crashed: dict[int, bool] = field(default_factory=dict)  # CAV id -> crashed
    crash_partner_is_cav: dict[int, bool | None] = field(default_factory=dict)
    arrival_time_s: dict[int, float] = field(default_factory=dict)
    cav_speeds: list[float] = field(default_factory=list)
    cav_accelerations: list[float] = field(default_factory=list)
    corrections: int = 0
    rows: list[tuple] = field(default_factory=list)  # TRAJECTORY_COLUMNS


def _record_vehicles(record: EpisodeRecord, env: Any, step: int) -> None:
    for v in env.road.vehicles:
        record.rows.append((record.episode, step, round(env.time, 6), v.vehicle_id, bool(v.is_cav),
                            float(v.position[0]), float(v.position[1]), float(v.velocity[0]), float(v.velocity[1]),
                            float(v.heading), bool(v.crashed), bool(getattr(v, "arrived", False))))


def _crash_partner(env: Any, cav: Any) -> bool | None:
    """Whether the nearest other crashed vehicle is a CAV (None if there is none)."""
    others = [v for v in env.road.vehicles if v is not cav and v.crashed]
    if not others:
        return None
    nearest = min(others, key=lambda v: float(np.linalg.norm(v.position - cav.position)))
    return bool(nearest.is_cav)


def run_episode(policy: Policy, env: Any, episode: int, seed: int) -> EpisodeRecord:
    """One episode of ``policy`` on the parallel env ``env`` reset with ``seed``."""
    obs, _ = env.reset(seed=seed)
    joint = env.unwrapped
    record = EpisodeRecord(episode=episode, seed=seed)
    _record_vehicles(record, joint, 0)
    step = 0
    while env.agents:
        actions = policy(obs, env)
        obs, _, terms, truncs, infos = env.step(actions)
        step += 1
        _record_vehicles(record, joint, step)
        for agent, info in infos.items():
            cav = joint.controlled_vehicles[int(agent.split("_")[1])]
            a_max = joint.config["cav_max_acceleration"]
            record.cav_speeds.append(float(info["speed"]))
            record.cav_accelerations.append(float(info["executed_action"][0]) * a_max)
            if info.get("safety", {}).get("corrected"):
                record.corrections += 1
            if terms[agent] or truncs[agent]:
                record.crashed[cav.vehicle_id] = bool(info["crashed"])
                if info["crashed"]:
                    record.crash_partner_is_cav[cav.vehicle_id] = _crash_partner(joint, cav)
                if info["arrived"]:
                    record.arrival_time_s[cav.vehicle_id] = float(joint.time)
                if "success" in info:
                    record.success = bool(info["success"])
    record.duration_s = float(joint.time)
    return record


def run_evaluation(policy: Policy, env_id: str, episodes: int = 100, seed: int = EVALUATION_SEED,
                   safety: bool = False, progress: bool = True,
                   attention_source: Callable[[np.ndarray], np.ndarray] | None = None,
                   **config: Any) -> list[EpisodeRecord]:
    """Run ``episodes`` episodes of ``policy`` on scenario seeds ``seed, seed + 1, ...``.

    :param attention_source: with ``safety``, the policy's attention (e.g. ``model.attention_weights``) for
        the game prior; without it the inspector ranks the CAVs with the stand-in prior
    """
    env = make_parallel_env(**{**scenario_config(env_id), **config}, safety=safety)
    if safety and attention_source is not None:
        from sb3_magaddpg.safety.wrapper import attach_attention_source

        attach_attention_source(env, attention_source)
    records = []
    for k in tqdm(range(episodes), desc=f"evaluating on {env_id}", unit="episode", disable=not progress):
        records.append(run_episode(policy, env, k, seed + k))
    env.close()
    return records


def model_policy(model: Any, deterministic: bool = True) -> Policy:
    """A :data:`Policy` from an SB3 model shared by all CAVs (one batched forward pass per step)."""

    def act(obs: dict[str, np.ndarray], env: Any) -> dict[str, np.ndarray]:
        agents = list(obs)
        batch = np.stack([obs[a] for a in agents])
        actions, _ = model.predict(batch, deterministic=deterministic)
        return {a: np.asarray(actions[k], dtype=np.float32).reshape(1) for k, a in enumerate(agents)}

    return act


def random_policy(seed: int = 0) -> Policy:
    """Uniform random actions (a reference and a smoke test)."""
    rng = np.random.default_rng(seed)

    def act(obs: dict[str, np.ndarray], env: Any) -> dict[str, np.ndarray]:
        return {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in obs}

    return act
