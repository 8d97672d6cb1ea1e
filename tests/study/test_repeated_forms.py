"""Every participant form is idempotent (issue 16), on SQLite and PostgreSQL: a repeat of the same submission
(its first response lost, the browser retrying) answers as the first did, with the same status and the same
next URL, and changes nothing; a different second answer is refused (409) with a message that tells the
participant to reload, on the form's own page or as the trial page's JSON, and changes nothing.
"""

from __future__ import annotations

from contextlib import contextmanager

from sqlalchemy import select
from studyflow import Walker, answers, row_counts

from study.db import get_session
from study.i18n import MESSAGES
from study.models import AttentionResponse, Participant

RELOAD = {m["answer_changed"] for m in MESSAGES.values()}


@contextmanager
def response_lost(w: Walker):
    """The block's request reaches the server but its response never reaches the browser: the cookie jar is
    put back as it was before (the retry comes from the page the browser still shows)."""
    with w.client.session_transaction() as sess:
        before = dict(sess)
    yield
    with w.client.session_transaction() as sess:
        sess.clear()
        sess.update(before)


def _shows_reload(r) -> None:
    assert r.status_code == 409
    text = r.json["error"] if r.is_json else r.text
    assert any(m in text for m in RELOAD), text[:500]
    if not r.is_json:
        assert 'data-error="' not in r.text  # the form's own page with its notice, not the error page


def _state(app, w: Walker) -> tuple:
    p = w.participant()
    with app.app_context():
        stored = sorted(
            (a.check_id, a.answer, a.passed)
            for a in get_session().scalars(
                select(AttentionResponse).where(AttentionResponse.participant_pk == p.id)
            )
        )
    return (
        p.status,
        p.sound_check_attempts,
        p.sound_check_number,
        tuple(map(str, p.sound_check_log)),
        stored,
    )


def test_a_repeated_consent_resumes_the_participant_it_started(app):
    w = Walker(app)  # no recruitment ids: only the form's own id tells the repeat apart
    form = w.consent_form()
    with response_lost(w):
        first = w.consent(form)
    again = w.consent(form)
    assert (
        (first.status_code, first.headers["Location"])
        == (again.status_code, again.headers["Location"])
        == (302, "/p/")
    )
    assert row_counts(app)["participants"] == 1
    assert (
        w.public_id() == w.participant().public_id
    )  # the cookie now names the participant the first started


def test_a_consent_form_sent_again_with_other_ids_is_refused_with_the_reload_message(app):
    w = Walker(app, PROLIFIC_PID="p-1", STUDY_ID="s", SESSION_ID="x")
    form = w.consent_form()
    with response_lost(w):
        assert w.consent(form).status_code == 302
    before = row_counts(app)
    r = w.consent(form | {"PROLIFIC_PID": "p-2"})
    _shows_reload(r)
    assert 'id="consent-form"' in r.text
    assert row_counts(app) == before
    with app.app_context():
        assert get_session().scalars(select(Participant.recruitment_id)).all() == ["p-1"]


def test_a_repeated_sound_check_answers_as_the_first_did(app):
    w = Walker(app)
    w.start()
    number = w.participant().sound_check_number
    wrong = str((int(number) - 99) % 900 + 100)
    form = w.sound_form(wrong)
    with response_lost(w):
        first = w.client.post("/p/instructions", data=form)
    state = _state(app, w)
    again = w.client.post("/p/instructions", data=form)
    assert first.status_code == again.status_code == 400 and first.text == again.text
    assert _state(app, w) == state and state[1] == 1  # one attempt, not two; the same new number
    # another answer to that same (wrong) attempt: refused, nothing changes
    _shows_reload(w.client.post("/p/instructions", data=form | {"number": number}))
    assert _state(app, w) == state
    right = w.sound_form()
    first = w.client.post("/p/instructions", data=right)
    again = w.client.post("/p/instructions", data=right)
    assert (first.status_code, first.headers["Location"]) == (again.status_code, again.headers["Location"])
    assert first.headers["Location"] == "/p/trial/0" and w.participant().sound_check_attempts == 2


def test_a_repeated_instructed_answer_page_answers_as_the_first_did(app):
    w = Walker(app)
    w.start()
    w.pass_sound_check()
    for index in range(5):
        w.submit(index, {"answers": answers(4), "response_time_ms": 1500})
    form = {"csrf_token": w.token(), "answer": "2"}
    first = w.client.post("/p/check/AC1", data=form)
    state = _state(app, w)
    again = w.client.post("/p/check/AC1", data=form)
    assert (first.status_code, first.headers["Location"]) == (again.status_code, again.headers["Location"])
    assert first.headers["Location"] == "/p/trial/5" and _state(app, w) == state
    changed = w.client.post("/p/check/AC1", data=form | {"answer": "7"})
    _shows_reload(changed)
    assert "/p/" in changed.text  # a link on, to where the participant is
    assert _state(app, w) == state and state[4] == [("AC1", 2, True)]


def test_a_repeated_trial_answers_as_the_first_did(app):
    w = Walker(app)
    w.start()
    w.pass_sound_check()
    body = {"answers": answers(3), "response_time_ms": 1500}
    first = w.submit(0, body)
    counts = row_counts(app)
    again = w.submit(0, body)
    assert first.json == {"status": "saved", "next_url": "/p/trial/1"}
    assert again.status_code == 200 and again.json == {"status": "already_saved", "next_url": "/p/trial/1"}
    changed = w.submit(0, {"answers": answers(5), "response_time_ms": 1500})
    _shows_reload(changed)
    assert (
        changed.json["code"] == "answer_changed"
        and changed.json["detail"] == "trial 0 was already answered differently"
    )
    assert row_counts(app) == counts


def test_a_repeated_in_trial_check_answers_as_the_first_did(app):
    w = Walker(app)
    w.start()
    loc = w.pass_sound_check()
    while loc != "/p/trial/15":
        if loc.startswith("/p/check/"):
            loc = w.answer_check(loc.rsplit("/", 1)[1], 2)
        else:
            loc = w.submit(
                int(loc.rsplit("/", 1)[1]), {"answers": answers(4), "response_time_ms": 1500}
            ).json["next_url"]
    body = {"answers": answers(6), "response_time_ms": 1500}
    first = w.submit(15, body)
    state, counts = _state(app, w), row_counts(app)
    again = w.submit(15, body)
    assert (first.json["next_url"], again.json) == (
        "/p/trial/8",
        {"status": "already_saved", "next_url": "/p/trial/8"},
    )
    _shows_reload(w.submit(15, {"answers": answers(2), "response_time_ms": 1500}))
    assert (_state(app, w), row_counts(app)) == (state, counts)


def test_the_end_page_again_is_the_same_page(app):
    w = Walker(app)
    w.complete()
    counts, state = row_counts(app), _state(app, w)
    first, again = w.client.get("/p/end"), w.client.get("/p/end")
    assert first.status_code == again.status_code == 200
    # the same page but for the CSRF token every page carries
    strip = lambda html: "\n".join(line for line in html.splitlines() if "csrf" not in line)  # noqa: E731
    assert strip(first.text) == strip(again.text)
    assert (row_counts(app), _state(app, w)) == (counts, state)
