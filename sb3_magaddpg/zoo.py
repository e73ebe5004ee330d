"""Training from the command line on rl-zoo3's machinery, with our algorithms, envs and configs.

``python train_cli.py --algo magaddpg --env sb3_magaddpg/Intersection-CAVOnly-v2 [rl-zoo3 flags]``

What differs from plain ``python -m rl_zoo3.train``:

- ``maddpg``, ``attention_maddpg`` and ``magaddpg`` are added to ``rl_zoo3.ALGOS``;
- :class:`MultiAgentExperimentManager` builds envs with :func:`sb3_magaddpg.make_vec_env` (one VecEnv
  slot per CAV; ``n_envs`` in a config counts env copies), reads ``zoo_configs/<algo>.py`` by default
  (Python modules: our policy classes do not resolve in rl-zoo3's YAML ``eval``), shows a progress bar with
  ETA unless ``--no-progress``, logs :class:`~sb3_magaddpg.callbacks.EpisodeStatsCallback` to TensorBoard,
  and on Ctrl-C or SIGTERM saves the model *and* the replay buffer (atomically: a second Ctrl-C during the save
  leaves the previous files or none, never a truncated one), then exits with 130 (SIGINT) or 143 (SIGTERM);
- ``-i model.zip`` continues the model's ``num_timesteps`` (``learning_starts`` does not apply again; ``-n``
  counts the steps added) and loads the ``replay_buffer.pkl`` beside it;
- the command line is checked first, one-line errors naming the bad value: ``-n`` must be positive, ``-i`` an
  existing model of ``--algo``, ``--seed`` below the evaluation seeds; ``--algo`` defaults to ``magaddpg``
  and, for our algorithms, ``--env`` to :data:`DEFAULT_ENV`; ``--conf-file stable`` (or any name of
  :data:`CONFIG_DIR`) finds the installed configs from any folder;
- ``-optimize`` samples :mod:`sb3_magaddpg.hyperparams_opt`'s spaces;
- ``magaddpg`` trains and is evaluated (``--eval-freq``) on ``make_vec_env(..., safety=True)``: the game prior
  and safety inspector act on every step and the model hands them its live attention (the evaluation env's by
  :class:`~sb3_magaddpg.callbacks.AttentionSourceCallback`; ``--env-kwargs safety:False`` is the ablation without);
- ``--eval-freq`` and ``--save-freq`` count agent transitions like ``n_timesteps`` (rl-zoo3 divides them
  by the number of VecEnv slots, not env copies).
"""

from __future__ import annotations

import functools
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
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_magaddpg.callbacks import AttentionSourceCallback, EpisodeStatsCallback
from sb3_magaddpg.envs import AGENTS, SCENARIOS
from sb3_magaddpg.hyperparams_opt import register_samplers
from sb3_magaddpg.maddpg import MADDPG, MAGADDPG, AttentionMADDPG
from sb3_magaddpg.maddpg.archive import saved_algorithm
from sb3_magaddpg.make_env import make_vec_env

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {
    "maddpg": MADDPG,
    "attention_maddpg": AttentionMADDPG,
    "magaddpg": MAGADDPG,
}
DEFAULT_ALGO = "magaddpg"
DEFAULT_ENV = "sb3_magaddpg/Intersection-Heterogeneous-v2"


def _config_dir() -> Path:
    """``zoo_configs/`` of the source tree, else the copy installed in the package (``pip install .``)."""
    source = Path(__file__).resolve().parent.parent / "zoo_configs"
    return source if (source / "stable.py").is_file() else Path(__file__).resolve().parent / "zoo_configs"


CONFIG_DIR = _config_dir()
EVAL_SEED_OFFSET = 1_000_000  # evaluation env copies never share a seed with training copies


