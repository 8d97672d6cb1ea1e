"""A participation's steps, from the database alone (no request needed): the next unanswered step, expiry,
the sound check, saving a page's answers (after the server saw it, or each of its slots, played to the end),
a slider's draft value, an attention check's answer, completion, exclusion and screening out
(docs/study.md). The participant routes (study/participant.py) call these inside their transaction.

Every step answers a repeat of the same submission as it answered the first (a page whose response was lost
retries it), and refuses a different second answer with ParticipantError "answer_changed", whose message tells
the participant to reload.
"""

from __future__ import annotations

import unicodedata
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from study.active import ActiveStudy
from study.checks import draw_number
from study.definition import AttentionCheck, StudyDefinition
from study.errors import ParticipantError
from study.listening import require_listened, require_played
from study.models import AttentionResponse, Participant, Rating, SliderValue, Trial, TrialSlot, as_utc
from study.payload import AnswerShape, validate_answers, validate_slider_value
from study.protocols import SLIDERS


@dataclass(frozen=True)
class Step:
    """Where a participant is: "instructions", "trial" (with its index; `check_id` for an in-trial check's
    page), "check" (an instructed-answer page, with its id) or "end"."""

    kind: str
    trial_index: int | None = None
    check_id: str | None = None


def n_trials_done(session: Session, participant: Participant) -> int:
    return session.scalar(
        select(func.count())
        .select_from(Trial)
        .where(
            Trial.participant_pk == participant.id,
            Trial.submitted_at.is_not(None),
            Trial.check_id.is_(None),
        )
    )


def next_step(session: Session, participant: Participant, definition: StudyDefinition) -> Step:
    """The first unanswered step; rating trials are answered strictly in order, so their count is the next
    index; the checks due after that many come first, in the definition's order. A screened-out
    participant's only step is the end."""
    if participant.status == "screened_out":
        return Step("end")
    if participant.sound_check_passed_at is None:
        return Step("instructions")
    n_done = n_trials_done(session, participant)
    answered = set(
        session.scalars(
            select(AttentionResponse.check_id).where(AttentionResponse.participant_pk == participant.id)
        )
    )
    # a check slot is part of its rating page, not a step of its own
    steps = [c for c in definition.attention_checks if c.kind != "slot"]
    for check in sorted(steps, key=lambda c: c.after_n_trials):
        if check.after_n_trials <= n_done and check.id not in answered:
            if check.kind == "trial":
                return Step("trial", trial_index=definition.trial_check_index(check.id), check_id=check.id)
            return Step("check", check_id=check.id)
    if n_done < definition.n_trials:
        return Step("trial", trial_index=n_done)
    return Step("end")


def page_number(session: Session, participant: Participant, definition: StudyDefinition) -> int:
    """The 1-based number of the participant's current trial page among all n_pages (in-trial checks
    count as pages, so a check looks like any other page)."""
    n_checks_done = session.scalar(
        select(func.count())
        .select_from(AttentionResponse)
        .where(AttentionResponse.participant_pk == participant.id, AttentionResponse.kind == "trial")
    )
    return n_trials_done(session, participant) + n_checks_done + 1


def following_trial_index(definition: StudyDefinition, step: Step) -> int | None:
    """The trial page after `step` (a trial page) once it is answered, for prefetching its files; None when
    the next step is not a trial page (an instructed-answer page or the end)."""
    done = step.trial_index + 1 if step.check_id is None else definition.check(step.check_id).after_n_trials
    due = list(definition.checks_after(done))
    if step.check_id is not None:
        due = due[[c.id for c in due].index(step.check_id) + 1 :]
    if due:
        return definition.trial_check_index(due[0].id) if due[0].kind == "trial" else None
    return done if done < definition.n_trials else None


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


def _changed(what: str) -> ParticipantError:
    return ParticipantError(409, "answer_changed", f"{what} was already answered differently")


# ---------------------------------------------------------------- the sound check


