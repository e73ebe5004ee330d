"""experiments/grid.py: cell names and commands, resuming, and the grid on a local Ray cluster with a stand-in
for train_cli.py (tests/grid_stand_in.py): cells filed, finished cells skipped, an interrupted grid resumed."""

from __future__ import annotations

import gzip
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import ray

from experiments import grid

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def cell(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> grid.Cell:
    monkeypatch.chdir(tmp_path)  # the cells' paths are relative to the repository root
    return grid.Cell("magaddpg", "twolane", 1, budget=1000, config="zoo_configs/stable.py")


def test_names_and_commands(cell: grid.Cell) -> None:
    assert cell.name == "magaddpg_twolane_seed1"
    assert cell.model_path == Path("models/magaddpg_twolane_seed1.zip")
    train = cell.train_command()
    assert train[train.index("--env") + 1] == "sb3_magaddpg/Intersection-TwoLane-v2"
    assert train[train.index("-n") + 1] == "1000" and "--hyperparams" not in train
    assert "--safety" in cell.evaluate_command(100)  # MA-GA-DDPG is evaluated with its inspector
    other = grid.Cell("maddpg", "cavonly", 0, 10, "c.py", ["actor_reg:0.0"])
    assert "--safety" not in other.evaluate_command(100)
    assert other.train_command()[-2:] == ["--hyperparams", "actor_reg:0.0"]
    resumed = cell.train_command((Path("runs/m.zip"), 400))  # an interrupted training: the rest of the budget
    assert resumed[resumed.index("-n") + 1] == "600" and resumed[resumed.index("-i") + 1] == "runs/m.zip"


def _fake_model(cell: grid.Cell, steps: int) -> Path:
    env_name = cell.env_id.replace("/", "-")
    path = cell.run_dir / cell.algo / f"{env_name}_1" / f"{env_name}.zip"
    path.parent.mkdir(parents=True)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps({"num_timesteps": steps}))
    return path


def test_only_a_model_of_the_whole_budget_counts_as_trained(cell: grid.Cell) -> None:
    assert grid.finished_model(cell) is None and grid.interrupted_model(cell) is None
    path = _fake_model(cell, steps=400)  # an interrupted run saves its model too
    assert grid.finished_model(cell) is None and grid.interrupted_model(cell) == (path, 400)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps({"num_timesteps": 1000}))
    assert grid.finished_model(cell) == path and grid.interrupted_model(cell) is None


