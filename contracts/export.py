"""The study's export contracts (docs/export.md): each file is a JSON Schema of one row, its columns in order
with type, allowed values and meaning. The ratings (export.schema.json) are what analysis reads, with the data
dictionary beside them (dictionary.schema.json: the protocol, scale, conditions, questions); the trials
file (trials.schema.json: the playback behind each trial) and the recruitment file (recruitment.schema.json:
the recruitment ids, kept apart from the ratings) are written beside it. The study's writers, the data
dictionary and the analysis's reader take their columns here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from contracts.validation import load_schema, schema_problems

SCHEMA_FILE = "export.schema.json"
TRIALS_SCHEMA_FILE = "trials.schema.json"
RECRUITMENT_SCHEMA_FILE = "recruitment.schema.json"
DICTIONARY_SCHEMA_FILE = "dictionary.schema.json"
DICTIONARY_SUFFIX = ".dictionary.json"  # X.dictionary.json beside X.csv
DICTIONARY_VERSION = 1


@dataclass(frozen=True)
class ExportColumn:
    """One column of an export file as its schema states it."""

    name: str
    type: str  # JSON Schema type of the value: "string", "integer" or "number"
    meaning: str
    values: tuple[str, ...] | None = None  # the only values allowed (enum)
    examples: tuple[str, ...] | None = None  # the paper's values where the study definition decides
    minimum: int | None = None
    maximum: int | None = None
    timestamp: bool = False  # ISO 8601 UTC text (format date-time)
    nullable: bool = False  # may be empty (null in the schema, an empty field in the CSV)

    def type_text(self, values: Sequence[object] | None = None, *, minimum: int | None = None,
                  maximum: int | None = None) -> str:  # fmt: skip
        """The column's type as the tables of docs/export.md and the data dictionary write it; `values`,
        `minimum` and `maximum` replace the schema's where a study definition gives its own."""
        return self._base_text(values, minimum, maximum) + (", or empty" if self.nullable else "")

    def _base_text(self, values: Sequence[object] | None, minimum: int | None, maximum: int | None) -> str:
        shown = values if values is not None else (self.values or self.examples)
        if shown:
            return ", ".join(f"`{v}`" for v in shown)
        if self.timestamp:
            return "ISO 8601 UTC"
        lo = minimum if minimum is not None else self.minimum
        hi = maximum if maximum is not None else self.maximum
        if self.type in ("integer", "number") and lo is not None and hi is not None:
            return f"{self.type} {lo}..{hi}"
        if self.type in ("integer", "number") and lo is not None:
            return f"{self.type} >= {lo}"
        return self.type


def columns_of(schema_file: str) -> tuple[ExportColumn, ...]:
    """The columns of one of the export schemas, in order."""
    out = []
    for item in load_schema(schema_file)["prefixItems"]:
        kinds = [item["type"]] if isinstance(item["type"], str) else list(item["type"])
        out.append(
            ExportColumn(
                name=item["title"],
                type=next(k for k in kinds if k != "null"),
                meaning=item["description"],
                values=tuple(v for v in item["enum"] if v is not None) if "enum" in item else None,
                examples=tuple(item["examples"]) if "examples" in item else None,
                minimum=item.get("minimum"),
                maximum=item.get("maximum"),
                timestamp=item.get("format") == "date-time",
                nullable="null" in kinds,
            )
        )
    return tuple(out)


EXPORT_SPEC: tuple[ExportColumn, ...] = columns_of(SCHEMA_FILE)
EXPORT_COLUMNS: tuple[str, ...] = tuple(c.name for c in EXPORT_SPEC)
TRIALS_SPEC: tuple[ExportColumn, ...] = columns_of(TRIALS_SCHEMA_FILE)
TRIALS_COLUMNS: tuple[str, ...] = tuple(c.name for c in TRIALS_SPEC)
RECRUITMENT_SPEC: tuple[ExportColumn, ...] = columns_of(RECRUITMENT_SCHEMA_FILE)
RECRUITMENT_COLUMNS: tuple[str, ...] = tuple(c.name for c in RECRUITMENT_SPEC)


def row_problems(row: Sequence[Any] | dict[str, Any], schema_file: str, *, source: str) -> list[str]:
    """How one row (values in column order, or a dict by column name; numbers as numbers, empty as None)
    breaks the schema file's contract, one line each naming `source` and the column; [] when it is valid."""
    columns = tuple(c.name for c in columns_of(schema_file))
    if isinstance(row, dict):
        missing = [c for c in columns if c not in row]
        if missing:
            return [f"{source}: missing column(s) {missing}"]
        row = [row[c] for c in columns]

    def column(path: list[str | int]) -> str:
        if path and isinstance(path[0], int) and path[0] < len(columns):
            return columns[path[0]]
        return "<row>"

    return schema_problems(list(row), schema_file, source=source, name=column)


def export_row_problems(row: Sequence[Any] | dict[str, Any], *, source: str = "ratings export") -> list[str]:
    """How one ratings row breaks export.schema.json (integers as int); [] when it is valid."""
    return row_problems(row, SCHEMA_FILE, source=source)


def dictionary_problems(document: object, *, source: str = "data dictionary") -> list[str]:
    """How a parsed X.dictionary.json breaks dictionary.schema.json, one line each; [] when it is valid."""
    return schema_problems(document, DICTIONARY_SCHEMA_FILE, source=source)
