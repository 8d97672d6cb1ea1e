"""What the server knows about a trial's playback, from the events the page logged (study/models.py `Event`,
received times by the server's clock): plays, pauses, hidden page, the first complete playback. The rule the
participant routes enforce before storing answers: this trial's play and the end of its audio arrived at
least the clip's duration (minus LISTEN_TOLERANCE_S) apart. Also the trials export's columns (docs/export.md).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from study.errors import ParticipantError
from study.models import Event, Trial, as_utc

# The page sends play and end as they happen; their arrival can differ from the playback by network delays.
# Half a second is far below any clip of the study (2 s and more) and above a delayed request's usual lag.
LISTEN_TOLERANCE_S = 0.5
# response_time_ms counts from the end of the first complete playback on the page, whose event reaches the
# server a little later; a time longer than the server's own elapsed time plus this cannot be right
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


def trial_events(session: Session, trial: Trial) -> list[Event]:
    return list(session.scalars(select(Event).where(Event.trial_pk == trial.id).order_by(Event.id)))


def require_listened(
    session: Session, trial: Trial, duration_s: float, response_time_ms: int, now: datetime
) -> None:
    """Refuse a trial's answers unless the server saw this trial played to the end (409 "listen_first"), or
    when the page's response time is longer than the server's time since that end allows (400)."""
    seen = playback(trial_events(session, trial), duration_s)
    where = f"trial {trial.trial_index}"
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
        raise ParticipantError(409, "listen_first", detail)
    elapsed_s = (now - seen.first_end_at).total_seconds()
    if response_time_ms / 1000 > elapsed_s + RESPONSE_TIME_SLACK_S:
        raise ParticipantError(
            400,
            "bad_request",
            f"response_time_ms: {response_time_ms} ms is longer than the {elapsed_s:.1f} s since the server "
            f"received the end of the first complete playback (+ {RESPONSE_TIME_SLACK_S:g} s)",
        )
