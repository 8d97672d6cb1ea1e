"""The participant routes through Flask's test client, on SQLite and PostgreSQL: the whole flow, every bad
input refused with a clear 4xx and the database unchanged, idempotent saving, resuming, expiry and media
ownership. Listening, the checks, recruitment and repeated forms have their own files (test_listening.py,
test_checks.py, test_recruitment.py, test_repeated_forms.py).
"""

from __future__ import annotations

import re
from datetime import timedelta

import pytest
from itsdangerous import URLSafeTimedSerializer
from sqlalchemy import select, update
from sqlalchemy.exc import OperationalError
from studyflow import Walker, answers, row_counts

import study.participant as participant
from study import create_app
from study.db import get_session, write_transaction
from study.definition import load_definition
from study.models import Event, Participant, Rating, Study, Trial, TrialSlot, utcnow
from study.testing import COMPLETION_CODE, SCREENED_OUT_CODE, csrf_from


def _at_first_trial(app, *, listen: bool = True, **params) -> Walker:
    """A participant past the sound check, at trial 0 (played to the end unless `listen` is False)."""
    w = Walker(app, **params)
    assert w.start() == "/p/"
    assert w.client.get("/p/").headers["Location"] == "/p/instructions"
    assert w.pass_sound_check(listen=listen) == "/p/trial/0"
    return w


def test_whole_flow_stores_135_answers_and_shows_the_code(app):
    w = Walker(app)
    assert w.complete(rating=5) == "/p/end"
    end = w.client.get("/p/end")
    assert end.status_code == 200
    assert COMPLETION_CODE in end.text and SCREENED_OUT_CODE not in end.text
    counts = row_counts(app)
    # 15 rating trials and 2 in-trial checks (their 9 answers each are scored, never exported)
    assert counts["ratings"] == 17 * 9 and counts["submitted"] == 17 and counts["attention"] == 3
    p = w.participant()
    assert p.status == "completed" and not p.excluded and p.completed_at is not None


def test_trial_page_follows_the_contract_and_hides_conditions(app):
    w = _at_first_trial(app)
    page = w.client.get("/p/trial/0")
    html = page.text
    assert html.count('<canvas id="stage"') == 1
    assert '<script type="importmap">' in html and "/vendor/three/" in html
    radios = re.findall(r'<input type="radio"[^>]*>', html)
    assert len(radios) == 3 * 3 * 7 and all("disabled" in r for r in radios)  # locked until the clip ended
    assert re.search(r'<button[^>]*id="submit"[^>]*disabled', html)
    for condition in ("original", "predicted", "mismatched", "utt_0"):
        assert condition not in html, f"{condition!r} appears in the participant's trial page"
    config = w.open_trial(0)
    assert set(config) == {
        "protocol", "figure", "trial_index", "n_trials", "page", "n_pages", "audio_url", "motion_urls",
        "positions", "stimuli", "questions", "scale", "prefetch", "submit_url", "events_url", "csrf_token",
        "lang", "text", "phrases", "limits", "preview",
    }  # fmt: skip
    assert (config["protocol"], config["figure"], config["page"], config["n_pages"]) == (
        "side-by-side",
        "humanoid",
        1,
        17,
    )
    assert config["positions"] == ["left", "centre", "right"] and not config["preview"]
    assert [s["url"] for s in config["stimuli"]] == config["motion_urls"]
    assert {s["kind"] for s in config["stimuli"]} == {"motion"}
    assert config["scale"] == {
        "min": 1,
        "max": 7,
        "labels": list(load_definition()[0].scale.labels[config["lang"]]),
    }
    # the limits the server enforces on the events, from their one definition (study/payload.py)
    assert config["limits"] == {
        "event_types": ["play", "pause", "ended", "replay", "visibility_hidden", "visibility_visible",
                        "load_error"],
        "max_events_per_batch": 200,
        "slot_required": False,
    }  # fmt: skip
    assert config["submit_url"] == "/p/trial/0" and config["events_url"] == "/p/trial/0/events"
    assert len(config["motion_urls"]) == 3 and config["prefetch"] is not None
    assert set(config["text"]) == {"playing", "play_again", "listen_to_end", "saving", "save_failed_retrying",
                                   "answer_all", "audio_blocked", "load_failed"}  # fmt: skip
    motion = w.client.get(config["motion_urls"][1])
    assert motion.status_code == 200 and motion.text.startswith("HIERARCHY")
    assert motion.headers["Cache-Control"].startswith("private, max-age=3600")
    assert "ETag" not in motion.headers and "Last-Modified" not in motion.headers
    audio = w.client.get(config["audio_url"])
    assert audio.status_code == 200 and audio.mimetype == "audio/wav" and audio.data[:4] == b"RIFF"


