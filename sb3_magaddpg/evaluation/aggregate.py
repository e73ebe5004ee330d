"""``python train_cli.py aggregate ...``: the experiment grid's summaries over training seeds, as markdown tables.

It reads the grid's folders ``results/<algo>_<scenario>_seed<k>/`` and their ablations, one column per
algorithm (or ablation), and the references ``results/fcfs_<scenario>/``, ``results/idm_<scenario>/`` and
``results/full_<scenario>/`` (full throttle behind the inspector) as extra columns with one run each
(deterministic policies: no seed interval); other folders are ignored
(:mod:`~sb3_magaddpg.evaluation.runs`).

A cell is the interquartile mean (IQM) over seeds of one metric with its 95 % stratified bootstrap interval
(:func:`~sb3_magaddpg.evaluation.statistics.stratified_bootstrap`, rliable's definitions), e.g. ``0.86 [0.80, 0.91]
(n=3)``, and beside it the value of every seed; with one seed, the value alone, ``0.86 (n=1, no interval)``;
``-``: not run. The paper's value stands in the next column where the paper gives one (:data:`PAPER`). Under
each table of a metric with a better side (:data:`HIGHER_IS_BETTER`), the probability of improvement of each
algorithm over each other, per scenario and over all the scenarios both ran, with its interval.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sb3_magaddpg.evaluation.runs import (
    ALGOS,
    METRICS,
    ONE_LANE,
    REFERENCES,
    SCENARIOS,
    VARIANTS,
    Run,
    collect_runs,
    column_name,
    metric_value,
)
from sb3_magaddpg.evaluation.statistics import stratified_bootstrap

DEFAULT_METRICS = ("success_rate", "collision_rate", "cav_cav_collision_rate", "cav_hv_collision_rate",
                   "pet_mean_s", "mean_speed", "travel_time_mean_s")
# the metrics where one algorithm can improve on another, and which way (True: higher is better); the speed,
# the acceleration and the inspector's corrections have no better side, so no probability of improvement
HIGHER_IS_BETTER: dict[str, bool] = {
    "success_rate": True, "collision_rate": False, "cav_cav_collision_rate": False, "cav_hv_collision_rate": False,
    "cav_crash_rate": False, "arrival_rate": True, "pet_mean_s": True, "pet_cav_cav_mean_s": True,
    "pet_cav_hv_mean_s": True, "travel_time_mean_s": False,
}

# the paper's values, keyed (metric, algo, scenario); success over "100 random scenarios" names no traffic
# mode: it stands against every one-lane scenario (the two- and three-lane numbers are given apart)
PAPER: dict[tuple[str, str, str], float] = {
    **{("success_rate", algo, scenario): value for algo, value in
       (("maddpg", 0.44), ("attention_maddpg", 0.72), ("magaddpg", 0.86)) for scenario in ONE_LANE},
    ("success_rate", "magaddpg", "twolane"): 0.845,
    ("success_rate", "magaddpg", "threelane"): 0.82,
    **{("pet_mean_s", algo, "homogeneous"): value for algo, value in
       (("maddpg", 1.30), ("attention_maddpg", 1.80), ("magaddpg", 3.61))},
    **{("pet_mean_s", algo, "heterogeneous"): value for algo, value in
       (("maddpg", 1.72), ("attention_maddpg", 1.96), ("magaddpg", 3.59))},
}
PAPER_NOTES: dict[str, str] = {
    "success_rate": "Paper: success on 100 random scenarios (traffic mode not named; shown against each one-lane "
                    "scenario), and MA-GA-DDPG two-lane / three-lane 84.5 % / 82.0 %.",
    "pet_mean_s": "Paper: mean PET with homogeneous and with heterogeneous HVs.",
}


@dataclass(frozen=True)
class Cell:
    """One table cell: the interquartile mean over the runs with a value, its interval, the per-seed values.

    ``low`` and ``high`` are ``None`` with one value; ``values`` holds every run's value in seed order (``None``
    for a run without one, e.g. no PET pair).
    """

    iqm: float | None
    low: float | None
    high: float | None
    values: tuple[float | None, ...]

    @property
    def n(self) -> int:
        """The runs with a value."""
        return sum(value is not None for value in self.values)

    @property
    def runs(self) -> int:
        """All the runs of the cell."""
        return len(self.values)


def build_cell(runs: Sequence[Run], metric: str, confidence: float = 0.95, resamples: int = 10000,
               seed: int = 0) -> Cell:
    """The cell of ``runs`` for ``metric``: interquartile mean of the runs that have a value, with its stratified
    bootstrap interval (one scenario: the seeds resampled; a fresh generator from ``seed`` per cell)."""
    values = tuple(metric_value(run, metric) for run in runs)
    present = [v for v in values if v is not None]
    if not present:
        return Cell(None, None, None, values)
    iqm, low, high = stratified_bootstrap("iqm", [present], confidence=confidence, resamples=resamples,
                                           rng=np.random.default_rng(seed))
    return Cell(iqm, low, high, values)


def build_table(runs: dict[tuple[str, str], list[Run]], metric: str, confidence: float = 0.95,
                resamples: int = 10000, seed: int = 0) -> dict[tuple[str, str], Cell]:
    """One metric's cells, keyed ``(algo or reference, scenario)`` as :func:`collect_runs`."""
    return {key: build_cell(group, metric, confidence, resamples, seed) for key, group in runs.items()}


