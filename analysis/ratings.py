"""Reading and validating the ratings export (docs/export.md): a CSV file or the study database's view.

First step of the analysis: the validated, exclusion-applied long DataFrame goes on to the protocol's
statistics (analysis.results for side-by-side, analysis.sliders_report, analysis.pairwise_report).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.columns import Column, Locator, RatingsError, check_allowed, fail_rows, parse_bool, parse_int
from analysis.protocols import (
    OTHER_CONDITION,
    PAIRWISE,
    SIDE_BY_SIDE,
    SLIDERS,
    Design,
    Scale,
    dictionary_path,
    position_order_sql,
    positions_text,
    positions_valid,
    read_dictionary,
)
from analysis.stats.core import DEFAULT_CONDITION_ORDER
from contracts import EXPORT_COLUMNS

EXPORT_VIEW = "ratings_export"
# other_condition is read only from pairwise exports: an export of another protocol may lack it
REQUIRED_COLUMNS = tuple(c for c in EXPORT_COLUMNS if c != OTHER_CONDITION)
_ID_COLUMNS = ("participant_id", "utterance_id", "position", "condition", "question")

__all__ = ["EXPORT_COLUMNS", "EXPORT_VIEW", "Ratings", "RatingsError", "read_ratings", "read_ratings_db",
           "validate_ratings"]  # fmt: skip


@dataclass(frozen=True)
class Ratings:
    """A validated export: `data` holds the included participants' rows only.

    data columns: participant_id, utterance_id, position, question (categoricals of their texts),
    trial_index (int), condition (ordered categorical in analysis order), rating (int on design.scale),
    and for pairwise exports other_condition (categorical with the same categories as condition).
    """

    data: pd.DataFrame
    source: str
    conditions: tuple[str, ...]
    questions: tuple[str, ...]
    n_rows: int
    participants: tuple[str, ...]
    excluded_participants: tuple[str, ...]
    n_rows_excluded: int
    design: Design = field(default_factory=Design)

    @property
    def n_participants(self) -> int:
        return len(self.participants)

    @property
    def protocol(self) -> str:
        return self.design.protocol

    @property
    def scale(self) -> Scale:
        return self.design.scale

    @property
    def references(self) -> tuple[str, ...]:
        """The hidden reference conditions present in the data (analysed, not ranked)."""
        return tuple(c for c in self.conditions if c in self.design.reference_conditions)

    def conditions_of(self, question: str) -> tuple[str, ...]:
        """The conditions rated on `question`, in analysis order: those of the groups that ask it (a study
        of several groups, each with its own conditions and question), else all of them."""
        shown = self.design.question_conditions(question)
        return self.conditions if shown is None else tuple(c for c in self.conditions if c in shown)

    def question_data(self, question: str) -> pd.DataFrame:
        """The rows of one question, `condition` (and `other_condition`) categorical over exactly
        conditions_of(question), so that its codes index that tuple."""
        rows = self.data[self.data["question"] == question].copy()
        shown = list(self.conditions_of(question))
        for name in ("condition", OTHER_CONDITION):
            if name in rows:
                rows[name] = rows[name].cat.set_categories(shown, ordered=True)
        return rows


def read_ratings(
    path: str | Path, *, conditions: tuple[str, ...] | None = None, design: Design | None = None
) -> Ratings:
    """Read and validate a ratings CSV written by `flask --app study export` (see validate_ratings).

    design: the study's protocol, scale and conditions; by default read from X.dictionary.json beside
    X.csv when there is one, else the paper's side-by-side design.
    """
    path = Path(path)
    try:
        # everything as text: validate_ratings parses each column itself so that it can name the bad line
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, encoding="utf-8")
    except FileNotFoundError:
        raise RatingsError(f"{path}: no such file") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise RatingsError(f"{path}: not a readable UTF-8 CSV ({exc})") from None
    if design is None:
        beside = dictionary_path(path)
        design = read_dictionary(beside) if beside.is_file() else Design()
    return validate_ratings(raw, source=str(path), conditions=conditions, csv_lines=True, design=design)


def read_ratings_db(
    url: str,
    *,
    view: str = EXPORT_VIEW,
    conditions: tuple[str, ...] | None = None,
    design: Design | None = None,
) -> Ratings:
    """Read and validate the study database's `ratings_export` view (the same rows as the CSV export)."""
    # imported here: only this route needs SQLAlchemy, and CSV readers need not pay for it
    from sqlalchemy import create_engine, text
    from sqlalchemy.exc import SQLAlchemyError

    if not view.isidentifier():
        raise RatingsError(f"view name {view!r} is not a plain SQL identifier")
    try:
        engine = create_engine(url)
    except (SQLAlchemyError, ValueError, ImportError) as exc:
        # the URL may hold a password: name only its scheme
        scheme = url.split("://", 1)[0]
        raise RatingsError(f"cannot open a {scheme}:// database: {exc.__class__.__name__}: {exc}") from None
    # the study's export sorts the same way, so "row N" here is line N + 1 of its CSV
    query = f"SELECT * FROM {view} ORDER BY participant_id, trial_index, {position_order_sql()}, question"
    try:
        with engine.connect() as conn:
            raw = pd.read_sql(text(query), conn)
    except (SQLAlchemyError, pd.errors.DatabaseError) as exc:
        raise RatingsError(
            f"{engine.url.render_as_string(hide_password=True)}: cannot read view {view}: "
            f"{exc.__class__.__name__}: {str(exc).splitlines()[0]}"
        ) from None
    finally:
        engine.dispose()
    source = f"{engine.url.render_as_string(hide_password=True)} view {view}"
    return validate_ratings(
        raw, source=source, conditions=conditions, csv_lines=False, design=design or Design()
    )