def test_first_save_then_identical_resubmission_changes_nothing(app):
    w = _at_first_trial(app)
    r = w.submit(0, {"answers": answers(3), "response_time_ms": 1234})
    assert r.status_code == 200 and r.json == {"status": "saved", "next_url": "/p/trial/1"}
    before = row_counts(app)
    again = w.submit(0, {"answers": answers(3), "response_time_ms": 999})
    assert again.status_code == 200 and again.json == {"status": "already_saved", "next_url": "/p/trial/1"}
    assert row_counts(app) == before
    differing = w.submit(0, {"answers": answers(4), "response_time_ms": 1234})
    assert differing.status_code == 409 and differing.json["code"] == "answer_changed"
    assert row_counts(app) == before
    with app.app_context():
        stored = get_session().scalars(select(Rating.rating)).all()
        rt = get_session().scalars(select(Trial.response_time_ms).where(Trial.trial_index == 0)).all()
    assert set(stored) == {3} and rt == [1234]


def _with(position: str, question: str, value: object) -> dict:
    body = answers(4)
    body[position] = dict(body[position], **{question: value})
    return {"answers": body, "response_time_ms": 1000}


BAD_BODIES = {
    "rating 0": _with("left", "Q1", 0),
    "rating 8": _with("centre", "Q2", 8),
    "rating 3.5": _with("right", "Q3", 3.5),
    "rating 'abc'": _with("left", "Q2", "abc"),
    "rating true": _with("left", "Q2", True),
    "rating null": _with("left", "Q2", None),
    "missing question": {"answers": answers(4) | {"left": {"Q1": 4, "Q2": 4}}, "response_time_ms": 1000},
    "extra question": _with("left", "Q4", 4),
    "missing position": {
        "answers": {"left": answers(4)["left"], "centre": answers(4)["centre"]},
        "response_time_ms": 1000,
    },
    "extra position": {
        "answers": answers(4) | {"top": {"Q1": 4, "Q2": 4, "Q3": 4}},
        "response_time_ms": 1000,
    },
    "extra top-level key": {"answers": answers(4), "response_time_ms": 1000, "condition": "original"},
    "missing response time": {"answers": answers(4)},
    "negative response time": {"answers": answers(4), "response_time_ms": -5},
    "zero response time": {"answers": answers(4), "response_time_ms": 0},
    "response time under 100 ms": {"answers": answers(4), "response_time_ms": 99},
    "response time over a day": {"answers": answers(4), "response_time_ms": 86_400_001},
    "response time a string": {"answers": answers(4), "response_time_ms": "1000"},
    "answers not an object": {"answers": [4, 4, 4], "response_time_ms": 1000},
    "body a list": [1, 2, 3],
}


@pytest.mark.parametrize("body", BAD_BODIES.values(), ids=BAD_BODIES.keys())
def test_bad_answers_are_refused_and_nothing_is_stored(app, body):
    w = _at_first_trial(app)
    before = row_counts(app)
    r = w.submit(0, body)
    assert r.status_code == 400
    assert r.is_json and r.json["error"] and r.json["detail"]
    assert row_counts(app) == before


def test_bad_answer_message_names_the_field_and_value(app):
    w = _at_first_trial(app)
    r = w.submit(0, _with("right", "Q3", 3.5))
    assert r.json["detail"] == "answers.right.Q3: must be an integer 1..7, got 3.5"


