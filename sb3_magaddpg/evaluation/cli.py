"""``python train_cli.py evaluate ...``: a trained model (or a reference policy) on the unseen scenario seeds.

A MA-GA-DDPG model runs behind its game prior and safety inspector (the method, Algorithm 3) unless
``--no-safety`` (the ablation); the other models and the references run without them unless ``--safety``.
The output folder is checked before the first episode; each episode is written when it ends, and on Ctrl-C
(or SIGTERM) the summary of the finished episodes is written and the command exits with status 130 (143).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple, NoReturn

import torch

from sb3_magaddpg.envs import SCENARIOS, scenario_config
from sb3_magaddpg.evaluation.models import SafetySetup, algorithm_of, load_model, safety_setup
from sb3_magaddpg.evaluation.references import fcfs_policy, idm_policy
from sb3_magaddpg.evaluation.rollout import (
    EVALUATION_SEED,
    Policy,
    full_throttle_policy,
    model_policy,
    random_policy,
    run_evaluation,
)
from sb3_magaddpg.evaluation.writer import EvaluationWriter, check_out_dir
from sb3_magaddpg.make_env import make_parallel_env

REFERENCE_POLICIES: dict[str, Callable[[int], Policy]] = {
    "random": random_policy,
    "idm": lambda seed: idm_policy(),
    "fcfs": lambda seed: fcfs_policy(),
    "full": lambda seed: full_throttle_policy(),
}


def reference_policy(name: str, seed: int = 0) -> Policy:
    """A reference policy by name (``random``, ``idm``, ``fcfs``, ``full``); ``seed`` seeds the random one."""
    if name not in REFERENCE_POLICIES:
        raise ValueError(f"unknown reference policy {name!r}; known: {', '.join(REFERENCE_POLICIES)}")
    return REFERENCE_POLICIES[name](seed)


CODE_PATHS = ("sb3_magaddpg", "train_cli.py", "zoo_configs", "experiments", "pyproject.toml")


def current_commit() -> str:
    """The git commit of the code that runs (``unknown`` outside a git checkout).

    ``-dirty`` is appended when the code (``CODE_PATHS``) differs from the commit; edits to docs do not count.
    """
    try:
        root = Path(__file__).resolve().parents[2]
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                *CODE_PATHS],
                               capture_output=True, text=True, check=True).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block): ``<prog>: error: <message>``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


class PolicySource(NamedTuple):
    """What an evaluation runs: the policy, its model (``None`` for a reference), its name and safety setup."""

    policy: Policy
    model: Any
    algorithm: str  # maddpg, attention_maddpg, magaddpg, or policy:<reference>
    setup: SafetySetup

    @property
    def attention(self) -> Callable[[Any], Any] | None:
        """The model's live attention (``model.attention_weights``), ``None`` without an attention actor."""
        return getattr(self.model, "attention_weights", None)

    def summary(self) -> dict[str, Any]:
        """The keys of ``summary.json`` that say what ran: ``algorithm``, ``safety``, ``prior``, ``inspector``."""
        return {"algorithm": self.algorithm, **self.setup.summary()}


def add_source_arguments(parser: argparse.ArgumentParser) -> None:
    """The options shared by ``evaluate`` and ``record``: the policy, the scenario, the safety switches."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--model", help="a trained model .zip (its algorithm is read from the archive)")
    source.add_argument("--policy", help=f"a reference policy instead of a model: {', '.join(REFERENCE_POLICIES)} "
                                         "(docs/evaluation.md)")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v2",
                        help=f"the scenario, one of: {', '.join(SCENARIOS)}")
    switch = parser.add_mutually_exclusive_group()
    switch.add_argument("--safety", dest="safety", action="store_true", default=None,
                        help="run behind the game prior and safety inspector (the default for a MA-GA-DDPG model)")
    switch.add_argument("--no-safety", dest="safety", action="store_false",
                        help="run without them (for MA-GA-DDPG: the ablation without its prior and inspector)")
    parser.add_argument("--num-threads", type=int, default=1,
                        help="torch threads of the policy (default 1: its networks are small, and more threads "
                             "contend when evaluations run side by side: benchmarks/threads.py)")


def check_common_arguments(args: argparse.Namespace) -> None:
    """One-line ``ValueError`` naming a bad ``--seed``, ``--num-threads``, ``--env`` or ``--policy`` (before anything
    runs)."""
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.env not in SCENARIOS:
        raise ValueError(f"unknown scenario --env {args.env!r}; known: {', '.join(SCENARIOS)}")
    if args.num_threads < 1:
        raise ValueError(f"--num-threads must be at least 1, got {args.num_threads}")
    if args.policy is not None and args.policy not in REFERENCE_POLICIES:
        raise ValueError(f"unknown reference --policy {args.policy!r}; known: {', '.join(REFERENCE_POLICIES)}")


def policy_source(model_path: str | None, reference: str | None, safety: bool | None, seed: int = 0,
                  threads: int = 1) -> PolicySource:
    """The policy of ``--model`` (loaded as the class that saved it) or of ``--policy``, and its safety setup.

    :param model_path: a model archive, or ``None`` for a reference
    :param reference: a reference policy name (used when ``model_path`` is ``None``)
    :param safety: ``--safety`` (True), ``--no-safety`` (False) or neither (None: on for MA-GA-DDPG only)
    :param seed: seeds the random reference
    :param threads: the torch threads of this process (``torch.set_num_threads``), from here on
    """
    torch.set_num_threads(threads)
    if model_path is not None:
        model = load_model(model_path)
        algorithm = algorithm_of(model)
        setup = safety_setup(algorithm, safety, hasattr(model, "attention_weights"))
        return PolicySource(model_policy(model), model, algorithm, setup)
    return PolicySource(reference_policy(str(reference), seed), None, f"policy:{reference}",
                        safety_setup(None, safety, False))


class Interrupted(KeyboardInterrupt):
    """A stop requested by a signal; ``exit_code`` is the shell's 128 + signal number."""

    def __init__(self, exit_code: int) -> None:
        super().__init__(f"interrupted (exit {exit_code})")
        self.exit_code = exit_code


