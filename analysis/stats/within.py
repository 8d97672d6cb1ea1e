"""Repeated-measures tests on the participant x condition means of one question: the primary analysis.

Part of analysis.stats: the RM one-way ANOVA with Mauchly and Greenhouse-Geisser, and paired t-tests,
each by pingouin or by a direct numpy path that gives the same numbers (tests: 1e-9).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis.stats.core import (
    ENGINES,
    Engine,
    StatsError,
    bonferroni,
    means_long,
    means_of,
    pairs_of,
    t_interval,
    wide_matrix,
)


def _check_engine(engine: str) -> None:
    if engine not in ENGINES:
        raise StatsError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")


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
    # imported here, not at the top: pingouin takes about 2 s to import and only this engine needs it
    import pingouin as pg

    res = pg.rm_anova(
        data=means_long(wide),
        dv="mean",
        within="condition",
        subject="subject",
        correction=True,
        effsize="ng2",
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
    _check_engine(engine)
    wide = means_of(long, means, dv, within, subject)
    y = wide_matrix(wide)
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
    # imported here, not at the top: see _rm_anova_pingouin
    import pingouin as pg

    order = list(wide.columns)
    res = pg.pairwise_tests(data=means_long(wide), dv="mean", within="condition", subject="subject")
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
    _check_engine(engine)
    wide = means_of(long, means, dv, within, subject)
    y = wide_matrix(wide)
    order = list(wide.columns)
    pairs = pairs_of(order)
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
    low, high = t_interval(mean_diff, d.std(axis=0, ddof=1) / np.sqrt(n), n - 1)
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
            "p_bonf": bonferroni(p, len(pairs)),
            "dz": t / np.sqrt(n),
        }
    )