def test_no_or_wrong_csrf_token_is_refused(app):
    w = _at_first_trial(app)
    before = row_counts(app)
    for token in (None, "not-a-token"):
        r = w.submit(0, {"answers": answers(4), "response_time_ms": 1000}, token=token)
        assert r.status_code == 400 and "CSRF" in r.json["detail"]
    consent = w.client.post("/consent", data={"consent": "yes", "screen_width": 1280, "screen_height": 800})
    assert consent.status_code == 400
    assert row_counts(app) == before


def test_trial_out_of_order_is_refused(app):
    w = _at_first_trial(app)
    before = row_counts(app)
    ahead = w.submit(3, {"answers": answers(4), "response_time_ms": 1000})
    assert ahead.status_code == 409 and "not the next step" in ahead.json["detail"]
    beyond = w.submit(99, {"answers": answers(4), "response_time_ms": 1000})
    assert beyond.status_code == 404
    assert row_counts(app) == before
    # a page of a later trial redirects to the current one
    assert w.client.get("/p/trial/4").headers["Location"] == "/p/trial/0"


def test_another_participants_trial_and_files_are_out_of_reach(app):
    alice = _at_first_trial(app)
    bob = _at_first_trial(app)
    alice_config = alice.open_trial(0)
    # Bob's session cannot fetch Alice's files, and a request without a session cannot submit at all
    for url in [alice_config["audio_url"], *alice_config["motion_urls"]]:
        assert bob.client.get(url).status_code == 404
        assert app.test_client().get(url).status_code == 403
    stranger = app.test_client()
    before = row_counts(app)
    r = stranger.post(
        "/p/trial/0",
        json={"answers": answers(4), "response_time_ms": 1000},
        headers={"X-CSRFToken": alice_config["csrf_token"]},
    )
    assert r.status_code == 400  # Alice's token is bound to Alice's session
    assert row_counts(app) == before
    # Bob saving his trial 0 leaves Alice's trial 0 unanswered
    assert bob.submit(0, {"answers": answers(7), "response_time_ms": 1000}).status_code == 200
    with app.app_context():
        s = get_session()
        alice_trial = s.scalars(
            select(Trial)
            .join(Participant)
            .where(Participant.public_id == alice.public_id(), Trial.trial_index == 0)
        ).one()
        assert alice_trial.submitted_at is None


def test_expired_reservation_is_refused_and_frees_the_list(app):
    w = _at_first_trial(app)
    with app.app_context(), write_transaction() as s:
        s.execute(
            update(Participant)
            .where(Participant.public_id == w.public_id())
            .values(reserved_until=utcnow() - timedelta(minutes=1))
        )
    before = row_counts(app)
    page = w.client.get("/p/trial/0")
    assert page.status_code == 410 and 'data-error="expired"' in page.text
    r = w.client.post(
        "/p/trial/0",
        json={"answers": answers(4), "response_time_ms": 1000},
        headers={"X-CSRFToken": _signed(app, w)},
    )
    assert r.status_code == 410 and "error" in r.json
    assert row_counts(app) == before
    # the next participant gets the expired participant's list back
    expired_list = w.participant().list_id
    newcomer = Walker(app)
    newcomer.start()
    assert newcomer.participant().list_id == expired_list
    assert w.participant().status == "expired"


def _signed(app, walker: Walker) -> str:
    """A valid CSRF token for the walker's session, made the way flask-wtf signs the session's raw token."""
    with walker.client.session_transaction() as sess:
        raw = sess["csrf_token"]
    return URLSafeTimedSerializer(app.config["SECRET_KEY"], salt="wtf-csrf-token").dumps(raw)


def test_reload_and_second_tab_resume_at_the_first_unanswered_trial(app):
    w = _at_first_trial(app)
    for i in range(3):
        assert w.submit(i, {"answers": answers(2), "response_time_ms": 1500}).status_code == 200
    assert w.client.get("/p/").headers["Location"] == "/p/trial/3"
    assert w.client.get("/").headers["Location"] == "/p/"
    tab = app.test_client()
    with w.client.session_transaction() as sess:
        cookie_data = dict(sess)
    with tab.session_transaction() as sess:
        sess.update(cookie_data)
    assert tab.get("/p/trial/0").headers["Location"] == "/p/trial/3"
    assert tab.get("/p/trial/3").status_code == 200


