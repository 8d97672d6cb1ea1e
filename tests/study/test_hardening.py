"""The served study hardened: the researcher login throttled per address and per account (in one app, across
two apps sharing Redis, under gunicorn), health and readiness checks, init-db without DDL on a current schema
and refusing another version, and a start that hashes no stimulus file again (verify-stimuli does).
"""

from __future__ import annotations

import base64
import logging
import os
import re
import secrets
import shutil
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis
import requests
import time_machine
from sqlalchemy import event, text
from sqlalchemy.dialects import sqlite

import study.manifest
import study.startup
from bench.server import REPO, Launch, free_port, start_server
from study import create_app
from study.auth import DEFAULT_USERNAME
from study.db import init_db
from study.schema_version import SCHEMA_INFO, SCHEMA_VERSION, SchemaVersionError, schema_fingerprint
from study.testing import RESEARCHER, app_config, csrf_from, make_app

REDIS_URL = "redis://127.0.0.1:6379/0"
PASSWORD = RESEARCHER[1]
ADDRESS = "198.51.100.7"  # the test client's address unless a test gives another
# the schema's fingerprint per recorded version (SQLite's DDL): a change of study/models.py or the export view
# must come with a new SCHEMA_VERSION and its fingerprint here
FINGERPRINTS = {
    2: "c1545fdec6c3dedac0670c2b397e772f25b1210bedf1aa20ca4230b7aad992d3",
    3: "ba38b86080f11c358f7bc59befdeabc4b551aa94487baef86034356dafb35b7f",
}


@pytest.fixture
def redis_prefix() -> Iterator[str]:
    """A key prefix of this test's own in the Redis on 127.0.0.1:6379 (skips without one); deleted after."""
    client = redis.Redis.from_url(REDIS_URL, socket_connect_timeout=2)
    try:
        client.ping()
    except redis.RedisError as exc:
        pytest.skip(f"Redis at {REDIS_URL} is unreachable ({type(exc).__name__}: {exc})")
    prefix = f"study-test-{uuid.uuid4().hex[:12]}"
    yield prefix
    for key in client.scan_iter(match=f"*{prefix}*"):
        client.delete(key)
    client.close()


def _app(url: str, **extra):
    return create_app(app_config(url, **extra))


def _login(client, password: str, *, user: str = DEFAULT_USERNAME, address: str = ADDRESS, next_url=""):
    page = client.get("/researcher/login", environ_base={"REMOTE_ADDR": address})
    token = csrf_from(page.text)
    form = {"csrf_token": token, "username": user, "password": password, "next": next_url}
    return client.post("/researcher/login", data=form, environ_base={"REMOTE_ADDR": address})


def _retry_after(response) -> int:
    return int(response.headers["Retry-After"])


# ---------------------------------------------------------------- the login throttle


@pytest.mark.redis
def test_failed_logins_trip_the_address_limit_and_the_right_password_works_elsewhere_and_later(
    sqlite_app, redis_prefix, caplog
):
    app = _app(
        sqlite_app.config["DATABASE_URL"], RATELIMIT_STORAGE_URI=REDIS_URL, RATELIMIT_KEY_PREFIX=redis_prefix
    )
    client = app.test_client()
    with time_machine.travel(time.time(), tick=False) as clock, caplog.at_level(logging.WARNING):
        for i in range(5):  # the default: 5 per minute per address
            r = _login(client, f"guess-number-{i}")
            assert r.status_code == 401 and "Wrong user name or password" in r.text
        refused = _login(client, "guess-number-5")
        assert refused.status_code == 429, refused.text
        assert 0 < _retry_after(refused) <= 60
        assert "Too many failed researcher logins from this address" in refused.text
        # the right password from the same address waits like any other attempt
        assert _login(client, PASSWORD).status_code == 429
        # another address is not held up, and its success counts nothing
        other = app.test_client()
        ok = _login(other, PASSWORD, address="203.0.113.9", next_url="/researcher/")
        assert ok.status_code == 303 and ok.headers["Location"] == "/researcher/"
        assert other.get("/researcher/", headers={"Accept": "text/html"}).status_code == 200
        clock.shift(61)  # the window has passed
        assert _login(client, PASSWORD).status_code == 303
    failures = [r.getMessage() for r in caplog.records if "researcher login failed" in r.getMessage()]
    assert len(failures) == 5  # one line per checked failure; the refused attempts were never checked
    assert all("198.51.100.7" in m and "'researcher'" in m for m in failures)
    assert not any("guess-number" in r.getMessage() for r in caplog.records)  # never the password


