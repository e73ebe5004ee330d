"""How long evaluations take with one torch thread and with torch's default, alone and two side by side.

The grid (``experiments/grid.py --jobs 2``), the held-out check (``experiments/heldout.py --jobs 2``) and the
standstill benchmark run two evaluations at once on a two-core machine. Torch's default is a thread per core
for each process, so two processes run four threads on two cores. This script times ``train_cli.py
evaluate`` of one model, alone and two at once, with ``--num-threads N`` for each N given (default: torch's
default of this machine, then 1). Every run evaluates the same scenarios, so the outcomes must agree (checked:
success rate and mean speed):

    python benchmarks/evaluation_threads.py [--model models/magaddpg_heterogeneous_seed0.zip] [--episodes 20]

Writes ``benchmarks/results/evaluation_threads.json`` and prints a Markdown table: seconds per run, and each
setting's time over one thread's.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "evaluation_threads.json"


def commit() -> str:
    """The checkout's short commit (``+dirty`` with uncommitted changes to tracked files)."""
    sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.strip()
    return sha + ("+dirty" if dirty else "")


def timed_runs(model: str, env: str, episodes: int, threads: int, side_by_side: int, work: Path) -> dict:
    """``side_by_side`` evaluations at once with ``--num-threads threads``: wall-clock seconds and outcomes."""
    started = time.perf_counter()
    runs = []
    for k in range(side_by_side):
        out = work / f"threads{threads}_x{side_by_side}_{k}"
        command = [sys.executable, str(ROOT / "train_cli.py"), "evaluate", "--model", model, "--env", env,
                   "--episodes", str(episodes), "--out", str(out), "--no-progress", "--num-threads", str(threads)]
        runs.append((subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                      text=True), out))
    for process, _ in runs:
        _, error = process.communicate()
        if process.returncode != 0:
            raise SystemExit(f"evaluate failed (exit {process.returncode}):\n{error[-2000:]}")
    seconds = time.perf_counter() - started
    outcomes = []
    for _, out in runs:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        outcomes.append((summary["success_rate"], round(summary["mean_speed"], 6)))
    return {"threads": threads, "side_by_side": side_by_side, "seconds": round(seconds, 2), "outcomes": outcomes}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="models/magaddpg_heterogeneous_seed0.zip")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v2")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--threads", type=int, nargs="+", default=[torch.get_num_threads(), 1],
                        help=f"--num-threads settings to time (default: torch's default here, "
                             f"{torch.get_num_threads()}, and 1)")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for side_by_side in (1, 2):
            for threads in args.threads:
                rows.append(timed_runs(args.model, args.env, args.episodes, threads, side_by_side, Path(work)))
                print(rows[-1], flush=True)
    outcomes = {outcome for row in rows for outcome in row["outcomes"]}
    if len(outcomes) != 1:
        raise SystemExit(f"the runs disagree: {sorted(outcomes)}")
    one = {row["side_by_side"]: row["seconds"] for row in rows if row["threads"] == 1}
    result = {"commit": commit(), "model": args.model, "env": args.env, "episodes": args.episodes,
              "cpus": os.cpu_count(), "rows": rows}
    OUT.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    print(f"\n{args.episodes} episodes of {Path(args.model).name}, {os.cpu_count()} CPUs, on `{result['commit']}`\n")
    print("| evaluations at once | --num-threads | seconds | / one thread's |\n|---:|---:|---:|---:|")
    for row in rows:
        ratio = row["seconds"] / one[row["side_by_side"]] if row["side_by_side"] in one else float("nan")
        print(f"| {row['side_by_side']} | {row['threads']} | {row['seconds']:.1f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
