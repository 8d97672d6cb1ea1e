"""The researcher's credential and login: a salted hash in the database (`flask set-researcher-password`) or
the STUDY_RESEARCHER_PASSWORD environment variable; checked by the login form (study/researcher_login.py),
which keeps an expiring researcher session in the signed cookie, or per request by HTTP Basic for API clients.
Every failed check is logged and counted by the throttle (study/throttle.py).
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import os
import time
from collections.abc import Callable, Mapping
from urllib.parse import unquote, urlsplit

from flask import Response, current_app, g, jsonify, redirect, request, session, url_for
from sqlalchemy import select
from werkzeug.security import check_password_hash, generate_password_hash

from study.db import get_session, write_transaction
from study.models import Researcher, utcnow
from study.throttle import LOGIN_FAILED, basic_credential, client_address, storage_refusal

DEFAULT_USERNAME = "researcher"
MIN_PASSWORD_LENGTH = 12
SESSION_KEY = "researcher"  # in the signed cookie: {"user", "since" (epoch s), "credential" (fingerprint)}
DEFAULT_SESSION_MINUTES = 480  # a working day; STUDY_RESEARCHER_SESSION_MINUTES changes it
REALM = "study researcher"


class AuthError(ValueError):
    """A credential that cannot be stored (too short, empty username), or a setting the login cannot use."""


@functools.cache
def _dummy_hash() -> str:
    # compared against when the username is unknown, so a wrong name costs as long as a wrong password; made
    # on first use, not at import: a scrypt hash would add a fifth of a second to every server start
    return generate_password_hash("not a password of anyone")


def set_researcher_password(username: str, password: str) -> None:
    """Store (or replace) the salted hash of a researcher's password; sessions of the old one end."""
    if not username.strip():
        raise AuthError("username: must not be empty")
    if len(password) < MIN_PASSWORD_LENGTH:
        raise AuthError(f"password: must be at least {MIN_PASSWORD_LENGTH} characters, got {len(password)}")
    with write_transaction() as session_:
        row = session_.scalars(select(Researcher).where(Researcher.username == username)).one_or_none()
        if row is None:
            session_.add(Researcher(username=username, password_hash=generate_password_hash(password)))
        else:
            row.password_hash = generate_password_hash(password)
            row.updated_at = utcnow()


def _fingerprint(kind: str, secret: str) -> str:
    """Names a credential without revealing it: a session remembers which one it was opened with, so that
    changing or removing that password ends the session."""
    key = str(current_app.config["SECRET_KEY"]).encode()
    return hmac.new(key, f"{kind}:{secret}".encode(), hashlib.sha256).hexdigest()[:32]


def matching_credential(username: str, password: str) -> str | None:
    """The fingerprint of the credential that `username` and `password` match (the environment's password
    for user DEFAULT_USERNAME, or the stored hash), else None; constant time for wrong names and passwords."""
    env_password = current_app.config.get("RESEARCHER_PASSWORD")
    if env_password:
        same_user = hmac.compare_digest(username.encode(), DEFAULT_USERNAME.encode())
        same_password = hmac.compare_digest(password.encode(), env_password.encode())
        if same_user and same_password:
            return _fingerprint("env", env_password)
    row = get_session().scalars(select(Researcher).where(Researcher.username == username)).one_or_none()
    stored = row.password_hash if row is not None else _dummy_hash()
    if check_password_hash(stored, password) and row is not None:
        return _fingerprint("db", row.password_hash)
    return None


def check_credentials(username: str, password: str) -> bool:
    """True for the environment's password (user DEFAULT_USERNAME) or a stored hash; constant time."""
    return matching_credential(username, password) is not None


def _current_fingerprints(username: str) -> set[str]:
    """The fingerprints of the credentials `username` has now (no password check: a session has one)."""
    out = set()
    env_password = current_app.config.get("RESEARCHER_PASSWORD")
    if env_password and username == DEFAULT_USERNAME:
        out.add(_fingerprint("env", env_password))
    row = get_session().scalars(select(Researcher).where(Researcher.username == username)).one_or_none()
    if row is not None:
        out.add(_fingerprint("db", row.password_hash))
    return out


