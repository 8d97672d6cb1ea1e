"""Cumulative-link (proportional-odds logit) model of one question's raw ratings, the optional ordinal check.

Called by analysis.results when the report is asked for it (--ordinal); slow (seconds per question).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis.stats import order_conditions

MODEL = (
    "cumulative-link (proportional-odds logit) model of all ratings with condition, participant and "
    "utterance as fixed effects (statsmodels OrderedModel); Wald test of condition"
)


@dataclass(frozen=True)
class ModelResult:
    """status is "fitted" or "skipped"; a skipped model has no table and says why in test["reason"].

    table columns: condition (vs the first condition), log_odds (positive = higher ratings), se, z, p,
    odds_ratio. test: wald_chi2, df, p, n, converged.
    """

    model: str
    status: str
    table: pd.DataFrame | None
    test: dict = field(default_factory=dict)


def _skip(reason: str) -> ModelResult:
    return ModelResult(model=MODEL, status="skipped", table=None, test={"reason": reason})


def ordinal_model(long: pd.DataFrame, *, maxiter: int = 2000) -> ModelResult:
    """Fit the cumulative-link model to one question's rows (participant_id, condition, rating, utterance_id).

    The participant (and utterance, when the column is there) effects are fixed dummies, not random
    effects: with 15+ ratings per participant that is a fair stand-in for a mixed model. When the fit does
    not converge or its covariance cannot be estimated the model is skipped with the reason, not reported.
    """
    # imported here: statsmodels' model classes take a second to import and only --ordinal needs them
    from statsmodels.miscmodels.ordinal_model import OrderedModel
    from statsmodels.tools.sm_exceptions import ConvergenceWarning, HessianInversionWarning

    order = order_conditions(long["condition"])
    factors = [c for c in ("participant_id", "utterance_id") if c in long.columns and long[c].nunique() > 1]
    condition = pd.Categorical(long["condition"].astype(str), categories=order)
    design = pd.get_dummies(
        pd.DataFrame({"condition": condition, **{f: long[f].astype(str).to_numpy() for f in factors}}),
        drop_first=True,
        dtype=float,
    )  # (ratings, (k - 1) + sum of (levels - 1))
    levels = np.sort(long["rating"].unique())
    if len(levels) < 3:
        return _skip(f"only {len(levels)} distinct rating values; a cumulative-link model needs at least 3")
    endog = pd.Series(pd.Categorical(long["rating"].to_numpy(), categories=levels, ordered=True))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        warnings.simplefilter("error", HessianInversionWarning)
        # exp overflow on the optimiser's trial steps is harmless: the converged fit is checked below
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            fit = OrderedModel(endog, design.reset_index(drop=True), distr="logit").fit(
                method="bfgs", maxiter=maxiter, disp=False
            )
        except (ConvergenceWarning, HessianInversionWarning, np.linalg.LinAlgError, ValueError) as exc:
            return _skip(f"the fit failed: {exc.__class__.__name__}: {str(exc).splitlines()[0]}")
    if not fit.mle_retvals.get("converged", False):
        return _skip(f"the optimiser did not converge in {maxiter} iterations")
    terms = [f"condition_{c}" for c in order[1:]]
    params, cov = fit.params[terms].to_numpy(), fit.cov_params().loc[terms, terms].to_numpy()
    se = np.sqrt(np.diag(cov))
    if not np.all(np.isfinite(se)):
        return _skip("the covariance of the condition effects could not be estimated")
    z = params / se
    table = pd.DataFrame(
        {
            "condition": order[1:],
            "vs": order[0],
            "log_odds": params,
            "se": se,
            "z": z,
            "p": 2 * sps.norm.sf(np.abs(z)),
            "odds_ratio": np.exp(params),
        }
    )
    wald = float(params @ np.linalg.solve(cov, params))
    test = {
        "wald_chi2": wald,
        "df": len(terms),
        "p": float(sps.chi2.sf(wald, len(terms))),
        "n": len(long),
        "converged": True,
    }
    return ModelResult(model=MODEL, status="fitted", table=table, test=test)
