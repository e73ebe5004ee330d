"""The experiment grid of docs/results.md: train, evaluate and file every (algorithm, scenario, seed) cell.

One cell is ``<algo>_<scenario>_seed<k>``. For each cell, in order:

1. train with ``python train_cli.py --algo <algo> --env <scenario id> --seed <k> -n <budget> --conf-file
   <config>`` into ``runs/grid/<cell>/`` (TensorBoard logs in ``runs/grid/<cell>/tb``);
2. copy the final model to ``models/<cell>.zip``;
3. evaluate it on the 100 unseen scenarios (``python train_cli.py evaluate --episodes 100``; MA-GA-DDPG with
   ``--safety``, its inspector being part of the method) into ``runs/grid/<cell>/eval``;
4. file the small outputs in ``results/<cell>/``: ``summary.json``, ``episodes.csv``, the training curves
   exported from TensorBoard (``training_curves.csv``: tag, step, value), ``trajectories.csv.gz`` for seed 0
   only (the others stay in ``runs/``), and ``run.json`` (the commands, the commit, wall time).

Cells whose ``results/<cell>/summary.json`` exists are skipped (``--force`` redoes them), so an interrupted
grid resumes; a cell whose training finished (a model of ``num_timesteps >= budget``) resumes at its evaluation.
``--jobs 2`` runs two cells at once (one per core; each trains with one torch thread). A cell in progress holds
``runs/grid/<cell>/RUNNING`` (the pid of its owner): grid processes started side by side share the cells, each
skipping the cells another live process holds (and those another process filed meanwhile).

    python experiments/grid.py --algos maddpg attention_maddpg magaddpg --scenarios heterogeneous --seeds 0 1 2
    python experiments/grid.py --dry-run ...     # print the commands only
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import os
import shutil
import subprocess
import sys
import threading
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from sb3_magaddpg.evaluation.aggregate import parse_run_name
from sb3_magaddpg.evaluation.cli import current_commit

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_IDS = {
    "cavonly": "sb3_magaddpg/Intersection-CAVOnly-v1",
    "homogeneous": "sb3_magaddpg/Intersection-Homogeneous-v1",
    "heterogeneous": "sb3_magaddpg/Intersection-Heterogeneous-v1",
    "twolane": "sb3_magaddpg/Intersection-TwoLane-v1",
    "threelane": "sb3_magaddpg/Intersection-ThreeLane-v1",
}
ALGOS = ("maddpg", "attention_maddpg", "magaddpg")
CURVE_PREFIXES = ("rollout/", "train/", "safety/")


@dataclass
class Cell:
    """One (algorithm, scenario, training seed) of the grid and where its files go."""

    algo: str
    scenario: str
    seed: int
    budget: int
    config: str
    hyperparams: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return f"{self.algo}_{self.scenario}_seed{self.seed}"

    @property
    def env_id(self) -> str:
        return SCENARIO_IDS[self.scenario]

    @property
    def run_dir(self) -> Path:
        return Path("runs") / "grid" / self.name

    @property
    def results_dir(self) -> Path:
        return Path("results") / self.name

    @property
    def model_path(self) -> Path:
        return Path("models") / f"{self.name}.zip"

    def train_command(self) -> list[str]:
        command = [sys.executable, "train_cli.py", "--algo", self.algo, "--env", self.env_id, "--seed",
                   str(self.seed), "-n", str(self.budget), "--conf-file", self.config, "-f", str(self.run_dir),
                   "--eval-freq", "-1", "--tensorboard-log", str(self.run_dir / "tb"), "--num-threads", "1",
                   "--no-progress"]
        return command + (["--hyperparams", *self.hyperparams] if self.hyperparams else [])

    def evaluate_command(self, episodes: int) -> list[str]:
        command = [sys.executable, "train_cli.py", "evaluate", "--model", str(self.model_path), "--env",
                   self.env_id, "--episodes", str(episodes), "--out", str(self.run_dir / "eval"), "--no-progress"]
        return command + (["--safety"] if self.algo == "magaddpg" else [])


def trained_model(cell: Cell) -> Path:
    """The final model rl-zoo3 saved for ``cell`` (``<run_dir>/<algo>/<env>_<n>/<env>.zip``, newest)."""
    env_name = cell.env_id.replace("/", "-")
    found = sorted((cell.run_dir / cell.algo).glob(f"{env_name}_*/{env_name}.zip"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise FileNotFoundError(f"{cell.name}: no trained model under {cell.run_dir / cell.algo}")
    return found[-1]


def finished_model(cell: Cell) -> Path | None:
    """The trained model of ``cell`` if its training ran the whole budget, else ``None``."""
    try:
        path = trained_model(cell)
        with zipfile.ZipFile(path) as archive:
            steps = json.loads(archive.read("data")).get("num_timesteps", 0)
    except (FileNotFoundError, zipfile.BadZipFile, KeyError, json.JSONDecodeError):
        return None
    return path if steps >= cell.budget else None


def lock_owner(cell: Cell) -> int | None:
    """The live process holding ``cell`` (its ``RUNNING`` file), or ``None``; a dead owner's lock is removed."""
    lock = cell.run_dir / "RUNNING"
    try:
        pid = int(lock.read_text().strip() or 0)
        os.kill(pid, 0)
    except (FileNotFoundError, ValueError):
        return None
    except ProcessLookupError:
        lock.unlink(missing_ok=True)
        return None
    except PermissionError:  # alive, another user's
        pass
    return pid


