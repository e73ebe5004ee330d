"""Training from the command line on rl-zoo3's machinery, with our algorithms, envs and configs.

``python train_cli.py --algo magaddpg --env sb3_magaddpg/Intersection-CAVOnly-v1 [rl-zoo3 flags]``

What differs from plain ``python -m rl_zoo3.train``:

- ``maddpg``, ``attention_maddpg`` and ``magaddpg`` are added to ``rl_zoo3.ALGOS``;
- :class:`MultiAgentExperimentManager` builds envs with :func:`sb3_magaddpg.make_vec_env` (one VecEnv
  slot per CAV; ``n_envs`` in a config counts env copies), reads ``zoo_configs/<algo>.py`` by default
  (Python modules: our policy classes do not resolve in rl-zoo3's YAML ``eval``), shows a progress bar with
  ETA unless ``--no-progress``, logs :class:`~sb3_magaddpg.callbacks.EpisodeStatsCallback` to TensorBoard,
  and on Ctrl-C saves the model *and* the replay buffer;
- ``magaddpg`` trains on ``make_vec_env(..., safety=True)``: the game prior and safety inspector act on every
  step and the model hands them its live attention (``--env-kwargs safety:False`` is the ablation without);
- ``--eval-freq`` and ``--save-freq`` count agent transitions like ``n_timesteps`` (rl-zoo3 divides them
  by the number of VecEnv slots, not env copies).
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Any

import numpy as np
import rl_zoo3
import rl_zoo3.exp_manager
import rl_zoo3.train
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_magaddpg.callbacks import EpisodeStatsCallback
from sb3_magaddpg.envs import AGENTS, SCENARIOS
from sb3_magaddpg.maddpg import MADDPG, MAGADDPG, AttentionMADDPG
from sb3_magaddpg.make_env import make_vec_env

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {
    "maddpg": MADDPG,
    "attention_maddpg": AttentionMADDPG,
    "magaddpg": MAGADDPG,
}
CONFIG_DIR = Path(__file__).resolve().parent.parent / "zoo_configs"
EVAL_SEED_OFFSET = 1_000_000  # evaluation env copies never share a seed with training copies


def register_algorithms() -> None:
    """Add our algorithms to rl-zoo3's ``ALGOS`` (one dict, shared by ``rl_zoo3.train`` and ``exp_manager``)."""
    for module in (rl_zoo3, rl_zoo3.train, rl_zoo3.exp_manager):
        module.ALGOS.update(ALGORITHMS)  # type: ignore[attr-defined]


class MultiAgentExperimentManager(ExperimentManager):
    """rl-zoo3's experiment manager for our multi-agent intersection VecEnvs (see the module docstring)."""

    def __init__(self, args: Any, algo: str, env_id: str, *pos: Any, **kwargs: Any) -> None:
        if algo in ALGORITHMS and kwargs.get("config") is None:
            kwargs["config"] = str(CONFIG_DIR / f"{algo}.py")
        super().__init__(args, algo, env_id, *pos, **kwargs)
        self.n_agents = len(AGENTS) if env_id in SCENARIOS else 1
        self.interrupted = False

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """``n_envs`` copies of the scenario (``n_envs * n_agents`` slots); eval copies use other seeds."""
        if self.env_name.gym_id not in SCENARIOS:
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        env_kwargs = dict((self.eval_env_kwargs if eval_env else self.env_kwargs) or {})
        if self.algo == "magaddpg" and not eval_env:
            env_kwargs.setdefault("safety", True)  # Algorithm 3: the inspector acts during training
        seed = self.seed + EVAL_SEED_OFFSET if eval_env else self.seed
        return make_vec_env(self.env_name.gym_id, n_envs=n_envs, seed=seed, **env_kwargs)

    def create_callbacks(self) -> None:
        # rl-zoo3 divides the frequencies by n_envs (copies); our VecEnv steps n_envs * n_agents slots
        n_envs, self.n_envs = self.n_envs, self.n_envs * self.n_agents
        try:
            super().create_callbacks()
        finally:
            self.n_envs = n_envs
        if self.algo in ALGORITHMS:
            self.callbacks.append(EpisodeStatsCallback(n_agents=self.n_agents))

    def learn(self, model: BaseAlgorithm) -> None:
        """Train; rl-zoo3 swallows Ctrl-C, so a short run is detected from the step count."""
        super().learn(model)
        self.interrupted = model.num_timesteps < self.n_timesteps

    def save_trained_model(self, model: BaseAlgorithm) -> None:
        if self.interrupted and hasattr(model, "save_replay_buffer"):
            print(f"Interrupted at {model.num_timesteps} steps: saving the model and the replay buffer")
            self.save_replay_buffer = True
        super().save_trained_model(model)


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _interrupt_on_signals() -> None:
    """Ctrl-C and ``kill`` (SIGTERM) both stop training the way Ctrl-C does: model and buffer are saved.

    A background job (``cmd &`` in a script) starts with SIGINT ignored; it is restored here.
    """
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _raise_interrupt)


def _check_training_seed(args: list[str]) -> None:
    """Keep training seeds below ``MAX_TRAINING_SEED`` so evaluation scenarios stay unseen (draw one if absent)."""
    from sb3_magaddpg.evaluation.rollout import MAX_TRAINING_SEED

    if "--seed" not in args:
        args += ["--seed", str(int(np.random.default_rng().integers(MAX_TRAINING_SEED)))]
        return
    value = args[args.index("--seed") + 1] if args.index("--seed") + 1 < len(args) else ""
    if not value.lstrip("-").isdigit() or not 0 <= int(value) < MAX_TRAINING_SEED:
        raise ValueError(f"--seed must be an integer in [0, {MAX_TRAINING_SEED}) (higher seeds are kept for "
                         f"evaluation scenarios), got {value!r}")


def train(argv: list[str] | None = None) -> None:
    """Run rl-zoo3's ``train`` with our algorithms, env factory and configs.

    :param argv: the command-line arguments (``sys.argv[1:]`` when ``None``); ``--no-progress`` turns the
        progress bar off, rl-zoo3's flags pass through
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if "--no-progress" in args:
        args.remove("--no-progress")
    elif "-P" not in args and "--progress" not in args:
        args.append("--progress")
    _check_training_seed(args)
    _interrupt_on_signals()
    register_algorithms()
    rl_zoo3.train.ExperimentManager = MultiAgentExperimentManager  # type: ignore[misc]
    saved_argv = sys.argv
    sys.argv = [saved_argv[0], *args]
    try:
        rl_zoo3.train.train()
    finally:
        sys.argv = saved_argv
