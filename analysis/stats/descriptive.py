"""Descriptive statistics per condition of one question: over participant means or over all ratings.

Part of analysis.stats; the within-subject CI here is what the side-by-side figure draws.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pandas as pd

from analysis.stats.core import StatsError, group_summary, means_of, t_interval, wide_matrix


def within_subject_ci(wide: pd.DataFrame) -> pd.DataFrame:
    """Cousineau-Morey within-subject 95 % CI of each condition mean (Morey 2008).

    Each participant's means are centred on the grand mean (removing between-participant level), and the
    standard error is inflated by sqrt(k / (k - 1)). Returns columns condition, mean, ws_se, ws_ci_low,
    ws_ci_high.
    """
    y = wide_matrix(wide)
    n, k = y.shape
    normed = y - y.mean(axis=1, keepdims=True) + y.mean()  # (n, k)
    se = normed.std(axis=0, ddof=1) / np.sqrt(n) * np.sqrt(k / (k - 1))
    mean = y.mean(axis=0)
    low, high = t_interval(mean, se, n - 1)
    return pd.DataFrame(
        {"condition": list(wide.columns), "mean": mean, "ws_se": se, "ws_ci_low": low, "ws_ci_high": high}
    )


def descriptives(
    long: pd.DataFrame,
    *,
    unit: Literal["participant", "rating"] = "participant",
    dv: str = "rating",
    within: str = "condition",
    subject: str = "participant_id",
    means: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Descriptive statistics per condition of one question.

    unit="participant" (the repeated-measures view): computed over the participant means, so n is the
    number of participants, and the Cousineau-Morey within-subject CI is added (ws_ci_low, ws_ci_high).
    unit="rating" (the paper's view): computed over all ratings, n is the number of ratings.
    Returns columns condition, n, mean, sd, se, ci_low, ci_high (t-based 95 % CI), median
    [, ws_ci_low, ws_ci_high]. means: participant_means(long), if already computed.
    """
    if unit == "participant":
        wide = means_of(long, means, dv, within, subject)
        summary = wide.agg(["count", "mean", "var", "median"]).T
    elif unit == "rating":
        summary = group_summary(long, dv, within)
    else:
        raise StatsError(f"unit must be 'participant' or 'rating', got {unit!r}")
    n = summary["count"].to_numpy(dtype=int)
    mean = summary["mean"].to_numpy(dtype=float)
    sd = np.sqrt(summary["var"].to_numpy(dtype=float))
    se = sd / np.sqrt(n)
    low, high = t_interval(mean, se, n - 1)
    table = pd.DataFrame(
        {
            "condition": list(summary.index),
            "n": n,
            "mean": mean,
            "sd": sd,
            "se": se,
            "ci_low": low,
            "ci_high": high,
            "median": summary["median"].to_numpy(dtype=float),
        }
    )
    if unit == "participant":
        ws = within_subject_ci(wide)
        table["ws_ci_low"] = ws["ws_ci_low"].to_numpy()
        table["ws_ci_high"] = ws["ws_ci_high"].to_numpy()
    return table
