"""Every table for every question of a validated export, and their JSON form (results.json).

Takes analysis.ratings.Ratings, calls analysis.stats (and analysis.ordinal); analysis.render and
analysis.figure turn the result into the report.
"""

from __future__ import annotations

import math
import platform
from dataclasses import dataclass, field
from importlib import metadata

import pandas as pd
from tqdm import tqdm

from analysis import stats
from analysis.ordinal import OrdinalResult, ordinal_model
from analysis.ratings import Ratings

SOFTWARE = ("numpy", "pandas", "scipy", "statsmodels", "pingouin", "matplotlib")


@dataclass(frozen=True)
class QuestionResults:
    """The tables of one question; each DataFrame's columns are documented in analysis.stats."""

    question: str
    descriptives: pd.DataFrame  # over participant means (the unit of the primary analysis)
    descriptives_ratings: pd.DataFrame  # over all ratings (the paper's unit)
    oneway_anova: pd.DataFrame  # the paper's between-subjects ANOVA on all ratings
    pairwise_between: pd.DataFrame  # the paper's follow-up: pooled-SD t-tests on all ratings, Bonferroni
    rm_anova: pd.DataFrame  # primary: repeated-measures ANOVA on participant means
    pairwise_t: pd.DataFrame  # primary follow-up: paired t-tests, Bonferroni
    friedman: pd.DataFrame
    wilcoxon: pd.DataFrame
    ordinal: OrdinalResult | None = None

    def tables(self) -> dict[str, pd.DataFrame]:
        """The tables by their results.json key."""
        out = {
            "descriptives": self.descriptives,
            "descriptives_ratings": self.descriptives_ratings,
            "oneway_anova": self.oneway_anova,
            "pairwise_between": self.pairwise_between,
            "rm_anova": self.rm_anova,
            "pairwise_t": self.pairwise_t,
            "friedman": self.friedman,
            "wilcoxon": self.wilcoxon,
        }
        if self.ordinal is not None and self.ordinal.table is not None:
            out["ordinal"] = self.ordinal.table
        return out


@dataclass(frozen=True)
class StudyResults:
    """All questions of one export, with what produced them."""

    ratings: Ratings
    questions: dict[str, QuestionResults]
    engine: str
    software: dict[str, str] = field(default_factory=dict)


def software_versions() -> dict[str, str]:
    """Versions of Python and of the packages the numbers depend on."""
    versions = {"python": platform.python_version()}
    for name in SOFTWARE:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def analyse_question(
    long: pd.DataFrame, *, question: str, engine: stats.Engine = "pingouin", ordinal: bool = False
) -> QuestionResults:
    """All tables for one question's rows (columns participant_id, condition, rating[, utterance_id])."""
    means = stats.participant_means(long)
    return QuestionResults(
        question=question,
        descriptives=stats.descriptives(long, unit="participant", means=means),
        descriptives_ratings=stats.descriptives(long, unit="rating"),
        oneway_anova=stats.oneway_anova(long),
        pairwise_between=stats.pairwise_between(long, pooled_sd=True),
        rm_anova=stats.rm_anova(long, engine=engine, means=means),
        pairwise_t=stats.pairwise_t(long, engine=engine, means=means),
        friedman=stats.friedman(long, means=means),
        wilcoxon=stats.wilcoxon(long, means=means),
        ordinal=ordinal_model(long) if ordinal else None,
    )


def analyse(
    ratings: Ratings, *, engine: stats.Engine = "pingouin", ordinal: bool = False, progress: bool = False
) -> StudyResults:
    """Analyse every question of a validated export (questions in order of appearance)."""
    data = ratings.data
    questions = {}
    for q in tqdm(ratings.questions, desc="questions", disable=not progress):
        rows = data[data["question"] == q]
        questions[q] = analyse_question(rows, question=q, engine=engine, ordinal=ordinal)
    return StudyResults(ratings=ratings, questions=questions, engine=engine, software=software_versions())


def _plain(value: object) -> object:
    """A JSON-safe scalar: numpy numbers as Python numbers, NaN and infinity as null."""
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _records(table: pd.DataFrame) -> list[dict]:
    return [{k: _plain(v) for k, v in row.items()} for row in table.to_dict(orient="records")]


# tables with a single row are stored as an object, the others as a list of rows
_SINGLE_ROW = ("oneway_anova", "rm_anova", "friedman")


def to_json_dict(results: StudyResults) -> dict:
    """results.json: design and input summary, software, and questions.<Q>.<table>."""
    r = results.ratings
    questions = {}
    for q, qr in results.questions.items():
        entry = {}
        for key, table in qr.tables().items():
            rows = _records(table)
            entry[key] = rows[0] if key in _SINGLE_ROW else rows
        if qr.ordinal is not None:
            entry["ordinal_model"] = {
                "model": qr.ordinal.model,
                "status": qr.ordinal.status,
                **qr.ordinal.test,
            }
        questions[q] = entry
    return {
        "design": {
            "within": "condition",
            "conditions": list(r.conditions),
            "questions": list(r.questions),
            "unit_of_primary_analysis": "participant x condition mean of each question",
            "engine": results.engine,
            "multiple_comparisons": "Bonferroni over all pairs of conditions within a question",
        },
        "input": {
            "source": r.source,
            "rows": r.n_rows,
            "rows_analysed": r.n_rows - r.n_rows_excluded,
            "participants_analysed": r.n_participants,
            "participants_excluded": len(r.excluded_participants),
            "excluded_participant_ids": list(r.excluded_participants),
            "rows_excluded": r.n_rows_excluded,
        },
        "software": results.software,
        "questions": questions,
    }
