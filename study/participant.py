"""The participant's routes (blueprint "participant"): entry and consent, instructions with the sound check,
the trial pages of the study's protocol (rating pages and in-trial checks), their events and a slider page's
values, instructed-answer pages, the end page, and the media of study/media.py. Every step is derived from
the database (study/flow.py), never from the page.

The session cookie holds only the participant's public id; a reload, a second tab or a lost connection resumes
at the first unanswered step. Every form answers a repeat of the same submission as it answered the first and
refuses a different second answer (409) with a message that tells the participant to reload.
"""

from __future__ import annotations

import re
import secrets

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
    url_for,
)
from flask import session as cookie
from flask_wtf.csrf import CSRFError, validate_csrf
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from study import media
from study.active import ActiveStudy
from study.allocation import AllocationError, start_participant
from study.clock import server_now
from study.context import json_body, running_study, session_participant, step_url, visit
from study.db import get_session, write_transaction
from study.errors import ParticipantError
from study.flow import (
    answer_sound_check,
    following_trial_index,
    load_trial,
    next_step,
    normalise_number,
    page_number,
    require_live,
    save_attention_check,
    save_slider_value,
    save_trial,
)
from study.i18n import choose_language, t
from study.models import Event, Participant, Utterance
from study.outcomes import outcome_for
from study.payload import recruitment_params, validate_events
from study.protocols import PAIRWISE, SLIDERS
from study.trial_page import page_config, render_trial, trial_view

bp = Blueprint("participant", __name__)
bp.add_url_rule("/p/sound-check.wav", view_func=media.sound_check_audio, methods=["GET"])
bp.add_url_rule("/m/<token>", view_func=media.media, methods=["GET"])
bp.add_url_rule("/vendor/three/<path:filename>", view_func=media.vendor_three, methods=["GET"])

CONSENT_ID_RE = re.compile(r"[A-Za-z0-9_-]{16,64}")

# ---------------------------------------------------------------- entry and consent


def announced_minutes(study: ActiveStudy, lang: str) -> int:
    """The study's length as the welcome page announces it: every clip a page plays once (an utterance of
    average length per page, on a slider page once per slot of its largest group; the checks' clips in
    `lang`) plus the definition's overhead per page and per study."""
    d = study.definition
    mean_s = get_session().scalar(
        select(func.coalesce(func.avg(Utterance.duration_s), 0.0)).where(Utterance.study_pk == study.pk)
    )
    plays_per_page = max(g.page_size for g in d.groups) if d.protocol == SLIDERS else 1
    speech_s = float(mean_s) * d.n_trials * plays_per_page
    checks_s = sum(study.checks.clip(c.clip, lang).duration_s for c in d.attention_checks if c.clip)
    return d.timing.minutes(speech_s + checks_s, d.n_pages)


def _render_entry(
    study: ActiveStudy, params: dict[str, str | None], *, error: str | None = None, status: int = 200
):
    d = study.definition
    lang = g.lang
    return (
        render_template(
            "welcome.html",
            title=d.title[lang],
            welcome=d.texts.welcome_text(lang, n_pages=d.n_pages, minutes=announced_minutes(study, lang)),
            consent={part: texts[lang] for part, texts in d.texts.consent.items()},
            min_width=d.min_screen_width_px,
            min_height=d.min_screen_height_px,
            params=params,
            # one id per rendered form: a repeated POST of it resumes the participant it started
            consent_id=request.form.get("consent_id") or secrets.token_urlsafe(18),
            error=error,
        ),
        status,
    )


def _returning_participant(study: ActiveStudy, params: dict[str, str | None]) -> Participant | None:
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


def _started_by_form(study: ActiveStudy, consent_id: str | None) -> Participant | None:
    if consent_id is None:
        return None
    return (
        get_session()
        .scalars(
            select(Participant).where(
                Participant.study_pk == study.pk, Participant.consent_nonce == consent_id
            )
        )
        .one_or_none()
    )


def _same_params(participant: Participant, params: dict[str, str | None]) -> bool:
    return (
        participant.recruitment_id,
        participant.recruitment_study_id,
        participant.recruitment_session_id,
    ) == (
        params["PROLIFIC_PID"],
        params["STUDY_ID"],
        params["SESSION_ID"],
    )


def _resume_as(public_id: str):
    cookie.clear()
    cookie["participant"] = public_id
    cookie.permanent = True
    return redirect(url_for("participant.resume"))


def _entry_study() -> ActiveStudy:
    """The running study, with the page's language chosen from the browser (no participant yet)."""
    study = running_study()
    d = study.definition
    g.lang = choose_language(d.languages, d.language, d.default_language)
    return study


@bp.get("/")
def entry():
    study = _entry_study()
    params = recruitment_params(request.args)
    existing = _returning_participant(study, params)
    if existing is not None:
        return _resume_as(existing.public_id)
    if params["PROLIFIC_PID"] is None and isinstance(cookie.get("participant"), str):
        found = (
            get_session()
            .scalars(
                select(Participant.id).where(
                    Participant.public_id == cookie["participant"], Participant.study_pk == study.pk
                )
            )
            .one_or_none()
        )
        if found is not None:
            return redirect(url_for("participant.resume"))
    return _render_entry(study, params)


