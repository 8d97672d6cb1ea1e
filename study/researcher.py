"""The researcher's side, behind the researcher login (study/auth.py): progress per list, every participant
with their recruitment ids and outcome, a preview of any page of the study's protocol (any utterance with any
conditions in any order, a slider page with a check slot; conditions labelled), and the downloads: the
ratings export, the trials file, the recruitment file and Prolific's decision files.
"""

from __future__ import annotations

import io
import itertools
import json
from datetime import datetime

from flask import Blueprint, Response, abort, g, jsonify, render_template, request, url_for
from sqlalchemy import func, select

from study import protocols as P
from study.active import ActiveStudy, active_study
from study.auth import researcher_required
from study.clock import server_now
from study.context import json_body
from study.db import get_session
from study.definition import SUPPORTED_LANGUAGES, Group, StudyDefinition
from study.export import (
    ExportError,
    dictionary_json,
    export_rows,
    group_members,
    trials_csv,
    trials_rows,
    write_csv,
)
from study.media import send_stimulus, stimulus_mimetype
from study.models import AttentionResponse, Participant, Stimulus, Utterance, utcnow
from study.payload import validate_answers, validate_slider_value
from study.recruitment import (
    DECISIONS,
    STATUSES,
    approve_request,
    decision_text,
    recruitment_csv,
    recruitment_rows,
)
from study.trial_page import PageView, SlotView, page_config, render_trial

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
    lists = [
        {"list_id": first + k, "group": g.id, **dict.fromkeys(STATUSES, 0)}
        for g, first, n in d.group_lists()
        for k in range(n)
    ]
    people = recruitment_rows(get_session(), study, now)
    for person in people:
        if 0 <= person["list_id"] < d.n_lists:
            lists[person["list_id"]][person["status"]] += 1
    return {
        "study_id": study.study_id,
        "protocol": d.protocol,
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
    return render_template(
        "researcher/dashboard.html",
        data=data,
        utterances=utterances,
        previews=preview_choices(study.definition),
        n_attention=n_attention,
        definition=study.definition,
    )


def preview_choices(d: StudyDefinition) -> list[tuple[str, str, dict[str, str]]]:
    """The pages the dashboard offers to preview for every utterance: (label, group, query arguments).
    Side-by-side: every arrangement of the conditions; sliders: each group's conditions on one page, and
    with a check slot; pairwise: every ordered pair of each group."""
    out = []
    for group in d.groups:
        label = "" if len(d.groups) == 1 else f"{group.id}: "
        if d.protocol == P.SIDE_BY_SIDE:
            for order in itertools.permutations(group.conditions):
                name = "".join(c[0].upper() for c in order)
                out.append((label + name, group.id, {"conditions": ",".join(order)}))
        elif d.protocol == P.SLIDERS:
            page = ",".join(group.conditions)
            out.append((label + "all", group.id, {"conditions": page}))
            for c in d.slot_checks[:1]:
                out.append((label + f"all + check {c.clip}", group.id, {"conditions": page, "check": c.id}))
        else:
            for a, b in itertools.permutations(group.conditions, 2):
                out.append((label + f"{a} | {b}", group.id, {"conditions": f"{a},{b}"}))
    return out


@bp.get("/preview/<utterance_id>/<int:arrangement>")
def preview_arrangement(utterance_id: str, arrangement: int):
    """A side-by-side page in arrangement `arrangement` (an index into the permutations of the conditions:
    0..5 for the paper's three, OPM first)."""
    study = _study_or_404()
    d = study.definition
    orders = list(itertools.permutations(d.conditions))
    if d.protocol != P.SIDE_BY_SIDE or not 0 <= arrangement < len(orders):
        abort(404)
    return _preview(study, utterance_id, d.groups[0], list(orders[arrangement]), None)


@bp.get("/preview")
def preview():
    """Any page of the study's protocol: ?utterance=ID&conditions=a,b,c (screen order), optionally
    &group=ID (default: the first group holding them) and, on a slider page, &check=ID (a check slot
    last). Conditions are shown; nothing is stored."""
    study = _study_or_404()
    d = study.definition
    conditions = [c for c in request.args.get("conditions", "").split(",") if c]
    group = _preview_group(d, request.args.get("group"), conditions)
    check = d.check(request.args.get("check", "")) if "check" in request.args else None
    if (
        group is None
        or (check is not None and check.kind != "slot")
        or ("check" in request.args and check is None)
    ):
        abort(404)
    return _preview(study, request.args.get("utterance", ""), group, conditions, check)


def _preview_group(d: StudyDefinition, group_id: str | None, conditions: list[str]) -> Group | None:
    """The group a preview asks for, if it holds the conditions in a number its pages show."""
    candidates = [g for g in d.groups if group_id in (None, g.id) and set(conditions) <= set(g.conditions)]
    if not candidates or len(set(conditions)) != len(conditions):
        return None
    n = len(conditions)
    sizes = {P.SIDE_BY_SIDE: range(len(d.conditions), len(d.conditions) + 1), P.PAIRWISE: range(2, 3)}
    if n not in sizes.get(d.protocol, range(2, P.MAX_SLIDER_CONDITIONS + 1)):
        return None
    return candidates[0]


def _preview(study: ActiveStudy, utterance_id: str, group: Group, conditions: list[str], check) -> str:
    d = study.definition
    session = get_session()
    utt = session.scalars(
        select(Utterance).where(Utterance.study_pk == study.pk, Utterance.utterance_id == utterance_id)
    ).one_or_none()
    if utt is None:
        abort(404)
    by_condition = {
        s.condition: s for s in session.scalars(select(Stimulus).where(Stimulus.utterance_pk == utt.id))
    }
    audio = url_for("researcher.audio", utterance_pk=utt.id)
    sliders = d.protocol == P.SLIDERS
    items = [(by_condition[c], c, None) for c in conditions]
    if check is not None:
        clip_url = url_for("researcher.check_clip", check_id=check.id, lang=g.lang)
        items.append((by_condition[conditions[0]], f"check {check.id} ({check.clip})", clip_url))
    positions = P.slots(len(items)) if sliders else d.positions
    slots = []
    for position, (stim, label, clip_url) in zip(positions, items, strict=True):
        own_audio = clip_url or (audio if sliders and group.audio and stim.kind == "motion" else None)
        url = url_for("researcher.motion", stimulus_pk=stim.id)
        slots.append(SlotView(position, stim.kind, url, audio_url=own_audio, listened=True, condition=label))
    view = PageView(0, group, None if sliders else audio, tuple(slots))
    config = page_config(
        study,
        view,
        page=1,
        n_pages=1,
        prefetch=None,
        submit_url=url_for("researcher.preview_submit", group=group.id, n=len(slots)),
        events_url=url_for("researcher.preview_events"),
        value_url=url_for("researcher.preview_value", group=group.id, n=len(slots)) if sliders else None,
        preview=True,
    )
    heading = f"Preview: {utterance_id}, " + " | ".join(f"{s.position}: {s.condition}" for s in slots)
    return render_trial(study, config, view, heading=heading, preview=True)


def _preview_shape(d: StudyDefinition):
    group = next((g for g in d.groups if g.id == request.args.get("group")), None)
    n = request.args.get("n", "")
    if group is None or not n.isdecimal() or not 2 <= int(n) <= P.MAX_SLOTS:
        abort(404)
    positions = P.slots(int(n)) if d.protocol == P.SLIDERS else d.positions
    return d.answer_shape(group, positions)


@bp.post("/preview/submit")
def preview_submit():
    study = _study_or_404()
    validate_answers(json_body(), _preview_shape(study.definition))
    return jsonify({"status": "preview_not_stored", "next_url": url_for("researcher.dashboard")})


@bp.post("/preview/value")
def preview_value():
    study = _study_or_404()
    validate_slider_value(json_body(), _preview_shape(study.definition))
    return jsonify({"status": "preview_not_stored"})


@bp.post("/preview/events")
def preview_events():
    return Response(status=204)


@bp.get("/media/check/<check_id>")
def check_clip(check_id: str):
    """A check slot's spoken clip in the preview's language."""
    study = _study_or_404()
    check = study.definition.check(check_id)
    if check is None or check.clip is None:
        abort(404)
    clip = study.checks.clip(
        check.clip, g.lang if g.lang in study.definition.languages else study.definition.languages[0]
    )
    return send_stimulus(study.stimuli_dir, clip.path, "audio/wav")


@bp.get("/media/motion/<int:stimulus_pk>")
def motion(stimulus_pk: int):
    study = _study_or_404()
    stim = get_session().get(Stimulus, stimulus_pk)
    if stim is None or stim.utterance.study_pk != study.pk:
        abort(404)
    return send_stimulus(study.stimuli_dir, stim.path, stimulus_mimetype(stim))


@bp.get("/media/audio/<int:utterance_pk>")
def audio(utterance_pk: int):
    study = _study_or_404()
    utt = get_session().get(Utterance, utterance_pk)
    if utt is None or utt.study_pk != study.pk:
        abort(404)
    return send_stimulus(study.stimuli_dir, utt.audio_path, "audio/wav")


def _group_arg(study: ActiveStudy) -> tuple[str | None, set[str] | None]:
    """?group=ID: one group's participants only (404 for a group the definition does not have)."""
    group_id = request.args.get("group")
    try:
        return group_id, group_members(study, group_id)
    except ExportError:
        abort(404)


@bp.get("/export.csv")
def export_download():
    """The ratings export (?group=ID: one group's participants, as its own study)."""
    study = _study_or_404()
    group_id, members = _group_arg(study)
    buf = io.StringIO()
    write_csv(export_rows(members), buf)
    stamp = utcnow().strftime("%Y%m%dT%H%M%SZ")
    suffix = f"-{group_id}" if group_id else ""
    return Response(
        buf.getvalue(),
        mimetype="text/csv",
        headers={
            "Content-Disposition": f'attachment; filename="ratings-{study.study_id}{suffix}-{stamp}.csv"',
            "Cache-Control": "no-store",
        },
    )


@bp.get("/export.dictionary.json")
def export_dictionary_download():
    """The analysis's data dictionary of the ratings export (save it beside the CSV as X.dictionary.json)."""
    study = _study_or_404()
    group_id, _ = _group_arg(study)
    body = json.dumps(dictionary_json(study, group_id), indent=2, ensure_ascii=False) + "\n"
    return _download(body, "application/json", f"ratings-{_stamp(study)}.dictionary.json")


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
