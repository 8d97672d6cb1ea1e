"""Browser tests of the pages of today's protocols in Debian's chromium: the slider page (HEMVIP-like, K
slots, static/js/sliders.js), the pairwise page and the side-by-side page with 2-4 figures
(static/js/trial.js), with motion and video stimuli, rendered from the templates with the test's own config
and a stand-in backend that records what the page sends (page_harness.py). Screenshots under
test-artifacts/protocols/. Whole sessions on the study app: test_protocol_sessions_browser.py.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
from collections.abc import Iterator

import numpy as np
import pytest
from page_harness import (
    ARTIFACTS,
    Backend,
    bvh_text,
    in_viewport,
    launched_chromium,
    open_page,
    pairwise_context,
    render,
    side_by_side_context,
    sliders_context,
    wav_bytes,
)
from PIL import Image

pytestmark = pytest.mark.browser

SHOTS = ARTIFACTS / "protocols"
CLIP_S = 1.5
LOADED = "window.trialState && window.trialState.loaded"
STAGE_BACKGROUND_RGB = np.array([0xE4, 0xE4, 0xE2])  # stage.js STAGE_STYLE.background


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with launched_chromium(artifacts=SHOTS) as chromium:
        yield chromium


@pytest.fixture(scope="module")
def webm(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """A 1.5 s WebM (VP9 + Opus, 25 fps, 320 x 240, a test pattern and a tone), made with ffmpeg."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        pytest.skip("ffmpeg is absent: `make system-packages` installs Debian's ffmpeg")
    path = tmp_path_factory.mktemp("video") / "stimulus.webm"
    subprocess.run(
        [ffmpeg, "-y", "-loglevel", "error", "-f", "lavfi", "-i", "testsrc=size=320x240:rate=25",
         "-f", "lavfi", "-i", "sine=frequency=440:sample_rate=48000", "-t", str(CLIP_S),
         "-c:v", "libvpx-vp9", "-deadline", "realtime", "-cpu-used", "8", "-b:v", "200k",
         "-c:a", "libopus", "-b:a", "32k", str(path)],
        check=True,
    )  # fmt: skip
    return path.read_bytes()


def motion_slots(k: int, *, audio: bool) -> tuple[list[dict], dict[str, tuple[bytes, str]]]:
    """K motion slots (each its own motion; the one speech when `audio`) and their media."""
    media = {"speech": (wav_bytes(CLIP_S), "audio/wav")}
    slots = []
    for j in range(k):
        media[f"motion{j}"] = (bvh_text(CLIP_S, seed=j).encode(), "text/plain")
        slots.append(
            {"slot": f"slot{j + 1}", "kind": "motion", "motion_url": f"/m/motion{j}",
             "audio_url": "/m/speech" if audio else None}
        )  # fmt: skip
    return slots, media


def slider_page(browser, slots, media, *, size=(1280, 800), reply=None):
    context = browser.new_context(viewport={"width": size[0], "height": size[1]}, device_scale_factor=1)
    backend = Backend(html=render("sliders.html", **sliders_context(slots)), media=media, reply=reply)
    page = open_page(context, backend)
    page.wait_for_function(LOADED, timeout=60_000)
    return context, page, backend


def slider_states(page) -> dict[str, list[bool]]:
    """slot -> [slider disabled, slider answered]."""
    return page.eval_on_selector_all(
        ".slot",
        """slots => Object.fromEntries(slots.map((s) => [s.dataset.slot,
            [s.querySelector('input').disabled, s.classList.contains('rated')]]))""",
    )


def delivered_end(slot: str | None = None):
    """For expect_response: the page's events request holding an end (of `slot`), answered by the backend."""

    def is_end(response) -> bool:
        if not response.url.endswith("/events"):
            return False
        events = json.loads(response.request.post_data or "{}").get("events", [])
        return any(e["type"] == "ended" and (slot is None or e.get("slot") == slot) for e in events)

    return is_end


def play_to_end(page, slot: str) -> None:
    """Press the slot's play button and wait until its end was delivered to the backend."""
    with page.expect_response(delivered_end(slot), timeout=20_000):
        page.click(f'button.play-slot[data-slot="{slot}"]')


