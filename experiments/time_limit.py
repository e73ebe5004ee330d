"""How late the CAVs that time out arrive: the committed models on the test scenarios with a longer time limit.

The tables' success counts an episode only if every CAV arrives within the scenario's 30 s (the paper gives
no episode length; docs/environment.md gives ours). This runs the same evaluations as the tables' (the committed
model, the test scenarios 10,000,000-10,000,099, MA-GA-DDPG behind its game prior and inspector) with the limit
raised (``evaluate --duration``, 60 s by default). Nothing changes before 30 s (no observation, reward or rule
reads the clock), so the success by 30 s of the longer run is the filed one, checked for every cell; the rest
says, of the episodes that fail at 30 s, how many finish later (a slow crossing), how many crash after 30 s, and
how many are still not done at the longer limit (a standstill that does not resolve).

    python experiments/time_limit.py                               # MA-GA-DDPG, Attention-MADDPG + inspector, full
    python experiments/time_limit.py --kinds magaddpg --jobs 2 --duration 90

Kinds: ``magaddpg`` (every committed grid model, guarded as in the tables), ``attention_maddpg`` (the committed
models with the inspector at evaluation, the tables' ablation ``..._with_inspector``), ``full`` (full throttle
behind the inspector, one evaluation per scenario: what the inspector alone lets through). Each evaluation goes
to ``<out>/<name>/`` (``summary.json``, ``episodes.csv``), is skipped when its summary is there (an interrupted
run resumes), and the tables go to ``<out>/README.md`` and ``<out>/time_limit.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a script: the checkout's experiments/

from experiments.heldout import committed_cells, evaluate
from sb3_magaddpg.evaluation.cli import current_commit
from sb3_magaddpg.evaluation.rollout import EVALUATION_SEED
from sb3_magaddpg.evaluation.runs import SCENARIO_IDS, SCENARIOS, parse_run_name

ROOT = Path(__file__).resolve().parent.parent
LIMIT = 30.0  # [s] the scenarios' time limit, the tables' (docs/environment.md)
KINDS = {"magaddpg": "MA-GA-DDPG", "attention_maddpg": "Attention-MADDPG + inspector",
         "full": "Full throttle + inspector"}


@dataclass(frozen=True)
class Job:
    """One evaluation: its folder name, kind, scenario, the ``evaluate`` source and options, the filed summary."""

    name: str
    kind: str
    scenario: str
    source: tuple[str, ...]
    options: tuple[str, ...]
    filed: Path


def jobs(root: Path, kinds: list[str]) -> list[Job]:
    """The evaluations of ``kinds``: one per committed grid model (learned kinds), one per scenario (``full``)."""
    found = []
    for kind in kinds:
        if kind == "full":
            for scenario, env_id in SCENARIO_IDS.items():
                folder = root / "results" / f"full_{env_id.split('-')[1]}"  # e.g. results/full_TwoLane
                found.append(Job(f"full_{scenario}", kind, scenario, ("--policy", "full"), ("--safety",), folder))
            continue
        suffix, options = ("", ()) if kind == "magaddpg" else ("_with_inspector", ("--safety",))
        for cell in committed_cells(root, [kind]):
            found.append(Job(cell + suffix, kind, parse_run_name(cell)[1],  # type: ignore[index]
                             ("--model", str(root / "models" / f"{cell}.zip")), options,
                             root / "results" / (cell + suffix)))
    return [job for job in found if (job.filed / "summary.json").is_file()]


def finish_times(path: Path) -> list[tuple[bool, float, bool]]:
    """Per episode of an ``episodes.csv``: (success, its end [s], a CAV crashed)."""
    with path.open() as handle:
        return [(row["success"] == "True", float(row["duration_s"]), int(row["cavs_crashed"]) > 0)
                for row in csv.DictReader(handle)]


def success_by(episodes: list[tuple[bool, float, bool]], limit: float) -> float:
    """The share of episodes in which every CAV arrived, without a collision, within ``limit`` seconds."""
    return sum(ok and end <= limit + 1e-9 for ok, end, _ in episodes) / len(episodes)


def outcomes(episodes: list[tuple[bool, float, bool]]) -> dict[str, int]:
    """The episodes unsuccessful at 30 s, by what became of them by the end of the longer run."""
    late = [(ok, end, crash) for ok, end, crash in episodes if not (ok and end <= LIMIT + 1e-9)]
    return {"failed_at_limit": len(late), "finished_later": sum(ok for ok, _, _ in late),
            "crashed_by_limit": sum(crash and end <= LIMIT + 1e-9 for ok, end, crash in late),
            "crashed_later": sum(crash and end > LIMIT + 1e-9 for ok, end, crash in late),
            "not_done": sum(not ok and not crash for ok, _, crash in late)}


def markdown(rows: dict[tuple[str, str], list[dict]], limits: list[float], duration: float, commit: str,
             command: str) -> str:
    """The table of success by each limit (means over seeds, per-seed values at 30 s and the longest), the fates."""
    head = " | ".join(f"by {limit:g} s" for limit in limits)
    lines = [f"# Success by time limit: the test scenarios run to {duration:g} s", "",
             f"`{command}` on `{commit}`. Success by L: every CAV arrived within L seconds, no collision; the "
             f"tables' success is the one by {LIMIT:g} s, checked here against each filed summary (column "
             "'filed'). Means over the training seeds; per seed in the last columns. Of the episodes that fail at "
             f"{LIMIT:g} s: crashed by then, finished later, crashed later, still not done at {duration:g} s.", "",
             f"| scenario | policy | seeds | {head} | filed = by {LIMIT:g} s | failed at {LIMIT:g} s: crashed / "
             f"finished later / crashed later / not done | per seed by {LIMIT:g} s | per seed by {duration:g} s |",
             "|---|---|---:|" + "---:|" * len(limits) + ":---:|---|---|---|"]
    for scenario in SCENARIOS:
        for kind in KINDS:
            cells = rows.get((scenario, kind))
            if not cells:
                continue
            means = " | ".join(f"{statistics.fmean(c['success_by'][str(limit)] for c in cells):.3f}"
                               for limit in limits)
            agree = all(c["matches_filed"] for c in cells)
            fates = {key: sum(c["outcomes"][key] for c in cells) for key in cells[0]["outcomes"]}
            first = " ".join(f"{c['success_by'][str(LIMIT)]:.2f}" for c in cells)
            last = " ".join(f"{c['success_by'][str(duration)]:.2f}" for c in cells)
            lines.append(f"| {SCENARIOS[scenario]} | {KINDS[kind]} | {len(cells)} | {means} | "
                         f"{'yes' if agree else '**no**'} | {fates['failed_at_limit']}: {fates['crashed_by_limit']} / "
                         f"{fates['finished_later']} / {fates['crashed_later']} / {fates['not_done']} | {first} | "
                         f"{last} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, object]:
    """Run the evaluations (module docstring) and write the tables; what ``time_limit.json`` holds."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kinds", nargs="+", default=list(KINDS), choices=list(KINDS))
    parser.add_argument("--duration", type=float, default=60.0, help="the longer time limit [s] (> 30)")
    parser.add_argument("--limits", type=float, nargs="+", default=None,
                        help="the limits [s] the table reports besides 30 s and --duration, each in [30, --duration] "
                             "(default: every 5 s to 50 s that is shorter than --duration)")
    parser.add_argument("--jobs", type=int, default=2, help="evaluations at once (one core each)")
    parser.add_argument("--out", default="results/time_limit")
    parser.add_argument("--root", default=str(ROOT), help="the checkout whose models/ and results/ are read")
    args = parser.parse_args(argv)
    if args.duration <= LIMIT:
        parser.error(f"--duration {args.duration}: must be longer than the scenarios' {LIMIT:g} s")
    if args.jobs < 1:
        parser.error("--jobs must be positive")
    chosen = args.limits if args.limits is not None else [t for t in (35.0, 40.0, 45.0, 50.0) if t < args.duration]
    limits = sorted({float(limit) for limit in chosen} | {LIMIT, args.duration})
    if limits[0] < LIMIT or limits[-1] > args.duration:
        parser.error(f"--limits must lie in [{LIMIT:g}, --duration]")
    root = Path(args.root).resolve()
    todo = jobs(root, args.kinds)
    if not todo:
        parser.error(f"no committed model or filed summary of {', '.join(args.kinds)} under {root}")
    out = (root / args.out) if not Path(args.out).is_absolute() else Path(args.out)
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = {job: pool.submit(evaluate, root, list(job.source), job.scenario, out / job.name, EVALUATION_SEED,
                                    100, (*job.options, "--duration", f"{args.duration:g}")) for job in todo}
        summaries = {job: f.result() for job, f in tqdm(futures.items(), desc="time limit", unit="evaluation")}
    rows: dict[tuple[str, str], list[dict]] = {}
    for job, summary in summaries.items():
        episodes = finish_times(summary.parent / "episodes.csv")
        filed = float(json.loads((job.filed / "summary.json").read_text())["success_rate"])
        by = {str(limit): success_by(episodes, limit) for limit in limits}
        rows.setdefault((job.scenario, job.kind), []).append(
            {"name": job.name, "success_by": by, "filed": filed, "matches_filed": abs(by[str(LIMIT)] - filed) < 1e-9,
             "outcomes": outcomes(episodes)})
    commit = ", ".join(sorted({str(json.loads(path.read_text()).get("commit") or current_commit())[:7]
                               for path in summaries.values()}))
    command = ("python experiments/time_limit.py " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    (out / "README.md").write_text(markdown(rows, limits, args.duration, commit, command))
    record = {"commit": commit, "command": command, "duration": args.duration, "limits": limits,
              "cells": [cell for key in sorted(rows) for cell in sorted(rows[key], key=lambda c: c["name"])]}
    (out / "time_limit.json").write_text(json.dumps(record, indent=1) + "\n")
    print((out / "README.md").read_text())
    return record


if __name__ == "__main__":
    main()
