import gzip
from pathlib import Path

import pytest

from experiments import curves


def _write(folder: Path, rows: list[tuple[str, int, float]]) -> Path:
    folder.mkdir(parents=True)
    lines = ["tag,step,value", *(f"{tag},{step},{value}" for tag, step, value in rows)]
    with gzip.open(folder / "training_curves.csv.gz", "wt") as handle:
        handle.write("\n".join(lines) + "\n")
    return folder


def test_values_of_one_tag_are_averaged_per_bin_one_column_per_cell(tmp_path: Path) -> None:
    a = _write(tmp_path / "a" / "magaddpg_cavonly_seed0", [("rollout/success_rate", 100, 0.2),
                                                           ("rollout/success_rate", 900, 0.4),
                                                           ("rollout/success_rate", 1500, 0.9),
                                                           ("train/actor_loss", 100, 7.0)])
    b = _write(tmp_path / "b" / "magaddpg_cavonly_seed0", [("rollout/success_rate", 1200, 0.5)])
    out = curves.table([a, b], "rollout/success_rate", 1000).splitlines()
    assert out[0] == f"| transitions | {a.as_posix()} | {b.as_posix()} |"  # same cell names, told apart
    assert out[2:] == ["| 0k | 0.300 | - |", "| 1k | 0.900 | 0.500 |"]
    with pytest.raises(SystemExit):
        curves.main([str(tmp_path / "missing")])
