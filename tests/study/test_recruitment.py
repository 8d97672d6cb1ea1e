"""Prolific end to end (study/recruitment.py, study/outcomes.py), on SQLite and PostgreSQL: the recruitment
file and the decision files hold exactly each participant's ids and outcome, the dashboard lists them, the
codes come from the deployment's configuration, and an excluded or screened-out participant never receives the
completion code or redirect on any page, redirect or JSON they can reach.
"""

from __future__ import annotations

import base64
import csv
import io
import json
from datetime import timedelta

import pytest
from sqlalchemy import update
from studyflow import DEFINITION, Walker

from contracts import RECRUITMENT_COLUMNS, RECRUITMENT_SCHEMA_FILE, row_problems
from study import create_app
from study.db import write_transaction
from study.models import Participant, utcnow
from study.testing import COMPLETION_CODE, RESEARCHER, SCREENED_OUT_CODE, app_config

AUTH = {"Authorization": "Basic " + base64.b64encode(":".join(RESEARCHER).encode()).decode()}
COMPLETION_URL = "https://app.prolific.com/submissions/complete?cc={code}"
SCREENED_OUT_URL = "https://app.prolific.com/submissions/complete?cc=SCREENED-{code}"


def _ids(name: str) -> dict[str, str]:
    return {"PROLIFIC_PID": f"pid-{name}", "STUDY_ID": "study-1", "SESSION_ID": f"sub-{name}"}


def _fail_sound_check(w: Walker) -> None:
    w.start()
    for _ in range(3):
        number = w.participant().sound_check_number
        w.client.post("/p/instructions", data=w.sound_form(str((int(number) - 99) % 900 + 100)))


@pytest.fixture
def people(app) -> dict[str, Walker]:
    """Six participants, one of each outcome (and one who came without recruitment ids)."""
    walkers = {
        name: Walker(app, **_ids(name)) for name in ("done", "excluded", "sound", "expired", "running")
    }
    walkers["direct"] = Walker(app)
    walkers["done"].complete()
    walkers["excluded"].complete(checks={"AC1": 7})
    _fail_sound_check(walkers["sound"])
    walkers["expired"].start()
    with app.app_context(), write_transaction() as s:
        s.execute(
            update(Participant)
            .where(Participant.recruitment_id == "pid-expired")
            .values(reserved_until=utcnow() - timedelta(minutes=1))
        )
    walkers["running"].start()
    walkers["direct"].complete()
    return walkers


