"""The study database's schema version, recorded in the database itself (table `schema_info`, one row): what
`flask init-db` (study/db.py) does with an empty database (creates everything), a current one (nothing: one
look, no DDL) and one of another version (stops with both versions and what to do; nothing is changed).

The version is a number people read, SCHEMA_VERSION; beside it a fingerprint of the tables and the export view
as this code creates them, so that tables changed without a new version are caught too
(tests/study/test_hardening.py pins the fingerprint to the version).
"""

from __future__ import annotations

import hashlib
import re

from sqlalchemy import Column, Connection, DateTime, Integer, String, Table, inspect, select, text
from sqlalchemy.engine import Dialect
from sqlalchemy.schema import CreateIndex, CreateTable

from study.models import Base, utcnow
from study.schema import RATINGS_EXPORT_VIEW, create_schema

# 1: the databases made before the version was recorded (they have no schema_info table)
# 2: the first recorded version
# 3: the protocols of issue 13: any number of slots, answers on their stored scale, slider drafts, slot
#    events and check slots, the study's protocol, pairwise other_condition in the view. A change of the
#    tables or the view makes the next number
SCHEMA_VERSION = 3
LEGACY_VERSION = 1
SCHEMA_INFO = Table(
    "schema_info",
    Base.metadata,
    Column("version", Integer, nullable=False),
    Column("fingerprint", String(64), nullable=False),
    Column("created_at", DateTime(timezone=True), nullable=False),
)
# serialises concurrent init-db runs of several hosts on one PostgreSQL (any constant of the app's own)
PG_INIT_LOCK = 7_402_170_016


class SchemaVersionError(ValueError):
    """A database whose schema this code cannot use as it is; the message says what to do."""


def schema_fingerprint(dialect: Dialect) -> str:
    """sha256 of the DDL this code runs for its tables, indexes and the export view, in `dialect`."""
    parts = []
    for table in Base.metadata.sorted_tables:
        if table is SCHEMA_INFO:
            continue
        parts.append(str(CreateTable(table).compile(dialect=dialect)))
        parts += sorted(str(CreateIndex(index).compile(dialect=dialect)) for index in table.indexes)
    parts.append(RATINGS_EXPORT_VIEW)
    normalised = "\n".join(re.sub(r"\s+", " ", p).strip() for p in parts)
    return hashlib.sha256(normalised.encode()).hexdigest()


def recorded_version(conn: Connection) -> tuple[int, str] | None:
    """(version, fingerprint) from schema_info; None when the table does not exist."""
    if not inspect(conn).has_table(SCHEMA_INFO.name):
        return None
    row = conn.execute(select(SCHEMA_INFO.c.version, SCHEMA_INFO.c.fingerprint)).first()
    return (row.version, row.fingerprint) if row is not None else None


def _record(conn: Connection) -> None:
    conn.execute(SCHEMA_INFO.delete())
    conn.execute(
        SCHEMA_INFO.insert().values(
            version=SCHEMA_VERSION, fingerprint=schema_fingerprint(conn.dialect), created_at=utcnow()
        )
    )


def _what_to_do(url: str) -> str:
    return (
        "Nothing was changed. To keep its answers, export them with the version of the app that made it "
        "(flask --app study export -o ratings.csv) and back the database up; then point STUDY_DATABASE_URL "
        f"at a new database and run init-db there (or `init-db --drop` on {url}, which deletes every answer)"
    )


def ensure_schema(conn: Connection, url: str, *, drop: bool = False) -> str:
    """Create the schema on an empty database (or after `drop`), accept a current one without DDL, refuse
    any other; returns what was done. `conn` is in a transaction (study/db.py holds the lock)."""
    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": PG_INIT_LOCK})
    if drop:
        create_schema(conn, drop=True)
        _record(conn)
        return f"created the study database at {url} (schema version {SCHEMA_VERSION}), after dropping all"
    state = recorded_version(conn)
    current = schema_fingerprint(conn.dialect)
    if state is None:
        ours = sorted(set(inspect(conn).get_table_names()) & set(Base.metadata.tables))
        if not ours:
            create_schema(conn)
            _record(conn)
            return f"created the study database at {url} (schema version {SCHEMA_VERSION})"
        raise SchemaVersionError(
            f"{url}: the database has the study's tables ({', '.join(ours)}) but no schema_info table: it "
            f"was made by schema version {LEGACY_VERSION} (before versions were recorded); this code needs "
            f"schema version {SCHEMA_VERSION}. {_what_to_do(url)}"
        )
    version, fingerprint = state
    if version == SCHEMA_VERSION and fingerprint == current:
        return f"the study database at {url} is up to date (schema version {SCHEMA_VERSION}): nothing changed"
    if version > SCHEMA_VERSION:
        raise SchemaVersionError(
            f"{url}: the database has schema version {version}, made by a newer version of the study app; "
            f"this code has schema version {SCHEMA_VERSION}: run the newer code. Nothing was changed."
        )
    if version < SCHEMA_VERSION:
        raise SchemaVersionError(
            f"{url}: the database has schema version {version}; this code needs schema version "
            f"{SCHEMA_VERSION}. {_what_to_do(url)}"
        )
    raise SchemaVersionError(
        f"{url}: the database has schema version {version} with tables of fingerprint {fingerprint[:12]}, "
        f"this code's tables of the same version give {current[:12]}: the tables were changed without a new "
        f"SCHEMA_VERSION (study/schema_version.py). {_what_to_do(url)}"
    )
