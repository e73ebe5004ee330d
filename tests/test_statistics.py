"""evaluation.statistics: rliable's interquartile mean, stratified bootstrap, probability of improvement."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_magaddpg.evaluation.statistics import interquartile_mean, probability_of_improvement, stratified_bootstrap


def test_interquartile_mean_trims_a_quarter_at_each_end_of_the_pooled_runs() -> None:
    assert interquartile_mean([[4.0, 1.0, 3.0, 2.0]]) == pytest.approx(2.5)  # the middle two of four
    assert interquartile_mean([[0.4, 0.5, 0.9]]) == pytest.approx(0.6)  # 3 seeds: int(0.75) = 0 cut, the mean
    assert interquartile_mean([[0.0, 100.0], [1.0, 2.0, 3.0]]) == pytest.approx(2.0)  # pooled over tasks: 1, 2, 3
    assert interquartile_mean([[7.0]]) == 7.0


def test_probability_of_improvement_counts_pairs_of_runs_ties_as_half() -> None:
    assert probability_of_improvement([[3.0, 4.0]], [[1.0, 2.0]]) == 1.0
    assert probability_of_improvement([[1.0, 2.0]], [[1.0, 2.0]]) == 0.5
    assert probability_of_improvement([[2.0, 0.0, 1.0]], [[1.0]]) == pytest.approx(0.5)  # one above, one tie
    # averaged over tasks, each task its own pairs: (1 + 0) / 2
    assert probability_of_improvement([[2.0], [0.0]], [[1.0], [1.0]]) == 0.5
    x, y = [[0.1, 0.5, 0.7], [0.2]], [[0.3, 0.5], [0.1, 0.2, 0.9]]
    assert probability_of_improvement(x, y) + probability_of_improvement(y, x) == pytest.approx(1.0)


def test_bootstrap_resamples_within_each_task() -> None:
    # task A all 0, task B all 1: every stratified resample keeps three of each, so the IQM never moves
    # (a bootstrap over the six pooled runs would draw 0..6 ones)
    iqm, low, high = stratified_bootstrap("iqm", [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], resamples=2000, rng=0)
    assert (iqm, low, high) == (0.5, 0.5, 0.5)
    probability, low, high = stratified_bootstrap("improvement", [[1.0, 1.0], [5.0]], [[0.0, 0.0, 0.0], [6.0]],
                                                  resamples=500, rng=0)
    assert (probability, low, high) == (0.5, 0.5, 0.5)  # 1 in task A, 0 in task B, whatever is drawn


def test_interval_of_the_iqm_lies_within_the_values_and_widens_with_the_level() -> None:
    values = [[0.44, 0.80, 0.62, 0.91, 0.55]]
    iqm, low, high = stratified_bootstrap("iqm", values, resamples=5000, rng=3)
    assert iqm == pytest.approx(np.mean([0.55, 0.62, 0.80]))
    assert 0.44 <= low < iqm < high <= 0.91
    _, low99, high99 = stratified_bootstrap("iqm", values, confidence=0.99, resamples=5000, rng=3)
    assert low99 <= low and high99 >= high and (high99 - low99) > (high - low)
    assert stratified_bootstrap("iqm", [[0.7] * 4], rng=0) == (pytest.approx(0.7), pytest.approx(0.7),
                                                              pytest.approx(0.7))


def test_improvement_interval_separates_disjoint_seeds_and_not_overlapping_ones() -> None:
    assert stratified_bootstrap("improvement", [[0.8, 0.85, 0.9]], [[0.4, 0.45, 0.5]], rng=0) == (1.0, 1.0, 1.0)
    probability, low, high = stratified_bootstrap("improvement", [[0.5, 0.7, 0.9]], [[0.4, 0.6, 0.8]], rng=0)
    assert probability == pytest.approx(6 / 9) and low < 0.5 < high


def test_one_run_per_task_has_no_interval() -> None:
    assert stratified_bootstrap("iqm", [[0.86]], rng=0) == (0.86, None, None)
    assert stratified_bootstrap("improvement", [[0.9], [0.2]], [[0.5], [0.3]], rng=0) == (0.5, None, None)
    # one side with more runs can be resampled: an interval
    assert stratified_bootstrap("improvement", [[0.9]], [[0.5, 0.95]], rng=0)[1] is not None


def test_deterministic_given_a_seed_or_a_generator() -> None:
    values = [[1.0, 2.0, 4.0, 8.0, 3.0], [0.5, 7.0]]
    assert stratified_bootstrap("iqm", values, rng=42) == stratified_bootstrap("iqm", values, rng=42)
    assert (stratified_bootstrap("iqm", values, rng=np.random.default_rng(7))
            == stratified_bootstrap("iqm", values, rng=np.random.default_rng(7)))
    assert stratified_bootstrap("iqm", values, resamples=200, rng=1) != stratified_bootstrap("iqm", values,
                                                                                             resamples=200, rng=2)


def test_coverage_on_normal_samples_is_close_to_the_level() -> None:
    # the percentile interval of the IQM (a symmetric distribution: it estimates the centre) covers about 95 %
    rng = np.random.default_rng(2024)
    trials, hits = 300, 0
    for _ in range(trials):
        sample = rng.normal(loc=3.0, scale=2.0, size=20)
        _, low, high = stratified_bootstrap("iqm", [sample], resamples=1000, rng=rng)
        hits += low <= 3.0 <= high
    assert 0.88 <= hits / trials <= 0.98


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(ValueError, match="at least one task"):
        interquartile_mean([])
    with pytest.raises(ValueError, match="at least one task"):
        interquartile_mean([[1.0], []])
    with pytest.raises(ValueError, match="finite"):
        interquartile_mean([[1.0, float("nan")]])
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement([[1.0], [2.0]], [[1.0]])
    with pytest.raises(ValueError, match="confidence"):
        stratified_bootstrap("iqm", [[1.0, 2.0]], confidence=1.5)
    with pytest.raises(ValueError, match="resamples"):
        stratified_bootstrap("iqm", [[1.0, 2.0]], resamples=0)
    with pytest.raises(ValueError, match="unknown statistic 'median'"):
        stratified_bootstrap("median", [[1.0]])
    with pytest.raises(ValueError, match="improvement takes 2 score arrays, got 1"):
        stratified_bootstrap("improvement", [[1.0]])
