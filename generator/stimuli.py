"""The study's stimuli (issue 4): for held-out utterances, loudness-normalised speech and original, predicted
and mismatched BVH motion, with manifest.json (docs/manifest.md), the contract `study load-stimuli` reads.
`python -m generator stimuli DATA --checkpoint CKPT -o DIR` writes a folder: generator/donors.py chooses the
utterances and donors, generator/loudness.py sets the level, generator/infer.py predicts, and
generator/manifest.py verifies the result before it replaces anything.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from contracts import MANIFEST_NAME, SCHEMA_VERSION
from generator import __version__
from generator.audio import check_wav, load_wav, n_frames_for_duration
from generator.bvh import OFFSET_ATOL, Motion, Skeleton, read_bvh, write_bvh
from generator.checkpoint import check_fits, load_checkpoint
from generator.dataset import find_recordings
from generator.donors import choose_donors, select_utterances
from generator.errors import InputError
from generator.files import replace_folder, sha256_file
from generator.infer import POSTPROCESS, predict_for_audio
from generator.loudness import normalise_loudness
from generator.manifest import CONDITIONS, FPS_REL_TOL, check_stimuli, listed_files, within_one_frame
from generator.progress import progress_bar
from generator.rotations import resample_motion
from generator.split import load_split

log = logging.getLogger(__name__)


class StimuliError(InputError):
    """A stimulus set that cannot be made as asked, or an output folder it may not replace."""


@dataclass(frozen=True)
class StimuliConfig:
    """How a stimulus set is chosen and written; saved in the manifest (generator.stimuli). The loudness
    settings (target_dbfs ... loudness_frame_s) are those generator/loudness.py describes."""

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
        if self.postprocess not in POSTPROCESS:
            raise StimuliError(f"postprocess must be one of {POSTPROCESS}, got {self.postprocess!r}")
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
        old_id, listed = old["study_id"], set(listed_files(old))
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


def _display_fps(motions: Mapping[str, Motion], requested: float | None, dataset_dir: Path) -> float:
    if requested is not None:
        return float(requested)
    rates = sorted({round(m.fps, 6) for m in motions.values()})
    if len(rates) != 1:
        raise StimuliError(
            f"{dataset_dir}: the held-out recordings have several frame rates {rates}; choose --fps"
        )
    return float(rates[0])


def _cut_original(motion: Motion, n_frames: int, *, cfg: StimuliConfig, source: Path) -> Motion:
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


def _check_written_motion(
    motion: Motion, where: str, *, fps: float, duration_s: float, skeleton: Skeleton
) -> None:
    if abs(motion.fps - fps) > FPS_REL_TOL * fps:
        raise StimuliError(f"{where}: motion at {motion.fps:g} fps, the display rate is {fps:g}")
    if diff := skeleton.difference(motion.skeleton, offsets_atol=OFFSET_ATOL):
        raise StimuliError(f"{where}: skeleton differs from the recorded one: {diff}")
    if not within_one_frame(motion.n_frames, fps, duration_s):
        raise StimuliError(
            f"{where}: {motion.n_frames} frames ({motion.duration_s:.4f} s) at {fps:g} fps, but the audio "
            f"lasts {duration_s:.4f} s: more than one frame apart"
        )


def _write_wav(path: Path, audio: np.ndarray, sr: int) -> None:

    path.parent.mkdir(parents=True, exist_ok=True)
    sf.write(str(path), audio, sr, subtype="PCM_16", format="WAV")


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
    check_fits(gen, skeleton=recorded[selected[0]].skeleton, test=split.test, held_out=selected,
               reference=recordings[selected[0]].bvh_path)  # fmt: skip
    for name, motion in recorded.items():
        if diff := recorded[selected[0]].skeleton.difference(motion.skeleton, offsets_atol=OFFSET_ATOL):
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
        for name in progress_bar(selected, enabled=progress, desc="stimuli", unit="utt"):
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
        replace_folder(staging, out_dir)
        if old_files:
            log.warning("replaced study %r in %s: deleted the %d files of the previous run", cfg.study_id,
                        out_dir, len(old_files))  # fmt: skip
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    log.info("%s: %d utterances x %d conditions at %g fps, audio at %.2f dBFS", out_dir, len(selected),
             len(CONDITIONS), fps, level_dbfs)  # fmt: skip
    return manifest


# ------------------------------------------------------------------------------------------------------ CLI


def add_stimuli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder with its split.json")
    parser.add_argument(
        "--checkpoint", type=Path, required=True, help="trained checkpoint (runs/NAME/best.pt)"
    )
    parser.add_argument(
        "-o", "--out", type=Path, required=True, help="stimulus folder to write (new or empty)"
    )
    parser.add_argument(
        "--n", type=int, default=15, help="held-out utterances to use (default 15, the paper's)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the utterance and donor choice")
    parser.add_argument(
        "--fps", type=float, default=None, help="display frame rate (default: the recorded one)"
    )
    parser.add_argument("--postprocess", choices=POSTPROCESS, default="paper",
                        help="predicted motion post-processing (default: paper)")  # fmt: skip
    parser.add_argument(
        "--study-id", default=None, help="name of the stimulus set (default: the dataset folder's)"
    )
    parser.add_argument("--target-dbfs", type=float, default=StimuliConfig.target_dbfs,
                        help="RMS level of the non-silent audio (default %(default)s dBFS)")  # fmt: skip
    parser.add_argument("--force", action="store_true", help="replace a folder holding the SAME study id")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_stimuli(args: argparse.Namespace) -> int:
    cfg = StimuliConfig(
        study_id=args.study_id or args.dataset.resolve().name,
        n_utterances=args.n,
        seed=args.seed,
        fps=args.fps,
        postprocess=args.postprocess,
        target_dbfs=args.target_dbfs,
    )
    manifest = make_stimuli(
        args.dataset, args.checkpoint, args.out, cfg, force=args.force, progress=not args.no_progress
    )
    print(f"{args.out / MANIFEST_NAME}: study {cfg.study_id!r}, {len(manifest['utterances'])} utterances, "
          f"{len(manifest['stimuli'])} motion files at {manifest['fps']:g} fps")  # fmt: skip
    return 0
