"""The trial pages of the three protocols, shared by the participant's pages and the researcher's preview:
what a page shows (a PageView: its slots with their media URLs), its JSON config (<script id="trial-config">,
docs/study.md; read by static/js) and the rendered template (templates/trial.html, sliders.html,
pairwise.html), with Japanese text cut into BudouX phrases so that lines break only between them.
"""

from __future__ import annotations

import functools
import posixpath
import re
from dataclasses import dataclass
from pathlib import Path

import budoux
from flask import current_app, g, render_template, url_for
from flask_wtf.csrf import generate_csrf
from markupsafe import Markup, escape
from sqlalchemy import select
from sqlalchemy.orm import Session

from study import protocols as P
from study.active import ActiveStudy
from study.definition import Group
from study.flow import page_durations, page_shape, slider_drafts
from study.i18n import PROTOCOL_TEXT_KEYS, TRIAL_TEXT_KEYS, t
from study.listening import playback
from study.media import vendor_urls
from study.models import Event, Participant, Trial
from study.payload import limits

# Languages written without spaces between words, with the BudouX parser that finds their phrases
PHRASE_PARSERS = {"ja": budoux.load_default_japanese_parser()}
# Each protocol's page module (its template's script) and the files loader every trial template starts early.
# They and every module they import (static/js/player/) are preloaded with three.js, so that the browser
# fetches them all at once instead of one import level after another; the pages before the first trial
# prefetch the running protocol's only.
PAGE_MODULES = {P.SIDE_BY_SIDE: "js/trial.js", P.SLIDERS: "js/sliders.js", P.PAIRWISE: "js/trial.js"}
FILES_MODULE = "js/trial-files.js"
# an ES module's static imports (`import ... from '...'`, `export ... from '...'`, `import '...'`); the
# bare ones ('three', 'three/addons/...') resolve through the import map and are listed apart
_IMPORT_RE = re.compile(
    r"""^\s*(?:import|export)\b[^'";]*?\bfrom\s*['"]([^'"]+)['"]|^\s*import\s*['"]([^'"]+)['"]""", re.M
)
THREE_ADDONS = ("loaders/BVHLoader.js",)
TEMPLATES = {P.SIDE_BY_SIDE: "trial.html", P.SLIDERS: "sliders.html", P.PAIRWISE: "pairwise.html"}


@dataclass(frozen=True)
class SlotView:
    """One figure of a page: its position (or slot), its stimulus URL and kind, a slider slot's own audio
    (None: silent, or a video's own sound) and what the server already has for it."""

    position: str
    kind: str  # "motion" or "video"
    url: str
    audio_url: str | None = None
    listened: bool = False
    value: int | None = None
    condition: str | None = None  # the researcher's preview only


@dataclass(frozen=True)
class PageView:
    """What one page shows: its index, the group whose questions it asks, the page's audio (side-by-side
    and pairwise: one clock for every figure) and its slots in screen order."""

    trial_index: int
    group: Group
    audio_url: str | None
    slots: tuple[SlotView, ...]

    def urls(self) -> list[str]:
        """Every file the page loads (for the page before it to prefetch)."""
        out = [self.audio_url] if self.audio_url else []
        for s in self.slots:
            out += [s.url] + ([s.audio_url] if s.audio_url else [])
        return list(dict.fromkeys(out))


def trial_view(study: ActiveStudy, participant: Participant, trial: Trial, session: Session) -> PageView:
    """A participant's page as stored: opaque token URLs, no condition named; a slider page's slots with
    what the server has already seen played to the end and the values it keeps."""
    d = study.definition
    group = d.group(participant.group_id)
    media_url = functools.partial(url_for, "participant.media")
    if d.protocol != P.SLIDERS:
        slots = tuple(
            SlotView(s.position, s.stimulus.kind, media_url(token=s.media_token)) for s in trial.slots
        )
        return PageView(trial.trial_index, group, media_url(token=trial.audio_token), slots)
    durations = page_durations(study, trial, participant.language, participant.group_id)
    events: dict[str | None, list[Event]] = {}
    for e in session.scalars(select(Event).where(Event.trial_pk == trial.id).order_by(Event.id)):
        events.setdefault(e.slot, []).append(e)
    values = slider_drafts(session, trial, page_shape(d, participant, trial))
    slots = []
    for s in trial.slots:
        # a slot plays its own audio token: the segment's speech with a motion, or a check's clip
        with_audio = s.audio_token is not None and (s.check_id is not None or s.stimulus.kind == "motion")
        seen = playback(events.get(s.position, []), durations[s.position])
        slots.append(
            SlotView(
                s.position,
                s.stimulus.kind,
                media_url(token=s.media_token),
                audio_url=media_url(token=s.audio_token) if with_audio else None,
                listened=seen.first_end_at is not None,
                value=values.get(s.position),
            )
        )
    return PageView(trial.trial_index, group, None, tuple(slots))


