"""Statistics over training seeds as rliable defines them: interquartile mean, stratified bootstrap intervals,
probability of improvement (Agarwal et al., "Deep RL at the edge of the statistical precipice", NeurIPS 2021).

Pure numpy, numbers in and numbers out. The definitions are rliable 1.2.0's (``rliable.metrics``,
``rliable.library``); the package itself cannot be installed beside pandas 3: it pins ``arch<8``, and arch 7
fails to import with pandas 3. What is the same as rliable:

- :func:`interquartile_mean` is ``metrics.aggregate_iqm``: the 25 % trimmed mean of all the scores pooled
  (``scipy.stats.trim_mean(scores, 0.25, axis=None)``: ``int(0.25 n)`` values cut at each end; with 3 seeds
  nothing is cut and it is the mean);
- :func:`stratified_bootstrap` is ``library.get_interval_estimates(..., method="percentile")`` with
  ``StratifiedBootstrap`` (one score array) or ``StratifiedIndependentBootstrap`` (two): the runs are resampled
  with replacement *within each task* (a task is one scenario here), every array on its own, and the interval
  is the percentiles of the statistic over the resamples. A task may have its own number of runs here
  (rliable wants a runs x tasks matrix);
- :func:`probability_of_improvement` is ``metrics.probability_of_improvement``: per task the Mann-Whitney
  ``U / (n_x n_y)`` = P(X > Y) + P(X = Y) / 2 over all pairs of runs, averaged over the tasks.

Unlike rliable the generator is a numpy ``Generator`` (or a seed): rliable draws its indices from numpy's
global state whatever ``random_state`` it is given, so its intervals are reproducible only by seeding that.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

Tasks = Sequence[Sequence[float]]  # per task (scenario), the scores of its runs (training seeds)


def _tasks(scores: Tasks, name: str) -> list[np.ndarray]:
    """``scores`` as float arrays, one per task; a ``ValueError`` naming ``name`` if empty or not finite."""
    tasks = [np.asarray(task, dtype=float) for task in scores]
    if not tasks or any(task.ndim != 1 or task.size == 0 for task in tasks):
        raise ValueError(f"{name} needs at least one task, each with at least one score")
    for task in tasks:
        if not np.all(np.isfinite(task)):
            raise ValueError(f"{name} needs finite scores, got {task.tolist()}")
    return tasks


def _trimmed_mean(pooled: np.ndarray) -> np.ndarray:
    """The 25 % trimmed mean along the last axis (``scipy.stats.trim_mean(..., 0.25)``)."""
    n = pooled.shape[-1]
    cut = int(0.25 * n)
    return np.sort(pooled, axis=-1)[..., cut:n - cut].mean(axis=-1)


def interquartile_mean(scores: Tasks) -> float:
    """The interquartile mean of the scores of all runs of all tasks pooled (rliable's ``aggregate_iqm``).

    :param scores: per task, the scores of its runs
    :return: the mean of the middle half of the pooled scores
    """
    return float(_trimmed_mean(np.concatenate(_tasks(scores, "interquartile_mean"))))


def _pairwise_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 over all pairs of the last axes of ``x`` (..., n_x) and ``y`` (..., n_y)."""
    greater = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    equal = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return greater + 0.5 * equal


def probability_of_improvement(x: Tasks, y: Tasks) -> float:
    """The probability that a run of X scores higher than a run of Y, averaged over the tasks (rliable's).

    :param x: per task, the scores of X's runs
    :param y: per task, the scores of Y's runs, the same tasks in the same order
    :return: the mean over tasks of P(X > Y) + P(X = Y) / 2; 0.5 means no difference
    """
    xs, ys = _tasks(x, "probability_of_improvement"), _tasks(y, "probability_of_improvement")
    if len(xs) != len(ys):
        raise ValueError(f"probability_of_improvement needs the same tasks for both, got {len(xs)} and {len(ys)}")
    return float(np.mean([_pairwise_improvement(a, b) for a, b in zip(xs, ys, strict=True)]))


def _resample(task: np.ndarray, resamples: int, generator: np.random.Generator) -> np.ndarray:
    """``resamples`` rows, each the task's runs drawn with replacement (resamples x runs)."""
    return task[generator.integers(0, task.size, size=(resamples, task.size))]


def stratified_bootstrap(statistic: str, *scores: Tasks, confidence: float = 0.95, resamples: int = 10000,
                         rng: np.random.Generator | int | None = None) -> tuple[float, float | None, float | None]:
    """A statistic with its percentile interval from a stratified bootstrap over runs (rliable's).

    Every score array is resampled on its own, run by run within each task; the tasks are kept.

    :param statistic: ``"iqm"`` (one array: :func:`interquartile_mean`) or ``"improvement"`` (two arrays X, Y:
        :func:`probability_of_improvement` of X over Y)
    :param scores: the score arrays the statistic takes (X, or X and Y), each per task the scores of its runs
    :param confidence: the interval's level, in (0, 1)
    :param resamples: bootstrap resamples (at least 1)
    :param rng: a generator or a seed (the interval is deterministic given it)
    :return: ``(estimate, low, high)``; ``(estimate, None, None)`` if every task of every array has one run:
        nothing to resample, no interval
    """
    functions: dict[str, tuple[int, Callable[..., float]]] = {
        "iqm": (1, interquartile_mean), "improvement": (2, probability_of_improvement)}
    if statistic not in functions:
        raise ValueError(f"unknown statistic {statistic!r}; known: {', '.join(functions)}")
    arity, function = functions[statistic]
    if len(scores) != arity:
        raise ValueError(f"{statistic} takes {arity} score array{'s' if arity > 1 else ''}, got {len(scores)}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if resamples < 1:
        raise ValueError(f"resamples must be at least 1, got {resamples}")
    estimate = function(*scores)
    arrays = [_tasks(array, statistic) for array in scores]
    if all(task.size == 1 for array in arrays for task in array):
        return estimate, None, None
    generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    drawn = [[_resample(task, resamples, generator) for task in array] for array in arrays]
    if statistic == "iqm":
        values = _trimmed_mean(np.concatenate(drawn[0], axis=1))
    else:
        values = np.mean([_pairwise_improvement(a, b) for a, b in zip(*drawn, strict=True)], axis=0)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.percentile(values, [100 * alpha, 100 * (1.0 - alpha)])
    return estimate, float(low), float(high)