def format_cell(cell: Cell | None) -> str:
    """``0.86 [0.80, 0.91] (n=3)``; ``0.86 (n=1, no interval)``; ``(n=2/3)`` if a run has no value; ``-``: not run."""
    if cell is None or cell.runs == 0:
        return "-"
    count = f"n={cell.n}" if cell.n == cell.runs else f"n={cell.n}/{cell.runs}"
    if cell.iqm is None:
        return f"no value ({count})"
    if cell.low is None or cell.high is None:
        return f"{cell.iqm:.2f} ({count}, no interval)"
    return f"{cell.iqm:.2f} [{cell.low:.2f}, {cell.high:.2f}] ({count})"


def format_seeds(cell: Cell | None) -> str:
    """The per-seed values of a cell in seed order, ``0.80, 0.86, 0.92`` (``none``: a run without a value)."""
    if cell is None or cell.runs == 0:
        return "-"
    return ", ".join("none" if value is None else f"{value:.2f}" for value in cell.values)


@dataclass(frozen=True)
class Improvement:
    """Probability of improvement of algorithm ``better`` over ``other`` in one metric, with its interval.

    ``scenarios`` are the scenarios it was computed over (each with a value for both); ``runs`` the seeds with
    a value of each algorithm, summed over those scenarios.
    """

    better: str
    other: str
    scenarios: tuple[str, ...]
    probability: float
    low: float | None
    high: float | None
    runs: tuple[int, int]


def improvement(runs: dict[tuple[str, str], list[Run]], metric: str, better: str, other: str,
                scenarios: Sequence[str], confidence: float = 0.95, resamples: int = 10000,
                seed: int = 0) -> Improvement | None:
    """P(``better`` improves on ``other``) in ``metric`` over the given scenarios that both have values for.

    "Improves" follows :data:`HIGHER_IS_BETTER`: a higher value, or a lower one (collision rates, travel
    time). The scenarios are the strata of the bootstrap: seeds are resampled within each scenario, each
    algorithm's on its own (rliable's ``StratifiedIndependentBootstrap``). ``None`` if no scenario has both.
    """
    if metric not in HIGHER_IS_BETTER:
        raise ValueError(f"{metric} has no direction of improvement; those with one: {', '.join(HIGHER_IS_BETTER)}")
    sign = 1.0 if HIGHER_IS_BETTER[metric] else -1.0
    kept, xs, ys = [], [], []
    for scenario in scenarios:
        x, y = ([v for v in (metric_value(run, metric) for run in runs.get((column, scenario), [])) if v is not None]
                for column in (better, other))
        if x and y:
            kept.append(scenario)
            xs.append([sign * v for v in x])
            ys.append([sign * v for v in y])
    if not kept:
        return None
    probability, low, high = stratified_bootstrap("improvement", xs, ys, confidence=confidence, resamples=resamples,
                                                  rng=np.random.default_rng(seed))
    return Improvement(better, other, tuple(kept), probability, low, high,
                       (sum(map(len, xs)), sum(map(len, ys))))


