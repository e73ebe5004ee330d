"""``python train_cli.py evaluate ...``: a trained model (or a reference policy) on the unseen scenario seeds."""

from __future__ import annotations

import argparse
import json
import subprocess
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sb3_magaddpg.envs import SCENARIOS, scenario_config
from sb3_magaddpg.evaluation.metrics import write_outputs
from sb3_magaddpg.evaluation.references import fcfs_policy, idm_policy
from sb3_magaddpg.evaluation.rollout import EVALUATION_SEED, Policy, model_policy, random_policy, run_evaluation
from sb3_magaddpg.make_env import make_parallel_env

REFERENCE_POLICIES: dict[str, Callable[[int], Policy]] = {
    "random": random_policy,
    "idm": lambda seed: idm_policy(),
    "fcfs": lambda seed: fcfs_policy(),
}


def reference_policy(name: str, seed: int = 0) -> Policy:
    """A reference policy by name (``random``, ``idm``, ``fcfs``); ``seed`` seeds the random one."""
    if name not in REFERENCE_POLICIES:
        raise ValueError(f"unknown reference policy {name!r}; known: {', '.join(REFERENCE_POLICIES)}")
    return REFERENCE_POLICIES[name](seed)


CODE_PATHS = ("sb3_magaddpg", "train_cli.py", "zoo_configs", "experiments", "pyproject.toml")


def current_commit() -> str:
    """The git commit of the code that runs (``unknown`` outside a git checkout).

    ``-dirty`` is appended when the code (``CODE_PATHS``) differs from the commit; edits to docs do not count.
    """
    try:
        root = Path(__file__).resolve().parents[2]
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                *CODE_PATHS],
                               capture_output=True, text=True, check=True).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def load_model(path: str | Path) -> Any:
    """Load a saved MADDPG / AttentionMADDPG / MAGADDPG ``.zip``; a clear ``ValueError`` if it is not one."""
    from sb3_magaddpg.maddpg import MADDPG, AttentionMADDPG

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file not found: {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as error:
        raise ValueError(f"{path} is not a Stable-Baselines3 model archive (corrupt or wrong file): {error}") \
            from error
    # the archive's policy_class entry names the policy (MADDPGPolicy or AttentionMADDPGPolicy); a
    # MAGADDPG model evaluates as AttentionMADDPG: the inspector is an env switch (--safety)
    cls = AttentionMADDPG if "Attention" in json.dumps(data.get("policy_class", "")) else MADDPG
    try:
        return cls.load(path, device="cpu")
    except Exception as error:  # a damaged archive fails in many ways inside SB3
        raise ValueError(f"could not load the model {path}: {error}") from error


def evaluate(argv: list[str]) -> dict[str, Any]:
    """Parse the arguments, run the evaluation, write ``DIR/summary.json``, ``episodes.csv``, ``trajectories.csv``."""
    parser = argparse.ArgumentParser(prog="train_cli.py evaluate", description=__doc__)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--model", help="a trained model .zip")
    source.add_argument("--policy", choices=list(REFERENCE_POLICIES),
                        help="a reference policy instead of a model (docs/evaluation.md)")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v1", choices=list(SCENARIOS))
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED,
                        help=f"first scenario seed (then seed+1, ...); default {EVALUATION_SEED}, "
                             "never used in training")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--safety", action="store_true", help="run with the safety inspector")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    model = load_model(args.model) if args.model else None
    policy = model_policy(model) if model is not None else reference_policy(args.policy, args.seed)
    records = run_evaluation(policy, args.env, episodes=args.episodes, seed=args.seed, safety=args.safety,
                             progress=not args.no_progress, attention_source=getattr(model, "attention_weights", None))
    env_config = make_parallel_env(**scenario_config(args.env)).unwrapped.config
    extra = {"env_id": args.env, "env_config": env_config, "model": args.model or f"policy:{args.policy}",
             "safety": args.safety, "first_seed": args.seed, "commit": current_commit()}
    summary = write_outputs(args.out, records, extra)
    print(json.dumps({k: summary[k] for k in ("episodes", "success_rate", "collision_rate", "pet_mean_s",
                                              "mean_speed", "travel_time_mean_s")}, indent=2))
    return summary