def _first_appearance(values: pd.Series) -> tuple[str, ...]:
    codes = values.cat.codes.to_numpy()
    first = pd.Series(np.arange(len(codes))).groupby(codes).min()
    return tuple(str(values.cat.categories[c]) for c in first.sort_values().index)


def _allowed_conditions(
    conditions: tuple[str, ...] | None, design: Design, observed: np.ndarray
) -> tuple[tuple[str, ...], str]:
    """The study's conditions in analysis order, and the hint an unknown condition's error gives."""
    if conditions is not None:
        return tuple(conditions), ""
    if design.conditions is not None:
        return design.conditions, f" (the conditions of {design.source})"
    if design.protocol == SIDE_BY_SIDE:
        return DEFAULT_CONDITION_ORDER, "; name the study's conditions (--conditions) to analyse others"
    # sliders and pairwise studies without a dictionary: the conditions the data name, sorted
    return tuple(sorted({str(t) for t in observed if t != ""})), ""


def _check_unique(
    keys: list[tuple[np.ndarray, int]], locate: Locator, what: str, cols: dict[str, Column], trial: np.ndarray
) -> None:
    """Fail on the first row repeating an earlier row's combination of the coded columns in `keys`."""
    key = np.zeros(len(trial), dtype=np.int64)
    for codes, size in keys:
        key = key * size + codes
    dup = pd.Series(key).duplicated(keep="first").to_numpy()
    if dup.any():
        first = int(np.flatnonzero(dup)[0])
        raise RatingsError(
            f"{locate(first)}: participant {cols['participant_id'].text_at(first)} answered "
            f"{cols['question'].text_at(first)} for trial {trial[first]} {what(first)} twice "
            f"({int(dup.sum())} duplicate rows)"
        )


