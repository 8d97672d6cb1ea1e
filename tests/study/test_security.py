"""Security of the study app on SQLite and PostgreSQL: the researcher side refuses missing or wrong
credentials (compared in constant time; the login throttle is tests/study/test_hardening.py's),
participant ids and media tokens cannot be guessed or borrowed, URL parameters are escaped, oversized and
malformed bodies are refused, no path leaves the stimulus or three.js folders.
"""

from __future__ import annotations

import base64
import importlib
import json
import re
import sys

import pytest
from flask import Flask, url_for
from flask.sessions import SecureCookieSessionInterface
from markupsafe import escape
from sqlalchemy import func, select, update
from studyflow import Walker, answers, row_counts

import study.auth
from study import create_app
from study.auth import set_researcher_password
from study.db import get_session, init_db, write_transaction
from study.manifest import load_stimuli
from study.models import Participant, Stimulus, Trial, TrialSlot
from study.testing import RESEARCHER, app_config, csrf_from

XSS = '<script>alert("x")</script>"><img src=x onerror=alert(1)>'


def basic(user: str, password: str) -> dict[str, str]:
    token = base64.b64encode(f"{user}:{password}".encode()).decode()
    return {"Authorization": f"Basic {token}"}


def researcher_urls(app) -> list[tuple[str, str]]:
    """(method, url) of every route behind the researcher login (not the login form itself), with placeholder
    arguments."""
    out = []
    for rule in app.url_map.iter_rules():
        if not rule.rule.startswith("/researcher") or rule.endpoint.startswith("researcher_login."):
            continue
        url = re.sub(r"<int:[^>]+>", "1", rule.rule)
        url = re.sub(r"<(?:[^:>]+:)?[^>]+>", "x", url)
        out += [(m, url) for m in sorted(rule.methods - {"HEAD", "OPTIONS"})]
    return out


def url_for_endpoint(app, endpoint: str) -> str:
    with app.test_request_context():
        return url_for(endpoint)


def test_every_researcher_route_refuses_a_missing_or_wrong_credential(app):
    # the same database, with limits high enough that these hundred wrong credentials are all checked
    unlimited = {"LOGIN_LIMIT_PER_ADDRESS": "10000 per minute", "LOGIN_LIMIT_PER_ACCOUNT": "10000 per hour"}
    app = create_app(app_config(app.config["DATABASE_URL"], **unlimited))
    client = app.test_client()
    urls = researcher_urls(app)
    csrf_exempt = {url_for_endpoint(app, "researcher.preview_events")}
    assert ("GET", "/researcher/") in urls and ("GET", "/researcher/export.csv") in urls
    # a valid CSRF token of this browser, so that POSTs get past the CSRF check to the credential check
    entry = client.get("/")
    token = csrf_from(entry.text)
    wrong_basic = {
        "wrong password": basic(RESEARCHER[0], "not-the-password"),
        "wrong user": basic("admin", RESEARCHER[1]),
        "empty": basic("", ""),
    }
    no_credential = {
        "none": {},
        "not basic": {"Authorization": f"Bearer {RESEARCHER[1]}"},
        "garbage": {"Authorization": "Basic !!!notbase64"},
    }
    wrong = wrong_basic | no_credential
    for method, url in urls:
        for name, headers in wrong.items():
            r = client.open(url, method=method, headers=headers | {"X-CSRFToken": token}, json={})
            assert r.status_code == 401, (method, url, name, r.status_code)
            # a Basic challenge only to a client that sent Basic: a browser would offer its own dialog
            challenge = r.headers["WWW-Authenticate"]
            assert challenge.startswith("Basic") == (name in wrong_basic), (method, url, name, challenge)
            assert "participant" not in r.text.lower(), (method, url, name)
            if method == "GET":  # a browser without a credential is sent to the login form instead
                r = client.open(url, method=method, headers=headers | {"Accept": "text/html"})
                if name in no_credential:
                    assert r.status_code == 302, (method, url, name, r.status_code)
                    assert r.headers["Location"].startswith("/researcher/login?next=")
                else:
                    assert r.status_code == 401, (method, url, name, r.status_code)
            if method == "POST":
                # without the token the CSRF check refuses it first (400), except on the route exempt from it
                # (the preview's events, sent by sendBeacon), which the credential check refuses (401)
                r = client.open(url, method=method, headers=headers, json={})
                expected = 401 if url in csrf_exempt else 400
                assert r.status_code == expected, (method, url, name, r.status_code)
    ok = client.get("/researcher/", headers=basic(*RESEARCHER))
    assert ok.status_code == 200
    export = client.get("/researcher/export.csv", headers=basic(*RESEARCHER))
    assert export.status_code == 200 and export.text.startswith("participant_id,")
    app.extensions["study_db"].engine.dispose()


