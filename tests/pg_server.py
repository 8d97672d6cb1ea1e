"""The PostgreSQL server the suite tests against (127.0.0.1:5432, trust auth), and the skip without it."""

from __future__ import annotations

import functools

import pytest

HOST, PORT = "127.0.0.1", 5432
ADMIN_DSN = f"host={HOST} port={PORT} user=postgres dbname=postgres"


@functools.cache
def unreachable_reason() -> str | None:
    """None when the server answers a login, else the reason it cannot be used (asked once per session)."""
    try:
        import psycopg

        with psycopg.connect(ADMIN_DSN, connect_timeout=2):
            return None
    except Exception as exc:  # any failure to connect is a reason to skip, stated
        return f"PostgreSQL on {HOST}:{PORT} is unreachable ({type(exc).__name__}: {exc})"


def skip_unless_reachable() -> None:
    reason = unreachable_reason()
    if reason:
        pytest.skip(reason)
