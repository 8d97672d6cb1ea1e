"""What every test of one question's long ratings shares: condition order, codes, participant means, pairs.

The other modules of analysis.stats (descriptive, within, between, nonparametric) build on these.
"""

from __future__ import annotations

from itertools import combinations
from typing import Literal

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis.errors import AnalysisError

DEFAULT_CONDITION_ORDER = ("original", "predicted", "mismatched")
CI_LEVEL = 0.95
Engine = Literal["pingouin", "numpy"]
ENGINES = ("pingouin", "numpy")


class StatsError(AnalysisError):
    """The data cannot be analysed as asked (missing cells, one condition, zero variance)."""


def codes_of(values: pd.Series) -> tuple[np.ndarray, list[str]]:
    """Integer codes (-1 for missing) and the label of each code; categoricals need no hashing."""
    if isinstance(values.dtype, pd.CategoricalDtype):
        return values.cat.codes.to_numpy(), [str(c) for c in values.cat.categories]
    codes, uniques = pd.factorize(values)
    return codes, [str(u) for u in uniques]


def present_labels(values: pd.Series) -> list[str]:
    """The distinct labels in `values`, in code order (order of appearance unless categorical)."""
    codes, labels = codes_of(values)
    used = np.bincount(codes[codes >= 0], minlength=len(labels)) > 0
    return [label for label, u in zip(labels, used, strict=True) if u]


def order_conditions(values: pd.Series) -> list[str]:
    """The analysis order of the conditions in `values`.

    An ordered categorical keeps its own order (categories present in the data only); otherwise
    original, predicted, mismatched come first, then any other condition in order of appearance.
    """
    if isinstance(values.dtype, pd.CategoricalDtype) and values.dtype.ordered:
        return present_labels(values)
    seen = [str(c) for c in pd.unique(values.dropna())]
    known = [c for c in DEFAULT_CONDITION_ORDER if c in seen]
    return known + [c for c in seen if c not in DEFAULT_CONDITION_ORDER]


def require_columns(long: pd.DataFrame, columns: tuple[str, ...]) -> None:
    missing = [c for c in columns if c not in long.columns]
    if missing:
        raise StatsError(f"missing columns {', '.join(missing)} (have {', '.join(map(str, long.columns))})")


def _check_one_question(long: pd.DataFrame) -> None:
    if "question" in long.columns:
        questions = present_labels(long["question"])
        if len(questions) > 1:
            raise StatsError(
                f"the rows hold {len(questions)} questions ({', '.join(questions[:5])}); "
                "pass one question's rows (e.g. long[long.question == 'Q1'])"
            )


