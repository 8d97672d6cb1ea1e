"""The files the participant pages load: stimulus audio, motion and video behind opaque per-page tokens (an
in-trial check's spoken instruction for its page, a slider slot's own audio or a check slot's clip), the
sound check's spoken number made on the fly (study/checks.py),
the page's own scripts and styles (static/) and three.js from the npm install, both under versioned URLs.
View functions: participant.media, .sound_check_audio and .vendor_three are registered by
study/participant.py, the `static` endpoint by study/__init__.py.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from flask import Response, abort, current_app, request, send_file, send_from_directory, url_for
from sqlalchemy import or_, select
from werkzeug.security import safe_join

from study.checks import number_wav
from study.context import visit
from study.models import Stimulus, Trial, TrialSlot

MEDIA_TOKEN_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
VIDEO_MIMETYPES = {"mp4": "video/mp4", "webm": "video/webm"}
STIMULUS_MAX_AGE_S = 3600
# A versioned URL names one content for good (a deploy changes the version), so the browser may keep it a
# year and never revalidate; an unversioned or outdated URL gets the current file, revalidated each time.
IMMUTABLE_CACHE = "public, max-age=31536000, immutable"
REVALIDATE_CACHE = "no-cache"
# three.js minified by `npm ci` (package.json's postinstall: esbuild bundles build/three.module.js with the
# core it imports into one file); three 0.186 stopped shipping a minified build
THREE_MINIFIED_DIR = Path(".cache") / "gesturelab"
THREE_MINIFIED_MODULE = "build/three.module.min.js"


def send_stimulus(folder: Path, rel_path: str, mimetype: str) -> Response:
    """A stimulus file's bytes; no ETag or Last-Modified, which would let a page tell the files apart."""
    path = safe_join(str(folder), rel_path)
    if path is None or not Path(path).is_file():
        current_app.logger.error("stimulus file %s is missing under %s", rel_path, folder)
        abort(404)
    response = Response(Path(path).read_bytes(), mimetype=mimetype)
    # no-transform: sent as stored, never compressed (by the app or a proxy): compressed sizes differ by
    # condition (a predicted BVH compresses worse than its original), which would let a page tell them apart
    response.headers["Cache-Control"] = f"private, max-age={STIMULUS_MAX_AGE_S}, no-transform"
    if mimetype in VIDEO_MIMETYPES.values():
        # a <video> asks for byte ranges (to start, and to seek); still no validator that tells files apart
        response.make_conditional(request, accept_ranges=True, complete_length=response.content_length)
    return response


def sound_check_audio():
    """GET /p/sound-check.wav: the participant's current sound-check number, spoken in their language (the
    URL and the page never carry the number itself)."""
    v = visit(live=False)
    wav = number_wav(
        v.study.stimuli_dir, v.study.checks, v.participant.language, v.participant.sound_check_number
    )
    response = Response(wav, mimetype="audio/wav")
    response.headers["Cache-Control"] = "no-store, no-transform"
    return response


def stimulus_mimetype(stimulus: Stimulus) -> str:
    """A motion as text (BVH); a video by its container."""
    return VIDEO_MIMETYPES[stimulus.container] if stimulus.kind == "video" else "text/plain"


