"""Browser tests of the trial player (static/js/trial.js and its modules in static/js/player/) in Debian's
chromium, driven by Playwright.

Two parts: the player's modules in a page without a server (BVH loading, checked joint by joint against a
forward kinematics written here on every real file of ../shared/data/bvh, and the event log's limits), and
whole participant sessions and the researcher's preview on the live study app of tests/study/conftest.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlparse

import budoux
import numpy as np
import pytest
from page_harness import (
    ARTIFACTS,
    REPO,
    THREE_DIR,
    in_viewport,
    launched_chromium,
    researcher_page,
    serve_checkout_file,
)
from PIL import Image
from scipy.spatial.transform import Rotation
from sqlalchemy import select

from study.db import get_session
from study.design import ARRANGEMENTS
from study.models import Event, Participant, Trial
from study.testing import COMPLETION_CODE

pytestmark = pytest.mark.browser

VIEWPORT = {"width": 1280, "height": 900}


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with launched_chromium() as chromium:
        yield chromium


# ----------------------------------------------------------------------------------------------------------
# Part 1: the player's modules, in a page served from the checkout by request interception (no server).

HARNESS_ORIGIN = "http://player.test"
HARNESS_HTML = """<!doctype html><html><head><meta charset="utf-8">
<script type="importmap">{"imports": {"three": "/vendor/three/build/three.module.js",
  "three/addons/": "/vendor/three/examples/jsm/"}}</script></head><body></body></html>"""

# Pose every named joint at the given frames with the player's own Character (its mixer and its setTime).
POSE_JS = """async ({text, source, frames}) => {
  const { parseMotion } = await import('/static/js/player/bvh.js');
  const { Character } = await import('/static/js/player/stage.js');
  const motion = parseMotion(text, source);
  const character = new Character(motion);
  const joints = motion.bones.filter((bone) => bone.name !== '');
  const frameTimeS = motion.nFrames > 1 ? motion.durationS / (motion.nFrames - 1) : 0;
  const positions = frames.map((frame) => {
    character.setTime(frame * frameTimeS);
    return joints.map((bone) => bone.getWorldPosition(bone.position.clone()).toArray());
  });
  return { names: joints.map((bone) => bone.name), positions, nFrames: motion.nFrames, fps: motion.fps };
}"""

PARSE_ERROR_JS = """async ({text, source}) => {
  const { parseMotion } = await import('/static/js/player/bvh.js');
  try { parseMotion(text, source); } catch (error) { return `${error.name}: ${error.message}`; }
  return null;
}"""


def _serve_checkout(route) -> None:
    """Answer the harness page's requests from the checkout: the page, /static/ and /vendor/three/."""
    path = urlparse(route.request.url).path
    if path == "/":
        route.fulfill(status=200, content_type="text/html", body=HARNESS_HTML)
    elif not serve_checkout_file(route, path):
        route.fulfill(status=404, body="not found")


@pytest.fixture(scope="module")
def harness(browser) -> Iterator[object]:
    context = browser.new_context()
    page = context.new_page()
    page.route(f"{HARNESS_ORIGIN}/**", _serve_checkout)
    page.goto(f"{HARNESS_ORIGIN}/")
    yield page
    context.close()


def motion_rows(lines: list[str]) -> list[list[str]]:
    """The frame rows of a BVH motion section (the lines after "Frame Time:"), split into values."""
    time_line = next(i for i, line in enumerate(lines) if line.strip().startswith("Frame Time"))
    return [line.split() for line in lines[time_line + 1 :] if line.strip()]


def reference_positions(text: str, frames: list[int]) -> tuple[list[str], np.ndarray]:
    """World positions of every joint, (len(frames), J, 3), by BVH's rules as docs/player.md states them.

    Rotation channels compose intrinsically in the joint's own channel order; position channels replace the
    joint's offset on the axes they name. Written independently of the player, with scipy, as its oracle.
    """
    lines = text.splitlines()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    channels: list[list[str]] = []
    stack: list[int | None] = []  # joint index per open brace, None inside an End Site
    pending: int | None = None
    motion_at = 0
    for number, line in enumerate(lines):
        tokens = line.split()
        if not tokens:
            continue
        key = tokens[0].upper()
        if key == "MOTION":
            motion_at = number
            break
        if key in ("ROOT", "JOINT"):
            parents.append(stack[-1] if stack else -1)
            names.append(tokens[1])
            offsets.append(np.zeros(3))
            channels.append([])
            pending = len(names) - 1
        elif key == "END":
            pending = None
        elif key == "{":
            stack.append(pending)
        elif key == "}":
            stack.pop()
        elif key == "OFFSET" and stack[-1] is not None:
            offsets[stack[-1]] = np.array([float(v) for v in tokens[1:4]])
        elif key == "CHANNELS":
            channels[stack[-1]] = tokens[2:]
    data = np.array(motion_rows(lines[motion_at:]), dtype=np.float64)[frames]  # (F, C)
    n = len(frames)
    world_pos = np.zeros((n, len(names), 3))
    world_rot: list[Rotation] = []
    column = 0
    for j, joint_channels in enumerate(channels):
        local = np.repeat(offsets[j][None], n, axis=0)  # (F, 3)
        order, angles = "", []
        for channel in joint_channels:
            axis = "XYZ".index(channel[0].upper())
            if channel.endswith("position"):
                local[:, axis] = data[:, column]
            else:
                order += channel[0].upper()
                angles.append(data[:, column])
            column += 1
        rotation = Rotation.from_euler(order, np.stack(angles, axis=1), degrees=True) if order else None
        if rotation is None:
            rotation = Rotation.identity(n)
        if parents[j] < 0:
            world_pos[:, j] = local
            world_rot.append(rotation)
        else:
            world_pos[:, j] = world_pos[:, parents[j]] + world_rot[parents[j]].apply(local)
            world_rot.append(world_rot[parents[j]] * rotation)
    return names, world_pos


REAL_BVH = [
    "01_01.bvh",  # CMU, ZYX everywhere, 120 fps
    "10_kieks_0_96_96_1.bvh",  # 75 joints
    "AV_8Walk_Meredith_HVHA_Rep1.bvh",
    "biovision_example.bvh",  # tabs, blank lines, ZXY
    "bvh_test2.bvh",  # CRLF, YXZ
    "cmu_12_01_walk.bvh",
    "dataset-1_bye_normal_001.bvh",  # 6 channels on every joint, repeating the offsets
    "full_precision_frame_time.bvh",
    "rest.bvh",  # a single frame
    "rotation_first_root.bvh",  # root rotation before position, orders differ between joints
]