@pytest.mark.redis
def test_the_account_limit_holds_across_addresses_and_counts_basic_failures_too(sqlite_app, redis_prefix):
    app = _app(
        sqlite_app.config["DATABASE_URL"],
        RATELIMIT_STORAGE_URI=REDIS_URL,
        RATELIMIT_KEY_PREFIX=redis_prefix,
        LOGIN_LIMIT_PER_ADDRESS="3 per minute",
        LOGIN_LIMIT_PER_ACCOUNT="4 per hour",
    )
    client = app.test_client()
    for i in range(2):  # two by form, two by HTTP Basic, each from its own address
        assert _login(client, "wrong-password", address=f"192.0.2.{i}").status_code == 401
    for i in range(2, 4):
        address = {"REMOTE_ADDR": f"192.0.2.{i}"}
        r = client.get("/researcher/", headers=_basic(DEFAULT_USERNAME, "wrong"), environ_base=address)
        assert r.status_code == 401 and r.headers["WWW-Authenticate"].startswith("Basic")
    fresh_address = {"REMOTE_ADDR": "192.0.2.200"}
    r = client.get("/researcher/", headers=_basic(DEFAULT_USERNAME, PASSWORD), environ_base=fresh_address)
    assert r.status_code == 429 and "for this account" in r.text
    assert 60 < _retry_after(r) <= 3600
    assert _login(client, PASSWORD, address="192.0.2.201").status_code == 429
    # another account from the same fresh address is still checked (and fails as a wrong password)
    assert _login(client, "x", user="someone-else", address="192.0.2.201").status_code == 401


def _basic(user: str, password: str) -> dict[str, str]:
    return {"Authorization": "Basic " + base64.b64encode(f"{user}:{password}".encode()).decode()}


@pytest.mark.redis
def test_two_app_instances_sharing_redis_share_the_count_and_memory_storage_would_not(
    sqlite_app, redis_prefix
):
    url = sqlite_app.config["DATABASE_URL"]
    shared = [_app(url, RATELIMIT_STORAGE_URI=REDIS_URL, RATELIMIT_KEY_PREFIX=redis_prefix) for _ in range(2)]
    clients = [a.test_client() for a in shared]
    for i in range(5):  # alternating between the two "workers"
        assert _login(clients[i % 2], "wrong-password").status_code == 401
    assert _login(clients[0], PASSWORD).status_code == 429
    assert _login(clients[1], PASSWORD).status_code == 429
    # the same with each app counting in its own memory: the second still lets the password through
    alone = [_app(url, RATELIMIT_STORAGE_URI="memory://") for _ in range(2)]
    for _ in range(5):
        assert _login(alone[0].test_client(), "wrong-password").status_code == 401
    assert _login(alone[0].test_client(), PASSWORD).status_code == 429
    assert _login(alone[1].test_client(), PASSWORD).status_code == 303


def test_an_unreachable_throttle_storage_refuses_the_login_not_the_participants_or_a_session(sqlite_app):
    closed = f"redis://127.0.0.1:{free_port()}/0"
    app = _app(sqlite_app.config["DATABASE_URL"], RATELIMIT_STORAGE_URI=closed)
    client = app.test_client()
    r = _login(client, PASSWORD)
    assert r.status_code == 503 and "throttle storage" in r.text and "Traceback" not in r.text
    r = client.get("/researcher/", headers=_basic(DEFAULT_USERNAME, PASSWORD))
    assert r.status_code == 503
    assert client.get("/").status_code == 200  # participants never touch the storage


