"""The export's columns parsed once per distinct text, with errors that name the CSV line or database row.

Used by analysis.ratings to check an export; each failure raises RatingsError with the value found.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError

# a CSV's first data row is line 2 of the file (line 1 is the header)
_CSV_FIRST_LINE = 2
_TRUE = {"true", "1", "t", "yes"}
_FALSE = {"false", "0", "f", "no"}


class RatingsError(AnalysisError):
    """The ratings export is not what docs/export.md describes."""


class Locator:
    """Names a row the way the user can find it: a CSV line number or a 1-based row of the query."""

    def __init__(self, source: str, *, csv: bool) -> None:
        self.source = source
        self.csv = csv

    def __call__(self, index: int) -> str:
        if self.csv:
            return f"{self.source}:{index + _CSV_FIRST_LINE}"
        return f"{self.source}: row {index + 1}"


class Column:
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


def fail_rows(bad: np.ndarray, locate: Locator, what: str, column: Column) -> None:
    where = np.flatnonzero(bad)
    if len(where) == 0:
        return
    first = int(where[0])
    more = f"; {len(where)} of {len(bad)} rows are like this" if len(where) > 1 else ""
    raise RatingsError(f"{locate(first)}: {what} {column.text_at(first)!r}{more}")


def parse_int(column: Column, name: str, locate: Locator) -> np.ndarray:
    number = pd.to_numeric(pd.Series(column.texts, dtype=object), errors="coerce").to_numpy(dtype=float)
    bad_text = np.isnan(number) | (np.nan_to_num(number) % 1 != 0)
    fail_rows(bad_text[column.codes], locate, f"{name} is not an integer:", column)
    return np.nan_to_num(number).astype("int64")[column.codes]


def parse_bool(column: Column, locate: Locator) -> np.ndarray:
    lower = np.array([t.lower() for t in column.texts], dtype=object)
    is_true = np.isin(lower, list(_TRUE))
    known = is_true | np.isin(lower, list(_FALSE))
    fail_rows(~known[column.codes], locate, "excluded is not true or false:", column)
    return is_true[column.codes]


def check_allowed(
    column: Column,
    allowed: tuple[str, ...],
    name: str,
    locate: Locator,
    hint: str = "",
    *,
    ok: np.ndarray | None = None,
    expected: str | None = None,
) -> None:
    """Fail on the first row whose text is not in `allowed` (or, given `ok` per distinct text, not ok)."""
    ok = np.isin(column.texts, list(allowed)) if ok is None else np.asarray(ok, dtype=bool)
    bad = ~ok[column.codes]
    where = np.flatnonzero(bad)
    if len(where):
        unknown = sorted(str(t) for t, good in zip(column.texts, ok, strict=True) if not good)
        raise RatingsError(
            f"{locate(int(where[0]))}: {name} {column.text_at(int(where[0]))!r} is not one of "
            f"{expected or ', '.join(allowed)} ({len(where)} rows; unknown values "
            f"{', '.join(map(repr, unknown[:5]))}){hint}"
        )
