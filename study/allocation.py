"""Starting a participation in the active study (study/active.py): the least-filled list (over every group's
lists), the reservation, the realised pages of study/plan.py (rating pages with their slots, check slots, a
page per in-trial attention check) and the sound check's number.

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
from study.models import Participant, Stimulus, Study, Trial, TrialSlot, Utterance, utcnow
from study.plan import plan_pages, utterance_order
from study.protocols import SLIDERS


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
        group, list_index = definition.list_group(list_id)
        seed = secrets.randbits(31)
        utterances = session.scalars(
            select(Utterance).where(Utterance.study_pk == study.pk).order_by(Utterance.manifest_index)
        ).all()
        pages = plan_pages(definition, group, list_index, seed, len(utterances))
        participant = Participant(
            study_pk=study.pk,
            public_id=secrets.token_urlsafe(16),
            recruitment_id=recruitment_id,
            recruitment_study_id=recruitment_study_id,
            recruitment_session_id=recruitment_session_id,
            group_id=group.id,
            list_id=list_id,
            seed=seed,
            trial_order=utterance_order(pages),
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
        stimuli = {
            (s.utterance_pk, s.condition): s.id
            for s in session.scalars(
                select(Stimulus).join(Utterance).where(Utterance.study_pk == study.pk)
            ).all()
        }
        # a slider slot has audio of its own: the segment's speech (if the group plays it) or a check's clip
        slot_audio = definition.protocol == SLIDERS
        session.flush()  # the participant's id, for the bulk inserts below
        # two bulk INSERTs rather than many ORM objects: allocation holds the study-wide lock; keep it short
        trial_ids = session.scalars(
            insert(Trial).returning(Trial.id, sort_by_parameter_order=True),
            [
                {
                    "participant_pk": participant.id,
                    "trial_index": page.trial_index,
                    "utterance_pk": utterances[page.utterance].id,
                    "audio_token": secrets.token_urlsafe(18),
                    "check_id": page.check_id,
                }
                for page in pages
            ],
        ).all()
        session.execute(
            insert(TrialSlot),
            [
                {
                    "trial_pk": trial_id,
                    "slot": k,
                    "position": slot.position,
                    "stimulus_pk": stimuli[(utterances[page.utterance].id, slot.condition)],
                    "media_token": secrets.token_urlsafe(18),
                    "audio_token": secrets.token_urlsafe(18)
                    if slot_audio and (group.audio or slot.check_id is not None)
                    else None,
                    "check_id": slot.check_id,
                }
                for trial_id, page in zip(trial_ids, pages, strict=True)
                for k, slot in enumerate(page.slots)
            ],
        )
        return participant.public_id
