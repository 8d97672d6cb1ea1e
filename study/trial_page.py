"""The trial page, shared by the participant's trials and the researcher's preview: its JSON config
(<script id="trial-config">, docs/study.md; read by static/js) and the rendered template, with Japanese text
cut into BudouX phrases so that lines break only between them.
"""

from __future__ import annotations

import functools
from pathlib import Path

import budoux
from flask import current_app, g, render_template, url_for
from flask_wtf.csrf import generate_csrf
from markupsafe import Markup, escape

from study.active import ActiveStudy
from study.design import POSITIONS
from study.i18n import TRIAL_TEXT_KEYS, t
from study.media import vendor_urls
from study.models import Trial
from study.payload import limits

# Languages written without spaces between words, with the BudouX parser that finds their phrases
PHRASE_PARSERS = {"ja": budoux.load_default_japanese_parser()}
# The page's module and the player's (static/js/player/, every one of which the page imports), preloaded with
# three.js so that the browser fetches them all at once instead of one import level after another
PAGE_MODULES = ("js/trial-files.js", "js/trial.js")
PLAYER_MODULES_DIR = "js/player"
THREE_ADDONS = ("loaders/BVHLoader.js",)


@functools.cache
def player_modules(static_dir: str) -> tuple[str, ...]:
    """The trial page's modules under `static_dir`, as names for url_for('static')."""
    folder = Path(static_dir) / PLAYER_MODULES_DIR
    return (*PAGE_MODULES, *(f"{PLAYER_MODULES_DIR}/{p.name}" for p in sorted(folder.glob("*.js"))))


def module_urls() -> list[str]:
    """Every module the trial page imports (its own, the player's, three.js and the addons): the trial page
    preloads them, and the participant's pages before the first trial prefetch them (templates/base.html)."""
    imports = vendor_urls()
    modules = [url_for("static", filename=name) for name in player_modules(current_app.config["STATIC_DIR"])]
    return [*modules, imports["three"], *(imports["three/addons/"] + addon for addon in THREE_ADDONS)]


def phrase_list(text: str, lang: str) -> list[str]:
    """`text` as BudouX phrases in a language written without spaces; one piece in any other."""
    parser = PHRASE_PARSERS.get(lang)
    return parser.parse(text) if parser is not None and text else [text]


def phrases(text: str, lang: str) -> Markup:
    """`text` as HTML that breaks lines only between phrases: escaped phrases joined by <wbr> (the page sets
    word-break: keep-all on them, so no other break is taken)."""
    return Markup("<wbr>").join(escape(phrase) for phrase in phrase_list(text, lang))


def page_config(
    *,
    trial_index: int,
    n_trials: int,
    audio_url: str,
    motion_urls: list[str],
    prefetch: dict | None,
    submit_url: str,
    events_url: str,
) -> dict:
    """The config every trial page gets: its URLs, the CSRF token, the language and texts, and the limits the
    server enforces on what the page sends (event types, events per batch)."""
    return {
        "trial_index": trial_index,
        "n_trials": n_trials,
        "audio_url": audio_url,
        "motion_urls": motion_urls,
        "prefetch": prefetch,
        "submit_url": submit_url,
        "events_url": events_url,
        "csrf_token": generate_csrf(),
        "lang": g.lang,
        "text": {key: t(key) for key in TRIAL_TEXT_KEYS},
        # the same texts cut into phrases where the language needs it (the page joins them with <wbr>)
        "phrases": {key: phrase_list(t(key), g.lang) for key in TRIAL_TEXT_KEYS}
        if g.lang in PHRASE_PARSERS
        else {},
        "limits": limits(),
    }


def _trial_urls(trial: Trial) -> tuple[str, list[str]]:
    audio = url_for("participant.media", token=trial.audio_token)
    motions = [url_for("participant.media", token=s.media_token) for s in trial.slots]
    return audio, motions


def trial_config(study: ActiveStudy, trial: Trial, next_trial: Trial | None) -> dict:
    """A participant's trial: opaque token URLs, no condition named; `next_trial`'s files to prefetch."""
    audio_url, motion_urls = _trial_urls(trial)
    prefetch = None
    if next_trial is not None:
        next_audio, next_motions = _trial_urls(next_trial)
        prefetch = {"audio_url": next_audio, "motion_urls": next_motions}
    return page_config(
        trial_index=trial.trial_index,
        n_trials=study.definition.n_trials,
        audio_url=audio_url,
        motion_urls=motion_urls,
        prefetch=prefetch,
        submit_url=url_for("participant.trial_submit", trial_index=trial.trial_index),
        events_url=url_for("participant.trial_events", trial_index=trial.trial_index),
    )


def render_trial(
    study: ActiveStudy, config: dict, *, heading: str, conditions: list[str] | None = None
) -> str:
    """The trial page; `conditions` (left, centre, right) is shown only on the researcher's preview."""
    d = study.definition
    lang = g.lang
    return render_template(
        "trial.html",
        config=config,
        import_map={"imports": vendor_urls()},
        module_urls=module_urls(),
        heading=phrases(heading, lang),
        positions=POSITIONS,
        position_labels={p: t(f"position_{p}") for p in POSITIONS},
        questions=[(q.id, q.text[lang], phrases(q.text[lang], lang)) for q in d.questions],
        scale=[(value, phrases(label, lang)) for value, label in enumerate(d.scale[lang], start=d.scale_min)],
        play_label=phrases(d.buttons["play"][lang], lang),
        submit_label=phrases(d.buttons["submit"][lang], lang),
        conditions=conditions,
        min_width=d.min_screen_width_px,
        min_height=d.min_screen_height_px,
    )
