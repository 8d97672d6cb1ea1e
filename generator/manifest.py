"""The stimulus folder against its manifest (docs/manifest.md): `python -m generator check-stimuli DIR`, and
the stimuli writer's self-check before it installs a set. The manifest's structure is the shared contract's
(contracts.manifest_problems, which the study's load-stimuli applies too); the files are checked here: WAV and
BVH by reading them, videos with ffprobe (generator/video.py).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import soundfile as sf

from contracts import CHECKS_NAME, MANIFEST_NAME, VIDEO_CODECS, manifest_problems, upgrade_manifest
from generator.bvh import OFFSET_ATOL, BVHError, read_bvh
from generator.files import sha256_file
from generator.video import VideoError, probe, video_mismatches

# the paper's three conditions with their roles, in the order the generator writes them (docs/manifest.md)
PAPER_CONDITIONS = (("original", "natural"), ("predicted", "system"), ("mismatched", "mismatched"))
# frame times are written to a BVH with a few decimals, so an fps read back is only this close to the intended
FPS_REL_TOL = 1e-4
# a video's average frame rate as its container states it (a ratio of time-base ticks)
VIDEO_FPS_REL_TOL = 1e-3


def within_one_frame(n_frames: int, fps: float, duration_s: float) -> bool:
    """Whether a motion of n_frames at fps lasts (n_frames - 1) / fps within one frame of duration_s."""
    return abs((n_frames - 1) / fps - duration_s) <= 1.0 / fps + 1e-9


def check_stimuli(folder: str | Path) -> list[str]:
    """Re-verify a stimulus folder against its manifest: every file's presence, sha256, format and length.

    Returns one line per problem, each naming the file or field (and expected vs found values); [] when all is
    well. First the manifest itself against the contract (contracts.manifest_problems: structure, types,
    names, roles, donors, listed durations), then the files: each WAV is 16-bit PCM mono with the sr and
    n_samples listed; each BVH reads, has the manifest's fps and the listed n_frames, lasts within one frame
    of its audio, and all share one skeleton; each video is of the listed container, codecs, frame rate, size
    and decoded frame count, and its video, audio track and whole file last its utterance's audio within one
    frame.
    """
    folder = Path(folder)
    mpath = folder / MANIFEST_NAME
    if not mpath.is_file():
        return [f"{mpath}: missing; {folder} is not a stimulus folder"]
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        return [f"{mpath}: not valid JSON: {exc}"]
    problems = manifest_problems(manifest, source=str(mpath))
    if problems:
        return problems
    manifest = upgrade_manifest(manifest)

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

    fps = float(manifest["fps"])
    reference = None  # (path, skeleton) of the first motion read, which every other must match
    for stim in manifest["stimuli"]:
        path = folder / stim["path"]
        if not verify_hash(path, stim["sha256"]):
            continue
        if stim["kind"] == "video":
            problems += _video_problems(path, stim, audio_duration.get(stim["utterance"]))
            continue
        try:
            motion = read_bvh(path, frame_count="error")
        except BVHError as exc:
            problems.append(f"{path}: not a valid BVH file: {exc}")
            continue
        if abs(motion.fps - fps) > FPS_REL_TOL * fps:
            problems.append(f"{path}: {motion.fps:.6g} fps in the file, the manifest's fps is {fps}")
        if motion.n_frames != stim["n_frames"]:
            problems.append(f"{path}: {motion.n_frames} frames, the manifest says {stim['n_frames']}")
        audio_s = audio_duration.get(stim["utterance"])
        if audio_s is not None and not within_one_frame(motion.n_frames, fps, audio_s):
            problems.append(
                f"{path}: lasts {(motion.n_frames - 1) / fps:.4f} s ({motion.n_frames} frames at "
                f"{fps:g} fps), its audio {audio_s:.4f} s: more than one frame apart"
            )
        if reference is None:
            reference = (path, motion.skeleton)
        elif diff := reference[1].difference(motion.skeleton, offsets_atol=OFFSET_ATOL):
            problems.append(f"{path}: skeleton differs from {reference[0]}: {diff}")
    return problems


def _video_problems(path: Path, stim: dict[str, Any], audio_s: float | None) -> list[str]:
    """A video stimulus against its manifest entry, as ffprobe decodes it."""
    try:
        found = probe(path)
    except VideoError as exc:
        return [str(exc)]
    problems = []
    codecs = VIDEO_CODECS[stim["container"]]
    if stim["container"] not in found.formats:
        problems.append(f"a {','.join(found.formats)} file, the manifest says {stim['container']}")
    if (found.video_codec, found.audio_codec) != codecs:
        problems.append(
            f"{found.video_codec} + {found.audio_codec}, the manifest says {codecs[0]} + {codecs[1]}"
        )
    if found.fps is not None and abs(found.fps - stim["fps"]) > VIDEO_FPS_REL_TOL * stim["fps"]:
        problems.append(f"{found.fps:.6g} fps in the file, the manifest says {stim['fps']:g}")
    problems += video_mismatches(
        found,
        n_frames=stim["n_frames"],
        fps=stim["fps"],
        audio_duration_s=stim["duration_s"] if audio_s is None else audio_s,
        size=(stim["width"], stim["height"]),
    )
    return [f"{path}: {p}" for p in problems]


def listed_files(manifest: dict[str, Any]) -> list[str]:
    """Every file the manifest lists, itself first, as paths relative to its folder."""
    return (
        [MANIFEST_NAME]
        + [u["audio"]["path"] for u in manifest["utterances"]]
        + [s["path"] for s in manifest["stimuli"]]
    )


def checks_files(folder: Path) -> list[str]:
    """checks.json and the clips it lists (python -m generator spoken-checks), relative to the folder; [] when
    the folder has none or it cannot be read (then its files count as unlisted)."""
    path = folder / CHECKS_NAME
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
        clips = [c["path"] for c in document["clips"] if isinstance(c["path"], str)]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
        return []
    return [CHECKS_NAME, *clips]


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
    n_files = len(listed_files(manifest)) - 1
    print(f"{args.folder}: study {manifest['study_id']!r}, all {n_files} files match the manifest")
    return 0
