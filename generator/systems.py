"""Folders of BVH files from any systems, matched by file name against a reference (natural motion) folder.

First stage of `python -m generator evaluate-systems` (generator/evaluate_systems.py): every file is read with
its own frame rate and rotation orders; what must agree is the skeleton (joint names, parents, offsets).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from generator.audio import check_wav, load_wav
from generator.bvh import OFFSET_ATOL, Motion, Skeleton, read_bvh
from generator.errors import InputError

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
RESERVED_NAMES = ("reference",)  # the reference's own row in the tables


class SystemsError(InputError):
    """A system folder, file or option that cannot be evaluated as asked."""


def bvh_files(folder: Path, what: str, error: type[InputError]) -> dict[str, Path]:
    """NAME -> folder/NAME.bvh (any case of .bvh) of `what`'s folder (e.g. "the reference"); other files are
    ignored. A missing folder, or two files for one name, raises `error`."""
    if not folder.is_dir():
        raise error(f"{folder}: {what} folder does not exist or is not a folder")
    found: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.suffix.lower() != ".bvh" or not path.is_file():
            continue
        if path.stem in found:
            raise error(f"{path}: two files named {path.stem} in {what} folder ({found[path.stem].name})")
        found[path.stem] = path
    return found


def _listing(folder: Path, what: str) -> dict[str, Path]:
    """bvh_files, refusing a folder without any."""
    found = bvh_files(folder, what, SystemsError)
    if not found:
        raise SystemsError(f"{folder}: {what} folder holds no .bvh files")
    return found


def skeleton_mismatch(
    reference: Skeleton, other: Skeleton, *, offsets_atol: float = OFFSET_ATOL
) -> str | None:
    """How `other` is not the reference's skeleton (names, parents, offsets beyond offsets_atol), or None.

    Channels may differ: another rotation order or position channels on more joints is the same skeleton
    written differently, and each file is posed with its own channels."""
    return other.difference(
        reference, offsets_atol=offsets_atol, channels=False, other_label="the reference's "
    )


def _read(path: Path, skeleton: Skeleton | None, skeleton_source: Path | None, atol: float) -> Motion:
    motion = read_bvh(path)  # names the file and line of anything malformed, NaN included
    if skeleton is not None and (diff := skeleton_mismatch(skeleton, motion.skeleton, offsets_atol=atol)):
        raise SystemsError(f"{path}: another skeleton than the reference's ({skeleton_source}): {diff}")
    return motion


def load_reference(folder: str | Path, *, offsets_atol: float = OFFSET_ATOL) -> dict[str, Motion]:
    """NAME -> Motion of every BVH file in the reference folder, all on the first file's skeleton."""
    listing = _listing(Path(folder), "the reference")
    first = next(iter(listing.values()))
    skeleton = read_bvh(first).skeleton
    return {name: _read(path, skeleton, first, offsets_atol) for name, path in listing.items()}


def load_system(
    name: str, folder: str | Path, reference: Mapping[str, Motion], *, offsets_atol: float = OFFSET_ATOL
) -> dict[str, Motion]:
    """NAME -> Motion of a system's folder: exactly the reference's names, on the reference's skeleton."""
    folder = Path(folder)
    listing = _listing(folder, f"system {name!r}'s")
    missing = [n for n in reference if n not in listing]
    if missing:
        shown = ", ".join(str(folder / f"{n}.bvh") for n in missing[:5])
        raise SystemsError(
            f"system {name!r}: {len(missing)} of the reference's {len(reference)} files missing: {shown}"
            + (", ..." if len(missing) > 5 else "")
        )
    extra = [p for n, p in listing.items() if n not in reference]
    if extra:
        shown = ", ".join(str(p) for p in extra[:5])
        raise SystemsError(
            f"system {name!r}: {len(extra)} file(s) with no reference file of the same name: {shown}"
            + (", ..." if len(extra) > 5 else "")
        )
    first = next(iter(reference.values()))
    source = Path(first.source) if first.source else None
    return {n: _read(listing[n], first.skeleton, source, offsets_atol) for n in reference}


def parse_system(spec: str) -> tuple[str, Path]:
    """'NAME=DIR' -> (NAME, DIR); NAME of letters, digits and _ . + - (it names table rows and files)."""
    name, sep, folder = spec.partition("=")
    if not sep or not folder:
        raise SystemsError(f"--system {spec!r}: expected NAME=DIR, e.g. --system bilstm=runs/bilstm/bvh")
    if not _NAME.fullmatch(name) or name in RESERVED_NAMES:
        raise SystemsError(
            f"--system {spec!r}: the name {name!r} must be letters, digits, _ . + - (starting with a letter "
            f"or digit) and not {', '.join(RESERVED_NAMES)}"
        )
    return name, Path(folder)


def evaluation_fps(reference: Mapping[str, Motion], fps: float | None) -> float:
    """The common evaluation rate: `fps` if given, else the reference files' one rate (an error if they have
    several: then the rate must be chosen)."""
    if fps is not None:
        if not fps > 0:
            raise SystemsError(f"--fps must be positive, got {fps}")
        return float(fps)
    rates = {name: m.fps for name, m in reference.items()}
    first_name, first = next(iter(rates.items()))
    for name, rate in rates.items():
        if abs(rate - first) > 1e-6 * first:
            raise SystemsError(
                f"reference files at several frame rates ({reference[first_name].source}: {first:g} fps, "
                f"{reference[name].source}: {rate:g} fps); choose the evaluation rate with --fps"
            )
    return float(first)


@dataclass(frozen=True)
class Speech:
    """One reference file's audio, as recorded (mono)."""

    path: Path
    samples: np.ndarray
    sr: int


def load_audio(folder: str | Path, names: list[str]) -> dict[str, Speech]:
    """NAME -> Speech from folder/NAME.wav (any case of .wav) for every reference name; others ignored."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SystemsError(f"{folder}: --audio folder does not exist or is not a folder")
    wavs = {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() == ".wav" and p.is_file()}
    missing = [n for n in names if n not in wavs]
    if missing:
        shown = ", ".join(str(folder / f"{n}.wav") for n in missing[:5])
        raise SystemsError(
            f"--audio {folder}: {len(missing)} of the reference's {len(names)} speech files missing: {shown}"
        )
    out = {}
    for name in names:
        info = check_wav(wavs[name])
        out[name] = Speech(wavs[name], load_wav(wavs[name], sr=info.sr), info.sr)
    return out
