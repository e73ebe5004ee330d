"""experiments/grid.py: cell names and commands, the RUNNING locks shared by grid processes, resuming."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from experiments import grid


@pytest.fixture
def cell(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> grid.Cell:
    monkeypatch.chdir(tmp_path)  # the cells' paths are relative to the repository root
    return grid.Cell("magaddpg", "twolane", 1, budget=1000, config="zoo_configs/stable.py")


def test_names_and_commands(cell: grid.Cell) -> None:
    assert cell.name == "magaddpg_twolane_seed1"
    assert cell.model_path == Path("models/magaddpg_twolane_seed1.zip")
    train = cell.train_command()
    assert train[train.index("--env") + 1] == "sb3_magaddpg/Intersection-TwoLane-v1"
    assert train[train.index("-n") + 1] == "1000" and "--hyperparams" not in train
    assert "--safety" in cell.evaluate_command(100)  # MA-GA-DDPG is evaluated with its inspector
    other = grid.Cell("maddpg", "cavonly", 0, 10, "c.py", ["actor_reg:0.0"])
    assert "--safety" not in other.evaluate_command(100)
    assert other.train_command()[-2:] == ["--hyperparams", "actor_reg:0.0"]


def test_a_live_lock_is_respected_and_a_dead_one_cleared(cell: grid.Cell) -> None:
    assert grid.acquire(cell) and grid.lock_owner(cell) == os.getpid()
    assert not grid.acquire(cell)  # held (by this live process)
    (cell.run_dir / "RUNNING").unlink()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (cell.run_dir / "RUNNING").write_text(dead.stdout.strip())
    assert grid.lock_owner(cell) is None and not (cell.run_dir / "RUNNING").exists()
    assert grid.acquire(cell)


def _fake_model(cell: grid.Cell, steps: int) -> Path:
    env_name = cell.env_id.replace("/", "-")
    path = cell.run_dir / cell.algo / f"{env_name}_1" / f"{env_name}.zip"
    path.parent.mkdir(parents=True)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps({"num_timesteps": steps}))
    return path


def test_only_a_model_of_the_whole_budget_counts_as_trained(cell: grid.Cell) -> None:
    assert grid.finished_model(cell) is None
    path = _fake_model(cell, steps=400)  # an interrupted run saves its model too
    assert grid.finished_model(cell) is None
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps({"num_timesteps": 1000}))
    assert grid.finished_model(cell) == path


def test_dry_run_lists_the_cells_to_run(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # main() moves to the repository root; this puts the test's cwd back
    grid.main(["--algos", "maddpg", "--scenarios", "cavonly", "threelane", "--seeds", "7", "--dry-run"])
    out = capsys.readouterr().out
    assert "2 cells" in out and "--seed 7" in out and "Intersection-ThreeLane-v1" in out


def test_explicit_cells_keep_their_order_and_bad_names_are_refused(capsys: pytest.CaptureFixture[str],
                                                                    tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    grid.main(["--cells", "magaddpg_threelane_seed4", "attention_maddpg_cavonly_seed3", "--dry-run"])
    lines = capsys.readouterr().out.splitlines()
    assert "--algo magaddpg" in lines[1] and "--seed 4" in lines[1] and "--algo attention_maddpg" in lines[2]
    with pytest.raises(SystemExit):
        grid.main(["--cells", "magaddpg_fourlane_seed0", "--dry-run"])
    assert "bad cell 'magaddpg_fourlane_seed0'" in capsys.readouterr().err
