"""Deployed vs in-process: the same model on the same unseen seeds, one process per CAV in real time or not.

Usage::

    python benchmarks/deploy.py --model models/magaddpg_heterogeneous_seed0.zip   # 100 episodes, the trained 2 Hz
    python benchmarks/deploy.py --model ... --decision-rate 20 --episodes 10               # the 20 Hz stress case
    python benchmarks/deploy.py --table                                                    # the markdown only

The episodes run in chunks of ``--chunk`` seeds (``EVALUATION_SEED + k``); each chunk is run twice, in process
(``run_evaluation``: the torch model behind the safety wrapper, as ``train_cli.py evaluate``) and deployed
(``train_cli.py deploy``: the ONNX actor in four processes, messages over DDS, real-time cycles), into
``--work/<rate>/{in_process,deployed}/<first seed>/``. A chunk whose ``summary.json`` is there and not interrupted
is skipped: an interrupted benchmark resumes, and a later run with more ``--episodes`` appends chunks. The
figures are over the seeds both runs finished: success rates and their difference, episodes with the same
outcome, per-CAV decision latency (p50, p99, max over every decision), deadline misses per 1000 CAV decisions,
and the messages missing at their deadline. ``benchmarks/results/deploy.json`` holds them per rate, with the
commit each chunk ran on; ``benchmarks/results/deploy.md`` is its table.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sb3_magaddpg.deploy.report import percentiles  # noqa: E402
from sb3_magaddpg.evaluation.rollout import EVALUATION_SEED  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
ENV = "sb3_magaddpg/Intersection-Heterogeneous-v2"


def finished(folder: Path) -> bool:
    """A chunk's output is complete."""
    summary = folder / "summary.json"
    return summary.exists() and not json.loads(summary.read_text()).get("interrupted", False)


def run_in_process(model_path: str, env_id: str, rate: int | None, first: int, episodes: int, out: Path) -> None:
    """The chunk in process: the torch model behind the safety wrapper (``evaluate``'s rollout)."""
    from sb3_magaddpg.deploy.cli import deployment_env_config
    from sb3_magaddpg.evaluation.cli import current_commit
    from sb3_magaddpg.evaluation.models import load_model
    from sb3_magaddpg.evaluation.rollout import model_policy, run_evaluation
    from sb3_magaddpg.evaluation.writer import EvaluationWriter

    model = load_model(model_path)
    config = deployment_env_config(env_id, rate, None)
    with EvaluationWriter(out) as writer:
        run_evaluation(model_policy(model), env_id, episodes=episodes, seed=first, safety=True, progress=False,
                       attention_source=model.attention_weights, on_episode=writer.add, **config)
        writer.write_summary({"model": model_path, "env_id": env_id, "first_seed": first, "commit": current_commit(),
                              "decision_rate_hz": config.get("policy_frequency")})


def deploy_command(actor: Path, env_id: str, rate: int | None, first: int, episodes: int, out: Path) -> list[str]:
    """The ``train_cli.py deploy`` command of a chunk."""
    command = [sys.executable, str(ROOT / "train_cli.py"), "deploy", "--model", str(actor), "--env", env_id,
               "--episodes", str(episodes), "--seed", str(first), "--out", str(out), "--no-progress"]
    return command + ([] if rate is None else ["--decision-rate", str(rate)])


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def aggregate(work: Path, rate_key: str) -> dict[str, Any] | None:
    """The figures of every chunk both runs finished (module docstring)."""
    base = work / rate_key
    chunks = sorted(p.name for p in (base / "deployed").glob("*") if finished(p)
                    and finished(base / "in_process" / p.name)) if (base / "deployed").exists() else []
    if not chunks:
        return None
    paired, decisions, messages, commits, summaries = [], [], {}, set(), []
    for name in chunks:
        deployed = {r["seed"]: r for r in read_rows(base / "deployed" / name / "episodes.csv")}
        in_process = {r["seed"]: r for r in read_rows(base / "in_process" / name / "episodes.csv")}
        paired += [(in_process[s], deployed[s]) for s in sorted(deployed) if s in in_process]
        decisions += read_rows(base / "deployed" / name / "decisions.csv")
        summary = json.loads((base / "deployed" / name / "summary.json").read_text())
        summaries.append(summary)
        commits.add(summary["commit"])
        commits.add(json.loads((base / "in_process" / name / "summary.json").read_text())["commit"])
        for group, values in summary["deployment"]["messages"].items():
            if isinstance(values, dict):
                for key, value in values.items():
                    messages.setdefault(group, {}).setdefault(key, 0)
                    messages[group][key] += value
    n = len(paired)
    success = [sum(p[k]["success"] == "True" for p in paired) / n for k in (0, 1)]
    agents = sorted({r["agent"] for r in decisions})
    per_cav = {}
    for agent in [*agents, "all"]:
        mine = [r for r in decisions if agent in ("all", r["agent"])]
        missed = sum(r["status"] == "missed_deadline" for r in mine)
        per_cav[agent] = {
            "decisions": len(mine),
            "latency_ms": percentiles([float(r["latency_ms"]) for r in mine]),
            "compute_ms": percentiles([float(r["compute_ms"]) for r in mine]),
            "publish_delay_ms": percentiles([float(r["publish_delay_ms"]) for r in mine]),
            "deadline_misses": missed, "deadline_misses_per_1000": 1000.0 * missed / max(len(mine), 1),
            "braked_on_missing_message": sum(r["status"] in ("missing_intent", "missing_plan") for r in mine)}
    v2v = messages.get("v2v_missing_at_deadline", {})
    return {"episodes": n, "first_seed": min(int(p[0]["seed"]) for p in paired), "chunks": chunks,
            "success_in_process": success[0], "success_deployed": success[1],
            "difference_pp": 100 * (success[1] - success[0]),
            "same_outcome": sum(p[0]["success"] == p[1]["success"] and p[0]["cavs_crashed"] == p[1]["cavs_crashed"]
                                for p in paired) / n,
            "collision_rate_in_process": sum(int(p[0]["cavs_crashed"]) > 0 for p in paired) / n,
            "collision_rate_deployed": sum(int(p[1]["cavs_crashed"]) > 0 for p in paired) / n,
            "cycle_ms": summaries[0]["deployment"]["cycle_ms"], "decision_rate_hz": summaries[0]["decision_rate_hz"],
            "per_cav": per_cav, "messages": messages,
            "v2v_missing_share": (v2v.get("intents_missing", 0) + v2v.get("plans_missing", 0))
            / max(v2v.get("intents_expected", 0) + v2v.get("plans_expected", 0), 1),
            "commits": sorted(commits), "model": summaries[0]["model"], "env_id": summaries[0]["env_id"],
            "cpus": os.cpu_count()}


