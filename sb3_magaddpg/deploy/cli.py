"""``python train_cli.py export ...`` and ``python train_cli.py deploy ...`` (docs/deployment.md).

``export --model M.zip --out DIR``: the shared actor and its attention as ``DIR/actor.onnx``, checked against
torch on the observations of ``--episodes`` recorded episodes (``DIR/actor.json`` holds the check).

``deploy --model M.zip|DIR --env ID --episodes K --seed S --out DIR``: the simulator in this process, stepping
in real time, one process per CAV (the ONNX actor, its part of the game prior and of the inspector), messages
over DDS on the loopback interface. Outputs as ``evaluate``'s (``summary.json``, ``episodes.csv``,
``trajectories.csv``), plus ``decisions.csv`` (every CAV's decision of every cycle) and the timing figures in
``summary.json["deployment"]``. Ctrl-C (or SIGTERM) ends every process, writes the summary of the finished
episodes and exits with status 130 (143); a CAV process that dies ends the run with a one-line error (status 1).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

from sb3_magaddpg.envs import SCENARIOS, scenario_config
from sb3_magaddpg.envs.config import MAX_SIMULATION_FREQUENCY
from sb3_magaddpg.evaluation.cli import ArgumentParser, current_commit, interruptible
from sb3_magaddpg.evaluation.models import algorithm_of, load_model
from sb3_magaddpg.evaluation.rollout import EVALUATION_SEED, run_episode
from sb3_magaddpg.evaluation.writer import EvaluationWriter, check_out_dir
from sb3_magaddpg.make_env import make_parallel_env

PARITY_SEED = 20_000_000  # the recorded episodes of the parity check (unseen in training, apart from evaluation's)
INSPECTOR_KEYS = ("cav_max_acceleration", "cav_max_speed", "policy_frequency", "simulation_frequency")


def export_model(model_path: str, out: str | Path, env_id: str, episodes: int = 3,
                 seed: int = PARITY_SEED) -> dict[str, Any]:
    """Export the model's actor into ``out`` (:func:`~sb3_magaddpg.deploy.onnx_actor.export_actor`).

    :raises ValueError: a missing or foreign model, no attention actor, or a failed parity check
    """
    from sb3_magaddpg.deploy.onnx_actor import export_actor, recorded_observations

    model = load_model(model_path)
    if not hasattr(model, "attention_extractor"):
        raise ValueError(f"{model_path} is a {algorithm_of(model)} model: deployment needs an attention actor "
                         "(attention_maddpg or magaddpg), the game prior reads its weights")
    observations = recorded_observations(model, env_id, episodes, seed)
    source = {"model": str(model_path), "algorithm": algorithm_of(model), "parity_env": env_id,
              "parity_episodes": episodes, "parity_first_seed": seed, "commit": current_commit()}
    return export_actor(model, check_out_dir(out), observations, source)


def export(argv: list[str]) -> dict[str, Any]:
    """The ``export`` subcommand."""
    parser = ArgumentParser(prog="train_cli.py export", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="a trained attention_maddpg or magaddpg model .zip")
    parser.add_argument("--out", required=True, help="output folder: actor.onnx, actor.json")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v2",
                        help="the scenario of the recorded episodes of the parity check")
    parser.add_argument("--episodes", type=int, default=3, help="recorded episodes for the parity check (>= 1)")
    args = parser.parse_args(argv)
    if args.env not in SCENARIOS:
        raise ValueError(f"unknown scenario --env {args.env!r}; known: {', '.join(SCENARIOS)}")
    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {args.episodes}")
    metadata = export_model(args.model, args.out, args.env, args.episodes)
    print(json.dumps(metadata["parity"], indent=2))
    return metadata


def deployment_env_config(env_id: str, decision_rate: int | None, duration: float | None) -> dict[str, Any]:
    """The scenario's env config with the decision rate (the simulation frequency raised to a multiple of it
    when needed) and the episode duration.

    :raises ValueError: an unknown scenario, or a rate or duration the env refuses
    """
    if env_id not in SCENARIOS:
        raise ValueError(f"unknown scenario --env {env_id!r}; known: {', '.join(SCENARIOS)}")
    config = dict(scenario_config(env_id))
    base = make_parallel_env(**config).unwrapped.config
    if decision_rate is not None:
        if not 1 <= decision_rate <= MAX_SIMULATION_FREQUENCY:
            raise ValueError(f"--decision-rate must be a whole number of decisions per second in [1, "
                             f"{MAX_SIMULATION_FREQUENCY}] (the simulator's highest frequency), got {decision_rate}")
        frequency = base["simulation_frequency"]
        config["policy_frequency"] = decision_rate
        config["simulation_frequency"] = frequency if frequency % decision_rate == 0 else \
            decision_rate * -(-frequency // decision_rate)
    if duration is not None:
        config["duration"] = duration
    try:
        make_parallel_env(**config).close()  # the env's own one-line errors for a bad value
    except ValueError as error:
        raise ValueError(f"--decision-rate {decision_rate} / --duration {duration}: {error}") from None
    return config


def parse_faults(delays: list[str], drops: list[str]) -> list[dict[str, Any]]:
    """``AGENT:CYCLE:MS`` delays and ``AGENT:CYCLE:TOPIC`` drops (``intent`` or ``plan``) as fault entries."""
    faults: list[dict[str, Any]] = []
    for text, kind in [(d, "delay") for d in delays] + [(d, "drop") for d in drops]:
        parts = text.split(":")
        try:
            agent, cycle = int(parts[0]), int(parts[1])
            value: Any = float(parts[2]) / 1000.0 if kind == "delay" else parts[2]
            if len(parts) != 3 or agent < 0 or cycle < 0 or (kind == "drop" and value not in ("intent", "plan")) \
                    or (kind == "delay" and value < 0):
                raise ValueError
        except (ValueError, IndexError):
            form = "AGENT:CYCLE:MS" if kind == "delay" else "AGENT:CYCLE:intent|plan"
            raise ValueError(f"--inject-{kind} {text!r}: expected {form}") from None
        faults.append({"agent": agent, "cycle": cycle, kind: value})
    return faults


def actor_folder(model: str, out: Path, env_id: str) -> tuple[Path, dict[str, Any]]:
    """The exported actor of ``--model``: a folder of ``export`` as it is, a ``.zip`` exported into ``out/actor``."""
    from sb3_magaddpg.deploy.onnx_actor import ACTOR_FILE, METADATA_FILE

    path = Path(model)
    if path.is_dir():
        if not (path / ACTOR_FILE).is_file() or not (path / METADATA_FILE).is_file():
            raise ValueError(f"--model {path} is a folder without {ACTOR_FILE} and {METADATA_FILE} "
                             "(python train_cli.py export --model M.zip --out DIR)")
        return path, json.loads((path / METADATA_FILE).read_text())
    if not path.is_file():
        raise ValueError(f"--model {path}: no such file or folder")
    return out / "actor", export_model(model, out / "actor", env_id)


def deploy(argv: list[str]) -> dict[str, Any]:
    """The ``deploy`` subcommand (module docstring)."""
    from sb3_magaddpg.deploy.decision import DEPLOYED_INSPECTOR, PRIOR_DEFAULTS, check_deployable
    from sb3_magaddpg.deploy.report import timing_report
    from sb3_magaddpg.deploy.simulator import (
        DECISION_COLUMNS,
        DecisionInfo,
        Deployment,
        DeploymentError,
        RealTimeDecisions,
    )
    from sb3_magaddpg.safety.wrapper import inspector_config_from_env

    parser = ArgumentParser(prog="train_cli.py deploy", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="a model .zip (exported first) or a folder of export")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v2",
                        help=f"the scenario, one of: {', '.join(SCENARIOS)}")
    parser.add_argument("--episodes", type=int, default=100, help="scenarios to run (>= 1)")
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED, help="first scenario seed (then seed+1, ...)")
    parser.add_argument("--out", required=True, help="output folder (created; files in it are replaced)")
    parser.add_argument("--decision-rate", type=int, default=None,
                        help="decisions per second (default: the env's policy_frequency, the trained rate)")
    parser.add_argument("--duration", type=float, default=None, help="episode time limit [s] (default: the env's)")
    parser.add_argument("--time-scale", type=float, default=1.0,
                        help="wall-clock seconds per simulated second (1: real time)")
    parser.add_argument("--guard-ms", type=float, default=None,
                        help="a CAV gives up waiting for another's plan this long before the deadline, for an "
                             "intent twice as long (default: a tenth of the cycle)")
    parser.add_argument("--preset", default="default", help="the inspector's preset (default, paper)")
    parser.add_argument("--inject-delay", action="append", default=[], metavar="AGENT:CYCLE:MS",
                        help="fault: CAV AGENT sends its plan MS late at paced cycle CYCLE (from 0)")
    parser.add_argument("--inject-drop", action="append", default=[], metavar="AGENT:CYCLE:TOPIC",
                        help="fault: CAV AGENT does not send its intent or plan at paced cycle CYCLE")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {args.episodes}")
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    if not args.time_scale > 0:
        raise ValueError(f"--time-scale must be > 0, got {args.time_scale}")
    config = deployment_env_config(args.env, args.decision_rate, args.duration)
    faults = parse_faults(args.inject_delay, args.inject_drop)
    out = check_out_dir(args.out)
    actor_dir, actor_meta = actor_folder(args.model, out, args.env)
    env = DecisionInfo(make_parallel_env(**config))
    env_config = env.unwrapped.config
    inspector = check_deployable(inspector_config_from_env(env_config, args.preset, **DEPLOYED_INSPECTOR))
    cycle = inspector.dt * args.time_scale
    guard = cycle / 10 if args.guard_ms is None else args.guard_ms / 1000.0
    if not 0 <= 2 * guard < cycle:
        raise ValueError(f"--guard-ms must be in [0, {500 * cycle:g}) (half the cycle), got {1000 * guard:g}")
    settings = {"env_config": {key: env_config[key] for key in INSPECTOR_KEYS}, "preset": args.preset,
                "inspector_config": dict(DEPLOYED_INSPECTOR), "prior": dict(PRIOR_DEFAULTS), "guard": guard,
                "faults": faults}
    extra = {"env_id": args.env, "env_config": env_config, "model": actor_meta.get("model", str(args.model)),
             "algorithm": actor_meta.get("algorithm"), "safety": True, "prior": "attention", "inspector": True,
             "inspector_config": dict(DEPLOYED_INSPECTOR),
             "trajectory_frequency_hz": env_config["simulation_frequency"], "first_seed": args.seed,
             "commit": current_commit(), "decision_rate_hz": env_config["policy_frequency"],
             "time_scale": args.time_scale, "guard_ms": 1000 * guard, "faults": faults, "middleware": "cyclonedds",
             "actor_parity": actor_meta.get("parity")}
    n_agents = len(env.possible_agents)
    with EvaluationWriter(out) as writer, open(out / "decisions.csv", "w", newline="") as handle, interruptible():
        decisions = csv.DictWriter(handle, fieldnames=list(DECISION_COLUMNS))
        decisions.writeheader()
        policy = None
        try:
            with Deployment(actor_dir, settings, out, n_agents) as deployment:
                policy = RealTimeDecisions(deployment, inspector, args.time_scale)
                policy.warm_up(env, args.seed)
                deployment.plans.stale = 0
                deployment.write_state("running")
                for k in range(args.episodes):
                    start = len(policy.rows)
                    writer.add(run_episode(policy, env, k, args.seed + k))
                    decisions.writerows(policy.rows[start:])
                    handle.flush()
                    if not args.no_progress:
                        print(f"episode {k + 1}/{args.episodes} done", file=sys.stderr)
        except (KeyboardInterrupt, DeploymentError) as error:
            timing = {} if policy is None else timing_report(policy.rows, policy.counts, policy.plans_late,
                                                             1000 * cycle)
            writer.write_summary({**extra, "episodes_requested": args.episodes, "deployment": timing},
                                 interrupted=True)
            if isinstance(error, DeploymentError):
                raise SystemExit(f"error: {error}") from None
            print(f"interrupted: {len(writer.records)} of {args.episodes} episodes written to {out}",
                  file=sys.stderr)
            raise SystemExit(getattr(error, "exit_code", 130)) from None
        finally:
            env.close()
        summary = writer.write_summary({**extra, "deployment": timing_report(
            policy.rows, policy.counts, policy.plans_late, 1000 * cycle)})
    overall = summary["deployment"]["per_cav"]["all"]
    print(json.dumps({"episodes": summary["episodes"], "success_rate": summary["success_rate"],
                      "collision_rate": summary["collision_rate"], "latency_ms": overall["latency_ms"],
                      "deadline_misses_per_1000": overall["deadline_misses_per_1000"]}, indent=2))
    return summary


__all__ = ["deploy", "deployment_env_config", "export", "export_model", "parse_faults"]
