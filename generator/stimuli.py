"""The study's stimuli (issue 4): for held-out utterances, loudness-normalised speech and original, predicted
and mismatched BVH motion, with manifest.json (docs/manifest.md), the contract `study load-stimuli` reads.
`python -m generator stimuli` writes a folder; `python -m generator check-stimuli` re-verifies one.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
CONDITIONS = ("original", "predicted", "mismatched")
POSTPROCESS_CHOICES = ("paper", "savgol", "none")
MANIFEST_NAME = "manifest.json"

# key sets of schema version 1, pinned by tests/generator/test_stimuli.py and documented in docs/manifest.md
MANIFEST_KEYS = frozenset(
    {"schema_version", "study_id", "created_utc", "generator", "fps", "conditions", "utterances", "stimuli"}
)
GENERATOR_KEYS = frozenset({"version", "checkpoint_sha256", "config", "postprocess", "seed", "stimuli"})
UTTERANCE_KEYS = frozenset({"utterance", "duration_s", "audio"})
AUDIO_KEYS = frozenset({"path", "sha256", "sr", "n_samples"})
STIMULUS_KEYS = frozenset(
    {"id", "utterance", "condition", "path", "sha256", "duration_s", "fps", "n_frames", "donor"}
)

# skeleton offsets count as equal to this many file units (BVH files carry about 6 decimals)
_OFFSET_ATOL = 1e-4
# frame times are written to a BVH with a few decimals, so an fps read back is only this close to the intended
_FPS_REL_TOL = 1e-4


class StimuliError(ValueError):
    """A stimulus set that cannot be made as asked, or a folder that does not match its manifest."""


@dataclass(frozen=True)
class StimuliConfig:
    """How a stimulus set is chosen and written; saved in the manifest (generator.stimuli).

    Loudness: every clip is set to the same RMS level over its non-silent frames (`loudness_frame_s` frames
    whose mean square is within `silence_gate_db` of the clip's loudest frame and above `silence_floor_dbfs`;
    dBFS relative to a full-scale square wave). The common level is `target_dbfs`, lowered for the whole set
    if some clip would otherwise peak above `peak_ceiling_dbfs`, so no clip is clipped or limited and all
    stay at one loudness.
    """

    study_id: str
    n_utterances: int = 15
    seed: int = 0
    fps: float | None = None  # display fps of every motion file; None: the recorded fps of the dataset
    postprocess: str = "paper"
    target_dbfs: float = -20.0
    peak_ceiling_dbfs: float = -1.0
    silence_gate_db: float = 40.0
    silence_floor_dbfs: float = -70.0
    loudness_frame_s: float = 0.05
    # a recording may outlast its audio by this much (file ends rounded differently); it is cut at its end
    max_original_trim_s: float = 0.05
    # seeded randomness among donors whose length gaps differ by less than this
    donor_jitter_s: float = 0.25

    def __post_init__(self) -> None:
        if (
            not self.study_id
            or any(c in self.study_id for c in "/\\\n")
            or self.study_id.strip() != self.study_id
        ):
            raise StimuliError(
                f"study_id {self.study_id!r}: needs a non-empty name without slashes or padding"
            )
        if not isinstance(self.n_utterances, int) or self.n_utterances < 1:
            raise StimuliError(f"n_utterances must be an integer >= 1, got {self.n_utterances!r}")
        if self.fps is not None and not 0 < self.fps <= 1000:
            raise StimuliError(f"fps must be in (0, 1000], got {self.fps}")
        if self.postprocess not in POSTPROCESS_CHOICES:
            raise StimuliError(f"postprocess must be one of {POSTPROCESS_CHOICES}, got {self.postprocess!r}")
        if not self.peak_ceiling_dbfs <= 0:
            raise StimuliError(f"peak_ceiling_dbfs must be <= 0 dBFS, got {self.peak_ceiling_dbfs}")
        if not self.target_dbfs < self.peak_ceiling_dbfs:
            raise StimuliError(
                f"target_dbfs ({self.target_dbfs}) must be below peak_ceiling_dbfs ({self.peak_ceiling_dbfs})"
            )
        if not self.silence_gate_db > 0 or not self.silence_floor_dbfs < self.target_dbfs:
            raise StimuliError(
                f"need silence_gate_db > 0 (got {self.silence_gate_db}) and silence_floor_dbfs below the "
                f"target"
                f"(got {self.silence_floor_dbfs} vs {self.target_dbfs})"
            )
        if not 0 < self.loudness_frame_s <= 1:
            raise StimuliError(f"loudness_frame_s must be in (0, 1] s, got {self.loudness_frame_s}")
        if self.max_original_trim_s < 0 or self.donor_jitter_s < 0:
            raise StimuliError(
                f"max_original_trim_s ({self.max_original_trim_s}) and donor_jitter_s "
                f"({self.donor_jitter_s}) "
                "must be >= 0"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------------------------------------- audio


def _db(power: np.ndarray | float) -> np.ndarray | float:
    return 10.0 * np.log10(np.maximum(power, 1e-30))


def active_level_dbfs(audio: np.ndarray, *, sr: int, cfg: StimuliConfig, source: str = "<audio>") -> float:
    """RMS level (dBFS) of mono audio (n_samples,) over its non-silent frames, as StimuliConfig describes."""
    frame_len = max(1, round(cfg.loudness_frame_s * sr))
    n_full = audio.size // frame_len
    frames = audio[: n_full * frame_len].reshape(n_full, frame_len) if n_full else audio[None, :]
    power = np.mean(np.square(frames, dtype=np.float64), axis=1)  # (n_frames,)
    power_db = _db(power)
    active = (power_db >= power_db.max() - cfg.silence_gate_db) & (power_db > cfg.silence_floor_dbfs)
    if not active.any():
        raise StimuliError(
            f"{source}: no {cfg.loudness_frame_s * 1000:g} ms frame is louder than "
            f"{cfg.silence_floor_dbfs} dBFS "
            f"(loudest {power_db.max():.1f} dBFS): silent audio cannot be loudness-normalised"
        )
    return float(_db(power[active].mean()))


def normalise_loudness(
    clips: Mapping[str, np.ndarray], *, sr: Mapping[str, int], cfg: StimuliConfig
) -> tuple[dict[str, np.ndarray], float]:
    """Scale mono clips (n_samples,) to one common active RMS level; returns the clips and the level (dBFS).

    The level is cfg.target_dbfs unless a clip's peak would then pass cfg.peak_ceiling_dbfs; then the whole
    set is set lower, to the highest level at which every clip's peak stays under the ceiling (logged).
    """
    levels = {name: active_level_dbfs(x, sr=sr[name], cfg=cfg, source=name) for name, x in clips.items()}
    peaks = {name: float(20.0 * np.log10(max(float(np.max(np.abs(x))), 1e-15))) for name, x in clips.items()}
    # the level a clip can reach before its peak meets the ceiling
    reachable = {name: levels[name] + cfg.peak_ceiling_dbfs - peaks[name] for name in clips}
    limiting = min(reachable, key=reachable.__getitem__)
    level = min(cfg.target_dbfs, reachable[limiting])
    if level < cfg.target_dbfs:
        log.warning(
            "audio set to %.2f dBFS, not the target %.2f dBFS: at the target %s would peak above %.1f dBFS",
            level,
            cfg.target_dbfs,
            limiting,
            cfg.peak_ceiling_dbfs,
        )
    scaled = {
        name: (x * 10.0 ** ((level - levels[name]) / 20.0)).astype(np.float32) for name, x in clips.items()
    }
    return scaled, level


# ---------------------------------------------------------------------------------- utterances and donors


def select_utterances(
    test_names: Sequence[str], n: int, *, seed: int, source: str = "the split"
) -> list[str]:
    """n held-out utterances, sorted: all of them when there are exactly n, else a seeded sample."""
    names = sorted(test_names)
    if len(names) < n:
        raise StimuliError(
            f"{source} holds {len(names)} held-out (test) utterances, fewer than the {n} asked for; "
            f"ask for --n {len(names)} or make a split with more test utterances"
        )
    if len(names) == n:
        return names
    picked = np.random.default_rng(seed).choice(len(names), size=n, replace=False)
    return sorted(names[i] for i in picked)


def choose_donors(
    need_frames: Mapping[str, int],
    pools: Sequence[Mapping[str, int]],
    *,
    fps: float,
    seed: int,
    jitter_s: float = 0.25,
) -> dict[str, str]:
    """Give every utterance in need_frames a distinct donor whose motion has at least as many frames.

    need_frames: utterance -> frames its mismatched motion must have. pools: donor name -> frames available,
    in order of preference (first the held-out utterances themselves, then other non-training ones); a later
    pool is used only as often as needed. Within that, the total length gap (s) is minimal up to a seeded
    jitter of at most jitter_s per pair, so the choice varies with the seed only among donors of similar
    length. Never the utterance itself. Raises StimuliError when no such assignment exists, naming why.
    """
    from scipy.optimize import linear_sum_assignment

    rows = list(need_frames)
    cols = [name for pool in pools for name in pool]
    if len(set(cols)) != len(cols):
        raise StimuliError(
            f"choose_donors: a donor appears in two pools: {sorted(c for c in cols if cols.count(c) > 1)}"
        )
    avail = np.array([pool[name] for pool in pools for name in pool], dtype=np.float64)  # (n_cols,)
    tier = np.concatenate([np.full(len(pool), i) for i, pool in enumerate(pools)]) if cols else np.zeros(0)
    need = np.array([need_frames[r] for r in rows], dtype=np.float64)  # (n_rows,)
    gap_s = (avail[None, :] - need[:, None]) / fps  # (n_rows, n_cols)
    allowed = (gap_s >= 0) & (np.array(rows)[:, None] != np.array(cols, dtype=object)[None, :])
    for i, name in enumerate(rows):
        if not allowed[i].any():
            longest = max((c for c in cols if c != name), key=lambda c: avail[cols.index(c)], default=None)
            other = (
                f"the longest other is {longest} ({int(avail[cols.index(longest)])} frames)"
                if longest
                else ""
            )
            raise StimuliError(
                f"no donor long enough for {name}: it needs a motion of at least {need_frames[name]} frames "
                f"({(need_frames[name] - 1) / fps:.3f} s at {fps:g} fps) from another non-training "
                "utterance; "
                f"{other}"
            )
    jitter = np.random.default_rng([seed, 0xD0]).uniform(0.0, jitter_s, size=gap_s.shape)
    # a later pool costs more than any assignment within earlier pools can, so it is used only when needed
    penalty = 1.0 + float(np.sum(np.abs(gap_s[allowed]))) + jitter_s * len(rows)
    cost = np.where(allowed, gap_s + jitter + penalty * tier[None, :], np.inf)
    try:
        row_idx, col_idx = linear_sum_assignment(cost)
    except ValueError:
        # name the obstruction (Hall's condition): the k most demanding utterances and the fewer than k
        # motions any of them may take
        order = np.argsort(-need, kind="stable")
        for k in range(1, len(rows) + 1):
            usable = allowed[order[:k]].any(axis=0)
            if usable.sum() < k:
                break
        group = ", ".join(f"{rows[i]} ({need_frames[rows[i]]})" for i in order[:k])
        usable_names = ", ".join(f"{c} ({int(a)})" for c, a, u in zip(cols, avail, usable, strict=True) if u)
        raise StimuliError(
            f"cannot give every utterance a distinct donor at least as long as it, never itself: the {k} "
            f"longest utterances, frames needed: {group}, can only take the {int(usable.sum())} motion(s) "
            f"{usable_names or '(none)'}; add non-training utterances or ask for fewer"
        ) from None
    return {rows[i]: cols[j] for i, j in zip(row_idx, col_idx, strict=True)}


# ------------------------------------------------------------------------------------------- consistency


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _within_one_frame(n_frames: int, fps: float, duration_s: float) -> bool:
    return abs((n_frames - 1) / fps - duration_s) <= 1.0 / fps + 1e-9


def _rel_path_problem(rel: Any, where: str) -> str | None:
    if not isinstance(rel, str) or not rel:
        return f"{where}: path {rel!r} is not a non-empty string"
    if "\\" in rel or rel.startswith("/") or any(part in ("", ".", "..") for part in rel.split("/")):
        return f"{where}: path {rel!r} must be relative to the folder, use '/', and stay inside it"
    return None


def _key_problems(entry: Any, keys: frozenset[str], where: str) -> list[str]:
    if not isinstance(entry, dict):
        return [f"{where}: expected an object, found {type(entry).__name__}"]
    problems = []
    if missing := sorted(keys - set(entry)):
        problems.append(f"{where}: missing keys {missing}")
    if unknown := sorted(set(entry) - keys):
        problems.append(
            f"{where}: unknown keys {unknown} (schema version {SCHEMA_VERSION} has {sorted(keys)})"
        )
    return problems


def _is_sha256(value: Any) -> bool:
    return isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _number_problems(
    entry: dict[str, Any], where: str, *, counts: Sequence[str] = (), positive: Sequence[str] = (),
    non_negative: Sequence[str] = (),
) -> list[str]:  # fmt: skip
    """Fields that are not numbers of the kind the schema says (a bool is not a number here)."""
    checks = [
        (k, "an integer >= 1", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1)
        for k in counts
    ]
    checks += [(k, "a number > 0", lambda v: _is_number(v) and v > 0) for k in positive]
    checks += [(k, "a number >= 0", lambda v: _is_number(v) and v >= 0) for k in non_negative]
    return [f"{where}: {k} {entry[k]!r} is not {kind}" for k, kind, ok in checks if not ok(entry[k])]


def manifest_problems(manifest: Any, source: str = MANIFEST_NAME) -> list[str]:
    """Schema problems of a parsed manifest (keys, types, names, conditions, donors); [] when well-formed."""
    problems = _key_problems(manifest, MANIFEST_KEYS, source)
    if not isinstance(manifest, dict):
        return problems
    if manifest.get("schema_version") != SCHEMA_VERSION:
        return [
            f"{source}: schema_version {manifest.get('schema_version')!r} is not {SCHEMA_VERSION}, "
            "the one known"
        ]
    if problems:
        return problems
    problems += _key_problems(manifest["generator"], GENERATOR_KEYS, f"{source}: generator")
    fps = manifest["fps"]
    if not _is_number(fps) or not fps > 0:
        problems.append(f"{source}: fps {fps!r} is not a positive number")
    if manifest["conditions"] != list(CONDITIONS):
        problems.append(f"{source}: conditions {manifest['conditions']!r}, expected {list(CONDITIONS)}")
    for key in ("utterances", "stimuli"):
        if not isinstance(manifest[key], list) or not manifest[key]:
            problems.append(f"{source}: {key} must be a non-empty list")
    if problems:
        return problems
    names: list[str] = []
    for i, utt in enumerate(manifest["utterances"]):
        where = f"{source}: utterances[{i}]"
        if p := _key_problems(utt, UTTERANCE_KEYS, where):
            problems += p
            continue
        names.append(utt["utterance"])
        if p := _key_problems(utt["audio"], AUDIO_KEYS, f"{where}.audio"):
            problems += p
            continue
        if p := _rel_path_problem(utt["audio"]["path"], f"{where}.audio"):
            problems.append(p)
        if not _is_sha256(utt["audio"]["sha256"]):
            problems.append(
                f"{where}.audio: sha256 {utt['audio']['sha256']!r} is not 64 lowercase hex digits"
            )
        problems += _number_problems(utt, where, non_negative=("duration_s",))
        problems += _number_problems(utt["audio"], f"{where}.audio", counts=("sr", "n_samples"))
    if len(set(names)) != len(names):
        problems.append(
            f"{source}: utterances listed twice: {sorted({n for n in names if names.count(n) > 1})}"
        )
    seen: dict[tuple[str, str], int] = {}
    for i, stim in enumerate(manifest["stimuli"]):
        where = f"{source}: stimuli[{i}]"
        if p := _key_problems(stim, STIMULUS_KEYS, where):
            problems += p
            continue
        utt, cond, donor = stim["utterance"], stim["condition"], stim["donor"]
        if stim["id"] != f"{utt}/{cond}":
            problems.append(f"{where}: id {stim['id']!r}, expected {utt}/{cond}")
        if utt not in names:
            problems.append(f"{where}: utterance {utt!r} is not in utterances[]")
        if cond not in CONDITIONS:
            problems.append(f"{where}: condition {cond!r} is not one of {list(CONDITIONS)}")
        if (utt, cond) in seen:
            problems.append(f"{where}: {utt}/{cond} is listed twice (also stimuli[{seen[utt, cond]}])")
        seen[utt, cond] = i
        if cond == "mismatched" and (not isinstance(donor, str) or donor == utt or not donor):
            problems.append(
                f"{where}: a mismatched stimulus needs a donor other than {utt!r}, found {donor!r}"
            )
        if cond != "mismatched" and donor is not None:
            problems.append(f"{where}: donor {donor!r} given for condition {cond!r}; only mismatched has one")
        if p := _rel_path_problem(stim["path"], where):
            problems.append(p)
        if not _is_sha256(stim["sha256"]):
            problems.append(f"{where}: sha256 {stim['sha256']!r} is not 64 lowercase hex digits")
        problems += _number_problems(stim, where, counts=("n_frames",), positive=("fps",),
                                     non_negative=("duration_s",))  # fmt: skip
    for utt in names:
        missing = [c for c in CONDITIONS if (utt, c) not in seen]
        if missing:
            problems.append(f"{source}: utterance {utt!r} has no stimulus for {missing}")
    return problems


def check_stimuli(folder: str | Path) -> list[str]:
    """Re-verify a stimulus folder against its manifest: every file's presence, sha256, format and length.

    Returns one line per problem, each naming the file (and expected vs found values); [] when all is well.
    Checks: the manifest schema; each WAV is 16-bit PCM mono with the sr and n_samples listed; each BVH reads,
    has the listed fps and n_frames, lasts within one frame of its audio, and all share one skeleton.
    """
    import soundfile as sf

    from generator.bvh import BVHError, read_bvh

    folder = Path(folder)
    mpath = folder / MANIFEST_NAME
    if not mpath.is_file():
        return [f"{mpath}: missing; {folder} is not a stimulus folder"]
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        return [f"{mpath}: not valid JSON: {exc}"]
    problems = manifest_problems(manifest, str(mpath))
    if problems:
        return problems

    def verify_hash(path: Path, expected: str) -> bool:
        if not path.is_file():
            problems.append(f"{path}: missing (listed in {MANIFEST_NAME})")
            return False
        found = sha256_file(path)
        if found != expected:
            problems.append(f"{path}: sha256 is {found}, the manifest says {expected}: the file has changed")
        return True

    audio_duration: dict[str, float] = {}
    for utt in manifest["utterances"]:
        audio = utt["audio"]
        path = folder / audio["path"]
        audio_duration[utt["utterance"]] = float(utt["duration_s"])
        if not verify_hash(path, audio["sha256"]):
            continue
        try:
            info = sf.info(str(path))
        except (RuntimeError, sf.LibsndfileError) as exc:
            problems.append(f"{path}: not a readable WAV file: {exc}")
            continue
        found = (info.format, info.subtype, info.channels, info.samplerate, info.frames)
        expected = ("WAV", "PCM_16", 1, audio["sr"], audio["n_samples"])
        if found != expected:
            problems.append(
                f"{path}: format, subtype, channels, sr, n_samples are {found}, the manifest expects "
                f"{expected}"
            )
        if abs(audio["n_samples"] / audio["sr"] - utt["duration_s"]) > 1e-5:
            problems.append(
                f"{mpath}: {utt['utterance']} duration_s {utt['duration_s']} is not n_samples / sr = "
                f"{audio['n_samples']} / {audio['sr']} = {audio['n_samples'] / audio['sr']:.6f}"
            )

    fps = float(manifest["fps"])
    reference = None  # (path, skeleton) of the first motion read, which every other must match
    for stim in manifest["stimuli"]:
        path = folder / stim["path"]
        if not verify_hash(path, stim["sha256"]):
            continue
        try:
            motion = read_bvh(path, frame_count="error")
        except BVHError as exc:
            problems.append(f"{path}: not a valid BVH file: {exc}")
            continue
        if abs(float(stim["fps"]) - fps) > _FPS_REL_TOL * fps or abs(motion.fps - fps) > _FPS_REL_TOL * fps:
            problems.append(
                f"{path}: fps {motion.fps:.6g} in the file, {stim['fps']} listed, the manifest's is {fps}"
            )
        if motion.n_frames != stim["n_frames"]:
            problems.append(f"{path}: {motion.n_frames} frames, the manifest says {stim['n_frames']}")
        if abs((stim["n_frames"] - 1) / fps - stim["duration_s"]) > 1e-5:
            problems.append(
                f"{path}: listed duration_s {stim['duration_s']} is not (n_frames - 1) / fps = "
                f"{(stim['n_frames'] - 1) / fps:.6f}"
            )
        audio_s = audio_duration.get(stim["utterance"])
        if audio_s is not None and not _within_one_frame(motion.n_frames, fps, audio_s):
            problems.append(
                f"{path}: lasts {(motion.n_frames - 1) / fps:.4f} s ({motion.n_frames} frames at "
                f"{fps:g} fps), "
                f"its audio {audio_s:.4f} s: more than one frame apart"
            )
        if reference is None:
            reference = (path, motion.skeleton)
        elif diff := reference[1].difference(motion.skeleton, offsets_atol=_OFFSET_ATOL):
            problems.append(f"{path}: skeleton differs from {reference[0]}: {diff}")
    return problems


def _write_wav(path: Path, audio: np.ndarray, sr: int) -> None:
    import soundfile as sf

    path.parent.mkdir(parents=True, exist_ok=True)
    sf.write(str(path), audio, sr, subtype="PCM_16", format="WAV")


def _listed_files(manifest: dict[str, Any]) -> list[str]:
    return (
        [MANIFEST_NAME]
        + [u["audio"]["path"] for u in manifest["utterances"]]
        + [s["path"] for s in manifest["stimuli"]]
    )


def _files_to_replace(out_dir: Path, study_id: str, *, force: bool) -> list[Path]:
    """Decide whether out_dir may receive study `study_id`; returns the old files to delete ([] if none).

    A new or empty folder is fine. A folder holding another study, unknown files, or (without force) the same
    study raises StimuliError: nothing is ever overwritten silently.
    """
    if not out_dir.exists():
        return []
    if not out_dir.is_dir():
        raise StimuliError(f"{out_dir}: exists and is not a folder")
    entries = sorted(p.relative_to(out_dir).as_posix() for p in out_dir.rglob("*") if not p.is_dir())
    if not entries:
        return []
    mpath = out_dir / MANIFEST_NAME
    if not mpath.is_file():
        raise StimuliError(
            f"{out_dir}: not empty ({len(entries)} files, e.g. {entries[:3]}) and holds no {MANIFEST_NAME}; "
            "choose a new or empty folder"
        )
    try:
        old = json.loads(mpath.read_text(encoding="utf-8"))
        old_id, listed = old["study_id"], set(_listed_files(old))
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise StimuliError(
            f"{mpath}: cannot be read as a stimulus manifest ({exc}); not replacing it"
        ) from exc
    if old_id != study_id:
        raise StimuliError(
            f"{out_dir} holds study {old_id!r}; it is never overwritten by study {study_id!r}: "
            "choose another --out folder (or remove the old one yourself)"
        )
    if not force:
        raise StimuliError(
            f"{out_dir} already holds study {study_id!r} ({len(listed)} files); pass --force to replace it "
            "(its files are deleted once the new set has been written and verified)"
        )
    unlisted = [e for e in entries if e not in listed]
    if unlisted:
        raise StimuliError(
            f"{out_dir} holds {len(unlisted)} files not in its manifest (e.g. {unlisted[:3]}); "
            "not replacing it"
        )
    return [out_dir / e for e in entries]


def _install(staging: Path, out_dir: Path, old_files: list[Path], study_id: str) -> None:
    """Put a verified staging folder in out_dir's place. A folder already there (empty, or holding only the
    files of the same study's previous run, `old_files`) is moved aside first and deleted after, so a failure
    part-way never leaves a mixture of two sets."""
    aside = None
    if out_dir.exists():
        aside = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
        os.replace(out_dir, aside)
    os.replace(staging, out_dir)
    if aside is not None:
        shutil.rmtree(aside)
    if old_files:
        log.warning("replaced study %r in %s: deleted the %d files of the previous run", study_id, out_dir,
                    len(old_files))  # fmt: skip


def _display_fps(motions: Mapping[str, Any], requested: float | None, dataset_dir: Path) -> float:
    if requested is not None:
        return float(requested)
    rates = sorted({round(m.fps, 6) for m in motions.values()})
    if len(rates) != 1:
        raise StimuliError(
            f"{dataset_dir}: the held-out recordings have several frame rates {rates}; choose --fps"
        )
    return float(rates[0])


def check_checkpoint(
    gen: Any, *, skeleton: Any, split: Any, held_out: Sequence[str], checkpoint: Path, reference: Path
) -> None:
    """Raise StimuliError unless the checkpoint (an infer.Generator) fits the dataset: it predicts on the
    dataset's skeleton (that of the BVH file `reference`), was trained on the same split.json test set, and
    never trained or validated on an utterance of `held_out`."""
    if diff := gen.skeleton.difference(skeleton, offsets_atol=_OFFSET_ATOL):
        raise StimuliError(
            f"{checkpoint}: its training skeleton differs from the dataset's ({reference}): {diff}"
        )
    ckpt_split = gen.info.get("split") or {}
    if not ckpt_split:
        log.warning(
            "%s records no training split: cannot check that it never saw the held-out utterances", checkpoint
        )
    seen = sorted(set(held_out) & (set(ckpt_split.get("train", ())) | set(ckpt_split.get("val", ()))))
    if seen:
        raise StimuliError(
            f"{checkpoint}: was trained or validated on held-out utterance(s) {seen[:5]} of this dataset "
            f"({len(seen)} in all): its split differs from the dataset's split.json"
        )
    if ckpt_split and tuple(sorted(ckpt_split.get("test", ()))) != tuple(sorted(split.test)):
        raise StimuliError(
            f"{checkpoint}: its recorded test utterances ({len(ckpt_split.get('test', ()))}) differ from the "
            f"dataset's split.json ({len(split.test)}): it was trained on another split or dataset"
        )


def predict_for_audio(gen: Any, audio: np.ndarray, *, sr: int, fps: float, n_frames: int,
             postprocess: str) -> Any:  # fmt: skip
    """The model's motion for `audio`, exactly n_frames long at fps.

    The network's last frame is the last whole feature hop, up to one hop before the audio ends, and
    resampling to fps floors once more; so the audio is given a tail of silence of one hop plus two display
    frames, and the prediction is cut at the audio's frame count.
    """
    from generator.infer import generate_motion

    tail = np.zeros(int(np.ceil((gen.preset.features.hop_s + 2.0 / fps) * sr)), dtype=np.float32)
    motion = generate_motion(gen, np.concatenate([audio, tail]), sr=sr, fps=fps, postprocess=postprocess)
    if motion.n_frames < n_frames:
        raise StimuliError(f"the model gave {motion.n_frames} frames at {fps:g} fps for audio of {n_frames}")
    return motion.slice_frames(0, n_frames)


def _cut_original(motion: Any, n_frames: int, *, cfg: StimuliConfig, source: Path) -> Any:
    """The recording at the display fps, cut at its end to its audio's n_frames when it is a little longer."""
    excess = motion.n_frames - n_frames
    if excess <= 0:
        return motion
    fps = motion.fps
    if excess / fps > cfg.max_original_trim_s + 1e-9:
        raise StimuliError(
            f"{source}: the motion is {excess} frames ({excess / fps:.3f} s) longer than its audio "
            f"({(n_frames - 1) / fps:.3f} s), more than max_original_trim_s = {cfg.max_original_trim_s} s"
        )
    log.info("%s: cut %d frames at its end to its audio's %d frames", source, excess, n_frames)
    return motion.slice_frames(0, n_frames)