def interrupt_of(error: BaseException) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` (or :class:`Interrupted`) behind ``error``, if a signal caused it, else ``None``.

    A signal that arrives while a compiled (numba) function runs is raised as the function returns, and the call
    then fails with a ``SystemError`` whose cause is the interrupt.
    """
    seen: set[int] = set()
    current: BaseException | None = error
    while current is not None and id(current) not in seen:
        if isinstance(current, KeyboardInterrupt):
            return current
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return None


@contextmanager
def interruptible() -> Iterator[None]:
    """Inside, Ctrl-C raises ``KeyboardInterrupt`` (also when started with SIGINT ignored, as a background job
    of a script) and SIGTERM raises :class:`Interrupted` (143); the handlers are restored on exit."""

    def on_term(signum: int, frame: Any) -> None:
        raise Interrupted(128 + signum)

    previous = signal.signal(signal.SIGINT, signal.default_int_handler), signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])


def evaluate(argv: list[str]) -> dict[str, Any]:
    """Parse the arguments, run the evaluation, write ``DIR/summary.json``, ``episodes.csv``, ``trajectories.csv``."""
    parser = ArgumentParser(prog="train_cli.py evaluate", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    add_source_arguments(parser)
    parser.add_argument("--episodes", type=int, default=100, help="scenarios to run (>= 1)")
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED,
                        help=f"first scenario seed (then seed+1, ...); default {EVALUATION_SEED}, "
                             "never used in training")
    parser.add_argument("--duration", type=float, default=None,
                        help="the episode's time limit [s] (default: the scenario's, 30 s); a longer one measures "
                             "how late the CAVs that time out arrive (experiments/time_limit.py)")
    parser.add_argument("--out", required=True, help="output folder (created; files in it are replaced)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    check_common_arguments(args)
    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {args.episodes}")
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be a positive time limit [s], got {args.duration}")
    overrides = {} if args.duration is None else {"duration": args.duration}
    env_config = make_parallel_env(**{**scenario_config(args.env), **overrides}).unwrapped.config  # (validates them)
    check_out_dir(args.out)
    source = policy_source(args.model, args.policy, args.safety, args.seed, args.num_threads)
    extra = {"env_id": args.env, "env_config": env_config, "model": args.model or f"policy:{args.policy}",
             **source.summary(), "trajectory_frequency_hz": env_config["simulation_frequency"],
             "first_seed": args.seed, "commit": current_commit()}
    with EvaluationWriter(args.out) as writer, interruptible():
        try:
            run_evaluation(source.policy, args.env, episodes=args.episodes, seed=args.seed,
                           safety=source.setup.safety, progress=not args.no_progress,
                           attention_source=source.attention if source.setup.prior == "attention" else None,
                           on_episode=writer.add, **overrides)
        except (KeyboardInterrupt, SystemError) as error:
            interrupt = interrupt_of(error)
            if interrupt is None:
                raise
            writer.write_summary({**extra, "episodes_requested": args.episodes}, interrupted=True)
            print(f"interrupted: {len(writer.records)} of {args.episodes} episodes written to {args.out}",
                  file=sys.stderr)
            raise SystemExit(getattr(interrupt, "exit_code", 130)) from None
        summary = writer.write_summary(extra)
    print(json.dumps({k: summary[k] for k in ("episodes", "success_rate", "collision_rate", "pet_mean_s",
                                              "mean_speed", "travel_time_mean_s")}, indent=2))
    return summary
