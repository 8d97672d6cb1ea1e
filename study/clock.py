"""The server's clock for the participant routes: when events arrive, answers are saved, reservations end.

Production reads the system clock. Tests may set the app config key `CLOCK` (testing mode only: create_app
refuses it otherwise) to a zero-argument callable returning an aware UTC datetime, e.g. study.testing's
OffsetClock, so that a test can let a clip's duration pass between its play and its end without sleeping.
"""

from __future__ import annotations

from datetime import datetime

from flask import current_app, has_app_context

from study.models import utcnow


def server_now() -> datetime:
    """Now, by the app's CLOCK when a test set one, else the system clock (aware, UTC)."""
    clock = current_app.config.get("CLOCK") if has_app_context() else None
    return clock() if clock is not None else utcnow()
