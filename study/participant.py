"""The participant's side of the study: entry and consent, instructions with a sound check, the trials,
attention checks and the end page, plus the opaque media URLs. Every step is derived from the database, never
from the page.

The session cookie holds only the participant's public id; a reload, a second tab or a lost connection resumes
at the first unanswered step.
"""

from __future__ import annotations

import io
import math
import re
import secrets
import wave
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from flask import (
    Blueprint,
    Response,
    abort,
    current_app,
    g,
    jsonify,
    redirect,
    render_template,
    request,
    send_file,
    url_for,
)
from flask import session as cookie
from flask_wtf.csrf import CSRFError, generate_csrf, validate_csrf
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from werkzeug.security import safe_join

from study.allocation import SOUND_CHECK_BEEPS, ActiveStudy, AllocationError, active_study, start_participant
from study.db import get_session, write_transaction
from study.definition import SCALE_POINTS, StudyDefinition
from study.design import POSITIONS
from study.i18n import TRIAL_TEXT_KEYS, choose_language, t
from study.models import AttentionResponse, Event, Participant, Rating, Trial, TrialSlot, utcnow

bp = Blueprint("participant", __name__)

EVENT_TYPES = ("play", "pause", "ended", "replay", "visibility_hidden", "visibility_visible", "load_error")
MAX_EVENTS_PER_REQUEST = 200
MAX_RESPONSE_TIME_MS = 24 * 3600 * 1000
RECRUITMENT_PARAMS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
MAX_PARAM_LENGTH = 200
BEEP_SR = 16000
BEEP_S, GAP_S, BEEP_HZ = 0.18, 0.42, 660.0
MINUTES_PER_TRIAL = 1.2
MEDIA_TOKEN_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")


class ParticipantError(ValueError):
    """A request the participant routes refuse; `status` is the HTTP code and `key` the translated message."""

    def __init__(self, status: int, key: str, detail: str = "") -> None:
        super().__init__(detail or key)
        self.status, self.key, self.detail = status, key, detail


def as_utc(dt: datetime) -> datetime:
    # SQLite hands back naive datetimes; everything stored is UTC
    return dt if dt.tzinfo is not None else dt.replace(tzinfo=UTC)


@dataclass(frozen=True)
class Step:
    kind: str  # "instructions", "trial", "check" or "end"
    trial_index: int | None = None
    check_id: str | None = None

    def url(self) -> str:
        if self.kind == "trial":
            return url_for("participant.trial", trial_index=self.trial_index)
        if self.kind == "check":
            return url_for("participant.attention_check", check_id=self.check_id)
        return url_for(f"participant.{self.kind}")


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


def _study() -> ActiveStudy:
    study = active_study()
    if study is None:
        raise ParticipantError(503, "no_study", "no study is loaded: run `flask --app study load-stimuli`")
    g.definition = study.definition
    return study


def _participant(session: Session, study: ActiveStudy, *, for_update: bool = False) -> Participant:
    """The participant of the session cookie, in the active study; 403 without one."""
    public_id = cookie.get("participant")
    if not isinstance(public_id, str):
        raise ParticipantError(403, "no_session", "no participant in this session")
    query = select(Participant).where(Participant.public_id == public_id, Participant.study_pk == study.pk)
    participant = session.scalars(query.with_for_update() if for_update else query).one_or_none()
    if participant is None:
        raise ParticipantError(403, "no_session", "the session's participant is not in the running study")
    g.lang = participant.language
    return participant


def _expired(participant: Participant, now: datetime) -> bool:
    return participant.status == "expired" or (
        participant.status == "active" and as_utc(participant.reserved_until) <= now
    )


def _require_live(participant: Participant, now: datetime) -> None:
    if _expired(participant, now):
        raise ParticipantError(410, "expired", "the reservation of this participation has expired")


def _complete_if_done(
    session: Session, participant: Participant, definition: StudyDefinition, now: datetime
) -> Step:
    step = next_step(session, participant, definition)
    if step.kind == "end" and participant.status == "active":
        participant.status = "completed"
        participant.completed_at = now
    return step


def _apply_exclusion(session: Session, participant: Participant, definition: StudyDefinition) -> None:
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


# ---------------------------------------------------------------- entry and consent