def figure_pixels(png: bytes) -> int:
    """How many pixels of a screenshot of the stage are far from its background (the figure's)."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)
    return int((np.abs(rgb - STAGE_BACKGROUND_RGB).max(axis=2) > 80).sum())


# Once slot `playing` (an index) has played `at_s` seconds, press slot `press`'s button, in the same frame.
PRESS_MIDWAY_JS = """({playing, press, at_s}) => new Promise((resolve) => {
  const poll = () => {
    if (window.trialState.slots[playing].time < at_s) {
      requestAnimationFrame(poll);
      return;
    }
    document.querySelector(`button.play-slot[data-slot="${press}"]`).click();
    resolve(window.trialState.slots[playing].time);
  };
  poll();
})"""


def marked_slots(page) -> list[str]:
    """The slots outlined as needing the participant (a refusal named them)."""
    return page.eval_on_selector_all(".slot.unanswered", "slots => slots.map((s) => s.dataset.slot)")


def submitted(backend: Backend) -> list[dict]:
    return [body for kind, body in backend.posts if kind == "submit"]


@pytest.mark.parametrize(
    ("k", "size"), [(5, (1280, 800)), (12, (1280, 800)), (12, (1024, 600)), (2, (1024, 600))]
)
def test_the_slider_page_fits_one_screen(browser, k: int, size: tuple[int, int]) -> None:
    slots, media = motion_slots(k, audio=False)
    context, page, _ = slider_page(browser, slots, media, size=size)
    where = f"{k} slots at {size[0]}x{size[1]}"
    page.screenshot(path=SHOTS / f"sliders-{k}-{size[0]}x{size[1]}.png")
    width, height = size
    assert page.evaluate("document.documentElement.scrollHeight") <= height, f"{where}: the page scrolls"
    assert page.evaluate("document.documentElement.scrollWidth") <= width, (
        f"{where}: the page scrolls sideways"
    )
    boxes = {"view": page.locator("#stage").bounding_box(), "submit": page.locator("#submit").bounding_box()}
    for j in range(k):
        boxes[f"play {j + 1}"] = page.locator(f"button.play-slot >> nth={j}").bounding_box()
        boxes[f"slider {j + 1}"] = page.locator(f"input[type=range] >> nth={j}").bounding_box()
    outside = [name for name, box in boxes.items() if not in_viewport(box, width, height)]
    assert not outside, f"{where}: outside the window: {outside}"
    view = boxes["view"]
    assert view["width"] >= 200 and view["height"] >= 300, f"{where}: the view is only {view}"
    sliders = [boxes[f"slider {j + 1}"] for j in range(k)]
    assert min(box["height"] for box in sliders) >= 250, f"{where}: sliders {sliders}"
    # Every slot's button sits over its own slider, and the columns run left to right in slot order.
    for j in range(k):
        button, slider = boxes[f"play {j + 1}"], sliders[j]
        centre = slider["x"] + slider["width"] / 2
        assert button["x"] <= centre <= button["x"] + button["width"], f"{where}: slot {j + 1} misaligned"
        assert button["y"] + button["height"] <= slider["y"] + 1
    assert [box["x"] for box in sliders] == sorted(box["x"] for box in sliders)
    # The band labels run from Excellent at the top to Bad at the bottom, beside the sliders' span.
    bands = page.eval_on_selector_all(
        ".bands li", "items => items.map((li) => [li.textContent.trim(), li.getBoundingClientRect().top])"
    )
    assert [label for label, _ in bands] == ["Excellent", "Good", "Fair", "Poor", "Bad"]
    assert [top for _, top in bands] == sorted(top for _, top in bands)
    assert sliders[0]["y"] - 1 <= bands[0][1] <= sliders[0]["y"] + 20
    context.close()


def test_sliders_open_after_their_own_playback_and_one_slot_plays_at_a_time(browser) -> None:
    slots, media = motion_slots(3, audio=True)
    context, page, backend = slider_page(browser, slots, media)
    assert slider_states(page) == {f"slot{j}": [True, False] for j in (1, 2, 3)}
    assert page.is_disabled("#submit")
    # slot 1 starts, slot 2 interrupts it: one plays at a time, and slot 1's playback does not count
    page.click('button.play-slot[data-slot="slot1"]')
    with page.expect_response(delivered_end("slot2"), timeout=20_000):
        # pressed in the page's own frame loop, so that the click cannot come after slot 1's end
        pressed_at_s = page.evaluate(PRESS_MIDWAY_JS, {"playing": 0, "press": "slot2", "at_s": 0.3})
    state = page.evaluate("window.trialState")
    assert [s["clip"] for s in state["slots"]] == ["stopped", "ended", "idle"]
    assert state["shown"] == "slot2"
    assert slider_states(page) == {"slot1": [True, False], "slot2": [False, False], "slot3": [True, False]}
    # The figure followed slot 2's clock to its end (drawn on the first animation frame after the end, which
    # can come after the end event's response on a loaded machine); slot 1's stopped where it was interrupted.
    page.wait_for_function(
        "() => { const s = window.trialState.slots[1]; return Math.abs(s.mixerTime - s.durationS) < 1e-6; }",
        timeout=5_000,
    )
    state = page.evaluate("window.trialState")
    # (its last frame was drawn up to a frame before the press: the page's frame loop runs before the press's)
    assert pressed_at_s - 0.2 < state["slots"][0]["mixerTime"] <= pressed_at_s < CLIP_S
    events = [(e["slot"], e["type"]) for e in backend.events()]
    assert events == [("slot1", "play"), ("slot1", "pause"), ("slot2", "play"), ("slot2", "ended")]
    # Keyboard: arrows move the slider a point at a time and announce the band; the first value is no answer.
    slider = 'input[data-slot="slot2"]'
    page.focus(slider)
    for _ in range(15):
        page.keyboard.press("ArrowUp")
    assert page.get_attribute(slider, "aria-valuetext") == "65 Good"
    assert page.text_content('output[data-slot="slot2"]') == "65"
    play_to_end(page, "slot1")  # from its start again: a replay, which the server counts as a new run
    play_to_end(page, "slot3")
    assert page.is_disabled("#submit"), "slots 1 and 3 are not rated yet"
    assert page.text_content('output[data-slot="slot3"]') == "–"
    page.focus('input[data-slot="slot3"]')
    page.keyboard.press("Enter")  # confirms the value shown (50)
    page.focus('input[data-slot="slot1"]')
    page.keyboard.press("End")
    page.keyboard.press("PageDown")
    assert page.is_enabled("#submit")
    page.screenshot(path=SHOTS / "sliders-answered.png")
    with page.expect_navigation():
        page.click("#submit")
    body = submitted(backend)[0]
    assert body["answers"] == {"slot1": 90, "slot2": 65, "slot3": 50}  # PageDown: a tenth of the scale
    assert body["response_time_ms"] > 0
    types = [(e["slot"], e["type"]) for e in backend.events()]
    assert types[4:] == [("slot1", "replay"), ("slot1", "ended"), ("slot3", "play"), ("slot3", "ended")]
    # A value that rested was kept as a draft for a reload (drafts still waiting at the submission are
    # dropped: the submission carries every value).
    drafts = [(body["slot"], body["value"]) for kind, body in backend.posts if kind == "value"]
    assert ("slot2", 65) in drafts and ("slot2", 50) not in drafts
    context.close()


def test_refusals_are_shown_beside_submit_and_lead_to_the_slot_to_play(browser) -> None:
    """The server's 409 listen_first for a draft or for the page names the slot: the message goes beside the
    submit button (where the eye is after pressing it) and the keyboard to that slot's play button."""
    refusals = {
        "value": {"error": "Play this video to its end first.", "code": "listen_first", "slot": "slot1"},
        "submit": {
            "error": "The server has not seen video 2 played.",
            "code": "listen_first",
            "slot": "slot2",
        },
    }
    seen: list[str] = []

    def reply(kind: str, body: dict):
        seen.append(kind)
        if kind in refusals and seen.count(kind) == 1:
            return 409, refusals[kind]
        if kind == "submit" and seen.count(kind) == 2:
            return 503, None  # retried with the same body
        return None, None

    slots, media = motion_slots(2, audio=False)
    context, page, backend = slider_page(browser, slots, media, reply=reply)
    play_to_end(page, "slot1")
    page.focus('input[data-slot="slot1"]')
    page.keyboard.press("ArrowDown")
    page.wait_for_function(
        "document.getElementById('submit-status').textContent === 'Play this video to its end first.'"
    )
    assert page.evaluate("document.activeElement.dataset.slot") == "slot1"
    assert page.evaluate("document.activeElement.tagName") == "BUTTON"
    assert marked_slots(page) == ["slot1"]
    play_to_end(page, "slot1")  # the way on: played again, the mark goes
    assert marked_slots(page) == []
    play_to_end(page, "slot2")
    page.focus('input[data-slot="slot2"]')
    page.keyboard.press("Home")
    page.click("#submit")
    page.wait_for_function(
        "document.getElementById('submit-status').textContent === 'The server has not seen video 2 played.'"
    )
    assert page.evaluate("[document.activeElement.tagName, document.activeElement.dataset.slot]") == [
        "BUTTON",
        "slot2",
    ]
    assert marked_slots(page) == ["slot2"]
    assert slider_states(page) == {"slot1": [False, True], "slot2": [False, True]}, "answers stay editable"
    with page.expect_navigation(timeout=20_000):
        page.click("#submit")
    bodies = submitted(backend)
    assert len(bodies) == 3 and bodies[1] == bodies[2], "the retry after a 503 sends the same answers"
    assert bodies[2]["answers"] == {"slot1": 49, "slot2": 0}
    context.close()


