"""The participant's routes (blueprint "participant"): entry and consent, instructions with the sound check,
the trials and their events, attention checks, the end page, and the media of study/media.py. Every step is
derived from the database (study/flow.py), never from the page.

The session cookie holds only the participant's public id; a reload, a second tab or a lost connection resumes
at the first unanswered step.
"""

from __future__ import annotations

import math

from flask import Blueprint, Response, abort, g, jsonify, redirect, render_template, request, url_for
from flask import session as cookie
from flask_wtf.csrf import CSRFError, validate_csrf
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from study import media
from study.active import ActiveStudy
from study.allocation import AllocationError, start_participant
from study.context import json_body, running_study, session_participant, step_url, visit
from study.db import get_session, write_transaction
from study.errors import ParticipantError
from study.flow import (
    answer_sound_check,
    load_trial,
    next_step,
    require_live,
    save_attention_check,
    save_trial,
)
from study.i18n import choose_language, t
from study.models import Event, Participant
from study.payload import recruitment_params, validate_answers, validate_events
from study.trial_page import render_trial, trial_config

bp = Blueprint("participant", __name__)
bp.add_url_rule("/p/sound-check.wav", view_func=media.sound_check_audio, methods=["GET"])
bp.add_url_rule("/m/<token>", view_func=media.media, methods=["GET"])
bp.add_url_rule("/vendor/three/<path:filename>", view_func=media.vendor_three, methods=["GET"])

MINUTES_PER_TRIAL = 1.2

# ---------------------------------------------------------------- entry and consent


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
        )
    except AllocationError as exc:
        raise ParticipantError(409, exc.code, str(exc)) from None
    except IntegrityError:
        # the unique (study, recruitment id) key caught a second tab starting at the same instant
        get_session().rollback()
        existing = _returning_participant(study, params)
        if existing is None:
            raise
        return _resume_as(existing.public_id)
    return _resume_as(public_id)


@bp.get("/p/")
def resume():
    v = visit()
    return redirect(step_url(next_step(v.session, v.participant, v.study.definition)))


# ---------------------------------------------------------------- instructions and sound check


def _render_instructions(*, error: str | None = None, status: int = 200):
    return render_template("instructions.html", error=error), status


@bp.get("/p/instructions")
def instructions():
    v = visit()
    if v.participant.sound_check_passed_at is not None:
        return redirect(step_url(next_step(v.session, v.participant, v.study.definition)))
    return _render_instructions()


@bp.post("/p/instructions")
def instructions_submit():
    study = running_study()
    with write_transaction() as session:
        v = visit(session, study=study, for_update=True)
        passed = answer_sound_check(v.participant, request.form.get("beeps", ""), v.now)
        target = step_url(next_step(session, v.participant, v.study.definition))
    if not passed:
        return _render_instructions(error=t("sound_wrong"), status=400)
    return redirect(target)


# ---------------------------------------------------------------- trials


@bp.get("/p/trial/<int:trial_index>")
def trial(trial_index: int):
    v = visit()
    d = v.study.definition
    step = next_step(v.session, v.participant, d)
    if step.kind != "trial" or step.trial_index != trial_index:
        return redirect(step_url(step))
    current = load_trial(v.session, v.participant, trial_index)
    following = None
    if trial_index + 1 < d.n_trials and not d.checks_after(trial_index + 1):
        following = load_trial(v.session, v.participant, trial_index + 1)
    config = trial_config(v.study, current, following)
    heading = t("trial_heading", n=trial_index + 1, total=d.n_trials)
    return render_trial(v.study, config, heading=heading)


@bp.post("/p/trial/<int:trial_index>")
def trial_submit(trial_index: int):
    """Store a trial's answers in one transaction; an identical resubmission changes nothing."""
    study = running_study()
    d = study.definition
    answers, response_time_ms = validate_answers(
        json_body(), d.question_ids, scale_min=d.scale_min, scale_max=d.scale_max
    )
    with write_transaction() as session:
        v = visit(session, study=study, for_update=True)
        status, step = save_trial(session, v.participant, d, trial_index, answers, response_time_ms, v.now)
        next_url = step_url(step)
    return jsonify({"status": status, "next_url": next_url})


@bp.post("/p/trial/<int:trial_index>/events")
def trial_events(trial_index: int):
    """Log playback events; the CSRF token comes as X-CSRFToken or, from sendBeacon, as a body field."""
    body = json_body(force=True)
    token = request.headers.get("X-CSRFToken") or (body.get("csrf_token") if isinstance(body, dict) else None)
    try:
        validate_csrf(token)
    except Exception as exc:  # flask-wtf raises ValidationError for a missing, bad or expired token
        raise CSRFError(str(exc)) from None
    events = validate_events(body)
    study = running_study()
    with write_transaction() as session:
        v = visit(session, study=study)
        current = load_trial(session, v.participant, trial_index)
        if current is None:
            raise ParticipantError(404, "not_found", f"trial {trial_index} does not exist")
        for e in events:
            session.add(Event(trial_pk=current.id, received_at=v.now, **e))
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
            scale=list(enumerate(d.scale[g.lang], start=d.scale_min)),
            error=error,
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
    answer = request.form.get("answer", "")
    if not answer.isdigit() or not d.scale_min <= int(answer) <= d.scale_max:
        session_participant(get_session(), study)  # sets the language of the page
        if not any(c.id == check_id for c in d.attention_checks):
            abort(404)
        return _render_check(study, check_id, error=t("attention_required"), status=400)
    with write_transaction() as session:
        v = visit(session, study=study, for_update=True)
        target = step_url(save_attention_check(session, v.participant, d, check_id, int(answer), v.now))
    return redirect(target)


@bp.get("/p/end")
def end():
    v = visit(live=False)
    d = v.study.definition
    if v.participant.status != "completed":
        require_live(v.participant, v.now)
        return redirect(step_url(next_step(v.session, v.participant, d)))
    return render_template("end.html", code=d.completion_code, redirect_url=d.completion_url())
