"""The analysis notebook, run from ``notebooks/`` as Jupyter and ``jupyter execute`` run it: on a small grid
built here (two algorithms, a reference, a pilot folder to leave out), and on the repository's own ``results/``."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from sb3_magaddpg.evaluation import random_policy, run_evaluation, write_outputs

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "analysis.ipynb"
CAV_ONLY = "sb3_magaddpg/Intersection-CAVOnly-v2"


def _run(monkeypatch: pytest.MonkeyPatch, directory: Path | None) -> tuple[str, nbformat.NotebookNode]:
    """Execute the notebook with ``notebooks/`` as working folder; its text outputs and the executed notebook."""
    if directory is None:
        monkeypatch.delenv("ANALYSIS_DIR", raising=False)
    else:
        monkeypatch.setenv("ANALYSIS_DIR", str(directory))
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the notebook draws inline (%matplotlib inline)
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(notebook, timeout=180, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOK.parent)}}).execute()  # raises on a cell error
    texts = []
    for cell in notebook.cells:
        for out in cell.get("outputs", []) if cell.cell_type == "code" else []:
            texts.append(out.get("text", ""))
            texts.append(out.get("data", {}).get("text/markdown", ""))
    return "".join(texts), notebook


def _images(notebook: nbformat.NotebookNode) -> int:
    return sum("image/png" in out.get("data", {}) for cell in notebook.cells if cell.cell_type == "code"
               for out in cell.get("outputs", []))


def _cell(root: Path, name: str, seed: int, compress: bool) -> None:
    records = run_evaluation(random_policy(seed), CAV_ONLY, episodes=1, seed=100 + seed, progress=False)
    folder = root / name
    write_outputs(folder, records, {"env_id": CAV_ONLY, "model": "policy:random"})
    if compress:  # experiments/grid.py keeps seed 0's trajectories, gzipped
        with (folder / "trajectories.csv").open("rb") as src, gzip.open(folder / "trajectories.csv.gz", "wb") as dst:
            shutil.copyfileobj(src, dst)
        (folder / "trajectories.csv").unlink()
    rows = [f"rollout/mean_reward,{step},{0.1 * step / 1000 + seed}" for step in range(0, 5000, 500)]
    with gzip.open(folder / "training_curves.csv.gz", "wt") as handle:  # as experiments/grid.py files them
        handle.write("tag,step,value\n" + "\n".join(rows) + "\n")


def test_notebook_on_a_small_grid(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _cell(tmp_path, "maddpg_cavonly_seed0", 0, compress=True)
    _cell(tmp_path, "maddpg_cavonly_seed1", 1, compress=False)
    _cell(tmp_path, "magaddpg_cavonly_seed0", 2, compress=True)
    _cell(tmp_path, "fcfs_CAVOnly", 3, compress=False)
    _cell(tmp_path, "pilot_magaddpg_lr3e-4", 4, compress=False)  # not a grid cell: left out
    text, notebook = _run(monkeypatch, tmp_path)
    assert f"reading {tmp_path}: 4 evaluated runs in 3 cells; 1 other folders left out" in text
    assert "scenarios: ['cavonly']" in text
    assert "### success_rate" in text and "| CAV only |" in text and "(n=2)" in text  # aggregate's table
    assert "curves: {'fcfs/cavonly': 1, 'maddpg/cavonly': 2, 'magaddpg/cavonly': 1}" in text
    assert "profiles: ['fcfs/cavonly', 'maddpg/cavonly', 'magaddpg/cavonly']" in text
    assert "pilot" not in text.split("columns:")[1]
    assert _images(notebook) >= 2  # curves and profiles drawn (PET too if a pair shared a conflict area)


def test_notebook_finds_the_repository_results_from_its_folder(monkeypatch: pytest.MonkeyPatch) -> None:
    text, _ = _run(monkeypatch, None)
    assert "reading results:" in text  # <root>/results, shown from the root
    if not (ROOT / "results").is_dir() or not any((ROOT / "results").iterdir()):
        assert "NO GRID RESULTS" in text and "no success table" in text


def test_the_committed_notebook_is_executed() -> None:
    notebook = json.loads(NOTEBOOK.read_text())
    code = [cell for cell in notebook["cells"] if cell["cell_type"] == "code"]
    assert code and all(cell["execution_count"] is not None and cell["outputs"] for cell in code)
