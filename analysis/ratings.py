"""Reading and validating the ratings export (docs/export.md): a CSV file or the study database's view.

First step of the analysis: the validated, exclusion-applied long DataFrame goes on to analysis.results.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.stats import DEFAULT_CONDITION_ORDER

EXPORT_COLUMNS = (
    "participant_id",
    "list_id",
    "trial_index",
    "utterance_id",
    "position",
    "condition",
    "question",
    "rating",
    "response_time_ms",
    "submitted_at",
    "excluded",
)
POSITIONS = ("left", "centre", "right")
RATING_MIN, RATING_MAX = 1, 7
EXPORT_VIEW = "ratings_export"
# a CSV's first data row is line 2 of the file (line 1 is the header)
_CSV_FIRST_LINE = 2
_TRUE = {"true", "1", "t", "yes"}
_FALSE = {"false", "0", "f", "no"}


class RatingsError(ValueError):
    """The ratings export is not what docs/export.md describes."""


@dataclass(frozen=True)
class Ratings:
    """A validated export: `data` holds the included participants' rows only.

    data columns: participant_id, utterance_id, position, question (categoricals of their texts),
    trial_index (int), condition (ordered categorical in analysis order), rating (int 1..7).
    """

    data: pd.DataFrame
    source: str
    conditions: tuple[str, ...]
    questions: tuple[str, ...]
    n_rows: int
    participants: tuple[str, ...]
    excluded_participants: tuple[str, ...]
    n_rows_excluded: int

    @property
    def n_participants(self) -> int:
        return len(self.participants)


class _Locator:
    """Names a row the way the user can find it: a CSV line number or a 1-based row of the query."""

    def __init__(self, source: str, *, csv: bool) -> None:
        self.source = source
        self.csv = csv

    def __call__(self, index: int) -> str:
        if self.csv:
            return f"{self.source}:{index + _CSV_FIRST_LINE}"
        return f"{self.source}: row {index + 1}"


def read_ratings(path: str | Path, *, conditions: tuple[str, ...] | None = None) -> Ratings:
    """Read and validate a ratings CSV written by `flask --app study export` (see validate_ratings)."""
    path = Path(path)
    try:
        # everything as text: validate_ratings parses each column itself so that it can name the bad line
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, encoding="utf-8")
    except FileNotFoundError:
        raise RatingsError(f"{path}: no such file") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise RatingsError(f"{path}: not a readable UTF-8 CSV ({exc})") from None
    return validate_ratings(raw, source=str(path), conditions=conditions, csv_lines=True)


def read_ratings_db(
    url: str, *, view: str = EXPORT_VIEW, conditions: tuple[str, ...] | None = None
) -> Ratings:
    """Read and validate the study database's `ratings_export` view (the same rows as the CSV export)."""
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
    query = (
        f"SELECT * FROM {view} ORDER BY participant_id, trial_index,"
        " CASE position WHEN 'left' THEN 0 WHEN 'centre' THEN 1 ELSE 2 END, question"
    )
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
    return validate_ratings(raw, source=source, conditions=conditions, csv_lines=False)


class _Column:
    """One export column as codes into its distinct stripped texts: parsing touches each text once."""

    def __init__(self, values: pd.Series) -> None:
        codes, uniques = pd.factorize(values, use_na_sentinel=True)
        # a missing value (code -1) reads as the empty text, the last entry
        texts = np.array([str(u).strip() for u in uniques] + [""], dtype=object)
        text_codes, distinct = pd.factorize(texts)
        self.codes = text_codes[codes]  # (rows,) index into self.texts
        self.texts = np.asarray(distinct, dtype=object)

    def text_at(self, row: int) -> str:
        return str(self.texts[self.codes[row]])

    def categorical(self, *, ordered_as: list[str] | None = None) -> pd.Categorical:
        cats = pd.Categorical.from_codes(self.codes, categories=pd.Index(self.texts, dtype=object))
        if ordered_as is not None:
            return cats.set_categories(ordered_as, ordered=True)
        return cats.remove_unused_categories()


def _fail_rows(bad: np.ndarray, locate: _Locator, what: str, column: _Column) -> None:
    where = np.flatnonzero(bad)
    if len(where) == 0:
        return
    first = int(where[0])
    more = f"; {len(where)} of {len(bad)} rows are like this" if len(where) > 1 else ""
    raise RatingsError(f"{locate(first)}: {what} {column.text_at(first)!r}{more}")


def _parse_int(column: _Column, name: str, locate: _Locator) -> np.ndarray:
    number = pd.to_numeric(pd.Series(column.texts, dtype=object), errors="coerce").to_numpy(dtype=float)
    bad_text = np.isnan(number) | (np.nan_to_num(number) % 1 != 0)
    _fail_rows(bad_text[column.codes], locate, f"{name} is not an integer:", column)
    return np.nan_to_num(number).astype("int64")[column.codes]


def _parse_bool(column: _Column, locate: _Locator) -> np.ndarray:
    lower = np.array([t.lower() for t in column.texts], dtype=object)
    is_true = np.isin(lower, list(_TRUE))
    known = is_true | np.isin(lower, list(_FALSE))
    _fail_rows(~known[column.codes], locate, "excluded is not true or false:", column)
    return is_true[column.codes]


def _check_allowed(column: _Column, allowed: tuple[str, ...], name: str, locate: _Locator, hint: str) -> None:
    ok = np.isin(column.texts, list(allowed))
    bad = ~ok[column.codes]
    where = np.flatnonzero(bad)
    if len(where):
        unknown = sorted(str(t) for t, good in zip(column.texts, ok, strict=True) if not good)
        raise RatingsError(
            f"{locate(int(where[0]))}: {name} {column.text_at(int(where[0]))!r} is not one of "
            f"{', '.join(allowed)} ({len(where)} rows; unknown values "
            f"{', '.join(map(repr, unknown[:5]))}){hint}"
        )


