"""The pairwise preference study's counts and tests for one question: wins, ties, losses per pair.

Wilson intervals for the rates, a two-sided sign (binomial) test per pair with Holm, the mean preference
with its t interval; analysis.bradley_terry fits strengths to the same counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.proportion import proportion_confint

from analysis.protocols import OTHER_CONDITION
from analysis.stats.core import holm, pairs_of


def oriented(long: pd.DataFrame) -> pd.DataFrame:
    """One row per answer with the pair in analysis order: first, second (codes, first < second) and the
    preference for first (the rating, negated where first was `other_condition`), plus participant."""
    cond = long["condition"].cat.codes.to_numpy()
    other = long[OTHER_CONDITION].cat.codes.to_numpy()
    rating = long["rating"].to_numpy()
    swap = cond > other
    return pd.DataFrame(
        {
            "participant_id": long["participant_id"].to_numpy(),
            "first": np.where(swap, other, cond),
            "second": np.where(swap, cond, other),
            "preference": np.where(swap, -rating, rating),
            "first_left": ~swap & (long["position"].to_numpy() == "left")
            | swap & (long["position"].to_numpy() != "left"),
        }
    )


def outcome_counts(answers: pd.DataFrame, k: int) -> np.ndarray:
    """(k, k, 3) counts: [i, j] = wins of i over j, ties, losses of i to j (for i < j; mirrored for i > j)."""
    counts = np.zeros((k, k, 3), dtype=np.int64)
    sign = np.sign(answers["preference"].to_numpy())
    outcome = np.where(sign > 0, 0, np.where(sign == 0, 1, 2))
    np.add.at(counts, (answers["first"].to_numpy(), answers["second"].to_numpy(), outcome), 1)
    counts += counts.transpose(1, 0, 2)[:, :, ::-1]  # j's wins over i are i's losses to j
    return counts


def _wilson(count: np.ndarray, n: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    low, high = proportion_confint(count, np.maximum(n, 1), alpha=alpha, method="wilson")
    return np.where(n > 0, low, np.nan), np.where(n > 0, high, np.nan)


def pairwise_preference(long: pd.DataFrame, *, conditions: list[str], alpha: float) -> pd.DataFrame:
    """Per pair (a before b in analysis order): counts and rates of a's wins, ties and losses with Wilson
    (1 - alpha) intervals; the sign test of wins against losses (ties dropped; R: binom.test(wins,
    wins + losses)) with Holm over all pairs (p_holm, significant at alpha); the mean preference for a
    on -2..2 (-1..1 forced) with its t interval half-width; n_a_left, how often a was shown left.
    A pair never compared has n 0 and p NaN.
    """
    answers = oriented(long)
    counts = outcome_counts(answers, len(conditions))
    rows = []
    for a, b in pairs_of(conditions):
        wins, ties, losses = (int(v) for v in counts[a, b])
        mask = (answers["first"].to_numpy() == a) & (answers["second"].to_numpy() == b)
        pref = answers["preference"].to_numpy()[mask].astype(float)
        n = len(pref)
        decided = wins + losses
        p = float(sps.binomtest(wins, decided, 0.5).pvalue) if decided else float("nan")
        half = float(sps.t.ppf(1 - alpha / 2, n - 1) * pref.std(ddof=1) / np.sqrt(n)) if n > 1 else np.nan
        rows.append(
            {
                "a": conditions[a],
                "b": conditions[b],
                "n": n,
                "wins": wins,
                "ties": ties,
                "losses": losses,
                "n_a_left": int(answers["first_left"].to_numpy()[mask].sum()),
                "mean_preference": float(pref.mean()) if n else float("nan"),
                "mean_preference_ci_half": half,
                "p": p,
            }
        )
    table = pd.DataFrame(rows)
    n = table["n"].to_numpy()
    for name, stem in (("wins", "win"), ("ties", "tie"), ("losses", "loss")):
        table[f"{stem}_rate"] = np.where(n > 0, table[name] / np.maximum(n, 1), np.nan)
        table[f"{stem}_ci_low"], table[f"{stem}_ci_high"] = _wilson(table[name].to_numpy(), n, alpha)
    table["p_holm"] = holm(table["p"].to_numpy(dtype=float))
    table["significant"] = table["p_holm"] < alpha
    table["preferred"] = np.where(
        table["wins"] > table["losses"],
        table["a"],
        np.where(table["wins"] < table["losses"], table["b"], None),
    )
    return table


def win_rate_matrix(long: pd.DataFrame, *, conditions: list[str]) -> np.ndarray:
    """(k, k) share of the comparisons of row i with column j that i won, ties counted half; NaN on the
    diagonal and where a pair was never compared."""
    counts = outcome_counts(oriented(long), len(conditions))
    n = counts.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = (counts[:, :, 0] + 0.5 * counts[:, :, 1]) / n
    rate[n == 0] = np.nan
    return rate


@dataclass(frozen=True)
class PairwiseQuestion:
    question: str
    conditions: tuple[str, ...]  # those the groups asking it showed, in analysis order (win_rate's)
    pairs: pd.DataFrame  # per pair: counts, rates with Wilson CIs, mean preference, sign test, Holm
    strengths: pd.DataFrame  # per condition: log-strength and worth with bootstrap CIs, reference
    model: dict  # Bradley-Terry / Davidson summary
    win_rate: np.ndarray  # (k, k) row's share of wins over the column, ties counted half

    def tables(self) -> dict[str, pd.DataFrame]:
        return {"pairwise_preference": self.pairs, "strengths": self.strengths}
