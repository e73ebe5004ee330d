"""How long evaluations and trainings take with one torch thread and with torch's default, alone and two at once.

The grid (``experiments/grid.py --jobs 2``), the held-out check (``experiments/heldout.py --jobs 2``) and the
standstill benchmark run two evaluations at once on a two-core machine, and a user trains two seeds at once.
Torch's default is a thread per core for each process, so two processes run four threads on two cores. This
script times ``train_cli.py evaluate`` of one model, or a short ``train_cli.py`` training, alone and two at
once, with ``--num-threads N`` for each N given (default: torch's default of this machine, then 1). Every
evaluation runs the same scenarios, so their outcomes must agree (checked: success rate and mean speed):

    python benchmarks/threads.py [--model models/magaddpg_heterogeneous_seed0.zip] [--episodes 20]
    python benchmarks/threads.py --train [--algo attention_maddpg] [--steps 6000]

Writes ``benchmarks/results/threads_evaluate.json`` (``threads_train.json``) and prints a Markdown table:
seconds per setting, and its time over one thread's.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sb3_magaddpg.evaluation.cli import current_commit

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def command(args: argparse.Namespace, threads: int, out: Path, k: int) -> list[str]:
    """The ``train_cli.py`` command of run ``k``: an evaluation of ``args.model``, or a training of ``args.algo``."""
    if args.train:
        return [sys.executable, str(ROOT / "train_cli.py"), "--algo", args.algo, "--env", args.env, "--seed", str(k),
                "-n", str(args.steps), "--conf-file", "zoo_configs/stable.py", "--hyperparams", "learning_starts:1000",
                "-f", str(out), "--eval-freq", "-1", "--no-progress", "--num-threads", str(threads)]
    return [sys.executable, str(ROOT / "train_cli.py"), "evaluate", "--model", args.model, "--env", args.env,
            "--episodes", str(args.episodes), "--out", str(out), "--no-progress", "--num-threads", str(threads)]


def timed_runs(args: argparse.Namespace, threads: int, side_by_side: int, work: Path) -> dict:
    """``side_by_side`` runs at once with ``--num-threads threads``: wall-clock seconds, and evaluations' outcomes."""
    started = time.perf_counter()
    runs = []
    for k in range(side_by_side):
        out = work / f"threads{threads}_x{side_by_side}_{k}"
        runs.append((subprocess.Popen(command(args, threads, out, k), cwd=ROOT, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True), out))
    for process, _ in runs:
        _, error = process.communicate()
        if process.returncode != 0:
            raise SystemExit(f"the run failed (exit {process.returncode}):\n{error[-2000:]}")
    seconds = time.perf_counter() - started
    outcomes = []
    for _, out in runs if not args.train else []:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        outcomes.append((summary["success_rate"], round(summary["mean_speed"], 6)))
    return {"threads": threads, "side_by_side": side_by_side, "seconds": round(seconds, 2), "outcomes": outcomes}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--train", action="store_true", help="time short trainings instead of evaluations")
    parser.add_argument("--model", default="models/magaddpg_heterogeneous_seed0.zip")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v2")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--algo", default="attention_maddpg", help="with --train")
    parser.add_argument("--steps", type=int, default=6000, help="agent transitions per training, with --train")
    parser.add_argument("--threads", type=int, nargs="+", default=[torch.get_num_threads(), 1],
                        help=f"--num-threads settings to time (default: torch's default here, "
                             f"{torch.get_num_threads()}, and 1)")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for side_by_side in (1, 2):
            for threads in args.threads:
                rows.append(timed_runs(args, threads, side_by_side, Path(work)))
                print(rows[-1], flush=True)
    outcomes = {outcome for row in rows for outcome in row["outcomes"]}
    if not args.train and len(outcomes) != 1:
        raise SystemExit(f"the runs disagree: {sorted(outcomes)}")
    one = {row["side_by_side"]: row["seconds"] for row in rows if row["threads"] == 1}
    what = f"{args.algo}, {args.steps} agent transitions per training" if args.train else \
        f"{args.episodes} episodes of {Path(args.model).name}"
    result = {"commit": current_commit(), "what": what, "env": args.env, "cpus": os.cpu_count(), "rows": rows}
    (RESULTS / f"threads_{'train' if args.train else 'evaluate'}.json").write_text(json.dumps(result, indent=1) + "\n",
                                                                                 encoding="utf-8")
    print(f"\n{what}, {os.cpu_count()} CPUs, on `{result['commit'][:7]}`\n")
    print("| runs at once | --num-threads | seconds | / one thread's |\n|---:|---:|---:|---:|")
    for row in rows:
        ratio = row["seconds"] / one[row["side_by_side"]] if row["side_by_side"] in one else float("nan")
        print(f"| {row['side_by_side']} | {row['threads']} | {row['seconds']:.1f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
