"""Command line of sb3-magaddpg: ``python train_cli.py [subcommand] [options]`` (``--help`` lists them).

``train`` (the default when the first argument is an option, or when there is none) runs rl-zoo3's training
with our algorithms, e.g. ``python train_cli.py --algo magaddpg --env sb3_magaddpg/Intersection-CAVOnly-v2``;
``evaluate`` runs a model on the unseen scenario seeds, ``record`` writes an episode GIF with the attention
and the inspector's corrections drawn, ``aggregate`` makes the grid's tables, ``demo`` a short run. The same
command is installed as ``sb3-magaddpg`` (:mod:`sb3_magaddpg.cli`, where the dispatch lives).
"""

from sb3_magaddpg.cli import SUBCOMMANDS, main

__all__ = ["SUBCOMMANDS", "main"]

if __name__ == "__main__":
    main()
