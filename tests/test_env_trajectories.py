"""The env's whole episodes are bit for bit those of the simulator the committed models were trained on.

``tests/data/env_trajectories.npz`` was recorded by ``tests/env_trajectories.py`` on ``256b0fb``: nine scenarios
(heterogeneous traffic on one, two and three lanes, homogeneous with highway-env's yielding rule, CAVs only; with
and without the safety wrapper; full throttle, seeded random and scripted actions), 19 whole episodes, 793 steps,
with lane changes, yields, collisions and their impacts. At every step every vehicle's position, heading and speed
must be equal to the last bit, its lane, crash flag, style and route the same (the HV spawns included), and the
digest of the step's observations, rewards, terminations, truncations and infos the same.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.env_trajectories import GOLDEN, SCENARIOS, episodes, load


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    return load(GOLDEN)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_episodes_bit_for_bit(golden: dict[str, np.ndarray], name: str) -> None:
    counts, floats = golden[f"{name}/counts"], golden[f"{name}/floats"]
    labels, digests = golden[f"{name}/labels"], golden[f"{name}/digests"]
    offsets = np.concatenate([[0], np.cumsum(counts)])
    steps = 0
    for step, (values, names, digest) in enumerate(episodes(name)):
        assert step < counts.size, f"{name}: more steps than recorded ({counts.size})"
        expected = slice(offsets[step], offsets[step + 1])
        assert names == labels[expected].tolist(), f"{name}, step {step}: vehicles, lanes or crashes differ"
        assert values.tobytes() == floats[expected].tobytes(), (
            f"{name}, step {step}: states differ by up to {np.abs(values - floats[expected]).max():.3g}")
        assert digest == digests[step].tobytes(), f"{name}, step {step}: observations, rewards or infos differ"
        steps += 1
    assert steps == counts.size, f"{name}: {steps} steps, {counts.size} recorded"
