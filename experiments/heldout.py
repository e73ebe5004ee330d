"""The held-out check: each committed model on a second block of unseen scenarios, against the success it filed.

A grid cell's success (``results/<cell>/summary.json``, the tables' per-seed values) is measured on the 100
test scenarios, seeds 10,000,000-10,000,099. This runs the committed model (``models/<cell>.zip``, as a user
has it) on the next 100, seeds 10,000,100-10,000,199 by default, also never seen in training, with the same
evaluation as the grid's (MA-GA-DDPG with its game prior and inspector), and says whether the two success
rates agree within the sampling error of 100 episodes each: a difference ``d`` of the two proportions is
within it when ``|d| <= 1.96 sqrt(p1 (1 - p1) / n1 + p2 (1 - p2) / n2)`` (the two-sided 95 % normal
interval of a difference of proportions; with both rates 0 or 1 only ``d = 0`` is).

    python experiments/heldout.py                                  # every committed MA-GA-DDPG grid model
    python experiments/heldout.py --algos magaddpg attention_maddpg --jobs 2

Each evaluation goes to ``<out>/<cell>/`` (``summary.json``, ``episodes.csv``); a cell whose summary is there
already is not run again, so an interrupted check resumes. The table is written to ``<out>/README.md`` and the
figures to ``<out>/heldout.json``, with the commit they ran on.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from sb3_magaddpg.evaluation.cli import current_commit
from sb3_magaddpg.evaluation.runs import ALGOS, SCENARIO_IDS, parse_run_name

ROOT = Path(__file__).resolve().parent.parent
HELD_OUT_SEED = 10_000_100  # the first scenario after the 100 test scenarios


@dataclass(frozen=True)
class Check:
    """One model's success on the test scenarios (filed) and on the held-out block, and whether they agree."""

    cell: str
    filed: float
    held_out: float
    episodes: int

    @property
    def difference(self) -> float:
        return self.held_out - self.filed

    @property
    def tolerance(self) -> float:
        """1.96 standard errors of the difference of the two success proportions."""
        p, q, n = self.filed, self.held_out, self.episodes
        return 1.96 * math.sqrt(p * (1 - p) / n + q * (1 - q) / n)

    @property
    def agrees(self) -> bool:
        return abs(self.difference) <= self.tolerance + 1e-12


def committed_cells(root: Path, algos: list[str]) -> list[str]:
    """The grid cells of ``algos`` with a committed model and a filed summary, in name order."""
    cells = []
    for model in sorted((root / "models").glob("*.zip")):
        parsed = parse_run_name(model.stem)
        if parsed is None or parsed[0] not in algos or model.stem != f"{parsed[0]}_{parsed[1]}_seed{parsed[2]}":
            continue  # not a grid cell (an ablation name, a longer or shorter run)
        if (root / "results" / model.stem / "summary.json").is_file():
            cells.append(model.stem)
    return cells


def evaluate(root: Path, cell: str, out: Path, seed: int, episodes: int) -> Path:
    """Run ``train_cli.py evaluate`` on the cell's committed model into ``out/<cell>``; its summary's path."""
    summary = out / cell / "summary.json"
    if summary.is_file():
        return summary
    _, scenario, _ = parse_run_name(cell)  # type: ignore[misc]
    command = [sys.executable, str(root / "train_cli.py"), "evaluate", "--model", str(root / "models" / f"{cell}.zip"),
               "--env", SCENARIO_IDS[scenario], "--episodes", str(episodes), "--seed", str(seed),
               "--out", str(out / cell), "--no-progress"]
    result = subprocess.run(command, cwd=root, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{cell}: evaluate failed ({result.returncode}): {result.stderr.strip()[-2000:]}")
    return summary


def markdown(checks: list[Check], seed: int, commit: str, command: str) -> str:
    """The table of the checks, with the command and commit."""
    lines = [f"# Held-out check: {len(checks)} committed models on scenarios {seed:,}-{seed + checks[0].episodes - 1:,}"
             if checks else "# Held-out check", "",
             f"`{command}` on `{commit}`. Filed: the success in `results/<cell>/summary.json` (test scenarios "
             "10,000,000-10,000,099); held out: the same committed model on the next block. Agrees: the difference "
             "is within 1.96 standard errors of a difference of two proportions of that many episodes.", "",
             "| cell | filed | held out | difference | tolerance | agrees |", "|---|---:|---:|---:|---:|:---:|"]
    for c in checks:
        lines.append(f"| {c.cell} | {c.filed:.2f} | {c.held_out:.2f} | {c.difference:+.2f} | {c.tolerance:.2f} | "
                     f"{'yes' if c.agrees else '**no**'} |")
    agreeing = sum(c.agrees for c in checks)
    lines += ["", f"{agreeing} of {len(checks)} agree (at 95 %, about 1 in 20 disagrees by chance alone)."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the check (module docstring); the number of models whose two success rates disagree."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algos", nargs="+", default=["magaddpg"], choices=list(ALGOS))
    parser.add_argument("--cells", nargs="+", help="these cells only (default: every committed one of --algos)")
    parser.add_argument("--seed", type=int, default=HELD_OUT_SEED, help="first held-out scenario seed")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2, help="evaluations at once (one core each)")
    parser.add_argument("--out", default="results/heldout")
    parser.add_argument("--root", default=str(ROOT), help="the checkout whose models/ and results/ are checked")
    args = parser.parse_args(argv)
    root = Path(args.root).resolve()
    if args.episodes < 1 or args.jobs < 1:
        parser.error("--episodes and --jobs must be positive")
    if 10_000_000 <= args.seed < 10_000_100:
        parser.error(f"--seed {args.seed}: the test scenarios the filed figures come from; held out starts beyond")
    cells = args.cells or committed_cells(root, args.algos)
    for cell in cells:
        if not (root / "models" / f"{cell}.zip").is_file() or not (root / "results" / cell / "summary.json").is_file():
            parser.error(f"{cell}: no committed model (models/{cell}.zip) with a filed summary (results/{cell}/)")
    if not cells:
        parser.error(f"no committed model of {', '.join(args.algos)} with a filed summary under {root}")
    out = (root / args.out) if not Path(args.out).is_absolute() else Path(args.out)
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(evaluate, root, cell, out, args.seed, args.episodes) for cell in cells]
        summaries = [f.result() for f in tqdm(futures, desc="held-out", unit="model")]
    checks = []
    for cell, path in zip(cells, summaries, strict=True):
        filed = json.loads((root / "results" / cell / "summary.json").read_text())
        held = json.loads(path.read_text())
        if filed["episodes"] != held["episodes"]:
            parser.error(f"{cell}: {filed['episodes']} filed episodes, {held['episodes']} held out; use --episodes")
        checks.append(Check(cell, filed["success_rate"], held["success_rate"], held["episodes"]))
    commit = current_commit()
    command = "python experiments/heldout.py " + " ".join(argv if argv is not None else sys.argv[1:])
    (out / "README.md").write_text(markdown(checks, args.seed, commit, command.strip()))
    (out / "heldout.json").write_text(json.dumps(
        {"commit": commit, "seed": args.seed, "command": command.strip(),
         "checks": [{"cell": c.cell, "filed": c.filed, "held_out": c.held_out, "difference": round(c.difference, 4),
                     "tolerance": round(c.tolerance, 4), "agrees": c.agrees} for c in checks]}, indent=2) + "\n")
    print(markdown(checks, args.seed, commit, command.strip()))
    return sum(not c.agrees for c in checks)


if __name__ == "__main__":
    main()
