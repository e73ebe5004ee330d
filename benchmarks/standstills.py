"""Why proposals guarded by the safety inspector time out: what each CAV left at the time limit is blocked by.

Usage::

    python benchmarks/standstills.py                                  # heterogeneous, full throttle, 200 episodes
    python benchmarks/standstills.py --scenarios two_lane --episodes 50 --json out.json
    python benchmarks/standstills.py --model models/magaddpg_heterogeneous_seed0.zip   # a trained policy's
    python benchmarks/standstills.py --model models/magaddpg_heterogeneous_seed0.zip --trace 30000033:2
    python benchmarks/standstills.py --inspector release_speed=0 hv_commitment=False   # a rule switched off
    python benchmarks/standstills.py --model models/magaddpg_twolane_seed0.zip --scenarios two_lane \
        --never results/time_limit/magaddpg_twolane_seed0/episodes.csv    # the episodes that never finished
    python benchmarks/standstills.py --tables a.json b.json          # saved runs' table, merged per scenario

``--model`` proposes with a trained model instead (deterministic, one batched forward pass per step, the game
prior on its attention as ``train_cli.py evaluate --safety`` runs it), on the same benchmark seeds.
``--trace SEED:CAV`` replays one episode and prints, per decision step, that CAV's state, its distance to each
conflict area with another CAV (``Scene.cav_entries``) and the inspector's action, and for each vehicle the
action conflicts with, its class above and how the road's yielding rule sees the pair
(``envs.traffic.IntersectionRoad.pair_sides``: entry, speed, inside / committed, rule 1's room) and, for a
standing one, how close its footprint circles and the real rectangles come along the CAV's next 25 and 12 m
(``circle_gap``, ``rectangle_gap``); for a waiting
CAV the release did not move, what full throttle would have met (the same inspection, its proposal +1).

The proposals and scenarios are ``benchmarks/inspector.py``'s (same seeds, ``30_000_000 + k``; ``--policy``
``full`` by default: every CAV proposes +1, so whatever keeps it from arriving is the inspector's doing or the
traffic's). For each episode that ends without success (a time-out, or a collision: counted apart, and listed after the
table with its type and the vehicle at fault by ``benchmarks/hv_collisions.py``'s rules), every CAV
still on the road at its last decision is classified by what its proposal conflicts with
(``InspectionResult.blockers``):

- ``reservation``: nothing, yet its action was replaced: a CAV in the box, or an HV committed to an area, holds
  an area on its path;
- ``released``: nothing, and it was waiting: the release rule made it go;
- ``free``: nothing and not replaced: it drives on (it lost its time earlier); a CAV that is waiting (slower than the
  release speed) is classified instead by what full throttle would meet, ``waits: <class>`` (the release found
  no faster candidate that is safe and admissible);
- otherwise one entry per blocking vehicle: ``CAV`` / ``HV`` / ``crashed``, ``moving`` / ``standing`` (speed
  above 0.1 m/s or not), and where it is: ``in path`` (at rest where it stands, its footprint and the CAV's
  overlap somewhere along the CAV's next 25 m), ``in margin`` (they do not, but come closer than the
  conflict distance) or ``clear`` (the conflict is with where it is predicted to go); for an HV, whom it is
  yielding to (``yields to me`` / ``yields to a CAV`` / ``yields to an HV``).

Each CAV is also marked ``box`` (committed: inside, or unable to stop before, a conflict area with another
CAV) or ``out``. The table counts the CAVs of each (box, blocker) kind; ``--json`` writes every case.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import csv
import json
import os
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from hv_collisions import FrameMonitor
from inspector import CODE, SCENARIOS, SEED, Proposals, inspector_overrides

import sb3_magaddpg.safety.wrapper as wrapper_module
from sb3_magaddpg.envs.geometry import polygons_intersecting, rectangle_corners
from sb3_magaddpg.evaluation.cli import policy_source
from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.safety.conflict import circle_radius, separations
from sb3_magaddpg.safety.scene import CAV, HV, Scene, posed_route
from sb3_magaddpg.safety.wrapper import attach_attention_source

LOOK = 25.0  # [m] of the CAV's route searched for the blocker's footprint at rest
STANDING = 0.1  # [m/s]
GAP_LOOK = 12.0  # [m] of the CAV's route along which the trace measures the rectangles' gap to a blocker


def circle_gap(scene: Scene, row: int, other: int) -> tuple[float, float]:
    """The closest the footprint circles' centres come [m], ``other`` at rest against ``row`` driving its next
    ``LOOK`` m, and that distance when the circles touch (``r_a + r_b``)."""
    samples = int(LOOK / scene.ds) + 1
    travel = np.linspace(0.0, LOOK, samples)[None, :]
    rest = np.zeros((1, samples))
    rows = np.array([other])
    gap = separations(np.ascontiguousarray(scene.path_xy[row]), travel, scene.length[row] / 4.0,
                      np.ascontiguousarray(scene.path_xy[rows]), rest, rest, scene.length[rows] / 4.0,
                      np.array([100.0]), scene.distances[0], scene.ds, samples)[0, 0].min()
    touching = float(circle_radius(scene.length[row], scene.width[row]) +
                     circle_radius(scene.length[other], scene.width[other]))
    return float(gap), touching


def where(scene: Scene, row: int, other: int, margin: float) -> str:
    """``in path``, ``in margin`` or ``clear``: ``other`` at rest against ``row`` driving its next ``LOOK`` m."""
    gap, touching = circle_gap(scene, row, other)
    return "in path" if gap < touching else ("in margin" if gap < touching + margin else "clear")


def _rectangle_gap(a: np.ndarray, b: np.ndarray) -> float:
    """The distance between two convex polygons (corners (4, 2)); 0 where they overlap."""
    if polygons_intersecting([tuple(p) for p in a], [tuple(p) for p in b], (0.0, 0.0), (0.0, 0.0))[0]:
        return 0.0

    def to_edges(points: np.ndarray, poly: np.ndarray) -> float:
        start, end = poly, np.roll(poly, -1, axis=0)
        along = end - start
        t = np.clip(np.einsum("pej,ej->pe", points[:, None] - start[None], along) / (along ** 2).sum(axis=1), 0, 1)
        nearest = start[None] + t[..., None] * along[None]
        return float(np.linalg.norm(points[:, None] - nearest, axis=-1).min())

    return min(to_edges(a, b), to_edges(b, a))


def rectangle_gap(scene: Scene, row: int, vehicle: Any, other: Any) -> float:
    """The closest the real rectangles come [m]: ``other`` as it stands, ``vehicle`` (the CAV of ``row``) at
    every route sample of its next :data:`GAP_LOOK` m, its route posed at its real position and heading
    (``scene.posed_route`` at rest), not the centre line the inspector plans on. The vehicles as they are when
    it is called (the trace: after the step, as the road's rule), the route as ``scene`` sampled it."""
    ahead = (scene.distances >= 0.0) & (scene.distances <= GAP_LOOK)
    points, headings = posed_route(scene.path_xy[row, ahead], scene.path_heading[row, ahead], scene.distances[ahead],
                                   np.asarray(vehicle.position, dtype=float), float(vehicle.heading), vehicle.LENGTH)
    standing = np.array(rectangle_corners(*other.position, other.heading, other.LENGTH, other.WIDTH))
    return min(_rectangle_gap(np.array(rectangle_corners(*xy, h, vehicle.LENGTH, vehicle.WIDTH)), standing)
               for xy, h in zip(points, headings, strict=True))


def blocker(scene: Scene, row: int, other: int, margin: float) -> str:
    """One blocking vehicle as the table names it."""
    kind = {CAV: "CAV", HV: "HV"}.get(int(scene.kind[other]), "crashed")
    state = "moving" if scene.speed[other] > STANDING else "standing"
    text = f"{kind} {state} {where(scene, row, other, margin)}"
    if scene.kind[other] == HV and scene.stop_for[other] >= 0:
        target = int(scene.stop_for[other])
        text += " yields to " + ("me" if target == row else "a CAV" if scene.kind[target] == CAV else "an HV")
    return text


def full_throttle(scene: Scene, margin: float, i: int, call: tuple[tuple, dict], inspect: Any) -> list[str]:
    """What CAV ``i`` would meet proposing +1 in the inspection of ``scene`` (``call``: its arguments, the others'
    proposals kept): its blockers' classes, ``held by a reservation``, or ``free``."""
    (actions, order, *rest), kwargs = call
    throttle = np.array(actions, dtype=float)
    throttle[i] = 1.0
    full = inspect(throttle, order, *rest, **kwargs)
    row = int(scene.cav_rows[i])
    met = [blocker(scene, row, int(m), margin) for m in full.blockers[i]]
    return met or ["held by a reservation" if full.corrected[i] else "free"]


@contextlib.contextmanager
def recorded_inspections() -> Iterator[tuple[list[tuple[tuple, dict]], Any]]:
    """Inside, the safety wrapper's inspections record their arguments: (the last call's, in a list, and the
    inspection itself, to run it again on changed proposals)."""
    calls: list[tuple[tuple, dict]] = []
    inspect = wrapper_module.inspect

    def recorded(*args: Any, **kwargs: Any) -> Any:
        calls[:] = [(args, kwargs)]
        return inspect(*args, **kwargs)

    wrapper_module.inspect = recorded
    try:
        yield calls, inspect
    finally:
        wrapper_module.inspect = inspect


def classify(env: Any, last: tuple[Scene, Any, tuple[tuple, dict] | None] | None = None,
             inspect: Any = None) -> list[dict[str, Any]]:
    """The CAVs of the env's last inspection (or of ``last``: a scene, its result and the inspection's arguments)
    and what blocks each.

    A CAV whose own proposal meets nothing and was left as it was is ``free``; if it is waiting (slower than the
    release speed) and the inspection's ``call`` is given, it is classified instead by what full throttle would
    meet (``waits: ...``): a waiting CAV the release did not move has no faster safe, admissible candidate."""
    scene, result, call = (env.last_scene, env.last_result, None) if last is None else last
    margin = env.config.margin
    cases = []
    for i, row in enumerate(scene.cav_rows):
        found = [blocker(scene, int(row), int(m), margin) for m in result.blockers[i]]
        if not found:
            found = ["released" if result.released[i] else "reservation" if result.corrected[i] else "free"]
        waiting = scene.speed[row] < env.config.release_speed and result.actions[i] < 1.0
        if found == ["free"] and waiting and call is not None:
            found = [f"waits: {what}" for what in full_throttle(scene, margin, i, call, inspect)]
        cases.append({"cav": int(scene.ids[row]), "box": bool(result.committed[i]),
                      "speed": round(float(scene.speed[row]), 2), "blockers": sorted(set(found))})
    return cases


def setup(scenario: str, policy_name: str, model: str | None,
          inspector: dict[str, Any] | None = None) -> tuple[Any, Any, str]:
    """The guarded env of the scenario, the proposing policy (``model``'s if given) and its name.

    ``inspector``: ``InspectorConfig`` fields to override (named in the policy's name).
    """
    traffic, lanes = SCENARIOS[scenario]
    env = make_parallel_env(traffic=traffic, lanes=lanes, safety=True, safety_inspector_config=inspector or None)
    settings = "".join(f", {key}={value}" for key, value in (inspector or {}).items())
    if model is None:
        return env, Proposals(policy_name), policy_name + settings
    source = policy_source(model, None, True)
    if source.setup.prior == "attention":
        attach_attention_source(env, source.attention)
    return env, source.policy, os.path.basename(model) + settings


def start(env: Any, policy: Any, seed: int) -> dict[str, np.ndarray]:
    """Reset the env and the policy (a benchmark proposal's generator) to the episode of ``seed``."""
    obs, _ = env.reset(seed=seed)
    if isinstance(policy, Proposals):
        policy.reset(env.unwrapped, seed)
    return obs


def run(scenario: str, policy_name: str, seeds: list[int], model: str | None = None,
        inspector: dict[str, Any] | None = None) -> dict[str, Any]:
    """The episodes of ``seeds``; the unsuccessful ones classified. With ``model``, its policy proposes."""
    env, policy, policy_name = setup(scenario, policy_name, model, inspector)
    failures, successes = [], 0
    with recorded_inspections() as (calls, inspect):
        for seed in tqdm(seeds, desc=scenario, unit="episode", dynamic_ncols=True):
            obs = start(env, policy, seed)
            monitor = FrameMonitor(env.unwrapped.road, cav_pairs_only=True)
            success, crashed, last = False, False, None
            while env.agents:
                obs, _, _, _, infos = env.step(policy(obs, env))
                success = success or any(info.get("success", False) for info in infos.values())
                crashed = crashed or any(info.get("crashed", False) for info in infos.values())
                if env.last_result is not None:
                    last = (env.last_scene, env.last_result, calls[0] if calls else None)
            cases = [] if last is None else classify(env, last, inspect)  # the last decision's, classified once
            if success:
                successes += 1
            else:
                failures.append({"seed": seed, "collision": crashed, "cavs": cases,
                                 "collisions": [c for c in monitor.collisions if c["kind"] != "HV-HV"]})
    contiguous = seeds == list(range(seeds[0], seeds[0] + len(seeds)))
    return {"commit": CODE, "scenario": scenario, "policy": policy_name, "episodes": len(seeds), "seed": seeds[0],
            **({} if contiguous else {"seeds": seeds}), "successes": successes, "failures": failures}


def never_finished(path: str) -> list[int]:
    """The seeds of an ``episodes.csv`` whose episodes ended without success and without a crash.

    Of an evaluation run to a longer time limit (``experiments/time_limit.py``), the episodes that never finished:
    a standstill that did not resolve."""
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    if rows and not {"seed", "success", "cavs_crashed"} <= set(rows[0]):
        raise ValueError(f"{path}: not an episodes.csv of train_cli.py evaluate (needs seed, success, cavs_crashed)")
    return [int(row["seed"]) for row in rows if row["success"] != "True" and int(row["cavs_crashed"]) == 0]


def _side(side: Any) -> str:
    state = "inside" if side.inside else "committed" if side.committed else "free"
    return f"entry {side.entry:.1f} m, {side.speed:.1f} m/s, {state}, room {side.room:.1f}"


def trace(scenario: str, policy_name: str, seed: int, cav: int, model: str | None = None,
          inspector: dict[str, Any] | None = None) -> str:
    """One episode's timeline for CAV ``cav``: per decision step, its state and the inspector's decision, and per
    vehicle its action conflicts with, where that one is (at the decision) and how the road's yielding rule sees
    the pair (once the step has run: the rule is applied at every frame)."""
    env, policy, _ = setup(scenario, policy_name, model, inspector)
    obs = start(env, policy, seed)
    lines = []
    with recorded_inspections() as (calls, inspect):
        while env.agents:
            obs, *_ = env.step(policy(obs, env))
            lines += decision_lines(env, cav, calls[0] if calls else None, inspect)
    return "\n".join(lines)


def decision_lines(env: Any, cav: int, call: tuple[tuple, dict] | None, inspect: Any) -> list[str]:
    """The trace of one decision step (:func:`trace`); for a waiting CAV the release did not move, also what
    full throttle would have met (the same inspection with its proposal replaced by +1)."""
    joint, lines = env.unwrapped, []
    scene, result = env.last_scene, env.last_result
    ids = [] if scene is None or result is None else [int(scene.ids[row]) for row in scene.cav_rows]
    if cav not in ids:
        return lines
    i = ids.index(cav)
    row = int(scene.cav_rows[i])
    x, y = scene.positions()[row]
    areas = [f"CAV {ids[j]} {'inside' if e <= 0 else f'{e:.0f} m'}" for j, e in enumerate(scene.cav_entries[i])
             if np.isfinite(e)]
    lines.append(f"t={joint.time:5.1f} s  CAV {cav} at ({x:.1f}, {y:.1f}) {scene.speed[row]:.1f} m/s, action "
                 f"{result.actions[i]:+.2f}{' (corrected)' if result.corrected[i] else ''}, rank {result.rank[i]}"
                 f"{', in the box' if result.committed[i] else ''}; areas with {', '.join(areas) or 'no CAV'}")
    vehicles = {v.vehicle_id: v for v in joint.road.vehicles}
    for m in result.blockers[i]:
        other = int(scene.ids[m])
        sides = joint.road.pair_sides(vehicles[cav], vehicles[other]) if other in vehicles else None
        rule = "" if sides is None else \
            f"; the road after the step: CAV {_side(sides[0])} | other {_side(sides[1])}"
        gap = ""
        if other in vehicles and scene.speed[m] <= STANDING:
            centres, touching = circle_gap(scene, row, int(m))
            gap = (f"; circles {centres:.2f} m (touching {touching:.2f}), rectangles "
                   f"{rectangle_gap(scene, row, vehicles[cav], vehicles[other]):.2f} m apart")
        lines.append(f"        {blocker(scene, row, int(m), env.config.margin)} (vehicle {other}){gap}{rule}")
    waiting = scene.speed[row] < env.config.release_speed and not result.released[i]
    if waiting and call is not None and result.actions[i] < 1.0:
        lines.append(f"        full throttle: {', '.join(full_throttle(scene, env.config.margin, i, call, inspect))}")
    return lines


def merged(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The results of several runs (``--json`` files) as one per scenario: episodes, successes and failures summed,
    the policies named together (e.g. the seeds of one algorithm)."""
    by_scenario: dict[str, dict[str, Any]] = {}
    for res in results:
        into = by_scenario.setdefault(res["scenario"], {"scenario": res["scenario"], "policies": [], "commits": set(),
                                                        "episodes": 0, "successes": 0, "failures": []})
        into["policies"].append(res["policy"])
        into["commits"].add(res["commit"])
        into["episodes"] += res["episodes"]
        into["successes"] += res["successes"]
        into["failures"] += res["failures"]
    return [{**r, "policy": f"{len(r['policies'])} runs", "commit": ", ".join(sorted(r.pop("commits")))}
            for r in by_scenario.values()]


def table(results: list[dict[str, Any]]) -> str:
    """Markdown: per scenario, the time-outs and the counts of (box, blocker) among their CAVs."""
    lines = ["| scenario | policy | episodes | success | collisions | time-outs | CAV in | blocked by | CAVs |",
             "|---|---|---:|---:|---:|---:|---|---|---:|"]
    for res in results:
        timeouts = [f for f in res["failures"] if not f["collision"]]
        counts = collections.Counter((("box" if c["box"] else "out"), b) for f in timeouts for c in f["cavs"]
                                     for b in c["blockers"])
        share = res["successes"] / res["episodes"]
        head = (f"| {res['scenario']} | {res['policy']} | {res['episodes']} | {share:.3f} | "
                f"{len(res['failures']) - len(timeouts)} | {len(timeouts)} |")
        rows = counts.most_common() or [(("-", "-"), 0)]
        for n, ((box, what), count) in enumerate(rows):
            lines.append((head if n == 0 else "| | | | | | |") + f" {box} | {what} | {count} |")
    crashes = [(res["scenario"], f["seed"], c) for res in results for f in res["failures"]
               for c in f.get("collisions", [])]
    if crashes:
        lines += ["", "| scenario | seed | frame | vehicles | kind | type | at fault |",
                  "|---|---:|---:|---|---|---|---|"]
        for scenario, seed, c in crashes:
            fault = "unknown" if c["fault"] is None else f"{c['fault']} ({'CAV' if c['fault_is_cav'] else 'HV'})"
            lines.append(f"| {scenario} | {seed} | {c['frame']} | {', '.join(map(str, c['ids']))} | {c['kind']} | "
                         f"{c['type']} | {fault} |")
    commits = sorted({c for r in results for c in r["commit"].split(", ")})  # (merged runs name theirs together)
    return "\n".join(lines) + f"\n\nOn {', '.join(f'`{c}`' for c in commits)}.\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=["heterogeneous"], choices=list(SCENARIOS))
    parser.add_argument("--policy", default="full", choices=["full", "random", "pm1"])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--never", metavar="EPISODES_CSV", default=None,
                        help="instead of --seed/--episodes: the episodes of this episodes.csv that never finished "
                             "(no success, no crash; e.g. results/time_limit/<cell>/episodes.csv, run to 60 s)")
    parser.add_argument("--model", default=None, help="a trained model's archive proposes instead of --policy")
    parser.add_argument("--json", default=None, help="write every classified case to this file")
    parser.add_argument("--trace", metavar="SEED:CAV", default=None,
                        help="print one episode's timeline for one CAV (the first scenario) instead of the table")
    parser.add_argument("--tables", nargs="+", metavar="JSON", default=None,
                        help="print the table of these --json files, merged per scenario, and run nothing")
    parser.add_argument("--inspector", nargs="+", metavar="KEY=VALUE", default=[],
                        help="InspectorConfig fields to override, e.g. release_speed=0 hv_commitment=False")
    args = parser.parse_args(argv)
    if args.tables is not None:
        loaded = []
        for path in args.tables:
            if not os.path.isfile(path):
                parser.error(f"--tables {path}: no such file")
            with open(path) as handle:
                loaded += json.load(handle)
        print(table(merged(loaded)))
        return
    if args.model is not None and not os.path.isfile(args.model):
        parser.error(f"--model {args.model}: no such file")
    try:
        inspector = inspector_overrides(args.inspector)
    except ValueError as error:
        parser.error(str(error))
    if args.trace is not None:
        seed, _, cav = args.trace.partition(":")
        if not (seed.isdigit() and cav.isdigit()):
            parser.error(f"--trace {args.trace}: expected SEED:CAV, e.g. 30000033:2")
        print(trace(args.scenarios[0], args.policy, int(seed), int(cav), args.model, inspector))
        return
    if args.never is not None:
        if not os.path.isfile(args.never):
            parser.error(f"--never {args.never}: no such file")
        seeds = never_finished(args.never)
        if not seeds:
            parser.error(f"--never {args.never}: every episode there finished or crashed")
    else:
        seeds = list(range(args.seed, args.seed + args.episodes))
    results = [run(scenario, args.policy, seeds, args.model, inspector) for scenario in args.scenarios]
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=1)
    print(table(results))


if __name__ == "__main__":
    main()
