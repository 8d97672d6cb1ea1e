"""Published reference values (../shared/docs/statistics.md) through the functions the report uses."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pingouin as pg
import pytest

from analysis import stats

REL = 1e-3

# datarium::selfesteem (R), wide, exact doubles
T1 = [
    4.0050268255769135,
    2.5581236595677868,
    3.244241119942487,
    3.419538124129411,
    2.871243047126249,
    2.045868012678934,
    3.525991738275363,
    3.1794248089871493,
    3.5079636349363974,
    3.04379849559788,
]
T2 = [
    5.182286175206738,
    6.912915246459312,
    4.4434335641916345,
    4.711696190187978,
    3.9084286826334047,
    5.340548688606503,
    5.580694975531704,
    4.370233763795454,
    4.3998077525460895,
    4.489375676373931,
]
T3 = [
    7.107831087657872,
    6.308433851943497,
    9.77841039343927,
    8.347123720260006,
    6.457286866019829,
    6.653223617883773,
    6.8401568358726035,
    7.818622877817274,
    8.471228515289551,
    8.58109994437722,
]

# R datasets::PlantGrowth, weight by group
CTRL = [4.17, 5.58, 5.18, 6.11, 4.50, 4.61, 5.17, 4.53, 5.33, 5.14]
TRT1 = [4.81, 4.17, 4.41, 3.59, 5.87, 3.83, 6.03, 4.89, 4.32, 4.69]
TRT2 = [6.31, 5.12, 5.54, 5.50, 5.37, 5.29, 4.92, 6.15, 5.80, 5.26]


@pytest.fixture(scope="module")
def selfesteem() -> pd.DataFrame:
    # ordered categorical keeps t1, t2, t3 (otherwise order of appearance, which is the same here)
    return pd.DataFrame(
        {
            "participant_id": np.tile([f"s{i}" for i in range(10)], 3),
            "condition": pd.Categorical(np.repeat(["t1", "t2", "t3"], 10), ordered=True),
            "rating": T1 + T2 + T3,
        }
    )


@pytest.fixture(scope="module")
def plant_growth() -> pd.DataFrame:
    return pd.DataFrame({"condition": np.repeat(["ctrl", "trt1", "trt2"], 10), "rating": CTRL + TRT1 + TRT2})


@pytest.mark.parametrize("engine", stats.ENGINES)
def test_rm_anova_selfesteem(selfesteem, engine):
    row = stats.rm_anova(selfesteem, engine=engine).iloc[0]
    assert (row["df1"], row["df2"], row["n"], row["k"]) == (2, 18, 10, 3)
    # R: rstatix::anova_test(selfesteem_long, dv = score, wid = id, within = time) (ges); afex::aov_ez
    # pingouin 0.7: pg.rm_anova(dv="score", within="time", subject="id", correction=True, effsize="ng2")
    assert row["F"] == pytest.approx(55.469027, rel=REL)
    assert row["p"] == pytest.approx(2.0138e-08, rel=REL)
    assert row["ng2"] == pytest.approx(0.828595, rel=REL)
    # R: rstatix::anova_test(...)$`Mauchly's Test for Sphericity` and $`Sphericity Corrections` (GGe, p[GG])
    assert row["mauchly_W"] == pytest.approx(0.550853, rel=REL)
    assert row["mauchly_p"] == pytest.approx(0.092076, rel=REL)
    assert row["eps_gg"] == pytest.approx(0.690061, rel=REL)
    assert row["p_gg"] == pytest.approx(2.1614e-06, rel=REL)


@pytest.mark.parametrize("engine", stats.ENGINES)
def test_paired_t_selfesteem(selfesteem, engine):
    table = stats.pairwise_t(selfesteem, engine=engine)
    assert list(zip(table.a, table.b, strict=True)) == [("t1", "t2"), ("t1", "t3"), ("t2", "t3")]
    assert (table["df"] == 9).all()
    # R: rstatix::pairwise_t_test(score ~ time, paired = TRUE, p.adjust.method = "bonferroni")
    np.testing.assert_allclose(table["t"], [-4.967618, -13.228148, -4.867816], rtol=REL)
    np.testing.assert_allclose(table["p"], [7.7242e-04, 3.3438e-07, 8.8619e-04], rtol=REL)
    np.testing.assert_allclose(table["p_bonf"], [2.3173e-03, 1.0031e-06, 2.6586e-03], rtol=REL)
    # R: rstatix::cohens_d(score ~ time, paired = TRUE) (d_z = mean difference / SD of differences)
    np.testing.assert_allclose(table["dz"], [-1.5709, -4.1831, -1.5393], rtol=REL)


def test_friedman_selfesteem(selfesteem):
    row = stats.friedman(selfesteem).iloc[0]
    # R: friedman.test(score ~ time | id); rstatix::friedman_effsize (Kendall's W)
    assert row["chi2"] == pytest.approx(18.2, rel=REL)
    assert row["df"] == 2
    assert row["p"] == pytest.approx(1.1167e-04, rel=REL)
    assert row["kendall_w"] == pytest.approx(0.91, rel=REL)


def test_oneway_anova_plant_growth(plant_growth):
    row = stats.oneway_anova(plant_growth).iloc[0]
    assert (row["df1"], row["df2"], row["n"]) == (2, 27, 30)
    # R: summary(aov(weight ~ group, data = PlantGrowth)); rstatix::anova_test(weight ~ group) (eta^2)
    assert row["F"] == pytest.approx(4.846088, rel=REL)
    assert row["p"] == pytest.approx(0.015910, rel=REL)
    assert row["eta2"] == pytest.approx(0.264148, rel=REL)
    assert "between-subjects" in row["design"]


def test_pairwise_between_plant_growth(plant_growth):
    pooled = stats.pairwise_between(plant_growth)
    # R: pairwise.t.test(PlantGrowth$weight, PlantGrowth$group, p.adjust.method = "bonferroni")
    np.testing.assert_allclose(pooled["p_bonf"], [0.5832, 0.2630, 0.01338], rtol=REL)
    assert (pooled["df"] == 27).all()


@pytest.fixture(scope="module")
def plant_growth_as_means() -> pd.DataFrame:
    """Ratings whose participant x condition means are PlantGrowth's weights: plant i is participant i.

    Two ratings per cell, the weight -/+ 0.5, so each mean is the weight itself.
    """
    weights = np.array([CTRL, TRT1, TRT2]).T  # (10 participants, 3 conditions)
    return pd.DataFrame(
        {
            "participant_id": np.repeat([f"p{i}" for i in range(10)], 6),
            "condition": np.tile(np.repeat(["ctrl", "trt1", "trt2"], 2), 10),
            "rating": (np.repeat(weights, 2, axis=1) + np.tile([-0.5, 0.5], 3)).ravel(),
        }
    )


def test_paper_analysis_is_plant_growths_computation(plant_growth_as_means):
    # the paper's one-way ANOVA on the means ignores that one participant gave all three: on these means it is
    # R's summary(aov(weight ~ group, data = PlantGrowth)) and
    # pairwise.t.test(PlantGrowth$weight, PlantGrowth$group, p.adjust.method = "bonferroni")
    row = stats.paper_oneway_anova(plant_growth_as_means).iloc[0]
    assert (row["df1"], row["df2"], row["n"]) == (2, 27, 10)
    assert row["F"] == pytest.approx(4.846088, rel=REL)
    assert row["p"] == pytest.approx(0.015910, rel=REL)
    assert row["eta2"] == pytest.approx(0.264148, rel=REL)
    pairs = stats.paper_pairwise_t(plant_growth_as_means)
    assert list(pairs.columns) == ["a", "b", "t", "df", "p", "p_bonf"]
    assert list(zip(pairs.a, pairs.b, strict=True)) == [("ctrl", "trt1"), ("ctrl", "trt2"), ("trt1", "trt2")]
    np.testing.assert_allclose(pairs["p_bonf"], [0.5832, 0.2630, 0.01338], rtol=REL)
    assert (pairs["df"] == 27).all()


def test_pingouin_columns_we_rely_on(selfesteem):
    """pingouin 0.6 renamed its columns (p-unc -> p_unc, ...): pin the names analysis.stats reads."""
    long = selfesteem.rename(columns={"participant_id": "subject", "rating": "mean"})
    rm = pg.rm_anova(
        data=long, dv="mean", within="condition", subject="subject", correction=True, effsize="ng2"
    )
    assert {"F", "ddof1", "ddof2", "p_unc", "p_GG_corr", "ng2", "eps", "W_spher", "p_spher"} <= set(
        rm.columns
    )
    # without correction=True the GG columns vanish when Mauchly is not significant (as here, p = .09)
    plain = pg.rm_anova(data=long, dv="mean", within="condition", subject="subject", effsize="ng2")
    assert "p_GG_corr" not in plain.columns
    pw = pg.pairwise_tests(data=long, dv="mean", within="condition", subject="subject")
    assert {"A", "B", "T", "dof", "p_unc"} <= set(pw.columns)


@pytest.mark.parametrize("engine", stats.ENGINES)
def test_pairs_follow_the_condition_order_not_the_alphabet(selfesteem, engine):
    names = {"t1": "original", "t2": "predicted", "t3": "mismatched"}  # alphabetically m < o < p
    renamed = selfesteem.assign(condition=selfesteem["condition"].astype(str).map(names))
    table = stats.pairwise_t(renamed, engine=engine)
    assert list(zip(table.a, table.b, strict=True)) == [
        ("original", "predicted"),
        ("original", "mismatched"),
        ("predicted", "mismatched"),
    ]
    # R: rstatix::pairwise_t_test(score ~ time, paired = TRUE) t1-t2, t1-t3, t2-t3 (signs kept)
    np.testing.assert_allclose(table["t"], [-4.967618, -13.228148, -4.867816], rtol=REL)