def validate_ratings(
    raw: pd.DataFrame,
    *,
    source: str = "ratings",
    conditions: tuple[str, ...] | None = None,
    csv_lines: bool = False,
    design: Design | None = None,
) -> Ratings:
    """Check an export against docs/export.md and its design, apply its exclusions, order the conditions.

    design: protocol, scale, conditions, questions (default: the paper's side-by-side design, 1..7).
    conditions: the conditions the study has, in analysis order (overrides the design's); by default the
    design's, else original, predicted, mismatched for side-by-side and the data's own (sorted) for the
    other protocols. A condition outside them is an error; so are missing columns, empty ids, ratings
    that are not integers on the scale (0 in a forced choice), positions the protocol does not write,
    excluded values other than true/false, a participant marked both excluded and not, the same answer
    given twice, a pairwise row without a valid other_condition, and (side-by-side only: its
    repeated-measures analysis needs it) an included participant without a rating for some question x
    condition. Errors name the CSV line (csv_lines=True) or 1-based row and the value found. Extra
    columns are ignored.
    """
    design = design or Design()
    protocol, scale = design.protocol, design.scale
    locate = Locator(source, csv=csv_lines)
    required = REQUIRED_COLUMNS + ((OTHER_CONDITION,) if protocol == PAIRWISE else ())
    missing = [c for c in required if c not in raw.columns]
    if missing:
        raise RatingsError(
            f"{source}: missing columns {', '.join(missing)}; the export has {', '.join(required)}"
        )
    if len(raw) == 0:
        raise RatingsError(f"{source}: the export has a header but no rows")
    raw = raw.reset_index(drop=True)
    cols = {c: Column(raw[c]) for c in _ID_COLUMNS}
    for name, column in cols.items():
        empty = column.texts == ""
        fail_rows(empty[column.codes], locate, f"{name} is empty:", column)
    trial_index = parse_int(Column(raw["trial_index"]), "trial_index", locate)
    rating_column = Column(raw["rating"])
    rating = parse_int(rating_column, "rating", locate)
    outside = (rating < scale.min) | (rating > scale.max)
    fail_rows(outside, locate, f"rating outside {scale.min}..{scale.max}:", rating_column)
    if scale.forced_choice:
        fail_rows(rating == 0, locate, "rating 0 (no preference) in a forced choice:", rating_column)
    excluded = parse_bool(Column(raw["excluded"]), locate)
    position = cols["position"]
    ok = np.array(positions_valid(protocol, [str(t) for t in position.texts]), dtype=bool)
    check_allowed(position, (), "position", locate, ok=ok, expected=positions_text(protocol))
    allowed, hint = _allowed_conditions(conditions, design, cols["condition"].texts)
    if len(set(allowed)) != len(allowed):
        raise RatingsError(f"conditions {', '.join(allowed)} name a condition twice")
    check_allowed(cols["condition"], allowed, "condition", locate, hint)
    if design.questions:
        ids = tuple(q.id for q in design.questions)
        check_allowed(cols["question"], ids, "question", locate, f" (the questions of {design.source})")
    if design.groups:
        _check_group_conditions(cols["question"], cols["condition"], design, locate, "condition")

    data = pd.DataFrame(
        {
            "participant_id": cols["participant_id"].categorical(),
            "trial_index": trial_index,
            "utterance_id": cols["utterance_id"].categorical(),
            "position": position.categorical(),
            "condition": cols["condition"].categorical(ordered_as=list(allowed)),
            "question": cols["question"].categorical(),
            "rating": rating,
            "excluded": excluded,
        }
    )
    if protocol == PAIRWISE:
        other = Column(raw[OTHER_CONDITION])
        fail_rows(other.texts[other.codes] == "", locate, f"{OTHER_CONDITION} is empty:", other)
        check_allowed(other, allowed, OTHER_CONDITION, locate, hint)
        same = other.texts[other.codes] == cols["condition"].texts[cols["condition"].codes]
        fail_rows(same, locate, f"{OTHER_CONDITION} is the row's own condition:", other)
        if design.groups:
            _check_group_conditions(cols["question"], other, design, locate, OTHER_CONDITION)
        data[OTHER_CONDITION] = other.categorical(ordered_as=list(allowed))
    elif OTHER_CONDITION in raw.columns:
        other = Column(raw[OTHER_CONDITION])
        filled = other.texts[other.codes] != ""
        fail_rows(filled, locate, f"{OTHER_CONDITION} is set outside a pairwise export:", other)

    pcode = cols["participant_id"].codes
    n_people = len(cols["participant_id"].texts)
    rows_per_person = np.bincount(pcode, minlength=n_people)
    excluded_rows = np.bincount(pcode, weights=excluded, minlength=n_people)
    mixed = (excluded_rows > 0) & (excluded_rows < rows_per_person)
    if mixed.any():
        rows = np.flatnonzero(pcode == np.flatnonzero(mixed)[0])
        first, other_row = int(rows[0]), int(rows[np.flatnonzero(excluded[rows] != excluded[rows[0]])[0]])
        state = "excluded" if excluded[other_row] else "not excluded"
        raise RatingsError(
            f"{locate(other_row)}: participant {cols['participant_id'].text_at(other_row)} is marked {state} "
            f"here but not at {locate(first)}; exclusion is per participant"
        )
    # an answer given twice repeats (participant, trial, position, question); a pairwise trial has one
    # answer per question whatever its position, and a slider page shows a condition once
    tcode, tvalues = pd.factorize(trial_index)
    base = [(pcode.astype(np.int64), n_people), (tcode, len(tvalues))]
    question = (cols["question"].codes, len(cols["question"].texts))
    by_position = (position.codes, len(position.texts))
    if protocol == PAIRWISE:
        _check_unique([*base, question], locate, lambda r: "", cols, trial_index)
    else:
        _check_unique(
            [*base, by_position, question], locate, lambda r: f"at {position.text_at(r)}", cols, trial_index
        )
    if protocol == SLIDERS:
        by_condition = (cols["condition"].codes, len(cols["condition"].texts))
        _check_unique(
            [*base, by_condition, question],
            locate,
            lambda r: f"for condition {cols['condition'].text_at(r)}",
            cols,
            trial_index,
        )

    excluded_ids = tuple(sorted(str(t) for t in cols["participant_id"].texts[excluded_rows > 0]))
    kept = data[~excluded].drop(columns="excluded").reset_index(drop=True)
    n_rows_excluded = int(excluded.sum())
    if len(kept) == 0:
        raise RatingsError(f"{source}: all {len(excluded_ids)} participants are excluded; nothing to analyse")
    for name in ("participant_id", "utterance_id", "position", "question"):
        kept[name] = kept[name].cat.remove_unused_categories()
    observed = set(kept["condition"].cat.remove_unused_categories().cat.categories)
    if protocol == PAIRWISE:
        observed |= set(kept[OTHER_CONDITION].cat.remove_unused_categories().cat.categories)
    present = [c for c in allowed if c in observed]
    if len(present) < 2:
        raise RatingsError(
            f"{source}: the included participants rated {len(present)} condition(s) ({', '.join(present)}); "
            "comparing conditions needs at least 2"
        )
    kept["condition"] = kept["condition"].cat.set_categories(present, ordered=True)
    if protocol == PAIRWISE:
        kept[OTHER_CONDITION] = kept[OTHER_CONDITION].cat.set_categories(present, ordered=True)
    if protocol == SIDE_BY_SIDE:
        _check_complete(kept, present, source)
    # order of first appearance, as a reader of the file sees them
    questions, participants = _first_appearance(kept["question"]), _first_appearance(kept["participant_id"])
    return Ratings(
        data=kept,
        source=source,
        conditions=tuple(present),
        questions=questions,
        n_rows=len(data),
        participants=participants,
        excluded_participants=excluded_ids,
        n_rows_excluded=n_rows_excluded,
        design=design,
    )


