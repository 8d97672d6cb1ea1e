"""The side-by-side study's report: APA sentences and the list of blocks, the paper's analysis labelled.

Turns analysis.results.StudyResults into the blocks that analysis.document renders as report.md / .html.
"""

from __future__ import annotations

import pandas as pd

from analysis.document import Block, exclusion_text, fmt_df, fmt_unit, p_clause
from analysis.figure import BRACKETS, ERROR_BARS
from analysis.results import QuestionResults, StudyResults

# what the paper printed (section 6.2): F(2, 19) for every question, 20 participants
PAPER_DF = (2, 19)
PAPER_F = {"Q1": 31.440, "Q2": 26.545, "Q3": 31.294}
PAPER_PARTICIPANTS = 20


def rm_sentence(row: pd.Series) -> str:
    """'F(2, 38) = 31.44, p < .001, generalised eta^2 = .45; Greenhouse-Geisser ...'."""
    text = (
        f"F({fmt_df(row['df1'])}, {fmt_df(row['df2'])}) = {row['F']:.2f}, {p_clause(row['p'])}, "
        f"\u03b7\u00b2G = {fmt_unit(row['ng2'])}"
    )
    if row["k"] > 2:
        text += (
            f"; Greenhouse-Geisser \u03b5 = {fmt_unit(row['eps_gg'])}, "
            f"F({fmt_df(row['df1'] * row['eps_gg'])}, {fmt_df(row['df2'] * row['eps_gg'])}), "
            f"{p_clause(row['p_gg'])}; Mauchly W = {fmt_unit(row['mauchly_W'])}, {p_clause(row['mauchly_p'])}"
        )
    else:
        text += " (2 conditions: sphericity holds by construction)"
    return text


def oneway_sentence(row: pd.Series) -> str:
    return (
        f"F({fmt_df(row['df1'])}, {fmt_df(row['df2'])}) = {row['F']:.2f}, {p_clause(row['p'])}, "
        f"\u03b7\u00b2 = {fmt_unit(row['eta2'])}"
    )


def t_sentence(row: pd.Series) -> str:
    return (
        f"{row['a']} vs {row['b']}: M_diff = {row['mean_diff']:.2f}, 95 % CI [{row['ci_low']:.2f}, "
        f"{row['ci_high']:.2f}], t({fmt_df(row['df'])}) = {row['t']:.2f}, "
        f"{p_clause(row['p_bonf'], 'p_bonf')}, d_z = {row['dz']:.2f}"
    )


def between_t_sentence(row: pd.Series) -> str:
    """'original vs predicted: t(57) = 3.21, p_bonf = .006' (pooled-SD t, Bonferroni)."""
    t = f"t({fmt_df(row['df'])}) = {row['t']:.2f}"
    return f"{row['a']} vs {row['b']}: {t}, {p_clause(row['p_bonf'], 'p_bonf')}"


def friedman_sentence(row: pd.Series) -> str:
    return (
        f"\u03c7\u00b2({fmt_df(row['df'])}) = {row['chi2']:.2f}, {p_clause(row['p'])}, "
        f"Kendall's W = {fmt_unit(row['kendall_w'])}"
    )


def _paper_printed(q: str) -> str:
    if q in PAPER_F:
        return f"F({PAPER_DF[0]}, {PAPER_DF[1]}) = {PAPER_F[q]:.3f}, p < .001 for {q}"
    return f"F({PAPER_DF[0]}, {PAPER_DF[1]}) for its questions Q1-Q3"


def paper_df_note(n: int, k: int) -> str:
    """Why the paper's F(2, 19) is no standard test's df, and which df this study's analyses have."""
    m = PAPER_PARTICIPANTS
    printed = ", ".join(f"{q} {f:.3f}" for q, f in PAPER_F.items())
    here = f"({k - 1}, {(k - 1) * (n - 1)}), ({k - 1}, {k * n - k}) and (1, {n - 1})"
    return (
        f"The paper printed F({PAPER_DF[0]}, {PAPER_DF[1]}) for its {m} participants and 3 conditions "
        f"({printed}). With {m} participants no standard ANOVA of that design gives df2 = {PAPER_DF[1]}: "
        f"the repeated-measures ANOVA has (2, {2 * (m - 1)}), the one-way ANOVA on the participant x "
        f"condition means (2, {3 * m - 3}), and the repeated-measures ANOVA with the lower-bound correction "
        f"(1, {m - 1}). Here, with n = {n} and k = {k}, the three are {here}. The one-way ANOVA on "
        "the means, what the paper describes, treats one participant's means as independent groups; it "
        "is reported, labelled, after the repeated-measures analysis, which stays the primary one."
    )


