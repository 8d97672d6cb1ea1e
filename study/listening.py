"""What the server knows about a page's playback, from the events the page logged (study/models.py `Event`,
received times by the server's clock): plays, pauses, hidden page, the first complete playback; a slider
page's per slot. The rule the participant routes enforce before storing answers: this page's (this slot's)
play and the end of its clip arrived at least the clip's duration (minus LISTEN_TOLERANCE_S) apart. Also the
trials export's columns (docs/export.md).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from study.errors import ParticipantError
from study.models import AttentionResponse, Event, Participant, Trial, as_utc

# The page sends play and end as they happen; their arrival can differ from the playback by network delays.
# Half a second is far below any clip of the study (2 s and more) and above a delayed request's usual lag.
LISTEN_TOLERANCE_S = 0.5
# response_time_ms counts from the page's own end of its first complete playback, which can only come after
# the server stored the step before the page (the page is not served earlier); a time longer than the
# server's time since then cannot be right. The slack covers the clocks of several server hosts.
RESPONSE_TIME_SLACK_S = 5.0
_STARTS = ("play", "replay")


@dataclass(frozen=True)
class Playback:
    """A trial's playback as the server saw it (times are server receive times, aware UTC)."""

    n_plays: int  # runs started: the first play, and each play or replay after an end
    n_pauses: int
    n_hidden: int
    n_load_errors: int
    first_play_at: datetime | None
    first_end_at: datetime | None  # the end of the first complete playback
    complete_play_s: float | None  # that playback's start-to-end server time
    longest_play_s: float | None  # the longest start-to-end time of any playback, complete or not
    listened_s: float  # playing time by the page's clock, each play/replay to the next pause or end


def playback(events: Iterable[Event], duration_s: float) -> Playback:
    """Replay the events in the order the server stored them. A run starts at a play or replay when none is
    open and ends at `ended`; a play while a run is open is a resume after a pause and continues it, so the
    run's server time includes its pauses (it is at least the listening time)."""
    n_plays = n_pauses = n_hidden = n_load_errors = 0
    first_play_at = first_end_at = run_start = None
    complete_s = longest_s = None
    playing_since_ms: float | None = None
    listened_s = 0.0
    for e in events:
        at = as_utc(e.received_at)
        if e.type in _STARTS:
            first_play_at = first_play_at or at
            if run_start is None or e.type == "replay":
                run_start, n_plays = at, n_plays + 1
            if playing_since_ms is None:
                playing_since_ms = e.t_client_ms
        elif e.type in ("pause", "ended"):
            if playing_since_ms is not None:
                # a reload restarts the page's clock: a negative span is a different page, not time
                listened_s += max(0.0, e.t_client_ms - playing_since_ms) / 1000
                playing_since_ms = None
            n_pauses += e.type == "pause"
            if e.type == "ended" and run_start is not None:
                span_s = (at - run_start).total_seconds()
                longest_s = span_s if longest_s is None else max(longest_s, span_s)
                if first_end_at is None and span_s >= duration_s - LISTEN_TOLERANCE_S:
                    first_end_at, complete_s = at, span_s
                run_start = None
        elif e.type == "visibility_hidden":
            n_hidden += 1
        elif e.type == "load_error":
            n_load_errors += 1
    return Playback(
        n_plays=n_plays,
        n_pauses=n_pauses,
        n_hidden=n_hidden,
        n_load_errors=n_load_errors,
        first_play_at=first_play_at,
        first_end_at=first_end_at,
        complete_play_s=complete_s,
        longest_play_s=longest_s,
        listened_s=round(listened_s, 3),
    )


def trial_events(session: Session, trial: Trial, slot: str | None = None) -> list[Event]:
    """A page's events in the order stored; on a slider page, one slot's (`slot`)."""
    query = select(Event).where(Event.trial_pk == trial.id)
    query = query.where(Event.slot.is_(None) if slot is None else Event.slot == slot)
    return list(session.scalars(query.order_by(Event.id)))


def require_played(session: Session, trial: Trial, duration_s: float, slot: str | None = None) -> Playback:
    """The playback of a page (a slider page's slot), refused with 409 "listen_first" unless the server saw
    it played to the end."""
    return _require_complete(trial_events(session, trial, slot), trial, duration_s, slot)


def _require_complete(events: list[Event], trial: Trial, duration_s: float, slot: str | None) -> Playback:
    seen = playback(events, duration_s)
    where = f"trial {trial.trial_index}" + (f", {slot}" if slot is not None else "")
    if seen.first_end_at is None:
        if seen.first_play_at is None:
            detail = f"{where}: the server has no play event of this trial"
        elif seen.longest_play_s is None:
            detail = f"{where}: the server has a play but no end of the audio"
        else:
            detail = (
                f"{where}: the clip lasts {duration_s:.2f} s, but the server saw at most "
                f"{seen.longest_play_s:.2f} s between a play and its end (tolerance {LISTEN_TOLERANCE_S} s)"
            )
        # a slider page outlines the slot named and focuses its play button (static/js/sliders.js)
        raise ParticipantError(409, "listen_first", detail, {"slot": slot} if slot is not None else None)
    return seen


def page_opened_at(session: Session, participant: Participant) -> datetime:
    """When the participant's current page became their next step: the server's time of storing the step
    before it (the start, the sound check, a page, a check). Steps are answered strictly in order
    (study/flow.py), so that is the latest of those times; the page cannot have been served before it."""
    stored = [participant.started_at, participant.sound_check_passed_at]
    stored += session.scalars(select(Trial.submitted_at).where(Trial.participant_pk == participant.id))
    stored += session.scalars(
        select(AttentionResponse.submitted_at).where(AttentionResponse.participant_pk == participant.id)
    )
    return max(as_utc(t) for t in stored if t is not None)


def require_listened(
    session: Session,
    trial: Trial,
    durations_s: dict[str | None, float],
    response_time_ms: int,
    now: datetime,
) -> None:
    """Refuse a page's answers unless the server saw each of its playbacks (the page's one, slot None; or
    every slot of a slider page) played to the end (409 "listen_first"), or when the page's response time is
    longer than the server's time since the page became the participant's next step (page_opened_at), before
    which nothing the page measures can have happened (400).

    Not from the server's receipt of the `ended`: that event can arrive late (a restart, the page's retry
    backoff), and then every submission of the page would be refused, its retries too (both clocks advance
    together). The listening rule itself stays on the events' server times."""
    by_slot: dict[str | None, list[Event]] = {}
    for e in session.scalars(select(Event).where(Event.trial_pk == trial.id).order_by(Event.id)):
        by_slot.setdefault(e.slot, []).append(e)
    for slot, d in durations_s.items():
        _require_complete(by_slot.get(slot, []), trial, d, slot)
    open_s = (now - page_opened_at(session, trial.participant)).total_seconds()
    if response_time_ms / 1000 > open_s + RESPONSE_TIME_SLACK_S:
        raise ParticipantError(
            400,
            "bad_request",
            f"response_time_ms: {response_time_ms} ms is longer than the {open_s:.1f} s since this page "
            f"became the participant's next step (+ {RESPONSE_TIME_SLACK_S:g} s)",
        )
