"""The grid's result folders: which folders are runs, of which algorithm, scenario and seed, and their metrics.

The grid names its evaluation folders ``results/<algo>_<scenario>_seed<k>/`` (``algo`` in :data:`ALGOS`,
``scenario`` in :data:`SCENARIOS`), its ablations ``..._seed<k>_<variant>`` (:data:`VARIANTS`); each holds the
``summary.json`` of ``train_cli.py evaluate``. The references are ``results/fcfs_<scenario>/``,
``results/idm_<scenario>/`` (rule-based) and ``results/full_<scenario>/`` (full throttle behind the inspector)
(any case, e.g. ``fcfs_CAVOnly``). Other folders (pilots, older runs) are not
runs of the grid. Read by ``train_cli.py aggregate`` (:mod:`~sb3_magaddpg.evaluation.aggregate`),
``experiments/grid.py`` and ``notebooks/analysis.ipynb``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ALGOS: dict[str, str] = {"maddpg": "MADDPG", "attention_maddpg": "Attention-MADDPG", "magaddpg": "MA-GA-DDPG"}
REFERENCES: dict[str, str] = {"fcfs": "FCFS (rule-based)", "idm": "IDM (rule-based)",
                              "full": "Full throttle behind the inspector"}
GUARDED_REFERENCES = ("full",)  # references that mean something only behind the inspector (``--safety``)
SCENARIOS: dict[str, str] = {
    "cavonly": "CAV only",
    "homogeneous": "Homogeneous HVs",
    "heterogeneous": "Heterogeneous HVs",
    "twolane": "Two-lane (heterogeneous HVs)",
    "threelane": "Three-lane (heterogeneous HVs)",
}
SCENARIO_IDS: dict[str, str] = {  # the short names of the run folders -> the gymnasium ids they ran on
    "cavonly": "sb3_magaddpg/Intersection-CAVOnly-v2",
    "homogeneous": "sb3_magaddpg/Intersection-Homogeneous-v2",
    "heterogeneous": "sb3_magaddpg/Intersection-Heterogeneous-v2",
    "twolane": "sb3_magaddpg/Intersection-TwoLane-v2",
    "threelane": "sb3_magaddpg/Intersection-ThreeLane-v2",
}
ONE_LANE = ("cavonly", "homogeneous", "heterogeneous")
VARIANTS: dict[str, str] = {  # ablations: ``<algo>_<scenario>_seed<k>_<variant>``, their own columns
    "no_inspector": "without the inspector",
    "with_inspector": "with the inspector at evaluation",
}

_SCENARIO_PATTERN = "|".join(SCENARIOS)
GRID_NAME = re.compile(rf"^({'|'.join(ALGOS)})_({_SCENARIO_PATTERN})_seed(\d+)(?:_({'|'.join(VARIANTS)}))?$",
                       re.IGNORECASE)
REFERENCE_NAME = re.compile(rf"^({'|'.join(REFERENCES)})_({_SCENARIO_PATTERN})$", re.IGNORECASE)


def _pet_kind(kind: str) -> Callable[[dict[str, Any]], Any]:
    return lambda summary: (summary.get("pet") or {}).get(kind, {}).get("mean_s")


def _key(name: str) -> Callable[[dict[str, Any]], Any]:
    return lambda summary: summary.get(name)


METRICS: dict[str, tuple[str, Callable[[dict[str, Any]], Any]]] = {
    "success_rate": ("success rate (all 4 CAVs arrive, no collision)", _key("success_rate")),
    "collision_rate": ("collision rate (episodes with a crashed CAV)", _key("collision_rate")),
    "cav_cav_collision_rate": ("CAV-CAV collision rate", _key("cav_cav_collision_rate")),
    "cav_hv_collision_rate": ("CAV-HV collision rate", _key("cav_hv_collision_rate")),
    "cav_crash_rate": ("crashed CAVs / all CAVs", _key("cav_crash_rate")),
    "arrival_rate": ("arrived CAVs / all CAVs", _key("arrival_rate")),
    "pet_mean_s": ("mean PET [s], all pairs", _key("pet_mean_s")),
    "pet_cav_cav_mean_s": ("mean PET [s], CAV-CAV pairs", _pet_kind("cav_cav")),
    "pet_cav_hv_mean_s": ("mean PET [s], CAV-HV pairs", _pet_kind("cav_hv")),
    "mean_speed": ("mean CAV speed [m/s]", _key("mean_speed")),
    "mean_abs_acceleration": ("mean |acceleration| of the CAVs [m/s²]", _key("mean_abs_acceleration")),
    "travel_time_mean_s": ("mean travel time of the arrived CAVs [s]", _key("travel_time_mean_s")),
    "corrections_per_episode": ("safety-inspector corrections per episode", _key("corrections_per_episode")),
}


@dataclass(frozen=True)
class Run:
    """One evaluated run: its folder, column (algorithm or reference), scenario, seed and ``summary.json``."""

    path: Path
    column: str
    scenario: str
    seed: int | None
    summary: dict[str, Any]


def parse_run_name(name: str) -> tuple[str, str, int] | None:
    """``(column, scenario, seed)`` of a grid folder name ``<algo>_<scenario>_seed<k>``; ``None`` for other names.

    The column is the algorithm, or ``<algo>+<variant>`` for an ablation folder ``..._seed<k>_<variant>``
    (``variant`` in :data:`VARIANTS`).
    """
    match = GRID_NAME.match(name)
    if match is None:
        return None
    column = match.group(1).lower() + (f"+{match.group(4).lower()}" if match.group(4) else "")
    return column, match.group(2).lower(), int(match.group(3))


def column_name(column: str) -> str:
    """The display name of a column: an algorithm, an ablation of one (``algo+variant``) or a reference."""
    algo, _, variant = column.partition("+")
    if variant:
        return f"{ALGOS[algo]} {VARIANTS[variant]}"
    return ALGOS.get(column) or REFERENCES[column]


def parse_reference_name(name: str) -> tuple[str, str] | None:
    """``(policy, scenario)`` of a reference folder ``<policy>_<scenario>`` (``policy`` in :data:`REFERENCES`, any
    case), or ``None``."""
    match = REFERENCE_NAME.match(name)
    return None if match is None else (match.group(1).lower(), match.group(2).lower())


def read_summary(path: Path) -> dict[str, Any]:
    """The ``summary.json`` at ``path``; a ``ValueError`` naming the file if it is not a JSON object."""
    try:
        summary = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"corrupt summary file {path}: {error}") from error
    if not isinstance(summary, dict):
        raise ValueError(f"corrupt summary file {path}: not a JSON object")
    return summary


def collect_runs(results: str | Path, pattern: str = "*",
                 notes: list[str] | None = None) -> dict[tuple[str, str], list[Run]]:
    """The grid's and the references' runs below ``results``, keyed ``(algo or reference, scenario)``.

    :param results: the results folder (its direct sub-folders are the runs)
    :param pattern: a glob on the folder names (``*``: all)
    :param notes: if given, receives a line per skipped folder (a grid name without ``summary.json``)
    :return: the runs of each key, sorted by seed; folders of other names are left out
    """
    root = Path(results)
    if not root.is_dir():
        raise ValueError(f"results directory not found: {root}")
    table: dict[tuple[str, str], list[Run]] = {}
    for folder in sorted(p for p in root.glob(pattern) if p.is_dir()):
        grid, reference = parse_run_name(folder.name), parse_reference_name(folder.name)
        if grid is None and reference is None:
            continue
        if grid is not None:
            column, scenario, seed = grid
        else:
            (column, scenario), seed = reference, None  # type: ignore[misc]
        if not (folder / "summary.json").is_file():
            if notes is not None:
                notes.append(f"skipped {folder}: no summary.json (not evaluated yet?)")
            continue
        runs = table.setdefault((column, scenario), [])
        if grid is not None and any(run.seed == seed for run in runs):
            raise ValueError(f"two run folders for {column} / {scenario} / seed {seed}: "
                             f"{next(run.path for run in runs if run.seed == seed)} and {folder}")
        summary = read_summary(folder / "summary.json")
        if column in GUARDED_REFERENCES and summary.get("safety") is not True:
            raise ValueError(f"{folder} ran {column!r} without the inspector; its column is the policy behind it: "
                             f"evaluate it with --safety")
        runs.append(Run(folder, column, scenario, seed, summary))
    for runs in table.values():
        runs.sort(key=lambda run: (run.seed if run.seed is not None else -1, run.path.name))
    return table


def metric_value(run: Run, metric: str) -> float | None:
    """The run's value of ``metric`` (``None`` if its summary has none, e.g. no PET pair); checks the name."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; known: {', '.join(METRICS)}")
    value = METRICS[metric][1](run.summary)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"corrupt summary file {run.path / 'summary.json'}: {metric} is {value!r}, not a number")
    return float(value)