def json_body(*, force: bool = False) -> object:
    """The request's JSON (None when it is not JSON); nesting too deep to parse is bad input, not a 500."""
    try:
        return request.get_json(silent=True, force=force)
    except RecursionError:
        raise ParticipantError(400, "bad_request", "the JSON body is nested too deeply") from None


def _recruitment_params(source) -> dict[str, str | None]:
    params = {}
    for name in RECRUITMENT_PARAMS:
        value = (source.get(name) or "").strip()
        if len(value) > MAX_PARAM_LENGTH:
            raise ParticipantError(400, "bad_request", f"{name}: longer than {MAX_PARAM_LENGTH} characters")
        if any(ord(c) < 32 or ord(c) == 127 for c in value):
            # a NUL cannot even be queried in PostgreSQL; no recruitment id contains control characters
            raise ParticipantError(400, "bad_request", f"{name}: contains control characters")
        params[name] = value or None
    return params


def _render_entry(
    study: ActiveStudy, params: dict[str, str | None], *, error: str | None = None, status: int = 200
):
    d = study.definition
    return (
        render_template(
            "welcome.html",
            title=d.title[g.lang],
            n_trials=d.n_trials,
            minutes=max(1, math.ceil(d.n_trials * MINUTES_PER_TRIAL + 3)),
            min_width=d.min_screen_width_px,
            min_height=d.min_screen_height_px,
            params=params,
            error=error,
        ),
        status,
    )


def _returning_participant(study, params: dict[str, str | None]) -> Participant | None:
    """The participant who already started with this recruitment id, if any (they resume their own session);
    the same id from another SESSION_ID is refused: one participation per id and study."""
    if params["PROLIFIC_PID"] is None:
        return None
    existing = (
        get_session()
        .scalars(
            select(Participant).where(
                Participant.study_pk == study.pk, Participant.recruitment_id == params["PROLIFIC_PID"]
            )
        )
        .one_or_none()
    )
    if existing is not None:
        g.lang = existing.language
        if existing.recruitment_session_id != params["SESSION_ID"]:
            raise ParticipantError(409, "already_done", "this recruitment id took part in another session")
    return existing


def _resume_as(participant: Participant):
    cookie.clear()
    cookie["participant"] = participant.public_id
    cookie.permanent = True
    return redirect(url_for("participant.resume"))


@bp.get("/")
def entry():
    study = _study()
    d = study.definition
    g.lang = choose_language(d.languages, d.language, d.default_language)
    params = _recruitment_params(request.args)
    session = get_session()
    existing = _returning_participant(study, params)
    if existing is not None:
        return _resume_as(existing)
    if params["PROLIFIC_PID"] is None and isinstance(cookie.get("participant"), str):
        found = session.scalars(
            select(Participant.id).where(
                Participant.public_id == cookie["participant"], Participant.study_pk == study.pk
            )
        ).one_or_none()
        if found is not None:
            return redirect(url_for("participant.resume"))
    return _render_entry(study, params)


@bp.post("/consent")
def consent():
    study = _study()
    d = study.definition
    g.lang = choose_language(d.languages, d.language, d.default_language)
    params = _recruitment_params(request.form)
    if request.form.get("consent") != "yes":
        return _render_entry(study, params, error=t("consent_required"), status=400)
    try:
        width = int(request.form.get("screen_width", ""))
        height = int(request.form.get("screen_height", ""))
    except ValueError:
        return _render_entry(study, params, error=t("screen_unknown"), status=400)
    if width < d.min_screen_width_px or height < d.min_screen_height_px:
        message = t(
            "screen_too_small",
            width=width,
            height=height,
            min_width=d.min_screen_width_px,
            min_height=d.min_screen_height_px,
        )
        return _render_entry(study, params, error=message, status=400)
    # a retried POST whose first answer was lost, or a second tab consenting: resume, never a second start
    existing = _returning_participant(study, params)
    if existing is not None:
        return _resume_as(existing)
    try:
        public_id = start_participant(
            study,
            language=g.lang,
            recruitment_id=params["PROLIFIC_PID"],
            recruitment_study_id=params["STUDY_ID"],
            recruitment_session_id=params["SESSION_ID"],
            screen_width_px=width,
            screen_height_px=height,
            user_agent=request.user_agent.string,
        )
    except AllocationError as exc:
        raise ParticipantError(409, exc.code, str(exc)) from None
    except IntegrityError:
        # the unique (study, recruitment id) key caught a second tab starting at the same instant
        get_session().rollback()
        existing = _returning_participant(study, params)
        if existing is None:
            raise
        return _resume_as(existing)
    cookie.clear()
    cookie["participant"] = public_id
    cookie.permanent = True
    return redirect(url_for("participant.resume"))