def test_memory_storage_under_several_processes_turns_the_login_off_with_the_reason(sqlite_app):
    app = _app(sqlite_app.config["DATABASE_URL"], SERVER_PROCESSES="3")
    client = app.test_client()
    page = client.get("/researcher/login")
    assert page.status_code == 503 and "STUDY_RATELIMIT_STORAGE_URI" in page.text
    assert _login(client, PASSWORD).status_code == 503
    r = client.get("/researcher/", headers=_basic(DEFAULT_USERNAME, PASSWORD))
    assert r.status_code == 503 and "3 processes" in r.text
    single = _app(sqlite_app.config["DATABASE_URL"], SERVER_PROCESSES="1")
    assert _login(single.test_client(), PASSWORD).status_code == 303


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("LOGIN_LIMIT_PER_ADDRESS", "lots", "STUDY_LOGIN_LIMIT_PER_ADDRESS='lots': expected a limit"),
        ("PROXY_HOPS", "-1", "STUDY_PROXY_HOPS='-1': expected a whole number"),
    ],
)
def test_throttle_settings_are_checked_when_the_app_starts(sqlite_app, key, value, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        _app(sqlite_app.config["DATABASE_URL"], **{key: value})


def test_behind_a_proxy_the_limit_counts_the_forwarded_client_address(sqlite_app):
    app = _app(sqlite_app.config["DATABASE_URL"], PROXY_HOPS="1", LOGIN_LIMIT_PER_ADDRESS="2 per minute")
    client = app.test_client()
    nginx = {"REMOTE_ADDR": "127.0.0.1"}
    for forwarded in ("198.51.100.1", "198.51.100.1"):
        page = client.get("/researcher/login")
        form = {"csrf_token": csrf_from(page.text), "username": DEFAULT_USERNAME, "password": "wrong"}
        r = client.post(
            "/researcher/login", data=form, environ_base=nginx, headers={"X-Forwarded-For": forwarded}
        )
        assert r.status_code == 401
    blocked = client.post(
        "/researcher/login", data=form, environ_base=nginx, headers={"X-Forwarded-For": "198.51.100.1"}
    )
    assert blocked.status_code == 429
    other = client.post(
        "/researcher/login", data=form | {"password": PASSWORD}, environ_base=nginx,
        headers={"X-Forwarded-For": "198.51.100.2"},
    )  # fmt: skip
    assert other.status_code == 303


@pytest.mark.redis
def test_under_gunicorn_two_workers_share_the_redis_count_and_memory_storage_turns_the_login_off(
    tmp_path, stimuli_dir, redis_prefix
):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    make_app(url, stimuli_dir).extensions["study_db"].engine.dispose()
    base = {"database_url": url, "stimuli_dir": stimuli_dir, "workdir": tmp_path, "workers": 2, "threads": 1}
    password = secrets.token_urlsafe(16)
    env = (("STUDY_RESEARCHER_PASSWORD", password), ("STUDY_RATELIMIT_KEY_PREFIX", redis_prefix))
    key = secrets.token_hex(32)
    server = start_server(Launch(secret_key=key, through_serve_sh=False, extra_env=env, **base))
    try:
        page = requests.get(server.url + "/researcher/login", timeout=10)
        assert page.status_code == 503 and "2 processes" in page.text
    finally:
        server.stop()
    env += (("STUDY_RATELIMIT_STORAGE_URI", REDIS_URL),)
    server = start_server(Launch(secret_key=key, through_serve_sh=False, extra_env=env, **base))
    try:
        statuses = []
        for i in range(7):  # a fresh connection each: gunicorn hands them to either worker
            session = requests.Session()
            page = session.get(server.url + "/researcher/login", timeout=10)
            form = {"csrf_token": csrf_from(page.text), "username": DEFAULT_USERNAME, "password": f"g{i}"}
            statuses.append(session.post(server.url + "/researcher/login", data=form, timeout=10).status_code)
            session.close()
        assert statuses == [401] * 5 + [429] * 2, statuses
    finally:
        server.stop()


# ---------------------------------------------------------------- health and readiness


def test_healthz_and_readyz_answer_and_reveal_nothing_of_the_study(app):
    client = app.test_client()
    health = client.get("/healthz")
    ready = client.get("/readyz")
    assert health.status_code == 200 and health.json == {"status": "ok"}
    assert ready.status_code == 200 and ready.json == {"status": "ready", "database": "ok", "study": "loaded"}
    for r in (health, ready):
        assert "fixture" not in r.text and "Set-Cookie" not in r.headers
        assert r.headers["Cache-Control"] == "no-store"


def test_readyz_says_when_no_study_is_loaded(tmp_path):
    app = _app(f"sqlite:///{tmp_path / 'empty.db'}")
    with app.app_context():
        init_db()
    r = app.test_client().get("/readyz")
    assert r.status_code == 503
    assert r.json == {"status": "unavailable", "database": "ok", "study": "not loaded"}
    assert app.test_client().get("/healthz").status_code == 200


@pytest.mark.parametrize(
    "url",
    [
        pytest.param("postgresql+psycopg://postgres@127.0.0.1:{port}/study", id="postgres-refused"),
        pytest.param("sqlite:///{tmp}/no-such-folder/study.db", id="sqlite-unopenable"),
    ],
)
def test_readyz_reports_a_database_that_refuses_connections_and_healthz_stays_up(url, tmp_path):
    app = _app(url.format(port=free_port(), tmp=tmp_path))
    client = app.test_client()
    r = client.get("/readyz")
    assert r.status_code == 503 and r.json == {"status": "unavailable", "database": "unreachable"}
    assert "127.0.0.1" not in r.text and "Traceback" not in r.text
    assert client.get("/healthz").status_code == 200


# ---------------------------------------------------------------- init-db and the schema version


def _ddl_statements(app) -> list[str]:
    seen: list[str] = []

    def record(_conn, _cursor, statement, *_args) -> None:
        if re.match(r"\s*(CREATE|DROP|ALTER)\b", statement, re.I):
            seen.append(statement.split("\n", 1)[0])

    event.listen(app.extensions["study_db"].engine, "before_cursor_execute", record)
    return seen


def test_init_db_on_a_current_database_runs_no_ddl_and_keeps_everything(app):
    seen = _ddl_statements(app)
    runner = app.test_cli_runner()
    result = runner.invoke(args=["init-db"])
    assert result.exit_code == 0 and "is up to date (schema version 3): nothing changed" in result.output
    assert seen == []
    assert app.test_client().get("/readyz").status_code == 200


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ("DELETE FROM schema_info", "no schema_info table|schema version 1"),
        ("UPDATE schema_info SET version = 1", "has schema version 1; this code needs schema version 3"),
        ("UPDATE schema_info SET version = 2", "has schema version 2; this code needs schema version 3"),
        ("UPDATE schema_info SET version = 9", "schema version 9, made by a newer version"),
        ("UPDATE schema_info SET fingerprint = 'f00'", "changed without a new SCHEMA_VERSION"),
    ],
)
def test_init_db_refuses_a_database_of_another_version_and_changes_nothing(app, change, expected):
    engine = app.extensions["study_db"].engine
    with engine.begin() as conn:
        recorded = conn.execute(SCHEMA_INFO.select()).one()._asdict()
        if change.startswith("DELETE"):
            conn.execute(text("DROP TABLE schema_info"))  # as made before versions were recorded
        else:
            conn.execute(text(change))
    try:
        _refused_unchanged(app, expected)
    finally:  # the PostgreSQL database is the session's: give it back its record
        with engine.begin() as conn:
            SCHEMA_INFO.create(conn, checkfirst=True)
            conn.execute(SCHEMA_INFO.delete())
            conn.execute(SCHEMA_INFO.insert().values(**recorded))


