"""What the browser tests share: chromium (its path and flags, launched or the test skipped), the checkout's
static files and three.js served by request interception, the researcher's login, and the trial pages'
templates (templates/trial.html, sliders.html, pairwise.html) rendered by a bare Flask app with a page config
of the test's own, served to chromium with a stand-in backend that records what the page sends and answers as
the test says: the pages' behaviour against the contract of docs/study.md ("The trial pages") without a study
database. The live-server tests run the same pages on the study app itself.
"""

from __future__ import annotations

import io
import json
import mimetypes
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest
import soundfile as sf
from flask import Flask, render_template
from markupsafe import Markup
from playwright.sync_api import Browser, sync_playwright

from generator.render_page import CHROMIUM
from generator.render_page import CHROMIUM_ARGS as RENDER_ARGS
from study.auth import DEFAULT_USERNAME

REPO = Path(__file__).resolve().parents[2]
THREE_DIR = REPO / "node_modules" / "three"
ARTIFACTS = REPO / "test-artifacts"
# The render's headless chromium (WebGL through ANGLE's software rasteriser, off the network), and sound that
# starts without a gesture in the page, so that a test's first press plays at once.
CHROMIUM_ARGS = [*RENDER_ARGS, "--autoplay-policy=no-user-gesture-required"]
ORIGIN = "http://pages.test"
IMPORT_MAP = {
    "imports": {
        "three": "/vendor/three/build/three.module.js",
        "three/addons/": "/vendor/three/examples/jsm/",
    }
}
SLIDER_BANDS = ((0, 20, "Bad"), (21, 40, "Poor"), (41, 60, "Fair"), (61, 80, "Good"), (81, 100, "Excellent"))
# The pages' texts (the study app's come from study/i18n.py in the participant's language); the test's own.
TEXTS = {
    "playing": "Playing…",
    "play_again": "Play again",
    "listen_to_end": "Please listen to the end before answering.",
    "saving": "Saving…",
    "save_failed_retrying": "Saving failed; trying again.",
    "answer_all": "Please answer every question.",
    "audio_blocked": "Your browser blocked the sound. Please press play again.",
    "load_failed": "This page could not be loaded; please reload it.",
    "rate_all": "Please set every slider before continuing.",
    "listen_each": "Play each animation to the end to unlock its slider.",
    "choose_all": "Please choose an answer for every question.",
    "screen_too_small": "Your window is {width} x {height}; this study needs {min_width} x {min_height}.",
    "noscript": "This study needs JavaScript.",
}
LIMITS = {
    "event_types": [
        "play",
        "pause",
        "ended",
        "replay",
        "visibility_hidden",
        "visibility_visible",
        "load_error",
    ],
    "max_events_per_batch": 200,
}


@contextmanager
def launched_chromium(*, artifacts: Path | None = None) -> Iterator[Browser]:
    """Debian's chromium with CHROMIUM_ARGS for a test module (`artifacts`: its screenshots' folder, made
    here); the module is skipped, naming what to install, where chromium or three.js is absent."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is absent: `make system-packages` installs Debian's chromium")
    if not (THREE_DIR / "build" / "three.module.js").exists():
        pytest.skip(f"{THREE_DIR} is absent: `npm ci` (or `make node-env`) installs three.js")
    if artifacts is not None:
        artifacts.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def serve_checkout_file(route, path: str) -> bool:
    """Answer `route` with the checkout's file for a /static/ or /vendor/three/ `path` (404 when there is
    none); False, answering nothing, for any other path."""
    if path.startswith("/static/"):
        file = REPO / "static" / path.removeprefix("/static/")
    elif path.startswith("/vendor/three/"):
        file = THREE_DIR / path.removeprefix("/vendor/three/")
    else:
        return False
    if not file.is_file():
        route.fulfill(status=404, body="not found")
        return True
    kind = "text/javascript" if file.suffix == ".js" else mimetypes.guess_type(file.name)[0] or "text/plain"
    route.fulfill(status=200, content_type=kind, body=file.read_bytes())
    return True


def researcher_page(context, server, path: str):
    """A new tab of `context` on the study app's researcher page `path`, through the login form (which brings
    the researcher back to the page asked for)."""
    page = context.new_page()
    page.goto(f"{server.url}{path}")
    page.fill("#username", DEFAULT_USERNAME)
    page.fill("#password", server.app.config["RESEARCHER_PASSWORD"])
    with page.expect_navigation():
        page.click("form button[type=submit]")
    return page


def in_viewport(box: dict | None, width: int, height: int) -> bool:
    """Whether an element's bounding box lies wholly inside a window of width x height CSS pixels."""
    return (
        box is not None
        and box["x"] >= 0
        and box["y"] >= 0
        and box["x"] + box["width"] <= width + 0.5
        and box["y"] + box["height"] <= height + 0.5
    )