def media(token: str):
    """GET /m/<token>: a page's audio, motion or video file by its opaque token, only for the session owning
    it."""
    if not MEDIA_TOKEN_RE.fullmatch(token):
        abort(404)  # not a token the app hands out (secrets.token_urlsafe): no query for it
    v = visit(live=False)
    row = v.session.execute(
        select(TrialSlot)
        .join(Trial)
        .where(
            or_(TrialSlot.media_token == token, TrialSlot.audio_token == token),
            Trial.participant_pk == v.participant.id,
        )
    ).scalar_one_or_none()
    if row is not None and row.media_token == token:
        return send_stimulus(v.study.stimuli_dir, row.stimulus.path, stimulus_mimetype(row.stimulus))
    if row is not None:  # a slider slot's own audio: a check's spoken clip, or the segment's speech
        if row.check_id is not None:
            check = v.study.definition.check(row.check_id)
            clip = v.study.checks.clip(check.clip, v.participant.language)
            return send_stimulus(v.study.stimuli_dir, clip.path, "audio/wav")
        return send_stimulus(v.study.stimuli_dir, row.trial.utterance.audio_path, "audio/wav")
    trial_row = v.session.scalars(
        select(Trial).where(Trial.audio_token == token, Trial.participant_pk == v.participant.id)
    ).one_or_none()
    if trial_row is None:
        abort(404)
    if trial_row.check_id is not None:
        check = v.study.definition.check(trial_row.check_id)
        clip = v.study.checks.clip(check.clip, v.participant.language)
        return send_stimulus(v.study.stimuli_dir, clip.path, "audio/wav")
    return send_stimulus(v.study.stimuli_dir, trial_row.utterance.audio_path, "audio/wav")


def tree_version(root: Path) -> str:
    """A short digest of every file under `root` (relative names and bytes): the version in its URLs."""
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()[:16]


def _cache_for(response: Response, version: str, current: str) -> Response:
    """Immutable for the current version; revalidated for any other URL and while debugging (files change)."""
    immutable = version == current and not current_app.debug
    response.headers["Cache-Control"] = IMMUTABLE_CACHE if immutable else REVALIDATE_CACHE
    return response


def static_file(version: str, filename: str):
    """GET /static/<version>/<path>: a file of static/ (study.css, the player's modules). Relative imports
    between the player's modules keep the version, so one deploy changes every URL at once."""
    response = send_from_directory(current_app.config["STATIC_DIR"], filename)
    return _cache_for(response, version, current_app.config["STATIC_VERSION"])


def three_build(vendor_dir: str | Path) -> tuple[str, str]:
    """(installed three.js version, the module the page imports): the minified build `npm ci` made, else the
    unminified one; the version is "missing" without node_modules/three (every vendor URL then 404s)."""
    package = Path(vendor_dir) / "three" / "package.json"
    if not package.is_file():
        return "missing", "build/three.module.js"
    version = str(json.loads(package.read_text())["version"])
    if three_minified_path(vendor_dir, version).is_file():
        return version, THREE_MINIFIED_MODULE
    return version, "build/three.module.js"


def three_minified_path(vendor_dir: str | Path, version: str) -> Path:
    """Where `npm ci` leaves the minified three.js of `version` (package.json, scripts.build:three)."""
    return Path(vendor_dir) / THREE_MINIFIED_DIR / f"three-{version}" / THREE_MINIFIED_MODULE


def vendor_urls() -> dict[str, str]:
    """The page's import map: three.js and its addons under URLs versioned with the installed three."""
    version, module = current_app.config["THREE_VERSION"], current_app.config["THREE_MODULE"]
    return {
        "three": url_for("participant.vendor_three", filename=f"{version}/{module}"),
        "three/addons/": url_for("participant.vendor_three", filename=f"{version}/examples/jsm/"),
    }


def vendor_three(filename: str):
    """GET /vendor/three/<version>/<path>: three.js from the npm install (node_modules/three, and its minified
    build), joined safely; 404 outside it. A path without the installed version is served too, revalidated."""
    vendor_dir = Path(current_app.config["VENDOR_DIR"])
    current = current_app.config["THREE_VERSION"]
    version, _, rest = filename.partition("/")
    if version != current:
        version, rest = "", filename
    if rest == THREE_MINIFIED_MODULE:
        path = three_minified_path(vendor_dir, current)
    else:
        path = safe_join(str(vendor_dir / "three"), rest)
    if path is None or not Path(path).is_file():
        abort(404)
    mimetype = "text/javascript" if rest.endswith(".js") else None
    return _cache_for(send_file(path, mimetype=mimetype), version, current)
