"""The slider (HEMVIP, GENEA) study's statistics for one question: GENEA's published procedure.

Medians with order-statistic CIs, means with t CIs, Wilcoxon signed-rank tests on same-page pairs with
Holm over all pairs, and the labelled repeated-measures alternative; analysis.sliders_report assembles them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis.ordinal import ModelResult
from analysis.stats.core import StatsError, holm, pairs_of, participant_means
from analysis.stats.within import pairwise_t, rm_anova

PAGE = ("participant_id", "trial_index")


def median_ci(sorted_values: np.ndarray, alpha: float) -> tuple[float, float]:
    """GENEA's (1 - alpha) CI of the median from order statistics: [x(n - k), x(k)], 1-based.

    k is the binomial(n, 1/2) quantile at 1 - alpha / 2 (scipy's binom.ppf, R's qbinom). NaN when the
    ratings are too few for the level (n - k < 1).
    """
    n = len(sorted_values)
    k = int(sps.binom.ppf(1 - alpha / 2, n, 0.5))
    if n - k < 1:
        return float("nan"), float("nan")
    return float(sorted_values[n - k - 1]), float(sorted_values[k - 1])


def condition_summary(
    long: pd.DataFrame, *, conditions: list[str], alpha: float, question: str = ""
) -> pd.DataFrame:
    """Per condition over all its ratings of one question: n, median and its CI, mean and its t CI
    half-width, sd. `long`'s condition codes index `conditions`.

    Returns columns condition, n, median, median_ci_low, median_ci_high, mean, mean_ci_half, sd, in the
    order of `conditions`; a condition without ratings is an error (naming `question`).
    """
    codes = long["condition"].cat.codes.to_numpy()
    y = long["rating"].to_numpy(dtype=float)
    rows = []
    for i, condition in enumerate(conditions):
        values = np.sort(y[codes == i])
        n = len(values)
        if n == 0:
            on = f" on question {question}" if question else ""
            raise StatsError(f"condition {condition} has no ratings{on}")
        low, high = median_ci(values, alpha)
        sd = float(values.std(ddof=1)) if n > 1 else float("nan")
        half = float(sps.t.ppf(1 - alpha / 2, n - 1) * sd / np.sqrt(n)) if n > 1 else float("nan")
        rows.append(
            {
                "condition": condition,
                "n": n,
                "median": float(np.median(values)),
                "median_ci_low": low,
                "median_ci_high": high,
                "mean": float(values.mean()),
                "mean_ci_half": half,
                "sd": sd,
            }
        )
    return pd.DataFrame(rows)


def page_matrix(long: pd.DataFrame, *, conditions: list[str]) -> np.ndarray:
    """(pages, conditions) ratings of one question, NaN where the page did not show the condition."""
    pages = long.groupby(list(PAGE), observed=True, sort=False).ngroup().to_numpy()
    matrix = np.full((int(pages.max()) + 1, len(conditions)), np.nan)
    matrix[pages, long["condition"].cat.codes.to_numpy()] = long["rating"].to_numpy(dtype=float)
    return matrix


def pairwise_wilcoxon(long: pd.DataFrame, *, conditions: list[str], alpha: float) -> pd.DataFrame:
    """Wilcoxon signed-rank test of every pair on the ratings the same participant gave on the same page.

    Pages where both conditions appear give the pairs (n_pairs); zero differences are dropped
    (n_nonzero), and p is the tie-corrected normal approximation without continuity correction (R:
    wilcox.test(a, b, paired = TRUE, exact = FALSE, correct = FALSE)). W is the sum of the ranks of the
    positive differences a - b (R's V), z its standard score, r = z / sqrt(n_nonzero); higher names the
    condition rated higher (W above its expectation). Holm over all pairs (p_holm, R's p.adjust "holm");
    significant is p_holm < alpha. A pair that never shares a page has n_pairs 0 and p NaN.
    """
    ratings = page_matrix(long, conditions=conditions)
    rows = []
    for a, b in pairs_of(conditions):
        both = ~np.isnan(ratings[:, a]) & ~np.isnan(ratings[:, b])
        d = ratings[both, a] - ratings[both, b]
        d = d[d != 0]
        row = {"a": conditions[a], "b": conditions[b], "n_pairs": int(both.sum()), "n_nonzero": len(d)}
        if len(d) == 0:
            rows.append(row | {"W": np.nan, "z": np.nan, "r": np.nan, "p": np.nan, "higher": None})
            continue
        res = sps.wilcoxon(d, zero_method="wilcox", correction=False, method="approx")
        ranks = sps.rankdata(np.abs(d))
        w_plus = float(ranks[d > 0].sum())
        expected = len(d) * (len(d) + 1) / 4
        z = float(np.copysign(abs(res.zstatistic), w_plus - expected)) if w_plus != expected else 0.0
        higher = conditions[a] if w_plus > expected else conditions[b] if w_plus < expected else None
        rows.append(
            row | {"W": w_plus, "z": z, "r": z / np.sqrt(len(d)), "p": float(res.pvalue), "higher": higher}
        )
    table = pd.DataFrame(rows)
    table["p_holm"] = holm(table["p"].to_numpy(dtype=float))
    table["significant"] = table["p_holm"] < alpha
    return table[["a", "b", "n_pairs", "n_nonzero", "W", "z", "r", "p", "p_holm", "significant", "higher"]]


def rm_alternative(long: pd.DataFrame, *, engine: str = "numpy") -> tuple[pd.DataFrame, pd.DataFrame] | str:
    """The repeated-measures ANOVA and paired t-tests (Bonferroni) on participant means, or why not.

    Only where every participant rated every condition (pages with all K conditions); with a balanced
    incomplete design some participant lacks a condition and the reason is returned instead.
    """
    try:
        means = participant_means(long)
        return rm_anova(long, engine=engine, means=means), pairwise_t(long, engine=engine, means=means)
    except StatsError as exc:
        return str(exc)


def ranking(summary: pd.DataFrame, references: tuple[str, ...]) -> list[str]:
    """The conditions other than the references, by median then mean, highest first."""
    systems = summary[~summary["condition"].isin(references)]
    ordered = systems.sort_values(["median", "mean"], ascending=False, kind="stable")
    return list(ordered["condition"])


@dataclass(frozen=True)
class SliderQuestion:
    """One question's tables; rm is (anova, pairwise t) or the reason it was not computed."""

    question: str
    conditions: tuple[str, ...]  # those the groups asking it showed, in analysis order
    summary: pd.DataFrame  # per condition: n, median and CI, mean and CI half-width, sd, reference
    wilcoxon: pd.DataFrame  # per pair: n_pairs, n_nonzero, W, z, r, p, p_holm, significant, higher
    ranking: list[str]
    rm: tuple[pd.DataFrame, pd.DataFrame] | str
    model: ModelResult | None

    def tables(self) -> dict[str, pd.DataFrame]:
        out = {"conditions": self.summary, "pairwise_wilcoxon": self.wilcoxon}
        if not isinstance(self.rm, str):
            out["rm_anova"], out["rm_pairwise_t"] = self.rm
        if self.model is not None and self.model.table is not None:
            out["beta_model"] = self.model.table
        return out