@functools.cache
def page_modules(static_dir: str, protocol: str) -> tuple[str, ...]:
    """The modules a protocol's trial page loads under `static_dir` (names for url_for('static')): its page
    module, the files loader, and every module they import, followed through static/js."""
    root = Path(static_dir)
    seen: list[str] = []
    todo = [(PAGE_MODULES[protocol], "its template"), (FILES_MODULE, "its template")]
    while todo:
        name, importer = todo.pop(0)
        if name in seen:
            continue
        path = root / name
        if not path.is_file():
            raise FileNotFoundError(f"{path}: a module of the {protocol} trial page, imported by {importer}")
        seen.append(name)
        for match in _IMPORT_RE.finditer(path.read_text(encoding="utf-8")):
            spec = match.group(1) or match.group(2)
            if spec.startswith(("./", "../")):
                # the URL the browser resolves the import to, relative to the importing module's
                todo.append((posixpath.normpath(posixpath.join(posixpath.dirname(name), spec)), name))
    return tuple(seen)


def module_urls(protocol: str) -> list[str]:
    """Every module a protocol's trial page imports (its own, the player's, three.js and the addons): the
    page preloads them (templates/trial.html, sliders.html, pairwise.html)."""
    imports = vendor_urls()
    names = page_modules(current_app.config["STATIC_DIR"], protocol)
    modules = [url_for("static", filename=name) for name in names]
    return [*modules, imports["three"], *(imports["three/addons/"] + addon for addon in THREE_ADDONS)]


def prefetch_module_urls() -> list[str]:
    """The running study's trial page modules, which the participant's pages before the first trial prefetch
    (templates/base.html); none when no study runs (an error page)."""
    definition = g.get("definition")
    return module_urls(definition.protocol) if definition is not None else []


def phrase_list(text: str, lang: str) -> list[str]:
    """`text` as BudouX phrases in a language written without spaces; one piece in any other."""
    parser = PHRASE_PARSERS.get(lang)
    return parser.parse(text) if parser is not None and text else [text]


def phrases(text: str, lang: str) -> Markup:
    """`text` as HTML that breaks lines only between phrases: escaped phrases joined by <wbr> (the page sets
    word-break: keep-all on them, so no other break is taken)."""
    return Markup("<wbr>").join(escape(phrase) for phrase in phrase_list(text, lang))


