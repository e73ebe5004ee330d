"""Command line of sb3-magaddpg: ``python train_cli.py [subcommand] [options]``.

``train`` (the default when the first argument is an option) runs rl-zoo3's training with our
algorithms, e.g. ``python train_cli.py --algo magaddpg --env sb3_magaddpg/Intersection-CAVOnly-v1``;
``python train_cli.py train --help`` lists rl-zoo3's flags. ``evaluate`` runs a model on the unseen
scenario seeds (``python train_cli.py evaluate --help``), ``record`` writes an episode GIF with the attention
and the inspector's corrections drawn, ``demo`` a random-policy rollout, ``aggregate`` the grid's
``results/<algo>_<scenario>_seed<k>/`` summaries over seeds as markdown tables with bootstrap intervals
(``python train_cli.py aggregate --help``). Subcommands
map to functions taking the remaining arguments.
"""

from __future__ import annotations

import sys
from collections.abc import Callable


def _train(argv: list[str]) -> None:
    from sb3_magaddpg.zoo import train

    train(argv)


def _evaluate(argv: list[str]) -> None:
    from sb3_magaddpg.evaluation.cli import evaluate

    evaluate(argv)


def _record(argv: list[str]) -> None:
    from sb3_magaddpg.evaluation.record import record

    record(argv)


def _aggregate(argv: list[str]) -> None:
    from sb3_magaddpg.evaluation.aggregate import aggregate

    aggregate(argv)


def _demo(argv: list[str]) -> None:
    from sb3_magaddpg.demo import main as demo

    demo(argv)


SUBCOMMANDS: dict[str, Callable[[list[str]], None]] = {"train": _train, "evaluate": _evaluate, "record": _record,
                                                       "demo": _demo, "aggregate": _aggregate}


def main(argv: list[str] | None = None) -> None:
    """Dispatch on the first positional word; options only (or nothing) mean ``train``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0].startswith("-"):
        args.insert(0, "train")
    command, rest = args[0], args[1:]
    if command not in SUBCOMMANDS:
        sys.exit(f"unknown subcommand {command!r}; known: {', '.join(SUBCOMMANDS)}")
    try:
        SUBCOMMANDS[command](rest)
    except ValueError as error:  # bad input: a clear message, no traceback
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