def _csv(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def test_the_recruitment_file_and_prolific_files(app, people, tmp_path):
    out = tmp_path / "recruitment.csv"
    result = app.test_cli_runner().invoke(args=["export-recruitment", "-o", str(out)])
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert text.splitlines()[0] == ",".join(RECRUITMENT_COLUMNS)
    rows = {r["participant_id"]: r for r in _csv(text)}
    by_name = {name: rows[w.public_id()] for name, w in people.items()}
    checks_failed = "failed 1 attention check(s), more than 0 allowed"
    ran_out = "did not finish within the 60-minute reservation"
    expected = {
        "done": ("pid-done", "sub-done", "completed", "", "15"),
        "excluded": ("pid-excluded", "sub-excluded", "excluded", checks_failed, "5"),
        "sound": ("pid-sound", "sub-sound", "screened_out", "failed the sound check 3 time(s)", "0"),
        "expired": ("pid-expired", "sub-expired", "expired", ran_out, "0"),
        "running": ("pid-running", "sub-running", "in_progress", "", "0"),
        "direct": ("", "", "completed", "", "15"),
    }  # fmt: skip
    for name, (pid, session, status, reason, done) in expected.items():
        row = by_name[name]
        got = (row["PROLIFIC_PID"], row["SESSION_ID"], row["status"], row["reason"], row["trials_done"])
        assert got == (pid, session, status, reason, done), name
        assert row["STUDY_ID"] == ("study-1" if pid else "")
        assert bool(row["finished_at"]) == (status in ("completed", "excluded", "screened_out")), name
        typed = {k: (int(v) if k == "trials_done" else (v or None)) for k, v in row.items()}
        assert row_problems(typed, RECRUITMENT_SCHEMA_FILE, source=f"{out}:{name}") == []
    assert list(rows) == [w.public_id() for w in people.values()]  # in order of start
    # the decision files: who is approved, who got the screened-out code (the direct visitor has no ids)
    assert (tmp_path / "recruitment.approve.txt").read_text() == "pid-done\n"
    assert (tmp_path / "recruitment.screened_out.txt").read_text() == "pid-excluded\npid-sound\n"
    assert json.loads((tmp_path / "recruitment.approve.json").read_text()) == {"submission_ids": ["sub-done"]}
    # the researcher page's downloads say the same
    client = app.test_client()
    assert _csv(client.get("/researcher/recruitment.csv", headers=AUTH).text) == list(rows.values())
    assert client.get("/researcher/prolific/approve.txt", headers=AUTH).text == "pid-done\n"
    assert (
        client.get("/researcher/prolific/screened_out.txt", headers=AUTH).text == "pid-excluded\npid-sound\n"
    )
    assert client.get("/researcher/prolific/approve.json", headers=AUTH).json == {
        "submission_ids": ["sub-done"]
    }
    assert client.get("/researcher/prolific/reject.txt", headers=AUTH).status_code == 404


def test_the_ratings_export_holds_no_recruitment_id(app, people, tmp_path):
    out = tmp_path / "ratings.csv"
    assert app.test_cli_runner().invoke(args=["export", "-o", str(out)]).exit_code == 0
    for path in (out, tmp_path / "ratings.trials.csv", tmp_path / "ratings.dictionary.md"):
        text = path.read_text()
        assert "pid-" not in text and "sub-" not in text and "study-1" not in text, path


def test_the_dashboard_lists_every_participant_with_ids_and_outcome(app, people):
    data = app.test_client().get("/researcher/", headers=AUTH | {"Accept": "application/json"}).json
    by_id = {p["participant_id"]: p for p in data["participants"]}
    assert by_id[people["excluded"].public_id()]["status"] == "excluded"
    assert by_id[people["excluded"].public_id()]["reason"].startswith("failed 1 attention check")
    assert by_id[people["sound"].public_id()]["PROLIFIC_PID"] == "pid-sound"
    assert (data["n_completed"], data["n_excluded"], data["n_screened_out"]) == (2, 1, 1)
    assert sum(row["expired"] for row in data["lists"]) == 1
    assert sum(row["in_progress"] for row in data["lists"]) == 1
    html = app.test_client().get("/researcher/", headers=AUTH).text
    shown = ("pid-running", "sub-expired", "screened_out", "did not finish within the 60-minute reservation")
    for text in (*shown, "/researcher/recruitment.csv", "/researcher/prolific/approve.txt"):
        assert text in html, text


def _recorded(w: Walker) -> list[bytes]:
    """Every response body and redirect target the walker's browser receives from now on."""
    seen: list[bytes] = []
    real = w.client.open

    def open_and_record(*args, **kwargs):
        r = real(*args, **kwargs)
        seen.append(r.get_data() + r.headers.get("Location", "").encode())
        return r

    w.client.open = open_and_record
    return seen


def _every_page(w: Walker) -> None:
    """Every page, file and form a participant can reach, after the fact."""
    for url in ("/", "/p/", "/p/instructions", "/p/end", "/p/sound-check.wav", "/p/check/AC1"):
        w.client.get(url)
    w.client.get("/", query_string=w.params)
    headers = {"X-CSRFToken": w.token()}
    for index in range(DEFINITION.n_pages):
        w.client.get(f"/p/trial/{index}")
        w.client.post(f"/p/trial/{index}", json={"answers": {}, "response_time_ms": 1000}, headers=headers)
    w.client.post("/p/check/AC1", data={"csrf_token": w.token(), "answer": "2"})
    w.client.post("/p/instructions", data={"csrf_token": w.token(), "attempt": "0", "number": "123"})


@pytest.mark.parametrize("how", ["attention check", "sound check", "in-trial check"])
def test_an_excluded_participant_never_receives_the_completion_code(app, how):
    app.config.update(COMPLETION_URL=COMPLETION_URL, SCREENED_OUT_URL=SCREENED_OUT_URL)
    w = Walker(app, **_ids("x"))
    seen = _recorded(w)
    if how == "attention check":
        assert w.complete(checks={"AC1": 6}) == "/p/end"
    elif how == "sound check":
        _fail_sound_check(w)
    else:
        assert w.complete(checks={"TC1": 2}) == "/p/end"
    assert w.participant().excluded and w.participant().status == "screened_out"
    _every_page(w)
    everything = b"\n".join(seen)
    assert COMPLETION_CODE.encode() not in everything
    assert b"app.prolific.com/submissions/complete?cc=TEST-COMPLETE" not in everything
    end = w.client.get("/p/end").text
    assert SCREENED_OUT_CODE in end and f"cc=SCREENED-{SCREENED_OUT_CODE}" in end


def test_a_completed_participant_gets_the_completion_code_and_redirect(app):
    app.config.update(COMPLETION_URL=COMPLETION_URL, SCREENED_OUT_URL=SCREENED_OUT_URL)
    w = Walker(app, **_ids("ok"))
    seen = _recorded(w)
    w.start()
    # nothing before the end page holds the code
    w.pass_sound_check()
    assert COMPLETION_CODE.encode() not in b"".join(seen)
    w.complete()
    end = w.client.get("/p/end").text
    assert f'id="completion-code">{COMPLETION_CODE}<' in end and SCREENED_OUT_CODE not in end
    assert f'data-href="https://app.prolific.com/submissions/complete?cc={COMPLETION_CODE}"' in end


def test_the_codes_come_from_the_environment_and_are_checked(tmp_path, monkeypatch):
    url = f"sqlite:///{tmp_path / 'c.db'}"
    monkeypatch.setenv("STUDY_COMPLETION_CODE", "ENV-CODE-1")
    monkeypatch.setenv("STUDY_SCREENED_OUT_URL", "https://app.prolific.com/submissions/complete?cc=X")
    app = create_app({"TESTING": True, "DATABASE_URL": url})
    assert app.config["COMPLETION_CODE"] == "ENV-CODE-1" and app.config["SCREENED_OUT_URL"].endswith("cc=X")
    app.extensions["study_db"].engine.dispose()
    monkeypatch.setenv("STUDY_COMPLETION_URL", "http://example.org/done")
    with pytest.raises(
        ValueError, match=r"STUDY_COMPLETION_URL: must be an https:// URL, got 'http://example"
    ):
        create_app({"TESTING": True, "DATABASE_URL": url})
    monkeypatch.delenv("STUDY_COMPLETION_URL")
    with pytest.raises(ValueError, match="STUDY_SCREENED_OUT_CODE: must differ from STUDY_COMPLETION_CODE"):
        create_app(app_config(url, COMPLETION_CODE="SAME", SCREENED_OUT_CODE="SAME"))
    with pytest.raises(ValueError, match="CLOCK: an injected clock is for tests only"):
        create_app({"DATABASE_URL": url, "SECRET_KEY": "k", "CLOCK": utcnow})


def test_forget_recruitment_ids_keeps_those_still_taking_part(app, people):
    runner = app.test_cli_runner()
    result = runner.invoke(args=["forget-recruitment-ids", "--yes"])
    assert result.exit_code == 0 and "deleted the recruitment ids of 4 participant(s)" in result.output
    rows = _csv(app.test_client().get("/researcher/recruitment.csv", headers=AUTH).text)
    assert [r["PROLIFIC_PID"] for r in rows if r["PROLIFIC_PID"]] == ["pid-running"]
    assert all(not r["SESSION_ID"] and not r["STUDY_ID"] for r in rows if r["status"] != "in_progress")