def table(results: dict[str, Any]) -> str:
    """The markdown of ``deploy.json``."""
    lines = ["| model | decision rate | cycle | episodes | success in process | success deployed | difference "
             "| same outcome | latency p50 / p99 / max [ms] | compute p50 / p99 [ms] | deadline misses / 1000 "
             "| V2V missing | commit |", "|---|---|---:|---:|---:|---:|---:|---:|---|---|---:|---:|---|"]
    for _key, r in sorted(results.items()):
        if not isinstance(r, dict) or "per_cav" not in r:
            continue
        lat, comp = r["per_cav"]["all"]["latency_ms"], r["per_cav"]["all"]["compute_ms"]
        lines.append(f"| `{Path(r['model']).name}` | {r['decision_rate_hz']} Hz | {r['cycle_ms']:.0f} ms | "
                     f"{r['episodes']} | {r['success_in_process']:.3f} | {r['success_deployed']:.3f} | "
                     f"{r['difference_pp']:+.1f} pp | "
                     f"{r['same_outcome']:.3f} | {lat['p50']:.1f} / {lat['p99']:.1f} / {lat['max']:.1f} | "
                     f"{comp['p50']:.1f} / {comp['p99']:.1f} | {r['per_cav']['all']['deadline_misses_per_1000']:.2f}"
                     f" | {r['v2v_missing_share']:.4f} | {', '.join(f'`{c[:7]}`' for c in r['commits'])} |")
    lines += ["", "Per CAV (latency p50 / p99 / max [ms], deadline misses per 1000 decisions):", ""]
    for _key, r in sorted(results.items()):
        if isinstance(r, dict) and "per_cav" in r:
            cells = [f"{a}: {v['latency_ms']['p50']:.1f} / {v['latency_ms']['p99']:.1f} / {v['latency_ms']['max']:.1f}"
                     f", {v['deadline_misses_per_1000']:.2f}" for a, v in r["per_cav"].items() if a != "all"]
            lines.append(f"- {r['decision_rate_hz']} Hz: " + "; ".join(cells))
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default=str(ROOT / "models" / "magaddpg_heterogeneous_seed0.zip"))
    parser.add_argument("--env", default=ENV)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--chunk", type=int, default=10, help="episodes per chunk (the unit that resumes)")
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED)
    parser.add_argument("--decision-rate", type=int, default=None, help="default: the trained rate")
    parser.add_argument("--work", default=None, help="the chunks' folder (default: runs/deploy_benchmark/<model>)")
    parser.add_argument("--in-process-only", action="store_true", help="run the in-process chunks only")
    parser.add_argument("--table", action="store_true", help="only rebuild deploy.json's figures and deploy.md")
    args = parser.parse_args()
    work = Path(args.work) if args.work else ROOT / "runs" / "deploy_benchmark" / Path(args.model).stem
    rate_key = f"rate_{args.decision_rate or 'trained'}"
    if not args.table:
        from sb3_magaddpg.deploy.cli import export_model

        actor = work / "actor"
        if not (actor / "actor.json").exists():
            export_model(args.model, actor, args.env)
        exported = json.loads((actor / "actor.json").read_text())["model"]
        if Path(exported).name != Path(args.model).name:
            raise SystemExit(f"{work} holds the chunks of {exported}, not of --model {args.model}: "
                             "give another --work for another model")
        for first in range(args.seed, args.seed + args.episodes, args.chunk):
            count = min(args.chunk, args.seed + args.episodes - first)
            in_process = work / rate_key / "in_process" / str(first)
            if not finished(in_process):
                run_in_process(args.model, args.env, args.decision_rate, first, count, in_process)
            deployed = work / rate_key / "deployed" / str(first)
            if not args.in_process_only and not finished(deployed):
                subprocess.run(deploy_command(actor, args.env, args.decision_rate, first, count, deployed), check=True)
            print(f"chunk {first}: done", file=sys.stderr)
    path = RESULTS / "deploy.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    for key in sorted(p.name for p in work.glob("rate_*")):
        figures = aggregate(work, key)
        if figures is not None:
            results[key] = figures
    results["command"] = "python benchmarks/deploy.py --model <model> [--decision-rate 20 --episodes N]"
    path.write_text(json.dumps(results, indent=2))
    (RESULTS / "deploy.md").write_text(table(results))
    print(table(results))


if __name__ == "__main__":
    main()
