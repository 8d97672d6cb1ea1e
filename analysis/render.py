"""APA-style numbers and sentences, and the report as Markdown and HTML from one list of blocks.

Turns analysis.results.StudyResults into report.md / report.html for analysis/report.py.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

import pandas as pd

from analysis.figure import BRACKETS, ERROR_BARS
from analysis.results import QuestionResults, StudyResults

P_COLUMNS = ("p", "p_bonf", "p_gg", "mauchly_p")
INT_COLUMNS = ("n", "k", "df1", "df2", "n_nonzero")


def fmt_p(p: float) -> str:
    """APA p value without the 'p': '< .001', '.012', '> .999'."""
    if p is None or not math.isfinite(p):
        return "n/a"
    if p < 0.001:
        return "< .001"
    if p > 0.999:
        return "> .999"
    return f"{p:.3f}".lstrip("0")


def p_clause(p: float, name: str = "p") -> str:
    """'p < .001' or 'p = .012'."""
    text = fmt_p(p)
    return f"{name} {text}" if text[0] in "<>" else f"{name} = {text}"


def fmt_df(df: float) -> str:
    """Integral degrees of freedom as integers, corrected ones with two decimals."""
    return str(int(round(df))) if abs(df - round(df)) < 1e-9 else f"{df:.2f}"


def fmt_unit(value: float) -> str:
    """A statistic bounded by 1 (eta squared, epsilon, W) without the leading zero."""
    text = f"{value:.2f}"
    return text.replace("0.", ".", 1) if abs(value) < 1 else text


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


def friedman_sentence(row: pd.Series) -> str:
    return (
        f"\u03c7\u00b2({fmt_df(row['df'])}) = {row['chi2']:.2f}, {p_clause(row['p'])}, "
        f"Kendall's W = {fmt_unit(row['kendall_w'])}"
    )


def _cell(column: str, value: object) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if column in P_COLUMNS:
        return fmt_p(float(value))
    if column in INT_COLUMNS or column == "df":
        return fmt_df(float(value))
    if isinstance(value, int | bool):
        return str(value)
    return f"{float(value):.3f}"


@dataclass(frozen=True)
class Block:
    """One piece of the report: kind is h1, h2, h3, p, ul, table or img."""

    kind: str
    text: str = ""
    items: tuple[str, ...] = ()
    table: pd.DataFrame | None = None


def _question_blocks(q: str, qr: QuestionResults) -> list[Block]:
    rm = qr.rm_anova.iloc[0]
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
        Block("h3", "The paper's analysis: between-subjects one-way ANOVA on all ratings"),
        Block(
            "p",
            f"Treating each of the {int(qr.oneway_anova.iloc[0]['n'])} ratings as an independent observation "
            f"(as the paper's analysis does): {oneway_sentence(qr.oneway_anova.iloc[0])}. This ignores that "
            "each participant gave many ratings, so its df and p overstate the evidence; the "
            "repeated-measures analysis above is the one to report.",
        ),
        Block("table", table=qr.oneway_anova.drop(columns="design")),
        Block(
            "p", "Pairwise t-tests on all ratings with pooled SD (R's pairwise.t.test default), Bonferroni:"
        ),
        Block("table", table=qr.pairwise_between),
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
    excluded = (
        f"{len(r.excluded_participants)} participants excluded by the study's rules "
        f"({', '.join(r.excluded_participants)}), {r.n_rows_excluded} of {r.n_rows} rows dropped"
        if r.excluded_participants
        else f"no participant excluded (all {r.n_rows} rows analysed)"
    )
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
                "The paper's analysis (between-subjects one-way ANOVA on all ratings) is shown, labelled, "
                "for comparison only.",
                f"Computed with engine '{results.engine}' for the ANOVA and paired t-tests.",
            ),
        ),
        Block("h2", "Summary"),
        Block("ul", items=tuple(summary)),
        Block("img", text=figure),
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


def _markdown_table(table: pd.DataFrame) -> str:
    header = "| " + " | ".join(map(str, table.columns)) + " |"
    rule = "|" + "|".join("---" for _ in table.columns) + "|"
    rows = [
        "| " + " | ".join(_cell(c, v) for c, v in zip(table.columns, row, strict=True)) + " |"
        for row in table.itertuples(index=False)
    ]
    return "\n".join([header, rule, *rows])


def to_markdown(blocks: list[Block]) -> str:
    out = []
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            out.append("#" * int(b.kind[1]) + " " + b.text)
        elif b.kind == "p":
            out.append(b.text)
        elif b.kind == "ul":
            out.append("\n".join(f"- {item}" for item in b.items))
        elif b.kind == "table":
            out.append(_markdown_table(b.table))
        elif b.kind == "img":
            out.append(f"![figure]({b.text})")
    return "\n\n".join(out) + "\n"


_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;line-height:1.45}"
    "table{border-collapse:collapse;margin:.5rem 0 1rem;font-size:.9rem}"
    "th,td{border-bottom:1px solid #ccc;padding:.2rem .6rem;text-align:right}"
    "th:first-child,td:first-child{text-align:left}img{max-width:100%}"
)


def to_html(blocks: list[Block], *, title: str = "Perceptual study: statistics report") -> str:
    out = [
        f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
        f"<style>{_CSS}</style></head><body>",
    ]
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            out.append(f"<{b.kind}>{html.escape(b.text)}</{b.kind}>")
        elif b.kind == "p":
            out.append(f"<p>{html.escape(b.text)}</p>")
        elif b.kind == "ul":
            out.append("<ul>" + "".join(f"<li>{html.escape(i)}</li>" for i in b.items) + "</ul>")
        elif b.kind == "table":
            head = "".join(f"<th>{html.escape(str(c))}</th>" for c in b.table.columns)
            body = "".join(
                "<tr>"
                + "".join(
                    f"<td>{html.escape(_cell(c, v))}</td>" for c, v in zip(b.table.columns, row, strict=True)
                )
                + "</tr>"
                for row in b.table.itertuples(index=False)
            )
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif b.kind == "img":
            out.append(f"<img src='{html.escape(b.text)}' alt='mean rating per condition and question'>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
