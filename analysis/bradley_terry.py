"""Bradley-Terry strengths of the conditions from pairwise preferences, with Davidson's model for ties.

Maximum likelihood by Newton-Raphson, all bootstrap replicates at once (no maintained library fits
Davidson's ties: choix has no tie model, statsmodels no paired-comparison model); checked against R's
BradleyTerry2 (no ties) and Davidson's likelihood equations. Bootstrap intervals over participants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.preference import oriented, outcome_counts

DAVIDSON = "Davidson (1970) extension of Bradley-Terry for ties"
BRADLEY_TERRY = "Bradley-Terry (no ties in the data)"


@dataclass(frozen=True)
class StrengthFit:
    """theta: log-strengths centred to mean 0 (k,); nu: Davidson's tie parameter (0 without ties)."""

    theta: np.ndarray
    nu: float
    loglik: float
    converged: bool


_BOUND = 20.0  # |log-strength| cap: a condition that never loses has no finite MLE
# the three log-linear terms of a comparison in (theta_i, theta_j, log nu): i wins, j wins, tie
_TERMS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 1.0]])


def _negloglik(params: np.ndarray, counts: np.ndarray, i: np.ndarray, j: np.ndarray, with_ties: bool):
    """Negative log-likelihood of (B, m) params for (B, pairs, 3) counts (wins i, ties, wins j), with its
    gradient (B, m) and Hessian (B, m, m); params are theta_2..theta_k (theta_1 = 0) and log nu."""
    b_size, k = params.shape[0], int(max(i.max(), j.max())) + 1
    theta = np.concatenate([np.zeros((b_size, 1)), params[:, : k - 1]], axis=1)  # (B, k)
    log_nu = params[:, k - 1 : k] if with_ties else np.full((b_size, 1), -np.inf)
    u = np.stack([theta[:, i], theta[:, j], (theta[:, i] + theta[:, j]) / 2 + log_nu], axis=2)  # (B, P, 3)
    log_d = np.logaddexp.reduce(u, axis=2, keepdims=True)  # (B, P, 1)
    prob = np.exp(u - log_d)  # (B, P, 3): i wins, j wins, tie
    observed = counts[:, :, [0, 2, 1]]  # (B, P, 3) in the order of u
    n = observed.sum(axis=2, keepdims=True)
    with np.errstate(invalid="ignore"):  # -inf * 0 for the absent tie term
        nll = -(np.nan_to_num(observed * u).sum(axis=2) - n[..., 0] * log_d[..., 0]).sum(axis=1)
    # gradient and Hessian of n * logsumexp(u) - observed . u in (theta_i, theta_j, log nu), per pair
    g_pair = (n * prob - observed) @ _TERMS  # (B, P, 3)
    cov = prob[..., :, None] * (np.eye(3) - prob[..., None, :])  # diag(p) - p p^T, (B, P, 3, 3)
    h_pair = n[..., None] * np.einsum("xu,bpxy,yv->bpuv", _TERMS, cov, _TERMS)
    place = np.zeros((len(i), 3, k + 1))  # (P, 3, k + 1): where each pair's terms go
    place[np.arange(len(i)), 0, i] = 1.0
    place[np.arange(len(i)), 1, j] = 1.0
    place[:, 2, k] = 1.0
    grad = np.einsum("bpu,puv->bv", g_pair, place)
    hess = np.einsum("puv,bpuw,pwx->bvx", place, h_pair, place)
    keep = np.r_[1:k, k] if with_ties else np.arange(1, k)
    return nll, grad[:, keep], hess[:, keep][:, :, keep]


def fit_batch(counts: np.ndarray, *, with_ties: bool, max_iter: int = 100) -> tuple[np.ndarray, ...]:
    """Newton-Raphson with step halving on (B, k, k, 3) counts at once (the log-likelihood is concave).

    Returns theta (B, k) centred to mean 0, nu (B,), loglik (B,), converged (B,).
    """
    b_size, k = counts.shape[0], counts.shape[1]
    i, j = np.triu_indices(k, k=1)
    pairs = counts[:, i, j, :].astype(float)  # (B, P, 3)
    m = k - 1 + int(with_ties)
    params = np.zeros((b_size, m))
    nll, grad, hess = _negloglik(params, pairs, i, j, with_ties)
    converged = np.zeros(b_size, dtype=bool)
    for _ in range(max_iter):
        ridge = 1e-9 * np.eye(m)  # a pair never compared leaves the Hessian singular
        step = np.linalg.solve(hess + ridge, grad[..., None])[..., 0]
        scale = np.ones(b_size)
        for _ in range(30):
            trial = np.clip(params - scale[:, None] * step, -_BOUND, _BOUND)
            t_nll = _negloglik(trial, pairs, i, j, with_ties)[0]
            worse = t_nll > nll + 1e-12 * np.abs(nll)
            if not worse.any():
                break
            scale[worse] /= 2
        moved = np.abs(trial - params).max(axis=1)
        params = trial
        nll, grad, hess = _negloglik(params, pairs, i, j, with_ties)
        converged = (np.abs(grad).max(axis=1) < 1e-8 * np.maximum(1.0, pairs.sum(axis=(1, 2)))) | (
            moved < 1e-12
        )
        if converged.all():
            break
    theta = np.concatenate([np.zeros((b_size, 1)), params[:, : k - 1]], axis=1)
    nu = np.exp(params[:, k - 1]) if with_ties else np.zeros(b_size)
    at_bound = np.abs(params[:, : k - 1]).max(axis=1) >= _BOUND - 1e-9
    return theta - theta.mean(axis=1, keepdims=True), nu, -nll, converged & ~at_bound