def test_a_reload_reopens_what_the_server_saw_played_with_its_drafts(browser) -> None:
    slots, media = motion_slots(3, audio=False)
    slots[0] |= {"listened": True, "value": 72}
    slots[1] |= {"listened": True, "value": None}
    context, page, backend = slider_page(browser, slots, media)
    assert slider_states(page) == {"slot1": [False, True], "slot2": [False, False], "slot3": [True, False]}
    assert page.input_value('input[data-slot="slot1"]') == "72"
    assert page.text_content('output[data-slot="slot1"]') == "72"
    assert page.get_attribute('input[data-slot="slot1"]', "aria-valuetext") == "72 Good"
    page.focus('input[data-slot="slot2"]')
    page.keyboard.press("Enter")
    play_to_end(page, "slot3")
    page.focus('input[data-slot="slot3"]')
    page.keyboard.press("ArrowUp")
    with page.expect_navigation():
        page.click("#submit")
    assert submitted(backend)[0]["answers"] == {"slot1": 72, "slot2": 50, "slot3": 51}
    assert not any(body["slot"] == "slot1" for kind, body in backend.posts if kind == "value")
    context.close()


def test_a_video_slot_plays_in_its_own_element_with_the_listening_events(browser, webm: bytes) -> None:
    slots, media = motion_slots(2, audio=True)
    media["video"] = (webm, "video/webm")
    media["instruction"] = (wav_bytes(CLIP_S + 0.5, freq_hz=330), "audio/wav")
    slots.append({"slot": "slot3", "kind": "video", "video_url": "/m/video"})
    # a check slot's video, muted beside a clip of its own (the server sets `muted`): it follows that clip
    slots.append({"slot": "slot4", "kind": "video", "video_url": "/m/video", "audio_url": "/m/instruction",
                  "muted": True})  # fmt: skip
    context, page, backend = slider_page(browser, slots, media)
    video = 'video[data-slot="slot3"]'
    assert page.is_hidden(video)
    with page.expect_response(delivered_end("slot3"), timeout=20_000):
        page.click('button.play-slot[data-slot="slot3"]')
        page.wait_for_function(f"document.querySelector('{video}').currentTime > 0.4")
        assert page.is_visible(video) and page.is_hidden("#stage"), "the view shows the video, not the canvas"
        page.screenshot(path=SHOTS / "sliders-video-playing.png")
        assert page.evaluate(f"document.querySelector('{video}').muted") is False, (
            "a video plays its own sound"
        )
    assert slider_states(page)["slot3"] == [False, False]
    state = page.evaluate("window.trialState.slots[2]")
    assert state["durationS"] == pytest.approx(CLIP_S, abs=0.05)
    events = [e for e in backend.events() if e["slot"] == "slot3"]
    assert [e["type"] for e in events] == ["play", "ended"]
    assert events[0]["audio_time_s"] < 0.1
    assert events[1]["audio_time_s"] == pytest.approx(state["durationS"])
    assert events[1]["t_client_ms"] - events[0]["t_client_ms"] >= (state["durationS"] - 0.1) * 1000
    # A motion slot takes the view back; the video stops being shown.
    page.click('button.play-slot[data-slot="slot1"]')
    page.wait_for_function("window.trialState.shown === 'slot1'")
    assert page.is_hidden(video) and page.is_visible("#stage")
    checked = 'video[data-slot="slot4"]'
    with page.expect_response(delivered_end("slot4"), timeout=20_000):
        page.click('button.play-slot[data-slot="slot4"]')
        page.wait_for_function("window.trialState.slots[3].time > 0.6")
        shown, clock_s = page.evaluate(
            f"[document.querySelector('{checked}').currentTime, window.trialState.slots[3].time]"
        )
        assert page.evaluate(f"document.querySelector('{checked}').muted") is True
        assert abs(shown - clock_s) < 0.15, f"the video is at {shown} s, its clip at {clock_s} s"
    ended = [e for e in backend.events() if e["slot"] == "slot4" and e["type"] == "ended"]
    assert ended[0]["audio_time_s"] == pytest.approx(CLIP_S + 0.5, abs=0.01), "the clip's end is the slot's"
    context.close()


