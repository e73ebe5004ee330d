"""Command line of sb3-magaddpg: ``python train_cli.py [subcommand] [options]``, or ``sb3-magaddpg ...`` once installed.

Subcommands map to functions taking the remaining arguments (:data:`SUBCOMMANDS`); options first (or nothing
at all) mean ``train``. ``--help`` lists the subcommands, then rl-zoo3's training flags.
"""

from __future__ import annotations

import sys
from collections.abc import Callable


def _train(argv: list[str]) -> int | None:
    from sb3_magaddpg.zoo import train

    return train(argv)


def _evaluate(argv: list[str]) -> None:
    from sb3_magaddpg.evaluation.cli import evaluate

    evaluate(argv)


def _record(argv: list[str]) -> None:
    from sb3_magaddpg.evaluation.record import record

    record(argv)


def _aggregate(argv: list[str]) -> None:
    from sb3_magaddpg.evaluation.aggregate import aggregate

    aggregate(argv)


def _export(argv: list[str]) -> None:
    from sb3_magaddpg.deploy.cli import export

    export(argv)


def _deploy(argv: list[str]) -> None:
    from sb3_magaddpg.deploy.cli import deploy

    deploy(argv)


def _demo(argv: list[str]) -> None:
    from sb3_magaddpg.demo import main as demo

    demo(argv)


SUBCOMMANDS: dict[str, Callable[[list[str]], int | None]] = {
    "train": _train, "evaluate": _evaluate, "record": _record, "aggregate": _aggregate, "demo": _demo,
    "export": _export, "deploy": _deploy}

SUMMARIES = {
    "train": "train with rl-zoo3 (the default when the first word is an option); flags below",
    "evaluate": "run a model or a reference policy on unseen scenario seeds: summary.json, episodes.csv, "
                "trajectories.csv",
    "record": "write an episode GIF with the attention lines and the inspector's corrections",
    "aggregate": "the grid's results/<algo>_<scenario>_seed<k>/ summaries over seeds as markdown tables",
    "demo": "train a short MA-GA-DDPG run and evaluate it (--random: a random-policy rollout instead)",
    "export": "the shared actor and its attention weights as an ONNX model, checked against torch",
    "deploy": "run a model in real time, one process per CAV, messages over DDS: evaluate's files and latencies",
}


def overview(prog: str = "train_cli.py") -> str:
    """The text ``--help`` prints before rl-zoo3's flags: what each subcommand does, and the defaults."""
    from sb3_magaddpg.zoo import DEFAULT_ALGO, DEFAULT_ENV

    lines = [f"usage: {prog} [subcommand] [options]", "", "subcommands:"]
    lines += [f"  {name:<10} {SUMMARIES[name]}" for name in SUBCOMMANDS]
    lines += ["", f"'{prog} <subcommand> --help' gives a subcommand's options.",
              f"train defaults: --algo {DEFAULT_ALGO} --env {DEFAULT_ENV} (our algorithms: maddpg, attention_maddpg,"
              " magaddpg), the paper's Table II config (zoo_configs/<algo>.py; --conf-file stable for the settings"
              " that train)", "", "train: rl-zoo3's flags", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Dispatch on the first word; exit with the subcommand's status, or a one-line error for bad input."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0].startswith("-"):
        args.insert(0, "train")
    command, rest = args[0], args[1:]
    if command not in SUBCOMMANDS:
        sys.exit(f"unknown subcommand {command!r}; known: {', '.join(SUBCOMMANDS)}")
    if command == "train" and ("-h" in rest or "--help" in rest):
        print(overview())
        sys.stdout.flush()
    try:
        status = SUBCOMMANDS[command](rest)
    except ValueError as error:  # bad input: a clear message, no traceback
        sys.exit(f"error: {error}")
    if status:
        sys.exit(status)