def page_config(
    study: ActiveStudy,
    view: PageView,
    *,
    page: int,
    n_pages: int,
    prefetch: PageView | None,
    submit_url: str,
    events_url: str,
    value_url: str | None = None,
    preview: bool = False,
) -> dict:
    """The config of a page of the study's protocol (docs/study.md, "The trial pages"): the keys every page
    has (URLs, the CSRF token, the language and texts, the figure, the limits the server enforces on what
    the page sends) and its protocol's own."""
    d = study.definition
    lang = g.lang
    keys = (*TRIAL_TEXT_KEYS, *PROTOCOL_TEXT_KEYS[d.protocol])
    slots = tuple(s.position for s in view.slots) if d.protocol == P.SLIDERS else ()
    config: dict = {
        "protocol": d.protocol,
        "figure": d.figure,
        "trial_index": view.trial_index,
        "n_trials": d.n_trials,
        "page": page,
        "n_pages": n_pages,
        "submit_url": submit_url,
        "events_url": events_url,
        "csrf_token": generate_csrf(),
        "lang": lang,
        "text": {key: t(key) for key in keys},
        # the same texts cut into phrases where the language needs it (the page joins them with <wbr>)
        "phrases": {key: phrase_list(t(key), lang) for key in keys} if lang in PHRASE_PARSERS else {},
        "limits": limits(slots),
        "preview": preview,
        "prefetch": None,
    }
    questions = [{"id": q.id, "text": q.text[lang]} for q in view.group.questions]
    if d.protocol == P.SLIDERS:
        config |= {
            "audio": view.group.audio,
            "question": questions[0],
            "scale": {
                "min": d.scale.min,
                "max": d.scale.max,
                "step": 1,
                "bands": [
                    {"min": lo, "max": hi, "label": label}
                    for (lo, hi), label in zip(P.SLIDER_BANDS, d.scale.labels[lang], strict=True)
                ],
            },
            "slots": [_slider_slot(s, view.group.audio) for s in view.slots],
            "value_url": value_url,
        }
        if prefetch is not None:
            config["prefetch"] = {"urls": prefetch.urls()}
        return config
    config |= {
        "positions": [s.position for s in view.slots],
        "audio_url": view.audio_url,
        "motion_urls": [s.url for s in view.slots],
        "stimuli": [{"position": s.position, "kind": s.kind, "url": s.url} for s in view.slots],
        "questions": questions,
    }
    if d.protocol == P.PAIRWISE:
        config["scale"] = {
            "min": d.scale.min,
            "max": d.scale.max,
            "forced_choice": d.scale.forced_choice,
            "choices": [{"value": v, "label": label} for v, label in d.scale.points(lang)],
        }
    else:
        config["scale"] = {"min": d.scale.min, "max": d.scale.max, "labels": list(d.scale.labels[lang])}
    if prefetch is not None:
        config["prefetch"] = {
            "audio_url": prefetch.audio_url,
            "motion_urls": [s.url for s in prefetch.slots],
            "urls": prefetch.urls(),
        }
    return config


def _slider_slot(s: SlotView, audio: bool) -> dict:
    video = s.kind == "video"
    slot = {
        "slot": s.position,
        "kind": s.kind,
        "motion_url": None if video else s.url,
        "video_url": s.url if video else None,
        "audio_url": s.audio_url,
        "listened": s.listened,
        "value": s.value,
    }
    if video:
        # a video plays its own sound, unless the group rates without speech or the slot has a clip of its own
        slot["muted"] = not audio or s.audio_url is not None
    return slot


def render_trial(
    study: ActiveStudy, config: dict, view: PageView, *, heading: str, preview: bool = False
) -> str:
    """The page of the study's protocol (docs/study.md lists each template's variables); the conditions per
    position are shown only on the researcher's preview."""
    d = study.definition
    lang = g.lang
    positions = [s.position for s in view.slots]
    conditions = [s.condition for s in view.slots] if preview else None
    common = {
        "config": config,
        "import_map": {"imports": vendor_urls()},
        "module_urls": module_urls(d.protocol),
        "heading": phrases(heading, lang),
        "play_label": phrases(d.buttons["play"][lang], lang),
        "submit_label": phrases(d.buttons["submit"][lang], lang),
        "conditions": conditions,
        "min_width": d.min_screen_width_px,
        "min_height": d.min_screen_height_px,
    }
    questions = [(q.id, q.text[lang], phrases(q.text[lang], lang)) for q in view.group.questions]
    if d.protocol == P.SLIDERS:
        bands = [
            (lo, hi, phrases(label, lang))
            for (lo, hi), label in zip(P.SLIDER_BANDS, d.scale.labels[lang], strict=True)
        ]
        extra = {
            "question": questions[0],
            "bands": bands,
            "slots": positions,
            "slot_labels": {p: t("slot_label", n=k) for k, p in enumerate(positions, start=1)},
        }
    elif d.protocol == P.PAIRWISE:
        extra = {
            "questions": questions,
            "choices": [(v, phrases(label, lang)) for v, label in d.scale.points(lang)],
            "positions": positions,
            "position_labels": {p: t(f"position_{p}") for p in positions},
        }
    else:
        extra = {
            "questions": questions,
            "scale": [(v, phrases(label, lang)) for v, label in d.scale.points(lang)],
            "positions": positions,
            "position_labels": {p: t(f"position_{p}") for p in positions},
        }
    return render_template(TEMPLATES[d.protocol], **common, **extra)
