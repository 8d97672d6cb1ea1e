"""The database connection of the study app: engine per app, one session per request, one write transaction
at a time, and `flask init-db`: the schema (study/schema.py) created once, its version checked after that
(study/schema_version.py).

SQLite by default (WAL journal and a busy timeout set on every connection; transactions begun explicitly so
that allocation can take the write lock up front with BEGIN IMMEDIATE), or any SQLAlchemy URL (PostgreSQL via
psycopg).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from flask import Flask, current_app, g
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

from study.schema_version import ensure_schema

SQLITE_BUSY_TIMEOUT_MS = 15000
# a PostgreSQL host that does not answer fails the request (503) in seconds instead of holding the worker
PG_CONNECT_TIMEOUT_S = 5


class DatabaseError(ValueError):
    """A database URL or state the app cannot work with."""


@dataclass(frozen=True)
class StudyDB:
    engine: Engine
    sessionmaker: sessionmaker[Session]

    @property
    def is_sqlite(self) -> bool:
        return self.engine.dialect.name == "sqlite"


def make_engine(url: str) -> Engine:
    """An engine for `url`; SQLite connections get WAL, foreign keys, a busy timeout and explicit BEGIN."""
    if not url:
        raise DatabaseError("DATABASE_URL is empty: set STUDY_DATABASE_URL or the DATABASE_URL config key")
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})

        @event.listens_for(engine, "connect")
        def _sqlite_connect(dbapi_connection, _record) -> None:
            # pysqlite's own implicit BEGIN would defeat BEGIN IMMEDIATE; the "begin" hook below emits it
            # instead
            dbapi_connection.isolation_level = None
            cur = dbapi_connection.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.close()

        @event.listens_for(engine, "begin")
        def _sqlite_begin(conn) -> None:
            mode = conn.get_execution_options().get("sqlite_begin", "DEFERRED")
            conn.exec_driver_sql(f"BEGIN {mode}")

        return engine
    connect_args = {"connect_timeout": PG_CONNECT_TIMEOUT_S} if url.startswith("postgresql") else {}
    return create_engine(url, pool_pre_ping=True, connect_args=connect_args)


def init_app_db(app: Flask) -> None:
    engine = make_engine(app.config["DATABASE_URL"])
    app.extensions["study_db"] = StudyDB(engine, sessionmaker(engine, expire_on_commit=False))
    app.teardown_appcontext(_close_session)


def study_db() -> StudyDB:
    return current_app.extensions["study_db"]


def get_session() -> Session:
    """The request's session (created on first use, closed at teardown)."""
    if "db_session" not in g:
        g.db_session = study_db().sessionmaker()
    return g.db_session


@contextmanager
def write_transaction() -> Iterator[Session]:
    """A fresh session in one transaction, committed on success, rolled back on any error.

    On SQLite it begins IMMEDIATE: the write lock is taken (waiting up to the busy timeout) before anything is
    read, so read-then-write decisions cannot race and a lock upgrade can never fail half-way. On PostgreSQL
    the callers lock the rows they decide on with SELECT ... FOR UPDATE.
    """
    db = study_db()
    session = db.sessionmaker()
    try:
        if db.is_sqlite:
            session.connection(execution_options={"sqlite_begin": "IMMEDIATE"})
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def _close_session(_exc: BaseException | None) -> None:
    session = g.pop("db_session", None)
    if session is not None:
        session.close()


def init_db(*, drop: bool = False) -> str:
    """Create every table and the ratings_export view on an empty database; on one of the current schema
    version do nothing (no DDL); refuse another version (SchemaVersionError). `drop=True` first removes them
    all. One transaction holding the write lock; returns what was done, naming the URL without password."""
    engine = study_db().engine
    url = engine.url.render_as_string(hide_password=True)
    with engine.connect() as conn:
        if engine.dialect.name == "sqlite":
            conn.execution_options(sqlite_begin="IMMEDIATE")
        with conn.begin():
            return ensure_schema(conn, url, drop=drop)
