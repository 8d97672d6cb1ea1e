"""The file contracts between the three packages: the columns each side uses are the documented ones."""

from __future__ import annotations

import re
from pathlib import Path

from analysis import ratings as analysis_ratings
from study import export as study_export

REPO = Path(__file__).resolve().parents[1]


def _documented_columns() -> tuple[str, ...]:
    """Column names from the table of docs/export.md, in order."""
    text = (REPO / "docs" / "export.md").read_text(encoding="utf-8")
    return tuple(re.findall(r"^\| `([a-z_]+)` \|", text, flags=re.MULTILINE))


def test_export_columns_are_the_documented_ones_on_both_sides():
    documented = _documented_columns()
    assert documented[:2] == ("participant_id", "list_id")
    assert len(documented) == 11
    assert tuple(study_export.EXPORT_COLUMNS) == documented
    assert tuple(analysis_ratings.EXPORT_COLUMNS) == documented