@bp.get("/p/")
def resume():
    study = _study()
    session = get_session()
    participant = _participant(session, study)
    _require_live(participant, utcnow())
    return redirect(next_step(session, participant, study.definition).url())


# ---------------------------------------------------------------- instructions and sound check


def beeps_wav(n_beeps: int) -> bytes:
    """`n_beeps` short tones as 16-bit mono PCM WAV, with soft edges so they do not click."""
    beep_n, gap_n = round(BEEP_S * BEEP_SR), round(GAP_S * BEEP_SR)
    t_s = np.arange(beep_n) / BEEP_SR
    ramp = np.minimum(1.0, np.minimum(t_s, BEEP_S - t_s) / 0.01)
    beep = 0.5 * ramp * np.sin(2 * np.pi * BEEP_HZ * t_s)
    period = np.concatenate([beep, np.zeros(gap_n)])
    signal = np.concatenate([np.zeros(gap_n), np.tile(period, n_beeps)])
    pcm = (signal * 32767).astype("<i2")
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(BEEP_SR)
        w.writeframes(pcm.tobytes())
    return buf.getvalue()


def _render_instructions(*, error: str | None = None, status: int = 200):
    return render_template("instructions.html", error=error), status


@bp.get("/p/instructions")
def instructions():
    study = _study()
    session = get_session()
    participant = _participant(session, study)
    _require_live(participant, utcnow())
    if participant.sound_check_passed_at is not None:
        return redirect(next_step(session, participant, study.definition).url())
    return _render_instructions()


@bp.get("/p/sound-check.wav")
def sound_check_audio():
    study = _study()
    participant = _participant(get_session(), study)
    response = Response(beeps_wav(participant.sound_check_beeps), mimetype="audio/wav")
    response.headers["Cache-Control"] = "no-store"
    return response


@bp.post("/p/instructions")
def instructions_submit():
    study = _study()
    with write_transaction() as session:
        participant = _participant(session, study, for_update=True)
        now = utcnow()
        _require_live(participant, now)
        if participant.sound_check_passed_at is None:
            answer = request.form.get("beeps", "").strip()
            participant.sound_check_attempts += 1
            if not answer.isdigit() or int(answer) != participant.sound_check_beeps:
                # a new count each time, so guessing again does not pass
                participant.sound_check_beeps = secrets.choice(SOUND_CHECK_BEEPS)
                failed = True
            else:
                participant.sound_check_passed_at = now
                failed = False
        else:
            failed = False
        target = next_step(session, participant, study.definition).url()
    if failed:
        return _render_instructions(error=t("sound_wrong"), status=400)
    return redirect(target)


# ---------------------------------------------------------------- trials


def _trial_urls(trial: Trial) -> tuple[str, list[str]]:
    audio = url_for("participant.media", token=trial.audio_token)
    motions = [url_for("participant.media", token=s.media_token) for s in trial.slots]
    return audio, motions


def trial_config(
    study: ActiveStudy, participant: Participant, trial: Trial, next_trial: Trial | None
) -> dict:
    """The JSON of <script id="trial-config"> (docs/study.md): opaque token URLs, no condition named."""
    audio_url, motion_urls = _trial_urls(trial)
    prefetch = None
    if next_trial is not None:
        next_audio, next_motions = _trial_urls(next_trial)
        prefetch = {"audio_url": next_audio, "motion_urls": next_motions}
    submit_url = url_for("participant.trial_submit", trial_index=trial.trial_index)
    return {
        "trial_index": trial.trial_index,
        "n_trials": study.definition.n_trials,
        "audio_url": audio_url,
        "motion_urls": motion_urls,
        "prefetch": prefetch,
        "submit_url": submit_url,
        "events_url": url_for("participant.trial_events", trial_index=trial.trial_index),
        "csrf_token": generate_csrf(),
        "lang": g.lang,
        "text": {key: t(key) for key in TRIAL_TEXT_KEYS},
    }


