"""What the participant pages may send, checked exactly: a page's answers (per protocol: side-by-side ratings
per position and question, a slider page's values per slot, pairwise preferences per question), one slider
set as it moves, a batch of playback events, the recruitment parameters. The one home of the limits the server
enforces (event types, batch size), which also reach the pages through their config (`limits()`) and the
database through study/models.py's constraints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from study import protocols as P
from study.errors import ParticipantError

EVENT_TYPES = ("play", "pause", "ended", "replay", "visibility_hidden", "visibility_visible", "load_error")
MAX_EVENTS_PER_BATCH = 200
# response_time_ms runs from the end of the first complete playback to the submission: in under a tenth of a
# second nobody has answered a page (0 is a page that did not measure), and a day is no time of one page;
# the server also refuses a time longer than its own clock allows (study/listening.py)
MIN_RESPONSE_TIME_MS = 100
MAX_RESPONSE_TIME_MS = 24 * 3600 * 1000
RECRUITMENT_PARAMS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
MAX_PARAM_LENGTH = 200
_EVENT_KEYS = ("type", "t_client_ms", "audio_time_s", "slot")


@dataclass(frozen=True)
class AnswerShape:
    """What one page's answers must be: the protocol, the page's positions (side-by-side, pairwise) or
    slots (sliders), the question ids, and the scale (integers min..max; forced choice: not 0)."""

    protocol: str
    positions: tuple[str, ...]
    question_ids: tuple[str, ...]
    scale_min: int
    scale_max: int
    forced_choice: bool = False

    def allows(self, value: object) -> bool:
        return (
            isinstance(value, int)
            and not isinstance(value, bool)
            and self.scale_min <= value <= self.scale_max
            and not (self.forced_choice and value == 0)
        )

    def expected(self) -> str:
        if self.forced_choice:
            return f"{self.scale_min} or {self.scale_max} (a forced choice)"
        return f"an integer {self.scale_min}..{self.scale_max}"


def limits(slots: tuple[str, ...] = ()) -> dict[str, object]:
    """The limits of this module as a page's config carries them (docs/study.md); `slots` on a slider page,
    whose events must name one of them."""
    out: dict[str, object] = {
        "event_types": list(EVENT_TYPES),
        "max_events_per_batch": MAX_EVENTS_PER_BATCH,
        "slot_required": bool(slots),
    }
    if slots:
        out |= {"slots": list(slots), "value_min": P.SLIDER_MIN, "value_max": P.SLIDER_MAX}
    return out


def _bad(detail: str) -> ParticipantError:
    return ParticipantError(400, "bad_request", detail)


def _exactly(name: str, expected: tuple[str, ...], got: Mapping) -> None:
    missing, unexpected = [k for k in expected if k not in got], sorted(set(got) - set(expected))
    if missing or unexpected:
        raise _bad(f"{name}: expected exactly {list(expected)}, missing {missing}, unexpected {unexpected}")


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _value(shape: AnswerShape, where: str, value: object) -> int:
    if not shape.allows(value):
        raise _bad(f"{where}: must be {shape.expected()}, got {value!r}")
    return value  # type: ignore[return-value]  # an int: allows() checked it


def validate_answers(body: object, shape: AnswerShape) -> tuple[dict[str, dict[str, int]], int]:
    """Check a submission body exactly; returns (answers as position -> question -> value, response_time_ms),
    else ParticipantError(400). The bodies per protocol (docs/study.md):
    side-by-side `{"answers": {position: {question: v}}}`, sliders `{"answers": {slot: v}}` (its group's one
    question), pairwise `{"answers": {question: v}}` (stored at the left position: the preference for it)."""
    if not isinstance(body, dict):
        raise _bad("the body must be a JSON object")
    extra = sorted(set(body) - {"answers", "response_time_ms"})
    if extra:
        raise _bad(f"unexpected field(s) {extra}")
    answers = body.get("answers")
    if not isinstance(answers, dict):
        raise _bad("answers: must be an object (docs/study.md, the page's answers)")
    clean: dict[str, dict[str, int]] = {}
    if shape.protocol == P.SLIDERS:
        _exactly("answers", shape.positions, answers)
        (question,) = shape.question_ids
        clean = {
            slot: {question: _value(shape, f"answers.{slot}", answers[slot])} for slot in shape.positions
        }
    elif shape.protocol == P.PAIRWISE:
        _exactly("answers", shape.question_ids, answers)
        left = P.PAIRWISE_POSITIONS[0]
        clean = {left: {q: _value(shape, f"answers.{q}", answers[q]) for q in shape.question_ids}}
    else:
        _exactly("answers", shape.positions, answers)
        for position in shape.positions:
            group = answers[position]
            if not isinstance(group, dict):
                raise _bad(f"answers.{position}: must be an object of question -> rating")
            _exactly(f"answers.{position}", shape.question_ids, group)
            clean[position] = {
                q: _value(shape, f"answers.{position}.{q}", group[q]) for q in shape.question_ids
            }
    rt = body.get("response_time_ms")
    if not _is_number(rt) or not MIN_RESPONSE_TIME_MS <= rt <= MAX_RESPONSE_TIME_MS:
        raise _bad(
            "response_time_ms: must be a number of milliseconds in "
            f"{MIN_RESPONSE_TIME_MS}..{MAX_RESPONSE_TIME_MS}, got {rt!r}"
        )
    return clean, round(rt)


def validate_slider_value(body: object, shape: AnswerShape) -> tuple[str, int]:
    """One slider set on a slider page: `{"slot": "slot2", "value": 57}`; returns (slot, value)."""
    if not isinstance(body, dict):
        raise _bad("the body must be a JSON object")
    _exactly("the body", ("slot", "value"), body)
    slot = body["slot"]
    if slot not in shape.positions:
        raise _bad(f"slot: must be one of this page's slots {list(shape.positions)}, got {slot!r}")
    return slot, _value(shape, f"value of {slot}", body["value"])


def validate_events(body: object, slots: tuple[str, ...] = ()) -> list[dict]:
    """Check a batch of playback events; returns them as stored (t_client_ms a float), else
    ParticipantError(400). On a slider page (`slots`) every event names one of its slots; elsewhere none."""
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
            raise _bad(f"events[{i}]: must be an object with type, t_client_ms, audio_time_s (and slot)")
        if e.get("type") not in EVENT_TYPES:
            raise _bad(f"events[{i}].type: must be one of {list(EVENT_TYPES)}, got {e.get('type')!r}")
        for key, optional in (("t_client_ms", False), ("audio_time_s", True)):
            value = e.get(key)
            if value is None and optional:
                continue
            if not _is_number(value) or value < 0:
                raise _bad(f"events[{i}].{key}: must be a non-negative number, got {value!r}")
        slot = e.get("slot")
        if slots and slot not in slots:
            raise _bad(f"events[{i}].slot: must be one of this page's slots {list(slots)}, got {slot!r}")
        if not slots and slot is not None:
            raise _bad(f"events[{i}].slot: this page has one playback; its events name no slot, got {slot!r}")
        clean.append(
            {
                "type": e["type"],
                "t_client_ms": float(e["t_client_ms"]),
                "audio_time_s": e.get("audio_time_s"),
                "slot": slot,
            }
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