def _check_group_conditions(
    question: Column, condition: Column, design: Design, locate: Locator, name: str
) -> None:
    """Every row's condition is one of those shown by the groups that ask its question."""
    ok = np.ones((len(question.texts), len(condition.texts)), dtype=bool)
    for i, q in enumerate(question.texts):
        shown = design.question_conditions(str(q))
        if shown is not None:
            ok[i] = [str(c) in shown for c in condition.texts]
    bad = ~ok[question.codes, condition.codes]
    where = np.flatnonzero(bad)
    if len(where):
        first = int(where[0])
        q = question.text_at(first)
        more = f"; {len(where)} of {len(bad)} rows are like this" if len(where) > 1 else ""
        raise RatingsError(
            f"{locate(first)}: {name} {condition.text_at(first)!r} on question {q!r}, which group(s) "
            f"{', '.join(design.groups_asking(q))} ask with the conditions "
            f"{', '.join(design.question_conditions(q))} only ({design.source}){more}"
        )


def _check_complete(kept: pd.DataFrame, present: list[str], source: str) -> None:
    """Every included participant rated every condition of every question (the RM analysis needs it)."""
    people, questions = kept["participant_id"].cat.categories, kept["question"].cat.categories
    cell = (
        kept["participant_id"].cat.codes.to_numpy().astype(np.int64) * len(questions)
        + kept["question"].cat.codes.to_numpy()
    ) * len(present) + kept["condition"].cat.codes.to_numpy()
    counts = np.bincount(cell, minlength=len(people) * len(questions) * len(present))
    holes = (counts == 0).reshape(len(people), len(questions), len(present))
    if holes.any():
        p, q, c = (int(i[0]) for i in np.nonzero(holes))
        raise RatingsError(
            f"{source}: participant {people[p]} has no rating of condition {present[c]} on question "
            f"{questions[q]} ({int(holes.sum())} participant x question x condition cells are empty, "
            f"{int(holes.any(axis=(1, 2)).sum())} participants); the repeated-measures analysis needs every "
            "included participant in every condition of every question (mark incomplete participants "
            "excluded in the study)"
        )
