"""The study's statistics: long ratings of one question in, tidy DataFrames out.

Sits between analysis.ratings (validated export rows) and analysis.results (every question, every table).
The within-subject functions take means=participant_means(long) to skip recomputing the means.
"""

from __future__ import annotations

from itertools import combinations
from typing import Literal

import numpy as np
import pandas as pd
from scipy import stats as sps

DEFAULT_CONDITION_ORDER = ("original", "predicted", "mismatched")
CI_LEVEL = 0.95
Engine = Literal["pingouin", "numpy"]
ENGINES = ("pingouin", "numpy")


class StatsError(ValueError):
    """The data cannot be analysed as asked (missing cells, one condition, zero variance)."""


def _codes(values: pd.Series) -> tuple[np.ndarray, list[str]]:
    """Integer codes (-1 for missing) and the label of each code; categoricals need no hashing."""
    if isinstance(values.dtype, pd.CategoricalDtype):
        return values.cat.codes.to_numpy(), [str(c) for c in values.cat.categories]
    codes, uniques = pd.factorize(values)
    return codes, [str(u) for u in uniques]


def _present(values: pd.Series) -> list[str]:
    """The distinct labels in `values`, in code order (order of appearance unless categorical)."""
    codes, labels = _codes(values)
    used = np.bincount(codes[codes >= 0], minlength=len(labels)) > 0
    return [label for label, u in zip(labels, used, strict=True) if u]


def order_conditions(values: pd.Series) -> list[str]:
    """The analysis order of the conditions in `values`.

    An ordered categorical keeps its own order (categories present in the data only); otherwise
    original, predicted, mismatched come first, then any other condition in order of appearance.
    """
    if isinstance(values.dtype, pd.CategoricalDtype) and values.dtype.ordered:
        return _present(values)
    seen = [str(c) for c in pd.unique(values.dropna())]
    known = [c for c in DEFAULT_CONDITION_ORDER if c in seen]
    return known + [c for c in seen if c not in DEFAULT_CONDITION_ORDER]


def _check_one_question(long: pd.DataFrame) -> None:
    if "question" in long.columns:
        questions = _present(long["question"])
        if len(questions) > 1:
            raise StatsError(
                f"the rows hold {len(questions)} questions ({', '.join(questions[:5])}); "
                "pass one question's rows (e.g. long[long.question == 'Q1'])"
            )


def _require_columns(long: pd.DataFrame, columns: tuple[str, ...]) -> None:
    missing = [c for c in columns if c not in long.columns]
    if missing:
        raise StatsError(f"missing columns {', '.join(missing)} (have {', '.join(map(str, long.columns))})")


