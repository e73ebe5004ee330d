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

Beside them a rule-based policy (``--reference``, FCFS by default) runs on both blocks of each scenario: it
learned nothing on either, so a difference in its success is the scenarios' own, shared by every model.

Each evaluation goes to ``<out>/<cell>/`` (``summary.json``, ``episodes.csv``; its trajectories are deleted),
the reference's to ``<out>/<reference>_<scenario>_test`` and ``..._heldout``; one whose summary is there
already is not run again, so an interrupted check resumes. The table is written to ``<out>/README.md`` and the
figures to ``<out>/heldout.json``, with the commit the evaluations ran on (their summaries').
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
from sb3_magaddpg.evaluation.rollout import EVALUATION_SEED
from sb3_magaddpg.evaluation.runs import ALGOS, SCENARIO_IDS, parse_run_name

ROOT = Path(__file__).resolve().parent.parent
HELD_OUT_SEED = EVALUATION_SEED + 100  # the first scenario after the 100 test scenarios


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

    def record(self) -> dict[str, object]:
        """The check as ``heldout.json`` holds it."""
        return {"cell": self.cell, "filed": self.filed, "held_out": self.held_out,
                "difference": round(self.difference, 4), "tolerance": round(self.tolerance, 4), "agrees": self.agrees}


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


def evaluate(root: Path, source: list[str], scenario: str, folder: Path, seed: int, episodes: int,
             options: tuple[str, ...] = ()) -> Path:
    """Run ``train_cli.py evaluate`` of ``source`` (``--model M`` or ``--policy P``) into ``folder``; its summary.

    ``options``: more arguments of ``evaluate`` (``--safety``, ``--duration 60``).

    A folder that holds a complete summary already is not run again; one that an interruption cut short
    (``"interrupted": true``, fewer episodes) is run again from its first episode."""
    summary = folder / "summary.json"
    if summary.is_file() and not json.loads(summary.read_text()).get("interrupted", False):
        return summary
    command = [sys.executable, str(root / "train_cli.py"), "evaluate", *source, "--env", SCENARIO_IDS[scenario],
               "--episodes", str(episodes), "--seed", str(seed), "--out", str(folder), "--no-progress", *options]
    result = subprocess.run(command, cwd=root, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{folder.name}: evaluate failed ({result.returncode}): {result.stderr.strip()[-2000:]}")
    (folder / "trajectories.csv").unlink(missing_ok=True)  # megabytes per evaluation, and the check reads none
    return summary


def success(path: Path) -> tuple[float, int]:
    """The success rate and episode count of a ``summary.json``."""
    summary = json.loads(path.read_text())
    return float(summary["success_rate"]), int(summary["episodes"])


def markdown(checks: list[Check], references: list[Check], seed: int, commit: str, command: str) -> str:
    """The tables of the checks and of the reference policy on the same blocks, with the command and commit."""
    episodes = checks[0].episodes if checks else 0
    lines = [f"# Held-out check: {len(checks)} committed models on scenarios {seed:,}-{seed + episodes - 1:,}", "",
             f"`{command}` on `{commit}`. Filed: the success in `results/<cell>/summary.json` (test scenarios "
             "10,000,000-10,000,099); held out: the same committed model on the next block. Agrees: the difference "
             "is within 1.96 standard errors of a difference of two proportions of that many episodes.", "",
             "| cell | filed | held out | difference | tolerance | agrees |", "|---|---:|---:|---:|---:|:---:|"]
    for c in checks:
        lines.append(f"| {c.cell} | {c.filed:.2f} | {c.held_out:.2f} | {c.difference:+.2f} | {c.tolerance:.2f} | "
                     f"{'yes' if c.agrees else '**no**'} |")
    agreeing = sum(c.agrees for c in checks)
    lines += ["", f"{agreeing} of {len(checks)} agree (at 95 %, about 1 in 20 disagrees by chance alone)."]
    if references:
        lines += ["", "The two blocks of scenarios with a rule-based policy, which learned nothing on either: a "
                  "difference here is the scenarios', shared by every model evaluated on them (the check above "
                  "treats the two blocks as independent samples, which it does not test).", "",
                  "| reference | test block | held-out block | difference | tolerance |", "|---|---:|---:|---:|---:|"]
        lines += [f"| {r.cell} | {r.filed:.2f} | {r.held_out:.2f} | {r.difference:+.2f} | {r.tolerance:.2f} |"
                  for r in references]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the check (module docstring); the number of models whose two success rates disagree."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algos", nargs="+", default=["magaddpg"], choices=list(ALGOS))
    parser.add_argument("--cells", nargs="+", help="these cells only (default: every committed one of --algos)")
    parser.add_argument("--seed", type=int, default=HELD_OUT_SEED, help="first held-out scenario seed")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2, help="evaluations at once (one core each)")
    parser.add_argument("--reference", default="fcfs", choices=["fcfs", "idm", "none"],
                        help="a rule-based policy evaluated on both blocks of each scenario (their difficulty)")
    parser.add_argument("--out", default="results/heldout")
    parser.add_argument("--root", default=str(ROOT), help="the checkout whose models/ and results/ are checked")
    args = parser.parse_args(argv)
    root = Path(args.root).resolve()
    if args.episodes < 1 or args.jobs < 1:
        parser.error("--episodes and --jobs must be positive")
    if EVALUATION_SEED <= args.seed < EVALUATION_SEED + 100:
        parser.error(f"--seed {args.seed}: the test scenarios the filed figures come from; held out starts beyond")
    cells = args.cells or committed_cells(root, args.algos)
    for cell in cells:
        if not (root / "models" / f"{cell}.zip").is_file() or not (root / "results" / cell / "summary.json").is_file():
            parser.error(f"{cell}: no committed model (models/{cell}.zip) with a filed summary (results/{cell}/)")
    if not cells:
        parser.error(f"no committed model of {', '.join(args.algos)} with a filed summary under {root}")
    out = (root / args.out) if not Path(args.out).is_absolute() else Path(args.out)
    scenarios = sorted({parse_run_name(cell)[1] for cell in cells})  # type: ignore[index]
    jobs = {cell: (["--model", str(root / "models" / f"{cell}.zip")], parse_run_name(cell)[1],  # type: ignore[index]
                   out / cell, args.seed) for cell in cells}
    if args.reference != "none":  # the reference on both blocks, for each scenario
        for scenario in scenarios:
            for block, seed in (("test", EVALUATION_SEED), ("heldout", args.seed)):
                jobs[f"{args.reference}_{scenario}_{block}"] = (["--policy", args.reference], scenario,
                                                                out / f"{args.reference}_{scenario}_{block}", seed)
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = {name: pool.submit(evaluate, root, source, scenario, folder, seed, args.episodes)
                   for name, (source, scenario, folder, seed) in jobs.items()}
        summaries = {name: f.result() for name, f in tqdm(futures.items(), desc="held-out", unit="evaluation")}
    checks = []
    for cell in cells:
        (filed, filed_n), (held, held_n) = success(root / "results" / cell / "summary.json"), success(summaries[cell])
        if filed_n != held_n:
            parser.error(f"{cell}: {filed_n} filed episodes, {held_n} held out; use --episodes {filed_n}")
        checks.append(Check(cell, filed, held, held_n))
    references = []
    if args.reference != "none":
        for scenario in scenarios:
            (test, n), (held, _) = (success(summaries[f"{args.reference}_{scenario}_{block}"])
                                    for block in ("test", "heldout"))
            references.append(Check(f"{args.reference}, {scenario}", test, held, n))
    # the code the evaluations ran (``root``'s checkout, which need not be the one this script imports)
    commit = ", ".join(sorted({str(json.loads(path.read_text()).get("commit") or current_commit())
                               for path in summaries.values()}))
    command = ("python experiments/heldout.py " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    text = markdown(checks, references, args.seed, commit, command)
    (out / "README.md").write_text(text)
    (out / "heldout.json").write_text(json.dumps(
        {"commit": commit, "seed": args.seed, "command": command, "checks": [c.record() for c in checks],
         "references": [r.record() for r in references]}, indent=2) + "\n")
    print(text)
    return sum(not c.agrees for c in checks)


if __name__ == "__main__":
    main()
