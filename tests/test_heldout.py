"""experiments/heldout.py: which models are checked, the sampling-error rule, a resumable run through the stand-in
train_cli.py (tests/grid_stand_in.py), and its refusals."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import pytest

from experiments import heldout
from experiments.heldout import Check

ROOT = Path(__file__).resolve().parent.parent


def test_agreement_is_a_difference_within_two_standard_errors() -> None:
    close = Check("magaddpg_cavonly_seed0", filed=0.80, held_out=0.72, episodes=100)
    assert close.tolerance == pytest.approx(1.96 * (0.8 * 0.2 / 100 + 0.72 * 0.28 / 100) ** 0.5)
    assert close.agrees  # 0.08 < 0.117
    assert not Check("c", filed=0.80, held_out=0.60, episodes=100).agrees  # 0.20 > 0.123
    assert Check("c", filed=1.0, held_out=1.0, episodes=100).agrees
    assert Check("c", filed=1.0, held_out=0.99, episodes=100).agrees  # 0.01 within 0.0195
    assert not Check("c", filed=1.0, held_out=0.95, episodes=100).agrees  # 0.05 beyond 0.043


def a_root(tmp_path: Path, cells: dict[str, float]) -> Path:
    """A checkout with the stand-in train_cli.py, a model and a filed summary per cell."""
    shutil.copy(ROOT / "tests" / "grid_stand_in.py", tmp_path / "train_cli.py")
    for cell, success in cells.items():
        (tmp_path / "models").mkdir(exist_ok=True)
        with zipfile.ZipFile(tmp_path / "models" / f"{cell}.zip", "w") as archive:
            archive.writestr("data", json.dumps({"num_timesteps": 300}))
        (tmp_path / "results" / cell).mkdir(parents=True)
        (tmp_path / "results" / cell / "summary.json").write_text(json.dumps({"episodes": 4, "success_rate": success}))
    return tmp_path


def test_the_committed_grid_models_of_the_algorithm_are_checked(tmp_path: Path) -> None:
    root = a_root(tmp_path, {"magaddpg_cavonly_seed0": 0.75, "magaddpg_heterogeneous_seed1": 0.0,
                             "maddpg_cavonly_seed0": 0.5})
    (root / "models" / "magaddpg_heterogeneous_seed0_100k.zip").write_bytes(b"")  # not a grid cell
    (root / "models" / "magaddpg_homogeneous_seed0.zip").write_bytes(b"")  # no filed summary
    assert heldout.committed_cells(root, ["magaddpg"]) == ["magaddpg_cavonly_seed0", "magaddpg_heterogeneous_seed1"]

    failed = heldout.main(["--root", str(root), "--episodes", "4", "--jobs", "2"])
    assert failed == 1  # the stand-in succeeds in 0.75: agrees with 0.75, not with 0.0 (tolerance 0.42)
    report = json.loads((root / "results" / "heldout" / "heldout.json").read_text())
    assert [c["cell"] for c in report["checks"]] == ["magaddpg_cavonly_seed0", "magaddpg_heterogeneous_seed1"]
    assert [c["agrees"] for c in report["checks"]] == [True, False] and report["seed"] == heldout.HELD_OUT_SEED
    assert [r["cell"] for r in report["references"]] == ["fcfs, cavonly", "fcfs, heterogeneous"]
    calls = [json.loads(line) for line in (root / "calls.jsonl").read_text().splitlines()]
    models = [c for c in calls if "--model" in c]
    assert len(models) == 2 and all(c[c.index("--seed") + 1] == "10000100" for c in models)
    references = sorted((c[c.index("--env") + 1], c[c.index("--seed") + 1]) for c in calls if "--policy" in c)
    assert references == [("sb3_magaddpg/Intersection-CAVOnly-v2", "10000000"),
                          ("sb3_magaddpg/Intersection-CAVOnly-v2", "10000100"),
                          ("sb3_magaddpg/Intersection-Heterogeneous-v2", "10000000"),
                          ("sb3_magaddpg/Intersection-Heterogeneous-v2", "10000100")]
    assert all(c[c.index("--episodes") + 1] == "4" for c in calls)
    text = (root / "results" / "heldout" / "README.md").read_text()
    assert "| magaddpg_heterogeneous_seed1 | 0.00 | 0.75 | +0.75 | 0.42 | **no** |" in text
    assert "| fcfs, heterogeneous | 0.75 | 0.75 | +0.00 | 0.60 |" in text
    assert not list((root / "results" / "heldout").glob("*/trajectories.csv"))  # not kept

    heldout.main(["--root", str(root), "--episodes", "4", "--reference", "none"])  # done already: nothing runs
    assert "fcfs" not in (root / "results" / "heldout" / "README.md").read_text()
    assert len((root / "calls.jsonl").read_text().splitlines()) == len(calls)

    cut = root / "results" / "heldout" / "magaddpg_cavonly_seed0" / "summary.json"  # an evaluation cut short
    cut.write_text(json.dumps({"episodes": 3, "success_rate": 1.0, "interrupted": True}))
    heldout.main(["--root", str(root), "--episodes", "4", "--reference", "none"])
    rerun = [json.loads(line) for line in (root / "calls.jsonl").read_text().splitlines()][len(calls):]
    assert [c[c.index("--model") + 1].endswith("magaddpg_cavonly_seed0.zip") for c in rerun] == [True]
    assert json.loads(cut.read_text())["episodes"] == 4

    for folder in (root / "results" / "heldout").glob("magaddpg_*"):  # the commit is the evaluations' own
        summary = json.loads((folder / "summary.json").read_text())
        (folder / "summary.json").write_text(json.dumps({**summary, "commit": "1234abc"}))
    heldout.main(["--root", str(root), "--episodes", "4", "--reference", "none"])
    assert json.loads((root / "results" / "heldout" / "heldout.json").read_text())["commit"] == "1234abc"


def test_the_test_scenarios_and_missing_models_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    root = a_root(tmp_path, {"magaddpg_cavonly_seed0": 0.75})
    with pytest.raises(SystemExit):
        heldout.main(["--root", str(root), "--seed", "10000050"])
    assert "test scenarios" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        heldout.main(["--root", str(root), "--cells", "magaddpg_cavonly_seed3"])
    assert "magaddpg_cavonly_seed3: no committed model" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        heldout.main(["--root", str(root), "--algos", "maddpg"])
    assert "no committed model of maddpg" in capsys.readouterr().err