def render_trial(
    study: ActiveStudy, config: dict, *, heading: str, conditions: list[str] | None = None
) -> str:
    """The trial page; `conditions` (left, centre, right) is shown only on the researcher's preview."""
    d = study.definition
    return render_template(
        "trial.html",
        config=config,
        heading=heading,
        positions=POSITIONS,
        position_labels={p: t(f"position_{p}") for p in POSITIONS},
        questions=[(q.id, q.text[g.lang]) for q in d.questions],
        scale=list(enumerate(d.scale[g.lang], start=1)),
        play_label=d.buttons["play"][g.lang],
        submit_label=d.buttons["submit"][g.lang],
        conditions=conditions,
        min_width=d.min_screen_width_px,
        min_height=d.min_screen_height_px,
    )


def _load_trial(session: Session, participant: Participant, trial_index: int) -> Trial | None:
    return session.scalars(
        select(Trial).where(Trial.participant_pk == participant.id, Trial.trial_index == trial_index)
    ).one_or_none()


@bp.get("/p/trial/<int:trial_index>")
def trial(trial_index: int):
    study = _study()
    session = get_session()
    participant = _participant(session, study)
    _require_live(participant, utcnow())
    step = next_step(session, participant, study.definition)
    if step.kind != "trial" or step.trial_index != trial_index:
        return redirect(step.url())
    current = _load_trial(session, participant, trial_index)
    following = None
    d = study.definition
    if trial_index + 1 < d.n_trials and not d.checks_after(trial_index + 1):
        following = _load_trial(session, participant, trial_index + 1)
    config = trial_config(study, participant, current, following)
    heading = t("trial_heading", n=trial_index + 1, total=d.n_trials)
    return render_trial(study, config, heading=heading)


def validate_answers(body: object, question_ids: tuple[str, ...]) -> tuple[dict[str, dict[str, int]], int]:
    """Check a submission body exactly; returns (answers, response_time_ms), else ParticipantError(400)."""

    def bad(detail: str) -> ParticipantError:
        return ParticipantError(400, "bad_request", detail)

    if not isinstance(body, dict):
        raise bad("the body must be a JSON object")
    extra = sorted(set(body) - {"answers", "response_time_ms"})
    if extra:
        raise bad(f"unexpected field(s) {extra}")
    answers = body.get("answers")
    if not isinstance(answers, dict):
        raise bad("answers: must be an object of position -> {question: rating}")
    for name, keys, got in (("answers", POSITIONS, answers),):
        missing, unexpected = [k for k in keys if k not in got], sorted(set(got) - set(keys))
        if missing or unexpected:
            raise bad(f"{name}: expected exactly {list(keys)}, missing {missing}, unexpected {unexpected}")
    clean: dict[str, dict[str, int]] = {}
    for position in POSITIONS:
        group = answers[position]
        if not isinstance(group, dict):
            raise bad(f"answers.{position}: must be an object of question -> rating")
        missing, unexpected = (
            [q for q in question_ids if q not in group],
            sorted(set(group) - set(question_ids)),
        )
        if missing or unexpected:
            raise bad(
                f"answers.{position}: expected exactly {list(question_ids)}, "
                f"missing {missing}, unexpected {unexpected}"
            )
        clean[position] = {}
        for q in question_ids:
            value = group[q]
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= SCALE_POINTS:
                raise bad(f"answers.{position}.{q}: must be an integer 1..{SCALE_POINTS}, got {value!r}")
            clean[position][q] = value
    rt = body.get("response_time_ms")
    if (
        isinstance(rt, bool)
        or not isinstance(rt, int | float)
        or not math.isfinite(rt)
        or not 0 <= rt <= MAX_RESPONSE_TIME_MS
    ):
        raise bad(
            f"response_time_ms: must be a number of milliseconds in 0..{MAX_RESPONSE_TIME_MS}, got {rt!r}"
        )
    return clean, round(rt)


def _stored_answers(session: Session, trial: Trial) -> dict[str, dict[str, int]]:
    stored: dict[str, dict[str, int]] = {}
    for r in session.scalars(select(Rating).where(Rating.trial_pk == trial.id)):
        stored.setdefault(r.position, {})[r.question] = r.rating
    return stored


