"""The experiment grid of docs/results.md on Ray: train, evaluate and file every (algorithm, scenario, seed) cell.

One cell is ``<algo>_<scenario>_seed<k>``. For each cell, in order:

1. train with ``python train_cli.py --algo <algo> --env <scenario id> --seed <k> -n <budget> --conf-file
   <config>`` into ``runs/grid/<cell>/`` (TensorBoard logs in ``runs/grid/<cell>/tb``);
2. copy the final model to ``models/<cell>.zip``, without its optimizers' state (the archive committed for
   evaluation, half the size: ``sb3_magaddpg.maddpg.archive.evaluation_copy``; the full one stays in ``runs/``);
3. evaluate it on the 100 unseen scenarios (``python train_cli.py evaluate --episodes 100``; MA-GA-DDPG with
   ``--safety``, its inspector being part of the method) into ``runs/grid/<cell>/eval``, and (``--ablations``, on
   by default) its named ablation on the same scenarios: MA-GA-DDPG without its inspector, Attention-MADDPG with
   one, filed as ``results/<cell>_no_inspector/`` and ``results/<cell>_with_inspector/``;
4. file the small outputs in ``results/<cell>/``: ``summary.json``, ``episodes.csv``, the training curves
   exported from TensorBoard (``training_curves.csv.gz``: tag, step, value, averaged over bins of 1000
   transitions), ``trajectories.csv.gz`` for seed 0
   only (the others stay in ``runs/``), and ``run.json`` (the commands, the commit, wall time).

Every cell is a Ray task of one CPU (``--cpus-per-cell``); Ray's scheduler hands each cell to one worker, so
there is no lock file. By default the grid starts a local Ray with ``--jobs`` CPUs (2: one cell per core, each
training with one torch thread) and stops it at the end; ``--address HOST:PORT`` joins a running cluster
instead (``ray start --head`` on one host prints that address, ``ray start --address HOST:PORT`` adds the
others), whose CPUs decide how many cells run at once.

The driver skips the cells whose ``results/<cell>/summary.json`` exists (``--force`` evaluates them again), so a
rerun of the same command resumes the grid. ``--evaluate-only`` evaluates the filed cells again with their committed
``models/<cell>.zip`` (after a change of the inspector or the evaluation): steps 3-4 without the training, the
curves kept, and ``run.json`` keeps the training's record and adds the new evaluation's (``evaluated``: commit,
commands, wall time). Inside a cell, a training that ran its whole budget (a model of
``num_timesteps >= budget``) goes straight to its evaluation, and one that was interrupted continues from the
model and replay buffer it saved (``-i``, the rest of the budget). Ctrl-C (or SIGTERM) cancels the cells: the
queued ones never start, a running training gets SIGTERM and saves its model and replay buffer (as
``train_cli.py`` does on Ctrl-C), the driver waits for them, then shuts Ray down; a second Ctrl-C stops at once
(a training still saving its buffer may then lose it). A cell that fails is reported and the others go on.

Where the files go: a task writes ``runs/grid/<cell>/``, ``models/<cell>.zip`` and ``results/<cell>/`` under
``--root`` (default: this checkout) on the host that runs it, with that host's ``train_cli.py``. On a cluster
of several hosts every host needs the checkout at that path with the same Python environment, and ``--root``
on a file system they all share (NFS or the like), or ``results/`` and ``runs/grid/`` copied back to the
driver's host before a rerun: the driver skips only the cells whose results it can see, and a cell resumes
only where its saved model is.

    python experiments/grid.py                                    # 3 algorithms x 3 traffic modes x seeds 0-4
    python experiments/grid.py --scenarios twolane threelane --seeds 0 1 2
    python experiments/grid.py --algos magaddpg --scenarios heterogeneous --seeds 0 1 2 --budget 150000 \
        --tag pilots/fade --eval-seed 20000000 --hyperparams "inspector_schedule:'fade:0.2:0.6'"   # a pilot
    python experiments/grid.py --address 10.0.0.1:6379 ...   # on a running Ray cluster
    python experiments/grid.py --dry-run ...                 # print the commands only
    python experiments/grid.py --algos magaddpg --evaluate-only  # the committed models evaluated again
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import ray
from tqdm import tqdm

from sb3_magaddpg.evaluation.cli import current_commit
from sb3_magaddpg.evaluation.runs import SCENARIO_IDS, parse_run_name
from sb3_magaddpg.maddpg.archive import evaluation_copy

ROOT = Path(__file__).resolve().parent.parent
ALGOS = ("maddpg", "attention_maddpg", "magaddpg")
# the named ablations (--ablations): the variant folder suffix and the evaluate flag
ABLATIONS = {"magaddpg": ("no_inspector", "--no-safety"), "attention_maddpg": ("with_inspector", "--safety")}
CURVE_PREFIXES = ("rollout/", "train/", "safety/")
CURVE_CONSTANT = ("train/learning_rate",)
CURVE_BIN = 1000  # agent transitions per row of training_curves.csv.gz


@dataclass
class Cell:
    """One (algorithm, scenario, training seed) of the grid and where its files go."""

    algo: str
    scenario: str
    seed: int
    budget: int
    config: str
    hyperparams: list[str] = field(default_factory=list)
    env_kwargs: list[str] = field(default_factory=list)  # rl-zoo3 --env-kwargs of the training env
    tag: str = ""  # a sub-folder of runs/grid/, results/ and models/ for cells outside the grid's tables (pilots)
    eval_seed: int | None = None  # the evaluation's first scenario seed (None: the unseen test scenarios)
    ablation: bool = False  # also the named ablation evaluation (ABLATIONS)
    evaluate_only: bool = False  # the committed model evaluated again, no training (--evaluate-only)

    @property
    def name(self) -> str:
        return f"{self.algo}_{self.scenario}_seed{self.seed}"

    def _under(self, folder: str) -> Path:
        return Path(folder) / self.tag if self.tag else Path(folder)

    @property
    def env_id(self) -> str:
        return SCENARIO_IDS[self.scenario]

    @property
    def run_dir(self) -> Path:
        return self._under("runs/grid") / self.name

    @property
    def results_dir(self) -> Path:
        return self._under("results") / self.name

    @property
    def model_path(self) -> Path:
        return self._under("models") / f"{self.name}.zip"

    @property
    def ablation_dir(self) -> Path | None:
        """``results/<cell>_<variant>`` of the cell's ablation (``None``: the algorithm has none)."""
        variant = ABLATIONS.get(self.algo)
        return None if variant is None else self.results_dir.with_name(f"{self.name}_{variant[0]}")

    def train_command(self, resume: tuple[Path, int] | None = None) -> list[str]:
        """The training command; ``resume = (model, steps)`` continues that model for the rest of the budget."""
        steps = self.budget if resume is None else self.budget - resume[1]
        command = [sys.executable, "train_cli.py", "--algo", self.algo, "--env", self.env_id, "--seed",
                   str(self.seed), "-n", str(steps), "--conf-file", self.config, "-f", str(self.run_dir),
                   "--eval-freq", "-1", "--tensorboard-log", str(self.run_dir / "tb"), "--num-threads", "1",
                   "--no-progress"]
        command += [] if resume is None else ["-i", str(resume[0])]
        command += ["--env-kwargs", *self.env_kwargs] if self.env_kwargs else []
        return command + (["--hyperparams", *self.hyperparams] if self.hyperparams else [])

    def evaluate_command(self, episodes: int, ablation: bool = False) -> list[str]:
        """The evaluation command of the cell's model (``models/<cell>.zip``) on ``episodes`` unseen scenarios.

        ``ablation``: the named ablation's instead (:data:`ABLATIONS`), into ``<run_dir>/eval_<variant>``.
        """
        variant, flag = ABLATIONS[self.algo] if ablation else ("", "--safety" if self.algo == "magaddpg" else "")
        out = self.run_dir / (f"eval_{variant}" if ablation else "eval")
        command = [sys.executable, "train_cli.py", "evaluate", "--model", str(self.model_path), "--env",
                   self.env_id, "--episodes", str(episodes), "--out", str(out), "--no-progress"]
        command += [] if self.eval_seed is None else ["--seed", str(self.eval_seed)]
        return command + ([flag] if flag else [])


