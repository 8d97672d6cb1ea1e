"""The recruitment side of a study (docs/study.md, Running on Prolific): each participant's recruitment ids
and outcome (completed, excluded and why, screened out, expired, in progress), the recruitment file
(contracts/recruitment.schema.json, kept apart from the ratings so that they can be shared without ids) and
the decision files for Prolific's bulk approval. Read by the researcher pages and `flask export-recruitment`.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from contracts import RECRUITMENT_COLUMNS
from study.active import ActiveStudy
from study.export import ExportError, iso_utc
from study.files import write_text_atomic
from study.models import Participant, Trial, as_utc

STATUSES = ("completed", "excluded", "screened_out", "expired", "in_progress")
# decision -> the statuses it takes: who is approved, and who was shown the screened-out code
DECISIONS = {"approve": ("completed",), "screened_out": ("excluded", "screened_out")}


def recruitment_status(
    participant: Participant, now: datetime, reservation_minutes: float
) -> tuple[str, str]:
    """(status, reason) as the recruitment file and the dashboard state them."""
    if participant.status == "screened_out":
        failed_sound = participant.sound_check_passed_at is None
        return ("screened_out" if failed_sound else "excluded"), participant.exclusion_reason or ""
    if participant.status == "completed":
        return ("excluded", participant.exclusion_reason or "") if participant.excluded else ("completed", "")
    if participant.status == "expired" or as_utc(participant.reserved_until) <= now:
        return "expired", f"did not finish within the {reservation_minutes:g}-minute reservation"
    return "in_progress", ""


def recruitment_rows(session: Session, study: ActiveStudy, now: datetime) -> list[dict[str, object]]:
    """One row per participant of the study, ordered by start, with the columns of the recruitment file (and
    the list and failed checks, for the dashboard)."""
    answered = dict(
        session.execute(
            select(Trial.participant_pk, func.count())
            .join(Participant)
            .where(
                Participant.study_pk == study.pk, Trial.submitted_at.is_not(None), Trial.check_id.is_(None)
            )
            .group_by(Trial.participant_pk)
        ).all()
    )
    rows = []
    query = select(Participant).where(Participant.study_pk == study.pk)
    for p in session.scalars(query.order_by(Participant.started_at, Participant.id)):
        status, reason = recruitment_status(p, now, study.definition.reservation_minutes)
        rows.append(
            {
                # the dashboard's fields first (not columns of the recruitment file)
                "state": "expired" if status == "expired" else p.status,
                "list_id": p.list_id,
                "failed_attention_checks": p.failed_attention_checks,
                "excluded": p.excluded,
                "participant_id": p.public_id,
                "PROLIFIC_PID": p.recruitment_id,
                "STUDY_ID": p.recruitment_study_id,
                "SESSION_ID": p.recruitment_session_id,
                "status": status,
                "reason": reason or None,
                "trials_done": answered.get(p.id, 0),
                "started_at": iso_utc(p.started_at),
                "finished_at": iso_utc(p.completed_at or p.screened_out_at) or None,
            }
        )
    return rows


def recruitment_csv(rows: Iterable[dict[str, object]]) -> str:
    """The recruitment file's text: the contract's columns, empty fields for nulls."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=RECRUITMENT_COLUMNS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return buf.getvalue()


def decision_ids(rows: Iterable[dict[str, object]], decision: str) -> list[str]:
    """The Prolific IDs (PROLIFIC_PID) of one decision, in start order; participants without one left out."""
    statuses = DECISIONS[decision]
    return [str(r["PROLIFIC_PID"]) for r in rows if r["status"] in statuses and r["PROLIFIC_PID"]]


def decision_text(rows: Iterable[dict[str, object]], decision: str) -> str:
    """A decision's Prolific IDs one per line: what Prolific's bulk approve (and screen-out review) takes."""
    ids = decision_ids(rows, decision)
    return "".join(f"{i}\n" for i in ids)


def approve_request(rows: Iterable[dict[str, object]]) -> str:
    """The body of Prolific's API call POST /api/v1/submissions/bulk-approve/: the submission ids (the
    SESSION_ID the entry link brought) of the completed participants."""
    ids = [str(r["SESSION_ID"]) for r in rows if r["status"] == "completed" and r["SESSION_ID"]]
    return json.dumps({"submission_ids": ids}, indent=2) + "\n"


def write_recruitment(out_path: Path, study: ActiveStudy, session: Session, now: datetime) -> list[Path]:
    """Write the recruitment file OUT.csv and beside it the decision files OUT.approve.txt,
    OUT.screened_out.txt (Prolific IDs one per line) and OUT.approve.json (the bulk-approve API body), each
    atomically; returns the paths written."""
    rows = recruitment_rows(session, study, now)
    out_path = Path(out_path)
    files = {
        out_path: recruitment_csv(rows),
        out_path.with_name(f"{out_path.stem}.approve.txt"): decision_text(rows, "approve"),
        out_path.with_name(f"{out_path.stem}.screened_out.txt"): decision_text(rows, "screened_out"),
        out_path.with_name(f"{out_path.stem}.approve.json"): approve_request(rows),
    }
    for path, text in files.items():
        try:
            write_text_atomic(path, text)
        except OSError as exc:
            raise ExportError(f"{path}: cannot write the recruitment file ({exc.strerror})") from None
    return list(files)


def forget_recruitment_ids(session: Session, study: ActiveStudy) -> int:
    """Delete the recruitment ids of every participant of the study who is no longer taking part (completed,
    screened out or expired); returns how many. Afterwards the same Prolific ID could start again, so this is
    for after the study has closed on the recruitment site and the submissions are approved or rejected."""
    query = select(Participant).where(
        Participant.study_pk == study.pk,
        Participant.status.in_(("completed", "screened_out", "expired")),
        Participant.recruitment_id.is_not(None),
    )
    n = 0
    for p in session.scalars(query.with_for_update()):
        p.recruitment_id = p.recruitment_study_id = p.recruitment_session_id = None
        n += 1
    return n
