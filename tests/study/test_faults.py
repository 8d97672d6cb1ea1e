"""Faults of the study server, on SQLite and PostgreSQL: gunicorn killed with SIGKILL mid-study and started
again (every confirmed answer kept, each participant resumes at its first unanswered trial); the database
unreachable, locked, read-only or full (503 with a clear message, nothing half-written, the retry then
saves); /readyz 503 while PostgreSQL is cut off. The server's lifecycle and the simulated participants are
the load bench's (bench/server.py, bench/load_participant.py).
"""

from __future__ import annotations

import concurrent.futures
import html
import resource
import socket
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pg_server import HOST, PORT, skip_unless_reachable
from sqlalchemy import create_engine, event, make_url, select
from studyflow import Walker, answers, row_counts

import study.db
from bench.load_check import verify
from bench.load_config import LoadConfig
from bench.load_hearing import Hearing
from bench.load_participant import Recorder, SimParticipant
from bench.server import Launch, database, free_port, start_server
from study import create_app
from study.db import init_db, make_engine
from study.definition import load_definition
from study.i18n import MESSAGES
from study.manifest import load_stimuli
from study.models import Participant, Rating, Trial
from study.testing import PG_ADMIN_URL, app_config

POSTGRES = pytest.mark.postgres
# a deadline for what takes seconds on an idle machine: only a hang reaches it
PROGRESS_TIMEOUT_S = 240.0


@contextmanager
def fresh_database(kind: str, tmp_path: Path) -> Iterator[str]:
    if kind == "postgres":
        skip_unless_reachable()
    with database(kind, tmp_path) as url:
        yield url


# ---------------------------------------------------------------- SIGKILL mid-study


def stored_answers(url: str) -> dict[tuple[str, int, str, str], int]:
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            rows = conn.execute(
                select(
                    Participant.recruitment_id,
                    Trial.trial_index,
                    Rating.position,
                    Rating.question,
                    Rating.rating,
                )
                .join(Trial, Rating.trial_pk == Trial.id)
                .join(Participant, Trial.participant_pk == Participant.id)
            ).all()
    finally:
        engine.dispose()
    return {(r[0], r[1], r[2], r[3]): r[4] for r in rows}


def confirmed_answers(outcomes) -> dict[tuple[str, int, str, str], int]:
    return {
        (o.pid, t_index, p, q): v
        for o in outcomes
        for t_index, group in dict(o.confirmed).items()
        for p, qs in group.items()
        for q, v in qs.items()
    }


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=POSTGRES)])
def test_sigkill_mid_study_keeps_every_confirmed_answer_and_resumes(kind, tmp_path, stimuli_dir):
    definition, _ = load_definition()
    hearing = Hearing.of_folder(stimuli_dir, definition)
    # every page is heard for its clip's real length (2-3 s, the server's clock): no replays, to stay short
    config = LoadConfig(
        participants=3,
        think_scale=0.01,
        replay_p=0.0,
        abandon_fraction=0.0,
        second_tab_p=0.0,
        max_retries=16,
        max_duration_s=300,
    )
    with fresh_database(kind, tmp_path) as url:
        app = _app(url, stimuli_dir)  # init-db and load-stimuli here: gunicorn alone starts faster
        app.extensions["study_db"].engine.dispose()
        server = start_server(
            Launch(
                database_url=url,
                stimuli_dir=stimuli_dir,
                workdir=tmp_path,
                secret_key="the-same-key-across-restarts-" + "0" * 32,
                workers=2,
                threads=2,
                through_serve_sh=False,
                extra_env=(("STUDY_COMPLETION_CODE", config.completion_code),),
            )
        )
        base = server.url
        recorder = Recorder()
        deadline = time.monotonic() + config.max_duration_s
        # one participant walked by hand to trial 3, to check where it resumes after the crash
        walker = SimParticipant(999, base, config, definition, hearing, recorder, deadline)
        assert walker.enter() == "/p/"
        assert (
            walker.follow(walker.request("GET", "/p/", expect=(302,)).headers["Location"])
            == "/p/instructions"
        )
        loc = walker.sound_check()
        for index in range(3):
            assert loc == f"/p/trial/{index}", loc
            loc = walker.trial(index)
        sims = [SimParticipant(i, base, config, definition, hearing, recorder, deadline) for i in range(3)]
        pool = concurrent.futures.ThreadPoolExecutor(max_workers=len(sims))
        try:
            futures = [pool.submit(s.run, 0.1 * i) for i, s in enumerate(sims)]
            # the three walked by hand plus six of the simulated participants' trials, then the crash
            assert recorder.wait_confirmed(3 + 6, PROGRESS_TIMEOUT_S), [
                f.result() for f in futures if f.done()
            ]
            server.kill()  # master and workers at once, requests in flight
            killed_at = {s.outcome.pid: dict(s.outcome.confirmed) for s in sims}
            before_restart = confirmed_answers([walker.outcome, *[s.outcome for s in sims]])
            stored = stored_answers(url)
            lost = [k for k, v in before_restart.items() if stored.get(k) != v]
            assert not lost, f"confirmed answers missing after SIGKILL: {lost[:5]}"

            server = server.restart()  # the same port: the participants' retries reach it
            resumed = walker.request("GET", "/p/", expect=(302,)).headers["Location"]
            assert walker.follow(resumed) == "/p/trial/3"
            outcomes = [f.result(timeout=config.max_duration_s) for f in futures]
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
        server.stop()
        engine = make_engine(url)
        try:
            verification = verify(engine, [walker.outcome, *outcomes], definition)
        finally:
            engine.dispose()
    assert [o.state for o in outcomes] == ["completed"] * len(sims), [o.detail for o in outcomes]
    assert sum(o.retries for o in outcomes) > 0, "the kill did not interrupt anyone"
    for o in outcomes:
        # after the restart each one went on from its first unanswered page: nothing skipped, nothing redone
        # (the rating trials 0..n_trials-1 and the in-trial checks' pages after them)
        assert sorted(o.confirmed) == list(range(definition.n_pages))
        assert all(o.confirmed[i] == answers_ for i, answers_ in killed_at[o.pid].items())
    assert verification["passed"], verification
    assert verification["lost"] == 0 and verification["duplicated"] == 0


