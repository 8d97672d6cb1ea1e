"""The production entry point of the study app: `gunicorn -c gunicorn.conf.py study.wsgi:app`, from serve.sh.

Builds the app from the STUDY_* environment and refuses to start without what serving participants needs.
"""

from __future__ import annotations

import logging
import os

from flask import Flask

from study import create_app


class WSGIConfigError(ValueError):
    """An environment the study cannot be served from."""


def build_app() -> Flask:
    """The app from the environment; its log lines go to gunicorn's error log when run under gunicorn."""
    if not os.environ.get("STUDY_SECRET_KEY"):
        raise WSGIConfigError(
            "STUDY_SECRET_KEY is not set: it signs the participants' session cookies and must be the same on "
            "every worker and host (scripts/serve.sh generates one into instance/secret_key)"
        )
    app = create_app()
    gunicorn_log = logging.getLogger("gunicorn.error")
    if gunicorn_log.handlers:
        app.logger.handlers = gunicorn_log.handlers
        app.logger.setLevel(gunicorn_log.level)
    return app


app = build_app()