def _condition_codes(long: pd.DataFrame, dv: str, within: str) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Codes into the analysis order of the conditions, that order, and the dv as floats."""
    _require_columns(long, (dv, within))
    _check_one_question(long)
    order = order_conditions(long[within])
    if len(order) < 2:
        raise StatsError(f"need at least 2 conditions to compare, found {len(order)} ({', '.join(order)})")
    codes, labels = _codes(long[within])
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
    _require_columns(long, (subject,))
    cond, order, y = _condition_codes(long, dv, within)
    subj, people = _codes(long[subject])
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
    wide = pd.DataFrame(
        sums / counts, index=pd.Index(names, name=subject), columns=pd.Index(order, name=within)
    )
    return wide


def _means(
    long: pd.DataFrame, means: pd.DataFrame | None, dv: str, within: str, subject: str
) -> pd.DataFrame:
    """The participant means, computed unless the caller already has them (analysis.results does)."""
    return participant_means(long, dv=dv, within=within, subject=subject) if means is None else means


def _group_summary(long: pd.DataFrame, dv: str, within: str) -> pd.DataFrame:
    """count, mean, var, median of `dv` per condition over all rows, index the analysis order."""
    cond, order, y = _condition_codes(long, dv, within)
    k = len(order)
    count = np.bincount(cond, minlength=k)
    mean = np.bincount(cond, weights=y, minlength=k) / count
    var = np.bincount(cond, weights=(y - mean[cond]) ** 2, minlength=k) / (count - 1)
    by_condition = np.split(y[np.argsort(cond, kind="stable")], np.cumsum(count)[:-1])
    median = [float(np.median(part)) for part in by_condition]
    return pd.DataFrame({"count": count, "mean": mean, "var": var, "median": median}, index=order)


def _wide_matrix(wide: pd.DataFrame) -> np.ndarray:
    y = wide.to_numpy(dtype=float)  # (n participants, k conditions)
    if y.shape[0] < 2:
        raise StatsError(f"need at least 2 participants, found {y.shape[0]}")
    return y


def _t_ci(mean: np.ndarray, se: np.ndarray, df: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    half = sps.t.ppf(0.5 + CI_LEVEL / 2, df) * se
    return mean - half, mean + half


def within_subject_ci(wide: pd.DataFrame) -> pd.DataFrame:
    """Cousineau-Morey within-subject 95 % CI of each condition mean (Morey 2008).

    Each participant's means are centred on the grand mean (removing between-participant level), and the
    standard error is inflated by sqrt(k / (k - 1)). Returns columns condition, mean, ws_se, ws_ci_low,
    ws_ci_high.
    """
    y = _wide_matrix(wide)
    n, k = y.shape
    normed = y - y.mean(axis=1, keepdims=True) + y.mean()  # (n, k)
    se = normed.std(axis=0, ddof=1) / np.sqrt(n) * np.sqrt(k / (k - 1))
    mean = y.mean(axis=0)
    low, high = _t_ci(mean, se, n - 1)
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
        wide = _means(long, means, dv, within, subject)
        summary = wide.agg(["count", "mean", "var", "median"]).T
    elif unit == "rating":
        summary = _group_summary(long, dv, within)
    else:
        raise StatsError(f"unit must be 'participant' or 'rating', got {unit!r}")
    n = summary["count"].to_numpy(dtype=int)
    mean = summary["mean"].to_numpy(dtype=float)
    sd = np.sqrt(summary["var"].to_numpy(dtype=float))
    se = sd / np.sqrt(n)
    low, high = _t_ci(mean, se, n - 1)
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


def oneway_anova(long: pd.DataFrame, *, dv: str = "rating", between: str = "condition") -> pd.DataFrame:
    """Between-subjects one-way ANOVA of `dv` on `between`, every row an independent observation.

    This is the paper's analysis; for this study's within-subjects design it overstates the evidence
    (see docs/analysis.md). Returns one row: design, F, df1, df2, p, eta2, n.
    """
    summary = _group_summary(long, dv, between)
    order = list(summary.index)
    y = long[dv].to_numpy(dtype=float)
    grand = y.mean()
    ss_between = float((summary["count"] * (summary["mean"] - grand) ** 2).sum())
    ss_total = float(((y - grand) ** 2).sum())
    ss_within = ss_total - ss_between
    df1, df2 = len(order) - 1, len(y) - len(order)
    if df2 < 1 or ss_within <= 0:
        raise StatsError(
            f"cannot test: {len(y)} ratings in {len(order)} groups leave no within-group variance"
        )
    f = (ss_between / df1) / (ss_within / df2)
    return pd.DataFrame(
        [
            {
                "design": "between-subjects one-way ANOVA on all ratings",
                "F": f,
                "df1": df1,
                "df2": df2,
                "p": float(sps.f.sf(f, df1, df2)),
                "eta2": ss_between / ss_total,
                "n": len(y),
            }
        ]
    )


def _pairs(conditions: list[str]) -> list[tuple[int, int]]:
    return list(combinations(range(len(conditions)), 2))


def _bonferroni(p: np.ndarray, m: int) -> np.ndarray:
    return np.minimum(p * m, 1.0)


def pairwise_between(
    long: pd.DataFrame, *, pooled_sd: bool = True, dv: str = "rating", between: str = "condition"
) -> pd.DataFrame:
    """Bonferroni-corrected t-tests between all pairs of conditions, rows as independent observations.

    pooled_sd=True is R's pairwise.t.test default (one SD pooled over all groups, df = N - k);
    pooled_sd=False is Welch's t. The paper's follow-up, labelled between-subjects in the report.
    Returns columns a, b, mean_diff (a - b), t, df, p, p_bonf.
    """
    summary = _group_summary(long, dv, between)
    order = list(summary.index)
    n = summary["count"].to_numpy(dtype=float)
    mean = summary["mean"].to_numpy(dtype=float)
    var = summary["var"].to_numpy(dtype=float)
    pairs = _pairs(order)
    ia, ib = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    diff = mean[ia] - mean[ib]
    if pooled_sd:
        pooled_var = ((n - 1) * var).sum() / (n.sum() - len(order))
        se = np.sqrt(pooled_var * (1 / n[ia] + 1 / n[ib]))
        df = np.full(len(pairs), n.sum() - len(order))
    else:
        va, vb = var[ia] / n[ia], var[ib] / n[ib]
        se = np.sqrt(va + vb)
        df = (va + vb) ** 2 / (va**2 / (n[ia] - 1) + vb**2 / (n[ib] - 1))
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
            "p_bonf": _bonferroni(p, len(pairs)),
        }
    )


def _long_from_wide(wide: pd.DataFrame) -> pd.DataFrame:
    order = list(wide.columns)
    long = wide.reset_index().melt(id_vars=wide.index.name, var_name="condition", value_name="mean")
    long["condition"] = pd.Categorical(long["condition"], categories=order, ordered=True)
    return long.rename(columns={wide.index.name: "subject"})


def rm_anova_matrix(y: np.ndarray) -> dict[str, float]:
    """rm_anova's direct numpy path on a (participants, conditions) matrix of means: its row as a dict."""
    n, k = y.shape
    grand = y.mean()
    ss_cond = n * ((y.mean(axis=0) - grand) ** 2).sum()
    ss_subj = k * ((y.mean(axis=1) - grand) ** 2).sum()
    ss_err = ((y - grand) ** 2).sum() - ss_cond - ss_subj
    df1, df2 = k - 1, (k - 1) * (n - 1)
    if ss_err <= 1e-12 * max(ss_cond + ss_subj, 1.0):
        raise StatsError("cannot test: every participant shows exactly the same condition differences")
    f = (ss_cond / df1) / (ss_err / df2)
    p = float(sps.f.sf(f, df1, df2))
    eps, w, w_p = 1.0, 1.0, float("nan")
    if k > 2:
        # orthonormal contrasts: the covariance of the k - 1 differences is what sphericity is about
        helmert = np.linalg.qr(np.vstack([np.ones(k), np.eye(k)[:-1]]).T)[0][:, 1:].T  # (k - 1, k)
        s = helmert @ np.cov(y, rowvar=False) @ helmert.T  # (k - 1, k - 1)
        q = k - 1
        eps = float(np.trace(s) ** 2 / (q * np.trace(s @ s)))
        w = float(np.linalg.det(s) / (np.trace(s) / q) ** q)
        chi2 = -(n - 1 - (2 * q**2 + q + 2) / (6 * q)) * np.log(w)
        w_p = float(sps.chi2.sf(chi2, q * (q + 1) / 2 - 1))
    return {
        "F": float(f),
        "df1": df1,
        "df2": df2,
        "p": p,
        "eps_gg": eps,
        "p_gg": float(sps.f.sf(f, df1 * eps, df2 * eps)),
        "ng2": float(ss_cond / (ss_cond + ss_subj + ss_err)),
        "mauchly_W": w,
        "mauchly_p": w_p,
    }


