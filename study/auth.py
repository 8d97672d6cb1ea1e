"""The researcher's credential: a salted hash in the database (`flask set-researcher-password`, study/cli.py)
or the STUDY_RESEARCHER_PASSWORD environment variable, checked by HTTP Basic authentication on the researcher
pages.
"""

from __future__ import annotations

import functools
import hmac
from collections.abc import Callable

from flask import Response, current_app, request
from sqlalchemy import select
from werkzeug.security import check_password_hash, generate_password_hash

from study.db import get_session, write_transaction
from study.models import Researcher, utcnow

DEFAULT_USERNAME = "researcher"
MIN_PASSWORD_LENGTH = 12
# compared against when the username is unknown, so a wrong name costs as long as a wrong password
_DUMMY_HASH = generate_password_hash("not a password of anyone")


class AuthError(ValueError):
    """A credential that cannot be stored (too short, empty username)."""


def set_researcher_password(username: str, password: str) -> None:
    """Store (or replace) the salted hash of a researcher's password."""
    if not username.strip():
        raise AuthError("username: must not be empty")
    if len(password) < MIN_PASSWORD_LENGTH:
        raise AuthError(f"password: must be at least {MIN_PASSWORD_LENGTH} characters, got {len(password)}")
    with write_transaction() as session:
        row = session.scalars(select(Researcher).where(Researcher.username == username)).one_or_none()
        if row is None:
            session.add(Researcher(username=username, password_hash=generate_password_hash(password)))
        else:
            row.password_hash = generate_password_hash(password)
            row.updated_at = utcnow()


def check_credentials(username: str, password: str) -> bool:
    """True for the environment's password (user DEFAULT_USERNAME) or a stored hash; constant time."""
    env_password = current_app.config.get("RESEARCHER_PASSWORD")
    if env_password:
        same_user = hmac.compare_digest(username.encode(), DEFAULT_USERNAME.encode())
        same_password = hmac.compare_digest(password.encode(), env_password.encode())
        if same_user and same_password:
            return True
    row = get_session().scalars(select(Researcher).where(Researcher.username == username)).one_or_none()
    stored = row.password_hash if row is not None else _DUMMY_HASH
    return check_password_hash(stored, password) and row is not None


def researcher_required(view: Callable) -> Callable:
    """Refuse the view with 401 and a Basic challenge unless the request carries a valid credential."""

    @functools.wraps(view)
    def wrapped(*args, **kwargs):
        auth = request.authorization
        if (
            auth is None
            or auth.type != "basic"
            or not check_credentials(auth.username or "", auth.password or "")
        ):
            return Response(
                "The researcher pages need the researcher's user name and password.\n",
                401,
                {"WWW-Authenticate": 'Basic realm="study researcher", charset="UTF-8"'},
                mimetype="text/plain",
            )
        return view(*args, **kwargs)

    return wrapped
