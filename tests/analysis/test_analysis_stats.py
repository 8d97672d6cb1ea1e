"""analysis.stats beyond the reference values: any number of conditions, both engines, bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pingouin as pg
import pytest
from scipy import stats as sps

from analysis import stats
from analysis.ordinal import ordinal_model
from analysis.stats import StatsError


def _long(wide: np.ndarray, conditions: list[str]) -> pd.DataFrame:
    n, k = wide.shape
    return pd.DataFrame(
        {
            "participant_id": np.repeat([f"p{i}" for i in range(n)], k),
            "condition": np.tile(conditions, n),
            "rating": wide.ravel(),
        }
    )


@pytest.fixture
def likert() -> np.ndarray:
    # participant means of 5 trials: ties and small variances, as Likert data give
    rng = np.random.default_rng(11)
    return np.clip(np.rint(rng.normal([4.5, 3.5, 4.0, 5.0], 1.0, (12, 5, 4))), 1, 7).mean(axis=1)  # (12, 4)


@pytest.mark.parametrize("k", [2, 3, 4])
def test_engines_agree_for_any_number_of_conditions(likert, k):
    long = _long(likert[:, :k], ["original", "predicted", "mismatched", "other"][:k])
    a, b = stats.rm_anova(long, engine="numpy"), stats.rm_anova(long, engine="pingouin")
    cols = ["F", "df1", "df2", "p", "eps_gg", "p_gg", "ng2", "mauchly_W"]
    np.testing.assert_allclose(a[cols].to_numpy(float), b[cols].to_numpy(float), rtol=1e-9)
    ta, tb = stats.pairwise_t(long, engine="numpy"), stats.pairwise_t(long, engine="pingouin")
    assert len(ta) == k * (k - 1) // 2
    np.testing.assert_allclose(ta[["t", "p", "p_bonf", "dz"]], tb[["t", "p", "p_bonf", "dz"]], rtol=1e-9)


def test_two_conditions_rm_anova_is_the_squared_paired_t(likert):
    long = _long(likert[:, :2], ["original", "predicted"])
    rm = stats.rm_anova(long, engine="numpy").iloc[0]
    t = stats.pairwise_t(long, engine="numpy").iloc[0]
    assert rm["F"] == pytest.approx(t["t"] ** 2)
    assert rm["p"] == pytest.approx(t["p"])
    assert rm["p_gg"] == pytest.approx(rm["p"])  # nothing to correct with k = 2
    assert (rm["eps_gg"], rm["mauchly_W"]) == (1.0, 1.0)
    assert np.isnan(rm["mauchly_p"])


def test_friedman_matches_scipy_with_ties(likert):
    long = _long(likert[:, :3], ["original", "predicted", "mismatched"])
    ours = stats.friedman(long).iloc[0]
    theirs = sps.friedmanchisquare(*likert[:, :3].T)
    assert ours["chi2"] == pytest.approx(theirs.statistic)
    assert ours["p"] == pytest.approx(theirs.pvalue)
    assert ours["kendall_w"] == pytest.approx(ours["chi2"] / (12 * 2))


def test_wilcoxon_matches_pingouin(likert):
    long = _long(likert[:, :3], ["original", "predicted", "mismatched"])
    ours = stats.wilcoxon(long)
    for row in ours.itertuples():
        x = likert[:, ["original", "predicted", "mismatched"].index(row.a)]
        y = likert[:, ["original", "predicted", "mismatched"].index(row.b)]
        ref = pg.wilcoxon(x, y, correction=False, method="approx" if row.method == "approx" else "exact")
        assert row.p == pytest.approx(float(ref["p_val"].iloc[0]))
        assert row.rbc == pytest.approx(float(ref["RBC"].iloc[0]))
    assert (ours["p_bonf"] == np.minimum(ours["p"] * 3, 1)).all()


def test_descriptives_two_units(likert):
    long = _long(likert[:, :3], ["original", "predicted", "mismatched"])
    long = pd.concat([long, long.assign(rating=long["rating"] + 0.0)], ignore_index=True)  # 2 rows each
    per_person = stats.descriptives(long, unit="participant")
    per_rating = stats.descriptives(long, unit="rating")
    assert list(per_person["n"]) == [12, 12, 12]
    assert list(per_rating["n"]) == [24, 24, 24]
    np.testing.assert_allclose(per_person["mean"], likert[:, :3].mean(axis=0))
    half = per_person["ci_high"] - per_person["mean"]
    np.testing.assert_allclose(half, sps.t.ppf(0.975, 11) * likert[:, :3].std(axis=0, ddof=1) / np.sqrt(12))
    assert {"ws_ci_low", "ws_ci_high"} <= set(per_person.columns)
    assert "ws_ci_low" not in per_rating.columns


def test_within_subject_ci_ignores_participant_level():
    base = np.array([[3.0, 4.0, 5.0], [3.5, 4.0, 5.5], [2.5, 4.5, 5.0]])
    shifted = base + np.array([[0.0], [2.0], [-1.0]])  # same differences, different overall levels
    wide_a = pd.DataFrame(base, columns=["a", "b", "c"])
    wide_b = pd.DataFrame(shifted, columns=["a", "b", "c"])
    wide_a.index.name = wide_b.index.name = "participant_id"
    a, b = stats.within_subject_ci(wide_a), stats.within_subject_ci(wide_b)
    np.testing.assert_allclose(a["ws_se"], b["ws_se"])
    # ... while the between-participant interval grows with the spread of levels
    long_b = wide_b.reset_index().melt(id_vars="participant_id", var_name="condition", value_name="rating")
    plain = stats.descriptives(long_b)
    assert ((plain["ws_ci_high"] - plain["ws_ci_low"]) < (plain["ci_high"] - plain["ci_low"])).all()


def test_condition_order():
    assert stats.order_conditions(pd.Series(["mismatched", "x", "original", "predicted", "a"])) == [
        "original",
        "predicted",
        "mismatched",
        "x",
        "a",
    ]
    ordered = pd.Series(pd.Categorical(["b", "a"], categories=["b", "z", "a"], ordered=True))
    assert stats.order_conditions(ordered) == ["b", "a"]


def test_between_and_within_df_for_the_papers_design():
    rng = np.random.default_rng(2)
    n, trials = 20, 15
    long = pd.DataFrame(
        {
            "participant_id": np.repeat(np.arange(n), trials * 3),
            "condition": np.tile(["original", "predicted", "mismatched"], n * trials),
            "rating": rng.integers(1, 8, n * trials * 3),
        }
    )
    ow, rm = stats.oneway_anova(long).iloc[0], stats.rm_anova(long, engine="numpy").iloc[0]
    assert (ow["df1"], ow["df2"]) == (2, 897)  # every rating counted as a person
    assert (rm["df1"], rm["df2"]) == (2, 38)


def test_missing_cell_is_named(likert):
    long = _long(likert[:, :3], ["original", "predicted", "mismatched"]).drop(index=4)
    with pytest.raises(
        StatsError, match=r"1 of 12 participants lack a condition, e.g. participant p1 has no predicted"
    ):
        stats.rm_anova(long)


def test_several_questions_at_once_is_refused(likert):
    long = _long(likert[:, :3], ["original", "predicted", "mismatched"])
    both = pd.concat([long.assign(question="Q1"), long.assign(question="Q2")])
    with pytest.raises(StatsError, match=r"the rows hold 2 questions \(Q1, Q2\); pass one question's rows"):
        stats.pairwise_t(both)


def test_degenerate_data_is_refused(likert):
    with pytest.raises(StatsError, match=r"need at least 2 conditions to compare, found 1"):
        stats.rm_anova(_long(likert[:, :1], ["original"]))
    with pytest.raises(StatsError, match=r"need at least 2 participants, found 1"):
        stats.pairwise_t(_long(likert[:1, :3], ["original", "predicted", "mismatched"]))
    same = _long(
        np.tile([[4.0, 3.0, 5.0]], (6, 1)) + np.arange(6)[:, None], ["original", "predicted", "mismatched"]
    )
    with pytest.raises(StatsError, match=r"every participant shows exactly the same condition differences"):
        stats.rm_anova(same, engine="numpy")
    with pytest.raises(
        StatsError, match=r"cannot test original - predicted: every participant has the same difference"
    ):
        stats.pairwise_t(same)
    with pytest.raises(StatsError, match=r"engine must be one of pingouin, numpy, got 'r'"):
        stats.rm_anova(_long(likert[:, :3], ["original", "predicted", "mismatched"]), engine="r")


def test_ordinal_model_is_skipped_with_a_reason_not_reported(likert):
    two_levels = _long(np.where(likert[:, :3] > 4, 5.0, 3.0), ["original", "predicted", "mismatched"])
    skipped = ordinal_model(two_levels)
    assert skipped.status == "skipped" and skipped.table is None
    assert skipped.test["reason"] == "only 2 distinct rating values; a cumulative-link model needs at least 3"
    rng = np.random.default_rng(0)
    ratings = _long(rng.integers(1, 8, (10, 3)).astype(float), ["original", "predicted", "mismatched"])
    unfinished = ordinal_model(ratings, maxiter=1)
    assert unfinished.status == "skipped"
    assert "converge" in unfinished.test["reason"] or "ConvergenceWarning" in unfinished.test["reason"]
