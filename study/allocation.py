"""Starting a participation in the active study (study/active.py): the least-filled list, the reservation, the
realised trials (the rating trials, and a page per in-trial attention check showing the figures of the trial
before it) and the sound check's number.

Allocation is one database transaction (BEGIN IMMEDIATE on SQLite, SELECT ... FOR UPDATE of the study row on
PostgreSQL), so that several server processes starting participants at once still fill the lists evenly.
"""

from __future__ import annotations

import secrets
from datetime import datetime, timedelta

from sqlalchemy import func, insert, or_, select, update
from sqlalchemy.orm import Session

from study.active import ActiveStudy
from study.checks import draw_number
from study.db import write_transaction
from study.design import POSITIONS, arrangements, trial_order
from study.models import Participant, Stimulus, Study, Trial, TrialSlot, Utterance, utcnow


class AllocationError(ValueError):
    """A participation that cannot start: its recruitment id already took part."""

    def __init__(self, message: str, *, code: str) -> None:
        super().__init__(message)
        self.code = code  # the translated message's key: "already_done"


def live_filter(now: datetime):
    """Participants who hold a place in their list: completed, or active with an unexpired reservation."""
    return or_(
        Participant.status == "completed",
        (Participant.status == "active") & (Participant.reserved_until > now),
    )


def list_fill(session: Session, study_pk: int, n_lists: int, now: datetime) -> list[int]:
    """Per list, completed plus live reservations."""
    rows = session.execute(
        select(Participant.list_id, func.count())
        .where(Participant.study_pk == study_pk, live_filter(now))
        .group_by(Participant.list_id)
    ).all()
    fill = [0] * n_lists
    for list_id, count in rows:
        if 0 <= list_id < n_lists:
            fill[list_id] = count
    return fill


def start_participant(
    study: ActiveStudy,
    *,
    language: str,
    recruitment_id: str | None = None,
    recruitment_study_id: str | None = None,
    recruitment_session_id: str | None = None,
    screen_width_px: int | None = None,
    screen_height_px: int | None = None,
    user_agent: str | None = None,
    consent_nonce: str | None = None,
    now: datetime | None = None,
) -> str:
    """Reserve the least-filled list, create the participant's trials; returns the public id."""
    definition = study.definition
    with write_transaction() as session:
        now = now or utcnow()
        # serialises allocations on PostgreSQL; on SQLite the IMMEDIATE transaction already holds the write
        # lock
        session.execute(select(Study.id).where(Study.id == study.pk).with_for_update()).one()
        if recruitment_id is not None:
            taken = session.scalars(
                select(Participant).where(
                    Participant.study_pk == study.pk, Participant.recruitment_id == recruitment_id
                )
            ).one_or_none()
            if taken is not None:
                raise AllocationError(
                    f"recruitment id {recruitment_id!r} already took part", code="already_done"
                )
        # released on expiry: an expired reservation no longer counts and its participant cannot continue
        session.execute(
            update(Participant)
            .where(
                Participant.study_pk == study.pk,
                Participant.status == "active",
                Participant.reserved_until <= now,
            )
            .values(status="expired")
        )
        fill = list_fill(session, study.pk, definition.n_lists, now)
        list_id = min(range(definition.n_lists), key=lambda p: (fill[p], p))
        seed = secrets.randbits(31)
        order = trial_order(seed, definition.n_trials)
        participant = Participant(
            study_pk=study.pk,
            public_id=secrets.token_urlsafe(16),
            recruitment_id=recruitment_id,
            recruitment_study_id=recruitment_study_id,
            recruitment_session_id=recruitment_session_id,
            list_id=list_id,
            seed=seed,
            trial_order=order,
            language=language,
            status="active",
            started_at=now,
            reserved_until=now + timedelta(minutes=definition.reservation_minutes),
            screen_width_px=screen_width_px,
            screen_height_px=screen_height_px,
            user_agent=(user_agent or "")[:500] or None,
            sound_check_number=draw_number(definition.sound_check.n_digits),
            sound_check_log=[],
            consent_nonce=consent_nonce,
        )
        session.add(participant)
        utterances = session.scalars(
            select(Utterance).where(Utterance.study_pk == study.pk).order_by(Utterance.manifest_index)
        ).all()
        stimuli = {
            (s.utterance_pk, s.condition): s
            for s in session.scalars(
                select(Stimulus).join(Utterance).where(Utterance.study_pk == study.pk)
            ).all()
        }
        # per utterance: (l, c, r); design R draws them from the participant's seed, the others ignore it
        layout = arrangements(definition.design, list_id, definition.n_trials, seed=seed)
        # an in-trial check shows the figures of the rating trial just before it, with its spoken instruction
        pages = [(trial_index, u, None) for trial_index, u in enumerate(order)]
        pages += [
            (definition.n_trials + k, order[check.after_n_trials - 1], check.id)
            for k, check in enumerate(definition.trial_checks)
        ]
        session.flush()  # the participant's id, for the bulk inserts below
        # two bulk INSERTs rather than 60 ORM objects: allocation holds the study-wide lock, so keep it short
        trial_ids = session.scalars(
            insert(Trial).returning(Trial.id, sort_by_parameter_order=True),
            [
                {
                    "participant_pk": participant.id,
                    "trial_index": trial_index,
                    "utterance_pk": utterances[u].id,
                    "audio_token": secrets.token_urlsafe(18),
                    "check_id": check_id,
                }
                for trial_index, u, check_id in pages
            ],
        ).all()
        session.execute(
            insert(TrialSlot),
            [
                {
                    "trial_pk": trial_id,
                    "slot": slot,
                    "position": POSITIONS[slot],
                    "stimulus_pk": stimuli[(utterances[u].id, definition.conditions[condition_index])].id,
                    "media_token": secrets.token_urlsafe(18),
                }
                for trial_id, (_, u, _) in zip(trial_ids, pages, strict=True)
                for slot, condition_index in enumerate(layout[u])
            ],
        )
        return participant.public_id
