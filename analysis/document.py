"""The report's forms, shared by every protocol: APA numbers, blocks rendered as Markdown and HTML, and
tables as JSON-safe records. analysis.render and the protocol modules build the blocks; report.py writes.
"""

from __future__ import annotations

import html
import math
import platform
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import pandas as pd

from analysis.ratings import Ratings

SOFTWARE = ("numpy", "pandas", "scipy", "statsmodels", "pingouin", "matplotlib")
# columns printed as APA p values and as integers in the report's tables
P_COLUMNS = ("p", "p_bonf", "p_gg", "mauchly_p", "p_holm")
INT_COLUMNS = ("n", "k", "df1", "df2", "n_nonzero", "n_pairs", "wins", "ties", "losses", "n_ratings")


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


def cell_text(column: str, value: object) -> str:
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
    """One piece of the report: kind is h1, h2, h3, p, ul, table or img (text the file, items[0] its alt)."""

    kind: str
    text: str = ""
    items: tuple[str, ...] = ()
    table: pd.DataFrame | None = None


def _markdown_table(table: pd.DataFrame) -> str:
    header = "| " + " | ".join(map(str, table.columns)) + " |"
    rule = "|" + "|".join("---" for _ in table.columns) + "|"
    rows = [
        "| " + " | ".join(cell_text(c, v) for c, v in zip(table.columns, row, strict=True)) + " |"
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
                    f"<td>{html.escape(cell_text(c, v))}</td>"
                    for c, v in zip(b.table.columns, row, strict=True)
                )
                + "</tr>"
                for row in b.table.itertuples(index=False)
            )
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif b.kind == "img":
            alt = b.items[0] if b.items else "figure"
            out.append(f"<img src='{html.escape(b.text)}' alt='{html.escape(alt)}'>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def plain(value: object) -> object:
    """A JSON-safe scalar: numpy numbers as Python numbers, NaN and infinity as null."""
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def records(table: pd.DataFrame) -> list[dict]:
    """A table as a list of JSON-safe row dicts."""
    return [{k: plain(v) for k, v in row.items()} for row in table.to_dict(orient="records")]


def software_versions() -> dict[str, str]:
    """Versions of Python and of the packages the numbers depend on."""
    versions = {"python": platform.python_version()}
    for name in SOFTWARE:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def input_summary(r: Ratings) -> dict:
    """results.json's `input`: the source, its rows and who was analysed and excluded."""
    return {
        "source": r.source,
        "rows": r.n_rows,
        "rows_analysed": r.n_rows - r.n_rows_excluded,
        "participants_analysed": r.n_participants,
        "participants_excluded": len(r.excluded_participants),
        "excluded_participant_ids": list(r.excluded_participants),
        "rows_excluded": r.n_rows_excluded,
    }


def exclusion_text(r: Ratings) -> str:
    """The report's sentence on exclusions."""
    if r.excluded_participants:
        return (
            f"{len(r.excluded_participants)} participants excluded by the study's rules "
            f"({', '.join(r.excluded_participants)}), {r.n_rows_excluded} of {r.n_rows} rows dropped"
        )
    return f"no participant excluded (all {r.n_rows} rows analysed)"


@dataclass(frozen=True)
class ReportOptions:
    """How to analyse: the options of `analysis report` that the protocols read."""

    engine: str = "pingouin"
    ordinal: bool = False  # side-by-side: the cumulative-link model; sliders: the beta regression
    alpha: float | None = None  # None: the protocol's default (protocols.DEFAULT_ALPHA)
    n_bootstrap: int = 1000
    seed: int = 0
    disable_progress: bool | None = True


@dataclass(frozen=True)
class Report:
    """Everything a protocol's analysis hands to report.py: results.json, tables, blocks and the figure.

    tables: name -> one table, the questions stacked with a leading `question` column (tables/NAME.csv).
    blocks(figure_file) -> the report's blocks; figure() -> a matplotlib Figure (figure.png / .svg).
    """

    results: dict
    tables: dict[str, pd.DataFrame]
    blocks: Callable[[str], list[Block]]
    figure: Callable[[], Any]


def stack(per_question: dict[str, dict[str, pd.DataFrame]]) -> dict[str, pd.DataFrame]:
    """{question: {name: table}} -> {name: the tables stacked with a leading question column}."""
    stacked: dict[str, list[pd.DataFrame]] = {}
    for q, tables in per_question.items():
        for name, table in tables.items():
            stacked.setdefault(name, []).append(table.assign(question=q)[["question", *table.columns]])
    return {name: pd.concat(parts, ignore_index=True) for name, parts in stacked.items()}
