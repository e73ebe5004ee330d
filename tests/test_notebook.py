"""The analysis notebook runs on artifacts built here: a 2-episode evaluation and a tiny training TensorBoard log."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from sb3_magaddpg.evaluation import random_policy, run_evaluation, write_outputs

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "analysis.ipynb"


def _run(directory: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("ANALYSIS_DIR", str(directory))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(notebook, timeout=120, kernel_name="python3").execute()  # raises on a cell error
    # a print may arrive as several stream chunks (kernel flushes differ between machines): concatenate
    return "".join(out.get("text", "") for cell in notebook.cells if cell.cell_type == "code"
                     for out in cell.get("outputs", []) if out.get("output_type") == "stream")


def _training_log(directory: Path) -> None:
    from stable_baselines3.common.logger import configure

    from sb3_magaddpg import MADDPG
    from sb3_magaddpg.callbacks import EpisodeStatsCallback
    from sb3_magaddpg.make_env import make_vec_env

    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v1", n_envs=1, seed=0)
    model = MADDPG("MlpPolicy", venv, buffer_size=2_000, learning_starts=200, train_freq=100, gradient_steps=1,
                   seed=0, device="cpu")
    model.set_logger(configure(str(directory / "tensorboard" / "maddpg_1"), ["tensorboard"]))
    model.learn(600, callback=EpisodeStatsCallback(n_agents=4), log_interval=1)


def test_notebook_on_small_artifacts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    records = run_evaluation(random_policy(0), "sb3_magaddpg/Intersection-Heterogeneous-v1", episodes=2,
                             progress=False)
    write_outputs(tmp_path / "eval" / "random_heterogeneous", records,
                  {"env_id": "sb3_magaddpg/Intersection-Heterogeneous-v1", "model": "policy:random"})
    _training_log(tmp_path)
    text = _run(tmp_path, monkeypatch)
    assert "1 TensorBoard event files, 0 exported curve files, 1 evaluation summaries" in text
    assert "rollout/mean_reward" in text and "rollout/episode_reward" in text
    assert "eval/random_heterogeneous" in text  # success table row and profiles
    assert "profiles: {'eval/random_heterogeneous'" in text


def test_notebook_on_grid_artifacts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """experiments/grid.py's files: exported curves of two seeds (drawn as one mean), gzipped trajectories."""
    records = run_evaluation(random_policy(0), "sb3_magaddpg/Intersection-CAVOnly-v1", episodes=1, progress=False)
    cell = tmp_path / "maddpg_cavonly_seed0"
    write_outputs(cell, records, {"env_id": "sb3_magaddpg/Intersection-CAVOnly-v1", "model": "policy:random"})
    with (cell / "trajectories.csv").open("rb") as src, gzip.open(cell / "trajectories.csv.gz", "wb") as dst:
        shutil.copyfileobj(src, dst)
    (cell / "trajectories.csv").unlink()
    for seed in (0, 1):
        out = tmp_path / f"maddpg_cavonly_seed{seed}"
        out.mkdir(exist_ok=True)
        rows = [f"rollout/mean_reward,{step},{0.1 * step / 1000 + seed}" for step in range(0, 5000, 500)]
        (out / "training_curves.csv").write_text("tag,step,value\n" + "\n".join(rows) + "\n")
    text = _run(tmp_path, monkeypatch)
    assert "0 TensorBoard event files, 2 exported curve files, 1 evaluation summaries" in text
    assert "curves: {'maddpg_cavonly_seed0': ['rollout/mean_reward'], 'maddpg_cavonly_seed1'" in text
    assert "seed groups: {'maddpg_cavonly': 2}" in text  # one mean curve with its band
    assert "profiles: {'maddpg_cavonly_seed0'" in text


def test_notebook_on_an_empty_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = _run(tmp_path / "nothing", monkeypatch)
    assert "(missing)" in text and "no reward curves found" in text and "no evaluation summaries found" in text