def _refused_unchanged(app, expected: str) -> None:
    seen = _ddl_statements(app)
    result = app.test_cli_runner().invoke(args=["init-db"])
    assert result.exit_code == 1, result.output
    assert result.output.startswith("Error: ") and "Traceback" not in result.output
    assert re.search(expected, result.output), result.output
    assert "export -o ratings.csv" in result.output or "newer code" in result.output
    assert seen == []
    assert app.test_client().get("/readyz").status_code == 200  # the study is still there
    with app.app_context(), pytest.raises(SchemaVersionError):
        init_db()


def test_the_schema_fingerprint_is_pinned_to_its_version():
    fingerprint = schema_fingerprint(sqlite.dialect())
    assert FINGERPRINTS.get(SCHEMA_VERSION) == fingerprint, (
        f"the study's tables or export view changed (fingerprint {fingerprint}): give them a new "
        f"SCHEMA_VERSION in study/schema_version.py (was {SCHEMA_VERSION}) and record the fingerprint here"
    )


# ---------------------------------------------------------------- a cheap start, an explicit verification


def _hash_calls(monkeypatch) -> list[Path]:
    calls: list[Path] = []
    real = study.startup.sha256_file

    def counting(path):
        calls.append(Path(path))
        return real(path)

    monkeypatch.setattr(study.startup, "sha256_file", counting)
    monkeypatch.setattr(study.manifest, "sha256_file", counting)
    return calls


def test_prepare_loads_once_then_hashes_only_the_manifest(tmp_path, stimuli_dir, monkeypatch):
    app = _app(f"sqlite:///{tmp_path / 'study.db'}")
    runner = app.test_cli_runner()
    calls = _hash_calls(monkeypatch)
    first = runner.invoke(args=["prepare", "--stimuli", str(stimuli_dir)])
    assert first.exit_code == 0, first.output
    assert "created the study database" in first.output and "loaded study 'fixture'" in first.output
    assert len(calls) > 45  # every file of the folder
    calls.clear()
    again = runner.invoke(args=["prepare", "--stimuli", str(stimuli_dir)])
    assert again.exit_code == 0, again.output
    assert "is up to date" in again.output and "files were verified when it was loaded" in again.output
    assert calls == [stimuli_dir.resolve() / "manifest.json"]


