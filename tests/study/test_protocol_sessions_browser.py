"""Whole participant sessions of today's protocols on the live study app in Debian's chromium: a slider study
(HEMVIP-like, K = 5 conditions with the speech, one page with an attention-check slot) and a pairwise study,
each on the fixture's five-condition stimuli under a shortened copy of the shipped definition; every answer
given on the pages is found in the export (`flask --app study export`), the check's apart. Screenshots under
test-artifacts/protocols/.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from page_harness import ARTIFACTS, REPO, in_viewport, launched_chromium, researcher_page
from sqlalchemy import select
from test_browser import participant_id, start_participant
from video_files import write_video_set

from study.db import get_session
from study.models import AttentionResponse, Participant, Trial, TrialSlot
from study.testing import (
    COMPLETION_CODE,
    SYSTEMS_CONDITIONS,
    make_app,
    serving,
    write_check_clips,
    write_stimulus_folder,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]  # sessions of 4 pages of 2-3 s clips: 1-2 minutes

SHOTS = ARTIFACTS / "protocols"
SCREEN = {"width": 1280, "height": 800}
LOADED = "window.trialState && window.trialState.loaded"
N_PAGES = 3


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with launched_chromium(artifacts=SHOTS) as chromium:
        yield chromium


@pytest.fixture(scope="module")
def systems_stimuli(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The fixture stimulus folder with the demo's five conditions (natural, mismatched and three systems)."""
    root = tmp_path_factory.mktemp("systems-stimuli")
    write_stimulus_folder(root, conditions=SYSTEMS_CONDITIONS)
    return root


def shortened(name: str, folder: Path, **changes: object) -> Path:
    """A copy of the shipped definition `name` with `changes` applied to its top-level keys."""
    raw = json.loads((REPO / "study" / "definitions" / name).read_text())
    raw.update(changes)
    path = folder / name
    path.write_text(json.dumps(raw, ensure_ascii=False))
    return path


def live(tmp_path_factory, stimuli: Path, definition: Path):
    db = tmp_path_factory.mktemp("live") / "study.db"
    return serving(make_app(f"sqlite:///{db}", stimuli, DEFINITION=str(definition)), stimuli)


def export_rows(app, tmp_path: Path, public_id: str) -> list[dict]:
    out = tmp_path / "ratings.csv"
    with app.app_context():
        result = app.test_cli_runner().invoke(args=["export", "-o", str(out)])
    assert result.exit_code == 0, result.output
    return [row for row in csv.DictReader(out.open(newline="")) if row["participant_id"] == public_id]


def shown_slots(app, public_id: str, trial_index: int) -> dict[str, tuple[str, str | None]]:
    """position -> (condition, check id) of one page of the participant, from the study's database."""
    with app.app_context():
        rows = get_session().execute(
            select(TrialSlot)
            .join(Trial, TrialSlot.trial_pk == Trial.id)
            .join(Participant, Participant.id == Trial.participant_pk)
            .where(Participant.public_id == public_id, Trial.trial_index == trial_index)
        )
        return {s.position: (s.stimulus.condition, s.check_id) for (s,) in rows}


# ------------------------------------------------------------------------------------------- the slider study


@pytest.fixture(scope="module")
def sliders_server(tmp_path_factory, systems_stimuli: Path):
    """genea-sliders.json shortened to its appropriateness group (the five conditions, with the speech) over
    three pages, the second carrying the check slot "rate this 48"."""
    raw = json.loads((REPO / "study" / "definitions" / "genea-sliders.json").read_text())
    group = next(g for g in raw["groups"] if g["id"] == "appropriateness")
    check = {**next(c for c in raw["attention_checks"] if c["clip"] == "rate-48"), "on_page": 2}
    definition = shortened(
        "genea-sliders.json",
        tmp_path_factory.mktemp("definition"),
        groups=[group],
        n_trials=N_PAGES,
        attention_checks=[check],
    )
    with live(tmp_path_factory, systems_stimuli, definition) as server:
        yield server, check


def slider_value(trial_index: int, k: int) -> int:
    """The value the test gives slot k of a page: different per page and slot, across the whole scale."""
    return (17 + 29 * trial_index + 41 * k) % 101