def format_improvement(value: Improvement | None) -> str:
    """``0.89 [0.56, 1.00] (3 vs 3)``; ``1.00 (1 vs 1, no interval)``; ``-``: not both run."""
    if value is None:
        return "-"
    count = f"{value.runs[0]} vs {value.runs[1]}"
    if value.low is None or value.high is None:
        return f"{value.probability:.2f} ({count}, no interval)"
    return f"{value.probability:.2f} [{value.low:.2f}, {value.high:.2f}] ({count})"


# the two questions of the ablations, as pairs of columns: does training with the inspector beat adding it at
# evaluation, and does the actor trained with it drive better on its own than the one trained without
ABLATION_PAIRS = (("magaddpg", "attention_maddpg+with_inspector"), ("magaddpg+no_inspector", "attention_maddpg"))


def improvement_table(runs: dict[tuple[str, str], list[Run]], metric: str, confidence: float = 0.95,
                      resamples: int = 10000, seed: int = 0) -> str | None:
    """Probability of improvement of each algorithm over each earlier one in :data:`ALGOS`, then of the pairs of
    :data:`ABLATION_PAIRS`, per scenario and over all the scenarios both ran (a markdown table); ``None`` if the
    metric has no direction or no pair ran."""
    if metric not in HIGHER_IS_BETTER:
        return None
    pairs = [(better, other) for i, better in enumerate(ALGOS) for other in list(ALGOS)[:i]] + list(ABLATION_PAIRS)
    scenarios = [s for s in SCENARIOS if any((a, s) in runs and (b, s) in runs for a, b in pairs)]
    rows = []
    for better, other in pairs:
        cells = [improvement(runs, metric, better, other, [s], confidence, resamples, seed) for s in scenarios]
        if not any(cells):
            continue
        overall = improvement(runs, metric, better, other, scenarios, confidence, resamples, seed)
        rows.append([f"{column_name(better)} over {column_name(other)}", *map(format_improvement, cells),
                     format_improvement(overall)])
    if not rows:
        return None
    direction, sign = ("higher", ">") if HIGHER_IS_BETTER[metric] else ("lower", "<")
    header = ["pair", *(SCENARIOS[s] for s in scenarios), "all scenarios both ran"]
    lines = [f"Probability of improvement in {metric} ({direction} is better): P(X {sign} Y) + P(X = Y) / 2 "
             f"over the pairs of seeds, with its {confidence:.0%} stratified bootstrap interval; "
             "the last column averages it over the scenarios both algorithms ran. Y over X is 1 minus X over Y.",
             "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def format_paper(value: float | None) -> str:
    """A paper value with the digits it was given with (``0.86``, ``0.845``); ``-`` where the paper has none."""
    if value is None:
        return "-"
    text = f"{value:.2f}"
    return text if abs(float(text) - value) < 1e-9 else f"{value:.3f}"


def _columns(runs: dict[tuple[str, str], list[Run]]) -> list[str]:
    present = {column for column, _ in runs}
    ablations = [f"{algo}+{variant}" for algo in ALGOS for variant in VARIANTS if f"{algo}+{variant}" in present]
    return [*ALGOS, *ablations, *(reference for reference in REFERENCES if reference in present)]


def markdown_table(runs: dict[tuple[str, str], list[Run]], metric: str, confidence: float = 0.95,
                   resamples: int = 10000, seed: int = 0) -> str:
    """One metric as markdown: rows = scenarios; per algorithm its IQM with interval, its per-seed values and the
    paper's value; the references; then the probability of improvement between the algorithms."""
    cells = build_table(runs, metric, confidence, resamples, seed)
    header, keys = ["scenario"], []
    for column in _columns(runs):
        if column in REFERENCES:
            header.append(f"{REFERENCES[column]}, n=1")
            keys.append((column, "cell"))
            continue
        header += [column_name(column), f"{column_name(column)} per seed"]
        keys += [(column, "cell"), (column, "seeds")]
        if any(key[0] == metric and key[1] == column for key in PAPER):
            header.append(f"{ALGOS[column]} (paper)")
            keys.append((column, "paper"))
    lines = [f"### {metric}: {METRICS[metric][0]}", "", "| " + " | ".join(header) + " |",
             "|" + "---|" * len(header)]
    for scenario, label in SCENARIOS.items():
        row = [label]
        for column, kind in keys:
            if kind == "paper":
                row.append(format_paper(PAPER.get((metric, column, scenario))))
            else:
                row.append((format_cell if kind == "cell" else format_seeds)(cells.get((column, scenario))))
        lines.append("| " + " | ".join(row) + " |")
    if metric in PAPER_NOTES:
        lines += ["", PAPER_NOTES[metric]]
    improvements = improvement_table(runs, metric, confidence, resamples, seed)
    if improvements is not None:
        lines += ["", improvements]
    return "\n".join(lines)


def sources_footer(runs: dict[tuple[str, str], list[Run]]) -> str:
    """Per cell, the commits its summaries came from (with the seeds of each) and the safety switch."""
    lines = ["## Sources", "", "Commits of the evaluations (`commit` of each `summary.json`), per cell:", ""]
    order = {column: i for i, column in enumerate(_columns(runs))}
    scenarios = list(SCENARIOS)
    for column, scenario in sorted(runs, key=lambda key: (order[key[0]], scenarios.index(key[1]))):
        by_commit: dict[str, list[str]] = {}
        for run in runs[(column, scenario)]:
            label = f"seed {run.seed}" if run.seed is not None else run.path.name
            by_commit.setdefault(str(run.summary.get("commit", "unknown")), []).append(label)
        commits = "; ".join(f"`{commit}` ({', '.join(labels)})" for commit, labels in by_commit.items())
        safety = sorted({str(bool(run.summary.get("safety", False))).lower() for run in runs[(column, scenario)]})
        name = column_name(column)
        lines.append(f"- {name} / {SCENARIOS[scenario]}: {commits}; safety {'/'.join(safety)}")
    return "\n".join(lines)


def render(runs: dict[tuple[str, str], list[Run]], metrics: Sequence[str], command: str, commit: str,
           confidence: float = 0.95, resamples: int = 10000, seed: int = 0, compact: bool = False) -> str:
    """The whole markdown file: a table per metric, then the sources (commits per cell) and the command.

    :param compact: only the tables and one line naming the command and commit (the README's summary)
    """
    for metric in metrics:
        if metric not in METRICS:
            raise ValueError(f"unknown metric {metric!r}; known: {', '.join(METRICS)}")
    if compact:
        tables = [markdown_table(runs, metric, confidence, resamples, seed).split("\n", 2)[2] for metric in metrics]
        note = (f"Generated by `{command}` on commit `{commit}`: interquartile mean over training seeds with its "
                f"{confidence:.0%} stratified bootstrap interval, then each seed's value, then the paper's; the "
                "commits of each cell and the other metrics: `docs/results.md`.")
        return "\n\n".join([*tables, note]) + "\n"
    intro = (f"# Results over training seeds\n\nGenerated by `{command}` on commit `{commit}`; do not edit by hand.\n\n"
             "A cell is the interquartile mean (IQM: the mean of the middle half; with 3 seeds the mean) over "
             "training seeds, one evaluation of 100 unseen scenarios per seed, with its "
             f"{confidence:.0%} stratified bootstrap interval ({resamples} resamples, seed {seed}; rliable's "
             "definitions, `docs/evaluation.md`), then each seed's value in seed order, then the paper's value. "
             "`(n=1, no interval)`: one seed; `n=k/m`: k of m runs have a value (e.g. no PET pair); `-`: not run. "
             "The rule-based references are deterministic: one run, no seed interval. With 3 seeds an interval "
             "spans about the range of the seeds: read the per-seed values and the probabilities of improvement "
             "under the tables, not the intervals alone.")
    tables = [markdown_table(runs, metric, confidence, resamples, seed) for metric in metrics]
    regenerate = f"Regenerate with:\n\n```\n{command}\n```"
    return "\n\n".join([intro, *tables, sources_footer(runs), regenerate]) + "\n"


BEGIN, END = "<!-- aggregate:begin -->", "<!-- aggregate:end -->"


def embed(document: str, generated: str, path: Path | str = "the document") -> str:
    """``document`` with the text between its ``BEGIN`` and ``END`` markers replaced by ``generated``.

    This keeps hand-written prose around generated tables (docs/results.md); the generated part loses its
    top-level title, the document has its own.
    """
    head, begin, rest = document.partition(BEGIN)
    if END not in rest:
        raise ValueError(f"{path}: {BEGIN} without a following {END}")
    _, end, tail = rest.partition(END)
    body = generated.split("\n", 1)[1].lstrip("\n") if generated.startswith("# ") else generated
    return f"{head}{begin}\n{body}{end}{tail}"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="train_cli.py aggregate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", default="results", help="folder of the run folders (default: results)")
    parser.add_argument("--out", default="docs/results_tables.md",
                        help=f"markdown file to write; if it holds {BEGIN} ... {END}, only that part is replaced")
    parser.add_argument("--metrics", default=",".join(DEFAULT_METRICS),
                        help=f"comma-separated, from: {', '.join(METRICS)}")
    parser.add_argument("--resamples", type=int, default=10000, help="bootstrap resamples per cell")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (each cell starts from it)")
    parser.add_argument("--confidence", type=float, default=0.95, help="interval level")
    parser.add_argument("--glob", default="*", help="only run folders whose name matches this glob")
    parser.add_argument("--compact", action="store_true",
                        help="the tables and a line naming the command only, no headings or sources (README.md)")
    return parser