def session_minutes_setting(config: Mapping) -> float:
    """How long a login lasts: config RESEARCHER_SESSION_MINUTES, else STUDY_RESEARCHER_SESSION_MINUTES, else
    480; AuthError naming the variable for anything but a positive number."""
    raw = config.get("RESEARCHER_SESSION_MINUTES") or os.environ.get(
        "STUDY_RESEARCHER_SESSION_MINUTES", DEFAULT_SESSION_MINUTES
    )
    try:
        minutes = float(raw)
    except (TypeError, ValueError):
        minutes = 0.0
    if not minutes > 0:
        raise AuthError(f"STUDY_RESEARCHER_SESSION_MINUTES={raw!r}: expected a number of minutes > 0")
    return minutes


def session_minutes() -> float:
    return session_minutes_setting(current_app.config)


def start_session(username: str, credential: str) -> None:
    session[SESSION_KEY] = {"user": username, "since": int(time.time()), "credential": credential}
    current_app.logger.info("researcher login: account %r from %s", username, client_address())


def end_session() -> None:
    """Log the researcher out; a participant's own state in the same browser stays."""
    session.pop(SESSION_KEY, None)


def session_researcher() -> str | None:
    """The researcher of the session cookie, while the login is younger than session_minutes() and its
    password unchanged; else None."""
    state = session.get(SESSION_KEY)
    if not isinstance(state, dict):
        return None
    user, since, credential = state.get("user"), state.get("since"), state.get("credential")
    if not isinstance(user, str) or not isinstance(since, int) or not isinstance(credential, str):
        return None
    if time.time() - since >= session_minutes() * 60:
        return None
    if credential not in _current_fingerprints(user):
        return None
    return user


def record_failed_login(username: str, via: str) -> None:
    """One log line per failed check (address and account, never the password); the throttle counts it."""
    setattr(g, LOGIN_FAILED, True)
    current_app.logger.warning(
        "researcher login failed: address %s, account %r, via %s", client_address(), username[:100], via
    )


def _wants_page() -> bool:
    """A browser navigating (Accept names text/html), as opposed to a script or the page's own fetch."""
    return request.method in ("GET", "HEAD") and any(m == "text/html" for m, _ in request.accept_mimetypes)


def safe_next(target: str | None) -> str:
    """Where to go after the login: a researcher page of this site, never another site."""
    fallback = url_for("researcher.dashboard")
    if not target or "\\" in target or target.startswith("//"):
        return fallback
    parts = urlsplit(target)
    if parts.scheme or parts.netloc or not parts.path.startswith("/researcher/"):
        return fallback
    if {".", ".."} & set(unquote(parts.path).split("/")):  # a browser resolves them, %2e%2e included
        return fallback
    return target


def _refused(status: int, message: str, headers: dict[str, str] | None = None) -> Response:
    if request.accept_mimetypes.best == "application/json":
        response = jsonify({"error": message})
        response.status_code = status
        response.headers.update(headers or {})
        return response
    return Response(message + "\n", status, headers or {}, mimetype="text/plain")


def authenticate() -> Response | None:
    """None when the request may use the researcher pages (a live session, or a valid Basic credential),
    else the answer: the login page for a browser, 401 for a script or an expired page's request."""
    credential = basic_credential()
    if credential is not None:
        refusal = storage_refusal()
        if refusal:
            return _refused(503, refusal)
        username, password = credential
        if matching_credential(username, password) is None:
            record_failed_login(username, "basic")
            return _refused(
                401, "wrong user name or password", {"WWW-Authenticate": f'Basic realm="{REALM}"'}
            )
        g.researcher = username
        return None
    user = session_researcher()
    if user is not None:
        g.researcher = user
        return None
    if _wants_page():
        query = request.query_string.decode("utf-8", "replace")
        here = request.path + (f"?{query}" if query else "")
        return redirect(url_for("researcher_login.login", next=here))
    # no Basic challenge: a browser would then offer its own password dialog and send the password forever
    message = "log in at /researcher/login (or send HTTP Basic credentials from a script)"
    return _refused(401, message, {"WWW-Authenticate": f'Session realm="{REALM}"'})


def researcher_required(view: Callable) -> Callable:
    """A view behind `authenticate`."""

    @functools.wraps(view)
    def wrapped(*args, **kwargs):
        refused = authenticate()
        return refused if refused is not None else view(*args, **kwargs)

    return wrapped
