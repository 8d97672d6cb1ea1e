"""The researcher's side: the login form (CSRF, a session that expires, ends on logout and on a new password,
never to another site), HTTP Basic for scripts, then progress, exclusions, previews of any trial with the
conditions shown, and the export download.
"""

from __future__ import annotations

import base64
import time

import pytest
import time_machine
from flask.sessions import SecureCookieSessionInterface
from studyflow import Walker

from study import create_app
from study.auth import AuthError, check_credentials, set_researcher_password
from study.testing import RESEARCHER, app_config, csrf_from, trial_config_from


def _basic(user: str, password: str) -> dict[str, str]:
    return {"Authorization": "Basic " + base64.b64encode(f"{user}:{password}".encode()).decode()}


AUTH = _basic(*RESEARCHER)
BROWSER = {"Accept": "text/html,application/xhtml+xml,application/xml;q=0.9,*/*;q=0.8"}
PAGES = [
    "/researcher/",
    "/researcher/export.csv",
    "/researcher/preview/utt_0000/0",
    "/researcher/media/audio/1",
]


def login(client, user: str = RESEARCHER[0], password: str = RESEARCHER[1], next_url: str = ""):
    """The login form filled in and sent, as a browser does."""
    page = client.get("/researcher/login", headers=BROWSER)
    assert page.status_code == 200, page.text
    form = {"csrf_token": csrf_from(page.text), "username": user, "password": password, "next": next_url}
    return client.post("/researcher/login", data=form, headers=BROWSER)


@pytest.mark.parametrize("url", PAGES)
def test_researcher_pages_send_a_browser_to_the_login_and_refuse_a_script(sqlite_app, url):
    client = sqlite_app.test_client()
    r = client.get(url, headers=BROWSER)
    assert r.status_code == 302 and r.headers["Location"] == f"/researcher/login?next={url}"
    # a script (or a page's fetch) gets 401, and no Basic challenge that would make a browser ask and resend
    r = client.get(url)
    assert r.status_code == 401 and not r.headers["WWW-Authenticate"].startswith("Basic")
    for headers in (_basic("researcher", "wrong-password-123"), _basic("someone", RESEARCHER[1])):
        r = client.get(url, headers=headers)
        assert r.status_code == 401 and r.headers["WWW-Authenticate"].startswith("Basic")
    assert client.get(url, headers=AUTH).status_code == 200


def test_the_login_form_opens_a_session_that_logout_ends(sqlite_app):
    client = sqlite_app.test_client()
    page = client.get("/researcher/login", headers=BROWSER)
    assert 'type="password"' in page.text and 'autocomplete="current-password"' in page.text
    no_token = client.post("/researcher/login", data={"username": RESEARCHER[0], "password": RESEARCHER[1]})
    assert no_token.status_code == 400  # CSRF
    wrong = login(client, password="not-the-password")
    assert wrong.status_code == 401 and "Wrong user name or password." in wrong.text
    assert 'value="researcher"' in wrong.text and "not-the-password" not in wrong.text
    ok = login(client, next_url="/researcher/export.csv")
    assert ok.status_code == 303 and ok.headers["Location"] == "/researcher/export.csv"
    # the cookie names who logged in and when, never the password
    serializer = SecureCookieSessionInterface().get_signing_serializer(sqlite_app)
    state = serializer.loads(client.get_cookie("study_session").value)["researcher"]
    assert set(state) == {"user", "since", "credential"} and state["user"] == RESEARCHER[0]
    assert RESEARCHER[1] not in str(state)
    dashboard = client.get("/researcher/", headers=BROWSER)
    assert dashboard.status_code == 200 and "Logged in as" in dashboard.text
    assert client.get("/researcher/login", headers=BROWSER).headers["Location"] == "/researcher/"
    assert client.post("/researcher/logout").status_code == 400  # CSRF on logout too
    out = client.post("/researcher/logout", data={"csrf_token": csrf_from(dashboard.text)})
    assert out.status_code == 303 and out.headers["Location"].startswith("/researcher/login")
    assert client.get("/researcher/", headers=BROWSER).status_code == 302


ELSEWHERE = [
    "https://evil.example/researcher/",
    "//evil.example/researcher/",
    "/p/",
    "/researcher\\..\\p",
    "/researcher/../p/",
    "/researcher/%2e%2e/consent",
]


@pytest.mark.parametrize("target", ELSEWHERE)
def test_after_the_login_the_browser_stays_on_the_researcher_pages(sqlite_app, target):
    r = login(sqlite_app.test_client(), next_url=target)
    assert r.status_code == 303 and r.headers["Location"] == "/researcher/"