def condition_codes(long: pd.DataFrame, dv: str, within: str) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Codes into the analysis order of the conditions, that order, and the dv as floats."""
    require_columns(long, (dv, within))
    _check_one_question(long)
    order = order_conditions(long[within])
    if len(order) < 2:
        raise StatsError(f"need at least 2 conditions to compare, found {len(order)} ({', '.join(order)})")
    codes, labels = codes_of(long[within])
    remap = np.array([order.index(label) if label in order else -1 for label in labels] + [-1])
    y = long[dv].to_numpy(dtype=float)
    if np.isnan(y).any() or (codes < 0).any():
        row = int(np.flatnonzero(np.isnan(y) | (codes < 0))[0])
        raise StatsError(f"row {row} has no {dv} or no {within}; drop or fill missing values first")
    return remap[codes], order, y


def participant_means(
    long: pd.DataFrame, *, dv: str = "rating", within: str = "condition", subject: str = "participant_id"
) -> pd.DataFrame:
    """Mean rating of each participant in each condition of one question.

    Returns a wide DataFrame: index `subject`, one column per condition in analysis order
    (see order_conditions), values the participant's mean `dv`. Every participant must have every
    condition: a missing cell raises StatsError naming the participants.
    """
    require_columns(long, (subject,))
    cond, order, y = condition_codes(long, dv, within)
    subj, people = codes_of(long[subject])
    if (subj < 0).any():
        raise StatsError(f"row {int(np.flatnonzero(subj < 0)[0])} has no {subject}")
    k = len(order)
    cell = subj.astype(np.int64) * k + cond  # (rows,) one code per participant x condition
    counts = np.bincount(cell, minlength=len(people) * k).reshape(-1, k)  # (participants, k)
    sums = np.bincount(cell, weights=y, minlength=len(people) * k).reshape(-1, k)
    seen = counts.sum(axis=1) > 0  # unused categories of a categorical subject column are not participants
    counts, sums = counts[seen], sums[seen]
    names = [p for p, s in zip(people, seen, strict=True) if s]
    holes = counts == 0
    if holes.any():
        rows = holes.any(axis=1)
        first = int(np.flatnonzero(rows)[0])
        lacking = [c for c, h in zip(order, holes[first], strict=True) if h]
        raise StatsError(
            f"{int(rows.sum())} of {len(names)} participants lack a condition, e.g. participant "
            f"{names[first]} has no {', '.join(lacking)} rating; a repeated-measures analysis needs every "
            "participant in every condition"
        )
    return pd.DataFrame(
        sums / counts, index=pd.Index(names, name=subject), columns=pd.Index(order, name=within)
    )


def means_of(
    long: pd.DataFrame, means: pd.DataFrame | None, dv: str, within: str, subject: str
) -> pd.DataFrame:
    """The participant means, computed unless the caller already has them (analysis.results does)."""
    return participant_means(long, dv=dv, within=within, subject=subject) if means is None else means


def means_long(wide: pd.DataFrame) -> pd.DataFrame:
    """participant_means' wide table back to long rows: subject, condition (ordered), mean."""
    order = list(wide.columns)
    long = wide.reset_index().melt(id_vars=wide.index.name, var_name="condition", value_name="mean")
    long["condition"] = pd.Categorical(long["condition"], categories=order, ordered=True)
    return long.rename(columns={wide.index.name: "subject"})


def group_summary(long: pd.DataFrame, dv: str, within: str) -> pd.DataFrame:
    """count, mean, var, median of `dv` per condition over all rows, index the analysis order."""
    cond, order, y = condition_codes(long, dv, within)
    k = len(order)
    count = np.bincount(cond, minlength=k)
    mean = np.bincount(cond, weights=y, minlength=k) / count
    var = np.bincount(cond, weights=(y - mean[cond]) ** 2, minlength=k) / (count - 1)
    by_condition = np.split(y[np.argsort(cond, kind="stable")], np.cumsum(count)[:-1])
    median = [float(np.median(part)) for part in by_condition]
    return pd.DataFrame({"count": count, "mean": mean, "var": var, "median": median}, index=order)


def wide_matrix(wide: pd.DataFrame) -> np.ndarray:
    """The (participants, conditions) matrix of a wide table; at least 2 participants."""
    y = wide.to_numpy(dtype=float)  # (n participants, k conditions)
    if y.shape[0] < 2:
        raise StatsError(f"need at least 2 participants, found {y.shape[0]}")
    return y


def t_interval(
    mean: np.ndarray, se: np.ndarray, df: np.ndarray | float, *, level: float = CI_LEVEL
) -> tuple[np.ndarray, np.ndarray]:
    """The t-based interval mean -/+ t(1/2 + level/2, df) * se."""
    half = sps.t.ppf(0.5 + level / 2, df) * se
    return mean - half, mean + half


def pairs_of(conditions: list[str]) -> list[tuple[int, int]]:
    """All k (k - 1) / 2 pairs of condition indices in analysis order, a before b."""
    return list(combinations(range(len(conditions)), 2))


def bonferroni(p: np.ndarray, m: int) -> np.ndarray:
    """Bonferroni-adjusted p values for m tests (R: p.adjust(p, "bonferroni"))."""
    return np.minimum(p * m, 1.0)


def holm(p: np.ndarray) -> np.ndarray:
    """Holm's step-down adjusted p values over all of `p` (R: p.adjust(p, "holm")); NaN stays NaN."""
    p = np.asarray(p, dtype=float)
    out = np.full(p.shape, np.nan)
    finite = np.flatnonzero(np.isfinite(p))
    m = len(finite)
    if m == 0:
        return out
    order = finite[np.argsort(p[finite], kind="stable")]
    stepped = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out[order] = np.minimum(stepped, 1.0)
    return out
