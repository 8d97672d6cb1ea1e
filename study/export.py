"""The ratings export (docs/export.md, contracts/export.schema.json): the rows of the `ratings_export` view
(study/schema.py), their CSV, and beside it the data dictionary and the trials file (the playback behind each
trial page, contracts/trials.schema.json). analysis/report.py reads the CSV, or the view itself with --db URL.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import select, text
from sqlalchemy.orm import Session

from contracts import EXPORT_COLUMNS, EXPORT_SPEC, TRIALS_COLUMNS
from study.active import ActiveStudy, active_study
from study.db import study_db
from study.definition import StudyDefinition
from study.files import write_text_atomic
from study.flow import trial_duration_s
from study.listening import playback
from study.models import Event, Participant, Trial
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


def trials_rows(session: Session, study: ActiveStudy) -> list[dict[str, object]]:
    """One row per trial page of every participant of the study (the columns of contracts/trials.schema.json),
    ordered by participant_id and trial_index; None where the file has an empty field."""
    trials = session.execute(
        select(Trial, Participant.public_id, Participant.language)
        .join(Participant)
        .where(Participant.study_pk == study.pk)
        .order_by(Participant.public_id, Trial.trial_index)
    ).all()
    events: dict[int, list[Event]] = {}
    query = select(Event).join(Trial).join(Participant).where(Participant.study_pk == study.pk)
    for e in session.scalars(query.order_by(Event.trial_pk, Event.id)):
        events.setdefault(e.trial_pk, []).append(e)
    rows = []
    for trial, public_id, language in trials:
        duration_s = trial_duration_s(study, trial, language)
        seen = playback(events.get(trial.id, []), duration_s)
        rows.append(
            {
                "participant_id": public_id,
                "trial_index": trial.trial_index,
                "check_id": trial.check_id,
                "utterance_id": trial.utterance.utterance_id,
                "audio_duration_s": round(duration_s, 4),
                "n_plays": seen.n_plays,
                "n_pauses": seen.n_pauses,
                "n_hidden": seen.n_hidden,
                "n_load_errors": seen.n_load_errors,
                "first_play_at": iso_utc(seen.first_play_at) or None,
                "first_end_at": iso_utc(seen.first_end_at) or None,
                "complete_play_s": None if seen.complete_play_s is None else round(seen.complete_play_s, 3),
                "listened_s": seen.listened_s,
                "response_time_ms": trial.response_time_ms,
                "submitted_at": iso_utc(trial.submitted_at) or None,
            }
        )
    return rows


def trials_csv(rows: Iterable[dict[str, object]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=TRIALS_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return buf.getvalue()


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


def export_csv(out_path: Path) -> tuple[int, Path, Path]:
    """Write the CSV, `<stem>.dictionary.md` and `<stem>.trials.csv` beside it, each atomically (an existing
    file is replaced only by a complete one); returns (rows written, dictionary path, trials path)."""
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
    trials_path = out_path.with_name(out_path.stem + ".trials.csv")
    session = study_db().sessionmaker()
    try:
        trials = trials_csv(trials_rows(session, study))
    finally:
        session.close()
    try:
        write_text_atomic(out_path, buf.getvalue())
        write_text_atomic(dict_path, dictionary)
        write_text_atomic(trials_path, trials)
    except OSError as exc:
        raise ExportError(f"{out_path}: cannot write the export ({exc.strerror})") from None
    return n, dict_path, trials_path
