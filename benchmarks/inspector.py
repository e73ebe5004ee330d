"""Safety inspector benchmark (issue 5): collision share with and without it, and its cost per env step.

(a) A random policy (uniform actions in [-1, 1], one draw per CAV and step from a per-episode seed)
    in ``cav_only`` traffic, the same seeds with and without ``SafetyWrapper``: the share of episodes
    with at least one collision, and the ratio (the issue asks for >= 5x).
(b) In heterogeneous traffic at the default density, one process: the plain env step vs the
    wrapper's own work (scene gathering, prior, inspection) with both methods (``"paths"``: 2-D
    circle tests on gathered paths; ``"tables"``: route conflict grids), timed side by side on the
    same states in alternating order; medians after a warm-up (the tables' lazy grid builds).
    The wrapper's work runs twice per state there (once per method): the second run finds the
    road's lane projections built, so (b) understates what a step pays.
(c) What a step pays: the wrapped env (monitoring, so it drives through the same states) against
    the plain env, both stepped on every state, timed side by side; ``--vec`` on the SB3 VecEnv the
    training loop steps. This is the figure the issue's <= 25 % is checked on.

    python benchmarks/inspector.py                 # all parts, 40 episodes
    python benchmarks/inspector.py --episodes 100 --part collisions
    python benchmarks/inspector.py --part overhead --steps 1000 [--vec]

``--boundary cells``: ``InspectorConfig(boundary="cells")``, the route tables' test of the pairs within
one 0.5 m cell of the conflict distance on the cell centres instead of the exact circle test (parts (a)
with ``--method tables``, and (c)).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sb3_magaddpg.make_env import make_parallel_env, make_vec_env
from sb3_magaddpg.safety.wrapper import SafetyWrapper, safety_wrappers

SCENARIO_IDS = {"heterogeneous": "sb3_magaddpg/Intersection-Heterogeneous-v1",
                "homogeneous": "sb3_magaddpg/Intersection-Homogeneous-v1",
                "cav_only": "sb3_magaddpg/Intersection-CAVOnly-v1"}


def run_episode(env, seed: int) -> dict[str, float]:
    """One episode of the random policy; returns whether a CAV crashed and the wrapper's counters."""
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    crashed, steps = False, 0
    while env.agents:
        draws = rng.uniform(-1.0, 1.0, size=(len(env.possible_agents), 1)).astype(np.float32)
        actions = {a: draws[k] for k, a in enumerate(env.possible_agents) if a in env.agents}
        _, _, _, _, infos = env.step(actions)
        crashed |= any(info.get("crashed", False) for info in infos.values())
        steps += 1
    out = {"crashed": float(crashed), "steps": float(steps)}
    if isinstance(env, SafetyWrapper):
        out.update(decisions=env.episode_decisions, conflicts=env.episode_conflicts,
                   corrections=env.episode_corrections)
    return out


def collisions(episodes: int, traffic: str, seed: int, **safety_kwargs) -> None:
    """Part (a): collision share of a random policy with and without the inspector, same seeds."""
    plain = make_parallel_env(traffic=traffic)
    safe = make_parallel_env(traffic=traffic, safety=True, **safety_kwargs)
    seeds = [seed + k for k in range(episodes)]
    base = [run_episode(plain, s) for s in seeds]
    guarded = [run_episode(safe, s) for s in seeds]
    share_plain = np.mean([r["crashed"] for r in base])
    share_safe = np.mean([r["crashed"] for r in guarded])
    decisions = sum(r["decisions"] for r in guarded)
    print(f"(a) random policy, {traffic}, {episodes} episodes, seeds {seeds[0]}..{seeds[-1]}")
    print(f"    episodes with a collision: without inspector {share_plain:.3f}, with {share_safe:.3f}")
    ratio = share_plain / share_safe if share_safe > 0 else float("inf")
    print(f"    ratio {ratio:.1f}x (issue: >= 5x); with the inspector: corrections per CAV-step "
          f"{sum(r['corrections'] for r in guarded) / max(decisions, 1):.3f}, conflicts per CAV-step "
          f"{sum(r['conflicts'] for r in guarded) / max(decisions, 1):.3f}")