def _check_written_motion(motion: Any, where: str, *, fps: float, duration_s: float, skeleton: Any) -> None:
    if abs(motion.fps - fps) > _FPS_REL_TOL * fps:
        raise StimuliError(f"{where}: motion at {motion.fps:g} fps, the display rate is {fps:g}")
    if diff := skeleton.difference(motion.skeleton, offsets_atol=_OFFSET_ATOL):
        raise StimuliError(f"{where}: skeleton differs from the recorded one: {diff}")
    if not _within_one_frame(motion.n_frames, fps, duration_s):
        raise StimuliError(
            f"{where}: {motion.n_frames} frames ({motion.duration_s:.4f} s) at {fps:g} fps, but the audio "
            f"lasts {duration_s:.4f} s: more than one frame apart"
        )


def make_stimuli(
    dataset_dir: str | Path,
    checkpoint: str | Path,
    out_dir: str | Path,
    cfg: StimuliConfig,
    *,
    force: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Write the stimulus set of `cfg` into out_dir and return its manifest (also out_dir/manifest.json).

    For each of cfg.n_utterances held-out (split.json test) utterances: audio/NAME.wav (16-bit PCM, mono, its
    recorded rate, loudness-normalised), motion/NAME/{original,predicted,mismatched}.bvh at one display fps.
    The predicted motion is generated from the recorded (not the normalised) audio, as in training. Everything
    is written to a staging folder beside out_dir and verified with check_stimuli before it replaces anything.
    """
    from tqdm import tqdm

    from generator import __version__
    from generator.audio import check_wav, load_wav, n_frames_for_duration
    from generator.bvh import read_bvh, write_bvh
    from generator.dataset import find_recordings, load_split
    from generator.infer import load_checkpoint
    from generator.rotations import resample_motion

    dataset_dir, checkpoint, out_dir = Path(dataset_dir), Path(checkpoint), Path(out_dir)
    old_files = _files_to_replace(out_dir, cfg.study_id, force=force)
    split = load_split(dataset_dir)
    recordings = {r.name: r for r in find_recordings(dataset_dir)}
    selected = select_utterances(
        split.test, cfg.n_utterances, seed=cfg.seed, source=str(dataset_dir / "split.json")
    )
    others = [n for n in split.test if n not in selected]

    gen = load_checkpoint(checkpoint)
    # the checkpoint's metadata as train.py records it (config.json holds the same), less the loss history
    config = json.loads(json.dumps({k: v for k, v in gen.info.items() if k != "history"}))
    recorded = {name: read_bvh(recordings[name].bvh_path) for name in [*selected, *others, *split.val]}
    check_checkpoint(gen, skeleton=recorded[selected[0]].skeleton, split=split, held_out=selected,
                     checkpoint=checkpoint, reference=recordings[selected[0]].bvh_path)  # fmt: skip
    for name, motion in recorded.items():
        if diff := recorded[selected[0]].skeleton.difference(motion.skeleton, offsets_atol=_OFFSET_ATOL):
            raise StimuliError(f"{recordings[name].bvh_path}: skeleton differs from {selected[0]}'s: {diff}")
    fps = _display_fps({n: recorded[n] for n in selected}, cfg.fps, dataset_dir)
    display = {name: resample_motion(m, fps) for name, m in recorded.items()}  # name -> Motion at fps

    raw_audio, sr = {}, {}
    for name in selected:
        sr[name] = check_wav(recordings[name].wav_path).sr
        raw_audio[name] = load_wav(recordings[name].wav_path, sr=sr[name])  # (n_samples,) at its own rate
    need = {name: n_frames_for_duration(raw_audio[name].size / sr[name], fps) for name in selected}
    pools = [{n: display[n].n_frames for n in names} for names in (selected, others, split.val)]
    donors = choose_donors(need, pools, fps=fps, seed=cfg.seed, jitter_s=cfg.donor_jitter_s)
    audio, level_dbfs = normalise_loudness(raw_audio, sr=sr, cfg=cfg)

    # staged beside out_dir, on its file system, so that installing it is a rename
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    try:
        utterances, stimuli = [], []
        for name in tqdm(selected, desc="stimuli", unit="utt", disable=not progress):
            duration_s = raw_audio[name].size / sr[name]
            donor = donors[name]
            motions = {
                "original": _cut_original(
                    display[name], need[name], cfg=cfg, source=recordings[name].bvh_path
                ),
                "predicted": predict_for_audio(
                    gen,
                    raw_audio[name],
                    sr=sr[name],
                    fps=fps,
                    n_frames=need[name],
                    postprocess=cfg.postprocess,
                ),
                "mismatched": display[donor].slice_frames(0, need[name]),  # frames deleted from its END
            }
            for cond, motion in motions.items():
                _check_written_motion(motion, f"{name}/{cond}", fps=fps, duration_s=duration_s,
                                      skeleton=display[name].skeleton)  # fmt: skip
            wav_rel = f"audio/{name}.wav"
            _write_wav(staging / wav_rel, audio[name], sr[name])
            utterances.append({
                "utterance": name,
                "duration_s": duration_s,
                "audio": {"path": wav_rel, "sha256": sha256_file(staging / wav_rel), "sr": sr[name],
                          "n_samples": int(raw_audio[name].size)},
            })  # fmt: skip
            for cond in CONDITIONS:
                rel = f"motion/{name}/{cond}.bvh"
                (staging / rel).parent.mkdir(parents=True, exist_ok=True)
                write_bvh(motions[cond], staging / rel)
                n = motions[cond].n_frames
                stimuli.append({
                    "id": f"{name}/{cond}", "utterance": name, "condition": cond, "path": rel,
                    "sha256": sha256_file(staging / rel), "duration_s": (n - 1) / fps, "fps": fps,
                    "n_frames": n,
                    "donor": donor if cond == "mismatched" else None,
                })  # fmt: skip
        manifest = {
            "schema_version": SCHEMA_VERSION,
            "study_id": cfg.study_id,
            "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "generator": {
                "version": __version__,
                "checkpoint_sha256": sha256_file(checkpoint),
                "config": config,
                "postprocess": cfg.postprocess,
                "seed": cfg.seed,
                "stimuli": cfg.to_dict() | {"fps": fps, "audio_level_dbfs": round(level_dbfs, 3)},
            },
            "fps": fps,
            "conditions": list(CONDITIONS),
            "utterances": utterances,
            "stimuli": stimuli,
        }
        (staging / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
        problems = check_stimuli(staging)
        if problems:
            raise StimuliError("the written stimuli do not verify:\n" + "\n".join(problems))
        _install(staging, out_dir, old_files, cfg.study_id)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    log.info("%s: %d utterances x %d conditions at %g fps, audio at %.2f dBFS", out_dir, len(selected),
             len(CONDITIONS), fps, level_dbfs)  # fmt: skip
    return manifest


# ------------------------------------------------------------------------------------------------------ CLI


def add_stimuli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", type=Path, required=True, help="dataset folder with its split.json")
    parser.add_argument(
        "--checkpoint", type=Path, required=True, help="trained checkpoint (runs/NAME/best.pt)"
    )
    parser.add_argument("--out", type=Path, required=True, help="stimulus folder to write (new or empty)")
    parser.add_argument(
        "--n", type=int, default=15, help="held-out utterances to use (default 15, the paper's)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the utterance and donor choice")
    parser.add_argument(
        "--fps", type=float, default=None, help="display frame rate (default: the recorded one)"
    )
    parser.add_argument("--postprocess", choices=POSTPROCESS_CHOICES, default="paper",
                        help="predicted motion post-processing (default: paper)")  # fmt: skip
    parser.add_argument(
        "--study-id", default=None, help="name of the stimulus set (default: the dataset folder's)"
    )
    parser.add_argument("--target-dbfs", type=float, default=StimuliConfig.target_dbfs,
                        help="RMS level of the non-silent audio (default %(default)s dBFS)")  # fmt: skip
    parser.add_argument("--force", action="store_true", help="replace a folder holding the SAME study id")


def run_stimuli(args: argparse.Namespace) -> int:
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        cfg = StimuliConfig(
            study_id=args.study_id or args.dataset.resolve().name,
            n_utterances=args.n,
            seed=args.seed,
            fps=args.fps,
            postprocess=args.postprocess,
            target_dbfs=args.target_dbfs,
        )
        manifest = make_stimuli(args.dataset, args.checkpoint, args.out, cfg, force=args.force)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{args.out / MANIFEST_NAME}: study {cfg.study_id!r}, {len(manifest['utterances'])} utterances, "
          f"{len(manifest['stimuli'])} motion files at {manifest['fps']:g} fps")  # fmt: skip
    return 0


def add_check_stimuli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", type=Path, help="stimulus folder holding manifest.json")


def run_check_stimuli(args: argparse.Namespace) -> int:
    problems = check_stimuli(args.folder)
    if problems:
        for line in problems:
            print(line, file=sys.stderr)
        print(f"{args.folder}: {len(problems)} problem(s)", file=sys.stderr)
        return 1
    manifest = json.loads((args.folder / MANIFEST_NAME).read_text(encoding="utf-8"))
    n_files = len(_listed_files(manifest)) - 1
    print(f"{args.folder}: study {manifest['study_id']!r}, all {n_files} files match the manifest")
    return 0
