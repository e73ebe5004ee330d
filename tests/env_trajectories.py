"""Whole episodes of the env recorded bit for bit, for ``tests/test_env_trajectories.py``.

Every scenario of :data:`SCENARIOS` is driven for whole episodes from fixed seeds (full throttle, seeded random
actions or a scripted pattern; with and without the safety wrapper; one, two and three lanes). At every step
the state of every vehicle on the road is kept exactly (id, position, heading, speed, crashed, its lane), and the
observations, rewards, terminations, truncations and infos are kept as a SHA-256 digest of their exact bytes
(``float.hex`` for Python floats, the raw bytes of arrays). HV spawns show as new ids with their styles and routes.

``python tests/env_trajectories.py`` writes :data:`GOLDEN` from the checkout it runs in; the committed file
was written from ``256b0fb``, the simulator the committed models and results were produced on.

The guarded scenarios (:data:`INSPECTED`) also keep the inspector's decision at every step (:func:`inspections`,
for ``tests/test_inspections.py``): each CAV's executed action, corrected, rank, committed, CI before and after,
released, and SHA-256 digests of the whole ``InspectionResult`` (plans and blockers included) and of the whole
``Scene`` it was decided on. ``python tests/env_trajectories.py --inspections`` writes :data:`INSPECTIONS`; the
committed file was written from ``0aa8d68``.
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

GOLDEN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "env_trajectories.npz")
INSPECTIONS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "inspections.npz")

# name -> (traffic, lanes, safety, actions, seeds, config overrides)
SCENARIOS: dict[str, tuple[str, int, bool, str, tuple[int, ...], dict[str, Any]]] = {
    "het1_safety_full": ("heterogeneous", 1, True, "full", (0, 1, 2, 14), {}),
    "het1_random": ("heterogeneous", 1, False, "random", (3, 4), {}),
    "het2_safety_random": ("heterogeneous", 2, True, "random", (5, 6), {}),
    "het2_scripted": ("heterogeneous", 2, False, "scripted", (7, 15, 16), {}),
    "het3_safety_full": ("heterogeneous", 3, True, "full", (8, 9), {}),
    "het3_random": ("heterogeneous", 3, False, "random", (10, 17), {}),
    "hom1_scripted_lane_priority": ("homogeneous", 1, False, "scripted", (11, 18), {"hv_yield_rule": "lane_priority"}),
    "het1_dense_safety_scripted": ("heterogeneous", 1, True, "scripted",
                                   (12,), {"initial_hv_count": 20, "hv_arrival_rate": 2.0}),
    "cav_only2_random": ("cav_only", 2, False, "random", (13,), {}),
}


# the guarded scenarios of SCENARIOS, and a few more for the inspector alone (same fields)
INSPECTED: dict[str, tuple[str, int, bool, str, tuple[int, ...], dict[str, Any]]] = {
    **{name: spec for name, spec in SCENARIOS.items() if spec[2]},
    "het1_safety_random": ("heterogeneous", 1, True, "random", (19, 20, 21), {}),
    "het3_safety_random": ("heterogeneous", 3, True, "random", (22, 23), {}),
    "hom2_safety_full": ("homogeneous", 2, True, "full", (24,), {}),
    "cav_only1_safety_random": ("cav_only", 1, True, "random", (25,), {}),
}
# the inspector settings the guarded scenarios were recorded with: the inspector before its go plans
RECORDED_INSPECTOR = {"go_plans": False}
# InspectionResult's per-CAV fields kept as numbers (in this order); the others are in the digest
DECISIONS = ("actions", "corrected", "rank", "committed", "ci_before", "ci_after", "released")
# fields added to InspectionResult and Scene after the recording, left out of the digests: the recorded
# inspector has no go plans (``InspectionResult.going`` must be all False, :func:`inspections` checks it), and
# ``Scene.box_exit`` only shapes the go plans (tests/test_scene.py checks it)
LATER_FIELDS = ("going", "box_exit")


def _policy(kind: str, seed: int) -> Callable[[list[str], int], dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)

    def act(agents: list[str], step: int) -> dict[str, np.ndarray]:
        if kind == "full":
            values = [1.0] * len(agents)
        elif kind == "random":
            values = rng.uniform(-1.0, 1.0, size=len(agents)).tolist()
        else:  # scripted: each agent its own pattern of accelerating, holding and braking
            values = [(1.0, 0.5, 0.0, -0.5, 1.0, 1.0, -1.0, 0.3)[(step // 3 + int(agent[-1])) % 8] for agent in agents]
        return {agent: np.array([value], dtype=np.float32) for agent, value in zip(agents, values, strict=True)}

    return act


def _feed(digest: Any, value: Any) -> None:
    """Feed ``value``'s exact content (nested dicts, lists, arrays, numbers, strings) into ``digest``."""
    if isinstance(value, dict):
        digest.update(b"{")
        for key in sorted(value, key=str):
            _feed(digest, str(key))
            _feed(digest, value[key])
        digest.update(b"}")
    elif isinstance(value, (list, tuple)):
        digest.update(b"[")
        for item in value:
            _feed(digest, item)
        digest.update(b"]")
    elif isinstance(value, np.ndarray):
        digest.update(f"a{value.dtype.str}{value.shape}".encode())
        digest.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, (bool, np.bool_)):
        digest.update(b"T" if value else b"F")
    elif isinstance(value, (int, np.integer)):
        digest.update(f"i{int(value)}".encode())
    elif isinstance(value, (float, np.floating)):
        digest.update(f"f{float(value).hex()}".encode())
    elif value is None:
        digest.update(b"N")
    else:
        digest.update(f"s{value}".encode())


