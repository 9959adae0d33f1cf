"""certify.statistics against hand-computed values, and its degenerate cases (NaN with a reason, no crash)."""

import math

import numpy as np
import pytest

from certify.statistics import auroc, correlation, mean_ci, paired_difference


def test_mean_and_interval():
    est = mean_ci([1.0, 2.0, 3.0, 4.0], seed=0)
    assert est.value == 2.5 and est.n == 4 and est.reason is None
    assert 1.0 <= est.low < 2.5 < est.high <= 4.0
    assert mean_ci([1.0, 2.0, 3.0, 4.0], seed=0) == est  # seeded: the same interval again


@pytest.mark.parametrize("values, reason", [
    ([7.0], "one repetition"),
    ([2.0, 2.0, 2.0], "constant"),
    ([], "no value"),
    ([math.nan, math.nan], "no value"),
])
def test_mean_degenerate(values, reason):
    est = mean_ci(values)
    assert math.isnan(est.low) and math.isnan(est.high) and reason in est.reason
    finite = [v for v in values if not math.isnan(v)]
    assert est.value == finite[0] if finite else math.isnan(est.value)
    assert est.to_dict()["low"] is None  # NaN is JSON null


def test_mean_drops_nan():
    assert mean_ci([1.0, math.nan, 3.0]).value == 2.0


def test_rank_correlations_by_hand():
    # ranks d = (0, -1, 1, 0): rho = 1 - 6 * 2 / (4 * 15) = 0.8; 5 concordant and 1 discordant pair: tau = 4/6
    x, y = [1, 2, 3, 4], [1, 3, 2, 4]
    assert correlation(x, y, "spearman").value == pytest.approx(0.8)
    assert correlation(x, y, "kendall").value == pytest.approx(4 / 6)


def test_correlation_interval_and_sign():
    rng = np.random.default_rng(0)
    x = np.arange(20.0)
    y = -x + rng.normal(0, 3, 20)
    c = correlation(x, y, "spearman", seed=1)
    assert c.value < -0.8 and c.low <= c.value <= c.high and c.pvalue < 1e-3 and c.reason is None
    assert correlation(x, y, "spearman", seed=1) == c


@pytest.mark.parametrize("x, y, reason", [
    ([1, 2], [2, 1], "at least 3"),
    ([1, 2, 3], [1, 1, 1], "constant y"),
    ([5, 5, 5, 5], [1, 2, 3, 4], "constant x"),
])
def test_correlation_degenerate(x, y, reason):
    c = correlation(x, y, "kendall")
    assert math.isnan(c.value) and reason in c.reason


def test_auroc_by_hand():
    # failed (3, 5) against solved (1, 4, 2): 3 beats 1 and 2, 5 beats all three: 5 of 6 pairs
    scores = [3, 5, 1, 4, 2]
    failed = [True, True, False, False, False]
    assert auroc(scores, failed).value == pytest.approx(5 / 6)
    # a tie counts one half: failed 2 against solved (2, 1): (0.5 + 1) / 2
    assert auroc([2, 2, 1], [True, False, False]).value == pytest.approx(0.75)


def test_auroc_degenerate():
    assert "no failed" in auroc([1, 2], [False, False]).reason
    assert "no solved" in auroc([1, 2], [True, True]).reason
    assert math.isnan(auroc([], []).value)


def test_paired_difference():
    d = paired_difference([3.0, 5.0, 7.0], [1.0, 2.0, 3.0])
    assert d.value == pytest.approx(3.0) and d.low <= 3.0 <= d.high
    assert "one repetition" in paired_difference([1.0], [0.0]).reason
    assert "constant" in paired_difference([2.0, 3.0], [1.0, 2.0]).reason
    assert "no complete pair" in paired_difference([math.nan], [1.0]).reason


def test_correlation_interval_leaves_out_tied_resamples():
    # most agents solve everything: some resamples hold only y = 1 and have no coefficient
    x, y = [1, 2, 3, 4, 5, 6], [1, 1, 1, 1, 0, 0]
    c = correlation(x, y, "spearman", seed=0)
    assert c.value < 0 and -1 <= c.low <= c.high <= 1 and "left out" in c.reason
