"""The researcher's login form and logout (blueprint `researcher_login`, /researcher/login and /logout): the
password is sent once, with a CSRF token, and the signed session cookie carries the login from then on
(study/auth.py); the form's POST is throttled per address and per account (study/throttle.py).
"""

from __future__ import annotations

from flask import Blueprint, g, redirect, render_template, request, url_for

from study.auth import (
    end_session,
    matching_credential,
    record_failed_login,
    safe_next,
    session_minutes,
    session_minutes_setting,
    session_researcher,
    start_session,
)
from study.throttle import storage_refusal

bp = Blueprint("researcher_login", __name__, url_prefix="/researcher")
MAX_FIELD_CHARS = 1000  # a user name or password longer than this is no credential of this app


@bp.record_once
def _check_settings(state) -> None:
    # a session length that is no number stops the app at its start, not at the first login
    state.app.config["RESEARCHER_SESSION_MINUTES"] = session_minutes_setting(state.app.config)


@bp.before_request
def _language() -> None:
    g.lang = "en"  # the researcher's pages are in English, whatever the participants' language


def _form(*, status: int = 200, error: str | None = None, username: str = "", next_url: str = ""):
    refusal = storage_refusal()
    body = render_template(
        "researcher/login.html",
        error=error,
        username=username,
        next_url=next_url,
        refusal=refusal,
        session_minutes=session_minutes(),
    )
    return body, 503 if refusal and status == 200 else status


@bp.get("/login")
def login_form():
    next_url = request.args.get("next", "")
    if session_researcher() is not None:
        return redirect(safe_next(next_url), 303)
    return _form(next_url=next_url)


@bp.post("/login")
def login():
    next_url = request.form.get("next", "")
    username = request.form.get("username", "")[:MAX_FIELD_CHARS]
    password = request.form.get("password", "")[:MAX_FIELD_CHARS]
    if storage_refusal():
        return _form(status=503, username=username, next_url=next_url)
    credential = matching_credential(username, password)
    if credential is None:
        record_failed_login(username, "form")
        return _form(status=401, error="Wrong user name or password.", username=username, next_url=next_url)
    start_session(username, credential)
    return redirect(safe_next(next_url), 303)


@bp.post("/logout")
def logout():
    end_session()
    return redirect(url_for("researcher_login.login_form", logged_out=1), 303)
