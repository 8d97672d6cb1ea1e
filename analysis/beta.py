"""Beta regression of one question's slider ratings, the optional model check of a slider study (--model).

Called by analysis.sliders_report when asked; seconds per question. Labelled in the report as a model.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis.ordinal import ModelResult
from analysis.protocols import Scale

MODEL = (
    "beta regression (logit link for the mean, constant precision) of the ratings squeezed into (0, 1) as "
    "(rating - min + 0.5) / (max - min + 1), with condition, participant and segment (utterance) as fixed "
    "effects (statsmodels BetaModel); Wald test of condition"
)


def _skip(reason: str) -> ModelResult:
    return ModelResult(model=MODEL, status="skipped", table=None, test={"reason": reason})


def beta_model(long: pd.DataFrame, *, scale: Scale, conditions: list[str], maxiter: int = 500) -> ModelResult:
    """Fit the beta regression to one question's rows; the first condition is the baseline.

    table columns: condition, vs, log_odds (of the mean, positive = higher), se, z, p, odds_ratio; test:
    wald_chi2, df, p, n, converged. Skipped with the reason when the fit fails or does not converge.
    """
    # imported here: statsmodels' model classes take a second to import and only --model needs them
    from statsmodels.othermod.betareg import BetaModel
    from statsmodels.tools.sm_exceptions import ConvergenceWarning, HessianInversionWarning

    y = (long["rating"].to_numpy(dtype=float) - scale.min + 0.5) / (scale.max - scale.min + 1)
    factors = {f: long[f].astype(str).to_numpy() for f in ("participant_id", "utterance_id")}
    condition = pd.Categorical(long["condition"].astype(str).to_numpy(), categories=conditions)
    design = pd.get_dummies(pd.DataFrame({"condition": condition, **factors}), drop_first=True, dtype=float)
    design.insert(0, "const", 1.0)  # (ratings, 1 + (k - 1) + (participants - 1) + (segments - 1))
    rank = np.linalg.matrix_rank(design.to_numpy())
    if rank < design.shape[1]:
        return _skip(
            f"the design is rank-deficient ({rank} of {design.shape[1]} columns independent): segments are "
            "confounded with participants"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        warnings.simplefilter("error", HessianInversionWarning)
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow on trial steps; convergence checked below
        try:
            fit = BetaModel(y, design).fit(method="bfgs", maxiter=maxiter, disp=False)
        except (ConvergenceWarning, HessianInversionWarning, np.linalg.LinAlgError, ValueError) as exc:
            return _skip(f"the fit failed: {exc.__class__.__name__}: {str(exc).splitlines()[0]}")
    if not fit.mle_retvals.get("converged", False):
        return _skip(f"the optimiser did not converge in {maxiter} iterations")
    terms = [f"condition_{c}" for c in conditions[1:]]
    params = fit.params[terms].to_numpy()
    cov = fit.cov_params().loc[terms, terms].to_numpy()
    se = np.sqrt(np.diag(cov))
    if not np.all(np.isfinite(se)):
        return _skip("the covariance of the condition effects could not be estimated")
    z = params / se
    table = pd.DataFrame(
        {
            "condition": conditions[1:],
            "vs": conditions[0],
            "log_odds": params,
            "se": se,
            "z": z,
            "p": 2 * sps.norm.sf(np.abs(z)),
            "odds_ratio": np.exp(params),
        }
    )
    wald = float(params @ np.linalg.solve(cov, params))
    test = {"wald_chi2": wald, "df": len(terms), "p": float(sps.chi2.sf(wald, len(terms))), "n": len(y),
            "converged": True}  # fmt: skip
    return ModelResult(model=MODEL, status="fitted", table=table, test=test)