def cost(steps: int, traffic: str, seed: int, warmup: int = 200) -> None:
    """Part (b): the wrapper's own work (both methods) vs an env step, side by side on the same states."""
    env = make_parallel_env(traffic=traffic, safety=True, safety_inspector=False)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    times: dict[str, list[float]] = {"env": [], "paths": [], "tables": []}
    n_vehicles, n = 0, 0
    while n < steps + warmup:
        if not env.agents:
            env.reset()
        live = list(env.agents)
        actions = rng.uniform(-1.0, 1.0, size=len(live))
        for method in (("paths", "tables") if n % 2 else ("tables", "paths")):
            env.method = method
            t0 = time.perf_counter()
            env._inspect(live, actions)  # the wrapper's whole per-step work
            if n >= warmup:
                times[method].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        env.env.step({a: np.array([actions[k]], dtype=np.float32) for k, a in enumerate(live)})
        if n >= warmup:
            times["env"].append(time.perf_counter() - t0)
            n_vehicles += len(env.unwrapped.road.vehicles)
        n += 1
    med = {key: 1e3 * float(np.median(value)) for key, value in times.items()}
    print(f"(b) {traffic}, default density, {steps} steps after {warmup} warm-up, "
          f"{n_vehicles / steps:.1f} vehicles on the road on average; medians")
    print(f"    env step {med['env']:.2f} ms; wrapper (scene + prior + inspect): "
          f"paths {med['paths']:.2f} ms = {100 * med['paths'] / med['env']:.0f} %, "
          f"tables {med['tables']:.2f} ms = {100 * med['tables'] / med['env']:.0f} % of an env step (issue: <= 25 %)")


def overhead(steps: int, traffic: str, seed: int, warmup: int = 3000, vec: bool = False,
             **safety_kwargs: object) -> dict[str, float]:
    """Part (c): a step of the wrapped env against a step of the plain env, on the same states.

    The wrapper monitors (``inspector=False``): it does all its work (scene, prior, Algorithm 2 with its
    corrections) but executes the policy's actions, so both envs, reset with the same seeds and fed the
    same actions, drive through the same states (checked after every step). The two are timed side by
    side in alternating order. Work the wrapper and the env share (the lane projections of the HVs'
    leader search, computed once per state) is counted once, as it is in a run. With ``vec``, both are
    the SB3 VecEnv the training loop steps (``make_vec_env``, one copy of four CAV slots, auto-reset).
    The route tables' grids are built lazily, the first time a pair of routes meets: the ``warmup``
    steps (about 60 episodes) leave the timed steps in the steady state of a run; the build time is
    reported on its own.
    """
    if vec:
        env_id = SCENARIO_IDS[traffic]
        plain = make_vec_env(env_id, seed=seed, monitor=False)
        wrapped = make_vec_env(env_id, seed=seed, monitor=False, safety=True, safety_inspector=False,
                               **safety_kwargs)
        for env in (plain, wrapped):
            env.reset()
        roads = [env.parallel_envs()[0].unwrapped for env in (plain, wrapped)]
    else:
        plain = make_parallel_env(traffic=traffic)
        wrapped = make_parallel_env(traffic=traffic, safety=True, safety_inspector=False, **safety_kwargs)
        episode = seed
        for env in (plain, wrapped):
            env.reset(seed=episode)
        roads = [plain.unwrapped, wrapped.unwrapped]
    rng = np.random.default_rng(seed)
    times: dict[str, list[float]] = {"plain": [], "wrapped": []}
    for n in range(steps + warmup):
        if vec:
            actions = rng.uniform(-1.0, 1.0, (plain.num_envs, 1)).astype(np.float32)
        else:
            if not plain.agents:
                episode += 1
                for env in (plain, wrapped):
                    env.reset(seed=episode)
            actions = {a: rng.uniform(-1.0, 1.0, 1).astype(np.float32) for a in plain.agents}
        for name in (("plain", "wrapped") if n % 2 else ("wrapped", "plain")):
            env = plain if name == "plain" else wrapped
            t0 = time.perf_counter()
            env.step(actions)
            if n >= warmup:
                times[name].append(time.perf_counter() - t0)
        here = [tuple(v.position) for v in roads[0].road.vehicles]
        if here != [tuple(v.position) for v in roads[1].road.vehicles]:
            raise RuntimeError(f"overhead: the wrapped env left the plain env's trajectory at step {n}")
    plain_ms = 1e3 * float(np.median(times["plain"]))
    extra_ms = 1e3 * float(np.median(np.subtract(times["wrapped"], times["plain"])))
    kind = "VecEnv" if vec else "parallel-env"
    print(f"(c) {traffic}, {kind} steps, {steps} after {warmup} warm-up, same states: plain step {plain_ms:.2f} ms, "
          f"wrapped step {1e3 * float(np.median(times['wrapped'])):.2f} ms; the wrapper adds {extra_ms:.2f} ms "
          f"(median of the per-state differences) = {100 * extra_ms / plain_ms:.0f} % of a step (issue: <= 25 %)")
    mean_ms = 1e3 * (float(np.mean(times["wrapped"])) - float(np.mean(times["plain"])))
    print(f"    mean over the {steps} steps (what a run's wall time pays, heavy steps and late grid builds included): "
          f"{mean_ms:.2f} ms = {100 * mean_ms / (1e3 * float(np.mean(times['plain']))):.0f} % of the mean step")
    tables = wrapped_safety(wrapped).route_tables()
    print(f"    route tables after {steps + warmup} steps: {len(tables.rows)} routes, "
          f"{len(tables.conflicts.rows) - 1} conflict grids, {tables.conflicts.size / 1e6:.1f} MB, "
          f"built in {tables.build_seconds:.1f} s (once per process, spread over the first steps)")
    return {"plain_ms": plain_ms, "extra_ms": extra_ms, "share": extra_ms / plain_ms}


