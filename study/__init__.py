"""The perceptual study web app (Flask): reads the generator's stimulus manifest, runs counterbalanced trials
and writes the ratings that `analysis` reads (docs/export.md). `flask --app study run` / gunicorn
'study:create_app()'; the module layout is in docs/study.md.
"""

from __future__ import annotations

import os
from datetime import timedelta
from pathlib import Path

from flask import Flask, abort
from flask_compress import Compress
from flask_wtf.csrf import CSRFProtect

from study import (
    cli,
    db,
    errors,
    health,
    i18n,
    media,
    participant,
    researcher,
    researcher_login,
    throttle,
    trial_page,
)
from study.outcomes import OUTCOME_KEYS, outcome_config_problems

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATABASE_URL = f"sqlite:///{REPO / 'instance' / 'study.db'}"
MAX_BODY_BYTES = 64 * 1024  # a trial's answers or a batch of events are a few kB
ENVIRONMENT_KEYS = (
    "DATABASE_URL", "SECRET_KEY", "STIMULI_DIR", "DEFINITION", "RESEARCHER_PASSWORD", *OUTCOME_KEYS,
)  # fmt: skip

csrf = CSRFProtect()


def create_app(test_config: dict | None = None) -> Flask:
    """Config (defaults, STUDY_* environment, test_config), database, CSRF, blueprints, CLI, errors."""
    app = Flask(
        __name__,
        template_folder="../templates",
        static_folder=None,  # served under a versioned URL instead (the `static` endpoint below)
        instance_path=str(REPO / "instance"),
    )
    app.config.from_mapping(
        DATABASE_URL=DEFAULT_DATABASE_URL,
        SECRET_KEY=None,
        STIMULI_DIR=None,
        DEFINITION=None,
        RESEARCHER_PASSWORD=None,
        # the end page's codes and redirects (study/outcomes.py): deployment configuration, not the repository
        **dict.fromkeys(OUTCOME_KEYS),
        # tests only: a zero-argument callable giving the server's time (study/clock.py)
        CLOCK=None,
        STATIC_DIR=str(REPO / "static"),
        VENDOR_DIR=str(REPO / "node_modules"),
        # brotli first (smallest for the player's scripts), then what every browser takes; a response marked
        # Cache-Control: no-transform (the stimulus files, study/media.py) is sent as it is
        COMPRESS_REGISTER=False,
        COMPRESS_ALGORITHM=["br", "zstd", "gzip", "deflate"],
        MAX_CONTENT_LENGTH=MAX_BODY_BYTES,
        # the CSRF token lives as long as the session: a slow participant must not lose a page
        WTF_CSRF_TIME_LIMIT=None,
        SESSION_COOKIE_HTTPONLY=True,
        SESSION_COOKIE_SAMESITE="Lax",
        SESSION_COOKIE_NAME="study_session",
        PERMANENT_SESSION_LIFETIME=timedelta(days=2),
        # a cookie re-signed on every response (with Vary: Cookie) would defeat the prefetch of the next trial
        SESSION_REFRESH_EACH_REQUEST=False,
    )
    for key in ENVIRONMENT_KEYS:
        value = os.environ.get(f"STUDY_{key}")
        if value:
            app.config[key] = value
    if test_config:
        app.config.from_mapping(test_config)
    # Secure cookies unless debugging or testing over plain http; the environment or test_config may overrule
    secure = not (app.debug or app.testing)
    if "STUDY_SESSION_COOKIE_SECURE" in os.environ:
        secure = os.environ["STUDY_SESSION_COOKIE_SECURE"].lower() in ("1", "true", "yes")
    app.config["SESSION_COOKIE_SECURE"] = (test_config or {}).get("SESSION_COOKIE_SECURE", secure)
    if not app.config["SECRET_KEY"] and (app.debug or app.testing):
        app.config["SECRET_KEY"] = os.urandom(32).hex()

    if app.config["CLOCK"] is not None and not app.testing:
        raise ValueError("CLOCK: an injected clock is for tests only (TESTING=True)")
    problems = outcome_config_problems(app.config)
    if problems:
        raise ValueError("; ".join(problems))

    if app.config["DATABASE_URL"] == DEFAULT_DATABASE_URL:
        Path(app.instance_path).mkdir(exist_ok=True)  # SQLite creates the file, not its folder

    # One version for all of static/ and one for three.js: a deploy changes the URLs, so browsers keep each
    # file for good (immutable) and never run a stale player module beside a new one
    app.config["STATIC_VERSION"] = media.tree_version(Path(app.config["STATIC_DIR"]))
    app.config["THREE_VERSION"], app.config["THREE_MODULE"] = media.three_build(app.config["VENDOR_DIR"])
    if app.config["THREE_MODULE"] != media.THREE_MINIFIED_MODULE:
        app.logger.warning(
            "no minified three.js under %s (`npm ci` builds it): serving the unminified one",
            app.config["VENDOR_DIR"],
        )
    app.add_url_rule("/static/<version>/<path:filename>", endpoint="static", view_func=media.static_file)

    @app.url_defaults
    def _static_version(endpoint, values):
        if endpoint == "static":
            values.setdefault("version", app.config["STATIC_VERSION"])

    db.init_app_db(app)
    csrf.init_app(app)
    compress = Compress(app)  # its after_request is called by _compress below
    app.register_blueprint(participant.bp)
    app.register_blueprint(researcher.bp)
    app.register_blueprint(researcher_login.bp)
    app.register_blueprint(health.bp)
    # failed researcher logins counted per address and account, by form and by HTTP Basic alike
    throttle.init_app(app, login=researcher_login.bp, api=researcher.bp)
    # sendBeacon cannot set headers: the events route checks the token itself (header or body field)
    csrf.exempt(participant.trial_events)
    csrf.exempt(researcher.preview_events)
    for command in cli.COMMANDS:
        app.cli.add_command(command)
    errors.register_error_handlers(app)
    app.jinja_env.globals["t"] = i18n.t
    # the running protocol's trial page modules, prefetched by templates/base.html
    app.jinja_env.globals["player_module_urls"] = trial_page.prefetch_module_urls

    @app.before_request
    def _require_secret_key():
        # CLI commands run without it; serving participants does not: it signs their session cookies
        if not app.config["SECRET_KEY"]:
            abort(503, description="STUDY_SECRET_KEY is not set")

    @app.after_request
    def _compress(response):
        if response.cache_control.no_transform:
            return response
        return compress.after_request(response)

    @app.after_request
    def _security_headers(response):
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("Referrer-Policy", "same-origin")
        response.headers.setdefault("X-Frame-Options", "DENY")
        return response

    return app
