"""The slider study's report: every question through analysis.sliders, as results.json, tables and blocks.

Called by analysis/report.py for a sliders export; analysis.sliders_figure draws its figure.
"""

from __future__ import annotations

import pandas as pd

from analysis.beta import beta_model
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
from analysis.protocols import DEFAULT_ALPHA, SLIDERS
from analysis.ratings import Ratings
from analysis.render import rm_sentence
from analysis.sliders import SliderQuestion, condition_summary, pairwise_wilcoxon, ranking, rm_alternative
from analysis.sliders_figure import draw_sliders_figure

RM_LABEL = (
    "alternative analysis, not GENEA's: repeated-measures ANOVA on each participant's mean rating per "
    "condition, with paired t-tests (Bonferroni)"
)
WILCOXON = "two-sided Wilcoxon signed-rank tests on the ratings given on the same page, Holm-corrected"


def analyse_sliders(ratings: Ratings, options: ReportOptions) -> tuple[float, dict[str, SliderQuestion]]:
    """alpha and every question's tables (questions in order of appearance), each over the conditions of
    the groups that ask it."""
    alpha = options.alpha if options.alpha is not None else DEFAULT_ALPHA[SLIDERS]
    out = {}
    for q in ratings.questions:
        rows = ratings.question_data(q)
        conditions = list(ratings.conditions_of(q))
        summary = condition_summary(rows, conditions=conditions, alpha=alpha, question=q)
        summary["reference"] = summary["condition"].isin(ratings.references)
        engine = options.engine
        out[q] = SliderQuestion(
            question=q,
            conditions=tuple(conditions),
            summary=summary,
            wilcoxon=pairwise_wilcoxon(rows, conditions=conditions, alpha=alpha),
            ranking=ranking(summary, ratings.references),
            rm=rm_alternative(rows, engine=engine),
            model=beta_model(rows, scale=ratings.scale, conditions=conditions) if options.ordinal else None,
        )
    return alpha, out


def _json(ratings: Ratings, alpha: float, questions: dict[str, SliderQuestion]) -> dict:
    entries = {}
    for q, sq in questions.items():
        entry = {
            "text": ratings.design.question_text(q),
            "conditions": {row.pop("condition"): row for row in records(sq.summary)},
            "ranking": sq.ranking,
            "pairwise_wilcoxon": records(sq.wilcoxon),
        }
        if isinstance(sq.rm, str):
            entry["rm_alternative"] = {"label": RM_LABEL, "status": "skipped", "reason": sq.rm}
        else:
            entry["rm_alternative"] = {
                "label": RM_LABEL,
                "status": "computed",
                "anova": records(sq.rm[0])[0],
                "pairwise_t": records(sq.rm[1]),
            }
        if sq.model is not None:
            entry["beta_model"] = {"model": sq.model.model, "status": sq.model.status, **sq.model.test}
            if sq.model.table is not None:
                entry["beta_model"]["effects"] = records(sq.model.table)
        entries[q] = entry
    design = ratings.design
    return {
        "design": {
            "protocol": SLIDERS,
            "scale": {"min": design.scale.min, "max": design.scale.max},
            "alpha": alpha,
            "conditions": list(ratings.conditions),
            "reference_conditions": list(ratings.references),
            "questions": list(ratings.questions),
            "dictionary": design.source,
            "median_ci": "order statistics [x(n-k), x(k)], k = binomial(n, 1/2) quantile at 1 - alpha/2",
            "mean_ci": "t-based, half-width t(1 - alpha/2, n - 1) sd / sqrt(n)",
            "pairwise_test": WILCOXON + "; zero differences dropped, normal approximation without "
            "continuity correction",
            "multiple_comparisons": "Holm over all pairs of conditions within a question, at alpha",
        },
        "input": input_summary(ratings),
        "software": software_versions(),
        "questions": entries,
    }


def _num(value: float) -> str:
    return "n/a" if pd.isna(value) else f"{value:.1f}"


def pair_sentence(row: pd.Series, medians: dict[str, float]) -> str:
    """'SA (Mdn = 60.0) was rated higher than SB (Mdn = 55.0), z = 3.21, p_Holm = .004, r = .21, ...'."""
    higher = row["higher"]
    lower = row["b"] if higher == row["a"] else row["a"]
    return (
        f"{higher} (Mdn = {_num(medians[higher])}) was rated higher than {lower} "
        f"(Mdn = {_num(medians[lower])}), "
        f"z = {abs(row['z']):.2f}, {p_clause(row['p_holm'], 'p_Holm')}, r = {abs(row['r']):.2f}, "
        f"n = {int(row['n_nonzero'])} of {int(row['n_pairs'])} same-page pairs differing"
    )


