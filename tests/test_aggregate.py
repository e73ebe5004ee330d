"""train_cli.py aggregate: run-name parsing, IQM cells with per-seed values, probabilities of improvement, tables,
the command end to end (the statistics themselves: tests/test_statistics.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import train_cli
from sb3_magaddpg.evaluation.aggregate import (
    BEGIN,
    END,
    HIGHER_IS_BETTER,
    PAPER,
    Cell,
    build_table,
    format_cell,
    format_paper,
    format_seeds,
    improvement,
    improvement_table,
    markdown_table,
)
from sb3_magaddpg.evaluation.runs import METRICS, collect_runs, parse_reference_name, parse_run_name

ROOT = Path(__file__).resolve().parent.parent


def write_run(results: Path, name: str, commit: str = "abc123", **values: Any) -> Path:
    """A run folder with a small summary.json (the keys aggregate reads, and a PET block)."""
    summary = {"episodes": 100, "success_rate": 0.5, "collision_rate": 0.5, "pet_mean_s": 2.0, "mean_speed": 6.0,
               "pet": {"all": {"count": 4, "mean_s": 2.0}, "cav_cav": {"count": 3, "mean_s": 1.5},
                       "cav_hv": {"count": 1, "mean_s": 3.5}},
               "commit": commit, "safety": False, **values}
    folder = results / name
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


# --- names -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("name", "expected"), [
    ("maddpg_cavonly_seed0", ("maddpg", "cavonly", 0)),
    ("attention_maddpg_heterogeneous_seed12", ("attention_maddpg", "heterogeneous", 12)),
    ("magaddpg_threelane_seed3", ("magaddpg", "threelane", 3)),
    ("MAGADDPG_TwoLane_seed1", ("magaddpg", "twolane", 1)),
])
def test_grid_names_parse(name: str, expected: tuple[str, str, int]) -> None:
    assert parse_run_name(name) == expected


@pytest.mark.parametrize("name", [
    "seeds_attention_cavonly_seed4",  # an older run: not the grid's prefix
    "g99_maddpg_het", "maddpg_het_seed0", "maddpg_cavonly", "maddpg_cavonly_seed", "maddpg_cavonly_seedx",
    "ppo_cavonly_seed0", "maddpg_cavonly_seed0_old", "fcfs_CAVOnly", "",
])
def test_other_names_are_not_grid_runs(name: str) -> None:
    assert parse_run_name(name) is None


def test_reference_names_parse_in_any_case() -> None:
    assert parse_reference_name("fcfs_CAVOnly") == ("fcfs", "cavonly")
    assert parse_reference_name("IDM_heterogeneous") == ("idm", "heterogeneous")
    assert parse_reference_name("fcfs_het") is None
    assert parse_reference_name("random_cavonly") is None
    assert parse_reference_name("fcfs_cavonly_seed0") is None
    assert parse_reference_name("full_TwoLane") == ("full", "twolane")


def test_full_throttle_is_a_column_only_behind_the_inspector(tmp_path: Path) -> None:
    write_run(tmp_path, "full_Heterogeneous", success_rate=0.86, safety=True)
    runs = collect_runs(tmp_path)
    assert runs[("full", "heterogeneous")][0].seed is None
    assert "Full throttle behind the inspector, n=1" in markdown_table(runs, "success_rate", resamples=100)
    write_run(tmp_path, "full_CAVOnly", success_rate=0.1, safety=False)
    with pytest.raises(ValueError, match="full_CAVOnly ran 'full' without the inspector"):
        collect_runs(tmp_path)


# --- tables ----------------------------------------------------------------------------------------------

def test_collect_groups_grid_and_reference_runs_and_ignores_the_rest(tmp_path: Path) -> None:
    for seed, success in enumerate((0.8, 0.9, 1.0)):
        write_run(tmp_path, f"magaddpg_heterogeneous_seed{seed}", success_rate=success)
    write_run(tmp_path, "maddpg_cavonly_seed4", success_rate=0.3)
    write_run(tmp_path, "fcfs_Heterogeneous", success_rate=0.37)
    write_run(tmp_path, "g99_magaddpg_het", success_rate=0.0)  # older run
    (tmp_path / "maddpg_cavonly_seed5").mkdir()  # being evaluated: no summary yet
    (tmp_path / "notes.txt").write_text("not a run")
    notes: list[str] = []
    runs = collect_runs(tmp_path, notes=notes)
    assert set(runs) == {("magaddpg", "heterogeneous"), ("maddpg", "cavonly"), ("fcfs", "heterogeneous")}
    assert [run.seed for run in runs[("magaddpg", "heterogeneous")]] == [0, 1, 2]
    assert runs[("fcfs", "heterogeneous")][0].seed is None
    assert len(notes) == 1 and "maddpg_cavonly_seed5" in notes[0]
    # a glob selects folders by name
    assert set(collect_runs(tmp_path, "magaddpg_*")) == {("magaddpg", "heterogeneous")}

    cells = build_table(runs, "success_rate", resamples=2000, seed=0)
    grid = cells[("magaddpg", "heterogeneous")]
    assert (grid.n, grid.runs) == (3, 3) and grid.iqm == pytest.approx(0.9)  # 3 seeds: the IQM is the mean
    assert 0.8 <= grid.low < 0.9 < grid.high <= 1.0
    assert grid.values == (0.8, 0.9, 1.0)
    assert cells[("maddpg", "cavonly")] == Cell(0.3, None, None, (0.3,))
    assert cells[("fcfs", "heterogeneous")].iqm == pytest.approx(0.37)
    # PET per kind comes out of the summary's pet block
    assert build_table(runs, "pet_cav_hv_mean_s")[("maddpg", "cavonly")].iqm == pytest.approx(3.5)


def test_missing_values_are_counted_and_cells_formatted(tmp_path: Path) -> None:
    write_run(tmp_path, "maddpg_twolane_seed0", pet_mean_s=None)
    write_run(tmp_path, "maddpg_twolane_seed1", pet_mean_s=1.25)
    write_run(tmp_path, "maddpg_twolane_seed2", pet_mean_s=None)
    cell = build_table(collect_runs(tmp_path), "pet_mean_s")[("maddpg", "twolane")]
    assert (cell.n, cell.runs, cell.iqm, cell.low) == (1, 3, 1.25, None)
    assert format_cell(cell) == "1.25 (n=1/3, no interval)"
    assert format_seeds(cell) == "none, 1.25, none"  # in seed order
    assert format_cell(Cell(0.86, 0.8, 0.912, (0.8, 0.86, 0.92))) == "0.86 [0.80, 0.91] (n=3)"
    assert format_seeds(Cell(0.86, 0.8, 0.912, (0.8, 0.86, 0.92))) == "0.80, 0.86, 0.92"
    assert format_cell(Cell(None, None, None, (None, None))) == "no value (n=0/2)"
    assert format_cell(None) == "-" and format_seeds(None) == "-"
    assert format_paper(0.86) == "0.86" and format_paper(0.845) == "0.845" and format_paper(None) == "-"


def test_markdown_table_puts_the_paper_beside_ours(tmp_path: Path) -> None:
    for seed in range(3):
        write_run(tmp_path, f"magaddpg_homogeneous_seed{seed}", pet_mean_s=3.0 + seed)
    write_run(tmp_path, "magaddpg_twolane_seed0", success_rate=0.8)
    write_run(tmp_path, "fcfs_CAVOnly", success_rate=1.0)
    runs = collect_runs(tmp_path)
    pet = markdown_table(runs, "pet_mean_s", resamples=1000)
    lines = pet.splitlines()
    header = next(line for line in lines if line.startswith("| scenario"))
    columns = [c.strip() for c in header.strip("|").split("|")]
    assert columns == ["scenario", "MADDPG", "MADDPG per seed", "MADDPG (paper)", "Attention-MADDPG",
                       "Attention-MADDPG per seed", "Attention-MADDPG (paper)", "MA-GA-DDPG", "MA-GA-DDPG per seed",
                       "MA-GA-DDPG (paper)", "FCFS (rule-based), n=1"]
    homogeneous = [c.strip() for c in next(line for line in lines if "Homogeneous" in line).strip("|").split("|")]
    assert homogeneous[1:4] == ["-", "-", "1.30"]
    assert homogeneous[7].startswith("4.00 [") and homogeneous[7].endswith("(n=3)")
    assert homogeneous[8:10] == ["3.00, 4.00, 5.00", "3.61"]  # the seeds beside, the paper next
    success = markdown_table(runs, "success_rate", resamples=1000).splitlines()
    twolane = [c.strip() for c in next(line for line in success if "Two-lane" in line).strip("|").split("|")]
    assert twolane[7:10] == ["0.80 (n=1, no interval)", "0.80", "0.845"] and twolane[3] == "-"
    cavonly = [c.strip() for c in next(line for line in success if "CAV only" in line).strip("|").split("|")]
    assert cavonly[3] == "0.44" and cavonly[6] == "0.72" and cavonly[10] == "1.00 (n=1, no interval)"
    assert "Probability of improvement" not in "\n".join(success)  # one algorithm: no pair
    # a metric the paper does not report has no paper columns; no reference run, no reference column
    speed = markdown_table({k: v for k, v in runs.items() if k[0] != "fcfs"}, "mean_speed")
    assert "(paper)" not in speed and "FCFS" not in speed
    assert all(metric in METRICS for metric, _, _ in PAPER)


def test_corrupt_summaries_and_duplicate_seeds_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "maddpg_cavonly_seed0"
    bad.mkdir()
    (bad / "summary.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"corrupt summary file .*maddpg_cavonly_seed0"):
        collect_runs(tmp_path)
    (bad / "summary.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a JSON object"):
        collect_runs(tmp_path)
    (bad / "summary.json").write_text(json.dumps({"success_rate": "high"}))
    runs = collect_runs(tmp_path)
    with pytest.raises(ValueError, match=r"maddpg_cavonly_seed0.*success_rate is 'high'"):
        build_table(runs, "success_rate")
    write_run(tmp_path / "other", "MADDPG_CAVONLY_seed0")
    write_run(tmp_path / "other", "maddpg_cavonly_seed0")
    with pytest.raises(ValueError, match="two run folders"):
        collect_runs(tmp_path / "other")


# --- command ---------------------------------------------------------------------------------------------

def test_command_writes_and_prints_the_tables_with_sources(tmp_path: Path) -> None:
    results, out = tmp_path / "results", tmp_path / "docs" / "tables.md"
    for seed, (success, commit) in enumerate(((0.80, "c0"), (0.86, "c0"), (0.92, "c1"))):
        write_run(results, f"magaddpg_heterogeneous_seed{seed}", commit=commit, success_rate=success, safety=True)
    write_run(results, "maddpg_heterogeneous_seed0", commit="c2", success_rate=0.40)
    write_run(results, "fcfs_Heterogeneous", commit="c3", success_rate=0.37)
    write_run(results, "issue5_magaddpg_het_safety", success_rate=0.0)
    argv = ["aggregate", "--results", str(results), "--out", str(out), "--metrics", "success_rate,pet_mean_s",
            "--resamples", "2000", "--seed", "5"]
    result = subprocess.run([sys.executable, str(ROOT / "train_cli.py"), *argv], capture_output=True, text=True,
                            cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    text = out.read_text()
    assert result.stdout.strip() == text.strip()
    assert "### success_rate" in text and "### pet_mean_s" in text and "### mean_speed" not in text
    cells = build_table(collect_runs(results), "success_rate", resamples=2000, seed=5)
    assert format_cell(cells[("magaddpg", "heterogeneous")]) in text
    assert "0.86 [" in text and "(n=3)" in text and "0.40 (n=1, no interval)" in text and "0.37 (n=1" in text
    assert "| 0.80, 0.86, 0.92 | 0.86 |" in text  # MA-GA-DDPG's seeds, then the paper
    assert "interquartile mean" in text and "95% stratified bootstrap interval (2000 resamples, seed 5" in text
    assert "| MA-GA-DDPG over MADDPG | 1.00 (3 vs 1) |" not in text  # one MADDPG seed, three of ours: resampled
    assert "| MA-GA-DDPG over MADDPG | 1.00 [1.00, 1.00] (3 vs 1) | 1.00 [1.00, 1.00] (3 vs 1) |" in text
    assert "issue5" not in text
    assert "- MA-GA-DDPG / Heterogeneous HVs: `c0` (seed 0, seed 1); `c1` (seed 2); safety true" in text
    assert "- FCFS (rule-based) / Heterogeneous HVs: `c3` (fcfs_Heterogeneous)" in text
    command = " ".join(["python", "train_cli.py", *argv])
    assert f"```\n{command}\n```" in text and f"Generated by `{command}` on commit `" in text
    # rerunning the command gives the same file (deterministic bootstraps)
    train_cli.main(argv)
    assert out.read_text() == text


def test_command_errors_are_clear(tmp_path: Path) -> None:
    out = str(tmp_path / "tables.md")
    with pytest.raises(SystemExit, match="results directory not found"):
        train_cli.main(["aggregate", "--results", str(tmp_path / "nothing"), "--out", out])
    results = tmp_path / "results"
    write_run(results, "g99_maddpg_het")
    write_run(results, "fcfs_CAVOnly")
    with pytest.raises(SystemExit, match="no grid runs found"):
        train_cli.main(["aggregate", "--results", str(results), "--out", out])
    write_run(results, "maddpg_cavonly_seed0")
    with pytest.raises(SystemExit, match=r"unknown metric 'succes_rate'; known: success_rate, collision_rate"):
        train_cli.main(["aggregate", "--results", str(results), "--out", out, "--metrics", "succes_rate"])
    (results / "maddpg_cavonly_seed1").mkdir()
    (results / "maddpg_cavonly_seed1" / "summary.json").write_text("")
    with pytest.raises(SystemExit, match=r"corrupt summary file .*maddpg_cavonly_seed1.summary\.json"):
        train_cli.main(["aggregate", "--results", str(results), "--out", out])
    assert not Path(out).exists()
    with pytest.raises(SystemExit, match="no grid runs found"):
        train_cli.main(["aggregate", "--results", str(results), "--out", out, "--glob", "fcfs_*"])


def test_tables_replace_only_the_marked_part_of_a_document(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    results, out = tmp_path / "results", tmp_path / "results.md"
    write_run(results, "maddpg_cavonly_seed0", success_rate=0.25)
    out.write_text(f"# Ours\n\nprose before\n\n{BEGIN}\nold tables\n{END}\n\nprose after\n")
    argv = ["aggregate", "--results", str(results), "--out", str(out), "--metrics", "success_rate"]
    train_cli.main(argv)
    text = out.read_text()
    assert text.startswith("# Ours\n\nprose before\n\n") and text.endswith(f"{END}\n\nprose after\n")
    assert "old tables" not in text and "0.25 (n=1, no interval)" in text
    assert "# Results over training seeds" not in text  # the document keeps its own title
    train_cli.main(argv)
    assert out.read_text() == text  # idempotent
    out.write_text(f"{BEGIN}\nno end marker\n")
    with pytest.raises(SystemExit, match="without a following"):
        train_cli.main(argv)
    capsys.readouterr()


def test_ablation_folders_are_their_own_columns(tmp_path: Path) -> None:
    results = tmp_path / "results"
    assert parse_run_name("magaddpg_heterogeneous_seed2_no_inspector") == ("magaddpg+no_inspector", "heterogeneous", 2)
    for seed, value in enumerate((0.06, 0.09, 0.14)):
        write_run(results, f"magaddpg_heterogeneous_seed{seed}_no_inspector", success_rate=value)
    write_run(results, "magaddpg_heterogeneous_seed0", success_rate=0.74, safety=True)
    runs = collect_runs(results)
    assert [run.seed for run in runs[("magaddpg+no_inspector", "heterogeneous")]] == [0, 1, 2]
    table = markdown_table(runs, "success_rate", resamples=500)
    header = table.splitlines()[2]
    assert "| MA-GA-DDPG | MA-GA-DDPG per seed | MA-GA-DDPG (paper) |" in header
    assert "| MA-GA-DDPG without the inspector | MA-GA-DDPG without the inspector per seed |" in header
    assert "without the inspector (paper)" not in header
    assert "0.74 (n=1, no interval)" in table and "0.10 [" in table


def test_probability_of_improvement_between_the_algorithms(tmp_path: Path) -> None:
    for seed, (low, high) in enumerate(((0.40, 0.80), (0.45, 0.85), (0.50, 0.90))):
        write_run(tmp_path, f"maddpg_cavonly_seed{seed}", success_rate=low, collision_rate=1 - low)
        write_run(tmp_path, f"magaddpg_cavonly_seed{seed}", success_rate=high, collision_rate=1 - high)
        write_run(tmp_path, f"maddpg_heterogeneous_seed{seed}", success_rate=0.3 + 0.1 * seed)
        write_run(tmp_path, f"magaddpg_heterogeneous_seed{seed}", success_rate=0.35 + 0.1 * seed)
    write_run(tmp_path, "magaddpg_cavonly_seed0_no_inspector", success_rate=0.0)  # an ablation: no pair of its own
    runs = collect_runs(tmp_path)
    cavonly = improvement(runs, "success_rate", "magaddpg", "maddpg", ["cavonly"], resamples=1000)
    assert cavonly is not None and (cavonly.probability, cavonly.low, cavonly.high) == (1.0, 1.0, 1.0)
    assert cavonly.runs == (3, 3)
    heterogeneous = improvement(runs, "success_rate", "magaddpg", "maddpg", ["heterogeneous"], resamples=1000)
    assert heterogeneous is not None and heterogeneous.probability == pytest.approx(6 / 9)  # 0.35>0.3, ...
    assert heterogeneous.low < 0.5 < heterogeneous.high  # overlapping seeds: not separated
    both = improvement(runs, "success_rate", "magaddpg", "maddpg", ["cavonly", "heterogeneous", "twolane"],
                       resamples=1000)
    assert both is not None and both.scenarios == ("cavonly", "heterogeneous")  # two-lane: neither ran
    assert both.probability == pytest.approx((1 + 6 / 9) / 2) and both.runs == (6, 6)
    # lower is better for collisions: MA-GA-DDPG's fewer collisions are an improvement
    collisions = improvement(runs, "collision_rate", "magaddpg", "maddpg", ["cavonly"], resamples=1000)
    assert collisions is not None and collisions.probability == 1.0
    assert improvement(runs, "success_rate", "attention_maddpg", "maddpg", ["cavonly"]) is None
    with pytest.raises(ValueError, match="mean_speed has no direction"):
        improvement(runs, "mean_speed", "magaddpg", "maddpg", ["cavonly"])

    table = improvement_table(runs, "success_rate", resamples=1000)
    assert table is not None
    lines = table.splitlines()
    assert lines[2] == "| pair | CAV only | Heterogeneous HVs | all scenarios both ran |"
    assert lines[4].startswith("| MA-GA-DDPG over MADDPG | 1.00 [1.00, 1.00] (3 vs 3) | 0.67 [")
    assert lines[4].endswith("(6 vs 6) |") and len(lines) == 5  # no Attention-MADDPG run: one pair only
    assert improvement_table(runs, "mean_speed") is None and "mean_speed" not in HIGHER_IS_BETTER
    assert improvement_table(runs, "success_rate", resamples=1000) == table  # deterministic
    assert table in markdown_table(runs, "success_rate", resamples=1000)


def test_the_ablations_are_compared_with_the_baseline_they_question(tmp_path: Path) -> None:
    for seed in range(3):
        write_run(tmp_path, f"magaddpg_heterogeneous_seed{seed}", success_rate=0.8 + 0.05 * seed, safety=True)
        write_run(tmp_path, f"magaddpg_heterogeneous_seed{seed}_no_inspector", success_rate=0.2 + 0.1 * seed)
        write_run(tmp_path, f"attention_maddpg_heterogeneous_seed{seed}", success_rate=0.6)
        write_run(tmp_path, f"attention_maddpg_heterogeneous_seed{seed}_with_inspector", success_rate=0.7,
                  safety=True)
    table = improvement_table(collect_runs(tmp_path), "success_rate", resamples=500)
    assert table is not None
    rows = {line.split(" | ")[0].removeprefix("| "): line for line in table.splitlines()[4:]}
    assert list(rows) == ["MA-GA-DDPG over Attention-MADDPG",
                          "MA-GA-DDPG over Attention-MADDPG with the inspector at evaluation",
                          "MA-GA-DDPG without the inspector over Attention-MADDPG"]
    assert "| 1.00 [1.00, 1.00] (3 vs 3) |" in rows["MA-GA-DDPG over Attention-MADDPG with the inspector at evaluation"]
    assert "| 0.00 [0.00, 0.00] (3 vs 3) |" in rows["MA-GA-DDPG without the inspector over Attention-MADDPG"]


def test_the_compact_tables_for_the_readme(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    results, out = tmp_path / "results", tmp_path / "README.md"
    for seed in range(3):
        write_run(results, f"maddpg_cavonly_seed{seed}", success_rate=0.25 + 0.25 * seed)
        write_run(results, f"magaddpg_cavonly_seed{seed}", success_rate=0.9, safety=True)
    out.write_text(f"# Project\n\n## Results\n\n{BEGIN}\n{END}\n\n## Next\n")
    argv = ["aggregate", "--results", str(results), "--out", str(out), "--metrics", "success_rate", "--compact"]
    train_cli.main(argv)
    text = out.read_text()
    capsys.readouterr()
    body = text[text.index(BEGIN) + len(BEGIN):text.index(END)].strip()
    assert body.startswith("| scenario | MADDPG | MADDPG per seed | MADDPG (paper) | Attention-MADDPG |")
    assert "| CAV only | 0.50 [" in body and "| 0.25, 0.50, 0.75 | 0.44 |" in body
    assert "| MA-GA-DDPG over MADDPG |" in body  # the probabilities of improvement stay
    assert "## Sources" not in body and "###" not in body and "Regenerate" not in body
    assert body.endswith("the commits of each cell and the other metrics: `docs/results.md`.")
    assert "Generated by `python train_cli.py aggregate" in body and "--compact` on commit `" in body
    assert text.startswith("# Project\n\n## Results\n\n") and text.endswith(f"{END}\n\n## Next\n")
