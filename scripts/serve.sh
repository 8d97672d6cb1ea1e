#!/usr/bin/env bash
# Serve the study under gunicorn (`make serve`, the end of `make demo`): prints the URLs, then replaces itself
# with gunicorn, whose master prepares the database before it forks the workers (gunicorn.conf.py: init-db's
# check, the stimuli loaded unless already active; nothing expensive is redone on a restart). Environment
# (docs/deploy.md):
#   STUDY_DATABASE_URL         default sqlite:///<repo>/instance/study.db (WAL); or postgresql+psycopg://...
#   STUDY_SECRET_KEY           default: read from instance/secret_key, generated there on first use
#   STUDY_RESEARCHER_PASSWORD  the researcher's password (user "researcher"); or `flask --app study set-researcher-password`
#   STUDY_STIMULI_DIR          a stimulus folder with manifest.json (generator stimuli); loaded if given
#   STUDY_RATELIMIT_STORAGE_URI  e.g. redis://127.0.0.1:6379/0: the login throttle's storage, shared by workers
#   HOST, PORT (or STUDY_BIND), STUDY_WORKERS, STUDY_THREADS, STUDY_PRELOAD: see gunicorn.conf.py
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
PY=${PY:-$REPO/.venv/bin/python}
HOST=${HOST:-127.0.0.1}
PORT=${PORT:-5000}
export HOST PORT

mkdir -p "$REPO/instance"
if [ -z "${STUDY_SECRET_KEY:-}" ]; then
    key_file=$REPO/instance/secret_key
    if [ ! -s "$key_file" ]; then
        (umask 077 && "$PY" -c 'import secrets; print(secrets.token_hex(32))' >"$key_file")
        echo "serve: generated a secret key in $key_file (every host serving this study needs the same one)"
    fi
    STUDY_SECRET_KEY=$(<"$key_file")
fi
export STUDY_SECRET_KEY
export STUDY_DATABASE_URL=${STUDY_DATABASE_URL:-sqlite:///$REPO/instance/study.db}

# Plain http on the loopback interface cannot carry Secure cookies; anywhere else the app keeps them Secure
# and expects HTTPS in front (docs/deploy.md)
if [ -z "${STUDY_SESSION_COOKIE_SECURE:-}" ]; then
    case "$HOST" in
        127.*|localhost|::1) export STUDY_SESSION_COOKIE_SECURE=0 ;;
    esac
fi

if [ -n "${STUDY_STIMULI_DIR:-}" ]; then
    if [ ! -f "$STUDY_STIMULI_DIR/manifest.json" ]; then
        echo "serve: STUDY_STIMULI_DIR=$STUDY_STIMULI_DIR has no manifest.json (make one with python -m generator stimuli)" >&2
        exit 1  # bad input, as the flask commands (docs/study.md)
    fi
else
    echo "serve: STUDY_STIMULI_DIR is not set: serving whatever study the database already holds"
fi
case "${STUDY_PRELOAD:-1}" in
    0|false|no) "$PY" -m flask --app study prepare ;;  # each worker imports the app: prepare here, once
esac
if [ -z "${STUDY_RATELIMIT_STORAGE_URI:-}" ] && [ "${STUDY_WORKERS:-}" != 1 ]; then
    echo "serve: STUDY_RATELIMIT_STORAGE_URI is not set: the researcher login stays off under several workers"
    echo "       (set it to redis://127.0.0.1:6379/0, or STUDY_WORKERS=1; the export CLI needs no login)"
fi

base=${STUDY_PUBLIC_URL:-http://$HOST:$PORT}
base=${base%/}
echo
echo "participants:  $base/"
echo "  from Prolific: $base/?PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}"
if [ -n "${STUDY_RESEARCHER_PASSWORD:-}" ]; then
    echo "researcher:    $base/researcher/login  (user \"researcher\", the password in STUDY_RESEARCHER_PASSWORD)"
else
    echo "researcher:    $base/researcher/login  (user \"researcher\"; set a password first with"
    echo "               STUDY_RESEARCHER_PASSWORD=... or: $PY -m flask --app study set-researcher-password)"
fi
echo "export:        $base/researcher/export.csv, or $PY -m flask --app study export -o ratings.csv"
echo "health:        $base/healthz (process up), $base/readyz (database and study ready)"
echo

# gunicorn's own script rather than `python -m gunicorn`: a binary upgrade (USR2) re-executes the command it was
# started with, and `-m` would come back with gunicorn's folder first on the path (its `http` shadows Python's)
gunicorn=$(dirname "$PY")/gunicorn
if [ -x "$gunicorn" ]; then
    exec "$gunicorn" -c "$REPO/gunicorn.conf.py" study.wsgi:app
fi
exec "$PY" -m gunicorn -c "$REPO/gunicorn.conf.py" study.wsgi:app