def test_the_session_expires_and_a_new_password_ends_it(sqlite_app):
    sqlite_app.config["RESEARCHER_SESSION_MINUTES"] = 30
    client = sqlite_app.test_client()
    with time_machine.travel(time.time(), tick=False) as clock:
        assert login(client).status_code == 303
        clock.shift(29 * 60)
        assert client.get("/researcher/", headers=BROWSER).status_code == 200
        clock.shift(61)
        assert client.get("/researcher/", headers=BROWSER).status_code == 302
    client = sqlite_app.test_client()  # back in the present, where that old session would be young again
    assert login(client).status_code == 303
    assert client.get("/researcher/", headers=BROWSER).status_code == 200
    sqlite_app.config["RESEARCHER_PASSWORD"] = "another-password-of-the-lab"  # as after a restart with it
    assert client.get("/researcher/", headers=BROWSER).status_code == 302
    # a stored password: a new hash ends the sessions of the old one
    with sqlite_app.app_context():
        set_researcher_password("lab", "the lab's first password")
    assert login(client, "lab", "the lab's first password").status_code == 303
    assert client.get("/researcher/", headers=BROWSER).status_code == 200
    with sqlite_app.app_context():
        set_researcher_password("lab", "the lab's second password")
    assert client.get("/researcher/", headers=BROWSER).status_code == 302


def test_a_session_length_that_is_no_number_stops_the_app_at_its_start(sqlite_app, monkeypatch):
    url = sqlite_app.config["DATABASE_URL"]
    with pytest.raises(AuthError, match="STUDY_RESEARCHER_SESSION_MINUTES='forever': expected a number"):
        create_app(app_config(url, RESEARCHER_SESSION_MINUTES="forever"))
    monkeypatch.setenv("STUDY_RESEARCHER_SESSION_MINUTES", "-5")
    with pytest.raises(AuthError, match="'-5'"):
        create_app(app_config(url))
    monkeypatch.setenv("STUDY_RESEARCHER_SESSION_MINUTES", "90")
    assert create_app(app_config(url)).config["RESEARCHER_SESSION_MINUTES"] == 90.0


def test_stored_hash_from_set_researcher_password(sqlite_app):
    sqlite_app.config["RESEARCHER_PASSWORD"] = None
    with sqlite_app.app_context():
        set_researcher_password("lab", "a long enough password")
        with sqlite_app.test_request_context():
            assert check_credentials("lab", "a long enough password")
            assert not check_credentials("lab", "a long enough passwore")
            assert not check_credentials("nobody", "a long enough password")
        with pytest.raises(AuthError, match="at least 12 characters, got 5"):
            set_researcher_password("lab", "short")
    client = sqlite_app.test_client()
    assert client.get("/researcher/", headers=_basic("lab", "a long enough password")).status_code == 200
    assert client.get("/researcher/", headers=AUTH).status_code == 401  # the environment password is gone
    assert login(client, "lab", "a long enough password").status_code == 303


def test_dashboard_counts_progress_per_list_and_exclusions(app):
    Walker(app).complete()
    Walker(app).complete(checks={"AC1": 1, "AC2": 6})  # fails one check: excluded
    Walker(app).start()  # in progress
    r = app.test_client().get("/researcher/", headers=AUTH | {"Accept": "application/json"})
    data = r.json
    assert data["n_completed"] == 1 and data["n_excluded"] == 1
    assert sum(sum(row[k] for k in ("completed", "excluded", "in_progress")) for row in data["lists"]) == 3
    assert sorted(p["status"] for p in data["participants"]) == ["completed", "excluded", "in_progress"]
    html = app.test_client().get("/researcher/", headers=AUTH).text
    assert "Progress per list" in html and "failed 1 attention check(s)" in html


def test_preview_shows_any_arrangement_with_conditions_and_stores_nothing(app):
    client = app.test_client()
    assert login(client).status_code == 303  # the preview's own requests ride on the session
    r = client.get("/researcher/preview/utt_0003/5", headers=BROWSER)
    assert r.status_code == 200
    assert "left: mismatched | centre: predicted | right: original" in r.text
    config = trial_config_from(r.text)
    for url in [config["audio_url"], *config["motion_urls"]]:
        assert client.get(url).status_code == 200
    body = {"answers": {p: {q: 4 for q in ("Q1", "Q2", "Q3")} for p in ("left", "centre", "right")},
            "response_time_ms": 1500}  # fmt: skip
    saved = client.post(config["submit_url"], json=body, headers={"X-CSRFToken": config["csrf_token"]})
    assert saved.status_code == 200 and saved.json["status"] == "preview_not_stored"
    events = {"events": [{"type": "play", "t_client_ms": 1.0, "audio_time_s": 0.0}]}
    assert client.post(config["events_url"], json=events).status_code == 204
    assert app.test_client().post(config["events_url"], json=events).status_code == 401
    assert client.get("/researcher/preview/utt_9999/0").status_code == 404
    assert client.get("/researcher/preview/utt_0003/6").status_code == 404


def test_export_download_is_the_csv(app):
    Walker(app).complete()
    r = app.test_client().get("/researcher/export.csv", headers=AUTH)
    assert r.status_code == 200 and r.mimetype == "text/csv"
    lines = r.text.strip().split("\n")
    assert lines[0].split(",")[:3] == ["participant_id", "list_id", "trial_index"]
    assert len(lines) == 1 + 135
