"""Every table for every question of a validated export, and their JSON form (results.json).

Takes analysis.ratings.Ratings, calls analysis.stats (and analysis.ordinal); analysis.render and
analysis.figure turn the result into the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd
from tqdm import tqdm

from analysis import stats
from analysis.document import input_summary, records, software_versions
from analysis.ordinal import ModelResult, ordinal_model
from analysis.protocols import SIDE_BY_SIDE
from analysis.ratings import Ratings

ALL_RATINGS_DESIGN = (
    "between-subjects one-way ANOVA on all ratings, each rating treated as an independent observation "
    "(not the paper's analysis)"
)
PAPER_ANALYSIS = (
    "one-way ANOVA on the participant x condition means of each question and Bonferroni-corrected "
    "t-tests with pooled SD on the same means (Takeuchi et al. 2017, section 6.2); secondary to the "
    "repeated-measures analysis"
)


@dataclass(frozen=True)
class QuestionResults:
    """The tables of one question; each DataFrame's columns are documented in analysis.stats."""

    question: str
    descriptives: pd.DataFrame  # over participant means (the unit of the primary analysis)
    descriptives_ratings: pd.DataFrame  # over all ratings
    rm_anova: pd.DataFrame  # primary: repeated-measures ANOVA on participant means
    pairwise_t: pd.DataFrame  # primary follow-up: paired t-tests, Bonferroni
    friedman: pd.DataFrame
    wilcoxon: pd.DataFrame
    paper_oneway_anova: pd.DataFrame  # the paper's: one-way ANOVA on the participant x condition means
    paper_pairwise_t: pd.DataFrame  # the paper's follow-up: pooled-SD t-tests on the same means, Bonferroni
    all_ratings_anova: pd.DataFrame  # comparison only: one-way ANOVA on all ratings as if independent
    all_ratings_pairwise_t: pd.DataFrame  # its follow-up: pooled-SD t-tests on all ratings, Bonferroni
    ordinal: ModelResult | None = None

    def tables(self) -> dict[str, pd.DataFrame]:
        """The tables by their results.json key."""
        out = {
            "descriptives": self.descriptives,
            "descriptives_ratings": self.descriptives_ratings,
            "rm_anova": self.rm_anova,
            "pairwise_t": self.pairwise_t,
            "friedman": self.friedman,
            "wilcoxon": self.wilcoxon,
            "paper_oneway_anova": self.paper_oneway_anova,
            "paper_pairwise_t": self.paper_pairwise_t,
            "all_ratings_anova": self.all_ratings_anova,
            "all_ratings_pairwise_t": self.all_ratings_pairwise_t,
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


def analyse_question(
    long: pd.DataFrame, *, question: str, engine: stats.Engine = "pingouin", ordinal: bool = False
) -> QuestionResults:
    """All tables for one question's rows (columns participant_id, condition, rating[, utterance_id])."""
    means = stats.participant_means(long)
    return QuestionResults(
        question=question,
        descriptives=stats.descriptives(long, unit="participant", means=means),
        descriptives_ratings=stats.descriptives(long, unit="rating"),
        rm_anova=stats.rm_anova(long, engine=engine, means=means),
        pairwise_t=stats.pairwise_t(long, engine=engine, means=means),
        friedman=stats.friedman(long, means=means),
        wilcoxon=stats.wilcoxon(long, means=means),
        paper_oneway_anova=stats.paper_oneway_anova(long, means=means),
        paper_pairwise_t=stats.paper_pairwise_t(long, means=means),
        all_ratings_anova=stats.oneway_anova(long, design=ALL_RATINGS_DESIGN),
        all_ratings_pairwise_t=stats.pairwise_between(long),
        ordinal=ordinal_model(long) if ordinal else None,
    )


def analyse(
    ratings: Ratings,
    *,
    engine: stats.Engine = "pingouin",
    ordinal: bool = False,
    disable_progress: bool | None = True,
) -> StudyResults:
    """Analyse every question of a validated export (questions in order of appearance).

    disable_progress is tqdm's `disable`: True draws no bar, None draws one only when stderr is a terminal.
    """
    data = ratings.data
    questions = {}
    for q in tqdm(ratings.questions, desc="questions", disable=disable_progress):
        rows = data[data["question"] == q]
        questions[q] = analyse_question(rows, question=q, engine=engine, ordinal=ordinal)
    return StudyResults(ratings=ratings, questions=questions, engine=engine, software=software_versions())


# tables with a single row are stored as an object, the others as a list of rows
_SINGLE_ROW = ("rm_anova", "friedman", "paper_oneway_anova", "all_ratings_anova")


def to_json_dict(results: StudyResults) -> dict:
    """results.json: design and input summary, software, and questions.<Q>.<table>."""
    r = results.ratings
    questions = {}
    for q, qr in results.questions.items():
        entry = {}
        for key, table in qr.tables().items():
            rows = records(table)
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
            "protocol": SIDE_BY_SIDE,
            "within": "condition",
            "conditions": list(r.conditions),
            "questions": list(r.questions),
            "unit_of_primary_analysis": "participant x condition mean of each question",
            "engine": results.engine,
            "multiple_comparisons": "Bonferroni over all pairs of conditions within a question",
            "paper_analysis": PAPER_ANALYSIS,
        },
        "input": input_summary(r),
        "software": results.software,
        "questions": questions,
    }