def register_algorithms() -> None:
    """Add our algorithms to rl-zoo3's ``ALGOS`` (one dict, shared by ``rl_zoo3.train`` and ``exp_manager``)
    and their Optuna samplers to its ``HYPERPARAMS_SAMPLER`` (``-optimize``)."""
    for module in (rl_zoo3, rl_zoo3.train, rl_zoo3.exp_manager):
        module.ALGOS.update(ALGORITHMS)  # type: ignore[attr-defined]
    register_samplers()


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
        if self.algo == "magaddpg":  # Algorithm 3: the prior and inspector act in training and in its evaluation
            env_kwargs.setdefault("safety", True)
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
        if self.algo == "magaddpg":  # the eval env (--eval-freq) gets the live attention for its prior
            self.callbacks.append(AttentionSourceCallback([c for c in self.callbacks if isinstance(c, EvalCallback)]))

    def _load_pretrained_agent(self, hyperparams: dict[str, Any], env: VecEnv) -> BaseAlgorithm:
        model = super()._load_pretrained_agent(hyperparams, env)
        print(f"Resuming at {model.num_timesteps} steps")
        return model

    def learn(self, model: BaseAlgorithm) -> None:
        """Train; a resumed model (``-i``) continues its step count (``reset_num_timesteps=False``)."""
        if self.continue_training and self.algo in ALGORITHMS:  # rl-zoo3 calls model.learn(n_timesteps, ...)
            model.learn = functools.partial(model.learn, reset_num_timesteps=False)  # type: ignore[method-assign]
        try:
            super().learn(model)
        finally:
            vars(model).pop("learn", None)
        self.interrupted = INTERRUPT.signum is not None

    def save_trained_model(self, model: BaseAlgorithm) -> None:
        """rl-zoo3's save; after an interrupt the replay buffer too. Our models write both atomically."""
        if self.interrupted and hasattr(model, "save_replay_buffer"):
            print(f"Interrupted at {model.num_timesteps} steps: saving the model and the replay buffer")
            self.save_replay_buffer = True
        try:
            super().save_trained_model(model)
        except KeyboardInterrupt:
            INTERRUPT.signum = INTERRUPT.signum or signal.SIGINT
            written = [p.name for p in (Path(f"{self.save_path}/{self.env_name}.zip"),
                                        Path(self.save_path) / "replay_buffer.pkl") if p.is_file()]
            print(f"Interrupted again while saving: written {written or 'nothing'}; what was being written is left "
                  "out, no file is truncated", file=sys.stderr)

    def objective(self, trial: Any) -> float:
        """rl-zoo3's Optuna trial; its evaluation frequency is counted in agent transitions (``n_agents`` slots)."""
        n_evaluations = self.n_evaluations
        self.n_evaluations = n_evaluations * self.n_agents
        try:
            return super().objective(trial)
        finally:
            self.n_evaluations = n_evaluations


class _Interrupt:
    """The first signal that stopped training (``signum``), for the exit status."""

    signum: int | None = None

    def handler(self, signum: int, frame: Any) -> None:
        """Record the signal and stop the way Ctrl-C does (rl-zoo3 catches ``KeyboardInterrupt`` and saves)."""
        self.signum = self.signum or signum
        raise KeyboardInterrupt(f"signal {signum}")


INTERRUPT = _Interrupt()


def _interrupt_on_signals() -> None:
    """Ctrl-C and ``kill`` (SIGTERM) both stop training the way Ctrl-C does: model and buffer are saved.

    A background job (``cmd &`` in a script) starts with SIGINT ignored; it is restored here.
    """
    INTERRUPT.signum = None
    signal.signal(signal.SIGINT, INTERRUPT.handler)
    signal.signal(signal.SIGTERM, INTERRUPT.handler)


def _split_equals(args: list[str]) -> list[str]:
    """``--option=value`` as two words, as argparse reads it."""
    out: list[str] = []
    for word in args:
        out.extend(word.split("=", 1) if word.startswith("--") and "=" in word else [word])
    return out


def _value_index(args: list[str], *names: str) -> int | None:
    """Index of the value of the last of ``names`` in ``args`` (``None`` when absent)."""
    found = [i for i, word in enumerate(args) if word in names]
    if not found:
        return None
    if found[-1] + 1 >= len(args):
        raise ValueError(f"{args[found[-1]]} needs a value")
    return found[-1] + 1


def _check_training_seed(args: list[str]) -> None:
    """Keep training seeds below ``MAX_TRAINING_SEED`` so evaluation scenarios stay unseen (draw one if absent)."""
    from sb3_magaddpg.evaluation.rollout import MAX_TRAINING_SEED

    index = _value_index(args, "--seed")
    if index is None:
        args += ["--seed", str(int(np.random.default_rng().integers(MAX_TRAINING_SEED)))]
        return
    value = args[index]
    if not value.lstrip("-").isdigit() or not 0 <= int(value) < MAX_TRAINING_SEED:
        raise ValueError(f"--seed must be an integer in [0, {MAX_TRAINING_SEED}) (higher seeds are kept for "
                         f"evaluation scenarios), got {value!r}")


def _check_timesteps(args: list[str]) -> None:
    """``-n`` must be a positive count (rl-zoo3 silently trains the config's budget for 0 or less)."""
    index = _value_index(args, "-n", "--n-timesteps")
    if index is None:
        return
    value = args[index]
    if not value.lstrip("-").isdigit() or int(value) < 1:
        raise ValueError(f"-n/--n-timesteps must be a positive number of agent transitions, got {value!r}")


