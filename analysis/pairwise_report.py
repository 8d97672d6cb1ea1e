"""The pairwise preference study's report: counts, sign tests and strengths per question, as results.json,
tables and blocks. Called by analysis/report.py for a pairwise export; analysis.pairwise_figure draws.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis.bradley_terry import strengths
from analysis.document import (
    Block,
    Report,
    ReportOptions,
    exclusion_text,
    fmt_p,
    input_summary,
    p_clause,
    records,
    software_versions,
    stack,
)
from analysis.pairwise_figure import draw_pairwise_figure
from analysis.preference import PairwiseQuestion, pairwise_preference, win_rate_matrix
from analysis.protocols import DEFAULT_ALPHA, PAIRWISE
from analysis.ratings import Ratings

SIGN_TEST = "two-sided sign test (binomial, ties dropped) per pair, Holm-corrected over all pairs"


def analyse_pairwise(ratings: Ratings, options: ReportOptions) -> tuple[float, dict[str, PairwiseQuestion]]:
    alpha = options.alpha if options.alpha is not None else DEFAULT_ALPHA[PAIRWISE]
    out = {}
    for q in ratings.questions:
        # each question over the conditions of the groups that ask it
        rows = ratings.question_data(q)
        conditions = list(ratings.conditions_of(q))
        table, model = strengths(
            rows, conditions=conditions, alpha=alpha, n_bootstrap=options.n_bootstrap, seed=options.seed
        )
        table["reference"] = table["condition"].isin(ratings.references)
        out[q] = PairwiseQuestion(
            question=q,
            conditions=tuple(conditions),
            pairs=pairwise_preference(rows, conditions=conditions, alpha=alpha),
            strengths=table,
            model=model,
            win_rate=win_rate_matrix(rows, conditions=conditions),
        )
    return alpha, out


def _json(ratings: Ratings, alpha: float, questions: dict[str, PairwiseQuestion]) -> dict:
    entries = {}
    for q, pq in questions.items():
        ranked = pq.strengths[~pq.strengths["reference"]].sort_values("log_strength", ascending=False)
        entries[q] = {
            "text": ratings.design.question_text(q),
            "pairwise_preference": records(pq.pairs),
            "strengths": {row.pop("condition"): row for row in records(pq.strengths)},
            "strength_model": {
                k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in pq.model.items()
            },  # fmt: skip
            "ranking": list(ranked["condition"]),
            "win_rate_matrix": [[None if np.isnan(v) else float(v) for v in row] for row in pq.win_rate],
        }
    design = ratings.design
    return {
        "design": {
            "protocol": PAIRWISE,
            "scale": {
                "min": design.scale.min,
                "max": design.scale.max,
                "forced_choice": design.scale.forced_choice,
            },
            "alpha": alpha,
            "conditions": list(ratings.conditions),
            "reference_conditions": list(ratings.references),
            "questions": list(ratings.questions),
            "dictionary": design.source,
            "preference": "rating = preference for `condition` over `other_condition`; > 0 a win, 0 a tie",
            "rate_ci": f"Wilson score interval, {100 * (1 - alpha):g} %",
            "pairwise_test": SIGN_TEST,
            "strengths": "Bradley-Terry log-strengths (Davidson's model when there are ties), centred to "
            "mean 0; "
            "worth = exp(strength) / sum exp(strength)",
        },
        "input": input_summary(ratings),
        "software": software_versions(),
        "questions": entries,
    }


def pair_sentence(row: pd.Series, level: str) -> str:
    """'N was preferred to SA in 33 of 76 comparisons (43 %, 95 % CI [33, 55]), 28 ties, ...'."""
    return (
        f"{row['a']} vs {row['b']}: {row['a']} preferred in {int(row['wins'])} of {int(row['n'])} "
        "comparisons "
        f"({100 * row['win_rate']:.0f} %, {level} CI [{100 * row['win_ci_low']:.0f}, "
        f"{100 * row['win_ci_high']:.0f}]), {row['b']} in {int(row['losses'])}, {int(row['ties'])} ties; "
        f"mean preference {row['mean_preference']:+.2f}; sign test {p_clause(row['p_holm'], 'p_Holm')}"
    )


def strength_sentence(pq: PairwiseQuestion, level: str) -> str:
    parts = [
        f"{r.condition} {r.worth:.2f} [{r.worth_ci_low:.2f}, {r.worth_ci_high:.2f}]"
        for r in pq.strengths.sort_values("worth", ascending=False).itertuples()
    ]
    ties = f", tie parameter \u03bd = {pq.model['nu']:.2f}" if pq.model["nu"] else ""
    return f"{pq.model['model']}{ties}; worth with {level} bootstrap CI: {'; '.join(parts)}."


def _blocks(
    ratings: Ratings, alpha: float, questions: dict[str, PairwiseQuestion], figure: str
) -> list[Block]:
    level = f"{100 * (1 - alpha):g} %"
    summary = []
    for q, pq in questions.items():
        best = pq.strengths[~pq.strengths["reference"]].sort_values("worth", ascending=False).iloc[0]
        summary.append(
            f"{q}: {int(pq.pairs['significant'].sum())} of {len(pq.pairs)} pairs show a significant "
            f"preference (Holm, alpha = {fmt_p(alpha)}); strongest system {best['condition']} "
            f"(worth {best['worth']:.2f})."
        )
    scale = ratings.scale
    answers = (
        "+1/-1 (forced choice)" if scale.forced_choice else f"{scale.min}..{scale.max} (0 = no preference)"
    )
    blocks = [
        Block("h1", "Pairwise preference study: statistics report"),
        Block("h2", "Design and data"),
        Block(
            "ul",
            items=(
                f"Source: {ratings.source}; design from {ratings.design.source}.",
                f"Protocol: pairwise, answers {answers} for the condition shown as `condition` over "
                f"`other_condition`; conditions {', '.join(ratings.conditions)}; hidden references: "
                f"{', '.join(ratings.references) or 'none'}.",
                f"Participants analysed: n = {ratings.n_participants}; {exclusion_text(ratings)}.",
                f"Per pair: wins, ties and losses with {level} Wilson intervals; {SIGN_TEST}, alpha = "
                f"{fmt_p(alpha)}.",
                "Strengths: Bradley-Terry with Davidson's extension for ties (slight and clear preferences "
                "both "
                f"count as a win), {level} percentile bootstrap intervals over participants "
                f"({next(iter(questions.values())).model['n_bootstrap']} replicates).",
            ),
        ),
        Block("h2", "Summary"),
        Block("ul", items=tuple(summary)),
        Block("img", text=figure, items=("strengths and win-rate matrices",)),
        Block(
            "p",
            f"Figure: left, each condition's worth (its Bradley-Terry share) with its {level} bootstrap "
            "interval, strongest first, references in grey; right, the win-rate matrix: the share of the "
            "comparisons of the row's condition with the column's that the row won, ties counted half.",
        ),
    ]
    for q, pq in questions.items():
        text = ratings.design.question_text(q)
        blocks += [
            Block("h2", q + (f": {text}" if text else "")),
            Block("h3", f"Preferences per pair ({SIGN_TEST})"),
            Block("ul", items=tuple(pair_sentence(r, level) for _, r in pq.pairs.iterrows())),
            Block("table", table=pq.pairs),
            Block("h3", "Strengths"),
            Block("p", strength_sentence(pq, level)),
            Block("table", table=pq.strengths),
        ]
    blocks.append(Block("h2", "Software"))
    blocks.append(Block("ul", items=tuple(f"{k} {v}" for k, v in software_versions().items())))
    return blocks


def pairwise_report(ratings: Ratings, options: ReportOptions) -> Report:
    alpha, questions = analyse_pairwise(ratings, options)
    return Report(
        results=_json(ratings, alpha, questions),
        tables=stack({q: pq.tables() for q, pq in questions.items()}),
        blocks=lambda figure: _blocks(ratings, alpha, questions, figure),
        figure=lambda: draw_pairwise_figure(ratings, questions),
    )