def trained_model(cell: Cell) -> Path:
    """The final model rl-zoo3 saved for ``cell`` (``<run_dir>/<algo>/<env>_<n>/<env>.zip``, newest)."""
    env_name = cell.env_id.replace("/", "-")
    found = sorted((cell.run_dir / cell.algo).glob(f"{env_name}_*/{env_name}.zip"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise FileNotFoundError(f"{cell.name}: no trained model under {cell.run_dir / cell.algo}")
    return found[-1]


def saved_steps(cell: Cell) -> tuple[Path, int] | None:
    """The newest model of ``cell`` and its ``num_timesteps``; ``None`` if there is none (or it is unreadable)."""
    try:
        path = trained_model(cell)
        with zipfile.ZipFile(path) as archive:
            return path, int(json.loads(archive.read("data")).get("num_timesteps", 0))
    except (FileNotFoundError, zipfile.BadZipFile, KeyError, ValueError, TypeError):
        return None


def finished_model(cell: Cell) -> Path | None:
    """The trained model of ``cell`` if its training ran the whole budget, else ``None``."""
    saved = saved_steps(cell)
    return saved[0] if saved is not None and saved[1] >= cell.budget else None


def interrupted_model(cell: Cell) -> tuple[Path, int] | None:
    """``(model, steps)`` of a training of ``cell`` that stopped before its budget (saved on Ctrl-C / SIGTERM)."""
    saved = saved_steps(cell)
    return saved if saved is not None and 0 < saved[1] < cell.budget else None


def export_curves(tb_dir: Path, out: Path, width: int = CURVE_BIN) -> int:
    """Write the scalars of the TensorBoard logs under ``tb_dir`` to ``out`` (gzipped CSV: tag, step, value).

    Each tag's values are averaged over bins of ``width`` agent transitions (``step`` is the bin's first one):
    SB3 logs every episode, 4-5k rows per tag over 480k transitions, ten times what a curve needs; a constant
    tag (``train/learning_rate``) is left out. Returns the row count.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    bins: dict[tuple[str, int], list[float]] = {}
    for events in sorted(tb_dir.rglob("events.out.tfevents.*")):
        accumulator = EventAccumulator(str(events), size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in accumulator.Tags().get("scalars", []):
            if tag.startswith(CURVE_PREFIXES) and tag not in CURVE_CONSTANT:
                for event in accumulator.Scalars(tag):
                    bins.setdefault((tag, event.step // width * width), []).append(event.value)
    with gzip.open(out, "wt", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["tag", "step", "value"])
        writer.writerows((tag, step, f"{sum(v) / len(v):.6g}") for (tag, step), v in sorted(bins.items()))
    return len(bins)


def run(command: list[str], log: Path) -> None:
    """Run ``command`` from the current folder, output appended to ``log``; raise if it fails.

    The command runs in a session of its own, so a Ctrl-C at a terminal reaches only the grid's driver. If this
    process is interrupted (``KeyboardInterrupt``: the driver cancelled the cell), the command gets SIGTERM, on
    which ``train_cli.py`` saves the model and the replay buffer, and is waited for before the interrupt goes on.
    """
    with log.open("a") as handle:
        handle.write("$ " + " ".join(command) + "\n")
        handle.flush()
        process = subprocess.Popen(command, stdout=handle, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            while process.poll() is None:  # not a blocking wait: the interrupt comes in between
                time.sleep(0.2)
        except BaseException:
            process.send_signal(signal.SIGTERM)
            process.wait()
            raise
    if process.returncode != 0:
        raise RuntimeError(f"{' '.join(command[1:3])} failed with exit code {process.returncode}; see {log}")


def run_cell(cell: Cell, episodes: int) -> dict:
    """Train, evaluate and file one cell; returns its ``run.json`` record."""
    cell.run_dir.mkdir(parents=True, exist_ok=True)
    log = cell.run_dir / "grid.log"
    if cell.evaluate_only:
        return reevaluate_cell(cell, episodes, log)
    record: dict = {"cell": cell.name, "commit": current_commit(), "budget": cell.budget, "config": cell.config,
                    "hyperparams": cell.hyperparams, "env_kwargs": cell.env_kwargs,
                    "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    start = time.perf_counter()
    resume = interrupted_model(cell)
    train = cell.train_command(resume)
    record["resumed_at_steps"] = None if resume is None else resume[1]
    if finished_model(cell) is None:
        run(train, log)
        record["train_seconds"] = round(time.perf_counter() - start)
    else:
        record["train_seconds"] = None  # trained before (an interrupted grid): evaluation only

    cell.model_path.parent.mkdir(parents=True, exist_ok=True)
    evaluation_copy(trained_model(cell), cell.model_path)
    commands = [train, *evaluate_cell(cell, episodes, log)]
    record["seconds"] = round(time.perf_counter() - start)
    record["commands"] = [" ".join(["python", *c[1:]]) for c in commands]

    file_evaluation(cell)
    record["curve_rows"] = export_curves(cell.run_dir / "tb", cell.results_dir / "training_curves.csv.gz")
    (cell.results_dir / "run.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def evaluate_cell(cell: Cell, episodes: int, log: Path) -> list[list[str]]:
    """Step 3: evaluate ``models/<cell>.zip`` and, where the cell has one, its named ablation; the commands."""
    commands = [cell.evaluate_command(episodes)]
    run(commands[0], log)
    ablation = cell.ablation_dir if cell.ablation else None
    if ablation is not None:  # the same model on the same scenarios, the inspector switched
        commands.append(cell.evaluate_command(episodes, ablation=True))
        run(commands[-1], log)
        ablation.mkdir(parents=True, exist_ok=True)
        for name in ("summary.json", "episodes.csv"):
            shutil.copyfile(cell.run_dir / f"eval_{ABLATIONS[cell.algo][0]}" / name, ablation / name)
    return commands


def file_evaluation(cell: Cell) -> None:
    """Step 4's evaluation files: ``summary.json``, ``episodes.csv`` and, for seed 0, the trajectories."""
    cell.results_dir.mkdir(parents=True, exist_ok=True)
    for name in ("summary.json", "episodes.csv"):
        shutil.copyfile(cell.run_dir / "eval" / name, cell.results_dir / name)
    if cell.seed == 0:
        with (cell.run_dir / "eval" / "trajectories.csv").open("rb") as src, \
                gzip.open(cell.results_dir / "trajectories.csv.gz", "wb") as dst:
            shutil.copyfileobj(src, dst)


def reevaluate_cell(cell: Cell, episodes: int, log: Path) -> dict:
    """``--evaluate-only``: the committed model evaluated and filed again; ``run.json`` gains ``evaluated``."""
    record_path = cell.results_dir / "run.json"
    if not cell.model_path.is_file() or not record_path.is_file():
        raise FileNotFoundError(f"{cell.name}: --evaluate-only needs a filed cell ({cell.model_path} and "
                                f"{record_path}); train it first")
    record = json.loads(record_path.read_text())
    start = time.perf_counter()
    commands = evaluate_cell(cell, episodes, log)
    file_evaluation(cell)
    record["evaluated"] = {"commit": current_commit(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                           "seconds": round(time.perf_counter() - start),
                           "commands": [" ".join(["python", *c[1:]]) for c in commands]}
    record_path.write_text(json.dumps(record, indent=2) + "\n")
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


def cell_task(cell: Cell, episodes: int, root: str) -> dict[str, Any]:
    """One cell in a Ray worker: run it from ``root``; its ``run.json`` record and summary, or the error.

    A failed command or a missing file is a result (``error``), not an exception, so the grid goes on; an
    interrupt (the cell cancelled) propagates once the running command has stopped.
    """
    os.chdir(root)  # a worker runs one task at a time: the cell's relative paths are the docs' ones
    if signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, signal.SIG_DFL):
        # a worker of a Ray started in the background ignores SIGINT, and Ray's cancel (a simulated SIGINT) then
        # does nothing: the cell could not be stopped
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        record = run_cell(cell, episodes)
    except (RuntimeError, OSError, ValueError) as error:
        return {"cell": cell.name, "error": str(error)}
    return {"cell": cell.name, "record": record,
            "summary": json.loads((cell.results_dir / "summary.json").read_text())}


def check_address(address: str) -> str | None:
    """``None`` if ``address`` names a reachable Ray head (``HOST:PORT``, or ``auto``), else the one-line error.

    Ray itself retries an address where nothing answers for minutes; a TCP connection tells at once.
    """
    if address == "auto":
        return None
    host, _, port = address.rpartition(":")
    if "://" in address or not host or not port.isdigit() or not 0 < int(port) < 65536:
        return (f"bad --address {address!r}: expected HOST:PORT of a running Ray head (the address `ray start "
                "--head` prints, e.g. 10.0.0.1:6379) or auto")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as error:
        return f"--address {address}: no Ray head answers there ({error.strerror or error})"
    return None


def start_ray(address: str | None, jobs: int) -> bool:
    """Connect to the cluster at ``address``, or start a local Ray of ``jobs`` CPUs; ``False`` if this process
    was connected already (then the caller leaves it running)."""
    if ray.is_initialized():
        return False
    if address is None:
        # "local": a new Ray, also where a cluster runs on this machine (ray.init would join that one)
        ray.init(address="local", num_cpus=jobs, include_dashboard=False)
    else:
        ray.init(address=address)
    return True


def run_cells(cells: list[Cell], episodes: int, root: Path, cpus_per_cell: float) -> int:
    """Run ``cells`` as Ray tasks on the connected cluster, a progress bar of the cells done; the failed count.

    :raises KeyboardInterrupt: on Ctrl-C, after the cells were cancelled and the running ones have stopped
        (their training saved); a second Ctrl-C while waiting for them force-stops the tasks
    """
    task = ray.remote(cell_task).options(num_cpus=cpus_per_cell, max_retries=0)
    names = {task.remote(cell, episodes, str(root)): cell.name for cell in cells}
    pending = list(names)
    failed, start = 0, time.perf_counter()
    with tqdm(total=len(cells), unit="cell", desc="grid", dynamic_ncols=True) as bar:
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)  # a timeout lets Ctrl-C in
                for ref in done:
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as error:  # a bug in the task, or its worker or host lost
                        result = {"cell": names[ref], "error": str(error).strip().splitlines()[-1]}
                    stamp = time.strftime("%H:%M:%S")
                    if "error" in result:
                        failed += 1
                        bar.write(f"[{stamp}] FAILED {result['cell']}: {result['error']}")
                    else:
                        summary = result["summary"]
                        bar.write(f"[{stamp}] done {result['cell']} in {result['record']['seconds']} s: success "
                                  f"{summary['success_rate']:.2f}, collision {summary['collision_rate']:.2f} "
                                  f"(grid {time.perf_counter() - start:.0f} s so far)")
                    bar.update()
        except KeyboardInterrupt:
            bar.write(f"interrupted: cancelling {len(pending)} cells; the running ones save their training "
                      "(Ctrl-C again to stop at once)")
            for ref in pending:
                ray.cancel(ref)
            try:
                while pending:
                    _, pending = ray.wait(pending, num_returns=len(pending), timeout=1.0)
            except KeyboardInterrupt:
                for ref in pending:
                    ray.cancel(ref, force=True)
            raise
    return failed


def _interrupt(signum: int, frame: object) -> None:
    """A signal handler that stops the driver the way Ctrl-C does."""
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    """Run the cells of the grid given on the command line (see the module docstring); the failed count."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    parser.add_argument("--scenarios", nargs="+", default=["cavonly", "homogeneous", "heterogeneous"],
                        choices=list(SCENARIO_IDS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--cells", nargs="+", metavar="CELL",
                        help="explicit cells <algo>_<scenario>_seed<k>, run in this order (instead of the product "
                             "of --algos, --scenarios, --seeds)")
    parser.add_argument("--budget", type=int, default=300_000, help="agent transitions per training run "
                        "(the training curves have flattened by then: docs/results.md, 'Budget')")
    parser.add_argument("--config", default="zoo_configs/stable.py", help="rl-zoo3 --conf-file")
    parser.add_argument("--hyperparams", nargs="*", default=[], help="rl-zoo3 --hyperparams overrides")
    parser.add_argument("--env-kwargs", nargs="*", default=[],
                        help="rl-zoo3 --env-kwargs of the training env (e.g. hv_arrival_rate:0.5; MA-GA-DDPG's "
                             "correction penalty is its hyperparameter correction_penalty)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--ablations", action=argparse.BooleanOptionalAction, default=True,
                        help="also evaluate each model's named ablation: MA-GA-DDPG without its inspector "
                             "(results/<cell>_no_inspector), Attention-MADDPG with one (<cell>_with_inspector)")
    parser.add_argument("--tag", default="", help="sub-folder of runs/grid/, results/ and models/ for cells outside "
                                                  "the tables (pilots): results/<tag>/<cell>")
    parser.add_argument("--eval-seed", type=int, help="first evaluation scenario seed (default: the unseen test "
                                                      "scenarios; pilots choose on others, e.g. 20000000)")
    parser.add_argument("--jobs", type=int, help="CPUs of the local Ray, so cells at once (default 2); not with "
                        "--address, where the cluster's CPUs decide")
    parser.add_argument("--address", help="HOST:PORT of a running Ray cluster's head to run the cells on (default: "
                                          "a local Ray, stopped at the end)")
    parser.add_argument("--cpus-per-cell", type=float, default=1.0, help="CPUs Ray reserves for each cell")
    parser.add_argument("--root", default=str(ROOT), help="the checkout whose train_cli.py runs the cells and where "
                                                          "runs/, models/, results/ are written (default: this one)")
    parser.add_argument("--force", action="store_true",
                        help="redo cells that have results (a training that ran its budget is kept: evaluated again)")
    parser.add_argument("--evaluate-only", action="store_true",
                        help="evaluate the filed cells again with their committed models/<cell>.zip (no training; "
                             "run.json gains the new evaluation's record)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = parser.parse_args(argv)
    if (args.jobs is not None and args.jobs < 1) or args.budget < 1 or args.episodes < 1 or args.cpus_per_cell <= 0:
        parser.error("--jobs, --budget, --episodes and --cpus-per-cell must be positive")
    if args.address is not None and args.jobs is not None:
        parser.error("--jobs sets the CPUs of a local Ray; with --address the cluster's CPUs decide")
    root = Path(args.root).resolve()
    if not (root / "train_cli.py").is_file():
        parser.error(f"--root {args.root}: no train_cli.py there (expected a checkout of the project)")

    if args.cells:
        cells = [parse_cell(name, args.budget, args.config, args.hyperparams, parser) for name in args.cells]
    else:
        cells = [Cell(algo, scenario, seed, args.budget, args.config, args.hyperparams)
                 for seed in args.seeds for scenario in args.scenarios for algo in args.algos]
    if args.tag and (Path(args.tag).is_absolute() or ".." in Path(args.tag).parts):
        parser.error(f"--tag {args.tag!r}: a relative sub-folder name (e.g. pilots/fade)")
    cells = [replace(c, tag=args.tag, eval_seed=args.eval_seed, ablation=args.ablations, env_kwargs=args.env_kwargs,
                     evaluate_only=args.evaluate_only) for c in cells]
    filed = [(root / c.results_dir / "summary.json").exists() for c in cells]
    if args.evaluate_only:  # the filed cells only, each evaluated again
        todo = [c for c, done in zip(cells, filed, strict=True) if done]
    else:
        todo = [c for c, done in zip(cells, filed, strict=True) if args.force or not done]
    where = f"on the Ray cluster at {args.address}" if args.address else f"on a local Ray of {args.jobs or 2} CPUs"
    if args.evaluate_only:
        print(f"{len(cells)} cells, {len(todo)} filed to evaluate again {where}", flush=True)
    else:
        print(f"{len(cells)} cells, {len(cells) - len(todo)} done already, {len(todo)} to run {where}", flush=True)
    if args.dry_run:
        for cell in todo:
            commands = [] if cell.evaluate_only else [cell.train_command()]
            commands.append(cell.evaluate_command(args.episodes))
            if cell.ablation and cell.algo in ABLATIONS:
                commands.append(cell.evaluate_command(args.episodes, ablation=True))
            print(" && ".join(" ".join(c[1:]) for c in commands))
        return 0
    if not todo:
        return 0
    if args.address is not None and (error := check_address(args.address)) is not None:
        parser.error(error)
    # Ctrl-C and SIGTERM both stop the grid cleanly (also when started in the background, where SIGINT is ignored):
    # killed outright, the driver would take the local Ray down and the trainings with it, before they saved
    previous = {signum: signal.signal(signum, _interrupt) for signum in (signal.SIGINT, signal.SIGTERM)}
    started = False
    try:
        started = start_ray(args.address, args.jobs or 2)
        failed = run_cells(todo, args.episodes, root, args.cpus_per_cell)
    except KeyboardInterrupt:
        print("stopped: rerun the same command to resume", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if started:
            ray.shutdown()
    if failed:
        print(f"{failed} of {len(todo)} cells failed: see their runs/grid/<cell>/grid.log", file=sys.stderr)
    return failed


if __name__ == "__main__":
    sys.exit(1 if main() else 0)