def test_the_figure_of_the_config_is_drawn_and_an_unknown_one_refused(browser) -> None:
    slots, media = motion_slots(2, audio=False)
    pixels = {}
    for figure in ("humanoid", "sticks"):
        variables = sliders_context(slots)
        variables["config"]["figure"] = figure
        context = browser.new_context(viewport={"width": 1280, "height": 800}, device_scale_factor=1)
        page = open_page(context, Backend(html=render("sliders.html", **variables), media=media))
        page.wait_for_function(LOADED, timeout=60_000)
        play_to_end(page, "slot1")
        pixels[figure] = figure_pixels(page.locator("#stage").screenshot())
        context.close()
    assert pixels["humanoid"] > 2 * pixels["sticks"] > 0, pixels
    for template, variables in (
        ("sliders.html", sliders_context(slots)),
        ("trial.html", side_by_side_context(
            [{"kind": "motion", "url": f"/m/motion{j}"} for j in range(2)], audio_url="/m/speech")),
        ("pairwise.html", pairwise_context(
            [{"kind": "motion", "url": f"/m/motion{j}"} for j in range(2)], audio_url="/m/speech")),
    ):  # fmt: skip
        variables["config"]["figure"] = "robot"
        context = browser.new_context(viewport={"width": 1280, "height": 800})
        backend = Backend(html=render(template, **variables), media=media)
        page = open_page(context, backend)
        page.wait_for_function("document.getElementById('status').textContent.includes('robot')")
        assert 'figure "robot": the player draws humanoid or sticks' in page.text_content("#status"), template
        page.wait_for_function(
            "() => performance.getEntriesByType('resource').some((e) => e.name.endsWith('/events'))"
        )
        assert [e["type"] for e in backend.events()] == ["load_error"], template
        context.close()