def _vehicles(env: Any) -> list[tuple]:
    """Every vehicle on the road: id, x, y, heading, speed, crashed, lane (``from/to/id``), style, route."""
    out = []
    for v in env.unwrapped.road.vehicles:
        lane = "/".join(str(x) for x in v.lane_index)
        kind = "cav" if v.is_cav else f"{v.style}:{getattr(v, 'turn', '')}"
        out.append((v.vehicle_id, float(v.position[0]), float(v.position[1]), float(v.heading), float(v.speed),
                    bool(v.crashed), lane, kind))
    return out


def _drive(spec: tuple[str, int, bool, str, tuple[int, ...], dict[str, Any]]) -> Iterator[tuple[Any, Any]]:
    """Per step of every episode of a scenario (the reset counts as step 0): the env and the step's returns."""
    from sb3_magaddpg.make_env import make_parallel_env

    traffic, lanes, safety, kind, seeds, config = spec
    if safety:  # the inspector the files were recorded with
        config = {"safety_inspector_config": dict(RECORDED_INSPECTOR), **config}
    env = make_parallel_env(traffic, lanes=lanes, safety=safety, **config)
    for seed in seeds:
        act = _policy(kind, seed)
        returns: Any = env.reset(seed=seed)
        step = 0
        while True:
            yield env, returns
            if not env.agents:
                break
            returns = env.step(act(list(env.agents), step))
            step += 1
    env.close()


def episodes(name: str) -> Iterator[tuple[np.ndarray, list[str], bytes]]:
    """Per step of every episode of scenario ``name`` (the reset counts as step 0): the vehicles' floats (N, 5:
    id, x, y, heading, speed), their labels (crashed, lane, kind) and the digest of the step's returns."""
    for env, returns in _drive(SCENARIOS[name]):
        digest = hashlib.sha256()
        _feed(digest, list(returns))
        states = _vehicles(env)
        floats = np.array([s[:5] for s in states], dtype=float).reshape(-1, 5)
        yield floats, [f"{int(s[5])}|{s[6]}|{s[7]}" for s in states], digest.digest()


def inspections(name: str) -> Iterator[tuple[np.ndarray, bytes, bytes, bytes]]:
    """Per inspected step of guarded scenario ``name`` (:data:`INSPECTED`): the inspector's decisions (N_cav, 7:
    :data:`DECISIONS`), the digests of the whole ``InspectionResult``, of the ``Scene`` it was decided on, and of
    the vehicles' states after the step."""
    last = None
    for env, _ in _drive(INSPECTED[name]):
        result = env.last_result
        if result is None or result is last:  # (the reset, or a step with no live CAV)
            continue
        last = result
        decisions = np.stack([np.asarray(getattr(result, field), dtype=float) for field in DECISIONS], axis=1)
        digests = []
        if result.going.any():
            raise AssertionError(f"{name}: a go plan executed by an inspector without go plans")
        later = [{key: value for key, value in vars(obj).items() if key not in LATER_FIELDS}
                 for obj in (result, env.last_scene)]
        for value in (*later, _vehicles(env)):
            digest = hashlib.sha256()
            _feed(digest, value)
            digests.append(digest.digest())
        yield decisions, *digests


def load(path: str) -> dict[str, np.ndarray]:
    """A recorded golden file (:data:`GOLDEN` or :data:`INSPECTIONS`) as its arrays by key."""
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def record(names: list[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of the golden file: per scenario the step offsets, the vehicles' floats, labels and digests."""
    arrays: dict[str, np.ndarray] = {}
    for name in names or list(SCENARIOS):
        counts, floats, labels, digests = [], [], [], []
        for values, names_, digest in episodes(name):
            counts.append(len(values))
            floats.append(values)
            labels += names_
            digests.append(np.frombuffer(digest, dtype=np.uint8))
        arrays[f"{name}/counts"] = np.array(counts, dtype=np.int64)
        arrays[f"{name}/floats"] = np.concatenate(floats)
        arrays[f"{name}/labels"] = np.array(labels)
        arrays[f"{name}/digests"] = np.stack(digests)
    return arrays


def record_inspections(names: list[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of the inspections' golden file: per scenario the CAVs per step, the decisions and the digests."""
    arrays: dict[str, np.ndarray] = {}
    for name in names or list(INSPECTED):
        counts, decisions, digests = [], [], []
        for values, *step_digests in inspections(name):
            counts.append(len(values))
            decisions.append(values)
            digests.append(np.stack([np.frombuffer(d, dtype=np.uint8) for d in step_digests]))
        arrays[f"{name}/counts"] = np.array(counts, dtype=np.int64)
        arrays[f"{name}/decisions"] = np.concatenate(decisions)
        arrays[f"{name}/digests"] = np.stack(digests)  # (steps, 3, 32): result, scene, vehicles
    return arrays


def main() -> None:
    if "--inspections" in sys.argv[1:]:
        arrays = record_inspections()
        np.savez_compressed(INSPECTIONS, **arrays)
        steps = sum(arrays[f"{name}/counts"].size for name in INSPECTED)
        print(f"wrote {INSPECTIONS}: {len(INSPECTED)} scenarios, {steps} inspected steps, "
              f"{os.path.getsize(INSPECTIONS) / 1e3:.0f} kB")
        return
    arrays = record()
    os.makedirs(os.path.dirname(GOLDEN), exist_ok=True)
    np.savez_compressed(GOLDEN, **arrays)
    steps = sum(arrays[f"{name}/counts"].size for name in SCENARIOS)
    print(f"wrote {GOLDEN}: {len(SCENARIOS)} scenarios, {steps} steps, {os.path.getsize(GOLDEN) / 1e3:.0f} kB")


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    main()