def test_credentials_are_compared_in_constant_time(app, monkeypatch):
    """Every check goes through hmac.compare_digest or werkzeug's check_password_hash, unknown users too."""
    calls: list[str] = []  # compare_digest also counts the cookie signature checks that come after
    real_compare, real_check = study.auth.hmac.compare_digest, study.auth.check_password_hash

    def compare_spy(a, b):
        calls.append("compare_digest")
        return real_compare(a, b)

    def check_spy(stored, password):
        calls.append("check_password_hash")
        return real_check(stored, password)

    monkeypatch.setattr(study.auth.hmac, "compare_digest", compare_spy)
    monkeypatch.setattr(study.auth, "check_password_hash", check_spy)
    client = app.test_client()
    # a stored credential: the salted hash is checked for a known user, and a dummy hash for an unknown one
    env_password = app.config["RESEARCHER_PASSWORD"]
    app.config["RESEARCHER_PASSWORD"] = None
    with app.app_context():
        set_researcher_password("lab", "a-stored-password-123")
    for user, password in (("lab", "wrong-password-1"), ("nobody", "a-stored-password-123")):
        calls.clear()
        assert client.get("/researcher/", headers=basic(user, password)).status_code == 401
        assert calls[0] == "check_password_hash", (user, calls)
    calls.clear()
    assert client.get("/researcher/", headers=basic("lab", "a-stored-password-123")).status_code == 200
    assert calls[0] == "check_password_hash"
    # the environment's password: user and password both go through compare_digest, even for a wrong user
    app.config["RESEARCHER_PASSWORD"] = env_password
    for user, password in ((RESEARCHER[0], env_password[:-1] + "?"), ("someone", env_password)):
        calls.clear()
        assert client.get("/researcher/", headers=basic(user, password)).status_code == 401
        assert calls[:2] == ["compare_digest", "compare_digest"], (user, calls)
    calls.clear()
    assert client.get("/researcher/", headers=basic(*RESEARCHER)).status_code == 200
    assert calls[:2] == ["compare_digest", "compare_digest"]


def _cookie(client, name: str = "study_session") -> str:
    cookie = client.get_cookie(name)
    assert cookie is not None, f"no {name} cookie"
    return cookie.value


def test_participant_ids_are_random_and_the_cookie_holds_only_the_id(app):
    walkers = [Walker(app) for _ in range(12)]
    for w in walkers:
        w.start()
    ids = [w.public_id() for w in walkers]
    assert len(set(ids)) == len(ids)
    for public_id in ids:
        assert re.fullmatch(r"[A-Za-z0-9_-]{22,}", public_id), public_id  # >= 128 random bits, url-safe
    # nothing sequential: no two ids share a long prefix, and the database keys are not in them
    assert max(len(_common_prefix(a, b)) for a in ids for b in ids if a != b) < 8
    with app.app_context():
        pks = get_session().scalars(select(Participant.id)).all()
    assert not any(public_id.isdigit() for public_id in ids) and len(pks) == len(ids)
    serializer = SecureCookieSessionInterface().get_signing_serializer(app)
    payload = serializer.loads(_cookie(walkers[0].client))
    assert set(payload) <= {"participant", "csrf_token", "_permanent"}, payload
    assert payload["participant"] == ids[0]


def _common_prefix(a: str, b: str) -> str:
    n = 0
    while n < min(len(a), len(b)) and a[n] == b[n]:
        n += 1
    return a[:n]