def normalise_number(answer: str) -> str:
    """What the participant typed, as ASCII digits: full-width digits (a Japanese IME) and spaces allowed."""
    return "".join(unicodedata.normalize("NFKC", answer).split())


def answer_sound_check(
    participant: Participant, definition: StudyDefinition, answer: str, attempt: int, now: datetime
) -> str:
    """One sound-check form: "passed", "wrong" (a new number is drawn) or "screened_out" (the last allowed
    attempt was wrong). `attempt` is the form's attempt number (the attempts made when it was shown): a
    repeat of the latest attempt with the same answer gets that attempt's outcome again and costs nothing;
    anything else already answered is refused ("answer_changed")."""
    number = normalise_number(answer)
    log = list(participant.sound_check_log or [])
    if attempt < len(log):
        entry = log[attempt]
        if attempt != len(log) - 1 or entry["answer"] != number:
            raise _changed(f"sound check attempt {attempt + 1}")
        if entry["correct"]:
            return "passed"
        return "screened_out" if participant.status == "screened_out" else "wrong"
    if attempt > len(log) or participant.sound_check_passed_at is not None or participant.status != "active":
        raise _changed(f"the sound check (attempt {attempt + 1}, {len(log)} made)")
    correct = number == participant.sound_check_number
    participant.sound_check_log = [*log, {"answer": number, "correct": correct}]
    participant.sound_check_attempts = len(log) + 1
    if correct:
        participant.sound_check_passed_at = now
        return "passed"
    if len(log) + 1 >= definition.sound_check.max_attempts:
        screen_out(participant, f"failed the sound check {len(log) + 1} time(s)", now)
        return "screened_out"
    participant.sound_check_number = draw_number(definition.sound_check.n_digits)
    return "wrong"


def screen_out(participant: Participant, reason: str, now: datetime) -> None:
    """End a participation early: excluded, shown the screened-out code; its list place is released."""
    participant.status = "screened_out"
    participant.excluded = True
    participant.exclusion_reason = reason
    participant.screened_out_at = now


# ---------------------------------------------------------------- trials and attention checks


def _stored_answers(session: Session, trial: Trial, shape: AnswerShape) -> dict[str, dict[str, int]]:
    """A saved page's answers as the page sent them: its ratings and a check slot's value (on the slider
    page's one question)."""
    stored: dict[str, dict[str, int]] = {}
    for r in session.scalars(select(Rating).where(Rating.trial_pk == trial.id)):
        stored.setdefault(r.position, {})[r.question] = r.rating
    checked = session.scalars(
        select(AttentionResponse).where(
            AttentionResponse.trial_pk == trial.id, AttentionResponse.position.is_not(None)
        )
    )
    for response in checked:
        stored.setdefault(response.position, {})[shape.question_ids[0]] = response.answer
    return stored


def slot_duration_s(study: ActiveStudy, slot: TrialSlot, language: str, *, audio: bool) -> float:
    """What a slider slot plays: a check's spoken clip, a video (its own sound), the motion with the
    segment's speech (`audio`) or the motion silently on its own clock."""
    if slot.check_id is not None:
        return study.checks.clip(study.definition.check(slot.check_id).clip, language).duration_s
    if audio and slot.stimulus.kind == "motion":
        return slot.trial.utterance.duration_s
    return slot.stimulus.duration_s


def page_durations(study: ActiveStudy, trial: Trial, language: str, group_id: str) -> dict[str | None, float]:
    """The length of each playback a page needs before its answers: one for a side-by-side or pairwise page
    (its utterance's audio, or an in-trial check's instruction in the participant's language), keyed None;
    one per slot of a slider page."""
    definition = study.definition
    if definition.protocol == SLIDERS:
        audio = definition.group(group_id).audio
        return {s.position: slot_duration_s(study, s, language, audio=audio) for s in trial.slots}
    return {None: trial_duration_s(study, trial, language)}