def wrapped_safety(env: object) -> SafetyWrapper:
    """The SafetyWrapper of a wrapped parallel env or VecEnv."""
    found = safety_wrappers(env)
    if not found:
        raise RuntimeError("no SafetyWrapper in the env")
    return found[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--part", choices=("all", "collisions", "cost", "overhead"), default="all")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--steps", type=int, default=600, help="timed steps of parts (b) and (c)")
    parser.add_argument("--warmup", type=int, default=3000, help="untimed steps before part (c)")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--lower-ranked", default=None, help="InspectorConfig.lower_ranked override")
    parser.add_argument("--substeps", type=int, default=None,
                        help="InspectorConfig.substeps override (default: one conflict sample per simulation frame)")
    parser.add_argument("--vec", action="store_true", help="part (c) on the SB3 VecEnv instead of the parallel env")
    parser.add_argument("--method", default="paths", choices=("paths", "tables"), help="part (a)'s inspector")
    parser.add_argument("--boundary", default=None, choices=("exact", "cells"),
                        help="InspectorConfig.boundary override (the route tables' test near the conflict distance)")
    args = parser.parse_args()
    kwargs: dict = {"safety_method": args.method}
    overrides = {"lower_ranked": args.lower_ranked} if args.lower_ranked else {}
    if args.substeps:
        overrides["substeps"] = args.substeps
    if args.boundary:
        overrides["boundary"] = args.boundary
    if overrides:
        kwargs["safety_inspector_config"] = overrides
    if args.part in ("all", "collisions"):
        collisions(args.episodes, "cav_only", args.seed, **kwargs)
    if args.part in ("all", "cost"):
        cost(args.steps, "heterogeneous", args.seed)
    if args.part in ("all", "overhead"):
        extra = {"safety_inspector_config": kwargs["safety_inspector_config"]} if overrides else {}
        overhead(args.steps, "heterogeneous", args.seed, warmup=args.warmup, vec=args.vec, **extra)


if __name__ == "__main__":
    main()
