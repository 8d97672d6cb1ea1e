"""The ratings export contract (docs/export.md): export.schema.json's columns in order, with type, allowed
values and meaning. The study's writer and data dictionary and the analysis's reader take their columns here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from contracts.validation import load_schema, schema_problems

SCHEMA_FILE = "export.schema.json"


@dataclass(frozen=True)
class ExportColumn:
    """One column of the export as export.schema.json states it."""

    name: str
    type: str  # JSON Schema type of the value: "string" or "integer"
    meaning: str
    values: tuple[str, ...] | None = None  # the only values allowed (enum)
    examples: tuple[str, ...] | None = None  # the paper's values where the study definition decides
    minimum: int | None = None
    maximum: int | None = None
    timestamp: bool = False  # ISO 8601 UTC text (format date-time)

    def type_text(self, values: Sequence[object] | None = None, *, minimum: int | None = None,
                  maximum: int | None = None) -> str:  # fmt: skip
        """The column's type as the tables of docs/export.md and the data dictionary write it; `values`,
        `minimum` and `maximum` replace the schema's where a study definition gives its own."""
        shown = values if values is not None else (self.values or self.examples)
        if shown:
            return ", ".join(f"`{v}`" for v in shown)
        if self.timestamp:
            return "ISO 8601 UTC"
        lo = minimum if minimum is not None else self.minimum
        hi = maximum if maximum is not None else self.maximum
        if self.type == "integer" and lo is not None and hi is not None:
            return f"integer {lo}..{hi}"
        if self.type == "integer" and lo is not None:
            return f"integer >= {lo}"
        return self.type


def _columns() -> tuple[ExportColumn, ...]:
    out = []
    for item in load_schema(SCHEMA_FILE)["prefixItems"]:
        out.append(
            ExportColumn(
                name=item["title"],
                type=item["type"],
                meaning=item["description"],
                values=tuple(item["enum"]) if "enum" in item else None,
                examples=tuple(item["examples"]) if "examples" in item else None,
                minimum=item.get("minimum"),
                maximum=item.get("maximum"),
                timestamp=item.get("format") == "date-time",
            )
        )
    return tuple(out)


EXPORT_SPEC: tuple[ExportColumn, ...] = _columns()
EXPORT_COLUMNS: tuple[str, ...] = tuple(c.name for c in EXPORT_SPEC)


def export_row_problems(row: Sequence[Any] | dict[str, Any], *, source: str = "ratings export") -> list[str]:
    """How one row (values in column order, or a dict by column name; integers as int) breaks the contract,
    one line each naming `source` and the column; [] when it is valid."""
    if isinstance(row, dict):
        missing = [c for c in EXPORT_COLUMNS if c not in row]
        if missing:
            return [f"{source}: missing column(s) {missing}"]
        row = [row[c] for c in EXPORT_COLUMNS]

    def column(path: list[str | int]) -> str:
        if path and isinstance(path[0], int) and path[0] < len(EXPORT_COLUMNS):
            return EXPORT_COLUMNS[path[0]]
        return "<row>"

    return schema_problems(list(row), SCHEMA_FILE, source=source, name=column)