def test_verify_stimuli_names_a_changed_or_missing_file(tmp_path, stimuli_dir):
    folder = tmp_path / "stimuli"
    shutil.copytree(stimuli_dir, folder)
    app = make_app(f"sqlite:///{tmp_path / 'study.db'}", folder)
    runner = app.test_cli_runner()
    ok = runner.invoke(args=["verify-stimuli"])
    assert ok.exit_code == 0 and "every sha256 as loaded" in ok.output, ok.output
    changed = folder / "motion" / "utt_0002" / "predicted.bvh"
    changed.write_text(changed.read_text() + "\n")
    (folder / "audio" / "utt_0004.wav").unlink()
    # the spoken checks are verified too: a clip changed, a digit gone
    clip = folder / "checks" / "en" / "answer-6.wav"
    clip.write_bytes(clip.read_bytes() + b"\0\0")
    (folder / "checks" / "ja" / "digit-3.wav").unlink()
    # checks.json touched, its content the same: a hash check, not a date check, finds nothing there
    checks = folder / "checks.json"
    os.utime(checks, (checks.stat().st_atime + 3600, checks.stat().st_mtime + 3600))
    bad = runner.invoke(args=["verify-stimuli"])
    assert bad.exit_code == 1, bad.output
    lines = bad.output.strip().splitlines()
    assert lines[0].startswith("Error: study 'fixture'") and "4 problem(s)" in lines[0], lines
    problems = lines[1:]
    assert len(problems) == 4, problems
    assert sum(str(changed) in line and "loaded with" in line for line in problems) == 1
    assert sum("utt_0004.wav: missing" in line for line in problems) == 1
    assert sum(str(clip) in line and "loaded with" in line for line in problems) == 1
    assert sum(f"{folder / 'checks' / 'ja' / 'digit-3.wav'}: missing" in line for line in problems) == 1
    assert not any("checks.json" in line for line in problems)
    # and checks.json's content changed: a fifth problem, named
    checks.write_text(checks.read_text() + "\n")
    worse = runner.invoke(args=["verify-stimuli"]).output.strip().splitlines()
    assert "5 problem(s)" in worse[0] and len(worse) == 6, worse
    assert sum(str(checks) in line and "loaded with" in line for line in worse[1:]) == 1


def test_a_restart_through_serve_sh_serves_without_rehashing_and_stops_on_a_bad_schema(tmp_path, stimuli_dir):
    folder = tmp_path / "stimuli"
    shutil.copytree(stimuli_dir, folder)
    url = f"sqlite:///{tmp_path / 'study.db'}"
    launch = Launch(
        database_url=url, stimuli_dir=folder, workdir=tmp_path, secret_key=secrets.token_hex(32), workers=2
    )
    server = start_server(launch)  # the first start creates the tables and loads (and hashes) the folder
    server.kill()
    # a file gone: a start that re-hashed the folder would stop here; this one serves, verify-stimuli tells
    (folder / "motion" / "utt_0001" / "original.bvh").unlink()
    server = start_server(server.launch)
    try:
        assert requests.get(server.url + "/readyz", timeout=10).status_code == 200
    finally:
        server.stop()
    app = _app(url)
    result = app.test_cli_runner().invoke(args=["verify-stimuli"])
    assert result.exit_code == 1 and "original.bvh: missing" in result.output
    # a database the code cannot use stops the start with the reason, before anything is served
    with app.extensions["study_db"].engine.begin() as conn:
        conn.execute(text("UPDATE schema_info SET version = 1"))
    app.extensions["study_db"].engine.dispose()
    env = {"STUDY_DATABASE_URL": url, "STUDY_SECRET_KEY": "k" * 64, "PORT": str(free_port())}
    env |= {"PY": sys.executable, "PATH": "/usr/bin:/bin", "STUDY_WORKERS": "1"}
    run = subprocess.run(
        ["bash", str(REPO / "scripts" / "serve.sh")],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 1, run.stdout + run.stderr
    assert "serve: Error:" in run.stderr
    assert "has schema version 1; this code needs schema version 3" in run.stderr


def test_load_stimuli_still_refuses_another_manifest_under_the_same_study_id(tmp_path, stimuli_dir):
    """prepare's shortcut is only for the very manifest that is active; any other goes to load_stimuli."""
    folder = tmp_path / "stimuli"
    shutil.copytree(stimuli_dir, folder)
    app = make_app(f"sqlite:///{tmp_path / 'study.db'}", folder)
    manifest = folder / "manifest.json"
    manifest.write_text(manifest.read_text() + "\n")  # the same JSON, another sha256
    result = app.test_cli_runner().invoke(args=["prepare", "--stimuli", str(folder)])
    assert result.exit_code == 1 and "already loaded from a different manifest" in result.output
