"""The safety inspector decides bit for bit as on the commit its decisions were recorded on.

``tests/data/inspections.npz`` was recorded by ``python tests/env_trajectories.py --inspections`` on ``0aa8d68``:
the guarded scenarios of ``tests/env_trajectories.py`` (:data:`~tests.env_trajectories.INSPECTED`: heterogeneous
traffic on one, two and three lanes, homogeneous and CAV-only; full throttle, seeded random and scripted actions),
762 inspected steps. At every step each CAV's executed action, corrected flag, rank, committed flag, CI before and
after and release must be equal, and the digests of the whole ``InspectionResult`` (the plans and blockers
too), of the whole ``Scene`` it was decided on (every array, its dtype and shape) and of the vehicles' states
after the step the same.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.env_trajectories import DECISIONS, INSPECTED, INSPECTIONS, inspections, load


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    return load(INSPECTIONS)


@pytest.mark.parametrize("name", list(INSPECTED))
def test_inspections_bit_for_bit(golden: dict[str, np.ndarray], name: str) -> None:
    counts, decisions, digests = golden[f"{name}/counts"], golden[f"{name}/decisions"], golden[f"{name}/digests"]
    offsets = np.concatenate([[0], np.cumsum(counts)])
    steps = 0
    for step, (values, *step_digests) in enumerate(inspections(name)):
        assert step < counts.size, f"{name}: more inspected steps than recorded ({counts.size})"
        expected = decisions[offsets[step]:offsets[step + 1]]
        for column, field in enumerate(DECISIONS):
            assert values[:, column].tobytes() == expected[:, column].tobytes(), (
                f"{name}, step {step}: {field} {values[:, column].tolist()}, recorded {expected[:, column].tolist()}")
        for what, digest, recorded in zip(("InspectionResult", "Scene", "vehicles"), step_digests, digests[step],
                                          strict=True):
            assert digest == recorded.tobytes(), f"{name}, step {step}: the {what} differs"
        steps += 1
    assert steps == counts.size, f"{name}: {steps} inspected steps, {counts.size} recorded"
