"""The stimulus manifest contract (docs/manifest.md): manifest.schema.json plus the rules across fields that
no JSON Schema states. Used by the generator's writer and check-stimuli and by the study's load-stimuli; no
file access here (each side re-verifies the files itself).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

from contracts.validation import ContractError, got, schema_problems

SCHEMA_FILE = "manifest.schema.json"
SCHEMA_VERSION = 1
MANIFEST_NAME = "manifest.json"
# the condition whose motion is another utterance's recording: it, and only it, names that donor utterance
DONOR_CONDITION = "mismatched"
# duration_s against its formula ((n_frames - 1) / fps, n_samples / sr): a writer may round it to the ms
DURATION_ATOL_S = 1e-3
# a stimulus's fps against the manifest's: the same number, written twice
FPS_REL_TOL = 1e-6
# "within one frame" of the audio, with room for the float rounding of both durations
FRAME_SLACK_S = 1e-6


def manifest_problems(manifest: object, *, source: str = MANIFEST_NAME) -> list[str]:
    """Every way a parsed manifest breaks the contract, one line each naming `source` and the field; [] when
    it is well-formed. An unknown schema_version is the only problem reported (the rest would be noise)."""
    if not isinstance(manifest, dict):
        return [f"{source}: <top>: the manifest must be a JSON object, got {got(manifest)}"]
    version = manifest.get("schema_version")
    if "schema_version" in manifest and (isinstance(version, bool) or version != SCHEMA_VERSION):
        return [f"{source}: schema_version: this app reads version {SCHEMA_VERSION}, got {version!r}"]
    return schema_problems(manifest, SCHEMA_FILE, source=source) + cross_field_problems(
        manifest, source=source
    )


def check_manifest(manifest: object, *, source: str = MANIFEST_NAME) -> dict[str, Any]:
    """The manifest itself when it is well-formed; else ContractError with every problem."""
    problems = manifest_problems(manifest, source=source)
    if problems:
        raise ContractError(problems)
    return manifest  # type: ignore[return-value]  # a dict: manifest_problems checked it


def _number(value: Any) -> float | None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    return float(value) if ok else None


def _count(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value > 0 else None


def _entries(manifest: dict[str, Any], key: str) -> list[tuple[int, dict[str, Any]]]:
    value = manifest.get(key)
    return [(i, e) for i, e in enumerate(value) if isinstance(e, dict)] if isinstance(value, list) else []


def _audio_durations(manifest: dict[str, Any], source: str, problems: list[str]) -> dict[str, float | None]:
    """utterance name -> its audio's duration_s (None when not a number); problems of utterances[] added."""
    durations: dict[str, float | None] = {}
    for i, utt in _entries(manifest, "utterances"):
        where = f"{source}: utterances[{i}]"
        name, duration_s = utt.get("utterance"), _number(utt.get("duration_s"))
        if not isinstance(name, str):
            continue
        if name in durations:
            problems.append(f"{where}.utterance: {name!r} is listed twice")
        durations[name] = duration_s
        audio = utt.get("audio")
        sr = _count(audio.get("sr")) if isinstance(audio, dict) else None
        n_samples = _count(audio.get("n_samples")) if isinstance(audio, dict) else None
        if duration_s is not None and sr and n_samples and abs(duration_s - n_samples / sr) > DURATION_ATOL_S:
            problems.append(
                f"{where}.duration_s: is {duration_s}, but n_samples / sr = {n_samples} / {sr} = "
                f"{n_samples / sr:.4f}"
            )
    return durations


