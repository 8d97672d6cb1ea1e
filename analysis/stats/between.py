"""Between-subjects tests: one-way ANOVA and pooled-SD t-tests, every row an independent observation.

Part of analysis.stats. On the participant x condition means they are the paper's analysis (section 6.2);
on all ratings they count one person's ratings as many people and are only a labelled comparison.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis.stats.core import (
    StatsError,
    bonferroni,
    group_summary,
    means_long,
    means_of,
    pairs_of,
    wide_matrix,
)


def oneway_anova(
    long: pd.DataFrame, *, dv: str = "rating", between: str = "condition", design: str | None = None
) -> pd.DataFrame:
    """Between-subjects one-way ANOVA of `dv` on `between`, every row an independent observation.

    design: the label of the row (default: "between-subjects one-way ANOVA on all ratings"; on all
    ratings of a within-subjects study this is not the paper's analysis, see paper_oneway_anova).
    Returns one row: design, F, df1, df2, p, eta2, n.
    """
    summary = group_summary(long, dv, between)
    order = list(summary.index)
    y = long[dv].to_numpy(dtype=float)
    grand = y.mean()
    ss_between = float((summary["count"] * (summary["mean"] - grand) ** 2).sum())
    ss_total = float(((y - grand) ** 2).sum())
    ss_within = ss_total - ss_between
    df1, df2 = len(order) - 1, len(y) - len(order)
    if df2 < 1 or ss_within <= 0:
        raise StatsError(
            f"cannot test: {len(y)} observations in {len(order)} groups leave no within-group variance"
        )
    f = (ss_between / df1) / (ss_within / df2)
    return pd.DataFrame(
        [
            {
                "design": design or "between-subjects one-way ANOVA on all ratings",
                "F": f,
                "df1": df1,
                "df2": df2,
                "p": float(sps.f.sf(f, df1, df2)),
                "eta2": ss_between / ss_total,
                "n": len(y),
            }
        ]
    )


def pairwise_between(long: pd.DataFrame, *, dv: str = "rating", between: str = "condition") -> pd.DataFrame:
    """Bonferroni-corrected t-tests between all pairs of conditions, rows as independent observations.

    One SD pooled over all groups, df = N - k: R's pairwise.t.test default (pool.sd = TRUE).
    Returns columns a, b, mean_diff (a - b), t, df, p, p_bonf.
    """
    summary = group_summary(long, dv, between)
    order = list(summary.index)
    n = summary["count"].to_numpy(dtype=float)
    mean = summary["mean"].to_numpy(dtype=float)
    var = summary["var"].to_numpy(dtype=float)
    pairs = pairs_of(order)
    ia, ib = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    diff = mean[ia] - mean[ib]
    pooled_var = ((n - 1) * var).sum() / (n.sum() - len(order))
    se = np.sqrt(pooled_var * (1 / n[ia] + 1 / n[ib]))
    df = np.full(len(pairs), n.sum() - len(order))
    t = diff / se
    p = 2 * sps.t.sf(np.abs(t), df)
    return pd.DataFrame(
        {
            "a": [order[i] for i in ia],
            "b": [order[i] for i in ib],
            "mean_diff": diff,
            "t": t,
            "df": df,
            "p": p,
            "p_bonf": bonferroni(p, len(pairs)),
        }
    )


def paper_oneway_anova(
    long: pd.DataFrame,
    *,
    dv: str = "rating",
    within: str = "condition",
    subject: str = "participant_id",
    means: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """The paper's analysis (section 6.2): one-way ANOVA on the participant x condition means of one question.

    Every participant contributes one mean per condition and the k n means are taken as independent
    groups, so df = (k - 1, k n - k): F(2, 57) for 20 participants and 3 conditions. Returns one row:
    F, df1, df2, p, eta2 (SS_condition / SS_total of the means), n (participants).
    """
    wide = means_of(long, means, dv, within, subject)
    n = wide_matrix(wide).shape[0]
    row = oneway_anova(means_long(wide), dv="mean", between="condition").iloc[0]
    return pd.DataFrame([{key: row[key] for key in ("F", "df1", "df2", "p", "eta2")} | {"n": n}])


def paper_pairwise_t(
    long: pd.DataFrame,
    *,
    dv: str = "rating",
    within: str = "condition",
    subject: str = "participant_id",
    means: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """The paper's follow-up: Bonferroni-corrected t-tests between all pairs on the same means, pooled SD.

    R: pairwise.t.test(means, condition, p.adjust.method = "bonferroni") (pool.sd = TRUE, df = k n - k).
    Returns columns a, b, t, df, p, p_bonf.
    """
    wide = means_of(long, means, dv, within, subject)
    wide_matrix(wide)  # at least 2 participants, as for the other tests on the means
    table = pairwise_between(means_long(wide), dv="mean", between="condition")
    return table[["a", "b", "t", "df", "p", "p_bonf"]]
