"""The ratings export (docs/export.md, contracts/export.schema.json): the rows of the `ratings_export` view
(study/schema.py), their CSV, and beside it the data dictionaries (X.dictionary.json for the analysis,
contracts/dictionary.schema.json; X.dictionary.md for people) and the trials file (the playback behind each
trial page, contracts/trials.schema.json). analysis/report.py reads the CSV and its X.dictionary.json, or the
view itself with --db URL.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import select, text
from sqlalchemy.orm import Session

from contracts import DICTIONARY_SUFFIX, DICTIONARY_VERSION, EXPORT_COLUMNS, EXPORT_SPEC, TRIALS_COLUMNS
from study.active import ActiveStudy, active_study
from study.db import study_db
from study.definition import StudyDefinition
from study.files import write_text_atomic
from study.flow import page_durations
from study.listening import playback
from study.models import Event, Participant, Trial
from study.protocols import PAIRWISE, SLIDERS
from study.schema import EXPORT_ORDER_BY, EXPORT_VIEW

DATA_DICTIONARY = """\
# Data dictionary of {csv_name}

Written by `flask --app study export` on {written_utc} from study `{study_id}`;
{n_rows} rows, {n_participants} participants ({n_included} not excluded). One row per answer, UTF-8, comma
separated, header row first. The contract is docs/export.md; the exclusion rules are in docs/study.md.
{json_name} beside it says the same for the analysis (protocol, scale, conditions, questions).

Protocol: {protocol}. {design}

| column | type | meaning |
|---|---|---|
{columns}

## Questions
{questions}

## Groups
{groups}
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


def group_members(study: ActiveStudy, group_id: str | None) -> set[str] | None:
    """The participant ids of one group of the study (None: every participant); ExportError for a group the
    definition does not have."""
    if group_id is None:
        return None
    ids = [g.id for g in study.definition.groups]
    if group_id not in ids:
        raise ExportError(f"group {group_id!r}: the study's definition has the groups {ids}")
    with study_db().engine.connect() as conn:
        query = select(Participant.public_id).where(
            Participant.study_pk == study.pk, Participant.group_id == group_id
        )
        return set(conn.scalars(query))