def trial_duration_s(study: ActiveStudy, trial: Trial, language: str) -> float:
    """The length of the one clip a side-by-side or pairwise page plays (a slider page has one per slot:
    page_durations)."""
    if trial.check_id is None:
        return trial.utterance.duration_s
    return study.checks.clip(study.definition.check(trial.check_id).clip, language).duration_s


def page_shape(definition: StudyDefinition, participant: Participant, trial: Trial) -> AnswerShape:
    """What this page's answers must be (its positions or slots, its group's questions, the scale)."""
    positions = tuple(s.position for s in trial.slots)
    return definition.answer_shape(definition.group(participant.group_id), positions)


def _current_trial(
    session: Session, participant: Participant, definition: StudyDefinition, trial_index: int
) -> Trial:
    """The page `trial_index`, which must exist (404) and be the participant's next step (409)."""
    trial = load_trial(session, participant, trial_index)
    if trial is None:
        last = definition.n_pages - 1
        raise ParticipantError(404, "not_found", f"trial {trial_index} does not exist (0..{last})")
    return trial


def _require_next(
    session: Session, participant: Participant, definition: StudyDefinition, index: int
) -> None:
    step = next_step(session, participant, definition)
    if step.kind != "trial" or step.trial_index != index:
        expected = step.trial_index if step.kind == "trial" else step.kind
        raise ParticipantError(409, "out_of_order", f"trial {index} is not the next step ({expected})")


def save_trial(
    session: Session,
    participant: Participant,
    study: ActiveStudy,
    trial_index: int,
    body: object,
    now: datetime,
) -> tuple[str, Step]:
    """Check a page's answers against the page (study/payload.py) and store them; returns ("saved" or
    "already_saved", the next step). An identical resubmission changes nothing; different answers to a saved
    page are refused ("answer_changed"), and so is a page that is not the next one, or one the server has not
    seen played to the end (every slot of a slider page). A slider page's check slot is scored and stored
    apart (attention_responses), its other values become ratings; its drafts are dropped."""
    definition = study.definition
    trial = _current_trial(session, participant, definition, trial_index)
    shape = page_shape(definition, participant, trial)
    answers, response_time_ms = validate_answers(body, shape)
    if trial.submitted_at is not None:
        if _stored_answers(session, trial, shape) != answers:
            raise _changed(f"trial {trial_index}")
        return "already_saved", next_step(session, participant, definition)
    _require_next(session, participant, definition, trial_index)
    durations = page_durations(study, trial, participant.language, participant.group_id)
    require_listened(session, trial, durations, response_time_ms, now)
    check_slots = {s.position: s.check_id for s in trial.slots if s.check_id is not None}
    scale = {"scale_min": shape.scale_min, "scale_max": shape.scale_max}
    for position, group in answers.items():
        for q, value in group.items():
            if position in check_slots:
                check = definition.check(check_slots[position])
                passed, deviation = check.passes([value])
                _score(session, participant, definition, check, passed, now, trial_pk=trial.id,
                       position=position, answer=value, max_deviation=deviation)  # fmt: skip
                continue
            session.add(
                Rating(
                    trial_pk=trial.id,
                    position=position,
                    question=q,
                    rating=value,
                    forced_choice=shape.forced_choice,
                    **scale,
                )  # fmt: skip
            )
    session.execute(delete(SliderValue).where(SliderValue.trial_pk == trial.id))
    trial.submitted_at = now
    trial.response_time_ms = response_time_ms
    if trial.check_id is not None:
        check = definition.check(trial.check_id)
        passed, deviation = check.passes([a for group in answers.values() for a in group.values()])
        _score(
            session, participant, definition, check, passed, now, trial_pk=trial.id, max_deviation=deviation
        )
    session.flush()
    return "saved", complete_if_done(session, participant, definition, now)