def test_dry_run_lists_the_cells_to_run(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # main() moves to the repository root; this puts the test's cwd back
    grid.main(["--algos", "maddpg", "--scenarios", "cavonly", "threelane", "--seeds", "7", "--dry-run"])
    out = capsys.readouterr().out
    assert "2 cells" in out and "--seed 7" in out and "Intersection-ThreeLane-v2" in out


def test_explicit_cells_keep_their_order_and_bad_names_are_refused(capsys: pytest.CaptureFixture[str],
                                                                    tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    grid.main(["--cells", "magaddpg_threelane_seed4", "attention_maddpg_cavonly_seed3", "--dry-run", "--force"])
    lines = capsys.readouterr().out.splitlines()
    assert "--algo magaddpg" in lines[1] and "--seed 4" in lines[1] and "--algo attention_maddpg" in lines[2]
    with pytest.raises(SystemExit):
        grid.main(["--cells", "magaddpg_fourlane_seed0", "--dry-run"])
    assert "bad cell 'magaddpg_fourlane_seed0'" in capsys.readouterr().err


def test_bad_ray_options_are_one_line_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cells = ["--root", str(tmp_path), "--cells", "maddpg_cavonly_seed0"]
    (tmp_path / "train_cli.py").write_text("")
    for argv, message in [
        (["--address", "headnode"], "bad --address 'headnode': expected HOST:PORT of a running Ray head"),
        (["--address", "ray://10.0.0.1:10001"], "bad --address 'ray://10.0.0.1:10001'"),
        (["--address", "127.0.0.1:1"], "--address 127.0.0.1:1: no Ray head answers there"),
        (["--address", "127.0.0.1:6379", "--jobs", "4"], "--jobs sets the CPUs of a local Ray"),
        (["--jobs", "0"], "must be positive"),
    ]:
        with pytest.raises(SystemExit):
            grid.main([*cells, *argv])
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert message in err, err
    with pytest.raises(SystemExit):
        grid.main(["--root", str(tmp_path / "elsewhere"), "--dry-run"])
    assert "no train_cli.py there" in capsys.readouterr().err


# --- on a local Ray cluster, with the stand-in for train_cli.py ------------------------------------------

@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A local Ray of 2 CPUs for this module; its address, for a driver in another process to join."""
    ray.init(address="local", num_cpus=2, include_dashboard=False, object_store_memory=80 * 1024**2,
             log_to_driver=False)  # "local": a new one, even beside a cluster running on this machine
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """A checkout for the grid to run in: the stand-in as its train_cli.py."""
    shutil.copy(ROOT / "tests" / "grid_stand_in.py", tmp_path / "train_cli.py")
    return tmp_path


def _calls(root: Path) -> list[list[str]]:
    path = root / "calls.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def _trained(calls: list[list[str]], cell: str) -> list[list[str]]:
    return [c for c in calls if c[0] != "evaluate" and f"runs/grid/{cell}" in c]


def test_cells_run_on_ray_are_filed_and_a_second_run_skips_them(cluster: str, root: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    names = ["maddpg_cavonly_seed0", "magaddpg_cavonly_seed1", "attention_maddpg_cavonly_seed2"]
    trained_before = grid.Cell("attention_maddpg", "cavonly", 2, 300, "c.py")  # training finished, not evaluated
    cwd = Path.cwd()
    os.chdir(root)
    try:
        _fake_model(trained_before, steps=300)
    finally:
        os.chdir(cwd)
    argv = ["--root", str(root), "--cells", *names, "--budget", "300", "--episodes", "2", "--config", "c.py",
            "--no-ablations"]
    assert grid.main(argv) == 0
    out = capsys.readouterr()
    assert "3 cells, 0 done already, 3 to run" in out.out
    calls = _calls(root)
    assert len(_trained(calls, names[0])) == 1 and len(_trained(calls, names[1])) == 1
    assert _trained(calls, names[2]) == []  # its training had finished: evaluation only
    assert sum(c[0] == "evaluate" for c in calls) == 3
    for name in names:
        results = root / "results" / name
        summary = json.loads((results / "summary.json").read_text())
        assert summary["episodes"] == 2 and summary["model_steps"] == 300
        assert summary["safety"] == name.startswith("magaddpg")  # MA-GA-DDPG is evaluated with its inspector
        assert (root / "models" / f"{name}.zip").is_file() and (results / "episodes.csv").is_file()
        assert (results / "trajectories.csv.gz").exists() == name.endswith("seed0")
        record = json.loads((results / "run.json").read_text())
        assert record["cell"] == name and record["resumed_at_steps"] is None
        assert (record["train_seconds"] is None) == (name == names[2])
    with gzip.open(root / "results" / names[0] / "training_curves.csv.gz", "rt") as handle:
        curves = handle.read().splitlines()
    assert curves == ["tag,step,value", "rollout/mean_reward,0,0.25"]  # step 300 in the bin of 0-999
    with gzip.open(root / "results" / names[0] / "trajectories.csv.gz", "rt") as handle:
        assert handle.readline().startswith("episode,time_s")

    assert grid.main(argv) == 0  # all filed: nothing to run, Ray not even asked
    assert "3 cells, 3 done already, 0 to run" in capsys.readouterr().out
    assert len(_calls(root)) == len(calls)
    # --force redoes a filed cell: its finished training is kept, the evaluation runs again
    assert grid.main([*argv[:3], names[0], "--budget", "300", "--episodes", "2", "--force", "--no-ablations"]) == 0
    again = _calls(root)
    assert len(again) == len(calls) + 1 and again[-1][:3] == ["evaluate", "--model", f"models/{names[0]}.zip"]
    # --evaluate-only: the filed cells' committed models evaluated again (with the ablation), no training; a cell
    # not filed is left alone
    before = json.loads((root / "results" / names[1] / "run.json").read_text())
    assert grid.main(["--root", str(root), "--cells", names[1], "maddpg_cavonly_seed9", "--budget", "300",
                      "--episodes", "2", "--evaluate-only"]) == 0
    assert "2 cells, 1 filed to evaluate again" in capsys.readouterr().out
    new_calls = _calls(root)[len(again):]
    assert [c[:3] for c in new_calls] == [["evaluate", "--model", f"models/{names[1]}.zip"]] * 2
    assert "--no-safety" in new_calls[1] and (root / "results" / f"{names[1]}_no_inspector" / "summary.json").exists()
    record = json.loads((root / "results" / names[1] / "run.json").read_text())
    assert {k: v for k, v in record.items() if k != "evaluated"} == before
    assert record["evaluated"]["commit"] and len(record["evaluated"]["commands"]) == 2


def test_a_failed_cell_is_reported_and_the_others_go_on(cluster: str, root: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    names = ["maddpg_cavonly_seed3", "maddpg_threelane_seed3", "maddpg_twolane_seed3"]
    argv = ["--root", str(root), "--cells", *names, "--budget", "50", "--episodes", "1", "--hyperparams", "x:1"]
    stand_in = (root / "train_cli.py").read_text()
    stand_in = stand_in.replace("def train(args: list[str]) -> int:\n", "def train(args: list[str]) -> int:\n"
                                "    if 'ThreeLane' in str(option(args, '--env')):\n        return 3\n")
    stand_in = stand_in.replace('    (out / "summary.json").write_text(json.dumps(summary))\n',
                                '    (out / "summary.json").write_text("{" if "TwoLane" in str(option(args, "--env")) '
                                'else json.dumps(summary))\n')
    (root / "train_cli.py").write_text(stand_in)
    assert grid.main(argv) == 2
    captured = capsys.readouterr()
    assert "FAILED maddpg_threelane_seed3: train_cli.py --algo failed with exit code 3" in captured.out
    assert "FAILED maddpg_twolane_seed3: json.decoder.JSONDecodeError" in captured.out  # raised in the task
    assert "2 of 3 cells failed" in captured.err
    assert (root / "results" / "maddpg_cavonly_seed3" / "summary.json").is_file()
    assert not (root / "results" / "maddpg_threelane_seed3").exists()


def test_ctrl_c_saves_the_training_and_a_rerun_resumes_it(cluster: str, root: Path) -> None:
    name, budget = "maddpg_cavonly_seed0", 100_000
    (root / "SLOW").touch()  # the stand-in trains 200 steps/s: the budget takes minutes
    command = [sys.executable, str(ROOT / "experiments" / "grid.py"), "--address", cluster, "--root", str(root),
               "--cells", name, "--budget", str(budget), "--episodes", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    driver = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    log = root / "runs" / "grid" / name / "grid.log"
    deadline = time.monotonic() + 60
    while not (log.exists() and "training from 0" in log.read_text()):
        assert driver.poll() is None and time.monotonic() < deadline, driver.communicate()[0][-3000:]
        time.sleep(0.2)
    time.sleep(1.0)
    driver.send_signal(signal.SIGINT)
    output, _ = driver.communicate(timeout=60)
    assert driver.returncode == 130, output[-3000:]
    assert "rerun the same command to resume" in output
    saved = grid.Cell("maddpg", "cavonly", 0, budget, "zoo_configs/stable.py")
    cwd = Path.cwd()
    os.chdir(root)
    try:
        interrupted = grid.interrupted_model(saved)
    finally:
        os.chdir(cwd)
    assert interrupted is not None, log.read_text()  # the model saved on the way out, with its buffer
    model, steps = interrupted
    assert (root / model).parent.joinpath("replay_buffer.pkl").is_file() and "Interrupted at" in log.read_text()
    assert not (root / "results" / name).exists()

    (root / "SLOW").unlink()
    assert grid.main(["--root", str(root), "--cells", name, "--budget", str(budget), "--episodes", "1"]) == 0
    resumed = _trained(_calls(root), name)[-1]
    assert resumed[resumed.index("-i") + 1] == str(model) and resumed[resumed.index("-n") + 1] == str(budget - steps)
    record = json.loads((root / "results" / name / "run.json").read_text())
    assert record["resumed_at_steps"] == steps
    assert json.loads((root / "results" / name / "summary.json").read_text())["model_steps"] == budget


def test_a_tagged_grid_files_apart_evaluates_on_its_seeds_and_runs_the_ablations(cluster: str, root: Path) -> None:
    # pilots: results/<tag>/<cell>, validation scenarios, and each model's named ablation beside it
    names = ["magaddpg_cavonly_seed0", "attention_maddpg_cavonly_seed0", "maddpg_cavonly_seed0"]
    argv = ["--root", str(root), "--cells", *names, "--budget", "300", "--episodes", "2", "--config", "c.py",
            "--tag", "pilots/fade", "--eval-seed", "20000000", "--ablations", "--env-kwargs",
            "safety_correction_penalty:0.5"]
    assert grid.main(argv) == 0
    calls = _calls(root)
    train = [c for c in calls if c[0] != "evaluate"]
    assert len(train) == 3 and all(c[c.index("--env-kwargs") + 1] == "safety_correction_penalty:0.5" for c in train)
    tagged = root / "results" / "pilots" / "fade"
    for name in names:
        summary = json.loads((tagged / name / "summary.json").read_text())
        assert summary["first_seed"] == "20000000" and summary["safety"] == name.startswith("magaddpg")
        assert (root / "models" / "pilots" / "fade" / f"{name}.zip").is_file()
        assert not (root / "results" / name).exists()
    without = json.loads((tagged / "magaddpg_cavonly_seed0_no_inspector" / "summary.json").read_text())
    with_inspector = json.loads((tagged / "attention_maddpg_cavonly_seed0_with_inspector" / "summary.json").read_text())
    assert not without["safety"] and with_inspector["safety"] and without["first_seed"] == "20000000"
    assert sorted(p.name for p in tagged.iterdir()) == sorted([*names, "magaddpg_cavonly_seed0_no_inspector",
                                                               "attention_maddpg_cavonly_seed0_with_inspector"])
    record = json.loads((tagged / names[0] / "run.json").read_text())
    assert len(record["commands"]) == 3 and "--no-safety" in record["commands"][2]
    with pytest.raises(SystemExit):
        grid.main([*argv[:-2], "--tag", "../elsewhere", "--dry-run"])
