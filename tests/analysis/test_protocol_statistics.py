"""Slider and pairwise statistics against R and scipy, Davidson's likelihood equations, and the null rate.

The R constants were printed by `Rscript tests/analysis/crosscheck_protocols.R sl.csv pw.csv fc.csv`
(R 4.2.2, BradleyTerry2 1.1-2) on the CSVs the fixtures write; rerun it if the simulators change.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import combinations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis.beta import beta_model
from analysis.bradley_terry import fit_strengths, participant_counts, strengths
from analysis.preference import oriented, outcome_counts, pairwise_preference, win_rate_matrix
from analysis.ratings import validate_ratings
from analysis.simulation.pairwise import PairwiseConfig, simulate_pairwise
from analysis.simulation.sliders import SliderConfig, simulate_sliders
from analysis.sliders import condition_summary, median_ci, pairwise_wilcoxon, rm_alternative
from analysis.stats import holm

SLIDERS = SliderConfig(n_participants=12, n_pages=6, per_page=3, conditions=("N", "A", "B", "C"),
                       means=(70.0, 55.0, 50.0, 40.0), reference_conditions=("N",), n_excluded=1,
                       seed=3)  # fmt: skip
PAIRWISE = PairwiseConfig(n_participants=10, repeats=2, seed=4, n_excluded=1)
FORCED = PairwiseConfig(n_participants=10, repeats=2, seed=5, forced_choice=True)


def _fingerprint(table: pd.DataFrame) -> tuple[int, int]:
    r = table["rating"].astype(int)
    return int(r.sum()), int((r * r.index).sum() % 100003)


def _ratings(simulate, config, fingerprint):
    table = simulate(config)
    assert _fingerprint(table) == fingerprint, "the simulator's output changed: rerun crosscheck_protocols.R"
    return validate_ratings(table, design=config.design())


@pytest.fixture(scope="module")
def sliders():
    return _ratings(simulate_sliders, SLIDERS, (11894, 57408))


@pytest.fixture(scope="module")
def pairwise():
    return _ratings(simulate_pairwise, PAIRWISE, (25, 3589))


@pytest.fixture(scope="module")
def forced():
    return _ratings(simulate_pairwise, FORCED, (-16, 98575))


def test_slider_summary_matches_r(sliders):
    table = condition_summary(sliders.data, conditions=list(sliders.conditions), alpha=0.01)
    # R: k <- qbinom(1 - alpha / 2, n, 0.5); sort(x)[c(n - k, k)]; qt(1 - alpha / 2, n - 1) * sd(x) / sqrt(n)
    assert list(table["median_ci_low"]) == [69, 53, 43, 30]
    assert list(table["median_ci_high"]) == [83, 69, 61, 50]
    np.testing.assert_allclose(
        table["mean_ci_half"], [5.625934789, 6.20781010607, 7.13986908964, 7.27880900141], rtol=1e-9
    )
    assert (table["n"] == [len(sliders.data[sliders.data.condition == c]) for c in sliders.conditions]).all()


def test_median_ci_is_the_order_statistics_and_refuses_too_few():
    x = np.arange(1.0, 101.0)  # 1..100: x(k) = k
    k = int(sps.binom.ppf(0.995, 100, 0.5))
    assert median_ci(x, 0.01) == (100 - k, k) == (37, 63)
    assert all(np.isnan(median_ci(np.arange(5.0), 0.01)))  # n - k < 1: no 99 % interval from 5 ratings


def test_same_page_wilcoxon_matches_r(sliders):
    table = pairwise_wilcoxon(sliders.data, conditions=list(sliders.conditions), alpha=0.01)
    assert list(zip(table.a, table.b, strict=True)) == list(combinations(("N", "A", "B", "C"), 2))
    # R: merge the two conditions' ratings by page; wilcox.test(ra, rb, paired = TRUE, exact = FALSE,
    # correct = FALSE)$statistic and $p.value; p.adjust(p, "holm")
    assert list(table["n_pairs"]) == [31, 29, 24, 42, 37, 35]
    np.testing.assert_allclose(table["W"], [428.5, 375, 297, 587.5, 606.5, 510.5])
    r_p = [5.52710359156e-05, 8.9444716131e-05, 2.6590603617e-05, 0.0889216956116, 0.000119331488256,
           0.000269385900358]  # fmt: skip
    np.testing.assert_allclose(table["p"], r_p, rtol=1e-9)
    r_holm = [0.000276355179578, 0.000357778864524, 0.000159543621702, 0.0889216956116, 0.000357994464769,
              0.000538771800715]  # fmt: skip
    np.testing.assert_allclose(table["p_holm"], r_holm, rtol=1e-9)
    assert list(table["significant"]) == [True, True, True, False, True, True]
    assert list(table["higher"]) == ["N", "N", "N", "A", "A", "B"]
    assert (np.sign(table["z"]) == 1).all() and (table["r"] == table["z"] / np.sqrt(table["n_nonzero"])).all()


def test_holm_is_r_p_adjust():
    # R: p.adjust(c(0.01, 0.04, 0.03, 0.005, NA), "holm") -> 0.03 0.06 0.06 0.02 NA
    np.testing.assert_allclose(
        holm(np.array([0.01, 0.04, 0.03, 0.005, np.nan])), [0.03, 0.06, 0.06, 0.02, np.nan]
    )


def test_rm_alternative_needs_every_condition_per_participant(sliders):
    data = sliders.data
    holes = data[~((data["participant_id"] == "sim00") & (data["condition"] == "C"))]  # an incomplete design
    reason = rm_alternative(holes)
    assert isinstance(reason, str) and "participant sim00 has no C rating" in reason
    full = validate_ratings(simulate_sliders(replace(SLIDERS, per_page=None)), design=SLIDERS.design())
    anova, pairs = rm_alternative(full.data)
    assert (anova.iloc[0]["df1"], anova.iloc[0]["df2"]) == (3, 3 * 10) and len(pairs) == 6


def test_pairwise_counts_tests_and_wilson_match_r(pairwise):
    table = pairwise_preference(pairwise.data, conditions=list(pairwise.conditions), alpha=0.05)
    assert list(table["wins"]) == [6, 15, 12, 14, 12, 9, 12, 4, 11, 11]
    assert list(table["ties"]) == [7, 2, 5, 3, 5, 7, 4, 8, 4, 4]
    assert list(table["losses"]) == [5, 1, 1, 1, 1, 2, 2, 6, 3, 3]
    assert (table["n"] == 18).all() and (table["n_a_left"] == 9).all()  # 9 participants x 2, sides balanced
    # R: binom.test(wins, wins + losses)$p.value; p.adjust(p, "holm")
    r_p = [1, 0.000518798828125, 0.00341796875, 0.0009765625, 0.00341796875, 0.0654296875, 0.012939453125,
           0.75390625, 0.057373046875, 0.057373046875]  # fmt: skip
    np.testing.assert_allclose(table["p"], r_p, rtol=1e-9)
    r_holm = [1, 0.00518798828125, 0.02734375, 0.0087890625, 0.02734375, 0.286865234375, 0.07763671875, 1,
              0.286865234375, 0.286865234375]  # fmt: skip
    np.testing.assert_allclose(table["p_holm"], r_holm, rtol=1e-9)
    # R: prop.test(wins, n, correct = FALSE)$conf.int (the Wilson score interval)
    np.testing.assert_allclose(table["win_ci_low"].iloc[:3], [0.162787747508, 0.607779618961, 0.437494672959])
    np.testing.assert_allclose(
        table["win_ci_high"].iloc[:3], [0.562505327041, 0.941634231941, 0.837212252492]
    )
    pref = oriented(pairwise.data)
    first = pref[(pref["first"] == 0) & (pref["second"] == 1)]["preference"]
    assert table["mean_preference"].iloc[0] == pytest.approx(first.mean())


def test_win_rate_matrix_is_complementary(pairwise):
    rate = win_rate_matrix(pairwise.data, conditions=list(pairwise.conditions))
    off = ~np.eye(5, dtype=bool)
    np.testing.assert_allclose((rate + rate.T)[off], 1.0)
    assert np.isnan(np.diag(rate)).all()


def test_bradley_terry_without_ties_matches_bradleyterry2(forced):
    _, per = participant_counts(forced.data, 5)
    fit = fit_strengths(per.sum(axis=0))
    assert fit.nu == 0 and fit.converged
    # R: BTabilities(BTm(cbind(w1, w2), p1, p2, data = counts, refcat = "N"))[, "ability"]
    r_ability = [0, -1.8300071581, -2.72043002767, -2.12769166351, -3.08932567348]
    np.testing.assert_allclose(fit.theta - fit.theta[0], r_ability, atol=1e-6)


def test_davidson_fit_solves_davidsons_likelihood_equations(pairwise):
    # Davidson (1970): at the MLE, for every i, 2 W_i + T_i = sum_j n_ij (2 pi_i + nu sqrt(pi_i pi_j)) / D_ij,
    # and the ties T = sum_{i<j} n_ij nu sqrt(pi_i pi_j) / D_ij, with D_ij = pi_i + pi_j + nu sqrt(pi_i pi_j)
    counts = outcome_counts(oriented(pairwise.data), 5)
    fit = fit_strengths(counts)
    assert fit.converged and fit.nu > 0
    pi = np.exp(fit.theta)
    root = np.sqrt(np.outer(pi, pi))
    d = pi[:, None] + pi[None, :] + fit.nu * root
    n = counts.sum(axis=2).astype(float)
    np.fill_diagonal(n, 0)
    wins, ties = counts[:, :, 0].sum(axis=1), counts[:, :, 1].sum(axis=1)
    np.testing.assert_allclose(
        2 * wins + ties, (n * (2 * pi[:, None] + fit.nu * root) / d).sum(axis=1), rtol=1e-8
    )
    assert ties.sum() / 2 == pytest.approx((n * fit.nu * root / d).sum() / 2, rel=1e-8)
    # and its log-likelihood is the one written out by hand
    i, j = np.triu_indices(5, k=1)
    w, t, lose = counts[i, j, 0], counts[i, j, 1], counts[i, j, 2]
    by_hand = (w * np.log(pi[i] / d[i, j]) + lose * np.log(pi[j] / d[i, j])
               + t * np.log(fit.nu * root[i, j] / d[i, j])).sum()  # fmt: skip
    assert fit.loglik == pytest.approx(by_hand, rel=1e-10)


def test_bootstrap_intervals_cover_the_estimate_and_are_seeded(pairwise):
    table, model = strengths(pairwise.data, conditions=list(pairwise.conditions), alpha=0.05, n_bootstrap=200)
    assert ((table["ci_low"] <= table["log_strength"]) & (table["log_strength"] <= table["ci_high"])).all()
    assert table["log_strength"].sum() == pytest.approx(0, abs=1e-9) and table[
        "worth"
    ].sum() == pytest.approx(1)
    assert model["model"].startswith("Davidson") and model["nu_ci_low"] < model["nu"] < model["nu_ci_high"]
    again, _ = strengths(pairwise.data, conditions=list(pairwise.conditions), alpha=0.05, n_bootstrap=200)
    pd.testing.assert_frame_equal(table, again)


def test_known_effects_are_found():
    config = SliderConfig(n_participants=40, seed=1)
    r = validate_ratings(simulate_sliders(config), design=config.design())
    table = pairwise_wilcoxon(r.data, conditions=list(r.conditions), alpha=0.01)
    natural = table[(table["a"] == "N")]
    assert natural["significant"].all() and (natural["higher"] == "N").all()
    config = PairwiseConfig(n_participants=40, seed=1)
    p = validate_ratings(simulate_pairwise(config), design=config.design())
    table, _ = strengths(p.data, conditions=list(p.conditions), alpha=0.05, n_bootstrap=50)
    assert list(table.sort_values("log_strength", ascending=False)["condition"])[:2] == ["N", "SA"]


def _null_counts(simulate, config, test, seeds: range) -> tuple[int, int, int]:
    rejected = any_significant = tests = 0
    for seed in seeds:
        c = replace(config, seed=seed)
        r = validate_ratings(simulate(c), design=c.design())
        table = test(r.data, conditions=list(r.conditions), alpha=0.05)
        rejected += int((table["p"] < 0.05).sum())
        any_significant += int(table["significant"].any())
        tests += len(table)
    return rejected, any_significant, tests


def test_no_effect_sliders_reject_at_the_nominal_rate():
    # the same-page test treats a participant's pages as independent: true without participant x condition
    # effects (slope_sd = 0); with slope_sd = 5 it rejects about 17 % at .05 (docs/analysis.md)
    config = SliderConfig(n_participants=30, conditions=("A", "B", "C", "D"), means=(50.0,) * 4,
                          reference_conditions=(), slope_sd=0.0)  # fmt: skip
    rejected, any_significant, tests = _null_counts(simulate_sliders, config, pairwise_wilcoxon, range(100))
    assert tests == 600
    assert 12 <= rejected <= 48  # binomial(600, .05): P(X < 12) and P(X > 48) both < .001
    assert any_significant <= 12  # Holm keeps the familywise rate: binomial(100, .05), P(X > 12) < .002


def test_no_effect_pairwise_rejects_at_the_nominal_rate():
    config = PairwiseConfig(
        n_participants=30, strengths=(0.0,) * 5, participant_sd=0.0, reference_conditions=()
    )
    rejected, any_significant, tests = _null_counts(
        simulate_pairwise, config, pairwise_preference, range(100)
    )
    assert tests == 1000
    assert (
        rejected <= 70
    )  # the sign test is discrete, so at most nominal: binomial(1000, .05), P(X > 70) < .002
    assert any_significant <= 12


def test_beta_model_orders_the_conditions_like_their_means():
    config = SliderConfig(n_participants=12, n_pages=4, conditions=("A", "B", "C"), means=(70.0, 50.0, 30.0),
                          reference_conditions=(), seed=2)  # fmt: skip
    r = validate_ratings(simulate_sliders(config), design=config.design())
    result = beta_model(r.data, scale=r.scale, conditions=list(r.conditions))
    assert result.status == "fitted" and result.test["df"] == 2 and result.test["p"] < 0.001
    assert list(result.table["condition"]) == ["B", "C"] and (result.table["vs"] == "A").all()
    b, c = result.table["log_odds"]
    assert c < b < 0  # means 70 > 50 > 30
    skipped = beta_model(r.data, scale=r.scale, conditions=list(r.conditions), maxiter=1)
    assert skipped.status == "skipped" and skipped.table is None