def one_clock_page(browser, template: str, variables: dict, media, *, size=(1280, 800)):
    context = browser.new_context(viewport={"width": size[0], "height": size[1]}, device_scale_factor=1)
    backend = Backend(html=render(template, **variables), media=media)
    page = open_page(context, backend)
    page.wait_for_function(LOADED, timeout=60_000)
    return context, page, backend


def motions(n: int) -> tuple[list[dict], dict[str, tuple[bytes, str]]]:
    media = {"speech": (wav_bytes(CLIP_S), "audio/wav")}
    stimuli = []
    for j in range(n):
        media[f"motion{j}"] = (bvh_text(CLIP_S, seed=10 + j).encode(), "text/plain")
        stimuli.append({"kind": "motion", "url": f"/m/motion{j}"})
    return stimuli, media


def played_once(page) -> None:
    with page.expect_response(delivered_end(), timeout=20_000):
        page.click("#play")
    page.wait_for_function(
        "window.trialState.ended && window.trialState.audioTime === window.trialState.durationS"
    )


@pytest.mark.parametrize("n", [2, 4])
def test_the_side_by_side_page_takes_2_to_4_figures_with_their_groups_under_them(browser, n: int) -> None:
    stimuli, media = motions(n)
    variables = side_by_side_context(stimuli, audio_url="/m/speech")
    positions = variables["positions"]
    context, page, backend = one_clock_page(browser, "trial.html", variables, media, size=(1024, 600))
    assert page.evaluate("window.trialState.mixerTimes.length") == n
    played_once(page)
    state = page.evaluate("window.trialState")
    assert state["mixerTimes"] == [state["audioTime"]] * n, "one clock for every figure"
    stage = page.locator("#stage").bounding_box()
    share = stage["width"] / n
    for k, position in enumerate(positions):
        for question in ("Q1", "Q2"):
            box = page.locator(
                f'fieldset[data-position="{position}"][data-question="{question}"]'
            ).bounding_box()
            left, right = stage["x"] + k * share - 1, stage["x"] + (k + 1) * share + 1
            assert left <= box["x"] and box["x"] + box["width"] <= right, f"{position} {question}: {box}"
            assert in_viewport(box, 1024, 600)
            group = f'fieldset[data-position="{position}"][data-question="{question}"]'
            page.click(f'{group} label:has(input[value="{k + 1}"])')
    assert page.evaluate("document.documentElement.scrollHeight") <= 600
    page.screenshot(path=SHOTS / f"side-by-side-{n}.png")
    with page.expect_navigation():
        page.click("#submit")
    assert submitted(backend)[0]["answers"] == {
        p: {"Q1": k + 1, "Q2": k + 1} for k, p in enumerate(positions)
    }
    assert [e["type"] for e in backend.events()] == ["play", "ended"]
    assert all("slot" not in e for e in backend.events())
    context.close()


