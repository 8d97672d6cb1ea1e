"""The request side of the participant pages: the running study and the session's participant (the one shared
opening of every participant route), the URL of a step, and the request's JSON body.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from flask import g, request, url_for
from flask import session as cookie
from sqlalchemy import select
from sqlalchemy.orm import Session

from study.active import ActiveStudy, active_study
from study.clock import server_now
from study.db import get_session
from study.errors import ParticipantError
from study.flow import Step, require_live
from study.models import Participant


@dataclass(frozen=True)
class Visit:
    """One request of a participant: the study, the database session, the participant, and the time."""

    study: ActiveStudy
    session: Session
    participant: Participant
    now: datetime


def running_study() -> ActiveStudy:
    """The active study (its definition also set as g.definition for the pages), else a 503 page."""
    study = active_study()
    if study is None:
        raise ParticipantError(503, "no_study", "no study is loaded: run `flask --app study load-stimuli`")
    g.definition = study.definition
    return study


def session_participant(session: Session, study: ActiveStudy, *, for_update: bool = False) -> Participant:
    """The participant of the session cookie, in the active study (its language set for the page); 403
    without one."""
    public_id = cookie.get("participant")
    if not isinstance(public_id, str):
        raise ParticipantError(403, "no_session", "no participant in this session")
    query = select(Participant).where(Participant.public_id == public_id, Participant.study_pk == study.pk)
    participant = session.scalars(query.with_for_update() if for_update else query).one_or_none()
    if participant is None:
        raise ParticipantError(403, "no_session", "the session's participant is not in the running study")
    g.lang = participant.language
    return participant


def visit(
    session: Session | None = None,
    *,
    study: ActiveStudy | None = None,
    for_update: bool = False,
    live: bool = True,
) -> Visit:
    """The opening of a participant route: the running study, the session's participant (locked for update
    inside a write transaction), and, with `live`, 410 when the participation has expired."""
    study = study or running_study()
    session = session or get_session()
    participant = session_participant(session, study, for_update=for_update)
    now = server_now()
    if live:
        require_live(participant, now)
    return Visit(study, session, participant, now)


def step_url(step: Step) -> str:
    """The page of a step."""
    if step.kind == "trial":
        return url_for("participant.trial", trial_index=step.trial_index)
    if step.kind == "check":
        return url_for("participant.attention_check", check_id=step.check_id)
    return url_for(f"participant.{step.kind}")


def json_body(*, force: bool = False) -> object:
    """The request's JSON (None when it is not JSON); nesting too deep to parse is bad input, not a 500."""
    try:
        return request.get_json(silent=True, force=force)
    except RecursionError:
        raise ParticipantError(400, "bad_request", "the JSON body is nested too deeply") from None