def test_a_forged_or_guessed_session_cannot_reach_another_participant(app):
    victim = Walker(app)
    victim.start()
    victim.pass_sound_check()
    victim_id = victim.public_id()
    # a cookie naming the victim but signed with another key is ignored: no session
    forger = app.test_client()
    other = Flask("forger")
    other.secret_key = "a-guessed-secret-key"
    forged = SecureCookieSessionInterface().get_signing_serializer(other).dumps({"participant": victim_id})
    forger.set_cookie("study_session", forged)
    assert forger.get("/p/").status_code == 403
    assert forger.get("/p/trial/0").status_code == 403
    # an unsigned or tampered cookie is refused alike
    raw = base64.urlsafe_b64encode(json.dumps({"participant": victim_id}).encode()).decode().rstrip("=")
    for value in (raw, _cookie(victim.client)[:-2] + "xx", victim_id):
        forger.set_cookie("study_session", value)
        assert forger.get("/p/").status_code == 403, value
    # a correctly signed cookie with a guessed id (as if the key leaked) names nobody
    guess = SecureCookieSessionInterface().get_signing_serializer(app).dumps({"participant": "A" * 22})
    forger.set_cookie("study_session", guess)
    assert forger.get("/p/").status_code == 403


def test_media_tokens_and_csrf_tokens_are_bound_to_their_session(app):
    a, b = Walker(app), Walker(app)
    for w in (a, b):
        w.start()
        w.pass_sound_check()
    config_a = a.open_trial(0)
    urls_a = [config_a["audio_url"], *config_a["motion_urls"]]
    for url in urls_a:
        assert a.client.get(url).status_code == 200
        assert b.client.get(url).status_code == 404, url  # another participant's token
        assert app.test_client().get(url).status_code == 403, url  # no session at all
    assert a.client.get("/m/" + "A" * 24).status_code == 404
    # B cannot save through A's CSRF token, and nothing is stored
    before = row_counts(app)
    body = {"answers": answers(4), "response_time_ms": 1000}
    r = b.client.post("/p/trial/0", json=body, headers={"X-CSRFToken": config_a["csrf_token"]})
    assert r.status_code == 400 and "error" in r.json
    assert row_counts(app) == before
    # A's own token works for A
    ok = a.client.post("/p/trial/0", json=body, headers={"X-CSRFToken": config_a["csrf_token"]})
    assert ok.status_code == 200 and ok.json["status"] == "saved"


def test_url_parameters_are_escaped_where_the_pages_echo_them(app):
    """The entry page carries the recruitment parameters on into the consent form (hidden fields), and the
    consent page re-renders them with its error: the only pages that echo what the URL or form brought."""
    params = {"PROLIFIC_PID": XSS, "STUDY_ID": XSS, "SESSION_ID": XSS}
    escaped = f'value="{escape(XSS)}"'
    client = app.test_client()
    entry = client.get("/", query_string=params)
    assert entry.status_code == 200
    assert "<script>alert" not in entry.text and "onerror=alert(1)>" not in entry.text
    assert entry.text.count(escaped) == len(params)
    form = {"csrf_token": csrf_from(entry.text), "consent": "yes", "screen_width": 800, "screen_height": 500}
    refused = client.post("/consent", data=form | params)
    assert refused.status_code == 400 and "800 x 500" in refused.text
    assert "<script>alert" not in refused.text and refused.text.count(escaped) == len(params)
    # accepted and stored verbatim: escaping is the pages' job, not a change of the participant's ids
    w = Walker(app, **params)
    w.start()
    p = w.participant()
    assert (p.recruitment_id, p.recruitment_study_id, p.recruitment_session_id) == (XSS, XSS, XSS)


def test_control_characters_in_ids_get_a_400(app):
    """A NUL byte cannot be stored in PostgreSQL text: it is bad input (400), never a crashed query."""
    client = app.test_client()
    for params in ({"PROLIFIC_PID": "abc\x00def"}, {"SESSION_ID": "\x00"}, {"STUDY_ID": "a\x00"}):
        r = client.get("/", query_string=params, headers={"Accept": "application/json"})
        name = next(iter(params))
        assert r.status_code == 400, (params, r.status_code)
        assert r.json["detail"] == f"{name}: contains control characters"
    assert row_counts(app)["participants"] == 0
    w = Walker(app)
    w.start()
    # no token the app hands out has a NUL: refused before any query
    for path in ("/m/%00", "/m/abc%00def"):
        assert w.client.get(path).status_code == 404, path
    # a check page that is not the participant's step sends it to its step, as any out-of-place page does
    r = w.client.get("/p/check/AC1%00")
    assert r.status_code == 302 and r.headers["Location"] == "/p/instructions"


