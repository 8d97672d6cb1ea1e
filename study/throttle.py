"""Throttling of the researcher's credential checks (Flask-Limiter over the `limits` library): failed logins
counted per client address and per account in a storage every worker and host shares (Redis), 429 with
Retry-After once a limit is reached. The checks themselves are study/auth.py's; the settings are in
docs/deploy.md.
"""

from __future__ import annotations

import math
import os
import time

from flask import Blueprint, Flask, Response, current_app, g, jsonify, render_template, request
from flask_limiter import Limiter, RateLimitExceeded, RequestLimit
from limits import parse_many
from limits.errors import StorageError
from werkzeug.middleware.proxy_fix import ProxyFix

DEFAULT_LIMIT_PER_ADDRESS = "5 per minute"
DEFAULT_LIMIT_PER_ACCOUNT = "20 per hour"
DEFAULT_STORAGE_URI = "memory://"
DEFAULT_KEY_PREFIX = "study"
REDIS_TIMEOUT_S = 2  # a storage that does not answer refuses the login quickly instead of hanging the worker
# config key -> (environment variable, default)
SETTINGS = {
    "RATELIMIT_STORAGE_URI": ("STUDY_RATELIMIT_STORAGE_URI", DEFAULT_STORAGE_URI),
    "RATELIMIT_KEY_PREFIX": ("STUDY_RATELIMIT_KEY_PREFIX", DEFAULT_KEY_PREFIX),
    "LOGIN_LIMIT_PER_ADDRESS": ("STUDY_LOGIN_LIMIT_PER_ADDRESS", DEFAULT_LIMIT_PER_ADDRESS),
    "LOGIN_LIMIT_PER_ACCOUNT": ("STUDY_LOGIN_LIMIT_PER_ACCOUNT", DEFAULT_LIMIT_PER_ACCOUNT),
    "PROXY_HOPS": ("STUDY_PROXY_HOPS", "0"),
    "SERVER_PROCESSES": ("STUDY_SERVER_PROCESSES", None),
}
ADDRESS_SCOPE, ACCOUNT_SCOPE = "researcher-login-address", "researcher-login-account"
LOGIN_FAILED = "researcher_login_failed"  # the flag on `g` that makes a response count against the limits
MAX_ACCOUNT_KEY_CHARS = 100  # the width of researchers.username: longer names are no account


class ThrottleConfigError(ValueError):
    """A throttle setting the app cannot run with; the message names the variable and the value."""


def client_address() -> str:
    """The client's address: the peer, or the address the trusted proxies report (STUDY_PROXY_HOPS)."""
    return request.remote_addr or "unknown"


def basic_credential() -> tuple[str, str] | None:
    """(user name, password) of the request's HTTP Basic credential; None without one (or another scheme)."""
    auth = request.authorization
    if auth is None or auth.type != "basic":
        return None
    return auth.username or "", auth.password or ""


def attempted_account() -> str:
    """The account a credential check is about: the Basic credential's user name or the login form's."""
    credential = basic_credential()
    name = credential[0] if credential is not None else request.form.get("username", "")
    return name[:MAX_ACCOUNT_KEY_CHARS] or "(empty)"


def _counts_as_failure(_response: Response) -> bool:
    return bool(g.get(LOGIN_FAILED))


def _settings(app: Flask) -> None:
    """Fill the throttle's config keys: test_config or earlier config first, then STUDY_*, then defaults."""
    for key, (variable, default) in SETTINGS.items():
        if app.config.get(key) in (None, ""):
            app.config[key] = os.environ.get(variable) or default
    for key in ("LOGIN_LIMIT_PER_ADDRESS", "LOGIN_LIMIT_PER_ACCOUNT"):
        try:
            parsed = parse_many(app.config[key])
        except ValueError:
            parsed = []
        if not parsed:
            variable, value = SETTINGS[key][0], app.config[key]
            raise ThrottleConfigError(
                f"{variable}={value!r}: expected a limit like {DEFAULT_LIMIT_PER_ADDRESS!r}"
            )
    for key in ("PROXY_HOPS", "SERVER_PROCESSES"):
        raw = app.config[key]
        if raw is None:
            continue
        try:
            value = int(raw)
        except (TypeError, ValueError):
            value = -1
        if value < 0:
            raise ThrottleConfigError(f"{SETTINGS[key][0]}={raw!r}: expected a whole number >= 0")
        app.config[key] = value


