"""Errors of the study app's pages: ParticipantError (what a participant route refuses, with its HTTP status)
and the handlers that answer every error with a translated page for browsers or `{"error": ...}` for JSON
routes, never a stack trace; the 500 handler rolls the request's database session back.
"""

from __future__ import annotations

from flask import Flask, g, jsonify, render_template, request
from flask_wtf.csrf import CSRFError
from sqlalchemy.exc import DBAPIError, IntegrityError
from werkzeug.exceptions import HTTPException

from study.i18n import t

RETRY_AFTER_S = 5  # a brief outage (restart, failover, lock) is over by then; the trial page retries anyway
HTTP_KEYS = {
    400: "bad_request",
    403: "no_session",
    404: "not_found",
    405: "method_not_allowed",
    413: "too_large",
}


class ParticipantError(ValueError):
    """A request the participant routes refuse; `status` is the HTTP code and `key` the translated message.
    `fields` go into a JSON reply beside `code` for the page to act on (e.g. `listen_first`'s `slot`)."""

    def __init__(self, status: int, key: str, detail: str = "", fields: dict[str, str] | None = None) -> None:
        super().__init__(detail or key)
        self.status, self.key, self.detail = status, key, detail
        self.fields = dict(fields or {})


def _wants_json() -> bool:
    return (
        request.is_json
        or request.method == "POST"
        and request.mimetype == "application/json"
        or (request.accept_mimetypes.best == "application/json")
    )


def _respond(
    status: int,
    key: str,
    detail: str = "",
    headers: dict[str, str] | None = None,
    fields: dict[str, str] | None = None,
):
    message = t(key)
    if _wants_json():
        # `code` is the message's key (e.g. "listen_first", "answer_changed"), for a page that reacts to it
        body = {**(fields or {}), "error": message, "code": key}
        if detail:
            body["detail"] = detail
        return jsonify(body), status, headers or {}
    return render_template("error.html", status=status, message=message, key=key), status, headers or {}


def _rollback() -> None:
    session = g.pop("db_session", None)
    if session is not None:
        session.rollback()
        session.close()


def register_error_handlers(app: Flask) -> None:
    @app.errorhandler(ParticipantError)
    def participant_error(exc: ParticipantError):
        return _respond(exc.status, exc.key, exc.detail, fields=exc.fields)

    @app.errorhandler(CSRFError)
    def csrf_error(exc: CSRFError):
        return _respond(400, "csrf", f"CSRF check failed: {exc.description}")

    @app.errorhandler(HTTPException)
    def http_error(exc: HTTPException):
        if exc.code == 503:
            return _respond(503, "no_study", exc.description or "")
        return _respond(exc.code or 500, HTTP_KEYS.get(exc.code or 500, "bad_request"), exc.description or "")

    @app.errorhandler(DBAPIError)
    def storage_error(exc: DBAPIError):
        # unreachable, locked, read-only or full: nothing was committed (every write is one transaction), so
        # the participant is told to wait and the page's retry of the same request can still save it
        _rollback()
        if isinstance(exc, IntegrityError):
            app.logger.exception("constraint violation on %s %s", request.method, request.path)
            return _respond(500, "server_error")
        app.logger.error("database unavailable on %s %s: %s", request.method, request.path, exc.orig)
        return _respond(503, "storage_unavailable", headers={"Retry-After": str(RETRY_AFTER_S)})

    @app.errorhandler(Exception)
    def server_error(exc: Exception):
        _rollback()
        app.logger.exception("unhandled error on %s %s", request.method, request.path)
        return _respond(500, "server_error")