def _first_appearance(values: pd.Series) -> tuple[str, ...]:
    codes = values.cat.codes.to_numpy()
    first = pd.Series(np.arange(len(codes))).groupby(codes).min()
    return tuple(str(values.cat.categories[c]) for c in first.sort_values().index)


def validate_ratings(
    raw: pd.DataFrame,
    *,
    source: str = "ratings",
    conditions: tuple[str, ...] | None = None,
    csv_lines: bool = False,
) -> Ratings:
    """Check an export against docs/export.md, apply its exclusions, and order the conditions.

    conditions: the conditions the study has, in analysis order; by default original, predicted,
    mismatched (any subset of at least 2 may occur). A condition outside them is an error; so are
    missing columns, empty ids, ratings that are not integers in 1..7, positions other than left, centre,
    right, excluded values other than true/false, a participant marked both excluded and not, the same
    answer given twice, and an included participant without a rating for some question x condition.
    Errors name the CSV line (csv_lines=True) or 1-based row and the value found. Extra columns are ignored.
    """
    locate = _Locator(source, csv=csv_lines)
    missing = [c for c in EXPORT_COLUMNS if c not in raw.columns]
    if missing:
        raise RatingsError(
            f"{source}: missing columns {', '.join(missing)}; the export has {', '.join(EXPORT_COLUMNS)}"
        )
    if len(raw) == 0:
        raise RatingsError(f"{source}: the export has a header but no rows")
    raw = raw.reset_index(drop=True)
    cols = {
        c: _Column(raw[c]) for c in ("participant_id", "utterance_id", "position", "condition", "question")
    }
    for name, column in cols.items():
        empty = column.texts == ""
        _fail_rows(empty[column.codes], locate, f"{name} is empty:", column)
    trial_index = _parse_int(_Column(raw["trial_index"]), "trial_index", locate)
    rating_column = _Column(raw["rating"])
    rating = _parse_int(rating_column, "rating", locate)
    outside = (rating < RATING_MIN) | (rating > RATING_MAX)
    _fail_rows(outside, locate, f"rating outside {RATING_MIN}..{RATING_MAX}:", rating_column)
    excluded = _parse_bool(_Column(raw["excluded"]), locate)
    _check_allowed(cols["position"], POSITIONS, "position", locate, "")
    allowed = tuple(conditions) if conditions is not None else DEFAULT_CONDITION_ORDER
    if len(set(allowed)) != len(allowed):
        raise RatingsError(f"conditions {', '.join(allowed)} name a condition twice")
    hint = "" if conditions is not None else "; name the study's conditions (--conditions) to analyse others"
    _check_allowed(cols["condition"], allowed, "condition", locate, hint)

    data = pd.DataFrame(
        {
            "participant_id": cols["participant_id"].categorical(),
            "trial_index": trial_index,
            "utterance_id": cols["utterance_id"].categorical(),
            "position": cols["position"].categorical(),
            "condition": cols["condition"].categorical(ordered_as=list(allowed)),
            "question": cols["question"].categorical(),
            "rating": rating,
            "excluded": excluded,
        }
    )
    pcode = cols["participant_id"].codes
    n_people = len(cols["participant_id"].texts)
    rows_per_person = np.bincount(pcode, minlength=n_people)
    excluded_rows = np.bincount(pcode, weights=excluded, minlength=n_people)
    mixed = (excluded_rows > 0) & (excluded_rows < rows_per_person)
    if mixed.any():
        rows = np.flatnonzero(pcode == np.flatnonzero(mixed)[0])
        first, other = int(rows[0]), int(rows[np.flatnonzero(excluded[rows] != excluded[rows[0]])[0]])
        state = "excluded" if excluded[other] else "not excluded"
        raise RatingsError(
            f"{locate(other)}: participant {cols['participant_id'].text_at(other)} is marked {state} here "
            f"but not at {locate(first)}; exclusion is per participant"
        )
    # one integer per (participant, trial, position, question): an answer given twice repeats it
    tcode, tvalues = pd.factorize(trial_index)
    answer = pcode.astype(np.int64)
    for codes, size in (
        (tcode, len(tvalues)),
        (cols["position"].codes, len(cols["position"].texts)),
        (cols["question"].codes, len(cols["question"].texts)),
    ):
        answer = answer * size + codes
    dup = pd.Series(answer).duplicated(keep="first").to_numpy()
    if dup.any():
        first = int(np.flatnonzero(dup)[0])
        raise RatingsError(
            f"{locate(first)}: participant {cols['participant_id'].text_at(first)} answered "
            f"{cols['question'].text_at(first)} for trial {trial_index[first]} at "
            f"{cols['position'].text_at(first)} twice ({int(dup.sum())} duplicate rows)"
        )

    excluded_ids = tuple(sorted(str(t) for t in cols["participant_id"].texts[excluded_rows > 0]))
    kept = data[~excluded].drop(columns="excluded").reset_index(drop=True)
    n_rows_excluded = int(excluded.sum())
    if len(kept) == 0:
        raise RatingsError(f"{source}: all {len(excluded_ids)} participants are excluded; nothing to analyse")
    for name in ("participant_id", "utterance_id", "position", "question"):
        kept[name] = kept[name].cat.remove_unused_categories()
    observed = set(kept["condition"].cat.remove_unused_categories().cat.categories)
    present = [c for c in allowed if c in observed]
    if len(present) < 2:
        raise RatingsError(
            f"{source}: the included participants rated {len(present)} condition(s) ({', '.join(present)}); "
            "comparing conditions needs at least 2"
        )
    kept["condition"] = kept["condition"].cat.set_categories(present, ordered=True)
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
    )
