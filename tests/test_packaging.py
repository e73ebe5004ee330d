"""``pip install .`` (not editable): the wheel holds every package, the configs and the ``sb3-magaddpg`` command,
and the installed command trains with the installed configs from any folder."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from setuptools import find_packages
from setuptools.config.pyprojecttoml import read_configuration

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = sorted(p.name for p in (ROOT / "zoo_configs").glob("*.py"))


def test_the_listed_packages_are_the_package_folders() -> None:
    setuptools_config = read_configuration(ROOT / "pyproject.toml")["tool"]["setuptools"]
    listed = set(setuptools_config["packages"])
    assert listed == {*find_packages(str(ROOT), include=["sb3_magaddpg*"]), "sb3_magaddpg.zoo_configs"}
    assert setuptools_config["package-dir"] == {"sb3_magaddpg.zoo_configs": "zoo_configs"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The project's wheel, built offline from a copy of its files (the checkout stays untouched)."""
    source = tmp_path_factory.mktemp("source")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for folder in ("sb3_magaddpg", "zoo_configs"):
        shutil.copytree(ROOT / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation",
                    "--no-index", "-q", "-w", str(out)], check=True, capture_output=True, timeout=300)
    (built,) = out.glob("sb3_magaddpg-*.whl")
    return built


def test_the_wheel_holds_the_configs_and_the_console_script(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
        scripts = archive.read(entry_points).decode()
    assert {f"sb3_magaddpg/zoo_configs/{name}" for name in CONFIGS} <= names
    assert {"sb3_magaddpg/cli.py", "sb3_magaddpg/zoo.py", "sb3_magaddpg/maddpg/archive.py"} <= names
    assert "sb3-magaddpg = sb3_magaddpg.cli:main" in scripts
    assert not any(name.startswith(("tests/", "zoo_configs/", "train_cli")) for name in names)


def test_the_installed_command_trains_with_the_installed_configs(wheel: Path, tmp_path: Path) -> None:
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", str(wheel), "--no-deps", "--no-index", "-q",
                    "--target", str(target)], check=True, capture_output=True, timeout=300)
    env = {**os.environ, "PYTHONPATH": str(target), "SDL_VIDEODRIVER": "offscreen"}
    work = tmp_path / "elsewhere"  # not the checkout: only the installed files can be found
    work.mkdir()
    command = [sys.executable, str(target / "bin" / "sb3-magaddpg")]
    help_text = subprocess.run([*command, "--help"], capture_output=True, text=True, cwd=work, env=env, timeout=300)
    assert help_text.returncode == 0 and "evaluate" in help_text.stdout, help_text.stderr[-2000:]
    result = subprocess.run([*command, "--algo", "maddpg", "--env", "sb3_magaddpg/Intersection-CAVOnly-v2", "-n", "16",
                             "--seed", "0", "--conf-file", "stable", "--no-progress", "-f", "logs",
                             "-params", "learning_starts:8", "buffer_size:100"],
                            capture_output=True, text=True, cwd=work, env=env, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    installed = target / "sb3_magaddpg" / "zoo_configs" / "stable.py"
    assert f"Loading hyperparameters from: {installed}" in result.stdout
    assert (work / "logs" / "maddpg" / "sb3_magaddpg-Intersection-CAVOnly-v2_1").is_dir()
