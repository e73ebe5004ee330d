"""Training curves of filed cells as a markdown table: one logged value, averaged over bins of agent transitions.

Reads the ``training_curves.csv.gz`` (tag, step, value) that ``experiments/grid.py`` exports from each cell's
TensorBoard logs, averages the rows of ``--tag`` (default ``rollout/success_rate``: the share of successful
training episodes, with exploration noise) over bins of ``--bin`` transitions, and prints one column per
folder. Whether a budget is enough is read off the last bins: a curve has flattened when they agree within the
seed-to-seed spread.

    python experiments/curves.py results/budget/*_heterogeneous_seed0
    python experiments/curves.py results/pilots/*/magaddpg_heterogeneous_seed* --bin 30000
"""

from __future__ import annotations

import argparse
import csv
import gzip
import math
import sys
from collections import defaultdict
from pathlib import Path


def binned(path: Path, tag: str, width: int) -> dict[int, float]:
    """Mean of ``tag``'s values per bin ``[k width, (k + 1) width)`` of steps in ``path`` (training curves, a CSV
    or gzipped CSV)."""
    sums: dict[int, list[float]] = defaultdict(list)
    with gzip.open(path, "rt", newline="") if path.suffix == ".gz" else path.open(newline="") as handle:
        for row in csv.DictReader(handle):
            if row["tag"] == tag and math.isfinite(value := float(row["value"])):
                sums[int(row["step"]) // width].append(value)
    return {k: sum(v) / len(v) for k, v in sums.items()}


def table(folders: list[Path], tag: str, width: int) -> str:
    """The markdown table: a row per bin (its first transition), a column per folder (its path under
    ``results/``); ``-`` where it has none."""
    curves = {}
    for folder in folders:
        path = folder / "training_curves.csv.gz" if folder.is_dir() else folder
        if not path.is_file():
            raise FileNotFoundError(f"{folder}: no training_curves.csv.gz")
        name = (folder if folder.is_dir() else folder.parent).as_posix().removeprefix("results/")
        curves[name] = binned(path, tag, width)
    bins = sorted({k for curve in curves.values() for k in curve})
    lines = [f"| transitions | {' | '.join(curves)} |", "|---:|" + "---:|" * len(curves)]
    for k in bins:
        values = " | ".join(f"{c[k]:.3f}" if k in c else "-" for c in curves.values())
        lines.append(f"| {k * width // 1000}k | {values} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="results/<cell> folders (or curve files)")
    parser.add_argument("--tag", default="rollout/success_rate")
    parser.add_argument("--bin", type=int, default=40_000, help="bin width [agent transitions]")
    args = parser.parse_args(argv)
    if args.bin < 1:
        parser.error("--bin must be positive")
    try:
        print(table(args.folders, args.tag, args.bin))
    except FileNotFoundError as error:
        parser.error(str(error))
    return 0


if __name__ == "__main__":
    sys.exit(main())
