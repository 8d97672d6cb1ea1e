"""The researcher's side: refused without or with a wrong credential, then progress, exclusions, previews of
any trial with the conditions shown, and the export download.
"""

from __future__ import annotations

import base64

import pytest
from studyflow import Walker

from study.auth import AuthError, check_credentials, set_researcher_password
from study.testing import RESEARCHER, trial_config_from


def _basic(user: str, password: str) -> dict[str, str]:
    return {"Authorization": "Basic " + base64.b64encode(f"{user}:{password}".encode()).decode()}


AUTH = _basic(*RESEARCHER)
PAGES = [
    "/researcher/",
    "/researcher/export.csv",
    "/researcher/preview/utt_0000/0",
    "/researcher/media/audio/1",
]


@pytest.mark.parametrize("url", PAGES)
def test_researcher_pages_refuse_without_the_credential(sqlite_app, url):
    client = sqlite_app.test_client()
    for headers in ({}, _basic("researcher", "wrong-password-123"), _basic("someone", RESEARCHER[1])):
        r = client.get(url, headers=headers)
        assert r.status_code == 401 and r.headers["WWW-Authenticate"].startswith("Basic")
    assert client.get(url, headers=AUTH).status_code == 200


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


def test_dashboard_counts_progress_per_list_and_exclusions(app):
    Walker(app).complete()
    Walker(app).complete(checks={"AC1": 1, "AC2": 6})  # fails one check: excluded
    Walker(app).start()  # in progress
    r = app.test_client().get("/researcher/", headers=AUTH | {"Accept": "application/json"})
    data = r.json
    assert data["n_completed"] == 2 and data["n_excluded"] == 1
    assert [row["completed"] + row["in_progress"] for row in data["lists"]] == [1, 1, 1, 0, 0, 0]
    states = sorted(p["state"] for p in data["participants"])
    assert states == ["active", "completed", "completed"]
    html = app.test_client().get("/researcher/", headers=AUTH).text
    assert "Progress per list" in html and "failed 1 attention check(s)" in html


def test_preview_shows_any_arrangement_with_conditions_and_stores_nothing(app):
    client = app.test_client()
    r = client.get("/researcher/preview/utt_0003/5", headers=AUTH)
    assert r.status_code == 200
    assert "left: mismatched | centre: predicted | right: original" in r.text
    config = trial_config_from(r.text)
    for url in [config["audio_url"], *config["motion_urls"]]:
        assert client.get(url, headers=AUTH).status_code == 200
    body = {"answers": {p: {q: 4 for q in ("Q1", "Q2", "Q3")} for p in ("left", "centre", "right")},
            "response_time_ms": 5}  # fmt: skip
    saved = client.post(config["submit_url"], json=body, headers=AUTH | {"X-CSRFToken": config["csrf_token"]})
    assert saved.status_code == 200 and saved.json["status"] == "preview_not_stored"
    events = {"events": [{"type": "play", "t_client_ms": 1.0, "audio_time_s": 0.0}]}
    assert client.post(config["events_url"], json=events, headers=AUTH).status_code == 204
    assert client.post(config["events_url"], json=events).status_code == 401
    assert client.get("/researcher/preview/utt_9999/0", headers=AUTH).status_code == 404
    assert client.get("/researcher/preview/utt_0003/6", headers=AUTH).status_code == 404


def test_export_download_is_the_csv(app):
    Walker(app).complete()
    r = app.test_client().get("/researcher/export.csv", headers=AUTH)
    assert r.status_code == 200 and r.mimetype == "text/csv"
    lines = r.text.strip().split("\n")
    assert lines[0].split(",")[:3] == ["participant_id", "list_id", "trial_index"]
    assert len(lines) == 1 + 135