def save_slider_value(
    session: Session,
    participant: Participant,
    study: ActiveStudy,
    trial_index: int,
    body: object,
    now: datetime,
) -> str:
    """Keep one slider's value of the current slider page (a draft until the page is submitted), once the
    server saw that slot played to the end; returns "stored", or "already_saved" for the value a submitted
    page holds (another one: "answer_changed")."""
    definition = study.definition
    trial = _current_trial(session, participant, definition, trial_index)
    shape = page_shape(definition, participant, trial)
    if definition.protocol != SLIDERS:
        raise ParticipantError(404, "not_found", f"trial {trial_index} is not a slider page")
    slot, value = validate_slider_value(body, shape)
    if trial.submitted_at is not None:
        (question,) = shape.question_ids
        if _stored_answers(session, trial, shape).get(slot, {}).get(question) != value:
            raise _changed(f"trial {trial_index}, {slot}")
        return "already_saved"
    _require_next(session, participant, definition, trial_index)
    slot_row = next(s for s in trial.slots if s.position == slot)
    audio = definition.group(participant.group_id).audio
    require_played(session, trial, slot_duration_s(study, slot_row, participant.language, audio=audio), slot)
    draft = session.scalars(
        select(SliderValue).where(SliderValue.trial_pk == trial.id, SliderValue.position == slot)
    ).one_or_none()
    if draft is None:
        session.add(SliderValue(trial_pk=trial.id, position=slot, value=value, scale_min=shape.scale_min,
                                scale_max=shape.scale_max, updated_at=now))  # fmt: skip
    else:
        draft.value, draft.updated_at = value, now
    return "stored"


def slider_drafts(session: Session, trial: Trial, shape: AnswerShape) -> dict[str, int]:
    """The values a slider page holds for a reload: its drafts, or its saved answers once submitted."""
    if trial.submitted_at is not None:
        return {p: next(iter(v.values())) for p, v in _stored_answers(session, trial, shape).items()}
    return {
        d.position: d.value
        for d in session.scalars(select(SliderValue).where(SliderValue.trial_pk == trial.id))
    }


def _score(
    session: Session,
    participant: Participant,
    definition: StudyDefinition,
    check: AttentionCheck,
    passed: bool,
    now: datetime,
    **stored: int | str | None,
) -> None:
    session.add(
        AttentionResponse(
            participant_pk=participant.id,
            check_id=check.id,
            kind=check.kind,
            expected=check.answer,
            passed=passed,
            submitted_at=now,
            scale_min=definition.scale_min,
            scale_max=definition.scale_max,
            **stored,
        )
    )
    session.flush()
    apply_exclusion(session, participant, definition, now)


def save_attention_check(
    session: Session,
    participant: Participant,
    definition: StudyDefinition,
    check_id: str,
    answer: int,
    now: datetime,
) -> Step:
    """Store an instructed-answer page's answer when it is the next step and apply the exclusion rule;
    returns the next step. The same answer again returns the next step again; another is refused."""
    stored = session.scalars(
        select(AttentionResponse).where(
            AttentionResponse.participant_pk == participant.id, AttentionResponse.check_id == check_id
        )
    ).one_or_none()
    if stored is not None:
        if stored.answer != answer:
            raise _changed(f"attention check {check_id!r}")
        return next_step(session, participant, definition)
    step = next_step(session, participant, definition)
    if step.kind != "check" or step.check_id != check_id:
        raise ParticipantError(409, "out_of_order", f"attention check {check_id!r} is not the next step")
    check = definition.check(check_id)
    _score(session, participant, definition, check, answer == check.answer, now, answer=answer)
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


def apply_exclusion(
    session: Session, participant: Participant, definition: StudyDefinition, now: datetime
) -> None:
    """Rule 1 of docs/study.md: failed attention checks beyond the definition's allowance exclude, and the
    participation ends there (screened out: the screened-out code, never the completion code)."""
    failed = session.scalar(
        select(func.count())
        .select_from(AttentionResponse)
        .where(AttentionResponse.participant_pk == participant.id, AttentionResponse.passed.is_(False))
    )
    participant.failed_attention_checks = failed
    limit = definition.max_failed_attention_checks
    if failed > limit and participant.status == "active":
        screen_out(participant, f"failed {failed} attention check(s), more than {limit} allowed", now)