@pytest.mark.parametrize("name", REAL_BVH)
def test_player_poses_real_bvh_files_like_forward_kinematics(
    harness, shared_bvh_dir: Path, name: str
) -> None:
    text = (shared_bvh_dir / name).read_text()
    n_frames = len(motion_rows(text.splitlines()))
    frames = sorted({0, n_frames // 3, n_frames // 2, n_frames - 1})
    shown = harness.evaluate(POSE_JS, {"text": text, "source": name, "frames": frames})
    names, expected = reference_positions(text, frames)
    assert shown["nFrames"] == n_frames
    assert shown["names"] == names  # none of these files needs renaming
    got = np.array(shown["positions"])  # (F, J, 3)
    extent = np.ptp(expected.reshape(-1, 3), axis=0).max()
    error = np.abs(got - expected).max()
    assert error < 1e-4 * extent + 1e-4, (
        f"{name}: joints off by up to {error:.4g} (figure extent {extent:.4g})"
    )


def test_position_channels_on_every_joint_replace_the_offsets(harness, shared_bvh_dir: Path) -> None:
    # The Bandai-Namco file writes each offset again as position channels; adding them (BVHLoader's default)
    # would put the hips at twice their height. Its OFFSET of Hips is 93.9915 and frame 0 repeats it.
    name = "dataset-1_bye_normal_001.bvh"
    shown = harness.evaluate(
        POSE_JS, {"text": (shared_bvh_dir / name).read_text(), "source": name, "frames": [0]}
    )
    hips = shown["positions"][0][shown["names"].index("Hips")]
    assert hips[1] == pytest.approx(93.9915, abs=1e-3)


def _tiny_bvh(
    *, names: tuple[str, str] = ("Hips", "Arm"), rows: list[str] | None = None, frames: int = 2
) -> str:
    rows = rows if rows is not None else ["0 90 0 0 0 0 0 0 0", "0 90 0 0 0 0 45 0 0"]
    return (
        f"HIERARCHY\nROOT {names[0]}\n{{\n  OFFSET 0 0 0\n"
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        f"  JOINT {names[1]}\n  {{\n    OFFSET 10 0 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n"
        "    End Site\n    {\n      OFFSET 20 0 0\n    }\n  }\n}\n"
        f"MOTION\nFrames: {frames}\nFrame Time: 0.1\n" + "\n".join(rows) + "\n"
    )


def test_joint_names_that_three_reserves_still_animate(harness) -> None:
    # "mixamorig:Arm" would bind no bone in three.js unless renamed; the End Site must swing with it.
    text = _tiny_bvh(names=("mixamorig:Hips", "mixamorig:Arm"))
    shown = harness.evaluate(POSE_JS, {"text": text, "source": "colons.bvh", "frames": [0, 1]})
    assert shown["names"] == ["mixamorigHips", "mixamorigArm"]
    names, expected = reference_positions(text, [0, 1])
    np.testing.assert_allclose(np.array(shown["positions"]), expected, atol=1e-4)
    assert expected[1, 1, 1] > expected[0, 1, 1] - 1e-9  # the root turns, so the arm's joint moves up


BAD_BVH = [
    (
        _tiny_bvh(rows=["0 90 0 0 0 0 0 0 0", "0 90 0 0 0 0 45 0"]),
        "bad.bvh:20: frame 1 has 8 values, the header declares 9 channels",
    ),
    (_tiny_bvh(frames=3), "bad.bvh: the header declares 3 frames and 2 frame rows follow"),
    (_tiny_bvh(rows=["0 90 0 0 0 0 0 0 0", "0 90 0 0 0 0 abc 0 0"]), "bad.bvh:20: frame 1 holds a value"),
    (_tiny_bvh(names=("Hips", "Hips")), 'bad.bvh:6: joint name "Hips" repeats the one on line 2'),
    (
        _tiny_bvh().replace(
            "Zrotation Xrotation Yrotation\n    End", "Zrotation Xrotation Wrotation\n    End"
        ),
        'bad.bvh:9: unknown channel "Wrotation"',
    ),
    (_tiny_bvh().replace("CHANNELS 3", "CHANNELS 4"), "bad.bvh:9: CHANNELS declares 4 channels and names 3"),
    (_tiny_bvh().replace("HIERARCHY", "HIERARCY"), "bad.bvh:1: expected HIERARCHY"),
    (
        _tiny_bvh().replace("Frame Time: 0.1", "Frame Time: 0"),
        'bad.bvh:18: expected "Frame Time: seconds" above 0',
    ),
    (_tiny_bvh().split("MOTION")[0], "bad.bvh: the file ends inside the header"),
]


@pytest.mark.parametrize(("text", "message"), BAD_BVH)
def test_bad_bvh_is_refused_naming_line_and_numbers(harness, text: str, message: str) -> None:
    error = harness.evaluate(PARSE_ERROR_JS, {"text": text, "source": "bad.bvh"})
    assert error is not None, "the player accepted a broken file"
    assert error.startswith("MotionError: ")
    assert message in error


# The event log with stand-ins for the network: fetch never answers (so the queue builds up behind the one
# request in flight) and sendBeacon records what it is given. Returns each request, in order, or the error.
EVENT_LOG_JS = """async ({limits, types}) => {
  const { EventLog } = await import('/static/js/player/events.js');
  const requests = [];
  const pageFetch = window.fetch;
  const pageBeacon = navigator.sendBeacon;
  window.fetch = (url, init) => {
    requests.push({ via: 'fetch', url, body: JSON.parse(init.body) });
    return new Promise(() => {});
  };
  navigator.sendBeacon = (url, blob) => {
    requests.push({ via: 'beacon', url, blob });
    return true;
  };
  try {
    const log = new EventLog('/p/trial/0/events', 'token', limits);
    types.forEach((type, k) => log.log(type, k / 10));
    log.beacon();
  } catch (error) {
    return `${error.name}: ${error.message}`;
  } finally {
    window.fetch = pageFetch;
    navigator.sendBeacon = pageBeacon;
  }
  for (const request of requests) {
    if (request.blob) request.body = JSON.parse(await request.blob.text());
    delete request.blob;
  }
  return requests;
}"""
# The log takes whatever names the config lists; these are the test's own, not a copy of the server's list.
LOGGED_TYPES = ["play", "pause", "ended", "replay", "visibility_hidden", "visibility_visible"]


def test_event_log_sends_batches_no_larger_than_the_servers_limit(harness) -> None:
    types = ["play", "visibility_hidden", "pause", "visibility_visible", "play", "ended", "replay"]
    limits = {"event_types": LOGGED_TYPES, "max_events_per_batch": 2}
    requests = harness.evaluate(EVENT_LOG_JS, {"limits": limits, "types": types})
    # The first play leaves at once, alone, by fetch (the server times listening by its arrival); the rest
    # wait behind that request in flight and leave by beacon, two at a time.
    assert [(r["via"], len(r["body"]["events"])) for r in requests] == [
        ("fetch", 1),
        ("beacon", 2),
        ("beacon", 2),
        ("beacon", 2),
    ]
    assert [e["type"] for r in requests for e in r["body"]["events"]] == types  # each once, in order
    assert [e["audio_time_s"] for r in requests for e in r["body"]["events"]] == [k / 10 for k in range(7)]
    assert {r["url"] for r in requests} == {"/p/trial/0/events"}
    assert [r["body"].get("csrf_token") for r in requests] == [None, "token", "token", "token"]


# The event log against a server that fails its first answer (503) and then takes every batch: `drain` must
# wait for the retry (the answers are sent after the events) and report the queue empty.
EVENT_DRAIN_JS = """async ({limits}) => {
  const { EventLog } = await import('/static/js/player/events.js');
  const statuses = [503];
  const sent = [];
  const pageFetch = window.fetch;
  window.fetch = async (url, init) => {
    const status = statuses.shift() ?? 204;
    sent.push({ status, types: JSON.parse(init.body).events.map((e) => e.type) });
    return new Response(null, { status });
  };
  try {
    const log = new EventLog('/p/trial/0/events', 'token', limits);
    log.log('visibility_hidden', 0);  // batched: waits for company
    const before = sent.length;
    log.log('ended', 2.5);  // leaves at once, with what waits
    const drained = await log.drain(5000);
    return { before, drained, sent, queued: log.queue.length };
  } finally {
    window.fetch = pageFetch;
  }
}"""


def test_event_log_sends_ends_at_once_and_drains_through_a_retry(harness) -> None:
    got = harness.evaluate(
        EVENT_DRAIN_JS, {"limits": {"event_types": LOGGED_TYPES, "max_events_per_batch": 8}}
    )
    assert got["before"] == 0, "a visibility event alone must wait for a batch"
    assert got["drained"] is True and got["queued"] == 0
    assert got["sent"] == [
        {"status": 503, "types": ["visibility_hidden", "ended"]},
        {"status": 204, "types": ["visibility_hidden", "ended"]},
    ]


@pytest.mark.parametrize(
    ("limits", "types", "message"),
    [
        (None, [], "Error: #trial-config limits: missing (got null)"),
        (
            {"max_events_per_batch": 200},
            [],
            "Error: #trial-config limits.event_types: must be a non-empty list of names, got undefined",
        ),
        (
            {"event_types": LOGGED_TYPES, "max_events_per_batch": 0},
            [],
            "Error: #trial-config limits.max_events_per_batch: must be a whole number >= 1, got 0",
        ),
        (
            {"event_types": ["play", "ended"], "max_events_per_batch": 200},
            ["pause"],
            'Error: event type "pause" is not one the server takes: play, ended',
        ),
    ],
)
def test_event_log_refuses_missing_limits_and_unknown_types(harness, limits, types, message: str) -> None:
    error = harness.evaluate(EVENT_LOG_JS, {"limits": limits, "types": types})
    assert isinstance(error, str), f"the event log accepted limits {limits} and types {types}: {error}"
    assert error.startswith(message)


# ----------------------------------------------------------------------------------------------------------
# Part 2: participant sessions and the researcher's preview on the live study app.

CONDITION_NAMES = ("original", "predicted", "mismatched")
POSITIONS = ("left", "centre", "right")
QUESTIONS = ("Q1", "Q2", "Q3")
DEFINITION = json.loads((REPO / "study" / "definitions" / "paper.json").read_text())
# After every animation frame the page runs (counted in `window.__ticks`), record the player's state with the
# audio context's own clock, read at that moment. `window.__holdAt = t` hides the page (as a tab switch does)
# in the first frame at audio time >= t: done in the page, because a round trip through Playwright can take
# longer than a clip here.
SAMPLER_JS = """
window.__samples = [];
window.__ticks = 0;
window.__holdAt = null;
window.__contexts = [];
const PageAudioContext = window.AudioContext;
window.AudioContext = class extends PageAudioContext {
  constructor(options) {
    super(options);
    window.__contexts.push(this);
  }
};
window.__setHidden = (hidden) => {
  if (hidden) {
    Object.defineProperty(document, 'visibilityState', { value: 'hidden', configurable: true });
    Object.defineProperty(document, 'hidden', { value: true, configurable: true });
  } else {
    delete document.visibilityState;
    delete document.hidden;
  }
  document.dispatchEvent(new Event('visibilitychange'));
};
const afterFrame = () => {
  const state = window.trialState;
  if (!state || !state.loaded) return;
  const contextTime = window.__contexts[0].currentTime;
  window.__samples.push({ ...state, contextTime, contextReadMs: performance.now() });
  if (window.__holdAt !== null && state.audioTime >= window.__holdAt && !state.ended) {
    window.__holdAt = null;
    window.__setHidden(true);
  }
};
const pageRequestAnimationFrame = window.requestAnimationFrame.bind(window);
window.requestAnimationFrame = (callback) => pageRequestAnimationFrame((timestamp) => {
  callback(timestamp);
  window.__ticks += 1;
  afterFrame();
});
"""
# Scene background of the viewports (STAGE_STYLE.background in static/js/player/stage.js); figure pixels are
# far from it.
STAGE_BACKGROUND_RGB = np.array([0xE4, 0xE4, 0xE2])


def expected_rating(trial_index: int, position: str, question: str) -> int:
    """The answer the test gives: every value 1..7 occurs, and each answer is tied to its trial and slot."""
    return 1 + (trial_index * 9 + POSITIONS.index(position) * 3 + QUESTIONS.index(question)) % 7


# A joint travelling this fraction of the figure's height moves it by about a pixel on the test's canvas.
VISIBLE_TRAVEL = 0.005


def joint_travel(text: str, times_s: tuple[float, float]) -> float:
    """How far the farthest-moving joint of a BVH motion travels between two times, as a fraction of the
    figure's height (the forward kinematics above, at the frames nearest those times)."""
    lines = text.splitlines()
    frame_time_s = float(next(line for line in lines if line.strip().startswith("Frame Time")).split(":")[1])
    n_frames = len(motion_rows(lines))
    frames = [min(round(t / frame_time_s), n_frames - 1) for t in times_s]
    _, positions = reference_positions(text, frames)  # (2, J, 3)
    height = np.ptp(positions[0, :, 1])
    return float(np.linalg.norm(positions[1] - positions[0], axis=1).max() / height)


def figure_pixels(png: bytes) -> tuple[np.ndarray, list[int]]:
    """The canvas screenshot as (H, W, 3) and, per third (left, centre, right), its figure pixels."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)
    figure = np.abs(rgb - STAGE_BACKGROUND_RGB).max(axis=2) > 80  # (H, W); the grid lines stay below this
    thirds = np.array_split(np.arange(rgb.shape[1]), 3)
    return rgb, [int(figure[:, columns].sum()) for columns in thirds]


def start_participant(context, live_server):
    """Entry, consent, instructions and the sound check (the spoken number, read from the participant's row as
    someone hearing it would type it); returns the first trial's page."""
    base_url = live_server.url
    page = context.new_page()
    page.goto(f"{base_url}/")
    page.check("input[name=consent]")
    with page.expect_navigation():
        page.click("#consent-form button[type=submit]")
    assert "/p/instructions" in page.url
    wav = page.request.get(f"{base_url}/p/sound-check.wav")
    assert wav.ok and wav.headers["content-type"] == "audio/wav"
    page.fill("#sound-number", sound_check_number(live_server.app, participant_id(context, live_server.app)))
    with page.expect_navigation():
        page.click("form button[type=submit]")
    assert page.url.endswith("/p/trial/0"), page.url
    return page


def sound_check_number(app, public_id: str) -> str:
    """The number the participant's sound-check clip speaks."""
    with app.app_context():
        return (
            get_session()
            .scalars(select(Participant.sound_check_number).where(Participant.public_id == public_id))
            .one()
        )


def participant_id(context, app) -> str:
    """The study's participant id from the browser's session cookie (signed by the app)."""
    cookie = next(c for c in context.cookies() if c["name"] == app.config["SESSION_COOKIE_NAME"])
    return app.session_interface.get_signing_serializer(app).loads(cookie["value"])["participant"]


def radios_state(page) -> tuple[int, int]:
    """(number of rating radios, number of them disabled)."""
    return page.eval_on_selector_all(
        "fieldset.rating input[type=radio]",
        "inputs => [inputs.length, inputs.filter((i) => i.disabled).length]",
    )


def answer_with_mouse(page, trial_index: int, *, skip: tuple[str, str] | None = None) -> None:
    for position in POSITIONS:
        for question in QUESTIONS:
            if (position, question) == skip:
                continue
            group = f'fieldset[data-position="{position}"][data-question="{question}"]'
            page.click(
                f'{group} label:has(input[value="{expected_rating(trial_index, position, question)}"])'
            )


def answer_with_keyboard(page, trial_index: int) -> None:
    """Space checks the focused radio, ArrowRight moves the choice along the scale (native radio groups)."""
    for position in POSITIONS:
        for question in QUESTIONS:
            group = f'fieldset[data-position="{position}"][data-question="{question}"]'
            page.focus(f'{group} input[value="1"]')
            page.keyboard.press("Space")
            for _ in range(expected_rating(trial_index, position, question) - 1):
                page.keyboard.press("ArrowRight")
            assert page.eval_on_selector(f"{group} input:checked", "i => i.value") == str(
                expected_rating(trial_index, position, question)
            )


def check_sync(samples: list[dict], where: str, *, uninterrupted: bool) -> None:
    """Every drawn frame posed every mixer at the audio time, and that time is the audio context's clock."""
    frames = {s["frames"]: s for s in samples}  # one per drawn frame
    playing = [s for s in frames.values() if 0 < s["audioTime"] < s["durationS"]]
    assert len(playing) >= 3, f"{where}: only {len(playing)} frames drawn during playback"
    for s in frames.values():
        off = max(abs(m - s["audioTime"]) for m in s["mixerTimes"])
        assert off < 1e-6, (
            f"{where}: frame {s['frames']} has mixers {s['mixerTimes']} at audio {s['audioTime']}"
        )
    audio = np.array([s["audioTime"] for s in playing])
    assert np.all(np.diff(audio) >= 0), f"{where}: the audio clock went backwards"
    if not uninterrupted:
        return
    # Audio time minus the context's clock stays constant over a playback (the start time plus the latencies),
    # up to the audio callbacks' granularity (10-20 ms here). The context's clock is read after the frame was
    # drawn, so it is taken back by the drawing time. Wall time alone is no reference: under load the audio
    # thread itself falls behind, and the motion must follow the sound, not the wall clock.
    context_s = np.array([s["contextTime"] - (s["contextReadMs"] - s["clockReadMs"]) / 1000 for s in playing])
    spread = np.ptp(audio - context_s)
    assert spread < 0.04, f"{where}: audio time strays {spread:.3f} s from the audio context's clock"


def logged_events(app, public_id: str) -> dict[int, list[str]]:
    """The playback events the server stored for one participant, per trial index, in client-time order."""
    with app.app_context():
        rows = get_session().execute(
            select(Trial.trial_index, Event.type)
            .join(Event, Event.trial_pk == Trial.id)
            .join(Participant, Participant.id == Trial.participant_pk)
            .where(Participant.public_id == public_id)
            .order_by(Trial.trial_index, Event.t_client_ms)
        )
        events: dict[int, list[str]] = {}
        for trial_index, kind in rows:
            events.setdefault(trial_index, []).append(kind)
    return events


def wait_for_status(page, message: str, *, where: str = "submit-status") -> None:
    """Until the message line `where` (beside the submit button, or `status` beside play) says `message`."""
    page.wait_for_function("([id, m]) => document.getElementById(id).textContent === m", arg=[where, message])


def played_to_end(page) -> None:
    page.wait_for_function(
        "window.trialState.ended && window.trialState.audioTime === window.trialState.durationS",
        timeout=20_000,
    )


HOLD_TICKS = 24


def hold_and_shoot(
    page, at_s: float, stage_box: dict, *, artifact: Path | None = None
) -> tuple[float, bytes]:
    """Hide the page at audio time `at_s`, check that sound and motion stand still, screenshot, resume.

    Returns the audio time of the held frame and the canvas PNG.
    """
    page.evaluate(f"window.__holdAt = {at_s}")
    page.wait_for_function("document.visibilityState === 'hidden' && window.trialState.frames > 0")
    page.wait_for_function("document.getElementById('play').getAttribute('aria-disabled') === 'false'")
    held, held_context_s, held_ticks = page.evaluate(
        "[window.trialState, window.__contexts[0].currentTime, window.__ticks]"
    )
    # Give the player's frame loop HOLD_TICKS more frames (about 0.4 s at 60 Hz), each a chance to move the
    # pose; polled by timer, since Playwright's own rAF polling would run through the counting wrapper.
    page.wait_for_function("(n) => window.__ticks >= n", arg=held_ticks + HOLD_TICKS, polling=50)
    still, still_context_s = page.evaluate("[window.trialState, window.__contexts[0].currentTime]")
    assert not still["ended"], f"the clip ended before the hold at {at_s} s"
    assert still["audioTime"] == held["audioTime"] and still["mixerTimes"] == held["mixerTimes"], (
        f"the clock ran on while the page was hidden: {held['audioTime']} -> {still['audioTime']}"
    )
    assert still_context_s == held_context_s, (
        f"the sound ran on while the page was hidden: context {held_context_s} -> {still_context_s} s"
    )
    shot = page.screenshot(clip=stage_box)
    if artifact is not None:
        page.screenshot(path=artifact, full_page=True)
    page.evaluate("window.__setHidden(false)")
    page.click("#play")
    page.wait_for_function(f"window.trialState.audioTime > {still['audioTime']}")
    return still["audioTime"], shot


@pytest.mark.slow  # trains the demo model (tests/conftest.py `demo_run`) and plays 15 trials: minutes
def test_whole_session_plays_in_sync_locks_ratings_and_exports_135_answers(
    browser, demo_live_server, tmp_path: Path
) -> None:
    """A whole session on the generator's stimuli for the demo corpus (51 joints with fingers, 60 fps), with
    the definition's instructed-answer pages and its in-trial checks (trial pages like any other, whose speech
    asks for one answer to every question: here answered as asked)."""
    live_server = demo_live_server
    stimuli_dir = live_server.stimuli_dir
    ARTIFACTS.mkdir(exist_ok=True)
    manifest = json.loads((stimuli_dir / "manifest.json").read_text())
    duration_s = {u["utterance"]: u["duration_s"] for u in manifest["utterances"]}
    stimulus_files = [Path(s["path"]).name for s in manifest["stimuli"]]
    checks = {c["id"]: c["answer"] for c in DEFINITION["attention_checks"]}
    n_trials = DEFINITION["n_trials"]
    # the k-th in-trial check is trial page n_trials + k (study/definition.py trial_check_index)
    trial_checks = [c for c in DEFINITION["attention_checks"] if c.get("kind") == "trial"]
    assert trial_checks, "the paper definition has in-trial checks for this test to take"
    context = browser.new_context(viewport=VIEWPORT, screen=VIEWPORT)
    context.add_init_script(SAMPLER_JS)
    page = start_participant(context, live_server)
    ended_audio_s: dict[int, float] = {}
    checks_taken: list[str] = []
    trial_index = 0
    while True:
        if "/p/check/" in page.url:
            check_id = page.url.rsplit("/", 1)[1]
            page.click(f'label:has(input[name=answer][value="{checks[check_id]}"])')
            with page.expect_navigation():
                page.click("form button[type=submit]")
            continue
        if page.url.endswith("/p/end"):
            break
        page_index = int(urlparse(page.url).path.rsplit("/", 1)[1])
        if page_index >= n_trials:
            check = trial_checks[page_index - n_trials]
            take_in_trial_check(page, check, (*CONDITION_NAMES, *stimulus_files))
            checks_taken.append(check["id"])
            continue
        assert page_index == trial_index, page.url
        where = f"trial {trial_index}"
        html = page.content()
        assert not [w for w in (*CONDITION_NAMES, *stimulus_files) if w in html], (
            f"{where}: the page names a condition"
        )
        config = json.loads(page.text_content("#trial-config"))
        page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
        assert radios_state(page) == [63, 63], f"{where}: ratings unlocked before playback"
        assert page.is_disabled("#submit")
        if trial_index == 0:
            # Also warms up the screenshot machinery, whose first call takes seconds, longer than a clip.
            page.screenshot(path=ARTIFACTS / "trial-before-play.png", full_page=True)
            stage_box = page.locator("#stage").bounding_box()
            page.screenshot(clip=stage_box)
        if trial_index == 1:
            page.focus("#play")
            page.keyboard.press("Enter")
        else:
            page.click("#play")
        if trial_index == 0:
            # Two frames at two audio times, each held by hiding the page (which suspends sound and motion
            # together), so the screenshots do not race the clip on a slow machine.
            t_first, first = hold_and_shoot(page, 0.3, stage_box)
            assert radios_state(page) == [63, 63], f"{where}: ratings unlocked during the first playback"
            t_second, second = hold_and_shoot(
                page, t_first + 0.5, stage_box, artifact=ARTIFACTS / "trial-playing.png"
            )
            assert radios_state(page) == [63, 63], f"{where}: ratings unlocked during the first playback"
            rgb_a, counts_a = figure_pixels(first)
            rgb_b, counts_b = figure_pixels(second)
            assert min(counts_a) > 500 and min(counts_b) > 500, (
                f"figure pixels per third: {counts_a}, {counts_b}"
            )
            changed = np.abs(rgb_a - rgb_b).max(axis=2) > 40
            moved = [int(changed[:, cols].sum()) for cols in np.array_split(np.arange(changed.shape[1]), 3)]
            # Each figure that moves between the two times must be seen to move. The tiny model's predicted
            # motion can stand all but still (under 0.1% of the height for some utterances), so which thirds
            # must change is read off the files this trial shows, by the forward kinematics above.
            motions = [page.request.get(f"{live_server.url}{url}").text() for url in config["motion_urls"]]
            moves = [joint_travel(text, (t_first, t_second)) for text in motions]
            assert max(moves) > VISIBLE_TRAVEL, f"{where}: no motion moves between {t_first} and {t_second} s"
            for position, travel, n_changed in zip(POSITIONS, moves, moved, strict=True):
                assert travel <= VISIBLE_TRAVEL or n_changed > 200, (
                    f"{where}: the {position} figure's joints travel {travel:.3f} of its height between"
                    f" {t_first:.2f} s and {t_second:.2f} s, yet only {n_changed} pixels changed: {moved}"
                )
        played_to_end(page)
        assert radios_state(page) == [63, 0], f"{where}: ratings still locked after the end"
        assert page.is_enabled("#submit")
        samples = page.evaluate("window.__samples")
        check_sync(samples, where, uninterrupted=trial_index != 0)
        ended_audio_s[trial_index] = page.evaluate("window.trialState.audioTime")
        if trial_index == 1:
            answer_with_keyboard(page, trial_index)
        else:
            answer_with_mouse(page, trial_index, skip=("centre", "Q2") if trial_index == 0 else None)
        if trial_index == 0:
            page.click("#submit")
            # beside the button that was pressed, not beside play
            assert page.text_content("#submit-status") == config["text"]["answer_all"]
            assert page.text_content("#status") != config["text"]["answer_all"]
            focused = page.evaluate("[document.activeElement.name, document.activeElement.type]")
            assert focused == ["centre-Q2", "radio"]
            answer_with_mouse(page, trial_index)
            page.screenshot(path=ARTIFACTS / "trial-answered.png", full_page=True)
        with page.expect_navigation():
            if trial_index == 1:  # the whole trial by keyboard: play, answers, submit
                page.focus("#submit")
                page.keyboard.press("Enter")
            else:
                page.click("#submit")
        trial_index += 1

    assert trial_index == n_trials
    assert checks_taken == [c["id"] for c in sorted(trial_checks, key=lambda c: c["after_n_trials"])]
    assert page.text_content("#completion-code") == COMPLETION_CODE
    pid = participant_id(context, live_server.app)
    context.close()

    out = tmp_path / "ratings.csv"
    # `flask --app study export -o OUT.csv`, as the researcher runs it (the command pushes an app context).
    with live_server.app.app_context():
        result = live_server.app.test_cli_runner().invoke(args=["export", "-o", str(out)])
    assert result.exit_code == 0, result.output
    rows = [r for r in csv.DictReader(out.open(newline="")) if r["participant_id"] == pid]
    assert len(rows) == 135
    got = {(int(r["trial_index"]), r["position"], r["question"]): int(r["rating"]) for r in rows}
    assert got == {
        (i, p, q): expected_rating(i, p, q) for i in range(15) for p in POSITIONS for q in QUESTIONS
    }
    assert {r["excluded"] for r in rows} == {"false"}
    assert all(int(r["response_time_ms"]) > 0 for r in rows)
    # Playback was logged: a play and an end on every trial, the first trial's two holds as tab switches (and,
    # from Chromium, a last visibility_hidden as each page is left).
    events = logged_events(live_server.app, pid)
    for i in range(n_trials + len(trial_checks)):
        assert {"play", "ended"} <= set(events[i]), f"trial page {i}: events {events[i]}"
    holds = ["play", *["visibility_hidden", "pause", "visibility_visible", "play"] * 2]
    assert [e for e in events[0] if e != "ended"][: len(holds)] == holds, events[0]
    # The sound each trial played was its utterance's: it ended at that utterance's duration.
    utterance = {int(r["trial_index"]): r["utterance_id"] for r in rows}
    for i, t_end in ended_audio_s.items():
        assert t_end == pytest.approx(duration_s[utterance[i]], abs=1e-3), f"trial {i}"


SCREENS = [(1280, 800), (1024, 600)]  # a common laptop, and the smallest window the definition admits
LOCALES = {"ja": "ja-JP", "en": "en-US"}
# Where the lines of each visible text of the page break: its text and the offsets at which a new line starts,
# from the boxes of its characters (Range.getClientRects), so whatever the browser did is what is checked.
LINE_STARTS_JS = """(selector) => [...document.querySelectorAll(selector)]
  .filter((element) => element.getClientRects().length > 0 && element.textContent.trim() !== '')
  .map((element) => {
    const walker = document.createTreeWalker(element, NodeFilter.SHOW_TEXT);
    const range = document.createRange();
    let text = '';
    let lastTop = null;
    const starts = [];
    for (let node = walker.nextNode(); node !== null; node = walker.nextNode()) {
      for (let i = 0; i < node.length; i += 1) {
        range.setStart(node, i);
        range.setEnd(node, i + 1);
        const box = range.getClientRects()[0];
        if (box !== undefined && box.width > 0) {
          if (lastTop !== null && box.top > lastTop + box.height / 2) starts.push(text.length);
          lastTop = box.top;
        }
        text += node.data[i];
      }
    }
    return { text, starts };
  })"""


def phrase_boundaries(text: str) -> set[int]:
    """Offsets in `text` where a line may start: after white space, and between BudouX's Japanese phrases of
    each space-free run (the way the server cut it)."""
    parser = budoux.load_default_japanese_parser()
    allowed: set[int] = set()
    offset = 0
    for token in text.split(" "):
        at = offset
        for phrase in parser.parse(token) if token else []:
            allowed.add(at)
            at += len(phrase)
        offset += len(token) + 1
        allowed.add(offset)
    return allowed


@pytest.mark.parametrize("lang", list(LOCALES))
@pytest.mark.parametrize(("width", "height"), SCREENS, ids=[f"{w}x{h}" for w, h in SCREENS])
def test_the_whole_trial_fits_one_screen_and_japanese_breaks_between_phrases(
    browser, live_server, lang: str, width: int, height: int
) -> None:
    screen = {"width": width, "height": height}
    context = browser.new_context(viewport=screen, screen=screen, locale=LOCALES[lang])
    page = start_participant(context, live_server)
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    assert page.evaluate("document.documentElement.lang") == lang
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=ARTIFACTS / f"trial-{lang}-{width}x{height}.png")
    where = f"{lang} at {width}x{height}"
    assert page.is_hidden("#screen-warning"), f"{where}: the minimum window is reported too small"
    assert page.evaluate("document.documentElement.scrollHeight") <= height, f"{where}: the page scrolls"
    named = {"stage": "#stage", "play button": "#play", "submit button": "#submit"}
    outside = [
        name
        for name, selector in named.items()
        if not in_viewport(page.locator(selector).bounding_box(), width, height)
    ]
    radios = page.locator("fieldset.rating input[type=radio]")
    assert radios.count() == 63
    outside += [
        f"radio {k}" for k in range(63) if not in_viewport(radios.nth(k).bounding_box(), width, height)
    ]
    assert not outside, f"{where}: outside the window: {outside}"
    # Each position's groups sit under that position's third of the stage (its viewport), none on another.
    stage = page.locator("#stage").bounding_box()
    third = stage["width"] / 3
    for k, position in enumerate(POSITIONS):
        for question in QUESTIONS:
            box = page.locator(
                f'fieldset[data-position="{position}"][data-question="{question}"]'
            ).bounding_box()
            left, right = stage["x"] + k * third - 1, stage["x"] + (k + 1) * third + 1
            assert left <= box["x"] and box["x"] + box["width"] <= right, (
                f"{where}: {position} {question} spans x {box['x']:.0f}..{box['x'] + box['width']:.0f}, its"
                f" viewport {left:.0f}..{right:.0f}"
            )
    # Keyboard (document) order follows the eye: row by row, left to right.
    order = page.eval_on_selector_all(
        "fieldset.rating", "sets => sets.map((s) => `${s.dataset.question}-${s.dataset.position}`)"
    )
    assert order == [f"{q}-{p}" for q in QUESTIONS for p in POSITIONS]
    if lang == "ja":
        texts = page.evaluate(LINE_STARTS_JS, ".phrases")
        assert len(texts) >= 3 + 6 + 3, texts  # questions, the anchors, heading and buttons
        wrapped = [t for t in texts if t["starts"]]
        assert wrapped, f"{where}: no Japanese text wraps, so the check saw nothing"
        for t in texts:
            bad = [k for k in t["starts"] if k not in phrase_boundaries(t["text"])]
            assert not bad, f"{where}: {t['text']!r} breaks inside a phrase at {bad}: {t['starts']}"
    context.close()


def take_in_trial_check(page, check: dict, giveaways: tuple[str, ...]) -> None:
    """An in-trial attention check: a trial page like the others (nothing on it names the check), played to
    the end, every question answered as its speech asks."""
    where = f"in-trial check {check['id']}"
    html = page.content()
    named = [w for w in (check["id"], check["clip"], *giveaways) if w in html]
    assert not named, f"{where}: the page names {named}"
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    assert radios_state(page) == [63, 63], f"{where}: ratings unlocked before playback"
    page.click("#play")
    played_to_end(page)
    for position in POSITIONS:
        for question in QUESTIONS:
            group = f'fieldset[data-position="{position}"][data-question="{question}"]'
            page.click(f'{group} label:has(input[value="{check["answer"]}"])')
    with page.expect_navigation():
        page.click("#submit")


# Autoplay refused until the test allows it: what a browser does to sound that does not follow a user gesture.
BLOCKED_AUDIO_JS = """
window.__allowAudio = false;
const PageAudioContext = window.AudioContext;
window.AudioContext = class extends PageAudioContext {
  constructor(options) {
    super(options);
    this.suspend();
  }
  resume() {
    if (window.__allowAudio) return super.resume();
    return Promise.reject(new DOMException('playback needs a user gesture', 'NotAllowedError'));
  }
};
"""


def test_blocked_audio_says_so_and_plays_once_allowed(browser, live_server) -> None:
    context = browser.new_context(viewport=VIEWPORT, screen=VIEWPORT)
    context.add_init_script(BLOCKED_AUDIO_JS)
    page = start_participant(context, live_server)
    text = json.loads(page.text_content("#trial-config"))["text"]
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    page.click("#play")
    page.wait_for_function(
        f"document.getElementById('status').textContent === {json.dumps(text['audio_blocked'])}"
    )
    assert page.get_attribute("#play", "aria-disabled") == "false"  # the participant can try again
    assert page.evaluate("window.trialState.audioTime") == 0
    assert radios_state(page) == [63, 63]
    page.evaluate("window.__allowAudio = true")
    page.click("#play")
    played_to_end(page)
    assert radios_state(page) == [63, 0]
    context.close()


def test_submit_shows_refusals_and_retries_failures_keeping_the_answers(
    browser, live_server, tmp_path: Path
) -> None:
    context = browser.new_context(viewport=VIEWPORT, screen=VIEWPORT)
    page = start_participant(context, live_server)
    config = json.loads(page.text_content("#trial-config"))
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    page.click("#play")
    played_to_end(page)
    answer_with_mouse(page, 0)
    # The server's answers, in order: two refusals, a lost connection, a server error, then the real app.
    replies = ["listen", "refuse", "abort", "fail"]
    seen: list[str] = []

    def flaky(route) -> None:
        reply = replies.pop(0) if replies else "pass"
        seen.append(reply)
        if reply == "listen":
            route.fulfill(
                status=409,
                content_type="application/json",
                body='{"error": "play it to the end first", "code": "listen_first"}',
            )
        elif reply == "refuse":
            route.fulfill(
                status=409, content_type="application/json", body='{"error": "stored answers differ"}'
            )
        elif reply == "abort":
            route.abort("connectionreset")
        elif reply == "fail":
            route.fulfill(status=503, body="unavailable")
        else:
            route.continue_()

    page.route(f"{live_server.url}{config['submit_url']}", flaky)
    page.click("#submit")
    # beside the submit button, and the keyboard is taken to the button that helps
    wait_for_status(page, "play it to the end first")
    assert page.evaluate("document.activeElement.id") == "play"
    assert radios_state(page) == [63, 0]
    page.click("#submit")
    wait_for_status(page, "stored answers differ")
    assert radios_state(page) == [63, 0], "a refused submission must leave the answers editable"
    with page.expect_navigation(timeout=20_000):
        page.click("#submit")
        wait_for_status(page, config["text"]["save_failed_retrying"])
        assert radios_state(page) == [63, 63], "answers must stay locked while they are being saved"
        assert len(page.query_selector_all("fieldset.rating input:checked")) == 9, (
            "the answers left the screen"
        )
    assert page.url.endswith("/p/trial/1")
    assert seen == ["listen", "refuse", "abort", "fail", "pass"]
    pid = participant_id(context, live_server.app)
    context.close()
    out = tmp_path / "ratings.csv"
    with live_server.app.app_context():
        assert live_server.app.test_cli_runner().invoke(args=["export", "-o", str(out)]).exit_code == 0
    rows = [r for r in csv.DictReader(out.open(newline="")) if r["participant_id"] == pid]
    assert sorted((r["position"], r["question"], int(r["rating"])) for r in rows) == sorted(
        (p, q, expected_rating(0, p, q)) for p in POSITIONS for q in QUESTIONS
    )
    assert {r["trial_index"] for r in rows} == {"0"}


def transfer_sizes(page, urls: list[str]) -> list[int]:
    """Resource Timing's bytes over the network per fetch of `urls` (0 for a response from the HTTP cache)."""
    return page.evaluate(
        """(urls) => urls.flatMap((url) => performance.getEntriesByName(new URL(url, location.href).href)
          .filter((entry) => entry.responseEnd > 0).map((entry) => entry.transferSize))""",
        urls,
    )


def test_next_trials_files_are_prefetched_into_the_cache(browser, live_server) -> None:
    context = browser.new_context(viewport=VIEWPORT, screen=VIEWPORT)
    page = start_participant(context, live_server)
    config = json.loads(page.text_content("#trial-config"))
    upcoming = [config["prefetch"]["audio_url"], *config["prefetch"]["motion_urls"]]
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    page.click("#play")
    played_to_end(page)
    # Fetched while this trial plays, before anything asks for them.
    assert len(transfer_sizes(page, upcoming)) == 4
    answer_with_mouse(page, 0)
    with page.expect_navigation():
        page.click("#submit")
    assert page.url.endswith("/p/trial/1")
    following = json.loads(page.text_content("#trial-config"))
    assert [following["audio_url"], *following["motion_urls"]] == upcoming
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    sizes = transfer_sizes(page, upcoming)
    context.close()
    assert sizes == [0, 0, 0, 0], (
        f"transfer sizes {sizes}: the next trial's files were fetched again, not taken from the HTTP cache (a"
        " session cookie re-issued on every response, with Vary: Cookie, makes every prefetch a miss)"
    )


def test_player_files_are_minified_compressed_and_cached_for_good(browser, live_server) -> None:
    """three.js minified; scripts compressed and kept under versioned URLs; stimuli sent as stored."""
    context = browser.new_context(viewport=VIEWPORT, screen=VIEWPORT)
    seen: dict[str, dict[str, str]] = {}
    context.on(
        "response", lambda response: seen.setdefault(urlparse(response.url).path, response.all_headers())
    )
    page = start_participant(context, live_server)
    config = json.loads(page.text_content("#trial-config"))
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    imports = json.loads(page.text_content("script[type=importmap]"))["imports"]
    three_version = json.loads((THREE_DIR / "package.json").read_text())["version"]
    assert imports["three"] == f"/vendor/three/{three_version}/build/three.module.min.js"
    three = seen[imports["three"]]
    assert three["content-encoding"] in ("br", "zstd", "gzip"), three
    assert three["cache-control"] == "public, max-age=31536000, immutable"
    modules = [path for path in seen if path.startswith("/static/") and path.endswith(".js")]
    assert any(path.endswith("/js/trial.js") for path in modules)
    version = modules[0].split("/")[2]
    for path in modules:
        assert path.split("/")[2] == version, f"{path}: not under the one version {version} of static/"
        assert seen[path]["cache-control"] == "public, max-age=31536000, immutable", path
    for url in [config["audio_url"], *config["motion_urls"]]:
        headers = seen[url]
        assert "content-encoding" not in headers, f"{url}: a stimulus must go out as stored: {headers}"
        assert "no-transform" in headers["cache-control"], headers
    page.click("#play")
    played_to_end(page)
    answer_with_mouse(page, 0)
    with page.expect_navigation():
        page.click("#submit")
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    # The next page's player comes from the cache without asking the server (no revalidation either).
    reused = page.evaluate(
        """() => performance.getEntriesByType('resource')
          .filter((e) => /[.](js|css)$/.test(new URL(e.name).pathname))
          .map((e) => [new URL(e.name).pathname, e.transferSize])"""
    )
    context.close()
    assert reused and all(size == 0 for _, size in reused), f"fetched again: {reused}"


def test_a_broken_motion_file_is_reported_and_logged(browser, live_server) -> None:
    context = browser.new_context(viewport=VIEWPORT, screen=VIEWPORT)
    page = start_participant(context, live_server)
    config = json.loads(page.text_content("#trial-config"))
    ragged = _tiny_bvh(rows=["0 90 0 0 0 0 0 0 0", "0 90 0 0 0 0 45 0"])
    # The centre file arrives with its last frame one value short (a truncated download, a bad export).
    page.route(f"{live_server.url}{config['motion_urls'][1]}", lambda route: route.fulfill(body=ragged))
    with page.expect_response(f"{live_server.url}{config['events_url']}") as logged:
        page.reload()
    assert logged.value.status == 204
    page.wait_for_function("document.getElementById('status').textContent.includes('centre motion:20')")
    assert "frame 1 has 8 values, the header declares 9 channels" in page.text_content("#status")
    assert page.is_disabled("#play")
    assert radios_state(page) == [63, 63]
    pid = participant_id(context, live_server.app)
    context.close()
    assert logged_events(live_server.app, pid)[0][0] == "load_error"


def test_researcher_preview_plays_in_the_same_player(browser, live_server) -> None:
    """The preview (conditions named) runs the participant's player: it loads, plays, unlocks and submits."""
    manifest = json.loads((live_server.stimuli_dir / "manifest.json").read_text())
    utterance = manifest["utterances"][0]["utterance"]
    arrangement = len(ARRANGEMENTS) - 1
    context = browser.new_context(viewport=VIEWPORT, screen=VIEWPORT)
    # the researcher's login form, which brings them back to the page they asked for
    page = researcher_page(context, live_server, f"/researcher/preview/{utterance}/{arrangement}")
    assert urlparse(page.url).path == f"/researcher/preview/{utterance}/{arrangement}"
    shown = page.eval_on_selector_all(".preview-condition", "spans => spans.map((span) => span.textContent)")
    assert shown == [f"({DEFINITION['conditions'][i]})" for i in ARRANGEMENTS[arrangement]]
    page.wait_for_function("window.trialState && window.trialState.loaded", timeout=30_000)
    assert radios_state(page) == [63, 63]
    page.click("#play")
    played_to_end(page)
    assert radios_state(page) == [63, 0]
    answer_with_mouse(page, 0)
    with page.expect_navigation():
        page.click("#submit")
    assert urlparse(page.url).path == "/researcher/"
    context.close()
