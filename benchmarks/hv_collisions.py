"""Who is at fault in the collisions involving HVs: two CAV policies, the current world (v2) against the v0 rules.

Usage::

    python benchmarks/hv_collisions.py                  # 200 episodes per (policy, world)
    python benchmarks/hv_collisions.py --quick          # 20 episodes
    python benchmarks/hv_collisions.py --episodes 50 --worlds v2 --json out.json

Scenarios: heterogeneous traffic, ``--lanes`` lanes (1), env seeds ``20_000_000 + k`` (never training or
the default evaluation seeds); every (policy, world) runs on the same seeds.

Policies:

- ``stop-in-turn``: every CAV drives by the IDM reference (``references.idm_policy()``) until, at a decision,
  it is past a point of its left turn drawn uniformly along its box lane ``ir{c} -> il{c+1}`` (per CAV and
  episode, from the episode seed), then it brakes at -1 and keeps -1 for the rest of the episode: a CAV
  stopped for good inside the junction box, an obstacle the HVs must not drive into.
- ``fcfs``: the FCFS reservation reference (``references.fcfs_policy()``).

Worlds: ``v2`` (the default config: HVs yield to committed vehicles, leaders across connected lanes) and
``v0 rules`` (``hv_yield_rule="lane_priority"``, ``neighbour_vehicles_connected_lanes=False``).

Collisions are found at the simulation frame (10 Hz; the road's ``step`` is wrapped on each new road): a
collision is a vehicle that becomes crashed at a frame, paired with the nearest other vehicle that became
crashed at the same frame within 6 m (centres), else with the nearest vehicle already crashed within 6 m
(a vehicle driving into a wreck). Fault rules, in order:

- **lane-change**: exactly one of the two moved to a parallel lane (a MOBIL lane change, also inside the
  junction box) within the 3 s before the crash: that one is at fault (it must give way to the traffic on
  the lane it enters);

- **rear-end**: at the frame before the crash the two share a lane ahead (``routes.shares_lane_ahead``) or
  their headings are within 30 degrees; the follower (the one behind the other along its own heading,
  ``front_distance_to``) is at fault;
- **crossing** otherwise: for every pair of vehicles within 40 m of each other (at least one not crashed)
  the first frame each one's ``conflict_entries(route_path(a, L_a), route_path(b, L_b))`` is 0
  (``L = road.look_ahead``) is recorded, with whether the other one was then committed
  (``road.conflict_side(other, entry_other, a).committed``: inside, or unable to stop before the area at
  its braking limit after its response time). At the crash the vehicle that entered while the other was
  committed is at fault (both did: the one that entered first, since it entered while the other could no
  longer stop, and the other then had no way out); if neither did, the one that entered last
  (if only one of them entered: that one); "unknown" if neither entry was recorded or both entered at the
  same frame without either condition deciding.

Columns, per (policy, world), shares of episodes unless said otherwise:

- ``CAV-HV``: episodes with at least one CAV-HV collision; ``HV fault`` / ``CAV fault`` / ``unknown``:
  with at least one CAV-HV collision of that fault; ``rear-end`` / ``crossing``: with at least one CAV-HV
  collision of that type;
- ``CAV-CAV``: episodes with a CAV-CAV collision; ``HV-HV/ep``: HV-HV collisions per episode;
- ``success``: the env's ``success`` at the episode's end (all four CAVs arrived, none crashed);
- ``vehicles``: mean number of vehicles on the road over the decisions.

After the table the CAV-HV collisions with the HV at fault are listed (policy, world, seed, frame of the
episode at 10 Hz, vehicle ids, type) for reproduction.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections import defaultdict
from typing import Any

import numpy as np
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from env_speed import commit

from sb3_magaddpg.envs.conflicts import conflict_entries
from sb3_magaddpg.envs.routes import route_paths, shares_lane_ahead
from sb3_magaddpg.evaluation.references import fcfs_policy, idm_policy
from sb3_magaddpg.make_env import make_parallel_env

SEED = 20_000_000
WORLDS: dict[str, dict[str, Any]] = {
    "v2": {},
    "v0 rules": {"hv_yield_rule": "lane_priority", "neighbour_vehicles_connected_lanes": False},
}
PAIR_DISTANCE = 6.0  # [m] centres of a colliding pair
TRACK_DISTANCE = 40.0  # [m] pairs tracked for conflict-area entries
REAR_END_HEADING = math.radians(30.0)
LANE_CHANGE_FRAMES = 30  # a crash within 3 s (10 Hz) of one vehicle's move to a parallel lane is that vehicle's


# -- policies ---------------------------------------------------------------------------------------
class StopInTurn:
    """IDM reference until a random point of the CAV's left turn, then -1 for good."""

    def __init__(self) -> None:
        self.idm = idm_policy()
        self._road_key: int | None = None
        self.stop_at: dict[int, tuple[tuple, float]] = {}
        self.stopped: set[int] = set()

    def new_episode(self, joint: Any, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self._road_key = id(joint.road)
        self.stopped = set()
        self.stop_at = {}
        for k, cav in enumerate(joint.controlled_vehicles):
            index = next(i for i in cav.route if i[0].startswith("ir"))
            length = joint.road.network.get_lane(index).length
            self.stop_at[k] = (index[:2], float(rng.uniform(0.0, length)))

    def __call__(self, obs: dict[str, np.ndarray], env: Any) -> dict[str, np.ndarray]:
        joint = env.unwrapped
        actions = self.idm(obs, env)
        for agent in obs:
            k = int(agent.split("_")[1])
            cav = joint.controlled_vehicles[k]
            if k not in self.stopped:
                box, s_stop = self.stop_at[k]
                on = cav.lane_index[:2]
                past = on == box and cav.lane.local_coordinates(cav.position)[0] >= s_stop
                passed = on[0].startswith("il") and on[0] == box[1]  # went past the point between two decisions
                if past or passed:
                    self.stopped.add(k)
            if k in self.stopped:
                actions[agent] = np.array([-1.0], dtype=np.float32)
        return actions


# -- per-frame collision bookkeeping ------------------------------------------------------------------
def _kind(a: Any, b: Any) -> str:
    if a.is_cav and b.is_cav:
        return "CAV-CAV"
    if a.is_cav or b.is_cav:
        return "CAV-HV"
    return "HV-HV"


class FrameMonitor:
    """Wraps ``road.step`` of one episode's road: conflict-area entries per pair, collisions with their fault.

    ``cav_pairs_only``: track the conflict-area entries of the pairs with a CAV only (the crossing faults of
    HV-HV collisions are then unknown).
    """

    def __init__(self, road: Any, cav_pairs_only: bool = False) -> None:
        self.road = road
        self.cav_pairs_only = cav_pairs_only
        self.frame = 0
        self.entries: dict[tuple[int, int], dict[int, tuple[int, bool]]] = defaultdict(dict)  # pair -> id -> entry
        self.collisions: list[dict[str, Any]] = []
        self.lane_changed: dict[int, int] = {}  # vehicle id -> last frame it moved to a parallel lane (MOBIL)
        self._lanes: dict[int, tuple] = {}
        original = road.step

        def step(dt: float) -> None:
            before = self._pre_frame()
            crashed_before = {id(v) for v in road.vehicles if v.crashed}
            original(dt)
            self.frame += 1
            self._track_lane_changes()
            self._track_entries()
            new = [v for v in road.vehicles if v.crashed and id(v) not in crashed_before]
            if new:
                self._classify(new, crashed_before, before)

        road.step = step

    def _pre_frame(self) -> dict[tuple[int, int], tuple[bool, int | None]]:
        """Rear-end geometry of the close pairs before the frame: pair -> (following, follower id)."""
        vehicles = [v for v in self.road.vehicles]
        out = {}
        for i, a in enumerate(vehicles):
            for b in vehicles[i + 1:]:
                if np.hypot(*(a.position - b.position)) > 2 * PAIR_DISTANCE:
                    continue
                dh = abs((a.heading - b.heading + math.pi) % (2 * math.pi) - math.pi)
                following = shares_lane_ahead(a, b) or dh <= REAR_END_HEADING
                follower = a if a.front_distance_to(b) > b.front_distance_to(a) else b
                out[self._key(a, b)] = (following, follower.vehicle_id)
        return out

    def _track_lane_changes(self) -> None:
        for v in self.road.vehicles:  # a move begins when MOBIL targets a parallel lane, or the lane changes
            lane, last = v.lane_index, self._lanes.get(v.vehicle_id)
            target = getattr(v, "target_lane_index", lane)
            moving = target[:2] == lane[:2] and target[2] != lane[2]
            if moving or (last is not None and last[:2] == lane[:2] and last[2] != lane[2]):
                self.lane_changed[v.vehicle_id] = self.frame
            self._lanes[v.vehicle_id] = lane

    @staticmethod
    def _key(a: Any, b: Any) -> tuple[int, int]:
        return (min(a.vehicle_id, b.vehicle_id), max(a.vehicle_id, b.vehicle_id))

    def _track_entries(self) -> None:
        road = self.road
        vehicles = list(road.vehicles)
        pairs = []
        for i, a in enumerate(vehicles):
            for b in vehicles[i + 1:]:
                if (a.crashed and b.crashed) or (self.cav_pairs_only and not (a.is_cav or b.is_cav)):
                    continue
                if np.hypot(*(a.position - b.position)) > TRACK_DISTANCE:
                    continue
                known = self.entries.get(self._key(a, b), {})
                if a.vehicle_id not in known or b.vehicle_id not in known:
                    pairs.append((a, b, known))
        tracked = list({id(v): v for pair in pairs for v in pair[:2]}.values())
        paths = {id(v): path for v, path in zip(tracked, route_paths(tracked, [road.look_ahead(v) for v in tracked]),
                                                 strict=True)}  # each vehicle's route stretch, sampled once
        for a, b, known in pairs:
            path_a, path_b = paths[id(a)], paths[id(b)]
            # inside the pair's conflict area now: the footprint where it stands meets the other's route
            # (conflict_entries' first distance is 0); the full entries only when one has just entered
            inside = [v for v, own, other in ((a, path_a, path_b), (b, path_b, path_a))
                      if v.vehicle_id not in known and conflict_entries(own.start(), other)[0] <= 0.0]
            if not inside:
                continue
            entry_a, entry_b = conflict_entries(path_a, path_b)
            for v, other, entry_other in ((a, b, entry_b), (b, a, entry_a)):
                if v in inside:
                    committed = (not math.isinf(entry_other)
                                 and road.conflict_side(other, entry_other, v).committed)
                    self.entries[self._key(a, b)][v.vehicle_id] = (self.frame, bool(committed))

    def _classify(self, new: list[Any], crashed_before: set[int], before: dict) -> None:
        vehicles = self.road.vehicles
        pending = list(new)
        while pending:
            a = pending.pop(0)
            near = [(float(np.hypot(*(a.position - v.position))), v) for v in pending]
            near = [(d, v) for d, v in near if d <= PAIR_DISTANCE]
            if near:
                b = min(near, key=lambda x: x[0])[1]
                pending.remove(b)
                wreck = False
            else:
                old = [(float(np.hypot(*(a.position - v.position))), v) for v in vehicles
                       if id(v) in crashed_before and v is not a]
                old = [(d, v) for d, v in old if d <= PAIR_DISTANCE]
                if not old:
                    self.collisions.append({"frame": self.frame, "ids": [a.vehicle_id], "kind": "single",
                                            "type": "unknown", "fault": None, "fault_is_cav": None})
                    continue
                b = min(old, key=lambda x: x[0])[1]
                wreck = True
            key = self._key(a, b)
            following, follower = before.get(key, (False, None))
            changers = [v.vehicle_id for v in (a, b) if self.frame - self.lane_changed.get(v.vehicle_id, -10**9)
                        <= LANE_CHANGE_FRAMES]
            if len(changers) == 1:
                kind_type, fault = "lane-change", changers[0]
            elif following and follower is not None:
                kind_type, fault = "rear-end", follower
            else:
                kind_type = "crossing"
                entries = self.entries.get(key, {})
                ea, eb = entries.get(a.vehicle_id), entries.get(b.vehicle_id)
                fault = None
                if ea is None and eb is None:
                    fault = None
                elif eb is None:
                    fault = a.vehicle_id
                elif ea is None:
                    fault = b.vehicle_id
                else:
                    cands = [(vid, e) for vid, e in ((a.vehicle_id, ea), (b.vehicle_id, eb)) if e[1]]
                    if len(cands) == 1:
                        fault = cands[0][0]
                    elif ea[0] != eb[0] and len(cands) == 2:  # the first entered while the other could not stop
                        fault = a.vehicle_id if ea[0] < eb[0] else b.vehicle_id
                    elif ea[0] != eb[0]:
                        fault = a.vehicle_id if ea[0] > eb[0] else b.vehicle_id
            by_id = {a.vehicle_id: a, b.vehicle_id: b}
            self.collisions.append({
                "frame": self.frame, "ids": [a.vehicle_id, b.vehicle_id], "kind": _kind(a, b), "type": kind_type,
                "wreck": wreck, "fault": fault,
                "fault_is_cav": None if fault is None else bool(by_id[fault].is_cav),
                "entries": {str(k): list(v) for k, v in self.entries.get(key, {}).items()},
            })


# -- episodes ---------------------------------------------------------------------------------------
def run_episode(env: Any, policy: Any, seed: int) -> dict[str, Any]:
    obs, _ = env.reset(seed=seed)
    joint = env.unwrapped
    if isinstance(policy, StopInTurn):
        policy.new_episode(joint, seed)
    monitor = FrameMonitor(joint.road)
    success, counts = False, []
    while env.agents:
        counts.append(len(joint.road.vehicles))
        obs, _, terms, truncs, infos = env.step(policy(obs, env))
        for info in infos.values():
            if "success" in info:
                success = bool(info["success"])
    return {"seed": seed, "success": success, "vehicles": float(np.mean(counts)) if counts else 0.0,
            "collisions": monitor.collisions}


def summarise(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(episodes)

    def share(pred: Any) -> float:
        return sum(1 for e in episodes if any(pred(c) for c in e["collisions"])) / max(n, 1)

    def cav_hv(extra: Any = None) -> Any:
        return lambda c: c["kind"] == "CAV-HV" and (extra is None or extra(c))

    return {
        "episodes": n,
        "cav_hv": share(cav_hv()),
        "cav_hv_hv_fault": share(cav_hv(lambda c: c["fault_is_cav"] is False)),
        "cav_hv_cav_fault": share(cav_hv(lambda c: c["fault_is_cav"] is True)),
        "cav_hv_unknown": share(cav_hv(lambda c: c["fault"] is None)),
        "cav_hv_rear_end": share(cav_hv(lambda c: c["type"] == "rear-end")),
        "cav_hv_crossing": share(cav_hv(lambda c: c["type"] == "crossing")),
        "cav_cav": share(lambda c: c["kind"] == "CAV-CAV"),
        "hv_hv_per_episode": sum(1 for e in episodes for c in e["collisions"] if c["kind"] == "HV-HV") / max(n, 1),
        "success": sum(e["success"] for e in episodes) / max(n, 1),
        "vehicles": float(np.mean([e["vehicles"] for e in episodes])) if episodes else 0.0,
    }


COLUMNS = [("episodes", "episodes", "{:d}"), ("cav_hv", "CAV-HV", "{:.3f}"), ("cav_hv_hv_fault", "HV fault", "{:.3f}"),
           ("cav_hv_cav_fault", "CAV fault", "{:.3f}"), ("cav_hv_unknown", "unknown", "{:.3f}"),
           ("cav_hv_rear_end", "rear-end", "{:.3f}"), ("cav_hv_crossing", "crossing", "{:.3f}"),
           ("cav_cav", "CAV-CAV", "{:.3f}"), ("hv_hv_per_episode", "HV-HV/ep", "{:.3f}"),
           ("success", "success", "{:.3f}"), ("vehicles", "vehicles", "{:.1f}")]


def table(results: dict[str, dict[str, Any]]) -> str:
    lines = ["| policy | world | " + " | ".join(c[1] for c in COLUMNS) + " |",
             "|---|---|" + "---:|" * len(COLUMNS)]
    for name, r in results.items():
        policy, world = name.split(" / ")
        lines.append(f"| {policy} | {world} | " + " | ".join(f.format(r["summary"][k]) for k, _, f in COLUMNS) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--lanes", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="20 episodes")
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=list(WORLDS))
    parser.add_argument("--policies", nargs="+", default=["stop-in-turn", "fcfs"], choices=["stop-in-turn", "fcfs"])
    parser.add_argument("--json", default=None, help="write the numbers and the collisions to this file")
    parser.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                        help="print the table of earlier --json files (e.g. one per world, run in parallel)")
    args = parser.parse_args(argv)
    episodes = 20 if args.quick else args.episodes
    results: dict[str, dict[str, Any]] = {}
    if args.merge:
        for name in args.merge:
            with open(name) as f:
                data = json.load(f)
            print(f"{name}: commit {data['commit']}  episodes {data['episodes']}  lanes {data['lanes']}"
                  f"  seeds {data['seed']}..{data['seed'] + data['episodes'] - 1}")
            results.update(data["results"])
        order = [f"{p} / {w}" for p in ("stop-in-turn", "fcfs") for w in WORLDS]
        results = {k: results[k] for k in order if k in results}
        report(results)
        return
    print(f"commit {commit()}  episodes {episodes}  lanes {args.lanes}  seeds {args.seed}..{args.seed + episodes - 1}")
    for policy_name in args.policies:
        for world in args.worlds:
            env = make_parallel_env(traffic="heterogeneous", lanes=args.lanes, **WORLDS[world])
            env.reset(seed=args.seed)
            road = env.unwrapped.road
            wanted = {"hv_yield_rule": "committed", "neighbour_vehicles_connected_lanes": True, **WORLDS[world]}
            if (road.yield_rule, road.connected_lanes) != (wanted["hv_yield_rule"],
                                                            wanted["neighbour_vehicles_connected_lanes"]):
                raise RuntimeError(f"the env does not apply the world {world!r}: road has yield_rule "
                                   f"{road.yield_rule!r}, connected_lanes {road.connected_lanes!r}")
            policy = StopInTurn() if policy_name == "stop-in-turn" else fcfs_policy()
            runs = [run_episode(env, policy, args.seed + k)
                    for k in tqdm(range(episodes), desc=f"{policy_name} / {world}", unit="episode")]
            env.close()
            results[f"{policy_name} / {world}"] = {"summary": summarise(runs), "episodes": runs}
    report(results)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"commit": commit(), "episodes": episodes, "lanes": args.lanes, "seed": args.seed,
                       "results": results}, f, indent=1)


def report(results: dict[str, dict[str, Any]]) -> None:
    """The table, then the CAV-HV collisions with the HV at fault."""
    print()
    print(table(results))
    print("\nCAV-HV collisions with the HV at fault (seed, frame at 10 Hz, vehicle ids, type, fault id):")
    found = False
    for name, r in results.items():
        for e in r["episodes"]:
            for c in e["collisions"]:
                if c["kind"] == "CAV-HV" and c["fault_is_cav"] is False:
                    found = True
                    print(f"  {name}: seed {e['seed']} frame {c['frame']} ids {c['ids']} {c['type']}"
                          f"{' (wreck)' if c.get('wreck') else ''} fault {c['fault']} entries {c['entries']}")
    if not found:
        print("  none")


if __name__ == "__main__":
    main()