@bp.post("/consent")
def consent():
    study = _entry_study()
    d = study.definition
    params = recruitment_params(request.form)
    consent_id = request.form.get("consent_id") or None
    if consent_id is not None and not CONSENT_ID_RE.fullmatch(consent_id):
        raise ParticipantError(400, "bad_request", "consent_id: not an id this app hands out")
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
    # the same form again (its first answer lost): resume the participant it started, never a second start
    started = _started_by_form(study, consent_id)
    if started is not None:
        if not _same_params(started, params):
            return _render_entry(study, params, error=t("answer_changed"), status=409)
        return _resume_as(started.public_id)
    # a second tab or device consenting with the same recruitment ids: resume
    existing = _returning_participant(study, params)
    if existing is not None:
        return _resume_as(existing.public_id)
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
            consent_nonce=consent_id,
            now=server_now(),
        )
    except AllocationError as exc:
        raise ParticipantError(409, exc.code, str(exc)) from None
    except IntegrityError:
        # a unique key (study and recruitment id, or the form's id) caught a twin request at the same instant
        get_session().rollback()
        existing = _started_by_form(study, consent_id) or _returning_participant(study, params)
        if existing is None:
            raise
        return _resume_as(existing.public_id)
    return _resume_as(public_id)


@bp.get("/p/")
def resume():
    v = visit()
    return redirect(step_url(next_step(v.session, v.participant, v.study.definition)))


# ---------------------------------------------------------------- instructions and sound check


def _render_instructions(study: ActiveStudy, attempt: int, *, error: str | None = None, status: int = 200):
    """The instructions and the sound check's form; `attempt` is the number of attempts made (the form's
    attempt number, which makes a repeated form recognisable)."""
    d = study.definition
    return (
        render_template(
            "instructions.html",
            instructions=d.texts.instructions[g.lang],
            n_digits=d.sound_check.n_digits,
            max_attempts=d.sound_check.max_attempts,
            attempt=attempt,
            error=error,
            reload=status == 409,
        ),
        status,
    )


@bp.get("/p/instructions")
def instructions():
    v = visit()
    step = next_step(v.session, v.participant, v.study.definition)
    if step.kind != "instructions":
        return redirect(step_url(step))
    return _render_instructions(v.study, len(v.participant.sound_check_log or []))


@bp.post("/p/instructions")
def instructions_submit():
    """One sound-check attempt; the form's `attempt` makes a repeated form answer as its first did."""
    study = running_study()
    d = study.definition
    attempt = request.form.get("attempt", "")
    if not attempt.isdecimal() or len(attempt) > 3:
        raise ParticipantError(400, "bad_request", f"attempt: must be a small whole number, got {attempt!r}")
    answer = request.form.get("number", "")
    number = normalise_number(answer)
    if not number.isdecimal() or not number.isascii() or len(number) != d.sound_check.n_digits:
        made = len(session_participant(get_session(), study).sound_check_log or [])  # and the page's language
        message = t("sound_digits_required", n_digits=d.sound_check.n_digits)
        return _render_instructions(study, made, error=message, status=400)
    # what the page shows next is read inside the transaction: an older session may still see the old row
    with write_transaction() as session:
        v = visit(session, study=study, for_update=True)
        made = len(v.participant.sound_check_log or [])
        try:
            outcome = answer_sound_check(v.participant, d, answer, int(attempt), v.now)
        except ParticipantError as exc:
            if exc.key != "answer_changed":
                raise
            outcome = "answer_changed"  # nothing was changed: the transaction commits nothing
        target = step_url(next_step(session, v.participant, d))
        made_now = len(v.participant.sound_check_log or [])
    if outcome == "answer_changed":
        return _render_instructions(study, made, error=t("answer_changed"), status=409)
    if outcome != "wrong":
        return redirect(target)
    left = d.sound_check.max_attempts - made_now
    return _render_instructions(study, made_now, error=t("sound_wrong", left=left), status=400)


# ---------------------------------------------------------------- trials


@bp.get("/p/trial/<int:trial_index>")
def trial(trial_index: int):
    v = visit()
    d = v.study.definition
    step = next_step(v.session, v.participant, d)
    if step.kind != "trial" or step.trial_index != trial_index:
        return redirect(step_url(step))
    current = load_trial(v.session, v.participant, trial_index)
    after = following_trial_index(d, step)
    following = load_trial(v.session, v.participant, after) if after is not None else None
    view = trial_view(v.study, v.participant, current, v.session)
    number = page_number(v.session, v.participant, d)
    config = page_config(
        v.study,
        view,
        page=number,
        n_pages=d.n_pages,
        prefetch=trial_view(v.study, v.participant, following, v.session) if following else None,
        submit_url=url_for("participant.trial_submit", trial_index=trial_index),
        events_url=url_for("participant.trial_events", trial_index=trial_index),
        value_url=url_for("participant.slider_value", trial_index=trial_index)
        if d.protocol == SLIDERS
        else None,
    )
    heading = t("trial_heading", n=number, total=d.n_pages)
    return render_trial(v.study, config, view, heading=heading)


