"""A speech + motion dataset folder: finding its WAV/BVH pairs and turning them into cached, aligned examples.

Sits between the files and training: `load_examples` turns each pair into MFCC frames (generator.audio) and
motion resampled to the feature rate (generator.rotations), aligned frame for frame. The stored
train/val/test split is generator/split.py's; `dataset-info` is generator/dataset_info.py. See
docs/datasets.md.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from generator.audio import AudioError, FeatureConfig, align, check_wav, load_wav, mfcc
from generator.bvh import OFFSET_ATOL, Motion, Skeleton, read_bvh
from generator.errors import InputError
from generator.files import atomic_path, sha256_file
from generator.progress import progress_bar
from generator.rotations import resample_motion

log = logging.getLogger(__name__)

CACHE_DIR = ".cache"
# bump when the cached arrays change meaning, so old caches are ignored rather than misread
CACHE_VERSION = 2  # 2: resampled angles keep the file's turns (resample_motion(turns="recorded"))


class DatasetError(InputError):
    """A dataset folder that cannot be used: unpaired or unreadable files, a stale split, mixed skeletons."""


@dataclass(frozen=True)
class Recording:
    """One utterance: its speech WAV and its motion BVH."""

    name: str
    wav_path: Path
    bvh_path: Path


def _layout(root: Path) -> tuple[Path, Path]:
    """(speech dir, motion dir): the paper's speech/ + motion/ layout, or both kinds side by side in root."""
    if not root.is_dir():
        raise DatasetError(f"{root}: not a directory")
    speech, motion = root / "speech", root / "motion"
    if speech.is_dir() or motion.is_dir():
        missing = [p.name for p in (speech, motion) if not p.is_dir()]
        if missing:
            raise DatasetError(
                f"{root}: has {'speech/' if speech.is_dir() else 'motion/'} but no {missing[0]}/"
            )
        return speech, motion
    return root, root


def _files_by_stem(folder: Path, suffix: str, problems: list[str]) -> dict[str, Path]:
    found: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.is_file() and path.suffix.lower() == suffix and not path.name.startswith("."):
            if path.stem in found:
                problems.append(f"{path}: same name as {found[path.stem]}")
                continue
            found[path.stem] = path
    return found


def _bvh_problem(path: Path) -> str | None:
    """A cheap readability check; full parsing errors surface when the file is loaded."""
    try:
        with path.open("rb") as fh:
            head = fh.read(64)
    except OSError as exc:
        return f"{path}: cannot be read: {exc.strerror or exc}"
    if not head:
        return f"{path}: empty file (0 bytes)"
    if not head.lstrip(b"\xef\xbb\xbf \t\r\n").upper().startswith(b"HIERARCHY"):
        return f"{path}: does not start with HIERARCHY, not a BVH file (starts {head[:12]!r})"
    return None


def scan(root: Path) -> tuple[list[Recording], list[str]]:
    """(usable WAV/BVH pairs, one line per problem) of a dataset folder; find_recordings raises instead."""
    speech_dir, motion_dir = _layout(root)
    problems: list[str] = []
    wavs = _files_by_stem(speech_dir, ".wav", problems)
    bvhs = _files_by_stem(motion_dir, ".bvh", problems)
    problems += [f"{wavs[n]}: no matching {motion_dir / (n + '.bvh')}" for n in sorted(set(wavs) - set(bvhs))]
    problems += [f"{bvhs[n]}: no matching {speech_dir / (n + '.wav')}" for n in sorted(set(bvhs) - set(wavs))]
    recordings = []
    for name in sorted(set(wavs) & set(bvhs)):
        bad = []
        try:
            check_wav(wavs[name])
        except AudioError as exc:
            bad.append(str(exc))
        if (bvh_problem := _bvh_problem(bvhs[name])) is not None:
            bad.append(bvh_problem)
        if bad:
            problems += bad
        else:
            recordings.append(Recording(name, wavs[name], bvhs[name]))
    return recordings, problems


def find_recordings(root: str | Path) -> list[Recording]:
    """The WAV/BVH pairs of a dataset folder, sorted by name.

    Layout: `root/speech/NAME.wav` + `root/motion/NAME.bvh` (the paper's), or NAME.wav + NAME.bvh in root.
    Unpaired files, WAVs that `audio.check_wav` refuses and files that are not BVH raise ONE DatasetError
    listing every problem (`python -m generator dataset-info` lists them too, with what else it finds).
    """
    root = Path(root)
    recordings, problems = scan(root)
    if problems:
        listing = "\n  ".join(problems)
        raise DatasetError(f"{root}: {len(problems)} problem(s):\n  {listing}")
    if not recordings:
        raise DatasetError(f"{root}: no WAV/BVH pairs found (see docs/datasets.md for the layout)")
    return recordings