def test_oversized_bodies_are_refused_and_nothing_is_stored(app):
    w = Walker(app)
    w.start()
    w.pass_sound_check()
    config = w.open_trial(0)
    before = row_counts(app)
    limit = app.config["MAX_CONTENT_LENGTH"]
    padding = {"answers": answers(4), "response_time_ms": 1000, "pad": "x" * (limit + 1)}
    r = w.client.post(config["submit_url"], json=padding, headers={"X-CSRFToken": config["csrf_token"]})
    assert r.status_code == 413 and "error" in r.json
    events = {"events": [{"type": "play", "t_client_ms": 1.0, "audio_time_s": 0.0}] * 5000}
    r = w.client.post(config["events_url"], json=events, headers={"X-CSRFToken": config["csrf_token"]})
    assert r.status_code == 413
    r = w.client.post("/consent", data={"consent": "yes", "PROLIFIC_PID": "x" * (limit + 1)})
    assert r.status_code == 413
    assert row_counts(app) == before


MALFORMED = {
    "truncated json": b'{"answers": {"left": {"Q1": 4',
    "not json": b"answers=4",
    "null": b"null",
    "list": b"[]",
    "string": b'"answers"',
    "nan rating": b'{"answers": {"left": {"Q1": NaN}}, "response_time_ms": 1}',
    "infinite time": b'{"answers": {}, "response_time_ms": Infinity}',
    "invalid utf-8": b'{"answers": "\xff\xfe"}',
    "deep nesting": b"[" * 20000 + b"]" * 20000,
    "huge number": b'{"answers": {}, "response_time_ms": 1' + b"0" * 5000 + b"}",
}


def test_malformed_bodies_get_a_400_and_store_nothing(app):
    w = Walker(app)
    w.start()
    w.pass_sound_check()
    config = w.open_trial(0)
    before = row_counts(app)
    for name, body in MALFORMED.items():
        for url in (config["submit_url"], config["events_url"]):
            r = w.client.post(
                url,
                data=body,
                headers={"X-CSRFToken": config["csrf_token"], "Content-Type": "application/json"},
            )
            assert r.status_code == 400 and r.json["detail"], (name, url, r.status_code, r.text[:200])
            assert "Traceback" not in r.text, (name, url)
    assert row_counts(app) == before


TRAVERSALS = (
    "/m/../../etc/passwd",
    "/m/..%2f..%2fetc%2fpasswd",
    "/m/%2e%2e/%2e%2e/etc/passwd",
    "/m/%252e%252e%252fetc%252fpasswd",
    "/m/..\\..\\etc\\passwd",
    "/vendor/three/../../pyproject.toml",
    "/vendor/three/..%2f..%2fpyproject.toml",
    "/vendor/three/%2e%2e/%2e%2e/pyproject.toml",
    "/vendor/three/%2e%2e%2f%2e%2e%2fpyproject.toml",
    "/vendor/three//etc/passwd",
    "/vendor/three/..\\..\\pyproject.toml",
    "/vendor/three/build/../../../../study/__init__.py",
    "/static/../pyproject.toml",
    "/static/%2e%2e/pyproject.toml",
)


def test_no_url_escapes_the_stimulus_or_vendor_folders(app):
    w = Walker(app)
    w.start()  # with a session, so that /m/ reaches the token lookup
    for path in TRAVERSALS:
        r = w.client.get(path, follow_redirects=True)  # a doubled slash is first redirected to a single one
        assert r.status_code == 404, (path, r.status_code)
        assert "root:" not in r.text and "[project]" not in r.text and "create_app" not in r.text, path