@bp.post("/p/trial/<int:trial_index>")
def trial_submit(trial_index: int):
    """Store a trial's answers in one transaction; an identical resubmission changes nothing."""
    study = _study()
    d = study.definition
    answers, response_time_ms = validate_answers(json_body(), d.question_ids)
    with write_transaction() as session:
        participant = _participant(session, study, for_update=True)
        now = utcnow()
        _require_live(participant, now)
        trial = _load_trial(session, participant, trial_index)
        if trial is None:
            raise ParticipantError(
                404, "not_found", f"trial {trial_index} does not exist (0..{d.n_trials - 1})"
            )
        if trial.submitted_at is not None:
            if _stored_answers(session, trial) != answers:
                raise ParticipantError(
                    409, "conflict", f"trial {trial_index} was saved with different answers"
                )
            status = "already_saved"
            step = next_step(session, participant, d)
        else:
            step = next_step(session, participant, d)
            if step.kind != "trial" or step.trial_index != trial_index:
                expected = step.trial_index if step.kind == "trial" else step.kind
                raise ParticipantError(
                    409, "out_of_order", f"trial {trial_index} is not the next step ({expected})"
                )
            for position in POSITIONS:
                for q in d.question_ids:
                    session.add(
                        Rating(trial_pk=trial.id, position=position, question=q, rating=answers[position][q])
                    )
            trial.submitted_at = now
            trial.response_time_ms = response_time_ms
            session.flush()
            step = _complete_if_done(session, participant, d, now)
            status = "saved"
    return jsonify({"status": status, "next_url": step.url()})


def _validate_events(body: object) -> list[dict]:
    def bad(detail: str) -> ParticipantError:
        return ParticipantError(400, "bad_request", detail)

    if not isinstance(body, dict):
        raise bad("the body must be a JSON object")
    extra = sorted(set(body) - {"events", "csrf_token"})
    if extra:
        raise bad(f"unexpected field(s) {extra}")
    events = body.get("events")
    if not isinstance(events, list) or not 1 <= len(events) <= MAX_EVENTS_PER_REQUEST:
        raise bad(f"events: must be a list of 1..{MAX_EVENTS_PER_REQUEST} events")
    clean = []
    for i, e in enumerate(events):
        if not isinstance(e, dict) or sorted(set(e) - {"type", "t_client_ms", "audio_time_s"}):
            raise bad(f"events[{i}]: must be an object with type, t_client_ms and audio_time_s")
        if e.get("type") not in EVENT_TYPES:
            raise bad(f"events[{i}].type: must be one of {list(EVENT_TYPES)}, got {e.get('type')!r}")
        for key, optional in (("t_client_ms", False), ("audio_time_s", True)):
            value = e.get(key)
            if value is None and optional:
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
                or value < 0
            ):
                raise bad(f"events[{i}].{key}: must be a non-negative number, got {value!r}")
        clean.append(
            {"type": e["type"], "t_client_ms": float(e["t_client_ms"]), "audio_time_s": e.get("audio_time_s")}
        )
    return clean


@bp.post("/p/trial/<int:trial_index>/events")
def trial_events(trial_index: int):
    """Log playback events; the CSRF token comes as X-CSRFToken or, from sendBeacon, as a body field."""
    body = json_body(force=True)
    token = request.headers.get("X-CSRFToken") or (body.get("csrf_token") if isinstance(body, dict) else None)
    try:
        validate_csrf(token)
    except Exception as exc:  # flask-wtf raises ValidationError for a missing, bad or expired token
        raise CSRFError(str(exc)) from None
    events = _validate_events(body)
    study = _study()
    with write_transaction() as session:
        participant = _participant(session, study)
        now = utcnow()
        _require_live(participant, now)
        trial = _load_trial(session, participant, trial_index)
        if trial is None:
            raise ParticipantError(404, "not_found", f"trial {trial_index} does not exist")
        for e in events:
            session.add(Event(trial_pk=trial.id, received_at=now, **e))
    return Response(status=204)


# ---------------------------------------------------------------- attention checks and the end


