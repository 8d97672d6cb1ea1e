"""Rank-based checks on the participant x condition means of one question: Friedman and Wilcoxon.

Part of analysis.stats; the robustness check beside the repeated-measures ANOVA and paired t-tests.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis.stats.core import StatsError, bonferroni, means_of, pairs_of, wide_matrix


def friedman(
    long: pd.DataFrame,
    *,
    dv: str = "rating",
    within: str = "condition",
    subject: str = "participant_id",
    means: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Friedman test on the participant means (ties within a participant get average ranks, tie-corrected).

    Returns one row: chi2, df, p, kendall_w (chi2 / (n (k - 1))), n, k.
    """
    y = wide_matrix(means_of(long, means, dv, within, subject))
    n, k = y.shape
    ranks = sps.rankdata(y, axis=1)  # (n, k)
    rank_sums = ranks.sum(axis=0)
    chi2 = 12.0 / (n * k * (k + 1)) * (rank_sums**2).sum() - 3.0 * n * (k + 1)
    # each member of a tie group of size t counts t: summing t^2 - 1 over members gives sum(t^3 - t)
    tie_size = (y[:, :, None] == y[:, None, :]).sum(axis=2)  # (n, k)
    correction = 1.0 - (tie_size**2 - 1).sum() / (n * k * (k**2 - 1))
    if correction <= 0:
        raise StatsError("cannot test: every participant rates all conditions the same")
    chi2 /= correction
    return pd.DataFrame(
        [
            {
                "chi2": chi2,
                "df": k - 1,
                "p": float(sps.chi2.sf(chi2, k - 1)),
                "kendall_w": chi2 / (n * (k - 1)),
                "n": n,
                "k": k,
            }
        ]
    )


def wilcoxon(
    long: pd.DataFrame,
    *,
    dv: str = "rating",
    within: str = "condition",
    subject: str = "participant_id",
    means: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Wilcoxon signed-rank tests between all pairs of conditions on the participant means, Bonferroni.

    Zero differences are dropped (zero_method="wilcox", as R does). The p value is exact when fewer than 51
    non-zero differences remain and none are tied, otherwise the tie-corrected normal approximation without
    continuity correction. rbc is the matched-pairs rank-biserial correlation, (W+ - W-) / (W+ + W-).
    Returns columns a, b, n_nonzero, W (the smaller of W+ and W-), p, p_bonf, rbc, method.
    """
    wide = means_of(long, means, dv, within, subject)
    y = wide_matrix(wide)
    order = list(wide.columns)
    pairs = pairs_of(order)
    rows = []
    for a, b in pairs:
        d = y[:, a] - y[:, b]
        d = d[d != 0]
        if len(d) == 0:
            raise StatsError(f"cannot test {order[a]} - {order[b]}: every participant has a zero difference")
        ranks = sps.rankdata(np.abs(d))
        w_plus, w_minus = ranks[d > 0].sum(), ranks[d < 0].sum()
        method = "exact" if len(d) <= 50 and len(np.unique(np.abs(d))) == len(d) else "approx"
        res = sps.wilcoxon(d, zero_method="wilcox", correction=False, method=method)
        rows.append(
            {
                "a": order[a],
                "b": order[b],
                "n_nonzero": len(d),
                "W": float(min(w_plus, w_minus)),
                "p": float(res.pvalue),
                "rbc": (w_plus - w_minus) / (w_plus + w_minus),
                "method": method,
            }
        )
    table = pd.DataFrame(rows)
    table.insert(5, "p_bonf", bonferroni(table["p"].to_numpy(), len(pairs)))
    return table