@pytest.mark.parametrize(("forced_choice", "size"), [(False, (1280, 800)), (True, (1024, 600))])
def test_the_pairwise_page_plays_both_on_one_clock_and_takes_a_preference(
    browser, forced_choice, size
) -> None:
    stimuli, media = motions(2)
    variables = pairwise_context(stimuli, audio_url="/m/speech", forced_choice=forced_choice)
    context, page, backend = one_clock_page(browser, "pairwise.html", variables, media, size=size)
    radios = page.locator("fieldset.preference input[type=radio]")
    assert radios.count() == (2 if forced_choice else 5)
    assert all(radios.nth(k).is_disabled() for k in range(radios.count())), "open before the playback ended"
    page.focus("#play")
    with page.expect_response(delivered_end(), timeout=20_000):
        page.keyboard.press("Enter")
        page.wait_for_function("window.trialState.audioTime > 0.3")
        state = page.evaluate("window.trialState")
        assert state["mixerTimes"][0] == state["mixerTimes"][1] == state["audioTime"]
    # Keyboard: the choices are one native radio group, in screen order left to right.
    labels = page.eval_on_selector_all(
        "fieldset.preference label", "ls => ls.map((l) => l.textContent.trim())"
    )
    assert labels == ([["Left", "Right"]] if forced_choice else [[
        "Clearly left", "Slightly left", "No preference", "Slightly right", "Clearly right"]])[0]  # fmt: skip
    page.focus("fieldset.preference input >> nth=0")
    page.keyboard.press("Space")
    page.keyboard.press("ArrowRight")
    boxes = [page.locator(s).bounding_box() for s in ("#stage", "#play", "#submit", "fieldset.preference")]
    assert all(in_viewport(box, *size) for box in boxes), boxes
    page.screenshot(path=SHOTS / f"pairwise-{'forced' if forced_choice else 'five'}-{size[0]}x{size[1]}.png")
    with page.expect_navigation():
        page.keyboard.press("Tab")
        page.focus("#submit")
        page.keyboard.press("Enter")
    assert submitted(backend)[0]["answers"] == {"preference": -1 if forced_choice else 1}
    context.close()