def texts() -> dict[str, str]:
    return dict(TEXTS)


# A small upper body (name, parent, offset in cm) whose arms swing: enough for the humanoid to build on.
SKELETON = (
    ("Hips", -1, (0, 95, 0)), ("Spine", 0, (0, 12, 0)), ("Chest", 1, (0, 15, 0)), ("Neck", 2, (0, 20, 0)),
    ("Head", 3, (0, 10, 0)), ("LeftArm", 2, (16, 15, 0)), ("LeftForeArm", 5, (28, 0, 0)),
    ("RightArm", 2, (-16, 15, 0)), ("RightForeArm", 7, (-28, 0, 0)), ("LeftUpLeg", 0, (9, -5, 0)),
    ("LeftLeg", 9, (0, -42, 0)), ("RightUpLeg", 0, (-9, -5, 0)), ("RightLeg", 11, (0, -42, 0)),
)  # fmt: skip
FPS = 30
SR = 16000


def bvh_text(duration_s: float, *, seed: int) -> str:
    """A BVH of `duration_s` seconds at FPS on SKELETON, its arms swinging at a speed of its seed."""
    children = {
        i: [j for j, (_, parent, _) in enumerate(SKELETON) if parent == i] for i in range(len(SKELETON))
    }
    lines: list[str] = ["HIERARCHY"]

    def joint(i: int, pad: str) -> None:
        name, parent, (x, y, z) = SKELETON[i]
        lines.extend(
            [f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {name}", f"{pad}{{", f"{pad}  OFFSET {x} {y} {z}"]
        )
        channels = "6 Xposition Yposition Zposition" if parent < 0 else "3"
        lines.append(f"{pad}  CHANNELS {channels} Zrotation Xrotation Yrotation")
        for child in children[i]:
            joint(child, pad + "  ")
        if not children[i]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 -8 0", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(0, "")
    n_frames = round(duration_s * FPS) + 1
    t_s = np.arange(n_frames)[:, None] / FPS
    rng = np.random.default_rng(seed)
    amplitude_deg = np.full((1, 3 * len(SKELETON)), 4.0)
    amplitude_deg[0, 15:27] = 45.0  # the arms' four joints gesture; the rest of the body barely moves
    rotations = amplitude_deg * np.sin(
        2 * np.pi * rng.uniform(0.5, 1.5, (1, 3 * len(SKELETON))) * t_s
    )  # (F, 3J)
    root = np.hstack([np.zeros((n_frames, 1)), np.full((n_frames, 1), 95.0), np.zeros((n_frames, 1))])
    rows = io.StringIO()
    np.savetxt(rows, np.hstack([root, rotations]), fmt="%.3f")
    lines.extend(["MOTION", f"Frames: {n_frames}", f"Frame Time: {1 / FPS:.6f}"])
    return "\n".join(lines) + "\n" + rows.getvalue()


def wav_bytes(duration_s: float, *, freq_hz: float = 220.0) -> bytes:
    """A soft tone of `duration_s` seconds, 16-bit mono PCM WAV."""
    t_s = np.arange(round(duration_s * SR)) / SR
    buffer = io.BytesIO()
    sf.write(buffer, (0.2 * np.sin(2 * np.pi * freq_hz * t_s)).astype(np.float32), SR, format="WAV",
             subtype="PCM_16")  # fmt: skip
    return buffer.getvalue()


def _app() -> Flask:
    app = Flask("page_harness", template_folder=str(REPO / "templates"), static_folder=str(REPO / "static"))

    @app.context_processor
    def helpers() -> dict[str, object]:
        return {
            "t": lambda key, **values: TEXTS[key].format(**values),
            "csrf_token": lambda: "harness-token",
            "player_module_urls": lambda: [],
        }

    return app


def render(template: str, **context: object) -> str:
    """`template` as the study app would render it, with the context given (its config included)."""
    app = _app()
    with app.test_request_context("/"):
        sizes = {"min_width": 1024, "min_height": 600}
        return render_template(template, import_map=IMPORT_MAP, module_urls=[], **sizes, **context)


def _common(protocol: str) -> dict:
    """The config keys every page of the harness has, for `protocol`'s page."""
    return {
        "protocol": protocol,
        "figure": "humanoid",
        "trial_index": 0,
        "n_trials": 1,
        "page": 1,
        "n_pages": 1,
        "submit_url": "/p/trial/0",
        "events_url": "/p/trial/0/events",
        "csrf_token": "harness-token",
        "lang": "en",
        "text": texts(),
        "phrases": {},
        "limits": {**LIMITS, "slot_required": False},
        "prefetch": None,
        "preview": False,
    }


def sliders_context(slots: list[dict], *, question: str = "How human-like does the gesture motion appear?"):
    """The slider page's config and template variables for `slots` (each with slot, kind and its URLs)."""
    config = {
        **_common("sliders"),
        "audio": any(slot.get("audio_url") for slot in slots),
        "question": {"id": "human-likeness", "text": question},
        "scale": {"min": 0, "max": 100, "step": 1,
                  "bands": [{"min": lo, "max": hi, "label": label} for lo, hi, label in SLIDER_BANDS]},
        "slots": [{"motion_url": None, "audio_url": None, "video_url": None, "listened": False, "value": None,
                   **slot} for slot in slots],
        "value_url": "/p/trial/0/value",
        "limits": {**LIMITS, "slot_required": True, "slots": [s["slot"] for s in slots]},
    }  # fmt: skip
    names = [slot["slot"] for slot in slots]
    return {
        "config": config,
        "heading": "Page 1 of 1",
        "question": ("human-likeness", question, Markup.escape(question)),
        "bands": [(lo, hi, Markup.escape(label)) for lo, hi, label in SLIDER_BANDS],
        "slots": names,
        "slot_labels": {name: f"Video {k + 1}" for k, name in enumerate(names)},
        "play_label": "Play",
        "submit_label": "Next",
        "conditions": None,
    }


SUCCESS = {
    "events": (204, None),
    "value": (200, {"status": "stored"}),
    "submit": (200, {"status": "saved", "next_url": "/p/end"}),
}


@dataclass
class Backend:
    """The stand-in study server: the page, the checkout's static files and three.js, the media by name, and
    the POSTs recorded in order, each answered by `reply(kind, body)` -> (status, body) (default: success)."""

    html: str
    media: dict[str, tuple[bytes, str]]
    reply: Callable[[str, dict], tuple[int, dict | None]] | None = None
    posts: list[tuple[str, dict]] = field(default_factory=list)

    def events(self) -> list[dict]:
        return [event for kind, body in self.posts if kind == "events" for event in body["events"]]

    def handle(self, route) -> None:
        request = route.request
        path = urlparse(request.url).path
        if request.method == "POST":
            kind = {"/p/trial/0/events": "events", "/p/trial/0/value": "value", "/p/trial/0": "submit"}[path]
            body = json.loads(request.post_data or "{}")
            self.posts.append((kind, body))
            status, reply = self.reply(kind, body) if self.reply else (None, None)
            if status is None:
                status, reply = SUCCESS[kind]
            if reply is None:
                route.fulfill(status=status, body="")
            else:
                route.fulfill(status=status, content_type="application/json", body=json.dumps(reply))
            return
        if path == "/":
            route.fulfill(status=200, content_type="text/html", body=self.html)
        elif path == "/p/end":
            route.fulfill(status=200, content_type="text/html", body="<!doctype html><p id=end>end</p>")
        elif path.startswith("/m/") and path[3:] in self.media:
            data, kind = self.media[path[3:]]
            route.fulfill(
                status=200, content_type=kind, body=data, headers={"Content-Length": str(len(data))}
            )
        elif not serve_checkout_file(route, path):
            route.fulfill(status=404, body="not found")


def open_page(context, backend: Backend):
    """A new tab of `context` on the backend's page."""
    page = context.new_page()
    page.route(f"{ORIGIN}/**", backend.handle)
    page.goto(f"{ORIGIN}/")
    return page


POSITIONS = {
    2: ["left", "right"],
    3: ["left", "centre", "right"],
    4: ["left", "centre-left", "centre-right", "right"],
}
POSITION_LABELS = {"left": "Left", "centre": "Centre", "right": "Right", "centre-left": "Centre left",
                   "centre-right": "Centre right"}  # fmt: skip
AGREEMENT = ("Strongly disagree", "Disagree", "Somewhat disagree", "Neither", "Somewhat agree", "Agree",
             "Strongly agree")  # fmt: skip
PREFERENCE = ((2, "Clearly left"), (1, "Slightly left"), (0, "No preference"), (-1, "Slightly right"),
              (-2, "Clearly right"))  # fmt: skip
FORCED_CHOICE = ((1, "Left"), (-1, "Right"))


def side_by_side_context(
    stimuli: list[dict], *, audio_url: str | None, questions: tuple[str, ...] = ("Q1", "Q2")
):
    """The side-by-side trial's config and template variables: `stimuli` [{kind, url}] in screen order."""
    positions = POSITIONS[len(stimuli)]
    config = {
        **_common("side-by-side"),
        "positions": positions,
        "audio_url": audio_url,
        "motion_urls": [s["url"] for s in stimuli if s["kind"] == "motion"],
        "stimuli": [{"position": p, **s} for p, s in zip(positions, stimuli, strict=True)],
        "scale": {"min": 1, "max": 7, "labels": list(AGREEMENT)},
        "questions": [{"id": q, "text": f"Question {q}?"} for q in questions],
    }
    return {
        "config": config,
        "heading": "Page 1 of 1",
        "positions": positions,
        "position_labels": {p: POSITION_LABELS[p] for p in positions},
        "questions": [(q, f"Question {q}?", Markup.escape(f"Question {q}?")) for q in questions],
        "scale": [(k + 1, Markup.escape(label)) for k, label in enumerate(AGREEMENT)],
        "play_label": "Play",
        "submit_label": "Next",
        "conditions": None,
    }


def pairwise_context(stimuli: list[dict], *, audio_url: str | None, forced_choice: bool = False):
    """The pairwise page's config and template variables: two `stimuli` [{kind, url}], left then right."""
    positions = POSITIONS[2]
    choices = FORCED_CHOICE if forced_choice else PREFERENCE
    question = "Which character's gestures fit the speech better?"
    config = {
        **_common("pairwise"),
        "positions": positions,
        "audio_url": audio_url,
        "motion_urls": [s["url"] for s in stimuli if s["kind"] == "motion"],
        "stimuli": [{"position": p, **s} for p, s in zip(positions, stimuli, strict=True)],
        "questions": [{"id": "preference", "text": question}],
        "scale": {"min": -1 if forced_choice else -2, "max": 1 if forced_choice else 2,
                  "forced_choice": forced_choice,
                  "choices": [{"value": v, "label": label} for v, label in choices]},
    }  # fmt: skip
    return {
        "config": config,
        "heading": "Page 1 of 1",
        "questions": [("preference", question, Markup.escape(question))],
        "choices": [(v, Markup.escape(label)) for v, label in choices],
        "position_labels": {p: POSITION_LABELS[p] for p in positions},
        "play_label": "Play",
        "submit_label": "Next",
        "conditions": None,
    }