def _rm_anova_pingouin(wide: pd.DataFrame) -> dict[str, float]:
    import pingouin as pg

    long = _long_from_wide(wide)
    res = pg.rm_anova(
        data=long, dv="mean", within="condition", subject="subject", correction=True, effsize="ng2"
    ).iloc[0]
    k = wide.shape[1]
    # pingouin leaves out the sphericity columns when k == 2, where sphericity holds by construction
    return {
        "F": float(res["F"]),
        "df1": int(res["ddof1"]),
        "df2": int(res["ddof2"]),
        "p": float(res["p_unc"]),
        "eps_gg": float(res["eps"]),
        "p_gg": float(res["p_GG_corr"]) if k > 2 else float(res["p_unc"]),
        "ng2": float(res["ng2"]),
        "mauchly_W": float(res["W_spher"]) if k > 2 else 1.0,
        "mauchly_p": float(res["p_spher"]) if k > 2 else float("nan"),
    }


def rm_anova(
    long: pd.DataFrame,
    *,
    engine: Engine = "pingouin",
    dv: str = "rating",
    within: str = "condition",
    subject: str = "participant_id",
    means: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Repeated-measures one-way ANOVA on the participant means of one question (the primary analysis).

    Mauchly's test and the Greenhouse-Geisser correction are always computed; with 2 conditions sphericity
    holds by construction (eps_gg = 1, mauchly_W = 1, mauchly_p = NaN). engine="pingouin" calls
    pingouin.rm_anova; engine="numpy" computes the same numbers directly (fast for large studies).
    Returns one row: design, F, df1, df2, p, eps_gg, p_gg, ng2 (generalised eta squared), mauchly_W,
    mauchly_p, n (participants), k (conditions).
    """
    if engine not in ENGINES:
        raise StatsError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    wide = _means(long, means, dv, within, subject)
    y = _wide_matrix(wide)
    row = rm_anova_matrix(y) if engine == "numpy" else _rm_anova_pingouin(wide)
    n, k = y.shape
    return pd.DataFrame(
        [{"design": "repeated-measures one-way ANOVA on participant means", **row, "n": n, "k": k}]
    )


def paired_t_matrix(y: np.ndarray, pairs: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """pairwise_t's direct numpy path on a (participants, conditions) matrix: t, df, p per column pair."""
    ia, ib = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    d = y[:, ia] - y[:, ib]  # (n, pairs)
    n = y.shape[0]
    t = d.mean(axis=0) / (d.std(axis=0, ddof=1) / np.sqrt(n))
    df = np.full(len(pairs), float(n - 1))
    return t, df, 2 * sps.t.sf(np.abs(t), df)


def _paired_pingouin(wide: pd.DataFrame, pairs: list[tuple[int, int]]) -> tuple[np.ndarray, ...]:
    import pingouin as pg

    order = list(wide.columns)
    res = pg.pairwise_tests(data=_long_from_wide(wide), dv="mean", within="condition", subject="subject")
    # match by name, flipping the sign where pingouin put the pair the other way round
    found = {(str(r.A), str(r.B)): (float(r.T), float(r.dof), float(r.p_unc)) for r in res.itertuples()}
    t, df, p = [], [], []
    for a, b in pairs:
        key = (order[a], order[b])
        if key in found:
            tv, dv_, pv = found[key]
        else:
            tv, dv_, pv = found[key[::-1]]
            tv = -tv
        t.append(tv)
        df.append(dv_)
        p.append(pv)
    return np.array(t), np.array(df), np.array(p)


def pairwise_t(
    long: pd.DataFrame,
    *,
    engine: Engine = "pingouin",
    dv: str = "rating",
    within: str = "condition",
    subject: str = "participant_id",
    means: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Paired t-tests between all pairs of conditions on the participant means, Bonferroni-corrected.

    dz is Cohen's d for paired data, mean difference / SD of the differences = t / sqrt(n) (not pingouin's
    d_av). The 95 % CI of the mean difference is unadjusted. Returns columns a, b, mean_diff (a - b),
    ci_low, ci_high, t, df, p, p_bonf, dz.
    """
    if engine not in ENGINES:
        raise StatsError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    wide = _means(long, means, dv, within, subject)
    y = _wide_matrix(wide)
    order = list(wide.columns)
    pairs = _pairs(order)
    ia, ib = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    d = y[:, ia] - y[:, ib]  # (n, pairs)
    n = y.shape[0]
    if (d.std(axis=0, ddof=1) == 0).any():
        bad = int(np.flatnonzero(d.std(axis=0, ddof=1) == 0)[0])
        raise StatsError(
            f"cannot test {order[ia[bad]]} - {order[ib[bad]]}: every participant has the same difference"
        )
    t, df, p = paired_t_matrix(y, pairs) if engine == "numpy" else _paired_pingouin(wide, pairs)
    mean_diff = d.mean(axis=0)
    low, high = _t_ci(mean_diff, d.std(axis=0, ddof=1) / np.sqrt(n), n - 1)
    return pd.DataFrame(
        {
            "a": [order[i] for i in ia],
            "b": [order[i] for i in ib],
            "mean_diff": mean_diff,
            "ci_low": low,
            "ci_high": high,
            "t": t,
            "df": df,
            "p": p,
            "p_bonf": _bonferroni(p, len(pairs)),
            "dz": t / np.sqrt(n),
        }
    )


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
    y = _wide_matrix(_means(long, means, dv, within, subject))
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
    wide = _means(long, means, dv, within, subject)
    y = _wide_matrix(wide)
    order = list(wide.columns)
    pairs = _pairs(order)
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
    table.insert(5, "p_bonf", _bonferroni(table["p"].to_numpy(), len(pairs)))
    return table