def _question_blocks(ratings: Ratings, alpha: float, sq: SliderQuestion) -> list[Block]:
    medians = dict(zip(sq.summary["condition"], sq.summary["median"], strict=True))
    significant = sq.wilcoxon[sq.wilcoxon["significant"]]
    rest = sq.wilcoxon[~sq.wilcoxon["significant"]]
    not_significant = ", ".join(f"{r.a}-{r.b}" for r in rest.itertuples())
    text = ratings.design.question_text(sq.question)
    blocks = [
        Block("h2", sq.question + (f": {text}" if text else "")),
        Block("h3", f"Ratings per condition (median with {100 * (1 - alpha):g} % CI from order statistics)"),
        Block("table", table=sq.summary),
        Block("h3", f"Pairwise differences: {WILCOXON}, alpha = {fmt_p(alpha)}"),
        Block(
            "p",
            f"{len(significant)} of {len(sq.wilcoxon)} pairs differ significantly."
            + (f" Not significant: {not_significant}." if len(rest) else ""),
        ),
    ]
    if len(significant):
        blocks.append(Block("ul", items=tuple(pair_sentence(r, medians) for _, r in significant.iterrows())))
    blocks.append(Block("table", table=sq.wilcoxon))
    blocks.append(Block("h3", f"Labelled {RM_LABEL}"))
    if isinstance(sq.rm, str):
        blocks.append(Block("p", f"Not computed: {sq.rm}."))
    else:
        blocks.append(Block("p", f"{sq.question}: {rm_sentence(sq.rm[0].iloc[0])}."))
        blocks.append(Block("table", table=sq.rm[0].drop(columns="design")))
        blocks.append(Block("table", table=sq.rm[1]))
    if sq.model is not None:
        blocks.append(Block("h3", "Model (optional): beta regression"))
        blocks.append(Block("p", f"{sq.model.model}."))
        if sq.model.status == "fitted":
            t = sq.model.test
            blocks.append(
                Block("p", f"Wald \u03c7\u00b2({t['df']}) = {t['wald_chi2']:.2f}, {p_clause(t['p'])}.")
            )
            blocks.append(Block("table", table=sq.model.table))
        else:
            blocks.append(Block("p", f"Skipped: {sq.model.test['reason']}."))
    return blocks


def _blocks(ratings: Ratings, alpha: float, questions: dict[str, SliderQuestion], figure: str) -> list[Block]:
    summary = []
    for q, sq in questions.items():
        best, worst = sq.ranking[0], sq.ranking[-1]
        med = dict(zip(sq.summary["condition"], sq.summary["median"], strict=True))
        summary.append(
            f"{q}: among the systems, medians range from {_num(med[worst])} ({worst}) to {_num(med[best])} "
            f"({best}); {int(sq.wilcoxon['significant'].sum())} of {len(sq.wilcoxon)} pairs differ "
            f"significantly (Holm, alpha = {fmt_p(alpha)})."
        )
    references = ", ".join(ratings.references) or "none"
    blocks = [
        Block("h1", "Slider study (HEMVIP / GENEA): statistics report"),
        Block("h2", "Design and data"),
        Block(
            "ul",
            items=(
                f"Source: {ratings.source}; design from {ratings.design.source}.",
                f"Protocol: sliders, ratings {ratings.scale.describe()}; conditions "
                f"{', '.join(ratings.conditions)}; hidden references (analysed, not ranked): {references}.",
                f"Participants analysed: n = {ratings.n_participants}; {exclusion_text(ratings)}.",
                "Per condition: median with its confidence interval from order statistics and mean with its "
                f"t interval, both at {100 * (1 - alpha):g} % (alpha = {fmt_p(alpha)}, as GENEA).",
                f"Pairwise: {WILCOXON} over all pairs at alpha = {fmt_p(alpha)} (GENEA's procedure).",
                f"Labelled alternative: {RM_LABEL}, where every participant rated every condition.",
            ),
        ),
        Block("h2", "Summary"),
        Block("ul", items=tuple(summary)),
        Block("img", text=figure, items=("box plots per condition and significance matrices",)),
        Block(
            "p",
            "Figure: left, the ratings per condition as box plots (box: quartiles; whiskers: 1.5 IQR; "
            f"notch band: the median's {100 * (1 - alpha):g} % CI; diamond: mean), systems sorted by "
            "median, references first in grey. Right, the significance matrix in the same order: a cell is "
            "green where the row's condition is rated significantly higher than the column's, red where "
            "lower, blank where the difference is not significant (Holm).",
        ),
    ]
    for sq in questions.values():
        blocks.extend(_question_blocks(ratings, alpha, sq))
    blocks.append(Block("h2", "Software"))
    blocks.append(Block("ul", items=tuple(f"{k} {v}" for k, v in software_versions().items())))
    return blocks


def sliders_report(ratings: Ratings, options: ReportOptions) -> Report:
    alpha, questions = analyse_sliders(ratings, options)
    return Report(
        results=_json(ratings, alpha, questions),
        tables=stack({q: sq.tables() for q, sq in questions.items()}),
        blocks=lambda figure: _blocks(ratings, alpha, questions, figure),
        figure=lambda: draw_sliders_figure(ratings, questions, alpha=alpha),
    )