def _render_check(study: ActiveStudy, check_id: str, *, error: str | None = None, status: int = 200):
    d = study.definition
    check = next(c for c in d.attention_checks if c.id == check_id)
    return (
        render_template(
            "check.html",
            check_id=check.id,
            text=check.text[g.lang],
            scale=list(enumerate(d.scale[g.lang], start=1)),
            error=error,
        ),
        status,
    )


@bp.get("/p/check/<check_id>")
def attention_check(check_id: str):
    study = _study()
    session = get_session()
    participant = _participant(session, study)
    _require_live(participant, utcnow())
    step = next_step(session, participant, study.definition)
    if step.kind != "check" or step.check_id != check_id:
        return redirect(step.url())
    return _render_check(study, check_id)


@bp.post("/p/check/<check_id>")
def attention_check_submit(check_id: str):
    study = _study()
    d = study.definition
    answer = request.form.get("answer", "")
    if not answer.isdigit() or not 1 <= int(answer) <= SCALE_POINTS:
        _participant(get_session(), study)  # sets the language of the page
        if not any(c.id == check_id for c in d.attention_checks):
            abort(404)
        return _render_check(study, check_id, error=t("attention_required"), status=400)
    with write_transaction() as session:
        participant = _participant(session, study, for_update=True)
        now = utcnow()
        _require_live(participant, now)
        step = next_step(session, participant, d)
        if step.kind != "check" or step.check_id != check_id:
            raise ParticipantError(409, "out_of_order", f"attention check {check_id!r} is not the next step")
        check = next(c for c in d.attention_checks if c.id == check_id)
        session.add(
            AttentionResponse(
                participant_pk=participant.id,
                check_id=check_id,
                answer=int(answer),
                expected=check.answer,
                passed=int(answer) == check.answer,
                submitted_at=now,
            )
        )
        session.flush()
        _apply_exclusion(session, participant, d)
        target = _complete_if_done(session, participant, d, now).url()
    return redirect(target)


@bp.get("/p/end")
def end():
    study = _study()
    session = get_session()
    participant = _participant(session, study)
    if participant.status != "completed":
        _require_live(participant, utcnow())
        return redirect(next_step(session, participant, study.definition).url())
    d = study.definition
    return render_template("end.html", code=d.completion_code, redirect_url=d.completion_url())


# ---------------------------------------------------------------- media and vendored three.js


def send_stimulus(folder: Path, rel_path: str, mimetype: str) -> Response:
    """A stimulus file's bytes; no ETag or Last-Modified, which would let a page tell the files apart."""
    path = safe_join(str(folder), rel_path)
    if path is None or not Path(path).is_file():
        current_app.logger.error("stimulus file %s is missing under %s", rel_path, folder)
        abort(404)
    response = Response(Path(path).read_bytes(), mimetype=mimetype)
    response.headers["Cache-Control"] = "private, max-age=3600"
    return response


@bp.get("/m/<token>")
def media(token: str):
    """A trial's audio or motion file by its opaque token, only for the session that owns it."""
    if not MEDIA_TOKEN_RE.fullmatch(token):
        abort(404)  # not a token the app hands out (secrets.token_urlsafe): no query for it
    study = _study()
    session = get_session()
    participant = _participant(session, study)
    row = session.execute(
        select(TrialSlot)
        .join(Trial)
        .where(TrialSlot.media_token == token, Trial.participant_pk == participant.id)
    ).scalar_one_or_none()
    if row is not None:
        return send_stimulus(study.stimuli_dir, row.stimulus.path, "text/plain")
    trial_row = session.scalars(
        select(Trial).where(Trial.audio_token == token, Trial.participant_pk == participant.id)
    ).one_or_none()
    if trial_row is None:
        abort(404)
    return send_stimulus(study.stimuli_dir, trial_row.utterance.audio_path, "audio/wav")


@bp.get("/vendor/three/<path:filename>")
def vendor_three(filename: str):
    """three.js from the npm install (node_modules/three), joined safely; 404 outside it."""
    root = Path(current_app.config["VENDOR_DIR"]) / "three"
    path = safe_join(str(root), filename)
    if path is None or not Path(path).is_file():
        abort(404)
    mimetype = "text/javascript" if filename.endswith(".js") else None
    response = send_file(path, mimetype=mimetype, max_age=86400)
    return response
