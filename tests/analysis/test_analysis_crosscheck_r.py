"""analysis/ against an independent implementation: R (afex, stats, ordinal) on simulated exports.

The constants were printed by `Rscript tests/analysis/crosscheck.R ratings.csv [ordinal]` (R 4.2.2,
afex 1.2-1, ordinal 2022.11-16) on the CSV that each fixture writes; rerun it if the simulator changes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import stats
from analysis.ordinal import ordinal_model
from analysis.ratings import read_ratings
from analysis.simulation.side_by_side import SimulationConfig, simulate_study


def _fingerprint(path: Path) -> tuple[int, int]:
    d = pd.read_csv(path)
    return int(d["rating"].sum()), int((d["rating"] * d.index).sum() % 100003)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    path = tmp_path_factory.mktemp("crosscheck") / "ratings.csv"
    simulate_study(SimulationConfig(seed=7, n_excluded=1)).to_csv(path, index=False)
    assert _fingerprint(path) == (10135, 9055), "the simulator's output changed: rerun crosscheck.R"
    return read_ratings(path)


# R: Rscript tests/analysis/crosscheck.R ratings.csv  (seed 7, 20 participants, 1 excluded)
# rm: summary(aov_ez(...)$Anova, multivariate = FALSE) on aggregate(rating ~ participant_id + condition,
# mean); ges: aov_ez(..., anova_table = list(es = "ges")); pairs: t.test(paired = TRUE) and
# wilcox.test(paired = TRUE, exact = FALSE, correct = FALSE); friedman.test(wide);
# all_ratings: summary(aov(rating ~ condition)) on all ratings; paper: summary(aov(rating ~ condition, m)) and
# pairwise.t.test(m$rating, m$condition, p.adjust.method = "bonferroni") on the means m
R_RESULTS = {
    "Q1": {
        "rm": {"F": 41.2012085733, "p": 4.93122457737e-10, "ng2": 0.308335099843, "mauchly_W": 0.752896326996,
               "mauchly_p": 0.089587829902, "eps_gg": 0.801857954272, "p_gg": 1.85583608025e-08},
        "t": [12.348037761, 2.57768649004, -5.58833198385],
        "p": [3.18056290373e-10, 0.0189675868823, 2.64691015779e-05],
        "wilcoxon_p": [0.000131214086857, 0.0362719704896, 0.00023025362281],
        "friedman": (28.2105263158, 7.48448710939e-07),
        "all_ratings": (46.5113201854, 852),
        "paper": (12.0362442765, 54, 4.75537645183e-05),
        "paper_p_bonf": [3.6079514208e-05, 0.331332438699, 0.00693781054048],
    },
    "Q3": {
        "rm": {"F": 48.4295129534, "p": 6.20020233657e-11, "ng2": 0.341410687987, "mauchly_W": 0.87530033064,
               "mauchly_p": 0.322355649872, "eps_gg": 0.889126250538, "p_gg": 5.90283650848e-10},
        "t": [8.66265885958, 3.73743641221, -7.24075948999],
        "p": [7.74893964056e-08, 0.00150755518475, 9.83758249793e-07],
        "wilcoxon_p": [0.000131214086857, 0.00318929245709, 0.000130391082319],
        "friedman": (32.4109589041, 9.16325341465e-08),
        "all_ratings": (45.0105383443, 852),
        "paper": (13.9967175408, 54, 1.26647411506e-05),
        "paper_p_bonf": [7.83956345444e-06, 0.130258140436, 0.00724973088729],
    },
}  # fmt: skip


@pytest.mark.parametrize("engine", stats.ENGINES)
@pytest.mark.parametrize("question", sorted(R_RESULTS))
def test_matches_r(study, question, engine):
    ref = R_RESULTS[question]
    rows = study.data[study.data["question"] == question]
    rm = stats.rm_anova(rows, engine=engine).iloc[0]
    for key, value in ref["rm"].items():
        assert rm[key] == pytest.approx(value, rel=1e-6), key
    pairs = stats.pairwise_t(rows, engine=engine)
    np.testing.assert_allclose(pairs["t"], ref["t"], rtol=1e-6)
    np.testing.assert_allclose(pairs["p"], ref["p"], rtol=1e-6)
    # 19 non-zero, tied differences: both use the tie-corrected normal approximation
    np.testing.assert_allclose(stats.wilcoxon(rows)["p"], ref["wilcoxon_p"], rtol=1e-6)
    fr = stats.friedman(rows).iloc[0]
    assert (fr["chi2"], fr["p"]) == pytest.approx(ref["friedman"], rel=1e-6)
    ow = stats.oneway_anova(rows).iloc[0]
    assert (ow["F"], ow["df2"]) == pytest.approx(ref["all_ratings"], rel=1e-6)
    paper = stats.paper_oneway_anova(rows).iloc[0]
    assert (paper["F"], paper["df2"], paper["p"]) == pytest.approx(ref["paper"], rel=1e-6)
    np.testing.assert_allclose(stats.paper_pairwise_t(rows)["p_bonf"], ref["paper_p_bonf"], rtol=1e-6)


def test_ordinal_model_matches_r_clm(tmp_path):
    path = tmp_path / "ratings.csv"
    config = SimulationConfig(seed=3, n_participants=8, n_trials=6, effects=(("Q1", (0.0, -1.0, -0.5)),))
    simulate_study(config).to_csv(path, index=False)
    assert _fingerprint(path) == (554, 38720), "the simulator's output changed: rerun crosscheck.R"
    result = ordinal_model(read_ratings(path).data)
    assert result.status == "fitted"
    # R: clm(factor(rating, ordered = TRUE) ~ condition + factor(participant_id) + factor(utterance_id),
    #        link = "logit"); coef(summary(fit))[c("conditionpredicted", "conditionmismatched"), ]
    np.testing.assert_allclose(result.table["log_odds"], [-1.21708322762, -0.347550358313], rtol=1e-3)
    assert result.table["se"].iloc[0] == pytest.approx(0.377722427974, rel=1e-3)
    assert result.test["df"] == 2 and result.test["p"] < 0.01