def set_by_keyboard(page, slot: str, value: int) -> None:
    """Home, then PageUp for the tens and ArrowUp for the rest, as a keyboard user would."""
    page.focus(f'input[data-slot="{slot}"]')
    page.keyboard.press("Home")
    for _ in range(value // 10):
        page.keyboard.press("PageUp")
    for _ in range(value % 10):
        page.keyboard.press("ArrowUp")
    assert page.input_value(f'input[data-slot="{slot}"]') == str(value)


def test_a_slider_session_with_a_check_slot_ends_with_every_value_in_the_export(
    browser, sliders_server, tmp_path: Path
) -> None:
    server, check = sliders_server
    context = browser.new_context(viewport=SCREEN, screen=SCREEN)
    page = start_participant(context, server)
    public_id = participant_id(context, server.app)
    given: dict[tuple[int, str], int] = {}
    checks_given: list[tuple[int, str, int]] = []
    for trial_index in range(N_PAGES):
        assert page.url.endswith(f"/p/trial/{trial_index}"), page.url
        page.wait_for_function(LOADED, timeout=60_000)
        config = json.loads(page.text_content("#trial-config"))
        slots = [slot["slot"] for slot in config["slots"]]
        shown = shown_slots(server.app, public_id, trial_index)
        html = page.content()
        assert not [c for c in SYSTEMS_CONDITIONS if c in html], "the page names a condition"
        has_check = any(check_id is not None for _, check_id in shown.values())
        assert len(slots) == 5 + has_check and has_check == (trial_index == check["on_page"] - 1)
        if trial_index == 0:
            # One screen at 1280 x 800: the view, every play button and slider, and the submit button.
            boxes = [page.locator(s).bounding_box() for s in ("#stage", "#submit")]
            boxes += [page.locator(f'button.play-slot[data-slot="{s}"]').bounding_box() for s in slots]
            boxes += [page.locator(f'input[data-slot="{s}"]').bounding_box() for s in slots]
            assert all(in_viewport(box, SCREEN["width"], SCREEN["height"]) for box in boxes), boxes
            assert page.evaluate("document.documentElement.scrollHeight") <= SCREEN["height"]
        for k, slot in enumerate(slots):
            assert page.is_disabled(f'input[data-slot="{slot}"]'), f"page {trial_index} {slot}: open unplayed"
            with page.expect_response(
                lambda r: r.url.endswith("/events") and '"ended"' in r.request.post_data
            ):
                page.click(f'button.play-slot[data-slot="{slot}"]')
            page.wait_for_function(f"window.trialState.slots[{k}].nEnded === 1")
            condition, check_id = shown[slot]
            value = check["answer"] if check_id is not None else slider_value(trial_index, k)
            set_by_keyboard(page, slot, value)
            if check_id is None:
                given[(trial_index, slot)] = value
            else:
                checks_given.append((trial_index, slot, value))
        if trial_index == 0:
            page.screenshot(path=SHOTS / "session-sliders-answered.png")
        assert page.is_enabled("#submit")
        with page.expect_navigation():
            page.click("#submit")
    assert page.url.endswith("/p/end"), page.url
    assert page.text_content("#completion-code") == COMPLETION_CODE
    context.close()

    rows = export_rows(server.app, tmp_path, public_id)
    got = {(int(r["trial_index"]), r["position"]): int(r["rating"]) for r in rows}
    assert got == given, "every slider value given is in the export, and nothing else (the check is apart)"
    for row in rows:
        assert (
            row["condition"]
            == shown_slots(server.app, public_id, int(row["trial_index"]))[row["position"]][0]
        )
    assert len(rows) == 5 * N_PAGES
    # each page shows each condition once
    for trial_index in range(N_PAGES):
        conditions = sorted(r["condition"] for r in rows if int(r["trial_index"]) == trial_index)
        assert conditions == sorted(SYSTEMS_CONDITIONS)
    with server.app.app_context():
        stored = get_session().scalars(select(AttentionResponse)).all()
        assert [(r.check_id, r.answer, r.expected) for r in stored] == [(check["id"], 48, 48)]
    assert len(checks_given) == 1


# ----------------------------------------------------------------------------------------- the pairwise study


@pytest.fixture(scope="module")
def pairwise_server(tmp_path_factory, systems_stimuli: Path):
    """pairwise.json shortened to four pairs, without its instructed-answer page."""
    definition = shortened(
        "pairwise.json", tmp_path_factory.mktemp("definition"), n_trials=4, attention_checks=[]
    )
    with live(tmp_path_factory, systems_stimuli, definition) as server:
        yield server


PREFERENCE_ORDER = (2, -1, 0, 1, -2, 2)  # the answers given, page by page


def test_a_pairwise_session_ends_with_every_preference_in_the_export(
    browser, pairwise_server, tmp_path: Path
) -> None:
    server = pairwise_server
    context = browser.new_context(viewport=SCREEN, screen=SCREEN)
    page = start_participant(context, server)
    public_id = participant_id(context, server.app)
    given: dict[int, tuple[str, str, int]] = {}
    trial_index = 0
    while not page.url.endswith("/p/end"):
        assert page.url.endswith(f"/p/trial/{trial_index}"), page.url
        page.wait_for_function(LOADED, timeout=60_000)
        config = json.loads(page.text_content("#trial-config"))
        assert config["positions"] == ["left", "right"]
        radios = page.locator("fieldset.preference input[type=radio]")
        assert radios.count() == 5 and radios.first.is_disabled()
        with page.expect_response(lambda r: r.url.endswith("/events") and '"ended"' in r.request.post_data):
            page.click("#play")
        page.wait_for_function("window.trialState.ended")
        value = PREFERENCE_ORDER[trial_index]
        page.click(f'fieldset.preference label:has(input[value="{value}"])')
        shown = shown_slots(server.app, public_id, trial_index)
        given[trial_index] = (shown["left"][0], shown["right"][0], value)
        if trial_index == 0:
            page.screenshot(path=SHOTS / "session-pairwise-answered.png")
        with page.expect_navigation():
            page.click("#submit")
        trial_index += 1
    assert trial_index == 4
    assert page.text_content("#completion-code") == COMPLETION_CODE
    context.close()

    rows = export_rows(server.app, tmp_path, public_id)
    got = {int(r["trial_index"]): (r["condition"], r["other_condition"], int(r["rating"])) for r in rows}
    assert got == given, "each answer is the preference for the left figure's condition over the right's"
    assert {r["position"] for r in rows} == {"left"}


# ----------------------------------------------------------------------------------- a study of video stimuli

VIDEO_CONDITIONS = (("original", "natural", "webm"), ("mismatched", "mismatched", "webm"),
                    ("predicted", "system", "webm"))  # fmt: skip


@pytest.fixture(scope="module")
def video_server(tmp_path_factory):
    """A slider study of WebM stimuli (VP9 + Opus, their own speech as audio track, made with ffmpeg): three
    conditions with the speech over two pages."""
    root = tmp_path_factory.mktemp("video-stimuli")
    write_video_set(root, durations_s=(1.5, 2.0, 1.8), conditions=VIDEO_CONDITIONS)
    write_check_clips(root)
    names = [name for name, _, _ in VIDEO_CONDITIONS]
    raw = json.loads((REPO / "study" / "definitions" / "genea-sliders.json").read_text())
    group = {**next(g for g in raw["groups"] if g["id"] == "appropriateness"), "conditions": names}
    definition = shortened(
        "genea-sliders.json",
        tmp_path_factory.mktemp("definition"),
        conditions=names,
        groups=[group],
        n_trials=2,
        attention_checks=[],
    )
    with live(tmp_path_factory, root, definition) as server:
        yield server


def test_video_stimuli_play_with_their_own_sound_and_their_ends_open_the_sliders(
    browser, video_server, tmp_path: Path
) -> None:
    server = video_server
    context = browser.new_context(viewport=SCREEN, screen=SCREEN)
    page = start_participant(context, server)
    public_id = participant_id(context, server.app)
    given = {}
    for trial_index in range(2):
        page.wait_for_function(LOADED, timeout=60_000)
        config = json.loads(page.text_content("#trial-config"))
        assert [slot["kind"] for slot in config["slots"]] == ["video"] * 3
        for k, slot in enumerate(s["slot"] for s in config["slots"]):
            video = f'video[data-slot="{slot}"]'
            with page.expect_response(
                lambda r: r.url.endswith("/events") and '"ended"' in r.request.post_data
            ):
                page.click(f'button.play-slot[data-slot="{slot}"]')
                page.wait_for_function(f"document.querySelector('{video}').currentTime > 0.3")
                assert page.is_visible(video) and page.is_hidden("#stage")
                assert page.evaluate(f"document.querySelector('{video}').muted") is False
                if trial_index == 0 and k == 0:
                    page.screenshot(path=SHOTS / "session-sliders-video-playing.png")
            page.wait_for_function(f"window.trialState.slots[{k}].nEnded === 1")
            # The server took the slot's end: its slider opens and a value set is kept as a draft.
            value = slider_value(trial_index, k)
            with page.expect_response(lambda r: r.url.endswith("/value")) as stored:
                set_by_keyboard(page, slot, value)
            assert stored.value.status == 200, stored.value.text()
            given[(trial_index, slot)] = value
        with page.expect_navigation():
            page.click("#submit")
    assert page.url.endswith("/p/end"), page.url
    context.close()
    rows = export_rows(server.app, tmp_path, public_id)
    assert {(int(r["trial_index"]), r["position"]): int(r["rating"]) for r in rows} == given


def test_the_researchers_preview_of_a_slider_page_names_each_slots_condition(browser, sliders_server) -> None:
    server, check = sliders_server
    conditions = ",".join(SYSTEMS_CONDITIONS)
    path = f"/researcher/preview?utterance=utt_0000&conditions={conditions}&check={check['id']}"
    context = browser.new_context(viewport=SCREEN, screen=SCREEN)
    page = researcher_page(context, server, path)
    page.wait_for_function(LOADED, timeout=60_000)
    shown = page.eval_on_selector_all(".preview-condition", "spans => spans.map((s) => s.textContent)")
    assert shown[:5] == list(SYSTEMS_CONDITIONS) and check["clip"] in shown[5]
    # Every slot counts as listened in a preview: the sliders are open at once, none rated yet.
    assert (
        page.eval_on_selector_all("input[type=range]", "inputs => inputs.map((i) => i.disabled)")
        == [False] * 6
    )
    page.click('button.play-slot[data-slot="slot6"]')
    page.wait_for_function("window.trialState.playing === 'slot6'")
    for k in range(1, 7):
        set_by_keyboard(page, f"slot{k}", 10 * k)
    page.screenshot(path=SHOTS / "preview-sliders.png")
    with page.expect_navigation():
        page.click("#submit")
    assert page.url.rstrip("/").endswith("/researcher")
    context.close()


def test_the_servers_refusal_of_an_unheard_slot_is_shown_beside_submit(browser, sliders_server) -> None:
    """The server checks each slot's playback itself: events of one slot that never reach it (a proxy ate
    them) leave its value refused, and the page shows the server's message where the eye is."""
    server, _ = sliders_server
    context = browser.new_context(viewport=SCREEN, screen=SCREEN)
    page = start_participant(context, server)
    page.wait_for_function(LOADED, timeout=60_000)
    slots = [slot["slot"] for slot in json.loads(page.text_content("#trial-config"))["slots"]]
    lost = slots[1]

    def drop_lost_slot(route) -> None:
        events = json.loads(route.request.post_data or "{}").get("events", [])
        if any(e.get("slot") == lost for e in events):
            route.fulfill(status=204)  # the page believes it delivered them
        else:
            route.continue_()

    page.route(f"{server.url}/p/trial/0/events", drop_lost_slot)
    for k, slot in enumerate(slots):
        page.click(f'button.play-slot[data-slot="{slot}"]')
        page.wait_for_function(f"window.trialState.slots[{k}].nEnded === 1", timeout=20_000)
        with page.expect_response(lambda r: r.url.endswith("/value")) as stored:
            set_by_keyboard(page, slot, 60 + k)
        assert stored.value.status == (409 if slot == lost else 200), slot
    # The draft's refusal: beside the submit button, the slot outlined.
    assert "played to the end" in page.text_content("#submit-status")
    assert page.eval_on_selector_all(".slot.unanswered", "ss => ss.map((s) => s.dataset.slot)") == [lost]
    page.evaluate("document.getElementById('submit-status').textContent = ''")
    with page.expect_response(lambda r: r.url.endswith("/p/trial/0") and r.request.method == "POST") as reply:
        page.click("#submit")
    assert reply.value.status == 409 and reply.value.json()["code"] == "listen_first"
    page.wait_for_function(
        "document.getElementById('submit-status').textContent.includes('played to the end')"
    )
    assert page.url.endswith("/p/trial/0"), "nothing was saved: the page stays"
    assert page.is_enabled(f'input[data-slot="{lost}"]') and page.is_enabled("#submit"), (
        "answers stay editable"
    )
    context.close()
