"""benchmarks/standstills.py: the table of classified time-outs, and one CAV's traced episode."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_trace_of_a_cav_behind_a_standing_vehicle() -> None:
    # full throttle in heterogeneous traffic, the benchmark's first seed: every CAV is corrected at some step
    command = [sys.executable, str(ROOT / "benchmarks" / "standstills.py"), "--trace", "30000000:0"]
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    steps = [line for line in result.stdout.splitlines() if line.startswith("t=")]
    assert steps and all("CAV 0 at (" in line and "m/s, action " in line for line in steps)
    assert all("; areas with " in line for line in steps)
    assert any("; areas with CAV " in line for line in steps)  # CAV 0's left turn crosses the others' paths
    assert any("(corrected)" in line for line in steps)
    details = [line for line in result.stdout.splitlines() if line.startswith("        ")]
    blockers = [line for line in details if not line.startswith("        full throttle: ")]
    assert blockers and all("(vehicle " in line for line in blockers)
    throttle = [line.split(": ", 1)[1] for line in details if line.startswith("        full throttle: ")]
    assert all(what in ("free", "held by a reservation") or what.split(" ")[0] in ("CAV", "HV", "crashed")
               for what in throttle)
    assert all("; the road after the step: CAV entry " in line for line in blockers if "the road" in line)


def test_a_bad_trace_argument_is_named() -> None:
    command = [sys.executable, str(ROOT / "benchmarks" / "standstills.py"), "--trace", "30000000"]
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 2 and "--trace 30000000: expected SEED:CAV" in result.stderr


def test_inspector_overrides_are_named_and_bad_ones_refused() -> None:
    command = [sys.executable, str(ROOT / "benchmarks" / "standstills.py"), "--episodes", "1", "--scenarios",
               "cav_only", "--inspector", "release_speed=0", "hv_commitment=False"]
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "| cav_only | full, release_speed=0, hv_commitment=False | 1 |" in result.stdout
    for bad, message in [("horizn=8", "'horizn=8': expected KEY=VALUE with KEY an InspectorConfig field"),
                         ("release_speed=fast", "'fast' is not a Python literal")]:
        result = subprocess.run([*command[:-2], bad], capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert result.returncode == 2 and message in result.stderr, result.stderr


def test_the_table_counts_the_cavs_of_the_time_outs() -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import standstills

    results = [{"commit": "abc", "scenario": "heterogeneous", "policy": "full", "episodes": 4, "successes": 2,
                "failures": [{"seed": 1, "collision": True, "cavs": []},
                             {"seed": 2, "collision": False, "cavs": [
                                 {"cav": 0, "box": True, "speed": 0.0, "blockers": ["CAV standing in path"]},
                                 {"cav": 1, "box": False, "speed": 0.0, "blockers": ["reservation"]}]}]}]
    lines = standstills.table(results).splitlines()
    assert lines[2] == "| heterogeneous | full | 4 | 0.500 | 1 | 1 | box | CAV standing in path | 1 |"
    assert lines[3] == "| | | | | | | out | reservation | 1 |" and lines[-1] == "On `abc`."


def test_runs_merge_per_scenario_and_never_finished_episodes_are_read(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import standstills

    def one(policy: str, scenario: str, commit: str, blocker: str) -> dict:
        return {"commit": commit, "scenario": scenario, "policy": policy, "episodes": 2, "successes": 1,
                "failures": [{"seed": 5, "collision": False,
                              "cavs": [{"cav": 0, "box": False, "speed": 0.0, "blockers": [blocker]}]}]}

    runs = [one("seed0.zip", "two_lane", "abc", "reservation"), one("seed1.zip", "two_lane", "def", "reservation"),
            one("seed0.zip", "three_lane", "abc", "free")]
    lines = standstills.table(standstills.merged(runs)).splitlines()
    assert lines[2] == "| two_lane | 2 runs | 4 | 0.500 | 0 | 2 | out | reservation | 2 |"
    assert lines[3] == "| three_lane | 1 runs | 2 | 0.500 | 0 | 1 | out | free | 1 |"
    assert lines[-1] == "On `abc`, `def`."
    saved = tmp_path / "runs.json"
    saved.write_text(json.dumps(runs))
    result = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standstills.py"), "--tables", str(saved)],
                            capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0 and lines[2] in result.stdout, result.stderr

    episodes = tmp_path / "episodes.csv"
    episodes.write_text("episode,seed,success,duration_s,cavs_crashed\n0,10,True,12.0,0\n1,11,False,60.0,0\n"
                        "2,12,False,41.5,1\n3,13,False,60.0,0\n")
    assert standstills.never_finished(str(episodes)) == [11, 13]  # not the success, not the crash
    done = tmp_path / "done.csv"
    done.write_text("episode,seed,success,duration_s,cavs_crashed\n0,10,True,12.0,0\n")
    result = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standstills.py"), "--never", str(done)],
                            capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 2 and "every episode there finished or crashed" in result.stderr, result.stderr


def test_a_waiting_cav_whose_own_proposal_meets_nothing_is_classified_by_full_throttle(tmp_path: Path) -> None:
    # a committed model's test scenario whose CAV 0 stands to the time limit braking, with nothing in the way of
    # its braking (results/time_limit, before go plans: it never finishes): not "free", what full throttle would meet
    out = tmp_path / "case.json"
    command = [sys.executable, str(ROOT / "benchmarks" / "standstills.py"), "--model",
               str(ROOT / "models" / "attention_maddpg_homogeneous_seed0.zip"), "--scenarios", "homogeneous",
               "--seed", "10000018", "--episodes", "1", "--json", str(out), "--inspector", "go_plans=False"]
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    (failure,) = json.loads(out.read_text())[0]["failures"]
    (cav,) = [c for c in failure["cavs"] if c["cav"] == 0]
    assert cav["speed"] < 3.0 and cav["blockers"] and all(b.startswith("waits: ") for b in cav["blockers"])
    assert "| waits: " in result.stdout
