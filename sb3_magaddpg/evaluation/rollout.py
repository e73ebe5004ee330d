"""Evaluation episodes: run a policy on fixed scenario seeds and record everything needed for the metrics.

Scenario ``k`` of an evaluation uses the env seed ``seed + k``, from :data:`EVALUATION_SEED` by default.
Training never resets with a seed that high: ``train_cli.py`` refuses a training ``--seed`` above
:data:`MAX_TRAINING_SEED` (and draws one below it when none is given); the training-time evaluation
copies use ``seed + 1_000_000``. So the default evaluation scenarios are unseen.

Trajectories are recorded at the simulation frequency (every frame, 10 Hz by default), not only at the
decisions (2 Hz): :func:`every_frame` reads the state after each simulation frame. A CAV that arrives leaves
the road at the end of its arrival step; its row of that step (``arrived`` True) is written from the CAV
itself, so success can be recomputed from ``trajectories.csv``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from sb3_magaddpg.envs import scenario_config
from sb3_magaddpg.make_env import make_parallel_env

EVALUATION_SEED = 10_000_000  # first evaluation scenario
MAX_TRAINING_SEED = 1_000_000  # training seeds stay below; their eval copies below 2_000_000

TRAJECTORY_COLUMNS = ("episode", "frame", "time_s", "vehicle_id", "is_cav", "x", "y", "vx", "vy", "heading",
                      "crashed", "arrived")

Policy = Callable[[dict[str, np.ndarray], Any], dict[str, np.ndarray]]


@dataclass
class EpisodeRecord:
    """One evaluation episode: outcome per CAV and every vehicle's trajectory.

    ``rows`` hold one tuple of :data:`TRAJECTORY_COLUMNS` per vehicle and simulation frame (frame 0 is the
    reset); ``pets`` caches :func:`sb3_magaddpg.evaluation.metrics.episode_pets` once computed.
    """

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
    prior_decisions: dict[str, int] = field(default_factory=dict)  # prior the inspector used -> CAV decisions
    rows: list[tuple] = field(default_factory=list)  # TRAJECTORY_COLUMNS
    pets: list[tuple[int, int, bool, float]] | None = None


@contextmanager
def every_frame(joint: Any, callback: Callable[[], None]) -> Iterator[None]:
    """Call ``callback()`` after every simulation frame of ``joint.step`` but the last one of each decision.

    highway-env's ``_simulate`` calls the env's ``_automatic_rendering()`` after each of those frames (its hook
    for drawing the frames between two decisions, which its video recorder uses); inside this block the hook is
    ``callback`` instead. The last frame of a decision is the state ``step`` returns.

    :param joint: the highway-env env (``env.unwrapped`` of the parallel env)
    :param callback: called with no argument; ``joint.steps`` is the frame count since the reset
    """
    joint._automatic_rendering = callback
    try:
        yield
    finally:
        del joint._automatic_rendering


def frame_time(joint: Any) -> float:
    """The simulated time [s] of the current frame: frames since the reset over the simulation frequency."""
    return round(joint.steps / joint.config["simulation_frequency"], 6)


def _vehicle_row(episode: int, frame: int, time_s: float, v: Any) -> tuple:
    """A row of :data:`TRAJECTORY_COLUMNS`; positions and velocities to the mm (mm/s), headings to 1e-4 rad."""
    return (episode, frame, time_s, v.vehicle_id, bool(v.is_cav), round(float(v.position[0]), 3),
            round(float(v.position[1]), 3), round(float(v.velocity[0]), 3), round(float(v.velocity[1]), 3),
            round(float(v.heading), 4), bool(v.crashed), bool(getattr(v, "arrived", False)))


def _record_vehicles(record: EpisodeRecord, joint: Any, arrived: tuple[Any, ...] = ()) -> None:
    """Rows of the current frame: the vehicles on the road, and ``arrived`` CAVs taken off it on this frame."""
    frame, time_s = int(joint.steps), frame_time(joint)
    for v in (*joint.road.vehicles, *(cav for cav in arrived if cav not in joint.road.vehicles)):
        record.rows.append(_vehicle_row(record.episode, frame, time_s, v))


def _crash_partner(env: Any, cav: Any) -> bool | None:
    """Whether the nearest other crashed vehicle is a CAV (None if there is none)."""
    others = [v for v in env.road.vehicles if v is not cav and v.crashed]
    if not others:
        return None
    nearest = min(others, key=lambda v: float(np.linalg.norm(v.position - cav.position)))
    return bool(nearest.is_cav)


def run_episode(policy: Policy, env: Any, episode: int, seed: int) -> EpisodeRecord:
    """One episode of ``policy`` on the parallel env ``env`` reset with ``seed``, every frame recorded."""
    obs, _ = env.reset(seed=seed)
    joint = env.unwrapped
    record = EpisodeRecord(episode=episode, seed=seed)
    _record_vehicles(record, joint)
    a_max = joint.config["cav_max_acceleration"]
    with every_frame(joint, lambda: _record_vehicles(record, joint)):
        while env.agents:
            actions = policy(obs, env)
            obs, _, terms, truncs, infos = env.step(actions)
            arrived = []
            for agent, info in infos.items():
                cav = joint.controlled_vehicles[int(agent.split("_")[1])]
                record.cav_speeds.append(float(info["speed"]))
                record.cav_accelerations.append(float(info["executed_action"][0]) * a_max)
                safety = info.get("safety", {})
                record.corrections += bool(safety.get("corrected"))
                if "prior" in safety:
                    record.prior_decisions[safety["prior"]] = record.prior_decisions.get(safety["prior"], 0) + 1
                if terms[agent] or truncs[agent]:
                    record.crashed[cav.vehicle_id] = bool(info["crashed"])
                    if info["crashed"]:
                        record.crash_partner_is_cav[cav.vehicle_id] = _crash_partner(joint, cav)
                    if info["arrived"]:
                        record.arrival_time_s[cav.vehicle_id] = float(joint.time)
                        arrived.append(cav)
                    if "success" in info:
                        record.success = bool(info["success"])
            _record_vehicles(record, joint, tuple(arrived))
    record.duration_s = float(joint.time)
    return record


def run_evaluation(policy: Policy, env_id: str, episodes: int = 100, seed: int = EVALUATION_SEED,
                   safety: bool = False, progress: bool = True,
                   attention_source: Callable[[np.ndarray], np.ndarray] | None = None,
                   on_episode: Callable[[EpisodeRecord], None] | None = None,
                   **config: Any) -> list[EpisodeRecord]:
    """Run ``episodes`` episodes of ``policy`` on scenario seeds ``seed, seed + 1, ...``.

    :param safety: behind the game prior and safety inspector (``make_parallel_env(..., safety=True)``)
    :param attention_source: with ``safety``, the policy's attention (e.g. ``model.attention_weights``) for
        the game prior; without it the inspector ranks the CAVs with the stand-in prior
    :param on_episode: called with each episode's record as soon as it finishes (e.g. to write it)
    :param config: env config overrides on top of the scenario's
    :return: the records of the finished episodes
    """
    env = make_parallel_env(**{**scenario_config(env_id), **config}, safety=safety)
    if safety and attention_source is not None:
        from sb3_magaddpg.safety.wrapper import attach_attention_source

        attach_attention_source(env, attention_source)
    records = []
    try:
        for k in tqdm(range(episodes), desc=f"evaluating on {env_id}", unit="episode", disable=not progress):
            records.append(run_episode(policy, env, k, seed + k))
            if on_episode is not None:
                on_episode(records[-1])
    finally:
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


def full_throttle_policy() -> Policy:
    """Every CAV proposes +1 (full acceleration) at every decision.

    Run behind the inspector (``train_cli.py evaluate --policy full --safety``) it measures what the inspector
    alone lets through: every slowing down is its correction, none a policy's choice. The reference a trained
    policy behind the same inspector has to beat.
    """

    def act(obs: dict[str, np.ndarray], env: Any) -> dict[str, np.ndarray]:
        return {a: np.ones(1, dtype=np.float32) for a in obs}

    return act


def random_policy(seed: int = 0) -> Policy:
    """Uniform random actions (a reference and a smoke test)."""
    rng = np.random.default_rng(seed)

    def act(obs: dict[str, np.ndarray], env: Any) -> dict[str, np.ndarray]:
        return {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in obs}

    return act
