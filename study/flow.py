"""A participation's steps, from the database alone (no request needed): the next unanswered step, expiry,
the sound check, saving a trial's answers and an attention check, completion and exclusion (docs/study.md).
The participant routes (study/participant.py) call these inside their transaction.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from study.allocation import SOUND_CHECK_BEEPS
from study.definition import StudyDefinition
from study.design import POSITIONS
from study.errors import ParticipantError
from study.models import AttentionResponse, Participant, Rating, Trial, as_utc


@dataclass(frozen=True)
class Step:
    """Where a participant is: "instructions", "trial" (with its index), "check" (with its id) or "end"."""

    kind: str
    trial_index: int | None = None
    check_id: str | None = None


def next_step(session: Session, participant: Participant, definition: StudyDefinition) -> Step:
    """The first unanswered step; trials are answered strictly in order, so their count is the next index."""
    if participant.sound_check_passed_at is None:
        return Step("instructions")
    n_done = session.scalar(
        select(func.count())
        .select_from(Trial)
        .where(Trial.participant_pk == participant.id, Trial.submitted_at.is_not(None))
    )
    answered = set(
        session.scalars(
            select(AttentionResponse.check_id).where(AttentionResponse.participant_pk == participant.id)
        )
    )
    for check in sorted(definition.attention_checks, key=lambda c: c.after_n_trials):
        if check.after_n_trials <= n_done and check.id not in answered:
            return Step("check", check_id=check.id)
    if n_done < definition.n_trials:
        return Step("trial", trial_index=n_done)
    return Step("end")


def is_expired(participant: Participant, now: datetime) -> bool:
    """Marked expired, or still active past its reservation (the next allocation will mark it)."""
    return participant.status == "expired" or (
        participant.status == "active" and as_utc(participant.reserved_until) <= now
    )


def require_live(participant: Participant, now: datetime) -> None:
    if is_expired(participant, now):
        raise ParticipantError(410, "expired", "the reservation of this participation has expired")


def load_trial(session: Session, participant: Participant, trial_index: int) -> Trial | None:
    return session.scalars(
        select(Trial).where(Trial.participant_pk == participant.id, Trial.trial_index == trial_index)
    ).one_or_none()


def answer_sound_check(participant: Participant, answer: str, now: datetime) -> bool:
    """Count one attempt; True when `answer` is the clip's number of beeps. A wrong count draws a new clip,
    so guessing again does not pass. Nothing changes once the check is passed."""
    if participant.sound_check_passed_at is not None:
        return True
    participant.sound_check_attempts += 1
    answer = answer.strip()
    if not answer.isdigit() or int(answer) != participant.sound_check_beeps:
        participant.sound_check_beeps = secrets.choice(SOUND_CHECK_BEEPS)
        return False
    participant.sound_check_passed_at = now
    return True


def _stored_answers(session: Session, trial: Trial) -> dict[str, dict[str, int]]:
    stored: dict[str, dict[str, int]] = {}
    for r in session.scalars(select(Rating).where(Rating.trial_pk == trial.id)):
        stored.setdefault(r.position, {})[r.question] = r.rating
    return stored


def save_trial(
    session: Session,
    participant: Participant,
    definition: StudyDefinition,
    trial_index: int,
    answers: dict[str, dict[str, int]],
    response_time_ms: int,
    now: datetime,
) -> tuple[str, Step]:
    """Store a trial's answers; returns ("saved" or "already_saved", the next step). An identical resubmission
    changes nothing; different answers to a saved trial, or a trial that is not the next one, are refused."""
    trial = load_trial(session, participant, trial_index)
    if trial is None:
        raise ParticipantError(
            404, "not_found", f"trial {trial_index} does not exist (0..{definition.n_trials - 1})"
        )
    if trial.submitted_at is not None:
        if _stored_answers(session, trial) != answers:
            raise ParticipantError(409, "conflict", f"trial {trial_index} was saved with different answers")
        return "already_saved", next_step(session, participant, definition)
    step = next_step(session, participant, definition)
    if step.kind != "trial" or step.trial_index != trial_index:
        expected = step.trial_index if step.kind == "trial" else step.kind
        raise ParticipantError(409, "out_of_order", f"trial {trial_index} is not the next step ({expected})")
    for position in POSITIONS:
        for q in definition.question_ids:
            session.add(Rating(trial_pk=trial.id, position=position, question=q, rating=answers[position][q]))
    trial.submitted_at = now
    trial.response_time_ms = response_time_ms
    session.flush()
    return "saved", complete_if_done(session, participant, definition, now)


def save_attention_check(
    session: Session,
    participant: Participant,
    definition: StudyDefinition,
    check_id: str,
    answer: int,
    now: datetime,
) -> Step:
    """Store an attention check's answer when it is the next step, apply the exclusion rule; the next step."""
    step = next_step(session, participant, definition)
    if step.kind != "check" or step.check_id != check_id:
        raise ParticipantError(409, "out_of_order", f"attention check {check_id!r} is not the next step")
    check = next(c for c in definition.attention_checks if c.id == check_id)
    session.add(
        AttentionResponse(
            participant_pk=participant.id,
            check_id=check_id,
            answer=answer,
            expected=check.answer,
            passed=answer == check.answer,
            submitted_at=now,
        )
    )
    session.flush()
    apply_exclusion(session, participant, definition)
    return complete_if_done(session, participant, definition, now)


def complete_if_done(
    session: Session, participant: Participant, definition: StudyDefinition, now: datetime
) -> Step:
    """The next step; a participant whose next step is the end is marked completed (once)."""
    step = next_step(session, participant, definition)
    if step.kind == "end" and participant.status == "active":
        participant.status = "completed"
        participant.completed_at = now
    return step


def apply_exclusion(session: Session, participant: Participant, definition: StudyDefinition) -> None:
    """Rule 1 of docs/study.md: excluded when failed attention checks exceed the definition's allowance."""
    failed = session.scalar(
        select(func.count())
        .select_from(AttentionResponse)
        .where(AttentionResponse.participant_pk == participant.id, AttentionResponse.passed.is_(False))
    )
    participant.failed_attention_checks = failed
    limit = definition.max_failed_attention_checks
    participant.excluded = failed > limit
    participant.exclusion_reason = (
        f"failed {failed} attention check(s), more than {limit} allowed" if failed > limit else None
    )
