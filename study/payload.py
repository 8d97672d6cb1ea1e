"""What the participant pages may send, checked exactly: a trial's answers, a batch of playback events, the
recruitment parameters. The one home of the limits the server enforces (event types, batch size), which also
reach the trial page through its config (`limits()`) and the database through study/models.py's constraints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from study.design import POSITIONS
from study.errors import ParticipantError

EVENT_TYPES = ("play", "pause", "ended", "replay", "visibility_hidden", "visibility_visible", "load_error")
MAX_EVENTS_PER_BATCH = 200
# response_time_ms runs from the end of the first complete playback to the submission: in under a tenth of a
# second nobody has answered nine questions (0 is a page that did not measure), and a day is no time of one
# page; the server also refuses a time longer than its own clock allows (study/listening.py)
MIN_RESPONSE_TIME_MS = 100
MAX_RESPONSE_TIME_MS = 24 * 3600 * 1000
RECRUITMENT_PARAMS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
MAX_PARAM_LENGTH = 200
_EVENT_KEYS = ("type", "t_client_ms", "audio_time_s")


def limits() -> dict[str, object]:
    """The limits of this module as the trial page's config carries them (docs/study.md)."""
    return {"event_types": list(EVENT_TYPES), "max_events_per_batch": MAX_EVENTS_PER_BATCH}


def _bad(detail: str) -> ParticipantError:
    return ParticipantError(400, "bad_request", detail)


def _exactly(name: str, expected: tuple[str, ...], got: Mapping) -> None:
    missing, unexpected = [k for k in expected if k not in got], sorted(set(got) - set(expected))
    if missing or unexpected:
        raise _bad(f"{name}: expected exactly {list(expected)}, missing {missing}, unexpected {unexpected}")


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def validate_answers(
    body: object, question_ids: tuple[str, ...], *, scale_min: int, scale_max: int
) -> tuple[dict[str, dict[str, int]], int]:
    """Check a submission body exactly; returns (answers, response_time_ms), else ParticipantError(400)."""
    if not isinstance(body, dict):
        raise _bad("the body must be a JSON object")
    extra = sorted(set(body) - {"answers", "response_time_ms"})
    if extra:
        raise _bad(f"unexpected field(s) {extra}")
    answers = body.get("answers")
    if not isinstance(answers, dict):
        raise _bad("answers: must be an object of position -> {question: rating}")
    _exactly("answers", POSITIONS, answers)
    clean: dict[str, dict[str, int]] = {}
    for position in POSITIONS:
        group = answers[position]
        if not isinstance(group, dict):
            raise _bad(f"answers.{position}: must be an object of question -> rating")
        _exactly(f"answers.{position}", question_ids, group)
        clean[position] = {}
        for q in question_ids:
            value = group[q]
            if isinstance(value, bool) or not isinstance(value, int) or not scale_min <= value <= scale_max:
                raise _bad(
                    f"answers.{position}.{q}: must be an integer {scale_min}..{scale_max}, got {value!r}"
                )
            clean[position][q] = value
    rt = body.get("response_time_ms")
    if not _is_number(rt) or not MIN_RESPONSE_TIME_MS <= rt <= MAX_RESPONSE_TIME_MS:
        raise _bad(
            "response_time_ms: must be a number of milliseconds in "
            f"{MIN_RESPONSE_TIME_MS}..{MAX_RESPONSE_TIME_MS}, got {rt!r}"
        )
    return clean, round(rt)


def validate_events(body: object) -> list[dict]:
    """Check a batch of playback events; returns them as stored (t_client_ms a float), else
    ParticipantError(400)."""
    if not isinstance(body, dict):
        raise _bad("the body must be a JSON object")
    extra = sorted(set(body) - {"events", "csrf_token"})
    if extra:
        raise _bad(f"unexpected field(s) {extra}")
    events = body.get("events")
    if not isinstance(events, list) or not 1 <= len(events) <= MAX_EVENTS_PER_BATCH:
        raise _bad(f"events: must be a list of 1..{MAX_EVENTS_PER_BATCH} events")
    clean = []
    for i, e in enumerate(events):
        if not isinstance(e, dict) or set(e) - set(_EVENT_KEYS):
            raise _bad(f"events[{i}]: must be an object with type, t_client_ms and audio_time_s")
        if e.get("type") not in EVENT_TYPES:
            raise _bad(f"events[{i}].type: must be one of {list(EVENT_TYPES)}, got {e.get('type')!r}")
        for key, optional in (("t_client_ms", False), ("audio_time_s", True)):
            value = e.get(key)
            if value is None and optional:
                continue
            if not _is_number(value) or value < 0:
                raise _bad(f"events[{i}].{key}: must be a non-negative number, got {value!r}")
        clean.append(
            {"type": e["type"], "t_client_ms": float(e["t_client_ms"]), "audio_time_s": e.get("audio_time_s")}
        )
    return clean


def recruitment_params(source: Mapping[str, str]) -> dict[str, str | None]:
    """PROLIFIC_PID, STUDY_ID and SESSION_ID from a query string or form (None when absent or empty)."""
    params = {}
    for name in RECRUITMENT_PARAMS:
        value = (source.get(name) or "").strip()
        if len(value) > MAX_PARAM_LENGTH:
            raise _bad(f"{name}: longer than {MAX_PARAM_LENGTH} characters")
        if any(ord(c) < 32 or ord(c) == 127 for c in value):
            # a NUL cannot even be queried in PostgreSQL; no recruitment id contains control characters
            raise _bad(f"{name}: contains control characters")
        params[name] = value or None
    return params