def storage_refusal() -> str | None:
    """Why credentials cannot be checked safely here, or None. Memory storage counts per process: under a
    server of several processes (or an unknown number, as gunicorn without gunicorn.conf.py) it would allow
    each of them the whole limit, so the researcher login is refused until a shared storage is set."""
    config = current_app.config
    if not config["RATELIMIT_STORAGE_URI"].startswith("memory"):
        return None
    processes = config["SERVER_PROCESSES"]
    under_gunicorn = request.environ.get("SERVER_SOFTWARE", "").startswith("gunicorn")
    if processes == 1 or (processes is None and not under_gunicorn):
        return None
    count = "an unknown number of" if processes is None else str(processes)
    return (
        f"the researcher login is off: the server runs {count} processes and the login throttle has no "
        "shared storage; set STUDY_RATELIMIT_STORAGE_URI (e.g. redis://127.0.0.1:6379/0, docs/deploy.md) "
        "or serve with STUDY_WORKERS=1. The export works without login: flask --app study export -o FILE"
    )


def _retry_after_s(limit: RequestLimit) -> int:
    return max(1, math.ceil(limit.reset_at - time.time()))


def _breach_response(limit: RequestLimit) -> Response:
    """The 429 of a reached limit: the login page with the message for the form, text or JSON otherwise."""
    what = "from this address" if ADDRESS_SCOPE in limit.key else "for this account"
    message = (
        f"Too many failed researcher logins {what} ({limit.limit}): try again in {_retry_after_s(limit)} s."
    )
    if request.blueprint == current_app.extensions["study_throttle"]["login_blueprint"]:
        body = render_template("researcher/login.html", error=message, username="", next_url="", refusal=None)
        return Response(body, 429, mimetype="text/html")
    if request.accept_mimetypes.best == "application/json":
        response = jsonify({"error": message})
        response.status_code = 429
        return response
    return Response(message + "\n", 429, mimetype="text/plain")


def init_app(app: Flask, *, login: Blueprint, api: Blueprint) -> Limiter:
    """A limiter for this app (its own storage client, so that two apps in one process share nothing but
    the storage) on the login form's POST (`login`) and the Basic-authenticated requests of `api`."""
    _settings(app)
    if app.config["PROXY_HOPS"]:
        app.wsgi_app = ProxyFix(app.wsgi_app, x_for=app.config["PROXY_HOPS"])
    uri = app.config["RATELIMIT_STORAGE_URI"]
    options: dict = {"wrap_exceptions": True}
    if uri.startswith("redis"):
        options |= {"socket_timeout": REDIS_TIMEOUT_S, "socket_connect_timeout": REDIS_TIMEOUT_S}
    limiter = Limiter(
        key_func=client_address,
        storage_uri=uri,
        storage_options=options,
        # a moving window: N failures in any period of the window's length, not per calendar minute
        strategy="moving-window",
        headers_enabled=True,
        key_prefix=app.config["RATELIMIT_KEY_PREFIX"],
        on_breach=_breach_response,
    )
    limiter.init_app(app)
    by_address = app.config["LOGIN_LIMIT_PER_ADDRESS"]
    by_account = app.config["LOGIN_LIMIT_PER_ACCOUNT"]
    app.extensions["study_throttle"] = {"limiter": limiter, "login_blueprint": login.name}

    def not_a_login() -> bool:
        return request.endpoint != f"{login.name}.login" or request.method != "POST"

    def no_basic_credential() -> bool:
        return basic_credential() is None

    for blueprint, exempt in ((login, not_a_login), (api, no_basic_credential)):
        # one scope per limit, shared by both blueprints: a failure by form or by Basic counts the same
        limiter.shared_limit(
            by_address, scope=ADDRESS_SCOPE, deduct_when=_counts_as_failure, exempt_when=exempt
        )(blueprint)
        limiter.shared_limit(
            by_account,
            scope=ACCOUNT_SCOPE,
            key_func=attempted_account,
            deduct_when=_counts_as_failure,
            exempt_when=exempt,
        )(blueprint)

    @app.errorhandler(RateLimitExceeded)
    def _limited(exc: RateLimitExceeded):
        return exc.get_response()

    @app.errorhandler(StorageError)
    def _storage_unreachable(exc: StorageError):
        app.logger.error("login throttle storage %s unreachable: %s", _safe_uri(uri), exc.storage_error)
        message = (
            "The researcher login is refused for now: its throttle storage "
            f"({_safe_uri(uri)}) does not answer. Participants are not affected.\n"
        )
        return Response(message, 503, {"Retry-After": "30"}, mimetype="text/plain")

    return limiter


def _safe_uri(uri: str) -> str:
    """The storage URI without a password, for messages."""
    scheme, sep, rest = uri.partition("://")
    if "@" in rest:
        rest = "***@" + rest.split("@", 1)[1]
    return f"{scheme}{sep}{rest}"