def test_pairwise_videos_play_muted_on_the_speechs_clock(browser, webm: bytes) -> None:
    media = {
        "left": (webm, "video/webm"),
        "right": (webm, "video/webm"),
        "speech": (wav_bytes(CLIP_S), "audio/wav"),
    }
    stimuli = [{"kind": "video", "url": "/m/left"}, {"kind": "video", "url": "/m/right"}]
    variables = pairwise_context(stimuli, audio_url="/m/speech")
    context, page, backend = one_clock_page(browser, "pairwise.html", variables, media)
    assert page.is_hidden("#stage")
    assert page.eval_on_selector_all("video", "vs => vs.map((v) => [v.dataset.position, v.muted])") == [
        ["left", True],
        ["right", True],
    ], "both videos are muted: the one speech is heard, and drives both"
    with page.expect_response(delivered_end(), timeout=20_000):
        page.click("#play")
        page.wait_for_function("window.trialState.audioTime > 0.6")
        state = page.evaluate("window.trialState")
        off = [abs(t - state["audioTime"]) for t in state["videoTimes"]]
        assert max(off) < 0.15, f"videos at {state['videoTimes']} s, the speech at {state['audioTime']} s"
        page.screenshot(path=SHOTS / "pairwise-videos.png")
    assert [e["type"] for e in backend.events()] == ["play", "ended"]
    assert backend.events()[1]["audio_time_s"] == pytest.approx(CLIP_S, abs=0.01)
    page.click('fieldset.preference label:has(input[value="0"])')
    with page.expect_navigation():
        page.click("#submit")
    assert submitted(backend)[0]["answers"] == {"preference": 0}
    context.close()


# The event log as the pages build it, with fetch held: what log() accepts or refuses, by the config's limits.
SLOT_EVENT_JS = """async ({limits, fields}) => {
  const { EventLog } = await import('/static/js/player/events.js');
  const pageFetch = window.fetch;
  window.fetch = () => new Promise(() => {});
  try {
    const log = new EventLog('/p/trial/0/events', 'token', limits);
    log.log('play', 0, fields);
    return log.queue.length === 0 ? 'sent' : 'queued';
  } catch (error) {
    return `${error.name}: ${error.message}`;
  } finally {
    window.fetch = pageFetch;
  }
}"""
SLIDER_LIMITS = {
    "event_types": ["play"],
    "max_events_per_batch": 8,
    "slot_required": True,
    "slots": ["slot1"],
}


@pytest.mark.parametrize(
    ("limits", "fields", "outcome"),
    [
        (SLIDER_LIMITS, {"slot": "slot1"}, "sent"),
        (SLIDER_LIMITS, {}, 'Error: event play: slot "undefined" is not one of the page\'s: slot1'),
        (
            SLIDER_LIMITS,
            {"slot": "slot7"},
            'Error: event play: slot "slot7" is not one of the page\'s: slot1',
        ),
        ({**SLIDER_LIMITS, "slots": []}, {"slot": "slot1"}, "Error: #trial-config limits.slots: must list"),
        ({"event_types": ["play"], "max_events_per_batch": 8}, {}, "sent"),
        (
            {"event_types": ["play"], "max_events_per_batch": 8, "slot_required": False},
            {"slot": "slot1"},
            'Error: event play: this page\'s events carry no slot, got "slot1"',
        ),
    ],
)
def test_the_event_log_holds_to_the_servers_rule_on_slots(browser, limits, fields, outcome: str) -> None:
    context = browser.new_context()
    page = open_page(context, Backend(html="<!doctype html><title>events</title>", media={}))
    got = page.evaluate(SLOT_EVENT_JS, {"limits": limits, "fields": fields})
    context.close()
    assert got.startswith(outcome), got