def _question_blocks(q: str, qr: QuestionResults) -> list[Block]:
    rm = qr.rm_anova.iloc[0]
    paper, every = qr.paper_oneway_anova.iloc[0], qr.all_ratings_anova.iloc[0]
    blocks = [
        Block("h2", f"{q}"),
        Block("h3", "Descriptives (participant means: n = participants)"),
        Block("table", table=qr.descriptives),
        Block("h3", "Primary analysis: repeated-measures one-way ANOVA on participant means"),
        Block("p", f"{q}: {rm_sentence(rm)}."),
        Block("table", table=qr.rm_anova.drop(columns="design")),
        Block("h3", "Paired t-tests on participant means, Bonferroni-corrected (d_z = t / \u221an)"),
        Block("ul", items=tuple(t_sentence(r) for _, r in qr.pairwise_t.iterrows())),
        Block("table", table=qr.pairwise_t),
        Block("h3", "Non-parametric check: Friedman test and Wilcoxon signed-rank tests (Bonferroni)"),
        Block("p", f"Friedman: {friedman_sentence(qr.friedman.iloc[0])}."),
        Block("table", table=qr.wilcoxon),
        Block(
            "h3",
            "The paper's analysis (section 6.2), secondary: one-way ANOVA on the participant x condition "
            "means, Bonferroni t-tests with pooled SD",
        ),
        Block(
            "p",
            f"{q}: {oneway_sentence(paper)} on the {int(paper['n']) * int(rm['k'])} participant x condition "
            f"means of n = {int(paper['n'])} participants, taken as independent groups (the paper reported "
            f"{_paper_printed(q)}).",
        ),
        Block("table", table=qr.paper_oneway_anova),
        Block("ul", items=tuple(between_t_sentence(r) for _, r in qr.paper_pairwise_t.iterrows())),
        Block("table", table=qr.paper_pairwise_t),
        Block("h3", "All ratings as independent observations (not the paper's analysis; comparison only)"),
        Block(
            "p",
            f"Treating each of the {int(every['n'])} ratings as an independent observation: "
            f"{oneway_sentence(every)}. This counts the ratings of one participant as many participants, "
            "so its df and p overstate the evidence; the repeated-measures analysis above is the one to "
            "report.",
        ),
        Block("table", table=qr.all_ratings_anova.drop(columns="design")),
        Block(
            "p", "Pairwise t-tests on all ratings with pooled SD (R's pairwise.t.test default), Bonferroni:"
        ),
        Block("table", table=qr.all_ratings_pairwise_t),
        Block("p", "Descriptives over all ratings (n = ratings):"),
        Block("table", table=qr.descriptives_ratings),
    ]
    if qr.ordinal is not None:
        blocks.append(Block("h3", "Ordinal model"))
        blocks.append(Block("p", f"{qr.ordinal.model}."))
        if qr.ordinal.status == "fitted":
            t = qr.ordinal.test
            blocks.append(
                Block(
                    "p",
                    f"Wald \u03c7\u00b2({t['df']}) = {t['wald_chi2']:.2f}, {p_clause(t['p'])}, n = {t['n']}.",
                )
            )
            blocks.append(Block("table", table=qr.ordinal.table))
        else:
            blocks.append(Block("p", f"Skipped: {qr.ordinal.test['reason']}."))
    return blocks


def report_blocks(results: StudyResults, *, figure: str = "figure.png") -> list[Block]:
    """The whole report, in order."""
    r = results.ratings
    excluded = exclusion_text(r)
    summary = []
    for q, qr in results.questions.items():
        worst = qr.pairwise_t.sort_values("p_bonf").iloc[-1]
        summary.append(
            f"{q}: {rm_sentence(qr.rm_anova.iloc[0])}. Largest Bonferroni p among pairs: {worst['a']} vs "
            f"{worst['b']}, {p_clause(worst['p_bonf'], 'p_bonf')}."
        )
    blocks = [
        Block("h1", "Perceptual study: statistics report"),
        Block("h2", "Design and data"),
        Block(
            "ul",
            items=(
                f"Source: {r.source}",
                "Design: within subjects; every participant rated every condition "
                f"({', '.join(r.conditions)}) on every question ({', '.join(r.questions)}).",
                f"Participants analysed: n = {r.n_participants}; {excluded}.",
                "Primary analysis: repeated-measures one-way ANOVA per question on the participant x "
                "condition mean ratings, Mauchly's test and Greenhouse-Geisser correction, generalised eta "
                "squared; paired t-tests between all pairs of conditions, Bonferroni-corrected, with d_z.",
                "Robustness: Friedman test and Wilcoxon signed-rank tests (Bonferroni) on the same means.",
                "The paper's analysis (section 6.2: one-way ANOVA on the participant x condition means and "
                "Bonferroni-corrected pooled-SD t-tests on them) is reported, labelled, as secondary; an "
                "ANOVA on all ratings as independent observations is shown for comparison only.",
                f"Computed with engine '{results.engine}' for the ANOVA and paired t-tests.",
            ),
        ),
        Block("h2", "Summary"),
        Block("ul", items=tuple(summary)),
        Block("h2", "The paper's analysis and its degrees of freedom"),
        Block("p", paper_df_note(r.n_participants, len(r.conditions))),
        Block("img", text=figure, items=("mean rating per condition and question",)),
        Block(
            "p",
            f"Figure: mean rating per condition and question. Error bars: {ERROR_BARS}. Brackets: "
            f"{BRACKETS}; * p < .05, ** p < .01, *** p < .001 (pairs without a bracket: p_bonf >= .05).",
        ),
    ]
    for q, qr in results.questions.items():
        blocks.extend(_question_blocks(q, qr))
    blocks.append(Block("h2", "Software"))
    blocks.append(Block("ul", items=tuple(f"{k} {v}" for k, v in results.software.items())))
    return blocks
