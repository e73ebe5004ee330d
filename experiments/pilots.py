"""The MA-GA-DDPG pilots side by side: one row per variant, each seed's value and their mean.

A pilot is a tagged run of the grid (``experiments/grid.py --tag pilots/<variant> --eval-seed 20000000``): its
cells in ``results/pilots/<variant>/<algo>_<scenario>_seed<k>/`` (with the inspector, as MA-GA-DDPG is
evaluated) and ``..._no_inspector/`` (the same model without it: what the actor learned on its own), evaluated on
validation scenarios, never the test ones. This prints, for each variant, success, collision rate, mean speed
and corrections per episode, with and without the inspector. Any folder of tagged cells can be read the same
way; where it holds cells of several scenarios or algorithms, ``--scenario`` and ``--algo`` pick one (a mean
over them is refused).

    python experiments/pilots.py                       # every variant under results/pilots/
    python experiments/pilots.py --root results/pilots --variants always fade
    python experiments/pilots.py --root results --variants penalty_0.25 . --algo magaddpg --scenario twolane
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

CELL = re.compile(r"^(?P<algo>[a-z_]+?)_(?P<scenario>[a-z]+)_seed(?P<seed>\d+)$")
COLUMNS = (("success_rate", "success", "{:.2f}"), ("collision_rate", "collision", "{:.2f}"),
           ("mean_speed", "speed [m/s]", "{:.1f}"), ("corrections_per_episode", "corrections / episode", "{:.0f}"))


def variant_rows(folder: Path, scenario: str | None = None, algo: str | None = None) -> list[str]:
    """The table rows of one variant: with the inspector and without, each metric's mean and per-seed values.

    :param scenario: only the cells of this scenario (the ``<scenario>`` of ``<algo>_<scenario>_seed<k>``)
    :param algo: only the cells of this algorithm (the ``<algo>``)
    Without either, the folder's cells must all share it: a mean over scenarios or algorithms is refused.
    """
    cells = []
    for path in folder.iterdir():
        match = CELL.match(path.name)
        if (match and (path / "summary.json").is_file() and scenario in (None, match["scenario"])
                and algo in (None, match["algo"])):
            cells.append((int(match["seed"]), match["algo"], match["scenario"], path))
    for index, option in ((1, "--algo"), (2, "--scenario")):
        kinds = sorted({cell[index] for cell in cells})
        if len(kinds) > 1:
            raise ValueError(f"{folder} holds cells of {', '.join(kinds)}: pick one with {option}")
    cells = [path for *_, path in sorted(cells)]
    rows = []
    for label, suffix in (("with", ""), ("without", "_no_inspector")):
        summaries = [json.loads((folder / f"{c.name}{suffix}" / "summary.json").read_text()) for c in cells
                     if (folder / f"{c.name}{suffix}" / "summary.json").is_file()]
        if not summaries:
            continue
        values = []
        for key, _, fmt in COLUMNS:
            seeds = [s.get(key) for s in summaries]
            known = [v for v in seeds if v is not None]
            mean = fmt.format(sum(known) / len(known)) if known else "-"
            values.append(f"{mean} ({', '.join('-' if v is None else fmt.format(v) for v in seeds)})")
        episodes = {s["episodes"] for s in summaries}
        rows.append(f"| {folder.name} | {label} | {len(summaries)} | {'/'.join(map(str, sorted(episodes)))} | "
                    + " | ".join(values) + f" | `{summaries[0].get('commit', '?')[:7]}` |")
    return rows


def table(root: Path, variants: list[str] | None = None, scenario: str | None = None,
          algo: str | None = None) -> str:
    """The markdown table of the variants under ``root`` (all of them by default, in name order).

    :param scenario: only the cells of this scenario, :param algo: of this algorithm (see :func:`variant_rows`)
    """
    folders = [root / v for v in variants] if variants else sorted(p for p in root.iterdir() if p.is_dir())
    missing = [str(f) for f in folders if not f.is_dir()]
    if missing:
        raise FileNotFoundError(f"no pilot folder {', '.join(missing)}")
    head = ["| variant | inspector at evaluation | seeds | episodes | "
            + " | ".join(f"{name}: mean (per seed)" for _, name, _ in COLUMNS) + " | commit |",
            "|---|---|---:|---:|" + "---|" * len(COLUMNS) + "---|"]
    return "\n".join(head + [row for folder in folders for row in variant_rows(folder, scenario, algo)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("results/pilots"))
    parser.add_argument("--variants", nargs="+", help="sub-folders of --root (default: all)")
    parser.add_argument("--scenario", help="only the cells of this scenario, e.g. heterogeneous or twolane")
    parser.add_argument("--algo", help="only the cells of this algorithm, e.g. magaddpg")
    args = parser.parse_args(argv)
    try:
        print(table(args.root, args.variants, args.scenario, args.algo))
    except (FileNotFoundError, ValueError) as error:
        parser.error(str(error))
    return 0


if __name__ == "__main__":
    sys.exit(main())