# ------------------------------------------------------------------------------------------------- examples


@dataclass(frozen=True, eq=False)
class Example:
    """One aligned utterance: T MFCC frames and exactly T motion frames at the feature rate."""

    name: str
    features: np.ndarray  # (T, n_mfcc) float32, NOT context-stacked (the model stacks per batch)
    motion: Motion  # resampled to cfg.fps, exactly T frames


def _cache_key(rec: Recording, cfg: FeatureConfig, tolerance_frames: int) -> str:
    recipe = json.dumps(
        {"version": CACHE_VERSION, "features": cfg.to_dict(), "tolerance_frames": tolerance_frames,
         "wav": sha256_file(rec.wav_path), "bvh": sha256_file(rec.bvh_path)},
        sort_keys=True,
    )  # fmt: skip
    return hashlib.sha256(recipe.encode()).hexdigest()[:24]


def _compute_example(rec: Recording, cfg: FeatureConfig, tolerance_frames: int) -> Example:
    features = mfcc(load_wav(rec.wav_path, sr=cfg.sr), cfg)  # (T, n_mfcc)
    # the angles stay on the turns the file holds them on: the paper's target is the BVH's numbers
    motion = resample_motion(read_bvh(rec.bvh_path), cfg.fps, turns="recorded")
    features, motion = align(
        features, motion, tolerance_frames=tolerance_frames, fps=cfg.fps, source=rec.bvh_path
    )
    return Example(rec.name, features, motion)


def _load_cached(path: Path, rec: Recording) -> Example | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            motion = Motion(
                Skeleton.from_arrays(z),
                float(z["frame_time_s"]),
                np.array(z["values"], dtype=np.float64),
                source=str(rec.bvh_path),
                notes=tuple(str(n) for n in z["notes"]),
            )
            return Example(rec.name, np.array(z["features"], dtype=np.float32), motion)
    except (OSError, KeyError, ValueError) as exc:
        log.warning("%s: unreadable cache entry, recomputing (%s)", path, exc)
        return None


def _save_cached(path: Path, ex: Example) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        np.savez(
            tmp,
            features=ex.features,
            values=ex.motion.values,
            frame_time_s=np.float64(ex.motion.frame_time_s),
            notes=np.array(ex.motion.notes, dtype=str),
            **ex.motion.skeleton.to_arrays(),
        )


def load_examples(
    root: str | Path,
    cfg: FeatureConfig,
    names: list[str] | tuple[str, ...],
    *,
    cache: bool = True,
    progress: bool = True,
    tolerance_frames: int = 2,
) -> list[Example]:
    """Examples for `names` of the dataset at `root`, in the order given.

    WAV -> MFCC (T, n_mfcc); BVH -> resample_motion to cfg.fps (angles on the file's turns) -> align within
    `tolerance_frames` (AlignmentError beyond it). With cache=True the features and resampled motion are kept
    in root/.cache/ as .npz, keyed by the sha256 of both files, the feature config and the tolerance. Every
    recording must share the first one's skeleton; the first that does not raises DatasetError naming it and
    what differs.
    """
    root = Path(root)
    by_name = {r.name: r for r in find_recordings(root)}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise DatasetError(f"{root}: no recording named {unknown[:5]} ({len(unknown)} unknown)")
    examples: list[Example] = []
    reference: Example | None = None
    for name in progress_bar(names, enabled=progress, desc=f"loading {root.name}", unit="utt"):
        rec = by_name[name]
        example = None
        if cache:
            cache_path = root / CACHE_DIR / f"{name}-{_cache_key(rec, cfg, tolerance_frames)}.npz"
            if cache_path.is_file():
                example = _load_cached(cache_path, rec)
        if example is None:
            example = _compute_example(rec, cfg, tolerance_frames)
            if cache:
                _save_cached(cache_path, example)
        if reference is None:
            reference = example
        elif (
            diff := reference.motion.skeleton.difference(example.motion.skeleton, offsets_atol=OFFSET_ATOL)
        ) is not None:
            raise DatasetError(
                f"{rec.bvh_path}: skeleton differs from {by_name[reference.name].bvh_path}: {diff}; all "
                f"recordings of a dataset must share one skeleton"
            )
        examples.append(example)
    return examples