# ---------------------------------------------------------------- storage outages


class TcpProxy:
    """127.0.0.1:<port> forwarded to PostgreSQL; `down()` closes the listener and every open connection."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.port = free_port()
        self.sockets: list[socket.socket] = []
        self.lock = threading.Lock()
        self.listener: socket.socket | None = None

    def up(self) -> None:
        listener = socket.socket()
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self.port))
        listener.listen(64)
        self.listener = listener
        threading.Thread(target=self._accept, args=(listener,), daemon=True).start()

    def down(self) -> None:
        with self.lock:
            if self.listener is not None:
                # shutdown wakes the thread blocked in accept(); close alone would let it take one more
                self.listener.shutdown(socket.SHUT_RDWR)
                self.listener.close()
                self.listener = None
            for s in self.sockets:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                s.close()
            self.sockets.clear()

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                client, _ = listener.accept()
            except OSError:
                return
            upstream = socket.create_connection(self.target)
            with self.lock:
                self.sockets += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass


def _app(url: str, stimuli_dir: Path):
    app = create_app(app_config(url))
    with app.app_context():
        init_db()
        load_stimuli(stimuli_dir / "manifest.json")
    return app


@contextmanager
def _postgres_app(tmp_path, stimuli_dir, *, via_proxy: bool):
    with fresh_database("postgres", tmp_path) as url:
        proxy = None
        if via_proxy:
            proxy = TcpProxy((HOST, PORT))
            proxy.up()
            parsed = make_url(url)
            url = parsed.set(port=proxy.port).render_as_string(hide_password=False)
        app = _app(url, stimuli_dir)
        try:
            yield app, proxy
        finally:
            app.extensions["study_db"].engine.dispose()
            if proxy is not None:
                proxy.down()


@contextmanager
def outage_scenario(
    kind: str, tmp_path: Path, stimuli_dir: Path, monkeypatch
) -> Iterator[tuple[object, object]]:
    """(app, outage): `outage` is a context manager during which the database refuses to store anything."""
    if kind == "postgres-unreachable":
        with _postgres_app(tmp_path, stimuli_dir, via_proxy=True) as (app, proxy):

            @contextmanager
            def outage():
                proxy.down()
                try:
                    yield
                finally:
                    proxy.up()

            yield app, outage
    elif kind == "postgres-read-only":
        with _postgres_app(tmp_path, stimuli_dir, via_proxy=False) as (app, _):
            engine = app.extensions["study_db"].engine
            name = engine.url.database
            admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")

            def read_only(on: bool) -> None:
                with admin.connect() as conn:
                    conn.exec_driver_sql(
                        f'ALTER DATABASE "{name}" SET default_transaction_read_only = {"on" if on else "off"}'
                    )
                engine.dispose()  # the setting applies to new connections

            @contextmanager
            def outage():
                read_only(True)
                try:
                    yield
                finally:
                    read_only(False)

            try:
                yield app, outage
            finally:
                admin.dispose()
    else:
        path = tmp_path / "study.db"
        monkeypatch.setattr(study.db, "SQLITE_BUSY_TIMEOUT_MS", 300)  # a lock outlasts this, not the test
        app = _app(f"sqlite:///{path}", stimuli_dir)
        engine = app.extensions["study_db"].engine

        @contextmanager
        def locked():
            locker = sqlite3.connect(path, isolation_level=None)
            locker.execute(
                "BEGIN IMMEDIATE"
            )  # another process holding the write lock (a backup, a long query)
            try:
                yield
            finally:
                locker.execute("ROLLBACK")
                locker.close()

        def _query_only(dbapi_connection, _record) -> None:
            dbapi_connection.execute("PRAGMA query_only = ON")

        @contextmanager
        def read_only():
            event.listen(engine, "connect", _query_only)
            engine.dispose()
            try:
                yield
            finally:
                event.remove(engine, "connect", _query_only)
                engine.dispose()

        @contextmanager
        def full():

            with sqlite3.connect(path) as conn:
                conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
            resource.setrlimit(resource.RLIMIT_FSIZE, (1, hard))
            try:
                yield
            finally:
                resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))

        try:
            yield app, {"sqlite-locked": locked, "sqlite-read-only": read_only, "sqlite-full": full}[kind]
        finally:
            engine.dispose()


OUTAGES = [
    pytest.param("postgres-unreachable", marks=POSTGRES),
    pytest.param("postgres-read-only", marks=POSTGRES),
    "sqlite-locked",
    "sqlite-read-only",
    "sqlite-full",
]


@pytest.mark.parametrize("kind", OUTAGES)
def test_storage_outage_gives_503_stores_nothing_half_and_the_retry_saves(
    kind, tmp_path, stimuli_dir, monkeypatch
):
    with outage_scenario(kind, tmp_path, stimuli_dir, monkeypatch) as (app, outage):
        w = Walker(app)
        w.start()
        w.pass_sound_check()
        config = w.open_trial(0)
        headers = {"X-CSRFToken": config["csrf_token"]}
        body = {"answers": answers(3), "response_time_ms": 4200}
        events = {"events": [{"type": "ended", "t_client_ms": 10.0, "audio_time_s": 2.0}]}
        before = row_counts(app)
        messages = {texts["storage_unavailable"] for texts in MESSAGES.values()}  # in the page's language
        with outage():
            r = w.client.post(config["submit_url"], json=body, headers=headers)
            e = w.client.post(config["events_url"], json=events, headers=headers)
        assert r.status_code == 503, (r.status_code, r.text[:300])
        assert r.json["error"] in messages, r.json
        assert "Retry-After" in r.headers
        assert "Traceback" not in r.text and "sqlalchemy" not in r.text.lower()
        assert e.status_code == 503
        assert row_counts(app) == before, "a refused save left rows behind"
        if kind == "postgres-unreachable":
            with outage():
                page = w.client.get("/p/trial/0")
            assert page.status_code == 503 and page.mimetype == "text/html"
            assert any(html.escape(m) in page.text for m in messages), page.text[:500]
        # the database is back: the browser's retry of the very same request saves it, once
        again = w.client.post(config["submit_url"], json=body, headers=headers)
        assert again.status_code == 200 and again.json["status"] == "saved", again.text
        after = row_counts(app)
        assert after["ratings"] == before["ratings"] + 9 and after["submitted"] == before["submitted"] + 1
        assert w.client.get("/p/").headers["Location"] == "/p/trial/1"


# ---------------------------------------------------------------- readiness


@POSTGRES
def test_readyz_reports_a_stopped_database_while_healthz_stays_up_and_recovers(tmp_path, stimuli_dir):
    with _postgres_app(tmp_path, stimuli_dir, via_proxy=True) as (app, proxy):
        client = app.test_client()
        assert client.get("/readyz").status_code == 200
        proxy.down()  # every connection to PostgreSQL cut, and no new one answered
        try:
            r = client.get("/readyz")
            assert r.status_code == 503, r.text
            assert r.json == {"status": "unavailable", "database": "unreachable"}
            assert client.get("/healthz").status_code == 200
        finally:
            proxy.up()
        assert client.get("/readyz").status_code == 200
