import json
from pathlib import Path

import pytest

from experiments import pilots


def _summary(folder: Path, success: float, corrections: float | None) -> None:
    folder.mkdir(parents=True)
    summary = {"episodes": 50, "success_rate": success, "collision_rate": 1 - success, "mean_speed": 5.0,
               "corrections_per_episode": corrections, "commit": "81cd35862ce3"}
    (folder / "summary.json").write_text(json.dumps(summary))


def test_each_variant_with_and_without_its_inspector_mean_and_seeds(tmp_path: Path) -> None:
    for seed, success in ((1, 0.5), (0, 0.25)):
        _summary(tmp_path / "fade" / f"magaddpg_heterogeneous_seed{seed}", success, 10.0)
        _summary(tmp_path / "fade" / f"magaddpg_heterogeneous_seed{seed}_no_inspector", success / 5, None)
    _summary(tmp_path / "always" / "magaddpg_heterogeneous_seed0", 0.75, 90.0)  # no ablation filed
    rows = pilots.table(tmp_path).splitlines()
    assert len(rows) == 2 + 3
    assert rows[2].startswith("| always | with | 1 | 50 | 0.75 (0.75) |")
    assert rows[3].startswith("| fade | with | 2 | 50 | 0.38 (0.25, 0.50) | 0.62 (0.75, 0.50) | 5.0 (5.0, 5.0)")
    assert rows[4].startswith("| fade | without | 2 | 50 | 0.08 (0.05, 0.10) |") and "| - (-, -) |" in rows[4]
    with pytest.raises(FileNotFoundError, match="no pilot folder"):
        pilots.table(tmp_path, ["penalty"])


def test_a_folder_of_several_scenarios_is_read_one_scenario_at_a_time(tmp_path: Path) -> None:
    _summary(tmp_path / "penalty_0.5" / "magaddpg_twolane_seed0", 0.75, 30.0)
    _summary(tmp_path / "penalty_0.5" / "magaddpg_heterogeneous_seed0", 0.25, 40.0)
    _summary(tmp_path / "penalty_0.5" / "magaddpg_heterogeneous_seed1", 0.5, 20.0)
    _summary(tmp_path / "penalty_0.5" / "maddpg_twolane_seed0", 0.5, None)
    with pytest.raises(ValueError, match="maddpg, magaddpg: pick one with --algo"):
        pilots.table(tmp_path)
    with pytest.raises(ValueError, match="heterogeneous, twolane: pick one with --scenario"):
        pilots.table(tmp_path, algo="magaddpg")
    rows = pilots.table(tmp_path, scenario="heterogeneous").splitlines()  # MADDPG has no heterogeneous cell
    assert len(rows) == 3 and rows[2].startswith("| penalty_0.5 | with | 2 | 50 | 0.38 (0.25, 0.50) |")
    assert "| 30 (30) |" in pilots.table(tmp_path, scenario="twolane", algo="magaddpg")