def test_instructed_answer_page_comes_after_five_trials_and_failing_it_ends_the_study(app):
    w = _at_first_trial(app)
    for i in range(5):
        r = w.submit(i, {"answers": answers(4), "response_time_ms": 1500})
    assert r.json["next_url"] == "/p/check/AC1"
    assert w.client.get("/p/trial/5").headers["Location"] == "/p/check/AC1"
    bad = w.client.post("/p/check/AC1", data={"csrf_token": w.token(), "answer": "9"})
    assert bad.status_code == 400
    assert row_counts(app)["attention"] == 0
    # one failed check excludes (paper.json allows 0): the participation ends there, screened out
    assert w.answer_check("AC1", 7) == "/p/end"
    p = w.participant()
    assert p.excluded and p.status == "screened_out" and p.failed_attention_checks == 1
    assert p.exclusion_reason == "failed 1 attention check(s), more than 0 allowed"
    for page in ("/p/", "/p/trial/5", "/p/check/AC1", "/p/instructions"):
        assert w.client.get(page).headers["Location"] == "/p/end", page
    end = w.client.get("/p/end")
    assert SCREENED_OUT_CODE in end.text and COMPLETION_CODE not in end.text


def test_consent_requires_the_box_and_a_large_enough_window(app):
    client = app.test_client()
    token = csrf_from(client.get("/").text)
    no_box = client.post("/consent", data={"csrf_token": token, "screen_width": 1280, "screen_height": 800})
    assert no_box.status_code == 400
    small = client.post(
        "/consent", data={"csrf_token": token, "consent": "yes", "screen_width": 800, "screen_height": 500}
    )
    assert small.status_code == 400 and "800 x 500" in small.text and "1024 x 600" in small.text
    unknown = client.post("/consent", data={"csrf_token": token, "consent": "yes", "screen_width": "abc"})
    assert unknown.status_code == 400
    assert row_counts(app)["participants"] == 0


def test_sound_check_needs_the_spoken_number_and_draws_a_new_one(app):
    w = Walker(app)
    w.start()
    number = w.participant().sound_check_number
    assert len(number) == 3 and number.isdecimal() and number[0] != "0"
    wav = w.client.get("/p/sound-check.wav")
    assert wav.status_code == 200 and wav.data[:4] == b"RIFF"
    assert wav.headers["Cache-Control"].startswith("no-store")
    wrong = f"{(int(number) + 1) % 900 + 100}"
    r = w.client.post("/p/instructions", data=w.sound_form(wrong))
    assert r.status_code == 400 and "2" in r.text
    p = w.participant()
    assert p.sound_check_passed_at is None and p.sound_check_attempts == 1 and p.status == "active"
    assert p.sound_check_log == [{"answer": wrong, "correct": False}]
    assert w.client.get("/p/trial/0").headers["Location"] == "/p/instructions"
    assert w.pass_sound_check() == "/p/trial/0"


def test_prolific_id_takes_part_once_and_resumes_its_own_session(app):
    ids = {"PROLIFIC_PID": "5f1a2b3c", "STUDY_ID": "st", "SESSION_ID": "se1"}
    first = _at_first_trial(app, **ids)
    assert first.submit(0, {"answers": answers(4), "response_time_ms": 1000}).status_code == 200
    # the same person on another device: same ids -> their own session, at their next trial
    again = app.test_client()
    r = again.get("/", query_string=ids)
    assert r.status_code == 302
    assert again.get("/p/").headers["Location"] == "/p/trial/1"
    # the same participant id with another session id is refused, and nothing is created
    other = app.test_client().get("/", query_string=ids | {"SESSION_ID": "se2"})
    assert other.status_code == 409
    assert row_counts(app)["participants"] == 1
    with app.app_context():
        p = get_session().scalars(select(Participant)).one()
        assert p.recruitment_id == "5f1a2b3c" and p.public_id != "5f1a2b3c"


