"""Reading the generator's stimulus manifest (docs/manifest.md) into the study database: `flask load-stimuli`.

Every field is checked and every file's sha256 re-verified before anything is written; loading the same
manifest again changes nothing, and a different study is refused unless `--replace` makes it the active one.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path, PurePosixPath
from typing import Any

import click
from flask import current_app
from flask.cli import with_appcontext
from sqlalchemy import select, update

from study.db import write_transaction
from study.definition import DEFAULT_DEFINITION, load_definition
from study.models import Stimulus, Study, Utterance

SCHEMA_VERSION = 1
_HEX = set("0123456789abcdef")


class ManifestError(ValueError):
    """A manifest that does not match docs/manifest.md or its files; the message names the file and field."""


def _fail(src: Path, field: str, message: str) -> None:
    raise ManifestError(f"{src}: {field}: {message}")


def _field(obj: dict[str, Any], key: str, kind: type | tuple[type, ...], src: Path, where: str) -> Any:
    name = f"{where}.{key}" if where else key
    if not isinstance(obj, dict):
        _fail(src, where or "<top>", f"expected an object, got {type(obj).__name__}")
    if key not in obj:
        _fail(src, name, "is missing")
    value = obj[key]
    # bool is an int in Python but never a valid count, rate or id here
    if isinstance(value, bool) or not isinstance(value, kind):
        kind_name = " or ".join(k.__name__ for k in kind) if isinstance(kind, tuple) else kind.__name__
        _fail(src, name, f"expected {kind_name}, got {type(value).__name__} {value!r}")
    return value


def _sha(obj: dict[str, Any], src: Path, where: str) -> str:
    value = _field(obj, "sha256", str, src, where)
    if len(value) != 64 or not set(value) <= _HEX:
        _fail(src, f"{where}.sha256", f"expected 64 lowercase hex digits, got {value!r}")
    return value


def _rel_path(obj: dict[str, Any], src: Path, where: str) -> str:
    value = _field(obj, "path", str, src, where)
    p = PurePosixPath(value)
    if p.is_absolute() or ".." in p.parts or "\\" in value or not value:
        _fail(src, f"{where}.path", f"must be a relative path inside the stimulus folder, got {value!r}")
    return value


def _verify_file(root: Path, rel: str, sha256: str, src: Path, where: str) -> None:
    path = root / rel
    if not path.is_file():
        _fail(src, f"{where}.path", f"file {path} does not exist")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if digest != sha256:
        _fail(src, f"{where}.sha256", f"{rel} has sha256 {digest}, the manifest says {sha256}")


def validate_manifest(manifest_path: Path, conditions: tuple[str, ...], n_trials: int) -> dict[str, Any]:
    """Read and check a manifest and every file it names; returns the parsed JSON."""
    src = Path(manifest_path)
    try:
        data = json.loads(src.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ManifestError(f"{src}: no such manifest file") from None
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{src}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        _fail(src, "<top>", "the manifest must be a JSON object")
    version = _field(data, "schema_version", int, src, "")
    if version != SCHEMA_VERSION:
        _fail(src, "schema_version", f"this app reads version {SCHEMA_VERSION}, got {version}")
    study_id = _field(data, "study_id", str, src, "")
    if not study_id.strip():
        _fail(src, "study_id", "is empty")
    _field(data, "created_utc", str, src, "")
    gen = _field(data, "generator", dict, src, "")
    for key, kind in (("version", str), ("checkpoint_sha256", str), ("config", dict), ("postprocess", str)):
        _field(gen, key, kind, src, "generator")
    fps = float(_field(data, "fps", (int, float), src, ""))
    if not fps > 0:
        _fail(src, "fps", f"must be positive, got {fps}")
    manifest_conditions = _field(data, "conditions", list, src, "")
    if sorted(manifest_conditions) != sorted(conditions):
        _fail(
            src,
            "conditions",
            f"the study definition uses {list(conditions)}, the manifest has {manifest_conditions}",
        )
    utterances = _field(data, "utterances", list, src, "")
    if len(utterances) != n_trials:
        _fail(
            src,
            "utterances",
            f"the study definition has n_trials = {n_trials}, the manifest {len(utterances)} utterances",
        )
    root = src.parent
    audio_duration: dict[str, float] = {}
    for i, u in enumerate(utterances):
        where = f"utterances[{i}]"
        name = _field(u, "utterance", str, src, where)
        if name in audio_duration:
            _fail(src, f"{where}.utterance", f"{name!r} appears twice")
        audio = _field(u, "audio", dict, src, where)
        sr = _field(audio, "sr", int, src, f"{where}.audio")
        n_samples = _field(audio, "n_samples", int, src, f"{where}.audio")
        if sr <= 0 or n_samples <= 0:
            _fail(src, f"{where}.audio", f"sr and n_samples must be positive, got {sr} and {n_samples}")
        duration_s = float(_field(u, "duration_s", (int, float), src, where))
        if not math.isclose(duration_s, n_samples / sr, abs_tol=1e-3):
            _fail(src, f"{where}.duration_s", f"is {duration_s}, but n_samples / sr = {n_samples / sr:.4f}")
        _verify_file(
            root,
            _rel_path(audio, src, f"{where}.audio"),
            _sha(audio, src, f"{where}.audio"),
            src,
            f"{where}.audio",
        )
        audio_duration[name] = duration_s
    stimuli = _field(data, "stimuli", list, src, "")
    seen: set[tuple[str, str]] = set()
    for i, s in enumerate(stimuli):
        where = f"stimuli[{i}]"
        utt = _field(s, "utterance", str, src, where)
        cond = _field(s, "condition", str, src, where)
        _field(s, "id", str, src, where)
        if utt not in audio_duration:
            _fail(src, f"{where}.utterance", f"{utt!r} is not among utterances[]")
        if cond not in conditions:
            _fail(src, f"{where}.condition", f"{cond!r} is not one of {list(conditions)}")
        if (utt, cond) in seen:
            _fail(src, where, f"a second stimulus for {utt}/{cond}")
        seen.add((utt, cond))
        n_frames = _field(s, "n_frames", int, src, where)
        s_fps = float(_field(s, "fps", (int, float), src, where))
        duration_s = float(_field(s, "duration_s", (int, float), src, where))
        if n_frames < 2 or not math.isclose(duration_s, (n_frames - 1) / s_fps, abs_tol=1e-3):
            _fail(
                src,
                f"{where}.duration_s",
                f"is {duration_s}, but (n_frames - 1) / fps = {(n_frames - 1) / s_fps:.4f}",
            )
        if abs(duration_s - audio_duration[utt]) > 1.0 / s_fps + 1e-6:
            _fail(
                src,
                f"{where}.duration_s",
                f"motion lasts {duration_s:.4f} s, its audio {audio_duration[utt]:.4f} s: "
                "more than one frame apart",
            )
        donor = s.get("donor")
        if cond == "mismatched":
            if not isinstance(donor, str) or donor == utt:
                _fail(
                    src,
                    f"{where}.donor",
                    f"a mismatched stimulus needs a donor other than {utt!r}, got {donor!r}",
                )
        elif donor is not None:
            _fail(src, f"{where}.donor", f"only mismatched stimuli have a donor, got {donor!r}")
        _verify_file(root, _rel_path(s, src, where), _sha(s, src, where), src, where)
    missing = [f"{u}/{c}" for u in audio_duration for c in conditions if (u, c) not in seen]
    if missing:
        _fail(src, "stimuli", f"no stimulus for {missing[:5]}{' ...' if len(missing) > 5 else ''}")
    return data


def load_stimuli(
    manifest_path: str | Path, *, definition_path: str | Path | None = None, replace: bool = False
) -> str:
    """Validate the manifest and store it with the definition as the active study; returns what was done."""
    manifest_path = Path(manifest_path).resolve()
    definition_path = definition_path or current_app.config.get("DEFINITION") or DEFAULT_DEFINITION
    definition, raw_definition = load_definition(definition_path)
    data = validate_manifest(manifest_path, definition.conditions, definition.n_trials)
    manifest_sha = hashlib.sha256(manifest_path.read_bytes()).hexdigest()
    definition_sha = hashlib.sha256(json.dumps(raw_definition, sort_keys=True).encode()).hexdigest()
    with write_transaction() as session:
        existing = session.scalars(select(Study).where(Study.study_id == data["study_id"])).one_or_none()
        active = session.scalars(select(Study).where(Study.is_active)).one_or_none()
        if existing is not None:
            if existing.manifest_sha256 != manifest_sha:
                raise ManifestError(
                    f"{manifest_path}: study_id: {data['study_id']!r} is already loaded from a different "
                    f"manifest (sha256 {existing.manifest_sha256[:12]}..., this one {manifest_sha[:12]}...); "
                    "a study's stimuli "
                    "never change under collected answers: give the new set its own study_id"
                )
            if existing.definition_sha256 != definition_sha:
                raise ManifestError(
                    f"{manifest_path}: study {data['study_id']!r} was loaded with another definition than "
                    f"{definition_path}; answers collected under one definition are not continued under "
                    "another"
                )
            if existing.is_active:
                return f"study {data['study_id']!r} is already loaded and active: nothing changed"
            if not replace:
                raise ManifestError(
                    f"{manifest_path}: study {data['study_id']!r} is loaded but {active.study_id!r} is "
                    "active; "
                    "pass --replace to make it active again"
                )
            session.execute(update(Study).values(is_active=False))
            existing.is_active = True
            return f"study {data['study_id']!r} is active again"
        if active is not None and not replace:
            raise ManifestError(
                f"{manifest_path}: study_id: the database runs study {active.study_id!r}; refusing to load "
                f"{data['study_id']!r} beside it (pass --replace to make the new study the active one; "
                "the old one's answers stay in the database)"
            )
        session.execute(update(Study).values(is_active=False))
        study = Study(
            study_id=data["study_id"],
            manifest_sha256=manifest_sha,
            manifest=data,
            definition=raw_definition,
            definition_sha256=definition_sha,
            stimuli_dir=str(manifest_path.parent),
            fps=float(data["fps"]),
            is_active=True,
        )
        session.add(study)
        by_name: dict[str, Utterance] = {}
        for i, u in enumerate(data["utterances"]):
            utt = Utterance(
                study=study,
                manifest_index=i,
                utterance_id=u["utterance"],
                audio_path=u["audio"]["path"],
                audio_sha256=u["audio"]["sha256"],
                sr=u["audio"]["sr"],
                n_samples=u["audio"]["n_samples"],
                duration_s=float(u["duration_s"]),
            )
            session.add(utt)
            by_name[utt.utterance_id] = utt
        for s in data["stimuli"]:
            session.add(
                Stimulus(
                    utterance=by_name[s["utterance"]],
                    stimulus_id=s["id"],
                    condition=s["condition"],
                    path=s["path"],
                    sha256=s["sha256"],
                    duration_s=float(s["duration_s"]),
                    fps=float(s["fps"]),
                    n_frames=s["n_frames"],
                    donor=s.get("donor"),
                )
            )
    n = len(data["utterances"])
    n_conditions = len(definition.conditions)
    return (
        f"loaded study {data['study_id']!r}: {n} utterances x {n_conditions} conditions, all sha256 verified"
    )


@click.command("load-stimuli")
@click.argument("manifest", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--definition",
    "definition_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="study definition JSON (default STUDY_DEFINITION or study/definitions/paper.json)",
)
@click.option("--replace", is_flag=True, help="make this study the active one although another is loaded")
@with_appcontext
def load_stimuli_command(manifest: Path, definition_path: Path | None, replace: bool) -> None:
    """Validate MANIFEST (schema and every sha256) and load its study."""
    from study.definition import DefinitionError

    try:
        click.echo(load_stimuli(manifest, definition_path=definition_path, replace=replace))
    except (ManifestError, DefinitionError) as exc:
        raise click.ClickException(str(exc)) from None
