"""experiments/time_limit.py: success by each time limit from one longer run, the fate of the episodes that fail at
30 s, the check against the filed success, through the stand-in train_cli.py (tests/grid_stand_in.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments import time_limit
from tests.test_heldout import a_root


def test_success_by_a_limit_and_the_fates_of_the_late_episodes() -> None:
    episodes = [(True, 11.0, False), (True, 30.0, False), (True, 38.0, False), (False, 12.0, True),
                (False, 44.0, True), (False, 60.0, False)]
    assert time_limit.success_by(episodes, 30.0) == pytest.approx(2 / 6)  # ending at 30.0 s is within it
    assert time_limit.success_by(episodes, 40.0) == pytest.approx(3 / 6)
    assert time_limit.outcomes(episodes) == {"failed_at_limit": 4, "finished_later": 1, "crashed_by_limit": 1,
                                             "crashed_later": 1, "not_done": 1}


def test_the_committed_models_and_full_throttle_run_longer_and_are_checked(tmp_path: Path) -> None:
    root = a_root(tmp_path, {"magaddpg_cavonly_seed0": 0.4, "magaddpg_cavonly_seed1": 0.75,
                             "attention_maddpg_cavonly_seed0": 0.4, "maddpg_cavonly_seed0": 0.4})
    (root / "results" / "attention_maddpg_cavonly_seed0_with_inspector").mkdir()  # the ablation's filed summary
    (root / "results" / "attention_maddpg_cavonly_seed0_with_inspector" / "summary.json").write_text(
        json.dumps({"episodes": 5, "success_rate": 0.4}))
    (root / "results" / "full_CAVOnly").mkdir()
    (root / "results" / "full_CAVOnly" / "summary.json").write_text(json.dumps({"episodes": 5, "success_rate": 0.4}))

    record = time_limit.main(["--root", str(root), "--duration", "45", "--limits", "40"])
    assert record["limits"] == [30.0, 40.0, 45.0]
    cells = {cell["name"]: cell for cell in record["cells"]}
    assert sorted(cells) == ["attention_maddpg_cavonly_seed0_with_inspector", "full_cavonly", "magaddpg_cavonly_seed0",
                             "magaddpg_cavonly_seed1"]  # MADDPG runs unguarded: no kind of this check
    assert cells["magaddpg_cavonly_seed0"]["success_by"] == {"30.0": 0.4, "40.0": 0.6, "45.0": 0.6}
    assert cells["magaddpg_cavonly_seed0"]["matches_filed"] and not cells["magaddpg_cavonly_seed1"]["matches_filed"]
    calls = [json.loads(line) for line in (root / "calls.jsonl").read_text().splitlines()]
    assert all(c[c.index("--duration") + 1] == "45" and c[c.index("--seed") + 1] == "10000000" for c in calls)
    guarded = {c[c.index("--model") + 1].split("/")[-1] if "--model" in c else "full": "--safety" in c for c in calls}
    assert guarded == {"magaddpg_cavonly_seed0.zip": False, "magaddpg_cavonly_seed1.zip": False,
                       "attention_maddpg_cavonly_seed0.zip": True, "full": True}  # MA-GA-DDPG: its own default
    text = (root / "results" / "time_limit" / "README.md").read_text()
    assert "| CAV only | MA-GA-DDPG | 2 | 0.400 | 0.600 | 0.600 | **no** | 6: 0 / 2 / 2 / 2 | 0.40 0.40 | 0.60 0.60 |" \
        in text
    assert "| CAV only | Full throttle + inspector | 1 | 0.400 | 0.600 | 0.600 | yes |" in text

    time_limit.main(["--root", str(root), "--duration", "45"])  # done already: nothing runs again
    assert len((root / "calls.jsonl").read_text().splitlines()) == len(calls)


def test_a_limit_not_longer_than_the_scenarios_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    root = a_root(tmp_path, {"magaddpg_cavonly_seed0": 0.4})
    with pytest.raises(SystemExit):
        time_limit.main(["--root", str(root), "--duration", "30"])
    assert "must be longer than the scenarios' 30 s" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        time_limit.main(["--root", str(root), "--limits", "20"])
    assert "--limits must lie in [30, --duration]" in capsys.readouterr().err