def test_a_retried_consent_resumes_the_participant_it_started(app):
    """The first POST /consent was stored but its answer lost: the browser's retry resumes, never a 409."""
    ids = {"PROLIFIC_PID": "60aa01", "STUDY_ID": "st", "SESSION_ID": "se1"}
    first = Walker(app, **ids)
    first.start()
    # the retry from a jar that never got the lost response's cookie (its form came from a bare entry page)
    retry = app.test_client()
    form = {"csrf_token": csrf_from(retry.get("/").text), "consent": "yes", "screen_width": 1280}
    r = retry.post("/consent", data=form | {"screen_height": 800} | ids)
    assert r.status_code == 302 and r.headers["Location"] == "/p/"
    with retry.session_transaction() as sess:
        assert sess["participant"] == first.public_id()
    assert row_counts(app)["participants"] == 1
    # from another session id the same recruitment id is still refused
    other = Walker(app, **(ids | {"SESSION_ID": "se2"}))
    page = other.client.get("/", query_string=other.params)
    assert page.status_code == 409
    assert row_counts(app)["participants"] == 1


def test_events_are_logged_with_header_or_body_token(app):
    w = _at_first_trial(app, listen=False)
    config = w.open_trial(0, listen=False)
    events = [
        {"type": "play", "t_client_ms": 12.5, "audio_time_s": 0.0},
        {"type": "ended", "t_client_ms": 2900.0, "audio_time_s": 2.0},
    ]
    r = w.client.post(
        config["events_url"], json={"events": events}, headers={"X-CSRFToken": config["csrf_token"]}
    )
    assert r.status_code == 204
    beacon = w.client.post(
        config["events_url"],
        data='{"events": [{"type": "visibility_hidden", "t_client_ms": 3000, "audio_time_s": null}], '
        f'"csrf_token": "{config["csrf_token"]}"}}',
        content_type="text/plain;charset=UTF-8",
    )
    assert beacon.status_code == 204
    before = row_counts(app)
    assert before["events"] == 3
    for bad in (
        {"events": [{"type": "seek", "t_client_ms": 1, "audio_time_s": 0}]},
        {"events": [{"type": "play", "t_client_ms": "soon", "audio_time_s": 0}]},
        {"events": []},
    ):
        r = w.client.post(config["events_url"], json=bad, headers={"X-CSRFToken": config["csrf_token"]})
        assert r.status_code == 400, bad
    assert w.client.post(config["events_url"], json={"events": events}).status_code == 400  # no token
    assert row_counts(app) == before
    with app.app_context():
        types = get_session().scalars(select(Event.type).order_by(Event.id)).all()
    assert types == ["play", "ended", "visibility_hidden"]


