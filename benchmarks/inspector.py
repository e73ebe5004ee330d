"""Does the safety inspector keep reckless proposals out of crashes? Shares of episodes with each kind of crash.

Usage::

    python benchmarks/inspector.py                       # every cell, 200 episodes, resumes finished cells
    python benchmarks/inspector.py --episodes 20 --scenarios cav_only --presets default
    python benchmarks/inspector.py --table               # the markdown table of the finished cells

Cells: every (preset, scenario, policy); each cell is written to
``benchmarks/results/inspector/<preset>/<scenario>/<policy>.json`` when it finishes, and skipped when that file
exists (so an interrupted run resumes; processes running at once share the cells: a ``.running`` file marks a
cell taken, ``--force`` reruns). ``--table`` writes ``benchmarks/results/inspector.md``.

- presets: ``default`` (the inspector's defaults: horizon from the stopping distance, plans with a braking
  fallback, committed CAVs first, a braking leader) and ``paper`` (T = 5 decision steps, candidates held);
- scenarios: the five registered ones (CAV-only, homogeneous, heterogeneous one lane, two and three lanes);
- policies proposing to the inspector (it corrects them): ``full`` (every CAV +1 always), ``random`` (uniform
  in [-1, 1]), ``pm1`` (-1 or +1 at random), ``stop-in-turn`` (the IDM reference until a random point of the
  CAV's left turn, then -1 for good: ``benchmarks/hv_collisions.py``);
- env seeds ``30_000_000 + k`` (never training or evaluation seeds), the same for every cell; the policies'
  randomness is seeded by the episode seed.

Collisions are found and classified at every simulation frame by ``benchmarks/hv_collisions.py``'s monitor
(the simulator's fault rules: lane change, rear-end, crossing). Columns, shares of episodes: ``CAV-CAV`` (a
collision between two CAVs), ``CAV rear-end`` (a CAV at fault in a rear-end, into any vehicle), ``HV lane
change into CAV`` (an HV that changed lanes into a CAV, the HV at fault), ``CAV-HV crossing`` by fault
(``CAV fault``, ``HV fault``, ``unknown``), ``crashed, no partner`` (a vehicle crashed with no other crashed
vehicle near it, any kind: highway-env crashes a pair that would overlap after one frame at their velocities, so
two vehicles passing fast can crash farther apart than the monitor pairs them), ``success``; ``corrected`` is
the share of inspected CAV-steps whose action was replaced; ``no way out`` the share where no candidate was
safe; ``inspector`` the inspector's share of the wall time of a step (scene, prior and Algorithm 2 against the
whole wrapped step).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from env_speed import commit
from hv_collisions import FrameMonitor, StopInTurn

from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.safety.inspector import InspectorConfig

SEED = 30_000_000


def code_version() -> str:
    """The commit the package was imported from, ``+dirty`` if ``sb3_magaddpg/`` had uncommitted changes."""
    root = Path(__file__).resolve().parents[1]
    status = subprocess.run(["git", "status", "--porcelain", "sb3_magaddpg"], cwd=root, capture_output=True,
                            text=True).stdout.strip()
    return commit() + ("+dirty" if status else "")


CODE = code_version()  # taken when the package is imported: the code every cell of this process runs
ROOT = Path(__file__).resolve().parent / "results"
SCENARIOS = {"cav_only": ("cav_only", 1), "homogeneous": ("homogeneous", 1), "heterogeneous": ("heterogeneous", 1),
             "two_lane": ("heterogeneous", 2), "three_lane": ("heterogeneous", 3)}
PRESETS = ("default", "paper")
POLICIES = ("full", "random", "pm1", "stop-in-turn")


class Proposals:
    """The proposing policies; ``reset`` at each episode with its seed."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.rng = np.random.default_rng(0)
        self.stop_in_turn = StopInTurn() if name == "stop-in-turn" else None

    def reset(self, joint: Any, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        if self.stop_in_turn is not None:
            self.stop_in_turn.new_episode(joint, seed)

    def __call__(self, obs: dict[str, np.ndarray], env: Any) -> dict[str, np.ndarray]:
        if self.stop_in_turn is not None:
            return self.stop_in_turn(obs, env)
        if self.name == "full":
            values = np.ones(len(obs))
        elif self.name == "random":
            values = self.rng.uniform(-1.0, 1.0, len(obs))
        else:
            values = self.rng.choice([-1.0, 1.0], len(obs))
        return {agent: np.array([value], dtype=np.float32) for agent, value in zip(obs, values, strict=True)}


def run_episode(env: Any, policy: Proposals, seed: int, clock: dict[str, float]) -> dict[str, Any]:
    """One episode with the inspector correcting ``policy``; its collisions, corrections and timing."""
    obs, _ = env.reset(seed=seed)
    joint = env.unwrapped
    policy.reset(joint, seed)
    monitor = FrameMonitor(joint.road, cav_pairs_only=True)  # the table's collisions all involve a CAV
    success, no_way_out, decisions, corrections = False, 0, 0, 0
    while env.agents:
        actions = policy(obs, env)
        start = time.perf_counter()
        obs, _, _, _, infos = env.step(actions)
        clock["step"] += time.perf_counter() - start
        result = env.last_result
        if result is not None:
            no_way_out += int((result.ci_after > 0).sum())
        for info in infos.values():
            if "safety" in info:
                decisions, corrections = info["safety"]["episode_decisions"], info["safety"]["episode_corrections"]
            if "success" in info:
                success = bool(info["success"])
    return {"seed": seed, "success": success, "decisions": decisions, "corrections": corrections,
            "no_way_out": no_way_out, "collisions": monitor.collisions}


def summarise(episodes: list[dict[str, Any]], clock: dict[str, float]) -> dict[str, Any]:
    n = max(len(episodes), 1)

    def share(pred: Any) -> float:
        return sum(1 for e in episodes if any(pred(c) for c in e["collisions"])) / n

    def cav_hv_crossing(fault: Any) -> Any:
        return lambda c: c["kind"] == "CAV-HV" and c["type"] == "crossing" and fault(c)

    decisions = max(sum(e["decisions"] for e in episodes), 1)
    return {
        "episodes": len(episodes),
        "cav_cav": share(lambda c: c["kind"] == "CAV-CAV"),
        "cav_rear_end": share(lambda c: c["type"] == "rear-end" and c["fault_is_cav"] is True),
        "hv_lane_change": share(lambda c: c["kind"] == "CAV-HV" and c["type"] == "lane-change"
                                and c["fault_is_cav"] is False),
        "crossing_cav_fault": share(cav_hv_crossing(lambda c: c["fault_is_cav"] is True)),
        "crossing_hv_fault": share(cav_hv_crossing(lambda c: c["fault_is_cav"] is False)),
        "crossing_unknown": share(cav_hv_crossing(lambda c: c["fault"] is None)),
        "success": sum(e["success"] for e in episodes) / n,
        "corrected": sum(e["corrections"] for e in episodes) / decisions,
        "no_way_out": sum(e["no_way_out"] for e in episodes) / decisions,
        "inspector": clock["inspect"] / max(clock["step"], 1e-9),
    }


def inspector_overrides(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items as ``InspectorConfig`` fields to override (the values Python literals)."""
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in {f.name for f in dataclasses.fields(InspectorConfig)}:
            raise ValueError(f"--inspector {item!r}: expected KEY=VALUE with KEY an InspectorConfig field")
        try:
            overrides[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            raise ValueError(f"--inspector {item!r}: {value!r} is not a Python literal (a number, True, False, ...)"
                             ) from None
    return overrides


def setting_name(preset: str, overrides: dict[str, Any]) -> str:
    """The folder of a preset with overrides: ``default+go_plans=True``."""
    return "+".join([preset, *(f"{key}={value}" for key, value in overrides.items())])


def cell_path(setting: str, scenario: str, policy: str) -> Path:
    return ROOT / "inspector" / setting / scenario / f"{policy}.json"


def run_cell(preset: str, scenario: str, policy_name: str, episodes: int, seed: int,
             overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    traffic, lanes = SCENARIOS[scenario]
    env = make_parallel_env(traffic=traffic, lanes=lanes, safety=True, safety_prior="stand_in", safety_preset=preset,
                            safety_inspector_config=overrides or None)
    clock = {"step": 0.0, "inspect": 0.0}
    inner = env._inspect

    def timed(*args: Any) -> Any:
        start = time.perf_counter()
        out = inner(*args)
        clock["inspect"] += time.perf_counter() - start
        return out

    env._inspect = timed
    policy = Proposals(policy_name)
    runs = [run_episode(env, policy, seed + k, clock)
            for k in tqdm(range(episodes), desc=f"{preset} / {scenario} / {policy_name}", unit="episode")]
    env.close()
    return {"commit": CODE, "preset": setting_name(preset, overrides or {}), "scenario": scenario,
            "policy": policy_name, "seed": seed,
            "summary": summarise(runs, clock),
            "collisions": [{"seed": e["seed"], **c} for e in runs for c in e["collisions"]]}


COLUMNS = [("episodes", "episodes", "{:d}"), ("cav_cav", "CAV-CAV", "{:.3f}"),
           ("cav_rear_end", "CAV rear-end", "{:.3f}"), ("hv_lane_change", "HV lane change into CAV", "{:.3f}"),
           ("crossing_cav_fault", "crossing, CAV fault", "{:.3f}"),
           ("crossing_hv_fault", "crossing, HV fault", "{:.3f}"), ("crossing_unknown", "crossing, unknown", "{:.3f}"),
           ("unpaired", "crashed, no partner", "{:.3f}"), ("success", "success", "{:.3f}"),
           ("corrected", "corrected", "{:.3f}"), ("no_way_out", "no way out", "{:.4f}"),
           ("inspector", "inspector", "{:.2f}")]


def unpaired_share(cell: dict[str, Any]) -> float:
    """The share of a cell's episodes with a vehicle crashed with no other crashed vehicle near it: highway-env
    crashes a pair whose rectangles would overlap after one frame at their velocities (the impact), and two
    vehicles passing each other fast can be crashed farther apart than the monitor pairs them."""
    seeds = {c["seed"] for c in cell["collisions"] if c["kind"] == "single"}
    return len(seeds) / max(cell["summary"]["episodes"], 1)


def table() -> str:
    """The markdown table of every finished cell (commit per row)."""
    lines = ["| preset | scenario | policy | " + " | ".join(c[1] for c in COLUMNS) + " | commit |",
             "|---|---|---|" + "---:|" * len(COLUMNS) + "---|"]
    settings = sorted((p.name for p in (ROOT / "inspector").iterdir() if p.is_dir()),
                      key=lambda name: (name.split("+")[0] not in PRESETS, PRESETS.index(name.split("+")[0])
                                        if name.split("+")[0] in PRESETS else 0, name))
    for setting in settings:
        for scenario in SCENARIOS:
            for policy in POLICIES:
                path = cell_path(setting, scenario, policy)
                if path.exists():
                    data = json.loads(path.read_text())
                    summary = dict(data["summary"])  # (a column added after a cell ran shows as "-")
                    summary["unpaired"] = unpaired_share(data)
                    values = " | ".join(f.format(summary[k]) if k in summary else "-" for k, _, f in COLUMNS)
                    lines.append(f"| {setting} | {scenario} | {policy} | {values} | `{data['commit']}` |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument("--table", action="store_true", help="write benchmarks/results/inspector.md and print it")
    parser.add_argument("--force", action="store_true", help="rerun finished cells")
    parser.add_argument("--inspector", nargs="+", metavar="KEY=VALUE", default=[],
                        help="InspectorConfig fields to override on top of each preset, e.g. go_plans=True (the "
                             "cells go to <preset>+KEY=VALUE)")
    args = parser.parse_args(argv)
    if args.episodes <= 0:
        parser.error(f"--episodes must be positive, got {args.episodes}")
    try:
        overrides = inspector_overrides(args.inspector)
    except ValueError as error:
        parser.error(str(error))
    if not args.table:
        for preset in args.presets:
            for scenario in args.scenarios:
                for policy in args.policies:
                    path = cell_path(setting_name(preset, overrides), scenario, policy)
                    running = path.with_suffix(".running")  # another process of this script has the cell
                    if (path.exists() or running.exists()) and not args.force:
                        continue
                    path.parent.mkdir(parents=True, exist_ok=True)
                    running.write_text(str(os.getpid()))
                    try:
                        data = run_cell(preset, scenario, policy, args.episodes, args.seed, overrides)
                        tmp = path.with_suffix(".tmp")
                        tmp.write_text(json.dumps(data, indent=1))
                        os.replace(tmp, path)
                    finally:
                        running.unlink(missing_ok=True)
    text = table()
    (ROOT / "inspector.md").write_text(f"`python benchmarks/inspector.py --table`\n\n{text}\n")
    print(text)


if __name__ == "__main__":
    main()