@bp.post("/p/trial/<int:trial_index>")
def trial_submit(trial_index: int):
    """Store a page's answers in one transaction, once the server saw its clip (each of its slots) played to
    the end; an identical resubmission changes nothing."""
    study = running_study()
    body = json_body()
    with write_transaction() as session:
        v = visit(session, study=study, for_update=True)
        status, step = save_trial(session, v.participant, study, trial_index, body, v.now)
        next_url = step_url(step)
    return jsonify({"status": status, "next_url": next_url})


@bp.post("/p/trial/<int:trial_index>/value")
def slider_value(trial_index: int):
    """Keep one slider's value of the current slider page (a draft until the page is submitted), once the
    server saw that slot played to the end."""
    study = running_study()
    body = json_body()
    with write_transaction() as session:
        v = visit(session, study=study, for_update=True)
        status = save_slider_value(session, v.participant, study, trial_index, body, v.now)
    return jsonify({"status": status})


@bp.post("/p/trial/<int:trial_index>/events")
def trial_events(trial_index: int):
    """Log playback events with the server's receive time, for the current trial page or one already answered
    (a beacon sent as the page is left); the CSRF token comes as X-CSRFToken or, from sendBeacon, as a body
    field. A slider page's events name their slot."""
    body = json_body(force=True)
    token = request.headers.get("X-CSRFToken") or (body.get("csrf_token") if isinstance(body, dict) else None)
    try:
        validate_csrf(token)
    except Exception as exc:  # flask-wtf raises ValidationError for a missing, bad or expired token
        raise CSRFError(str(exc)) from None
    study = running_study()
    with write_transaction() as session:
        v = visit(session, study=study)
        current = load_trial(session, v.participant, trial_index)
        if current is None:
            raise ParticipantError(404, "not_found", f"trial {trial_index} does not exist")
        slots = tuple(s.position for s in current.slots) if study.definition.protocol == SLIDERS else ()
        events = validate_events(body, slots)
        if current.submitted_at is None:
            # a later trial's events logged in advance would let its answers through without listening then
            step = next_step(session, v.participant, study.definition)
            if step.kind != "trial" or step.trial_index != trial_index:
                raise ParticipantError(409, "out_of_order", f"trial {trial_index} is not the current page")
        for e in events:
            session.add(Event(trial_pk=current.id, received_at=v.now, **e))
    return Response(status=204)


# ---------------------------------------------------------------- instructed-answer pages and the end


def _render_check(study: ActiveStudy, check_id: str, *, error: str | None = None, status: int = 200):
    d = study.definition
    check = d.check(check_id)
    return (
        render_template(
            "check.html",
            check_id=check.id,
            text=check.text[g.lang],
            scale=d.scale.points(g.lang),
            # a pairwise preference's values (+2 ... -2 for the left figure) mean nothing to a participant
            show_values=d.protocol != PAIRWISE,
            error=error,
            reload=status == 409,
        ),
        status,
    )


@bp.get("/p/check/<check_id>")
def attention_check(check_id: str):
    v = visit()
    step = next_step(v.session, v.participant, v.study.definition)
    if step.kind != "check" or step.check_id != check_id:
        return redirect(step_url(step))
    return _render_check(v.study, check_id)


@bp.post("/p/check/<check_id>")
def attention_check_submit(check_id: str):
    study = running_study()
    d = study.definition
    check = d.check(check_id)
    if check is None or check.kind != "page":
        abort(404)
    answer = request.form.get("answer", "")
    if not re.fullmatch(r"-?[0-9]{1,3}", answer) or not d.scale.allows(int(answer)):
        session_participant(get_session(), study)  # sets the language of the page
        return _render_check(study, check_id, error=t("attention_required"), status=400)
    try:
        with write_transaction() as session:
            v = visit(session, study=study, for_update=True)
            target = step_url(save_attention_check(session, v.participant, d, check_id, int(answer), v.now))
    except ParticipantError as exc:
        if exc.key != "answer_changed":
            raise
        return _render_check(study, check_id, error=t("answer_changed"), status=409)
    return redirect(target)


@bp.get("/p/end")
def end():
    """The end page, only once the participation is over: the completion code and redirect for a completed
    participant, the screened-out ones for a participant a check ended early (study/outcomes.py)."""
    v = visit(live=False)
    d = v.study.definition
    outcome = outcome_for(v.participant, current_app.config)
    if outcome is None:
        require_live(v.participant, v.now)
        return redirect(step_url(next_step(v.session, v.participant, d)))
    text = d.texts.end if outcome.kind == "completed" else d.texts.end_screened_out
    return render_template("end.html", text=text[g.lang], outcome=outcome)