def _check_trained_agent(args: list[str], algo: str) -> None:
    """``-i`` must be an existing ``.zip`` model saved by the algorithm ``--algo`` names."""
    index = _value_index(args, "-i", "--trained-agent")
    if index is None or not args[index]:
        return
    path = Path(args[index])
    if path.suffix != ".zip":
        raise ValueError(f"-i/--trained-agent must be a model .zip file, got {str(path)!r}")
    if not path.is_file():
        raise ValueError(f"-i/--trained-agent: model file not found: {str(path)!r}")
    if algo not in ALGORITHMS:
        return
    saved, policy = saved_algorithm(path)
    if saved is None:
        raise ValueError(f"-i/--trained-agent {str(path)!r} is not a model of sb3-magaddpg's algorithms (its policy "
                         f"is {policy or 'unknown'}); --algo {algo} cannot continue it")
    if saved != ALGORITHMS[algo].__name__:
        name = next(key for key, cls in ALGORITHMS.items() if cls.__name__ == saved)
        raise ValueError(f"-i/--trained-agent {str(path)!r} holds a {saved} model, not --algo {algo}: "
                         f"continue it with --algo {name}")


def _resolve_config(args: list[str]) -> None:
    """``--conf-file NAME``: a file that exists as given, else the config of that name in :data:`CONFIG_DIR`."""
    index = _value_index(args, "-conf", "--conf-file")
    if index is None or Path(args[index]).exists():
        return
    name = Path(args[index]).name
    packaged = CONFIG_DIR / (name if name.endswith(".py") else f"{name}.py")
    if packaged.is_file():
        args[index] = str(packaged)
    elif args[index].endswith((".py", ".yml", ".yaml")):
        known = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.py") if not p.stem.startswith("_")))
        raise ValueError(f"--conf-file: no such file {args[index]!r} (installed configs: {known})")


def prepare_arguments(argv: list[str]) -> list[str]:
    """Check the command line and fill in our defaults; the arguments to hand to rl-zoo3's ``train``.

    Our defaults, for our algorithms: ``--env`` the heterogeneous scenario, ``--num-threads 1`` (two trainings side
    by side on two cores with torch's default took 2-3x as long: ``benchmarks/threads.py``), the progress bar.

    :param argv: the command-line arguments of ``train``
    :raises ValueError: a bad ``-n``, ``-i``, ``--seed`` or ``--conf-file``, naming the value
    """
    args = _split_equals(argv)
    if "--no-progress" in args:
        args.remove("--no-progress")
    elif "-P" not in args and "--progress" not in args:
        args.append("--progress")
    algo_index = _value_index(args, "--algo")
    if algo_index is None:
        args += ["--algo", DEFAULT_ALGO]
        algo_index = len(args) - 1
    algo = args[algo_index]
    if algo in ALGORITHMS and _value_index(args, "--env") is None:
        args += ["--env", DEFAULT_ENV]
    if algo in ALGORITHMS and _value_index(args, "--num-threads") is None:  # (rl-zoo3: torch's default)
        args += ["--num-threads", "1"]  # small networks: more threads only contend (benchmarks/threads.py)
    _check_timesteps(args)
    _check_trained_agent(args, algo)
    _check_training_seed(args)
    _resolve_config(args)
    return args


def train(argv: list[str] | None = None) -> int:
    """Run rl-zoo3's ``train`` with our algorithms, env factory and configs.

    :param argv: the command-line arguments (``sys.argv[1:]`` when ``None``); ``--no-progress`` turns the
        progress bar off, rl-zoo3's flags pass through (:func:`prepare_arguments` checks them first)
    :return: the exit status: 0, or ``128 + signal`` when a signal stopped the training (130 for Ctrl-C,
        143 for SIGTERM) after the model and the replay buffer were saved
    :raises ValueError: bad arguments or config values, with a one-line message
    """
    args = prepare_arguments(list(sys.argv[1:] if argv is None else argv))
    _interrupt_on_signals()
    register_algorithms()
    rl_zoo3.train.ExperimentManager = MultiAgentExperimentManager  # type: ignore[misc]
    saved_argv = sys.argv
    sys.argv = [saved_argv[0], *args]
    try:
        rl_zoo3.train.train()
    except KeyboardInterrupt:  # outside training and saving (building the envs, closing them)
        INTERRUPT.signum = INTERRUPT.signum or signal.SIGINT
        print("Interrupted before the model could be saved", file=sys.stderr)
    finally:
        sys.argv = saved_argv
    return 0 if INTERRUPT.signum is None else 128 + int(INTERRUPT.signum)
