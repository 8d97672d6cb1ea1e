"""gunicorn settings of the study app: `gunicorn -c gunicorn.conf.py study.wsgi:app`, run by scripts/serve.sh.

Everything comes from the environment, so one file serves a laptop and a production host (docs/deploy.md):
STUDY_BIND (or HOST and PORT), STUDY_WORKERS, STUDY_THREADS, STUDY_TIMEOUT_S, STUDY_ACCESS_LOG,
STUDY_LOG_LEVEL, STUDY_FORWARDED_ALLOW_IPS, STUDY_PRELOAD, and STUDY_STIMULI_DIR for the start's preparation.

By default the master imports the app once and prepares the database (study/startup.py: init-db's check, the
stimuli loaded unless already active) before it forks the workers: a restart serves within about a second.
STUDY_PRELOAD=0 makes each worker import the app itself (slower to start, but SIGHUP then loads new code;
scripts/serve.sh then prepares with `flask --app study prepare` first).
"""

from __future__ import annotations

import os
import sys


def _cores() -> int:
    # the CPUs this process may run on (a container's cgroup share shows here, cpu_count() would not)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _int_env(name: str, default: int, *, minimum: int) -> int:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"{name}={raw!r}: expected an integer") from None
    if value < minimum:
        raise ValueError(f"{name}={value}: must be at least {minimum}")
    return value


_host, _port = os.environ.get("HOST", "127.0.0.1"), os.environ.get("PORT", "5000")
bind = os.environ.get("STUDY_BIND") or f"{_host}:{_port}"
# Processes for the CPU-bound Python work, threads to overlap each process's waits on the database
workers = _int_env("STUDY_WORKERS", 2 * _cores() + 1, minimum=1)
worker_class = "gthread"
threads = _int_env("STUDY_THREADS", 4, minimum=1)
# Every request is short; the SQLite busy timeout (15 s) is below this, so a request waiting on a lock errors
# cleanly before the worker is killed
timeout = _int_env("STUDY_TIMEOUT_S", 30, minimum=5)
graceful_timeout = 20
keepalive = 5
# Headers the reverse proxy sets are trusted from these addresses only (nginx on the same host by default)
forwarded_allow_ips = os.environ.get("STUDY_FORWARDED_ALLOW_IPS", "127.0.0.1,::1")
# the workers' heartbeat files on a RAM disk: a slow or full disk must not get healthy workers killed
worker_tmp_dir = "/dev/shm" if os.path.isdir("/dev/shm") else None

accesslog = os.environ.get("STUDY_ACCESS_LOG", "-")
errorlog = "-"
loglevel = os.environ.get("STUDY_LOG_LEVEL", "info")
# client, request line, status, bytes, request time in ms, user agent; no cookies, no query strings beyond the
# request line (PROLIFIC_PID is in it: keep access logs as private as the database)
access_log_format = '%(h)s %(t)s "%(r)s" %(s)s %(b)s %(M)sms "%(a)s"'
proc_name = "study"
preload_app = os.environ.get("STUDY_PRELOAD", "1") not in ("0", "false", "no")
# the app reads how many processes share its in-memory state (the login throttle refuses memory storage for
# more than one: study/throttle.py)
raw_env = [f"STUDY_SERVER_PROCESSES={workers}"]
# gunicorn's runtime control socket is one path per user: several studies (or a test run) on one host would
# fight over it, and nothing here needs it
control_socket_disable = True


def on_starting(server) -> None:
    """Prepare the database in the master, before it binds the socket and forks (preloaded app only)."""
    if not preload_app:
        return
    # imported here, not at the top: without preload_app the master must not import the app at all, or its
    # workers would inherit the old code through a SIGHUP
    from study.startup import prepare_app

    try:
        for line in prepare_app(server.app.wsgi(), os.environ.get("STUDY_STIMULI_DIR")):
            print(f"serve: {line}", flush=True)
    except ValueError as exc:  # every input error of the study is one (manifest, definition, schema, ...)
        print(f"serve: Error: {exc}", file=sys.stderr, flush=True)
        sys.exit(1)


def post_fork(server, worker) -> None:
    """A forked worker never uses a database connection of the master's pool (SQLAlchemy's advice)."""
    if preload_app:
        server.app.wsgi().extensions["study_db"].engine.dispose(close=False)