def aggregate(argv: list[str]) -> str:
    """``train_cli.py aggregate``: write the tables to ``--out``, print them; return the markdown."""
    args = _parser().parse_args(argv)
    metrics = [m.strip() for m in args.metrics.split(",") if m.strip()]
    if not metrics:
        raise ValueError(f"no metric given; known: {', '.join(METRICS)}")
    unknown = [m for m in metrics if m not in METRICS]
    if unknown:
        raise ValueError(f"unknown metric{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
                         f"known: {', '.join(METRICS)}")
    if args.resamples < 1:
        raise ValueError(f"--resamples must be at least 1, got {args.resamples}")
    notes: list[str] = []
    runs = collect_runs(args.results, args.glob, notes)
    for note in notes:
        print(note, file=sys.stderr)
    if not any(column.partition("+")[0] in ALGOS for column, _ in runs):
        raise ValueError(f"no grid runs found in {args.results} (glob {args.glob!r}): expected folders "
                         f"<algo>_<scenario>_seed<k>/summary.json, algo in {', '.join(ALGOS)}, scenario in "
                         f"{', '.join(SCENARIOS)}")
    command = (f"python train_cli.py aggregate --results {args.results} --out {args.out} --metrics {','.join(metrics)} "
               f"--resamples {args.resamples} --seed {args.seed}")
    if args.confidence != 0.95:
        command += f" --confidence {args.confidence}"
    if args.glob != "*":
        command += f" --glob '{args.glob}'"
    if args.compact:
        command += " --compact"
    from sb3_magaddpg.evaluation.cli import current_commit

    text = render(runs, metrics, command, current_commit(), args.confidence, args.resamples, args.seed,
                  args.compact)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    existing = out.read_text() if out.is_file() else ""
    if BEGIN in existing:
        text = embed(existing, text, out)
    out.write_text(text)
    print(text)
    print(f"wrote {out}", file=sys.stderr)
    return text
