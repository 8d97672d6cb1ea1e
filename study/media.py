"""The files the participant pages load: stimulus audio and motion behind opaque per-trial tokens, the sound
check's beeps made on the fly, and three.js from the npm install. View functions, registered on the
participant blueprint by study/participant.py (endpoints participant.media, .sound_check_audio and
.vendor_three).
"""

from __future__ import annotations

import io
import re
import wave
from pathlib import Path

import numpy as np
from flask import Response, abort, current_app, send_file
from sqlalchemy import select
from werkzeug.security import safe_join

from study.context import visit
from study.models import Trial, TrialSlot

BEEP_SR = 16000
BEEP_S, GAP_S, BEEP_HZ = 0.18, 0.42, 660.0
BEEP_RAMP_S = 0.01  # soft edges, so that the tones do not click
MEDIA_TOKEN_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
STIMULUS_MAX_AGE_S = 3600
VENDOR_MAX_AGE_S = 86400


def beeps_wav(n_beeps: int) -> bytes:
    """`n_beeps` short tones as 16-bit mono PCM WAV, with soft edges so they do not click."""
    beep_n, gap_n = round(BEEP_S * BEEP_SR), round(GAP_S * BEEP_SR)
    t_s = np.arange(beep_n) / BEEP_SR
    ramp = np.minimum(1.0, np.minimum(t_s, BEEP_S - t_s) / BEEP_RAMP_S)
    beep = 0.5 * ramp * np.sin(2 * np.pi * BEEP_HZ * t_s)
    period = np.concatenate([beep, np.zeros(gap_n)])
    signal = np.concatenate([np.zeros(gap_n), np.tile(period, n_beeps)])
    pcm = (signal * 32767).astype("<i2")
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(BEEP_SR)
        w.writeframes(pcm.tobytes())
    return buf.getvalue()


def send_stimulus(folder: Path, rel_path: str, mimetype: str) -> Response:
    """A stimulus file's bytes; no ETag or Last-Modified, which would let a page tell the files apart."""
    path = safe_join(str(folder), rel_path)
    if path is None or not Path(path).is_file():
        current_app.logger.error("stimulus file %s is missing under %s", rel_path, folder)
        abort(404)
    response = Response(Path(path).read_bytes(), mimetype=mimetype)
    response.headers["Cache-Control"] = f"private, max-age={STIMULUS_MAX_AGE_S}"
    return response


def sound_check_audio():
    """GET /p/sound-check.wav: the participant's current sound-check clip."""
    v = visit(live=False)
    response = Response(beeps_wav(v.participant.sound_check_beeps), mimetype="audio/wav")
    response.headers["Cache-Control"] = "no-store"
    return response


def media(token: str):
    """GET /m/<token>: a trial's audio or motion file by its opaque token, only for the session owning it."""
    if not MEDIA_TOKEN_RE.fullmatch(token):
        abort(404)  # not a token the app hands out (secrets.token_urlsafe): no query for it
    v = visit(live=False)
    row = v.session.execute(
        select(TrialSlot)
        .join(Trial)
        .where(TrialSlot.media_token == token, Trial.participant_pk == v.participant.id)
    ).scalar_one_or_none()
    if row is not None:
        return send_stimulus(v.study.stimuli_dir, row.stimulus.path, "text/plain")
    trial_row = v.session.scalars(
        select(Trial).where(Trial.audio_token == token, Trial.participant_pk == v.participant.id)
    ).one_or_none()
    if trial_row is None:
        abort(404)
    return send_stimulus(v.study.stimuli_dir, trial_row.utterance.audio_path, "audio/wav")


def vendor_three(filename: str):
    """GET /vendor/three/<path>: three.js from the npm install (node_modules/three), joined safely; 404
    outside it."""
    root = Path(current_app.config["VENDOR_DIR"]) / "three"
    path = safe_join(str(root), filename)
    if path is None or not Path(path).is_file():
        abort(404)
    mimetype = "text/javascript" if filename.endswith(".js") else None
    return send_file(path, mimetype=mimetype, max_age=VENDOR_MAX_AGE_S)