def cross_field_problems(manifest: dict[str, Any], *, source: str = MANIFEST_NAME) -> list[str]:
    """The rules across fields (docs/manifest.md), checked on whatever parts have the right types."""
    problems: list[str] = []
    audio_s = _audio_durations(manifest, source, problems)
    conditions = manifest.get("conditions")
    conditions = [c for c in conditions if isinstance(c, str)] if isinstance(conditions, list) else []
    fps = _number(manifest.get("fps"))
    seen: dict[tuple[str, str], int] = {}
    for i, stim in _entries(manifest, "stimuli"):
        where = f"{source}: stimuli[{i}]"
        utt, cond, donor = stim.get("utterance"), stim.get("condition"), stim.get("donor")
        if not isinstance(utt, str) or not isinstance(cond, str):
            continue
        if isinstance(stim.get("id"), str) and stim["id"] != f"{utt}/{cond}":
            problems.append(f"{where}.id: {stim['id']!r}, expected {utt}/{cond} (UTTERANCE/CONDITION)")
        if utt not in audio_s:
            problems.append(f"{where}.utterance: {utt!r} is not among utterances[]")
        if cond not in conditions:
            problems.append(f"{where}.condition: {cond!r} is not one of {conditions}")
        if (utt, cond) in seen:
            problems.append(
                f"{where}: a second stimulus for {utt}/{cond} (the first is stimuli[{seen[utt, cond]}])"
            )
        seen.setdefault((utt, cond), i)
        if cond == DONOR_CONDITION and (not isinstance(donor, str) or donor == utt):
            problems.append(
                f"{where}.donor: a {DONOR_CONDITION} stimulus needs a donor other than {utt!r}, got {donor!r}"
            )
        elif cond != DONOR_CONDITION and donor is not None:
            problems.append(f"{where}.donor: only {DONOR_CONDITION} stimuli have a donor, got {donor!r}")
        problems += _motion_problems(stim, where, fps, audio_s.get(utt))
    missing = [f"{u}/{c}" for u in audio_s for c in conditions if (u, c) not in seen]
    if missing:
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        problems.append(f"{source}: stimuli: no stimulus for {missing[:5]}{more}")
    problems += _generator_problems(manifest, source, fps, len(audio_s))
    paths = [
        u["audio"].get("path")
        for _, u in _entries(manifest, "utterances")
        if isinstance(u.get("audio"), dict)
    ]
    paths += [s.get("path") for _, s in _entries(manifest, "stimuli")]
    twice = sorted(p for p, n in Counter(p for p in paths if isinstance(p, str)).items() if n > 1)
    if twice:
        problems.append(f"{source}: files listed more than once: {twice[:5]}")
    return problems


def _motion_problems(stim: dict[str, Any], where: str, fps: float | None, audio_s: float | None) -> list[str]:
    s_fps, n_frames, duration_s = (
        _number(stim.get("fps")),
        _count(stim.get("n_frames")),
        _number(stim.get("duration_s")),
    )
    problems = []
    if s_fps and fps and not math.isclose(s_fps, fps, rel_tol=FPS_REL_TOL):
        problems.append(f"{where}.fps: is {s_fps}, the manifest's fps is {fps}")
    if s_fps and n_frames and duration_s is not None:
        expected_s = (n_frames - 1) / s_fps
        if abs(duration_s - expected_s) > DURATION_ATOL_S:
            problems.append(
                f"{where}.duration_s: is {duration_s}, but (n_frames - 1) / fps = {expected_s:.4f}"
            )
        elif audio_s is not None and abs(duration_s - audio_s) > 1 / s_fps + FRAME_SLACK_S:
            problems.append(
                f"{where}.duration_s: the motion lasts {duration_s:.4f} s, its audio {audio_s:.4f} s: "
                "more than one frame apart"
            )
    return problems


def _generator_problems(
    manifest: dict[str, Any], source: str, fps: float | None, n_utterances: int
) -> list[str]:
    """generator.stimuli describes this very set: its study_id, fps and number of utterances."""
    gen = manifest.get("generator")
    cfg = gen.get("stimuli") if isinstance(gen, dict) else None
    if not isinstance(cfg, dict):
        return []
    where = f"{source}: generator.stimuli"
    problems = []
    study_id = manifest.get("study_id")
    if isinstance(cfg.get("study_id"), str) and isinstance(study_id, str) and cfg["study_id"] != study_id:
        problems.append(
            f"{where}.study_id: {cfg['study_id']!r}, the manifest's study_id is {manifest.get('study_id')!r}"
        )
    cfg_fps = _number(cfg.get("fps"))
    if cfg_fps and fps and not math.isclose(cfg_fps, fps, rel_tol=FPS_REL_TOL):
        problems.append(f"{where}.fps: {cfg_fps}, the manifest's fps is {fps}")
    if _count(cfg.get("n_utterances")) and n_utterances and cfg["n_utterances"] != n_utterances:
        problems.append(f"{where}.n_utterances: {cfg['n_utterances']}, but utterances[] lists {n_utterances}")
    return problems
