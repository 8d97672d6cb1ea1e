"""Health checks for a load balancer or process manager (blueprint `health`): `GET /healthz` (the process
answers) and `GET /readyz` (the database answers and a study is loaded). Unauthenticated, so they say nothing
about the study: no id, counts or versions, only which of the two conditions fails.
"""

from __future__ import annotations

from flask import Blueprint, Response, current_app, jsonify
from sqlalchemy import select
from sqlalchemy.exc import SQLAlchemyError

from study.db import study_db
from study.models import Study

bp = Blueprint("health", __name__)


def _answer(status: int, body: dict) -> Response:
    response = jsonify(body)
    response.status_code = status
    response.headers["Cache-Control"] = "no-store"
    return response


@bp.get("/healthz")
def healthz() -> Response:
    """200 while the process serves requests; touches nothing else."""
    return _answer(200, {"status": "ok"})


@bp.get("/readyz")
def readyz() -> Response:
    """200 when one query on a fresh connection finds an active study; 503 naming what is missing."""
    try:
        with study_db().engine.connect() as conn:
            loaded = conn.execute(select(Study.id).where(Study.is_active).limit(1)).first() is not None
    except SQLAlchemyError as exc:
        # the cause goes to the log only: it names hosts and databases
        current_app.logger.warning("readyz: the database does not answer: %s", getattr(exc, "orig", exc))
        return _answer(503, {"status": "unavailable", "database": "unreachable"})
    if not loaded:
        return _answer(503, {"status": "unavailable", "database": "ok", "study": "not loaded"})
    return _answer(200, {"status": "ready", "database": "ok", "study": "loaded"})