def acquire(cell: Cell) -> bool:
    """Take ``cell`` for this process (create its ``RUNNING`` file); ``False`` if another live process has it."""
    cell.run_dir.mkdir(parents=True, exist_ok=True)
    if lock_owner(cell) is not None:
        return False
    try:
        fd = os.open(cell.run_dir / "RUNNING", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return True


def export_curves(tb_dir: Path, out: Path) -> int:
    """Write the scalars of the TensorBoard logs under ``tb_dir`` to ``out`` (tag, step, value); the row count."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    rows = []
    for events in sorted(tb_dir.rglob("events.out.tfevents.*")):
        accumulator = EventAccumulator(str(events), size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in accumulator.Tags().get("scalars", []):
            if tag.startswith(CURVE_PREFIXES):
                rows += [(tag, event.step, f"{event.value:.6g}") for event in accumulator.Scalars(tag)]
    with out.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["tag", "step", "value"])
        writer.writerows(rows)
    return len(rows)


def run(command: list[str], log: Path) -> None:
    """Run ``command`` from the repository root, output appended to ``log``; raise if it fails."""
    with log.open("a") as handle:
        handle.write("$ " + " ".join(command) + "\n")
        handle.flush()
        code = subprocess.run(command, cwd=ROOT, stdout=handle, stderr=subprocess.STDOUT).returncode
    if code != 0:
        raise RuntimeError(f"{' '.join(command[1:3])} failed with exit code {code}; see {log}")


def run_cell(cell: Cell, episodes: int) -> dict:
    """Train, evaluate and file one cell; returns its ``run.json`` record."""
    cell.run_dir.mkdir(parents=True, exist_ok=True)
    log = cell.run_dir / "grid.log"
    record: dict = {"cell": cell.name, "commit": current_commit(), "budget": cell.budget, "config": cell.config,
                    "hyperparams": cell.hyperparams, "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    start = time.perf_counter()
    train, evaluate = cell.train_command(), cell.evaluate_command(episodes)
    if finished_model(cell) is None:
        run(train, log)
        record["train_seconds"] = round(time.perf_counter() - start)
    else:
        record["train_seconds"] = None  # trained before (an interrupted grid): evaluation only

    cell.model_path.parent.mkdir(exist_ok=True)
    shutil.copyfile(trained_model(cell), cell.model_path)
    run(evaluate, log)
    record["seconds"] = round(time.perf_counter() - start)
    record["commands"] = [" ".join(["python", *c[1:]]) for c in (train, evaluate)]

    cell.results_dir.mkdir(parents=True, exist_ok=True)
    for name in ("summary.json", "episodes.csv"):
        shutil.copyfile(cell.run_dir / "eval" / name, cell.results_dir / name)
    if cell.seed == 0:
        with (cell.run_dir / "eval" / "trajectories.csv").open("rb") as src, \
                gzip.open(cell.results_dir / "trajectories.csv.gz", "wb") as dst:
            shutil.copyfileobj(src, dst)
    record["curve_rows"] = export_curves(cell.run_dir / "tb", cell.results_dir / "training_curves.csv")
    (cell.results_dir / "run.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def parse_cell(name: str, budget: int, config: str, hyperparams: list[str],
               parser: argparse.ArgumentParser) -> Cell:
    """``<algo>_<scenario>_seed<k>`` as a :class:`Cell`; a parser error naming the cell if it is not one."""
    parsed = parse_run_name(name)
    if parsed is None or "+" in parsed[0]:  # "+": an ablation folder name, not a cell to train
        parser.error(f"bad cell {name!r}: expected <algo>_<scenario>_seed<k>, algo in {', '.join(ALGOS)}, "
                     f"scenario in {', '.join(SCENARIO_IDS)}")
    algo, scenario, seed = parsed
    return Cell(algo, scenario, seed, budget, config, hyperparams)


def main(argv: list[str] | None = None) -> None:
    """Run the cells of the grid given on the command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    parser.add_argument("--scenarios", nargs="+", default=["cavonly", "homogeneous", "heterogeneous"],
                        choices=list(SCENARIO_IDS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--cells", nargs="+", metavar="CELL",
                        help="explicit cells <algo>_<scenario>_seed<k>, run in this order (instead of the product "
                             "of --algos, --scenarios, --seeds)")
    parser.add_argument("--budget", type=int, default=200_000, help="agent transitions per training run")
    parser.add_argument("--config", default="zoo_configs/stable.py", help="rl-zoo3 --conf-file")
    parser.add_argument("--hyperparams", nargs="*", default=[], help="rl-zoo3 --hyperparams overrides")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2, help="cells run at once")
    parser.add_argument("--force", action="store_true", help="redo cells that have results")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = parser.parse_args(argv)
    os.chdir(ROOT)  # the cells' paths are relative to the repository root, as in the docs
    if args.jobs < 1 or args.budget < 1 or args.episodes < 1:
        parser.error("--jobs, --budget and --episodes must be positive")

    if args.cells:
        cells = [parse_cell(name, args.budget, args.config, args.hyperparams, parser) for name in args.cells]
    else:
        cells = [Cell(algo, scenario, seed, args.budget, args.config, args.hyperparams)
                 for seed in args.seeds for scenario in args.scenarios for algo in args.algos]
    todo = [c for c in cells if args.force or not (c.results_dir / "summary.json").exists()]
    print(f"{len(cells)} cells, {len(cells) - len(todo)} done already, {len(todo)} to run, {args.jobs} at a time")
    if args.dry_run:
        for cell in todo:
            print(" ".join(cell.train_command()[1:]), "&&", " ".join(cell.evaluate_command(args.episodes)[1:]))
        return
    start = time.perf_counter()
    pending, guard = list(todo), threading.Lock()

    def next_cell() -> Cell | None:
        """The first pending cell this process can take; ``None`` when the rest are done or held by others."""
        with guard:
            for cell in list(pending):
                pending.remove(cell)
                if (args.force or not (cell.results_dir / "summary.json").exists()) and acquire(cell):
                    return cell
            return None

    def worker() -> None:
        while (cell := next_cell()) is not None:
            print(f"[{time.strftime('%H:%M:%S')}] start {cell.name}", flush=True)
            try:
                record = run_cell(cell, args.episodes)
            except (RuntimeError, FileNotFoundError) as error:
                print(f"[{time.strftime('%H:%M:%S')}] FAILED {cell.name}: {error}", flush=True)
                continue
            finally:
                (cell.run_dir / "RUNNING").unlink(missing_ok=True)
            summary = json.loads((cell.results_dir / "summary.json").read_text())
            print(f"[{time.strftime('%H:%M:%S')}] done {cell.name} in {record['seconds']} s: success "
                  f"{summary['success_rate']:.2f}, collision {summary['collision_rate']:.2f} "
                  f"(grid {time.perf_counter() - start:.0f} s so far)", flush=True)

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        for future in [pool.submit(worker) for _ in range(args.jobs)]:
            future.result()


if __name__ == "__main__":
    main()
