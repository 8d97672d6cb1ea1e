"""The researcher's side, behind the researcher login (study/auth.py): progress per list, every participant
with their recruitment ids and outcome, a preview of any trial (any utterance in any arrangement, conditions
labelled), and the downloads: the ratings export, the trials file, the recruitment file and Prolific's
decision files.
"""

from __future__ import annotations

import io
from datetime import datetime

from flask import Blueprint, Response, abort, g, jsonify, render_template, request, url_for
from sqlalchemy import func, select

from study.active import ActiveStudy, active_study
from study.auth import researcher_required
from study.clock import server_now
from study.context import json_body
from study.db import get_session
from study.definition import SUPPORTED_LANGUAGES
from study.design import ARRANGEMENTS, POSITIONS
from study.export import export_rows, trials_csv, trials_rows, write_csv
from study.media import send_stimulus
from study.models import AttentionResponse, Participant, Stimulus, Utterance, utcnow
from study.payload import validate_answers
from study.recruitment import (
    DECISIONS,
    STATUSES,
    approve_request,
    decision_text,
    recruitment_csv,
    recruitment_rows,
)
from study.trial_page import page_config, render_trial

bp = Blueprint("researcher", __name__, url_prefix="/researcher")


@bp.before_request
@researcher_required
def _authenticate() -> None:
    lang = request.args.get("lang")
    g.lang = lang if lang in SUPPORTED_LANGUAGES else "en"


def _study_or_404() -> ActiveStudy:
    study = active_study()
    if study is None:
        abort(503, description="no study is loaded: run `flask --app study load-stimuli MANIFEST`")
    return study


def progress(study: ActiveStudy, now: datetime) -> dict:
    """Per list, participants by outcome (study/recruitment.py's statuses); and every participant with their
    recruitment ids, outcome and why."""
    d = study.definition
    lists = [{"list_id": p, **dict.fromkeys(STATUSES, 0)} for p in range(d.n_lists)]
    people = recruitment_rows(get_session(), study, now)
    for person in people:
        if 0 <= person["list_id"] < d.n_lists:
            lists[person["list_id"]][person["status"]] += 1
    return {
        "study_id": study.study_id,
        "design": d.design,
        "n_trials": d.n_trials,
        "lists": lists,
        "participants": people,
        "n_completed": sum(x["completed"] for x in lists),
        "n_excluded": sum(x["excluded"] for x in lists),
        "n_screened_out": sum(x["screened_out"] for x in lists),
    }


@bp.get("/")
def dashboard():
    study = _study_or_404()
    data = progress(study, server_now())
    if request.accept_mimetypes.best == "application/json":
        return jsonify(data)
    session = get_session()
    utterances = session.scalars(
        select(Utterance).where(Utterance.study_pk == study.pk).order_by(Utterance.manifest_index)
    ).all()
    n_attention = session.scalar(
        select(func.count())
        .select_from(AttentionResponse)
        .join(Participant)
        .where(Participant.study_pk == study.pk)
    )
    arrangements = ["".join(study.definition.conditions[i][0].upper() for i in a) for a in ARRANGEMENTS]
    return render_template(
        "researcher/dashboard.html",
        data=data,
        utterances=utterances,
        arrangements=list(enumerate(arrangements)),
        n_attention=n_attention,
        definition=study.definition,
    )


@bp.get("/preview/<utterance_id>/<int:arrangement>")
def preview(utterance_id: str, arrangement: int):
    """Any utterance in any of the 6 arrangements, with the conditions shown; nothing is stored."""
    study = _study_or_404()
    if not 0 <= arrangement < len(ARRANGEMENTS):
        abort(404)
    session = get_session()
    utt = session.scalars(
        select(Utterance).where(Utterance.study_pk == study.pk, Utterance.utterance_id == utterance_id)
    ).one_or_none()
    if utt is None:
        abort(404)
    by_condition = {
        s.condition: s for s in session.scalars(select(Stimulus).where(Stimulus.utterance_pk == utt.id))
    }
    conditions = [study.definition.conditions[i] for i in ARRANGEMENTS[arrangement]]
    config = page_config(
        trial_index=0,
        n_trials=1,
        audio_url=url_for("researcher.audio", utterance_pk=utt.id),
        motion_urls=[url_for("researcher.motion", stimulus_pk=by_condition[c].id) for c in conditions],
        prefetch=None,
        submit_url=url_for("researcher.preview_submit"),
        events_url=url_for("researcher.preview_events"),
    )
    heading = f"Preview: {utterance_id}, " + " | ".join(
        f"{p}: {c}" for p, c in zip(POSITIONS, conditions, strict=True)
    )
    return render_trial(study, config, heading=heading, conditions=conditions)


