"""The README's Python block "A trained model in Python" runs as written, on a freshly created tiny model."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sb3_magaddpg import MAGADDPG, make_vec_env
from sb3_magaddpg.safety.wrapper import safety_wrappers

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## A trained model in Python"


def readme_block() -> str:
    """The first ``python`` code block after the section heading."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index(SECTION):]
    return re.search(r"```python\n(.*?)```", section, re.DOTALL).group(1)  # type: ignore[union-attr]


def test_the_readme_drives_the_parallel_env_with_a_loaded_model(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    model = MAGADDPG("MlpPolicy", make_vec_env("sb3_magaddpg/Intersection-Heterogeneous-v2", seed=0),
                     buffer_size=100, learning_starts=0)
    model.save(tmp_path / "model.zip")
    code = readme_block()
    path_line = re.search(r'^path = ".*\.zip"$', code, re.MULTILINE)
    assert path_line is not None, "the block names the model file on a line 'path = \"....zip\"'"
    namespace: dict = {}
    exec(code.replace(path_line.group(0), f'path = "{tmp_path / "model.zip"}"'), namespace)
    assert namespace["env"].agents == []  # the episode ran to its end
    assert set(namespace["outcome"]) == {"cav_0", "cav_1", "cav_2", "cav_3"}
    assert len(safety_wrappers(namespace["env"])) == 1  # the inspector drove it
    printed = capsys.readouterr().out
    assert re.search(r"\{'cav_0': '(arrived|crashed|timed out)'", printed), printed
