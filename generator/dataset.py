"""A speech + motion dataset folder: finding WAV/BVH pairs, the stored train/val/test split, cached examples.

Sits between the files and training: `load_examples` turns each pair into MFCC frames (generator.audio) and
motion resampled to the feature rate (generator.rotations), aligned frame for frame. See docs/datasets.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import sys
import warnings
from collections import Counter
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np

from generator.audio import AudioError, FeatureConfig, align, check_wav, load_wav, mfcc
from generator.bvh import BVHWarning, Motion, Skeleton, read_bvh
from generator.rotations import resample_motion

log = logging.getLogger(__name__)

SPLIT_FILE = "split.json"
CACHE_DIR = ".cache"
# bump when the cached arrays change meaning, so old caches are ignored rather than misread
CACHE_VERSION = 1
# skeletons count as one when their offsets agree to this many units (BVH files carry ~6 decimals)
OFFSET_ATOL = 1e-4


class DatasetError(ValueError):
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


def _scan(root: Path) -> tuple[list[Recording], list[str]]:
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


@overload
def find_recordings(root: str | Path, *, skip_bad: Literal[False] = ...) -> list[Recording]: ...
@overload
def find_recordings(root: str | Path, *, skip_bad: Literal[True]) -> tuple[list[Recording], list[str]]: ...
def find_recordings(
    root: str | Path, *, skip_bad: bool = False
) -> list[Recording] | tuple[list[Recording], list[str]]:
    """The WAV/BVH pairs of a dataset folder, sorted by name.

    Layout: `root/speech/NAME.wav` + `root/motion/NAME.bvh` (the paper's), or NAME.wav + NAME.bvh in root.
    Unpaired files, WAVs that `audio.check_wav` refuses and files that are not BVH raise ONE DatasetError
    listing every problem. With skip_bad=True those are skipped instead and the result is
    (recordings, problems), so the caller holds the list of what was left out.
    """
    root = Path(root)
    recordings, problems = _scan(root)
    if skip_bad:
        for problem in problems:
            log.warning("skipped: %s", problem)
        return recordings, problems
    if problems:
        listing = "\n  ".join(problems)
        raise DatasetError(f"{root}: {len(problems)} problem(s) (skip_bad=True skips them):\n  {listing}")
    if not recordings:
        raise DatasetError(f"{root}: no WAV/BVH pairs found (see docs/datasets.md for the layout)")
    return recordings


# ------------------------------------------------------------------------------------------------ the split


@dataclass(frozen=True)
class SplitConfig:
    """Held-out test utterances for the study first (the paper's 15), then train/val of the rest (90/10)."""

    n_test: int = 15
    val_fraction: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.n_test, int) or self.n_test < 0:
            raise DatasetError(f"SplitConfig.n_test = {self.n_test!r}: expected an integer >= 0")
        if not 0.0 <= self.val_fraction < 1.0:
            raise DatasetError(f"SplitConfig.val_fraction = {self.val_fraction!r}: expected 0 <= value < 1")
        if not isinstance(self.seed, int):
            raise DatasetError(f"SplitConfig.seed = {self.seed!r}: expected an integer")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SplitConfig:
        known = {f.name for f in fields(cls)}
        if set(data) != known:
            raise DatasetError(f"SplitConfig.from_dict: expected keys {sorted(known)}, got {sorted(data)}")
        return cls(**data)


@dataclass(frozen=True)
class Split:
    """Utterance names of each part, each tuple sorted; the three are disjoint."""

    config: SplitConfig
    test: tuple[str, ...]
    train: tuple[str, ...]
    val: tuple[str, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(sorted(self.test + self.train + self.val))

    def to_dict(self) -> dict[str, Any]:
        return {"config": self.config.to_dict(), "test": list(self.test), "train": list(self.train),
                "val": list(self.val)}  # fmt: skip


def make_split(names: list[str] | tuple[str, ...], cfg: SplitConfig) -> Split:
    """Split utterance names (never windows of them) with a seeded permutation of the sorted names.

    The first cfg.n_test of the permutation are the held-out test set; of the rest, round(val_fraction * n)
    (at least 1 when val_fraction > 0) are validation and the others train. Same names + config, same split.
    """
    counts = Counter(names)
    duplicates = sorted(n for n, c in counts.items() if c > 1)
    if duplicates:
        raise DatasetError(f"make_split: duplicate utterance names {duplicates[:5]}")
    ordered = sorted(counts)
    n_rest = len(ordered) - cfg.n_test
    n_val = 0 if cfg.val_fraction == 0 else max(1, round(cfg.val_fraction * n_rest))
    if n_rest - n_val < 1:
        raise DatasetError(
            f"make_split: {len(ordered)} utterances are too few for {cfg.n_test} test + {n_val} validation "
            f"+ at least 1 training utterance"
        )
    order = np.random.default_rng(cfg.seed).permutation(len(ordered))
    picked = [ordered[i] for i in order]
    return Split(
        config=cfg,
        test=tuple(sorted(picked[: cfg.n_test])),
        val=tuple(sorted(picked[cfg.n_test : cfg.n_test + n_val])),
        train=tuple(sorted(picked[cfg.n_test + n_val :])),
    )


def _read_split_file(path: Path) -> Split:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        split = Split(
            config=SplitConfig.from_dict(data["config"]),
            test=tuple(data["test"]),
            train=tuple(data["train"]),
            val=tuple(data["val"]),
        )
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise DatasetError(f"{path}: not a readable split file: {exc}") from exc
    overlap = (
        (set(split.test) & set(split.train))
        | (set(split.test) & set(split.val))
        | (set(split.train) & set(split.val))
    )
    if overlap:
        raise DatasetError(f"{path}: utterances in more than one part: {sorted(overlap)[:5]}")
    return split


def _check_split_matches(split: Split, names: list[str], path: Path) -> None:
    stored, present = set(split.names), set(names)
    if stored != present:
        gone, new = sorted(stored - present), sorted(present - stored)
        raise DatasetError(
            f"{path}: the stored split does not match the folder: {len(gone)} stored utterance(s) missing "
            f"{gone[:5]}, {len(new)} utterance(s) not in the split {new[:5]}; delete {path.name} to re-split "
            f"(the held-out test utterances may change)"
        )


def load_split(root: str | Path) -> Split:
    """The split stored in root/split.json, checked against the recordings in the folder."""
    root = Path(root)
    path = root / SPLIT_FILE
    if not path.is_file():
        raise DatasetError(f"{path}: no stored split (ensure_split creates one)")
    split = _read_split_file(path)
    _check_split_matches(split, [r.name for r in find_recordings(root)], path)
    return split


def ensure_split(root: str | Path, cfg: SplitConfig) -> Split:
    """The stored split of `root`, or a new one made with `cfg` and saved as root/split.json.

    A stored split made with a different config, or whose names do not match the folder, is an error: every
    step (training, evaluation, stimuli) must use the same held-out utterances.
    """
    root = Path(root)
    path = root / SPLIT_FILE
    names = [r.name for r in find_recordings(root)]
    if path.is_file():
        split = _read_split_file(path)
        if split.config != cfg:
            raise DatasetError(
                f"{path}: stored split was made with {split.config}, this run asks for {cfg}; use the stored "
                f"config or delete {path.name}"
            )
        _check_split_matches(split, names, path)
        return split
    split = make_split(names, cfg)
    save_split(root, split)
    log.info(
        "%s: new split, %d test / %d train / %d val", path, len(split.test), len(split.train), len(split.val)
    )
    return split


def save_split(root: str | Path, split: Split) -> Path:
    """Write `split` as root/split.json (config and names) and return the path."""
    path = Path(root) / SPLIT_FILE
    _write_json_atomic(path, split.to_dict())
    return path


def _write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


# ------------------------------------------------------------------------------------------------- examples


@dataclass(frozen=True, eq=False)
class Example:
    """One aligned utterance: T MFCC frames and exactly T motion frames at the feature rate."""

    name: str
    features: np.ndarray  # (T, n_mfcc) float32, NOT context-stacked (the model stacks per batch)
    motion: Motion  # resampled to cfg.fps, exactly T frames


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _cache_key(rec: Recording, cfg: FeatureConfig, tolerance_frames: int) -> str:
    recipe = json.dumps(
        {"version": CACHE_VERSION, "features": cfg.to_dict(), "tolerance_frames": tolerance_frames,
         "wav": _sha256(rec.wav_path), "bvh": _sha256(rec.bvh_path)},
        sort_keys=True,
    )  # fmt: skip
    return hashlib.sha256(recipe.encode()).hexdigest()[:24]


def _skeleton_arrays(sk: Skeleton) -> dict[str, np.ndarray]:
    """A skeleton as plain arrays (no pickle): per-joint channel lists flattened with their counts."""
    end_sites = np.full((sk.n_joints, 3), np.nan)
    for j, site in enumerate(sk.end_sites):
        if site is not None:
            end_sites[j] = site
    return {
        "sk_names": np.array(sk.names, dtype=str),
        "sk_parents": np.asarray(sk.parents, dtype=np.int64),
        "sk_offsets": np.asarray(sk.offsets, dtype=np.float64),
        "sk_channel_counts": np.array([len(c) for c in sk.channels], dtype=np.int64),
        "sk_channels": np.array([c for chans in sk.channels for c in chans], dtype=str),
        "sk_end_sites": end_sites,
    }


def _skeleton_from_arrays(z: Any) -> Skeleton:
    bounds = np.concatenate([[0], np.cumsum(z["sk_channel_counts"])])
    flat = [str(c) for c in z["sk_channels"]]
    return Skeleton(
        names=tuple(str(n) for n in z["sk_names"]),
        parents=np.asarray(z["sk_parents"], dtype=np.int64),
        offsets=np.asarray(z["sk_offsets"], dtype=np.float64),
        channels=tuple(tuple(flat[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)),
        end_sites=tuple(None if np.isnan(row).any() else row.copy() for row in z["sk_end_sites"]),
    )


def _compute_example(rec: Recording, cfg: FeatureConfig, tolerance_frames: int) -> Example:
    features = mfcc(load_wav(rec.wav_path, sr=cfg.sr), cfg)  # (T, n_mfcc)
    motion = resample_motion(read_bvh(rec.bvh_path), cfg.fps)
    features, motion = align(
        features, motion, tolerance_frames=tolerance_frames, fps=cfg.fps, source=rec.bvh_path
    )
    return Example(rec.name, features, motion)


def _load_cached(path: Path, rec: Recording) -> Example | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            motion = Motion(
                _skeleton_from_arrays(z),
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
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.npz")
    np.savez(
        tmp,
        features=ex.features,
        values=ex.motion.values,
        frame_time_s=np.float64(ex.motion.frame_time_s),
        notes=np.array(ex.motion.notes, dtype=str),
        **_skeleton_arrays(ex.motion.skeleton),
    )
    os.replace(tmp, path)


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

    WAV -> MFCC (T, n_mfcc); BVH -> resample_motion to cfg.fps -> align within `tolerance_frames`
    (AlignmentError beyond it). With cache=True the features and resampled motion are kept in root/.cache/ as
    .npz, keyed by the sha256 of both files, the feature config and the tolerance. Every recording must share
    the first one's skeleton; the first that does not raises DatasetError naming it and what differs.
    """
    from tqdm import tqdm

    root = Path(root)
    by_name = {r.name: r for r in find_recordings(root)}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise DatasetError(f"{root}: no recording named {unknown[:5]} ({len(unknown)} unknown)")
    examples: list[Example] = []
    reference: Example | None = None
    for name in tqdm(names, desc=f"loading {root.name}", unit="utt", disable=not progress):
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


# --------------------------------------------------------------------------------------------- dataset-info


def _bvh_summary(path: Path) -> tuple[Motion | None, str | None]:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BVHWarning)  # the same text is in motion.notes, listed once
            return read_bvh(path), None
    except (ValueError, OSError) as exc:
        return None, str(exc)


def dataset_info(root: str | Path, *, tolerance_s: float = 0.05) -> str:
    """Summary of a dataset folder: counts, minutes, rates, joints, channel orders, split and problems.

    Reads every file in full, so it also lists BVH files that do not parse, skeletons that differ from the
    first recording's, and pairs whose audio and motion durations differ by more than `tolerance_s`.
    """
    return _dataset_report(Path(root), tolerance_s)[0]


def _dataset_report(root: Path, tolerance_s: float) -> tuple[str, list[str]]:
    """(summary text, problems) of dataset_info."""
    recordings, problems = _scan(root)
    srs: Counter[int] = Counter()
    channel_counts: Counter[int] = Counter()
    fps_seen: Counter[str] = Counter()
    orders: Counter[str] = Counter()
    joints: Counter[int] = Counter()
    total_audio_s = total_motion_s = 0.0
    reference: tuple[Path, Skeleton] | None = None
    notes: list[str] = []
    for rec in recordings:
        info = check_wav(rec.wav_path)
        srs[info.sr] += 1
        channel_counts[info.channels] += 1
        audio_s = info.duration_s
        total_audio_s += audio_s
        motion, error = _bvh_summary(rec.bvh_path)
        if motion is None:
            problems.append(str(error))
            continue
        sk = motion.skeleton
        total_motion_s += motion.duration_s
        fps_seen[f"{motion.fps:.6g}"] += 1
        joints[sk.n_joints] += 1
        orders.update(set(sk.rotation_orders))
        notes += motion.notes
        if reference is None:
            reference = (rec.bvh_path, sk)
        elif (diff := reference[1].difference(sk, offsets_atol=OFFSET_ATOL)) is not None:
            problems.append(f"{rec.bvh_path}: skeleton differs from {reference[0].name}: {diff}")
        if abs(audio_s - motion.duration_s) > tolerance_s:
            problems.append(
                f"{rec.name}: audio lasts {audio_s:.3f} s, motion {motion.duration_s:.3f} s "
                f"(differ by more than {tolerance_s} s)"
            )

    def counted(counter: Counter[Any], unit: str = "") -> str:
        return ", ".join(f"{k}{unit} ({v})" for k, v in sorted(counter.items())) or "-"

    lines = [
        f"dataset        {root}",
        f"utterances     {len(recordings)}",
        f"speech         {total_audio_s / 60:.2f} min, sample rates {counted(srs, ' Hz')}, "
        f"channels {counted(channel_counts)}",
        f"motion         {total_motion_s / 60:.2f} min, fps {counted(fps_seen)}",
        f"joints         {counted(joints)}",
        f"channel orders {counted(orders)} (files using each rotation order)",
    ]
    split_path = root / SPLIT_FILE
    if split_path.is_file():
        try:
            split = _read_split_file(split_path)
            _check_split_matches(split, [r.name for r in recordings], split_path)
            lines.append(
                f"split          {len(split.test)} test / {len(split.train)} train / {len(split.val)} val "
                f"({split.config})"
            )
        except DatasetError as exc:
            lines.append("split          stored split is unusable (see problems)")
            problems.append(str(exc))
    else:
        lines.append(f"split          none stored ({SPLIT_FILE} is written by the first training run)")
    if notes:
        lines.append(f"notes          {len(notes)} (handled while reading)")
        lines += [f"  {n}" for n in notes]
    lines.append(f"problems       {len(problems)}")
    lines += [f"  {p}" for p in problems]
    return "\n".join(lines), problems


def add_dataset_info_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "root", metavar="DIR", type=Path, help="dataset folder (speech/ + motion/, or side by side)"
    )
    parser.add_argument(
        "--tolerance-s",
        type=float,
        default=0.05,
        help="audio/motion duration difference reported as a problem",
    )


def run_dataset_info(args: argparse.Namespace) -> int:
    """Print the summary; exit status 1 when problems were found, 2 when DIR is not a dataset folder."""
    try:
        text, problems = _dataset_report(args.root, args.tolerance_s)
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 1 if problems else 0
