"""The ratings export (docs/export.md): the database view `ratings_export`, its CSV writer and data
dictionary, and `flask export OUT.csv`. analysis/report.py reads the CSV, or the view itself with --db URL.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path

import click
from flask.cli import with_appcontext
from sqlalchemy import Connection, text

from study.db import study_db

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
# Portable SQL (SQLite and PostgreSQL): the active study's answers, one row per rating. A participant who has
# not completed the study is excluded by rule 2 of docs/study.md; rule 1 (attention checks) is stored on the
# row.
RATINGS_EXPORT_VIEW = """
CREATE VIEW ratings_export AS
SELECT p.public_id AS participant_id,
       p.list_id AS list_id,
       t.trial_index AS trial_index,
       u.utterance_id AS utterance_id,
       r.position AS position,
       s.condition AS condition,
       r.question AS question,
       r.rating AS rating,
       t.response_time_ms AS response_time_ms,
       t.submitted_at AS submitted_at,
       CASE WHEN p.excluded OR p.status <> 'completed' THEN 'true' ELSE 'false' END AS excluded
FROM ratings r
JOIN trials t ON t.id = r.trial_pk
JOIN participants p ON p.id = t.participant_pk
JOIN studies st ON st.id = p.study_pk
JOIN utterances u ON u.id = t.utterance_pk
JOIN trial_slots ts ON ts.trial_pk = t.id AND ts.position = r.position
JOIN stimuli s ON s.id = ts.stimulus_pk
WHERE st.is_active
"""
ORDER_BY = (
    " ORDER BY participant_id, trial_index,"
    " CASE position WHEN 'left' THEN 0 WHEN 'centre' THEN 1 ELSE 2 END, question"
)
DATA_DICTIONARY = """\
# Data dictionary of {csv_name}

Written by `flask --app study export` on {written_utc} from study `{study_id}`;
{n_rows} rows, {n_participants} participants ({n_included} not excluded). One row per answer, UTF-8, comma
separated, header row first. The contract is docs/export.md; the exclusion rules are in docs/study.md.

| column | type | meaning |
|---|---|---|
| participant_id | string | the study's own opaque participant id (never the recruitment id) |
| list_id | integer | the participant's counterbalancing list (0-based; design {design}, {n_lists} lists) |
| trial_index | integer | 0-based position of the trial in that participant's realised order |
| utterance_id | string | the utterance of the trial (manifest utterances[].utterance) |
| position | left, centre, right | where the rated animation was shown |
| condition | {conditions} | which motion the rated animation was |
| question | {question_ids} | the question's id in the study definition (texts below) |
| rating | integer 1..7 | the answer: {scale} |
| response_time_ms | integer | from the end of the first complete playback to the trial's submission |
| submitted_at | ISO 8601 UTC | when the server stored the trial's answers |
| excluded | true, false | failed more than {max_failed} attention check(s), or did not complete |

## Questions
{questions}
"""


class ExportError(ValueError):
    """An export that cannot be written (no study loaded, an unwritable path)."""


def create_export_view(conn: Connection) -> None:
    drop_export_view(conn)
    conn.execute(text(RATINGS_EXPORT_VIEW))


def drop_export_view(conn: Connection) -> None:
    conn.execute(text("DROP VIEW IF EXISTS ratings_export"))


def iso_utc(value: datetime | str | None) -> str:
    """submitted_at as ISO 8601 UTC with milliseconds; SQLite gives naive text, PostgreSQL aware datetimes."""
    if value is None:
        return ""
    if isinstance(value, str):
        value = datetime.fromisoformat(value)
    value = value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
    return value.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def export_rows(conn: Connection | None = None) -> Iterator[dict[str, object]]:
    """The view's rows in a stable order, with submitted_at formatted as in the CSV."""

    def rows(c: Connection) -> Iterator[dict[str, object]]:
        for row in c.execute(text("SELECT * FROM ratings_export" + ORDER_BY)).mappings():
            out = {col: row[col] for col in EXPORT_COLUMNS}
            out["submitted_at"] = iso_utc(out["submitted_at"])
            yield out

    if conn is not None:
        yield from rows(conn)
        return
    with study_db().engine.connect() as c:
        yield from rows(c)


def write_csv(rows: Iterable[dict[str, object]], out: io.TextIOBase) -> int:
    writer = csv.DictWriter(out, fieldnames=EXPORT_COLUMNS, lineterminator="\n")
    writer.writeheader()
    n = 0
    for row in rows:
        writer.writerow(row)
        n += 1
    return n


def data_dictionary(csv_name: str, *, n_rows: int, participants: set[str], included: set[str]) -> str:
    from study.allocation import active_study

    study = active_study()
    if study is None:
        raise ExportError("no study is loaded: run `flask --app study load-stimuli MANIFEST` first")
    d = study.definition
    lang = "en" if "en" in d.languages else d.languages[0]
    return DATA_DICTIONARY.format(
        csv_name=csv_name,
        written_utc=iso_utc(datetime.now(UTC)),
        study_id=study.study_id,
        n_rows=n_rows,
        n_participants=len(participants),
        n_included=len(included),
        design=d.design,
        n_lists=d.n_lists,
        conditions=", ".join(d.conditions),
        question_ids=", ".join(d.question_ids),
        scale="; ".join(f"{i} = {label}" for i, label in enumerate(d.scale[lang], start=1)),
        max_failed=d.max_failed_attention_checks,
        questions="\n".join(
            f"- {q.id}: " + " / ".join(q.text[lang_] for lang_ in d.languages) for q in d.questions
        ),
    )


def export_csv(out_path: Path) -> tuple[int, Path]:
    """Write the CSV and `<stem>.dictionary.md` beside it; returns (rows written, dictionary path)."""
    out_path = Path(out_path)
    rows = list(export_rows())
    participants = {str(r["participant_id"]) for r in rows}
    included = {str(r["participant_id"]) for r in rows if r["excluded"] == "false"}
    dictionary = data_dictionary(
        out_path.name, n_rows=len(rows), participants=participants, included=included
    )
    try:
        with out_path.open("w", encoding="utf-8", newline="") as f:
            n = write_csv(rows, f)
        dict_path = out_path.with_name(out_path.stem + ".dictionary.md")
        dict_path.write_text(dictionary, encoding="utf-8")
    except OSError as exc:
        raise ExportError(f"{out_path}: cannot write the export ({exc.strerror})") from None
    return n, dict_path


@click.command("export")
@click.argument("out", type=click.Path(dir_okay=False, path_type=Path))
@with_appcontext
def export_command(out: Path) -> None:
    """Write the ratings of the active study to OUT (CSV) and its data dictionary beside it."""
    try:
        n, dict_path = export_csv(out)
    except ExportError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"wrote {n} rows to {out} and the data dictionary to {dict_path}")