@bp.post("/preview/submit")
def preview_submit():
    study = _study_or_404()
    d = study.definition
    validate_answers(json_body(), d.question_ids, scale_min=d.scale_min, scale_max=d.scale_max)
    return jsonify({"status": "preview_not_stored", "next_url": url_for("researcher.dashboard")})


@bp.post("/preview/events")
def preview_events():
    return Response(status=204)


@bp.get("/media/motion/<int:stimulus_pk>")
def motion(stimulus_pk: int):
    study = _study_or_404()
    stim = get_session().get(Stimulus, stimulus_pk)
    if stim is None or stim.utterance.study_pk != study.pk:
        abort(404)
    return send_stimulus(study.stimuli_dir, stim.path, "text/plain")


@bp.get("/media/audio/<int:utterance_pk>")
def audio(utterance_pk: int):
    study = _study_or_404()
    utt = get_session().get(Utterance, utterance_pk)
    if utt is None or utt.study_pk != study.pk:
        abort(404)
    return send_stimulus(study.stimuli_dir, utt.audio_path, "audio/wav")


@bp.get("/export.csv")
def export_download():
    study = _study_or_404()
    buf = io.StringIO()
    write_csv(export_rows(), buf)
    stamp = utcnow().strftime("%Y%m%dT%H%M%SZ")
    return Response(
        buf.getvalue(),
        mimetype="text/csv",
        headers={
            "Content-Disposition": f'attachment; filename="ratings-{study.study_id}-{stamp}.csv"',
            "Cache-Control": "no-store",
        },
    )


# ---------------------------------------------------------------- recruitment and trials downloads


def _download(body: str, mimetype: str, name: str) -> Response:
    return Response(
        body,
        mimetype=mimetype,
        headers={"Content-Disposition": f'attachment; filename="{name}"', "Cache-Control": "no-store"},
    )


def _stamp(study: ActiveStudy) -> str:
    return f"{study.study_id}-{utcnow().strftime('%Y%m%dT%H%M%SZ')}"


@bp.get("/trials.csv")
def trials_download():
    """The trials file (docs/export.md): the playback behind every trial page."""
    study = _study_or_404()
    return _download(trials_csv(trials_rows(get_session(), study)), "text/csv", f"trials-{_stamp(study)}.csv")


@bp.get("/recruitment.csv")
def recruitment_download():
    """The recruitment file (docs/export.md): recruitment ids and outcomes, kept apart from the ratings."""
    study = _study_or_404()
    rows = recruitment_rows(get_session(), study, server_now())
    return _download(recruitment_csv(rows), "text/csv", f"recruitment-{_stamp(study)}.csv")


@bp.get("/prolific/<decision>.txt")
def prolific_decision(decision: str):
    """The Prolific IDs of one decision (approve, screened_out), one per line."""
    study = _study_or_404()
    if decision not in DECISIONS:
        abort(404)
    rows = recruitment_rows(get_session(), study, server_now())
    return _download(decision_text(rows, decision), "text/plain", f"prolific-{decision}-{_stamp(study)}.txt")


@bp.get("/prolific/approve.json")
def prolific_approve_request():
    """The body of Prolific's bulk-approve API call: the completed participants' submission ids."""
    study = _study_or_404()
    rows = recruitment_rows(get_session(), study, server_now())
    return _download(approve_request(rows), "application/json", f"prolific-approve-{_stamp(study)}.json")