def fit_strengths(counts: np.ndarray, *, ties: bool | None = None) -> StrengthFit:
    """Maximum-likelihood strengths from (k, k, 3) counts [i, j] = (wins of i, ties, losses of i).

    ties: fit Davidson's tie parameter (default: when the counts hold a tie). A condition that never
    loses (or never wins) has no finite MLE: its strength stops at the bound |theta| = 20 and the fit is
    reported as not converged.
    """
    with_ties = bool(counts[:, :, 1].sum() > 0) if ties is None else ties
    theta, nu, loglik, converged = fit_batch(counts[None], with_ties=with_ties)
    return StrengthFit(theta=theta[0], nu=float(nu[0]), loglik=float(loglik[0]), converged=bool(converged[0]))


def participant_counts(long: pd.DataFrame, k: int) -> tuple[list[str], np.ndarray]:
    """(participants, k, k, 3) outcome counts of each participant, for resampling participants."""
    answers = oriented(long)
    people = list(pd.unique(answers["participant_id"]))
    index = {p: n for n, p in enumerate(people)}
    codes = answers["participant_id"].map(index).to_numpy()
    per = np.stack([outcome_counts(answers[codes == n], k) for n in range(len(people))])
    return people, per


def strengths(
    long: pd.DataFrame,
    *,
    conditions: list[str],
    alpha: float,
    n_bootstrap: int = 500,
    seed: int = 0,
) -> tuple[pd.DataFrame, dict]:
    """Strengths per condition with percentile bootstrap (1 - alpha) intervals over participants.

    Returns the table (condition, log_strength centred to mean 0, ci_low, ci_high, worth = the share
    exp(theta) / sum exp(theta), worth_ci_low, worth_ci_high) and the model's summary (model, nu and its
    interval, loglik, converged, n_bootstrap, seed). Participants are resampled with replacement and the
    model refitted n_bootstrap times; the tie model stays that of the full data.
    """
    k = len(conditions)
    people, per = participant_counts(long, k)
    full_counts = per.sum(axis=0)
    fit = fit_strengths(full_counts)
    with_ties = fit.nu > 0
    rng = np.random.default_rng(seed)
    weights = rng.multinomial(len(people), np.full(len(people), 1 / len(people)), size=n_bootstrap)
    boot_counts = np.einsum("bp,pijc->bijc", weights, per)  # (B, k, k, 3)
    thetas, nus, _, boot_converged = fit_batch(boot_counts, with_ties=with_ties)  # (B, k), (B,)
    worths = np.exp(thetas) / np.exp(thetas).sum(axis=1, keepdims=True)
    q = [100 * alpha / 2, 100 * (1 - alpha / 2)]
    t_low, t_high = np.percentile(thetas, q, axis=0)
    w_low, w_high = np.percentile(worths, q, axis=0)
    worth = np.exp(fit.theta) / np.exp(fit.theta).sum()
    table = pd.DataFrame(
        {
            "condition": conditions,
            "log_strength": fit.theta,
            "ci_low": t_low,
            "ci_high": t_high,
            "worth": worth,
            "worth_ci_low": w_low,
            "worth_ci_high": w_high,
        }
    )
    summary = {
        "model": DAVIDSON if with_ties else BRADLEY_TERRY,
        "nu": fit.nu,
        "nu_ci_low": float(np.percentile(nus, q[0])) if with_ties else None,
        "nu_ci_high": float(np.percentile(nus, q[1])) if with_ties else None,
        "loglik": fit.loglik,
        "converged": fit.converged,
        "bootstrap_converged": int(boot_converged.sum()),
        "n_bootstrap": n_bootstrap,
        "seed": seed,
        "ci": f"percentile bootstrap over participants, {100 * (1 - alpha):g} %",
    }
    return table, summary