def test_the_event_limits_in_the_config_are_the_ones_enforced(app):
    w = _at_first_trial(app, listen=False)
    config = w.open_trial(0, listen=False)
    limits, headers = config["limits"], {"X-CSRFToken": config["csrf_token"]}
    n = limits["max_events_per_batch"]
    batch = [
        {"type": t, "t_client_ms": float(i), "audio_time_s": 0.0} for i, t in enumerate(limits["event_types"])
    ]
    full = (batch * (n // len(batch) + 1))[:n]
    assert w.client.post(config["events_url"], json={"events": full}, headers=headers).status_code == 204
    assert row_counts(app)["events"] == n
    over = w.client.post(config["events_url"], json={"events": [*full, batch[0]]}, headers=headers)
    assert over.status_code == 400 and over.json["detail"] == f"events: must be a list of 1..{n} events"
    assert row_counts(app)["events"] == n


def test_media_tokens_are_opaque_and_unique(app):
    w = _at_first_trial(app)
    with app.app_context():
        tokens = get_session().scalars(select(TrialSlot.media_token)).all()
    # 15 rating trials and 2 in-trial checks, 3 motions each
    assert len(tokens) == 51 and len(set(tokens)) == 51
    assert all(len(tok) >= 24 for tok in tokens)
    assert w.client.get("/m/not-a-token").status_code == 404


def test_vendor_route_serves_only_inside_the_three_folder(app, tmp_path):
    three = tmp_path / "node_modules" / "three" / "build"
    three.mkdir(parents=True)
    (three / "three.module.js").write_text("export const REVISION = 'test';\n")
    (tmp_path / "secret.txt").write_text("no")
    app.config["VENDOR_DIR"] = str(tmp_path / "node_modules")
    client = app.test_client()
    ok = client.get("/vendor/three/build/three.module.js")
    assert ok.status_code == 200 and ok.mimetype == "text/javascript"
    for escape in ("../../secret.txt", "..%2F..%2Fsecret.txt", "build/../../../secret.txt", "missing.js"):
        assert client.get(f"/vendor/three/{escape}").status_code == 404


def test_no_study_loaded_gives_a_clear_page(app):
    with app.app_context(), write_transaction() as s:
        s.execute(update(Study).values(is_active=False))
    r = app.test_client().get("/", headers={"Accept-Language": "en"})
    assert r.status_code == 503 and "No study is running" in r.text


def test_server_error_shows_a_page_without_a_trace(app, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("database exploded at line 12")

    w = _at_first_trial(app)
    monkeypatch.setattr(participant, "page_config", boom)
    r = w.client.get("/p/trial/0")
    assert r.status_code == 500
    assert "Traceback" not in r.text and "exploded" not in r.text
    assert w.client.get("/p/").status_code == 302  # the session still works after the rollback


def test_pages_follow_the_browser_language(app):
    client = app.test_client()
    en = client.get("/", headers={"Accept-Language": "en-GB,en;q=0.9"})
    ja = client.get("/", headers={"Accept-Language": "ja,en;q=0.5"})
    assert '<html lang="en">' in en.text and "Consent" in en.text
    assert '<html lang="ja">' in ja.text and "参加への同意" in ja.text
    fr = client.get("/", headers={"Accept-Language": "fr"})
    assert '<html lang="ja">' in fr.text  # the definition's default_language
    missing = client.get("/p/nothing-here", headers={"Accept-Language": "en"})
    assert missing.status_code == 404 and "does not exist" in missing.text


def test_oversized_body_and_markup_in_url_parameters_are_harmless(app):
    w = _at_first_trial(app)
    before = row_counts(app)
    huge = {"answers": answers(4), "response_time_ms": 1, "pad": "x" * 100_000}
    r = w.submit(0, huge)
    assert r.status_code == 413
    assert row_counts(app) == before
    page = app.test_client().get("/", query_string={"PROLIFIC_PID": '"><script>alert(1)</script>'})
    assert page.status_code == 200
    assert "<script>alert(1)</script>" not in page.text and "&lt;script&gt;" in page.text


def test_database_failure_on_save_is_a_503_to_retry_and_stores_nothing(app, monkeypatch):
    w = _at_first_trial(app)
    before = row_counts(app)
    real = participant.write_transaction

    def failing():
        raise OperationalError("INSERT INTO ratings", {}, Exception("database or disk is full"))

    monkeypatch.setattr(participant, "write_transaction", failing)
    r = w.submit(0, {"answers": answers(5), "response_time_ms": 1500})
    assert r.status_code == 503 and r.headers["Retry-After"] == "5"
    assert r.json["error"] and "disk" not in r.text and "INSERT" not in r.text
    assert row_counts(app) == before
    monkeypatch.setattr(participant, "write_transaction", real)
    assert w.submit(0, {"answers": answers(5), "response_time_ms": 1500}).json["status"] == "saved"


def test_session_cookie_is_secure_httponly_and_lax_outside_testing(tmp_path, monkeypatch):
    monkeypatch.delenv("STUDY_SESSION_COOKIE_SECURE", raising=False)
    served = create_app({"DATABASE_URL": f"sqlite:///{tmp_path / 'c.db'}", "SECRET_KEY": "k"})
    assert served.config["SESSION_COOKIE_SECURE"] is True
    assert (
        served.config["SESSION_COOKIE_HTTPONLY"] is True and served.config["SESSION_COOKIE_SAMESITE"] == "Lax"
    )
    monkeypatch.setenv("STUDY_SESSION_COOKIE_SECURE", "0")
    behind_http = create_app({"DATABASE_URL": f"sqlite:///{tmp_path / 'c.db'}", "SECRET_KEY": "k"})
    assert behind_http.config["SESSION_COOKIE_SECURE"] is False
    for a in (served, behind_http):
        a.extensions["study_db"].engine.dispose()