def export_rows(members: set[str] | None = None) -> Iterator[dict[str, object]]:
    """The view's rows in a stable order, with submitted_at formatted as in the CSV; only those of the
    participants `members` when given (one group's)."""
    with study_db().engine.connect() as conn:
        for row in conn.execute(text(f"SELECT * FROM {EXPORT_VIEW}" + EXPORT_ORDER_BY)).mappings():
            if members is not None and row["participant_id"] not in members:
                continue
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
    """One row per trial page of every participant of the study (one per slot of a slider page; the columns
    of contracts/trials.schema.json), ordered by participant_id, trial_index and slot; None where the file
    has an empty field."""
    trials = session.execute(
        select(Trial, Participant.public_id, Participant.language, Participant.group_id)
        .join(Participant)
        .where(Participant.study_pk == study.pk)
        .order_by(Participant.public_id, Trial.trial_index)
    ).all()
    events: dict[tuple[int, str | None], list[Event]] = {}
    query = select(Event).join(Trial).join(Participant).where(Participant.study_pk == study.pk)
    for e in session.scalars(query.order_by(Event.trial_pk, Event.id)):
        events.setdefault((e.trial_pk, e.slot), []).append(e)
    sliders = study.definition.protocol == SLIDERS
    rows = []
    for trial, public_id, language, group_id in trials:
        checks = {s.position: s.check_id for s in trial.slots}
        for slot, duration_s in page_durations(study, trial, language, group_id).items():
            seen = playback(events.get((trial.id, slot), []), duration_s)
            rows.append(
                {
                    "participant_id": public_id,
                    "trial_index": trial.trial_index,
                    "check_id": checks[slot] if sliders else trial.check_id,
                    "position": slot,
                    "utterance_id": trial.utterance.utterance_id,
                    "audio_duration_s": round(duration_s, 4),
                    "n_plays": seen.n_plays,
                    "n_pauses": seen.n_pauses,
                    "n_hidden": seen.n_hidden,
                    "n_load_errors": seen.n_load_errors,
                    "first_play_at": iso_utc(seen.first_play_at) or None,
                    "first_end_at": iso_utc(seen.first_end_at) or None,
                    "complete_play_s": None
                    if seen.complete_play_s is None
                    else round(seen.complete_play_s, 3),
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
    values = {"condition": d.conditions, "question": d.question_ids, "position": _positions(d)}
    details = {
        "list_id": f"design {d.design}, {d.n_lists} lists",
        "question": "texts below",
        "rating": d.scale.describe(lang),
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


def _positions(d: StudyDefinition) -> tuple[str, ...]:
    """The positions this study's rows hold: the page's positions or slider slots; a pairwise row's left."""
    return d.positions[:1] if d.protocol == PAIRWISE else d.positions


def dictionary_json(study: ActiveStudy, group_id: str | None = None) -> dict[str, object]:
    """X.dictionary.json (contracts/dictionary.schema.json): what the analysis reads to pick its methods; of
    one group (its conditions and questions) when `group_id` is given."""
    d = study.definition
    scale: dict[str, object] = {"min": d.scale_min, "max": d.scale_max}
    if d.protocol == PAIRWISE:
        scale["forced_choice"] = d.scale.forced_choice
    groups = [x for x in d.group_lists() if group_id in (None, x[0].id)]
    shown = {c for g, _, _ in groups for c in g.conditions}
    return {
        "version": DICTIONARY_VERSION,
        "protocol": d.protocol,
        "scale": scale,
        "conditions": [c for c in d.conditions if c in shown],
        "questions": [{"id": q.id, "text": dict(q.text)} for g, _, _ in groups for q in g.questions],
        "reference_conditions": [c for c in d.reference_conditions if c in shown],
        "study_id": study.study_id,
        "design": d.design,
        "groups": [
            {
                "id": g.id,
                "conditions": list(g.conditions),
                "questions": [q.id for q in g.questions],
                "audio": g.audio,
                "every_page": list(g.every_page),
                "per_page": g.per_page,
                "lists": list(range(first, first + n)),
            }
            for g, first, n in groups
        ],
    }


def data_dictionary(
    study: ActiveStudy,
    csv_name: str,
    *,
    n_rows: int,
    participants: set[str],
    included: set[str],
    group_id: str | None = None,
) -> str:
    d = study.definition
    design = "" if group_id is None else f"Only the participants of group {group_id}. "
    design += {
        "side-by-side": f"Every page shows all {len(d.conditions)} conditions side by side with one voice.",
        "sliders": "Each page is one segment with a 0-100 slider per condition (HEMVIP).",
        "pairwise": "Each page shows two conditions side by side with one voice; the rating is the "
        "preference for the left one (`condition`) over the right one (`other_condition`).",
    }[d.protocol]
    if d.reference_conditions:
        design += f" Hidden reference(s): {', '.join(d.reference_conditions)}."
    return DATA_DICTIONARY.format(
        csv_name=csv_name,
        json_name=Path(csv_name).stem + DICTIONARY_SUFFIX,
        written_utc=iso_utc(datetime.now(UTC)),
        study_id=study.study_id,
        n_rows=n_rows,
        n_participants=len(participants),
        n_included=len(included),
        protocol=d.protocol,
        design=design,
        columns=_column_rows(d),
        questions="\n".join(
            f"- {q.id}: " + " / ".join(q.text[lang_] for lang_ in d.languages) for q in d.questions
        ),
        groups="\n".join(
            f"- {g.id} (lists {first}..{first + n - 1}): conditions {', '.join(g.conditions)}; questions "
            f"{', '.join(q.id for q in g.questions)}; "
            + ("with" if g.audio else "without")
            + " speech"
            + (f"; on every page {', '.join(g.every_page)}" if g.every_page else "")
            + (f"; {g.per_page} of the others per page" if d.protocol == SLIDERS else "")
            for g, first, n in d.group_lists()
        ),
    )


def export_csv(out_path: Path, group_id: str | None = None) -> tuple[int, Path, Path]:
    """Write the CSV, `<stem>.dictionary.json`, `<stem>.dictionary.md` and `<stem>.trials.csv` beside it,
    each atomically (an existing file is replaced only by a complete one), of every participant or of one
    group's; returns (rows written, dictionary path, trials path)."""
    out_path = Path(out_path)
    study = active_study()
    if study is None:
        raise ExportError("no study is loaded: run `flask --app study load-stimuli MANIFEST` first")
    members = group_members(study, group_id)
    rows = list(export_rows(members))
    participants = {str(r["participant_id"]) for r in rows}
    included = {str(r["participant_id"]) for r in rows if r["excluded"] == "false"}
    dictionary = data_dictionary(
        study,
        out_path.name,
        n_rows=len(rows),
        participants=participants,
        included=included,
        group_id=group_id,
    )
    buf = io.StringIO()
    n = write_csv(rows, buf)
    dict_path = out_path.with_name(out_path.stem + ".dictionary.md")
    json_path = out_path.with_name(out_path.stem + DICTIONARY_SUFFIX)
    trials_path = out_path.with_name(out_path.stem + ".trials.csv")
    session = study_db().sessionmaker()
    try:
        trials = trials_csv(
            r for r in trials_rows(session, study) if members is None or r["participant_id"] in members
        )
    finally:
        session.close()
    try:
        write_text_atomic(out_path, buf.getvalue())
        write_text_atomic(dict_path, dictionary)
        design = dictionary_json(study, group_id)
        write_text_atomic(json_path, json.dumps(design, indent=2, ensure_ascii=False) + "\n")
        write_text_atomic(trials_path, trials)
    except OSError as exc:
        raise ExportError(f"{out_path}: cannot write the export ({exc.strerror})") from None
    return n, dict_path, trials_path