def test_a_stored_path_outside_the_stimulus_folder_is_not_served(app, tmp_path):
    """Defence in depth: even a database row pointing outside the folder gets a 404, not the file."""
    w = Walker(app)
    w.start()
    w.pass_sound_check()
    config = w.open_trial(0)
    token = config["motion_urls"][0].rsplit("/", 1)[1]
    with app.app_context():
        stimulus_pk = get_session().scalar(
            select(TrialSlot.stimulus_pk).where(TrialSlot.media_token == token)
        )
    for bad in ("../../../../../../etc/passwd", "/etc/passwd", "motion/../../manifest.json/../../x"):
        with app.app_context(), write_transaction() as session:
            session.execute(update(Stimulus).where(Stimulus.id == stimulus_pk).values(path=bad))
        r = w.client.get(config["motion_urls"][0])
        assert r.status_code == 404, (bad, r.status_code)
        assert "root:" not in r.text


def test_submissions_touch_only_the_sessions_own_trials(app):
    """The trial index is the only client-chosen number: another participant's trials stay unreachable."""
    a, b = Walker(app), Walker(app)
    for w in (a, b):
        w.start()
        w.pass_sound_check()
    body = {"answers": answers(6), "response_time_ms": 900}
    config_b = b.open_trial(0)
    before = row_counts(app)
    with app.app_context():  # B's pages: the rating trials, then a page per in-trial check
        b_pk = get_session().scalar(select(Participant.id).where(Participant.public_id == b.public_id()))
        n_pages = get_session().scalar(
            select(func.count()).select_from(Trial).where(Trial.participant_pk == b_pk)
        )
    for index in (-1, n_pages, 10**6):  # -1 matches no route; n_pages and beyond are no page of B's
        r = b.client.post(f"/p/trial/{index}", json=body, headers={"X-CSRFToken": config_b["csrf_token"]})
        assert r.status_code == 404, (index, r.status_code)
    assert row_counts(app) == before
    assert b.submit(0, body).status_code == 200
    with app.app_context():
        s = get_session()
        a_pk = s.scalar(select(Participant.id).where(Participant.public_id == a.public_id()))
        assert (
            s.scalar(select(Trial.submitted_at).where(Trial.participant_pk == a_pk, Trial.trial_index == 0))
            is None
        )


def test_production_config_sets_secure_cookies_and_headers(monkeypatch, tmp_path, stimuli_dir):
    """The app as gunicorn imports it (study.wsgi:app) marks its cookie Secure, HttpOnly and SameSite=Lax."""
    monkeypatch.delenv("STUDY_SESSION_COOKIE_SECURE", raising=False)
    monkeypatch.setenv("STUDY_DATABASE_URL", f"sqlite:///{tmp_path / 'prod.db'}")
    monkeypatch.delenv("STUDY_SECRET_KEY", raising=False)
    monkeypatch.delitem(sys.modules, "study.wsgi", raising=False)
    with pytest.raises(ValueError, match="STUDY_SECRET_KEY is not set"):
        importlib.import_module("study.wsgi")  # gunicorn fails to boot, saying why
    monkeypatch.setenv("STUDY_SECRET_KEY", "k" * 64)
    monkeypatch.delitem(sys.modules, "study.wsgi", raising=False)
    app = importlib.import_module("study.wsgi").app
    assert not app.debug and not app.testing
    with app.app_context():
        init_db()
        load_stimuli(stimuli_dir / "manifest.json")
    client = app.test_client()
    page = client.get("/", base_url="https://study.example.org")
    assert page.status_code == 200
    assert page.headers["X-Content-Type-Options"] == "nosniff" and page.headers["X-Frame-Options"] == "DENY"
    token = csrf_from(page.text)
    r = client.post(
        "/consent",
        base_url="https://study.example.org",
        headers={"Referer": "https://study.example.org/"},
        data={"csrf_token": token, "consent": "yes", "screen_width": 1280, "screen_height": 800},
    )
    assert r.status_code == 302, r.text
    cookie = r.headers["Set-Cookie"]
    assert "Secure" in cookie and "HttpOnly" in cookie and "SameSite=Lax" in cookie, cookie
    app.extensions["study_db"].engine.dispose()
