"""The ratings export (docs/export.md, contracts/export.schema.json): the rows of the `ratings_export` view
(study/schema.py), their CSV, and the data dictionary beside it. analysis/report.py reads the CSV, or the view
itself with --db URL.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import text

from contracts import EXPORT_COLUMNS, EXPORT_SPEC
from study.active import ActiveStudy, active_study
from study.db import study_db
from study.definition import StudyDefinition
from study.files import write_text_atomic
from study.schema import EXPORT_ORDER_BY, EXPORT_VIEW

DATA_DICTIONARY = """\
# Data dictionary of {csv_name}

Written by `flask --app study export` on {written_utc} from study `{study_id}`;
{n_rows} rows, {n_participants} participants ({n_included} not excluded). One row per answer, UTF-8, comma
separated, header row first. The contract is docs/export.md; the exclusion rules are in docs/study.md.

| column | type | meaning |
|---|---|---|
{columns}

## Questions
{questions}
"""


class ExportError(ValueError):
    """An export that cannot be written (no study loaded, an unwritable path)."""


def iso_utc(value: datetime | str | None) -> str:
    """submitted_at as ISO 8601 UTC with milliseconds; SQLite gives naive text, PostgreSQL aware datetimes."""
    if value is None:
        return ""
    if isinstance(value, str):
        value = datetime.fromisoformat(value)
    value = value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
    return value.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def export_rows() -> Iterator[dict[str, object]]:
    """The view's rows in a stable order, with submitted_at formatted as in the CSV."""
    with study_db().engine.connect() as conn:
        for row in conn.execute(text(f"SELECT * FROM {EXPORT_VIEW}" + EXPORT_ORDER_BY)).mappings():
            out = {col: row[col] for col in EXPORT_COLUMNS}
            out["submitted_at"] = iso_utc(out["submitted_at"])
            yield out


def write_csv(rows: Iterable[dict[str, object]], out: io.TextIOBase) -> int:
    writer = csv.DictWriter(out, fieldnames=EXPORT_COLUMNS, lineterminator="\n")
    writer.writeheader()
    n = 0
    for row in rows:
        writer.writerow(row)
        n += 1
    return n


def _column_rows(d: StudyDefinition) -> str:
    """The contract's columns, with what this study's definition makes of them."""
    lang = "en" if "en" in d.languages else d.languages[0]
    scale = "; ".join(f"{i} = {label}" for i, label in enumerate(d.scale[lang], start=d.scale_min))
    values = {"condition": d.conditions, "question": d.question_ids}
    details = {
        "list_id": f"design {d.design}, {d.n_lists} lists",
        "question": "texts below",
        "rating": scale,
        "excluded": (
            f"failed more than {d.max_failed_attention_checks} attention check(s), or did not complete"
        ),
    }
    bounds = {"rating": (d.scale_min, d.scale_max)}
    lines = []
    for col in EXPORT_SPEC:
        lo, hi = bounds.get(col.name, (None, None))
        kind = col.type_text(values.get(col.name), minimum=lo, maximum=hi)
        meaning = col.meaning + (f"; {details[col.name]}" if col.name in details else "")
        lines.append(f"| {col.name} | {kind} | {meaning} |")
    return "\n".join(lines)


def data_dictionary(
    study: ActiveStudy, csv_name: str, *, n_rows: int, participants: set[str], included: set[str]
) -> str:
    d = study.definition
    return DATA_DICTIONARY.format(
        csv_name=csv_name,
        written_utc=iso_utc(datetime.now(UTC)),
        study_id=study.study_id,
        n_rows=n_rows,
        n_participants=len(participants),
        n_included=len(included),
        columns=_column_rows(d),
        questions="\n".join(
            f"- {q.id}: " + " / ".join(q.text[lang_] for lang_ in d.languages) for q in d.questions
        ),
    )


def export_csv(out_path: Path) -> tuple[int, Path]:
    """Write the CSV and `<stem>.dictionary.md` beside it, each atomically (an existing file is replaced
    only by a complete one); returns (rows written, dictionary path)."""
    out_path = Path(out_path)
    study = active_study()
    if study is None:
        raise ExportError("no study is loaded: run `flask --app study load-stimuli MANIFEST` first")
    rows = list(export_rows())
    participants = {str(r["participant_id"]) for r in rows}
    included = {str(r["participant_id"]) for r in rows if r["excluded"] == "false"}
    dictionary = data_dictionary(
        study, out_path.name, n_rows=len(rows), participants=participants, included=included
    )
    buf = io.StringIO()
    n = write_csv(rows, buf)
    dict_path = out_path.with_name(out_path.stem + ".dictionary.md")
    try:
        write_text_atomic(out_path, buf.getvalue())
        write_text_atomic(dict_path, dictionary)
    except OSError as exc:
        raise ExportError(f"{out_path}: cannot write the export ({exc.strerror})") from None
    return n, dict_path
